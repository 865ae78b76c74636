"""Global colour histograms of the object and its surroundings: how well a silhouette explains an image.

Not in the paper. The tracker uses it to arbitrate between two poses when the motion cues'
prediction fails its consistency check (:meth:`cuetrack.tracking.tracker.Tracker.step`):
the object's and the background's colour histograms are learnt from the previous frame at its
final pose, and each candidate pose's silhouette M is scored in the new image by the
pixel-wise log-likelihood

    L(M) = Σ_x log( M(x) p_f(I(x)) + (1 − M(x)) p_b(I(x)) )

over one region around both candidates (the data term of Eq. (11) with global instead of
local densities, as in PWP3D's pixel-wise posteriors). A prediction that followed an occluder
leaves object pixels outside and takes occluder pixels in, and scores lower than the last pose;
one that followed the object scores higher.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cuetrack.errors import InputError, ShapeError

__all__ = ["ColourHistograms", "floored_histogram", "joint_bin_index", "silhouette_log_likelihood"]


def joint_bin_index(image: np.ndarray, bins: int) -> np.ndarray:
    """Joint bin of every pixel, (h, w) int64: ``bins`` per channel over 0-255."""
    values = np.asarray(image)
    if values.ndim == 2:
        values = values[..., None]
    if values.ndim != 3 or values.shape[2] not in (1, 3):
        raise ShapeError(f"expected an (h, w) or (h, w, 3) image, got shape {np.shape(image)}")
    quantised = np.clip((values.astype(np.float32) * (bins / 256.0)).astype(np.int64), 0, bins - 1)
    index = quantised[..., 0]
    for c in range(1, quantised.shape[2]):
        index = index * bins + quantised[..., c]
    return index


def floored_histogram(index: np.ndarray, size: int) -> np.ndarray:
    """Normalised counts of the bin indices over ``size`` bins, with a uniform floor of 1 % of
    the sample: colours not seen are unlikely, not impossible."""
    counts = np.bincount(index, minlength=size).astype(np.float64) + 0.01 * max(index.size, 1) / size
    return counts / counts.sum()


@dataclass(frozen=True)
class ColourHistograms:
    """Normalised joint colour histograms of object (``foreground``) and background pixels.

    Attributes
    ----------
    foreground, background : (bins ** channels,) float
        Probabilities per joint bin; 1 % of each sample's mass is spread uniformly over the
        bins, so that no bin has probability 0.
    bins : int
        Bins per channel over 0-255.
    channels : int
        1 (grey) or 3 (colour).
    """

    foreground: np.ndarray
    background: np.ndarray
    bins: int
    channels: int

    @classmethod
    def from_silhouette(cls, image, mask, roi, bins: int = 16) -> "ColourHistograms | None":
        """Histograms of the pixels inside (object) and outside (background) ``mask`` in ``roi``.

        Parameters
        ----------
        image : (H, W) or (H, W, 3) array, 0-255
        mask : (y1 - y0, x1 - x0) bool
            Silhouette in the region of interest.
        roi : (x0, y0, x1, y1)
            Region of interest in the image, end exclusive; its pixels outside the mask are
            the background sample.
        bins : int
            Bins per channel.

        Returns
        -------
        ColourHistograms, or None when the mask or the background sample is empty.
        """
        if not 2 <= int(bins) <= 64:
            raise InputError(f"expected 2 <= bins <= 64, got {bins}")
        x0, y0, x1, y1 = (int(v) for v in roi)
        mask = np.asarray(mask, dtype=bool)
        crop = np.asarray(image)[y0:y1, x0:x1]
        if mask.shape != crop.shape[:2]:
            raise ShapeError(f"expected shape {crop.shape[:2]} for `mask` (the roi's), got {mask.shape}")
        if not mask.any() or mask.all():
            return None
        channels = 1 if crop.ndim == 2 else crop.shape[2]
        index = joint_bin_index(crop, int(bins))
        size = int(bins) ** channels
        inside, outside = floored_histogram(index[mask], size), floored_histogram(index[~mask], size)
        return cls(inside, outside, int(bins), channels)


def silhouette_log_likelihood(image, histograms: ColourHistograms, mask, roi, region) -> float:
    """L(M) of the module docstring: the silhouette ``mask`` (at ``roi``) scored over ``region``.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array, 0-255
        The new frame.
    histograms : ColourHistograms
        Learnt from the previous frame.
    mask : (y1 - y0, x1 - x0) bool
        Candidate silhouette in its region of interest ``roi``.
    roi, region : (x0, y0, x1, y1)
        The silhouette's region of interest and the region scored (the same for every
        candidate, so that the sums compare), end exclusive.

    Returns
    -------
    float
        Sum of the pixels' log-likelihoods; higher explains the image better.
    """
    gx0, gy0, gx1, gy1 = (int(v) for v in region)
    crop = np.asarray(image)[gy0:gy1, gx0:gx1]
    channels = 1 if crop.ndim == 2 else crop.shape[2]
    if channels != histograms.channels:
        raise ShapeError(f"expected {histograms.channels} image channel(s), got {channels}")
    inside = np.zeros(crop.shape[:2], bool)
    x0, y0, x1, y1 = (int(v) for v in roi)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != (y1 - y0, x1 - x0):
        raise ShapeError(f"expected shape {(y1 - y0, x1 - x0)} for `mask` (the roi's), got {mask.shape}")
    # paste the part of the silhouette that lies in the scored region
    ax0, ay0, ax1, ay1 = max(x0, gx0), max(y0, gy0), min(x1, gx1), min(y1, gy1)
    if ax1 > ax0 and ay1 > ay0:
        inside[ay0 - gy0 : ay1 - gy0, ax0 - gx0 : ax1 - gx0] = mask[ay0 - y0 : ay1 - y0, ax0 - x0 : ax1 - x0]
    index = joint_bin_index(crop, histograms.bins)
    likelihood = np.where(inside, histograms.foreground[index], histograms.background[index])
    return float(np.log(likelihood).sum())
