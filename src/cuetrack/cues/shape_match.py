"""Shape matching between the projected model and the extracted region, Section IV-B.

The projected silhouette of the model (its signed distance Φ0, Eq. 11) and the segmented
region (the level set Φ after Eq. 13) are matched contour to contour; every contour pixel of
the projected silhouette carries the model surface point seen there, so each match is a
2D-3D correspondence for the pose solver (Eqs. 4-5).

Two matchers:

- **closest point** (Eq. 14): each silhouette contour pixel goes to the nearest contour pixel
  of Φ, found with a linear-time Euclidean distance transform that returns nearest-point
  indices (``cv2.distanceTransformWithLabels`` with ``DIST_LABEL_PIXEL``);
- **regularised** (Eq. 15): a dense displacement field between the two distance images,
  found with the optical-flow numerics (robust data term Ψ(s²) = sqrt(s² + ε²), ε = 0.001,
  quadratic smoothness with weight α = 10 as in the paper's Fig. 4; coarse-to-fine warping,
  lagged Ψ' fixed point, SOR), read at the silhouette contour pixels.

Where the segmentation is ambiguous the level set stays at Φ0 and the correspondences have
zero length, i.e. they hold the pose (Section V); matches longer than a maximum distance are
dropped.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np
from numba import njit

from cuetrack.correspondences import Correspondences
from cuetrack.errors import ConfigError, ShapeError, check_array

if TYPE_CHECKING:  # pragma: no cover
    from cuetrack.cues.region import RegionConfig

__all__ = [
    "closest_point_targets",
    "contour_correspondences",
    "inner_contour",
    "regularised_displacement_field",
    "regularised_targets",
]


def inner_contour(mask: np.ndarray) -> np.ndarray:
    """Inner boundary of a region: pixels inside with a 4-neighbour outside.

    Pixels on the array border count as contour only where the region ends inside the
    array (the outside of the array repeats the border pixel), so a region cut by the
    region of interest or the image edge gives no contour there.

    Parameters
    ----------
    mask : (h, w) bool
        The region.

    Returns
    -------
    (h, w) bool
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ShapeError(f"expected shape (h, w) for `mask`, got {mask.shape}")
    padded = np.pad(mask, 1, mode="edge")
    outside_neighbour = (
        ~padded[:-2, 1:-1] | ~padded[2:, 1:-1] | ~padded[1:-1, :-2] | ~padded[1:-1, 2:]
    )
    return mask & outside_neighbour


@njit(cache=True, nogil=True)
def _source_contour(mask, segment_ids):
    """Row-major (ys, xs) of :func:`inner_contour` pixels of `mask` with a segment id >= 0."""
    h, w = mask.shape
    ys = np.empty(h * w, np.int64)
    xs = np.empty(h * w, np.int64)
    n = 0
    for y in range(h):
        ym = max(y - 1, 0)
        yp = min(y + 1, h - 1)
        for x in range(w):
            if not mask[y, x] or segment_ids[y, x] < 0:
                continue
            if not (mask[ym, x] and mask[yp, x] and mask[y, max(x - 1, 0)] and mask[y, min(x + 1, w - 1)]):
                ys[n] = y
                xs[n] = x
                n += 1
    return ys[:n].copy(), xs[:n].copy()


def closest_point_targets(source_pixels: np.ndarray, target_contour: np.ndarray) -> np.ndarray:
    """Closest target contour pixel for each source pixel, Eq. (14).

    A Euclidean distance transform with nearest-point labels of the target contour,
    linear in the number of pixels.

    Parameters
    ----------
    source_pixels : (N, 2) int
        ``(x, y)`` positions in the array.
    target_contour : (h, w) bool
        Target contour pixels; at least one.

    Returns
    -------
    (N, 2) float
        ``(x, y)`` of the nearest target contour pixel.
    """
    target_contour = np.asarray(target_contour, dtype=bool)
    ys, xs = np.nonzero(target_contour)  # row-major: the order of the labels
    if ys.size == 0:
        raise ShapeError("expected at least one pixel in `target_contour`, got none")
    source = np.asarray(source_pixels, dtype=np.int64).reshape(-1, 2)
    # zero pixels are the sources of the transform
    not_target = np.ascontiguousarray((~target_contour).astype(np.uint8))
    _, labels = cv2.distanceTransformWithLabels(
        not_target, cv2.DIST_L2, cv2.DIST_MASK_PRECISE, labelType=cv2.DIST_LABEL_PIXEL
    )
    index = labels[source[:, 1], source[:, 0]] - 1
    return np.stack([xs[index], ys[index]], axis=1).astype(np.float64)


