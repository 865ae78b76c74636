"""Contour correspondences along lines normal to the projected silhouette (not in the paper).

A sparse alternative to the paper's level-set segmentation and shape matching (Section IV,
Eqs. 13-15), selected with ``RegionConfig.method = "lines"``. It keeps the paper's region
statistics (the local Gaussian densities of Eq. 12) and its correspondences (a silhouette contour
pixel with the model surface point seen there, matched to where the image's contour is), but
finds the image's contour on short lines instead of evolving a level set over the whole region,
after the correspondence lines of RBOT and SRT3D (Tjaden et al. 2018, Stoiber et al. 2020):

- lines start at silhouette contour pixels (every contour pixel, or about ``lines_count`` of
  them evenly along the list) and run along the silhouette's outward normal, from the blurred
  mask's gradient, ``lines_half_length_px`` pixels each way;
- a line stops early where it would cross the silhouette to its other side (inward) or reach
  another part of it (outward), and at the region of interest's border;
- sample j is the pixel nearest to p + j n (j = 0 the contour pixel p, j > 0 outside), placed
  on the line by its projection onto n; its log ratio r_j = log p1 - log p2 of Eq. 12 is clipped
  to +-``LOG_RATIO_CLIP`` against outliers, and zero where an occlusion map hides the pixel;
- the contour lies after sample k ("last inside sample"), half-way to sample k + 1, with
  log-likelihood L(k) = sum_{j <= k} r_j (samples up to k inside, the rest outside, pixels
  independent); the posterior over k gives the mean displacement m and its variance v,
  measured from the silhouette's own edge found by the same rule on its mask (so the contour
  pixel's offset from its edge, which depends on the contour's direction, cancels);
- sub-pixel: m moves to the nearest place (within 1 px) where the object's share of the
  pixels (least-squares unmixing of the features between the local means of Eq. 12) falls
  through 1/2. The likelihood ratio alone put mixed pixels (anti-aliased, blurred, or shaded
  darker at the rim) on the side with the larger variance: region only on stereo-noise (one
  camera) the silhouette came out 0.13 px too small on average and the object 2.2 mm too far;
- the correspondence moves the contour pixel by m / (1 + v / VARIANCE_SCALE_PX2) along the
  normal: the paper's Section V behaviour, where the correspondence vector shrinks wherever the
  image leaves the contour's place ambiguous;
- the solver holds each match only along its normal (``info["normals"]``, see
  :func:`cuetrack.solver.stack_correspondences`): a line says nothing about where along the
  contour its point belongs;
- after each solve, the lines the solved pose leaves more than max(``OUTLIER_MIN_PX``, median
  + 3 robust sigmas) off are dropped and the pose solved again, up to ``OUTLIER_PASSES``
  times, the tracker stopping once a pass moves the model by less than its refinement
  tolerance (:func:`solve_without_outlier_lines`; the lines are stacked once, a pass sets the
  outliers' weights to 0). A line sees its stretch of contour alone; where
  the image is ambiguous there (a strap of the object's colour beside it, a thin dark horn
  before a dark background) it can be confidently wrong, and nothing like the level set's
  curvature and shape terms ties it to its neighbours.

The densities are not re-estimated per round: every round of a frame uses those of the previous
frame, estimated once per frame from the silhouette of the frame's last round
(:class:`cuetrack.cues.region.RegionCue`). No segmentation, no signed distance of the render and
no displacement field are computed, which is where the level set's time goes.
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit

from cuetrack.correspondences import Correspondences
from cuetrack.cues.region import _grid_cell, _pixel_log_ratio
from cuetrack.cues.shape_match import _source_contour, wide_parts

__all__ = [
    "LOG_RATIO_CLIP",
    "OUTLIER_MIN_PX",
    "OUTLIER_PASSES",
    "VARIANCE_SCALE_PX2",
    "line_agreement",
    "line_correspondences",
    "outlier_lines",
    "solve_without_outlier_lines",
]

#: Per-pixel log ratios are clipped to this magnitude: a few pixels that look like the other
#: region (specular spots, noise, texture) cannot outvote the rest of the line.
LOG_RATIO_CLIP = 4.0
#: Posterior variance (px²) at which a correspondence's displacement is halved.
VARIANCE_SCALE_PX2 = 4.0
#: Gaussian blur (px) of the silhouette mask whose gradient gives the lines' normals.
NORMAL_SIGMA_PX = 1.5
#: Lines whose normal residual after the solve stays under this many pixels are never
#: outliers (:func:`outlier_lines`).
OUTLIER_MIN_PX = 1.0
#: Most re-solves without the outlier lines per solve (:func:`solve_without_outlier_lines`).
OUTLIER_PASSES = 3


@njit(cache=True, inline="always")
def _pixel_coverage(features, y, x, fields, gx0, gy0, inv_spacing):
    """The object's share a of a pixel whose features mix the local means: the least-squares
    a in s = a mu1 + (1 - a) mu2, channels weighted by 1 / (sigma1² + sigma2²) (fields as in
    :func:`cuetrack.cues.region._pixel_log_ratio`)."""
    gh, gw, c5 = fields.shape
    c = c5 // 5
    iy, ix, jy, jx, w00, w01, w10, w11 = _grid_cell(y, x, gh, gw, gy0, gx0, inv_spacing)
    numerator = 0.0
    denominator = 1e-12
    for k in range(c):
        m1 = (
            w00 * fields[iy, ix, k] + w01 * fields[iy, jx, k]
            + w10 * fields[jy, ix, k] + w11 * fields[jy, jx, k]
        )
        m2 = (
            w00 * fields[iy, ix, 2 * c + k] + w01 * fields[iy, jx, 2 * c + k]
            + w10 * fields[jy, ix, 2 * c + k] + w11 * fields[jy, jx, 2 * c + k]
        )
        a1 = (
            w00 * fields[iy, ix, c + k] + w01 * fields[iy, jx, c + k]
            + w10 * fields[jy, ix, c + k] + w11 * fields[jy, jx, c + k]
        )
        a2 = (
            w00 * fields[iy, ix, 3 * c + k] + w01 * fields[iy, jx, 3 * c + k]
            + w10 * fields[jy, ix, 3 * c + k] + w11 * fields[jy, jx, 3 * c + k]
        )
        weight = 1.0 / (1.0 / a1 + 1.0 / a2)
        difference = m1 - m2
        numerator += weight * (features[y, x, k] - m2) * difference
        denominator += weight * difference * difference
    return min(max(numerator / denominator, 0.0), 1.0)


@njit(cache=True, nogil=True)
def _search_lines(
    features, fields, gx0, gy0, inv_spacing, mask, hidden, ys, xs, nx, ny, half, clip, out
):
    """Posterior mean and variance of the contour's displacement along each line.

    Sample j is the pixel nearest to p + j n; its place on the line is its projection t_j onto
    the normal (rounding moves diagonal samples). An edge after sample k lies half-way between
    t_k and t_k+1; the same rule on the silhouette's mask gives the silhouette's own edge, from
    which the displacement is measured, so that a contour pixel's offset from its edge (which
    depends on the contour's direction) cancels. The posterior mean edge then moves to the
    nearest place (at most 1 px away) where the object's share of the samples
    (:func:`_pixel_coverage`), linear between two samples, falls through 1/2: the edge of a
    blurred or anti-aliased contour, which the likelihood ratio would shift toward the region
    with the larger variance. ``out`` (n, 3) receives (mean displacement px, variance px², log
    ratio at the contour pixel); a line with no sample beside its start gets variance -1."""
    h, w = mask.shape
    use_hidden = hidden.shape[0] == h
    ratios = np.zeros(2 * half + 1, np.float64)
    place = np.zeros(2 * half + 1, np.float64)
    cover = np.zeros(2 * half + 1, np.float64)
    sample_x = np.zeros(2 * half + 1, np.int64)
    sample_y = np.zeros(2 * half + 1, np.int64)
    log_l = np.zeros(2 * half + 2, np.float64)
    shift = np.zeros(2 * half + 2, np.float64)
    for i in range(ys.size):
        y0 = ys[i]
        x0 = xs[i]
        # inward: stop before the line leaves the silhouette on its other side
        low = 0
        for j in range(1, half + 1):
            x = int(np.floor(x0 - j * nx[i] + 0.5))
            y = int(np.floor(y0 - j * ny[i] + 0.5))
            if x < 0 or x >= w or y < 0 or y >= h or not mask[y, x]:
                break
            low = -j
        # outward: stop where the line meets the silhouette again after leaving it
        high = 0
        exit_j = 0
        for j in range(1, half + 1):
            x = int(np.floor(x0 + j * nx[i] + 0.5))
            y = int(np.floor(y0 + j * ny[i] + 0.5))
            if x < 0 or x >= w or y < 0 or y >= h:
                break
            if mask[y, x]:
                if exit_j:
                    break
            elif not exit_j:
                exit_j = j
            high = j
        if high == low:
            out[i, 0] = 0.0
            out[i, 1] = -1.0
            out[i, 2] = 0.0
            continue
        for j in range(low, high + 1):
            x = int(np.floor(x0 + j * nx[i] + 0.5))
            y = int(np.floor(y0 + j * ny[i] + 0.5))
            place[j - low] = (x - x0) * nx[i] + (y - y0) * ny[i]
            if use_hidden and hidden[y, x]:
                r = 0.0
            else:
                r = _pixel_log_ratio(features, y, x, fields, gx0, gy0, inv_spacing)
            ratios[j - low] = min(max(r, -clip), clip)
            cover[j - low] = -2.0  # computed when needed
            sample_x[j - low] = x
            sample_y[j - low] = y
        # the silhouette's own edge: between its last pixel and the first sample outside it
        if exit_j:
            reference = 0.5 * (place[exit_j - 1 - low] + place[exit_j - low])
        else:
            reference = place[high - low] + 0.5
        # L(k) for k = low - 1 (every sample outside) .. high (every sample inside)
        count = high - low + 2
        log_l[0] = 0.0
        for k in range(1, count):
            log_l[k] = log_l[k - 1] + ratios[k - 1]
        best = -1e300
        for k in range(count):
            if k == 0:
                edge = place[0] - 0.5
            elif k == count - 1:
                edge = place[count - 2] + 0.5
            else:
                edge = 0.5 * (place[k - 1] + place[k])
            shift[k] = edge - reference
            best = max(best, log_l[k])
        total = 0.0
        first = 0.0
        second = 0.0
        for k in range(count):
            p = np.exp(log_l[k] - best)
            d = shift[k]
            total += p
            first += p * d
            second += p * d * d
        mean = first / total
        variance = max(second / total - mean * mean, 0.0)
        # sub-pixel: the crossing of the object's share 1/2 nearest to the mean edge
        target = mean + reference
        best_gap = 1.0
        for k in range(high - low):
            if place[k + 1] < target - 1.0 or place[k] > target + 1.0:
                continue  # no crossing within 1 px of the mean there
            for m in (k, k + 1):
                if cover[m] == -2.0:
                    x = sample_x[m]
                    y = sample_y[m]
                    if use_hidden and hidden[y, x]:
                        cover[m] = -1.0  # no crossing next to a hidden sample
                    else:
                        cover[m] = _pixel_coverage(features, y, x, fields, gx0, gy0, inv_spacing)
            a = cover[k]
            b = cover[k + 1]
            if a >= 0.5 > b >= 0.0:
                crossing = place[k] + (a - 0.5) / (a - b) * (place[k + 1] - place[k])
                if abs(crossing - target) <= best_gap:
                    best_gap = abs(crossing - target)
                    mean = crossing - reference
        out[i, 0] = mean
        out[i, 1] = variance
        out[i, 2] = ratios[-low]
    return out


def line_correspondences(
    mask: np.ndarray,
    points_model: np.ndarray,
    segment_ids: np.ndarray,
    features: np.ndarray,
    densities,
    camera_index: int,
    roi: tuple[int, int, int, int],
    config,
    hidden: np.ndarray | None = None,
) -> tuple[Correspondences, dict]:
    """Contour correspondences from the densities along lines normal to the silhouette.

    Parameters
    ----------
    mask : (h, w) bool
        Projected silhouette in the region of interest.
    points_model : (h, w, 3) float
        Rest-frame model surface point seen at each pixel.
    segment_ids : (h, w) int
        Segment seen at each pixel, -1 outside.
    features : (h, w, C) float32
        Feature channels of the region of interest (:func:`cuetrack.cues.region.image_features`).
    densities : RegionDensities
        The densities of Eq. 12 to classify the line pixels with.
    camera_index : int
    roi : (4,) int
        ``(x0, y0, x1, y1)`` of the arrays in the full image.
    config : RegionConfig
        Uses ``lines_count``, ``lines_half_length_px`` and ``min_part_width_px``.
    hidden : (h, w) bool, optional
        Pixels an occluder hides: no line starts there, and the samples there carry no
        evidence.

    Returns
    -------
    correspondences : Correspondences
        Cue ``"contour"``, weight 1, full-image pixels; ``info`` as
        :func:`cuetrack.cues.shape_match.contour_correspondences` gives it
        (``source_pixels``, ``lengths``) plus the posterior ``variances``, the signed
        ``shifts``, what :func:`line_agreement` needs and the lines' ``normals`` (N, 2): the
        solver holds each match only along its normal
        (:func:`cuetrack.solver.stack_correspondences`), since a line says nothing about where
        along the contour the point belongs.
    stats : dict
        ``num_lines``, ``num_contour_pixels`` (unhidden), ``agreement`` (an IoU of the
        silhouette with the region the displaced contour encloses, each line standing for its
        share of the unhidden contour)
        and ``mean_abs_log_ratio`` (at the contour pixels).
    """
    h, w = mask.shape
    x0, y0 = int(roi[0]), int(roi[1])
    ys, xs = _source_contour(np.ascontiguousarray(mask), segment_ids)
    if config.min_part_width_px > 0 and ys.size:
        keep = wide_parts(mask, config.min_part_width_px)[ys, xs]
        ys, xs = ys[keep], xs[keep]
    if hidden is not None and ys.size:
        # a hidden contour pixel's line would search the occluder
        keep = ~np.asarray(hidden, bool)[ys, xs]
        ys, xs = ys[keep], xs[keep]
    num_contour = int(ys.size)
    if config.lines_count > 0 and ys.size > config.lines_count:
        pick = np.linspace(0, ys.size - 1, config.lines_count).round().astype(np.int64)
        ys, xs = ys[pick], xs[pick]
    points = points_model[ys, xs].astype(np.float64)
    valid = np.all(np.isfinite(points), axis=1)
    ys, xs, points = ys[valid], xs[valid], points[valid]
    empty_stats = {"num_lines": 0, "num_contour_pixels": num_contour, "agreement": None,
                   "mean_abs_log_ratio": 0.0}
    if ys.size == 0:
        return Correspondences.empty(camera_index, cue="contour"), empty_stats
    blurred = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), NORMAL_SIGMA_PX)
    xm, xp = np.maximum(xs - 1, 0), np.minimum(xs + 1, w - 1)
    ym, yp = np.maximum(ys - 1, 0), np.minimum(ys + 1, h - 1)
    # the blurred mask rises inward: its negative gradient is the outward normal
    gx = blurred[ys, xm] - blurred[ys, xp]
    gy = blurred[ym, xs] - blurred[yp, xs]
    norm = np.hypot(gx, gy)
    ok = norm > 1e-6
    ys, xs, points = ys[ok], xs[ok], points[ok]
    nx, ny = gx[ok] / norm[ok], gy[ok] / norm[ok]
    if ys.size == 0:
        return Correspondences.empty(camera_index, cue="contour"), empty_stats
    fields, gx0, gy0, inv_spacing = densities._grid_args((x0, y0))
    no_hidden = np.zeros((0, 0), np.bool_)
    out = _search_lines(
        features, fields, gx0, gy0, inv_spacing, np.ascontiguousarray(mask),
        no_hidden if hidden is None else np.ascontiguousarray(hidden, np.bool_),
        ys.astype(np.int64), xs.astype(np.int64), nx.astype(np.float64), ny.astype(np.float64),
        int(max(1, round(config.lines_half_length_px))), float(LOG_RATIO_CLIP),
        np.empty((ys.size, 3), np.float64),
    )
    searched = out[:, 1] >= 0
    mean, variance = out[searched, 0], out[searched, 1]
    shift = mean / (1.0 + variance / VARIANCE_SCALE_PX2)
    source = np.stack([xs[searched], ys[searched]], axis=1).astype(np.float64)
    normals = np.stack([nx[searched], ny[searched]], axis=1)
    offset = np.array([x0, y0], dtype=np.float64)
    pixels = source + shift[:, None] * normals + offset
    # each line stands for num_contour / num_lines contour pixels of the silhouette
    spacing = num_contour / max(int(searched.sum()), 1)
    agreement = _agreement(shift, spacing, float(np.count_nonzero(mask)))
    correspondences = Correspondences(
        camera_index,
        pixels,
        points[searched],
        segment_ids[ys[searched], xs[searched]].astype(np.int64),
        np.ones(int(searched.sum())),
        cue="contour",
        info={
            "source_pixels": (source + offset).astype(np.int64),
            "lengths": np.abs(shift),
            "variances": variance,
            "normals": normals,
            "shifts": shift,
            "spacing": spacing,
            "silhouette_pixels": int(np.count_nonzero(mask)),
            "num_dropped": int((~searched).sum()),
        },
    )
    stats = {
        "num_lines": int(searched.sum()),
        "num_contour_pixels": num_contour,
        "agreement": agreement,
        "mean_abs_log_ratio": float(np.mean(np.abs(out[searched, 2]))) if searched.any() else 0.0,
    }
    return correspondences, stats


def _agreement(shift: np.ndarray, spacing: float, area: float) -> float | None:
    """IoU of a silhouette of ``area`` pixels with the region its contour encloses when moved
    by ``shift`` along the normals, each line standing for ``spacing`` contour pixels."""
    if area <= 0:
        return None
    grown = spacing * float(np.clip(shift, 0, None).sum())
    shrunk = spacing * float(np.clip(-shift, 0, None).sum())
    return max(area - shrunk, 0.0) / (area + grown)


def line_agreement(correspondences: Correspondences) -> float | None:
    """The ``agreement`` of :func:`line_correspondences` for what is left of its lines (e.g.
    without those an occluder hides), or None for other correspondences."""
    info = correspondences.info
    if "shifts" not in info:
        return None
    return _agreement(info["shifts"], info["spacing"], float(info["silhouette_pixels"]))


def _line_keep_masks(model, cameras, correspondences, pose) -> list:
    """Per correspondence set, None (no lines, or fewer than 10) or the (N,) bool mask of the
    lines :func:`outlier_lines` keeps at ``pose``."""
    out = []
    for corr in correspondences:
        normals = corr.info.get("normals")
        if normals is None or len(corr) < 10:
            out.append(None)
            continue
        points = model.tree.posed_points(pose, corr.points_model, corr.segment_ids)
        pixels = cameras[corr.camera_index].project(points)
        residual = np.abs(np.einsum("ni,ni->n", pixels - corr.pixels, normals))
        median = float(np.median(residual))
        sigma = 1.4826 * float(np.median(np.abs(residual - median)))
        out.append(residual <= max(OUTLIER_MIN_PX, median + 3.0 * sigma))
    return out


def outlier_lines(model, cameras, correspondences, pose) -> tuple[list, tuple]:
    """The correspondences without the contour lines that ``pose`` explains badly.

    A line (a correspondence with ``info["normals"]``) is an outlier when its normal residual
    at ``pose``, in pixels, exceeds max(``OUTLIER_MIN_PX``, median + 3 * 1.4826 * MAD) over the
    lines of its camera and cue. Returns ``(kept, dropped)``: the list with those rows removed
    (other correspondences unchanged) and, comparable between calls, which rows went.
    """
    masks = _line_keep_masks(model, cameras, correspondences, pose)
    kept = [
        corr if keep is None or keep.all() else corr.subset(keep)
        for corr, keep in zip(correspondences, masks)
    ]
    return kept, _dropped_rows(masks)


def _dropped_rows(masks) -> tuple:
    """(set index, dropped rows as bytes) per set that loses lines: comparable between calls."""
    return tuple(
        (index, np.flatnonzero(~keep).tobytes())
        for index, keep in enumerate(masks)
        if keep is not None and not keep.all()
    )


def solve_without_outlier_lines(
    solver, model, cameras, correspondences, result, prior_pose=None, settled=None
):
    """Re-solve without the outlier lines (:func:`outlier_lines`) until the set of outliers
    stops changing, ``settled(pose_before, pose_after)`` says a pass hardly moved the pose,
    or ``OUTLIER_PASSES`` passes ran.

    ``result`` is the solve of all of ``correspondences`` (a :class:`cuetrack.solver.SolverResult`
    with a pose); each pass starts from the last pose, judges every line anew at it and keeps
    the new solve only when it estimated a pose. The correspondences are stacked once; a pass
    solves them with the outliers' weights set to 0. Without lines, ``result`` comes back as it
    is.
    """
    from cuetrack.solver import stack_correspondences

    if not any(c.info.get("normals") is not None and len(c) >= 10 for c in correspondences):
        return result
    stacked = None
    previous = ()
    for _ in range(OUTLIER_PASSES):
        masks = _line_keep_masks(model, cameras, correspondences, result.pose)
        dropped = _dropped_rows(masks)
        if not dropped or dropped == previous:
            break
        previous = dropped
        if stacked is None:
            stacked = stack_correspondences(cameras, correspondences, model.tree.num_segments)
            # rows in list order; empty sets add none
            starts = np.cumsum([0] + [len(c) for c in correspondences])
        weights = stacked["weights"].copy()
        for index, keep in enumerate(masks):
            if keep is not None:
                weights[starts[index] : starts[index + 1]][~keep] = 0.0
        again = solver.solve_stacked(
            model, cameras, stacked | {"weights": weights}, result.pose, prior_pose=prior_pose
        )
        if not again.pose_estimated:
            break
        result, before = again, result
        if settled is not None and settled(before.pose, result.pose):
            break
    return result
