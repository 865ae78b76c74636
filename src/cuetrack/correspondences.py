"""2D-3D point correspondences: the one currency between cues, fusion and the solver.

Every cue (contour matching, optical flow, SIFT) produces a :class:`Correspondences`
record; fusion (Section V) sets the weights; the solver (Eqs. 4-5) turns any list of
them, from any number of cameras, into a pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from cuetrack.errors import ShapeError, check_array


@dataclass(frozen=True)
class Correspondences:
    """Pixels in one camera matched to model points.

    Attributes
    ----------
    camera_index : int
        Index of the camera in the rig.
    pixels : (N, 2) float
        Image positions ``(x, y)`` in the camera's raw (distorted) image, pixel centres at
        integers.
    points_model : (N, 3) float
        Model points in the rest-pose model frame (all joint angles zero), metres. A point on
        segment ``k`` moves by the forward kinematics of Eq. (2) for that segment.
    segment_ids : (N,) int
        Segment of each model point (0 = root; always 0 for rigid models).
    weights : (N,) float
        Non-negative weights (inverse variances), Section V.
    cue : str
        Which cue produced them: ``"contour"``, ``"flow"``, ``"sift"``, ...
    """

    camera_index: int
    pixels: np.ndarray
    points_model: np.ndarray
    segment_ids: np.ndarray
    weights: np.ndarray
    cue: str = "unknown"
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        pixels = check_array(self.pixels, (None, 2), "pixels")
        n = pixels.shape[0]
        points = check_array(self.points_model, (n, 3), "points_model")
        segments = np.asarray(self.segment_ids)
        if segments.ndim == 0:
            segments = np.full(n, int(segments), dtype=np.int64)
        segments = check_array(segments, (n,), "segment_ids", dtype=np.int64)
        weights = np.asarray(self.weights, dtype=np.float64)
        if weights.ndim == 0:
            weights = np.full(n, float(weights))
        weights = check_array(weights, (n,), "weights")
        if np.any(weights < 0):
            raise ShapeError("expected non-negative values for `weights`, got negative ones")
        object.__setattr__(self, "pixels", pixels)
        object.__setattr__(self, "points_model", points)
        object.__setattr__(self, "segment_ids", segments)
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "camera_index", int(self.camera_index))

    def __len__(self) -> int:
        return self.pixels.shape[0]

    @property
    def total_weight(self) -> float:
        return float(self.weights.sum())

    def with_weights(self, weights) -> Correspondences:
        """A copy with new weights (scalar or (N,))."""
        return replace(self, weights=np.broadcast_to(np.asarray(weights, float), (len(self),)).copy())

    def subset(self, index) -> Correspondences:
        """A copy keeping the rows selected by a boolean mask or index array; arrays in ``info``
        with one entry per row are subset alike, other entries kept."""
        rows = (len(self),)
        info = {
            key: value[index] if isinstance(value, np.ndarray) and value.shape[:1] == rows else value
            for key, value in self.info.items()
        }
        return replace(
            self,
            pixels=self.pixels[index],
            points_model=self.points_model[index],
            segment_ids=self.segment_ids[index],
            weights=self.weights[index],
            info=info,
        )

    @staticmethod
    def empty(camera_index: int = 0, cue: str = "unknown") -> Correspondences:
        return Correspondences(camera_index, np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0, int), np.zeros(0), cue)
