"""Several known objects tracked together, each a known occluder of the others (not in the paper).

The paper tracks one object and finds occluders from its appearance model (Section III-C).
When the occluding objects are known too, as in RBOT's occlusion variant evaluated with its
squirrel tracked alongside (the "modeled" occlusion runs of SRT3D's RBOT evaluation), each
object can be tracked with the others' projections hiding what they cover: contour
correspondences along an occluder's outline, the region term under it, flow and SIFT matches
landing on it and the appearance models' learning there are left out
(:meth:`cuetrack.tracking.tracker.Tracker.step`, ``occluders``).

Each object has its own :class:`~cuetrack.tracking.tracker.Tracker` (the same cameras, its own
config). A frame is tracked object by object, nearest the first camera first (by the depth of
the object's origin at its last pose): an object tracked later sees the earlier ones at their
new poses, so an object behind another is tracked against where its occluder is now; an object
tracked earlier sees the later ones at their last poses.

An object whose pose shows it in no camera (an occluder that has not come in yet) waits,
status ``"outside"``, until a :meth:`MultiObjectTracker.reset` with a pose that shows it wholly
(every vertex in front of every camera that shows it and inside its image) starts it: started
from a sliver at the image border, the pose of a long bar slides along what the border cuts off
while its silhouette in the image stays the same, and it hides the wrong pixels (the
``occluders`` preset's two bars, started as they came in: the teapot behind them lost at frame
53; started only wholly in view, they never start there, and the teapot is tracked to the end,
0.65 mm mean vertex error, as without them). A tracked object that leaves the view in part can
slide the same way; the RBOT protocol restarts it where it fails.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cuetrack.camera import Camera
from cuetrack.errors import InputError
from cuetrack.geometry.chain import Pose
from cuetrack.model.mesh import Model
from cuetrack.render.tracking import render_tracking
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
        #: per object: tracked (True) or waiting outside every view (False)
        self.active = [False] * len(self.trackers)
        self.frame: int | None = None
        self._waiting: dict[int, Pose] = {}  # the given poses of the objects waiting outside

    # -- state ----------------------------------------------------------------------------
    @property
    def poses(self) -> list[Pose | None]:
        """Each object's current pose: tracked, or as given while it waits outside every view
        (None before :meth:`start`)."""
        return [t.pose if on else self._waiting.get(k) for k, (t, on) in enumerate(zip(self.trackers, self.active))]

    def __len__(self) -> int:
        return len(self.trackers)

    def _occluders_of(self, index: int, poses: Sequence[Pose | None]) -> list[tuple[Model, Pose]]:
        """The other objects at the given poses, as ``Tracker`` occluders."""
        return [
            (t.model, pose) for k, (t, pose) in enumerate(zip(self.trackers, poses)) if k != index and pose is not None
        ]

    def _visible(self, index: int, pose: Pose) -> bool:
        """Whether object ``index`` at ``pose`` shows in some camera."""
        tracker = self.trackers[index]
        return any(
            render_tracking(tracker.model, pose, camera, margin=0, compute_sdf=False).mask.any()
            for camera in tracker.input_cameras
        )

    def _wholly_in_view(self, index: int, pose: Pose) -> bool:
        """Whether object ``index`` at ``pose`` shows in some camera and lies, in every camera
        that shows it, in front of the camera and inside the image (module docstring)."""
        tracker = self.trackers[index]
        model = tracker.model
        points = model.tree.posed_points(pose, model.vertices, model.vertex_segments)
        seen = False
        for camera in tracker.input_cameras:
            depth = camera.world_to_camera(points)[:, 2]
            if not np.any(depth > 1e-6):
                continue
            if not np.all(depth > 1e-6):
                return False
            pixels = camera.project(points)
            inside = (pixels[:, 0] >= 0) & (pixels[:, 1] >= 0) & (pixels[:, 0] < camera.width) & (pixels[:, 1] < camera.height)
            if inside.all():
                seen = True
            elif inside.any():
                return False
        return seen

    def _occluding(self, poses: Sequence[Pose | None]) -> list[Pose | None]:
        """``poses`` kept for the tracked objects, None for those waiting outside."""
        return [pose if on else None for pose, on in zip(poses, self.active)]

    def _outside(self, index: int, pose: Pose, frame: int) -> FrameResult:
        """The result of an object waiting outside every view (at its given pose)."""
        self._waiting[index] = pose
        self.active[index] = False
        return FrameResult(frame, pose, "outside", {"frame": frame, "status": "outside"}, [])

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
        self.frame = int(frame)
        shown = [self._visible(k, pose) for k, pose in enumerate(poses)]
        self.active = list(shown)
        for k in self._near_to_far(poses):  # the later ones see the earlier ones' (refined) poses
            if not shown[k]:
                results[k] = self._outside(k, poses[k], frame)
                continue
            occluders = self._occluders_of(k, self._occluding(poses))
            results[k] = self.trackers[k].start(images, poses[k], frame, refine=refine, occluders=occluders)
            poses[k] = results[k].pose
        return results

    def step(self, images) -> list[FrameResult]:
        """Track one new frame for every object; returns one result per object, in the models'
        order. Objects are tracked nearest first (module docstring)."""
        if self.frame is None:
            raise InputError("expected start() before step()")
        self.frame += 1
        poses = self.poses
        occluding = self._occluding(poses)
        results: list[FrameResult | None] = [None] * len(self.trackers)
        for k in self._near_to_far(poses):
            if not self.active[k]:
                results[k] = self._outside(k, self._waiting[k], self.frame)
                continue
            results[k] = self.trackers[k].step(images, occluders=self._occluders_of(k, occluding))
            occluding[k] = results[k].pose
        return results

    def skip_frame(self, reason: str) -> list[FrameResult]:
        """An unusable frame for every object (see :meth:`Tracker.skip_frame`)."""
        if self.frame is None:
            raise InputError("expected start() before skip_frame()")
        self.frame += 1
        return [
            t.skip_frame(reason) if on else self._outside(k, self._waiting[k], self.frame)
            for k, (t, on) in enumerate(zip(self.trackers, self.active))
        ]

    def reset(self, index: int, images, pose: Pose, frame: int) -> FrameResult:
        """Restart object ``index`` from a known pose (the RBOT protocol after its failure), the
        others at their current poses hiding what they cover; an object waiting outside every
        view starts there if the pose shows it wholly, else waits on at that pose."""
        if not 0 <= int(index) < len(self.trackers):
            raise InputError(f"expected an object index in 0..{len(self.trackers) - 1} for `index`, got {index}")
        if not isinstance(pose, Pose):
            raise InputError(f"expected a Pose for `pose`, got {type(pose).__name__}")
        index = int(index)
        if not (self._visible(index, pose) if self.active[index] else self._wholly_in_view(index, pose)):
            return self._outside(index, pose, frame)
        occluders = self._occluders_of(index, self._occluding(self.poses))
        tracker = self.trackers[index]
        if self.active[index]:
            return tracker.reset(images, pose, frame, occluders=occluders)
        self.active[index] = True
        self._waiting.pop(index, None)
        return tracker.start(images, pose, frame, occluders=occluders)

    def close(self) -> None:
        """Release every tracker's worker threads."""
        for tracker in self.trackers:
            tracker.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
