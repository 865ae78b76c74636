import numpy as np
import pytest

from cuetrack.correspondences import Correspondences
from cuetrack.errors import ConfigError, InputError, ShapeError
from cuetrack.fusion import FusionConfig, fuse


def _corr(n, cue, weight=1.0, camera=0):
    return Correspondences(camera, np.zeros((n, 2)), np.zeros((n, 3)), 0, weight, cue)


def test_section_v_weights():
    contour = [_corr(300, "contour", 5.0), _corr(100, "contour", 5.0, camera=1)]
    flow = [_corr(200, "flow", 0.5)]
    sift = [_corr(10, "sift")]
    out = {c.cue + str(c.camera_index): c for c in fuse(contour, flow, sift)}
    assert np.all(out["contour0"].weights == 1.0)
    n_c, n_of = 400, 200
    assert np.allclose(out["flow0"].weights, 0.5 * n_c / n_of)
    assert np.allclose(out["sift0"].weights, 0.002 * n_c)
    # Flow as a whole weighs c * n_C: equal to the contour when c = 1.
    assert out["flow0"].total_weight == pytest.approx(0.5 * n_c)


def test_prediction_step_uses_flow_count():
    out = fuse([], [_corr(50, "flow", 1.0)], [_corr(4, "sift")])
    flow, sift = out
    assert np.allclose(flow.weights, 1.0)
    assert np.allclose(sift.weights, 0.002 * 50)


def test_subset_keeps_per_row_info_aligned():
    corr = Correspondences(
        0,
        np.arange(8.0).reshape(4, 2),
        np.zeros((4, 3)),
        0,
        1.0,
        "contour",
        info={"lengths": np.array([0.5, 1.5, 2.5, 3.5]), "num_dropped": 7, "table": np.zeros(3)},
    )
    for index in (np.array([False, True, False, True]), np.array([3, 1])):
        part = corr.subset(index)
        assert np.array_equal(part.pixels[:, 0], corr.pixels[index, 0])
        assert np.array_equal(part.info["lengths"], corr.info["lengths"][index])
        assert part.info["num_dropped"] == 7 and part.info["table"].shape == (3,)
    assert len(corr.info["lengths"]) == 4  # the original is left alone


def test_config_and_record_validation():
    with pytest.raises(ConfigError, match="sift_weight_factor"):
        FusionConfig(sift_weight_factor=-1)
    with pytest.raises(ShapeError, match="points_model"):
        Correspondences(0, np.zeros((3, 2)), np.zeros((2, 3)), 0, 1.0)
    with pytest.raises(InputError, match="finite"):
        Correspondences(0, [[np.nan, 0]], [[0, 0, 0]], 0, 1.0)
    with pytest.raises(ShapeError, match="non-negative"):
        Correspondences(0, [[0, 0]], [[0, 0, 0]], 0, -1.0)


def test_flow_weight_factor_only_against_the_contour():
    config = FusionConfig(flow_weight_factor=3.0)
    # Prediction step: no contour, flow weights are the confidences c_i.
    flow, sift = fuse([], [_corr(50, "flow", 0.4)], [_corr(4, "sift")], config)
    assert np.allclose(flow.weights, 0.4)
    assert np.allclose(sift.weights, 0.002 * 50)
    # Refinement: the factor scales the flow against the contour.
    out = {c.cue: c for c in fuse([_corr(100, "contour")], [_corr(50, "flow", 0.4)], [], config)}
    assert np.allclose(out["flow"].weights, 0.4 * 3.0 * 100 / 50)


def _segment_corr(segments, cue, weights, camera=0):
    segments = np.asarray(segments)
    n = segments.size
    return Correspondences(camera, np.zeros((n, 2)), np.zeros((n, 3)), segments, weights, cue)


def test_segment_normalisation():
    contour = [_segment_corr([0] * 30 + [1] * 10, "contour", 1.0)]
    confidences = np.array([0.5] * 20 + [0.1, 0.3] * 5 + [0.8] * 4)
    flow = [
        _segment_corr([0] * 20 + [1] * 10, "flow", confidences[:30]),
        _segment_corr([2] * 4, "flow", confidences[30:], camera=1),
    ]
    config = FusionConfig(flow_normalisation="segment", flow_weight_factor=2.0)
    out = fuse(contour, flow, [], config)
    weights = np.concatenate([c.weights for c in out if c.cue == "flow"])
    segments = np.concatenate([c.segment_ids for c in out if c.cue == "flow"])
    # Each segment's flow weighs factor * n_C,k; relative confidences are kept.
    assert weights[segments == 0].sum() == pytest.approx(2.0 * 30)
    assert weights[segments == 1].sum() == pytest.approx(2.0 * 10)
    assert weights[segments == 1][1] / weights[segments == 1][0] == pytest.approx(3.0)
    # A segment without contour keeps the global weights c_i * factor * n_C / n_OF.
    assert np.allclose(weights[segments == 2], 0.8 * 2.0 * 40 / 34)
    # The prediction step is unaffected by the mode.
    plain = fuse([], flow, [], FusionConfig())
    segmented = fuse([], flow, [], config)
    for a, b in zip(plain, segmented):
        np.testing.assert_array_equal(a.weights, b.weights)
    with pytest.raises(ConfigError, match="flow_normalisation"):
        FusionConfig(flow_normalisation="limb")
