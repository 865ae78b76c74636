"""Camera rigs for synthetic sequences: stereo pairs and rings of cameras (world z-up).

The paper's experiments use calibrated stereo pairs (Figs. 5, 12–13, Table I), a single
(moving) camera (Fig. 7) and four cameras around a person (Table II). Cameras are pinhole
without distortion, named ``cam0``, ``cam1``, ….
"""

from __future__ import annotations

import numpy as np

from cuetrack.camera import Camera, CameraRig, intrinsics_from_fov, look_at
from cuetrack.errors import InputError


def pixels_in_image(camera: Camera, pixels: np.ndarray, margin_fraction: float) -> bool:
    """True when all (N, 2) ``pixels`` lie inside ``camera``'s image, ``margin_fraction`` of its
    size away from every border."""
    mx, my = margin_fraction * camera.width, margin_fraction * camera.height
    return bool(
        pixels[:, 0].min() >= mx
        and pixels[:, 0].max() <= camera.width - 1 - mx
        and pixels[:, 1].min() >= my
        and pixels[:, 1].max() <= camera.height - 1 - my
    )


def _eye(target, distance, azimuth_deg, elevation_deg):
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    return np.asarray(target, float) + distance * np.array(
        [np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)]
    )


def single_camera(
    *,
    image_size=(640, 480),
    fov_x_deg: float = 50.0,
    target=(0, 0, 0),
    distance: float = 0.6,
    azimuth_deg: float = -90.0,
    elevation_deg: float = 20.0,
    name: str = "cam0",
) -> CameraRig:
    """One camera at ``distance`` from ``target`` (azimuth measured from +x about z, -90° = looking along +y)."""
    width, height = image_size
    k = intrinsics_from_fov(width, height, fov_x_deg)
    eye = _eye(target, distance, azimuth_deg, elevation_deg)
    return CameraRig([Camera(name, width, height, k, np.zeros(0), look_at(eye, target))])


def stereo_rig(
    *,
    image_size=(640, 480),
    fov_x_deg: float = 50.0,
    target=(0, 0, 0),
    distance: float = 0.6,
    baseline: float = 0.12,
    azimuth_deg: float = -90.0,
    elevation_deg: float = 20.0,
    verge: bool = True,
) -> CameraRig:
    """Two cameras ``baseline`` metres apart, both looking at ``target`` (verged) or parallel.

    Parameters
    ----------
    image_size : (width, height)
    fov_x_deg : float
        Horizontal field of view.
    target : (3,) float
        The point both cameras look at (or the left camera, when not verged).
    distance : float
        From the rig centre to ``target``, metres.
    baseline : float
        Camera separation, metres.
    azimuth_deg, elevation_deg : float
        Direction from ``target`` to the rig centre.
    """
    if baseline <= 0:
        raise InputError(f"expected a positive baseline for `baseline`, got {baseline}")
    width, height = image_size
    k = intrinsics_from_fov(width, height, fov_x_deg)
    target = np.asarray(target, float)
    center = _eye(target, distance, azimuth_deg, elevation_deg)
    forward = (target - center) / np.linalg.norm(target - center)
    right = np.cross(forward, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    cameras = []
    for i, side in enumerate((-0.5, 0.5)):
        eye = center + side * baseline * right
        look = target if verge else target + side * baseline * right
        cameras.append(Camera(f"cam{i}", width, height, k, np.zeros(0), look_at(eye, look)))
    return CameraRig(cameras)


def ring_rig(
    num_cameras: int,
    radius: float,
    height: float,
    target=(0, 0, 1.0),
    *,
    image_size=(640, 480),
    fov_x_deg: float = 55.0,
    start_azimuth_deg: float = -90.0,
) -> CameraRig:
    """``num_cameras`` cameras evenly spaced on a horizontal circle, all looking at ``target``.

    Parameters
    ----------
    num_cameras : int
    radius : float
        Circle radius about the vertical line through ``target``, metres.
    height : float
        Camera height (world z), metres.
    target : (3,) float
    image_size : (width, height)
    fov_x_deg : float
    start_azimuth_deg : float
        Azimuth of camera 0 (from +x about z).
    """
    if int(num_cameras) < 1 or radius <= 0:
        raise InputError(
            f"expected num_cameras >= 1 and radius > 0, got {num_cameras} and {radius}"
        )
    width, image_height = image_size
    k = intrinsics_from_fov(width, image_height, fov_x_deg)
    target = np.asarray(target, float)
    cameras = []
    for i in range(int(num_cameras)):
        a = np.radians(start_azimuth_deg + 360.0 * i / num_cameras)
        eye = np.array([target[0] + radius * np.cos(a), target[1] + radius * np.sin(a), height])
        cameras.append(Camera(f"cam{i}", width, image_height, k, np.zeros(0), look_at(eye, target)))
    return CameraRig(cameras)
