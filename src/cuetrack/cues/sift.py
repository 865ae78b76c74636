"""SIFT matches between successive frames, moved onto model vertices (Section III-D, Fig. 3).

Pipeline of :func:`match_sift` (frame ``t`` → ``t+1``, one camera):

1. SIFT keypoints and descriptors (OpenCV) of frame ``t`` only inside the unoccluded object
   region, computed on a crop around it; keypoints of frame ``t+1`` inside the same region
   enlarged by the expected motion. Not in the paper, for speed: the object's masked patch is
   first located in frame ``t+1`` by a coarse normalised cross-correlation
   (:func:`predict_translation`), and SIFT runs on frame ``t+1`` only around the shifted
   region (the background keypoints of the rest of the search region, whose descriptors make
   most of the cost, cannot give true matches); too few matches there repeat the search on
   the whole region.
2. Nearest-neighbour distance-ratio matching, ratio 0.6 (paper).
3. Conflicting matches deleted: when several keypoints of ``t`` match the same keypoint of
   ``t+1``, all of them are dropped.
4. Static-background rejection: when the mean displacement is above a threshold, matches that
   did not move are dropped.
5. Gross outliers: matches whose displacement exceeds the mean displacement by a multiple are
   dropped (the paper's reference [15]).
6. Geometric check. The paper estimates a preliminary pose from the 2D-3D correspondences and
   drops matches that do not reproject; :func:`filter_by_reprojection` is that hook (the tracker
   passes the predicted positions). Without a pose, a RANSAC homography (default), affine map
   or fundamental matrix between the two frames plays that role, so the cue works standalone.

:func:`sift_correspondences` then gives every match ``p → p'`` to the closest projected visible
vertex ``q`` and returns the 2D-3D correspondence ``(q + p' − p, X_q)`` (Fig. 3).
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy.spatial import cKDTree

from cuetrack.correspondences import Correspondences
from cuetrack.cues.occlusion import to_grey
from cuetrack.errors import ConfigError, InputError, ShapeError, check_array

GEOMETRIC_MODELS = ("homography", "affine", "fundamental", "none")
MOTION_PRIORS = ("template", "none")
SEARCH_SHAPES = ("silhouette", "box")
_MIN_MATCHES = {"homography": 6, "affine": 5, "fundamental": 10, "none": 0}


@dataclass(frozen=True, kw_only=True)
class SiftConfig:
    """Parameters of the SIFT cue (Section III-D).

    Parameters
    ----------
    ratio : float
        Nearest-neighbour distance-ratio threshold; a match is kept when
        ``d_1 < ratio * d_2``. Paper: 0.6.
    max_displacement_factor : float
        A match is dropped when its displacement exceeds ``max_displacement_factor`` times the
        mean displacement ("exceeds the average by a multiple", the paper gives no value).
        Default 2.0: for a pure rotation of a disc the largest true displacement is 1.5 times
        the mean, so 2.0 keeps every true match of a rigid in-plane motion.
    min_displacement_limit_px : float
        Lower bound of that limit, so that nearly static objects keep their sub-pixel jitter.
    static_threshold_px : float
        When the mean displacement is above this value, static matches are dropped (paper:
        "a threshold", no value given). Default 3 px.
    static_tolerance_px : float
        Matches moving less than this count as static. Default 0.75 px.
    geometric_model : {"homography", "affine", "fundamental", "none"}
        Pose-free geometric check run inside :func:`match_sift`. ``"homography"`` (default)
        suits rigid objects that are small or far compared with their depth extent;
        ``"fundamental"`` is exact for any rigid object but only checks the epipolar line;
        articulated objects should use ``"none"`` here and the pose-based check of
        :func:`filter_by_reprojection` instead.
    reprojection_threshold_px : float
        Largest residual of the geometric or reprojection check. Default 3 px.
    max_vertex_distance_px : float
        A match is transferred to the closest projected visible vertex only when that vertex
        is at most this far from the keypoint (Fig. 3). Default 5 px.
    max_keypoints : int
        Strongest keypoints kept in frame ``t`` (``0``: all); frame ``t+1`` keeps twice as many.
    roi_margin_px : int
        Expected inter-frame motion: the search region in frame ``t+1`` is the object's region in
        frame ``t`` (the bounding box of its unoccluded mask) enlarged by this many pixels on each
        side. Default 40.
    motion_prior : {"none", "template"}
        ``"none"`` (default): SIFT runs on the whole search region of frame ``t+1``.
        ``"template"`` (faster): before SIFT runs on frame ``t+1``, the object's masked image
        patch of frame ``t`` is located in frame ``t+1`` by normalised cross-correlation at
        ``1 / prior_downsample`` resolution inside the search region; SIFT then runs only on
        the object's region shifted by that translation and enlarged by the residual margin
        (see ``prior_margin_px``), instead of the whole search region. Most of the cost of
        SIFT in frame ``t+1`` is in background keypoints of that region (their descriptors),
        which cannot match. The matches are the same or nearly (``benchmarks/bench_sift.py``:
        same match counts and inlier ratios, 40 % of the keypoints of frame ``t+1``); with
        fewer distractors in frame ``t+1`` a few more borderline matches pass the ratio test.
    prior_downsample : int
        Resolution divisor of the template search. Default 4.
    prior_margin_px, prior_margin_fraction : float
        Residual margin around the shifted region: ``prior_margin_px`` plus
        ``prior_margin_fraction`` times the object's larger side (rotation and scaling move the
        object's extremities away from the mean translation). Defaults 8 px and 0.08 (24 px for
        a 200 px object).
    prior_min_score : float
        Normalised cross-correlation below which the translation is not trusted (whole search
        region). Default 0.5.
    prior_min_matches : int
        When the shifted region gives fewer final matches than this, frame ``t+1`` is searched
        again in the whole search region (a wrong translation costs one more SIFT call, not
        the matches). Default 8; 0 never searches again.
    context_margin_px : int
        Extra image border around each region given to SIFT, so that keypoints near the region's
        edge get full descriptor support. Default 8.
    contrast_threshold, edge_threshold, sigma : float
        OpenCV SIFT detector parameters (Lowe's defaults 0.04, 10, 1.6).
    contrast_reference_std, min_contrast_factor : float
        Lowe's contrast threshold is absolute, so a dull object (a dark bottle) loses its
        keypoints to it. An object whose grey values spread (standard deviation over its
        silhouette in frame ``t``) less than ``contrast_reference_std`` is detected at
        ``contrast_threshold`` times spread / ``contrast_reference_std``, at least
        ``min_contrast_factor`` times it (:func:`object_contrast_threshold`); both frames of a
        pair at frame ``t``'s threshold (cached features of frame ``t`` at the pair before's).
        Defaults 25 grey levels and 0.25; 0 keeps the absolute threshold. The Fuze bottle of the
        RBOT-style held-out objects spreads 15 grey levels, the other seven objects 37-60: at
        S = 4 (regular variant, one step from the true pose) it lost every match in steps 24-36
        and 2 of 24 steps failed (mean error 3.35 deg); with this rule (0.024 there) still 2,
        1.52 deg (absolute thresholds 0.02 / 0.01: 1 / 0 failed, 0.85 / 0.54 deg; this rule at
        reference 50, 0.012 there: 0 failed, 0.58 deg). RBOT-style set, failed frames over S =
        1-4: held-out objects 170 -> 154 (only the bottle changes: 94.5 / 92.4 / 85.6 / 71.9 ->
        95.9 / 93.4 / 87.1 / 78.2 % at S = 1-4), development objects 63 -> 64; at half size 295
        -> 272 and 119 -> 121. Reference 50 (Lowe's threshold for a typical natural image's
        spread) measured 156 / 64 at full size and 260 / 116 at half size, but lowers the
        threshold on most of the paper suite's objects (spread 30-45), where it was mixed (quick
        paper suite: waving-2cam 1.07 -> 1.18 deg, occluders 0.95 -> 0.88 deg); at 25 only the
        occluders' run without occlusion detection changes there. On M3T's real shampoo bottle
        (spread about 20) all cues move it 0.28 deg / 2.4 mm -> 1.18 deg / 5.8 mm over frames
        200 -> 201 (no reference pose); the static scene of those frames keeps it within 7.7 mm
        of the start (6.4 before).
    num_octave_layers : int
        OpenCV SIFT layers per octave (3).
    ransac_max_iter : int
        RANSAC iterations of the pose-free geometric check.
    upsample : bool
        True (default, Lowe's and OpenCV's SIFT): the first octave is the image doubled in
        size. False: the first octave is the image's own resolution (the detector gets the
        half-size crop, keypoints are mapped back), about 3x faster, with a third of the
        keypoints. Measured on the RBOT-style set (100 frames, all cues, no octave limit):
        success at S = 1 / 2 / 3 / 4 97.5 / 96.1 / 93.7 / 86.5 % with True, 97.1 / 95.5 /
        92.2 / 84.9 % with False; the SIFT stage takes 10-14 instead of 23-32 ms per camera on
        teabox-fast and stereo-noise at 640x480.
    max_octave_pixels : int
        Largest number of pixels of SIFT's first octave (the doubled crop with ``upsample``):
        a larger region is shrunk to fit before detection (keypoints mapped back), which bounds
        the cost of SIFT for objects that fill much of the image. In :func:`match_sift` both
        frames get the factor of frame ``t+1``'s search region: descriptors of two scales match
        less reliably (``benchmarks/bench_sift.py``: one pair of 18 gave 14 consistent wrong
        matches when only frame ``t+1`` was shrunk). ``0``: no limit. Default 200 000 (a
        224 x 224 px region keeps the full doubled octave). Measured on the RBOT-style set
        (4 objects x 4 variants, 100 frames, all cues), success at S = 1 / 2 / 3 / 4:
        97.1 / 95.3 / 94.1 / 86.5 % with this default and the silhouette-shaped search,
        97.5 / 96.1 / 93.7 / 86.5 % with neither; teabox-fast at 640x480 (search regions of
        about 250 x 220 px): 19.6 instead of 24.1 ms per SIFT call, 67 instead of 72 matches.
    search_shape : {"silhouette", "box"}
        Where keypoints of frame ``t+1`` are looked for inside its search region:
        ``"silhouette"`` (default) only within the search margin of the object's unoccluded
        silhouette in frame ``t`` (moved by the motion prior), where the object can be;
        ``"box"`` the whole rectangle. The pyramid is built on the rectangle either way; the
        shape saves the descriptors of background keypoints that cannot match.
    cache_min_coverage : float
        Features of frame ``t`` come from the cache (the previous call's frame ``t+1``) when
        its search covered at least this fraction of the object's region in frame ``t``; the
        uncovered strip then has no keypoints. Below it, frame ``t`` is searched afresh.
        Default 0.95.
    """

    ratio: float = 0.6
    max_displacement_factor: float = 2.0
    min_displacement_limit_px: float = 3.0
    static_threshold_px: float = 3.0
    static_tolerance_px: float = 0.75
    geometric_model: str = "homography"
    reprojection_threshold_px: float = 3.0
    max_vertex_distance_px: float = 5.0
    max_keypoints: int = 1000
    roi_margin_px: int = 40
    context_margin_px: int = 8
    contrast_threshold: float = 0.04
    contrast_reference_std: float = 25.0
    min_contrast_factor: float = 0.25
    edge_threshold: float = 10.0
    sigma: float = 1.6
    num_octave_layers: int = 3
    ransac_max_iter: int = 2000
    upsample: bool = True
    max_octave_pixels: int = 200_000
    motion_prior: str = "none"
    prior_downsample: int = 4
    prior_margin_px: float = 8.0
    prior_margin_fraction: float = 0.08
    prior_min_score: float = 0.5
    prior_min_matches: int = 8
    search_shape: str = "silhouette"
    cache_min_coverage: float = 0.95

    def __post_init__(self):
        if not 0.0 < self.ratio <= 1.0:
            raise ConfigError(f"expected 0 < ratio <= 1 for `ratio`, got {self.ratio}")
        if self.max_displacement_factor <= 1.0:
            raise ConfigError(
                "expected a value > 1 for `max_displacement_factor`, "
                f"got {self.max_displacement_factor}"
            )
        for name in (
            "min_displacement_limit_px",
            "static_threshold_px",
            "static_tolerance_px",
            "max_vertex_distance_px",
        ):
            if getattr(self, name) < 0:
                raise ConfigError(
                    f"expected a non-negative value for `{name}`, got {getattr(self, name)}"
                )
        if self.reprojection_threshold_px <= 0:
            raise ConfigError(
                "expected a positive value for `reprojection_threshold_px`, "
                f"got {self.reprojection_threshold_px}"
            )
        if self.geometric_model not in GEOMETRIC_MODELS:
            raise ConfigError(
                f"expected one of {GEOMETRIC_MODELS} for `geometric_model`, got {self.geometric_model!r}"
            )
        for name in ("max_keypoints", "roi_margin_px", "context_margin_px", "max_octave_pixels"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 0:
                raise ConfigError(f"expected a non-negative integer for `{name}`, got {value!r}")
        if self.num_octave_layers < 1 or self.sigma <= 0 or self.contrast_threshold < 0:
            raise ConfigError(
                "expected num_octave_layers >= 1, sigma > 0, contrast_threshold >= 0 for the SIFT "
                f"detector, got {self.num_octave_layers}, {self.sigma}, {self.contrast_threshold}"
            )
        if self.ransac_max_iter < 1:
            raise ConfigError(
                f"expected a positive value for `ransac_max_iter`, got {self.ransac_max_iter}"
            )
        reference = self.contrast_reference_std
        if not (isinstance(reference, (int, float)) and math.isfinite(reference)) or reference < 0:
            raise ConfigError(
                f"expected a finite value >= 0 for `contrast_reference_std`, got {reference!r}"
            )
        factor = self.min_contrast_factor
        if not (isinstance(factor, (int, float)) and 0 < factor <= 1):
            raise ConfigError(
                f"expected a value in (0, 1] for `min_contrast_factor`, got {factor!r}"
            )
        if self.search_shape not in SEARCH_SHAPES:
            raise ConfigError(
                f"expected one of {SEARCH_SHAPES} for `search_shape`, got {self.search_shape!r}"
            )
        if not 0.0 <= self.cache_min_coverage <= 1.0:
            raise ConfigError(
                f"expected a value in [0, 1] for `cache_min_coverage`, got {self.cache_min_coverage}"
            )
        if self.motion_prior not in MOTION_PRIORS:
            raise ConfigError(
                f"expected one of {MOTION_PRIORS} for `motion_prior`, got {self.motion_prior!r}"
            )
        if not isinstance(self.prior_downsample, (int, np.integer)) or self.prior_downsample < 1:
            raise ConfigError(
                f"expected an integer >= 1 for `prior_downsample`, got {self.prior_downsample!r}"
            )
        for name in ("prior_margin_px", "prior_margin_fraction", "prior_min_matches"):
            if getattr(self, name) < 0:
                raise ConfigError(
                    f"expected a non-negative value for `{name}`, got {getattr(self, name)}"
                )
        if not -1.0 <= self.prior_min_score <= 1.0:
            raise ConfigError(
                f"expected a value in [-1, 1] for `prior_min_score`, got {self.prior_min_score}"
            )


@dataclass(frozen=True)
class SiftFeatures:
    """SIFT keypoints of one frame.

    Attributes
    ----------
    points : (N, 2) float
        Keypoint positions ``(x, y)`` in full-image pixels.
    descriptors : (N, 128) float32
    responses : (N,) float
        Detector responses (used to keep the strongest keypoints).
    roi : tuple of int
        ``(x0, y0, x1, y1)`` (exclusive end): region searched for keypoints.
    coverage : (y1 - y0, x1 - x0) bool, optional
        Where inside ``roi`` keypoints were searched; None: all of ``roi``.
    """

    points: np.ndarray
    descriptors: np.ndarray
    responses: np.ndarray
    roi: tuple
    coverage: np.ndarray | None = None

    def __len__(self) -> int:
        return self.points.shape[0]

    def subset(self, index) -> SiftFeatures:
        return replace(
            self,
            points=self.points[index],
            descriptors=self.descriptors[index],
            responses=self.responses[index],
        )


class SiftFeatureCache:
    """Keypoints of frame ``t+1`` kept for reuse as frame ``t`` of the next pair.

    Keys are any hashable, e.g. ``(frame_index, camera_index)``. Holds at most
    ``max_entries`` entries (oldest dropped first).
    """

    def __init__(self, max_entries: int = 8):
        if max_entries < 1:
            raise ConfigError(f"expected a positive value for `max_entries`, got {max_entries}")
        self.max_entries = int(max_entries)
        self._entries: OrderedDict = OrderedDict()

    def get(self, key: Hashable) -> SiftFeatures | None:
        return self._entries.get(key)

    def put(self, key: Hashable, features: SiftFeatures) -> None:
        self._entries[key] = features
        self._entries.move_to_end(key)
        while len(self._entries) > self.max_entries:
            self._entries.popitem(last=False)

    def clear(self) -> None:
        self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, key) -> bool:
        return key in self._entries


@dataclass(frozen=True)
class SiftMatches:
    """Matched keypoints between frames ``t`` and ``t+1``.

    Attributes
    ----------
    points_t : (M, 2) float
        Keypoint positions ``p`` in frame ``t`` (full-image pixels).
    points_t1 : (M, 2) float
        Matched positions ``p'`` in frame ``t+1``.
    distance_ratios : (M,) float
        ``d_1 / d_2`` of the ratio test.
    stats : dict
        Match counts after each filter (``keypoints_t``, ``keypoints_t1``, ``ratio``,
        ``unique``, ``static``, ``displacement``, ``geometric``, ``reprojection``), timings
        in milliseconds (``time_*_ms``; ``time_detect_t1_ms`` includes ``time_prior_ms``,
        ``time_match_ms`` a repeated search), ``cache_hit``, ``region_t1`` (the region of
        frame ``t+1`` searched) and, for the motion prior, ``prior_used``, ``prior_score``,
        ``prior_shift_px`` and ``prior_retry``.
    """

    points_t: np.ndarray
    points_t1: np.ndarray
    distance_ratios: np.ndarray
    stats: dict = field(default_factory=dict)

    def __post_init__(self):
        points_t = check_array(self.points_t, (None, 2), "points_t")
        n = points_t.shape[0]
        object.__setattr__(self, "points_t", points_t)
        object.__setattr__(self, "points_t1", check_array(self.points_t1, (n, 2), "points_t1"))
        object.__setattr__(
            self, "distance_ratios", check_array(self.distance_ratios, (n,), "distance_ratios")
        )

    def __len__(self) -> int:
        return self.points_t.shape[0]

    @property
    def displacements(self) -> np.ndarray:
        """(M, 2) float: ``p' − p``."""
        return self.points_t1 - self.points_t

    def subset(self, index, stage: str | None = None) -> SiftMatches:
        """A copy keeping the selected rows; ``stage`` records the new count in ``stats``."""
        stats = dict(self.stats)
        result = SiftMatches(
            self.points_t[index], self.points_t1[index], self.distance_ratios[index], stats
        )
        if stage is not None:
            stats[stage] = len(result)
        return result

    @staticmethod
    def empty(stats: dict | None = None) -> SiftMatches:
        return SiftMatches(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), dict(stats or {}))


