"""Smooth, seeded motions for synthetic sequences (object poses and camera paths).

Every trajectory is a deterministic function of its seed: sums of a few sinusoids with random
frequencies and phases (C-infinity smooth, bounded), turntable rotations, swaying and linear
sweeps. Poses are 4x4 ``object2world`` (or ``camera2world``) arrays, metres and radians; the world
is z-up. Magnitudes in pixels per frame depend on the camera; :func:`pixel_motion` measures them
(the presets record the measured values in ``sequence.json``).
"""

from __future__ import annotations

import numpy as np

from cuetrack.errors import InputError
from cuetrack.geometry.twist import exp_rotation


def _rng(seed) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def _check_frames(num_frames) -> int:
    n = int(num_frames)
    if n < 1:
        raise InputError(f"expected at least 1 frame for `num_frames`, got {num_frames}")
    return n


def smooth_signal(
    num_frames: int,
    dims: int,
    seed=0,
    *,
    num_components: int = 3,
    min_period: float = 20.0,
    max_period: float = 120.0,
) -> np.ndarray:
    """A smooth random signal: per dimension a sum of sinusoids, normalised to unit peak speed.

    Parameters
    ----------
    num_frames, dims : int
    seed : int or numpy Generator
    num_components : int
        Sinusoids per dimension.
    min_period, max_period : float
        Range of the periods in frames.

    Returns
    -------
    (num_frames, dims) float
        Zero at frame 0; each dimension's largest frame-to-frame step is 1.
    """
    n = _check_frames(num_frames)
    rng = _rng(seed)
    t = np.arange(n, dtype=np.float64)[:, None, None]
    periods = rng.uniform(min_period, max_period, size=(1, dims, num_components))
    phases = rng.uniform(0, 2 * np.pi, size=(1, dims, num_components))
    amplitudes = rng.uniform(0.5, 1.0, size=(1, dims, num_components))
    omega = 2 * np.pi / periods
    signal = (amplitudes / omega * (np.sin(omega * t + phases) - np.sin(phases))).sum(-1)
    # Normalise the analytic peak speed (sum of amplitudes) so that steps are <= 1.
    speed = amplitudes.sum(-1)
    return signal / speed


def rotation_about(axis, angle: float) -> np.ndarray:
    """3x3 rotation by ``angle`` radians about ``axis``."""
    axis = np.asarray(axis, dtype=np.float64)
    return exp_rotation(axis / np.linalg.norm(axis) * angle)


def compose(rotation=None, translation=None) -> np.ndarray:
    """4x4 transform from a 3x3 rotation and a translation."""
    out = np.eye(4)
    if rotation is not None:
        out[:3, :3] = rotation
    if translation is not None:
        out[:3, 3] = translation
    return out


def random_smooth_motion(
    num_frames: int,
    start,
    seed=0,
    *,
    translation_step: float = 0.01,
    rotation_step_deg: float = 2.0,
    translation_axes=(1.0, 1.0, 1.0),
    min_period: float = 20.0,
    max_period: float = 120.0,
) -> np.ndarray:
    """Random smooth 6-DOF object motion starting at ``start``.

    Parameters
    ----------
    num_frames : int
    start : (4, 4) float
        object2world at frame 0.
    translation_step : float
        Largest translation per frame along each axis, metres.
    rotation_step_deg : float
        Largest rotation-vector change per frame along each axis, degrees.
    translation_axes : (3,) float
        World-axis weights of the translation (e.g. (1, 0, 1) for motion in the x-z plane).

    Returns
    -------
    (num_frames, 4, 4) float
        object2world per frame. Rotations are about the object's centre, in the world frame.
    """
    rng = _rng(seed)
    signal = smooth_signal(num_frames, 6, rng, min_period=min_period, max_period=max_period)
    start = np.asarray(start, dtype=np.float64)
    out = np.empty((signal.shape[0], 4, 4))
    for i, s in enumerate(signal):
        rotation = exp_rotation(np.radians(rotation_step_deg) * s[3:])
        translation = translation_step * s[:3] * np.asarray(translation_axes, dtype=np.float64)
        out[i] = compose(rotation @ start[:3, :3], start[:3, 3] + translation)
    return out


def turntable(
    num_frames: int,
    center,
    *,
    degrees_per_frame: float = 2.0,
    start_angle_deg: float = 0.0,
    tilt=None,
) -> np.ndarray:
    """An object on a turntable: rotation about the world z axis through ``center``.

    Parameters
    ----------
    center : (3,) float
        Position of the object origin, metres.
    degrees_per_frame : float
    tilt : (3, 3) float or None
        Fixed rotation applied in the object frame before the turntable rotation.

    Returns
    -------
    (num_frames, 4, 4) float
    """
    n = _check_frames(num_frames)
    base = np.eye(3) if tilt is None else np.asarray(tilt, dtype=np.float64)
    angles = np.radians(start_angle_deg + degrees_per_frame * np.arange(n))
    return np.stack([compose(rotation_about((0, 0, 1), a) @ base, center) for a in angles])


