"""Tracker configuration: cue switches and one nested config per stage.

A YAML config file maps onto :class:`TrackerConfig` 1:1 (see ``cuetrack track --print-config``
for every key with its default). Defaults follow the paper; where the paper is silent, the
choice and its measurement are documented on the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from cuetrack.cues.flow import FlowConfig
from cuetrack.cues.occlusion import OcclusionConfig
from cuetrack.cues.region import RegionConfig
from cuetrack.cues.sift import SiftConfig
from cuetrack.errors import ConfigError
from cuetrack.fusion import FusionConfig
from cuetrack.solver import SolverConfig

CUES = ("region", "flow", "sift")


@dataclass(frozen=True, kw_only=True)
class TrackerConfig:
    """Everything the tracker needs besides the model and the cameras.

    Parameters
    ----------
    cues : tuple of str
        Any of ``"region"``, ``"flow"``, ``"sift"`` (paper Tables I-II combine them).
    occlusion_detection : bool
        Appearance-model occlusion detection (III-C) for the motion cues.
    max_refinement_iter : int
        Upper bound on render -> level set -> match -> solve rounds per frame (step 5).
    refinement_tol : float
        Stop refining when the mean vertex motion of one round is below this fraction of the
        model's diameter.
    roi_margin_px : int
        Margin around the projected model for every region of interest.
    region_grey : bool
        Feed grey instead of colour images to the region cue.
    min_sift_for_flow_guess : int
        With at least this many SIFT matches, their pose seeds the optical flow (the projected
        model motion is the flow's initial value). Not in the paper; it extends the flow's reach
        to motions beyond its coarse-to-fine capture range.
    outlier_threshold_px : float
        Motion correspondences whose reprojection error after the prediction exceeds
        max(this, median + 3 robust sigmas) are dropped and the pose re-solved (the paper does this
        for SIFT; here it applies to flow too).
    lost_agreement_threshold : float
        The lost-track detector fires when the agreement between the segmented region and the
        projected silhouette (IoU, averaged over cameras) falls below this.
    """

    cues: tuple = CUES
    occlusion_detection: bool = True
    max_refinement_iter: int = 8
    refinement_tol: float = 5e-4
    roi_margin_px: int = 24
    region_grey: bool = False
    min_sift_for_flow_guess: int = 8
    outlier_threshold_px: float = 3.0
    lost_agreement_threshold: float = 0.5
    region: RegionConfig = field(default_factory=RegionConfig)
    flow: FlowConfig = field(default_factory=FlowConfig)
    sift: SiftConfig = field(default_factory=SiftConfig)
    occlusion: OcclusionConfig = field(default_factory=OcclusionConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)

    def __post_init__(self):
        cues = tuple(self.cues)
        unknown = [c for c in cues if c not in CUES]
        if unknown or not cues:
            raise ConfigError(f"expected a non-empty subset of {list(CUES)} for `cues`, got {list(cues)}")
        object.__setattr__(self, "cues", cues)
        if self.max_refinement_iter < 1:
            raise ConfigError(f"expected max_refinement_iter >= 1, got {self.max_refinement_iter}")
        if not self.refinement_tol > 0:
            raise ConfigError(f"expected refinement_tol > 0, got {self.refinement_tol}")

    def with_cues(self, cues) -> "TrackerConfig":
        if isinstance(cues, str):
            cues = [c.strip() for c in cues.split(",") if c.strip()]
        return replace(self, cues=tuple(cues))
