"""Occlusion detection with an appearance model on the model surface (Section III-C, Eqs. 9-10).

The appearance model ``f_t(X)`` keeps, for every model vertex and every camera, the grey-value
patch around the vertex's projection seen in the last unoccluded views. In a new frame each
projected visible vertex compares the grey-value histogram ``p_a`` of its stored patch with the
histogram ``p_b`` of the current image patch,

    d = ½ Σ_b |p_a(b) − p_b(b)| ∈ [0, 1]                                  (Eq. 9)

and is occluded (``r(x) = 0``) when ``d`` exceeds a threshold. Unoccluded vertices update
their appearance, ``f_t = (1 − a) f_{t−1} + a I`` (Eq. 10); occluded ones keep it.
:func:`occlusion_map` spreads the vertex decisions to a dense pixel map for the flow cue
(each silhouette pixel takes the decision of its nearest projected visible vertex).

The OCR of the paper lost the threshold and ``a``; the defaults of :class:`OcclusionConfig`
come from the precision/recall experiments of ``benchmarks/bench_sift.py`` (planar textures)
and ``benchmarks/bench_occlusion.py`` (shaded 3D objects) and from tracking.

Two additions keep the detector from taking the object's own change of appearance for an
occluder (both switchable, see :class:`OcclusionConfig`): the threshold rises with the spread
of the frame's distances (``outlier_mads``, ``max_threshold``), and a vertex occluded for more
than ``max_occluded_frames`` updates takes the current view as its appearance. With
``colour``, colour images are compared channel by channel (``d`` the largest of the three).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from numba import njit
from scipy.ndimage import distance_transform_edt

from cuetrack.errors import ConfigError, InputError, ShapeError, check_array

# ITU-R 601 luma weights, RGB order (images are read as RGB).
_LUMA = np.array([0.299, 0.587, 0.114], np.float32)


def to_grey(image, name: str = "image") -> np.ndarray:
    """Grey-value image on the 0–255 scale.

    Parameters
    ----------
    image : (H, W), (H, W, 1), (H, W, 3) or (H, W, 4) array
        Grey or RGB(A) values 0–255.

    Returns
    -------
    (H, W) uint8 when the input is uint8, else float32.
    """
    array = np.asarray(image)
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[..., 0]
    if array.ndim == 2:
        if array.dtype == np.uint8 or array.dtype == np.float32:
            return array
        return array.astype(np.float32)
    if (
        array.ndim != 3
        or array.shape[2] not in (3, 4)
        or array.shape[0] == 0
        or array.shape[1] == 0
    ):
        raise ShapeError(
            f"expected an (H, W) or (H, W, 3) image for `{name}`, got shape {array.shape}"
        )
    if array.dtype == np.uint8:
        return cv2.cvtColor(np.ascontiguousarray(array[..., :3]), cv2.COLOR_RGB2GRAY)
    return np.asarray(array[..., :3], np.float32) @ _LUMA


@dataclass(frozen=True, kw_only=True)
class OcclusionConfig:
    """Parameters of the occlusion detector (Section III-C).

    Parameters
    ----------
    threshold : float
        A vertex is occluded when the histogram distance ``d`` of Eq. (9) exceeds it
        (the paper's value is lost in the OCR). Default 0.5, chosen by the precision/recall
        sweep of ``benchmarks/bench_sift.py``.
    update_rate : float
        ``a`` of Eq. (10), the weight of the current image in the appearance update (value
        lost in the OCR). Default 0.5, chosen on shaded 3D objects and on tracking (see
        Notes; 0.2 was best on the planar textures of ``bench_sift.py``).
    patch_size : int
        Side of the square grey-value patch around each projected vertex, odd. Default 9.
    num_bins : int
        Histogram bins over 0–255. Default 16.
    soft_binning : bool
        Linear interpolation between neighbouring bins (less quantisation noise). Default True.
    min_patch_fraction : float
        With a silhouette mask, patch pixels count only where they are inside the silhouette in
        both the stored and the current view; a vertex with less than this fraction of its
        patch left is not tested (left unoccluded). Default 0.25.
    outlier_mads : float
        Not in the paper. A vertex is occluded only when ``d`` also stands out from the
        object's own change: the effective threshold is
        ``max(threshold, min(median + outlier_mads · σ, max_threshold))``, with the median and
        σ = 1.4826 × the median absolute deviation of this frame's distances at the vertices
        that were unoccluded in the last update. An occluder covers part of the object and
        stands out from the rest; a change of the whole object's appearance (turning under a
        fixed light, foreshortening, a lighting change, a pose error) raises every distance
        and is no occlusion. Default 3; 0 gives the paper's fixed threshold.
    max_threshold : float
        Cap of the effective threshold: a distance above it is an occlusion however much of the
        object changed (histograms overlapping by less than ``1 − max_threshold``).
        Default 0.8.
    min_outlier_vertices : int
        Fewest vertices for those statistics; with fewer the fixed threshold is used.
    max_occluded_frames : int
        Not in the paper. A vertex found occluded in more than this many consecutive updates
        takes the current view as its appearance again (0: never). Eq. (10) freezes the
        appearance of occluded vertices; once the object has turned or the light has changed,
        a frozen appearance differs from every later view, so a vertex once found occluded
        (rightly or not) would stay occluded for good, and more join it frame by frame.
        Default 5.
    max_vertices : int
        Not in the paper. The appearance model keeps patches at no more than this many
        vertices, spread evenly over the model (:func:`spread_vertices`); the others take the
        decision of the nearest kept vertex through the dense map r(x). The detector's cost is
        linear in the vertices tested, and scanned meshes have 10 000 and more. 0: every
        vertex. Default 3000. Measured on the RBOT-style set (4 objects of 300-3600 vertices,
        4 variants, 640x512, 40 frames; success at S = 1 / 2 / 3 / 4): every vertex 95.4 / 92.4 /
        88.9 / 81.9 %, 3000 95.0 / 91.8 / 88.5 / 80.6 %, 1500 94.6 / 91.8 / 87.5 / 80.6 %; the
        occlusion stage of the teapot (3644 vertices) took 16 ms per frame with every vertex,
        13 ms with 3000, 10 ms with 1500; on a 21 168-face tea box (``bench_scaling.py``) 29 ms
        with every vertex, 12 ms with 3000.
    shift_tolerance_bins : int
        Not in the paper. ``d`` is the smallest Eq. (9) distance over shifts of the current
        histogram by up to this many bins (:func:`shifted_histogram_distance`): a brightness
        change of the object's own surface then costs little. Default 0 (Eq. 9 as it is):
        measured, 2 bins also hide real occluders (see Notes).
    colour : bool
        Not in the paper (grey-value images). With colour images, Eq. (9) compares each of
        the three channels' histograms, and ``d`` is the largest of the three distances: an
        occluder as bright as the surface it hides but of another colour has the same grey
        values. Grey images are tested as before. Default False: it finds more of the
        occluders but also more noise (see Notes), at 1.5 times the detector's cost.

    Notes
    -----
    Choice of the defaults (``benchmarks/bench_sift.py``: three photo-textured objects, a
    textured board and a dark stick as moving occluders, 24 frames, lighting drifting by 0.6 %
    a frame, 1 px pose error, noise σ = 3; pixel precision/recall of the dense map): the best
    F1 was at ``threshold = 0.5``, ``update_rate = 0.2`` (precision 0.88, recall 0.87, F1
    0.874; 0.55 gave 0.873). Lower thresholds raise recall (0.96 at 0.3) at the cost of
    precision (0.60); a slow update (``a = 0.05``) cannot follow the lighting drift (precision
    0.75 at 0.5), a fast one (``a = 0.5``) lets missed occluder pixels leak into the model
    (recall drops at high thresholds). These numbers are for the paper's rule alone
    (``outlier_mads = 0``, ``max_occluded_frames = 0``). With the defaults the same sweep gives
    precision 0.96, recall 0.85, F1 0.899 at ``threshold = 0.5`` (0.905 at 0.4).

    The additions were chosen on tracking, where the object turns under a fixed light and a
    frame step of 3-4 moves it by 25-35 px (``cuetrack bench --suite rbot``; the RBOT-style
    set, rotation and translation errors below 5° and 5 cm): with the paper's rule alone the
    detector flagged 10 % of the visible vertices of an unoccluded object after one frame and
    70 % after fifteen (frozen appearances), and the contour and flow lost those pixels.
    ``shift_tolerance_bins = 2`` helped there as much but lowered the distances of real
    occluders (median 0.89 to 0.75 on the ``occluders`` preset) and lost them.

    On shaded 3D objects the detector is much weaker than on those planar textures
    (``benchmarks/bench_occlusion.py``: the four RBOT-style objects along their true poses, 59
    frames, pooled pixels). With ``update_rate = 0.2``: precision 0.50, recall 0.40, F1 0.44,
    and 4.4 % of an unoccluded silhouette flagged. The misses are mostly where the occluder
    moves with the object: its vertices expire after ``max_occluded_frames`` and learn the
    occluder. The false alarms are single vertices' cells on large untextured faces, whose
    peaked histograms jump a bin as the shading changes while a slow update lags behind. With
    0.5 (the default): precision 0.60, recall 0.40, F1 0.48, false alarms 1.5 %; with 0.35:
    0.55, 0.42, 0.48, 2.6 %. Other settings give 0.38-0.49: ``max_occluded_frames = 0`` 0.46
    (recall 0.65, false alarms 15 %), ``outlier_mads = 0`` or ``patch_size = 5`` 0.49.
    ``colour`` reaches 0.62 (precision 0.64, recall 0.61, false alarms 2.0 %).

    On tracking, ``update_rate`` 0.2 / 0.35 / 0.5. RBOT-style set (``cuetrack bench --suite
    rbot``, 4 objects x 4 variants, 100 frames), success at S = 1 / 2 / 3 / 4: occlusion 93.2 /
    89.3 / 84.1 / 69.8 | 93.7 / 89.8 / 84.8 / 77.1 | 93.4 / 90.3 / 86.4 / 76.0 %, noisy 99.5 /
    99.0 / 94.7 / 86.5 | 99.7 / 98.0 / 92.4 / 83.3 | 99.7 / 99.0 / 94.7 / 87.5, dynamic light at
    S = 4 96.9 | 95.8 | 94.8, regular 99.0 | 100 | 100 at S = 4 (the four variants' mean 98.2 /
    97.0 / 94.5 / 88.0 | 98.3 / 97.0 / 94.1 / 89.1 | 98.3 / 97.2 / 95.1 / 89.6). The same
    occlusion scenes tracked without resets (``--suite bop``), ADD AUC of the four objects
    33.2 | 52.8 | 44.7 %. Paper suite, all cues: waving-2cam (320x240) knee and elbow error
    3.85 | 7.67 (the right elbow lost for a while) | 2.68 deg; teapot turntable clean 1.25 |
    1.29 | 1.25 deg, with 50 % uniform noise 2.73 | 2.81 | 2.81 deg; occluders preset 0.60 |
    0.58 | 0.60 deg, 0.75 | 0.66 | 0.67 mm. Single runs of these chaotic trackings vary by a
    few points or tenths of a degree between settings; what every setting above 0.2 shares is
    the occlusion variant at S = 4 and the fewer false alarms. ``colour`` (with 0.5) on the
    RBOT-style set: occlusion 93.9 / 92.9 / 87.9 / 78.1 %, but noisy 99.7 / 98.0 / 93.9 / 81.2
    (a channel's noise is larger than the grey value's, and the largest of three distances
    takes the worst) and dynamic light 93.8 at S = 4.
    """

    threshold: float = 0.5
    update_rate: float = 0.5
    patch_size: int = 9
    num_bins: int = 16
    soft_binning: bool = True
    min_patch_fraction: float = 0.25
    outlier_mads: float = 3.0
    max_threshold: float = 0.8
    min_outlier_vertices: int = 20
    max_occluded_frames: int = 5
    max_vertices: int = 3000
    shift_tolerance_bins: int = 0
    colour: bool = False

    def __post_init__(self):
        if not 0.0 <= self.threshold <= 1.0:
            raise ConfigError(f"expected a value in [0, 1] for `threshold`, got {self.threshold}")
        if not 0.0 < self.update_rate <= 1.0:
            raise ConfigError(
                f"expected a value in (0, 1] for `update_rate`, got {self.update_rate}"
            )
        if (
            not isinstance(self.patch_size, (int, np.integer))
            or self.patch_size < 1
            or self.patch_size % 2 == 0
        ):
            raise ConfigError(
                f"expected an odd positive integer for `patch_size`, got {self.patch_size!r}"
            )
        if not isinstance(self.num_bins, (int, np.integer)) or not 2 <= self.num_bins <= 256:
            raise ConfigError(
                f"expected an integer in [2, 256] for `num_bins`, got {self.num_bins!r}"
            )
        if not 0.0 <= self.min_patch_fraction <= 1.0:
            raise ConfigError(
                f"expected a value in [0, 1] for `min_patch_fraction`, got {self.min_patch_fraction}"
            )
        if not 0.0 <= self.max_threshold <= 1.0:
            raise ConfigError(f"expected a value in [0, 1] for `max_threshold`, got {self.max_threshold}")
        if not self.outlier_mads >= 0:
            raise ConfigError(f"expected a non-negative number for `outlier_mads`, got {self.outlier_mads!r}")
        if not isinstance(self.shift_tolerance_bins, (int, np.integer)) or self.shift_tolerance_bins < 0:
            raise ConfigError(
                f"expected a non-negative integer for `shift_tolerance_bins`, got {self.shift_tolerance_bins!r}"
            )
        if not isinstance(self.max_vertices, (int, np.integer)) or self.max_vertices < 0:
            raise ConfigError(f"expected a non-negative integer for `max_vertices`, got {self.max_vertices!r}")
        if not isinstance(self.max_occluded_frames, (int, np.integer)) or self.max_occluded_frames < 0:
            raise ConfigError(
                f"expected a non-negative integer for `max_occluded_frames`, got {self.max_occluded_frames!r}"
            )
        if not isinstance(self.min_outlier_vertices, (int, np.integer)) or self.min_outlier_vertices < 1:
            raise ConfigError(
                f"expected a positive integer for `min_outlier_vertices`, got {self.min_outlier_vertices!r}"
            )


# --------------------------------------------------------------------------------------------
# Compiled kernels


@njit(cache=True, inline="always")
def _patch_axis(centre, half, length, constant_border, first, second, fraction, outside):
    """One axis of a patch's samples centre + (i - half): the two pixels to interpolate
    between, the weight of the second, and (``constant_border``) whether it lies outside."""
    for i in range(first.size):
        v = centre + (i - half)
        outside[i] = constant_border and (v < -0.5 or v > length - 0.5)
        vc = min(max(v, 0.0), length - 1.0)
        first[i] = int(np.floor(vc))
        second[i] = min(first[i] + 1, length - 1)
        fraction[i] = vc - first[i]


@njit(cache=True)
def _sample_patches_kernel(image, centres, offset_x, offset_y, patch_size, constant_border, out):
    """Bilinear samples of each channel of ``image`` (H, W, K) on a ``patch_size``² grid (1 px
    step) around each centre, into ``out[n, k·P² + j·P + i]``.

    Centres are shifted by ``-offset`` first (image is a crop starting there). Outside the
    image: nearest edge value, or 0 when ``constant_border``. A sample's column depends on i
    alone and its row on j alone, so both are worked out once per patch.
    """
    height, width, channels = image.shape
    half = patch_size // 2
    size = patch_size * patch_size
    col0 = np.empty(patch_size, np.int64)
    col1 = np.empty(patch_size, np.int64)
    col_f = np.empty(patch_size, np.float64)
    col_out = np.empty(patch_size, np.bool_)
    row0 = np.empty(patch_size, np.int64)
    row1 = np.empty(patch_size, np.int64)
    row_f = np.empty(patch_size, np.float64)
    row_out = np.empty(patch_size, np.bool_)
    for n in range(centres.shape[0]):
        _patch_axis(centres[n, 0] - offset_x, half, width, constant_border, col0, col1, col_f, col_out)
        _patch_axis(centres[n, 1] - offset_y, half, height, constant_border, row0, row1, row_f, row_out)
        for j in range(patch_size):
            y0 = row0[j]
            y1 = row1[j]
            fy = row_f[j]
            for i in range(patch_size):
                if row_out[j] or col_out[i]:
                    for k in range(channels):
                        out[n, k * size + j * patch_size + i] = 0.0
                    continue
                x0 = col0[i]
                x1 = col1[i]
                fx = col_f[i]
                for k in range(channels):
                    top = (1.0 - fx) * image[y0, x0, k] + fx * image[y0, x1, k]
                    bottom = (1.0 - fx) * image[y1, x0, k] + fx * image[y1, x1, k]
                    out[n, k * size + j * patch_size + i] = (1.0 - fy) * top + fy * bottom


@njit(cache=True)
def _add_to_histogram(hist, value, w, scale, num_bins, soft):
    """One weighted sample (0–255) into ``hist``; with ``soft`` split between the two nearest
    bin centres."""
    if soft:
        # bin b has its centre at (b + 0.5) / scale
        v = value * scale - 0.5
        b0 = int(np.floor(v))
        if b0 < 0:
            hist[0] += w
        elif b0 >= num_bins - 1:
            hist[num_bins - 1] += w
        else:
            f = v - b0
            hist[b0] += w * (1.0 - f)
            hist[b0 + 1] += w * f
    else:
        b = int(value * scale)
        b = min(max(b, 0), num_bins - 1)
        hist[b] += w


@njit(cache=True)
def _histograms_kernel(values, weights, num_bins, soft, out, totals):
    """Weighted, normalised grey-value histograms of each row of ``values`` (0–255)."""
    scale = num_bins / 256.0
    for n in range(values.shape[0]):
        total = 0.0
        for k in range(values.shape[1]):
            w = weights[n, k]
            if w <= 0.0:
                continue
            total += w
            _add_to_histogram(out[n], values[n, k], w, scale, num_bins, soft)
        totals[n] = total
        if total > 0.0:
            for b in range(num_bins):
                out[n, b] /= total


@njit(cache=True)
def _patch_distances_kernel(current, stored, weights, channels, num_bins, soft, max_shift, distances, totals):
    """Eq. (9) for each row: the histograms of the current and the stored patch under the
    same pixel weights, channel by channel (rows hold K patches of P² values), compared as
    :func:`shifted_histogram_distance` does; ``distances[n]`` the largest over the channels,
    ``totals[n]`` the weight of one channel's patch."""
    scale = num_bins / 256.0
    size = current.shape[1] // channels
    hist_a = np.zeros(num_bins)
    hist_b = np.zeros(num_bins)
    for n in range(current.shape[0]):
        largest = 0.0
        for k in range(channels):
            hist_a[:] = 0.0
            hist_b[:] = 0.0
            total = 0.0
            for j in range(k * size, (k + 1) * size):
                w = weights[n, j]
                if w <= 0.0:
                    continue
                total += w
                _add_to_histogram(hist_a, stored[n, j], w, scale, num_bins, soft)
                _add_to_histogram(hist_b, current[n, j], w, scale, num_bins, soft)
            if k == 0:
                totals[n] = total
            if total <= 0.0:
                best = 0.0
            else:
                hist_a /= total
                hist_b /= total
                best = 0.0
                for b in range(num_bins):
                    best += abs(hist_a[b] - hist_b[b])
                best *= 0.5
                for shift in range(1, min(max_shift, num_bins - 1) + 1):
                    for direction in range(2):
                        kept = 0.0
                        lost = 2.0  # both histograms sum to 1; the kept mass is taken off below
                        for b in range(num_bins - shift):
                            a_value = hist_a[b + shift] if direction == 0 else hist_a[b]
                            b_value = hist_b[b] if direction == 0 else hist_b[b + shift]
                            kept += abs(a_value - b_value)
                            lost -= a_value + b_value
                        best = min(best, 0.5 * (kept + lost))
            largest = max(largest, min(best, 1.0))
        distances[n] = largest


