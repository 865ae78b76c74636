"""Region cue: level-set segmentation with the projected model as shape prior, Section IV.

Eq. (11): E(Φ, p1, p2, χ) = −∫ H(Φ) log p1 + (1 − H(Φ)) log p2 dx + ν ∫ |∇H(Φ)| dx
+ λ ∫ (Φ − Φ0(χ))² dx, with Φ a signed distance (> 0 inside the object), Φ0 the signed
distance of the projected model's silhouette and H a smoothed step.

- Eq. (12): p1, p2 are local Gaussian densities per feature channel (channels independent),
  estimated at every pixel with a Gaussian window ρ = 12 px restricted to each region
  (normalised convolution): :func:`estimate_densities`, :class:`RegionDensities`.
- Eq. (13): gradient descent Φ ← Φ + τ [H'(Φ)(log p1/p2 + ν div(∇Φ/|∇Φ|)) + 2λ(Φ0 − Φ)],
  Φ kept a signed distance by re-initialisation: :func:`evolve_level_set`. In a new frame a
  few iterations run with the previous frame's densities before they are re-estimated; the
  object's densities can be moved with its predicted motion first
  (:meth:`RegionDensities.with_inside_moved`, :meth:`RegionCue.new_frame`; not in the paper).
- The result is matched to the silhouette (Section IV-B, :mod:`cuetrack.cues.shape_match`),
  giving contour correspondences of weight 1 (Section V): :class:`RegionCue`.

Feature space (:func:`image_features`): colour (RGB as given, CIELAB, or grey), optionally from
an image smoothed in proportion to its estimated noise (``denoise_per_grey_level``,
:mod:`cuetrack.cues.noise_level`; not in the paper), plus, by default, three texture channels
from the structure tensor J = K_σ * (∇I ∇Iᵀ) of the grey image: sqrt(J11), sqrt(J22) and
sign(J12) sqrt(|J12|), so they are in grey values per pixel like the image gradient. The
variances weigh every channel by its discriminative power.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from cuetrack.correspondences import Correspondences
from cuetrack.cues.noise_level import noise_adaptive_sigma
from cuetrack.cues.shape_match import contour_correspondences
from cuetrack.errors import ConfigError, InputError, ShapeError, check_array
from cuetrack.render.tracking import signed_distance as _render_signed_distance

__all__ = [
    "RegionConfig",
    "RegionCue",
    "RegionDensities",
    "RegionRenderArrays",
    "denoise_sigma",
    "estimate_densities",
    "evolve_level_set",
    "heaviside",
    "image_features",
    "signed_distance",
]

_COLOR_SPACES = ("rgb", "lab", "grey")
_MATCHINGS = ("closest", "regularised")
_METHODS = ("level_set", "lines")


@dataclass(frozen=True, kw_only=True)
class RegionConfig:
    """Parameters of the region cue (Section IV).

    Parameters
    ----------
    window_sigma : float
        ρ, standard deviation of the Gaussian window of the local densities (Eq. 12), pixels;
        paper: 12.
    shape_weight : float
        λ, weight of the shape prior (Eq. 11); paper: 0.05.
    curvature_weight : float
        ν, weight of the contour length (Eq. 11); default 2 (chosen by experiment, see Notes).
    prior_relative_curvature : bool
        Replace the curvature κ(Φ) of Eq. (13) by κ(Φ) − κ(Φ0): the contour-length term then
        smooths the contour's departures from the shape prior instead of shortening the prior
        itself, which retracts thin parts (a forearm's tip) and rounds corners wherever the
        image is ambiguous. Not in the paper; default False (see TrackerConfig for where it is
        used).
    time_step : float
        τ of the gradient descent (Eq. 13); default 1.
    max_step : float
        Per-pixel bound on the change of Φ in one iteration, pixels (a CFL-like limit that
        keeps the fixed points of Eq. 13); default 1.
    num_iter : int
        Level-set iterations per refinement step with freshly estimated densities; default 10.
    num_iter_previous : int
        Iterations with the densities from the previous call (previous frame) before the
        densities are re-estimated (Section IV-A); default 5.
    heaviside_width : float
        ε of the smoothed step H(s) = 1/2 + arctan(s/ε)/π, pixels; default 1.
    reinit_interval : int
        Φ is re-initialised to a signed distance every this many iterations and at the end;
        default 5.
    color_space : {"rgb", "lab", "grey"}
        Colour channels: the image's three channels as given, CIELAB of an RGB image (L scaled
        to 0-255), or one grey channel. Grey images always give one grey channel. Default
        "rgb"; the tracker uses "lab" (see :class:`cuetrack.tracking.config.TrackerConfig`).
    texture : bool
        Add the three structure-tensor texture channels; default True.
    texture_sigma : float
        Integration scale of the structure tensor, pixels; default 1.5.
    variance_floor : float
        Lower bound of every local variance, (grey value)²; default 4.
    statistics_downsample : int
        The local statistics are computed on a grid this many times coarser (cell-averaged
        sums, window ρ/f) and interpolated bilinearly; 1 computes them at full resolution.
        Default 4: 8x faster than full resolution at the same segmentation (benchmark).
    density_prior_weight : float
        Weight (in units of the normalised window mass) of each region's global mean and
        variance mixed into its local estimates, so that far from a region its density tends
        to the region's global one instead of being undefined; default 0.001.
    initial_density_margin : float
        For a camera with no densities yet (no earlier frame and no known pose, as in a
        refinement from an unknown pose, Fig. 6), the first densities come from the render's
        silhouette, which is off by the pose error. Pixels closer than this many ρ
        (``window_sigma``) to its contour are left out of both regions' statistics (on the
        inside at most half the silhouette's depth, so thin parts keep their middle); 0 uses
        every pixel, as the paper does. Not in the paper. Default 0. Measured with
        ``benchmarks/bench_fig6.py`` (15 rounds): 2 brings the textured tea box within 1 % of
        its diameter up to θ = 5 instead of 2 (θ = 5: 21.9 -> 1.5 mm) but worsens the
        homogeneous puncher at small θ (θ = 1: 0.69 -> 1.39 mm, θ = 5: 0.56 -> 1.95 mm);
        1.5 helps the tea box less (θ = 5: 6.7 mm). The tracker learns every camera's densities
        at the given pose (``Tracker.start``), so there it only acts on a camera that first
        sees the object later.
    denoise_per_grey_level : float
        Gaussian pre-smoothing of the image before the features, of standard deviation this
        times the image's noise level (grey values, 0-255 scale;
        :func:`~cuetrack.cues.noise_level.estimate_noise_level` of the region the features
        are computed for), at most ``max_denoise_sigma`` pixels and skipped below 0.3 pixels
        (clean images are left exactly as they are). 0 switches it off, as in the paper;
        default 0 (the tracker's default is in :class:`~cuetrack.tracking.config.TrackerConfig`).
    max_denoise_sigma : float
        Upper bound of that smoothing, pixels; default 2.5.
    noise_level : float or None
        The images' noise level, grey values, where it is known; it then replaces the estimate
        (an image enlarged by interpolation hides its noise from the estimate). None, the
        default, measures it. Not in the paper.
    matching : {"closest", "regularised"}
        Contour matching of Section IV-B: closest point (Eq. 14) or regularised (Eq. 15);
        default "regularised" (better on every measured case, see Notes).
    max_match_distance : float
        Matches longer than this are dropped, pixels; default 20.
    min_part_width_px : float
        Contour pixels of parts of the projected silhouette narrower than this (fingers, thin
        handles: what a morphological opening with a disc of this diameter removes) give no
        correspondence. The level set's smoothed Heaviside and curvature term cannot follow such
        parts, so their matches point inward and shorten the part. 0 keeps every contour pixel
        (the paper). Not in the paper; see the tracker's Notes for measurements.
    matching_smoothness : float
        α of Eq. (15); paper (Fig. 4): 10.
    matching_epsilon : float
        ε of Ψ in Eq. (15); paper: 0.001.
    matching_levels, matching_finest_level, matching_warps, matching_sor_iter : int
        Numerics of the regularised matching, see
        :func:`~cuetrack.cues.shape_match.regularised_displacement_field`; defaults 8, 2
        (quarter resolution), 2, 10.
    method : {"level_set", "lines"}
        How the image's contour is found. ``"level_set"`` (default): the paper's segmentation
        (Eqs. 11, 13) and shape matching (``matching``). ``"lines"`` (not in the paper): the
        same densities (Eq. 12) read along short lines normal to the projected silhouette
        (:mod:`cuetrack.cues.contour_lines`), with the previous frame's densities throughout a
        frame; no level set, signed distance or displacement field. Measured (the tracker's
        Notes): better on the RBOT-style protocol (all cues, success at S = 4 89.8 -> 90.6 %,
        refinement 71 -> 50 ms per frame) and region only on stereo-noise (1.51 -> 0.29 deg),
        worse under heavy noise (Table I at sigma = 60: 0.72 -> 1.95 deg) and on the occluders
        preset.
    lines_count : int
        With ``method="lines"``: about this many lines, evenly along the silhouette's contour
        pixels; 0 starts one at every contour pixel. Default 0.
    lines_half_length_px : float
        With ``method="lines"``: each line reaches this many pixels inside and outside the
        silhouette (less where it would cross the silhouette): the largest contour motion one
        round can see. Default 16.
    lines_density_margin_px : float
        With ``method="lines"``: the densities learnt at the end of a frame from the render's
        silhouette leave out the pixels within this many pixels of its contour (inside at most
        half the silhouette's depth). A pose a little off puts a strip of object pixels into
        the background's statistics (or the reverse), which pulls the next frame's contour the
        same way: on the teapot turntable with 50 % uniform noise (all cues) the object then
        moved away frame after frame, 4 -> 27 mm off by frame 8, lost at frame 5; with 3 px
        it tracks to frame 83 (2.58 deg mean; the level set: 2.72 deg, to the end), and the
        demo and stereo-noise do not change. Default 3; 0 uses every pixel.

    Notes
    -----
    The evolution starts at Φ0 in each call. With the per-pixel step bound the contour moves
    at most about `max_step` pixels per iteration, so a call follows the image by up to
    roughly `num_iter` pixels; the alternation with pose updates does the rest. Where the
    image does not separate the regions (log p1/p2 ≈ 0) the contour stays at Φ0 and the
    correspondences have zero length (Section V).

    ν: the available text of the paper garbles its value (it reads like "0.001/ε²"). On
    synthetic textured objects with image noise σ = 20-60 (``benchmarks/bench_region.py``)
    the overlap with the true silhouette is flat for ν in [0.5, 2], best at 2, and drops for
    ν ≥ 4 (the curvature of a pixelated contour then erodes corners); drift on featureless
    images is the same for all ν ≤ 4. In tracking (RBOT-style set, the tracker's defaults,
    failed frames over S = 1-4, 63 with ν = 2 and λ = 0.05): ν = 1, 67; λ = 0.1, 76; λ =
    0.025, 69 (held-out objects 186 -> 193).

    Matching: with a model 8 px and 4° off, a 2D region-only tracker reaches 0.4 px / 0.4°
    with the regularised matching against 1.3 px / 3.1° with closest point (σ = 20), and a
    3D refinement of a box in one camera 1.4 mm / 3.1° against 5.9 mm / 8.0°: closest point
    sees only the normal component of the displacement, so rotations converge slowly.
    """

    window_sigma: float = 12.0
    shape_weight: float = 0.05
    curvature_weight: float = 2.0
    prior_relative_curvature: bool = False
    time_step: float = 1.0
    max_step: float = 1.0
    num_iter: int = 10
    num_iter_previous: int = 5
    heaviside_width: float = 1.0
    reinit_interval: int = 5
    color_space: str = "rgb"
    texture: bool = True
    texture_sigma: float = 1.5
    variance_floor: float = 4.0
    statistics_downsample: int = 4
    density_prior_weight: float = 1e-3
    initial_density_margin: float = 0.0
    denoise_per_grey_level: float = 0.0
    max_denoise_sigma: float = 2.5
    noise_level: float | None = None
    matching: str = "regularised"
    max_match_distance: float = 20.0
    min_part_width_px: float = 0.0
    matching_smoothness: float = 10.0
    matching_epsilon: float = 0.001
    matching_levels: int = 8
    matching_finest_level: int = 2
    matching_warps: int = 2
    matching_sor_iter: int = 10
    method: str = "level_set"
    lines_count: int = 0
    lines_half_length_px: float = 16.0
    lines_density_margin_px: float = 3.0

    def __post_init__(self):
        positive = (
            "window_sigma",
            "time_step",
            "max_step",
            "heaviside_width",
            "texture_sigma",
            "variance_floor",
            "max_match_distance",
            "matching_smoothness",
            "matching_epsilon",
            "lines_half_length_px",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"expected a finite number > 0 for `{name}`, got {value!r}")
        for name in (
            "shape_weight", "curvature_weight", "density_prior_weight", "initial_density_margin",
            "lines_density_margin_px",
            "min_part_width_px", "denoise_per_grey_level", "max_denoise_sigma",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"expected a finite number >= 0 for `{name}`, got {value!r}")
        if self.noise_level is not None and not (
            isinstance(self.noise_level, (int, float)) and math.isfinite(self.noise_level)
            and self.noise_level >= 0
        ):
            raise ConfigError(f"expected None or a finite number >= 0 for `noise_level`, got {self.noise_level!r}")
        for name, low in (
            ("num_iter", 0),
            ("num_iter_previous", 0),
            ("reinit_interval", 1),
            ("statistics_downsample", 1),
            ("matching_levels", 1),
            ("matching_finest_level", 0),
            ("matching_warps", 1),
            ("matching_sor_iter", 1),
            ("lines_count", 0),
        ):
            value = getattr(self, name)
            if not (
                isinstance(value, (int, np.integer))
                and not isinstance(value, bool)
                and value >= low
            ):
                raise ConfigError(f"expected an integer >= {low} for `{name}`, got {value!r}")
        if self.matching_finest_level >= self.matching_levels:
            raise ConfigError(
                f"expected `matching_finest_level` < matching_levels={self.matching_levels}, "
                f"got {self.matching_finest_level}"
            )
        if self.color_space not in _COLOR_SPACES:
            raise ConfigError(
                f"expected one of {_COLOR_SPACES} for `color_space`, got {self.color_space!r}"
            )
        if self.matching not in _MATCHINGS:
            raise ConfigError(f"expected one of {_MATCHINGS} for `matching`, got {self.matching!r}")
        if self.method not in _METHODS:
            raise ConfigError(f"expected one of {_METHODS} for `method`, got {self.method!r}")


# --------------------------------------------------------------------------- helpers


def heaviside(phi: np.ndarray, width: float = 1.0) -> np.ndarray:
    """Smoothed step H(s) = 1/2 + arctan(s/ε)/π used in Eqs. (11), (13).

    Parameters
    ----------
    phi : array
        Level-set values, pixels.
    width : float
        ε, pixels.

    Returns
    -------
    array, same shape
    """
    return 0.5 + np.arctan(np.asarray(phi, dtype=np.float64) / width) / np.pi


def signed_distance(mask: np.ndarray) -> np.ndarray:
    """Signed Euclidean distance of a region's boundary, > 0 inside, pixels.

    The boundary lies half-way between inside and outside pixel centres, so pixels next to
    it get ±0.5.

    Parameters
    ----------
    mask : (h, w) bool

    Returns
    -------
    (h, w) float32
        Bounded by the array diagonal where the region or its complement is empty.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ShapeError(f"expected shape (h, w) for `mask`, got {mask.shape}")
    limit = float(np.hypot(*mask.shape))
    if mask.size == 0:
        return np.zeros(mask.shape, np.float32)
    if not mask.any() or mask.all():
        # no boundary: the distance is unbounded, clipped to the diagonal
        return np.full(mask.shape, limit if mask.all() else -limit, np.float32)
    # exact Euclidean transform, both signs in one pass (values at most the diagonal)
    return _render_signed_distance(mask)


def _check_image(image) -> np.ndarray:
    """A grey (H, W) or RGB (H, W, 3) numeric image ((H, W, 1) becomes (H, W))."""
    image = np.asarray(image)
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3)):
        raise ShapeError(f"expected shape (H, W) or (H, W, 3) for `image`, got {image.shape}")
    if image.dtype.kind not in "uif":
        raise ShapeError(f"expected a numeric array for `image`, got dtype {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[..., 0]
    return image


def _check_roi(roi, image_shape) -> tuple[int, int, int, int]:
    try:
        x0, y0, x1, y1 = (int(value) for value in roi)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"expected four integers (x0, y0, x1, y1) for `roi`, got {roi!r}") from exc
    height, width = image_shape[:2]
    if not (0 <= x0 < x1 <= width and 0 <= y0 < y1 <= height):
        raise InputError(
            f"expected 0 <= x0 < x1 <= {width} and 0 <= y0 < y1 <= {height} for `roi`, "
            f"got {(x0, y0, x1, y1)}"
        )
    return x0, y0, x1, y1


