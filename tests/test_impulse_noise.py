"""Impulse-noise detection and median filtering of the input frames (cuetrack.cues.impulse_noise)."""

import numpy as np
import pytest
import skimage.data

from cuetrack.cues.impulse_noise import (
    ImpulseNoiseConfig,
    impulse_statistics,
    median_filter,
    median_kernel,
    restore,
    switching_filter,
)
from cuetrack.errors import ConfigError
from cuetrack.synth.degradations import uniform_noise_pixels
from cuetrack.tracking.run import build_config

AUTO = ImpulseNoiseConfig()


def _gaussian(image, sigma, rng):
    return np.clip(image + rng.normal(0, sigma, image.shape), 0, 255).astype(np.uint8)


def test_clean_textured_and_gaussian_frames_are_left_alone(rng):
    photo = skimage.data.astronaut()
    assert median_kernel(photo, AUTO) == 0
    # grass has outliers against its 3x3 median and many exact pixels, like impulses, but its
    # outliers are small
    grass = skimage.data.grass()
    outliers, quiet, tail = impulse_statistics(grass)
    assert outliers > AUTO.min_outlier_fraction and quiet > AUTO.min_quiet_fraction and tail < AUTO.min_tail_ratio
    assert median_kernel(grass, AUTO) == 0
    for sigma in (20, 40, 80):
        assert median_kernel(_gaussian(photo, sigma, rng), AUTO) == 0


def test_impulse_frames_are_filtered_and_restored(rng):
    photo = skimage.data.astronaut()
    for fraction, kernel in ((0.1, 3), (0.5, 5)):
        noisy = uniform_noise_pixels(photo, fraction, rng)
        assert median_kernel(noisy, AUTO) == kernel
        assert median_kernel(noisy.astype(np.float32), AUTO) == kernel
        restored = median_filter(noisy, kernel)
        assert restored.dtype == noisy.dtype and restored.shape == noisy.shape
        error_before = np.abs(noisy.astype(float) - photo).mean()
        error_after = np.abs(restored.astype(float) - photo).mean()
        assert error_after < 0.5 * error_before
    grey = uniform_noise_pixels(skimage.data.camera(), 0.3, rng)
    assert median_kernel(grey, AUTO) == 5
    assert median_filter(grey.astype(np.float64), 3).dtype == np.float64


def test_switching_filter_keeps_exact_pixels_and_restores_better_than_the_median(rng):
    clean = skimage.data.camera()
    for fraction in (0.2, 0.5):
        noisy = uniform_noise_pixels(clean, fraction, rng)
        kernel = median_kernel(noisy, AUTO)
        restored = switching_filter(noisy, kernel, 10.0)
        assert restored.dtype == np.uint8 and restored.shape == clean.shape
        median = median_filter(noisy, kernel)
        # pixels within the threshold of their median are kept as they are
        kept = np.abs(noisy.astype(float) - median) <= 10
        assert np.array_equal(restored[kept], noisy[kept])
        error = np.abs(restored.astype(float) - clean).mean()
        assert error < 0.85 * np.abs(median.astype(float) - clean).mean()
        assert np.array_equal(restore(noisy, kernel, AUTO), restored)  # the default method
        assert np.array_equal(restore(noisy, kernel, ImpulseNoiseConfig(method="median")), median)
    colour = uniform_noise_pixels(skimage.data.astronaut(), 0.5, rng)
    out = switching_filter(colour.astype(np.float32), 5, 10.0)
    assert out.dtype == np.float32 and out.shape == colour.shape
    assert np.abs(out - skimage.data.astronaut()).mean() < 0.5 * np.abs(colour.astype(float) - skimage.data.astronaut()).mean()
    assert restore(colour, 0, AUTO) is colour


def test_modes_and_bad_values():
    photo = skimage.data.astronaut()
    assert median_kernel(photo, ImpulseNoiseConfig(mode="always")) == 3
    noisy = uniform_noise_pixels(photo, 0.5, np.random.default_rng(0))
    assert median_kernel(noisy, ImpulseNoiseConfig(mode="never")) == 0
    # YAML would read on/off as booleans: the modes are words it leaves alone
    assert build_config(None, ["impulse_noise.mode=never"]).impulse_noise.mode == "never"
    with pytest.raises(ConfigError, match="impulse_noise.mode"):
        ImpulseNoiseConfig(mode="on")
    with pytest.raises(ConfigError, match="min_quiet_fraction"):
        ImpulseNoiseConfig(min_quiet_fraction=1.5)
    with pytest.raises(ConfigError, match="impulse_noise.method"):
        ImpulseNoiseConfig(method="mean")
    with pytest.raises(ConfigError, match="switching_threshold"):
        ImpulseNoiseConfig(switching_threshold=-1)
