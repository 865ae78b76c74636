"""Synthetic scenes with ground truth, written as sequence folders (DESIGN §9).

A :class:`Scene` is a deterministic recipe: the tracked object and its pose per frame, other
objects (occluders that may hide it, clutter behind it), a camera rig (static, or one camera
moving along a path), a background (a photo on a plane in the world, a fixed image or a plain
colour), the light per frame and image degradations. :func:`write_scene` renders it frame by
frame with :func:`cuetrack.render.shaded.render_shaded` and writes

- ``images/<camera>/NNNNNN.png`` (degraded renders; with motion blur, the average of renders
  along the motion while the shutter is open, :class:`~cuetrack.synth.degradations.Degradations`),
- ``gt/poses.jsonl`` (``T_world_object`` per frame, joints for articulated models),
- ``gt/masks/<camera>/…`` — the tracked object's *visible* pixels (pixel-centre sampling, the
  same rule as the tracking renderer, so masks agree with ``render_tracking`` at the gt pose),
- ``gt/occlusion/<camera>/…`` when the scene has occluders: the object's full silhouette
  (rendered alone with ``render_tracking``) minus its visible mask,
- ``model/`` (mesh in metres, ``skeleton.json`` for articulated models), ``cameras.json``,
  ``sequence.json``,
- ``objects/<k>-<name>/model.obj`` and ``poses.jsonl`` for each occluder (its mesh and its pose
  per frame, named in ``sequence.json``'s ``objects``), so that it can be tracked alongside as a
  known occluder (:class:`cuetrack.tracking.multi.MultiObjectTracker`).

Moving camera: ``cameras.json`` holds the camera with identity extrinsics and the gt poses are
object -> camera (the world frame of the written sequence is the camera frame of each frame,
as in RBOT); the true camera path is kept in ``gt/camera_poses.jsonl``
(``T_world_camera``, scene world).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from cuetrack.camera import Camera, CameraRig, save_cameras
from cuetrack.errors import InputError
from cuetrack.geometry.chain import Pose
from cuetrack.geometry.twist import exp_rotation, invert_transform, log_rotation
from cuetrack.io.sequence import (
    PoseWriter,
    frame_name,
    known_object_stem,
    pose_record,
    write_image,
    write_mask,
    write_sequence_json,
)
from cuetrack.model.mesh import Model, save_model
from cuetrack.synth.degradations import (
    MAX_MOTION_BLUR_SAMPLES,
    Degradations,
    frame_rng,
    occlusion_mask,
)


@dataclass
class SceneObject:
    """An object of a scene with its pose per frame.

    Attributes
    ----------
    model : Model
    poses : list of Pose
        One per frame.
    role : str
        ``"target"`` (tracked), ``"occluder"`` (may pass in front of the target; triggers
        occlusion ground truth) or ``"clutter"`` (static or moving scenery).
    """

    model: Model
    poses: list
    role: str = "clutter"

    def __post_init__(self):
        if self.role not in ("target", "occluder", "clutter"):
            raise InputError(
                f"expected role 'target', 'occluder' or 'clutter' for `role`, got {self.role!r}"
            )
        self.poses = [p if isinstance(p, Pose) else Pose(np.asarray(p, float)) for p in self.poses]


@dataclass
class BackgroundPlane:
    """A photo on a rectangle in the world, seen in perspective by every camera.

    Attributes
    ----------
    image : (h, w, 3) uint8
    center : (3,) float
        Centre of the rectangle, metres.
    right, up : (3,) float
        World directions of the photo's +x (columns) and -y (rows up).
    size : (2,) float
        Width and height of the rectangle, metres. Outside it the photo is mirrored.
    """

    image: np.ndarray
    center: np.ndarray
    right: np.ndarray
    up: np.ndarray
    size: tuple

    def homography(self, camera: Camera) -> np.ndarray:
        """3x3 map from photo pixels to camera pixels (pinhole part of the camera)."""
        h, w = self.image.shape[:2]
        sw, sh = self.size
        right = np.asarray(self.right, float) / np.linalg.norm(self.right)
        up = np.asarray(self.up, float) / np.linalg.norm(self.up)
        # Plane point of photo pixel (u, v): P = A @ (u, v, 1), pixel centres at integers.
        a = np.stack(
            [
                right * sw / w,
                -up * sh / h,
                np.asarray(self.center, float)
                + (0.5 / w - 0.5) * sw * right
                + (0.5 - 0.5 / h) * sh * up,
            ],
            1,
        )
        t = camera.world2camera
        m = t[:3, :3] @ a
        m[:, 2] += t[:3, 3]
        return camera.K @ m

    def render(self, camera: Camera) -> np.ndarray:
        """(H, W, 3) uint8 background image for ``camera``."""
        image = self.image if self.image.ndim == 3 else np.repeat(self.image[..., None], 3, axis=2)
        return cv2.warpPerspective(
            image,
            self.homography(camera),
            (camera.width, camera.height),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REFLECT,
        )


@dataclass
class Scene:
    """A synthetic scene (see the module docstring).

    Attributes
    ----------
    name, description : str
    target : SceneObject
        The tracked object (role ``"target"``).
    cameras : CameraRig
    others : list of SceneObject
        Occluders and clutter.
    camera_path : (T, 4, 4) float or None
        camera2world of camera 0 per frame for a moving rig (other cameras keep their offset
        to camera 0); None for static cameras.
    background : BackgroundPlane, (H, W, 3) uint8 or (3,) colour
    light_directions : (T, 3) float or None
        Light direction per frame (world); None: the lighting default.
    lighting : dict
        Other :class:`~cuetrack.render.shaded.Lighting` fields.
    degradations : Degradations
    fps : float
    seed : int
        Seeds the per-frame noise.
    meta : dict
        Extra ``sequence.json`` entries (motion magnitudes, recipe parameters).
    supersample : int
        Anti-aliasing factor of the shaded render.
    noise_frames : list of int or None
        Frame numbers that seed the per-frame noise (the source frames of a subsampled
        recipe, so that subsampling keeps the noise of the kept frames); None: the frame index.
    """

    name: str
    description: str
    target: SceneObject
    cameras: CameraRig
    others: list = field(default_factory=list)
    camera_path: np.ndarray | None = None
    background: object = (128, 128, 128)
    light_directions: np.ndarray | None = None
    lighting: dict = field(default_factory=dict)
    degradations: Degradations = field(default_factory=Degradations)
    fps: float = 30.0
    seed: int = 0
    meta: dict = field(default_factory=dict)
    supersample: int = 2
    noise_frames: list | None = None

    @property
    def num_frames(self) -> int:
        return len(self.target.poses)

    @property
    def has_occluders(self) -> bool:
        return any(o.role == "occluder" for o in self.others)

    def cameras_at(self, frame: int, offset: float = 0.0) -> list[Camera]:
        """The cameras with their true extrinsics at ``frame`` (``+ offset`` frame intervals:
        the path interpolated, :func:`_interpolated_transform`)."""
        if self.camera_path is None:
            return list(self.cameras)
        world2camera0 = invert_transform(_interpolated_transform(self.camera_path, frame, offset))
        base0 = self.cameras[0].world2camera
        out = []
        for camera in self.cameras:
            relative = camera.world2camera @ invert_transform(base0)  # camera0 -> camera
            out.append(
                Camera(
                    camera.name,
                    camera.width,
                    camera.height,
                    camera.K,
                    camera.dist,
                    relative @ world2camera0,
                )
            )
        return out

    def written_cameras(self) -> list[Camera]:
        """The cameras as written to ``cameras.json`` (identity for camera 0 of a moving rig)."""
        if self.camera_path is None:
            return list(self.cameras)
        base0 = self.cameras[0].world2camera
        return [
            Camera(c.name, c.width, c.height, c.K, c.dist, c.world2camera @ invert_transform(base0))
            for c in self.cameras
        ]

    def gt_pose(self, frame: int) -> Pose:
        """Ground truth written for ``frame`` (object -> written world)."""
        return self.written_pose(self.target, frame)

    def written_pose(self, obj: SceneObject, frame: int) -> Pose:
        """An object's pose at ``frame`` in the written world frame (the camera's with a moving
        camera, module docstring); a single pose holds for every frame."""
        pose = obj.poses[frame] if len(obj.poses) > 1 else obj.poses[0]
        if self.camera_path is None:
            return pose
        return Pose(
            invert_transform(self.camera_path[frame]) @ pose.object2world, pose.joint_angles
        )

    def background_image(self, camera: Camera) -> np.ndarray:
        if isinstance(self.background, BackgroundPlane):
            return self.background.render(camera)
        array = np.asarray(self.background)
        if array.ndim == 1:
            return np.broadcast_to(array.astype(np.uint8), (camera.height, camera.width, 3)).copy()
        if array.shape[:2] != (camera.height, camera.width):
            return cv2.resize(array, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
        return array


@dataclass
class FrameRender:
    """The rendered views of one frame: per camera image, visible mask, occlusion mask (or None)."""

    images: list
    masks: list
    occlusions: list


def _sub_frame_weights(count: int, frame: int, offset: float) -> tuple[tuple, tuple]:
    """Frames and weights whose combination is the motion at time ``frame + offset`` (frame
    intervals): the quadratic through the frame and its two neighbours (the nearest three at
    the ends, extrapolated), whose velocity is continuous at the frames as a physical motion's
    is; the straight line through both frames of a two-frame sequence."""
    if count == 2:
        tau = frame + offset
        return (0, 1), (1.0 - tau, tau)
    c = min(max(frame, 1), count - 2)
    tau = frame + offset - c
    return (c - 1, c, c + 1), (0.5 * tau * (tau - 1.0), 1.0 - tau * tau, 0.5 * tau * (tau + 1.0))


def _interpolated_transform(transforms, frame: int, offset: float) -> np.ndarray:
    """The 4x4 transform at time ``frame + offset`` along ``transforms``
    (:func:`_sub_frame_weights`; rotations combined in the tangent space of the frame's)."""
    if offset == 0 or len(transforms) == 1:
        return np.asarray(transforms[frame], dtype=np.float64)
    indices, weights = _sub_frame_weights(len(transforms), frame, offset)
    base = np.asarray(transforms[frame], dtype=np.float64)[:3, :3]
    omega, translation = np.zeros(3), np.zeros(3)
    for i, w in zip(indices, weights):
        t = np.asarray(transforms[i], dtype=np.float64)
        omega += w * log_rotation(base.T @ t[:3, :3])
        translation += w * t[:3, 3]
    out = np.eye(4)
    out[:3, :3] = base @ exp_rotation(omega)
    out[:3, 3] = translation
    return out


def _interpolated_pose(poses, frame: int, offset: float) -> Pose:
    """:func:`_interpolated_transform` of a pose list, joint angles by the same weights."""
    if offset == 0 or len(poses) == 1:
        return poses[frame]
    indices, weights = _sub_frame_weights(len(poses), frame, offset)
    angles = sum(
        w * np.asarray(poses[i].joint_angles, dtype=np.float64) for i, w in zip(indices, weights)
    )
    return Pose(_interpolated_transform([p.object2world for p in poses], frame, offset), angles)


def _motion_blur_samples(scene: Scene, frame: int, spacing_px: float = 1.0) -> int:
    """Odd number of sub-frames that keeps every projected vertex of every object within
    ``spacing_px`` from one sub-frame to the next over ``frame``'s exposure."""
    times = scene.degradations.motion_blur * np.linspace(-0.5, 0.5, 9)  # enough to bend
    objects = [scene.target] + list(scene.others)
    vertices = [
        np.concatenate(
            [o.model.posed_vertices(_interpolated_pose(o.poses, frame, t)) for o in objects]
        )
        for t in times
    ]
    rigs = [scene.cameras_at(frame, t) for t in times]
    longest = 0.0
    for index in range(len(scene.cameras)):
        points = [rig[index].world_to_camera(v) for rig, v in zip(rigs, vertices)]
        in_front = np.logical_and.reduce([p[:, 2] > 1e-3 for p in points])
        if not in_front.any():
            continue
        paths = np.stack(
            [rig[index].project_camera_points(p[in_front]) for rig, p in zip(rigs, points)]
        )
        lengths = np.linalg.norm(np.diff(paths, axis=0), axis=2).sum(axis=0)  # per vertex
        longest = max(longest, float(lengths.max()))
    n = int(np.ceil(longest / spacing_px)) + 1
    n += 1 - n % 2
    return int(min(max(n, 3), MAX_MOTION_BLUR_SAMPLES))


def render_frame(scene: Scene, frame: int, *, degrade: bool = True) -> FrameRender:
    """Render ``frame`` of ``scene`` in every camera (see the module docstring).

    With ``scene.degradations.motion_blur`` (and ``degrade``) each image is the mean of the
    renders at the sub-frame times of the exposure; the masks are those of the middle one (the
    frame's own poses).
    """
    from cuetrack.render.shaded import Lighting, render_shaded
    from cuetrack.render.tracking import render_tracking

    if not 0 <= frame < scene.num_frames:
        raise InputError(
            f"expected a frame in [0, {scene.num_frames - 1}] for `frame`, got {frame}"
        )
    options = dict(scene.lighting)
    if scene.light_directions is not None:
        options["direction_world"] = tuple(float(x) for x in scene.light_directions[frame])
    lighting = Lighting(**options)
    target_pose = scene.target.poses[frame]
    offsets = np.zeros(1)
    if degrade and scene.degradations.motion_blur > 0:
        samples = scene.degradations.motion_blur_samples or _motion_blur_samples(scene, frame)
        offsets = scene.degradations.motion_blur_offsets(samples)

    def objects_at(offset):
        return [(scene.target.model, _interpolated_pose(scene.target.poses, frame, offset))] + [
            (o.model, _interpolated_pose(o.poses, frame, offset)) for o in scene.others
        ]

    sub_frames = [(objects_at(o), scene.cameras_at(frame, o)) for o in offsets]
    middle = len(offsets) // 2
    images, masks, occlusions = [], [], []
    for index, camera in enumerate(scene.cameras_at(frame)):
        background = scene.background_image(camera)
        total, visible = None, None
        for k, (objects, cameras) in enumerate(sub_frames):
            if scene.camera_path is not None and len(sub_frames) > 1:
                background = scene.background_image(cameras[index])  # the moving camera's view
            shaded = render_shaded(
                objects,
                cameras[index],
                background=background,
                lighting=lighting,
                supersample=scene.supersample,
            )
            if k == middle:
                visible = shaded.object_ids == 0
            if len(sub_frames) > 1:
                total = shaded.image.astype(np.float32) + (0 if total is None else total)
        image = shaded.image
        if total is not None:
            image = np.clip(np.rint(total / len(sub_frames)), 0, 255).astype(np.uint8)
        if degrade and scene.degradations.active:
            noise_frame = frame if scene.noise_frames is None else scene.noise_frames[frame]
            image = scene.degradations.apply(image, frame_rng(scene.seed, noise_frame, index))
        occlusion = None
        if scene.has_occluders:
            alone = render_tracking(
                scene.target.model, target_pose, camera, roi="auto", compute_sdf=False
            )
            silhouette = alone.paste(alone.mask, fill=False)
            occlusion = occlusion_mask(silhouette, visible)
        images.append(image)
        masks.append(visible)
        occlusions.append(occlusion)
    return FrameRender(images, masks, occlusions)


def _object_entry(other: SceneObject, index: int) -> dict:
    """``sequence.json``'s entry of a non-target object: name and role, and for an occluder the
    files of its model and poses (``objects/<k>-<name>/``)."""
    entry = {"name": other.model.name, "role": other.role}
    if other.role == "occluder":
        folder = f"objects/{known_object_stem(index, other.model.name)}"
        entry.update({"model": f"{folder}/model.obj", "poses": f"{folder}/poses.jsonl"})
    return entry


def write_scene(
    scene: Scene, out_dir, *, progress: bool = True, extra_meta: dict | None = None
) -> Path:
    """Render ``scene`` and write its sequence folder, frame by frame.

    Parameters
    ----------
    scene : Scene
    out_dir : path-like
        Created if missing; must not already hold a sequence.
    progress : bool
        Show a progress bar.

    Returns
    -------
    Path of the sequence folder.
    """
    out_dir = Path(out_dir)
    if (out_dir / "sequence.json").exists() or (out_dir / "images").exists():
        raise InputError(
            f"expected a new or empty folder for `out_dir`, got an existing sequence in {out_dir}"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    model = scene.target.model
    save_model(out_dir / "model", model, "model.obj")
    cameras = scene.written_cameras()
    save_cameras(out_dir / "cameras.json", cameras)
    joint_names = model.tree.joint_names
    first = pose_record(0, scene.gt_pose(0), joint_names)
    meta = {
        "description": scene.description,
        "seed": scene.seed,
        "image_size": [cameras[0].width, cameras[0].height],
        "camera_motion": "static" if scene.camera_path is None else "moving",
        "world_frame": "scene"
        if scene.camera_path is None
        else "camera (per frame; see gt/camera_poses.jsonl)",
        "degradations": scene.degradations.to_dict(),
        "dynamic_light": scene.light_directions is not None,
        "objects": [{"name": model.name, "role": "target"}] + [_object_entry(o, k) for k, o in enumerate(scene.others)],
        "has_occlusion_gt": scene.has_occluders,
        "frame_digits": 6,
        "mask_encoding": "PNG 8-bit, 255 = object visible",
    }
    meta.update(scene.meta)
    meta.update(extra_meta or {})
    write_sequence_json(
        out_dir / "sequence.json",
        name=scene.name,
        num_frames=scene.num_frames,
        fps=scene.fps,
        cameras=cameras,
        model="model/model.obj",
        articulated=model.is_articulated,
        initial_pose=first,
        **meta,
    )
    for k, other in enumerate(scene.others):
        if other.role == "occluder":
            # known occluders: model and poses, for tracking them alongside (`known_objects`)
            entry = _object_entry(other, k)
            save_model(out_dir / Path(entry["model"]).parent, other.model, "model.obj")
            with PoseWriter(out_dir / entry["poses"], other.model.tree.joint_names) as writer:
                for frame in range(scene.num_frames):
                    writer.write(frame, scene.written_pose(other, frame))
    frames = range(scene.num_frames)
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, desc=scene.name, unit="frame")
    camera_file = None
    if scene.camera_path is not None:
        (out_dir / "gt").mkdir(parents=True, exist_ok=True)
        camera_file = open(out_dir / "gt" / "camera_poses.jsonl", "w")  # noqa: SIM115
    with PoseWriter(out_dir / "gt" / "poses.jsonl", joint_names) as writer:
        for frame in frames:
            rendered = render_frame(scene, frame)
            for camera, image, mask, occlusion in zip(
                cameras, rendered.images, rendered.masks, rendered.occlusions
            ):
                write_image(out_dir / "images" / camera.name / frame_name(frame), image)
                write_mask(out_dir / "gt" / "masks" / camera.name / frame_name(frame), mask)
                if occlusion is not None:
                    write_mask(
                        out_dir / "gt" / "occlusion" / camera.name / frame_name(frame), occlusion
                    )
            writer.write(frame, scene.gt_pose(frame))
            if camera_file is not None:
                record = {"frame": frame, "T_world_camera": scene.camera_path[frame].tolist()}
                camera_file.write(json.dumps(record) + "\n")
                camera_file.flush()
    if camera_file is not None:
        camera_file.close()
    return out_dir
