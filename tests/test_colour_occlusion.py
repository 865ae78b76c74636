"""The colour occlusion test (cuetrack.cues.colour_occlusion)."""

import numpy as np
import pytest

from cuetrack.cues.colour_occlusion import ColourOcclusion, ColourOcclusionConfig
from cuetrack.errors import ConfigError

ROI = (10, 20, 130, 140)  # x0, y0, x1, y1: a 120 x 120 region


def _scene(seed=0, occluder=None, thin=False):
    """A red-and-blue textured object on a textured green-grey background (RGB, 160 x 160),
    its ROI-sized silhouette, and where the occluder (background-coloured) hides it."""
    rng = np.random.default_rng(seed)
    image = np.empty((160, 160, 3), np.float32)
    image[..., 0] = 60 + 30 * rng.random((160, 160))
    image[..., 1] = 150 + 40 * rng.random((160, 160))
    image[..., 2] = 70 + 30 * rng.random((160, 160))
    yy, xx = np.mgrid[0:120, 0:120]
    if thin:  # a 4 px wide bar: every pixel is within two of the background
        mask = (np.abs(xx - 60) < 2) & (yy > 15) & (yy < 105)
    else:
        mask = (xx - 60) ** 2 + (yy - 60) ** 2 < 40**2
    crop = image[20:140, 10:130]
    stripes = ((xx // 6) % 2).astype(bool)
    crop[mask & stripes] = (200, 40, 40)
    crop[mask & ~stripes] = (40, 50, 210)
    crop[mask] += 10 * rng.random((int(mask.sum()), 3))
    hidden = np.zeros_like(mask)
    if occluder is not None:
        x0, y0, x1, y1 = occluder
        hidden[y0:y1, x0:x1] = True
        hidden &= mask
        # the occluder reaches beyond the object: its colours are the surroundings'
        crop[y0:y1, x0:x1] = (70, 170, 80) + 20 * rng.random((y1 - y0, x1 - x0, 3))
    return np.clip(image, 0, 255), mask, hidden


def test_finds_an_occluder_of_the_surroundings_colours_and_nothing_without_it():
    detector = ColourOcclusion()
    image, mask, _ = _scene(0)
    assert detector.detect(0, image, mask, ROI) is None  # nothing learnt yet
    detector.learn(0, image, mask, ROI)
    clean, mask, _ = _scene(1)
    assert detector.detect(0, clean, mask, ROI).sum() < 0.01 * mask.sum()
    occluded, mask, hidden = _scene(2, occluder=(30, 0, 70, 75))
    found = detector.detect(0, occluded, mask, ROI)
    assert hidden.sum() > 0.3 * mask.sum()
    tp = (found & hidden).sum()
    assert tp > 0.9 * hidden.sum() and tp > 0.9 * found.sum()
    assert not (found & ~mask).any()
    # another camera has learnt nothing
    assert detector.detect(1, occluded, mask, ROI) is None
    # under heavy noise (σ = 50 here, above max_noise_level) the test is not made
    noisy = np.clip(occluded + 50 * np.random.default_rng(3).standard_normal(occluded.shape), 0, 255)
    assert detector.detect(0, noisy, mask, ROI) is None
    assert detector.detect(0, noisy.astype(np.float32), mask, ROI) is None
    # a known noise level replaces the estimate (an enlarged image hides its noise from it)
    assert detector.detect(0, occluded, mask, ROI, noise_level=50.0) is None
    assert detector.detect(0, occluded, mask, ROI, noise_level=1.0).sum() == found.sum()
    assert detector.detect_and_learn(0, occluded, mask, ROI, noise_level=50.0) is None


def test_thin_object_is_not_taken_for_its_surroundings():
    """The log ratio is averaged over the silhouette only: a thin object is all rim, and
    averaging in the background's pixels would flag it whole."""
    detector = ColourOcclusion(ColourOcclusionConfig(window_px=9))
    image, mask, _ = _scene(0, thin=True)
    detector.learn(0, image, mask, ROI)
    again, mask, _ = _scene(1, thin=True)
    assert detector.detect(0, again, mask, ROI).sum() < 0.02 * mask.sum()


def test_learning_leaves_out_the_occluded_pixels():
    """The object histogram learns only what is unoccluded: an occluder handed to ``learn``
    as occluded is found whole in the next frame; learnt as object, a quarter of it is missed
    (measured: 2035 and 1534 of 2041 pixels)."""
    image, mask, _ = _scene(0)
    occluded, _, hidden = _scene(2, occluder=(30, 0, 70, 75))
    kept, merged = ColourOcclusion(ColourOcclusionConfig(update_rate=1.0)), ColourOcclusion(
        ColourOcclusionConfig(update_rate=1.0)
    )
    for detector in (kept, merged):
        detector.learn(0, image, mask, ROI)
    kept.learn(0, occluded, mask, ROI, occluded=hidden)
    merged.learn(0, occluded, mask, ROI)
    later, _, hidden = _scene(3, occluder=(30, 0, 70, 75))
    assert (kept.detect(0, later, mask, ROI) & hidden).sum() > 0.95 * hidden.sum()
    assert (merged.detect(0, later, mask, ROI) & hidden).sum() < 0.85 * hidden.sum()


def test_grey_images_and_bad_settings():
    image, mask, _ = _scene(0)
    grey = image.mean(axis=2)
    detector = ColourOcclusion()
    detector.learn(0, grey, mask, ROI)
    assert detector.detect(0, grey, mask, ROI).sum() < 0.01 * mask.sum()
    assert detector.detect(0, image, mask, ROI) is None  # learnt from grey, given colour
    assert detector.detect(0, grey, np.zeros_like(mask), ROI) is None
    for bad in ({"bins": 1}, {"update_rate": 0.0}, {"window_px": 4}, {"min_log_ratio": -1.0},
                {"min_width_px": 0}, {"max_noise_level": -1.0}):
        with pytest.raises(ConfigError):
            ColourOcclusionConfig(**bad)


def test_min_width_keeps_a_misaligned_rim_and_finds_an_occluder():
    """A pose a few pixels off shows the surroundings in a thin band along the silhouette's
    edge; with ``min_width_px`` that band is no occluder, a wide occluder still is."""
    image, mask, _ = _scene(0)
    yy, xx = np.mgrid[0:120, 0:120]
    shifted = (xx - 55) ** 2 + (yy - 60) ** 2 < 40**2  # the silhouette 5 px to the left
    rim = shifted & ~mask
    occluded, _, hidden = _scene(2, occluder=(50, 0, 90, 75))
    for width, rim_found in ((1, True), (11, False)):
        detector = ColourOcclusion(ColourOcclusionConfig(min_width_px=width))
        detector.learn(0, image, mask, ROI)
        clean, _, _ = _scene(1)
        found = detector.detect(0, clean, shifted, ROI)
        assert ((found & rim).sum() > 0.5 * rim.sum()) == rim_found
        found = detector.detect(0, occluded, mask, ROI)
        assert (found & hidden).sum() > 0.9 * hidden.sum()


def test_detect_and_learn_equals_detect_then_learn():
    image, mask, _ = _scene(0)
    occluded, _, hidden = _scene(2, occluder=(30, 0, 70, 75))
    apart, together = ColourOcclusion(), ColourOcclusion()
    for detector in (apart, together):
        detector.learn(0, image, mask, ROI)
    extra = np.zeros_like(mask)
    extra[80:, :] = True  # found occluded by another detector
    found = apart.detect(0, occluded, mask, ROI)
    apart.learn(0, occluded, mask, ROI, occluded=found | extra)
    np.testing.assert_array_equal(together.detect_and_learn(0, occluded, mask, ROI, extra), found)
    np.testing.assert_array_equal(together._object[0], apart._object[0])
