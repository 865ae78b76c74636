"""Occlusion by colour: silhouette pixels whose colour the object does not have.

Not in the paper. The appearance model of Section III-C (:mod:`cuetrack.cues.occlusion`)
compares grey-value patches at the model's vertices with their stored views; on shaded objects
it finds well under half of an occluder's pixels, and a missed occluder soon becomes part of
the stored appearance. This detector asks a coarser question of every pixel inside the
projected silhouette: is its colour more likely under the object's colour histogram, learnt
over the frames from the pixels found unoccluded, or under the histogram of the surroundings
in the current frame (the region of interest outside the silhouette, where an occluder that
reaches beyond the object shows its colours)? With

    ℓ(x) = log p_object(I(x)) − log p_surroundings(I(x)),

averaged over a small window of silhouette pixels, a silhouette pixel is occluded where ℓ < 0;
the occluded area is then opened, so that the thin band along the edge where a pose a few
pixels off shows the surroundings is not taken for an occluder. An occluder of the object's own
colours is not found (by no colour test); where the object's colour is also the background's,
ℓ stays near 0 and the pixel is kept. Tracking uses it in
:meth:`cuetrack.tracking.tracker.Tracker.step` (``TrackerConfig.occlusion_by_colour``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cuetrack.cues.colour_model import floored_histogram, joint_bin_index
from cuetrack.cues.noise_level import estimate_noise_level
from cuetrack.errors import ConfigError


@dataclass(frozen=True, kw_only=True)
class ColourOcclusionConfig:
    """Parameters of :class:`ColourOcclusion`.

    Parameters
    ----------
    bins : int
        Bins per colour channel (joint histogram, ``bins ** channels`` cells; grey images have
        one channel). Default 16.
    update_rate : float
        Weight of the current frame's unoccluded pixels in the object histogram. Default 0.2.
    window_px : int
        Side of the box over which ℓ is averaged, over the silhouette's pixels only, before the
        test (odd). Default 9.
    min_log_ratio : float
        A pixel is occluded where the averaged ℓ is below ``-min_log_ratio``. Default 0.
    min_width_px : int
        The occluded area is opened (eroded, then dilated) by a disc of this diameter: a pose a
        few pixels off shows the surroundings in a thin band along the silhouette's edge, which
        is no occluder, and masking it would take away the contour that pulls the pose back.
        1 switches it off. Default 11.
    max_noise_level : float
        No test where the noise level of the region of interest
        (:func:`~cuetrack.cues.noise_level.estimate_noise_level`, grey values) is above this:
        under heavy noise the two histograms overlap and ℓ follows the noise. Default 30: the
        RBOT-style noisy variant reads 20-25 (where the test is about neutral, see below),
        Table I's stereo-noise σ = 20 / 40 / 60 / 80 about 20 / 40 / 58 / 72, where the test
        cost accuracy from σ = 40 on (Notes).

    Notes
    -----
    Along the true poses of the RBOT-style set (640x512, every second frame of 100, the test
    alone, learning from what it leaves unoccluded), pixel precision / recall under the
    occluder and the flagged fraction of the silhouette without it (regular / noisy variant),
    with ``min_width_px = 1``: spot 0.89 / 0.72, 2.1 / 3.5 %; tea box 0.81 / 0.55, 1.1 / 4.2 %;
    teapot 1.00 / 0.79, 0 / 0 %; toy car 0.89 / 0.65, 0.5 / 1.0 %; and on four objects not
    used to choose anything (duck, squirrel, banana, fuze bottle) precision 1.00 / 1.00 / 1.00 /
    0.67 and recall 0.69 / 0.72 / 0.63 / 0.66. The appearance model of Section III-C reaches
    precision 0.60 and recall 0.40 on the first four (``benchmarks/bench_occlusion.py``).
    ``window_px`` 5 / 9 / 15: false alarms on the spot 4.0 / 2.1 / 1.0 % (noisy 5.0 / 3.5 /
    2.1 %), recall 0.77 / 0.72 / 0.68. ``min_log_ratio`` 0.5 halves the false alarms and
    costs a tenth of the recall; 8 bins raise the false alarms (tea box 4.5 %); an
    ``update_rate`` of 0.05 or 0.5 changes recall by at most 0.05. In tracking (the tracker's
    Notes, "Occluders found by colour"; failed frames at S = 1-4 together): averaged over the
    whole window, surroundings included, the thin banana's occlusion variant had 64 failed
    frames, against 32 averaged over the silhouette (52 without the test); with
    ``min_width_px`` 1 the noisy variant of all eight objects had 116, with 11 it has 102 (104
    without the test). Table I (stereo-noise, all cues, mean rotation error at σ = 0 / 20 / 40 /
    60 / 80) without the test 0.52 / 0.36 / 0.52 / 0.70 / 1.06°, with it at every noise level
    0.51 / 0.36 / 0.58 / 1.02 / 1.96°, and region + SIFT at σ = 80 lost at frame 40: hence
    ``max_noise_level`` (with it 0.51 / 0.36 / 0.52 / 0.95 / 1.11°).
    """

    bins: int = 16
    update_rate: float = 0.2
    window_px: int = 9
    min_log_ratio: float = 0.0
    min_width_px: int = 11
    max_noise_level: float = 30.0

    def __post_init__(self):
        if not isinstance(self.bins, (int, np.integer)) or not 2 <= self.bins <= 64:
            raise ConfigError(f"expected an integer in [2, 64] for `bins`, got {self.bins!r}")
        if not 0.0 < self.update_rate <= 1.0:
            raise ConfigError(f"expected a value in (0, 1] for `update_rate`, got {self.update_rate!r}")
        if not isinstance(self.window_px, (int, np.integer)) or self.window_px < 1 or self.window_px % 2 == 0:
            raise ConfigError(f"expected an odd positive integer for `window_px`, got {self.window_px!r}")
        if not isinstance(self.min_width_px, (int, np.integer)) or self.min_width_px < 1:
            raise ConfigError(f"expected a positive integer for `min_width_px`, got {self.min_width_px!r}")
        if not self.max_noise_level >= 0:
            raise ConfigError(f"expected a non-negative number for `max_noise_level`, got {self.max_noise_level!r}")
        if not self.min_log_ratio >= 0:
            raise ConfigError(f"expected a non-negative number for `min_log_ratio`, got {self.min_log_ratio!r}")


class ColourOcclusion:
    """Per camera, the object's colour histogram and the occlusion test against it."""

    def __init__(self, config: ColourOcclusionConfig | None = None):
        self.config = config or ColourOcclusionConfig()
        self._object: dict[int, np.ndarray] = {}
        self._channels: dict[int, int] = {}

    def _crop_index(self, image, roi) -> tuple[np.ndarray, int]:
        x0, y0, x1, y1 = (int(v) for v in roi)
        crop = np.asarray(image)[y0:y1, x0:x1]
        channels = 1 if crop.ndim == 2 else crop.shape[2]
        return joint_bin_index(crop, self.config.bins), channels

    def learn(self, camera: int, image, mask: np.ndarray, roi, occluded: np.ndarray | None = None) -> None:
        """Blend the colours of ``mask`` (ROI-sized silhouette) less ``occluded`` into the
        object histogram (the first call takes them as they are)."""
        self._learn(camera, *self._crop_index(image, roi), mask, occluded)

    def _learn(self, camera, index, channels, mask, occluded) -> None:
        visible = mask if occluded is None else mask & ~occluded
        if not visible.any():
            return
        size = self.config.bins ** channels
        current = floored_histogram(index[visible], size)
        old = self._object.get(camera)
        if old is None or self._channels.get(camera) != channels:
            self._object[camera] = current
        else:
            rate = self.config.update_rate
            self._object[camera] = (1.0 - rate) * old + rate * current
        self._channels[camera] = channels

    def detect_and_learn(self, camera: int, image, mask: np.ndarray, roi, hidden: np.ndarray | None = None,
                         noise_level: float | None = None):
        """:meth:`detect`, then :meth:`learn` from the pixels neither ``hidden`` (found occluded
        otherwise) nor found here; the image is binned once. Returns what :meth:`detect` does."""
        index, channels = self._crop_index(image, roi)
        found = self._detect(camera, image, mask, roi, index, channels, noise_level)
        occluded = hidden if found is None else (found if hidden is None else hidden | found)
        self._learn(camera, index, channels, mask, occluded)
        return found

    def detect(self, camera: int, image, mask: np.ndarray, roi, noise_level: float | None = None) -> np.ndarray | None:
        """ROI-sized bool map of the silhouette pixels whose colour is the surroundings', or
        None before the first :meth:`learn`, where the ROI has no surroundings, and where the
        ROI's noise level (``noise_level`` where known, as for an image enlarged by
        interpolation, which hides its noise from the estimate) is above ``max_noise_level``."""
        return self._detect(camera, image, mask, roi, noise_level=noise_level)

    def _detect(self, camera, image, mask, roi, index=None, channels=None, noise_level=None):
        object_hist = self._object.get(camera)
        if object_hist is None or not mask.any() or mask.all():
            return None
        if noise_level is None:
            noise_level = estimate_noise_level(image, roi)
        if noise_level > self.config.max_noise_level:
            return None
        if index is None:
            index, channels = self._crop_index(image, roi)
        if channels != self._channels[camera]:
            return None
        surroundings = floored_histogram(index[~mask], self.config.bins ** channels)
        ratio = np.log(object_hist[index] / surroundings[index]).astype(np.float32)
        size = self.config.window_px
        if size > 1:
            # averaged over the silhouette's pixels only: the surroundings' own colours must not
            # leak into the silhouette's rim (a thin object would be all rim)
            inside = mask.astype(np.float32)
            total = cv2.blur(ratio * inside, (size, size), borderType=cv2.BORDER_CONSTANT)
            count = cv2.blur(inside, (size, size), borderType=cv2.BORDER_CONSTANT)
            ratio = total / np.maximum(count, 1e-6)
        found = mask & (ratio < -self.config.min_log_ratio)
        width = self.config.min_width_px
        if width > 1 and found.any():
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (width, width))
            found = cv2.morphologyEx(found.astype(np.uint8), cv2.MORPH_OPEN, kernel) > 0
        return found
