"""Tests of the occlusion detector (Section III-C, Eqs. 9-10)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from cuetrack.cues.occlusion import (
    AppearanceModel,
    OcclusionConfig,
    extract_patches,
    histogram_distance,
    occlusion_map,
    patch_histograms,
    shifted_histogram_distance,
    to_grey,
)
from cuetrack.errors import ConfigError, InputError, ShapeError

SIZE = 160
HALF = 56
SHIFT = np.array([2.3, -1.6])
OCCLUDER = (40, 62, 100, 112)  # x0, y0, x1, y1 in frame 1


def _texture(rng, height, width):
    texture = np.zeros((height, width))
    for sigma in (1.0, 2.5, 6.0):
        texture += gaussian_filter(rng.standard_normal((height, width)), sigma) * sigma
    texture = (texture - texture.min()) / np.ptp(texture)
    return (texture * 230 + 12).astype(np.float32)


@pytest.fixture(scope="module")
def scene():
    """A textured square object (vertex grid, 4 px spacing) over a textured background, moved
    by a sub-pixel translation between frames 0 and 1; frame 1 with an occluder pasted."""
    rng = np.random.default_rng(5)
    background = _texture(rng, SIZE, SIZE)
    texture = _texture(rng, SIZE, SIZE)
    square = np.zeros((SIZE, SIZE), np.float32)
    square[SIZE // 2 - HALF : SIZE // 2 + HALF, SIZE // 2 - HALF : SIZE // 2 + HALF] = 1

    def frame(shift, noise):
        move = np.float32([[1, 0, shift[0]], [0, 1, shift[1]]])
        coverage = cv2.warpAffine(square, move, (SIZE, SIZE))
        image = coverage * cv2.warpAffine(texture, move, (SIZE, SIZE)) + (1 - coverage) * background
        return (image + rng.normal(0, noise, image.shape)).astype(np.float32), coverage > 0.5

    ys, xs = np.mgrid[
        SIZE // 2 - HALF + 2 : SIZE // 2 + HALF : 4, SIZE // 2 - HALF + 2 : SIZE // 2 + HALF : 4
    ]
    vertices = np.stack([xs.ravel(), ys.ravel()], 1).astype(float)
    image_0, mask_0 = frame((0.0, 0.0), 2.0)
    image_1, mask_1 = frame(SHIFT, 2.0)
    occluded_image = image_1.copy()
    x0, y0, x1, y1 = OCCLUDER
    # a dark, weakly textured occluder (a hand, a stick)
    occluded_image[y0:y1, x0:x1] = 25 + 0.3 * _texture(rng, y1 - y0, x1 - x0)
    truth = np.zeros((SIZE, SIZE), bool)
    truth[y0:y1, x0:x1] = True
    return {
        "image_0": image_0,
        "mask_0": mask_0,
        "image_1": image_1,
        "mask_1": mask_1,
        "vertices": vertices,
        "occluded_image": occluded_image,
        "truth": truth & mask_1,
    }


def _vertex_truth(pixels, margin):
    x0, y0, x1, y1 = OCCLUDER
    inside = (
        (pixels[:, 0] >= x0 + margin)
        & (pixels[:, 0] < x1 - margin)
        & (pixels[:, 1] >= y0 + margin)
        & (pixels[:, 1] < y1 - margin)
    )
    near = (
        (pixels[:, 0] >= x0 - margin)
        & (pixels[:, 0] < x1 + margin)
        & (pixels[:, 1] >= y0 - margin)
        & (pixels[:, 1] < y1 + margin)
    )
    return inside, ~near


def _model(scene, **kwargs):
    vertices = scene["vertices"]
    model = AppearanceModel(len(vertices), 2, config=OcclusionConfig(**kwargs))
    model.initialise(
        0, scene["image_0"], vertices, np.ones(len(vertices), bool), mask=scene["mask_0"]
    )
    return model


def test_histogram_distance_bounds():
    a = np.array([[0.5, 0.5, 0.0, 0.0], [0.25, 0.25, 0.25, 0.25]])
    b = np.array([[0.0, 0.0, 0.5, 0.5], [0.25, 0.25, 0.25, 0.25]])
    np.testing.assert_allclose(histogram_distance(a, b), [1.0, 0.0])
    values = np.array([[0.0, 255.0, 128.0, 8.0]])
    hard, totals = patch_histograms(values, None, 16, soft_binning=False)
    np.testing.assert_allclose(hard[0, [0, 8, 15]], [0.5, 0.25, 0.25])
    assert totals[0] == 4
    soft, _ = patch_histograms(values, None, 16, soft_binning=True)
    np.testing.assert_allclose(soft.sum(), 1.0)
    # 128 lies on the edge between bins 7 and 8: split evenly
    np.testing.assert_allclose(soft[0, [7, 8]], [0.125, 0.125])


def test_shifted_histogram_distance():
    a = np.zeros((3, 16))
    a[0, 5] = 1.0  # a flat patch
    a[1, [2, 12]] = 0.5  # a two-tone patch
    a[2, 15] = 1.0  # at the top of the range
    brighter = np.roll(a, 1, axis=1)
    brighter[2] = 0.0
    brighter[2, 14] = 1.0  # row 2: one bin darker instead
    np.testing.assert_allclose(histogram_distance(a, brighter), [1.0, 1.0, 1.0])
    np.testing.assert_allclose(shifted_histogram_distance(a, brighter, 0), [1.0, 1.0, 1.0])
    np.testing.assert_allclose(shifted_histogram_distance(a, brighter, 1), [0.0, 0.0, 0.0], atol=1e-12)
    # a shift of three bins is not a brightness change of up to two
    np.testing.assert_allclose(shifted_histogram_distance(a[:2], np.roll(a[:2], 3, axis=1), 2), [1.0, 1.0])
    # mass pushed past the end of the range counts as a mismatch
    half = np.zeros((1, 16))
    half[0, [0, 15]] = 0.5
    np.testing.assert_allclose(shifted_histogram_distance(half, half, 3), [0.0])
    assert shifted_histogram_distance(half, np.roll(half, 1, axis=1), 1)[0] == pytest.approx(0.5)


def test_compiled_patch_distances_match_the_histogram_functions():
    """The detector's compiled Eq. (9) (both histograms and their distance in one pass, the
    largest over the channels) gives what the reference functions give channel by channel."""
    from cuetrack.cues.occlusion import _patch_distances_kernel

    rng = np.random.default_rng(3)
    count, size, channels = 40, 25, 3
    stored = rng.uniform(0, 255, (count, channels * size)).astype(np.float32)
    current = np.clip(stored + rng.normal(0, 30, stored.shape), 0, 255).astype(np.float32)
    current[:5] = rng.uniform(0, 255, (5, channels * size))  # unrelated patches
    weights = (rng.uniform(size=stored.shape) > 0.3).astype(np.float32)
    weights[6] = 0.0  # nothing of this patch left inside the silhouette
    for shift in (0, 2):
        for soft in (True, False):
            distances, totals = np.zeros(count), np.zeros(count)
            _patch_distances_kernel(current, stored, weights, channels, 16, soft, shift, distances, totals)
            per_channel = []
            for k in range(channels):
                part = slice(k * size, (k + 1) * size)
                hist_a, total = patch_histograms(stored[:, part], weights[:, part], 16, soft)
                hist_b, _ = patch_histograms(current[:, part], weights[:, part], 16, soft)
                per_channel.append(shifted_histogram_distance(hist_a, hist_b, shift))
                if k == 0:
                    np.testing.assert_allclose(totals, total)
            np.testing.assert_allclose(distances, np.max(per_channel, axis=0), atol=1e-9)
    assert distances[6] == 0.0 and distances[:5].min() > distances[10:].max() - 0.2


def test_colour_finds_an_occluder_that_grey_values_miss():
    """A green board in front of a red surface of the same grey value: found with
    ``colour``, invisible in grey values."""
    size = 64
    yy, xx = np.mgrid[0:size, 0:size]
    red, green = np.array([200.0, 40.0, 40.0]), np.array([30.0, 0.0, 30.0])
    green[1] = (0.299 * (red[0] - 30.0) + 0.587 * red[1] + 0.114 * (red[2] - 30.0)) / 0.587  # same luma
    texture = 20.0 * np.sin(xx / 3.0)[..., None]
    surface = np.clip(red + texture, 0, 255)
    occluded = surface.copy()
    board = (xx >= 32)
    occluded[board] = np.clip(green + texture, 0, 255)[board]
    vertices = np.stack(np.meshgrid(np.arange(8, 57, 8.0), np.arange(8, 57, 8.0)), -1).reshape(-1, 2)
    visible = np.ones(len(vertices), bool)
    behind = vertices[:, 0] >= 36
    np.testing.assert_allclose(to_grey(surface.astype(np.float32))[board],
                               to_grey(occluded.astype(np.float32))[board], atol=1.0)
    for colour, found in ((True, True), (False, False)):
        model = AppearanceModel(len(vertices), 1, config=OcclusionConfig(colour=colour))
        model.initialise(0, surface.astype(np.float32), vertices, visible)
        assert model.num_channels == (3 if colour else 1)
        hit, _ = model.detect(0, occluded.astype(np.float32), vertices, visible)
        if found:
            assert hit[behind].all() and not hit[vertices[:, 0] <= 24].any()
        else:
            assert not hit.any()
    with pytest.raises(InputError, match="colour images"):
        model = AppearanceModel(len(vertices), 1, config=OcclusionConfig(colour=True))
        model.initialise(0, surface.astype(np.float32), vertices, visible)
        model.detect(0, to_grey(occluded.astype(np.float32)), vertices, visible)


def test_effective_threshold_rises_with_a_global_change():
    rng = np.random.default_rng(3)
    config = OcclusionConfig(threshold=0.5, outlier_mads=3.0, max_threshold=0.8)
    model = AppearanceModel(10, 1, config=config)
    # most vertices look as before, a quarter are covered: the fixed threshold stays
    partly_covered = np.concatenate([rng.uniform(0.02, 0.15, 300), rng.uniform(0.7, 1.0, 100)])
    assert model.effective_threshold(partly_covered) == pytest.approx(0.5)
    # the whole object changed (it turned under a fixed light): the threshold rises, capped
    turned = rng.uniform(0.1, 0.9, 400)
    assert model.effective_threshold(turned) == pytest.approx(0.8)
    assert model.effective_threshold(turned[:5]) == 0.5  # too few vertices for statistics
    fixed = AppearanceModel(10, 1, config=OcclusionConfig(threshold=0.5, outlier_mads=0.0))
    assert fixed.effective_threshold(turned) == 0.5


def test_long_occluded_vertices_take_the_current_view(scene):
    model = _model(scene, max_occluded_frames=2)
    vertices_1 = scene["vertices"] + SHIFT
    visible = np.ones(len(vertices_1), bool)
    image = scene["occluded_image"]
    first, _ = model.detect(0, image, vertices_1, visible, mask=scene["mask_1"])
    assert first.sum() > 50
    for frame in range(3):
        occluded, _ = model.detect(0, image, vertices_1, visible, mask=scene["mask_1"])
        if frame < 2:
            np.testing.assert_array_equal(occluded, first)  # frozen: still occluded
        model.update(
            0, image, vertices_1, visible & ~occluded, mask=scene["mask_1"], occluded_vertices=occluded
        )
    # occluded in three consecutive updates (> 2): the occluder is now their appearance
    np.testing.assert_allclose(
        model.patches[0, first], extract_patches(image, vertices_1[first], model.patch_size)
    )
    assert not model.occluded_frames[0].any()
    assert not model.detect(0, image, vertices_1, visible, mask=scene["mask_1"])[0].any()
    # without the option the appearance stays frozen for good
    frozen = _model(scene, max_occluded_frames=0)
    for _ in range(4):
        occluded, _ = frozen.detect(0, image, vertices_1, visible, mask=scene["mask_1"])
        frozen.update(0, image, vertices_1, visible & ~occluded, mask=scene["mask_1"], occluded_vertices=occluded)
    np.testing.assert_array_equal(occluded, first)


def test_detect_and_update_equals_detect_then_update(scene):
    # one sampling for both steps: the same decisions and the same model state, also when
    # frozen appearances expire (max_occluded_frames) and for a camera never initialised
    separate = _model(scene, max_occluded_frames=2)
    joint = _model(scene, max_occluded_frames=2)
    vertices_1 = scene["vertices"] + SHIFT
    visible = np.ones(len(vertices_1), bool)
    visible[:7] = False
    for frame in range(4):
        image = scene["occluded_image"] if frame < 3 else scene["image_1"]
        for camera in (0, 1):
            occluded, distances = separate.detect(camera, image, vertices_1, visible, mask=scene["mask_1"])
            separate.update(camera, image, vertices_1, visible & ~occluded, mask=scene["mask_1"],
                            occluded_vertices=occluded & visible)
            occluded_j, distances_j = joint.detect_and_update(camera, image, vertices_1, visible,
                                                              mask=scene["mask_1"])
            np.testing.assert_array_equal(occluded_j, occluded)
            np.testing.assert_array_equal(distances_j, distances)
        if frame == 0:
            assert occluded.sum() == 0 and separate.valid[1].any()  # camera 1 learnt, nothing to test
        # camera 0: occluded twice, then expired (counts reset) in the third frame
        assert separate.occluded_frames[0].max() == {0: 1, 1: 2, 2: 0}.get(frame, separate.occluded_frames[0].max())
        for name in ("patches", "patch_weights", "valid", "occluded_frames", "last_occluded"):
            np.testing.assert_array_equal(getattr(joint, name), getattr(separate, name))


def test_extract_patches_bilinear():
    image = np.add.outer(np.arange(20.0) * 10, np.arange(30.0))  # value = 10 y + x
    patches = extract_patches(image, np.array([[5.5, 7.25]]), 3)
    expected = [10 * (7.25 + dy) + 5.5 + dx for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
    np.testing.assert_allclose(patches[0], expected, rtol=1e-6)
    border = extract_patches(np.ones((4, 4)), np.array([[0.0, 0.0]]), 3, constant_border=True)
    assert border[0].sum() == 4  # only the 2 x 2 samples inside the image


def test_occluder_detected(scene):
    model = _model(scene)
    vertices_1 = scene["vertices"] + SHIFT
    visible = np.ones(len(vertices_1), bool)
    occluded, distances = model.detect(
        0, scene["occluded_image"], vertices_1, visible, mask=scene["mask_1"]
    )
    inside, outside = _vertex_truth(vertices_1, margin=model.patch_size // 2)
    assert inside.sum() > 50
    recall = occluded[inside].mean()
    precision = (occluded & inside).sum() / max((occluded & (inside | outside)).sum(), 1)
    assert recall >= 0.95
    assert precision >= 0.95
    assert np.all(distances[~np.isnan(distances)] <= 1.0)
    # dense map for the flow cue, in an ROI
    roi = (20, 20, 140, 140)
    dense = occlusion_map(vertices_1, visible, occluded, scene["mask_1"][20:140, 20:140], roi)
    assert dense.shape == (120, 120)
    truth = scene["truth"][20:140, 20:140]
    intersection = (dense & truth).sum()
    union = (dense | truth).sum()
    assert intersection / union > 0.8
    assert not dense[~scene["mask_1"][20:140, 20:140]].any()
    # the same map from a full-image mask
    np.testing.assert_array_equal(
        occlusion_map(vertices_1, visible, occluded, scene["mask_1"], roi), dense
    )


def test_clean_frame_has_no_occlusion(scene):
    model = _model(scene)
    vertices_1 = scene["vertices"] + SHIFT
    visible = np.ones(len(vertices_1), bool)
    occluded, distances = model.detect(
        0, scene["image_1"], vertices_1, visible, mask=scene["mask_1"]
    )
    assert np.isfinite(distances).mean() > 0.95
    assert occluded.mean() < 0.01
    dense = occlusion_map(vertices_1, visible, occluded, scene["mask_1"])
    assert dense.mean() < 0.01


def test_silhouette_mask_ignores_background_near_contour(scene):
    # A moving object over a changing background: patches of the vertices on the contour see
    # new background, which is no occlusion.
    low, high = SIZE // 2 - HALF, SIZE // 2 + HALF - 1
    edge = np.arange(low, high + 1, 4.0)
    contour = np.concatenate(
        [np.stack([edge, np.full_like(edge, value)], 1) for value in (low, high)]
        + [np.stack([np.full_like(edge, value), edge], 1) for value in (low, high)]
    )
    vertices_0 = np.vstack([scene["vertices"], contour])
    vertices_1 = vertices_0 + SHIFT
    visible = np.ones(len(vertices_0), bool)
    image_1 = scene["image_1"].copy()
    image_1[~scene["mask_1"]] = 0.0
    # the paper's per-vertex rule: this test is about the masks alone
    config = OcclusionConfig(threshold=0.35, outlier_mads=0.0)
    model = AppearanceModel(len(vertices_0), 1, config=config)
    model.initialise(0, scene["image_0"], vertices_0, visible, mask=scene["mask_0"])
    with_mask = model.detect(0, image_1, vertices_1, visible, mask=scene["mask_1"])[0]
    model = AppearanceModel(len(vertices_0), 1, config=config)
    model.initialise(0, scene["image_0"], vertices_0, visible)
    without_mask = model.detect(0, image_1, vertices_1, visible)[0]
    assert with_mask.mean() < 0.01
    assert without_mask[-len(contour) :].mean() > 0.5


def test_update_skips_occluded_vertices(scene):
    model = _model(scene, update_rate=0.25)
    vertices_1 = scene["vertices"] + SHIFT
    visible = np.ones(len(vertices_1), bool)
    visible[:5] = False
    before = model.patches.copy()
    weights_before = model.patch_weights.copy()
    occluded, _ = model.detect(
        0, scene["occluded_image"], vertices_1, visible, mask=scene["mask_1"]
    )
    assert occluded.sum() > 50
    model.update(0, scene["occluded_image"], vertices_1, visible & ~occluded, mask=scene["mask_1"])
    kept = occluded | ~visible
    np.testing.assert_array_equal(model.patches[0, kept], before[0, kept])
    np.testing.assert_array_equal(model.patch_weights[0, kept], weights_before[0, kept])
    updated = ~kept
    current = extract_patches(scene["occluded_image"], vertices_1[updated], model.patch_size)
    np.testing.assert_allclose(
        model.patches[0, updated], 0.75 * before[0, updated] + 0.25 * current, rtol=1e-5, atol=1e-3
    )
    # camera 1 was never initialised: untouched, and nothing is detected there
    assert not model.valid[1].any() and not model.patches[1].any()
    occluded_1, distances_1 = model.detect(1, scene["occluded_image"], vertices_1, visible)
    assert not occluded_1.any() and np.isnan(distances_1).all()
    # a first update takes the current patch as it is
    model.update(1, scene["image_1"], vertices_1, visible)
    np.testing.assert_allclose(
        model.patches[1, visible],
        extract_patches(scene["image_1"], vertices_1[visible], model.patch_size),
    )


def test_cameras_are_independent(scene):
    model = _model(scene)
    vertices = scene["vertices"]
    visible = np.ones(len(vertices), bool)
    model.initialise(1, scene["occluded_image"], vertices + SHIFT, visible)
    occluded_0, _ = model.detect(
        0, scene["image_1"], vertices + SHIFT, visible, mask=scene["mask_1"]
    )
    occluded_1, _ = model.detect(1, scene["image_1"], vertices + SHIFT, visible)
    assert occluded_0.mean() < 0.01
    assert occluded_1.sum() > 50  # camera 1 remembers the occluder as the object's appearance


def test_colour_and_invisible_vertices(scene):
    model = _model(scene)
    vertices_1 = scene["vertices"] + SHIFT
    visible = np.ones(len(vertices_1), bool)
    visible[::2] = False
    vertices_1 = vertices_1.copy()
    vertices_1[1] = (-50.0, 10.0)  # outside the image
    colour = np.repeat(scene["occluded_image"][..., None], 3, axis=2)
    occluded, distances = model.detect(0, colour, vertices_1, visible, mask=scene["mask_1"])
    assert np.isnan(distances[~visible]).all() and not occluded[~visible].any()
    assert np.isnan(distances[1])
    grey = model.detect(0, scene["occluded_image"], vertices_1, visible, mask=scene["mask_1"])[1]
    np.testing.assert_allclose(distances, grey, atol=0.02)
    np.testing.assert_allclose(to_grey(np.full((2, 2, 3), 100, np.uint8)), 100)


def test_bad_input(scene):
    with pytest.raises(ConfigError, match="threshold"):
        OcclusionConfig(threshold=1.5)
    with pytest.raises(ConfigError, match="patch_size"):
        OcclusionConfig(patch_size=8)
    with pytest.raises(ConfigError, match="update_rate"):
        OcclusionConfig(update_rate=0.0)
    model = AppearanceModel(10, 1, patch_size=5)
    assert model.patch_size == 5
    with pytest.raises(ShapeError, match="vertices_pixels"):
        model.detect(0, scene["image_0"], np.zeros((9, 2)), np.ones(10, bool))
    with pytest.raises(ShapeError, match="visible"):
        model.detect(0, scene["image_0"], np.zeros((10, 2)), np.ones(9, bool))
    with pytest.raises(InputError, match="camera_index"):
        model.detect(3, scene["image_0"], np.zeros((10, 2)), np.ones(10, bool))
    with pytest.raises(ShapeError, match="image"):
        model.detect(0, np.zeros((4, 4, 2)), np.zeros((10, 2)), np.ones(10, bool))
    with pytest.raises(ShapeError, match="mask"):
        occlusion_map(
            np.zeros((10, 2)),
            np.ones(10, bool),
            np.ones(10, bool),
            np.ones((5, 5), bool),
            (0, 0, 8, 8),
        )



def test_global_appearance_change_is_no_occlusion(scene):
    # the whole object loses contrast and brightens (a lighting change): every distance rises
    vertices_1 = scene["vertices"] + SHIFT
    visible = np.ones(len(vertices_1), bool)
    changed = scene["image_1"] * 0.6 + 60
    paper_rule = _model(scene, outlier_mads=0.0, max_occluded_frames=0)
    assert paper_rule.detect(0, changed, vertices_1, visible, mask=scene["mask_1"])[0].mean() > 0.1
    model = _model(scene)
    assert model.detect(0, changed, vertices_1, visible, mask=scene["mask_1"])[0].mean() < 0.05
    # the same change with an occluder in front: the occluder still stands out
    image = scene["occluded_image"].copy()
    free = scene["mask_1"] & ~scene["truth"]
    image[free] = changed[free]
    occluded, _ = model.detect(0, image, vertices_1, visible, mask=scene["mask_1"])
    inside, outside = _vertex_truth(vertices_1, margin=model.patch_size // 2)
    assert occluded[inside].mean() > 0.9
    assert occluded[outside].mean() < 0.02


def test_spread_vertices_keeps_an_even_subset():
    from scipy.spatial import cKDTree

    from cuetrack.cues.occlusion import spread_vertices

    rng = np.random.default_rng(0)
    # a dense patch and a sparse one: the subset covers both
    dense = rng.uniform(0, 0.1, (4000, 3)) * [1, 1, 0]
    sparse = rng.uniform(0, 0.1, (400, 3)) * [1, 1, 0] + [0.2, 0, 0]
    vertices = np.concatenate([dense, sparse])
    keep = spread_vertices(vertices, 300)
    assert 150 <= keep.sum() <= 300
    # every vertex has a kept one nearby, in the dense part as in the sparse one
    distance, _ = cKDTree(vertices[keep]).query(vertices)
    assert distance.max() < 0.02
    assert keep[:4000].sum() < 0.75 * keep.sum()  # not proportional to the vertex density (91 %)
    assert spread_vertices(vertices, 0).all() and spread_vertices(vertices[:200], 300).all()


def test_detector_on_a_rendered_object_finds_the_occluder_and_stays_quiet_without_it(tmp_path):
    """``benchmarks/bench_occlusion.py``'s measurement on a small RBOT-style set: the detector
    run along the true poses flags mostly truly occluded pixels, finds a good part of them, and
    flags almost nothing where no occluder is."""
    import sys
    from pathlib import Path

    from cuetrack.io.sequence import open_sequence
    from cuetrack.synth import write_preset
    from cuetrack.tracking.run import build_config

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from bench_occlusion import detector_counts

    write_preset("rbot-style", tmp_path / "set", seed=1, frames=8, size="160x128", object_name="spot",
                 progress=False)
    config = build_config(None, [], None)
    tp, fp, fn, silhouette = detector_counts(open_sequence(tmp_path / "set" / "d_occlusion"), config, 8)
    # measured: 612 true, 0 false positives, 531 missed of 8938 silhouette pixels
    assert tp + fn > 0.05 * silhouette  # the occluder does hide part of the object
    assert tp / max(tp + fp, 1) > 0.8
    assert tp / max(tp + fn, 1) > 0.4
    _, fp_regular, _, silhouette_regular = detector_counts(
        open_sequence(tmp_path / "set" / "a_regular"), config, 8
    )
    assert fp_regular < 0.01 * silhouette_regular