@njit(cache=True)
def _blend_kernel(patches, patch_weights, index, values, weights, rate):
    """Eq. (10) in place at rows ``index``: ``f = (1 − a) f + a I`` for patches and weights."""
    keep = 1.0 - rate
    for r in range(index.shape[0]):
        i = index[r]
        for j in range(patches.shape[1]):
            patches[i, j] = keep * patches[i, j] + rate * values[r, j]
            patch_weights[i, j] = keep * patch_weights[i, j] + rate * weights[r, j]


# --------------------------------------------------------------------------------------------
# Patches and histograms


def extract_patches(
    image, centres, patch_size: int, *, offset=(0, 0), constant_border: bool = False
) -> np.ndarray:
    """Patches around sub-pixel centres, bilinear, compiled.

    Parameters
    ----------
    image : (H, W) or (H, W, K) array
        Grey values (or a mask as floats), or K channels.
    centres : (N, 2) float
        Patch centres ``(x, y)`` in the coordinates of the full image.
    patch_size : int
        Odd side length.
    offset : (x0, y0)
        Where ``image`` starts in full-image coordinates (an ROI crop).
    constant_border : bool
        Samples outside ``image`` are 0 (for masks) instead of the nearest edge value.

    Returns
    -------
    (N, K·patch_size²) float32
        Row-major patches, channel after channel (K = 1 for an (H, W) image).
    """
    image = np.asarray(image)
    if image.ndim == 2:
        image = image[:, :, None]
    image = np.ascontiguousarray(image, dtype=np.float32)
    centres = np.ascontiguousarray(centres, dtype=np.float64)
    out = np.empty((centres.shape[0], image.shape[2] * patch_size * patch_size), np.float32)
    if centres.shape[0]:
        _sample_patches_kernel(
            image,
            centres,
            float(offset[0]),
            float(offset[1]),
            int(patch_size),
            bool(constant_border),
            out,
        )
    return out