# --------------------------------------------------------------------------- Eq. (15)


@njit(cache=True, nogil=True, inline="always")
def _bilinear3(grad_x, grad_y, target, x, y):
    """Bilinear reads of three same-shape images at one position (clamped to the array)."""
    h, w = target.shape
    x = min(max(x, np.float32(0.0)), np.float32(w - 1.0))
    y = min(max(y, np.float32(0.0)), np.float32(h - 1.0))
    x0 = int(x)
    y0 = int(y)
    x1 = min(x0 + 1, w - 1)
    y1 = min(y0 + 1, h - 1)
    ax = x - x0
    ay = y - y0
    bx = np.float32(1.0) - ax
    by = np.float32(1.0) - ay
    gx = by * (bx * grad_x[y0, x0] + ax * grad_x[y0, x1]) + ay * (bx * grad_x[y1, x0] + ax * grad_x[y1, x1])
    gy = by * (bx * grad_y[y0, x0] + ax * grad_y[y0, x1]) + ay * (bx * grad_y[y1, x0] + ax * grad_y[y1, x1])
    gt = by * (bx * target[y0, x0] + ax * target[y0, x1]) + ay * (bx * target[y1, x0] + ax * target[y1, x1])
    return gx, gy, gt


@njit(cache=True, nogil=True, inline="always")
def _sor_pixel(du, dv, ku, kv, cu, cv_, bu, bv, one_minus, h, w, y, x):
    """One over-relaxed Gauss-Seidel update of (du, dv) at a pixel, any neighbour count."""
    nu = np.float32(0.0)
    nv = np.float32(0.0)
    if y > 0:
        nu += du[y - 1, x]
        nv += dv[y - 1, x]
    if y < h - 1:
        nu += du[y + 1, x]
        nv += dv[y + 1, x]
    if x < w - 1:
        nu += du[y, x + 1]
        nv += dv[y, x + 1]
    if x > 0:
        nu += du[y, x - 1]
        nv += dv[y, x - 1]
    new_du = one_minus * du[y, x] + bu[y, x] - cu[y, x] * dv[y, x] + ku[y, x] * nu
    du[y, x] = new_du
    dv[y, x] = one_minus * dv[y, x] + bv[y, x] + kv[y, x] * nv - cv_[y, x] * new_du


