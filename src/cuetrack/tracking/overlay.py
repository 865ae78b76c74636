"""Overlay images: the tracked silhouette contour and the object's axes drawn on a frame."""

from __future__ import annotations

import cv2
import numpy as np

from cuetrack.camera import Camera
from cuetrack.geometry.chain import Pose


def to_bgr(image: np.ndarray) -> np.ndarray:
    """uint8 BGR copy of a grey or RGB image."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        image = np.clip(image, 0, 255).astype(np.uint8)
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    return cv2.cvtColor(image, cv2.COLOR_RGB2BGR)


def draw_overlay(
    image: np.ndarray,
    camera: Camera,
    pose: Pose,
    mask_roi: np.ndarray,
    roi: tuple[int, int, int, int],
    axis_length: float,
    color=(0, 255, 0),
    reference_mask: np.ndarray | None = None,
    label: str | None = None,
    others=(),
) -> np.ndarray:
    """BGR image with the silhouette contour (``mask_roi`` placed at ``roi``) and the object axes.

    ``reference_mask`` (full image, e.g. ground truth) is drawn in magenta underneath;
    ``others``: ``(mask_roi, roi)`` silhouettes of other tracked objects (known occluders),
    drawn in orange underneath.
    """
    out = to_bgr(image)
    if reference_mask is not None:
        contours, _ = cv2.findContours(reference_mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, contours, -1, (255, 0, 255), 1, cv2.LINE_AA)
    for other_mask, other_roi in others:
        contours, _ = cv2.findContours(np.asarray(other_mask, np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE,
                                       offset=(int(other_roi[0]), int(other_roi[1])))
        cv2.drawContours(out, contours, -1, (0, 165, 255), 2, cv2.LINE_AA)
    contours, _ = cv2.findContours(mask_roi.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE,
                                   offset=(int(roi[0]), int(roi[1])))
    cv2.drawContours(out, contours, -1, color, 2, cv2.LINE_AA)
    origin = pose.object2world[:3, 3]
    axes = origin + axis_length * pose.object2world[:3, :3].T
    points = np.vstack([origin, axes])
    if np.all(camera.world_to_camera(points)[:, 2] > 1e-6):
        pixels = camera.project(points)
        if np.all(np.isfinite(pixels)) and np.abs(pixels).max() < 1e5:
            p0 = tuple(int(round(v)) for v in pixels[0])
            for i, c in enumerate([(0, 0, 255), (0, 255, 0), (255, 0, 0)]):
                cv2.line(out, p0, tuple(int(round(v)) for v in pixels[i + 1]), c, 2, cv2.LINE_AA)
    if label:
        cv2.putText(out, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 2, cv2.LINE_AA)
        cv2.putText(out, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return out