# --------------------------------------------------------------------------------------------
# Regions of interest


def _check_roi(roi, width: int, height: int, name: str) -> tuple:
    values = np.asarray(roi).ravel()
    if values.shape != (4,):
        raise ShapeError(f"expected (x0, y0, x1, y1) for `{name}`, got {roi!r}")
    x0, y0, x1, y1 = (round(float(v)) for v in values)
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, width), min(y1, height)
    if x1 <= x0 or y1 <= y0:
        raise InputError(
            f"expected a non-empty region inside the {width}x{height} image for `{name}`, got {roi!r}"
        )
    return x0, y0, x1, y1


def _grow_roi(roi: tuple, margin: int, width: int, height: int) -> tuple:
    x0, y0, x1, y1 = roi
    return (
        max(x0 - margin, 0),
        max(y0 - margin, 0),
        min(x1 + margin, width),
        min(y1 + margin, height),
    )


def mask_bounding_box(mask: np.ndarray) -> tuple | None:
    """Bounding box ``(x0, y0, x1, y1)`` (exclusive end) of a boolean mask, ``None`` if empty."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1


def _full_mask_region(mask, roi, height, width, name) -> tuple[np.ndarray, tuple]:
    """Mask restricted to its region: returns (region mask (h, w) bool, roi)."""
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ShapeError(f"expected a 2D mask for `{name}`, got shape {mask.shape}")
    mask = mask.astype(bool, copy=False)
    if mask.shape == (height, width):
        if roi is None:
            roi = mask_bounding_box(mask)
            if roi is None:
                return np.zeros((0, 0), bool), None
        else:
            roi = _check_roi(roi, width, height, "roi_t")
        x0, y0, x1, y1 = roi
        return mask[y0:y1, x0:x1], roi
    if roi is None:
        raise ShapeError(
            f"expected shape {(height, width)} for `{name}` (or the ROI's shape with `roi_t`), "
            f"got {mask.shape}"
        )
    values = np.asarray(roi).ravel()
    x0, y0, x1, y1 = (round(float(v)) for v in values)
    if mask.shape != (y1 - y0, x1 - x0):
        raise ShapeError(
            f"expected shape {(y1 - y0, x1 - x0)} (the ROI's) for `{name}`, got {mask.shape}"
        )
    clipped = _check_roi(roi, width, height, "roi_t")
    cx0, cy0, cx1, cy1 = clipped
    return mask[cy0 - y0 : cy1 - y0, cx0 - x0 : cx1 - x0], clipped


# --------------------------------------------------------------------------------------------
# Detection and matching


def _as_uint8(image, name: str) -> np.ndarray:
    grey = to_grey(image, name)
    if grey.dtype == np.uint8:
        return grey
    return np.clip(np.rint(grey), 0, 255).astype(np.uint8)


def _detector(config: SiftConfig, contrast_threshold: float | None = None):
    return cv2.SIFT_create(
        nfeatures=0,
        nOctaveLayers=int(config.num_octave_layers),
        contrastThreshold=float(
            config.contrast_threshold if contrast_threshold is None else contrast_threshold
        ),
        edgeThreshold=float(config.edge_threshold),
        sigma=float(config.sigma),
    )


def object_contrast_threshold(
    image_grey: np.ndarray, roi: tuple, region_mask, config: SiftConfig
) -> float:
    """The detector's contrast threshold for an object: ``config.contrast_threshold`` scaled by
    the standard deviation of the object's grey values (``roi``, ``region_mask`` as for
    :func:`detect_sift`) over ``config.contrast_reference_std``, the factor clipped to
    [``min_contrast_factor``, 1] (``SiftConfig``)."""
    if config.contrast_reference_std <= 0:
        return float(config.contrast_threshold)
    x0, y0, x1, y1 = roi
    values = np.asarray(image_grey[y0:y1, x0:x1])
    if region_mask is not None:
        values = values[np.asarray(region_mask, bool)]
    if values.size < 16:
        return float(config.contrast_threshold)
    factor = float(np.std(values, dtype=np.float64)) / float(config.contrast_reference_std)
    factor = min(1.0, max(float(config.min_contrast_factor), factor))
    return float(config.contrast_threshold) * factor


def _octave_factor(config: SiftConfig, crop_pixels: int) -> float:
    """Factor by which a crop of ``crop_pixels`` pixels is shrunk before OpenCV's SIFT."""
    factor = 1.0 if config.upsample else 0.5
    if config.max_octave_pixels and crop_pixels > 0:
        factor = min(factor, math.sqrt(config.max_octave_pixels / (4.0 * crop_pixels)))
    return factor


