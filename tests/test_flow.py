"""Tests of the optical-flow cue (Section III-A/B, Eqs. 6-8).

Synthetic pairs: a smooth random texture (Gaussian-filtered noise, contrast ~60 grey values)
moved by a known field; image1 is sampled exactly with cubic splines at the inverse motion.
"""

from dataclasses import replace

import cv2
import numpy as np
import pytest
from scipy import ndimage
from scipy.ndimage import map_coordinates

from cuetrack.correspondences import Correspondences
from cuetrack.cues.flow import (
    FlowConfig,
    FlowResult,
    compute_flow,
    flow_correspondences,
    reference_flow,
    to_grey,
    translation_search,
)
from cuetrack.errors import ConfigError, InputError, ShapeError

SIZE = 112
CONFIGS = {"quadratic": FlowConfig(), "robust": FlowConfig(robust_smoothness=True)}


def smooth_texture(rng, shape, sigma=2.0, contrast=60.0):
    noise = rng.standard_normal(shape).astype(np.float32)
    texture = cv2.GaussianBlur(noise, (0, 0), sigma)
    return (texture / texture.std() * contrast + 128.0).astype(np.float64)


def multiscale_texture(rng, shape, contrast=60.0):
    """Blurred noise at scales 2, 4, 8, 16 px (natural images have structure at every scale)."""
    texture = np.zeros(shape, np.float32)
    for sigma in (2.0, 4.0, 8.0, 16.0):
        layer = cv2.GaussianBlur(rng.standard_normal(shape).astype(np.float32), (0, 0), sigma)
        texture += layer / layer.std()
    return (texture / texture.std() * contrast + 128.0).astype(np.float64)


def moved(texture, backward):
    """image1(y) = texture(backward(y))."""
    ys, xs = np.mgrid[0 : texture.shape[0], 0 : texture.shape[1]].astype(np.float64)
    source_x, source_y = backward(xs, ys)
    return map_coordinates(texture, [source_y, source_x], order=3, mode="mirror")


def disc(radius, centre=(SIZE / 2, SIZE / 2), size=SIZE):
    ys, xs = np.mgrid[0:size, 0:size]
    return (xs - centre[0]) ** 2 + (ys - centre[1]) ** 2 < radius**2


def roi_error(result: FlowResult, flow_true):
    x0, y0, x1, y1 = result.roi
    return np.linalg.norm(result.flow - flow_true[y0:y1, x0:x1], axis=-1)


@pytest.fixture
def translation_pair(rng):
    texture = smooth_texture(rng, (SIZE, SIZE))
    shift = np.array([1.3, -0.7])
    image1 = moved(texture, lambda x, y: (x - shift[0], y - shift[1]))
    flow_true = np.broadcast_to(shift, (SIZE, SIZE, 2))
    return texture, image1, flow_true


@pytest.mark.parametrize("setting", ["quadratic", "robust"])
def test_subpixel_translation(translation_pair, setting):
    image0, image1, flow_true = translation_pair
    mask = disc(40)
    result = compute_flow(image0, image1, mask=mask, config=CONFIGS[setting])
    error = roi_error(result, flow_true)[result.mask]
    # Exact motion of a smooth texture: only interpolation error remains (measured ~0.01 px).
    assert error.mean() < 0.05
    assert np.percentile(error, 95) < 0.1
    assert result.mask.sum() == mask.sum()


def test_finest_level_without_warps_interpolates_the_coarser_flow(translation_pair):
    # finest_level_warps=0: the finest level only interpolates level 1's flow; the sub-pixel
    # translation is still found, less precisely than with warps at the finest level
    image0, image1, flow_true = translation_pair
    mask = disc(40)
    errors = {}
    for warps in (0, 2):
        config = replace(CONFIGS["quadratic"], finest_level_warps=warps)
        result = compute_flow(image0, image1, mask=mask, config=config)
        assert result.num_levels > 1
        errors[warps] = roi_error(result, flow_true)[result.mask].mean()
    assert errors[2] < 0.05 and errors[2] < errors[0] < 0.1  # measured 0.015 and 0.057 px
    with pytest.raises(ConfigError, match="finest_level_warps"):
        FlowConfig(finest_level_warps=-1)


@pytest.mark.parametrize("setting,tolerance", [("quadratic", 0.12), ("robust", 0.15)])
def test_rotation(rng, setting, tolerance):
    texture = smooth_texture(rng, (SIZE, SIZE))
    angle = np.deg2rad(5.0)
    centre = SIZE / 2
    cos, sin = np.cos(angle), np.sin(angle)
    image1 = moved(
        texture,
        lambda x, y: (
            centre + cos * (x - centre) + sin * (y - centre),
            centre - sin * (x - centre) + cos * (y - centre),
        ),
    )
    ys, xs = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    flow_true = np.stack(
        [
            cos * (xs - centre) - sin * (ys - centre) + centre - xs,
            sin * (xs - centre) + cos * (ys - centre) + centre - ys,
        ],
        axis=-1,
    )
    mask = disc(50)
    assert np.linalg.norm(flow_true[mask], axis=-1).max() > 4.0
    result = compute_flow(texture, image1, mask=mask, config=CONFIGS[setting])
    error = roi_error(result, flow_true)[result.mask]
    # Gradient constancy (γ = 5) is not rotation invariant: ∇I rotates by 5°, which biases
    # the flow by a few hundredths of a pixel (measured 0.05 quadratic, 0.09 robust).
    assert error.mean() < tolerance


