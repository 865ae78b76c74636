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


def test_config_and_record_validation():
    with pytest.raises(ConfigError, match="sift_weight_factor"):
        FusionConfig(sift_weight_factor=-1)
    with pytest.raises(ShapeError, match="points_model"):
        Correspondences(0, np.zeros((3, 2)), np.zeros((2, 3)), 0, 1.0)
    with pytest.raises(InputError, match="finite"):
        Correspondences(0, [[np.nan, 0]], [[0, 0, 0]], 0, 1.0)
    with pytest.raises(ShapeError, match="non-negative"):
        Correspondences(0, [[0, 0]], [[0, 0, 0]], 0, -1.0)