def _crop_pixels(roi: tuple, config: SiftConfig, width: int, height: int) -> int:
    x0, y0, x1, y1 = _grow_roi(roi, config.context_margin_px, width, height)
    return (x1 - x0) * (y1 - y0)


def detect_sift(
    image_grey: np.ndarray,
    roi: tuple,
    config: SiftConfig,
    region_mask: np.ndarray | None = None,
    max_keypoints: int = 0,
    detector=None,
    octave_pixels: int | None = None,
) -> SiftFeatures:
    """SIFT keypoints and descriptors inside ``roi`` (and ``region_mask``) of a grey image.

    Parameters
    ----------
    image_grey : (H, W) uint8
    roi : (x0, y0, x1, y1)
        Exclusive end, inside the image. SIFT sees the ROI enlarged by
        ``config.context_margin_px``; keypoints outside ``roi`` are dropped.
    config : SiftConfig
    region_mask : (y1 - y0, x1 - x0) bool, optional
        Keypoints are kept only where it is true.
    max_keypoints : int
        Keep the strongest ones (``0``: all).
    detector : cv2.SIFT, optional
    octave_pixels : int, optional
        Size (pixels) of the crop whose first octave ``config.max_octave_pixels`` limits; default
        this crop's. Frames matched to each other should be detected at the same scale.

    Returns
    -------
    SiftFeatures
    """
    height, width = image_grey.shape
    x0, y0, x1, y1 = roi
    cx0, cy0, cx1, cy1 = _grow_roi(roi, config.context_margin_px, width, height)
    crop = np.ascontiguousarray(image_grey[cy0:cy1, cx0:cx1])
    detection_mask = np.zeros(crop.shape, np.uint8)
    if region_mask is None:
        detection_mask[y0 - cy0 : y1 - cy0, x0 - cx0 : x1 - cx0] = 255
    else:
        detection_mask[y0 - cy0 : y1 - cy0, x0 - cx0 : x1 - cx0] = (
            region_mask.astype(np.uint8) * 255
        )
    if detector is None:
        threshold = object_contrast_threshold(image_grey, roi, region_mask, config)
        detector = _detector(config, threshold)
    # OpenCV always doubles its input first: the crop shrunk by `factor` makes the first octave
    # 2 * factor times the image's resolution (0.5: the image's own, VLFeat's first_octave = 0).
    factor = _octave_factor(config, crop.size if octave_pixels is None else octave_pixels)
    scale = None
    if factor >= 1.0:
        keypoints, descriptors = detector.detectAndCompute(crop, detection_mask)
    else:
        size = (
            max(1, math.floor(crop.shape[1] * factor + 0.5)),
            max(1, math.floor(crop.shape[0] * factor + 0.5)),
        )
        small = cv2.resize(crop, size, interpolation=cv2.INTER_AREA)
        small_mask = cv2.resize(detection_mask, size, interpolation=cv2.INTER_NEAREST)
        keypoints, descriptors = detector.detectAndCompute(small, small_mask)
        scale = np.array([crop.shape[1] / size[0], crop.shape[0] / size[1]])
    coverage = None if region_mask is None else np.asarray(region_mask, bool)
    if not keypoints:
        return SiftFeatures(
            np.zeros((0, 2)), np.zeros((0, 128), np.float32), np.zeros(0), roi, coverage
        )
    points = cv2.KeyPoint_convert(keypoints).astype(np.float64)
    if scale is not None:  # pixel centres of the shrunk crop back to the crop's
        points = (points + 0.5) * scale - 0.5
    points += (cx0, cy0)
    responses = np.fromiter((k.response for k in keypoints), np.float64, len(keypoints))
    features = SiftFeatures(points, np.asarray(descriptors, np.float32), responses, roi, coverage)
    if max_keypoints and len(features) > max_keypoints:
        features = features.subset(np.sort(np.argsort(-responses, kind="stable")[:max_keypoints]))
    return features