@njit(cache=True, nogil=True)
def _solve_level(
    reference, target, u, v, alpha, epsilon, num_warps, num_fixed_point, num_sor, omega
):
    """One pyramid level: warping, lagged-Ψ' fixed point, SOR; updates u, v in place.

    float32 arithmetic throughout; the SOR sweeps are lexicographic Gauss-Seidel with
    over-relaxation, the terms of each update precomputed per fixed-point iteration
    (ω/(Ψ' g² + α n), the data terms) so that the sweep's dependency chain is short.
    """
    h, w = reference.shape
    f32 = np.float32
    grad_x = np.zeros((h, w), np.float32)
    grad_y = np.zeros((h, w), np.float32)
    for y in range(h):
        ym = max(y - 1, 0)
        yp = min(y + 1, h - 1)
        dy = f32(max(yp - ym, 1))
        for x in range(w):
            xm = max(x - 1, 0)
            xp = min(x + 1, w - 1)
            grad_x[y, x] = (target[y, xp] - target[y, xm]) / f32(max(xp - xm, 1))
            grad_y[y, x] = (target[yp, x] - target[ym, x]) / dy
    tx = np.empty((h, w), np.float32)
    ty = np.empty((h, w), np.float32)
    tz = np.empty((h, w), np.float32)
    # per fixed point: ω a12 / diag, (α ω / diag), ω b / diag for u and v
    cu = np.empty((h, w), np.float32)
    cv_ = np.empty((h, w), np.float32)
    ku = np.empty((h, w), np.float32)
    kv = np.empty((h, w), np.float32)
    bu = np.empty((h, w), np.float32)
    bv = np.empty((h, w), np.float32)
    # lap_u = Σ_neighbours (u_n - u_c): the part of the smoothness sum that does not change
    # within a fixed point (u, v are fixed; only du, dv are solved for)
    lap_u = np.empty((h, w), np.float32)
    lap_v = np.empty((h, w), np.float32)
    du = np.zeros((h, w), np.float32)
    dv = np.zeros((h, w), np.float32)
    one_minus = f32(1.0) - omega
    eps2 = epsilon * epsilon
    for _ in range(num_warps):
        # the smoothness sums of the current field
        for y in range(h):
            for x in range(w):
                uc = u[y, x]
                vc = v[y, x]
                su = f32(0.0)
                sv = f32(0.0)
                if x > 0:
                    su += u[y, x - 1] - uc
                    sv += v[y, x - 1] - vc
                if x < w - 1:
                    su += u[y, x + 1] - uc
                    sv += v[y, x + 1] - vc
                if y > 0:
                    su += u[y - 1, x] - uc
                    sv += v[y - 1, x] - vc
                if y < h - 1:
                    su += u[y + 1, x] - uc
                    sv += v[y + 1, x] - vc
                lap_u[y, x] = su
                lap_v[y, x] = sv
        # linearise target(x + w + dw) around the current field
        for y in range(h):
            for x in range(w):
                gx, gy, gt = _bilinear3(grad_x, grad_y, target, f32(x) + u[y, x], f32(y) + v[y, x])
                tx[y, x] = gx
                ty[y, x] = gy
                tz[y, x] = gt - reference[y, x]
                du[y, x] = 0.0
                dv[y, x] = 0.0
        for _ in range(num_fixed_point):
            # lagged robust weights Ψ'(s²) = 1 / (2 sqrt(s² + ε²)) and the fixed parts of the
            # linear system of this fixed-point iteration
            for y in range(h):
                ny = f32((y > 0) + (y < h - 1))
                for x in range(w):
                    gx = tx[y, x]
                    gy = ty[y, x]
                    gz = tz[y, x]
                    r = gz + gx * du[y, x] + gy * dv[y, x]
                    p = f32(0.5) / np.sqrt(r * r + eps2)
                    n = ny + f32((x > 0) + (x < w - 1))
                    iu = omega / (p * gx * gx + alpha * n)
                    iv = omega / (p * gy * gy + alpha * n)
                    a12 = p * gx * gy
                    ku[y, x] = alpha * iu
                    kv[y, x] = alpha * iv
                    cu[y, x] = a12 * iu
                    cv_[y, x] = a12 * iv
                    bu[y, x] = (alpha * lap_u[y, x] - p * gx * gz) * iu
                    bv[y, x] = (alpha * lap_v[y, x] - p * gy * gz) * iv
            for _ in range(num_sor):
                for y in range(h):
                    if 0 < y < h - 1 and w > 2:
                        _sor_pixel(du, dv, ku, kv, cu, cv_, bu, bv, one_minus, h, w, y, 0)
                        for x in range(1, w - 1):
                            # interior pixel: four neighbours, no border tests
                            nu = (du[y - 1, x] + du[y + 1, x]) + du[y, x + 1]
                            nv = (dv[y - 1, x] + dv[y + 1, x]) + dv[y, x + 1]
                            new_du = one_minus * du[y, x] + bu[y, x] - cu[y, x] * dv[y, x] + ku[y, x] * (nu + du[y, x - 1])
                            du[y, x] = new_du
                            dv[y, x] = one_minus * dv[y, x] + bv[y, x] + kv[y, x] * (nv + dv[y, x - 1]) - cv_[y, x] * new_du
                        _sor_pixel(du, dv, ku, kv, cu, cv_, bu, bv, one_minus, h, w, y, w - 1)
                    else:
                        for x in range(w):
                            _sor_pixel(du, dv, ku, kv, cu, cv_, bu, bv, one_minus, h, w, y, x)
        for y in range(h):
            for x in range(w):
                u[y, x] += du[y, x]
                v[y, x] += dv[y, x]


