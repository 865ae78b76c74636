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
from cuetrack.render.rasterizer import _raster_pass, check_roi, perspective_barycentrics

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
        :func:`signed_distance`); None when not computed. :func:`render_tracking` computes
        it from ``mask`` on first access (renders whose Phi0 is never read do not pay for
        it).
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

    def __getattr__(self, name):
        # Only reached when normal lookup fails: ``sdf`` left to be computed on first access.
        if name == "sdf":
            mask = self.__dict__.get("mask")
            if mask is not None:
                value = signed_distance(mask)
                self.__dict__["sdf"] = value
                return value
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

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
def _resolve_surface_kernel(
    triangle_ids,
    x0,
    y0,
    vx,
    vy,
    inverse_z,
    faces,
    sample_x,
    sample_y,
    num_faces,
    parents,
    bary_maps,
    vertices_camera,
    face_segments,
    camera2model,
    depth,
    depth32,
    barycentrics32,
    segment_ids,
    points_model,
):
    """Deferred pass of the tracking render, one sweep over the ROI.

    Per pixel: perspective-correct barycentrics and depth of the visible triangle (as
    :func:`cuetrack.render.rasterizer._resolve_kernel`, against ``vx, vy`` at the pixel
    centre or at ``sample_x, sample_y``), near-plane sub-triangles mapped to their parent
    face, then the posed surface point and the inverse of its segment's transform (camera ->
    rest-pose model frame). ``depth`` holds the raster pass's inverse depth on entry and
    camera z (inf where empty) on exit; every output pixel is written.
    """
    h, w = triangle_ids.shape
    use_samples = sample_x.shape[0] > 0
    for row in range(h):
        for col in range(w):
            f = triangle_ids[row, col]
            if f < 0:
                depth[row, col] = np.inf
                depth32[row, col] = np.inf
                segment_ids[row, col] = -1
                for i in range(3):
                    barycentrics32[row, col, i] = 0.0
                    points_model[row, col, i] = 0.0
                continue
            if use_samples:
                px = sample_x[row, col]
                py = sample_y[row, col]
            else:
                px = float(col + x0)
                py = float(row + y0)
            b0, b1, b2, depth_value = perspective_barycentrics(faces, f, vx, vy, inverse_z, px, py)
            if f >= num_faces:
                # near-plane sub-triangle -> parent barycentrics (3D-linear, so exact)
                local = f - num_faces
                c0 = (
                    b0 * bary_maps[local, 0, 0]
                    + b1 * bary_maps[local, 1, 0]
                    + b2 * bary_maps[local, 2, 0]
                )
                c1 = (
                    b0 * bary_maps[local, 0, 1]
                    + b1 * bary_maps[local, 1, 1]
                    + b2 * bary_maps[local, 2, 1]
                )
                c2 = (
                    b0 * bary_maps[local, 0, 2]
                    + b1 * bary_maps[local, 1, 2]
                    + b2 * bary_maps[local, 2, 2]
                )
                b0 = c0
                b1 = c1
                b2 = c2
                f = parents[local]
                triangle_ids[row, col] = f
            depth[row, col] = depth_value
            depth32[row, col] = depth_value
            barycentrics32[row, col, 0] = b0
            barycentrics32[row, col, 1] = b1
            barycentrics32[row, col, 2] = b2
            va = faces[f, 0]
            vb = faces[f, 1]
            vc = faces[f, 2]
            sx = 0.0
            sy = 0.0
            sz = 0.0
            sx += b0 * vertices_camera[va, 0]
            sy += b0 * vertices_camera[va, 1]
            sz += b0 * vertices_camera[va, 2]
            sx += b1 * vertices_camera[vb, 0]
            sy += b1 * vertices_camera[vb, 1]
            sz += b1 * vertices_camera[vb, 2]
            sx += b2 * vertices_camera[vc, 0]
            sy += b2 * vertices_camera[vc, 1]
            sz += b2 * vertices_camera[vc, 2]
            s = face_segments[f]
            segment_ids[row, col] = s
            for i in range(3):
                points_model[row, col, i] = (
                    camera2model[s, i, 0] * sx
                    + camera2model[s, i, 1] * sy
                    + camera2model[s, i, 2] * sz
                    + camera2model[s, i, 3]
                )


@njit(cache=True, nogil=True)
def _visible_vertices_kernel(
    vertices_pixels, vertices_depth, zbuffer, x0, y0, z_near, tolerance, visible
):
    """:func:`_visible_vertices` per vertex (same arithmetic)."""
    h, w = zbuffer.shape
    for i in range(vertices_pixels.shape[0]):
        x = vertices_pixels[i, 0] - x0
        y = vertices_pixels[i, 1] - y0
        d = vertices_depth[i]
        col = np.floor(x + 0.5)
        row = np.floor(y + 0.5)
        if not (d >= z_near and col >= 0 and col < w and row >= 0 and row < h):
            visible[i] = False
            continue
        c0 = int(np.floor(x))
        r0 = int(np.floor(y))
        farthest = -np.inf
        for dr in range(2):
            r = r0 + dr
            if r < 0 or r >= h:
                continue
            for dc in range(2):
                c = c0 + dc
                if c < 0 or c >= w:
                    continue
                value = zbuffer[r, c]
                farthest = max(farthest, value)
        visible[i] = d <= farthest + tolerance