def patch_pair(rng):
    """Texture moving (2, 1); a 24 px patch of another texture moving (-2, -1.5) pasted on top."""
    background = smooth_texture(rng, (SIZE, SIZE))
    patch_texture = smooth_texture(rng, (SIZE, SIZE), sigma=1.5)
    motion = np.array([2.0, 1.0])
    patch_motion = np.array([-2.0, -1.5])
    image0 = background.copy()
    image1 = moved(background, lambda x, y: (x - motion[0], y - motion[1]))
    ys, xs = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    x0, y0, side = 44, 44, 24
    patch0 = (xs >= x0) & (xs < x0 + side) & (ys >= y0) & (ys < y0 + side)
    patch1 = (xs >= x0 + patch_motion[0]) & (xs < x0 + side + patch_motion[0])
    patch1 &= (ys >= y0 + patch_motion[1]) & (ys < y0 + side + patch_motion[1])
    image0[patch0] = patch_texture[patch0]
    image1[patch1] = moved(patch_texture, lambda x, y: (x - patch_motion[0], y - patch_motion[1]))[
        patch1
    ]
    # Pixels whose data is corrupted by the patch: occupied at t, or landing on it at t+1.
    lands = (xs + motion[0] >= x0 + patch_motion[0]) & (
        xs + motion[0] < x0 + side + patch_motion[0]
    )
    lands &= (ys + motion[1] >= y0 + patch_motion[1]) & (
        ys + motion[1] < y0 + side + patch_motion[1]
    )
    occluded = patch0 | lands
    core = (xs >= x0 + 6) & (xs < x0 + side - 6) & (ys >= y0 + 6) & (ys < y0 + side - 6)
    return image0, image1, motion, patch_motion, occluded, core


@pytest.mark.parametrize("setting", ["quadratic", "robust"])
def test_zero_weight_fills_in_surrounding_motion(rng, setting):
    image0, image1, motion, patch_motion, occluded, core = patch_pair(rng)
    mask = disc(48)
    weights = np.where(occluded, 0.0, 1.0)
    result = compute_flow(image0, image1, mask=mask, weights=weights, config=CONFIGS[setting])
    _x0, _y0, _x1, _y1 = result.roi
    flow = result.full_flow()
    # r = 0: only smoothness acts there, the flow is the fill-in of the surrounding motion.
    assert np.linalg.norm(flow[core] - motion, axis=-1).mean() < 0.2
    assert np.linalg.norm(flow[mask & ~occluded] - motion, axis=-1).mean() < 0.1
    # r = 1: the flow follows the patch's own motion.
    follow = compute_flow(image0, image1, mask=mask, config=FlowConfig(robust_smoothness=True))
    assert np.linalg.norm(follow.full_flow()[core] - patch_motion, axis=-1).mean() < 0.3


def test_confidence_low_where_flow_is_wrong(rng):
    image0, image1, motion, _patch_motion, occluded, core = patch_pair(rng)
    mask = disc(48)
    # r = 0 on the patch: the filled-in flow contradicts the image data there.
    result = compute_flow(image0, image1, mask=mask, weights=np.where(occluded, 0.0, 1.0))
    confidence = result.full_confidence()
    assert np.median(confidence[core]) < 0.3 * np.median(confidence[mask & ~occluded])
    # r = 1 with the patch unknown (an undetected occluder): the flow is wrong around the
    # patch border, and so is the confidence low there.
    unknown = compute_flow(image0, image1, mask=mask, config=FlowConfig(robust_smoothness=True))
    error = np.linalg.norm(unknown.full_flow(fill=0.0) - motion, axis=-1)
    confidence = unknown.full_confidence()
    wrong = mask & (error > 1.0) & ~core
    right = mask & (error < 0.1)
    assert wrong.sum() > 50
    assert np.median(confidence[wrong]) < 0.5 * np.median(confidence[right])


def test_confidence_is_eq8_of_energy(translation_pair):
    image0, image1, _ = translation_pair
    for config in CONFIGS.values():
        # the pixel's own energy, no boundary factor: Eq. (8) times the texture factor
        config = replace(config, energy_window_sigma=0.0, boundary_confidence_px=0.0)
        result = compute_flow(image0, image1, mask=disc(40), config=config)
        inside = result.mask
        energy = result.energy_density[inside]
        assert np.all(np.isfinite(energy)) and np.all(energy > 0)
        np.testing.assert_allclose(
            result.confidence[inside],
            config.confidence_scale / (1.0 + energy) * result.texture_weight[inside],
        )
        assert np.all(np.isnan(result.energy_density[~inside]))
        assert np.all(result.confidence[~inside] == 0.0)
    assert (
        CONFIGS["quadratic"].confidence_scale == 12.0 and CONFIGS["robust"].confidence_scale == 3.0
    )
    assert (
        CONFIGS["quadratic"].smoothness_weight == 800.0
        and CONFIGS["robust"].smoothness_weight == 50.0
    )


def test_confidence_uses_local_energy_and_boundary_distance(translation_pair):
    image0, image1, _ = translation_pair
    config = FlowConfig()
    assert config.energy_window_sigma == 4.0 and config.boundary_confidence_px == 6.0
    result = compute_flow(image0, image1, mask=disc(40), config=config)
    inside = result.mask
    energy = np.where(inside, result.energy_density, 0.0)
    # Gaussian window average over the mask pixels only (normalised convolution)
    window = {"sigma": 4.0, "mode": "constant", "truncate": 3.0}
    with np.errstate(invalid="ignore", divide="ignore"):
        local = ndimage.gaussian_filter(energy, **window) / ndimage.gaussian_filter(
            inside * 1.0, **window
        )
    distance = ndimage.distance_transform_edt(inside)
    expected = 12.0 / (1.0 + local) * result.texture_weight * distance / (distance + 6.0)
    # OpenCV's 3x3 chamfer distance is within a few percent of the Euclidean one
    np.testing.assert_allclose(result.confidence[inside], expected[inside], rtol=0.06)
    assert np.all(result.confidence[~inside] == 0.0)
    # next to the edge the flow mixes the object's and the surroundings' motion: weight cut
    edge = inside & (distance <= 1.5)
    deep = inside & (distance > 15)
    assert np.median(result.confidence[edge]) < 0.3 * np.median(result.confidence[deep])
    with pytest.raises(ConfigError):
        FlowConfig(energy_window_sigma=-1.0)
    with pytest.raises(ConfigError):
        FlowConfig(boundary_confidence_px=float("nan"))