def sway(
    num_frames: int,
    center,
    seed=0,
    *,
    amplitude_deg: float = 15.0,
    period: float = 60.0,
    translation_amplitude: float = 0.01,
) -> np.ndarray:
    """A swaying object (paper Figs. 12–13): rocking about two horizontal axes and about z.

    Returns
    -------
    (num_frames, 4, 4) float
    """
    n = _check_frames(num_frames)
    rng = _rng(seed)
    t = np.arange(n, dtype=np.float64)
    phases = rng.uniform(0, 2 * np.pi, 4)
    a = np.radians(amplitude_deg)
    out = np.empty((n, 4, 4))
    for i, ti in enumerate(t):
        w = 2 * np.pi * ti / period
        angles = a * np.array(
            [
                np.sin(w + phases[0]) - np.sin(phases[0]),
                0.6 * (np.sin(0.7 * w + phases[1]) - np.sin(phases[1])),
                0.8 * (np.sin(0.5 * w + phases[2]) - np.sin(phases[2])),
            ]
        )
        shift = translation_amplitude * np.array(
            [np.sin(0.4 * w + phases[3]) - np.sin(phases[3]), 0, 0]
        )
        out[i] = compose(exp_rotation(angles), np.asarray(center, float) + shift)
    return out


def linear_sweep(
    num_frames: int,
    start,
    end,
    *,
    rotation_deg_per_frame: float = 0.0,
    axis=(0, 0, 1),
    ease: bool = True,
) -> np.ndarray:
    """An object moving from ``start`` to ``end`` (positions, metres), e.g. an occluder.

    ``ease`` uses a smooth (cosine) speed profile instead of constant speed.

    Returns
    -------
    (num_frames, 4, 4) float
    """
    n = _check_frames(num_frames)
    s = np.linspace(0.0, 1.0, n)
    if ease:
        s = 0.5 - 0.5 * np.cos(np.pi * s)
    start, end = np.asarray(start, float), np.asarray(end, float)
    return np.stack(
        [
            compose(
                rotation_about(axis, np.radians(rotation_deg_per_frame * i)),
                start + si * (end - start),
            )
            for i, si in enumerate(s)
        ]
    )


def moving_camera(
    num_frames: int,
    target,
    seed=0,
    *,
    distance: float = 0.6,
    elevation_deg: float = 25.0,
    azimuth_deg: float = -90.0,
    azimuth_step_deg: float = 1.0,
    elevation_step_deg: float = 0.5,
    distance_step: float = 0.004,
    target_step: float = 0.004,
    target_axes=(1.0, 1.0, 1.0),
    min_period: float = 20.0,
    max_period: float = 120.0,
) -> np.ndarray:
    """A hand-held-like camera path looking at (a wandering point near) ``target``.

    The camera moves smoothly on a sphere around the target (azimuth, elevation and distance
    vary as seeded smooth signals) while its look-at point wanders by ``target_step`` per
    frame at most (per world axis, weighted by ``target_axes``).

    Returns
    -------
    (num_frames, 4, 4) float
        camera2world per frame (OpenCV camera axes).
    """
    n = _check_frames(num_frames)
    rng = _rng(seed)
    signal = smooth_signal(n, 6, rng, min_period=min_period, max_period=max_period)
    target = np.asarray(target, dtype=np.float64)
    azimuth = np.radians(azimuth_deg + azimuth_step_deg * signal[:, 0])
    elevation = np.radians(elevation_deg + elevation_step_deg * signal[:, 1])
    d = distance + distance_step * signal[:, 2]
    look = target + target_step * signal[:, 3:6] * np.asarray(target_axes, dtype=np.float64)
    eye = target + d[:, None] * np.stack(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ],
        axis=1,
    )
    # Vectorised look_at (OpenCV axes, world z up): rows of R are the camera x, y, z axes.
    z = look - eye
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    x = np.cross(np.array([0.0, 0.0, -1.0]), z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    out = np.zeros((n, 4, 4))
    out[:, :3, 0], out[:, :3, 1], out[:, :3, 2] = x, y, z  # camera2world rotation = R^T
    out[:, :3, 3] = eye
    out[:, 3, 3] = 1.0
    return out


def pixel_motion(
    points_object, object2world_per_frame, camera, camera2world_per_frame=None
) -> dict:
    """Measured image motion of model points between consecutive frames.

    Parameters
    ----------
    points_object : (N, 3) float
        Model points (e.g. the vertices), object frame.
    object2world_per_frame : (T, 4, 4) float
    camera : Camera
    camera2world_per_frame : (T, 4, 4) float or None
        For a moving camera; else the camera's own extrinsics.

    Returns
    -------
    dict
        ``mean``/``max`` over frames of the mean point displacement, and ``max_point``
        (largest single point displacement), pixels per frame.
    """
    from cuetrack.geometry.twist import invert_transform

    points = np.asarray(points_object, dtype=np.float64)
    poses = np.asarray(object2world_per_frame, dtype=np.float64)
    if poses.shape[0] < 2:
        return {"mean": 0.0, "max": 0.0, "max_point": 0.0}
    if camera2world_per_frame is None:
        world2camera = np.broadcast_to(camera.world2camera, poses.shape)
    else:
        world2camera = np.stack([invert_transform(t) for t in camera2world_per_frame])
    t = world2camera @ poses  # (T, 4, 4) object -> camera
    p = np.matmul(points[None], np.transpose(t[:, :3, :3], (0, 2, 1))) + t[:, None, :3, 3]
    pixels = camera.project_camera_points(p.reshape(-1, 3)).reshape(poses.shape[0], -1, 2)
    steps = np.linalg.norm(np.diff(pixels, axis=0), axis=2)  # (T-1, N)
    per_frame = steps.mean(1)
    return {
        "mean": float(per_frame.mean()),
        "max": float(per_frame.max()),
        "max_point": float(steps.max()),
    }
