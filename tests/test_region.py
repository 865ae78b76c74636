"""Tests of the region cue (Section IV): densities (Eq. 12), level set (Eq. 13), matching (Eqs. 14-15)."""

import dataclasses
import json

import cv2
import numpy as np
import pytest

from cuetrack.cues.noise_level import estimate_noise_level
from cuetrack.cues.region import (
    RegionConfig,
    RegionCue,
    RegionDensities,
    RegionRenderArrays,
    estimate_densities,
    evolve_level_set,
    image_features,
    signed_distance,
)
from cuetrack.cues.shape_match import (
    closest_point_targets,
    contour_correspondences,
    inner_contour,
    regularised_displacement_field,
)
from cuetrack.errors import ConfigError, InputError, ShapeError

SIZE = 160


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def _square(center, half, size=SIZE):
    yy, xx = np.mgrid[:size, :size]
    return (np.abs(xx - center[0]) <= half) & (np.abs(yy - center[1]) <= half)


def _disc(center, radius, size=SIZE):
    yy, xx = np.mgrid[:size, :size]
    return (xx - center[0]) ** 2 + (yy - center[1]) ** 2 <= radius**2


def _textured_scene(rng, mask, noise=10.0):
    """Reddish finely textured object over a bluish smoother background, RGB 0-255."""
    size = mask.shape[0]

    def texture(sigma, amplitude):
        field = cv2.GaussianBlur(rng.normal(size=(size, size)).astype(np.float32), (0, 0), sigma)
        return (field / field.std() * amplitude)[..., None]

    background = np.array([90.0, 110.0, 130.0]) + texture(3.0, 20.0)
    foreground = np.array([150.0, 100.0, 90.0]) + texture(1.0, 20.0)
    image = np.where(mask[..., None], foreground, background)
    image = image + rng.normal(0.0, noise, image.shape)
    return np.clip(image, 0, 255).astype(np.float32)


def _render(mask, roi):
    """Render arrays of a silhouette: fake model points (x, y, 0) on segment 2."""
    x0, y0, x1, y1 = roi
    local = mask[y0:y1, x0:x1]
    yy, xx = np.mgrid[y0:y1, x0:x1]
    points = np.dstack([xx, yy, np.zeros_like(xx)]).astype(np.float64)
    segments = np.where(local, 2, -1)
    return RegionRenderArrays(local, signed_distance(local), points, segments, roi)


def _iou(a, b):
    return np.count_nonzero(a & b) / np.count_nonzero(a | b)


# --------------------------------------------------------------------------- segmentation


def test_segmentation_moves_toward_true_silhouette(rng):
    true = _square((80, 80), 35)
    image = _textured_scene(rng, true)
    model = np.roll(true, (-4, 5), axis=(0, 1))  # projected model shifted by (5, -4)
    roi = (10, 10, 150, 150)
    render = _render(model, roi)
    cue = RegionCue(RegionConfig())
    true_local = true[10:150, 10:150]
    before = _iou(render.mask, true_local)
    for _ in range(3):  # repeated refinement steps at a fixed pose
        correspondences, diagnostics = cue.step(0, image, render)
    after = _iou(cue.segmentation(0)[0] > 0, true_local)
    assert after > before + 0.04, (before, after)
    assert diagnostics["agreement"] < 0.97  # the image disagrees with the shifted prior
    # correspondences point toward the object: on the left and right edges dx < 0
    source = correspondences.info["source_pixels"]
    dx = correspondences.pixels[:, 0] - source[:, 0]
    side = np.abs(source[:, 1] - 76) < 25  # rows of the vertical edges away from corners
    assert np.median(dx[side]) < -1.5
    assert np.all(correspondences.weights == 1.0)
    assert correspondences.cue == "contour"


@pytest.mark.parametrize("kind", ["constant", "noise"])
def test_featureless_image_keeps_the_shape_prior(rng, kind):
    model = _disc((80, 80), 40)
    if kind == "constant":
        image = np.full((SIZE, SIZE, 3), 120.0, np.float32)
    else:  # object and background with identical statistics
        image = np.clip(rng.normal(120.0, 30.0, (SIZE, SIZE, 3)), 0, 255).astype(np.float32)
    roi = (10, 10, 150, 150)
    render = _render(model, roi)
    cue = RegionCue()
    for _ in range(2):
        correspondences, diagnostics = cue.step(0, image, render)
    phi, roi_phi = cue.segmentation(0)
    assert roi_phi == roi
    assert _iou(phi > 0, render.mask) > (0.99 if kind == "constant" else 0.97)
    assert diagnostics["agreement"] == pytest.approx(_iou(phi > 0, render.mask))
    lengths = np.linalg.norm(correspondences.pixels - correspondences.info["source_pixels"], axis=1)
    assert np.median(lengths) <= 1.0
    if kind == "constant":
        assert diagnostics["mean_abs_log_ratio"] == pytest.approx(0.0, abs=1e-4)


