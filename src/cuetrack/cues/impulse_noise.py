"""Impulse-noise detection and filtering of the input frames, ahead of every cue.

Not in the paper. Its Figs. 10-11 replace 50 % of the pixels by uniform noise. Impulses of
that kind are not Gaussian: a pixel is either exact or unrelated to the scene. The variational
flow, SIFT and the region statistics all degrade under them far more than under Gaussian noise
of the same power. A median filter removes impulses almost entirely, but against Gaussian noise
it is worse than the cues' own smoothing (stereo-noise sigma 60, all cues: 1.10 deg with the
raw frames, 2.22 deg after a 5x5 median). So the frame is filtered only where the noise is
impulse-like.

The test looks at the residual r = |I - median3(I)| of the grey image:

- an outlier fraction P(r > ``outlier_level``) of at least ``min_outlier_fraction`` says the
  frame is noisy;
- a quiet fraction P(r <= 2) of at least ``min_quiet_fraction`` says most pixels are still
  exact, which is what impulses leave: Gaussian noise strong enough to produce the outliers
  leaves no exact pixels;
- a tail ratio P(r > 2 ``outlier_level``) / P(r > ``outlier_level``) of at least
  ``min_tail_ratio`` says the outliers are random values over the whole range: thin texture
  (grass) also has outliers and exact pixels, but its outliers are small.

Measured on frames of the synthetic presets and on photographs (outlier fraction / quiet
fraction / tail ratio):

| frame | values |
|---|---|
| clean presets | 0.00 / 0.89-0.96 |
| photographs (skimage astronaut, coffee, chelsea; a real frame of a shampoo bottle) | 0.00-0.01 / 0.72-0.83 / <= 0.12 |
| grass texture (skimage) | 0.04 / 0.34 / 0.07 |
| impulses, 5 % of the pixels | 0.03 / 0.83-0.91 / 0.5 (grass, gravel: 0.03-0.06 / 0.32-0.44 / 0.18-0.27) |
| impulses, 50 % | 0.29-0.33 / 0.34-0.39 / 0.4 (grass, gravel: 0.26-0.27 / 0.19-0.22 / 0.25-0.27) |
| impulses, 70 % | 0.37-0.41 / 0.20 (treated as Gaussian: not filtered) |
| Gaussian, sigma 20 | 0.00-0.01 / 0.25-0.27 |
| Gaussian, sigma 40 | 0.08-0.12 / 0.18-0.20 |
| Gaussian, sigma 80 | 0.28-0.34 / 0.15-0.16 |

Impulses on a strongly textured scene (skimage grass, gravel) are mostly not detected: the
quiet fraction or the tail ratio is low there.
The median's size follows the outlier fraction: 3x3 below ``large_kernel_fraction``, 5x5 above.

A noisy frame is cleaned by a switching filter (``method="switching"``, the default): a pixel
farther than ``switching_threshold`` from its median counts as an impulse and gets the mean of
the window's other, exact-looking pixels; every other pixel is kept as it is. A plain median
also replaces the exact pixels (half of them at 50 % noise) and so blurs texture and rounds the
silhouette's corners. Measured on the teapot turntable (grey-level RMSE against the clean frame,
whole frame / textured pixels): 50 % noise, median 15.3 / 18.5, switching 11.8 / 15.6; 20 %
noise, median 5.4 / 7.0, switching 4.5 / 6.1. Tracking with all cues, mean rotation error
(median -> switching; "lost" = first frame with error > 10 deg):

| sequence | median | switching |
|---|---|---|
| teapot turntable, 50 % (Fig. 11) | 13.15 deg, lost at 43 | 2.80 deg |
| teapot turntable, 50 %, seed 1 | 49.2 deg, lost at 22 | 2.27 deg |
| teapot turntable, 20 % | 2.12 deg | 2.84 deg |
| car turntable, 50 % | 0.89 deg | 0.65 deg |
| car turntable, 30 %, seed 1 | 0.35 deg | 0.40 deg |
| teabox-fast, 50 % | 1.16 deg | 1.08 deg |
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cuetrack.errors import ConfigError

QUIET_LEVEL = 2.0


@dataclass(frozen=True)
class ImpulseNoiseConfig:
    """When and how strongly the input frames are median-filtered.

    Parameters
    ----------
    mode : str
        ``"auto"``: filter frames whose noise is impulse-like (see the module); ``"never"``: never
        filter; ``"always"``: always filter with a 3x3 median (5x5 above ``large_kernel_fraction``).
    outlier_level : float
        A pixel is an outlier when it differs from the median of its 3x3 neighbourhood by more
        than this (grey levels, 0-255 scale).
    min_outlier_fraction : float
        Frames with fewer outliers than this fraction of their pixels are left alone.
    min_quiet_fraction : float
        Impulse-like: at least this fraction of the pixels equals its 3x3 median to within 2 grey
        levels.
    min_tail_ratio : float
        Impulse-like: at least this fraction of the outliers differ from their median by more
        than twice ``outlier_level`` (random values spread over the whole range; thin texture
        such as grass, which also has outliers and exact pixels, does not).
    large_kernel_fraction : float
        At and above this outlier fraction the median is 5x5 instead of 3x3.
    method : {"switching", "median"}
        How a noisy frame is cleaned: ``"switching"`` (default) replaces only the pixels
        farther than ``switching_threshold`` from their median, by the mean of the other pixels
        of the window, and keeps the rest exactly; ``"median"`` replaces every pixel by its
        median (see the module for the measurements).
    switching_threshold : float
        Grey levels (0-255 scale) by which a pixel may differ from its median and still count
        as exact in ``"switching"``. Default 10 (an impulse, uniform over 0-255, escapes with
        probability about 8 %).
    """

    mode: str = "auto"
    outlier_level: float = 40.0
    min_outlier_fraction: float = 0.03
    min_quiet_fraction: float = 0.27
    min_tail_ratio: float = 0.3
    large_kernel_fraction: float = 0.15
    method: str = "switching"
    switching_threshold: float = 10.0

    def __post_init__(self):
        if self.mode not in ("auto", "always", "never"):
            raise ConfigError(f"expected 'auto', 'always' or 'never' for `impulse_noise.mode`, got {self.mode!r}")
        for name in ("min_outlier_fraction", "min_quiet_fraction", "min_tail_ratio", "large_kernel_fraction"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 <= value <= 1):
                raise ConfigError(f"expected a fraction in [0, 1] for `impulse_noise.{name}`, got {value!r}")
        if self.method not in ("median", "switching"):
            raise ConfigError(f"expected 'median' or 'switching' for `impulse_noise.method`, got {self.method!r}")
        if not (isinstance(self.switching_threshold, (int, float)) and self.switching_threshold >= 0):
            raise ConfigError(
                f"expected a number >= 0 for `impulse_noise.switching_threshold`, got {self.switching_threshold!r}"
            )
        if not (isinstance(self.outlier_level, (int, float)) and self.outlier_level > 0):
            raise ConfigError(f"expected a number > 0 for `impulse_noise.outlier_level`, got {self.outlier_level!r}")


def _grey_u8(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3:
        image = image[..., 0] if image.shape[2] < 3 else image[..., :3]
    if image.dtype != np.uint8:
        image = np.clip(np.rint(image), 0, 255).astype(np.uint8)
    if image.ndim == 3:
        image = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    return image


def impulse_statistics(image: np.ndarray, outlier_level: float = 40.0) -> tuple[float, float, float]:
    """(outlier fraction, quiet fraction, tail ratio) of an image's residual against its 3x3
    median; the tail ratio is P(r > 2 outlier_level) / P(r > outlier_level) (0 without outliers)."""
    grey = _grey_u8(image)
    residual = cv2.absdiff(grey, cv2.medianBlur(grey, 3))
    count = residual.size

    def above(level):
        return cv2.countNonZero(cv2.threshold(residual, level, 1, cv2.THRESH_BINARY)[1])

    outliers, far = above(outlier_level), above(2 * outlier_level)
    quiet = count - above(QUIET_LEVEL)
    return outliers / count, quiet / count, far / outliers if outliers else 0.0


def median_kernel(image: np.ndarray, config: ImpulseNoiseConfig) -> int:
    """Size of the median filter the image needs (0: none), by ``config``."""
    if config.mode == "never":
        return 0
    outliers, quiet, tail = impulse_statistics(image, config.outlier_level)
    large = 5 if outliers >= config.large_kernel_fraction else 3
    if config.mode == "always":
        return large
    if outliers >= config.min_outlier_fraction and quiet >= config.min_quiet_fraction and tail >= config.min_tail_ratio:
        return large
    return 0


def switching_filter(image: np.ndarray, kernel: int, threshold: float) -> np.ndarray:
    """Impulses replaced, exact pixels kept: a pixel farther than ``threshold`` from its
    ``kernel`` x ``kernel`` median counts as an impulse and gets the mean of the other pixels of
    its window (the median where the window has none)."""
    image = np.asarray(image)
    work = image.astype(np.float32)
    if work.ndim == 2:
        work = work[..., None]
    out = np.empty_like(work)
    size = (kernel, kernel)
    for k in range(work.shape[2]):
        channel = np.ascontiguousarray(work[..., k])
        median = cv2.medianBlur(channel, kernel) if kernel <= 5 else cv2.medianBlur(
            np.clip(channel, 0, 255).astype(np.uint8), kernel
        ).astype(np.float32)
        good = (np.abs(channel - median) <= threshold).astype(np.float32)
        total = cv2.boxFilter(channel * good, -1, size, normalize=False)
        count = cv2.boxFilter(good, -1, size, normalize=False)
        fill = np.where(count > 0.5, total / np.maximum(count, 1.0), median)
        out[..., k] = np.where(good > 0, channel, fill)
    out = out[..., 0] if image.ndim == 2 else out
    if image.dtype == np.uint8:
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)
    return out.astype(image.dtype, copy=False)


def median_filter(image: np.ndarray, kernel: int) -> np.ndarray:
    """``image`` median-filtered per channel with a ``kernel`` x ``kernel`` window, same dtype."""
    image = np.asarray(image)
    if kernel <= 1:
        return image
    if image.dtype in (np.uint8, np.uint16, np.float32):
        work = np.ascontiguousarray(image)
    else:
        work = image.astype(np.float32)
    if work.ndim == 3 and work.shape[2] not in (1, 3, 4):
        out = np.stack([cv2.medianBlur(np.ascontiguousarray(work[..., k]), kernel) for k in range(work.shape[2])], axis=2)
    else:
        out = cv2.medianBlur(work, kernel)
        if work.ndim == 3 and out.ndim == 2:
            out = out[..., None]
    return out.astype(image.dtype, copy=False)


def restore(image: np.ndarray, kernel: int, config: ImpulseNoiseConfig) -> np.ndarray:
    """``image`` cleaned of impulses by ``config.method`` with a ``kernel``-sized window
    (``kernel`` from :func:`median_kernel`; 0 or 1 returns the image)."""
    if kernel <= 1:
        return np.asarray(image)
    if config.method == "switching":
        return switching_filter(image, kernel, config.switching_threshold)
    return median_filter(image, kernel)
