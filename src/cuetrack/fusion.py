"""Adaptive weighting of the cues, paper Section V.

- Contour correspondences: weight 1 each; n_C of them.
- SIFT matches: weight 0.002 * n_C each.
- Optical flow: w_i = c_i * n_C / n_OF, so the flow as a whole weighs about as much as the
  contour where its confidence c is about 1 (Eq. 8 sets the scale of c).
- In the prediction step (no contour yet) n_C is replaced by n_OF: w_i = c_i.

``flow_weight_factor`` (paper: 1) scales the flow relative to the contour, so it applies only
when contour correspondences are present; in the prediction step it would merely trade the
flow against SIFT. Measured on running-4cam (320x240, 4 cameras, all cues, 16 frames at
120 fps): factor 1 -> knee/elbow error 0.60/6.45 deg, factor 3 -> 0.79/2.39 deg (the flow holds
the arms where the silhouette hardly changes along a shoulder/elbow combination); applied in
the prediction step too, factor 3 broke tracking at 24 fps (knees 2.8 -> 17 deg, with a
3-pass prediction). On two cameras at 200x150 the same factor made the knees worse
(1.9 -> 4.9 deg) without helping the elbows, so the default stays the paper's 1. On rigid
objects no factor wins either: on the RBOT-style set (4 objects, 100 frames, success rate in %
at S = 1 / 2 / 3 / 4), factor 1 -> 3 -> 10 took the occlusion variant from 90.2 / 86.7 / 81.1 /
72.9 to 90.9 / 88.3 / 85.6 / 75.0 and 93.2 / 88.3 / 84.1 / 70.8, but the noisy variant from
99.5 / 98.5 / 94.7 / 87.5 to 99.5 / 96.4 / 91.7 / 81.2 and 98.7 / 94.9 / 87.9 / 74.0 (regular
and dynamic light: up to 3 points lower). With factor 1 the flow's total weight
there (its mean confidence c times n_C) is 4-16 % of the contour's, 2 % on the noisy variant
(medians per run at S = 1): the contour carries the refinement.

Counts are totals over all cameras, as the paper's single least-squares sum implies
(``flow_normalisation="global"``, the default).

Per-segment normalisation (``flow_normalisation="segment"``, not in the paper): for articulated
models the counts are taken per body segment k, and the flow of segment k as a whole weighs
``flow_weight_factor * n_C,k`` (w_i = c_i * n_C,k / sum_{j in k} c_j), so that on a thin limb,
where the flow's confidence is low (motion discontinuities all around it raise the energy of
Eq. 8) and few contour pixels constrain a joint, the flow is not swamped by the contour.
Measured on the 120 fps sequence above: 1.21/1.89 deg (knees/elbows) against 0.60/6.45 for the
global counts; the legs' flow, less accurate than the arms', gains as much weight as theirs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cuetrack.correspondences import Correspondences
from cuetrack.errors import ConfigError

_NORMALISATIONS = ("global", "segment")


@dataclass(frozen=True, kw_only=True)
class FusionConfig:
    """Weights of Section V.

    Parameters
    ----------
    sift_weight_factor : float
        Each SIFT match weighs ``sift_weight_factor * n_C`` (paper: 0.002).
    flow_weight_factor : float
        Flow weights are ``c_i * flow_weight_factor * n_C / n_OF`` (paper: 1); not applied in
        the prediction step (no contour correspondences), where the flow weights are c_i.
    contour_weight : float
        Weight of each contour correspondence (paper: 1).
    flow_normalisation : {"global", "segment"}
        ``"global"``: n_C and n_OF are totals over the whole model and all cameras (paper).
        ``"segment"``: per segment k, the flow's total weight is ``flow_weight_factor * n_C,k``
        (confidences normalised within the segment); segments without contour correspondences
        keep the global weights. Only used when contour correspondences are present.
    """

    sift_weight_factor: float = 0.002
    flow_weight_factor: float = 1.0
    contour_weight: float = 1.0
    flow_normalisation: str = "global"

    def __post_init__(self):
        for name in ("sift_weight_factor", "flow_weight_factor", "contour_weight"):
            value = getattr(self, name)
            if not value >= 0:
                raise ConfigError(f"expected a non-negative number for `{name}`, got {value!r}")
        if self.flow_normalisation not in _NORMALISATIONS:
            raise ConfigError(
                f"expected one of {_NORMALISATIONS} for `flow_normalisation`, "
                f"got {self.flow_normalisation!r}"
            )


def _segment_flow_scales(contour, flow, global_scale: float, factor: float) -> np.ndarray:
    """(S,) multiplier of the flow confidences of each segment id (``"segment"`` mode)."""
    num = 1 + max(
        int(c.segment_ids.max()) for c in list(contour) + list(flow) if len(c)
    )
    n_contour = np.zeros(num)
    confidence = np.zeros(num)
    for c in contour:
        if len(c):
            n_contour += np.bincount(c.segment_ids, minlength=num)
    for c in flow:
        if len(c):
            confidence += np.bincount(c.segment_ids, weights=c.weights, minlength=num)
    scales = np.full(num, global_scale)
    ok = (n_contour > 0) & (confidence > 0)
    scales[ok] = factor * n_contour[ok] / confidence[ok]
    return scales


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
        factor = config.flow_weight_factor if n_contour > 0 else 1.0
        scale = factor * reference / n_flow
        if config.flow_normalisation == "segment" and n_contour > 0:
            scales = _segment_flow_scales(
                contour, flow, scale, config.flow_weight_factor * config.contour_weight
            )
            for c in flow:
                if len(c):
                    out.append(c.with_weights(c.weights * scales[c.segment_ids]))
        else:
            for c in flow:
                out.append(c.with_weights(c.weights * scale))
    sift_weight = config.sift_weight_factor * reference if reference > 0 else 1.0
    for c in sift:
        out.append(c.with_weights(sift_weight))
    return [c for c in out if len(c)]