# --------------------------------------------------------------------------- features


def image_features(image: np.ndarray, roi, config: RegionConfig) -> np.ndarray:
    """Feature channels of the region model inside a region of interest (Eq. 12).

    Parameters
    ----------
    image : (H, W) or (H, W, 3) numeric
        Grey or RGB image, values on the 0-255 scale.
    roi : (4,) int
        ``(x0, y0, x1, y1)``, end exclusive, inside the image.
    config : RegionConfig
        Uses ``color_space``, ``texture``, ``texture_sigma``, ``denoise_per_grey_level``
        (the noise level is ``noise_level``, or that of ``roi``) and ``max_denoise_sigma``.

    Returns
    -------
    (h, w, C) float32
        Colour (3) or grey (1) channels, then 3 texture channels when ``config.texture``.
    """
    image = _check_image(image)
    x0, y0, x1, y1 = _check_roi(roi, image.shape)
    # texture and pre-smoothing need context beyond the region of interest
    margin = _feature_margin(config)
    cx0, cy0 = max(x0 - margin, 0), max(y0 - margin, 0)
    cx1, cy1 = min(x1 + margin, image.shape[1]), min(y1 + margin, image.shape[0])
    inner = (slice(y0 - cy0, y1 - cy0), slice(x0 - cx0, x1 - cx0))
    crop = np.ascontiguousarray(image[cy0:cy1, cx0:cx1], dtype=np.float32)
    sigma = denoise_sigma(image, roi, config)
    if sigma > 0:
        crop = cv2.GaussianBlur(crop, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101)
    grey = crop if crop.ndim == 2 else None
    if grey is None and (config.texture or config.color_space == "grey"):
        grey = cv2.cvtColor(crop, cv2.COLOR_RGB2GRAY)
    # colour channels, (h, w, 1 or 3) float32
    if crop.ndim == 2 or config.color_space == "grey":
        colour = grey[inner][..., None]
    elif config.color_space == "rgb":
        colour = crop[inner]
    else:
        colour = cv2.cvtColor(crop[inner] / np.float32(255.0), cv2.COLOR_RGB2Lab)
        colour[..., 0] *= np.float32(2.55)
    if not config.texture:
        colour = np.ascontiguousarray(colour)
        # a float32 image's crop may be a view of the caller's array
        return colour.copy() if np.shares_memory(colour, image) else colour
    num_colour = colour.shape[2]
    out = np.empty((y1 - y0, x1 - x0, num_colour + 3), np.float32)
    out[..., :num_colour] = colour
    # structure tensor J = K_sigma * (grad I grad I^T), central differences
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=1, scale=0.5)
    for index, product in enumerate((gx * gx, gy * gy, gx * gy)):
        smooth = cv2.GaussianBlur(product, (0, 0), config.texture_sigma)[inner]
        if index < 2:
            np.sqrt(np.maximum(smooth, 0), out=out[..., num_colour + index])
        else:
            out[..., num_colour + 2] = np.sign(smooth) * np.sqrt(np.abs(smooth))
    return out


