"""A z-buffer triangle rasteriser in numba, the basis of every render (paper Sections III-IV).

The tracking stages need, per pixel of a region of interest, which triangle of the model is
visible, its camera depth and the perspective-correct barycentrics of the visible surface
point (Section III-B: flow correspondences at visible vertices; Section IV: the silhouette
Phi0 and the 3D points of its contour). Everything here runs on the CPU.

Conventions
-----------
* Pixels ``(x, y)`` with pixel centres at integers; a pixel is covered when its centre lies
  inside the projected triangle. Vertex positions are snapped to 1/256 px and the edge
  functions evaluated exactly on that grid (exact in float64 for coordinates below ~10^5
  px), with a top-left fill rule: a centre exactly on an edge belongs to the triangle for
  which that edge is a top edge (horizontal, triangle below) or a left edge. Triangles that
  share an edge therefore leave neither gaps nor double coverage.
* ROIs are ``(x0, y0, x1, y1)`` in full-image pixels with exclusive ends; output arrays are
  ``(y1 - y0, x1 - x0)`` and depend only on the absolute pixel grid, so an ROI render equals
  the crop of a full render.
* Depth is the camera-frame z (perspective-correct, interpolated as 1/z); barycentrics are
  perspective-correct, i.e. weights of the triangle's 3D vertices.
* Distortion: vertices are projected with the camera's distortion and triangles are filled
  linearly between them in pixel space. This is exact for pinhole cameras and a good
  approximation for mild distortion and small triangles (the silhouette edge deviates from
  the true curved edge by the distortion's curvature over one triangle). Polynomial
  distortion models fold back far outside their calibrated field of view; vertices there
  are not detected as such. When the camera is given,
  barycentrics and depth are nevertheless evaluated at the *undistorted* position of each
  pixel centre against the pinhole projection of the vertices, so the interpolated surface
  point re-projects (with distortion) exactly onto its pixel; only the coverage decision
  uses the linear approximation.
* Near plane: triangles entirely in front of ``z_near`` are drawn as they are; triangles
  entirely behind it are dropped. Triangles crossing it are clipped against the plane
  z = z_near in the camera frame (one or two sub-triangles, projected with the camera) when
  the camera is given; without a camera they are dropped (documented rule, no garbage).
  No back-face culling by default: the z-buffer decides visibility. The tracking render
  (:func:`cuetrack.render.tracking.render_tracking`) culls the back faces of a closed,
  consistently wound rigid mesh (:attr:`cuetrack.model.mesh.Model.back_face_sign`): seen from
  outside, the nearest surface of a closed mesh is always a front face, so the z-buffer keeps
  the same triangles while drawing about half of them.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from cuetrack.errors import InputError, ShapeError, check_array

#: Sub-pixel grid of the coverage test (vertices snap to 1/SUBPIXEL px).
SUBPIXEL = 256.0

__all__ = ["SUBPIXEL", "Rasterization", "check_roi", "rasterize"]


@dataclass
class Rasterization:
    """Per-pixel output of :func:`rasterize` over an ROI.

    Attributes
    ----------
    roi : tuple of int
        ``(x0, y0, x1, y1)`` full-image pixels, exclusive end.
    triangle_ids : (h, w) int32
        Index into ``faces`` of the visible triangle, -1 where nothing is drawn.
    depth : (h, w) float64
        Camera-frame z of the visible surface, ``+inf`` where nothing is drawn.
    barycentrics : (h, w, 3) float64
        Perspective-correct barycentric weights of the visible triangle's vertices (in the
        order of ``faces``); zero where nothing is drawn.
    """

    roi: tuple
    triangle_ids: np.ndarray
    depth: np.ndarray
    barycentrics: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """(h, w) bool: covered pixels."""
        return self.triangle_ids >= 0


# -- kernels --------------------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _raster_kernel(
    fixed_x, fixed_y, z, faces, x0, y0, x1, y1, z_near, triangle_ids, inverse_depth,
    back_sign=0, num_cullable=0,
):
    """Z-buffer pass: for each covered pixel keep the nearest triangle id and its 1/z.

    ``fixed_x``, ``fixed_y`` are vertex pixel coordinates times SUBPIXEL, rounded; the edge
    functions are then integer-valued and exact. ``back_sign`` +1 (-1) skips the first
    ``num_cullable`` faces whose signed screen area is positive (negative): back faces.
    """
    s = SUBPIXEL
    for f in range(faces.shape[0]):
        ia = faces[f, 0]
        ib = faces[f, 1]
        ic = faces[f, 2]
        za = z[ia]
        zb = z[ib]
        zc = z[ic]
        if za < z_near or zb < z_near or zc < z_near:
            continue
        ax = fixed_x[ia]
        ay = fixed_y[ia]
        bx = fixed_x[ib]
        by = fixed_y[ib]
        cx = fixed_x[ic]
        cy = fixed_y[ic]
        if not (
            np.isfinite(ax)
            and np.isfinite(ay)
            and np.isfinite(bx)
            and np.isfinite(by)
            and np.isfinite(cx)
            and np.isfinite(cy)
        ):
            continue
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        if area == 0.0 or (f < num_cullable and area * back_sign > 0.0):
            continue
        if area < 0.0:
            # Reorder to positive orientation; the fill rule below assumes it.
            bx, cx = cx, bx
            by, cy = cy, by
            zb, zc = zc, zb
            area = -area
        # Bounding box, clamped to the ROI in float before converting (huge coordinates).
        xmin = int(max(float(x0), np.ceil(min(ax, min(bx, cx)) / s)))
        xmax = int(min(float(x1 - 1), np.floor(max(ax, max(bx, cx)) / s)))
        ymin = int(max(float(y0), np.ceil(min(ay, min(by, cy)) / s)))
        ymax = int(min(float(y1 - 1), np.floor(max(ay, max(by, cy)) / s)))
        if xmin > xmax or ymin > ymax:
            continue
        # Top-left rule (image y down, positive orientation): a centre on edge u->v counts
        # iff dy < 0, or dy == 0 and dx > 0. Integer-valued w: "w > 0" is "w - 1 >= 0".
        d0x = cx - bx
        d0y = cy - by
        d1x = ax - cx
        d1y = ay - cy
        d2x = bx - ax
        d2y = by - ay
        bias0 = 0.0 if (d0y < 0.0 or (d0y == 0.0 and d0x > 0.0)) else -1.0
        bias1 = 0.0 if (d1y < 0.0 or (d1y == 0.0 and d1x > 0.0)) else -1.0
        bias2 = 0.0 if (d2y < 0.0 or (d2y == 0.0 and d2x > 0.0)) else -1.0
        inv_area = 1.0 / area
        iza = 1.0 / za
        izb = 1.0 / zb
        izc = 1.0 / zc
        for y in range(ymin, ymax + 1):
            py = y * s
            # w_i(x) = e_i - d_iy * x * s, exact on the grid; w_i + bias_i >= 0 inside.
            e0 = d0y * bx + d0x * (py - by)
            e1 = d1y * cx + d1x * (py - cy)
            e2 = d2y * ax + d2x * (py - ay)
            lo = float(xmin)
            hi = float(xmax)
            if xmax - xmin >= 8:
                # Span of the row from the three edges (float bounds widened by one pixel;
                # the exact test below decides). Small triangles just scan their box.
                empty = False
                for e, dy, bias in ((e0, d0y, bias0), (e1, d1y, bias1), (e2, d2y, bias2)):
                    if dy > 0.0:
                        hi = min(hi, np.floor((e + bias) / (dy * s)) + 1.0)
                    elif dy < 0.0:
                        lo = max(lo, np.ceil((e + bias) / (dy * s)) - 1.0)
                    elif e + bias < 0.0:
                        empty = True
                if empty or lo > hi:
                    continue
            row = y - y0
            for x in range(int(lo), int(hi) + 1):
                px = x * s
                w0 = e0 - d0y * px
                w1 = e1 - d1y * px
                w2 = e2 - d2y * px
                if w0 + bias0 < 0.0 or w1 + bias1 < 0.0 or w2 + bias2 < 0.0:
                    continue
                # Nearest = largest 1/z (buffer holds inverse depth, 0 = empty).
                inv_z = (w0 * iza + w1 * izb + w2 * izc) * inv_area
                col = x - x0
                if inv_z > inverse_depth[row, col]:
                    inverse_depth[row, col] = inv_z
                    triangle_ids[row, col] = f


@njit(cache=True, nogil=True, inline="always")
def perspective_barycentrics(faces, f, vx, vy, inverse_z, px, py):
    """Perspective-correct barycentrics and depth of triangle ``f`` at pixel ``(px, py)``:
    screen-space weights l_i / z_i, renormalised (1/z is linear on screen)."""
    ia = faces[f, 0]
    ib = faces[f, 1]
    ic = faces[f, 2]
    ax = vx[ia]
    ay = vy[ia]
    bx = vx[ib]
    by = vy[ib]
    cx = vx[ic]
    cy = vy[ic]
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    if area == 0.0:
        l0 = 1.0 / 3.0
        l1 = 1.0 / 3.0
        l2 = 1.0 / 3.0
    else:
        inv_area = 1.0 / area
        l0 = ((cx - bx) * (py - by) - (cy - by) * (px - bx)) * inv_area
        l1 = ((ax - cx) * (py - cy) - (ay - cy) * (px - cx)) * inv_area
        l2 = 1.0 - l0 - l1
    q0 = l0 * inverse_z[ia]
    q1 = l1 * inverse_z[ib]
    q2 = l2 * inverse_z[ic]
    depth_value = 1.0 / (q0 + q1 + q2)
    return q0 * depth_value, q1 * depth_value, q2 * depth_value, depth_value


@njit(cache=True, nogil=True)
def _resolve_kernel(
    triangle_ids, x0, y0, vx, vy, inverse_z, faces, sample_x, sample_y, barycentrics, depth
):
    """Deferred pass: perspective-correct barycentrics and depth of the visible triangle.

    ``vx``, ``vy`` are the vertex coordinates the barycentrics are computed against; the
    pixel centre is ``(x, y)`` or, when ``sample_x`` is non-empty, ``(sample_x, sample_y)``.
    ``depth`` holds the raster pass's inverse depth on entry and camera z (inf where empty)
    on exit; ``barycentrics`` is fully written (zero where empty).
    """
    h, w = triangle_ids.shape
    use_samples = sample_x.shape[0] > 0
    for row in range(h):
        for col in range(w):
            f = triangle_ids[row, col]
            if f < 0:
                depth[row, col] = np.inf
                barycentrics[row, col, 0] = 0.0
                barycentrics[row, col, 1] = 0.0
                barycentrics[row, col, 2] = 0.0
                continue
            if use_samples:
                px = sample_x[row, col]
                py = sample_y[row, col]
            else:
                px = float(col + x0)
                py = float(row + y0)
            b0, b1, b2, depth_value = perspective_barycentrics(faces, f, vx, vy, inverse_z, px, py)
            barycentrics[row, col, 0] = b0
            barycentrics[row, col, 1] = b1
            barycentrics[row, col, 2] = b2
            depth[row, col] = depth_value


# -- helpers --------------------------------------------------------------------------------
def check_roi(roi, width: int | None = None, height: int | None = None, name: str = "roi") -> tuple:
    """Validate an ROI ``(x0, y0, x1, y1)`` (exclusive end) and return it as ints.

    Raises :class:`ShapeError` / :class:`InputError` for a malformed ROI or one outside a
    ``width`` x ``height`` image. An empty ROI (``x0 == x1`` or ``y0 == y1``) is allowed.
    """
    try:
        values = tuple(int(v) for v in roi)
    except (TypeError, ValueError):
        raise ShapeError(
            f"expected 4 integers (x0, y0, x1, y1) for `{name}`, got {roi!r}"
        ) from None
    if len(values) != 4:
        raise ShapeError(
            f"expected 4 integers (x0, y0, x1, y1) for `{name}`, got {len(values)} values"
        )
    x0, y0, x1, y1 = values
    if x1 < x0 or y1 < y0:
        raise InputError(f"expected x0 <= x1 and y0 <= y1 for `{name}`, got {values}")
    if width is not None and (x0 < 0 or y0 < 0 or x1 > width or y1 > height):
        raise InputError(f"expected `{name}` inside the {width}x{height} image, got {values}")
    return values


@functools.lru_cache(maxsize=16)
def _undistorted_grid(k_bytes: bytes, dist_bytes: bytes, width: int, height: int) -> tuple:
    """Pinhole pixel coordinates (K applied to the undistorted ray) of every pixel centre."""
    k = np.frombuffer(k_bytes, dtype=np.float64).reshape(3, 3)
    dist = np.frombuffer(dist_bytes, dtype=np.float64)
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)
    points = np.stack([xs.ravel(), ys.ravel()], axis=1).reshape(-1, 1, 2)
    out = cv2.undistortPoints(
        points, k, dist, None, None, k, (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)
    ).reshape(height, width, 2)
    sample_x = np.ascontiguousarray(out[..., 0])
    sample_y = np.ascontiguousarray(out[..., 1])
    sample_x.setflags(write=False)
    sample_y.setflags(write=False)
    return sample_x, sample_y


def _pinhole_pixels(camera, points_camera: np.ndarray) -> np.ndarray:
    k = camera.K
    z = points_camera[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xn = points_camera[:, 0] / z
        yn = points_camera[:, 1] / z
    return np.stack([k[0, 0] * xn + k[0, 1] * yn + k[0, 2], k[1, 1] * yn + k[1, 2]], axis=1)


def _clip_near(vertices_camera: np.ndarray, faces: np.ndarray, z_near: float):
    """Clip the triangles crossing z = z_near.

    Returns
    -------
    new_points : (P, 3) float
        New camera-frame vertices on the near plane.
    new_faces : (K, 3) int
        Sub-triangles, indexing ``vertices_camera`` followed by ``new_points``.
    parents : (K,) int
        Original face of each sub-triangle.
    bary_maps : (K, 3, 3) float
        Row i: barycentrics (w.r.t. the parent's vertices) of sub-triangle vertex i.
    """
    num_vertices = vertices_camera.shape[0]
    empty = (
        np.zeros((0, 3)),
        np.zeros((0, 3), np.int64),
        np.zeros(0, np.int64),
        np.zeros((0, 3, 3)),
    )
    if faces.shape[0] == 0 or vertices_camera[:, 2].min() >= z_near:
        return empty
    behind = vertices_camera[:, 2][faces] < z_near
    count = behind.sum(axis=1)
    crossing = np.flatnonzero((count == 1) | (count == 2))
    if crossing.size == 0:
        return empty
    behind_c = behind[crossing]
    count_c = count[crossing]
    # The "odd" vertex: the one behind when one is, the one in front when two are.
    odd = np.where(count_c == 1, np.argmax(behind_c, axis=1), np.argmax(~behind_c, axis=1))
    order = (odd[:, None] + np.arange(3)[None, :]) % 3
    rows = np.arange(crossing.size)[:, None]
    corners = faces[crossing][rows, order]  # (C, 3): odd vertex first, orientation kept
    p = vertices_camera[corners]  # (C, 3, 3)
    eye = np.eye(3)[order]  # (C, 3, 3): barycentric basis of each corner

    # Intersections on edges odd->1 and odd->2.
    def intersect(j):
        dz = p[:, j, 2] - p[:, 0, 2]
        t = (z_near - p[:, 0, 2]) / dz
        point = p[:, 0] + t[:, None] * (p[:, j] - p[:, 0])
        point[:, 2] = z_near
        bary = (1 - t)[:, None] * eye[:, 0] + t[:, None] * eye[:, j]
        return point, bary

    q1, b1 = intersect(1)
    q2, b2 = intersect(2)
    c = crossing.size
    new_points = np.concatenate([q1, q2])
    i1 = num_vertices + np.arange(c)
    i2 = num_vertices + c + np.arange(c)
    one = count_c == 2  # odd vertex in front: one triangle (odd, q1, q2)
    two = ~one  # odd vertex behind: quad (v1, v2, q2, q1) -> two triangles
    faces_one = np.stack([corners[one, 0], i1[one], i2[one]], axis=1)
    maps_one = np.stack([eye[one, 0], b1[one], b2[one]], axis=1)
    faces_a = np.stack([corners[two, 1], corners[two, 2], i2[two]], axis=1)
    maps_a = np.stack([eye[two, 1], eye[two, 2], b2[two]], axis=1)
    faces_b = np.stack([corners[two, 1], i2[two], i1[two]], axis=1)
    maps_b = np.stack([eye[two, 1], b2[two], b1[two]], axis=1)
    new_faces = np.concatenate([faces_one, faces_a, faces_b]).astype(np.int64)
    parents = np.concatenate([crossing[one], crossing[two], crossing[two]]).astype(np.int64)
    bary_maps = np.concatenate([maps_one, maps_a, maps_b])
    return new_points, new_faces, parents, bary_maps


@dataclass
class _RasterPass:
    """The z-buffer pass of :func:`rasterize` and what the deferred pass needs."""

    triangle_ids: np.ndarray  # (h, w) int32, ids into ``faces`` (parents not yet resolved)
    inverse_depth: np.ndarray  # (h, w) float64, 1/z of the visible surface, 0 where empty
    faces: np.ndarray  # (F + K, 3) original faces followed by near-plane sub-triangles
    num_faces: int  # F
    reference_x: np.ndarray  # (P,) vertex x the barycentrics are computed against
    reference_y: np.ndarray
    inverse_z: np.ndarray  # (P,) 1/z, 0 behind the near plane
    sample_x: np.ndarray  # (h, w) undistorted pixel centres, or (0, 0) for pinhole
    sample_y: np.ndarray
    parents: np.ndarray  # (K,) parent face of each sub-triangle
    bary_maps: np.ndarray  # (K, 3, 3) sub-triangle -> parent barycentrics
    empty: bool  # nothing to draw (empty ROI or no faces)


def _raster_pass(
    vertices_camera, vertices_pixels, faces, roi, z_near, camera, back_sign: int = 0
) -> _RasterPass:
    """Near-plane clipping and the z-buffer pass over a validated ROI (inputs checked).

    ``back_sign``: 0 draws every face; +1 or -1 culls the faces whose signed screen area has
    that sign (the back faces of a closed mesh, :attr:`Model.back_face_sign`), unless a vertex
    lies behind the near plane: through a mesh cut open by the plane its inside is seen."""
    x0, y0, x1, y1 = roi
    h, w = y1 - y0, x1 - x0
    num_faces = faces.shape[0]
    points = vertices_camera
    pixels = vertices_pixels
    all_faces = faces
    parents = np.zeros(0, np.int64)
    bary_maps = np.zeros((0, 3, 3))
    if back_sign and not np.all(vertices_camera[:, 2] >= z_near):
        back_sign = 0
    if camera is not None:
        new_points, new_faces, parents, bary_maps = _clip_near(vertices_camera, faces, z_near)
        if new_faces.shape[0]:
            points = np.concatenate([vertices_camera, new_points])
            pixels = np.concatenate([vertices_pixels, camera.project_camera_points(new_points)])
            all_faces = np.concatenate([faces, new_faces])

    triangle_ids = np.full((h, w), -1, dtype=np.int32)
    inverse_depth = np.zeros((h, w), dtype=np.float64)
    no_samples = np.zeros((0, 0))
    if h == 0 or w == 0 or all_faces.shape[0] == 0:
        nothing = np.zeros(0)
        return _RasterPass(
            triangle_ids,
            inverse_depth,
            all_faces,
            num_faces,
            nothing,
            nothing,
            nothing,
            no_samples,
            no_samples,
            parents,
            bary_maps,
            True,
        )

    z = np.ascontiguousarray(points[:, 2])
    with np.errstate(invalid="ignore", over="ignore"):
        fixed = np.round(pixels * SUBPIXEL)
    fixed[~(z >= z_near)] = np.nan
    _raster_kernel(
        np.ascontiguousarray(fixed[:, 0]),
        np.ascontiguousarray(fixed[:, 1]),
        z,
        all_faces,
        x0,
        y0,
        x1,
        y1,
        float(z_near),
        triangle_ids,
        inverse_depth,
        int(back_sign),
        num_faces,
    )
    if camera is not None and camera.has_distortion:
        reference = _pinhole_pixels(camera, points)
        grid_x, grid_y = _undistorted_grid(
            camera.K.tobytes(),
            camera.dist.astype(np.float64).tobytes(),
            camera.width,
            camera.height,
        )
        sample_x = grid_x[y0:y1, x0:x1]
        sample_y = grid_y[y0:y1, x0:x1]
    else:
        reference = pixels
        sample_x = sample_y = no_samples
    return _RasterPass(
        triangle_ids,
        inverse_depth,
        all_faces,
        num_faces,
        np.ascontiguousarray(reference[:, 0]),
        np.ascontiguousarray(reference[:, 1]),
        1.0 / np.where(z >= z_near, z, np.inf),
        sample_x,
        sample_y,
        parents,
        bary_maps,
        False,
    )


# -- public ---------------------------------------------------------------------------------
def rasterize(
    vertices_camera,
    vertices_pixels,
    faces,
    roi,
    *,
    z_near: float = 1e-2,
    camera=None,
) -> Rasterization:
    """Rasterise a triangle mesh with a z-buffer over an ROI.

    Parameters
    ----------
    vertices_camera : (V, 3) float
        Vertices in the camera frame (z forward), metres.
    vertices_pixels : (V, 2) float
        Their projections, full-image pixels, with the camera's distortion applied. Entries
        of vertices behind ``z_near`` are ignored (may be NaN).
    faces : (F, 3) int
        Triangles (any orientation).
    roi : tuple of int
        ``(x0, y0, x1, y1)``, full-image pixels, exclusive end.
    z_near : float
        Near plane in metres; default 0.01.
    camera : Camera, optional
        Needed to clip triangles crossing the near plane (otherwise they are dropped) and
        to evaluate barycentrics exactly under lens distortion (see the module notes).

    Returns
    -------
    Rasterization
    """
    vertices_camera = check_array(vertices_camera, (None, 3), "vertices_camera")
    vertices_pixels = check_array(
        vertices_pixels, (vertices_camera.shape[0], 2), "vertices_pixels", finite=False
    )
    faces = check_array(faces, (None, 3), "faces", dtype=np.int64)
    if faces.size and (faces.min() < 0 or faces.max() >= vertices_camera.shape[0]):
        raise InputError(
            f"expected face indices in [0, {vertices_camera.shape[0] - 1}] for `faces`"
        )
    if not (np.isfinite(z_near) and z_near > 0):
        raise InputError(f"expected z_near > 0 for `z_near`, got {z_near}")
    if camera is not None:
        x0, y0, x1, y1 = check_roi(roi, camera.width, camera.height)
    else:
        x0, y0, x1, y1 = check_roi(roi)
    h, w = y1 - y0, x1 - x0
    num_faces = faces.shape[0]
    prepared = _raster_pass(
        vertices_camera, vertices_pixels, faces, (x0, y0, x1, y1), z_near, camera
    )
    triangle_ids = prepared.triangle_ids
    depth = prepared.inverse_depth
    barycentrics = np.empty((h, w, 3), dtype=np.float64)
    if prepared.empty:
        depth[:] = np.inf
        barycentrics[:] = 0.0
        return Rasterization((x0, y0, x1, y1), triangle_ids, depth, barycentrics)
    _resolve_kernel(
        triangle_ids,
        x0,
        y0,
        prepared.reference_x,
        prepared.reference_y,
        prepared.inverse_z,
        prepared.faces,
        prepared.sample_x,
        prepared.sample_y,
        barycentrics,
        depth,
    )
    parents, bary_maps = prepared.parents, prepared.bary_maps
    if parents is not None and parents.size:
        clipped = triangle_ids >= num_faces
        if np.any(clipped):
            local = triangle_ids[clipped] - num_faces
            # Sub-triangle barycentrics -> parent barycentrics (3D-linear, so exact).
            barycentrics[clipped] = np.einsum("ni,nij->nj", barycentrics[clipped], bary_maps[local])
            triangle_ids[clipped] = parents[local]
    return Rasterization((x0, y0, x1, y1), triangle_ids, depth, barycentrics)
