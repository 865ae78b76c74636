"""Tracking renders: silhouette, depth, surface points, visibility and the shape prior Phi0.

What the tracking stages read from a render of the model at the current pose (paper Fig. 2):

* Section III-B (flow correspondences) and III-D (SIFT, "closest projected vertex"): the
  projected vertices, their depth and which of them are visible.
* Section III-C (occlusion, Eqs. 9-10): the surface point X (rest-pose model frame) seen at
  every pixel of the object region.
* Section IV-A (Eq. 11): Phi0(chi), the signed distance of the projected silhouette.
* Section IV-B (Eq. 14-15): the contour of Phi0 with the 3D surface point of every contour
  pixel.

Everything lives in a region of interest (ROI) around the projected model; arrays are
ROI-sized, helpers convert between ROI and full-image coordinates. The rasteriser and its
conventions (pixel centres at integers, top-left fill rule, near-plane clipping, mild
distortion) are described in :mod:`cuetrack.render.rasterizer`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from cuetrack.camera import Camera
from cuetrack.errors import InputError, ShapeError, check_array
from cuetrack.geometry.chain import Pose
from cuetrack.geometry.twist import invert_transform
from cuetrack.model.mesh import Model
from cuetrack.render.rasterizer import check_roi, rasterize

__all__ = [
    "TrackingRender",
    "auto_roi",
    "project_model",
    "render_tracking",
    "render_tracking_all",
    "signed_distance",
]


@dataclass
class TrackingRender:
    """A render of one model at one pose in one camera, restricted to an ROI.

    Attributes
    ----------
    camera : Camera
    roi : tuple of int
        ``(x0, y0, x1, y1)`` in full-image pixels, exclusive end; arrays below are
        ``(h, w) = (y1 - y0, x1 - x0)``.
    mask : (h, w) bool
        Silhouette of the projected model.
    depth : (h, w) float32
        Camera z of the visible surface, ``+inf`` outside the silhouette.
    triangle_ids : (h, w) int32
        Visible triangle, -1 outside.
    segment_ids : (h, w) int32
        Segment of the visible surface (``model.face_segments``), -1 outside.
    points_model : (h, w, 3) float32
        Rest-pose model-frame point of the visible surface (0 outside): posing it with its
        segment's transform and projecting it gives back the pixel.
    sdf : (h, w) float32 or None
        Phi0, signed distance of the silhouette in pixels, > 0 inside (see
        :func:`signed_distance`); None when not computed.
    vertices_pixels : (V, 2) float64
        Projected vertices, full-image pixels (NaN for vertices behind the near plane).
    vertices_depth : (V,) float64
        Camera z of the vertices.
    visible_vertices : (V,) bool
        Vertex projects into the ROI, lies in front of the near plane and is not hidden: its
        depth is at most the z-buffer depth plus a tolerance at one of the four pixel
        centres around its projection (vertices within a pixel of an occluding contour
        count as visible).
    barycentrics : (h, w, 3) float32
        Perspective-correct barycentrics of the visible triangle's vertices (0 outside).
    """

    camera: Camera
    roi: tuple
    mask: np.ndarray
    depth: np.ndarray
    triangle_ids: np.ndarray
    segment_ids: np.ndarray
    points_model: np.ndarray
    sdf: np.ndarray | None
    vertices_pixels: np.ndarray
    vertices_depth: np.ndarray
    visible_vertices: np.ndarray
    barycentrics: np.ndarray | None = None

    # -- coordinates ----------------------------------------------------------------------
    @property
    def offset(self) -> np.ndarray:
        """(2,) full-image pixel (x, y) of ROI pixel (0, 0)."""
        return np.array(self.roi[:2], dtype=np.float64)

    @property
    def shape(self) -> tuple[int, int]:
        """ROI array shape (h, w)."""
        return self.roi[3] - self.roi[1], self.roi[2] - self.roi[0]

    @property
    def is_empty(self) -> bool:
        """True when no pixel of the model is drawn."""
        return not bool(self.mask.any())

    def to_roi(self, pixels_image) -> np.ndarray:
        """(N, 2) full-image pixels -> ROI pixels."""
        return check_array(pixels_image, (None, 2), "pixels_image") - self.offset

    def to_image(self, pixels_roi) -> np.ndarray:
        """(N, 2) ROI pixels -> full-image pixels."""
        return check_array(pixels_roi, (None, 2), "pixels_roi") + self.offset

    def paste(self, array, fill=0) -> np.ndarray:
        """A full-image ``(H, W, ...)`` copy of an ROI-sized ``array``, ``fill`` elsewhere."""
        array = np.asarray(array)
        if array.shape[:2] != self.shape:
            raise ShapeError(
                f"expected an ROI-sized array {self.shape} for `array`, got {array.shape[:2]}"
            )
        out = np.full(
            (self.camera.height, self.camera.width) + array.shape[2:], fill, dtype=array.dtype
        )
        x0, y0, x1, y1 = self.roi
        out[y0:y1, x0:x1] = array
        return out

    # -- lookups --------------------------------------------------------------------------
    def lookup(self, pixels_image) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Surface points at (rounded) full-image pixels.

        Parameters
        ----------
        pixels_image : (N, 2) float

        Returns
        -------
        points_model : (N, 3) float64
            Rest-pose model points (0 where invalid).
        segment_ids : (N,) int64
            -1 where invalid.
        valid : (N,) bool
            The pixel lies in the ROI and inside the silhouette.
        """
        pixels = self.to_roi(pixels_image)
        h, w = self.shape
        with np.errstate(invalid="ignore"):
            # Nearest pixel centre; floor(x + 0.5) keeps ties independent of the ROI offset.
            cols = np.floor(pixels[:, 0] + 0.5)
            rows = np.floor(pixels[:, 1] + 0.5)
        inside = (
            np.isfinite(cols)
            & np.isfinite(rows)
            & (cols >= 0)
            & (cols < w)
            & (rows >= 0)
            & (rows < h)
        )
        cols = np.where(inside, cols, 0).astype(np.int64)
        rows = np.where(inside, rows, 0).astype(np.int64)
        valid = inside.copy()
        valid[inside] = self.mask[rows[inside], cols[inside]]
        points = np.zeros((pixels.shape[0], 3))
        segments = np.full(pixels.shape[0], -1, dtype=np.int64)
        points[valid] = self.points_model[rows[valid], cols[valid]]
        segments[valid] = self.segment_ids[rows[valid], cols[valid]]
        return points, segments, valid

    def contour_mask(self) -> np.ndarray:
        """(h, w) bool: silhouette pixels with a 4-neighbour (inside the ROI) outside it.

        The ROI border itself is not a contour.
        """
        m = self.mask
        edge = np.zeros_like(m)
        edge[1:, :] |= m[1:, :] & ~m[:-1, :]
        edge[:-1, :] |= m[:-1, :] & ~m[1:, :]
        edge[:, 1:] |= m[:, 1:] & ~m[:, :-1]
        edge[:, :-1] |= m[:, :-1] & ~m[:, 1:]
        return edge

    def contour(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Contour pixels of the silhouette (Section IV-B) with their surface points.

        Returns
        -------
        pixels : (N, 2) float64
            Full-image (x, y) of the inner contour pixels (see :meth:`contour_mask`).
        points_model : (N, 3) float64
            Rest-pose model points seen there.
        segment_ids : (N,) int64
        """
        rows, cols = np.nonzero(self.contour_mask())
        pixels = np.stack([cols, rows], axis=1).astype(np.float64) + self.offset
        return (
            pixels,
            self.points_model[rows, cols].astype(np.float64),
            self.segment_ids[rows, cols].astype(np.int64),
        )

    def visible_vertex_indices(self) -> np.ndarray:
        """(K,) indices of the visible vertices."""
        return np.flatnonzero(self.visible_vertices)


@njit(cache=True, nogil=True)
def _surface_points_kernel(
    triangle_ids,
    barycentrics,
    faces,
    vertices_camera,
    face_segments,
    camera2model,
    segment_ids,
    points_model,
):
    """Per pixel: posed surface point (perspective-correct barycentrics), then the inverse
    of its segment's transform (camera -> rest-pose model frame)."""
    h, w = triangle_ids.shape
    for row in range(h):
        for col in range(w):
            f = triangle_ids[row, col]
            if f < 0:
                continue
            px = 0.0
            py = 0.0
            pz = 0.0
            for k in range(3):
                b = barycentrics[row, col, k]
                v = faces[f, k]
                px += b * vertices_camera[v, 0]
                py += b * vertices_camera[v, 1]
                pz += b * vertices_camera[v, 2]
            s = face_segments[f]
            segment_ids[row, col] = s
            for i in range(3):
                points_model[row, col, i] = (
                    camera2model[s, i, 0] * px
                    + camera2model[s, i, 1] * py
                    + camera2model[s, i, 2] * pz
                    + camera2model[s, i, 3]
                )


# -- pieces -----------------------------------------------------------------------------------
def auto_roi(
    vertices_pixels,
    vertices_depth,
    width: int,
    height: int,
    *,
    margin: float = 16.0,
    margin_fraction: float = 0.1,
    z_near: float = 1e-2,
) -> tuple:
    """ROI around the projected vertices.

    Bounding box of the vertices in front of ``z_near``, grown on every side by
    ``margin + margin_fraction * max(box width, box height)`` pixels and clipped to the image.
    When a vertex lies behind ``z_near`` clipped triangles can reach any pixel, so the ROI is
    the full image; when no vertex lies in front the ROI is empty ``(0, 0, 0, 0)``. A box
    wholly outside the image becomes an empty ROI at the nearest image border.

    Parameters
    ----------
    vertices_pixels : (V, 2) float
    vertices_depth : (V,) float
    width, height : int
        Image size.
    margin : float
        Pixels, default 16.
    margin_fraction : float
        Fraction of the box size, default 0.1.
    z_near : float
        Near plane, metres.

    Returns
    -------
    tuple of int
        ``(x0, y0, x1, y1)``, exclusive end.
    """
    pixels = np.asarray(vertices_pixels, dtype=np.float64)
    depth = np.asarray(vertices_depth, dtype=np.float64)
    if margin < 0 or margin_fraction < 0:
        raise InputError(
            f"expected margin >= 0 and margin_fraction >= 0, got {margin} and {margin_fraction}"
        )
    front = depth >= z_near
    if not np.any(front):
        return (0, 0, 0, 0)
    if not np.all(front):
        return (0, 0, int(width), int(height))
    p = pixels[front]
    p = p[np.all(np.isfinite(p), axis=1)]
    if p.shape[0] == 0:
        return (0, 0, 0, 0)
    lo = p.min(axis=0)
    hi = p.max(axis=0)
    grow = margin + margin_fraction * float(np.max(hi - lo))
    lo = np.floor(lo - grow)
    hi = np.ceil(hi + grow) + 1
    # Clip in float first: projections may be huge.
    x0 = int(np.clip(lo[0], 0, width))
    x1 = int(np.clip(hi[0], 0, width))
    y0 = int(np.clip(lo[1], 0, height))
    y1 = int(np.clip(hi[1], 0, height))
    return (x0, y0, max(x0, x1), max(y0, y1))


def signed_distance(mask) -> np.ndarray:
    """Phi0 of Section IV-A: signed Euclidean distance of a silhouette, pixels, > 0 inside.

    ``sdf = d_in - 0.5`` inside and ``0.5 - d_out`` outside, with ``d_in`` (``d_out``) the
    exact Euclidean distance (OpenCV ``distanceTransform``, ``DIST_L2``,
    ``DIST_MASK_PRECISE``) from a pixel centre to the nearest pixel centre outside
    (inside) the silhouette. The half-pixel offset puts the zero level on the boundary
    between pixels: |sdf| = 0.5 on both sides of it. Pixels beyond the array border are not
    counted as outside. An empty mask gives ``-(h + w)`` everywhere, a full one ``h + w``.

    Parameters
    ----------
    mask : (h, w) bool

    Returns
    -------
    (h, w) float32
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ShapeError(f"expected a 2D mask for `mask`, got shape {mask.shape}")
    h, w = mask.shape
    if mask.size == 0:
        return np.zeros((h, w), dtype=np.float32)
    if not mask.any():
        return np.full((h, w), -float(h + w), dtype=np.float32)
    if mask.all():
        return np.full((h, w), float(h + w), dtype=np.float32)
    inside = mask.astype(np.uint8)
    d_in = cv2.distanceTransform(inside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    d_out = cv2.distanceTransform(1 - inside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.where(mask, d_in - 0.5, 0.5 - d_out).astype(np.float32, copy=False)


def _visible_vertices(
    vertices_pixels, vertices_depth, zbuffer, roi, z_near, tolerance
) -> np.ndarray:
    """(V,) bool: in front of ``z_near``, nearest pixel in the ROI, and not hidden.

    A vertex is hidden when its depth exceeds the z-buffer by more than ``tolerance`` at all
    of the (up to) four pixel centres around its projection that lie in the ROI. Taking the
    farthest of the four keeps vertices on steep surfaces and at the rim visible; a vertex
    within one pixel of an occluding contour counts as visible.
    """
    x0, y0, _, _ = roi
    h, w = zbuffer.shape
    with np.errstate(invalid="ignore"):
        x = vertices_pixels[:, 0] - x0
        y = vertices_pixels[:, 1] - y0
        cols = np.floor(x + 0.5)
        rows = np.floor(y + 0.5)
        inside = (vertices_depth >= z_near) & (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    visible = inside.copy()
    idx = np.flatnonzero(inside)
    if idx.size == 0:
        return visible
    c0 = np.floor(x[idx]).astype(np.int64)
    r0 = np.floor(y[idx]).astype(np.int64)
    farthest = np.full(idx.size, -np.inf)
    for dr in (0, 1):
        for dc in (0, 1):
            r = r0 + dr
            c = c0 + dc
            ok = (r >= 0) & (r < h) & (c >= 0) & (c < w)
            values = np.full(idx.size, -np.inf)
            values[ok] = zbuffer[r[ok], c[ok]]
            farthest = np.maximum(farthest, values)
    visible[idx] = vertices_depth[idx] <= farthest + tolerance
    return visible


def project_model(model: Model, pose: Pose, camera: Camera, z_near: float = 1e-2):
    """Posed vertices of ``model`` in the world and camera frames and their projections.

    Returns
    -------
    vertices_world : (V, 3) float64
    vertices_camera : (V, 3) float64
    vertices_pixels : (V, 2) float64
        With distortion; NaN for vertices behind ``z_near``.
    """
    vertices_world = model.tree.posed_points(pose, model.vertices, model.vertex_segments)
    vertices_camera = camera.world_to_camera(vertices_world)
    front = vertices_camera[:, 2] >= z_near
    vertices_pixels = np.full((vertices_camera.shape[0], 2), np.nan)
    if np.any(front):
        vertices_pixels[front] = camera.project_camera_points(vertices_camera[front])
    return vertices_world, vertices_camera, vertices_pixels


def _check_inputs(model, pose, camera):
    if not isinstance(model, Model):
        raise InputError(f"expected a Model for `model`, got {type(model).__name__}")
    if not isinstance(pose, Pose):
        raise InputError(f"expected a Pose for `pose`, got {type(pose).__name__}")
    if not isinstance(camera, Camera):
        raise InputError(f"expected a Camera for `camera`, got {type(camera).__name__}")


def render_tracking(
    model: Model,
    pose: Pose,
    camera: Camera,
    roi="auto",
    *,
    margin: float = 16.0,
    margin_fraction: float = 0.1,
    compute_sdf: bool = True,
    z_near: float = 1e-2,
    visibility_tolerance: float = 0.01,
) -> TrackingRender:
    """Render ``model`` at ``pose`` in ``camera`` for tracking.

    Parameters
    ----------
    model : Model
        Rigid or articulated model.
    pose : Pose
        chi = (xi, theta) of Eq. (2).
    camera : Camera
    roi : "auto", None or tuple of int
        ``"auto"``: the projected vertices' bounding box plus a margin (:func:`auto_roi`);
        None: the full image; or an explicit ``(x0, y0, x1, y1)`` (exclusive end).
    margin, margin_fraction : float
        ROI growth for ``roi="auto"``: ``margin + margin_fraction * box size`` pixels;
        defaults 16 px and 0.1.
    compute_sdf : bool
        Compute Phi0 (:func:`signed_distance`); default True.
    z_near : float
        Near plane, metres; default 0.01.
    visibility_tolerance : float
        Depth slack of the vertex visibility test as a fraction of ``model.diameter``;
        default 0.01.

    Returns
    -------
    TrackingRender

    Notes
    -----
    ``points_model`` interpolates the posed surface point with perspective-correct
    barycentrics and maps it back with the inverse of the pixel's segment transform
    (``model.tree.segment_transforms(pose)[segment]``, the segment of a triangle being
    ``model.face_segments``). For articulated models a triangle spanning two segments is
    stretched by the pose; mapping back with one segment's transform keeps the exact
    re-projection property.
    """
    _check_inputs(model, pose, camera)
    if not (np.isfinite(visibility_tolerance) and visibility_tolerance >= 0):
        raise InputError(
            f"expected a finite value >= 0 for `visibility_tolerance`, got {visibility_tolerance}"
        )
    segment2world = model.tree.segment_transforms(pose)
    _, vertices_camera, vertices_pixels = project_model(model, pose, camera, z_near)
    vertices_depth = vertices_camera[:, 2].copy()

    if isinstance(roi, str):
        if roi != "auto":
            raise InputError(f"expected 'auto', None or (x0, y0, x1, y1) for `roi`, got {roi!r}")
        roi = auto_roi(
            vertices_pixels,
            vertices_depth,
            camera.width,
            camera.height,
            margin=margin,
            margin_fraction=margin_fraction,
            z_near=z_near,
        )
    elif roi is None:
        roi = (0, 0, camera.width, camera.height)
    roi = check_roi(roi, camera.width, camera.height)

    raster = rasterize(
        vertices_camera, vertices_pixels, model.faces, roi, z_near=z_near, camera=camera
    )
    triangle_ids = raster.triangle_ids
    mask = triangle_ids >= 0
    h, w = mask.shape

    segment_ids = np.full((h, w), -1, dtype=np.int32)
    points_model = np.zeros((h, w, 3), dtype=np.float32)
    # Camera frame -> rest-pose model frame of each segment.
    camera2model = np.stack([invert_transform(camera.world2camera @ t) for t in segment2world])
    _surface_points_kernel(
        triangle_ids,
        raster.barycentrics,
        model.faces,
        vertices_camera,
        np.ascontiguousarray(model.face_segments, dtype=np.int64),
        camera2model,
        segment_ids,
        points_model,
    )

    depth = raster.depth.astype(np.float32)
    sdf = signed_distance(mask) if compute_sdf else None

    visible = _visible_vertices(
        vertices_pixels,
        vertices_depth,
        raster.depth,
        roi,
        z_near,
        visibility_tolerance * model.diameter,
    )

    return TrackingRender(
        camera=camera,
        roi=roi,
        mask=mask,
        depth=depth,
        triangle_ids=triangle_ids,
        segment_ids=segment_ids,
        points_model=points_model,
        sdf=sdf,
        vertices_pixels=vertices_pixels,
        vertices_depth=vertices_depth,
        visible_vertices=visible,
        barycentrics=raster.barycentrics.astype(np.float32),
    )


def render_tracking_all(
    model: Model, pose: Pose, cameras, roi="auto", **options
) -> list[TrackingRender]:
    """:func:`render_tracking` in every camera of ``cameras`` (a list or :class:`CameraRig`).

    ``roi`` is "auto", None, one ROI for all cameras, or a list of one ROI per camera;
    ``options`` go to :func:`render_tracking`.
    """
    cameras = list(cameras)
    if isinstance(roi, str) or roi is None or np.ndim(roi) == 1:
        rois = [roi] * len(cameras)
    else:
        rois = list(roi)
        if len(rois) != len(cameras):
            raise ShapeError(
                f"expected one ROI per camera ({len(cameras)}) for `roi`, got {len(rois)}"
            )
    return [render_tracking(model, pose, camera, r, **options) for camera, r in zip(cameras, rois)]