def predict_translation(
    image_t: np.ndarray,
    image_t1: np.ndarray,
    box_t: tuple,
    box_mask: np.ndarray,
    search_roi: tuple,
    downsample: int = 4,
) -> tuple[np.ndarray | None, float]:
    """Translation of the object's masked patch from frame ``t`` to ``t+1``.

    Normalised cross-correlation (zero-mean, restricted to the mask) of the patch ``box_t`` of
    frame ``t`` against ``search_roi`` of frame ``t+1``, both reduced by ``downsample`` (area
    averaging); sub-pixel peak by a parabola through the neighbours of the best position.

    Parameters
    ----------
    image_t, image_t1 : (H, W) uint8
    box_t : (x0, y0, x1, y1)
        The object's bounding box in frame ``t`` (exclusive end).
    box_mask : (y1 - y0, x1 - x0) bool
        The object's pixels inside ``box_t``.
    search_roi : (x0, y0, x1, y1)
        Where the patch may be in frame ``t+1``; contains ``box_t``.
    downsample : int

    Returns
    -------
    shift : (2,) float or None
        ``(dx, dy)`` in full-image pixels; ``None`` when the patch or the search region is too
        small or the correlation is undefined.
    score : float
        The normalised cross-correlation at the peak (``nan`` without a peak).
    """
    factor = int(downsample)
    bx0, by0, bx1, by1 = box_t
    sx0, sy0, sx1, sy1 = search_roi
    tw, th = (bx1 - bx0) // factor, (by1 - by0) // factor
    sw, sh = (sx1 - sx0) // factor, (sy1 - sy0) // factor
    if min(tw, th) < 6 or sw <= tw or sh <= th:
        return None, float("nan")

    def reduce(image, x0, y0, width, height):
        patch = image[y0 : y0 + height * factor, x0 : x0 + width * factor]
        if factor == 1:
            return np.ascontiguousarray(patch, np.float32)
        return cv2.resize(patch.astype(np.float32), (width, height), interpolation=cv2.INTER_AREA)

    template = reduce(image_t, bx0, by0, tw, th)
    weights = reduce(box_mask.astype(np.float32) * 255.0, 0, 0, tw, th) > 127.0
    if weights.sum() < 16:
        return None, float("nan")
    search = reduce(image_t1, sx0, sy0, sw, sh)
    # Zero-mean normalised correlation over the mask only (mean and norm of the template taken
    # over the mask; the search window's mean is removed by the masked TM_CCOEFF_NORMED).
    score_map = cv2.matchTemplate(
        search, template, cv2.TM_CCOEFF_NORMED, mask=weights.astype(np.float32)
    )
    score_map = np.nan_to_num(score_map, nan=-1.0, posinf=-1.0, neginf=-1.0)
    row, col = np.unravel_index(int(np.argmax(score_map)), score_map.shape)
    best = float(score_map[row, col])

    def vertex(left, centre, right):
        denominator = left - 2.0 * centre + right
        return 0.5 * (left - right) / denominator if denominator < 0 else 0.0

    fine_x = col + (
        vertex(score_map[row, col - 1], best, score_map[row, col + 1])
        if 0 < col < score_map.shape[1] - 1
        else 0.0
    )
    fine_y = row + (
        vertex(score_map[row - 1, col], best, score_map[row + 1, col])
        if 0 < row < score_map.shape[0] - 1
        else 0.0
    )
    shift = np.array([sx0 + fine_x * factor - bx0, sy0 + fine_y * factor - by0], np.float64)
    return shift, best


