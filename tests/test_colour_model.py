"""Tests of the colour-histogram silhouette score used to arbitrate pose hypotheses."""

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from cuetrack.cues.colour_model import ColourHistograms, silhouette_log_likelihood
from cuetrack.errors import InputError, ShapeError

H, W = 120, 160


def _disc(cx, cy, r=22):
    ys, xs = np.mgrid[0:H, 0:W]
    return (xs - cx) ** 2 + (ys - cy) ** 2 <= r * r


def _frame(rng, centre, occluder=None):
    """A reddish textured disc over a green-blue textured background; optional grey occluder."""
    background = np.stack([gaussian_filter(rng.uniform(0, 255, (H, W)), 2) * s for s in (0.3, 0.9, 0.8)], -1)
    disc = np.stack([200 + 30 * gaussian_filter(rng.standard_normal((H, W)), 1), np.full((H, W), 60.0),
                     np.full((H, W), 50.0)], -1)
    image = np.where(_disc(*centre)[..., None], disc, background)
    if occluder is not None:
        x0, y0, x1, y1 = occluder
        image[y0:y1, x0:x1] = 128.0
    return np.clip(image, 0, 255).astype(np.uint8)


def _crop(mask, roi):
    x0, y0, x1, y1 = roi
    return mask[y0:y1, x0:x1]


def test_moved_silhouette_explains_the_new_frame():
    rng = np.random.default_rng(2)
    previous, now = _frame(rng, (60, 60)), _frame(rng, (90, 64))
    roi = (20, 20, 110, 100)
    learnt = ColourHistograms.from_silhouette(previous, _crop(_disc(60, 60), roi), roi)
    assert learnt.channels == 3 and learnt.foreground.shape == (16**3,)
    np.testing.assert_allclose([learnt.foreground.sum(), learnt.background.sum()], 1.0)
    region = (20, 20, 140, 110)
    score = {
        name: silhouette_log_likelihood(now, learnt, _crop(_disc(*centre), region), region, region)
        for name, centre in (("old", (60, 60)), ("new", (90, 64)), ("half way", (75, 62)))
    }
    assert score["new"] > score["half way"] > score["old"]


def test_silhouette_that_followed_an_occluder_scores_lower():
    rng = np.random.default_rng(4)
    previous = _frame(rng, (70, 60))
    # the object stays, a grey occluder covers its right part and the motion cues followed it
    now = _frame(rng, (70, 60), occluder=(80, 30, 120, 95))
    roi = (30, 20, 110, 100)
    learnt = ColourHistograms.from_silhouette(previous, _crop(_disc(70, 60), roi), roi)
    region = (20, 10, 140, 110)
    stay = silhouette_log_likelihood(now, learnt, _crop(_disc(70, 60), region), region, region)
    followed = silhouette_log_likelihood(now, learnt, _crop(_disc(88, 60), region), region, region)
    assert stay > followed


def test_grey_images_and_bad_input():
    rng = np.random.default_rng(0)
    grey = _frame(rng, (60, 60)).mean(axis=2)
    roi = (20, 20, 110, 100)
    mask = _crop(_disc(60, 60), roi)
    learnt = ColourHistograms.from_silhouette(grey, mask, roi, bins=32)
    assert learnt.channels == 1 and learnt.foreground.shape == (32,)
    # a silhouette partly outside the scored region counts only where it overlaps it
    inside = silhouette_log_likelihood(grey, learnt, mask, roi, (20, 20, 60, 100))
    assert np.isfinite(inside)
    assert ColourHistograms.from_silhouette(grey, np.zeros_like(mask), roi) is None
    with pytest.raises(ShapeError, match="mask"):
        ColourHistograms.from_silhouette(grey, mask[1:], roi)
    with pytest.raises(InputError, match="bins"):
        ColourHistograms.from_silhouette(grey, mask, roi, bins=1)
    with pytest.raises(ShapeError, match="channel"):
        silhouette_log_likelihood(np.stack([grey] * 3, -1), learnt, mask, roi, roi)