def test_hidden_pixels_leave_the_contour_to_the_shape_prior(rng):
    # a bar with the background's colours over the right part of an object rendered at its
    # true pose: unmasked, the segmentation gives the bar to the background and the contour
    # correspondences pull the model away from it, on its hidden side and (through the smooth
    # matching) on the other side too
    true = _square((80, 80), 35)
    occluder = np.zeros((SIZE, SIZE), bool)
    occluder[:, 95:125] = True
    image = _textured_scene(rng, true & ~occluder)
    roi = (10, 10, 150, 150)
    render = _render(true, roi)
    hidden = cv2.dilate((occluder[10:150, 10:150] & render.mask).astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    results = {}
    for name, occluded in (("unmasked", None), ("masked", hidden)):
        cue = RegionCue()
        for _ in range(3):
            correspondences, diagnostics = cue.step(0, image, render, occluded)
        source = correspondences.info["source_pixels"]
        lengths = np.linalg.norm(correspondences.pixels - source, axis=1)
        right = source[:, 0] >= 95
        results[name] = (diagnostics["agreement"], np.median(lengths[right]), np.median(lengths[~right]))
    assert results["unmasked"][0] < 0.96 and results["unmasked"][1] > 1.0
    agreement, hidden_side, open_side = results["masked"]
    assert agreement > 0.98
    assert hidden_side < 0.4 and open_side < 0.5 * results["unmasked"][2]
    with pytest.raises(ShapeError, match="occluded"):
        RegionCue().step(0, image, render, hidden[1:])


def test_evolution_without_iterations_returns_start(rng):
    true = _square((80, 80), 30)
    image = _textured_scene(rng, true)
    roi = (0, 0, SIZE, SIZE)
    config = RegionConfig(num_iter=0)
    features = image_features(image, roi, config)
    phi0 = signed_distance(np.roll(true, 4, axis=1))
    densities = estimate_densities(features, phi0, config, roi=roi)
    np.testing.assert_array_equal(evolve_level_set(features, phi0, densities, config), phi0)


# --------------------------------------------------------------------------- densities (Eq. 12)


def _brute_force_moments(features, weights, sigma):
    radius = int(np.ceil(3 * sigma))
    kernel_1d = cv2.getGaussianKernel(2 * radius + 1, sigma)[:, 0]
    kernel = np.outer(kernel_1d, kernel_1d)
    pad = ((radius, radius), (radius, radius))
    w_pad = np.pad(weights, pad, mode="reflect")  # numpy's reflect is OpenCV's REFLECT_101
    h, w, c = features.shape
    mean = np.zeros((h, w, c))
    var = np.zeros((h, w, c))
    for k in range(c):
        s_pad = np.pad(features[..., k], pad, mode="reflect")
        for y in range(h):
            for x in range(w):
                window = kernel * w_pad[y : y + 2 * radius + 1, x : x + 2 * radius + 1]
                values = s_pad[y : y + 2 * radius + 1, x : x + 2 * radius + 1]
                total = window.sum()
                mean[y, x, k] = (window * values).sum() / total
                var[y, x, k] = (window * (values - mean[y, x, k]) ** 2).sum() / total
    return mean, var


def test_densities_equal_brute_force_weighted_moments(rng):
    h, w, c = 24, 28, 2
    features = rng.uniform(0, 255, (h, w, c)).astype(np.float32)
    phi = np.where(rng.random((h, w)) < 0.4, 1.0, -1.0).astype(np.float32)
    config = RegionConfig(
        window_sigma=2.0, statistics_downsample=1, density_prior_weight=0.0, variance_floor=1e-6
    )
    densities = estimate_densities(features, phi, config)
    inside = (phi > 0).astype(np.float64)
    for weights, mean, var in (
        (inside, densities.mean_inside, densities.variance_inside),
        (1.0 - inside, densities.mean_outside, densities.variance_outside),
    ):
        mean_ref, var_ref = _brute_force_moments(features.astype(np.float64), weights, 2.0)
        np.testing.assert_allclose(mean, mean_ref, rtol=1e-4, atol=1e-2)
        np.testing.assert_allclose(var, var_ref, rtol=1e-3, atol=0.5)


def test_log_ratio_sign_and_downsampled_statistics(rng):
    true = _disc((80, 80), 40)
    image = _textured_scene(rng, true)
    roi = (0, 0, SIZE, SIZE)
    phi = signed_distance(true)
    ratios = {}
    for factor in (1, 4):
        config = RegionConfig(statistics_downsample=factor)
        features = image_features(image, roi, config)
        densities = estimate_densities(features, phi, config, roi=roi)
        ratios[factor] = densities.log_likelihood_ratio(features, roi)
    # object pixels favour p1, background pixels p2
    assert np.mean(ratios[1][true] > 0) > 0.95 and np.mean(ratios[1][~true] < 0) > 0.95
    band = np.abs(phi) < 10
    agree = np.mean(np.sign(ratios[1][band]) == np.sign(ratios[4][band]))
    assert agree > 0.95
    assert np.corrcoef(ratios[1][band], ratios[4][band])[0, 1] > 0.9


@pytest.mark.parametrize("factor", [1, 4])
def test_densities_are_read_on_any_region_of_interest(rng, factor):
    true = _disc((80, 80), 40)
    image = _textured_scene(rng, true)
    config = RegionConfig(statistics_downsample=factor)
    full = (0, 0, SIZE, SIZE)
    features = image_features(image, full, config)
    densities = estimate_densities(features, signed_distance(true), config, roi=full)
    sub = (30, 22, 120, 140)
    ratio_full = densities.log_likelihood_ratio(features, full)
    ratio_sub = densities.log_likelihood_ratio(image_features(image, sub, config), sub)
    np.testing.assert_allclose(
        ratio_sub[3:-3, 3:-3], ratio_full[25:137, 33:117], rtol=1e-4, atol=1e-3
    )
    mean_in = densities.sample(sub)[0]
    assert mean_in.shape == (118, 90, densities.num_channels)


def test_densities_moved_with_the_object_fit_the_next_frame(rng):
    # a grey ramp behind an object shaded the other way: the local densities of Eq. (12)
    # describe each part of the object where it was; moved with it (20 px), they fit the next
    # frame's object again (measured: 0.80 -> 0.92 of its pixels favour p1), and the
    # background's densities stay where the background is
    yy, xx = np.mgrid[:SIZE, :SIZE].astype(np.float32)

    def frame(cx):
        mask = _disc((cx, 80), 35)
        image = np.where(mask, 200 - 4.0 * (xx - cx), 40 + xx) + rng.normal(0, 5, mask.shape)
        return np.clip(image, 0, 255).astype(np.float32), mask

    config = RegionConfig(window_sigma=6.0, texture=False)
    roi = (0, 0, SIZE, SIZE)
    (image_a, mask_a), (image_b, mask_b) = frame(60), frame(80)
    densities = estimate_densities(image_features(image_a, roi, config), signed_distance(mask_a), config, roi=roi)
    moved = densities.with_inside_moved(20.0, 0.0)
    step = int(20 / densities.grid_spacing)
    np.testing.assert_array_equal(moved.mean_inside[:, step:], densities.mean_inside[:, :-step])
    np.testing.assert_array_equal(moved.variance_inside[:, step:], densities.variance_inside[:, :-step])
    assert np.array_equal(moved.mean_outside, densities.mean_outside)
    assert np.array_equal(moved.variance_outside, densities.variance_outside)
    features_b = image_features(image_b, roi, config)
    inside = {}
    for name, value in (("previous", densities), ("moved", moved)):
        inside[name] = np.mean(value.log_likelihood_ratio(features_b, roi)[mask_b] > 0)
    assert inside["moved"] > 0.9 and inside["moved"] > inside["previous"] + 0.08
    # RegionCue.new_frame moves a camera's stored densities by the given silhouette motion
    cue = RegionCue(config)
    assert cue.learn(0, image_a, _render(mask_a, roi))
    learnt = cue.densities(0)
    cue.new_frame({0: (20.0, 0.0)})
    np.testing.assert_array_equal(cue.densities(0).mean_inside[:, step:], learnt.mean_inside[:, :-step])
    assert np.array_equal(cue.densities(0).mean_outside, learnt.mean_outside)
    with pytest.raises(ShapeError, match="finite displacement"):
        densities.with_inside_moved(float("nan"), 0.0)


# --------------------------------------------------------------------------- matching (Eqs. 14-15)


def test_closest_point_labels_match_brute_force(rng):
    target = rng.random((40, 50)) < 0.02
    source = np.stack([rng.integers(0, 50, 30), rng.integers(0, 40, 30)], axis=1)
    targets = closest_point_targets(source, target)
    ys, xs = np.nonzero(target)
    all_targets = np.stack([xs, ys], axis=1)
    best = np.min(np.linalg.norm(source[:, None, :] - all_targets[None], axis=2), axis=1)
    np.testing.assert_allclose(np.linalg.norm(targets - source, axis=1), best, atol=1e-6)
    assert np.all(target[targets[:, 1].astype(int), targets[:, 0].astype(int)])


def _match(model, segmented, matching, roi=(10, 10, 150, 150), **overrides):
    render = _render(model, roi)
    x0, y0, x1, y1 = roi
    phi = signed_distance(segmented[y0:y1, x0:x1])
    config = RegionConfig(matching=matching, **overrides)
    correspondences = contour_correspondences(
        render.mask, render.sdf, render.points_model, render.segment_ids, phi, 3, roi, config
    )
    return correspondences, correspondences.pixels - correspondences.info["source_pixels"]


def test_closest_point_recovers_normal_shift_of_square():
    model = _square((78, 82), 30)
    segmented = np.roll(model, (-2, 3), axis=(0, 1))  # shift (3, -2)
    correspondences, displacement = _match(model, segmented, "closest")
    source = correspondences.info["source_pixels"]
    vertical = (np.abs(source[:, 0] - 78) == 30) & (np.abs(source[:, 1] - 82) < 24)
    horizontal = (np.abs(source[:, 1] - 82) == 30) & (np.abs(source[:, 0] - 78) < 24)
    assert vertical.sum() > 60 and horizontal.sum() > 60
    assert np.median(displacement[vertical, 0]) == pytest.approx(3.0)
    assert np.median(displacement[horizontal, 1]) == pytest.approx(-2.0)
    # closest point only sees the normal component
    assert np.median(np.abs(displacement[vertical, 1])) == pytest.approx(0.0)


def test_thin_parts_give_no_contour_correspondences_when_asked():
    # a disc with a 2 px wide arm sticking out; the segmentation is the disc alone, so the
    # arm's contour pixels would be matched back onto the disc (shortening the arm)
    disc = _disc((70, 80), 30)
    arm = np.zeros_like(disc)
    arm[79:81, 100:140] = True
    model = disc | arm
    on_arm = lambda c: c.info["source_pixels"][:, 0] > 102  # noqa: E731
    kept, _ = _match(model, disc, "closest")
    assert on_arm(kept).sum() > 20  # (the far end lies beyond max_match_distance)
    thin, _ = _match(model, disc, "closest", min_part_width_px=5)
    assert on_arm(thin).sum() == 0
    # the disc's own contour is untouched
    assert len(thin) >= len(kept) - on_arm(kept).sum() - 8
    with pytest.raises(ConfigError, match="min_part_width_px"):
        RegionConfig(min_part_width_px=-1.0)


def test_regularised_matching_recovers_full_shift_better_than_closest():
    model = _disc((80, 80), 45)
    segmented = _disc((83, 78), 45)  # shift (3, -2)
    shift = np.array([3.0, -2.0])
    errors = {}
    for matching in ("closest", "regularised"):
        _, displacement = _match(model, segmented, matching)
        errors[matching] = np.linalg.norm(displacement - shift, axis=1)
        np.testing.assert_allclose(np.median(displacement[:, 0]) > 1.0, True)
    assert np.median(errors["regularised"]) < 0.3
    assert np.mean(errors["regularised"]) < 0.5 * np.mean(errors["closest"])


def test_regularised_field_of_translated_distance_images():
    model = _square((40, 40), 18, size=80)
    reference = signed_distance(model)
    target = signed_distance(np.roll(model, (1, -2), axis=(0, 1)))  # shift (-2, 1)
    field = regularised_displacement_field(reference, target, finest_level=0)
    contour = inner_contour(model)
    np.testing.assert_allclose(np.median(field[contour], axis=0), [-2.0, 1.0], atol=0.15)


def test_correspondences_carry_model_points_and_drop_long_matches():
    model = _square((78, 82), 30)
    segmented = np.roll(model, 3, axis=1)
    roi = (10, 10, 150, 150)
    correspondences, _displacement = _match(model, segmented, "closest", roi=roi)
    source = correspondences.info["source_pixels"]
    # fake model points are the full-image source pixel, segment 2
    np.testing.assert_allclose(correspondences.points_model[:, :2], source)
    assert np.all(correspondences.segment_ids == 2)
    assert correspondences.camera_index == 3
    assert np.all(model[source[:, 1], source[:, 0]])
    assert not np.all(
        model[source[:, 1] - 1, source[:, 0]]
        & model[source[:, 1] + 1, source[:, 0]]
        & model[source[:, 1], source[:, 0] - 1]
        & model[source[:, 1], source[:, 0] + 1]
    )
    assert np.all(
        segmented[
            correspondences.pixels[:, 1].astype(int), correspondences.pixels[:, 0].astype(int)
        ]
    )
    short, _ = _match(model, segmented, "closest", roi=roi, max_match_distance=2.5)
    # the vertical edges moved by 3 px and are dropped, the horizontal ones are kept
    assert short.info["num_dropped"] >= 100
    assert len(short) + short.info["num_dropped"] == len(correspondences)
    assert np.all(short.info["lengths"] <= 2.5)


def test_silhouette_cut_by_region_of_interest_gives_no_contour_there():
    model = _square((78, 82), 30)
    roi = (60, 10, 150, 150)  # cuts the square at x = 60
    correspondences, _ = _match(model, model, "closest", roi=roi)
    source = correspondences.info["source_pixels"]
    on_cut = source[:, 0] == 60
    assert np.all(np.abs(source[on_cut, 1] - 82) == 30)  # only the corners of the horizontal edges
    assert len(correspondences) > 100


# --------------------------------------------------------------------------- the cue


def test_cue_keeps_densities_per_camera(rng):
    true = _square((80, 80), 35)
    image = _textured_scene(rng, true)
    cue = RegionCue()
    render = _render(np.roll(true, 3, axis=1), (10, 10, 150, 150))
    assert cue.densities(1) is None
    _, diagnostics = cue.step(1, image, render)
    densities = cue.densities(1)
    assert isinstance(densities, RegionDensities)
    assert densities.grid_origin == (10 + 1.5, 10 + 1.5)
    assert set(diagnostics["timings"]) >= {"features", "densities", "level_set", "matching"}
    assert not diagnostics["previous_frame_densities"]
    json.dumps(diagnostics)  # JSON-friendly
    # the next frame (another roi) first evolves with the stored densities
    cue.new_frame()
    render2 = _render(np.roll(true, 2, axis=1), (5, 12, 155, 152))
    render2 = dataclasses.replace(render2, sdf=None)  # computed from the mask
    _, diagnostics2 = cue.step(1, image, render2)
    assert diagnostics2["previous_frame_densities"]
    assert diagnostics2["timings"]["level_set_previous"] > 0
    assert cue.densities(1) is not densities
    _, diagnostics3 = cue.step(1, image, render2)  # same frame
    assert not diagnostics3["previous_frame_densities"]
    # an empty silhouette gives nothing and keeps the densities
    empty = dataclasses.replace(render2, mask=np.zeros_like(render2.mask))
    correspondences, diagnostics4 = cue.step(1, image, empty)
    assert len(correspondences) == 0 and diagnostics4["agreement"] is None
    assert cue.densities(1) is not None
    cue.reset()
    assert cue.densities(1) is None and cue.segmentation(1) is None


def test_lab_features_are_cielab():
    """CIELAB of known colours (D65 white), L scaled to 0-255: white, black, sRGB red."""
    colours = np.array([[[255, 255, 255], [0, 0, 0], [255, 0, 0]]], np.uint8)
    lab = image_features(colours, (0, 0, 3, 1), RegionConfig(color_space="lab", texture=False))
    np.testing.assert_allclose(lab[0, 0], [255.0, 0.0, 0.0], atol=0.5)
    np.testing.assert_allclose(lab[0, 1], [0.0, 0.0, 0.0], atol=0.5)
    np.testing.assert_allclose(lab[0, 2], [53.24 * 2.55, 80.09, 67.20], atol=1.0)


def test_grey_images_and_channel_counts(rng):
    image = rng.uniform(0, 255, (50, 60)).astype(np.float32)
    roi = (5, 6, 45, 50)
    assert image_features(image, roi, RegionConfig()).shape == (44, 40, 4)
    assert image_features(image, roi, RegionConfig(texture=False)).shape == (44, 40, 1)
    colour = np.dstack([image] * 3)
    assert image_features(colour, roi, RegionConfig(color_space="lab")).shape == (44, 40, 6)
    assert image_features(colour, roi, RegionConfig(color_space="grey", texture=False)).shape == (
        44,
        40,
        1,
    )


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("window_sigma", 0.0),
        ("shape_weight", -1.0),
        ("num_iter", 1.5),
        ("matching", "nearest"),
        ("color_space", "hsv"),
        ("statistics_downsample", 0),
        ("matching_finest_level", 9),
    ],
)
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ConfigError, match=field):
        RegionConfig(**{field: value})