def patch_histograms(
    patches: np.ndarray, weights: np.ndarray | None, num_bins: int = 16, soft_binning: bool = True
):
    """Normalised weighted histograms of patches.

    Parameters
    ----------
    patches : (N, K) float
        Grey values 0–255.
    weights : (N, K) float or None
        Per-pixel weights (``None``: all 1).
    num_bins : int
    soft_binning : bool

    Returns
    -------
    histograms : (N, num_bins) float
        Each row sums to 1 (0 where the total weight is 0).
    totals : (N,) float
        Total weight of each row.
    """
    patches = np.ascontiguousarray(patches, dtype=np.float32)
    if weights is None:
        weights = np.ones_like(patches)
    weights = np.ascontiguousarray(weights, dtype=np.float32)
    out = np.zeros((patches.shape[0], int(num_bins)), np.float64)
    totals = np.zeros(patches.shape[0], np.float64)
    if patches.shape[0]:
        _histograms_kernel(patches, weights, int(num_bins), bool(soft_binning), out, totals)
    return out, totals


def histogram_distance(histograms_a: np.ndarray, histograms_b: np.ndarray) -> np.ndarray:
    """Eq. (9): ``d = ½ Σ |p_a − p_b|`` per row, in [0, 1] for normalised histograms.

    Parameters
    ----------
    histograms_a, histograms_b : (N, B) float

    Returns
    -------
    (N,) float
    """
    distance = 0.5 * np.abs(np.asarray(histograms_a) - np.asarray(histograms_b)).sum(axis=-1)
    return np.minimum(distance, 1.0)  # rounding of the normalisation


