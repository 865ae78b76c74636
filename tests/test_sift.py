"""Tests of the SIFT cue (Section III-D, Fig. 3)."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from cuetrack.correspondences import Correspondences
from cuetrack.cues.sift import (
    SiftConfig,
    SiftCue,
    SiftFeatureCache,
    SiftMatches,
    conflict_free,
    filter_by_motion,
    filter_by_reprojection,
    match_sift,
    predict_translation,
    ratio_test_matches,
    reject_reprojection_outliers,
    sift_correspondences,
    silhouette_search_mask,
)
from cuetrack.errors import ConfigError, ShapeError

SIZE = 256
HALF = 64  # object: a 128 x 128 textured square centred in the image


def _texture(rng, height, width):
    """Multi-scale smooth noise, 12-242 grey values: plenty of SIFT keypoints."""
    texture = np.zeros((height, width))
    for sigma in (1.0, 2.5, 6.0):
        texture += gaussian_filter(rng.standard_normal((height, width)), sigma) * sigma
    texture = (texture - texture.min()) / np.ptp(texture)
    return (texture * 230 + 12).astype(np.float32)


def _affine(angle_deg, scale, translation, centre):
    angle = np.deg2rad(angle_deg)
    rotation = scale * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    centre = np.asarray(centre, float)
    return np.hstack(
        [rotation, (centre + np.asarray(translation, float) - rotation @ centre)[:, None]]
    )


def _apply(affine, points):
    return points @ affine[:, :2].T + affine[:, 2]


@pytest.fixture(scope="module")
def scene():
    """A textured planar object moved by a known affine map over a static textured background;
    the 'model' is a vertex grid on the object (spacing 4 px)."""
    rng = np.random.default_rng(7)
    background = _texture(rng, SIZE, SIZE)
    texture = _texture(rng, SIZE, SIZE)
    centre = (SIZE / 2, SIZE / 2)
    mask_t = np.zeros((SIZE, SIZE), bool)
    mask_t[SIZE // 2 - HALF : SIZE // 2 + HALF, SIZE // 2 - HALF : SIZE // 2 + HALF] = True
    affine = _affine(5.0, 1.03, (11.0, -7.0), centre)
    image_t = np.where(mask_t, texture, background)
    moved = cv2.warpAffine(texture, affine, (SIZE, SIZE), flags=cv2.INTER_LINEAR)
    mask_t1 = cv2.warpAffine(mask_t.astype(np.float32), affine, (SIZE, SIZE)) > 0.5
    image_t1 = np.where(mask_t1, moved, background)
    ys, xs = np.mgrid[
        SIZE // 2 - HALF : SIZE // 2 + HALF : 4, SIZE // 2 - HALF : SIZE // 2 + HALF : 4
    ]
    vertices = np.stack([xs.ravel(), ys.ravel()], 1).astype(float)
    points_model = np.hstack([vertices * 0.001, np.zeros((len(vertices), 1))])
    return {
        "image_t": image_t,
        "image_t1": image_t1,
        "mask_t": mask_t,
        "affine": affine,
        "vertices": vertices,
        "points_model": points_model,
        "texture": texture,
        "background": background,
        "rng": rng,
    }


@pytest.mark.parametrize(
    "upsample, max_octave_pixels, min_matches", [(True, 0, 50), (False, 0, 20), (True, 100000, 50)]
)
def test_correspondences_follow_known_motion(scene, upsample, max_octave_pixels, min_matches):
    # upsample=False: SIFT's first octave at the image's own resolution; max_octave_pixels:
    # both frames shrunk so that the doubled first octave of the search region (~224 x 224 px
    # here) has at most that many pixels, about 0.7 of its size. Keypoints mapped back.
    config = SiftConfig(upsample=upsample, max_octave_pixels=max_octave_pixels)
    matches = match_sift(scene["image_t"], scene["image_t1"], scene["mask_t"], config=config)
    assert len(matches) >= min_matches
    assert matches.stats["keypoints_t"] >= len(matches)
    # every keypoint of frame t lies in the object region
    ij = np.rint(matches.points_t).astype(int)
    assert scene["mask_t"][ij[:, 1], ij[:, 0]].all()
    match_error = np.linalg.norm(
        _apply(scene["affine"], matches.points_t) - matches.points_t1, axis=1
    )
    assert np.all(match_error < 1.0)

    segments = np.arange(len(scene["vertices"])) % 3
    corr = sift_correspondences(
        matches,
        scene["vertices"],
        np.ones(len(scene["vertices"]), bool),
        scene["points_model"],
        segments,
        2,
    )
    assert isinstance(corr, Correspondences)
    assert corr.cue == "sift" and corr.camera_index == 2
    assert len(corr) >= 0.9 * len(matches)
    np.testing.assert_array_equal(corr.weights, 1.0)
    vertex_indices = corr.info["vertex_indices"]
    np.testing.assert_array_equal(corr.points_model, scene["points_model"][vertex_indices])
    np.testing.assert_array_equal(corr.segment_ids, segments[vertex_indices])
    # Fig. 3: (q + p' - p) approximates where the vertex q moved
    truth = _apply(scene["affine"], scene["vertices"][vertex_indices])
    error = np.linalg.norm(corr.pixels - truth, axis=1)
    assert np.all(error < 1.0), error.max()
    assert np.all(corr.info["vertex_distances_px"] <= SiftConfig().max_vertex_distance_px)


def test_static_background_patch_rejected(scene):
    # A textured patch identical in both frames, inside frame t's object region (a background
    # seen through an inaccurate silhouette, or an undetected static occluder).
    patch = _texture(np.random.default_rng(3), 48, 48)
    y0, x0 = SIZE // 2 - HALF + 8, SIZE // 2 - HALF + 8
    image_t = scene["image_t"].copy()
    image_t1 = scene["image_t1"].copy()
    image_t[y0 : y0 + 48, x0 : x0 + 48] = patch
    image_t1[y0 : y0 + 48, x0 : x0 + 48] = patch

    def in_patch(points):
        return (
            (points[:, 0] >= x0)
            & (points[:, 0] < x0 + 48)
            & (points[:, 1] >= y0)
            & (points[:, 1] < y0 + 48)
        )

    unfiltered = match_sift(
        image_t,
        image_t1,
        scene["mask_t"],
        config=SiftConfig(
            static_threshold_px=1e9, max_displacement_factor=1e9, geometric_model="none"
        ),
    )
    static = in_patch(unfiltered.points_t) & (
        np.linalg.norm(unfiltered.displacements, axis=1) < 0.5
    )
    assert static.sum() >= 10  # the patch does produce static matches ...

    matches = match_sift(
        image_t, image_t1, scene["mask_t"], config=SiftConfig(geometric_model="none")
    )
    assert matches.stats["static"] <= matches.stats["unique"] - 10
    assert not np.any(
        np.linalg.norm(matches.displacements, axis=1) < 0.75
    )  # ... the filter removes them
    error = np.linalg.norm(_apply(scene["affine"], matches.points_t) - matches.points_t1, axis=1)
    assert np.all(error < 1.0)
    assert len(matches) >= 30


def test_ratio_test_known_answer():
    descriptors_t = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], np.float32)
    descriptors_t1 = np.array(
        [
            [1.0, 0.1, 0.0],  # 0.1 from row 0, next nearest 1.23 away: kept
            [0.0, 0.6, 0.4],  # rows 1 and 2 are 0.57 from one of these two and 0.85 from
            [0.0, 0.4, 0.6],  # the other: ratio 0.67 > 0.6, rejected
        ],
        np.float32,
    )
    index_t, index_t1, ratios = ratio_test_matches(descriptors_t, descriptors_t1, 0.6)
    np.testing.assert_array_equal(index_t, [0])
    np.testing.assert_array_equal(index_t1, [0])
    distances = np.linalg.norm(descriptors_t[0] - descriptors_t1, axis=1)
    assert ratios[0] == pytest.approx(np.sort(distances)[0] / np.sort(distances)[1], rel=1e-5)
    # a looser ratio accepts the ambiguous ones too
    index_t, _, _ = ratio_test_matches(descriptors_t, descriptors_t1, 0.99)
    assert len(index_t) > 1
    # fewer than two candidates: no ratio can be formed
    assert ratio_test_matches(descriptors_t, descriptors_t1[:1], 0.6)[0].size == 0


def test_ratio_threshold_controls_match_count(scene):
    strict = match_sift(
        scene["image_t"], scene["image_t1"], scene["mask_t"], config=SiftConfig(ratio=0.3)
    )
    default = match_sift(scene["image_t"], scene["image_t1"], scene["mask_t"])
    assert strict.stats["ratio"] < default.stats["ratio"]
    assert np.all(strict.distance_ratios < 0.3)
    assert np.all(default.distance_ratios < 0.6)


def test_conflicting_matches_all_deleted():
    keep = conflict_free(np.array([4, 2, 4, 0, 7, 7, 7]), 8)
    np.testing.assert_array_equal(keep, [False, True, False, True, False, False, False])
    assert conflict_free(np.zeros(0, int), 3).shape == (0,)


def _matches(points_t, points_t1):
    return SiftMatches(points_t, points_t1, np.full(len(points_t), 0.3), {})


def test_motion_filters(rng):
    points_t = rng.uniform(0, 100, (30, 2))
    motion = np.tile([10.0, 2.0], (30, 1))
    motion[20:25] = 0.0  # static background
    motion[25:27] = (60.0, 40.0)  # gross mismatches
    filtered = filter_by_motion(_matches(points_t, points_t + motion), SiftConfig())
    np.testing.assert_allclose(filtered.displacements, np.tile([10.0, 2.0], (23, 1)))
    assert filtered.stats["static"] == 25 and filtered.stats["displacement"] == 23
    # a nearly static object keeps its matches (mean below the static threshold)
    still = filter_by_motion(
        _matches(points_t, points_t + rng.normal(0, 0.2, (30, 2))), SiftConfig()
    )
    assert len(still) == 30


def test_geometric_and_pose_based_checks(rng):
    points_t = rng.uniform(0, 150, (40, 2))
    affine = _affine(4.0, 1.0, (8.0, 3.0), (75, 75))
    points_t1 = _apply(affine, points_t)
    points_t1[:4] += rng.choice([-1, 1], (4, 2)) * 7.0  # outliers the motion filters cannot see
    matches = _matches(points_t, points_t1)
    for model in ("homography", "affine", "fundamental"):
        kept = filter_by_reprojection(matches, threshold_px=2.0, geometric_model=model)
        assert kept.stats["geometric_check"] == model
        if model != "fundamental":  # the epipolar check cannot see errors along the epipolar line
            assert len(kept) == 36
            np.testing.assert_allclose(kept.points_t, points_t[4:])
        else:
            assert 36 <= len(kept) < 40
    # pose-based hook: array or callable of predicted positions
    predicted = _apply(affine, points_t)
    for hook in (predicted, lambda p: _apply(affine, p)):
        kept = filter_by_reprojection(matches, hook, threshold_px=2.0)
        assert len(kept) == 36 and kept.stats["reprojection"] == 36
    # too few matches for the model: nothing can be checked
    assert (
        filter_by_reprojection(matches.subset(slice(0, 3)), geometric_model="homography").stats[
            "geometric_check"
        ]
        == "skipped"
    )
    with pytest.raises(ShapeError, match="predicted_points_t1"):
        filter_by_reprojection(matches, predicted[:5])


def test_reject_reprojection_outliers(rng):
    pixels = rng.uniform(0, 100, (10, 2))
    corr = Correspondences(
        0, pixels, rng.normal(size=(10, 3)), 0, 1.0, "sift", info={"vertex_indices": np.arange(10)}
    )
    projected = pixels.copy()
    projected[[2, 5]] += 10.0
    kept = reject_reprojection_outliers(corr, projected, 3.0)
    assert len(kept) == 8
    np.testing.assert_array_equal(kept.info["vertex_indices"], [0, 1, 3, 4, 6, 7, 8, 9])


def test_vertex_transfer_distance_limit():
    matches = _matches(
        np.array([[10.0, 10.0], [50.0, 50.0]]), np.array([[13.0, 11.0], [52.0, 50.0]])
    )
    vertices = np.array([[11.0, 10.0], [50.0, 58.0], [10.0, 11.0]])
    visible = np.array([True, True, False])
    corr = sift_correspondences(
        matches, vertices, visible, np.eye(3), None, 0, SiftConfig(max_vertex_distance_px=5.0)
    )
    # the first keypoint goes to vertex 0 (vertex 2 is invisible); the second has no vertex within 5 px
    assert len(corr) == 1
    np.testing.assert_allclose(corr.pixels, [[14.0, 11.0]])
    np.testing.assert_array_equal(corr.info["vertex_indices"], [0])
    corr = sift_correspondences(
        matches, vertices, visible, np.eye(3), None, 0, SiftConfig(max_vertex_distance_px=9.0)
    )
    assert len(corr) == 2
    empty = sift_correspondences(matches, vertices, np.zeros(3, bool), np.eye(3))
    assert len(empty) == 0 and empty.cue == "sift"


def test_occluded_region_and_roi_mask(scene):
    occluded = np.zeros((SIZE, SIZE), bool)
    occluded[:, : SIZE // 2] = True
    matches = match_sift(scene["image_t"], scene["image_t1"], scene["mask_t"], occluded_t=occluded)
    assert len(matches) > 10 and np.all(matches.points_t[:, 0] >= SIZE // 2 - 0.5)
    # ROI-shaped mask gives the same result as the full mask
    roi = (SIZE // 2 - HALF, SIZE // 2 - HALF, SIZE // 2 + HALF, SIZE // 2 + HALF)
    full = match_sift(scene["image_t"], scene["image_t1"], scene["mask_t"])
    cropped = match_sift(
        scene["image_t"], scene["image_t1"], np.ones((2 * HALF, 2 * HALF), bool), roi_t=roi
    )
    np.testing.assert_allclose(cropped.points_t, full.points_t)
    np.testing.assert_allclose(cropped.points_t1, full.points_t1)
    # colour input is converted to grey
    colour = match_sift(
        np.repeat(scene["image_t"][..., None], 3, 2),
        np.repeat(scene["image_t1"][..., None], 3, 2),
        scene["mask_t"],
    )
    assert abs(len(colour) - len(full)) <= 0.1 * len(full)


def test_feature_cache_reuses_frame_t1(scene):
    cache = SiftFeatureCache()
    cue = SiftCue(SiftConfig(), cache)
    first = cue.match(scene["image_t"], scene["image_t1"], scene["mask_t"], key_t=0, key_t1=1)
    assert not first.stats["cache_hit"] and 1 in cache
    # next pair: frame 1 -> frame 1 shifted by 3 px; frame 1's features come from the cache
    shift = np.float32([[1, 0, 3], [0, 1, 0]])
    image_t2 = cv2.warpAffine(scene["image_t1"], shift, (SIZE, SIZE), borderMode=cv2.BORDER_REFLECT)
    mask_t1 = (
        cv2.warpAffine(scene["mask_t"].astype(np.float32), scene["affine"], (SIZE, SIZE)) > 0.5
    )
    mask_t1 = cv2.erode(mask_t1.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    cached = cue.match(scene["image_t1"], image_t2, mask_t1, key_t=1, key_t1=2)
    fresh = match_sift(scene["image_t1"], image_t2, mask_t1)
    assert cached.stats["cache_hit"]
    assert len(cached) >= 0.9 * len(fresh) and len(cached) >= 50
    np.testing.assert_allclose(
        cached.displacements, np.tile([3.0, 0.0], (len(cached), 1)), atol=0.6
    )


def test_bad_input():
    with pytest.raises(ConfigError, match="ratio"):
        SiftConfig(ratio=1.5)
    with pytest.raises(ConfigError, match="geometric_model"):
        SiftConfig(geometric_model="projective")
    with pytest.raises(ConfigError, match="max_displacement_factor"):
        SiftConfig(max_displacement_factor=0.5)
    image = np.zeros((40, 50), np.float32)
    with pytest.raises(ShapeError, match="image_t1"):
        match_sift(image, np.zeros((40, 51)), np.ones((40, 50), bool))
    with pytest.raises(ShapeError, match="mask_t"):
        match_sift(image, image, np.ones((30, 30), bool))
    with pytest.raises(ShapeError, match="image_t"):
        match_sift(np.zeros((40, 50, 2)), image, np.ones((40, 50), bool))
    with pytest.raises(ShapeError, match="visible_vertices"):
        sift_correspondences(
            SiftMatches.empty(), np.zeros((4, 2)), np.ones(3, bool), np.zeros((4, 3))
        )
    # an empty mask is no error: no matches
    assert len(match_sift(image, image, np.zeros((40, 50), bool))) == 0


def test_template_prior_narrows_frame_t1(scene):
    none = match_sift(scene["image_t"], scene["image_t1"], scene["mask_t"])
    config = SiftConfig(motion_prior="template")
    prior = match_sift(scene["image_t"], scene["image_t1"], scene["mask_t"], config=config)
    assert not none.stats["prior_used"]
    assert prior.stats["prior_used"] and not prior.stats["prior_retry"]
    # the centre of the object moves by (11, -7) (the affine map is about the image centre)
    np.testing.assert_allclose(prior.stats["prior_shift_px"], (11.0, -7.0), atol=2.0)
    # a smaller region of frame t+1 that still holds the moved object
    x0, y0, x1, y1 = prior.stats["region_t1"]
    corners = _apply(scene["affine"], np.array([[64.0, 64], [192, 64], [64, 192], [192, 192]]))
    assert x0 <= corners[:, 0].min() and x1 >= corners[:, 0].max()
    assert y0 <= corners[:, 1].min() and y1 >= corners[:, 1].max()
    assert prior.stats["keypoints_t1"] < 0.85 * none.stats["keypoints_t1"]
    assert len(prior) >= 0.95 * len(none)
    error = np.linalg.norm(_apply(scene["affine"], prior.points_t) - prior.points_t1, axis=1)
    assert np.median(error) < 0.3 and np.all(error < SiftConfig().reprojection_threshold_px)
    # too few matches in the narrowed region: frame t+1 is searched again in the whole region
    retry = match_sift(
        scene["image_t"],
        scene["image_t1"],
        scene["mask_t"],
        config=SiftConfig(motion_prior="template", prior_min_matches=10**6),
    )
    assert retry.stats["prior_retry"]
    np.testing.assert_allclose(retry.points_t1, none.points_t1)
    # an untrusted correlation (threshold above any score): the whole region
    untrusted = match_sift(
        scene["image_t"],
        scene["image_t1"],
        scene["mask_t"],
        config=SiftConfig(motion_prior="template", prior_min_score=1.0),
    )
    assert not untrusted.stats["prior_used"]
    np.testing.assert_allclose(untrusted.points_t1, none.points_t1)


def test_predict_translation_known_shift(rng):
    image = _texture(rng, 160, 200).astype(np.uint8)
    shifted = np.roll(image, (-9, 14), axis=(0, 1))  # content moves by dx = 14, dy = -9
    box = (60, 50, 130, 110)
    mask = np.ones((60, 70), bool)
    mask[:20, :20] = False
    shift, score = predict_translation(image, shifted, box, mask, (20, 10, 170, 150), 4)
    np.testing.assert_allclose(shift, (14.0, -9.0), atol=1.5)
    assert score > 0.7
    # a patch too small for the reduced resolution: no estimate
    shift, score = predict_translation(
        image, shifted, (60, 50, 80, 70), mask[:20, :20], (20, 10, 170, 150), 4
    )
    assert shift is None and np.isnan(score)


def test_prior_config_validation():
    with pytest.raises(ConfigError, match="motion_prior"):
        SiftConfig(motion_prior="flow")
    with pytest.raises(ConfigError, match="prior_downsample"):
        SiftConfig(prior_downsample=0)
    with pytest.raises(ConfigError, match="prior_margin_px"):
        SiftConfig(prior_margin_px=-1.0)
    with pytest.raises(ConfigError, match="prior_min_score"):
        SiftConfig(prior_min_score=2.0)


def test_template_prior_region_serves_the_cache(scene):
    # frame t+1's features come from the narrowed region; they still cover the object there
    config = SiftConfig(motion_prior="template")
    cue = SiftCue(config, SiftFeatureCache())
    first = cue.match(scene["image_t"], scene["image_t1"], scene["mask_t"], key_t=0, key_t1=1)
    assert first.stats["prior_used"] and 1 in cue.cache
    mask_t1 = (
        cv2.warpAffine(scene["mask_t"].astype(np.float32), scene["affine"], (SIZE, SIZE)) > 0.5
    )
    shift = np.float32([[1, 0, 3], [0, 1, 0]])
    image_t2 = cv2.warpAffine(scene["image_t1"], shift, (SIZE, SIZE), borderMode=cv2.BORDER_REFLECT)
    cached = cue.match(scene["image_t1"], image_t2, mask_t1, key_t=1, key_t1=2)
    fresh = match_sift(scene["image_t1"], image_t2, mask_t1, config=config)
    assert cached.stats["cache_hit"] and not fresh.stats["cache_hit"]
    assert len(cached) >= 0.9 * len(fresh) and len(cached) >= 50
    np.testing.assert_allclose(
        cached.displacements, np.tile([3.0, 0.0], (len(cached), 1)), atol=0.6
    )


def test_silhouette_search_mask_keeps_what_the_object_can_reach():
    box_mask = np.zeros((40, 40), bool)
    box_mask[10:30, 10:30] = True  # a 20 x 20 square inside its 40 x 40 box at (100, 50)
    region = (90, 40, 150, 100)
    mask = silhouette_search_mask((100, 50, 140, 90), box_mask, region, (5.0, 0.0), 6.0)
    assert mask.shape == (60, 60)
    # the square moved by 5 px in x: region pixels (x - 90, y - 40) of its corners and centre
    assert mask[20 + 10, 15 + 10 + 10] and mask[20, 25] and mask[39, 44]
    # within 6 px of the moved square (x 115..134, y 60..79 in the image)
    assert mask[60 - 40, 109 - 90] and not mask[60 - 40, 108 - 90]
    assert mask[85 - 40, 120 - 90] and not mask[86 - 40, 120 - 90]
    # the box's corner region, farther than 6 px from the square diagonally
    assert not mask[60 - 40 - 5, 115 - 90 - 5]
    assert mask.mean() < 0.5


def test_frame_t1_searched_only_near_the_silhouette(scene):
    config = SiftConfig(roi_margin_px=20)
    disc = np.hypot(*np.mgrid[-128:128, -128:128]) < 60  # a disc, unlike its box
    image_t1 = np.where(disc, scene["image_t1"], scene["background"])
    box = match_sift(scene["image_t"], image_t1, disc, config=replace(config, search_shape="box"))
    shaped = match_sift(scene["image_t"], image_t1, disc, config=config)
    assert shaped.stats["keypoints_t1"] < 0.9 * box.stats["keypoints_t1"]
    assert len(shaped) >= 0.9 * len(box) and len(shaped) >= 20


def test_cache_serves_a_region_slightly_beyond_the_searched_one(scene):
    cache = SiftFeatureCache()
    cue = SiftCue(SiftConfig(roi_margin_px=10), cache)
    cue.match(scene["image_t"], scene["image_t1"], scene["mask_t"], key_t=0, key_t1=1)
    searched = cache.get(1)
    assert searched.coverage is not None and searched.coverage.shape == (
        searched.roi[3] - searched.roi[1],
        searched.roi[2] - searched.roi[0],
    )
    image_t2 = np.roll(scene["image_t1"], 3, axis=1)
    # frame 1's object region: the moved square, 12 px wider on the right than what was
    # searched around the old square (an edge strip of under 5 % of its pixels)
    mask_t1 = np.zeros_like(scene["mask_t"])
    x0, y0, x1, y1 = searched.roi
    mask_t1[y0 + 12 : y1 - 12, x0 + 12 : x1 + 2] = True
    fraction = 1 - (x1 + 2 - x1) / (x1 + 2 - x0 - 12)
    assert fraction > 0.95
    cached = cue.match(scene["image_t1"], image_t2, mask_t1, key_t=1, key_t1=2)
    assert cached.stats["cache_hit"]
    assert len(cached) >= 20
    np.testing.assert_allclose(
        cached.displacements, np.tile([3.0, 0.0], (len(cached), 1)), atol=0.6
    )
    # far beyond the searched region: detected afresh
    mask_far = np.zeros_like(mask_t1)
    mask_far[y0 + 12 : y1 - 12, x0 + 40 : min(x1 + 40, SIZE)] = True
    fresh = cue.match(scene["image_t1"], image_t2, mask_far, key_t=1, key_t1=2)
    assert not fresh.stats["cache_hit"]


def test_a_low_contrast_object_keeps_its_keypoints(scene):
    # Lowe's contrast threshold is absolute: a dark, dull object (here its texture at a quarter
    # of the contrast, grey spread 7) loses most keypoints to it. Scaled by the object's own
    # spread below ``contrast_reference_std`` the dull object keeps most of its correct matches;
    # objects of ordinary contrast keep the absolute threshold. Measured correct matches,
    # absolute / relative: dull 0 / 208, as given (spread 28) 261 / 261.
    from cuetrack.cues.sift import object_contrast_threshold

    mask = scene["mask_t"]
    mask_t1 = cv2.warpAffine(mask.astype(np.float32), scene["affine"], (SIZE, SIZE)) > 0.5
    mean = float(scene["texture"].mean())

    def pair(gain, level):
        # the object's texture at `gain` times its contrast about grey `level`
        t, t1 = scene["image_t"], scene["image_t1"]
        a = np.where(mask, np.clip(level + gain * (t - mean), 0, 255), t)
        b = np.where(mask_t1, np.clip(level + gain * (t1 - mean), 0, 255), t1)
        return a.astype(np.float32), b.astype(np.float32)

    absolute = SiftConfig(contrast_reference_std=0.0)
    counts = {}
    for contrast, (gain, level) in {"dull": (0.25, 40.0), "full": (1.0, mean)}.items():
        a, b = pair(gain, level)
        for name, config in (("absolute", absolute), ("relative", SiftConfig())):
            matches = match_sift(a, b, mask, config=config)
            moved = _apply(scene["affine"], matches.points_t)
            error = np.linalg.norm(moved - matches.points_t1, axis=1)
            counts[name, contrast] = int(np.count_nonzero(error < 1.0))
    assert counts["absolute", "dull"] < 0.5 * counts["absolute", "full"]
    assert counts["relative", "dull"] > 0.7 * counts["absolute", "full"]
    assert counts["relative", "full"] == counts["absolute", "full"]
    # the threshold itself: scaled by spread / 25 below a spread of 25, at least a quarter of it
    roi = (0, 0, SIZE, SIZE)
    full, _ = pair(1.0, mean)
    half, _ = pair(0.5, mean)
    assert 25 < float(full[mask].std()) < 40
    assert object_contrast_threshold(full, roi, mask, SiftConfig()) == 0.04
    spread = float(half[mask].std())
    assert 10 < spread < 20
    threshold = object_contrast_threshold(half, roi, mask, SiftConfig())
    assert threshold == pytest.approx(0.04 * spread / 25.0)
    flat = np.full((SIZE, SIZE), 30.0)
    assert object_contrast_threshold(flat, roi, mask, SiftConfig()) == pytest.approx(0.01)
    assert object_contrast_threshold(flat, roi, mask, absolute) == 0.04
    for bad in ({"contrast_reference_std": -1.0}, {"contrast_reference_std": float("nan")},
                {"min_contrast_factor": 0.0}, {"min_contrast_factor": 1.5}):
        with pytest.raises(ConfigError):
            SiftConfig(**bad)