@njit(cache=True, nogil=True)
def _lower_envelope(f, v, z, out):
    """1D squared Euclidean distance transform (Felzenszwalb-Huttenlocher).

    ``out[q] = min_p (q - p)^2 + f[p]`` over the finite ``f[p]``; integer-valued inputs give
    exact results (the intersections only decide between parabolas, exact ties are equal).
    """
    n = f.shape[0]
    inf = np.inf
    k = -1
    for q in range(n):
        fq = f[q]
        if fq == inf:
            continue
        if k < 0:
            k = 0
            v[0] = q
            z[0] = -inf
            z[1] = inf
            continue
        s = 0.0
        while k >= 0:
            p = v[k]
            s = ((fq + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
            if s <= z[k]:
                k -= 1
            else:
                break
        k += 1
        v[k] = q
        z[k] = s if k > 0 else -inf
        z[k + 1] = inf
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        p = v[k]
        out[q] = (q - p) * (q - p) + f[p]


@njit(cache=True, nogil=True)
def _signed_distance_kernel(mask, out):
    """Exact signed Euclidean distance (see :func:`signed_distance`); the mask holds both labels.

    Separable: per column the distance to the nearest pixel of the other label, then per row
    two lower envelopes (distance to the outside for inside pixels and vice versa).
    """
    h, w = mask.shape
    inf = np.inf
    g = np.empty((h, w), np.float64)
    last_in = np.full(w, -1, np.int64)
    last_out = np.full(w, -1, np.int64)
    for y in range(h):
        for x in range(w):
            if mask[y, x]:
                last_in[x] = y
                g[y, x] = (y - last_out[x]) if last_out[x] >= 0 else inf
            else:
                last_out[x] = y
                g[y, x] = (y - last_in[x]) if last_in[x] >= 0 else inf
    last_in[:] = -1
    last_out[:] = -1
    for y in range(h - 1, -1, -1):
        for x in range(w):
            if mask[y, x]:
                last_in[x] = y
                if last_out[x] >= 0 and last_out[x] - y < g[y, x]:
                    g[y, x] = last_out[x] - y
            else:
                last_out[x] = y
                if last_in[x] >= 0 and last_in[x] - y < g[y, x]:
                    g[y, x] = last_in[x] - y
    f_out = np.empty(w, np.float64)
    f_in = np.empty(w, np.float64)
    d_in = np.empty(w, np.float64)
    d_out = np.empty(w, np.float64)
    v = np.empty(w, np.int64)
    z = np.empty(w + 1, np.float64)
    half = np.float32(0.5)
    for y in range(h):
        any_in = False
        any_out = False
        for x in range(w):
            square = g[y, x] * g[y, x]
            if mask[y, x]:
                any_in = True
                f_out[x] = square
                f_in[x] = 0.0
            else:
                any_out = True
                f_out[x] = 0.0
                f_in[x] = square
        if any_in:
            _lower_envelope(f_out, v, z, d_in)
        if any_out:
            _lower_envelope(f_in, v, z, d_out)
        for x in range(w):
            if mask[y, x]:
                out[y, x] = np.float32(np.sqrt(d_in[x])) - half
            else:
                out[y, x] = half - np.float32(np.sqrt(d_out[x]))


@njit(cache=True, nogil=True)
def _bounding_box_kernel(pixels, depth, z_near, bounds):
    """Box of the finite projections of vertices in front of ``z_near`` (see :func:`auto_roi`).

    Returns 0 when no vertex lies in front or none of them has a finite projection, 1 when
    some vertex lies behind ``z_near`` (``bounds`` then unset), 2 with ``bounds`` =
    ``(xmin, ymin, xmax, ymax)``.
    """
    n = depth.shape[0]
    num_front = 0
    for i in range(n):
        if depth[i] >= z_near:
            num_front += 1
    if num_front == 0:
        return 0
    if num_front < n:
        return 1
    found = False
    xmin = np.inf
    ymin = np.inf
    xmax = -np.inf
    ymax = -np.inf
    for i in range(n):
        x = pixels[i, 0]
        y = pixels[i, 1]
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        found = True
        xmin = min(xmin, x)
        xmax = max(xmax, x)
        ymin = min(ymin, y)
        ymax = max(ymax, y)
    if not found:
        return 0
    bounds[0] = xmin
    bounds[1] = ymin
    bounds[2] = xmax
    bounds[3] = ymax
    return 2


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
    if pixels.ndim != 2 or pixels.shape[1] != 2 or depth.shape != (pixels.shape[0],):
        raise ShapeError(
            f"expected (V, 2) pixels and (V,) depths for `vertices_pixels`, `vertices_depth`, "
            f"got {pixels.shape} and {depth.shape}"
        )
    bounds = np.empty(4)
    state = _bounding_box_kernel(
        np.ascontiguousarray(pixels), np.ascontiguousarray(depth), float(z_near), bounds
    )
    if state == 0:
        return (0, 0, 0, 0)
    if state == 1:
        return (0, 0, int(width), int(height))
    lo = bounds[:2]
    hi = bounds[2:]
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
    exact Euclidean distance from a pixel centre to the nearest pixel centre outside
    (inside) the silhouette (separable exact transform of Felzenszwalb and Huttenlocher, the
    algorithm of OpenCV's ``DIST_MASK_PRECISE``; both signs in one pass, float32 values
    rounded from the exact ones). The half-pixel offset puts the zero level on the boundary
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
    out = np.empty((h, w), dtype=np.float32)
    _signed_distance_kernel(np.ascontiguousarray(mask), out)
    return out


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
    visible = np.empty(vertices_pixels.shape[0], dtype=bool)
    _visible_vertices_kernel(
        np.ascontiguousarray(vertices_pixels, dtype=np.float64),
        np.ascontiguousarray(vertices_depth, dtype=np.float64),
        zbuffer,
        float(x0),
        float(y0),
        float(z_near),
        float(tolerance),
        visible,
    )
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
        Provide Phi0 (:func:`signed_distance`), computed on the first access of
        ``sdf``; default True. False: ``sdf`` is None.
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

    if not (np.isfinite(z_near) and z_near > 0):
        raise InputError(f"expected z_near > 0 for `z_near`, got {z_near}")
    faces = np.ascontiguousarray(model.faces, dtype=np.int64)
    # a closed rigid mesh: its back faces are never the nearest surface (Model.back_face_sign)
    back_sign = 0 if model.is_articulated else model.back_face_sign
    prepared = _raster_pass(
        vertices_camera, vertices_pixels, faces, roi, z_near, camera, back_sign
    )
    triangle_ids = prepared.triangle_ids
    zbuffer = prepared.inverse_depth  # camera z after the deferred pass
    h, w = triangle_ids.shape
    depth = np.empty((h, w), dtype=np.float32)
    barycentrics = np.empty((h, w, 3), dtype=np.float32)
    segment_ids = np.empty((h, w), dtype=np.int32)
    points_model = np.empty((h, w, 3), dtype=np.float32)
    if prepared.empty:
        zbuffer[:] = np.inf
        depth[:] = np.inf
        barycentrics[:] = 0.0
        segment_ids[:] = -1
        points_model[:] = 0.0
    else:
        # Camera frame -> rest-pose model frame of each segment.
        camera2model = np.stack([invert_transform(camera.world2camera @ t) for t in segment2world])
        _resolve_surface_kernel(
            triangle_ids,
            roi[0],
            roi[1],
            prepared.reference_x,
            prepared.reference_y,
            prepared.inverse_z,
            prepared.faces,
            prepared.sample_x,
            prepared.sample_y,
            prepared.num_faces,
            prepared.parents,
            prepared.bary_maps,
            vertices_camera,
            np.ascontiguousarray(model.face_segments, dtype=np.int64),
            camera2model,
            zbuffer,
            depth,
            barycentrics,
            segment_ids,
            points_model,
        )
    mask = triangle_ids >= 0

    visible = _visible_vertices(
        vertices_pixels,
        vertices_depth,
        zbuffer,
        roi,
        z_near,
        visibility_tolerance * model.diameter,
    )

    render = TrackingRender(
        camera=camera,
        roi=roi,
        mask=mask,
        depth=depth,
        triangle_ids=triangle_ids,
        segment_ids=segment_ids,
        points_model=points_model,
        sdf=None,
        vertices_pixels=vertices_pixels,
        vertices_depth=vertices_depth,
        visible_vertices=visible,
        barycentrics=barycentrics,
    )
    if compute_sdf:
        # Phi0 is computed on first access (see TrackingRender.__getattr__).
        del render.__dict__["sdf"]
    return render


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


def hidden_by(render: TrackingRender, occluders, grow_px: int = 0) -> np.ndarray | None:
    """The pixels of ``render``'s ROI that other objects hide, or None where none does.

    ``occluders``: ``(model, pose)`` pairs, rendered in the render's camera and ROI. Inside the
    render's silhouette an occluder hides a pixel where it is nearer the camera than the
    surface there; outside it, where it is nearer than the median depth of the surface (there
    the object may move in behind it). The map is grown by ``grow_px`` pixels on each side.

    Returns
    -------
    (h, w) bool or None
    """
    if not render.mask.any():
        return None
    surface = render.depth[render.mask]
    own = np.where(render.mask, render.depth, np.float32(np.median(surface)))
    hidden = np.zeros(render.mask.shape, bool)
    for model, pose in occluders:
        other = render_tracking(model, pose, render.camera, roi=render.roi, compute_sdf=False)
        hidden |= other.mask & (other.depth < own)
    if not hidden.any():
        return None
    if grow_px > 0:
        size = 2 * int(grow_px) + 1
        hidden = cv2.dilate(hidden.astype(np.uint8), np.ones((size, size), np.uint8)) > 0
    return hidden