def shifted_histogram_distance(histograms_a, histograms_b, max_shift: int) -> np.ndarray:
    """Eq. (9) minimised over shifts of ``p_b`` by up to ``max_shift`` bins either way.

    ``d_s = ½ Σ_b |p_a(b) − p_b(b + s)|``, mass shifted past either end counting as mismatch;
    returns ``min_{|s| ≤ max_shift} d_s`` per row (``max_shift = 0``: Eq. 9). A change of
    brightness by up to ``max_shift`` bin widths (shading as the object turns, a lighting
    change) then costs only the blur it causes, while a different surface in front still
    differs in every shift.

    Parameters
    ----------
    histograms_a, histograms_b : (N, B) float
    max_shift : int

    Returns
    -------
    (N,) float
    """
    a = np.asarray(histograms_a, dtype=np.float64)
    b = np.asarray(histograms_b, dtype=np.float64)
    best = histogram_distance(a, b)
    mass_a, mass_b = a.sum(axis=-1), b.sum(axis=-1)
    for shift in range(1, min(int(max_shift), a.shape[-1] - 1) + 1):
        for kept_a, kept_b in ((a[:, shift:], b[:, :-shift]), (a[:, :-shift], b[:, shift:])):
            lost = (mass_a - kept_a.sum(axis=-1)) + (mass_b - kept_b.sum(axis=-1))
            distance = 0.5 * (np.abs(kept_a - kept_b).sum(axis=-1) + lost)
            best = np.minimum(best, distance)
    return np.minimum(best, 1.0)


