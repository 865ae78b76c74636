"""Named, seeded synthetic sequences: analogues of the paper's experiments (Section VI).

=====================  =========================================================================
preset                 paper analogue
=====================  =========================================================================
``teabox-fast``        Fig. 5: textured tea box, stereo, ~30 px mean motion between frames
``puncher-noise``      Fig. 7: homogeneous puncher, moving camera, Gaussian noise σ = 60,
                       140 frames, peak frame-to-frame motion ~0.8 x the object's image size
``stereo-noise``       Table I: 196 frames, stereo, moderately textured object (Spot) in
                       clutter; noise σ a parameter (0/20/40/60/80)
``teapot-turntable``   Fig. 10: teapot on a turntable, 1.5°/frame; ``uniform_noise=0.5`` for the
                       50 % uniform-noise variant
``car-turntable``      Fig. 11: toy car on a turntable, 1.5°/frame
``occluders``          Figs. 12–13: two boxes moving across a swaying teapot, stereo, with
                       ``gt/occlusion`` masks
``running-4cam``       Table II: 26-DOF body running (mocap), 4 grey cameras, 120 fps;
                       ``every=3/4/5`` for 40/30/24 fps; ``running-4cam-dark``: dark clothing;
                       ``running-4cam-plain``: the ground alone, no walls or boxes
``waving-2cam``        Fig. 14: body waving its arms, 2 cameras (:mod:`cuetrack.synth.human`)
``rbot-style``         RBOT-like set (one camera, RBOT intrinsics, 640x512, random smooth 6-DOF
                       motion): variants ``a_regular``, ``b_dynamiclight``, ``c_noisy``,
                       ``d_occlusion`` written as four sequence folders under the output folder
=====================  =========================================================================

Every preset is deterministic given its seed: trajectories and per-frame noise come from
generators seeded by ``(seed, preset)``; the object models are fixed per preset. Image motion
is designed at the default image size and measured: ``sequence.json`` records
``motion_px_per_frame`` (``mean``/``max`` of the mean vertex displacement between frames,
``max_point`` of any vertex, in camera 0 at the written size). World is z-up.

Options of :func:`write_preset`: ``frames`` (number of source frames; default per preset),
``every`` (keep every k-th source frame: frames renumbered, fps divided by k, gt subsampled,
the noise of a kept frame unchanged), ``size`` (``(width, height)`` or ``"WxH"``; the cameras
keep their field of view), ``noise`` (Gaussian σ, 0–255), ``uniform_noise`` (fraction of
pixels), ``blur`` (σ in pixels), ``motion_blur`` (fraction of the frame interval the shutter
is open; sub-frames rendered along the motion and averaged), ``motion_blur_samples`` (how many,
odd; 0: as many as keep 1 px between them) and ``jpeg_quality`` (1-100: the images pass through
JPEG compression; 0: none). No preset has motion blur or compression of its own.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cuetrack.camera import Camera, CameraRig, look_at
from cuetrack.errors import ConfigError, InputError
from cuetrack.geometry.chain import Pose
from cuetrack.synth import objects as objs
from cuetrack.synth.degradations import Degradations, dynamic_light_directions
from cuetrack.synth.rigs import pixels_in_image, single_camera, stereo_rig
from cuetrack.synth.scenes import BackgroundPlane, Scene, SceneObject, write_scene
from cuetrack.synth.trajectories import (
    compose,
    moving_camera,
    pixel_motion,
    random_smooth_motion,
    rotation_about,
    sway,
    turntable,
)

DEFAULT_SIZE = (640, 480)
RBOT_SIZE = (640, 512)
RBOT_K = np.array([[650.048, 0.0, 324.328], [0.0, 647.183, 257.323], [0.0, 0.0, 1.0]])
RBOT_VARIANTS = ("a_regular", "b_dynamiclight", "c_noisy", "d_occlusion")


@dataclass(frozen=True)
class PresetOptions:
    """Resolved options of one preset run (see the module docstring)."""

    seed: int
    frames: int
    every: int
    size: tuple
    noise: float | None
    uniform_noise: float | None
    blur: float | None
    object_name: str | None = None
    motion_blur: float = 0.0
    motion_blur_samples: int = 0
    jpeg_quality: int = 0


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    default_frames: int
    build: Callable  # (PresetOptions) -> Scene or dict of variant -> Scene
    fps: float = 30.0


# -- helpers --------------------------------------------------------------------------------
def _seed(options: PresetOptions, name: str, *extra) -> list:
    return [int(options.seed), zlib.crc32(name.encode()), *[int(e) for e in extra]]


def background_photo(name: str) -> np.ndarray:
    """An RGB photo bundled with scikit-image (``coffee``, ``chelsea``, ``astronaut``, ``rocket``,
    ``brick``, ``gravel``, ``grass``; all CC0 or public domain)."""
    import skimage.data

    allowed = ("coffee", "chelsea", "astronaut", "rocket", "brick", "gravel", "grass")
    if name not in allowed:
        raise InputError(f"expected a background name in {allowed} for `name`, got `{name}`")
    image = np.asarray(getattr(skimage.data, name)())
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    return image[..., :3].astype(np.uint8)


def _wall(photo: str, center, size=(1.8, 1.2), right=(1, 0, 0), up=(0, 0, 1)) -> BackgroundPlane:
    return BackgroundPlane(
        background_photo(photo),
        np.asarray(center, float),
        np.asarray(right, float),
        np.asarray(up, float),
        size,
    )


def _resize_rig(rig, size) -> CameraRig:
    if tuple(size) == (rig[0].width, rig[0].height):
        return rig
    return CameraRig([c.with_size(int(size[0]), int(size[1])) for c in rig])


def _in_view(model, poses, cameras, margin_fraction=0.04, camera_paths=None) -> bool:
    """True when every (sampled) vertex projects inside every image with a margin, in every frame."""
    from cuetrack.geometry.twist import invert_transform

    vertices = model.vertices[:: max(1, model.vertices.shape[0] // 400)]
    poses = np.asarray(poses, dtype=np.float64)
    for camera in cameras:
        if camera_paths is None:
            world2camera = np.broadcast_to(camera.world2camera, poses.shape)
        else:
            world2camera = np.stack(
                [camera.world2camera @ invert_transform(c) for c in camera_paths]
            )
        t = world2camera @ poses
        p = np.matmul(vertices[None], np.transpose(t[:, :3, :3], (0, 2, 1))) + t[:, None, :3, 3]
        if np.any(p[..., 2] < 0.05):
            return False
        px = camera.project_camera_points(p.reshape(-1, 3))
        if not pixels_in_image(camera, px, margin_fraction):
            return False
    return True


def _calibrated_motion(
    make, measure, target: float, *, iterations: int = 30
) -> tuple[float, np.ndarray]:
    """Scale factor s with ``measure(make(s)) ~ target``: bracketing, then bisection in log(s).

    Assumes the measure grows with s near the solution (true for the motion magnitudes here).
    """
    lo, hi = 1.0, 1.0
    value = measure(make(1.0))
    for _ in range(40):
        if value >= target:
            break
        lo, hi = hi, hi * 2.0
        value = measure(make(hi))
    for _ in range(40):
        if value <= target or lo < hi:
            break
        hi, lo = lo, lo * 0.5
        value = measure(make(lo))
    if lo == hi:
        return lo, make(lo)
    for _ in range(iterations):
        mid = np.sqrt(lo * hi)
        if measure(make(mid)) < target:
            lo = mid
        else:
            hi = mid
    scale = np.sqrt(lo * hi)
    return scale, make(scale)


def _smooth_object_motion(
    options,
    name,
    model,
    rig,
    start,
    *,
    target_px,
    rotation_ratio,
    axes,
    periods,
    design_frames,
    total_frames,
    margin=0.04,
):
    """Random smooth 6-DOF motion with mean image motion ``target_px`` (camera 0), kept in view.

    ``rotation_ratio``: rotation step in degrees per centimetre of translation step. Draws a new
    random motion (seeded, deterministic) until one stays in view in all cameras.
    """
    last = None
    sample = model.vertices[:: max(1, model.vertices.shape[0] // 500)]
    for attempt in range(40):
        seed = _seed(options, name, 1000 + attempt)

        def make(scale, n=design_frames, seed=seed):
            return random_smooth_motion(
                n,
                start,
                seed,
                translation_step=0.01 * scale,
                rotation_step_deg=rotation_ratio * scale,
                translation_axes=axes,
                min_period=periods[0],
                max_period=periods[1],
            )

        def measure(p):
            return pixel_motion(sample, p, rig[0])["mean"]

        scale, _ = _calibrated_motion(make, measure, target_px)
        poses = make(scale, max(design_frames, total_frames))
        last = poses
        if _in_view(model, poses, rig, margin):
            return poses, attempt
    return last, -1


def _select(options: PresetOptions, total: int) -> list[int]:
    return list(range(0, total, options.every))[: max(1, -(-options.frames // options.every))]


def _degradations(options: PresetOptions, *, noise=0.0, uniform=0.0, blur=0.0) -> Degradations:
    return Degradations(
        noise_sigma=float(noise if options.noise is None else options.noise),
        uniform_noise_fraction=float(
            uniform if options.uniform_noise is None else options.uniform_noise
        ),
        blur_sigma=float(blur if options.blur is None else options.blur),
        motion_blur=float(options.motion_blur),
        motion_blur_samples=int(options.motion_blur_samples),
        jpeg_quality=int(options.jpeg_quality),
    )


def _finish(
    scene: Scene,
    options: PresetOptions,
    selected: list[int],
    design_rig,
    base_fps: float,
    camera_paths=None,
) -> Scene:
    """Subsample the recipe to ``selected`` source frames, resize cameras, record motion."""
    scene.target.poses = [scene.target.poses[i] for i in selected]
    for other in scene.others:
        other.poses = [other.poses[i] for i in selected]
    if scene.camera_path is not None:
        scene.camera_path = scene.camera_path[selected]
    if scene.light_directions is not None:
        scene.light_directions = scene.light_directions[selected]
    scene.noise_frames = list(selected)
    scene.fps = base_fps / options.every
    scene.cameras = _resize_rig(design_rig, options.size)
    scene.seed = int(options.seed)
    motion = pixel_motion(
        scene.target.model.vertices,
        np.stack([p.object2world for p in scene.target.poses]),
        scene.cameras[0],
        scene.camera_path,
    )
    scene.meta.update(
        {
            "motion_px_per_frame": {k: round(v, 3) for k, v in motion.items()},
            "source_frames": {
                "every": options.every,
                "first": selected[0],
                "last": selected[-1],
                "source_fps": base_fps,
            },
        }
    )
    return scene


# -- presets --------------------------------------------------------------------------------
def _teabox_fast(options: PresetOptions, default_frames: int) -> Scene:
    name = "teabox-fast"
    model = objs.tea_box(0)
    rig = stereo_rig(
        image_size=DEFAULT_SIZE,
        fov_x_deg=50,
        target=(0, 0, 0),
        distance=0.75,
        baseline=0.15,
        elevation_deg=15,
    )
    total = max(default_frames, options.frames)
    start = compose(rotation_about((0, 0, 1), np.radians(20)), (0, 0, 0))
    poses, attempt = _smooth_object_motion(
        options,
        name,
        model,
        rig,
        start,
        target_px=30.0,
        rotation_ratio=1.2,
        axes=(1.0, 0.3, 0.6),
        periods=(10, 30),
        design_frames=default_frames,
        total_frames=total,
    )
    scene = Scene(
        name=name,
        description="textured tea box, stereo, ~30 px mean motion per frame (paper Fig. 5)",
        target=SceneObject(model, list(poses), "target"),
        cameras=rig,
        background=_wall("coffee", (0, 0.7, 0.05), (2.0, 1.35)),
        degradations=_degradations(options),
        meta={
            "paper": "Fig. 5",
            "motion_design": {
                "target_mean_px": 30.0,
                "trajectory": "random smooth 6-DOF (sum of sinusoids, periods 10-30 frames)",
                "redraws": attempt,
            },
        },
    )
    return _finish(scene, options, _select(options, total), rig, 30.0)


def _puncher_noise(options: PresetOptions, default_frames: int) -> Scene:
    name = "puncher-noise"
    model = objs.puncher()
    rig = single_camera(
        image_size=DEFAULT_SIZE, fov_x_deg=50, target=(0, 0, 0), distance=0.6, elevation_deg=25
    )
    total = max(default_frames, options.frames)
    pose = np.eye(4)
    camera = _identity_camera(rig[0])
    px = rig[0].project(model.vertices)
    object_width = float(max(np.ptp(px[:, 0]), np.ptp(px[:, 1])))
    poses_static = np.repeat(pose[None], default_frames, axis=0)
    sample = model.vertices[:: max(1, model.vertices.shape[0] // 500)]
    chosen, attempt_used = None, -1
    for attempt in range(40):
        seed = _seed(options, name, 2000 + attempt)

        def make(scale, n=default_frames, seed=seed):
            return moving_camera(
                n,
                (0, 0, 0),
                seed,
                distance=0.6,
                elevation_deg=25,
                azimuth_deg=-90,
                azimuth_step_deg=3.0 * scale,
                elevation_step_deg=1.5 * scale,
                distance_step=0.01 * scale,
                target_step=0.03 * scale,
                target_axes=(1.0, 0.3, 0.3),
                min_period=5,
                max_period=12,
            )

        def measure(paths):
            return pixel_motion(sample, poses_static, camera, paths)["max"]

        scale, _ = _calibrated_motion(make, measure, 0.8 * object_width)
        chosen = make(scale, total)
        if _in_view(model, np.repeat(pose[None], total, axis=0), [camera], 0.01, chosen):
            attempt_used = attempt
            break
    scene = Scene(
        name=name,
        description="poorly textured puncher, moving camera, Gaussian noise sigma 60, 140 frames (paper Fig. 7)",
        target=SceneObject(model, [Pose(pose)] * total, "target"),
        cameras=CameraRig([camera]),
        camera_path=chosen,
        background=_wall("gravel", (0, 0.45, 0.0), (2.2, 1.6)),
        degradations=_degradations(options, noise=60.0),
        meta={
            "paper": "Fig. 7",
            "motion_design": {
                "target_max_px": round(0.8 * object_width, 1),
                "object_image_size_px": round(object_width, 1),
                "trajectory": "moving camera, sum of sinusoids (periods 5-12 frames) on azimuth/elevation/"
                "distance/look-at point",
                "redraws": attempt_used,
            },
        },
    )
    return _finish(scene, options, _select(options, total), CameraRig([camera]), 30.0)


def _identity_camera(camera: Camera) -> Camera:
    return Camera(camera.name, camera.width, camera.height, camera.K, camera.dist, np.eye(4))


def _clutter_boxes(seed, positions, sizes) -> list[SceneObject]:
    out = []
    for i, (position, size) in enumerate(zip(positions, sizes)):
        model = objs.occluder_box(size, textured=True, seed=[*seed, i])
        model.name = f"clutter{i}"
        out.append(
            SceneObject(model, [compose(rotation_about((0, 0, 1), 0.3 * i), position)], "clutter")
        )
    return out


def _stereo_noise(options: PresetOptions, default_frames: int) -> Scene:
    name = "stereo-noise"
    model = objs.spot_cow()
    rig = stereo_rig(
        image_size=DEFAULT_SIZE,
        fov_x_deg=50,
        target=(0, 0, 0),
        distance=0.65,
        baseline=0.12,
        elevation_deg=18,
    )
    total = max(default_frames, options.frames)
    start = compose(rotation_about((0, 0, 1), np.radians(-60)), (0, 0, 0))
    poses, attempt = _smooth_object_motion(
        options,
        name,
        model,
        rig,
        start,
        target_px=6.0,
        rotation_ratio=1.5,
        axes=(1.0, 0.4, 0.5),
        periods=(40, 120),
        design_frames=default_frames,
        total_frames=total,
    )
    clutter = _clutter_boxes(
        [0, 7],
        [(-0.32, 0.32, -0.05), (0.3, 0.38, 0.02), (0.05, 0.45, -0.12)],
        [(0.12, 0.1, 0.22), (0.1, 0.14, 0.3), (0.2, 0.1, 0.1)],
    )
    for c in clutter:
        c.poses = c.poses * total
    scene = Scene(
        name=name,
        description="Spot the cow (moderate texture) in clutter, stereo, 196 frames, noise sigma as "
        "parameter (paper Table I)",
        target=SceneObject(model, list(poses), "target"),
        cameras=rig,
        others=clutter,
        background=_wall("astronaut", (0, 0.75, 0.0), (1.9, 1.4)),
        degradations=_degradations(options),
        meta={
            "paper": "Table I",
            "noise_levels_paper": [0, 20, 40, 60, 80],
            "motion_design": {
                "target_mean_px": 6.0,
                "redraws": attempt,
                "trajectory": "random smooth 6-DOF, periods 40-120 frames",
            },
        },
    )
    return _finish(scene, options, _select(options, total), rig, 30.0)


def _turntable_scene(options, default_frames, name, model, description, paper, photo) -> Scene:
    rig = single_camera(
        image_size=DEFAULT_SIZE, fov_x_deg=45, target=(0, 0, 0), distance=0.55, elevation_deg=25
    )
    total = max(default_frames, options.frames)
    rng = np.random.default_rng(_seed(options, name))
    start_angle = float(rng.uniform(0, 360))
    direction = 1.0 if rng.random() < 0.5 else -1.0
    poses = turntable(
        total, (0, 0, 0), degrees_per_frame=1.5 * direction, start_angle_deg=start_angle
    )
    bottom = float(model.vertices[:, 2].min())
    disk = objs.Model(
        *objs.cylinder_mesh(0.13, 0.012, 48),
        name="turntable",
        vertex_colors=np.tile(np.array([90, 85, 80], np.uint8), (98, 1)),
    )
    disk_poses = turntable(
        total,
        (0, 0, bottom - 0.0061),
        degrees_per_frame=1.5 * direction,
        start_angle_deg=start_angle,
    )
    scene = Scene(
        name=name,
        description=description,
        target=SceneObject(model, list(poses), "target"),
        cameras=rig,
        others=[SceneObject(disk, list(disk_poses), "clutter")],
        background=_wall(photo, (0, 0.6, 0.1), (1.8, 1.3)),
        degradations=_degradations(options),
        meta={
            "paper": paper,
            "motion_design": {
                "turntable_deg_per_frame": 1.5 * direction,
                "start_angle_deg": round(start_angle, 3),
                "rotation_axis_world": [0, 0, 1],
            },
        },
    )
    return _finish(scene, options, _select(options, total), rig, 30.0)


def _teapot_turntable(options, default_frames):
    return _turntable_scene(
        options,
        default_frames,
        "teapot-turntable",
        objs.teapot(),
        "decorated teapot on a turntable, 1.5 deg/frame; uniform_noise=0.5 for Fig. 10's "
        "noisy variant",
        "Fig. 10",
        "rocket",
    )


def _car_turntable(options, default_frames):
    return _turntable_scene(
        options,
        default_frames,
        "car-turntable",
        objs.toy_car(0),
        "procedural toy car on a turntable, 1.5 deg/frame",
        "Fig. 11",
        "chelsea",
    )


def _occluders(options: PresetOptions, default_frames: int) -> Scene:
    name = "occluders"
    model = objs.teapot(seed=1)
    rig = stereo_rig(
        image_size=DEFAULT_SIZE,
        fov_x_deg=50,
        target=(0, 0, 0),
        distance=0.6,
        baseline=0.12,
        elevation_deg=15,
    )
    total = max(default_frames, options.frames)
    rng = np.random.default_rng(_seed(options, name))
    poses = sway(total, (0, 0, 0), rng, amplitude_deg=12.0, period=70.0, translation_amplitude=0.01)
    # Two boxes swing across in front of the teapot, back and forth (x = A sin(2 pi t / P + phase)),
    # at different depths and periods, so that they pass in front of it repeatedly.
    z1, z2 = rng.uniform(-0.03, 0.03, 2)
    # Start at the sides (no occlusion in frame 0), on opposite sides, the side drawn by the seed.
    side = 1.0 if rng.random() < 0.5 else -1.0
    phase1, phase2 = side * np.pi / 2, -side * np.pi / 2
    t = np.arange(total, dtype=np.float64)

    def swing(depth, height, period, phase, spin_deg):
        x = 0.3 * np.sin(2 * np.pi * t / period + phase)
        return [
            compose(rotation_about((0, 0, 1), np.radians(spin_deg * i)), (xi, depth, height))
            for i, xi in enumerate(x)
        ]

    box1 = objs.occluder_box((0.035, 0.035, 0.3), textured=True, seed=[options.seed, 11])
    box1.name = "occluder0"
    box2 = objs.occluder_box((0.05, 0.05, 0.26), color=(200, 120, 60))
    box2.name = "occluder1"
    scene = Scene(
        name=name,
        description="two boxes moving across a swaying teapot, stereo, occlusion ground truth "
        "(paper Figs. 12-13)",
        target=SceneObject(model, list(poses), "target"),
        cameras=rig,
        others=[
            SceneObject(box1, swing(-0.14, z1, 70.0, phase1, 0.3), "occluder"),
            SceneObject(box2, swing(-0.22, z2, 95.0, phase2, -0.2), "occluder"),
        ],
        background=_wall("coffee", (0, 0.6, 0.05), (1.8, 1.3)),
        degradations=_degradations(options),
        meta={
            "paper": "Figs. 12-13",
            "motion_design": {
                "sway_amplitude_deg": 12.0,
                "sway_period_frames": 70,
                "occluder_amplitude_m": 0.3,
                "occluder_periods_frames": [70, 95],
            },
        },
    )
    return _finish(scene, options, _select(options, total), rig, 30.0)


def _rbot_style(options: PresetOptions, default_frames: int) -> dict:
    name = "rbot-style"
    object_name = options.object_name or "spot"
    model = objs.make_object(object_name, 0)
    object_name = objs.object_label(object_name)
    k = RBOT_K.copy()
    eye = np.array([0.0, -0.5, 0.0])
    rig = CameraRig(
        [Camera("cam0", RBOT_SIZE[0], RBOT_SIZE[1], k, np.zeros(0), look_at(eye, (0, 0, 0)))]
    )
    total = max(default_frames, options.frames)
    start = compose(rotation_about((0, 0, 1), np.radians(30)), (0, 0, 0))
    poses, attempt = _smooth_object_motion(
        options,
        name,
        model,
        rig,
        start,
        target_px=8.0,
        rotation_ratio=2.5,
        axes=(1.0, 0.6, 0.7),
        periods=(30, 100),
        design_frames=default_frames,
        total_frames=total,
        margin=0.02,
    )
    light = dynamic_light_directions(total, np.random.default_rng(_seed(options, name, 1)))
    occluder_model = objs.occluder_box((0.05, 0.04, 0.09), textured=True, seed=[options.seed, 5])
    occluder_start = compose(np.eye(3), (0.06, -0.2, 0.02))
    occluder_poses = random_smooth_motion(
        total,
        occluder_start,
        _seed(options, name, 2),
        translation_step=0.006,
        rotation_step_deg=3.0,
        translation_axes=(1.0, 0.2, 1.0),
        min_period=25,
        max_period=80,
    )
    background = _wall("coffee", (0, 0.6, 0.0), (2.0, 1.5))
    scenes = {}
    for variant in RBOT_VARIANTS:
        dynamic = variant != "a_regular"
        noisy = variant == "c_noisy"
        others = (
            [SceneObject(occluder_model, list(occluder_poses), "occluder")]
            if variant == "d_occlusion"
            else []
        )
        scene = Scene(
            name=f"{name}-{variant}",
            description=f"RBOT-style {object_name}, variant {variant}",
            target=SceneObject(model, list(poses), "target"),
            cameras=rig,
            others=others,
            background=background,
            light_directions=light if dynamic else None,
            degradations=_degradations(
                options, noise=25.0 if noisy else 0.0, blur=1.0 if noisy else 0.0
            ),
            meta={
                "rbot_variant": variant,
                "rbot_object": object_name,
                "motion_design": {
                    "target_mean_px": 8.0,
                    "redraws": attempt,
                    "trajectory": "random smooth 6-DOF in front of one camera, periods 30-100 frames",
                },
            },
        )
        scenes[variant] = _finish(scene, options, _select(options, total), rig, 30.0)
    return scenes


PRESETS = {
    p.name: p
    for p in (
        Preset(
            "teabox-fast",
            "textured tea box, stereo, ~30 px motion per frame (Fig. 5)",
            60,
            _teabox_fast,
        ),
        Preset(
            "puncher-noise",
            "homogeneous puncher, moving camera, noise sigma 60, 140 frames (Fig. 7)",
            140,
            _puncher_noise,
        ),
        Preset(
            "stereo-noise",
            "Spot in clutter, stereo, 196 frames, noise sigma parameter (Table I)",
            196,
            _stereo_noise,
        ),
        Preset(
            "teapot-turntable",
            "teapot on a turntable, optional 50% uniform noise (Fig. 10)",
            120,
            _teapot_turntable,
        ),
        Preset("car-turntable", "toy car on a turntable (Fig. 11)", 120, _car_turntable),
        Preset(
            "occluders",
            "two boxes moving across a swaying teapot, stereo, occlusion gt (Figs. 12-13)",
            120,
            _occluders,
        ),
        Preset(
            "rbot-style",
            "RBOT-like set: regular / dynamic light / noisy / occlusion variants",
            100,
            _rbot_style,
        ),
        Preset(
            "running-4cam",
            "26-DOF body running on the spot (mocap), 4 grey cameras, 120 fps (Table II)",
            180,
            lambda options, frames: _human("running_scene", options, frames),
            fps=120.0,
        ),
        Preset(
            "running-4cam-dark",
            "running-4cam with dark, low-contrast clothing (few SIFT features)",
            180,
            lambda options, frames: _human("running_scene", options, frames, dark=True),
            fps=120.0,
        ),
        Preset(
            "running-4cam-plain",
            "running-4cam on the ground before a plain sky (no walls or boxes: the arms stand out)",
            180,
            lambda options, frames: _human("running_scene", options, frames, plain=True),
            fps=120.0,
        ),
        Preset(
            "waving-2cam",
            "26-DOF body waving its arms, legs still, 2 cameras, 30 fps (Fig. 14)",
            100,
            lambda options, frames: _human("waving_scene", options, frames),
        ),
    )
}


def _human(builder: str, options: PresetOptions, default_frames: int, **kwargs) -> Scene:
    """Articulated presets live in :mod:`cuetrack.synth.human` (imported on use)."""
    from cuetrack.synth import human

    return getattr(human, builder)(options, default_frames, **kwargs)


def list_presets() -> list[tuple[str, str]]:
    """``(name, one-line description)`` of every preset."""
    return [(p.name, p.description) for p in PRESETS.values()]


def parse_size(size) -> tuple[int, int] | None:
    """``(width, height)`` from a tuple or a ``"WxH"`` string; None stays None."""
    if size is None:
        return None
    if isinstance(size, str):
        try:
            w, h = (int(v) for v in size.lower().split("x"))
        except ValueError:
            raise ConfigError(f"expected a size like '640x480' for `size`, got {size!r}") from None
    else:
        try:
            w, h = (int(v) for v in size)
        except (TypeError, ValueError):
            raise ConfigError(f"expected (width, height) for `size`, got {size!r}") from None
    if w < 8 or h < 8:
        raise ConfigError(f"expected width and height >= 8 for `size`, got {w}x{h}")
    return w, h


def build_preset(
    name: str,
    *,
    seed: int = 0,
    frames: int | None = None,
    noise: float | None = None,
    uniform_noise: float | None = None,
    every: int = 1,
    size=None,
    blur: float | None = None,
    object_name: str | None = None,
    motion_blur: float = 0.0,
    motion_blur_samples: int = 0,
    jpeg_quality: int = 0,
):
    """The :class:`Scene` of a preset (a dict variant -> Scene for ``rbot-style``) without writing it.

    ``object_name`` (``rbot-style`` only): one of :data:`cuetrack.synth.objects.OBJECTS`, default
    ``spot``, or a mesh file (:func:`cuetrack.synth.objects.mesh_object`).
    """
    if name not in PRESETS:
        raise ConfigError(f"expected a preset name in {sorted(PRESETS)} for `name`, got `{name}`")
    preset = PRESETS[name]
    if int(every) < 1:
        raise ConfigError(f"expected every >= 1 for `every`, got {every}")
    if frames is not None and int(frames) < 1:
        raise ConfigError(f"expected frames >= 1 for `frames`, got {frames}")
    for label, value in (("noise", noise), ("blur", blur)):
        if value is not None and value < 0:
            raise ConfigError(f"expected {label} >= 0 for `{label}`, got {value}")
    if uniform_noise is not None and not 0 <= uniform_noise <= 1:
        raise ConfigError(
            f"expected uniform_noise in [0, 1] for `uniform_noise`, got {uniform_noise}"
        )
    if object_name is not None:
        if name != "rbot-style":
            raise ConfigError(
                f"expected no `object_name` for preset `{name}` (only rbot-style takes one), "
                f"got {object_name!r}"
            )
        objs.check_object_name(object_name)
    default_size = RBOT_SIZE if name == "rbot-style" else DEFAULT_SIZE
    options = PresetOptions(
        seed=int(seed),
        frames=int(frames) if frames is not None else preset.default_frames,
        every=int(every),
        size=parse_size(size) or default_size,
        noise=noise,
        uniform_noise=uniform_noise,
        blur=blur,
        object_name=object_name,
        motion_blur=float(motion_blur),
        motion_blur_samples=int(motion_blur_samples),
        jpeg_quality=int(jpeg_quality),
    )
    # the image options are checked before anything is built
    Degradations(
        motion_blur=options.motion_blur,
        motion_blur_samples=options.motion_blur_samples,
        jpeg_quality=options.jpeg_quality,
    )
    return preset.build(options, preset.default_frames)


def write_preset(
    name: str,
    out_dir,
    *,
    seed: int = 0,
    frames: int | None = None,
    noise: float | None = None,
    uniform_noise: float | None = None,
    every: int = 1,
    size=None,
    blur: float | None = None,
    progress: bool = True,
    object_name: str | None = None,
    motion_blur: float = 0.0,
    motion_blur_samples: int = 0,
    jpeg_quality: int = 0,
) -> Path:
    """Render a preset and write its sequence folder (DESIGN §9), frame by frame.

    Parameters
    ----------
    name : str
        See :func:`list_presets`.
    out_dir : path-like
        The sequence folder to create (for ``rbot-style``: a folder holding one sequence folder
        per variant and ``rbot_set.json``).
    seed : int
        Trajectory and noise seed.
    frames : int or None
        Source frames (before ``every``); default per preset.
    noise, uniform_noise, blur : float or None
        Override the preset's Gaussian noise σ (0–255), uniform-noise pixel fraction and blur σ (px).
    every : int
        Keep every k-th source frame (fps divided by k).
    size : (width, height), "WxH" or None
        Image size; default 640x480 (RBOT style: 640x512).
    progress : bool
    object_name : str or None
        ``rbot-style`` only: the object (:data:`cuetrack.synth.objects.OBJECTS`), default ``spot``.
    motion_blur, motion_blur_samples, jpeg_quality
        Motion blur (fraction of the frame interval the shutter is open) rendered from that many
        sub-frames, and JPEG compression at that quality (0: none); see
        :class:`cuetrack.synth.degradations.Degradations`.

    Returns
    -------
    Path of the written folder.
    """
    built = build_preset(
        name,
        seed=seed,
        frames=frames,
        noise=noise,
        uniform_noise=uniform_noise,
        every=every,
        size=size,
        blur=blur,
        object_name=object_name,
        motion_blur=motion_blur,
        motion_blur_samples=motion_blur_samples,
        jpeg_quality=jpeg_quality,
    )
    out_dir = Path(out_dir)
    extra = {
        "preset": name,
        "preset_options": {
            "seed": seed,
            "frames": frames,
            "every": every,
            "size": list(parse_size(size)) if size is not None else None,
            "noise": noise,
            "uniform_noise": uniform_noise,
            "blur": blur,
            "object_name": object_name,
            "motion_blur": motion_blur,
            "motion_blur_samples": motion_blur_samples,
            "jpeg_quality": jpeg_quality,
        },
    }
    if isinstance(built, dict):
        out_dir.mkdir(parents=True, exist_ok=True)
        for variant, scene in built.items():
            write_scene(scene, out_dir / variant, progress=progress, extra_meta=extra)
        (out_dir / "rbot_set.json").write_text(
            json.dumps(
                {
                    "format": "cuetrack-rbot-set",
                    "object": next(iter(built.values())).meta.get("rbot_object"),
                    "variants": list(built),
                    "preset": name,
                    "seed": seed,
                },
                indent=2,
            )
        )
        return out_dir
    return write_scene(built, out_dir, progress=progress, extra_meta=extra)
