"""Synthetic articulated (human-body) sequences, paper Sections II-A and VI-B.

The paper tracks people with a 26-DOF kinematic chain (Eq. 2): a person waving their arms
seen by two cameras (Fig. 14) and a person running, seen by four calibrated grey-scale
cameras at 120 fps and subsampled to 40, 30 and 24 fps (Figs. 15-17, Table II). This module
builds the analogous scenes for :mod:`cuetrack.synth.presets`:

``running-4cam``
    The 26-DOF body of :func:`cuetrack.model.body.build_body_model` (``"medium"`` skin, 1229
    vertices) running with the real DeepMimic ``run`` mocap retargeted onto it
    (:func:`cuetrack.synth.motion.motion_sequence`, 120 fps), four cameras on a ring around it
    (:func:`cuetrack.synth.rigs.ring_rig`), grey-scale images, outdoor-like surroundings
    (grass ground, photo walls all around, clutter boxes), 180 frames by default (Table II
    evaluates 180). The body wears the model's clothing colours (shirt, trousers, a smooth
    blotch pattern), seen in grey. A brighter, higher-contrast grey pattern was tried and
    dropped: against the grass it made the region cue's foreground and background statistics
    overlap (region-only knee errors of ~30 degrees within 8 frames at 200x150). The subject runs **on the spot** ("treadmill"): the mean forward velocity
    of the root is removed, the running motion of every limb and the root's bounce and sway
    are kept, so the subject stays inside all four views for any length.
``running-4cam-dark``
    The same with dark, low-contrast clothing covering everything but the head (few SIFT
    features).
``waving-2cam``
    The body standing still and waving its arms (:func:`cuetrack.synth.motion.waving_motion`,
    legs fixed at the rest pose), two verged cameras in front of it, a photo wall behind,
    colour images, 30 fps, 100 frames.

Frame-rate variants come from :func:`~cuetrack.synth.presets.write_preset`'s ``every``
(``every=3, 4, 5`` from 120 fps give 40, 30, 24 fps); every kept frame keeps all joint angles in
``gt/poses.jsonl`` (``{"joints": {name: angle}}``). ``sequence.json``'s ``motion_px_per_frame``
is measured on the *articulated* vertices (joints included), and ``image_channels`` says
whether the images are ``"grey"`` (written as single-channel PNG) or ``"rgb"``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cuetrack.camera import Camera, CameraRig, intrinsics_from_fov, look_at
from cuetrack.errors import InputError
from cuetrack.geometry.chain import Pose
from cuetrack.model.body import SEGMENT_NAMES, build_body_model
from cuetrack.model.mesh import Model
from cuetrack.synth import objects as objs
from cuetrack.synth.degradations import Degradations
from cuetrack.synth.motion import motion_sequence, waving_motion
from cuetrack.synth.rigs import pixels_in_image, ring_rig
from cuetrack.synth.scenes import Scene, SceneObject

__all__ = [
    "GreyDegradations",
    "articulated_in_view",
    "articulated_pixel_motion",
    "dark_clothing",
    "on_the_spot",
    "outdoor_surroundings",
    "photo_plane",
    "running_scene",
    "waving_scene",
]

RUNNING_FPS = 120.0
WAVING_FPS = 30.0


@dataclass(frozen=True, kw_only=True)
class GreyDegradations(Degradations):
    """Grey-scale camera: convert the rendered RGB image to grey (ITU-R 601 weights), then apply
    the usual degradations (blur, Gaussian noise, uniform-noise pixels, JPEG) to the grey image.

    ``apply`` returns an (H, W) uint8 image; noise is therefore independent per pixel, not per
    channel. Always active (the grey conversion is a degradation of its own).

    Attributes
    ----------
    grey : bool
        Recorded in ``sequence.json``'s ``degradations``; always True.
    """

    grey: bool = True

    @property
    def active(self) -> bool:
        return True

    def apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        image = np.asarray(image)
        if image.ndim == 3:
            image = cv2.cvtColor(np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2GRAY)
        return super().apply(image, rng)


# -- bodies -----------------------------------------------------------------------------------
def _skin_vertices(model: Model) -> np.ndarray:
    """(V,) bool: vertices of the head, which stays skin-coloured."""
    return model.vertex_segments == SEGMENT_NAMES.index("head")


def _recoloured(model: Model, colors: np.ndarray) -> Model:
    return Model(
        model.vertices,
        model.faces,
        model.tree,
        model.vertex_segments,
        vertex_colors=np.clip(colors, 0, 255).astype(np.uint8),
        name=model.name,
    )


def dark_clothing(
    model: Model, *, level: float = 30.0, contrast: float = 3.0, seed: int = 0
) -> Model:
    """A copy of a body model with dark, low-contrast clothing (few SIFT features).

    Every vertex except those of the head (long sleeves and gloves) gets a dark grey ``level``
    (0-255) with a faint smooth pattern of amplitude ``contrast``; the head keeps its colours.
    """
    if model.vertex_colors is None:
        raise InputError("expected a body model with vertex colours for `model`, got none")
    rng = np.random.default_rng(seed)
    skin = _skin_vertices(model)
    colors = model.vertex_colors.astype(np.float64).copy()
    directions = rng.normal(size=(6, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    phases = rng.uniform(0, 2 * np.pi, 6)
    pattern = np.sin(model.vertices @ directions.T * (2 * np.pi / 0.25) + phases).mean(1)
    pattern /= max(float(np.abs(pattern).max()), 1e-9)
    dark = level + contrast * pattern
    colors[~skin] = np.stack([dark, dark, dark], 1)[~skin]
    return _recoloured(model, colors)


def on_the_spot(poses: list[Pose]) -> list[Pose]:
    """Remove the mean horizontal velocity of the root (a running treadmill).

    A least-squares line through the root's x and y over the frames is subtracted (the first
    frame's position is kept); bounce, sway and every joint angle are unchanged.
    """
    if len(poses) < 2:
        return [Pose(p.object2world.copy(), p.joint_angles.copy()) for p in poses]
    xy = np.stack([p.object2world[:2, 3] for p in poses])
    t = np.arange(len(poses), dtype=np.float64)
    slope = np.polyfit(t, xy, 1)[0]  # (2,)
    out = []
    for i, pose in enumerate(poses):
        transform = pose.object2world.copy()
        transform[:2, 3] -= slope * t[i]
        out.append(Pose(transform, pose.joint_angles.copy()))
    return out


def _posed_vertices(model: Model, poses: list[Pose], step: int = 1) -> np.ndarray:
    """(T, V', 3) world vertices of every pose (every ``step``-th vertex)."""
    index = slice(None, None, max(1, int(step)))
    points, segments = model.vertices[index], model.vertex_segments[index]
    return np.stack([model.tree.posed_points(p, points, segments) for p in poses])


def articulated_pixel_motion(model: Model, poses: list[Pose], camera: Camera) -> dict:
    """Image motion of the articulated vertices between consecutive frames in ``camera``.

    Returns
    -------
    dict
        ``mean``/``max`` over frames of the mean vertex displacement and ``max_point`` (largest
        single vertex displacement), pixels per frame.
    """
    if len(poses) < 2:
        return {"mean": 0.0, "max": 0.0, "max_point": 0.0}
    world = _posed_vertices(model, poses)
    pixels = camera.project(world.reshape(-1, 3)).reshape(world.shape[0], world.shape[1], 2)
    step = np.linalg.norm(np.diff(pixels, axis=0), axis=2)  # (T-1, V)
    per_frame = step.mean(1)
    return {
        "mean": float(per_frame.mean()),
        "max": float(per_frame.max()),
        "max_point": float(step.max()),
    }


def articulated_in_view(
    model: Model, poses: list[Pose], cameras, margin_fraction: float = 0.03
) -> bool:
    """True when every (sampled) articulated vertex projects inside every image, every frame."""
    world = _posed_vertices(model, poses, model.vertices.shape[0] // 300).reshape(-1, 3)
    for camera in cameras:
        if np.any(camera.world_to_camera(world)[:, 2] < 0.05):
            return False
        px = camera.project(world)
        if not pixels_in_image(camera, px, margin_fraction):
            return False
    return True


# -- surroundings ------------------------------------------------------------------------------
def photo_plane(
    image: np.ndarray,
    center,
    right,
    up,
    size,
    *,
    subdivisions: int = 12,
    thickness: float = 0.01,
    name: str = "wall",
) -> Model:
    """A flat rectangle textured with a photo, as a mesh (clutter for multi-camera scenes).

    Parameters
    ----------
    image : (h, w, 3) or (h, w) uint8
    center, right, up : (3,) float
        Centre and in-plane directions (photo +x and rows up), world frame.
    size : (2,) float
        Width and height, metres.
    subdivisions : int
        Quads per edge; the renderer interpolates texture coordinates per triangle, so a finer
        grid keeps the perspective distortion of the photo small.
    thickness : float
        The panel's thickness, metres (a back sheet closes it).

    Returns
    -------
    Model
        Vertices in world coordinates (place it with the identity pose); faces towards
        ``right x up``.
    """
    image = np.asarray(image)
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    right = np.asarray(right, float) / np.linalg.norm(right)
    up = np.asarray(up, float) / np.linalg.norm(up)
    n = int(subdivisions)
    s = np.linspace(0.0, 1.0, n + 1)
    grid_u, grid_v = np.meshgrid(s, s, indexing="xy")
    u, v = grid_u.ravel(), grid_v.ravel()
    vertices = (
        np.asarray(center, float)
        + ((u - 0.5) * size[0])[:, None] * right
        + ((v - 0.5) * size[1])[:, None] * up
    )
    j, i = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (j * (n + 1) + i).ravel()
    b, c, d = a + 1, a + n + 2, a + n + 1
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    uv = np.stack([0.002 + 0.996 * u, 0.002 + 0.996 * v], axis=1)
    # A thin panel (the back sheet ``thickness`` behind, faces reversed): models are 3D meshes.
    back = vertices - thickness * np.cross(right, up)
    vertices = np.concatenate([vertices, back])
    faces = np.concatenate([faces, faces[:, ::-1] + (n + 1) ** 2])
    uv = np.concatenate([uv, uv])
    return Model(vertices, faces, uv=uv, texture=image[..., :3].astype(np.uint8).copy(), name=name)


def outdoor_surroundings(
    seed, *, half_size: float = 5.5, wall_height: float = 5.0, clutter: bool = True
) -> list[SceneObject]:
    """Outdoor-like clutter around the origin: a grass ground, four photo walls and some boxes.

    Walls stand ``half_size`` metres from the origin on every side (so every camera of a ring
    inside sees a wall behind the subject), photos from :func:`~cuetrack.synth.presets.background_photo`.
    With ``clutter`` False, the ground alone (above the horizon, the scene's plain background).
    """
    from cuetrack.synth.presets import background_photo

    rng = np.random.default_rng(seed)
    h = float(half_size)
    out = [
        SceneObject(
            photo_plane(
                np.tile(background_photo("grass"), (2, 2, 1)),
                (0, 0, 0),
                (1, 0, 0),
                (0, 1, 0),
                (2 * h, 2 * h),
                subdivisions=16,
                name="ground",
            ),
            [np.eye(4)],
            "clutter",
        )
    ]
    if not clutter:
        return out
    walls = (
        ("rocket", (0, h, 0), (-1, 0, 0)),
        ("chelsea", (h, 0, 0), (0, 1, 0)),
        ("coffee", (0, -h, 0), (1, 0, 0)),
        ("astronaut", (-h, 0, 0), (0, -1, 0)),
    )
    for photo, center, right in walls:
        model = photo_plane(
            background_photo(photo),
            (center[0], center[1], 0.5 * wall_height - 0.3),
            right,
            (0, 0, 1),
            (2 * h, wall_height),
            name=f"wall_{photo}",
        )
        out.append(SceneObject(model, [np.eye(4)], "clutter"))
    # A few textured boxes between the cameras and the walls (clutter, never occluding).
    for i in range(6):
        angle = 2 * np.pi * (i + rng.uniform(0.2, 0.8)) / 6
        radius = rng.uniform(0.8 * h, 0.92 * h)
        size = rng.uniform([0.4, 0.4, 0.5], [1.0, 1.0, 1.6])
        box = objs.occluder_box(
            tuple(size), textured=True, seed=[*np.atleast_1d(seed).tolist(), 40 + i]
        )
        box.name = f"clutter{i}"
        pose = np.eye(4)
        c, s = np.cos(angle * 1.7), np.sin(angle * 1.7)
        pose[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        pose[:3, 3] = [radius * np.cos(angle), radius * np.sin(angle), 0.5 * size[2]]
        out.append(SceneObject(box, [pose], "clutter"))
    return out


def _static(objects: list[SceneObject], num_frames: int) -> list[SceneObject]:
    return [SceneObject(o.model, [o.poses[0]] * num_frames, o.role) for o in objects]


# -- scenes ---------------------------------------------------------------------------------
def running_scene(options, default_frames: int, *, dark: bool = False, plain: bool = False) -> Scene:
    """The ``running-4cam`` scene (``running-4cam-dark`` with ``dark``, ``running-4cam-plain``
    with ``plain``: the ground alone, no walls or boxes): see the module docstring."""
    from cuetrack.synth.presets import DEFAULT_SIZE, _degradations, _finish, _seed, _select

    name = "running-4cam-dark" if dark else "running-4cam-plain" if plain else "running-4cam"
    model = build_body_model(resolution="medium")
    if dark:
        model = dark_clothing(model)
    total = max(default_frames, options.frames)
    seed = _seed(options, "running-4cam")
    heading = float(np.random.default_rng(seed).uniform(-np.pi, np.pi))
    poses = on_the_spot(
        motion_sequence(
            "run", model, fps=RUNNING_FPS, num_frames=total, seed=int(seed[0]), heading=heading
        )
    )
    rig = ring_rig(
        4,
        radius=3.0,
        height=1.5,
        target=(0.0, 0.0, 0.85),
        image_size=DEFAULT_SIZE,
        fov_x_deg=55.0,
        start_azimuth_deg=-65.0,
    )
    base = _degradations(options)
    degradations = GreyDegradations(**base.to_dict())
    scene = Scene(
        name=name,
        description=(
            "26-DOF body running on the spot (DeepMimic run mocap), 4 grey-scale cameras, 120 fps, "
            + ("ground before a plain sky" if plain else "outdoor-like clutter")
            + (", dark clothing" if dark else "")
            + " (paper Table II)"
        ),
        target=SceneObject(model, list(poses), "target"),
        cameras=rig,
        others=_static(outdoor_surroundings(seed, clutter=not plain), total),
        background=(120, 140, 170),
        degradations=degradations,
        lighting={"ambient": 0.45, "diffuse": 0.55, "direction_world": (0.4, -0.3, 0.85)},
        meta={
            "paper": "Table II, Figs. 15-17",
            "image_channels": "grey",
            "clothing": "dark" if dark else "textured",
            "motion_design": {
                "mocap": "DeepMimic humanoid3d_run (30 fps, cubic-spline resampled)",
                "heading_rad": round(heading, 4),
                "root": "on the spot: mean horizontal velocity removed",
            },
        },
    )
    return _finish_articulated(scene, options, _select(options, total), rig, RUNNING_FPS, _finish)


def waving_scene(options, default_frames: int) -> Scene:
    """The ``waving-2cam`` scene: see the module docstring."""
    from cuetrack.synth.presets import DEFAULT_SIZE, _degradations, _finish, _seed, _select, _wall

    name = "waving-2cam"
    model = build_body_model(resolution="medium")
    total = max(default_frames, options.frames)
    seed = _seed(options, name)
    poses = waving_motion(model, fps=WAVING_FPS, num_frames=total, seed=int(seed[0]))
    width, height = DEFAULT_SIZE
    k = intrinsics_from_fov(width, height, 55.0)
    target = np.array([0.0, 0.0, 1.05])
    cameras = []
    for i, azimuth in enumerate((-115.0, -65.0)):
        a = np.radians(azimuth)
        eye = target + np.array([3.1 * np.cos(a), 3.1 * np.sin(a), 0.25])
        cameras.append(Camera(f"cam{i}", width, height, k, np.zeros(0), look_at(eye, target)))
    rig = CameraRig(cameras)
    scene = Scene(
        name=name,
        description="26-DOF body waving its arms (legs still), 2 cameras, 30 fps (paper Fig. 14)",
        target=SceneObject(model, list(poses), "target"),
        cameras=rig,
        background=_wall("chelsea", (0, 2.2, 1.2), (6.0, 4.0)),
        degradations=_degradations(options),
        meta={
            "paper": "Fig. 14",
            "image_channels": "rgb",
            "motion_design": {"motion": "procedural arm waving (waving_motion), legs at rest"},
        },
    )
    return _finish_articulated(scene, options, _select(options, total), rig, WAVING_FPS, _finish)


def _finish_articulated(scene, options, selected, rig, base_fps, finish) -> Scene:
    """:func:`~cuetrack.synth.presets._finish`, then articulated motion and view checks."""
    scene = finish(scene, options, selected, rig, base_fps)
    model, poses = scene.target.model, scene.target.poses
    motion = articulated_pixel_motion(model, poses, scene.cameras[0])
    scene.meta["motion_px_per_frame"] = {k: round(v, 3) for k, v in motion.items()}
    scene.meta["in_all_views"] = bool(articulated_in_view(model, poses, scene.cameras))
    return scene