def _mask_geometry(mask, roi, height: int, width: int, name: str):
    """Return (mask float32, offset) for a full-image or ROI-shaped silhouette."""
    if mask is None:
        return None, (0, 0)
    mask = np.asarray(mask)
    if mask.shape == (height, width) and roi is None:
        return mask.astype(np.float32), (0, 0)
    if roi is None:
        raise ShapeError(
            f"expected shape {(height, width)} for `{name}` (or pass its `roi`), got {mask.shape}"
        )
    x0, y0, x1, y1 = (int(v) for v in np.asarray(roi).ravel()[:4])
    if mask.shape == (height, width):
        return mask[max(y0, 0) : y1, max(x0, 0) : x1].astype(np.float32), (max(x0, 0), max(y0, 0))
    if mask.shape != (y1 - y0, x1 - x0):
        raise ShapeError(
            f"expected shape {(y1 - y0, x1 - x0)} (the ROI's) for `{name}`, got {mask.shape}"
        )
    return mask.astype(np.float32), (x0, y0)


# --------------------------------------------------------------------------------------------
# The appearance model


def spread_vertices(vertices, max_count: int) -> np.ndarray:
    """(V,) bool: at most ``max_count`` of ``vertices`` (V, 3), spread evenly over the model, one
    per cell of a cubic grid whose cell size is the smallest (in 5 % steps) that leaves no more
    cells than ``max_count``; every vertex when ``max_count`` is 0 or V at most."""
    points = check_array(vertices, (None, 3), "vertices")
    keep = np.zeros(len(points), bool)
    if max_count <= 0 or len(points) <= max_count:
        keep[:] = True
        return keep
    low = points.min(axis=0)
    extent = float(np.max(points.max(axis=0) - low))
    if extent <= 0:
        keep[0] = True
        return keep
    # a surface of size extent holds about (extent / cell)^2 cells: start below that and grow
    cell = 0.5 * extent / np.sqrt(max_count)
    while True:
        cells = np.floor((points - low) / cell).astype(np.int64)
        _, first = np.unique(cells, axis=0, return_index=True)
        if len(first) <= max_count:
            keep[first] = True
            return keep
        cell *= 1.05


