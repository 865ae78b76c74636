"""Several known objects tracked together, each a known occluder of the others (not in the paper).

The paper tracks one object and finds occluders from its appearance model (Section III-C).
When the occluding objects are known too, as in RBOT's occlusion variant tracked the way its
authors and later trackers (SRT3D, ICG) report "modeled occlusion", each object can be tracked
with the others' projections hiding what they cover: contour correspondences along an occluder's
outline, the region term under it, flow and SIFT matches landing on it and the appearance
models' learning there are left out (:meth:`cuetrack.tracking.tracker.Tracker.step`,
``occluders``).

Each object has its own :class:`~cuetrack.tracking.tracker.Tracker` (the same cameras, its own
config). A frame is tracked object by object, nearest the first camera first (by the depth of
the object's origin at its last pose): an object tracked later sees the earlier ones at their
new poses, so an object behind another is tracked against where its occluder is now; an object
tracked earlier sees the later ones at their last poses.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cuetrack.camera import Camera
from cuetrack.errors import InputError
from cuetrack.geometry.chain import Pose
from cuetrack.model.mesh import Model
from cuetrack.tracking.config import TrackerConfig
from cuetrack.tracking.tracker import FrameResult, Tracker


class MultiObjectTracker:
    """Track several known objects through the same cameras, each hiding what it covers of the others.

    Parameters
    ----------
    models : sequence of Model
        The objects, rigid or articulated.
    cameras : sequence of Camera
        Calibrated cameras shared by all objects.
    config : TrackerConfig or sequence of TrackerConfig, optional
        One config for all objects, or one per object; default ``TrackerConfig()``.

    Examples
    --------
    >>> tracker = MultiObjectTracker([box, bottle], cameras)            # doctest: +SKIP
    >>> tracker.start(first_images, [box_pose, bottle_pose])            # doctest: +SKIP
    >>> results = tracker.step(next_images)  # one FrameResult per object  # doctest: +SKIP
    """

    def __init__(self, models: Sequence[Model], cameras: Sequence[Camera], config=None):
        models = list(models)
        if not models:
            raise InputError("expected at least one model for `models`, got none")
        for index, model in enumerate(models):
            if not isinstance(model, Model):
                raise InputError(f"expected a Model for `models[{index}]`, got {type(model).__name__}")
        if config is None or isinstance(config, TrackerConfig):
            configs = [config or TrackerConfig()] * len(models)
        else:
            configs = list(config)
            if len(configs) != len(models) or not all(isinstance(c, TrackerConfig) for c in configs):
                raise InputError(
                    f"expected a TrackerConfig or one per model ({len(models)}) for `config`, got {config!r}"
                )
        self.trackers = [Tracker(model, cameras, c) for model, c in zip(models, configs)]

    # -- state ----------------------------------------------------------------------------
    @property
    def poses(self) -> list[Pose | None]:
        """Each object's current pose (None before :meth:`start`)."""
        return [t.pose for t in self.trackers]

    def __len__(self) -> int:
        return len(self.trackers)

    def _occluders_of(self, index: int, poses: Sequence[Pose | None]) -> list[tuple[Model, Pose]]:
        """The other objects at the given poses, as ``Tracker`` occluders."""
        return [
            (t.model, pose) for k, (t, pose) in enumerate(zip(self.trackers, poses)) if k != index and pose is not None
        ]

    def _near_to_far(self, poses: Sequence[Pose]) -> list[int]:
        """Object indices by the depth of their origins in the first camera, nearest first."""
        camera = self.trackers[0].input_cameras[0]
        depths = [(camera.world2camera @ pose.object2world[:, 3])[2] for pose in poses]
        return [int(i) for i in np.argsort(depths, kind="stable")]

    # -- tracking -------------------------------------------------------------------------
    def start(
        self, images, poses: Sequence[Pose], frame: int = 0, refine: bool | None = None
    ) -> list[FrameResult]:
        """Initialise every object on the first frame with its known pose (see
        :meth:`Tracker.start`, also for ``refine``; each learns its appearance where no other
        object hides it)."""
        poses = list(poses)
        if len(poses) != len(self.trackers):
            raise InputError(f"expected one pose per model ({len(self.trackers)}) for `poses`, got {len(poses)}")
        for index, pose in enumerate(poses):
            if not isinstance(pose, Pose):
                raise InputError(f"expected a Pose for `poses[{index}]`, got {type(pose).__name__}")
        results: list[FrameResult | None] = [None] * len(self.trackers)
        for k in self._near_to_far(poses):  # the later ones see the earlier ones' (refined) poses
            results[k] = self.trackers[k].start(images, poses[k], frame, refine=refine,
                                                occluders=self._occluders_of(k, poses))
            poses[k] = results[k].pose
        return results

    def step(self, images) -> list[FrameResult]:
        """Track one new frame for every object; returns one result per object, in the models'
        order. Objects are tracked nearest first (module docstring)."""
        if any(t.pose is None for t in self.trackers):
            raise InputError("expected start() before step()")
        poses = self.poses
        results: list[FrameResult | None] = [None] * len(self.trackers)
        for k in self._near_to_far(poses):
            results[k] = self.trackers[k].step(images, occluders=self._occluders_of(k, poses))
            poses[k] = results[k].pose
        return results

    def reset(self, index: int, images, pose: Pose, frame: int) -> FrameResult:
        """Restart object ``index`` from a known pose (the RBOT protocol after its failure), the
        others at their current poses hiding what they cover."""
        if not 0 <= int(index) < len(self.trackers):
            raise InputError(f"expected an object index in 0..{len(self.trackers) - 1} for `index`, got {index}")
        index = int(index)
        return self.trackers[index].reset(images, pose, frame, occluders=self._occluders_of(index, self.poses))

    def close(self) -> None:
        """Release every tracker's worker threads."""
        for tracker in self.trackers:
            tracker.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