def test_bad_inputs_raise(rng):
    image = rng.uniform(0, 255, (50, 60, 3))
    config = RegionConfig()
    with pytest.raises(InputError, match="roi"):
        image_features(image, (0, 0, 70, 10), config)
    with pytest.raises(ShapeError, match="image"):
        image_features(np.zeros((5, 5, 2)), (0, 0, 5, 5), config)
    mask = _square((30, 25), 10, size=50)
    with pytest.raises(ShapeError, match="roi"):
        contour_correspondences(
            mask,
            signed_distance(mask),
            np.zeros((50, 50, 3)),
            np.zeros((50, 50), int),
            signed_distance(mask),
            0,
            (0, 0, 40, 50),
            config,
        )
    with pytest.raises(ShapeError, match="phi"):
        contour_correspondences(
            mask,
            signed_distance(mask),
            np.zeros((50, 50, 3)),
            np.zeros((50, 50), int),
            np.zeros((10, 10)),
            0,
            (0, 0, 50, 50),
            config,
        )
    with pytest.raises(InputError, match="render"):
        RegionCue().step(0, image, {"mask": mask})
    with pytest.raises(ConfigError, match="config"):
        RegionCue(config={"num_iter": 3})
    features = image_features(image, (0, 0, 60, 50), config)
    with pytest.raises(ShapeError, match="features"):
        estimate_densities(features[..., 0], np.zeros((50, 60)), config)