def _coarse_displacement_field(
    reference_distance: np.ndarray,
    target_distance: np.ndarray,
    *,
    smoothness_weight: float = 10.0,
    epsilon: float = 0.001,
    num_levels: int = 8,
    finest_level: int = 2,
    num_warps: int = 2,
    num_fixed_point: int = 2,
    num_sor: int = 10,
    sor_omega: float = 1.8,
    distance_clip: float = 20.0,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`regularised_displacement_field` at its finest solved level: (u, v) there, in
    pixels of that level (the parameters are those of that function)."""
    reference = check_array(reference_distance, (None, None), "reference_distance", np.float32)
    target = check_array(target_distance, reference.shape, "target_distance", np.float32)
    if smoothness_weight <= 0:
        raise ConfigError(f"expected smoothness_weight > 0, got {smoothness_weight}")
    if not 0 < sor_omega < 2:
        raise ConfigError(f"expected sor_omega in (0, 2), got {sor_omega}")
    if num_levels < 1 or not 0 <= finest_level < num_levels:
        raise ConfigError(
            f"expected num_levels >= 1 and 0 <= finest_level < num_levels, got {num_levels}, "
            f"{finest_level}"
        )
    h, w = reference.shape
    reference = np.clip(reference, -distance_clip, distance_clip)
    target = np.clip(target, -distance_clip, distance_clip)
    pyramid = [(reference, target)]
    for _ in range(1, num_levels):
        r, t = pyramid[-1]
        if min(r.shape) < 16:
            break
        size = ((r.shape[1] + 1) // 2, (r.shape[0] + 1) // 2)
        # distances are in pixels of their level
        pyramid.append(
            (
                0.5 * cv2.resize(r, size, interpolation=cv2.INTER_AREA),
                0.5 * cv2.resize(t, size, interpolation=cv2.INTER_AREA),
            )
        )
    finest = min(finest_level, len(pyramid) - 1)
    u = np.zeros(pyramid[-1][0].shape, np.float32)
    v = np.zeros_like(u)
    for level in range(len(pyramid) - 1, finest - 1, -1):
        r, t = pyramid[level]
        if u.shape != r.shape:
            scale_x = r.shape[1] / u.shape[1]
            scale_y = r.shape[0] / u.shape[0]
            u = cv2.resize(u, (r.shape[1], r.shape[0]), interpolation=cv2.INTER_LINEAR) * scale_x
            v = cv2.resize(v, (r.shape[1], r.shape[0]), interpolation=cv2.INTER_LINEAR) * scale_y
        u = np.ascontiguousarray(u, np.float32)
        v = np.ascontiguousarray(v, np.float32)
        _solve_level(
            np.ascontiguousarray(r),
            np.ascontiguousarray(t),
            u,
            v,
            np.float32(smoothness_weight),
            np.float32(epsilon),
            num_warps,
            num_fixed_point,
            num_sor,
            np.float32(sor_omega),
        )
    return u, v


def regularised_displacement_field(
    reference_distance: np.ndarray,
    target_distance: np.ndarray,
    **solver_options,
) -> np.ndarray:
    """Dense displacement between two distance images, the regularised matching of Eq. (15).

    Minimises ∫ Ψ((target(x + w) − reference(x))²) dx + α ∫ |∇u|² + |∇v|² dx with
    Ψ(s²) = sqrt(s² + ε²), coarse to fine (factor 2 per level) with warping, a lagged-Ψ'
    fixed point and SOR sweeps at each level.

    Parameters
    ----------
    reference_distance : (h, w) float
        Distance image whose pixels get a displacement (here Φ0 of the projected model), pixels.
    target_distance : (h, w) float
        Distance image matched to (here the segmentation Φ), pixels.
    smoothness_weight : float
        α, 10 in the paper's Fig. 4.
    epsilon : float
        ε of Ψ, 0.001 as in the flow (Eq. 6).
    num_levels : int
        Pyramid levels, finest included, factor 2 per level; levels smaller than 8 pixels
        are not built. The coarse levels carry the tangential part of the displacement along
        the contour (which the data term alone cannot fix, an aperture problem), so the
        pyramid should reach a few pixels.
    finest_level : int
        Finest level solved (0 = full resolution, 1 = half, 2 = quarter); the field is
        upsampled from it. The distance images and the field are smooth, so coarser levels
        lose little (measured in ``benchmarks/bench_region.py``).
    num_warps, num_fixed_point, num_sor : int
        Warps per level, lagged-Ψ' fixed-point iterations per warp, SOR sweeps per fixed point.
    sor_omega : float
        SOR relaxation factor in (0, 2).
    distance_clip : float
        Both distance images are clipped to ±`distance_clip` pixels: far from the contours
        only the smoothness term acts.

    Returns
    -------
    (h, w, 2) float32
        Displacement ``(u, v)``: pixel x of the reference matches x + (u, v) in the target.

    Notes
    -----
    Eq. (15) displaces Φ onto Φ0; here the field lives on the model's side (Φ0) so that it can be
    read at the model's contour pixels, which carry the 3D points. The energy is the same with
    the roles of the two images swapped.
    """
    u, v = _coarse_displacement_field(reference_distance, target_distance, **solver_options)
    h, w = np.shape(reference_distance)
    if u.shape != (h, w):
        scale_x = w / u.shape[1]
        scale_y = h / u.shape[0]
        u = cv2.resize(u, (w, h), interpolation=cv2.INTER_LINEAR) * scale_x
        v = cv2.resize(v, (w, h), interpolation=cv2.INTER_LINEAR) * scale_y
    return np.stack([u, v], axis=-1).astype(np.float32)


@njit(cache=True, nogil=True, inline="always")
def _source_cell(position, size):
    """(index, fraction) of a source coordinate for linear interpolation, clamped to [0, size - 1]."""
    index = int(np.floor(position))
    fraction = np.float32(position - index)
    if index < 0:
        return 0, np.float32(0.0)
    if index >= size - 1:
        return size - 1, np.float32(0.0)
    return index, fraction


@njit(cache=True, nogil=True)
def _sample_upsampled(u, v, xs, ys, h, w, out):
    """``out[i] = (xs[i], ys[i]) + (u, v)`` upsampled to (h, w) at that pixel: the values
    ``cv2.resize(INTER_LINEAR)`` (half-pixel centres, clamped borders) times the scale
    would give there, computed only at the requested pixels."""
    sh, sw = u.shape
    scale_x = sw / w
    scale_y = sh / h
    mult_x = np.float32(w / sw)
    mult_y = np.float32(h / sh)
    for i in range(xs.shape[0]):
        sx, ax = _source_cell((xs[i] + 0.5) * scale_x - 0.5, sw)
        sy, ay = _source_cell((ys[i] + 0.5) * scale_y - 0.5, sh)
        sx1 = min(sx + 1, sw - 1)
        sy1 = min(sy + 1, sh - 1)
        bx = np.float32(1.0) - ax
        by = np.float32(1.0) - ay
        du = by * (bx * u[sy, sx] + ax * u[sy, sx1]) + ay * (bx * u[sy1, sx] + ax * u[sy1, sx1])
        dv = by * (bx * v[sy, sx] + ax * v[sy, sx1]) + ay * (bx * v[sy1, sx] + ax * v[sy1, sx1])
        out[i, 0] = xs[i] + np.float64(du * mult_x)
        out[i, 1] = ys[i] + np.float64(dv * mult_y)


def regularised_targets(
    source_pixels: np.ndarray,
    reference_distance: np.ndarray,
    target_distance: np.ndarray,
    **solver_options,
) -> np.ndarray:
    """Targets of source pixels under the regularised matching of Eq. (15).

    Parameters
    ----------
    source_pixels : (N, 2) int
        ``(x, y)`` positions in the arrays.
    reference_distance, target_distance : (h, w) float
        See :func:`regularised_displacement_field`.
    **solver_options
        Passed to :func:`regularised_displacement_field`.

    Returns
    -------
    (N, 2) float
        ``(x, y)`` source position plus displacement.
    """
    source = np.asarray(source_pixels, dtype=np.int64).reshape(-1, 2)
    u, v = _coarse_displacement_field(reference_distance, target_distance, **solver_options)
    h, w = np.shape(reference_distance)
    if u.shape == (h, w):
        return source + np.stack([u, v], axis=-1)[source[:, 1], source[:, 0]].astype(np.float64)
    # the field is read only at the source pixels: upsample it there, not everywhere
    out = np.empty(source.shape, np.float64)
    _sample_upsampled(u, v, np.ascontiguousarray(source[:, 0]), np.ascontiguousarray(source[:, 1]), h, w, out)
    return out


def wide_parts(mask: np.ndarray, width_px: float) -> np.ndarray:
    """(h, w) bool: the pixels of ``mask`` within one pixel of its morphological opening by a
    disc of diameter ``width_px``, i.e. ``mask`` without its parts narrower than that."""
    size = max(int(round(width_px)), 1)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    opened = cv2.morphologyEx(np.asarray(mask, np.uint8), cv2.MORPH_OPEN, disc)
    return (cv2.dilate(opened, np.ones((3, 3), np.uint8)) > 0) & np.asarray(mask, bool)


def contour_correspondences(
    mask: np.ndarray,
    sdf: np.ndarray,
    points_model: np.ndarray,
    segment_ids: np.ndarray,
    phi: np.ndarray,
    camera_index: int,
    roi: tuple[int, int, int, int],
    config: RegionConfig,
) -> Correspondences:
    """Contour correspondences between the projected model and the segmentation, Section IV-B.

    Parameters
    ----------
    mask : (h, w) bool
        Projected silhouette of the model in the region of interest.
    sdf : (h, w) float
        Its signed distance Φ0 in pixels, > 0 inside.
    points_model : (h, w, 3) float
        Rest-frame model surface point seen at each pixel.
    segment_ids : (h, w) int
        Segment seen at each pixel, −1 outside.
    phi : (h, w) float
        Segmentation level set Φ (> 0 inside), signed distance in pixels.
    camera_index : int
        Camera of the render.
    roi : (4,) int
        ``(x0, y0, x1, y1)`` of the arrays in the full image, end exclusive.
    config : RegionConfig
        Uses ``matching`` ("closest" or "regularised"), ``max_match_distance`` and the
        ``matching_*`` solver settings.

    Returns
    -------
    Correspondences
        Cue ``"contour"``: for every silhouette contour pixel (inner boundary: inside pixels
        next to the outside, which carry a surface point) its match on the contour of Φ, in
        full-image pixel coordinates, weight 1; matches longer than ``max_match_distance``
        dropped. ``info`` holds the displacement lengths of the kept matches.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ShapeError(f"expected shape (h, w) for `mask`, got {mask.shape}")
    h, w = mask.shape
    sdf = check_array(sdf, (h, w), "sdf", np.float32)
    phi = check_array(phi, (h, w), "phi", np.float32)
    # only the contour pixels are read: check shapes, convert after indexing
    points_model = np.asarray(points_model)
    if points_model.shape != (h, w, 3):
        raise ShapeError(
            f"expected shape ({h}, {w}, 3) for `points_model`, got {points_model.shape}"
        )
    segment_ids = np.asarray(segment_ids)
    if segment_ids.shape != (h, w):
        raise ShapeError(f"expected shape ({h}, {w}) for `segment_ids`, got {segment_ids.shape}")
    if segment_ids.dtype.kind not in "iu":
        segment_ids = check_array(segment_ids, (h, w), "segment_ids", np.int64)
    x0, y0 = _check_roi(roi, (h, w))
    ys, xs = _source_contour(np.ascontiguousarray(mask), segment_ids)
    if config.min_part_width_px > 0 and ys.size:
        wide = wide_parts(mask, config.min_part_width_px)
        keep = wide[ys, xs]
        ys, xs = ys[keep], xs[keep]
    contour_points = points_model[ys, xs].astype(np.float64)
    valid = np.all(np.isfinite(contour_points), axis=1)
    if not valid.all():
        ys, xs, contour_points = ys[valid], xs[valid], contour_points[valid]
    # Φ > 0 has an inner contour exactly when it is neither empty nor everything (the grid is
    # 4-connected): no need to build it
    num_inside = int(np.count_nonzero(phi > 0))
    if ys.size == 0 or not 0 < num_inside < phi.size:
        return Correspondences.empty(camera_index, cue="contour")
    if config.matching == "closest":
        target_contour = inner_contour(phi > 0)
    source = np.stack([xs, ys], axis=1)
    if config.matching == "closest":
        targets = closest_point_targets(source, target_contour)
    else:
        targets = regularised_targets(
            source,
            sdf,
            phi,
            smoothness_weight=config.matching_smoothness,
            epsilon=config.matching_epsilon,
            num_levels=config.matching_levels,
            finest_level=config.matching_finest_level,
            num_warps=config.matching_warps,
            num_sor=config.matching_sor_iter,
            distance_clip=config.max_match_distance + 2.0,
        )
    length = np.linalg.norm(targets - source, axis=1)
    keep = length <= config.max_match_distance
    pixels = targets[keep] + np.array([x0, y0], dtype=np.float64)
    return Correspondences(
        camera_index,
        pixels,
        contour_points[keep],
        segment_ids[ys[keep], xs[keep]].astype(np.int64),
        np.ones(int(keep.sum())),
        cue="contour",
        info={
            "source_pixels": source[keep] + np.array([x0, y0]),
            "lengths": length[keep],
            "num_dropped": int((~keep).sum()),
        },
    )


def _check_roi(roi, shape) -> tuple[int, int]:
    try:
        x0, y0, x1, y1 = (int(value) for value in roi)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"expected four integers (x0, y0, x1, y1) for `roi`, got {roi!r}") from exc
    if (y1 - y0, x1 - x0) != tuple(shape):
        raise ShapeError(
            f"expected `roi` of size {shape[1]}x{shape[0]} (w x h) matching the arrays, got "
            f"{x1 - x0}x{y1 - y0} for `roi`"
        )
    return x0, y0