def test_texture_factor_discounts_flat_regions(rng):
    # left half textured, right half a smooth ramp (no structure in two directions): the flow
    # there is the smoothness fill-in, and its weight drops to ~0; off, Eq. (8) alone.
    texture = smooth_texture(rng, (SIZE, SIZE))
    ramp = 100.0 + 0.3 * np.arange(SIZE)[None, :] + np.zeros((SIZE, 1))
    image = np.where(np.arange(SIZE)[None, :] < SIZE // 2, texture, ramp)
    image1 = moved(image, lambda x, y: (x - 1.5, y))
    mask = np.ones((SIZE, SIZE), bool)
    result = compute_flow(image, image1, mask=mask)
    tau = result.texture_weight
    assert np.median(tau[:, 10 : SIZE // 2 - 10]) > 0.5
    assert np.max(tau[:, SIZE // 2 + 10 : SIZE - 10]) < 0.02
    off = compute_flow(
        image,
        image1,
        mask=mask,
        config=FlowConfig(
            texture_weight_scale=0.0, energy_window_sigma=0.0, boundary_confidence_px=0.0
        ),
    )
    assert off.texture_weight is None
    np.testing.assert_allclose(off.confidence, 12.0 / (1.0 + off.energy_density))
    with pytest.raises(ConfigError):
        FlowConfig(texture_weight_scale=-1.0)
    with pytest.raises(ConfigError):
        FlowConfig(texture_weight_sigma=0.0)


def test_out_of_frame_motion_gets_zero_confidence(rng):
    texture = smooth_texture(rng, (SIZE, SIZE))
    image1 = moved(texture, lambda x, y: (x - 6.0, y))
    mask = np.zeros((SIZE, SIZE), bool)
    mask[20:90, 40:SIZE] = True
    result = compute_flow(texture, image1, mask=mask)
    x0, _y0, _x1, _y1 = result.roi
    leaving = result.mask.copy()
    leaving[:, : SIZE - 5 - x0] = False  # x + 6 > SIZE - 1 + 0.x: lands outside the frame
    assert leaving.any()
    assert np.all(result.confidence[leaving] == 0.0)
    assert np.all(np.isinf(result.energy_density[leaving]))
    # The rest is still measured, the flow at the leaving pixels filled in by smoothness.
    error = np.linalg.norm(result.flow - [6.0, 0.0], axis=-1)
    assert error[result.mask & ~leaving].mean() < 0.05
    assert error[leaving].mean() < 0.2


def test_initial_flow_enables_large_motion_without_pyramid(rng):
    texture = smooth_texture(rng, (SIZE, SIZE), sigma=2.5)
    shift = np.array([9.0, -7.0])
    image1 = moved(texture, lambda x, y: (x - shift[0], y - shift[1]))
    mask = disc(30)
    config = FlowConfig(max_levels=1, num_warps=5)
    without = compute_flow(texture, image1, mask=mask, config=config)
    guess = np.broadcast_to(shift + [0.8, -0.6], (SIZE, SIZE, 2))
    with_guess = compute_flow(texture, image1, mask=mask, config=config, initial_flow=guess)
    assert np.linalg.norm(without.flow[without.mask] - shift, axis=-1).mean() > 2.0
    assert np.linalg.norm(with_guess.flow[with_guess.mask] - shift, axis=-1).mean() < 0.05
    # ROI-sized initial flow is accepted too.
    x0, y0, x1, y1 = with_guess.roi
    roi_guess = compute_flow(
        texture, image1, mask=mask, config=config, initial_flow=guess[y0:y1, x0:x1]
    )
    np.testing.assert_allclose(roi_guess.flow, with_guess.flow)


def test_smoothness_about_the_initial_flow_keeps_its_rotation(rng):
    """Weak texture, rotation + zoom: smoothing the flow itself shrinks its gradient (the
    rotation) toward a translation; smoothing its difference to the start keeps it."""
    texture = smooth_texture(rng, (SIZE, SIZE), sigma=6.0, contrast=10.0)
    centre = SIZE / 2
    angle, zoom = np.deg2rad(6.0), 1.06
    forward = zoom * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    inverse = np.linalg.inv(forward)
    image1 = moved(
        texture,
        lambda x, y: (
            centre + inverse[0, 0] * (x - centre) + inverse[0, 1] * (y - centre),
            centre + inverse[1, 0] * (x - centre) + inverse[1, 1] * (y - centre),
        ),
    )
    ys, xs = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64) - centre
    flow_true = np.stack(
        [forward[0, 0] * xs + forward[0, 1] * ys - xs, forward[1, 0] * xs + forward[1, 1] * ys - ys], axis=-1
    )
    mask = disc(40)

    def gradient_ratio(result):
        x0, y0, x1, y1 = result.roi
        truth, estimate = flow_true[y0:y1, x0:x1][result.mask], result.flow[result.mask]
        truth, estimate = truth - truth.mean(0), estimate - estimate.mean(0)
        return float((estimate * truth).sum() / (truth * truth).sum())

    constant = np.broadcast_to(flow_true[mask].mean(0), flow_true.shape)
    results = {}
    for about_start in (False, True):
        config = FlowConfig(smoothness_weight=200.0, max_levels=1, smooth_about_initial=about_start)
        lagging = compute_flow(texture, image1, mask=mask, config=config, initial_flow=0.8 * flow_true)
        results[about_start] = (lagging, compute_flow(texture, image1, mask=mask, config=config, initial_flow=constant))
    plain, about = results[False][0], results[True][0]
    # measured: 0.54 and 0.98; mean endpoint errors 1.48 and 0.08 px
    assert gradient_ratio(plain) < 0.7 and gradient_ratio(about) > 0.95
    assert roi_error(about, flow_true)[about.mask].mean() < 0.15
    # a constant start has no gradient: both smoothness terms are the same (robust one too)
    np.testing.assert_allclose(results[True][1].flow, results[False][1].flow, atol=1e-9)
    robust = [
        compute_flow(texture, image1, mask=mask, initial_flow=constant, config=FlowConfig(
            robust_smoothness=True, max_levels=1, smooth_about_initial=about_start))
        for about_start in (False, True)
    ]
    np.testing.assert_allclose(robust[1].flow, robust[0].flow, atol=1e-9)
    # in the robust setting too, smoothing about a lagging start keeps more of the rotation
    robust = [
        compute_flow(texture, image1, mask=mask, initial_flow=0.8 * flow_true, config=FlowConfig(
            robust_smoothness=True, max_levels=1, smooth_about_initial=about_start))
        for about_start in (False, True)
    ]
    assert gradient_ratio(robust[1]) > gradient_ratio(robust[0]) + 0.2  # measured 0.50 and 0.80


def test_fading_the_data_term_at_the_mask_edge_keeps_a_static_background_out(rng):
    """A thin, weakly textured object slides over a static, strongly textured background.
    frame t's pixels at the mask's edge mix the two (anti-aliased coverage, pre-smoothing,
    the gradient's stencil), so the data term there pulls the flow toward zero; with
    ``boundary_data_px`` the data term fades out over the outer pixels and the interior's
    motion reaches the edge."""
    height, width = 96, 160
    background = multiscale_texture(rng, (height, width), contrast=60.0)
    texture = smooth_texture(rng, (height, width), sigma=4.0, contrast=12.0) + 60.0
    shift = np.array([3.0, 1.5])

    def coverage(cx, cy, s=4):
        ys, xs = np.mgrid[0 : height * s, 0 : width * s].astype(np.float64)
        xs, ys = (xs + 0.5) / s - 0.5, (ys + 0.5) / s - 0.5
        inside = ((xs - cx) / 60.0) ** 2 + ((ys - cy) / 9.0) ** 2 < 1
        return inside.reshape(height, s, width, s).mean(axis=(1, 3))

    a0, a1 = coverage(78, 46), coverage(78 + shift[0], 46 + shift[1])
    image0 = background * (1 - a0) + texture * a0
    image1 = background * (1 - a1) + moved(texture, lambda x, y: (x - shift[0], y - shift[1])) * a1
    mask = a0 >= 0.5
    errors = {}
    for width_px in (0.0, 4.0):
        config = FlowConfig(smoothness_weight=200.0, boundary_data_px=width_px)
        result = compute_flow(image0, image1, mask=mask, config=config)
        errors[width_px] = np.linalg.norm(result.flow[result.mask] - shift, axis=1).mean()
    # measured: mean endpoint error 0.20 px plainly, 0.06 px with the fade
    assert errors[0.0] > 0.15 and errors[4.0] < 0.1 and errors[4.0] < 0.4 * errors[0.0]
    # regions thinner than the fade keep the data term at their middle: a strip two pixels
    # thick, all edge, keeps all of it
    textured = smooth_texture(rng, (height, width))
    image1 = moved(textured, lambda x, y: (x - 1.0, y))
    for rows in (2, 3):
        strip = np.zeros((height, width), bool)
        strip[44 : 44 + rows, 20:140] = True
        thin = compute_flow(textured, image1, mask=strip, config=FlowConfig(boundary_data_px=4.0))
        assert np.abs(thin.flow[thin.mask] - [1.0, 0.0]).mean() < 0.1


def test_pyramid_recovers_large_motion(rng):
    frame = 160
    texture = multiscale_texture(rng, (frame, frame))
    shift = np.array([14.0, -11.0])
    image1 = moved(texture, lambda x, y: (x - shift[0], y - shift[1]))
    mask = disc(40, centre=(80, 80), size=frame)
    result = compute_flow(texture, image1, mask=mask)
    assert result.num_levels >= 3
    assert np.linalg.norm(result.flow[result.mask] - shift, axis=-1).mean() < 0.05


def test_large_region_is_solved_on_shrunk_frames_and_interpolated_back(rng):
    # max_mask_pixels: an object region over the cap is solved at about half resolution; its
    # fields come back on the full-resolution region, the flow scaled up
    frame = 260
    texture = multiscale_texture(rng, (frame, frame))
    angle, centre, shift = np.radians(2.0), np.array([130.0, 130.0]), np.array([3.2, -2.1])
    cos, sin = np.cos(angle), np.sin(angle)

    def backward(x, y):  # inverse of: rotate about the centre, then shift
        dx, dy = x - shift[0] - centre[0], y - shift[1] - centre[1]
        return cos * dx + sin * dy + centre[0], -sin * dx + cos * dy + centre[1]

    image1 = moved(texture, backward)
    ys, xs = np.mgrid[0:frame, 0:frame].astype(np.float64)
    flow_true = np.stack([
        cos * (xs - centre[0]) - sin * (ys - centre[1]) + centre[0] + shift[0] - xs,
        sin * (xs - centre[0]) + cos * (ys - centre[1]) + centre[1] + shift[1] - ys,
    ], axis=-1)
    mask = disc(105, centre=(130, 130), size=frame)
    full = compute_flow(texture, image1, mask=mask)
    cap = 8_600  # the disc has 34 609 pixels
    shrunk = compute_flow(texture, image1, mask=mask, config=FlowConfig(max_mask_pixels=cap))
    assert shrunk.roi == full.roi and shrunk.flow.shape == full.flow.shape
    np.testing.assert_array_equal(shrunk.mask, full.mask)
    assert shrunk.num_levels < full.num_levels  # the pyramid of a smaller region
    error_full = roi_error(full, flow_true)[full.mask].mean()
    error_shrunk = roi_error(shrunk, flow_true)[shrunk.mask].mean()
    assert error_full < 0.05 and error_shrunk < 0.15  # measured 0.023 and 0.050 px
    assert not np.allclose(shrunk.flow, full.flow, atol=1e-3)
    assert np.all(shrunk.confidence[~shrunk.mask] == 0) and shrunk.confidence[shrunk.mask].mean() > 0.1
    assert np.all(np.isnan(shrunk.energy_density[~shrunk.mask]))
    # an initial flow (ROI-sized) enters the shrunk solve scaled down
    x0, y0, x1, y1 = full.roi
    guess = flow_true[y0:y1, x0:x1] + [0.6, -0.4]
    single = FlowConfig(max_mask_pixels=cap, max_levels=1, num_warps=4)
    guided = compute_flow(texture, image1, mask=mask, config=single, initial_flow=guess)
    assert roi_error(guided, flow_true)[guided.mask].mean() < 0.15
    # a region under the cap is solved as without it
    small = compute_flow(texture, image1, mask=mask, config=FlowConfig(max_mask_pixels=10**6))
    np.testing.assert_array_equal(small.flow, full.flow)
    with pytest.raises(ConfigError, match="max_mask_pixels"):
        FlowConfig(max_mask_pixels=-1)


def test_result_is_roi_sized_and_maps_to_frame(translation_pair):
    image0, image1, _flow_true = translation_pair
    mask = disc(20, centre=(70, 50))
    result = compute_flow(image0, image1, mask=mask)
    x0, y0, x1, y1 = result.roi
    rows, cols = np.nonzero(mask)
    assert (x0, y0, x1, y1) == (cols.min() - 4, rows.min() - 4, cols.max() + 5, rows.max() + 5)
    assert result.flow.shape == (y1 - y0, x1 - x0, 2)
    assert (
        result.energy_density.shape
        == result.confidence.shape
        == result.mask.shape
        == (y1 - y0, x1 - x0)
    )
    full = result.full_flow()
    assert full.shape == (SIZE, SIZE, 2)
    np.testing.assert_array_equal(np.isfinite(full[..., 0]), mask)
    assert set(result.timings) == {"preprocess", "solve", "energy", "total"}
    # An explicit ROI without a mask integrates over the whole ROI.
    boxed = compute_flow(image0, image1, roi=(30, 30, 80, 80))
    assert boxed.mask.all() and boxed.flow.shape == (50, 50, 2)
    assert np.linalg.norm(boxed.flow - [1.3, -0.7], axis=-1).mean() < 0.05


def test_colour_and_uint8_input(translation_pair):
    image0, image1, _ = translation_pair
    grey0 = np.clip(np.round(image0), 0, 255).astype(np.uint8)
    grey1 = np.clip(np.round(image1), 0, 255).astype(np.uint8)
    colour0 = np.repeat(grey0[..., None], 3, axis=2)
    colour1 = np.repeat(grey1[..., None], 3, axis=2)
    mask = disc(30)
    a = compute_flow(grey0, grey1, mask=mask)
    b = compute_flow(colour0, colour1, mask=mask)
    # Same grey values up to float rounding; the L1 data term (ε = 0.001) amplifies that a little.
    np.testing.assert_allclose(a.flow, b.flow, atol=0.03)
    assert np.linalg.norm(a.flow[a.mask] - [1.3, -0.7], axis=-1).mean() < 0.08
    np.testing.assert_allclose(to_grey(colour0), grey0.astype(np.float32), atol=1e-3)
    rgb = np.zeros((2, 2, 3), np.uint8)
    rgb[0, 0] = (255, 0, 0)
    rgb[0, 1] = (0, 255, 0)
    rgb[1, 0] = (0, 0, 255)
    np.testing.assert_allclose(
        to_grey(rgb), [[0.299 * 255, 0.587 * 255], [0.114 * 255, 0.0]], rtol=1e-5
    )


def test_flow_correspondences_translation(translation_pair, rng):
    image0, image1, _ = translation_pair
    mask = disc(40)
    result = compute_flow(image0, image1, mask=mask)
    count = 60
    angles = rng.uniform(0, 2 * np.pi, count)
    radii = rng.uniform(0, 35, count)
    pixels = np.stack(
        [SIZE / 2 + radii * np.cos(angles), SIZE / 2 + radii * np.sin(angles)], axis=1
    )
    pixels[:5] = [
        [2.0, 2.0],
        [SIZE - 3.0, 5.0],
        [-10.0, 40.0],
        [5.0, SIZE + 20.0],
        [8.0, 56.0],
    ]  # off the mask
    visible = np.ones(count, bool)
    visible[5:10] = False
    occluded = np.zeros(count, bool)
    occluded[10:15] = True
    points = rng.normal(size=(count, 3))
    segments = np.arange(count) % 3
    corr = flow_correspondences(
        result, pixels, visible, points, segments, camera_index=2, occluded=occluded
    )
    assert isinstance(corr, Correspondences)
    assert corr.cue == "flow" and corr.camera_index == 2
    kept = corr.info["vertex_index"]
    np.testing.assert_array_equal(kept, np.arange(15, count))
    np.testing.assert_allclose(corr.pixels, pixels[kept] + [1.3, -0.7], atol=0.05)
    np.testing.assert_array_equal(corr.points_model, points[kept])
    np.testing.assert_array_equal(corr.segment_ids, segments[kept])
    x0, y0, _, _ = result.roi
    rows = np.round(pixels[kept, 1]).astype(int) - y0
    cols = np.round(pixels[kept, 0]).astype(int) - x0
    np.testing.assert_allclose(corr.weights, result.confidence[rows, cols])
    assert np.all(corr.weights > 0)
    # Without `occluded`, those vertices come back.
    assert len(flow_correspondences(result, pixels, visible, points, 0, 0)) == count - 10


def test_reference_flows(translation_pair):
    image0, image1, _flow_true = translation_pair
    roi = (20, 20, 92, 92)
    for method in ("dis_ultrafast", "dis_medium", "dis_variational"):
        flow = reference_flow(image0, image1, method=method, roi=roi)
        assert flow.shape == (72, 72, 2)
        assert np.linalg.norm(flow - [1.3, -0.7], axis=-1).mean() < 0.5
    with pytest.raises(ConfigError, match="method"):
        reference_flow(image0, image1, method="farneback")


def test_config_validation():
    with pytest.raises(ConfigError, match="smoothness_weight"):
        FlowConfig(smoothness_weight=-1.0)
    with pytest.raises(ConfigError, match="scale_factor"):
        FlowConfig(scale_factor=1.0)
    with pytest.raises(ConfigError, match="sor_omega"):
        FlowConfig(sor_omega=2.0)
    with pytest.raises(ConfigError, match="num_sor"):
        FlowConfig(num_sor=0)
    with pytest.raises(ConfigError, match="interpolation"):
        FlowConfig(interpolation="nearest")
    with pytest.raises(ConfigError, match="gradient_weight"):
        FlowConfig(gradient_weight=float("nan"))
    with pytest.raises(ConfigError, match="presmoothing_sigma"):
        FlowConfig(presmoothing_sigma=-0.5)
    with pytest.raises(ConfigError, match="boundary_data_px"):
        FlowConfig(boundary_data_px=-1.0)
    with pytest.raises(ConfigError, match="a bool for `smooth_about_initial`"):
        FlowConfig(smooth_about_initial="yes")
    with pytest.raises(TypeError):
        FlowConfig(5.0)  # keyword-only
    assert FlowConfig(robust_smoothness=True, smoothness_weight=20.0).smoothness_weight == 20.0


def test_input_validation(translation_pair):
    image0, image1, _ = translation_pair
    mask = disc(30)
    with pytest.raises(ShapeError, match="image1"):
        compute_flow(image0, image1[:-1], mask=mask)
    with pytest.raises(ShapeError, match="mask"):
        compute_flow(image0, image1, mask=mask[:-1])
    with pytest.raises(InputError, match="mask"):
        compute_flow(image0, image1, mask=np.zeros_like(mask))
    with pytest.raises(InputError, match="weights"):
        compute_flow(image0, image1, mask=mask, weights=np.full(mask.shape, 1.5))
    with pytest.raises(InputError, match="roi"):
        compute_flow(image0, image1, roi=(10, 10, 5, 20))
    with pytest.raises(ShapeError, match="initial_flow"):
        compute_flow(image0, image1, mask=mask, initial_flow=np.zeros((5, 5, 2)))
    with pytest.raises(ShapeError, match="image0"):
        compute_flow(np.zeros((4, 4, 2, 2)), np.zeros((4, 4, 2, 2)))
    result = compute_flow(image0, image1, mask=mask)
    with pytest.raises(ShapeError, match="visible"):
        flow_correspondences(result, np.zeros((4, 2)), np.ones(3, bool), np.zeros((4, 3)), 0, 0)
    with pytest.raises(ShapeError, match="points_model"):
        flow_correspondences(result, np.zeros((4, 2)), np.ones(4, bool), np.zeros((3, 3)), 0, 0)


def test_smoothness_does_not_couple_across_mask_gaps(rng):
    """Two mask parts 4 px apart moving differently: each keeps its own motion (Ω1-restricted)."""
    texture = smooth_texture(rng, (SIZE, SIZE))
    left_motion, right_motion = np.array([1.0, 0.0]), np.array([-1.0, 0.5])
    left = moved(texture, lambda x, y: (x - left_motion[0], y - left_motion[1]))
    right = moved(texture, lambda x, y: (x - right_motion[0], y - right_motion[1]))
    ys, xs = np.mgrid[0:SIZE, 0:SIZE]
    image1 = np.where(xs < 52, left, right)
    rows = (ys >= 12) & (ys < 100)
    left_mask = rows & (xs >= 8) & (xs < 50)
    right_mask = rows & (xs >= 54) & (xs < 104)
    flow_true = np.where((xs < 52)[..., None], left_motion, right_motion)
    result = compute_flow(texture, image1, mask=left_mask | right_mask)
    error = np.linalg.norm(result.full_flow() - flow_true, axis=-1)
    near_gap = (xs >= 44) & (xs < 60)
    assert error[left_mask].mean() < 0.05 and error[right_mask].mean() < 0.05
    assert error[(left_mask | right_mask) & near_gap].mean() < 0.05
    # Integrating over the gap too (one region) smears the two motions into each other there.
    joined = compute_flow(texture, image1, mask=rows & (xs >= 8) & (xs < 104))
    joined_error = np.linalg.norm(joined.full_flow() - flow_true, axis=-1)
    assert joined_error[(left_mask | right_mask) & near_gap].mean() > 0.15


def _solve_one_warp(kernels, mask, warped, image0_x, image0_y):
    """One warp of ``kernels.solve_warp`` from zero flow on a small level (all pixels active)."""
    height, width = mask.shape
    flow_u, flow_v = np.zeros((height + 2, width + 2)), np.zeros((height + 2, width + 2))
    kernels.solve_warp(
        warped, image0_x, image0_y, np.zeros((height, width), np.float32),
        np.ones((height, width)), mask, np.zeros((height, width)), np.zeros((height, width)),
        flow_u, flow_v, 5.0, 50.0, 0.001, False, 2, 6, 1.95,
        np.empty((height, width, 9), np.float32), np.ones((height + 2, width + 2)),
        np.ones((height, width), np.bool_), np.zeros((1, 1)), np.zeros((1, 1)), False,
    )
    return flow_u[1:-1, 1:-1], flow_v[1:-1, 1:-1]


def test_mask_pixel_without_mask_neighbours_takes_the_extension():
    """A mask pixel touching the mask only diagonally (a thin limb's render) has no smoothness
    to regularise its data term; where that term is nearly singular along an image edge, solving
    it alone sent the flow to ~1e8 px. It takes the harmonic extension of its neighbours."""
    from cuetrack.cues import flow_kernels

    mask = np.zeros((7, 7), np.bool_)
    mask[1:3, 1:3] = True  # a 2x2 block ...
    mask[4, 4] = True  # ... and a pixel touching nothing
    warped = np.zeros((7, 7, 6))
    warped[..., 1] = 1.0  # I1x: a vertical edge
    warped[..., 2] = 1e-3  # I1y: barely any vertical structure, not matched by image 0
    warped[..., 5] = 1e-5  # I1yy
    image0_x = np.ones((7, 7), np.float32)
    image0_y = np.zeros((7, 7), np.float32)
    u, v = _solve_one_warp(flow_kernels, mask, warped, image0_x, image0_y)
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(v))
    assert abs(u[4, 4]) < 1.0 and abs(v[4, 4]) < 1.0
    # the 2x2 block keeps its own (smoothness-regularised) solution: small and finite
    assert np.abs(v[1:3, 1:3]).max() < 1.0


def test_extension_band_leaves_the_mask_flow_unchanged(rng):
    """The harmonic extension only in a band around the mask: nearly the same flow inside the
    mask as with the extension over the whole ROI, the start value beyond the band."""
    texture = smooth_texture(rng, (SIZE, SIZE), sigma=2.5)
    shift = np.array([2.4, -1.6])
    image1 = moved(texture, lambda x, y: (x - shift[0], y - shift[1]))
    mask = disc(22)
    roi = (20, 20, SIZE - 20, SIZE - 20)
    guess = np.broadcast_to(shift + [0.5, -0.3], (SIZE, SIZE, 2))
    config = FlowConfig(max_levels=1, extension_band=3)
    banded = compute_flow(texture, image1, mask=mask, roi=roi, config=config, initial_flow=guess)
    whole = compute_flow(
        texture,
        image1,
        mask=mask,
        roi=roi,
        config=FlowConfig(max_levels=1, extension_band=None),
        initial_flow=guess,
    )
    # inside the mask nearly the same (the extension enters only through the warped second
    # derivatives next to the boundary)
    difference = np.linalg.norm(banded.flow[banded.mask] - whole.flow[whole.mask], axis=-1)
    assert difference.mean() < 0.01 and difference.max() < 0.1
    assert np.linalg.norm(banded.flow[banded.mask] - shift, axis=-1).mean() < 0.05
    near = cv2.dilate(banded.mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    # beyond the band: the start value, untouched
    np.testing.assert_allclose(
        banded.flow[~near], np.broadcast_to(guess[0, 0], banded.flow[~near].shape), atol=1e-6
    )
    # in the band: the harmonic extension between the boundary flow and the start value
    ring = near & ~banded.mask
    offset = np.linalg.norm(guess[0, 0] - shift)
    assert np.linalg.norm(banded.flow[ring] - shift, axis=-1).mean() < 0.6 * offset
    # with a pyramid, the start values near the boundary differ slightly: same accuracy
    pyramid = compute_flow(texture, image1, mask=mask, roi=roi, config=FlowConfig())
    pyramid_whole = compute_flow(
        texture, image1, mask=mask, roi=roi, config=FlowConfig(extension_band=None)
    )
    error = np.linalg.norm(pyramid.flow[pyramid.mask] - shift, axis=-1).mean()
    error_whole = np.linalg.norm(pyramid_whole.flow[pyramid_whole.mask] - shift, axis=-1).mean()
    assert error < error_whole + 0.01 and error < 0.05


def test_extension_band_validation():
    with pytest.raises(ConfigError, match="extension_band"):
        FlowConfig(extension_band=0)
    with pytest.raises(ConfigError, match="extension_band"):
        FlowConfig(extension_band=True)
    assert FlowConfig(extension_band=None).extension_band is None


def test_translation_search_finds_large_object_motion(rng):
    # a homogeneous disc with a textured background that stays put: the disc moves (37, -21) px,
    # far beyond the flow's coarse-to-fine reach; the match follows its outline
    size = 240
    background = smooth_texture(rng, (size, size), sigma=3.0)
    centre0 = np.array([90.0, 130.0])
    shift = np.array([37.0, -21.0])
    ys, xs = np.mgrid[0:size, 0:size]

    def frame(centre):
        inside = (xs - centre[0]) ** 2 + (ys - centre[1]) ** 2 <= 30.0**2
        return np.where(inside, 200.0, background), inside

    image0, mask0 = frame(centre0)
    image1, _ = frame(centre0 + shift)
    roi = (50, 90, 131, 171)
    found = translation_search(image0, image1, mask0[90:171, 50:131], roi, search_radius=60)
    assert found is not None
    assert np.hypot(found[0] - shift[0], found[1] - shift[1]) < 1.5
    assert found[2] >= 0.3
    # beyond the search radius the peak lies on the border: no answer rather than a wrong one
    assert translation_search(image0, image1, mask0[90:171, 50:131], roi, search_radius=20) is None
    # a featureless template has nothing to match
    flat = np.full((size, size), 128.0)
    assert translation_search(flat, flat, mask0[90:171, 50:131], roi, search_radius=60) is None


def test_translation_search_in_colour_sees_what_grey_values_hide():
    # a thin bar striped in two colours of the background's grey value: in grey the frames are
    # flat, in colour the bar and its stripes are plain to see; it moves (25, 9) px
    size = 200
    ys, xs = np.mgrid[0:size, 0:size]
    shift = np.array([25.0, 9.0])

    def frame(x0, y0):
        image = np.full((size, size, 3), 130.0)
        inside = (xs >= x0) & (xs < x0 + 14) & (ys >= y0) & (ys < y0 + 90)
        stripes = ((ys - y0) // 8) % 2 == 0
        image[inside & stripes] = (200.0, 100.0, 100.0)  # luma 129.9
        image[inside & ~stripes] = (100.0, 151.0, 100.0)  # luma 129.9
        return image, inside

    image0, mask0 = frame(60, 40)
    image1, _ = frame(60 + shift[0], 40 + shift[1])
    roi = (52, 32, 82, 138)
    mask = mask0[32:138, 52:82]
    found = translation_search(image0, image1, mask, roi, search_radius=50)
    assert found is not None and np.hypot(found[0] - shift[0], found[1] - shift[1]) < 1.0
    grey0, grey1 = (im @ np.array([0.299, 0.587, 0.114]) for im in (image0, image1))
    assert translation_search(grey0, grey1, mask, roi, search_radius=50) is None
    with pytest.raises(ConfigError, match="outline_px"):
        translation_search(image0, image1, mask, roi, search_radius=50, outline_px=-1)


def test_noise_adaptive_presmoothing(translation_pair):
    from cuetrack.cues.noise_level import estimate_noise_level

    # clean images: the fixed pre-smoothing alone, bit for bit
    image0, image1, _ = translation_pair
    mask = disc(40)
    adaptive = FlowConfig(smoothness_weight=200.0, denoise_per_grey_level=0.07)
    fixed = replace(adaptive, denoise_per_grey_level=0.0)
    clean = compute_flow(image0, image1, mask=mask, config=adaptive)
    plain = compute_flow(image0, image1, mask=mask, config=fixed)
    np.testing.assert_array_equal(clean.flow, plain.flow)
    # noise of 40 grey values on flat facets 25 grey values apart (a poorly textured object)
    ys, xs = np.mgrid[0:SIZE, 0:SIZE].astype(float)
    sector = np.floor((np.arctan2(ys - SIZE / 2, xs - SIZE / 2) + np.pi) / (2 * np.pi / 5))
    facets = cv2.GaussianBlur((100 + 25 * sector).astype(np.float32), (0, 0), 1.0).astype(float)
    shift = np.array([2.4, -1.1])
    moved_facets = moved(facets, lambda x, y: (x - shift[0], y - shift[1]))
    flow_true = np.broadcast_to(shift, (SIZE, SIZE, 2))
    errors = {"fixed": [], "adaptive": []}
    for seed in range(3):
        noise = np.random.default_rng(seed)
        noisy0 = facets + noise.normal(0, 40, facets.shape)
        noisy1 = moved_facets + noise.normal(0, 40, facets.shape)
        results = {name: compute_flow(noisy0, noisy1, mask=mask, config=config)
                   for name, config in (("fixed", fixed), ("adaptive", adaptive))}
        # the smoothing is 0.07 times the noise level of frame t's search window (here the frame)
        sigma = 0.07 * estimate_noise_level(noisy0)
        assert sigma == pytest.approx(2.8, rel=0.1)
        smoothed = replace(fixed, presmoothing_sigma=sigma)
        same = compute_flow(noisy0, noisy1, mask=mask, config=smoothed)
        np.testing.assert_allclose(results["adaptive"].flow, same.flow, atol=1e-6)
        for name, result in results.items():
            errors[name].append(roi_error(result, flow_true)[result.mask].mean())
    # measured 0.98 -> 0.73 px mean endpoint error (for a 5 deg rotation both 1.64 px)
    assert np.mean(errors["adaptive"]) < 0.85 * np.mean(errors["fixed"])
    with pytest.raises(ConfigError, match="denoise_per_grey_level"):
        FlowConfig(denoise_per_grey_level=-1.0)


def test_smoothness_weight_ramps_with_the_noise_level(translation_pair):
    from cuetrack.cues.noise_level import estimate_noise_level

    image0, image1, _ = translation_pair
    mask = disc(40)
    ramp = FlowConfig(smoothness_weight=200.0, clean_smoothness_weight=100.0)
    assert ramp.smoothness_for_noise(0.0) == 100.0
    assert ramp.smoothness_for_noise(5.5) == pytest.approx(150.0)
    assert ramp.smoothness_for_noise(11.0) == ramp.smoothness_for_noise(40.0) == 200.0
    assert FlowConfig(smoothness_weight=200.0).smoothness_for_noise(0.0) == 200.0
    # a clean frame is solved at about the clean weight, exactly the flow of that fixed weight
    clean = compute_flow(image0, image1, mask=mask, config=ramp)
    expected = ramp.smoothness_for_noise(estimate_noise_level(image0))
    assert clean.smoothness_weight == pytest.approx(expected)
    assert clean.smoothness_weight < 105.0
    fixed = compute_flow(
        image0, image1, mask=mask, config=FlowConfig(smoothness_weight=clean.smoothness_weight)
    )
    np.testing.assert_array_equal(clean.flow, fixed.flow)
    # from the noise level of `smoothness_noise_level` on, the full weight, as without the ramp
    noise = np.random.default_rng(1)
    noisy0 = image0 + noise.normal(0, 20, image0.shape)
    noisy1 = image1 + noise.normal(0, 20, image1.shape)
    noisy = compute_flow(noisy0, noisy1, mask=mask, config=ramp)
    plain = compute_flow(noisy0, noisy1, mask=mask, config=FlowConfig(smoothness_weight=200.0))
    assert noisy.smoothness_weight == 200.0
    np.testing.assert_array_equal(noisy.flow, plain.flow)
    # a region solved on shrunk frames takes the noise level of the full-resolution frame
    # (shrinking steepens the texture, which the estimate would count as noise)
    shrunk = compute_flow(image0, image1, mask=mask, config=replace(ramp, max_mask_pixels=1000))
    assert shrunk.smoothness_weight == pytest.approx(expected, rel=0.02)
    with pytest.raises(ConfigError, match="clean_smoothness_weight"):
        FlowConfig(clean_smoothness_weight=0.0)


def test_a_known_noise_level_sets_the_presmoothing_and_the_weight(translation_pair):
    # frames enlarged by interpolation hide their noise from the estimate: a known level is
    # taken instead, for α and the pre-smoothing
    image0, image1, _ = translation_pair
    mask = disc(40)
    ramp = FlowConfig(smoothness_weight=200.0, clean_smoothness_weight=100.0, denoise_per_grey_level=0.07)
    known = compute_flow(image0, image1, mask=mask, config=replace(ramp, noise_level=20.0))
    assert known.smoothness_weight == 200.0
    same = compute_flow(image0, image1, mask=mask,
                        config=FlowConfig(smoothness_weight=200.0, presmoothing_sigma=0.07 * 20.0))
    np.testing.assert_allclose(known.flow, same.flow, atol=1e-9)
    shrunk = compute_flow(image0, image1, mask=mask, config=replace(ramp, noise_level=20.0, max_mask_pixels=1000))
    assert shrunk.smoothness_weight == 200.0
    for bad in (-1.0, float("inf")):
        with pytest.raises(ConfigError, match="noise_level"):
            FlowConfig(noise_level=bad)
    with pytest.raises(ConfigError, match="smoothness_noise_level"):
        FlowConfig(clean_smoothness_weight=100.0, smoothness_noise_level=-1.0)