def test_regularised_targets_read_the_upsampled_field_at_the_source_pixels():
    # the targets sample the coarse field only at the source pixels: the same values as the
    # full-resolution field (cv2.resize, bilinear) read there
    from cuetrack.cues.shape_match import regularised_targets

    model = _square((40, 37), 17, size=83)
    reference = signed_distance(model)
    target = signed_distance(np.roll(model, (2, -3), axis=(0, 1)))
    ys, xs = np.nonzero(inner_contour(model))
    source = np.stack([xs, ys], axis=1)
    for finest_level in (0, 2):
        field = regularised_displacement_field(reference, target, finest_level=finest_level)
        targets = regularised_targets(source, reference, target, finest_level=finest_level)
        np.testing.assert_allclose(targets, source + field[ys, xs], atol=1e-4)


def test_cue_learns_densities_from_a_known_silhouette(rng):
    true = _square((80, 80), 35)
    image = _textured_scene(rng, true)
    cue = RegionCue()
    roi = (10, 10, 150, 150)
    assert cue.learn(0, image, _render(true, roi))
    densities = cue.densities(0)
    ratio = densities.log_likelihood_ratio(image_features(image, roi, cue.config), roi)
    inside = true[10:150, 10:150]
    # the learnt densities separate object and background without any level-set evolution
    assert np.mean(ratio[inside] > 0) > 0.9 and np.mean(ratio[~inside] < 0) > 0.9
    cue.new_frame()
    _, diagnostics = cue.step(0, image, _render(np.roll(true, 2, axis=1), roi))
    assert diagnostics["previous_frame_densities"]
    empty = _render(np.zeros_like(true), roi)
    assert not cue.learn(1, image, empty) and cue.densities(1) is None