class AppearanceModel:
    """Per-camera appearance model ``f_t(X)`` of the model vertices (Section III-C).

    Parameters
    ----------
    num_vertices : int
        V, vertices of the model.
    num_cameras : int
        C, cameras of the rig; each camera keeps its own appearance.
    patch_size : int, optional
        Overrides ``config.patch_size``.
    config : OcclusionConfig, optional

    Attributes
    ----------
    num_channels : int
        K, channels compared: 1 (grey values), or 3 once colour images arrive with
        ``config.colour``.
    patches : (C, V, K·P²) float32
        Stored patches, channel after channel.
    patch_weights : (C, V, K·P²) float32
        How much each stored pixel belonged to the object's silhouette (1 without masks).
    valid : (C, V) bool
        Whether a vertex has an appearance in a camera yet.

    Notes
    -----
    The paper stores the appearance on the surface; here each vertex keeps the image patch of
    its projection. Histograms ignore the arrangement of the pixels, so small rotations between
    views do not matter. When silhouette masks are given, only patch pixels inside the
    silhouette in both views enter the histograms, so that background seen next to the
    contour does not look like an occluder.
    """

    def __init__(
        self,
        num_vertices: int,
        num_cameras: int = 1,
        patch_size: int | None = None,
        *,
        config: OcclusionConfig | None = None,
    ):
        config = config if config is not None else OcclusionConfig()
        if patch_size is not None:
            config = replace(config, patch_size=patch_size)
        if int(num_vertices) < 1 or int(num_cameras) < 1:
            raise ConfigError(
                f"expected positive `num_vertices` and `num_cameras`, got {num_vertices}, {num_cameras}"
            )
        self.config = config
        self.num_vertices = int(num_vertices)
        self.num_cameras = int(num_cameras)
        self._allocate(1)
        self.valid = np.zeros((self.num_cameras, self.num_vertices), bool)
        self.occluded_frames = np.zeros((self.num_cameras, self.num_vertices), np.int64)
        self.last_occluded = np.zeros((self.num_cameras, self.num_vertices), bool)

    @property
    def patch_size(self) -> int:
        return self.config.patch_size

    def _allocate(self, num_channels: int) -> None:
        self.num_channels = int(num_channels)
        size = self.num_channels * self.config.patch_size * self.config.patch_size
        self.patches = np.zeros((self.num_cameras, self.num_vertices, size), np.float32)
        self.patch_weights = np.zeros((self.num_cameras, self.num_vertices, size), np.float32)

    # -- checks ------------------------------------------------------------------------------

    def _compared_image(self, image) -> np.ndarray:
        """The image as compared: (H, W) float32 grey values, or (H, W, 3) for a colour image
        with ``config.colour``. The first image with no appearance stored fixes K; later colour
        images are compared in grey values by a grey model, grey ones are refused by a colour one."""
        array = np.asarray(image)
        colour = (
            self.config.colour and array.ndim == 3 and array.shape[2] in (3, 4)
            and array.shape[0] > 0 and array.shape[1] > 0
        )
        if not self.valid.any():
            if (3 if colour else 1) != self.num_channels:
                self._allocate(3 if colour else 1)
        elif self.num_channels == 1:
            colour = False
        elif not colour:
            raise InputError(
                f"expected colour images like the earlier ones for `image`, got shape {array.shape}"
            )
        if colour:
            return array[..., :3]
        grey = to_grey(array, "image")
        return grey if grey.dtype == np.float32 else grey.astype(np.float32)

    def _inputs(self, camera_index, image, vertices_pixels, selection, selection_name):
        if not 0 <= int(camera_index) < self.num_cameras:
            raise InputError(
                f"expected a camera index in [0, {self.num_cameras}) for `camera_index`, got {camera_index}"
            )
        grey = self._compared_image(image)
        pixels = check_array(
            vertices_pixels, (self.num_vertices, 2), "vertices_pixels", finite=False
        )
        selection = np.asarray(selection)
        if selection.shape != (self.num_vertices,):
            raise ShapeError(
                f"expected shape ({self.num_vertices},) for `{selection_name}`, got {selection.shape}"
            )
        height, width = grey.shape[:2]
        inside = (
            np.all(np.isfinite(pixels), axis=1)
            & (pixels[:, 0] >= -0.5)
            & (pixels[:, 1] >= -0.5)
            & (pixels[:, 0] <= width - 0.5)
            & (pixels[:, 1] <= height - 0.5)
        )
        return int(camera_index), grey, pixels, np.flatnonzero(selection.astype(bool) & inside)

    def _sample(self, image, pixels, index, mask, roi):
        """(N, K·P²) patches at ``pixels[index]`` and their silhouette weights."""
        size = self.config.patch_size
        centres = pixels[index]
        if image.ndim == 2:
            values = extract_patches(image, centres, size)
        elif len(centres) == 0:
            values = np.zeros((0, 3 * size * size), np.float32)
        else:
            # only the crop that holds every patch is converted (same samples as the whole
            # image's, edges included)
            height, width = image.shape[:2]
            reach = size // 2 + 2
            x0 = int(np.clip(np.floor(centres[:, 0].min()) - reach, 0, width - 1))
            y0 = int(np.clip(np.floor(centres[:, 1].min()) - reach, 0, height - 1))
            x1 = int(np.clip(np.ceil(centres[:, 0].max()) + reach + 1, x0 + 1, width))
            y1 = int(np.clip(np.ceil(centres[:, 1].max()) + reach + 1, y0 + 1, height))
            values = extract_patches(image[y0:y1, x0:x1], centres, size, offset=(x0, y0))
        mask_image, offset = _mask_geometry(mask, roi, image.shape[0], image.shape[1], "mask")
        if mask_image is None:
            weights = np.ones_like(values)
        else:
            weights = extract_patches(mask_image, centres, size, offset=offset, constant_border=True)
            if self.num_channels > 1:
                weights = np.tile(weights, (1, self.num_channels))
        return values, weights

    # -- Section III-C -----------------------------------------------------------------------

    def initialise(
        self, camera_index: int, image, vertices_pixels, visible, *, mask=None, roi=None
    ) -> None:
        """Reset camera ``camera_index``'s appearance to the current view.

        Parameters
        ----------
        camera_index : int
        image : (H, W) or (H, W, 3) array
            Grey or RGB values 0–255.
        vertices_pixels : (V, 2) float
            Projected vertices ``(x, y)``.
        visible : (V,) bool
            Vertices visible (and not occluded) in this view.
        mask : bool array, optional
            Object silhouette, full image or ROI-shaped with ``roi`` = ``(x0, y0, x1, y1)``.
        """
        camera, grey, pixels, index = self._inputs(
            camera_index, image, vertices_pixels, visible, "visible"
        )
        self.valid[camera] = False
        self.occluded_frames[camera] = 0
        self.last_occluded[camera] = False
        values, weights = self._sample(grey, pixels, index, mask, roi)
        self.patches[camera, index] = values
        self.patch_weights[camera, index] = weights
        self.valid[camera, index] = True

    def detect(self, camera_index: int, image, vertices_pixels, visible, *, mask=None, roi=None):
        """Occlusion test of Eq. (9) for the projected visible vertices.

        Parameters
        ----------
        camera_index : int
        image : (H, W) or (H, W, 3) array
        vertices_pixels : (V, 2) float
            Projections at the current pose estimate.
        visible : (V,) bool
        mask, roi : optional
            Silhouette of the projected model (see :meth:`initialise`).

        Returns
        -------
        occluded : (V,) bool
            ``d > threshold``; false for vertices that were not tested.
        distances : (V,) float
            ``d`` of Eq. (9); NaN where not tested (invisible, outside the image, no stored
            appearance, or too little of the patch inside the silhouette).
        """
        camera, grey, pixels, index = self._inputs(
            camera_index, image, vertices_pixels, visible, "visible"
        )
        index = index[self.valid[camera, index]]
        if index.size == 0:
            return np.zeros(self.num_vertices, bool), np.full(self.num_vertices, np.nan)
        values, weights = self._sample(grey, pixels, index, mask, roi)
        return self._decide(camera, index, values, weights)

    def detect_and_update(self, camera_index: int, image, vertices_pixels, visible, *, mask=None, roi=None):
        """:meth:`detect` at ``visible``, then :meth:`update` of the unoccluded ones (with
        ``occluded_vertices`` the detected ones), sampling the image once; same results as the
        two calls. Returns :meth:`detect`'s ``(occluded, distances)``."""
        camera, grey, pixels, index = self._inputs(
            camera_index, image, vertices_pixels, visible, "visible"
        )
        values, weights = self._sample(grey, pixels, index, mask, roi)
        tested = self.valid[camera, index]
        if tested.any():
            occluded, distances = self._decide(camera, index[tested], values[tested], weights[tested])
        else:
            occluded, distances = np.zeros(self.num_vertices, bool), np.full(self.num_vertices, np.nan)
        selection = np.asarray(visible).astype(bool)
        update_vertices = self._track_occlusions(camera, selection & ~occluded, occluded & selection)
        rows = update_vertices[index]
        self._blend(camera, index[rows], values[rows], weights[rows])
        return occluded, distances

    def _decide(self, camera: int, index, values, weights):
        """Eq. (9) at vertices ``index`` (with a stored appearance) from their current patches."""
        distances = np.full(self.num_vertices, np.nan)
        occluded = np.zeros(self.num_vertices, bool)
        config = self.config
        size = values.shape[1] // self.num_channels
        d = np.zeros(len(index))
        totals = np.zeros(len(index))
        if len(index):
            # Eq. (9) per channel (histograms under the same pixel weights), the largest of them
            _patch_distances_kernel(
                np.ascontiguousarray(values, dtype=np.float32), self.patches[camera, index],
                np.ascontiguousarray(weights * self.patch_weights[camera, index], dtype=np.float32),
                self.num_channels, int(config.num_bins), bool(config.soft_binning),
                int(config.shift_tolerance_bins), d, totals,
            )
        tested = totals >= config.min_patch_fraction * size
        d = d[tested]
        index = index[tested]
        distances[index] = d
        # the robust statistics of the object's own change come from the vertices that were
        # unoccluded in the last update: an occluder moving in does not shift them
        reference = ~self.last_occluded[camera, index]
        if np.count_nonzero(reference) < config.min_outlier_vertices:
            reference = np.ones(index.size, bool)
        occluded[index] = d > self.effective_threshold(d[reference])
        return occluded, distances

    def effective_threshold(self, distances: np.ndarray) -> float:
        """``max(threshold, min(median + outlier_mads · 1.4826 · MAD, max_threshold))`` of one
        frame's distances."""
        config = self.config
        distances = np.asarray(distances, dtype=np.float64)
        if config.outlier_mads <= 0 or distances.size < config.min_outlier_vertices:
            return float(config.threshold)
        median = float(np.median(distances))
        spread = 1.4826 * float(np.median(np.abs(distances - median)))
        relative = min(median + config.outlier_mads * spread, float(config.max_threshold))
        return max(float(config.threshold), relative)

    def update(
        self,
        camera_index: int,
        image,
        vertices_pixels,
        update_vertices,
        *,
        mask=None,
        roi=None,
        occluded_vertices=None,
    ) -> None:
        """Eq. (10): ``f_t = (1 − a) f_{t−1} + a I`` at the selected vertices.

        Pass ``visible & ~occluded``: occluded vertices keep their appearance. Vertices without
        a stored appearance take the current patch. ``occluded_vertices`` (V,) bool, the
        vertices found occluded in this frame: they are left out of the next frame's threshold
        statistics (``outlier_mads``), and their consecutive occluded frames are counted; past
        ``config.max_occluded_frames`` they take the current patch (and count from 0 again).
        """
        update_vertices = np.asarray(update_vertices).astype(bool)
        if occluded_vertices is not None:
            occluded_vertices = np.asarray(occluded_vertices).astype(bool)
            for value, name in ((update_vertices, "update_vertices"), (occluded_vertices, "occluded_vertices")):
                if value.shape != (self.num_vertices,):
                    raise ShapeError(f"expected shape ({self.num_vertices},) for `{name}`, got {value.shape}")
            camera = int(camera_index)
            if not 0 <= camera < self.num_cameras:
                raise InputError(
                    f"expected a camera index in [0, {self.num_cameras}) for `camera_index`, got {camera_index}"
                )
            update_vertices = self._track_occlusions(camera, update_vertices, occluded_vertices)
        camera, grey, pixels, index = self._inputs(
            camera_index, image, vertices_pixels, update_vertices, "update_vertices"
        )
        if index.size == 0:
            return
        values, weights = self._sample(grey, pixels, index, mask, roi)
        self._blend(camera, index, values, weights)

    def _track_occlusions(self, camera: int, update_vertices, occluded_vertices):
        """Record this frame's occluded vertices and count their occluded frames; returns
        ``update_vertices`` plus those whose appearance expired (taken fresh)."""
        self.last_occluded[camera] = occluded_vertices
        if self.config.max_occluded_frames > 0:
            counts = self.occluded_frames[camera]
            counts[occluded_vertices] += 1
            counts[update_vertices & ~occluded_vertices] = 0
            expired = counts > self.config.max_occluded_frames
            if expired.any():
                self.valid[camera, expired] = False  # taken fresh below
                counts[expired] = 0
                update_vertices = update_vertices | expired
        return update_vertices

    def _blend(self, camera: int, index, values, weights) -> None:
        """Eq. (10) at vertices ``index`` with their current patches."""
        if index.size == 0:
            return
        old = self.valid[camera, index]
        blended = index[old]
        fresh = index[~old]
        if blended.size:
            _blend_kernel(
                self.patches[camera], self.patch_weights[camera], np.ascontiguousarray(blended),
                np.ascontiguousarray(values[old], dtype=np.float32),
                np.ascontiguousarray(weights[old], dtype=np.float32), float(self.config.update_rate),
            )
        self.patches[camera, fresh] = values[~old]
        self.patch_weights[camera, fresh] = weights[~old]
        self.valid[camera, index] = True


