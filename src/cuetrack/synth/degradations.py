"""Image degradations and sequence-level perturbations used by the paper's experiments.

- Gaussian noise of standard deviation σ on the 0–255 scale (Fig. 7: σ = 60; Table I: 0–80);
- a fraction p of pixels replaced by uniform noise (Figs. 10–11: 50 %);
- Gaussian blur;
- motion blur: the frame averaged over sub-frames rendered along the motion while the shutter is
  open (``Degradations.motion_blur``, rendered by :func:`cuetrack.synth.scenes.render_frame`);
- JPEG compression at a given quality (the last step, as in a camera that writes JPEG or a
  compressed video);
- frame-rate subsampling: keep every k-th frame (Table II: 120 fps → 40/30/24 fps);
- occlusion ground truth: the tracked object's silhouette minus its visible mask (Figs. 12–13);
- dynamic light: a light direction varying smoothly over time (RBOT's "dynamic light").

Each function is deterministic given its generator; :func:`frame_rng` derives independent
generators per (seed, frame, camera) so that results do not depend on the writing order.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from cuetrack.errors import ConfigError, InputError


def frame_rng(seed: int, frame: int, camera: int, stream: int = 0) -> np.random.Generator:
    """An independent generator for one (seed, frame, camera, stream)."""
    return np.random.default_rng([int(seed), int(frame), int(camera), int(stream), 0x5EED])


def gaussian_noise(image: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Add zero-mean Gaussian noise of standard deviation ``sigma`` (0–255 scale), clip to uint8."""
    if sigma < 0:
        raise InputError(f"expected sigma >= 0 for `sigma`, got {sigma}")
    if sigma == 0:
        return image.copy()
    noisy = image.astype(np.float32) + rng.normal(0.0, sigma, size=image.shape).astype(np.float32)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def uniform_noise_pixels(
    image: np.ndarray, fraction: float, rng: np.random.Generator
) -> np.ndarray:
    """Replace a ``fraction`` of the pixels (all channels) by uniform random values in 0–255."""
    if not 0.0 <= fraction <= 1.0:
        raise InputError(f"expected a fraction in [0, 1] for `fraction`, got {fraction}")
    out = image.copy()
    if fraction == 0:
        return out
    hit = rng.random(image.shape[:2]) < fraction
    values = rng.integers(0, 256, size=(int(hit.sum()),) + image.shape[2:], dtype=np.uint8)
    out[hit] = values
    return out