def test_first_densities_of_a_displaced_render_leave_out_the_contour_band(rng):
    # The render is 8 px off; its inside then holds a strip of background. With
    # initial_density_margin the first densities skip pixels near its contour, so the local
    # inside mean near the object's true edge is the object's colour, not a mix.
    true = _square((80, 80), 35)
    image = _textured_scene(rng, true, noise=2.0)
    roi = (10, 10, 150, 150)
    render = _render(np.roll(true, 8, axis=1), roi)
    errors = {}
    for margin in (0.0, 2.0):
        cue = RegionCue(RegionConfig(window_sigma=4.0, initial_density_margin=margin, num_iter=1))
        cue.step(0, image, render)
        mean_inside = cue.densities(0).sample(roi)[0]
        # right edge of the render's silhouette, which lies over background (x = 116-123)
        strip = mean_inside[40:120, 116 - 10 : 124 - 10, 0]
        errors[margin] = float(np.abs(strip - 150.0).mean())
    assert errors[2.0] < 0.5 * errors[0.0]
    # the margin applies only to a camera's first densities
    cue = RegionCue(RegionConfig(initial_density_margin=2.0))
    cue.learn(0, image, _render(true, roi))
    learnt = cue.densities(0)
    cue.step(0, image, render)
    plain = RegionCue(RegionConfig())
    plain.learn(0, image, _render(true, roi))
    plain.step(0, image, render)
    np.testing.assert_allclose(cue.densities(0).mean_inside, plain.densities(0).mean_inside)
    assert cue.densities(0) is not learnt
    with pytest.raises(ConfigError):
        RegionConfig(initial_density_margin=-1.0)