def _restrict_features(
    features: SiftFeatures, roi: tuple, region_mask: np.ndarray, max_keypoints: int
) -> SiftFeatures:
    """Keypoints of cached features that fall inside ``roi`` where ``region_mask`` is true."""
    x0, y0, x1, y1 = roi
    ij = np.rint(features.points).astype(np.int64)
    inside = (ij[:, 0] >= x0) & (ij[:, 0] < x1) & (ij[:, 1] >= y0) & (ij[:, 1] < y1)
    keep = np.flatnonzero(inside)
    keep = keep[region_mask[ij[keep, 1] - y0, ij[keep, 0] - x0]]
    result = replace(features.subset(keep), roi=roi, coverage=region_mask)
    if max_keypoints and len(result) > max_keypoints:
        result = result.subset(
            np.sort(np.argsort(-result.responses, kind="stable")[:max_keypoints])
        )
    return result


def _covered(features: SiftFeatures, roi: tuple, region_mask: np.ndarray) -> np.ndarray:
    """The pixels of ``region_mask`` (inside ``roi``) that ``features`` searched for keypoints."""
    x0, y0, x1, y1 = roi
    fx0, fy0, fx1, fy1 = features.roi
    covered = np.zeros(region_mask.shape, bool)
    ix0, iy0, ix1, iy1 = max(x0, fx0), max(y0, fy0), min(x1, fx1), min(y1, fy1)
    if ix1 > ix0 and iy1 > iy0:
        if features.coverage is None:
            covered[iy0 - y0 : iy1 - y0, ix0 - x0 : ix1 - x0] = True
        else:
            covered[iy0 - y0 : iy1 - y0, ix0 - x0 : ix1 - x0] = features.coverage[
                iy0 - fy0 : iy1 - fy0, ix0 - fx0 : ix1 - fx0
            ]
    return covered & region_mask


def silhouette_search_mask(
    box: tuple, box_mask: np.ndarray, region: tuple, shift: tuple, margin: float
) -> np.ndarray:
    """Pixels of ``region`` within ``margin`` of the silhouette ``box_mask`` (inside ``box``)
    moved by ``shift``: where the object of frame ``t`` can be in frame ``t+1``."""
    x0, y0, x1, y1 = region
    height, width = y1 - y0, x1 - x0
    ox = math.floor(box[0] + shift[0] + 0.5) - x0
    oy = math.floor(box[1] + shift[1] + 0.5) - y0
    background = np.ones((height, width), np.uint8)
    mh, mw = box_mask.shape
    sx0, sy0 = max(0, -ox), max(0, -oy)
    sx1, sy1 = min(mw, width - ox), min(mh, height - oy)
    if sx1 > sx0 and sy1 > sy0:
        background[oy + sy0 : oy + sy1, ox + sx0 : ox + sx1][box_mask[sy0:sy1, sx0:sx1]] = 0
    if background.all():
        return np.ones((height, width), bool)
    distance = cv2.distanceTransform(background, cv2.DIST_L2, cv2.DIST_MASK_5)
    return distance <= margin