#: Smoothing below this many pixels is skipped (it would barely change the image).
_MIN_DENOISE_SIGMA = 0.3


def denoise_sigma(image: np.ndarray, roi, config: RegionConfig) -> float:
    """Pixels of Gaussian pre-smoothing for the features of ``roi`` (0: none), from
    ``config.denoise_per_grey_level`` and the noise level of the region."""
    sigma = noise_adaptive_sigma(
        image, config.denoise_per_grey_level, config.max_denoise_sigma, roi, config.noise_level
    )
    return sigma if sigma >= _MIN_DENOISE_SIGMA else 0.0


# --------------------------------------------------------------------------- densities


@dataclass(frozen=True)
class RegionDensities:
    """Local Gaussian densities inside (p1) and outside (p2) the contour, Eq. (12).

    The fields live on a regular grid in full-image coordinates (the pixels of the region of
    interest, or a coarser grid, see ``RegionConfig.statistics_downsample``) and are read
    anywhere by bilinear interpolation, nearest grid value beyond the grid: they vary
    slowly (window ρ), so densities from the previous frame serve the next one's region of
    interest as well (Section IV-A).

    Attributes
    ----------
    grid_origin : (2,) float
        Full-image position ``(x, y)`` of grid point ``[0, 0]``.
    grid_spacing : float
        Distance between grid points, pixels.
    mean_inside, variance_inside, mean_outside, variance_outside : (gh, gw, C) float32
        Per-channel local means μ_ij and variances σ_ij² on the grid.
    """

    grid_origin: tuple[float, float]
    grid_spacing: float
    mean_inside: np.ndarray
    variance_inside: np.ndarray
    mean_outside: np.ndarray
    variance_outside: np.ndarray

    def __post_init__(self):
        origin = check_array(self.grid_origin, (2,), "grid_origin")
        object.__setattr__(self, "grid_origin", (float(origin[0]), float(origin[1])))
        if not (math.isfinite(self.grid_spacing) and self.grid_spacing > 0):
            raise ShapeError(f"expected grid_spacing > 0, got {self.grid_spacing!r}")
        shape = np.shape(self.mean_inside)
        if len(shape) != 3 or min(shape) < 1:
            raise ShapeError(f"expected shape (gh, gw, C) for `mean_inside`, got {shape}")
        for name in ("mean_inside", "variance_inside", "mean_outside", "variance_outside"):
            value = check_array(getattr(self, name), shape, name, np.float32)
            object.__setattr__(self, name, np.ascontiguousarray(value))
        for name in ("variance_inside", "variance_outside"):
            if not np.all(getattr(self, name) > 0):
                raise ShapeError(f"expected positive values for `{name}`, got some <= 0")

    @property
    def num_channels(self) -> int:
        return self.mean_inside.shape[2]

    def _grid_args(self, roi):
        x0, y0 = int(roi[0]), int(roi[1])
        packed = self.__dict__.get("_packed")
        if packed is None:
            # per grid point, channels of μ1, 1/σ1², μ2, 1/σ2², log(σ2²/σ1²) side by side
            packed = np.ascontiguousarray(
                np.concatenate(
                    [
                        self.mean_inside,
                        (1.0 / self.variance_inside).astype(np.float32),
                        self.mean_outside,
                        (1.0 / self.variance_outside).astype(np.float32),
                        np.log(self.variance_outside / self.variance_inside).astype(np.float32),
                    ],
                    axis=2,
                ),
                np.float32,
            )
            object.__setattr__(self, "_packed", packed)
        return (
            packed,
            np.float32((x0 - self.grid_origin[0]) / self.grid_spacing),
            np.float32((y0 - self.grid_origin[1]) / self.grid_spacing),
            np.float32(1.0 / self.grid_spacing),
        )

    def with_inside_moved(self, dx: float, dy: float) -> RegionDensities:
        """The densities with the object's (p1) fields translated by ``(dx, dy)`` pixels and the
        background's (p2) left in place: the previous frame's densities for a new frame where
        the object's silhouette moved by that much in front of a still background."""
        if not (math.isfinite(dx) and math.isfinite(dy)):
            raise ShapeError(f"expected a finite displacement, got ({dx!r}, {dy!r})")
        gh, gw, _ = self.mean_inside.shape
        s = self.grid_spacing
        map_x, map_y = np.meshgrid(
            np.arange(gw, dtype=np.float32) - np.float32(dx / s),
            np.arange(gh, dtype=np.float32) - np.float32(dy / s),
        )
        moved = []
        for value in (self.mean_inside, self.variance_inside):
            sampled = cv2.remap(value, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            moved.append(sampled.reshape(value.shape))
        return RegionDensities(
            self.grid_origin, s, moved[0], moved[1], self.mean_outside, self.variance_outside
        )

    def log_likelihood_ratio(self, features: np.ndarray, roi) -> np.ndarray:
        """log p1(s(x)) − log p2(s(x)), summed over independent channels.

        Parameters
        ----------
        features : (h, w, C) float
            Features of a region of interest.
        roi : (4,) int
            ``(x0, y0, x1, y1)`` of `features` in the full image.

        Returns
        -------
        (h, w) float32
        """
        features = _check_features(features, self.num_channels, roi)
        out = np.empty(features.shape[:2], np.float32)
        _log_ratio_all(features, *self._grid_args(roi), out)
        return out

    def sample(self, roi) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Means and variances at the pixels of a region of interest.

        Parameters
        ----------
        roi : (4,) int

        Returns
        -------
        mean_inside, variance_inside, mean_outside, variance_outside : (h, w, C) float32
        """
        x0, y0, x1, y1 = (int(value) for value in roi)
        s = self.grid_spacing
        gx = np.clip(
            (np.arange(x0, x1) - self.grid_origin[0]) / s, 0, self.mean_inside.shape[1] - 1
        )
        gy = np.clip(
            (np.arange(y0, y1) - self.grid_origin[1]) / s, 0, self.mean_inside.shape[0] - 1
        )
        map_x, map_y = np.meshgrid(gx.astype(np.float32), gy.astype(np.float32))
        out = []
        for value in (
            self.mean_inside,
            self.variance_inside,
            self.mean_outside,
            self.variance_outside,
        ):
            sampled = cv2.remap(
                value, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            )
            out.append(sampled.reshape(y1 - y0, x1 - x0, -1))
        return tuple(out)


def _check_features(features, num_channels, roi) -> np.ndarray:
    features = np.asarray(features)
    if features.ndim != 3 or features.shape[2] != num_channels:
        raise ShapeError(
            f"expected shape (h, w, {num_channels}) for `features`, got {features.shape}"
        )
    x0, y0, x1, y1 = (int(value) for value in roi)
    if (y1 - y0, x1 - x0) != features.shape[:2]:
        raise ShapeError(
            f"expected `roi` of size {features.shape[1]}x{features.shape[0]} (w x h) matching "
            f"`features`, got {(x0, y0, x1, y1)} for `roi`"
        )
    return np.ascontiguousarray(check_array(features, features.shape, "features", np.float32))


@njit(cache=True, inline="always")
def _grid_cell(y, x, gh, gw, gy0, gx0, inv_spacing):
    """Bilinear interpolation on a (gh, gw) grid at pixel (y, x): the cell's corners
    (iy, ix, jy, jx) and weights (w00, w01, w10, w11); clamped at the grid's border."""
    gx = min(max(gx0 + x * inv_spacing, 0.0), gw - 1.0)
    gy = min(max(gy0 + y * inv_spacing, 0.0), gh - 1.0)
    ix = min(int(gx), gw - 1)
    iy = min(int(gy), gh - 1)
    jx = min(ix + 1, gw - 1)
    jy = min(iy + 1, gh - 1)
    ax = gx - ix
    ay = gy - iy
    return iy, ix, jy, jx, (1.0 - ax) * (1.0 - ay), ax * (1.0 - ay), (1.0 - ax) * ay, ax * ay


@njit(cache=True, inline="always")
def _pixel_log_ratio(features, y, x, fields, gx0, gy0, inv_spacing):
    """Eq. (12): Σ_channels log N(s; μ1, σ1) − log N(s; μ2, σ2) at one pixel.

    ``fields`` (gh, gw, 5C) holds per grid point the channels of μ1, 1/σ1², μ2, 1/σ2² and
    log(σ2²/σ1²); they are interpolated bilinearly at the pixel.
    """
    gh, gw, c5 = fields.shape
    c = c5 // 5
    iy, ix, jy, jx, w00, w01, w10, w11 = _grid_cell(y, x, gh, gw, gy0, gx0, inv_spacing)
    total = np.float32(0.0)
    for k in range(c):
        m1 = (
            w00 * fields[iy, ix, k]
            + w01 * fields[iy, jx, k]
            + w10 * fields[jy, ix, k]
            + w11 * fields[jy, jx, k]
        )
        a1 = (
            w00 * fields[iy, ix, c + k]
            + w01 * fields[iy, jx, c + k]
            + w10 * fields[jy, ix, c + k]
            + w11 * fields[jy, jx, c + k]
        )
        m2 = (
            w00 * fields[iy, ix, 2 * c + k]
            + w01 * fields[iy, jx, 2 * c + k]
            + w10 * fields[jy, ix, 2 * c + k]
            + w11 * fields[jy, jx, 2 * c + k]
        )
        a2 = (
            w00 * fields[iy, ix, 3 * c + k]
            + w01 * fields[iy, jx, 3 * c + k]
            + w10 * fields[jy, ix, 3 * c + k]
            + w11 * fields[jy, jx, 3 * c + k]
        )
        lv = (
            w00 * fields[iy, ix, 4 * c + k]
            + w01 * fields[iy, jx, 4 * c + k]
            + w10 * fields[jy, ix, 4 * c + k]
            + w11 * fields[jy, jx, 4 * c + k]
        )
        s = features[y, x, k]
        d1 = s - m1
        d2 = s - m2
        total += np.float32(0.5) * (lv + d2 * d2 * a2 - d1 * d1 * a1)
    return total


@njit(cache=True, nogil=True)
def _log_ratio_all(features, fields, gx0, gy0, inv_spacing, out):
    h, w, _ = features.shape
    for y in range(h):
        for x in range(w):
            out[y, x] = _pixel_log_ratio(features, y, x, fields, gx0, gy0, inv_spacing)


@njit(cache=True, nogil=True)
def _cell_sums(features, inside, factor, gh, gw):
    """Cell averages of H, s, s², H s, H s² on a grid `factor` times coarser.

    Every sum adds its pixels in row-major order (one row of a cell after the other).
    """
    h, w, c = features.shape
    out = np.zeros((gh, gw, 1 + 4 * c), np.float32)
    count = np.zeros((gh, gw), np.float32)
    for y in range(h):
        cy = y // factor
        for cx in range(gw):
            x_start = cx * factor
            x_end = min(x_start + factor, w)
            acc = out[cy, cx, 0]
            for x in range(x_start, x_end):
                acc += inside[y, x]
            out[cy, cx, 0] = acc
            for k in range(c):
                sum_s = out[cy, cx, 1 + k]
                sum_ss = out[cy, cx, 1 + c + k]
                sum_hs = out[cy, cx, 1 + 2 * c + k]
                sum_hss = out[cy, cx, 1 + 3 * c + k]
                for x in range(x_start, x_end):
                    hv = inside[y, x]
                    value = features[y, x, k]
                    square = value * value
                    sum_s += value
                    sum_ss += square
                    sum_hs += hv * value
                    sum_hss += hv * square
                out[cy, cx, 1 + k] = sum_s
                out[cy, cx, 1 + c + k] = sum_ss
                out[cy, cx, 1 + 2 * c + k] = sum_hs
                out[cy, cx, 1 + 3 * c + k] = sum_hss
            count[cy, cx] += np.float32(x_end - x_start)
    for cy in range(gh):
        for cx in range(gw):
            n = count[cy, cx]
            for k in range(1 + 4 * c):
                out[cy, cx, k] /= n
    return out, count


def _gaussian_kernel_size(sigma: float) -> int:
    return 2 * math.ceil(3.0 * sigma) + 1


def estimate_densities(
    features: np.ndarray,
    phi: np.ndarray,
    config: RegionConfig,
    roi=None,
) -> RegionDensities:
    """Local Gaussian densities of Eq. (12) by normalised convolution.

    With K the Gaussian window (σ = ρ) and H the inside indicator (Φ > 0):
    μ1 = K*(H s) / K*H, σ1² = K*(H s²) / K*H − μ1², and the same with 1 − H outside;
    K*((1 − H) s) = K*s − K*(H s), so only K*s, K*s², K*H, K*(H s), K*(H s²) are filtered.
    Borders are reflected (OpenCV's BORDER_REFLECT_101), kernel radius 3σ.

    Parameters
    ----------
    features : (h, w, C) float
        Feature channels (:func:`image_features`).
    phi : (h, w) float
        Level set; the inside is Φ > 0.
    config : RegionConfig
        Uses ``window_sigma``, ``variance_floor``, ``statistics_downsample``,
        ``density_prior_weight``.
    roi : (4,) int, optional
        Position of the arrays in the full image; default ``(0, 0, w, h)``.

    Returns
    -------
    RegionDensities

    Notes
    -----
    The paper restricts the window to the region; the inside indicator here is the hard step
    of Φ (the smoothed H has long tails that would mix the regions). Each local estimate is
    mixed with the region's global statistics with weight ``density_prior_weight``, which
    leaves it unchanged where the window holds region pixels and defines it elsewhere. With
    ``statistics_downsample`` f > 1 the sums are averaged over f×f cells (exact cell sums;
    partial cells at the far border of the region of interest are averaged over their pixels)
    and filtered with σ = ρ/f; the window is then the Gaussian convolved with the cell box.
    """
    features = np.asarray(features)
    if features.ndim != 3:
        raise ShapeError(f"expected shape (h, w, C) for `features`, got {features.shape}")
    h, w, c = features.shape
    roi = (0, 0, w, h) if roi is None else tuple(int(value) for value in roi)
    features = _check_features(features, c, roi)
    phi = check_array(phi, (h, w), "phi", np.float32)
    return _estimate_densities(features, phi, config, roi)


def _estimate_densities(features, phi, config, roi) -> RegionDensities:
    """:func:`estimate_densities` on checked inputs (contiguous float32 features, float32 Φ)."""
    h, w, c = features.shape
    inside = (phi > 0).astype(np.float32)
    factor = config.statistics_downsample
    gh, gw = -(-h // factor), -(-w // factor)
    # cell averages of H, s, s^2, H s, H s^2 (factor 1: the pixels themselves)
    stack, count = _cell_sums(features, inside, factor, gh, gw)
    # global statistics per region (the prior of the local estimates)
    totals = (stack * count[..., None]).reshape(-1, stack.shape[2]).sum(axis=0, dtype=np.float64)
    tiny = 1e-9
    n_in = totals[0]
    n_out = h * w - n_in
    g_mean_in = totals[1 + 2 * c : 1 + 3 * c] / max(n_in, tiny)
    g_sq_in = totals[1 + 3 * c :] / max(n_in, tiny)
    g_mean_out = (totals[1 : 1 + c] - totals[1 + 2 * c : 1 + 3 * c]) / max(n_out, tiny)
    g_sq_out = (totals[1 + c : 1 + 2 * c] - totals[1 + 3 * c :]) / max(n_out, tiny)

    sigma = config.window_sigma / factor
    ksize = _gaussian_kernel_size(sigma)
    filtered = cv2.GaussianBlur(
        stack, (ksize, ksize), sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT_101
    ).reshape(stack.shape)
    kappa = config.density_prior_weight
    shape = filtered.shape[:2] + (c,)
    mean_in = np.empty(shape, np.float32)
    var_in = np.empty(shape, np.float32)
    mean_out = np.empty(shape, np.float32)
    var_out = np.empty(shape, np.float32)
    packed = np.empty(filtered.shape[:2] + (5 * c,), np.float32)
    _density_fields(
        np.ascontiguousarray(filtered),
        np.float32(kappa + tiny),
        kappa * g_mean_in,
        kappa * g_sq_in,
        kappa * g_mean_out,
        kappa * g_sq_out,
        float(config.variance_floor),
        mean_in,
        var_in,
        mean_out,
        var_out,
        packed,
    )
    # grid point [0, 0] sits at the centre of the first cell
    offset = 0.5 * (factor - 1)
    densities = RegionDensities(
        (roi[0] + offset, roi[1] + offset), float(factor), mean_in, var_in, mean_out, var_out
    )
    if densities.mean_inside is mean_in and densities.variance_inside is var_in:
        # the fields _grid_args would pack, computed with them
        object.__setattr__(densities, "_packed", packed)
    return densities


def _estimate_densities_apart(features, phi, config, roi, margin: float) -> RegionDensities:
    """Densities from the pixels more than ``margin`` inside (at most half the depth of Φ)
    and more than ``margin`` outside the contour of Φ (``RegionConfig.initial_density_margin``)."""
    phi = np.asarray(phi, np.float32)
    margin_in = min(margin, 0.5 * float(phi.max()))
    inside = _estimate_densities(features, phi - np.float32(margin_in), config, roi)
    outside = _estimate_densities(features, phi + np.float32(margin), config, roi)
    return RegionDensities(
        inside.grid_origin,
        inside.grid_spacing,
        inside.mean_inside,
        inside.variance_inside,
        outside.mean_outside,
        outside.variance_outside,
    )


@njit(cache=True, nogil=True)
def _density_fields(
    filtered, prior, prior_mean_in, prior_sq_in, prior_mean_out, prior_sq_out, floor,
    mean_in, var_in, mean_out, var_out, packed,
):
    """Local means and variances from the filtered sums (:func:`estimate_densities`), and the
    packed fields of :meth:`RegionDensities._grid_args` (μ1, 1/σ1², μ2, 1/σ2², log σ2²/σ1²).

    Same arithmetic as the array expressions it replaces: window masses in float32, the
    moments in float64, the results rounded to float32."""
    gh, gw, _ = filtered.shape
    c = mean_in.shape[2]
    one = np.float32(1.0)
    zero = np.float32(0.0)
    for y in range(gh):
        for x in range(gw):
            k_in = filtered[y, x, 0]
            k_out = max(one - k_in, zero)
            weight_in = np.float64(k_in + prior)
            weight_out = np.float64(k_out + prior)
            for k in range(c):
                k_s = filtered[y, x, 1 + k]
                k_ss = filtered[y, x, 1 + c + k]
                k_hs = filtered[y, x, 1 + 2 * c + k]
                k_hss = filtered[y, x, 1 + 3 * c + k]
                m_in = (np.float64(k_hs) + prior_mean_in[k]) / weight_in
                q_in = (np.float64(k_hss) + prior_sq_in[k]) / weight_in
                # outside sums: differences of float32 sums, in float32
                m_out = (np.float64(k_s - k_hs) + prior_mean_out[k]) / weight_out
                q_out = (np.float64(k_ss - k_hss) + prior_sq_out[k]) / weight_out
                v_in = np.float32(max(q_in - m_in * m_in, floor))
                v_out = np.float32(max(q_out - m_out * m_out, floor))
                mean_in[y, x, k] = m_in
                var_in[y, x, k] = v_in
                mean_out[y, x, k] = m_out
                var_out[y, x, k] = v_out
                packed[y, x, k] = m_in
                packed[y, x, c + k] = one / v_in
                packed[y, x, 2 * c + k] = m_out
                packed[y, x, 3 * c + k] = one / v_out
                packed[y, x, 4 * c + k] = np.log(v_out / v_in)


# --------------------------------------------------------------------------- Eq. (13)


@njit(cache=True, nogil=True)
def _band_iterations(
    phi,
    phi0,
    kappa0,
    band_radius,
    num_iter,
    time_step,
    max_step,
    width,
    curvature_weight,
    shape_weight,
    log_ratio,
    known,
    features,
    fields,
    gx0,
    gy0,
    inv_spacing,
):
    """Explicit steps of Eq. (13) on the narrow band, Neumann borders; returns the new Φ.

    ``kappa0`` is subtracted from the curvature of Φ (zeros: Eq. 13 as it stands; the prior's
    curvature: ``RegionConfig.prior_relative_curvature``).

    The log-likelihood ratio is evaluated where first needed and kept in `log_ratio`.
    """
    h, w = phi.shape
    band_y = np.empty(h * w, np.int32)
    band_x = np.empty(h * w, np.int32)
    n = 0
    for y in range(h):
        for x in range(w):
            if abs(phi[y, x]) < band_radius:
                band_y[n] = y
                band_x[n] = x
                n += 1
    for i in range(n):
        y = band_y[i]
        x = band_x[i]
        if not known[y, x]:
            log_ratio[y, x] = _pixel_log_ratio(features, y, x, fields, gx0, gy0, inv_spacing)
            known[y, x] = True
    # runs of consecutive band pixels per row (row-major, as the band list)
    run_y = np.empty(n, np.int32)
    run_start = np.empty(n, np.int32)
    run_end = np.empty(n, np.int32)
    num_runs = 0
    i = 0
    while i < n:
        y = band_y[i]
        start = band_x[i]
        end = start + 1
        i += 1
        while i < n and band_y[i] == y and band_x[i] == end:
            end += 1
            i += 1
        run_y[num_runs] = y
        run_start[num_runs] = start
        run_end[num_runs] = end
        num_runs += 1
    current = phi.copy()
    nxt = phi.copy()
    inv_pi = np.float32(1.0 / np.pi)
    eps2 = width * width
    half = np.float32(0.5)
    quarter = np.float32(0.25)
    one = np.float32(1.0)
    two = np.float32(2.0)
    tiny = np.float32(1e-8)
    width_over_pi = width * inv_pi
    two_shape = two * shape_weight
    for _ in range(num_iter):
        for r in range(num_runs):
            y = run_y[r]
            ym = max(y - 1, 0)
            yp = min(y + 1, h - 1)
            start = run_start[r]
            end = run_end[r]
            lo = max(start, 1)
            hi = min(end, w - 1)
            if start == 0:
                _band_update(
                    current,
                    nxt,
                    phi0,
                    kappa0,
                    log_ratio,
                    y,
                    0,
                    ym,
                    yp,
                    0,
                    min(1, w - 1),
                    time_step,
                    max_step,
                    width,
                    eps2,
                    inv_pi,
                    curvature_weight,
                    shape_weight,
                )
            # interior columns: the same arithmetic without clamping (vectorisable, float32)
            for x in range(lo, hi):
                c = current[y, x]
                px = half * (current[y, x + 1] - current[y, x - 1])
                py = half * (current[yp, x] - current[ym, x])
                pxx = current[y, x + 1] - two * c + current[y, x - 1]
                pyy = current[yp, x] - two * c + current[ym, x]
                pxy = quarter * (
                    current[yp, x + 1]
                    - current[yp, x - 1]
                    - current[ym, x + 1]
                    + current[ym, x - 1]
                )
                inv_norm = one / np.sqrt(px * px + py * py + tiny)
                curvature = (pxx * py * py - two * px * py * pxy + pyy * px * px) * (
                    inv_norm * inv_norm * inv_norm
                )
                curvature = min(max(curvature, -one), one) - kappa0[y, x]
                dirac = width_over_pi / (eps2 + c * c)
                speed = dirac * (log_ratio[y, x] + curvature_weight * curvature) + (
                    two_shape * (phi0[y, x] - c)
                )
                step = min(max(time_step * speed, -max_step), max_step)
                nxt[y, x] = c + step
            if end == w and w > 1:
                _band_update(
                    current,
                    nxt,
                    phi0,
                    kappa0,
                    log_ratio,
                    y,
                    w - 1,
                    ym,
                    yp,
                    w - 2,
                    w - 1,
                    time_step,
                    max_step,
                    width,
                    eps2,
                    inv_pi,
                    curvature_weight,
                    shape_weight,
                )
        current, nxt = nxt, current
    return current


@njit(cache=True, inline="always")
def _band_update(
    current,
    nxt,
    phi0,
    kappa0,
    log_ratio,
    y,
    x,
    ym,
    yp,
    xm,
    xp,
    time_step,
    max_step,
    width,
    eps2,
    inv_pi,
    curvature_weight,
    shape_weight,
):
    """One step of Eq. (13) at a pixel with the given (clamped) neighbours (float32)."""
    two = np.float32(2.0)
    c = current[y, x]
    curvature = _clipped_curvature(current, y, x, ym, yp, xm, xp) - kappa0[y, x]
    # H'(phi) of H(s) = 1/2 + arctan(s / eps) / pi
    dirac = width * inv_pi / (eps2 + c * c)
    speed = dirac * (log_ratio[y, x] + curvature_weight * curvature) + (
        two * shape_weight * (phi0[y, x] - c)
    )
    step = min(max(time_step * speed, -max_step), max_step)
    nxt[y, x] = c + step


@njit(cache=True, inline="always")
def _clipped_curvature(phi, y, x, ym, yp, xm, xp):
    """div(grad Φ / |grad Φ|) at (y, x) by central differences over the given (clamped)
    neighbours, clipped to [-1, 1] (float32)."""
    half = np.float32(0.5)
    two = np.float32(2.0)
    one = np.float32(1.0)
    c = phi[y, x]
    px = half * (phi[y, xp] - phi[y, xm])
    py = half * (phi[yp, x] - phi[ym, x])
    pxx = phi[y, xp] - two * c + phi[y, xm]
    pyy = phi[yp, x] - two * c + phi[ym, x]
    pxy = np.float32(0.25) * (phi[yp, xp] - phi[yp, xm] - phi[ym, xp] + phi[ym, xm])
    inv_norm = one / np.sqrt(px * px + py * py + np.float32(1e-8))
    curvature = (pxx * py * py - two * px * py * pxy + pyy * px * px) * (
        inv_norm * inv_norm * inv_norm
    )
    return min(max(curvature, -one), one)


@njit(cache=True, nogil=True)
def _curvature_map(phi):
    """The curvature of every level line of Φ, as in the level-set step (Neumann borders)."""
    h, w = phi.shape
    out = np.zeros((h, w), np.float32)
    for y in range(h):
        for x in range(w):
            out[y, x] = _clipped_curvature(
                phi, y, x, max(y - 1, 0), min(y + 1, h - 1), max(x - 1, 0), min(x + 1, w - 1)
            )
    return out


@njit(cache=True, nogil=True)
def _inside_outside(phi, inside, outside):
    """uint8 indicators of Φ > 0 and of its complement."""
    h, w = phi.shape
    for y in range(h):
        for x in range(w):
            if phi[y, x] > 0:
                inside[y, x] = 1
                outside[y, x] = 0
            else:
                inside[y, x] = 0
                outside[y, x] = 1


@njit(cache=True, nogil=True)
def _combine_distances(inside, d_in, d_out, limit, out):
    """``clip(where(inside, d_in - 0.5, 0.5 - d_out), -limit, limit)`` as float32."""
    h, w = inside.shape
    half = np.float32(0.5)
    for y in range(h):
        for x in range(w):
            value = d_in[y, x] - half if inside[y, x] else half - d_out[y, x]
            out[y, x] = min(max(value, -limit), limit)


def _reinitialise(phi: np.ndarray) -> np.ndarray:
    """Signed distance to the contour of Φ > 0 (positive inside), clipped to the diagonal:
    5x5 chamfer distances (within about 2 % of Euclidean, 3x faster than exact)."""
    h, w = phi.shape
    inside = np.empty((h, w), np.uint8)
    outside = np.empty((h, w), np.uint8)
    _inside_outside(phi, inside, outside)
    d_in = cv2.distanceTransform(inside, cv2.DIST_L2, cv2.DIST_MASK_5)
    d_out = cv2.distanceTransform(outside, cv2.DIST_L2, cv2.DIST_MASK_5)
    out = np.empty((h, w), np.float32)
    _combine_distances(inside, d_in, d_out, np.float32(np.hypot(h, w)), out)
    return out


def _prior_curvature(phi0: np.ndarray, config: RegionConfig) -> np.ndarray:
    """The κ0 subtracted from the level set's curvature: the prior's own curvature with
    ``prior_relative_curvature``, else zeros."""
    if config.prior_relative_curvature:
        return _curvature_map(np.ascontiguousarray(phi0, dtype=np.float32))
    return np.zeros(phi0.shape, np.float32)


def _evolve(
    features, densities, roi, phi0, phi, num_iter, config, log_ratio=None, known=None, kappa0=None
):
    """Eq. (13) for `num_iter` iterations; returns (Φ, log ratio, where it is known).
    ``kappa0``: :func:`_prior_curvature` of ``phi0``, computed when not given."""
    h, w = phi0.shape
    if log_ratio is None:
        log_ratio = np.zeros((h, w), np.float32)
        known = np.zeros((h, w), np.bool_)
    if num_iter <= 0:
        return phi, log_ratio, known
    # a pixel can change sign only within reach of the per-iteration bound
    band_radius = config.reinit_interval * config.max_step + 2.0
    grid = densities._grid_args(roi)
    phi0 = np.ascontiguousarray(phi0, dtype=np.float32)
    if kappa0 is None:
        kappa0 = _prior_curvature(phi0, config)
    remaining = num_iter
    while remaining > 0:
        count = min(config.reinit_interval, remaining)
        phi = _band_iterations(
            phi,
            phi0,
            kappa0,
            np.float32(band_radius),
            count,
            np.float32(config.time_step),
            np.float32(config.max_step),
            np.float32(config.heaviside_width),
            np.float32(config.curvature_weight),
            np.float32(config.shape_weight),
            log_ratio,
            known,
            features,
            *grid,
        )
        remaining -= count
        # keep phi a signed distance
        phi = _reinitialise(phi)
    return phi, log_ratio, known


def evolve_level_set(
    features: np.ndarray,
    phi0: np.ndarray,
    densities: RegionDensities,
    config: RegionConfig,
    phi_init: np.ndarray | None = None,
    *,
    roi=None,
    num_iter: int | None = None,
) -> np.ndarray:
    """Gradient descent of Eq. (13) on the level set Φ with the shape prior Φ0.

    Φ ← Φ + τ [H'(Φ)(log p1/p2 + ν div(∇Φ/|∇Φ|)) + 2λ(Φ0 − Φ)], each step bounded by
    ``max_step`` per pixel, Φ re-initialised to a signed distance every ``reinit_interval``
    iterations and at the end.

    Parameters
    ----------
    features : (h, w, C) float
        Feature channels in the region of interest.
    phi0 : (h, w) float
        Signed distance of the projected silhouette, pixels, > 0 inside.
    densities : RegionDensities
        p1, p2 (e.g. from the previous frame).
    config : RegionConfig
    phi_init : (h, w) float, optional
        Start of the evolution; default Φ0.
    roi : (4,) int, optional
        Position of the arrays in the full image; default ``(0, 0, w, h)``.
    num_iter : int, optional
        Iterations; default ``config.num_iter``.

    Returns
    -------
    (h, w) float32
        Φ, a signed distance (> 0 inside); the start itself when no iteration runs.

    Notes
    -----
    Only a narrow band |Φ| < ``reinit_interval`` · ``max_step`` + 2 is updated between
    re-initialisations: farther pixels cannot change sign in that time and are reset by the
    re-initialisation anyway. The re-initialisation is the distance transform of the region
    with the 5x5 chamfer mask (within about 2% of the Euclidean distance, three times faster);
    it snaps the contour to pixel boundaries. The log-likelihood ratio is evaluated only at
    the band's pixels.
    """
    phi0 = np.asarray(phi0)
    if phi0.ndim != 2:
        raise ShapeError(f"expected shape (h, w) for `phi0`, got {phi0.shape}")
    h, w = phi0.shape
    phi0 = np.ascontiguousarray(check_array(phi0, (h, w), "phi0", np.float32))
    roi = (0, 0, w, h) if roi is None else tuple(int(value) for value in roi)
    features = _check_features(features, densities.num_channels, roi)
    if features.shape[:2] != (h, w):
        raise ShapeError(f"expected shape ({h}, {w}, C) for `features`, got {features.shape}")
    phi = phi0 if phi_init is None else check_array(phi_init, (h, w), "phi_init", np.float32)
    num_iter = config.num_iter if num_iter is None else int(num_iter)
    phi, _, _ = _evolve(features, densities, roi, phi0, np.ascontiguousarray(phi), num_iter, config)
    return phi


# --------------------------------------------------------------------------- the cue


@dataclass(frozen=True)
class RegionRenderArrays:
    """What the region cue needs from a tracking render of one camera.

    Attributes
    ----------
    mask : (h, w) bool
        Silhouette of the model at the current pose in the region of interest.
    sdf : (h, w) float32
        Its signed distance Φ0, pixels, > 0 inside.
    points_model : (h, w, 3) float
        Rest-frame surface point seen at each pixel.
    segment_ids : (h, w) int
        Segment seen at each pixel, −1 outside.
    roi : (4,) int
        ``(x0, y0, x1, y1)`` in the full image, end exclusive.
    """

    mask: np.ndarray
    sdf: np.ndarray
    points_model: np.ndarray
    segment_ids: np.ndarray
    roi: tuple[int, int, int, int]


class RegionCue:
    """Region-based correspondences for one camera rig (Section IV).

    Holds, per camera, the densities of the last call: every call first runs
    ``num_iter_previous`` level-set iterations with them, then re-estimates the densities
    from that segmentation and runs ``num_iter`` more. In the first call of a new frame they
    are the previous frame's densities (Section IV-A); in later calls of the same frame they
    come from the same image at the previous pose. Also keeps the last segmentation Φ per
    camera (:meth:`segmentation`) and the features of the last image per camera, reused
    while later calls pass the same image pixels (the refinement rounds of one frame).

    With ``config.method == "lines"`` a call reads the stored densities along lines normal to
    the render's silhouette (:mod:`cuetrack.cues.contour_lines`) and keeps them for the whole
    frame; :meth:`new_frame` replaces them by those of the last call's silhouette. There is no
    segmentation (:meth:`segmentation` gives None).

    Parameters
    ----------
    config : RegionConfig, optional
    """

    def __init__(self, config: RegionConfig | None = None):
        self.config = RegionConfig() if config is None else config
        if not isinstance(self.config, RegionConfig):
            raise ConfigError(
                f"expected a RegionConfig for `config`, got {type(self.config).__name__}"
            )
        self._densities: dict[int, RegionDensities] = {}
        self._from_previous_frame: set[int] = set()
        self._segmentations: dict[int, tuple[np.ndarray, tuple[int, int, int, int]]] = {}
        self._features: dict[int, _FeatureCache] = {}
        # method "lines": per camera, the last step's (features, mask, hidden, roi, config), whose
        # densities become the stored ones when the next frame starts
        self._pending: dict[int, tuple] = {}

    def reset(self, camera_index: int | None = None) -> None:
        """Forget the stored densities and segmentations (all cameras, or one)."""
        if camera_index is None:
            self._densities.clear()
            self._segmentations.clear()
            self._from_previous_frame.clear()
            self._features.clear()
            self._pending.clear()
        else:
            self._densities.pop(int(camera_index), None)
            self._segmentations.pop(int(camera_index), None)
            self._from_previous_frame.discard(int(camera_index))
            self._features.pop(int(camera_index), None)
            self._pending.pop(int(camera_index), None)

    def _flush_pending(self, camera_index: int | None = None) -> None:
        """Method "lines": estimate the densities of the last step's silhouette (all cameras,
        or one) and store them."""
        indices = list(self._pending) if camera_index is None else [int(camera_index)]
        for c in indices:
            pending = self._pending.pop(c, None)
            if pending is not None:
                features, mask, hidden, roi, config = pending
                margin = config.lines_density_margin_px
                if margin > 0:
                    phi = signed_distance(mask)
                    if hidden is not None:
                        phi[hidden] = -1e3  # hidden pixels count as outside
                    self._densities[c] = _estimate_densities_apart(features, phi, config, roi, margin)
                else:
                    self._densities[c] = _estimate_densities(
                        features, _silhouette_partition(mask, hidden), config, roi
                    )

    def _image_features(self, camera_index: int, image: np.ndarray, roi) -> np.ndarray:
        """:func:`image_features`, reused across calls on the same image.

        The refinement loop calls :meth:`step` several times per frame with the same image and
        slightly different regions of interest. Features are computed for the region grown by
        ``_FEATURE_CACHE_GROWTH`` pixels and kept with a copy of the image pixels they depend
        on; a later call whose region lies inside and whose image agrees on those pixels
        reads them from there. Every feature depends only on the image within
        ``_feature_margin`` pixels of its pixel, so the values are those of a fresh
        computation (with ``denoise_per_grey_level``, one with the noise level of the cached
        region).
        """
        image = np.asarray(image)
        x0, y0, x1, y1 = roi
        cache = self._features.get(camera_index)
        if cache is not None and cache.matches(image, roi):
            fx0, fy0 = cache.roi[:2]
            features = np.ascontiguousarray(
                cache.features[y0 - fy0 : y1 - fy0, x0 - fx0 : x1 - fx0]
            )
            if not cache.finite:
                _check_finite_features(features)
            return features
        _check_roi(roi, _check_image(image).shape)
        height, width = image.shape[:2]
        grow = _FEATURE_CACHE_GROWTH
        big = (max(x0 - grow, 0), max(y0 - grow, 0), min(x1 + grow, width), min(y1 + grow, height))
        big_features = image_features(image, big, self.config)
        features = big_features[y0 - big[1] : y1 - big[1], x0 - big[0] : x1 - big[0]]
        margin = _feature_margin(self.config)
        crop = (
            max(big[0] - margin, 0),
            max(big[1] - margin, 0),
            min(big[2] + margin, width),
            min(big[3] + margin, height),
        )
        finite = bool(np.all(np.isfinite(big_features)))
        self._features[camera_index] = _FeatureCache(
            big,
            crop,
            image.shape,
            image.dtype,
            image[crop[1] : crop[3], crop[0] : crop[2]].copy(),
            big_features,
            finite,
        )
        features = np.ascontiguousarray(features)
        if not finite:
            _check_finite_features(features)
        return features

    def learn(self, camera_index: int, image: np.ndarray, render, occluded=None) -> bool:
        """Store the densities of a known silhouette (the first frame's given pose).

        Estimates the densities of Eq. 12 with the render's silhouette as the partition, so
        that the next frame starts, as every later one does, with a few iterations at the
        previous frame's densities (Section IV-A). ``occluded`` (ROI-sized bool, optional):
        pixels where something is known to hide the object, counted as outside, as in
        :meth:`step`. Returns False, storing nothing, when the silhouette is empty.
        """
        camera_index = int(camera_index)
        mask, sdf, _, _, roi = _unpack_render(render)
        mask = np.asarray(mask, dtype=bool)
        self._pending.pop(camera_index, None)
        if mask.size == 0 or not mask.any():
            return False
        features, phi, roi = self._features_and_phi0(camera_index, image, mask, sdf, roi)
        hidden = _hidden_pixels(occluded, mask.shape)
        if hidden is not None:
            phi = np.where(hidden, np.float32(-1.0), phi)
        self._densities[camera_index] = _estimate_densities(features, phi, self.config, roi)
        return True

    def _features_and_phi0(self, camera_index: int, image, mask, sdf, roi):
        """Features of the roi, Φ0 (the render's ``sdf``, or computed from its mask) and the
        checked roi."""
        roi = _check_roi(roi, np.shape(image))
        features = self._image_features(camera_index, image, roi)
        if mask.shape != features.shape[:2]:
            raise ShapeError(
                f"expected shape {features.shape[:2]} for `mask` (the roi), got {mask.shape}"
            )
        if sdf is None:
            sdf = signed_distance(mask)
        phi0 = np.ascontiguousarray(check_array(sdf, mask.shape, "sdf", np.float32))
        return features, phi0, roi

    def new_frame(self, object_motion: dict | None = None) -> None:
        """Mark the start of a new frame: the stored densities become the previous frame's.

        ``object_motion`` maps a camera index to the ``(dx, dy)`` pixels by which the object's
        silhouette is predicted to move in that camera; its stored densities are moved with
        it (:meth:`RegionDensities.with_inside_moved`). With ``method="lines"`` the stored
        densities are first estimated from the last step's silhouette.
        """
        self._flush_pending()
        for c, (dx, dy) in (object_motion or {}).items():
            if int(c) in self._densities and (dx or dy):
                self._densities[int(c)] = self._densities[int(c)].with_inside_moved(float(dx), float(dy))
        self._from_previous_frame = set(self._densities)

    def segmentation(self, camera_index: int) -> tuple[np.ndarray, tuple] | None:
        """The last segmentation of a camera: Φ (h, w) float32 (> 0 inside) and its roi."""
        return self._segmentations.get(int(camera_index))

    def densities(self, camera_index: int) -> RegionDensities | None:
        """The densities stored for a camera, or None."""
        self._flush_pending(camera_index)
        return self._densities.get(int(camera_index))

    def step(
        self, camera_index: int, image: np.ndarray, render, occluded=None
    ) -> tuple[Correspondences, dict]:
        """One refinement step: features, densities, level set, contour matching.

        Parameters
        ----------
        camera_index : int
            Camera of the image and render.
        image : (H, W) or (H, W, 3) numeric
            The camera's image, 0-255 scale.
        render : RegionRenderArrays or mapping or object with the same fields
            ``mask, sdf, points_model, segment_ids, roi`` of the model at the current pose
            (e.g. :class:`cuetrack.render.tracking.TrackingRender`); ``sdf`` None is
            computed from ``mask``.
        occluded : (h, w) bool, optional
            Pixels of the roi where something hides the object (an occlusion detector's
            map). There the image says nothing about the object's outline: the level set
            sees no region term (log p1/p2 = 0, so the shape prior and the curvature decide)
            and the densities count those pixels as outside. Not in the paper.

        Returns
        -------
        correspondences : Correspondences
            Cue ``"contour"``, weight 1 each, pixels in full-image coordinates.
        diagnostics : dict
            JSON-friendly scalars: ``num_contour``, ``mean_length`` (pixels), ``agreement``
            (IoU of the segmentation with the projected silhouette; low values mean the
            image disagrees with the pose), ``mean_abs_log_ratio`` (on the silhouette
            contour), ``previous_frame_densities``, ``roi`` and ``timings`` (seconds per
            stage). The segmentation itself: :meth:`segmentation`. A render with an empty
            silhouette gives no correspondences (``agreement`` None) and leaves the stored
            densities alone.
        """
        config = self.config
        camera_index = int(camera_index)
        if config.method == "lines":
            return self._step_lines(camera_index, image, render, occluded)
        mask, sdf, points_model, segment_ids, roi = _unpack_render(render)
        timings = {}
        mask = np.asarray(mask, dtype=bool)
        if mask.size == 0 or not mask.any():
            # the model is not visible in this camera: no contour, nothing to learn
            self._segmentations.pop(camera_index, None)
            empty = Correspondences.empty(camera_index, cue="contour")
            return empty, {
                "num_contour": 0,
                "mean_length": 0.0,
                "agreement": None,
                "mean_abs_log_ratio": 0.0,
                "previous_frame_densities": False,
                "roi": [int(v) for v in roi],
                "timings": timings,
            }
        start = time.perf_counter()
        features, phi0, roi = self._features_and_phi0(camera_index, image, mask, sdf, roi)
        timings["features"] = time.perf_counter() - start
        hidden = _hidden_pixels(occluded, mask.shape)

        def known_ratio():
            # the log-ratio arrays of one evolution: zero and known where the object is hidden
            if hidden is None:
                return None, None
            return np.zeros(mask.shape, np.float32), hidden.copy()

        start = time.perf_counter()
        phi = phi0
        kappa0 = _prior_curvature(phi0, config)  # phi0 is fixed for both evolutions below
        previous = self._densities.get(camera_index)
        from_previous_frame = camera_index in self._from_previous_frame
        self._from_previous_frame.discard(camera_index)
        if (
            previous is not None
            and previous.num_channels == features.shape[2]
            and config.num_iter_previous > 0
        ):
            # Section IV-A: a few iterations with the previous frame's densities first
            phi, _, _ = _evolve(
                features, previous, roi, phi0, phi, config.num_iter_previous, config,
                *known_ratio(), kappa0=kappa0,
            )
        timings["level_set_previous"] = time.perf_counter() - start

        start = time.perf_counter()
        partition = np.asarray(phi, np.float32)
        if hidden is not None:
            partition = np.where(hidden, np.float32(-1.0), partition)
        if previous is None and config.initial_density_margin > 0:
            margin = config.initial_density_margin * config.window_sigma
            densities = _estimate_densities_apart(features, partition, config, roi, margin)
        else:
            densities = _estimate_densities(features, partition, config, roi)
        timings["densities"] = time.perf_counter() - start

        start = time.perf_counter()
        phi, log_ratio, known = _evolve(
            features, densities, roi, phi0, phi, config.num_iter, config, *known_ratio(),
            kappa0=kappa0,
        )
        timings["level_set"] = time.perf_counter() - start
        self._densities[camera_index] = densities
        self._segmentations[camera_index] = (phi, tuple(int(v) for v in roi))

        start = time.perf_counter()
        correspondences = contour_correspondences(
            mask, phi0, points_model, segment_ids, phi, camera_index, roi, config
        )
        timings["matching"] = time.perf_counter() - start

        inside, outside = phi > 0, mask
        union = np.count_nonzero(inside | outside)
        iou = np.count_nonzero(inside & outside) / union if union else 1.0
        source = correspondences.info.get("source_pixels")
        if source is not None and len(source):
            local = source - np.array(roi[:2])
            measured = known if hidden is None else known & ~hidden
            ratios = log_ratio[local[:, 1], local[:, 0]][measured[local[:, 1], local[:, 0]]]
            mean_abs_ratio = float(np.mean(np.abs(ratios))) if ratios.size else 0.0
        else:
            mean_abs_ratio = 0.0
        lengths = correspondences.info.get("lengths", np.zeros(0))
        diagnostics = {
            "num_contour": len(correspondences),
            "mean_length": float(np.mean(lengths)) if len(lengths) else 0.0,
            "agreement": float(iou),
            "mean_abs_log_ratio": mean_abs_ratio,
            "previous_frame_densities": bool(
                from_previous_frame and previous is not None and config.num_iter_previous > 0
            ),
            "roi": [int(v) for v in roi],
            "timings": timings,
        }
        return correspondences, diagnostics

    def _step_lines(self, camera_index: int, image, render, occluded):
        """:meth:`step` with ``method="lines"`` (:mod:`cuetrack.cues.contour_lines`)."""
        from cuetrack.cues.contour_lines import line_correspondences

        config = self.config
        mask, _, points_model, segment_ids, roi = _unpack_render(render, with_sdf=False)
        mask = np.asarray(mask, dtype=bool)
        timings = {}
        diagnostics = {
            "num_contour": 0, "mean_length": 0.0, "agreement": None, "mean_abs_log_ratio": 0.0,
            "previous_frame_densities": False, "roi": [int(v) for v in roi], "timings": timings,
        }
        if mask.size == 0 or not mask.any():
            self._segmentations.pop(camera_index, None)
            return Correspondences.empty(camera_index, cue="contour"), diagnostics
        start = time.perf_counter()
        roi = _check_roi(roi, np.shape(image))
        features = self._image_features(camera_index, image, roi)
        if mask.shape != features.shape[:2]:
            raise ShapeError(
                f"expected shape {features.shape[:2]} for `mask` (the roi), got {mask.shape}"
            )
        points_model = np.asarray(points_model)
        segment_ids = np.asarray(segment_ids)
        if points_model.shape != mask.shape + (3,) or segment_ids.shape != mask.shape:
            raise ShapeError(
                f"expected `points_model` {mask.shape + (3,)} and `segment_ids` {mask.shape}, "
                f"got {points_model.shape} and {segment_ids.shape}"
            )
        if segment_ids.dtype.kind not in "iu":
            segment_ids = check_array(segment_ids, mask.shape, "segment_ids", np.int64)
        hidden = _hidden_pixels(occluded, mask.shape)
        timings["features"] = time.perf_counter() - start
        start = time.perf_counter()
        self._pending.pop(camera_index, None)
        densities = self._densities.get(camera_index)
        from_previous_frame = camera_index in self._from_previous_frame
        if densities is None or densities.num_channels != features.shape[2]:
            # no earlier frame: the render's silhouette is the best partition there is
            partition = _silhouette_partition(mask, hidden)
            densities = _estimate_densities(features, partition, config, roi)
            self._densities[camera_index] = densities
            from_previous_frame = False
        timings["densities"] = time.perf_counter() - start
        start = time.perf_counter()
        correspondences, stats = line_correspondences(
            mask, points_model, segment_ids, features, densities, camera_index, roi, config,
            hidden,
        )
        timings["matching"] = time.perf_counter() - start
        self._pending[camera_index] = (features, mask, hidden, roi, config)
        self._segmentations.pop(camera_index, None)
        lengths = correspondences.info.get("lengths", np.zeros(0))
        diagnostics.update(
            num_contour=len(correspondences),
            mean_length=float(np.mean(lengths)) if len(lengths) else 0.0,
            agreement=stats["agreement"],
            mean_abs_log_ratio=stats["mean_abs_log_ratio"],
            previous_frame_densities=bool(from_previous_frame),
        )
        return correspondences, diagnostics


#: Pixels by which the cached feature region extends the requested one on every side.
_FEATURE_CACHE_GROWTH = 16


def _feature_margin(config: RegionConfig) -> int:
    """Reach of :func:`image_features`: pixels of the image around a pixel its features read
    (the central differences, 1, plus the radius of OpenCV's Gaussian kernel for float images,
    size round(8 sigma + 1) made odd; the same again for the largest pre-smoothing)."""
    margin = 0
    if config.texture:
        margin += (int(np.rint(8.0 * config.texture_sigma + 1.0)) | 1) // 2 + 1
    if config.denoise_per_grey_level > 0:
        margin += (int(np.rint(8.0 * config.max_denoise_sigma + 1.0)) | 1) // 2
    return margin


@dataclass
class _FeatureCache:
    """Features of one image region and a copy of the image pixels they were computed from."""

    roi: tuple  # region of `features`
    crop: tuple  # region of `pixels` (roi grown by the feature margin, clipped)
    shape: tuple  # of the whole image
    dtype: np.dtype
    pixels: np.ndarray
    features: np.ndarray
    finite: bool  # no NaN or inf in `features`

    def matches(self, image: np.ndarray, roi) -> bool:
        if image.shape != self.shape or image.dtype != self.dtype:
            return False
        x0, y0, x1, y1 = roi
        fx0, fy0, fx1, fy1 = self.roi
        if not (fx0 <= x0 and fy0 <= y0 and x1 <= fx1 and y1 <= fy1):
            return False
        cx0, cy0, cx1, cy1 = self.crop
        return bool(np.array_equal(image[cy0:cy1, cx0:cx1], self.pixels))


def _check_finite_features(features: np.ndarray) -> None:
    if not np.all(np.isfinite(features)):
        raise InputError("expected finite values for `features`, got NaN or inf")


def _silhouette_partition(mask: np.ndarray, hidden: np.ndarray | None) -> np.ndarray:
    """Φ-like float32 partition of a render's silhouette: 1 inside, -1 outside and hidden."""
    partition = np.where(mask, np.float32(1.0), np.float32(-1.0))
    if hidden is not None:
        partition[hidden] = -1.0
    return partition


def _hidden_pixels(occluded, shape) -> np.ndarray | None:
    """``occluded`` as a bool array of the roi's ``shape``, or None when nothing is hidden."""
    if occluded is None:
        return None
    hidden = np.asarray(occluded, dtype=bool)
    if hidden.shape != shape:
        raise ShapeError(f"expected shape {shape} for `occluded` (the roi), got {hidden.shape}")
    return hidden if hidden.any() else None


def _unpack_render(render, with_sdf: bool = True):
    """``(mask, sdf, points_model, segment_ids, roi)`` of a render; ``sdf`` None without
    ``with_sdf`` (a lazily computed one is then not computed)."""
    names = ("mask", "sdf", "points_model", "segment_ids", "roi")
    try:
        if isinstance(render, dict):
            values = tuple(render[name] if with_sdf or name != "sdf" else None for name in names)
        else:
            values = tuple(
                getattr(render, name) if with_sdf or name != "sdf" else None for name in names
            )
    except (KeyError, AttributeError) as exc:
        raise InputError(
            f"expected `render` with fields {', '.join(names)}, got {type(render).__name__} "
            f"without {exc}"
        ) from exc
    return values