@pytest.mark.parametrize("texture_sigma", [1.0, 1.5, 2.5])
def test_features_of_a_region_are_those_of_a_larger_region(rng, texture_sigma):
    # the refinement rounds read features from a cached larger region: every feature must
    # depend on the image only within the margin image_features reads around its region
    image = rng.uniform(0, 255, (90, 100, 3)).astype(np.float32)
    config = RegionConfig(texture_sigma=texture_sigma)
    small, big = (30, 25, 70, 60), (10, 5, 95, 85)
    inner = image_features(image, small, config)
    outer = image_features(image, big, config)[20:55, 20:60]
    np.testing.assert_allclose(inner, outer, rtol=0, atol=1e-4)
    cue = RegionCue(config)
    cached = cue._image_features(0, image, big)
    np.testing.assert_array_equal(cue._image_features(0, image, small), cached[20:55, 20:60])


def test_prior_relative_curvature_keeps_a_thin_part_of_the_prior():
    """On a featureless image the contour-length term retracts the tip of a 3 px wide arm of
    the prior; measured relative to the prior's own curvature it leaves the prior in place."""
    prior = _square((80, 60), 20)
    prior[78:81, 80:130] = True  # the arm
    image = np.full((SIZE, SIZE, 3), 120.0, np.float32)
    roi = (0, 0, SIZE, SIZE)
    arm = np.zeros_like(prior)
    arm[:, 100:] = True
    kept = {}
    for relative in (False, True):
        config = RegionConfig(texture=False, prior_relative_curvature=relative)
        features = image_features(image, roi, config)
        phi0 = signed_distance(prior)
        densities = estimate_densities(features, phi0, config, roi=roi)
        phi = evolve_level_set(features, phi0, densities, config, num_iter=15)
        kept[relative] = np.count_nonzero((phi > 0) & arm) / np.count_nonzero(prior & arm)
        assert _iou(phi > 0, prior) > 0.9
    assert kept[False] < 0.97  # about 2 px of the tip lost
    assert kept[True] > 0.99


def _box_on_ramp():
    """A blue box on a grey background with a brightness ramp (planar: no noise to find)."""
    yy, xx = np.mgrid[:120, :120]
    image = np.empty((120, 120, 3), np.float32)
    image[:] = (120, 110, 100)
    box = (abs(xx - 60) < 30) & (abs(yy - 60) < 25)
    image[box] = (60, 70, 150)
    image += (0.3 * xx)[..., None].astype(np.float32)
    return image, box


def test_noise_level_of_white_noise_beside_edges(rng):
    clean, _ = _box_on_ramp()
    assert estimate_noise_level(clean) < 0.5
    for sigma in (10.0, 30.0, 60.0):
        noisy = clean + rng.normal(0, sigma, clean.shape).astype(np.float32)
        assert estimate_noise_level(noisy) == pytest.approx(sigma, rel=0.08)
        grey_part = estimate_noise_level(noisy[..., 0], (10, 10, 110, 110))
        assert grey_part == pytest.approx(sigma, rel=0.1)
    assert estimate_noise_level(clean, (0, 0, 2, 2)) == 0.0