def ratio_test_matches(descriptors_t: np.ndarray, descriptors_t1: np.ndarray, ratio: float = 0.6):
    """Nearest-neighbour distance-ratio matching (Lowe), brute force in L2.

    Parameters
    ----------
    descriptors_t : (N, D) float
    descriptors_t1 : (K, D) float
    ratio : float
        Keep ``i`` when ``d_1 < ratio * d_2`` (paper: 0.6).

    Returns
    -------
    index_t : (M,) int
    index_t1 : (M,) int
        Nearest neighbour in ``descriptors_t1`` of each kept ``index_t``.
    distance_ratios : (M,) float
    """
    a = np.asarray(descriptors_t, np.float32)
    b = np.asarray(descriptors_t1, np.float32)
    if a.shape[0] == 0 or b.shape[0] < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    squared = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
    np.maximum(squared, 0.0, out=squared)
    rows = np.arange(a.shape[0])
    nearest = np.argmin(squared, axis=1)
    first = squared[rows, nearest].astype(np.float64)
    squared[rows, nearest] = np.inf
    second = squared[rows, np.argmin(squared, axis=1)].astype(np.float64)
    pair = np.sqrt(np.stack([first, second], 1))
    two = nearest[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = np.where(pair[:, 1] > 0, pair[:, 0] / pair[:, 1], 1.0)
    keep = np.flatnonzero(ratios < ratio)
    return keep.astype(np.int64), two[keep, 0].astype(np.int64), ratios[keep]


def conflict_free(index_t1: np.ndarray, num_targets: int) -> np.ndarray:
    """Boolean mask of matches whose target is matched by no other keypoint.

    Conflicting matches (several keypoints of frame ``t`` on one keypoint of ``t+1``) are all
    deleted (Section III-D).

    Parameters
    ----------
    index_t1 : (M,) int
        Target of each match.
    num_targets : int

    Returns
    -------
    (M,) bool
    """
    index_t1 = np.asarray(index_t1, np.int64)
    if index_t1.size == 0:
        return np.zeros(0, bool)
    counts = np.bincount(index_t1, minlength=num_targets)
    return counts[index_t1] == 1


def filter_by_motion(matches: SiftMatches, config: SiftConfig) -> SiftMatches:
    """Static-background and gross-displacement filters of Section III-D.

    Steps: when the mean displacement is above ``static_threshold_px``, matches moving less
    than ``static_tolerance_px`` are dropped; then matches whose displacement exceeds
    ``max_displacement_factor`` times the mean displacement of the remaining ones (at least
    ``min_displacement_limit_px``) are dropped.

    Notes
    -----
    The paper names the displacement filter first. The static one runs first here: a large
    static background pulls the mean down so far that the multiple-of-the-mean test would
    otherwise drop the true, moving matches.
    """
    stats = dict(matches.stats)
    if len(matches) == 0:
        stats.update(static=0, displacement=0)
        return SiftMatches.empty(stats)
    lengths = np.linalg.norm(matches.displacements, axis=1)
    keep = np.ones(len(matches), bool)
    mean_all = float(lengths.mean())
    stats["mean_displacement_px"] = mean_all
    if mean_all > config.static_threshold_px:
        keep &= lengths >= config.static_tolerance_px
    stats["static"] = int(keep.sum())
    if keep.any():
        limit = max(
            config.max_displacement_factor * float(lengths[keep].mean()),
            config.min_displacement_limit_px,
        )
        keep &= lengths <= limit
    stats["displacement"] = int(keep.sum())
    return replace(matches.subset(keep), stats=stats)


def geometric_residuals(
    matches: SiftMatches, model: str, threshold_px: float, max_iter: int = 2000
) -> np.ndarray | None:
    """Residuals (pixels) of a RANSAC-fitted two-view model, ``None`` when too few matches.

    ``"homography"``/``"affine"``: transfer error ``|H p − p'|``; ``"fundamental"``: Sampson
    distance to the epipolar geometry.
    """
    if model == "none":
        return np.zeros(len(matches))
    if len(matches) < _MIN_MATCHES[model]:
        return None
    src = matches.points_t.astype(np.float64)
    dst = matches.points_t1.astype(np.float64)
    if model == "homography":
        matrix, _ = cv2.findHomography(
            src, dst, cv2.RANSAC, threshold_px, maxIters=int(max_iter), confidence=0.999
        )
        if matrix is None:
            return None
        projected = cv2.perspectiveTransform(src[None], matrix)[0]
        return np.linalg.norm(projected - dst, axis=1)
    if model == "affine":
        matrix, _ = cv2.estimateAffine2D(
            src,
            dst,
            method=cv2.RANSAC,
            ransacReprojThreshold=threshold_px,
            maxIters=int(max_iter),
            confidence=0.999,
        )
        if matrix is None:
            return None
        return np.linalg.norm(src @ matrix[:, :2].T + matrix[:, 2] - dst, axis=1)
    matrix, _ = cv2.findFundamentalMat(src, dst, cv2.FM_RANSAC, threshold_px, 0.999, int(max_iter))
    if matrix is None or matrix.shape != (3, 3):
        return None
    ones = np.ones((len(src), 1))
    x0 = np.hstack([src, ones])
    x1 = np.hstack([dst, ones])
    fx0 = x0 @ matrix.T
    ftx1 = x1 @ matrix
    numerator = np.einsum("ij,ij->i", x1, fx0) ** 2
    denominator = fx0[:, 0] ** 2 + fx0[:, 1] ** 2 + ftx1[:, 0] ** 2 + ftx1[:, 1] ** 2
    return np.sqrt(numerator / np.maximum(denominator, 1e-12))


def filter_by_reprojection(
    matches: SiftMatches,
    predicted_points_t1: np.ndarray | Callable[[np.ndarray], np.ndarray] | None = None,
    *,
    threshold_px: float = 3.0,
    geometric_model: str = "homography",
    max_iter: int = 2000,
) -> SiftMatches:
    """Drop matches that disagree with a preliminary motion estimate (Section III-D).

    Parameters
    ----------
    matches : SiftMatches
    predicted_points_t1 : (M, 2) float, callable or None
        Where each ``points_t`` should be in frame ``t+1`` under a preliminary pose (the
        paper's check: solve a pose from the SIFT correspondences, project back). A callable
        gets ``points_t`` (M, 2) and returns (M, 2). ``None``: fit ``geometric_model`` by
        RANSAC between the two frames instead.
    threshold_px : float
        Largest residual kept, pixels.
    geometric_model : {"homography", "affine", "fundamental", "none"}
        Pose-free fallback (see :class:`SiftConfig`).

    Returns
    -------
    SiftMatches
        The inliers; ``stats["reprojection"]`` (pose-based) or ``stats["geometric"]``
        (pose-free) holds the count, ``stats["geometric_check"]`` what was done.
    """
    if threshold_px <= 0:
        raise ConfigError(f"expected a positive value for `threshold_px`, got {threshold_px}")
    stats = dict(matches.stats)
    if predicted_points_t1 is not None:
        predicted = (
            predicted_points_t1(matches.points_t)
            if callable(predicted_points_t1)
            else predicted_points_t1
        )
        predicted = check_array(predicted, (len(matches), 2), "predicted_points_t1")
        residuals = np.linalg.norm(matches.points_t1 - predicted, axis=1)
        keep = residuals <= threshold_px
        stats["geometric_check"] = "pose"
        stats["reprojection"] = int(keep.sum())
        return replace(matches.subset(keep), stats=stats)
    if geometric_model not in GEOMETRIC_MODELS:
        raise ConfigError(
            f"expected one of {GEOMETRIC_MODELS} for `geometric_model`, got {geometric_model!r}"
        )
    residuals = geometric_residuals(matches, geometric_model, threshold_px, max_iter)
    if residuals is None:
        stats["geometric_check"] = "skipped"
        stats["geometric"] = len(matches)
        return replace(matches, stats=stats)
    keep = residuals <= threshold_px
    stats["geometric_check"] = geometric_model
    stats["geometric"] = int(keep.sum())
    return replace(matches.subset(keep), stats=stats)


def match_sift(
    image_t: np.ndarray,
    image_t1: np.ndarray,
    mask_t: np.ndarray,
    roi_t: tuple | None = None,
    roi_t1: tuple | None = None,
    config: SiftConfig | None = None,
    *,
    occluded_t: np.ndarray | None = None,
    cache: SiftFeatureCache | None = None,
    key_t: Hashable | None = None,
    key_t1: Hashable | None = None,
) -> SiftMatches:
    """SIFT matches of the unoccluded object region from frame ``t`` to ``t+1`` (Section III-D).

    Parameters
    ----------
    image_t, image_t1 : (H, W) or (H, W, 3) array
        Grey values 0–255 (colour is converted to grey, RGB order).
    mask_t : (H, W) or (y1 - y0, x1 - x0) bool
        Object silhouette in frame ``t``, full image or the ROI ``roi_t``. Keypoints of frame
        ``t`` are taken only inside it.
    roi_t : (x0, y0, x1, y1), optional
        Region of the object in frame ``t`` (exclusive end); default the mask's bounding box.
    roi_t1 : (x0, y0, x1, y1), optional
        Search region in frame ``t+1``, used as given. Default: the bounding box of the
        unoccluded mask enlarged by ``config.roi_margin_px``, narrowed by the template
        translation of ``config.motion_prior``.
    config : SiftConfig, optional
    occluded_t : bool array, optional
        Occlusion map r of frame ``t`` (true = occluded), same geometry as ``mask_t``;
        occluded pixels are removed from the mask (Section III-C).
    cache : SiftFeatureCache, optional
        With ``key_t``/``key_t1``: features of frame ``t+1`` are stored under ``key_t1`` and
        reused when a later call passes the same key as ``key_t``.

    Returns
    -------
    SiftMatches
        After ratio test, conflict removal, static and displacement filters and the pose-free
        geometric check of ``config.geometric_model``.
    """
    config = config if config is not None else SiftConfig()
    start = time.perf_counter()
    grey_t = _as_uint8(image_t, "image_t")
    grey_t1 = _as_uint8(image_t1, "image_t1")
    if grey_t.shape != grey_t1.shape:
        raise ShapeError(
            f"expected `image_t1` of shape {grey_t.shape} like `image_t`, got {grey_t1.shape}"
        )
    height, width = grey_t.shape
    roi_input = roi_t
    region_mask, roi_t = _full_mask_region(mask_t, roi_t, height, width, "mask_t")
    if occluded_t is not None and roi_t is not None:
        occluded_region, _ = _full_mask_region(
            occluded_t, roi_input if roi_input is not None else roi_t, height, width, "occluded_t"
        )
        if occluded_region.shape != region_mask.shape:
            raise ShapeError(
                f"expected `occluded_t` with the geometry of `mask_t`, got {np.asarray(occluded_t).shape}"
            )
        region_mask = region_mask & ~occluded_region
    stats: dict = {}
    if roi_t is None or not region_mask.any():
        stats.update(
            keypoints_t=0, keypoints_t1=0, ratio=0, unique=0, static=0, displacement=0, geometric=0
        )
        stats["time_total_ms"] = (time.perf_counter() - start) * 1e3
        return SiftMatches.empty(stats)
    # The object's region: bounding box of its unoccluded mask, and the mask inside it.
    box = mask_bounding_box(region_mask)
    box_t = (roi_t[0] + box[0], roi_t[1] + box[1], roi_t[0] + box[2], roi_t[1] + box[3])
    box_mask = region_mask[box[1] : box[3], box[0] : box[2]]
    search_roi = (
        _check_roi(roi_t1, width, height, "roi_t1")
        if roi_t1 is not None
        else _grow_roi(box_t, config.roi_margin_px, width, height)
    )
    # both frames at the threshold of the object's contrast in frame t (features of frame t
    # served from the cache keep the threshold of the pair before)
    detector = _detector(config, object_contrast_threshold(grey_t, box_t, box_mask, config))

    # Frame t: unoccluded object region only (cached features of the previous pair if possible).
    tick = time.perf_counter()
    cached = cache.get(key_t) if (cache is not None and key_t is not None) else None
    covered = None
    if cached is not None:
        # The object's region of frame t may reach a little beyond the region searched when
        # frame t was frame t+1: a small uncovered strip costs its keypoints, not a new search.
        covered = _covered(cached, box_t, box_mask)
        if np.count_nonzero(covered) < config.cache_min_coverage * np.count_nonzero(box_mask):
            covered = None
    if covered is not None:
        features_t = _restrict_features(cached, box_t, covered, config.max_keypoints)
        stats["cache_hit"] = True
    else:
        # at the scale frame t+1's search region gets (``max_octave_pixels``): descriptors of
        # two scales match less reliably
        features_t = detect_sift(
            grey_t,
            box_t,
            config,
            box_mask,
            config.max_keypoints,
            detector,
            octave_pixels=_crop_pixels(search_roi, config, width, height),
        )
        stats["cache_hit"] = False
    stats["time_detect_t_ms"] = (time.perf_counter() - tick) * 1e3

    # Frame t+1: the object's region shifted by the template translation (when trusted) and
    # enlarged by the residual margin, else the whole search region.
    tick = time.perf_counter()
    region_t1 = search_roi
    shift_t1, margin_t1 = (0.0, 0.0), float(config.roi_margin_px)
    stats["prior_used"] = False
    if config.motion_prior == "template" and roi_t1 is None and len(features_t):
        shift, score = predict_translation(
            grey_t, grey_t1, box_t, box_mask, search_roi, config.prior_downsample
        )
        stats["prior_score"] = score
        if shift is not None and score >= config.prior_min_score:
            margin = config.prior_margin_px + config.prior_margin_fraction * max(
                box_t[2] - box_t[0], box_t[3] - box_t[1]
            )
            dx, dy = shift
            shifted = (
                math.floor(box_t[0] + dx - margin),
                math.floor(box_t[1] + dy - margin),
                math.ceil(box_t[2] + dx + margin),
                math.ceil(box_t[3] + dy + margin),
            )
            shifted = (
                max(shifted[0], 0),
                max(shifted[1], 0),
                min(shifted[2], width),
                min(shifted[3], height),
            )
            if shifted[2] > shifted[0] and shifted[3] > shifted[1]:
                region_t1 = shifted
                shift_t1, margin_t1 = (dx, dy), margin
                stats["prior_used"] = True
                stats["prior_shift_px"] = (float(dx), float(dy))
    stats["time_prior_ms"] = (time.perf_counter() - tick) * 1e3

    def search_mask(region, shift, margin):
        if config.search_shape == "box" or roi_t1 is not None:
            return None
        return silhouette_search_mask(box_t, box_mask, region, shift, margin)

    features_t1 = detect_sift(
        grey_t1,
        region_t1,
        config,
        search_mask(region_t1, shift_t1, margin_t1),
        2 * config.max_keypoints,
        detector,
        octave_pixels=_crop_pixels(search_roi, config, width, height),
    )
    stats["time_detect_t1_ms"] = (time.perf_counter() - tick) * 1e3
    stats["keypoints_t"] = len(features_t)
    stats["keypoints_t1"] = len(features_t1)
    stats["region_t1"] = region_t1

    stats["prior_retry"] = False
    tick = time.perf_counter()
    matches = _match_features(features_t, features_t1, stats, config)
    if stats["prior_used"] and len(matches) < config.prior_min_matches:
        # Too few matches in the shifted region (a wrong translation, or a weak texture): the
        # whole search region once more.
        features_t1 = detect_sift(
            grey_t1,
            search_roi,
            config,
            search_mask(search_roi, (0.0, 0.0), float(config.roi_margin_px)),
            2 * config.max_keypoints,
            detector,
        )
        stats["prior_retry"] = True
        stats["keypoints_t1"] = len(features_t1)
        stats["region_t1"] = search_roi
        matches = _match_features(features_t, features_t1, stats, config)
    if cache is not None and key_t1 is not None:
        cache.put(key_t1, features_t1)
    stats = dict(matches.stats)
    stats["time_match_ms"] = (time.perf_counter() - tick) * 1e3 - stats["time_filter_ms"]
    stats["time_total_ms"] = (time.perf_counter() - start) * 1e3
    return replace(matches, stats=stats)


def _match_features(
    features_t: SiftFeatures, features_t1: SiftFeatures, stats: dict, config: SiftConfig
) -> SiftMatches:
    """Ratio test, conflict removal, motion filters and the pose-free geometric check."""
    stats = dict(stats)
    index_t, index_t1, ratios = ratio_test_matches(
        features_t.descriptors, features_t1.descriptors, config.ratio
    )
    stats["ratio"] = int(index_t.size)
    matches = SiftMatches(features_t.points[index_t], features_t1.points[index_t1], ratios, stats)
    if len(matches) > 1:
        # Keypoints detected with several orientations give the same match more than once:
        # keep one per (p, p') pair, and identify targets by their position.
        rounded_t = np.rint(matches.points_t * 100).astype(np.int64)
        rounded_t1 = np.rint(matches.points_t1 * 100).astype(np.int64)
        _, first = np.unique(np.hstack([rounded_t, rounded_t1]), axis=0, return_index=True)
        first = np.sort(first)
        matches = matches.subset(first)
        _, target_ids = np.unique(rounded_t1[first], axis=0, return_inverse=True)
        target_ids = target_ids.ravel()
        # Conflicting matches (several keypoints on one target) are all deleted.
        matches = matches.subset(conflict_free(target_ids, int(target_ids.max()) + 1))
    stats["unique"] = len(matches)
    tick = time.perf_counter()
    matches = filter_by_motion(replace(matches, stats=stats), config)
    matches = filter_by_reprojection(
        matches,
        None,
        threshold_px=config.reprojection_threshold_px,
        geometric_model=config.geometric_model,
        max_iter=config.ransac_max_iter,
    )
    stats = dict(matches.stats)
    stats["time_filter_ms"] = (time.perf_counter() - tick) * 1e3
    return replace(matches, stats=stats)


# --------------------------------------------------------------------------------------------
# Transfer to model vertices (Fig. 3)


def sift_correspondences(
    matches: SiftMatches,
    vertices_pixels: np.ndarray,
    visible_vertices: np.ndarray,
    points_model: np.ndarray,
    segment_ids: np.ndarray | None = None,
    camera_index: int = 0,
    config: SiftConfig | None = None,
) -> Correspondences:
    """2D-3D correspondences from SIFT matches, Fig. 3: ``(q + p' − p, X_q)``.

    Each match ``p → p'`` is given to the closest projected visible vertex ``q`` of frame
    ``t``; matches farther than ``config.max_vertex_distance_px`` from every visible vertex are
    dropped.

    Parameters
    ----------
    matches : SiftMatches
    vertices_pixels : (V, 2) float
        Projections of the model vertices in frame ``t`` (pose of frame ``t``).
    visible_vertices : (V,) bool
        Visible (and unoccluded) vertices.
    points_model : (V, 3) float
        Rest-pose model coordinates of the vertices.
    segment_ids : (V,) int, optional
        Segment of each vertex (default 0).
    camera_index : int
    config : SiftConfig, optional

    Returns
    -------
    Correspondences
        Cue ``"sift"``, weight 1 each (fusion sets 0.002·n_C, Section V). ``info`` holds
        ``vertex_indices`` (N,), ``match_indices`` (N,) into ``matches`` and
        ``vertex_distances_px`` (N,).
    """
    config = config if config is not None else SiftConfig()
    vertices_pixels = check_array(vertices_pixels, (None, 2), "vertices_pixels", finite=False)
    num_vertices = vertices_pixels.shape[0]
    visible = np.asarray(visible_vertices)
    if visible.shape != (num_vertices,):
        raise ShapeError(
            f"expected shape ({num_vertices},) for `visible_vertices`, got {visible.shape}"
        )
    visible = visible.astype(bool) & np.all(np.isfinite(vertices_pixels), axis=1)
    points_model = check_array(points_model, (num_vertices, 3), "points_model")
    if segment_ids is None:
        segment_ids = np.zeros(num_vertices, np.int64)
    segment_ids = check_array(segment_ids, (num_vertices,), "segment_ids", dtype=np.int64)
    empty = Correspondences.empty(camera_index, "sift")
    candidates = np.flatnonzero(visible)
    if len(matches) == 0 or candidates.size == 0:
        return replace(
            empty,
            info={
                "vertex_indices": np.zeros(0, np.int64),
                "match_indices": np.zeros(0, np.int64),
                "vertex_distances_px": np.zeros(0),
            },
        )
    tree = cKDTree(vertices_pixels[candidates])
    distances, nearest = tree.query(
        matches.points_t, k=1, distance_upper_bound=config.max_vertex_distance_px
    )
    keep = np.flatnonzero(np.isfinite(distances))
    vertex_indices = candidates[nearest[keep]]
    # Fig. 3: the keypoint's 2D translation p' − p is given to the closest vertex q.
    pixels = vertices_pixels[vertex_indices] + matches.displacements[keep]
    return Correspondences(
        camera_index,
        pixels,
        points_model[vertex_indices],
        segment_ids[vertex_indices],
        np.ones(keep.size),
        "sift",
        info={
            "vertex_indices": vertex_indices,
            "match_indices": keep,
            "vertex_distances_px": distances[keep],
        },
    )


def reject_reprojection_outliers(
    correspondences: Correspondences, projected_pixels: np.ndarray, threshold_px: float = 3.0
) -> Correspondences:
    """Keep correspondences whose model point, projected at a preliminary pose, lands within
    ``threshold_px`` of the correspondence pixel (the paper's final SIFT outlier check).

    Parameters
    ----------
    correspondences : Correspondences
    projected_pixels : (N, 2) float
        ``π(X_q)`` at the preliminary pose, in the same camera.
    threshold_px : float
    """
    if threshold_px <= 0:
        raise ConfigError(f"expected a positive value for `threshold_px`, got {threshold_px}")
    projected = check_array(
        projected_pixels, (len(correspondences), 2), "projected_pixels", finite=False
    )
    residuals = np.linalg.norm(correspondences.pixels - projected, axis=1)
    return correspondences.subset(residuals <= threshold_px)


class SiftCue:
    """Thin holder of a :class:`SiftConfig` and a feature cache (Section III-D).

    ``cue.match(...)`` calls :func:`match_sift` with the cache; ``cue.correspondences(...)``
    calls :func:`sift_correspondences`.
    """

    def __init__(self, config: SiftConfig | None = None, cache: SiftFeatureCache | None = None):
        self.config = config if config is not None else SiftConfig()
        self.cache = cache if cache is not None else SiftFeatureCache()

    def match(
        self,
        image_t,
        image_t1,
        mask_t,
        roi_t=None,
        roi_t1=None,
        *,
        occluded_t=None,
        key_t=None,
        key_t1=None,
    ) -> SiftMatches:
        return match_sift(
            image_t,
            image_t1,
            mask_t,
            roi_t,
            roi_t1,
            self.config,
            occluded_t=occluded_t,
            cache=self.cache,
            key_t=key_t,
            key_t1=key_t1,
        )

    def correspondences(
        self,
        matches,
        vertices_pixels,
        visible_vertices,
        points_model,
        segment_ids=None,
        camera_index=0,
    ) -> Correspondences:
        return sift_correspondences(
            matches,
            vertices_pixels,
            visible_vertices,
            points_model,
            segment_ids,
            camera_index,
            self.config,
        )
