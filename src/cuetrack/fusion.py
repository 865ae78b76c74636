"""Adaptive weighting of the cues, paper Section V.

- Contour correspondences: weight 1 each; n_C of them.
- SIFT matches: weight 0.002 * n_C each.
- Optical flow: w_i = c_i * n_C / n_OF, so the flow as a whole weighs about as much as the
  contour where its confidence c is about 1 (Eq. 8 sets the scale of c).
- In the prediction step (no contour yet) n_C is replaced by n_OF.

Counts are totals over all cameras, as the paper's single least-squares sum implies.
"""

from __future__ import annotations

from dataclasses import dataclass

from cuetrack.correspondences import Correspondences
from cuetrack.errors import ConfigError


@dataclass(frozen=True, kw_only=True)
class FusionConfig:
    """Weights of Section V.

    Parameters
    ----------
    sift_weight_factor : float
        Each SIFT match weighs ``sift_weight_factor * n_C`` (paper: 0.002).
    flow_weight_factor : float
        Flow weights are ``c_i * flow_weight_factor * n_C / n_OF`` (paper: 1).
    contour_weight : float
        Weight of each contour correspondence (paper: 1).
    """

    sift_weight_factor: float = 0.002
    flow_weight_factor: float = 1.0
    contour_weight: float = 1.0

    def __post_init__(self):
        for name in ("sift_weight_factor", "flow_weight_factor", "contour_weight"):
            value = getattr(self, name)
            if not value >= 0:
                raise ConfigError(f"expected a non-negative number for `{name}`, got {value!r}")


def fuse(
    contour: list[Correspondences],
    flow: list[Correspondences],
    sift: list[Correspondences],
    config: FusionConfig = FusionConfig(),
) -> list[Correspondences]:
    """Weight every cue's correspondences (Section V) and return them as one list.

    ``flow`` records must carry their confidence c(x) (Eq. 8) as weights; ``contour`` and
    ``sift`` weights are replaced. With no contour correspondences (the prediction step)
    n_C is replaced by n_OF; with neither, SIFT matches get weight 1.
    """
    n_contour = sum(len(c) for c in contour)
    n_flow = sum(len(c) for c in flow)
    reference = n_contour if n_contour > 0 else n_flow
    out: list[Correspondences] = []
    for c in contour:
        out.append(c.with_weights(config.contour_weight))
    if n_flow:
        scale = config.flow_weight_factor * reference / n_flow
        for c in flow:
            out.append(c.with_weights(c.weights * scale))
    sift_weight = config.sift_weight_factor * reference if reference > 0 else 1.0
    for c in sift:
        out.append(c.with_weights(sift_weight))
    return [c for c in out if len(c)]