def test_denoising_leaves_clean_images_and_improves_noisy_segmentation():
    clean, box = _box_on_ramp()
    plain = RegionConfig(texture=False, color_space="lab", window_sigma=8.0)
    denoised = dataclasses.replace(plain, denoise_per_grey_level=0.025)
    roi = (0, 0, 120, 120)
    np.testing.assert_array_equal(
        image_features(clean, roi, denoised), image_features(clean, roi, plain)
    )

    def render(mask):
        points = np.zeros((120, 120, 3), np.float32)
        return RegionRenderArrays(mask, None, points, np.zeros((120, 120), np.int32), roi)

    shifted = np.roll(box, 4, axis=1)
    scores = {}
    for name, config in (("plain", plain), ("denoised", denoised)):
        ious = []
        for seed in range(3):
            noise = np.random.default_rng(seed).normal(0, 60, clean.shape)
            image = np.clip(clean + noise, 0, 255).astype(np.float32)
            cue = RegionCue(config)
            cue.learn(0, image, render(box))
            cue.step(0, image, render(shifted))
            inside = cue.segmentation(0)[0] > 0
            ious.append((inside & box).sum() / (inside | box).sum())
        scores[name] = float(np.mean(ious))
    # measured: 0.90 without, 0.95-0.96 with the smoothing (noise of 58 grey values: 1.45 px)
    assert scores["denoised"] > scores["plain"] + 0.03


def test_denoised_features_of_a_region_are_those_of_a_larger_region(rng):
    # the cache's margin covers the largest smoothing (here every region saturates it)
    image = rng.uniform(0, 255, (90, 100, 3)).astype(np.float32)
    config = RegionConfig(texture_sigma=1.5, denoise_per_grey_level=1.0, max_denoise_sigma=2.0)
    small, big = (30, 25, 70, 60), (10, 5, 95, 85)
    inner = image_features(image, small, config)
    outer = image_features(image, big, config)[20:55, 20:60]
    np.testing.assert_allclose(inner, outer, rtol=0, atol=1e-3)
    blurred = cv2.GaussianBlur(image, (0, 0), 2.0)
    plain = dataclasses.replace(config, denoise_per_grey_level=0.0)
    reference = image_features(blurred, small, plain)
    np.testing.assert_allclose(inner, reference, rtol=0, atol=1e-3)
    with pytest.raises(ConfigError, match="denoise_per_grey_level"):
        RegionConfig(denoise_per_grey_level=-0.1)


def test_a_known_noise_level_replaces_the_estimate(rng):
    # an image enlarged by interpolation hides its noise from the estimate; a known level is
    # used instead, for the pre-smoothing as for an image that shows it
    from cuetrack.cues.region import denoise_sigma

    noisy = np.clip(128 + rng.normal(0, 30, (60, 80)), 0, 255).astype(np.float32)
    enlarged = cv2.resize(noisy, None, fx=2.5, fy=2.5, interpolation=cv2.INTER_CUBIC)
    assert estimate_noise_level(enlarged) < 0.5 * estimate_noise_level(noisy)
    config = RegionConfig(denoise_per_grey_level=0.02, max_denoise_sigma=2.5)
    roi = (20, 20, 180, 130)
    assert denoise_sigma(enlarged, roi, config) < 0.6
    known = dataclasses.replace(config, noise_level=30.0)
    assert denoise_sigma(enlarged, roi, known) == pytest.approx(0.6)
    assert denoise_sigma(enlarged, roi, dataclasses.replace(known, noise_level=500.0)) == 2.5
    blurred = cv2.GaussianBlur(enlarged, (0, 0), 0.6)
    plain = dataclasses.replace(config, denoise_per_grey_level=0.0)
    np.testing.assert_allclose(
        image_features(enlarged, roi, known), image_features(blurred, roi, plain), rtol=0, atol=1e-3
    )
    for bad in (-1.0, float("nan"), "loud"):
        with pytest.raises(ConfigError, match="noise_level"):
            RegionConfig(noise_level=bad)


# --------------------------------------------------------------------------- contour lines


def _normal_shifts(correspondences):
    shift = correspondences.pixels - correspondences.info["source_pixels"]
    normals = correspondences.info["normals"]
    return np.einsum("ni,ni->n", shift, normals), normals