def jpeg_compress(image: np.ndarray, quality: int) -> np.ndarray:
    """``image`` (uint8, grey or RGB) encoded as JPEG at ``quality`` (1-100) and decoded again."""
    quality = int(quality)
    if not 1 <= quality <= 100:
        raise InputError(f"expected a JPEG quality in [1, 100] for `quality`, got {quality}")
    image = np.ascontiguousarray(image, dtype=np.uint8)
    colour = image.ndim == 3
    # OpenCV encodes BGR; the image is RGB
    ok, encoded = cv2.imencode(
        ".jpg", image[..., ::-1] if colour else image, [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    if not ok:
        raise InputError(f"could not JPEG-encode an image of shape {image.shape}")
    decoded = cv2.imdecode(encoded, cv2.IMREAD_COLOR if colour else cv2.IMREAD_GRAYSCALE)
    return np.ascontiguousarray(decoded[..., ::-1]) if colour else decoded


def gaussian_blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur with standard deviation ``sigma`` pixels (0: none)."""
    if sigma < 0:
        raise InputError(f"expected sigma >= 0 for `sigma`, got {sigma}")
    if sigma == 0:
        return image.copy()
    return cv2.GaussianBlur(image, (0, 0), sigmaX=float(sigma), borderType=cv2.BORDER_REFLECT)


#: Most sub-frames of one motion-blurred frame (``Degradations.motion_blur_samples`` 0).
MAX_MOTION_BLUR_SAMPLES = 151


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


@dataclass(frozen=True, kw_only=True)
class Degradations:
    """Image degradations, applied in the order motion blur → blur → Gaussian noise →
    uniform-noise pixels → JPEG (the optics, the sensor, then the encoder).

    Attributes
    ----------
    noise_sigma : float
        Gaussian noise standard deviation on the 0–255 scale, independent per pixel and channel
        (paper: 0, 20, 40, 60, 80).
    uniform_noise_fraction : float
        Fraction of pixels replaced by uniform noise (paper: 0.5).
    blur_sigma : float
        Gaussian blur in pixels.
    motion_blur : float
        Fraction of the frame interval the shutter is open (0: none, 1: the whole interval).
        The exposure is centred on the frame's time, so the ground-truth pose is the one in the
        middle of the exposure; the poses in between follow the quadratic through the frame
        and its neighbours (translations, rotations in the frame's tangent space, joint angles;
        its velocity is continuous as a physical motion's, so the smear is centred on the
        frame's pose up to the motion's acceleration). Applied by
        :func:`cuetrack.synth.scenes.render_frame`, not by :meth:`apply`.
    motion_blur_samples : int
        Sub-frames averaged for the motion blur, odd so that the middle one is the frame's own
        pose (which gives the written masks); 0 (the default) picks per frame as many as keep
        the fastest projected vertex within 1 px from one sub-frame to the next (at most
        :data:`MAX_MOTION_BLUR_SAMPLES`). Too few show as ghost images and stripes.
    jpeg_quality : int
        JPEG quality 1-100 of the written images (0: no compression).
    """

    noise_sigma: float = 0.0
    uniform_noise_fraction: float = 0.0
    blur_sigma: float = 0.0
    motion_blur: float = 0.0
    motion_blur_samples: int = 0
    jpeg_quality: int = 0

    def __post_init__(self):
        if self.noise_sigma < 0:
            raise ConfigError(f"expected noise_sigma >= 0, got {self.noise_sigma}")
        if not 0 <= self.uniform_noise_fraction <= 1:
            raise ConfigError(
                f"expected uniform_noise_fraction in [0, 1], got {self.uniform_noise_fraction}"
            )
        if self.blur_sigma < 0:
            raise ConfigError(f"expected blur_sigma >= 0, got {self.blur_sigma}")
        if not 0 <= self.motion_blur <= 1:
            raise ConfigError(f"expected motion_blur in [0, 1], got {self.motion_blur}")
        samples, quality = self.motion_blur_samples, self.jpeg_quality
        if not _is_int(samples) or (samples != 0 and (samples < 3 or samples % 2 == 0)):
            raise ConfigError(
                f"expected motion_blur_samples 0 (automatic) or odd and >= 3, got {samples!r}"
            )
        if not _is_int(quality) or not (quality == 0 or 1 <= quality <= 100):
            raise ConfigError(f"expected jpeg_quality 0 (none) or in [1, 100], got {quality!r}")

    @property
    def active(self) -> bool:
        """Whether :meth:`apply` changes an image (motion blur is the renderer's)."""
        return (
            self.noise_sigma > 0
            or self.uniform_noise_fraction > 0
            or self.blur_sigma > 0
            or self.jpeg_quality > 0
        )

    def motion_blur_offsets(self, samples: int | None = None) -> np.ndarray:
        """Sub-frame times of the exposure relative to the frame's, in frame intervals (empty
        without motion blur); the middle one is 0. ``samples`` (odd) overrides
        ``motion_blur_samples``, which must then not be 0."""
        if self.motion_blur <= 0:
            return np.zeros(0)
        n = int(self.motion_blur_samples if samples is None else samples)
        if n < 3 or n % 2 == 0:
            raise ConfigError(f"expected an odd number of sub-frames >= 3, got {n}")
        return self.motion_blur * ((np.arange(n) + 0.5) / n - 0.5)

    def apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        out = gaussian_blur(image, self.blur_sigma) if self.blur_sigma > 0 else image
        if self.noise_sigma > 0:
            out = gaussian_noise(out, self.noise_sigma, rng)
        if self.uniform_noise_fraction > 0:
            out = uniform_noise_pixels(out, self.uniform_noise_fraction, rng)
        if self.jpeg_quality > 0:
            out = jpeg_compress(out, self.jpeg_quality)
        return out if out is not image else image.copy()

    def to_dict(self) -> dict:
        return asdict(self)


def occlusion_mask(silhouette: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Pixels where the tracked object is hidden: its full silhouette minus its visible mask.

    Parameters
    ----------
    silhouette : (H, W) bool
        The object rendered alone.
    visible : (H, W) bool
        Where the object is the front-most surface in the full scene.
    """
    silhouette = np.asarray(silhouette, bool)
    visible = np.asarray(visible, bool)
    if silhouette.shape != visible.shape:
        raise InputError(f"expected equal mask shapes, got {silhouette.shape} and {visible.shape}")
    return silhouette & ~visible


def dynamic_light_directions(
    num_frames: int,
    seed=0,
    *,
    base=(0.3, -0.5, 0.8),
    amplitude_deg: float = 60.0,
    period: float = 90.0,
) -> np.ndarray:
    """Light directions (world frame, unit) varying smoothly over time, like RBOT's dynamic light.

    The direction swings about the vertical axis by ±``amplitude_deg`` and nods by half of that,
    with period ``period`` frames and a seeded phase.

    Returns
    -------
    (num_frames, 3) float
    """
    from cuetrack.synth.trajectories import rotation_about

    rng = np.random.default_rng(seed) if not isinstance(seed, np.random.Generator) else seed
    phase = rng.uniform(0, 2 * np.pi, 2)
    base = np.asarray(base, float)
    base /= np.linalg.norm(base)
    out = np.empty((int(num_frames), 3))
    for i in range(int(num_frames)):
        w = 2 * np.pi * i / period
        yaw = np.radians(amplitude_deg) * np.sin(w + phase[0])
        pitch = 0.5 * np.radians(amplitude_deg) * np.sin(0.6 * w + phase[1])
        d = rotation_about((0, 0, 1), yaw) @ rotation_about((1, 0, 0), pitch) @ base
        out[i] = d / np.linalg.norm(d)
    return out


def subsample_sequence(seq_dir, out_dir, every: int) -> Path:
    """Keep every ``every``-th frame of a sequence folder: frames renumbered, fps divided, gt subsampled.

    Parameters
    ----------
    seq_dir : path-like
        Source sequence folder (see ``cuetrack.io.sequence``).
    out_dir : path-like
        New sequence folder (must not exist or be empty).
    every : int
        k >= 1 (paper Table II: 120 fps with k = 3, 4, 5 gives 40, 30, 24 fps).

    Returns
    -------
    Path of the new sequence folder.
    """
    from cuetrack.io.sequence import FRAME_DIGITS, open_sequence

    k = int(every)
    if k < 1:
        raise InputError(f"expected every >= 1 for `every`, got {every}")
    seq = open_sequence(seq_dir)
    out_dir = Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()):
        raise InputError(f"expected a new or empty folder for `out_dir`, got {out_dir}")
    out_dir.mkdir(parents=True, exist_ok=True)
    shutil.copy2(seq.path / "cameras.json", out_dir / "cameras.json")
    if (seq.path / "model").is_dir():
        shutil.copytree(seq.path / "model", out_dir / "model")
    kept = list(range(0, seq.num_frames, k))
    for sub in ("images", "gt/masks", "gt/occlusion"):
        for camera in seq.cameras:
            src = seq.path / sub / camera.name
            if not src.is_dir():
                continue
            dst = out_dir / sub / camera.name
            dst.mkdir(parents=True, exist_ok=True)
            for new, old in enumerate(kept):
                name = f"{old:0{FRAME_DIGITS}d}.png"
                if (src / name).exists():
                    shutil.copy2(src / name, dst / f"{new:0{FRAME_DIGITS}d}.png")
    for name in ("poses.jsonl", "camera_poses.jsonl"):
        gt_file = seq.path / "gt" / name
        if not gt_file.exists():
            continue
        lines = [json.loads(line) for line in gt_file.read_text().splitlines() if line.strip()]
        by_frame = {rec["frame"]: rec for rec in lines}
        (out_dir / "gt").mkdir(parents=True, exist_ok=True)
        with open(out_dir / "gt" / name, "w") as fh:
            for new, old in enumerate(kept):
                if old in by_frame:
                    fh.write(json.dumps({**by_frame[old], "frame": new}) + "\n")
    meta = dict(seq.meta)
    meta["num_frames"] = len(kept)
    meta["fps"] = float(meta.get("fps", 30.0)) / k
    meta["subsampled"] = {"every": k, "source": str(seq.path.name), "source_fps": seq.fps}
    if "motion_px_per_frame" in meta:
        meta["motion_px_per_frame_source"] = meta.pop("motion_px_per_frame")
    (out_dir / "sequence.json").write_text(json.dumps(meta, indent=2))
    return out_dir
