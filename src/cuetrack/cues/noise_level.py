"""Noise level of an image, for the noise-adaptive pre-smoothing of the region and flow cues.

Not in the paper. Under heavy noise (the paper's Fig. 7 and Table I: Gaussian noise of σ = 60-80
grey values) the per-pixel terms of both cues are dominated by noise: the colour likelihoods of
Eq. 12 scatter the segmented contour, and the data terms of Eq. 6 the flow. Both cues therefore
smooth their input in proportion to the noise level measured here
(``RegionConfig.denoise_per_grey_level``, ``FlowConfig.denoise_per_grey_level``); clean images,
whose level is about the quantisation step, are left as they are.

An image enlarged by interpolation has its noise smoothed away in the estimate (bicubic
upsampling by 2.8 takes σ = 22.5 to 0.7) though it still carries it, spread over several pixels.
Both cues therefore take a known noise level in place of the estimate (``RegionConfig.noise_level``,
``FlowConfig.noise_level``); the tracker measures it on the images as given and scales the
smoothing radii by the upsampling (``TrackerConfig.small_object_size_px``).
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["estimate_noise_level", "noise_adaptive_sigma"]

#: The Laplacian-like 3x3 kernel of Immerkaer's noise estimator: zero on planes, L2 norm 6.
_NOISE_KERNEL = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)


def estimate_noise_level(image: np.ndarray, roi=None) -> float:
    """Standard deviation of additive white noise in an image, grey values.

    Immerkaer's estimator (Fast noise variance estimation, CVIU 1996) made robust: the image
    is filtered with a kernel that vanishes on locally planar intensity and has L2 norm 6, so
    white noise of standard deviation σ gives responses of standard deviation 6σ; the median
    of their magnitudes (0.6745 · 6σ for Gaussian noise) is little affected by the edges and
    texture that inflate the original mean-based estimate. Colour images give the median over
    their channels. On clean renders the estimate is about the quantisation level (0.2-0.5).

    Parameters
    ----------
    image : (H, W) or (H, W, C) numeric
    roi : (4,) int, optional
        ``(x0, y0, x1, y1)``; the whole image if omitted. Regions smaller than 3x3 give 0.
    """
    image = np.asarray(image)
    if roi is None:
        roi = (0, 0, image.shape[1], image.shape[0])
    x0, y0, x1, y1 = (int(v) for v in roi)
    crop = np.asarray(image[y0:y1, x0:x1], dtype=np.float32)
    if crop.shape[0] < 3 or crop.shape[1] < 3:
        return 0.0
    # every second response in each direction: a quarter of the cost, the same estimate
    response = cv2.filter2D(np.ascontiguousarray(crop), -1, _NOISE_KERNEL)[1:-1:2, 1:-1:2]
    channels = 1 if response.ndim == 2 else response.shape[2]
    magnitudes = np.abs(response.reshape(-1, channels).T)  # (channels, n), one row each
    middle = magnitudes.shape[1] // 2
    medians = np.partition(magnitudes, middle, axis=1)[:, middle]
    return float(np.median(medians)) / (0.6745 * 6.0)


def noise_adaptive_sigma(
    image: np.ndarray, per_grey_level: float, max_sigma: float, roi=None,
    noise_level: float | None = None,
) -> float:
    """Pixels of Gaussian smoothing for an image: ``per_grey_level`` times its noise level
    (``noise_level`` where given, else :func:`estimate_noise_level` of ``roi``), at most
    ``max_sigma``; 0 when ``per_grey_level`` is 0 (no estimate is computed then)."""
    if per_grey_level <= 0:
        return 0.0
    if noise_level is None:
        noise_level = estimate_noise_level(image, roi)
    return min(per_grey_level * noise_level, max_sigma)