def test_lines_find_a_shifted_silhouette_along_their_normals(rng):
    """method="lines": a render 4 px right of the object moves the side lines' contour pixels
    4 px left (along their normals) and leaves the top and bottom where they are; at the true
    silhouette the lines stay put."""
    true = _square((80, 80), 35)
    image = _textured_scene(rng, true)
    roi = (10, 10, 150, 150)
    config = RegionConfig(method="lines")
    cue = RegionCue(config)
    assert cue.learn(0, image, _render(true, roi))
    cue.new_frame()
    at_truth, diagnostics = cue.step(0, image, _render(true, roi))
    shift, _ = _normal_shifts(at_truth)
    assert len(at_truth) > 200 and np.median(np.abs(shift)) < 0.3
    assert diagnostics["agreement"] > 0.97
    assert set(diagnostics["timings"]) == {"features", "densities", "matching"}
    json.dumps(diagnostics)
    moved, diagnostics = cue.step(0, image, dataclasses.replace(_render(np.roll(true, 4, axis=1), roi), sdf=None))
    shift, normals = _normal_shifts(moved)
    sides, ends = np.abs(normals[:, 0]) > 0.9, np.abs(normals[:, 1]) > 0.9
    displacement = moved.pixels - moved.info["source_pixels"]
    assert sides.sum() > 50 and ends.sum() > 50
    assert abs(np.median(displacement[sides, 0]) + 4.0) < 0.5
    assert np.median(np.abs(shift[ends])) < 0.5
    assert diagnostics["agreement"] < 0.97
    # every line carries its silhouette pixel's model point
    source = moved.info["source_pixels"]
    assert np.allclose(moved.points_model[:, :2], source)
    # no line starts where an occluder hides the contour
    render = _render(np.roll(true, 4, axis=1), roi)
    hidden = np.zeros(render.mask.shape, bool)
    hidden[:, :70] = True  # full-image x < 80
    visible, _ = cue.step(0, image, render, hidden)
    assert 0 < len(visible) < len(moved) and visible.info["source_pixels"][:, 0].min() >= 80


def test_lines_shrink_to_nothing_where_the_image_has_no_contour(rng):
    """Object and background alike: the lines' posteriors are flat and the correspondences
    hold the silhouette (Section V's ambiguity behaviour)."""
    true = _disc((80, 80), 40)
    image = np.clip(120 + rng.normal(0, 10, (SIZE, SIZE, 3)), 0, 255).astype(np.float32)
    cue = RegionCue(RegionConfig(method="lines"))
    cue.learn(0, image, _render(true, (10, 10, 150, 150)))
    correspondences, _ = cue.step(0, image, _render(np.roll(true, 5, axis=0), (10, 10, 150, 150)))
    assert np.median(correspondences.info["lengths"]) < 1.0
    assert np.median(correspondences.info["variances"]) > 20


def test_lines_keep_the_frames_densities_and_learn_the_last_silhouette_for_the_next(rng):
    true = _square((80, 80), 35)
    image = _textured_scene(rng, true)
    config = RegionConfig(method="lines", lines_count=64, lines_density_margin_px=0)
    cue = RegionCue(config)
    first, diagnostics = cue.step(0, image, _render(np.roll(true, 2, axis=0), (10, 10, 150, 150)))
    assert not diagnostics["previous_frame_densities"]  # none yet: the render's silhouette
    assert 60 <= len(first) <= 64
    stored = cue._densities[0]
    _, diagnostics = cue.step(0, image, _render(true, (12, 10, 150, 148)))
    assert cue._densities[0] is stored  # rounds of one frame read the same densities
    cue.new_frame()  # ... and the next frame those of the last round's silhouette
    learnt = cue.densities(0)
    assert learnt is not stored
    expected = estimate_densities(
        image_features(image, (12, 10, 150, 148), config),
        np.where(_render(true, (12, 10, 150, 148)).mask, 1.0, -1.0).astype(np.float32),
        config,
        (12, 10, 150, 148),
    )
    assert np.allclose(learnt.mean_inside, expected.mean_inside, atol=1e-3)
    _, diagnostics = cue.step(0, image, _render(true, (12, 10, 150, 148)))
    assert diagnostics["previous_frame_densities"]
    with pytest.raises(ConfigError, match="method"):
        RegionConfig(method="snake")
    with pytest.raises(ConfigError, match="lines_half_length_px"):
        RegionConfig(method="lines", lines_half_length_px=0)


def test_lines_learn_the_next_frames_densities_away_from_the_contour():
    """A silhouette 2 px too large (a pose a little off) puts background pixels into the
    object's statistics; leaving out a band of 3 px around the contour keeps them out."""
    true = _disc((80, 80), 40)
    image = np.where(true[..., None], [200.0, 60.0, 60.0], [40.0, 60.0, 200.0]).astype(np.float32)
    grown = _disc((80, 80), 42)
    means = {}
    for margin in (0.0, 3.0):
        config = RegionConfig(method="lines", lines_density_margin_px=margin, texture=False)
        cue = RegionCue(config)
        cue.step(0, image, _render(grown, (10, 10, 150, 150)))
        cue.new_frame()
        densities = cue.densities(0)
        # the object's red channel at the rim (grid cell next to the contour, at the right)
        gx = int(round((118 - densities.grid_origin[0]) / densities.grid_spacing))
        gy = int(round((80 - densities.grid_origin[1]) / densities.grid_spacing))
        means[margin] = float(densities.mean_inside[gy, gx, 0])
    assert means[3.0] > 195 and means[0.0] < means[3.0] - 10
    with pytest.raises(ConfigError, match="lines_density_margin_px"):
        RegionConfig(lines_density_margin_px=-1)
