"""Optical-flow cue: variational flow inside the object region and its confidence.

Paper Section III-A/B. The flow w = (u, v) between frames t and t+1 minimises Eq. (6),

    E(u, v) = ∫_Ω1 r(x) Ψ(|I1(x+w) − I0(x)|²) dx + γ ∫_Ω1 r(x) Ψ(|∇I1(x+w) − ∇I0(x)|²) dx
              + α ∫_Ω1 Ψ2(|∇u|² + |∇v|²) dx,

with Ψ(s²) = sqrt(s² + ε²), γ = 5, ε = 0.001, and either Ψ2 = Ψ, α = 50 (articulated
setting) or Ψ2(s²) = s², α = 800 (rigid setting); r(x) ∈ [0, 1] is the occlusion weight of
Eq. (7) and Ω1 the object region (a mask). The minimiser follows Brox et al. (ECCV 2004):
coarse-to-fine warping, an outer fixed point (warping / linearisation) and an inner fixed
point (lagged Ψ'), each linear system solved by red-black block SOR in compiled code
(:mod:`cuetrack.cues.flow_kernels`). Everything is computed in a region of interest around
the mask (the second image is read in that region plus a search margin), never the whole
frame.

The confidence of Eq. (8) is c(x) = β / (1 + e(x)), e(x) the integrand of Eq. (6) at the
solution averaged over a small window (with a texture factor and a factor for the distance to
the region's edge, see :class:`FlowConfig`); :func:`flow_correspondences` turns visible,
unoccluded vertices x into 2D-3D correspondences (x + w(x), X) weighted by c(x).

:func:`reference_flow` wraps OpenCV's DIS flow (and DIS followed by OpenCV's variational
refinement) on the same region of interest, for benchmarks.

Choices (measured on ``benchmarks/bench_flow.py``, 256 x 240 object regions):

- Grey values on the 0–255 scale, no rescaling; Ψ'(s²) = 1 / (2 sqrt(s² + ε²)) is the exact
  derivative, so the discrete equations are those of Eq. (6) as written. With this scaling
  the paper's α are near the best trade-off: for the quadratic setting α = 200 / 800 / 3200
  gave mean EPE 0.09 / 0.18 / 0.47 px on a textured rotating object but 2.8 / 0.25 / 0.19 px
  with an undetected occluder (r ≡ 1); robust α = 25 / 50 / 100 gave 0.10 / 0.14 / 0.22 px
  and 0.52 / 0.29 / 0.17 px with r from the occluder mask. ``FlowConfig`` keeps the paper's
  values; the tracker uses α = 200 (measured on whole sequences, see ``TrackerConfig.flow``).
- Grey value and gradient terms have separate penalisers, as Eq. (6) is printed.
- Pyramid factor 0.5 down to a region of at least 8 pixels (20 px motion needs ~5 levels),
  3 warps per level, 2 inner iterations, 6 red-black SOR sweeps with ω = 1.95: mean EPE
  0.175 / 0.346 / 0.094 px (textured / 20 px motion / occluder) against 0.147 / 0.249 /
  0.087 px fully converged (10 warps, 30 sweeps), at an eighth of the cost (~55 ms for a
  253 x 235 region on one core). With 10 sweeps, ω = 1.6 / 1.8 / 1.95 gave 0.25 / 0.21 /
  0.165 px on the textured case: with few sweeps a large ω propagates best.
- Domain: smoothness acts only between pairs of mask pixels, so the flow inside the mask is
  the minimiser of Eq. (6) restricted to Ω1; next to the mask the ROI holds a harmonic
  extension (for initialising finer levels and bilinear sampling near the border). The
  alternative, the whole ROI with zero data term outside the mask, was measured worse
  (mean EPE 0.19–0.23 px instead of 0.175 px, worse with a wider ROI).
- The harmonic extension is computed only in a band of ``extension_band`` = 3 pixels around
  the mask (pixels farther out keep the level's start value and are neither warped nor
  relaxed): on ``benchmarks/bench_flow.py`` the same mean EPE (±0.005 px, quadratic and robust)
  for 8 % less time with the benchmark's tight ROI (mask box + 4 px) and 16 % less with the
  tracker's (mask box + 16 px, initial flow, 3 levels: 64 → 54 ms).
- Known behaviour of Eq. (6) on Ω1: the natural boundary condition ∂w/∂n = 0 of the
  smoothness term bends non-translational motion near ∂Ω1; the mean EPE within 3 px of the
  boundary is ~0.6 px for a 3° rotation (0.05 px in the interior), decaying over ~25 px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from time import perf_counter

import cv2
import numpy as np

from cuetrack.correspondences import Correspondences
from cuetrack.cues import flow_kernels
from cuetrack.cues.noise_level import estimate_noise_level
from cuetrack.errors import ConfigError, InputError, ShapeError, check_array

__all__ = [
    "REFERENCE_METHODS",
    "FlowConfig",
    "FlowResult",
    "compute_flow",
    "flow_correspondences",
    "reference_flow",
    "to_grey",
    "translation_search",
]

# 5-point central difference, applied as a correlation.
_DERIVATIVE_KERNEL = np.array([1.0, -8.0, 0.0, 8.0, -1.0], dtype=np.float32) / 12.0
_IDENTITY_KERNEL = np.array([1.0], dtype=np.float32)


@dataclass(frozen=True, kw_only=True)
class FlowConfig:
    """Parameters of the variational flow of Eq. (6) and its confidence, Eq. (8).

    Attributes
    ----------
    gradient_weight : float
        γ of Eq. (6), weight of the gradient constancy term. Paper: 5.
    robust_smoothness : bool
        Ψ2 = Ψ (robust, articulated setting) if True; Ψ2(s²) = s² (quadratic, rigid setting)
        if False. Default False (rigid).
    smoothness_weight : float or None
        α of Eq. (6). None picks the paper's value: 50 (robust) or 800 (quadratic).
    clean_smoothness_weight : float or None
        α for a noise-free frame: the weight rises linearly with the noise level of frame t
        in the search window (:func:`~cuetrack.cues.noise_level.estimate_noise_level`, the
        estimate ``denoise_per_grey_level`` uses) from this value at level 0 to
        ``smoothness_weight`` at ``smoothness_noise_level`` grey values and stays there
        (:meth:`smoothness_for_noise`). None (default): ``smoothness_weight`` at every level,
        as in the paper. Not in the paper, see Notes.
    smoothness_noise_level : float
        Noise level (grey values) from which ``smoothness_weight`` applies in full; default
        11, where the tracker's noise-adaptive pre-smoothing starts to exceed
        ``presmoothing_sigma``.
    epsilon : float
        ε of Ψ(s²) = sqrt(s² + ε²). Paper: 0.001.
    confidence_scale : float or None
        β of Eq. (8). None picks the paper's value: 3 (robust) or 12 (quadratic).
    scale_factor : float
        Downsampling factor between pyramid levels, in (0, 1). Default 0.5 (Brox et al. use
        0.95 with one warp per level; 0.5 with a few warps per level is cheaper here).
    min_level_size : int
        Coarsest level: the region of interest's shorter side stays at least this many
        pixels. Default 8.
    max_levels : int
        At most this many pyramid levels (1 = no pyramid). Default 8.
    num_warps : int
        Outer fixed-point iterations (warps) per level. Default 3.
    finest_level_warps : int or None
        Warps at the finest level of a pyramid (one level: ``num_warps``), which costs about
        three quarters of the flow and starts from the converged coarser level; None:
        ``num_warps``. Default 2: against 3 (same machine, ``benchmarks/bench_flow.py``) the
        flow takes about 20 % less time and its endpoint error rises from 0.175 to 0.187 px
        (textured) and 0.351 to 0.391 px (large motion), under two fifths of DIS + variational
        refinement's. Two warps at every level shrink the capture range: an 18 px shift was
        then not recovered. 0: the finest level only interpolates the next coarser one's flow
        (its energy and confidence are still computed): in tracking with all cues at 640x480,
        the flow stage takes 29 instead of 40 ms (teabox-fast) and 25 instead of 36 ms
        (stereo-noise), the RBOT-style success rates at S = 1 / 2 / 3 / 4 are 96.9 / 95.9 /
        93.2 / 87.0 % against 97.2 / 95.9 / 94.1 / 86.5 % with 2; in the paper suite the teapot
        turntables went from 1.38 to 1.47 deg (clean) and 2.88 to 3.14 deg (50 % uniform
        noise); the other rigid experiments moved by at most 0.12 deg.
    num_inner : int
        Inner fixed-point iterations (lagged Ψ') per warp. Default 2.
    num_sor : int
        Red-black SOR sweeps per inner iteration. Default 6.
    sor_omega : float
        SOR relaxation factor ω in (0, 2). Default 1.95.
    presmoothing_sigma : float
        Standard deviation (pixels) of the Gaussian pre-smoothing of both images; 0 for none.
        Default 0.8.
    denoise_per_grey_level : float
        The pre-smoothing is at least this times the noise level of frame t's grey values in
        the search window, the region of interest grown by ``search_margin``
        (:func:`~cuetrack.cues.noise_level.estimate_noise_level`), up to ``max_denoise_sigma``
        pixels. 0 switches it off; default 0 (the tracker's default is
        in :class:`~cuetrack.tracking.config.TrackerConfig`). Not in the paper.
    max_denoise_sigma : float
        Upper bound of that noise-adaptive pre-smoothing, pixels; default 3.
    noise_level : float or None
        The frames' noise level, grey values, where it is known; it then replaces the estimate
        for the pre-smoothing and α (an image enlarged by interpolation hides its noise from
        the estimate). None, the default, measures it. Not in the paper.
    interpolation : {"bicubic", "bilinear"}
        Interpolation of the backward warp of the second image and its derivatives. Default
        "bicubic" (Catmull-Rom); bilinear doubles the error of a sub-pixel translation.
    warp_second_derivatives : bool
        Warp precomputed second derivatives of I1 (more accurate at the ROI border, slower) if
        True; otherwise differentiate the warped first derivatives (default).
    roi_margin : int
        Pixels added around the mask's bounding box to make the region of interest. Default 4.
    search_margin : int
        Pixels around the region of interest (plus the largest initial flow) in which the
        second image is read; motions leaving it count as out of frame (data term off).
        Default 32.
    texture_weight_scale : float
        κ of the texture factor τ(x) = λ_min / (λ_min + κ) that multiplies the confidence, with
        λ_min the smaller eigenvalue of the structure tensor of the pre-smoothed frame t
        (integration scale ``texture_weight_sigma``), in (grey value / pixel)²; 0 switches the
        factor off (the confidence of Eq. 8 alone). Default 100. Not in the paper, see Notes.
    texture_weight_sigma : float
        Integration scale of that structure tensor, pixels. Default 3.
    extension_band : int or None
        ROI pixels outside the mask within this many pixels of it (chessboard distance) hold the
        harmonic extension of the flow, updated with the mask pixels; farther ones keep the
        start value of the level (the initial flow, or the upsampled coarser level) and are not
        computed. The extension enters the mask's equations only through the warped second
        derivatives next to the boundary; the band serves those, the initialisation of the
        finer level and bilinear sampling next to the boundary. Default 3; None: the whole ROI (slower, the same flow
        inside the mask up to the initialisation near the boundary).
    energy_window_sigma : float
        e(x) of Eq. (8) is averaged over a Gaussian window of this standard deviation (pixels,
        mask pixels only) before c = β / (1 + e). 0: the integrand at the pixel alone, as in
        the paper. Not in the paper, see Notes.
    boundary_confidence_px : float
        The confidence is multiplied by d / (d + this), d the distance (pixels) to the edge of
        the mask, where the flow mixes the object's and the surroundings' motion. 0 switches
        the factor off. Not in the paper, see Notes.
    boundary_data_px : float
        r(x) is multiplied by clip((d − 1) / b, 0, 1), d the distance (pixels) of a mask pixel to
        the nearest pixel outside the mask and b this value (at most the deepest pixel's d − 1,
        so the deepest pixels keep the whole data term; a mask at most two pixels thick keeps
        it everywhere): the data term fades out over the mask's outer b pixels. Frame t's
        pixels there mix the object with what lies behind it (anti-aliasing, pre-smoothing, the
        gradient's stencil, a render a pixel or two off), and a static textured background then
        pulls the flow toward zero; the smoothness carries the interior's flow out to the edge
        instead. 0 switches it off (the paper). Not in the paper, see Notes.
    max_mask_pixels : int
        An object region Ω1 (``mask``) of more pixels is solved on frames shrunk (area
        averaging) so that it has about this many, and the flow, energy and confidence are
        interpolated back onto the full-resolution region of interest (the flow scaled up).
        The other parameters then apply at the shrunk scale, except κ of the texture factor,
        which follows the shrunk frames' steeper gradients. The flow's cost grows with the
        region's pixels, so this bounds it for close or high-resolution objects. 0: always at
        the frames' resolution. Not in the paper. Default 40 000 (a 200 x 200 px object): on
        teabox-fast at 1280x960 (object region 69 000 px) one flow with the tracker's settings
        took 65 instead of 100 ms, its median endpoint error against the model's motion 0.118
        instead of 0.096 px (20 000: 37 ms, 0.154 px), and tracking the 40 frames with all
        cues gave 0.17 deg mean rotation error either way. The 640x480 presets (object
        regions up to 26 000 px) are not affected; on the RBOT-style set only the tea box's
        closest frames (up to 41 000 px) are shrunk, by at most 1 %, and the success rates at
        S = 1 / 2 / 3 / 4 went from 98.2 / 97.0 / 94.7 / 88.3 to 98.2 / 97.0 / 94.5 / 88.0 %
        (one noisy frame each at S = 3 and 4).
    smooth_about_initial : bool
        With an ``initial_flow``, the smoothness term penalises the gradient of the flow minus
        the initial flow (resampled to each level) rather than of the flow itself, so that the
        flow is smoothed toward the start's structure instead of toward a constant. A constant
        start gives the same flow either way. Not in the paper; see Notes. Default False (the
        tracker's second flow pass turns it on, ``TrackerConfig.flow_second_pass``).

    Notes
    -----
    Grey values are expected on the 0–255 scale, for which the paper's constants are set.
    The data terms use separate penalisers for grey value and gradient, as Eq. (6) is
    written in the paper (Brox et al. 2004 put both under one Ψ).

    Texture factor: where the image has no structure in two directions the flow is the
    smoothness fill-in, not a measurement, yet Eq. (8) gives it a high confidence (the data
    term is met by any flow there). On a smooth, lightly textured teapot under a fixed light
    the fill-in follows the static shading and underestimates the rotation by ~25 %; weighted
    like measurements, those pixels outvote the contour. With τ (κ = 100, σ = 3) the
    tracker's mean rotation error over 60 frames went from 9.9° to 1.4° (teapot turntable) and
    4.3° to 0.4° (toy car), textured objects unchanged (tea box 0.73° / 0.64°).

    Smoothness about the initial flow: first-order smoothness penalises the gradient of the
    flow, which for a rigid motion is the rotation (and the change of depth); where the data
    term is weak it shrinks that part toward a translation. On the RBOT-style toy car (100
    frames, S = 4, pairs started at the true pose) the flow's motion minus its mean over the
    object was 0.71 of the true one (0.72 noisy, 0.59 occlusion variant), though its mean
    was right (ratio 1.00), and the pose solved from the flow alone captured a median 0.83 of
    the true rotation (0.62 noisy, 0.55 occlusion). Started from the model flow of the SIFT
    pose and smoothed about it: 0.96 of the motion, 0.96 of the rotation (regular variant).
    On a weakly textured disc turning by 6° and zooming by 6 % (``test_flow``), started from
    0.8 times the true flow: 0.54 of the motion minus its mean plainly, 0.98 about the start.
    Where the image says little, though, a flow smoothed about a wrong start keeps its error:
    the tracker uses it only in its second flow pass, checked against the silhouettes
    (``TrackerConfig.flow_second_pass``).

    Smoothness on clean frames (``clean_smoothness_weight``): α trades the data term's noise
    against that shrinking of the rotation. On a clean frame the data term can be trusted, and a
    smaller α keeps more of the rotation, most where the image has little structure along the
    motion, as under motion blur. Flow-only steps from the true pose of the frame before
    (``benchmarks/bench_one_frame.py --objects teapot tea_box spot toy_car --variants a_regular
    --every 4 --motion-blur 0.5 --cues flow --set flow.clean_smoothness_weight=null``: the
    RBOT-style set written at every 4th frame, about 10° per step, with the shutter open half
    the frame interval; 24 steps), median rotation error, teapot / tea box / spot / toy car:
    4.09 / 2.24 / 2.91 / 1.98° at α = 200, 3.52 / 1.86 / 1.67 / 1.38° at the clean weight (mean
    5.03 / 5.63 / 5.76 / 2.02 -> 4.74 / 4.55 / 5.04 / 1.70°). α = 50 went further in a like run
    but failed more frames in tracking (the RBOT-style development set: 106 against 93 at α =
    100). Under noise the smaller α was worse (held-out objects' noisy variant at S = 4: 69.8 ->
    64.6 % with α = 100 throughout), hence the ramp back to ``smoothness_weight`` with the noise
    level. On a plain textured disc turning by 5° (100 px, blurred-noise texture of contrast 30)
    α = 200 was as good or better (mean EPE 0.082 against 0.092 px at 100): the gain comes from
    objects, whose texture is weak along some directions and whose edges meet a static
    background. The tracker's measurements are in
    :class:`~cuetrack.tracking.config.TrackerConfig` (``flow``).

    Fading the data term at the mask's edge (``boundary_data_px``): frame t's pixels along the
    edge of Ω1 carry some of what lies behind the object. Where that is a static, textured
    background, the data term there is met best by zero motion, and the smoothness carries
    that pull into a weakly textured interior. On the RBOT-style banana (yellow, 4 cm thick,
    over the background photograph's cup rim), frame pairs started at the true pose, the
    pose solved from the flow alone was 5.05° off on average (16 pairs, 0.91 of the motion)
    and 1.92° with b = 4, 1.00° with the data term cut hard at 4 px; on textured objects,
    whose edges carry real information, it cost a little (toy car 0.45 -> 0.53°, spot 0.16 ->
    0.22°, duck 0.83 -> 0.90°; the hard cut 0.65 / 0.31 / 1.10°). ``benchmarks/bench_flow.py``
    at α = 200, mean EPE: textured 0.119 -> 0.098 px, a thin weakly textured bar gliding over a
    static background 0.131 -> 0.041 px, the other cases within 0.06 px. The tracker uses b = 4
    for rigid models (``TrackerConfig.flow``, where the tracking measurements are).

    Energy window and boundary factor: the integrand of Eq. (6) at one pixel, the paper's e(x),
    says little about that pixel's flow error; its average over a small window says more.
    Pearson correlation of c with the true endpoint error (``benchmarks/bench_flow.py``,
    quadratic setting), pixel energy without the boundary factor -> window σ = 4 with d0 = 6:
    textured -0.24 -> -0.32, homogeneous + noise +0.04 -> -0.39, large motion -0.03 -> -0.18,
    occluder with r(x) -0.20 -> -0.28, undetected occluder -0.31 -> -0.34. Either alone helps
    less (σ = 4 alone: homogeneous +0.15; d0 = 6 alone: -0.13). In the robust setting the
    undetected occluder stays positive (+0.62): the flow follows the occluder at low energy,
    which no local measure can see (occlusion detection is for that). The factors also lower the
    flow's weight against the contour (mean c about 30 % lower). Tracker, all cues, RBOT-style
    set (4 objects x 4 variants, 640x512) at S = 1 / 2 / 3 / 4: 94.7 / 91.1 / 87.0 / 81.2 % ->
    95.2 / 92.4 / 87.0 / 84.0 % (40 frames), 96.5 / 94.1 / 88.6 / 79.7 % -> 96.7 / 94.5 / 88.8 /
    82.6 % (100 frames).
    """

    gradient_weight: float = 5.0
    robust_smoothness: bool = False
    smoothness_weight: float | None = None
    clean_smoothness_weight: float | None = None
    smoothness_noise_level: float = 11.0
    epsilon: float = 0.001
    confidence_scale: float | None = None
    scale_factor: float = 0.5
    min_level_size: int = 8
    max_levels: int = 8
    num_warps: int = 3
    finest_level_warps: int | None = 2
    num_inner: int = 2
    num_sor: int = 6
    sor_omega: float = 1.95
    presmoothing_sigma: float = 0.8
    denoise_per_grey_level: float = 0.0
    max_denoise_sigma: float = 3.0
    noise_level: float | None = None
    interpolation: str = "bicubic"
    warp_second_derivatives: bool = False
    roi_margin: int = 4
    search_margin: int = 32
    texture_weight_scale: float = 100.0
    texture_weight_sigma: float = 3.0
    extension_band: int | None = 3
    energy_window_sigma: float = 4.0
    boundary_confidence_px: float = 6.0
    boundary_data_px: float = 0.0
    max_mask_pixels: int = 40_000
    smooth_about_initial: bool = False

    def __post_init__(self):
        if self.smoothness_weight is None:
            object.__setattr__(self, "smoothness_weight", 50.0 if self.robust_smoothness else 800.0)
        if self.confidence_scale is None:
            object.__setattr__(self, "confidence_scale", 3.0 if self.robust_smoothness else 12.0)
        positive = {
            "smoothness_weight": self.smoothness_weight,
            "epsilon": self.epsilon,
            "confidence_scale": self.confidence_scale,
        }
        if self.clean_smoothness_weight is not None:
            positive["clean_smoothness_weight"] = self.clean_smoothness_weight
            positive["smoothness_noise_level"] = self.smoothness_noise_level
        for name, value in positive.items():
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"expected a finite value > 0 for `{name}`, got {value!r}")
        if not (
            isinstance(self.gradient_weight, (int, float))
            and math.isfinite(self.gradient_weight)
            and self.gradient_weight >= 0
        ):
            raise ConfigError(
                f"expected a finite value >= 0 for `gradient_weight`, got {self.gradient_weight!r}"
            )
        if not (0.0 < self.scale_factor < 1.0):
            raise ConfigError(
                f"expected a value in (0, 1) for `scale_factor`, got {self.scale_factor!r}"
            )
        if not (0.0 < self.sor_omega < 2.0):
            raise ConfigError(f"expected a value in (0, 2) for `sor_omega`, got {self.sor_omega!r}")
        for name in (
            "presmoothing_sigma",
            "denoise_per_grey_level",
            "max_denoise_sigma",
            "texture_weight_scale",
            "energy_window_sigma",
            "boundary_confidence_px",
            "boundary_data_px",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"expected a finite value >= 0 for `{name}`, got {value!r}")
        if self.noise_level is not None and not (
            isinstance(self.noise_level, (int, float)) and math.isfinite(self.noise_level)
            and self.noise_level >= 0
        ):
            raise ConfigError(f"expected None or a finite value >= 0 for `noise_level`, got {self.noise_level!r}")
        value = self.texture_weight_sigma
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ConfigError(f"expected a finite value > 0 for `texture_weight_sigma`, got {value!r}")
        if self.extension_band is not None and (
            isinstance(self.extension_band, bool)
            or not isinstance(self.extension_band, (int, np.integer))
            or self.extension_band < 1
        ):
            raise ConfigError(
                f"expected None or an integer >= 1 for `extension_band`, got {self.extension_band!r}"
            )
        counts = {
            "min_level_size": (self.min_level_size, 2),
            "max_levels": (self.max_levels, 1),
            "num_warps": (self.num_warps, 1),
            "finest_level_warps": (self.num_warps if self.finest_level_warps is None else self.finest_level_warps, 0),
            "num_inner": (self.num_inner, 1),
            "num_sor": (self.num_sor, 1),
            "roi_margin": (self.roi_margin, 0),
            "search_margin": (self.search_margin, 0),
            "max_mask_pixels": (self.max_mask_pixels, 0),
        }
        for name, (value, lowest) in counts.items():
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, np.integer))
                or value < lowest
            ):
                raise ConfigError(f"expected an integer >= {lowest} for `{name}`, got {value!r}")
        if not isinstance(self.warp_second_derivatives, (bool, np.bool_)):
            raise ConfigError(
                f"expected a bool for `warp_second_derivatives`, got {self.warp_second_derivatives!r}"
            )
        if not isinstance(self.smooth_about_initial, (bool, np.bool_)):
            raise ConfigError(
                f"expected a bool for `smooth_about_initial`, got {self.smooth_about_initial!r}"
            )
        if not isinstance(self.robust_smoothness, (bool, np.bool_)):
            raise ConfigError(
                f"expected a bool for `robust_smoothness`, got {self.robust_smoothness!r}"
            )
        if self.interpolation not in ("bicubic", "bilinear"):
            raise ConfigError(
                f"expected 'bicubic' or 'bilinear' for `interpolation`, got {self.interpolation!r}"
            )

    def smoothness_for_noise(self, noise_level: float) -> float:
        """α for a frame with this noise level (grey values): ``smoothness_weight``, or with
        ``clean_smoothness_weight`` the linear ramp between the two up to
        ``smoothness_noise_level``."""
        if self.clean_smoothness_weight is None:
            return float(self.smoothness_weight)
        ramp = min(max(noise_level, 0.0) / self.smoothness_noise_level, 1.0)
        clean = float(self.clean_smoothness_weight)
        return clean + ramp * (float(self.smoothness_weight) - clean)


@dataclass(frozen=True)
class FlowResult:
    """Flow on a region of interest with its energy density and confidence.

    All arrays cover the region of interest ``roi`` only, not the whole frame: ROI pixel
    ``(row, col)`` is frame pixel ``(y0 + row, x0 + col)``.

    Attributes
    ----------
    flow : (h, w, 2) float
        Displacement from frame t to t+1 in pixels, ``[..., 0] = u`` (x). Inside ``mask`` the
        minimiser of Eq. (6); within ``FlowConfig.extension_band`` pixels outside it a smooth
        (harmonic) extension, farther out the start value of the finest level; not a measurement.
    roi : tuple of int
        ``(x0, y0, x1, y1)``, end exclusive, frame pixels.
    mask : (h, w) bool
        The integration domain Ω1 inside the region of interest.
    energy_density : (h, w) float
        e(x) of Eq. (8); NaN outside ``mask``, +inf where x + w(x) leaves the frame.
    confidence : (h, w) float
        c(x) = β / (1 + ē(x)) (Eq. 8), ē the energy density averaged over a window
        (``FlowConfig.energy_window_sigma``; e itself when 0), times the texture factor τ(x)
        (1 when ``FlowConfig.texture_weight_scale`` is 0) and the boundary factor d / (d + d0)
        (``FlowConfig.boundary_confidence_px``); 0 outside ``mask`` and where x + w(x) leaves
        the frame.
    image_shape : tuple of int
        ``(H, W)`` of the frames.
    timings : dict
        Seconds spent in ``"preprocess"``, ``"solve"``, ``"energy"`` and ``"total"``.
    num_levels : int
        Pyramid levels used.
    texture_weight : (h, w) float or None
        τ(x) in [0, 1), the factor of ``confidence`` beyond Eq. (8); None when switched off.
    smoothness_weight : float or None
        The α the flow was solved with (:meth:`FlowConfig.smoothness_for_noise`).
    """

    flow: np.ndarray
    roi: tuple
    mask: np.ndarray
    energy_density: np.ndarray
    confidence: np.ndarray
    image_shape: tuple
    timings: dict = field(default_factory=dict)
    num_levels: int = 1
    texture_weight: np.ndarray | None = None
    smoothness_weight: float | None = None

    def full_flow(self, fill: float = np.nan) -> np.ndarray:
        """The flow as a full-frame ``(H, W, 2)`` array, ``fill`` outside the mask."""
        out = np.full(tuple(self.image_shape) + (2,), fill, dtype=np.float64)
        x0, y0, x1, y1 = self.roi
        region = out[y0:y1, x0:x1]
        region[self.mask] = self.flow[self.mask]
        return out

    def full_confidence(self) -> np.ndarray:
        """c(x) as a full-frame ``(H, W)`` array, 0 outside the mask."""
        out = np.zeros(tuple(self.image_shape), dtype=np.float64)
        x0, y0, x1, y1 = self.roi
        out[y0:y1, x0:x1] = self.confidence
        return out


def to_grey(image, name: str = "image") -> np.ndarray:
    """Grey values as float32 on the input's scale (0–255 expected).

    Parameters
    ----------
    image : (H, W) or (H, W, C) array, C in 1, 3, 4
        uint8 or float; colour channels in RGB order, weights 0.299, 0.587, 0.114.

    Returns
    -------
    (H, W) float32
    """
    array = np.asarray(image)
    if array.dtype.kind not in "uif" or array.dtype == bool:
        raise ShapeError(f"expected a numeric image for `{name}`, got dtype {array.dtype}")
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[..., 0]
    if array.ndim == 3 and array.shape[2] in (3, 4):
        colour = array[..., :3].astype(np.float32)
        grey = 0.299 * colour[..., 0] + 0.587 * colour[..., 1] + 0.114 * colour[..., 2]
    elif array.ndim == 2:
        grey = array.astype(np.float32)
    else:
        raise ShapeError(f"expected shape (H, W) or (H, W, 1|3|4) for `{name}`, got {array.shape}")
    if not np.all(np.isfinite(grey)):
        raise InputError(f"expected finite values for `{name}`, got NaN or inf")
    return np.ascontiguousarray(grey, dtype=np.float32)


def _check_roi(roi, shape) -> tuple:
    height, width = shape
    try:
        x0, y0, x1, y1 = (round(float(value)) for value in roi)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"expected (x0, y0, x1, y1) for `roi`, got {roi!r}") from exc
    if not (0 <= x0 < x1 <= width and 0 <= y0 < y1 <= height):
        raise InputError(
            f"expected 0 <= x0 < x1 <= {width} and 0 <= y0 < y1 <= {height} for `roi`, got {(x0, y0, x1, y1)}"
        )
    return x0, y0, x1, y1


def _boundary_data_factor(mask: np.ndarray, width: float) -> np.ndarray:
    """(h, w) float32: clip((d - 1) / b, 0, 1) on the mask (d its pixels' distance to the
    outside, b = min(width, deepest d - 1), so the deepest pixels keep the whole data term;
    all ones for a mask no more than two pixels thick), 1 outside it
    (``FlowConfig.boundary_data_px``)."""
    # the roi's own border (clipped at the frame) is no edge of the object
    inside = cv2.distanceTransform(
        np.pad(mask.astype(np.uint8), 1, constant_values=1), cv2.DIST_L2, cv2.DIST_MASK_5
    )[1:-1, 1:-1]
    deepest = float(inside[mask].max()) if mask.any() else 0.0
    width = min(float(width), deepest - 1.0)
    if width <= 0:
        return np.ones(mask.shape, np.float32)
    factor = np.clip((inside - 1.0) / np.float32(width), 0.0, 1.0).astype(np.float32)
    factor[~mask] = 1.0
    return factor


def _region_of_interest(mask, margin, shape) -> tuple:
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    height, width = shape
    return (
        max(int(cols[0]) - margin, 0),
        max(int(rows[0]) - margin, 0),
        min(int(cols[-1]) + 1 + margin, width),
        min(int(rows[-1]) + 1 + margin, height),
    )


def _derivatives(image, second: bool = True):
    """First and (if ``second``) second derivatives (5-point stencils), edge-replicated borders."""
    border = cv2.BORDER_REPLICATE
    dx = cv2.sepFilter2D(image, cv2.CV_32F, _DERIVATIVE_KERNEL, _IDENTITY_KERNEL, borderType=border)
    dy = cv2.sepFilter2D(image, cv2.CV_32F, _IDENTITY_KERNEL, _DERIVATIVE_KERNEL, borderType=border)
    if not second:
        return dx, dy, None, None, None
    dxx = cv2.sepFilter2D(dx, cv2.CV_32F, _DERIVATIVE_KERNEL, _IDENTITY_KERNEL, borderType=border)
    dxy = cv2.sepFilter2D(dx, cv2.CV_32F, _IDENTITY_KERNEL, _DERIVATIVE_KERNEL, borderType=border)
    dyy = cv2.sepFilter2D(dy, cv2.CV_32F, _IDENTITY_KERNEL, _DERIVATIVE_KERNEL, borderType=border)
    return dx, dy, dxx, dxy, dyy


@dataclass
class _Level:
    """One pyramid level: search-grid images and the ROI sub-grid."""

    scale_x: float
    scale_y: float
    offset_x: int
    offset_y: int
    width: int
    height: int
    channels1: np.ndarray  # (H1, W1, 3 or 6) float32
    image0: np.ndarray  # (h, w) float32
    image0_x: np.ndarray
    image0_y: np.ndarray
    mask: np.ndarray  # (h, w) bool
    data_weight: np.ndarray  # (h, w) float64
    active: np.ndarray  # (h, w) bool: mask plus the band of the harmonic extension


def _level_positions(level: _Level, roi_offset_x: float, roi_offset_y: float):
    """Full-resolution ROI coordinates of this level's ROI pixel centres, (h, w) each."""
    cols = (level.offset_x + np.arange(level.width) + 0.5) / level.scale_x - 0.5 - roi_offset_x
    rows = (level.offset_y + np.arange(level.height) + 0.5) / level.scale_y - 0.5 - roi_offset_y
    map_x, map_y = np.meshgrid(cols.astype(np.float32), rows.astype(np.float32))
    return map_x, map_y


def _resample_flow(flow_u, flow_v, map_x, map_y, scale_x, scale_y):
    """Bilinear resampling of a flow field at (map_x, map_y), rescaled to the new level."""
    u = cv2.remap(
        flow_u.astype(np.float32), map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    v = cv2.remap(
        flow_v.astype(np.float32), map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    return u.astype(np.float64) * scale_x, v.astype(np.float64) * scale_y


def _active_pixels(mask: np.ndarray, band: int | None) -> np.ndarray:
    """The mask and the ROI pixels within ``band`` pixels of it (chessboard distance); all
    pixels when ``band`` is None."""
    if band is None:
        return np.ones(mask.shape, dtype=np.bool_)
    size = 2 * int(band) + 1
    grown = cv2.dilate(mask.astype(np.uint8), np.ones((size, size), np.uint8))
    return np.ascontiguousarray(grown.astype(bool))


def _build_pyramid(grey0, grey1, mask_search, weight_search, roi_in_search, roi_size, config):
    """Levels from fine (index 0) to coarse, each with images on the search grid."""
    search_height, search_width = grey0.shape
    roi_x, roi_y = roi_in_search
    roi_width, roi_height = roi_size
    level_sizes = [(search_width, search_height)]
    while len(level_sizes) < config.max_levels:
        width, height = level_sizes[-1]
        new_width = max(round(width * config.scale_factor), 1)
        new_height = max(round(height * config.scale_factor), 1)
        scale = min(new_width / search_width * roi_width, new_height / search_height * roi_height)
        if scale < config.min_level_size:
            break
        level_sizes.append((new_width, new_height))
    aliasing_sigma = 0.6 * math.sqrt(1.0 / config.scale_factor**2 - 1.0)
    levels = []
    image0, image1 = grey0, grey1
    for index, (width, height) in enumerate(level_sizes):
        if index > 0:
            image0 = cv2.resize(
                cv2.GaussianBlur(image0, (0, 0), aliasing_sigma, borderType=cv2.BORDER_REPLICATE),
                (width, height),
                interpolation=cv2.INTER_LINEAR,
            )
            image1 = cv2.resize(
                cv2.GaussianBlur(image1, (0, 0), aliasing_sigma, borderType=cv2.BORDER_REPLICATE),
                (width, height),
                interpolation=cv2.INTER_LINEAR,
            )
        scale_x = width / search_width
        scale_y = height / search_height
        first_x = (roi_x + 0.5) * scale_x - 0.5
        last_x = (roi_x + roi_width - 0.5) * scale_x - 0.5
        first_y = (roi_y + 0.5) * scale_y - 0.5
        last_y = (roi_y + roi_height - 0.5) * scale_y - 0.5
        offset_x = max(math.floor(first_x + 1e-9), 0)
        offset_y = max(math.floor(first_y + 1e-9), 0)
        end_x = min(math.ceil(last_x - 1e-9), width - 1)
        end_y = min(math.ceil(last_y - 1e-9), height - 1)
        sub = (slice(offset_y, end_y + 1), slice(offset_x, end_x + 1))
        if index == 0:
            mask = mask_search[sub].copy()
            data_weight = weight_search[sub].astype(np.float64)
        else:
            area = cv2.resize(
                mask_search.astype(np.float32), (width, height), interpolation=cv2.INTER_AREA
            )
            mask = area[sub] >= 0.5
            data_weight = cv2.resize(weight_search, (width, height), interpolation=cv2.INTER_AREA)[
                sub
            ]
            data_weight = data_weight.astype(np.float64)
        dx0, dy0, _, _, _ = _derivatives(image0, second=False)
        dx1, dy1, dxx1, dxy1, dyy1 = _derivatives(image1, second=config.warp_second_derivatives)
        if config.warp_second_derivatives:
            channels1 = np.ascontiguousarray(
                np.stack([image1, dx1, dy1, dxx1, dxy1, dyy1], axis=-1)
            )
        else:
            channels1 = np.ascontiguousarray(np.stack([image1, dx1, dy1], axis=-1))
        levels.append(
            _Level(
                scale_x=scale_x,
                scale_y=scale_y,
                offset_x=offset_x,
                offset_y=offset_y,
                width=end_x + 1 - offset_x,
                height=end_y + 1 - offset_y,
                channels1=channels1,
                image0=np.ascontiguousarray(image0[sub]),
                image0_x=np.ascontiguousarray(dx0[sub]),
                image0_y=np.ascontiguousarray(dy0[sub]),
                mask=np.ascontiguousarray(mask),
                data_weight=np.ascontiguousarray(data_weight),
                active=_active_pixels(mask, config.extension_band),
            )
        )
    return levels


def _check_images(image0, image1):
    grey0 = np.asarray(image0)
    grey1 = np.asarray(image1)
    if grey0.shape != grey1.shape:
        raise ShapeError(
            f"expected `image1` of the shape of `image0` {grey0.shape}, got {grey1.shape}"
        )
    if grey0.ndim not in (2, 3):
        raise ShapeError(f"expected shape (H, W) or (H, W, C) for `image0`, got {grey0.shape}")
    return grey0.shape[:2]


def compute_flow(
    image0,
    image1,
    mask=None,
    weights=None,
    roi=None,
    config: FlowConfig = FlowConfig(),
    initial_flow=None,
) -> FlowResult:
    """Variational optical flow from ``image0`` to ``image1`` inside the object region, Eq. (6).

    Parameters
    ----------
    image0, image1 : (H, W) or (H, W, C) array
        Frames t and t+1, uint8 or float on the 0–255 scale; colour is converted to grey.
    mask : (H, W) bool, optional
        Object region Ω1 in frame t; the energy is integrated only there. Default: all of
        ``roi`` (or of the frame if ``roi`` is None too).
    weights : (H, W) float in [0, 1], optional
        r(x) of Eq. (7), weight of the data term (0 at occluded pixels). Default 1.
    roi : (x0, y0, x1, y1), optional
        Region of interest (end exclusive). Default: the mask's bounding box grown by
        ``config.roi_margin``.
    config : FlowConfig
    initial_flow : (H, W, 2) or (h, w, 2) float, optional
        Start value (e.g. the flow predicted from the previous pose), full frame or ROI-sized;
        it initialises the coarsest level.

    Returns
    -------
    FlowResult
        Flow, energy density and confidence on the region of interest.

    Notes
    -----
    Discretisation: smoothness couples only pairs of mask pixels, so inside the mask the flow
    is the minimiser of Eq. (6) restricted to Ω1 (natural boundary conditions on ∂Ω1); ROI
    pixels within ``extension_band`` of the mask get a harmonic extension (it enters the mask's
    equations only through the warped second derivatives next to the boundary). Where x + w(x)
    leaves the frame (or the search window) the data term is switched off during the solve.
    Pre-smoothing (``presmoothing_sigma``, raised under noise by ``denoise_per_grey_level``),
    anti-aliased pyramid (σ = 0.6 sqrt(1/f² − 1) per step of factor f, masks by area coverage
    ≥ 0.5, r(x) by area average), 5-point derivative stencils, Catmull-Rom warping of I1 and
    its first derivatives (second derivatives by central differences of the warped ones unless
    ``warp_second_derivatives``). An object region of more than ``max_mask_pixels`` pixels is
    solved on shrunk frames and its fields interpolated back.
    """
    time_start = perf_counter()
    shape = _check_images(image0, image1)
    height, width = shape
    if mask is None:
        mask_full = None
    else:
        mask_full = np.asarray(mask)
        if mask_full.shape != shape:
            raise ShapeError(f"expected shape {shape} for `mask`, got {mask_full.shape}")
        mask_full = mask_full.astype(bool)
    if roi is None:
        if mask_full is None:
            roi = (0, 0, width, height)
        else:
            if not mask_full.any():
                raise InputError("expected at least one True pixel in `mask`, got an empty mask")
            roi = _region_of_interest(mask_full, config.roi_margin, shape)
    x0, y0, x1, y1 = _check_roi(roi, shape)
    roi = (x0, y0, x1, y1)
    roi_height, roi_width = y1 - y0, x1 - x0
    if mask_full is None:
        mask_roi = np.ones((roi_height, roi_width), dtype=bool)
    else:
        mask_roi = mask_full[y0:y1, x0:x1]
        if not mask_roi.any():
            raise InputError(f"expected `mask` pixels inside `roi` {roi}, got none")
    if weights is None:
        weight_roi = np.ones((roi_height, roi_width), dtype=np.float32)
    else:
        weight_full = check_array(weights, shape, "weights")
        if np.any(weight_full < 0) or np.any(weight_full > 1):
            raise InputError("expected values in [0, 1] for `weights`, got values outside")
        weight_roi = weight_full[y0:y1, x0:x1].astype(np.float32)
    if config.boundary_data_px > 0:
        weight_roi = weight_roi * _boundary_data_factor(mask_roi, config.boundary_data_px)
    flow_start = None
    if initial_flow is not None:
        initial = np.asarray(initial_flow, dtype=np.float64)
        if initial.shape == (height, width, 2):
            flow_start = initial[y0:y1, x0:x1]
        elif initial.shape == (roi_height, roi_width, 2):
            flow_start = initial
        else:
            raise ShapeError(
                f"expected shape {(height, width, 2)} or {(roi_height, roi_width, 2)} for `initial_flow`, "
                f"got {initial.shape}"
            )
        if not np.all(np.isfinite(flow_start)):
            raise InputError("expected finite values for `initial_flow`, got NaN or inf")
        flow_start = np.ascontiguousarray(flow_start)

    mask_pixels = int(np.count_nonzero(mask_roi))
    if config.max_mask_pixels and mask_pixels > config.max_mask_pixels:
        scale = math.sqrt(config.max_mask_pixels / mask_pixels)
        return _compute_flow_shrunk(
            image0, image1, mask_roi, weight_roi, roi, flow_start, config, scale, time_start
        )

    # Search window: the ROI plus the motion margin, clipped to the frame.
    margin = config.search_margin
    if flow_start is not None and mask_roi.any():
        margin += math.ceil(np.abs(flow_start[mask_roi]).max())
    sx0, sy0 = max(x0 - margin, 0), max(y0 - margin, 0)
    sx1, sy1 = min(x1 + margin, width), min(y1 + margin, height)
    grey0 = to_grey(np.asarray(image0)[sy0:sy1, sx0:sx1], "image0")
    grey1 = to_grey(np.asarray(image1)[sy0:sy1, sx0:sx1], "image1")
    # noise level of the whole search window: a thin part's region of interest is mostly edges
    noise = 0.0 if config.noise_level is None else float(config.noise_level)
    if config.noise_level is None and (
        config.denoise_per_grey_level > 0 or config.clean_smoothness_weight is not None
    ):
        noise = estimate_noise_level(grey0)
    alpha = config.smoothness_for_noise(noise)
    adaptive = min(config.denoise_per_grey_level * noise, config.max_denoise_sigma)
    sigma = max(config.presmoothing_sigma, adaptive)
    if sigma > 0:
        grey0 = cv2.GaussianBlur(grey0, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
        grey1 = cv2.GaussianBlur(grey1, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    mask_search = np.zeros(grey0.shape, dtype=bool)
    mask_search[y0 - sy0 : y1 - sy0, x0 - sx0 : x1 - sx0] = mask_roi
    # r = 1 around the ROI so that coarse levels average only the given weights near its border.
    weight_search = np.ones(grey0.shape, dtype=np.float32)
    weight_search[y0 - sy0 : y1 - sy0, x0 - sx0 : x1 - sx0] = weight_roi
    roi_in_search = (x0 - sx0, y0 - sy0)
    levels = _build_pyramid(
        grey0, grey1, mask_search, weight_search, roi_in_search, (roi_width, roi_height), config
    )
    time_prepared = perf_counter()

    bicubic = config.interpolation == "bicubic"
    robust = bool(config.robust_smoothness)
    u = v = None
    previous = None
    use_prior = bool(config.smooth_about_initial) and flow_start is not None
    prior_u = prior_v = np.zeros((1, 1))
    for level in reversed(levels):
        map_x, map_y = _level_positions(level, *roi_in_search)
        if previous is None:
            if flow_start is None:
                u = np.zeros((level.height, level.width))
                v = np.zeros((level.height, level.width))
            else:
                u, v = _resample_flow(
                    flow_start[..., 0],
                    flow_start[..., 1],
                    map_x,
                    map_y,
                    level.scale_x,
                    level.scale_y,
                )
        else:
            # Positions of this level's pixels in the coarser level's ROI grid.
            coarse_x = (map_x + roi_in_search[0] + 0.5) * previous.scale_x - 0.5 - previous.offset_x
            coarse_y = (map_y + roi_in_search[1] + 0.5) * previous.scale_y - 0.5 - previous.offset_y
            u, v = _resample_flow(
                u,
                v,
                coarse_x,
                coarse_y,
                level.scale_x / previous.scale_x,
                level.scale_y / previous.scale_y,
            )
        u = np.ascontiguousarray(u)
        v = np.ascontiguousarray(v)
        if use_prior:
            prior_u, prior_v = _resample_flow(
                flow_start[..., 0], flow_start[..., 1], map_x, map_y, level.scale_x, level.scale_y
            )
            prior_u, prior_v = np.ascontiguousarray(prior_u), np.ascontiguousarray(prior_v)
        warped = np.empty((level.height, level.width, 6))
        valid = np.empty((level.height, level.width), dtype=np.bool_)
        flow_u = np.zeros((level.height + 2, level.width + 2))
        flow_v = np.zeros((level.height + 2, level.width + 2))
        coef = np.empty((level.height, level.width, 9), dtype=np.float32)
        psi_s = np.ones((level.height + 2, level.width + 2))
        if level.mask.any():
            warps = config.num_warps
            if level is levels[0] and len(levels) > 1 and config.finest_level_warps is not None:
                warps = config.finest_level_warps
            for _ in range(warps):
                flow_kernels.warp_channels(
                    level.channels1,
                    u,
                    v,
                    level.offset_x,
                    level.offset_y,
                    bicubic,
                    warped,
                    valid,
                    level.active,
                )
                if level.channels1.shape[2] == 3:
                    flow_kernels.warped_second_derivatives(warped)
                flow_u[1:-1, 1:-1] = u
                flow_v[1:-1, 1:-1] = v
                flow_kernels.solve_warp(
                    warped,
                    level.image0_x,
                    level.image0_y,
                    level.image0,
                    level.data_weight * valid,
                    level.mask,
                    u,
                    v,
                    flow_u,
                    flow_v,
                    float(config.gradient_weight),
                    alpha,
                    float(config.epsilon),
                    robust,
                    int(config.num_inner),
                    int(config.num_sor),
                    float(config.sor_omega),
                    coef,
                    psi_s,
                    level.active,
                    prior_u,
                    prior_v,
                    use_prior,
                )
                u = flow_u[1:-1, 1:-1].copy()
                v = flow_v[1:-1, 1:-1].copy()
        previous = level
    time_solved = perf_counter()

    finest = levels[0]
    flow_kernels.warp_channels(
        finest.channels1,
        u,
        v,
        finest.offset_x,
        finest.offset_y,
        bicubic,
        warped,
        valid,
        np.ones(u.shape, dtype=np.bool_),
    )
    energy = np.empty((finest.height, finest.width))
    flow_kernels.energy_density(
        warped,
        valid,
        finest.image0_x,
        finest.image0_y,
        finest.image0,
        finest.mask,
        u,
        v,
        float(config.gradient_weight),
        alpha,
        float(config.epsilon),
        robust,
        energy,
    )
    # Eq. (8): c = β / (1 + e); 0 outside the mask (e = NaN) and out of frame (e = inf).
    local_energy = energy
    if config.energy_window_sigma > 0:
        local_energy = _window_average(energy, config.energy_window_sigma)
    with np.errstate(invalid="ignore"):
        confidence = np.where(np.isfinite(energy), config.confidence_scale / (1.0 + local_energy), 0.0)
    if config.boundary_confidence_px > 0:
        inside = cv2.distanceTransform(finest.mask.astype(np.uint8), cv2.DIST_L2, 3)
        confidence = confidence * (inside / (inside + config.boundary_confidence_px))
    texture_weight = None
    if config.texture_weight_scale > 0:
        texture_weight = _texture_weight(
            finest.image0_x, finest.image0_y, config.texture_weight_sigma, config.texture_weight_scale
        )
        confidence = confidence * texture_weight
    time_end = perf_counter()
    return FlowResult(
        flow=np.stack([u, v], axis=-1),
        roi=roi,
        mask=finest.mask.copy(),
        energy_density=energy,
        confidence=confidence,
        image_shape=shape,
        texture_weight=texture_weight,
        smoothness_weight=alpha,
        timings={
            "preprocess": time_prepared - time_start,
            "solve": time_solved - time_prepared,
            "energy": time_end - time_solved,
            "total": time_end - time_start,
        },
        num_levels=len(levels),
    )


def _compute_flow_shrunk(
    image0, image1, mask_roi, weight_roi, roi, flow_start, config, scale, time_start
) -> FlowResult:
    """:func:`compute_flow` on frames shrunk by about ``scale`` (``FlowConfig.max_mask_pixels``),
    its fields interpolated back onto the full-resolution region of interest."""
    height, width = np.asarray(image0).shape[:2]
    x0, y0, x1, y1 = roi
    # the search window of the shrunk solve, in full-resolution pixels
    margin = math.ceil(config.search_margin / scale)
    if flow_start is not None:  # the whole region's largest start value: no mask gather
        margin += math.ceil(np.abs(flow_start).max())
    sx0, sy0 = max(x0 - margin, 0), max(y0 - margin, 0)
    sx1, sy1 = min(x1 + margin, width), min(y1 + margin, height)
    crop_w, crop_h = sx1 - sx0, sy1 - sy0
    small_w, small_h = max(2, round(crop_w * scale)), max(2, round(crop_h * scale))
    fx, fy = small_w / crop_w, small_h / crop_h

    def shrink(array):
        return cv2.resize(np.ascontiguousarray(array, np.float32), (small_w, small_h),
                          interpolation=cv2.INTER_AREA)

    grey0_full = to_grey(np.asarray(image0)[sy0:sy1, sx0:sx1], "image0")
    # α from the full-resolution noise level: shrinking steepens texture, which the noise
    # estimate would take for noise
    alpha = config.smoothness_weight
    if config.clean_smoothness_weight is not None:
        noise = config.noise_level
        alpha = config.smoothness_for_noise(estimate_noise_level(grey0_full) if noise is None else noise)
    grey0 = shrink(grey0_full)
    grey1 = shrink(to_grey(np.asarray(image1)[sy0:sy1, sx0:sx1], "image1"))
    mask_crop = np.zeros((crop_h, crop_w), np.uint8)
    mask_crop[y0 - sy0 : y1 - sy0, x0 - sx0 : x1 - sx0][mask_roi] = 255
    mask_small = cv2.resize(mask_crop, (small_w, small_h), interpolation=cv2.INTER_AREA) >= 128
    weight_small = None
    if not np.all(weight_roi == 1.0):
        weight_crop = np.ones((crop_h, crop_w), np.float32)
        weight_crop[y0 - sy0 : y1 - sy0, x0 - sx0 : x1 - sx0] = weight_roi
        weight_small = np.clip(shrink(weight_crop), 0.0, 1.0)
    # the shrunk region of interest covers the full one
    rx0, ry0 = math.floor((x0 - sx0) * fx), math.floor((y0 - sy0) * fy)
    rx1 = min(math.ceil((x1 - sx0) * fx), small_w)
    ry1 = min(math.ceil((y1 - sy0) * fy), small_h)
    if not mask_small[ry0:ry1, rx0:rx1].any():  # a sliver: keep its centre pixel
        cy, cx = np.argwhere(mask_crop > 0).mean(0)
        mask_small[min(int(cy * fy), small_h - 1), min(int(cx * fx), small_w - 1)] = True
        rx0, ry0 = min(rx0, int(cx * fx)), min(ry0, int(cy * fy))
        rx1, ry1 = max(rx1, int(cx * fx) + 1), max(ry1, int(cy * fy) + 1)
    initial = None
    if flow_start is not None:
        initial = np.zeros((small_h, small_w, 2), np.float32)
        region = cv2.resize(np.ascontiguousarray(flow_start, np.float32), (rx1 - rx0, ry1 - ry0),
                            interpolation=cv2.INTER_AREA)
        initial[ry0:ry1, rx0:rx1] = region * np.array([fx, fy], np.float32)
    small = compute_flow(
        grey0, grey1, mask_small, weight_small, (rx0, ry0, rx1, ry1),
        replace(
            config,
            max_mask_pixels=0,
            smoothness_weight=alpha,
            clean_smoothness_weight=None,
            noise_level=None,  # shrinking averages the noise: measure the shrunk frames
            # κ is in (grey value / pixel)²: the shrunk frames' gradients are steeper
            texture_weight_scale=config.texture_weight_scale / (fx * fy),
        ),
        initial,
    )
    # full-resolution ROI pixel centres in the shrunk ROI's pixel coordinates
    cols = ((np.arange(x0, x1) - sx0 + 0.5) * fx - 0.5 - rx0).astype(np.float32)
    rows = ((np.arange(y0, y1) - sy0 + 0.5) * fy - 0.5 - ry0).astype(np.float32)
    map_x = np.broadcast_to(cols[None, :], mask_roi.shape).copy()
    map_y = np.broadcast_to(rows[:, None], mask_roi.shape).copy()

    def grow(field, interpolation=cv2.INTER_LINEAR):
        return cv2.remap(np.ascontiguousarray(field, np.float32), map_x, map_y, interpolation,
                         borderMode=cv2.BORDER_REPLICATE).astype(np.float64)

    flow = np.stack([grow(small.flow[..., 0]) / fx, grow(small.flow[..., 1]) / fy], axis=-1)
    confidence = np.where(mask_roi, np.maximum(grow(small.confidence), 0.0), 0.0)
    energy = grow(np.where(small.mask, small.energy_density, np.inf), cv2.INTER_NEAREST)
    energy = np.where(mask_roi, energy, np.nan)
    confidence = np.where(np.isfinite(energy), confidence, 0.0)
    texture = None if small.texture_weight is None else grow(small.texture_weight)
    timings = dict(small.timings)
    timings["total"] = perf_counter() - time_start
    return FlowResult(
        flow=flow, roi=roi, mask=mask_roi.copy(), energy_density=energy, confidence=confidence,
        image_shape=(height, width), timings=timings, num_levels=small.num_levels,
        texture_weight=texture, smoothness_weight=small.smoothness_weight,
    )


def translation_search(
    image0, image1, mask, roi, search_radius: float, max_template_px: int = 64,
    min_score: float = 0.3, outline_px: int = 3,
):
    """The object's dominant image translation from frame t to t+1, by template matching.

    Not in the paper: a start value for the variational flow (``compute_flow(initial_flow=...)``)
    when motions exceed its coarse-to-fine reach and no SIFT pose is available (homogeneous
    objects). The region of interest of frame t, masked by the object region grown by
    ``outline_px`` (its outline carries the information on a homogeneous object), is matched by
    zero-mean normalised cross-correlation (``cv2.matchTemplate``, ``TM_CCOEFF_NORMED`` with
    mask; colour frames channel by channel in one score, grey frames as they are) within
    ``search_radius`` pixels in frame t+1, on images downsampled so that the template is at most
    ``max_template_px`` wide; the peak is refined to sub-pixel by a parabola per axis (the
    variational flow removes the remaining error of up to about one downsampled pixel).

    Parameters
    ----------
    image0, image1 : (H, W) or (H, W, 3|4) array
        Frames on the 0–255 scale (both grey or both colour; a fourth channel is ignored).
    mask : (h, w) bool
        Object region in ``roi`` of frame t.
    roi : (x0, y0, x1, y1)
        Region of interest of ``mask`` (end exclusive).
    search_radius : float
        Largest displacement searched, pixels.
    max_template_px : int
        Longer side of the downsampled template.
    min_score : float
        Correlation peaks below this are rejected.
    outline_px : int
        Pixels of the surroundings kept around the object region in the template. Default 3.
        With 1, on the RBOT-style sets at S = 4 (regular variant), the teapot's match went
        wrong in two more frames (it is its outline that is matched), and the thin banana,
        whose few pixels the static background around it outweighs, failed in one frame fewer.

    Returns
    -------
    (dx, dy, score) or None
        Displacement in pixels and the correlation peak; None when the template has no
        structure, the peak is below ``min_score`` or lies on the search border.
    """
    image0, image1 = np.asarray(image0), np.asarray(image1)
    height, width = _check_images(image0, image1)
    x0, y0, x1, y1 = _check_roi(roi, (height, width))
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != (y1 - y0, x1 - x0):
        raise ShapeError(f"expected shape {(y1 - y0, x1 - x0)} for `mask`, got {mask.shape}")
    if not mask.any():
        return None
    factor = max(1, int(math.ceil(max(x1 - x0, y1 - y0) / float(max_template_px))))
    radius = int(math.ceil(search_radius))
    sx0, sy0 = max(x0 - radius, 0), max(y0 - radius, 0)
    sx1, sy1 = min(x1 + radius, width), min(y1 + radius, height)

    def shrink(image):
        if factor == 1:
            return np.ascontiguousarray(image, np.float32)
        size = (max(1, image.shape[1] // factor), max(1, image.shape[0] // factor))
        return cv2.resize(np.asarray(image, np.float32), size, interpolation=cv2.INTER_AREA)

    if int(outline_px) < 0:
        raise ConfigError(f"expected outline_px >= 0 for `outline_px`, got {outline_px}")
    grow = 2 * int(outline_px) + 1
    grown = cv2.dilate(mask.astype(np.uint8), np.ones((grow, grow), np.uint8))
    template_mask = (shrink(grown) > 0.5).astype(np.float32)
    if image0.ndim == 3 and image0.shape[2] >= 3 and image1.ndim == 3 and image1.shape[2] >= 3:
        # chroma tells a yellow object from a brown background of the same grey value
        template = shrink(image0[y0:y1, x0:x1, :3])
        search = shrink(image1[sy0:sy1, sx0:sx1, :3])
        template_mask = np.repeat(template_mask[..., None], 3, axis=2)
    else:
        template = shrink(to_grey(image0[y0:y1, x0:x1], "image0"))
        search = shrink(to_grey(image1[sy0:sy1, sx0:sx1], "image1"))
    if (
        search.shape[0] < template.shape[0]
        or search.shape[1] < template.shape[1]
        or template_mask.sum() < 16
        or float(np.std(template[template_mask > 0])) < 1.0
    ):
        return None
    scores = cv2.matchTemplate(search, template, cv2.TM_CCOEFF_NORMED, mask=template_mask)
    scores = np.nan_to_num(scores, nan=-1.0, posinf=-1.0, neginf=-1.0)
    _, peak, _, (px, py) = cv2.minMaxLoc(scores)
    if peak < min_score:
        return None
    rows, cols = scores.shape
    if (px in (0, cols - 1) and cols > 1 and (sx0 > 0 if px == 0 else sx1 < width)) or (
        py in (0, rows - 1) and rows > 1 and (sy0 > 0 if py == 0 else sy1 < height)
    ):
        return None  # the best match lies on the search border: the motion may be larger

    def vertex(a, b, c):
        denominator = a - 2.0 * b + c
        return 0.0 if denominator >= 0 else float(np.clip(0.5 * (a - c) / denominator, -0.5, 0.5))

    fx = vertex(scores[py, px - 1], peak, scores[py, px + 1]) if 0 < px < cols - 1 else 0.0
    fy = vertex(scores[py - 1, px], peak, scores[py + 1, px]) if 0 < py < rows - 1 else 0.0
    # template origin x0 maps to (sx0 + factor * position) in frame t+1
    dx = sx0 + factor * (px + fx) - x0
    dy = sy0 + factor * (py + fy) - y0
    return float(dx), float(dy), float(peak)


def _window_average(energy: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian-weighted mean of the finite values of ``energy`` around every pixel
    (normalised convolution; NaN outside the mask and +inf out of frame are left out)."""
    finite = np.isfinite(energy)
    values = np.where(finite, energy, 0.0).astype(np.float32)
    weights = finite.astype(np.float32)
    size = 2 * int(np.ceil(3 * sigma)) + 1
    total = cv2.GaussianBlur(values, (size, size), sigma, borderType=cv2.BORDER_CONSTANT)
    count = cv2.GaussianBlur(weights, (size, size), sigma, borderType=cv2.BORDER_CONSTANT)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(finite, total / np.maximum(count, 1e-12), energy)


def _texture_weight(image_x, image_y, sigma: float, scale: float) -> np.ndarray:
    """τ = λ_min / (λ_min + κ) of the structure tensor K_σ * (∇I ∇Iᵀ), (h, w) float64."""
    ix = np.asarray(image_x, np.float32)
    iy = np.asarray(image_y, np.float32)
    j11 = cv2.GaussianBlur(ix * ix, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101)
    j22 = cv2.GaussianBlur(iy * iy, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101)
    j12 = cv2.GaussianBlur(ix * iy, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101)
    half_trace = 0.5 * (j11 + j22)
    smallest = np.maximum(half_trace - np.sqrt(0.25 * (j11 - j22) ** 2 + j12 * j12), 0.0)
    return (smallest / (smallest + scale)).astype(np.float64)


def _bilinear(field_array, points):
    """Bilinear samples of an (h, w, ...) array at (N, 2) (x, y) points inside it."""
    height, width = field_array.shape[:2]
    x = np.clip(points[:, 0], 0.0, width - 1.0)
    y = np.clip(points[:, 1], 0.0, height - 1.0)
    ix = np.minimum(np.floor(x).astype(np.int64), max(width - 2, 0))
    iy = np.minimum(np.floor(y).astype(np.int64), max(height - 2, 0))
    fx = x - ix
    fy = y - iy
    ix1 = np.minimum(ix + 1, width - 1)
    iy1 = np.minimum(iy + 1, height - 1)
    if field_array.ndim == 3:
        fx = fx[:, None]
        fy = fy[:, None]
    top = (1 - fx) * field_array[iy, ix] + fx * field_array[iy, ix1]
    bottom = (1 - fx) * field_array[iy1, ix] + fx * field_array[iy1, ix1]
    return (1 - fy) * top + fy * bottom


def flow_correspondences(
    flow_result: FlowResult,
    vertices_pixels,
    visible,
    points_model,
    segment_ids,
    camera_index: int,
    occluded=None,
) -> Correspondences:
    """2D-3D correspondences from the flow, Section III-A/B.

    Every visible, unoccluded vertex projected at x gives the correspondence
    (x + w(x), X), w sampled bilinearly at x, weighted by the confidence c(x) of Eq. (8)
    (nearest pixel). Fusion (Section V) rescales the weights later.

    Parameters
    ----------
    flow_result : FlowResult
    vertices_pixels : (V, 2) float
        Projections x of the model vertices in frame t, ``(x, y)`` frame pixels.
    visible : (V,) bool
        Vertex visible in this camera at frame t.
    points_model : (V, 3) float
        Vertices X in the rest-pose model frame, metres.
    segment_ids : (V,) int or int
        Segment of each vertex.
    camera_index : int
    occluded : (V,) bool, optional
        Vertex occluded (r = 0 there, Eq. 7); such vertices are dropped.

    Returns
    -------
    Correspondences
        cue ``"flow"``; ``info["vertex_index"]`` holds the indices of the kept vertices. Vertices
        outside the region of interest, outside the mask, or with zero confidence are dropped.
    """
    pixels = check_array(vertices_pixels, (None, 2), "vertices_pixels")
    count = pixels.shape[0]
    visible = np.asarray(visible)
    if visible.shape != (count,):
        raise ShapeError(f"expected shape ({count},) for `visible`, got {visible.shape}")
    keep = visible.astype(bool).copy()
    points = check_array(points_model, (count, 3), "points_model")
    segments = np.asarray(segment_ids)
    if segments.ndim == 0:
        segments = np.full(count, int(segments), dtype=np.int64)
    segments = check_array(segments, (count,), "segment_ids", dtype=np.int64)
    if occluded is not None:
        occluded = np.asarray(occluded)
        if occluded.shape != (count,):
            raise ShapeError(f"expected shape ({count},) for `occluded`, got {occluded.shape}")
        keep &= ~occluded.astype(bool)
    x0, y0, _x1, _y1 = flow_result.roi
    local = pixels - np.array([x0, y0], dtype=np.float64)
    height, width = flow_result.mask.shape
    nearest_col = np.round(local[:, 0]).astype(np.int64)
    nearest_row = np.round(local[:, 1]).astype(np.int64)
    keep &= (
        (local[:, 0] >= 0)
        & (local[:, 0] <= width - 1)
        & (local[:, 1] >= 0)
        & (local[:, 1] <= height - 1)
    )
    index = np.flatnonzero(keep)
    rows = nearest_row[index]
    cols = nearest_col[index]
    inside = flow_result.mask[rows, cols]
    index, rows, cols = index[inside], rows[inside], cols[inside]
    confidence = flow_result.confidence[rows, cols]
    positive = confidence > 0
    index, confidence = index[positive], confidence[positive]
    displacement = _bilinear(flow_result.flow, local[index])
    return Correspondences(
        camera_index,
        pixels[index] + displacement,
        points[index],
        segments[index],
        confidence,
        cue="flow",
        info={"vertex_index": index},
    )


REFERENCE_METHODS = ("dis_ultrafast", "dis_fast", "dis_medium", "dis_variational")
_DIS_PRESETS = {
    "dis_ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "dis_fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "dis_medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
    "dis_variational": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


def reference_flow(
    image0, image1, method: str = "dis_medium", roi=None, search_margin: int = 32
) -> np.ndarray:
    """OpenCV reference flow on a region of interest (benchmarks only).

    Parameters
    ----------
    image0, image1 : (H, W) or (H, W, C) array
        Frames on the 0–255 scale.
    method : {"dis_ultrafast", "dis_fast", "dis_medium", "dis_variational"}
        DIS with that preset; ``"dis_variational"`` is DIS (medium) followed by
        ``cv2.VariationalRefinement`` with its default parameters.
    roi : (x0, y0, x1, y1), optional
        Region of interest; default the whole frame.
    search_margin : int
        The flow is computed on the ROI grown by this margin (clipped to the frame).

    Returns
    -------
    (h, w, 2) float
        Flow on the region of interest.
    """
    if method not in REFERENCE_METHODS:
        raise ConfigError(f"expected one of {REFERENCE_METHODS} for `method`, got {method!r}")
    shape = _check_images(image0, image1)
    height, width = shape
    x0, y0, x1, y1 = _check_roi((0, 0, width, height) if roi is None else roi, shape)
    sx0, sy0 = max(x0 - search_margin, 0), max(y0 - search_margin, 0)
    sx1, sy1 = min(x1 + search_margin, width), min(y1 + search_margin, height)
    grey0 = np.clip(
        np.round(to_grey(np.asarray(image0)[sy0:sy1, sx0:sx1], "image0")), 0, 255
    ).astype(np.uint8)
    grey1 = np.clip(
        np.round(to_grey(np.asarray(image1)[sy0:sy1, sx0:sx1], "image1")), 0, 255
    ).astype(np.uint8)
    dis = cv2.DISOpticalFlow_create(_DIS_PRESETS[method])
    flow = dis.calc(grey0, grey1, None)
    if method == "dis_variational":
        refinement = cv2.VariationalRefinement_create()
        flow = refinement.calc(grey0, grey1, flow)
    return flow[y0 - sy0 : y1 - sy0, x0 - sx0 : x1 - sx0].astype(np.float64)