# --------------------------------------------------------------------------------------------
# Dense map r(x)


def occlusion_map(
    vertices_pixels,
    visible_vertices,
    occluded_vertices,
    mask,
    roi: tuple | None = None,
    *,
    max_distance_px: float | None = None,
) -> np.ndarray:
    """Dense occlusion map inside the silhouette: each pixel takes the decision of the nearest
    projected visible vertex (the flow cue uses ``r(x) = ~map``, Eq. 7).

    Parameters
    ----------
    vertices_pixels : (V, 2) float
        Projected vertices ``(x, y)``, full-image pixels.
    visible_vertices : (V,) bool
    occluded_vertices : (V,) bool
        Output of :meth:`AppearanceModel.detect`.
    mask : (h, w) bool
        Silhouette: the ROI's shape when ``roi`` is given (or the full image, then cropped),
        else the full image.
    roi : (x0, y0, x1, y1), optional
        Exclusive end.
    max_distance_px : float, optional
        Pixels farther than this from every visible vertex stay unoccluded.

    Returns
    -------
    (h, w) bool
        True = occluded, false outside the silhouette. Where several vertices fall on one
        pixel and disagree, occluded wins.
    """
    pixels = check_array(vertices_pixels, (None, 2), "vertices_pixels", finite=False)
    num_vertices = pixels.shape[0]
    visible = np.asarray(visible_vertices)
    occluded = np.asarray(occluded_vertices)
    for value, name in ((visible, "visible_vertices"), (occluded, "occluded_vertices")):
        if value.shape != (num_vertices,):
            raise ShapeError(f"expected shape ({num_vertices},) for `{name}`, got {value.shape}")
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ShapeError(f"expected a 2D mask for `mask`, got shape {mask.shape}")
    if roi is None:
        x0, y0 = 0, 0
        height, width = mask.shape
    else:
        x0, y0, x1, y1 = (int(v) for v in np.asarray(roi).ravel()[:4])
        height, width = y1 - y0, x1 - x0
        if height <= 0 or width <= 0:
            raise InputError(f"expected a non-empty region for `roi`, got {roi!r}")
        if mask.shape != (height, width):
            if mask.shape[0] >= y1 and mask.shape[1] >= x1 and x0 >= 0 and y0 >= 0:
                mask = mask[y0:y1, x0:x1]
            else:
                raise ShapeError(
                    f"expected shape {(height, width)} (the ROI's) for `mask`, got {mask.shape}"
                )
    mask = mask.astype(bool)
    result = np.zeros((height, width), bool)
    use = visible.astype(bool) & np.all(np.isfinite(pixels), axis=1)
    if not use.any() or not mask.any():
        return result
    # Seeds on a canvas a little larger than the ROI, so that vertices just outside still count.
    pad = 8
    ij = np.rint(pixels[use]).astype(np.int64) - (x0 - pad, y0 - pad)
    flags = occluded.astype(bool)[use]
    canvas = np.full((height + 2 * pad, width + 2 * pad), -1, np.int8)
    inside = (
        (ij[:, 0] >= 0)
        & (ij[:, 1] >= 0)
        & (ij[:, 0] < canvas.shape[1])
        & (ij[:, 1] < canvas.shape[0])
    )
    if not inside.any():
        return result
    ij, flags = ij[inside], flags[inside]
    canvas[ij[~flags, 1], ij[~flags, 0]] = 0
    canvas[ij[flags, 1], ij[flags, 0]] = 1
    if not flags.any():
        return result
    want_distance = max_distance_px is not None
    transformed = distance_transform_edt(
        canvas < 0, return_distances=want_distance, return_indices=True
    )
    if want_distance:
        distance, indices = transformed
    else:
        distance, indices = None, transformed
    nearest = canvas[indices[0], indices[1]][pad : pad + height, pad : pad + width]
    result = (nearest == 1) & mask
    if want_distance:
        result &= distance[pad : pad + height, pad : pad + width] <= max_distance_px
    return result
