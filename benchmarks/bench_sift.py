"""Benchmark of the SIFT cue (Section III-D) and the occlusion detector (Section III-C).

Part 1, SIFT: pairs of frames with known motion. A planar object (a ~200 x 200 px crop of a
photograph) moves by a random homography (rotation, scale, translation up to 30 px, mild
perspective) over a textured background; a static textured patch inside the object's region
mimics background seen through an inaccurate silhouette. Reported: inlier ratio of the matches
before and after filtering (inlier: within 2 px of the true motion), error of the vertex
correspondences (q + p' − p vs. the true position of q), and the time of the SIFT stage.

Part 2, occlusion: short sequences of a moving, slowly brightening textured object with a
moving occluder (a textured board or a dark stick) whose mask is known. The appearance model
runs as in tracking (detect, dense map, update of unoccluded vertices) with vertex projections
perturbed by a 1 px pose error; precision and recall of the dense occlusion map against the
true occlusion mask are swept over the threshold of Eq. (9) and the update rate ``a`` of
Eq. (10). The default of ``OcclusionConfig`` is the setting with the best F1 score.

Part 1 runs four times on the same pairs: with the defaults (frame t+1 searched within the
search margin of the object's silhouette, first octave limited to ``max_octave_pixels``), on the
whole search rectangle at the full doubled resolution (``search_shape="box"``,
``max_octave_pixels=0``), with the template-translation prior
(``SiftConfig(motion_prior="template")``), and with the first octave at the image's own
resolution instead of OpenCV's doubled one (``upsample=False``).

Run ``python benchmarks/bench_sift.py`` (``--quick`` for a shorter run, ``--output FILE.json``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from cuetrack.cues.occlusion import AppearanceModel, OcclusionConfig, occlusion_map, to_grey
from cuetrack.cues.sift import SiftConfig, SiftFeatureCache, match_sift, sift_correspondences

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
TEXTURES = [
    "skimage-backgrounds/astronaut.png",
    "skimage-backgrounds/coffee.png",
    "skimage-backgrounds/chelsea.png",
    "skimage-backgrounds/rocket.jpg",
    "spot-keenan-crane/spot_texture.png",
    "pyrender-fuze-duck/fuze_uv.jpg",
]
BACKGROUNDS = [
    "skimage-backgrounds/brick.png",
    "skimage-backgrounds/grass.png",
    "skimage-backgrounds/gravel.png",
]


def _data_root() -> Path:
    for candidate in (DATA, Path("/work/shared/data"), Path.cwd() / "shared" / "data"):
        if candidate.exists():
            return candidate.resolve()
    raise SystemExit("shared/data not found")


def _load_grey(path: Path, size: tuple[int, int] | None = None) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    grey = to_grey(image[..., ::-1]).astype(np.float32)
    if size is not None:
        grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
    return grey


def _random_crop(image: np.ndarray, rng, size: int, candidates: int = 1) -> np.ndarray:
    """A random ``size`` x ``size`` crop; with ``candidates`` > 1 the most textured of that many
    (largest mean gradient magnitude), so that objects carry texture as in the paper's scenes."""
    height, width = image.shape
    if min(height, width) < size:
        image = cv2.resize(image, (max(size, width), max(size, height)))
        height, width = image.shape
    best, best_score = None, -1.0
    for _ in range(candidates):
        y = rng.integers(0, height - size + 1)
        x = rng.integers(0, width - size + 1)
        crop = image[y : y + size, x : x + size]
        score = float(
            np.mean(np.abs(np.diff(crop, axis=0))) + np.mean(np.abs(np.diff(crop, axis=1)))
        )
        if score > best_score:
            best, best_score = crop.copy(), score
    return best


# ---------------------------------------------------------------------------------------------
# Part 1: SIFT on pairs with known motion


def _random_homography(rng, centre, max_translation=30.0, max_angle=8.0, perspective=3e-4):
    angle = np.deg2rad(rng.uniform(-max_angle, max_angle))
    scale = rng.uniform(0.95, 1.05)
    translation = rng.uniform(-max_translation, max_translation, 2)
    cx, cy = centre
    to_centre = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1.0]])
    rotation = np.array(
        [
            [scale * np.cos(angle), -scale * np.sin(angle), 0],
            [scale * np.sin(angle), scale * np.cos(angle), 0],
            [0, 0, 1.0],
        ]
    )
    rotation[2, :2] = rng.uniform(-perspective, perspective, 2)
    back = np.array([[1, 0, cx + translation[0]], [0, 1, cy + translation[1]], [0, 0, 1.0]])
    return back @ rotation @ to_centre


def _transform(homography, points):
    return cv2.perspectiveTransform(points[None].astype(np.float64), homography)[0]


def sift_pairs(rng, count, image_size=(480, 360), object_size=200, static_patch=True):
    root = _data_root()
    textures = [_load_grey(root / name) for name in TEXTURES]
    backgrounds = [_load_grey(root / name, image_size) for name in BACKGROUNDS]
    width, height = image_size
    for index in range(count):
        texture = _random_crop(textures[index % len(textures)], rng, object_size, candidates=5)
        background = backgrounds[index % len(backgrounds)]
        x0 = (width - object_size) // 2 + int(rng.integers(-40, 41))
        y0 = (height - object_size) // 2 + int(rng.integers(-30, 31))
        canvas = np.zeros((height, width), np.float32)
        canvas[y0 : y0 + object_size, x0 : x0 + object_size] = texture
        mask_t = np.zeros((height, width), bool)
        mask_t[y0 : y0 + object_size, x0 : x0 + object_size] = True
        homography = _random_homography(rng, (x0 + object_size / 2, y0 + object_size / 2))
        moved = cv2.warpPerspective(canvas, homography, image_size, flags=cv2.INTER_LINEAR)
        mask_t1 = cv2.warpPerspective(mask_t.astype(np.float32), homography, image_size) > 0.5
        image_t = np.where(mask_t, canvas, background) + rng.normal(0, 2.0, (height, width))
        image_t1 = np.where(mask_t1, moved, background) + rng.normal(0, 2.0, (height, width))
        patch = None
        if static_patch:
            size = 40
            px, py = (
                x0 + int(rng.integers(0, object_size - size)),
                y0 + int(rng.integers(0, object_size - size)),
            )
            patch_image = _random_crop(backgrounds[(index + 1) % len(backgrounds)], rng, size)
            image_t[py : py + size, px : px + size] = patch_image
            image_t1[py : py + size, px : px + size] = patch_image
            patch = (px, py, px + size, py + size)
        ys, xs = np.mgrid[y0 : y0 + object_size : 4, x0 : x0 + object_size : 4]
        vertices = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float64)
        yield {
            "image_t": np.clip(image_t, 0, 255),
            "image_t1": np.clip(image_t1, 0, 255),
            "mask_t": mask_t,
            "homography": homography,
            "vertices": vertices,
            "patch": patch,
        }


def bench_sift(rng, count, config: SiftConfig) -> dict:
    rows = []
    for pair in sift_pairs(rng, count):
        raw = match_sift(
            pair["image_t"],
            pair["image_t1"],
            pair["mask_t"],
            config=SiftConfig(
                static_threshold_px=1e9, max_displacement_factor=1e9, geometric_model="none"
            ),
        )
        times = []
        for _ in range(3):
            start = time.perf_counter()
            matches = match_sift(pair["image_t"], pair["image_t1"], pair["mask_t"], config=config)
            times.append((time.perf_counter() - start) * 1e3)
        # cached: frame t's features come from the previous pair, where it was frame t+1
        warm = SiftFeatureCache()
        x0, y0 = pair["vertices"].min(0).astype(int)
        roi = (
            x0 - config.roi_margin_px,
            y0 - config.roi_margin_px,
            x0 + 200 + config.roi_margin_px,
            y0 + 200 + config.roi_margin_px,
        )
        match_sift(
            pair["image_t"],
            pair["image_t"],
            pair["mask_t"],
            roi_t1=roi,
            config=config,
            cache=warm,
            key_t1="t",
        )
        start = time.perf_counter()
        cached = match_sift(
            pair["image_t"], pair["image_t1"], pair["mask_t"], config=config, cache=warm, key_t="t"
        )
        cached_ms = (time.perf_counter() - start) * 1e3
        truth = (
            _transform(pair["homography"], matches.points_t) if len(matches) else np.zeros((0, 2))
        )
        inlier = np.linalg.norm(truth - matches.points_t1, axis=1) < 2.0
        raw_truth = _transform(pair["homography"], raw.points_t) if len(raw) else np.zeros((0, 2))
        raw_inlier = np.linalg.norm(raw_truth - raw.points_t1, axis=1) < 2.0
        start = time.perf_counter()
        corr = sift_correspondences(
            matches,
            pair["vertices"],
            np.ones(len(pair["vertices"]), bool),
            np.zeros((len(pair["vertices"]), 3)),
            None,
            0,
            config,
        )
        transfer_ms = (time.perf_counter() - start) * 1e3
        vertex_truth = (
            _transform(pair["homography"], pair["vertices"][corr.info["vertex_indices"]])
            if len(corr)
            else np.zeros((0, 2))
        )
        errors = np.linalg.norm(corr.pixels - vertex_truth, axis=1)
        reference = []
        detector = cv2.SIFT_create()
        x0, y0 = pair["vertices"].min(0).astype(int)
        crop_t = np.ascontiguousarray(
            pair["image_t"][y0 - 8 : y0 + 208, x0 - 8 : x0 + 208].astype(np.uint8)
        )
        for _ in range(3):
            start = time.perf_counter()
            detector.detectAndCompute(crop_t, None)
            reference.append((time.perf_counter() - start) * 1e3)
        rows.append(
            {
                "opencv_sift_216px_ms": float(np.median(reference)),
                # load-independent: the stage's time in units of one bare OpenCV SIFT call on
                # the 216 x 216 crop of frame t
                "time_in_sift_calls": float(np.median(times) / np.median(reference)),
                "cached_time_in_sift_calls": float(cached_ms / np.median(reference)),
                "matches": len(matches),
                "raw_matches": len(raw),
                "keypoints_t": matches.stats["keypoints_t"],
                "keypoints_t1": matches.stats["keypoints_t1"],
                "prior_retry": float(matches.stats.get("prior_retry", False)),
                "inlier_ratio": float(inlier.mean()) if len(matches) else float("nan"),
                "raw_inlier_ratio": float(raw_inlier.mean()) if len(raw) else float("nan"),
                "correspondences": len(corr),
                "median_error_px": float(np.median(errors)) if len(errors) else float("nan"),
                "p95_error_px": float(np.percentile(errors, 95)) if len(errors) else float("nan"),
                "time_ms": float(np.median(times)),
                "cached_time_ms": cached_ms,
                "cache_hit": bool(cached.stats["cache_hit"]),
                "transfer_ms": transfer_ms,
            }
        )
    keys = rows[0].keys()
    summary = {
        key: float(np.nanmedian([row[key] for row in rows])) for key in keys if key != "cache_hit"
    }
    summary["min_inlier_ratio"] = float(np.nanmin([row["inlier_ratio"] for row in rows]))
    summary["pairs"] = len(rows)
    return summary


# ---------------------------------------------------------------------------------------------
# Part 2: occlusion sequences with known occluder masks


def occlusion_sequences(rng, num_frames, image_size=(320, 280), object_size=180):
    root = _data_root()
    textures = [_load_grey(root / name) for name in TEXTURES[:3]]
    backgrounds = [_load_grey(root / name, image_size) for name in BACKGROUNDS]
    boards = [_load_grey(root / name) for name in TEXTURES[3:]]
    width, height = image_size
    sequences = []
    for index, texture_image in enumerate(textures):
        for occluder_kind in ("board", "stick"):
            texture = _random_crop(texture_image, rng, object_size, candidates=5)
            background = backgrounds[index % len(backgrounds)]
            x0, y0 = (width - object_size) // 2, (height - object_size) // 2
            canvas = np.zeros((height, width), np.float32)
            canvas[y0 : y0 + object_size, x0 : x0 + object_size] = texture
            square = np.zeros((height, width), np.float32)
            square[y0 : y0 + object_size, x0 : x0 + object_size] = 1
            ys, xs = np.mgrid[y0 + 1 : y0 + object_size : 3, x0 + 1 : x0 + object_size : 3]
            vertices = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float64)
            if occluder_kind == "board":
                occluder = _random_crop(boards[index % len(boards)], rng, 90)[:, :70]
            else:
                occluder = np.full((height, 24), 30.0, np.float32) + rng.normal(
                    0, 4, (height, 24)
                ).astype(np.float32)
            frames = []
            for frame in range(num_frames):
                angle = np.deg2rad(0.6 * frame)
                centre = np.array([width / 2, height / 2])
                rotation = np.array(
                    [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
                )
                shift = np.array([1.5 * frame, 0.7 * frame]) - np.array([1.5, 0.7]) * num_frames / 2
                affine = np.hstack([rotation, (centre + shift - rotation @ centre)[:, None]])
                gain = 1.0 + 0.006 * frame  # slow change of lighting
                coverage = cv2.warpAffine(square, affine, image_size)
                image = (
                    coverage * gain * cv2.warpAffine(canvas, affine, image_size)
                    + (1 - coverage) * background
                )
                mask = coverage > 0.5
                truth = np.zeros((height, width), bool)
                if frame > 0:  # frame 0 is clean: it initialises the appearance model
                    oh, ow = occluder.shape
                    ox = int(x0 - 40 + (object_size + 20) * frame / num_frames)
                    oy = y0 + 30 if occluder_kind == "board" else 0
                    xa, xb = max(ox, 0), min(ox + ow, width)
                    ya, yb = max(oy, 0), min(oy + oh, height)
                    if xb > xa and yb > ya:
                        image[ya:yb, xa:xb] = occluder[ya - oy : yb - oy, xa - ox : xb - ox]
                        truth[ya:yb, xa:xb] = True
                image = np.clip(image + rng.normal(0, 3.0, image.shape), 0, 255).astype(np.float32)
                pose_error = rng.normal(0, 1.0 / np.sqrt(2), 2)
                frames.append(
                    {
                        "image": image,
                        "mask": mask,
                        "truth": truth & mask,
                        "vertices": vertices @ affine[:, :2].T + affine[:, 2] + pose_error,
                    }
                )
            sequences.append(
                {
                    "name": f"{Path(TEXTURES[index]).stem}-{occluder_kind}",
                    "frames": frames,
                    "num_vertices": len(vertices),
                }
            )
    return sequences


def run_occlusion(sequence, config: OcclusionConfig):
    frames = sequence["frames"]
    model = AppearanceModel(sequence["num_vertices"], 1, config=config)
    visible = np.ones(sequence["num_vertices"], bool)
    first = frames[0]
    model.initialise(0, first["image"], first["vertices"], visible, mask=first["mask"])
    true_positive = false_positive = false_negative = 0
    vertex_times = []
    for frame in frames[1:]:
        start = time.perf_counter()
        occluded, _ = model.detect(
            0, frame["image"], frame["vertices"], visible, mask=frame["mask"]
        )
        dense = occlusion_map(frame["vertices"], visible, occluded, frame["mask"])
        model.update(
            0, frame["image"], frame["vertices"], visible & ~occluded, mask=frame["mask"], occluded_vertices=occluded
        )
        vertex_times.append((time.perf_counter() - start) * 1e3)
        truth = frame["truth"]
        true_positive += int((dense & truth).sum())
        false_positive += int((dense & ~truth).sum())
        false_negative += int((~dense & truth).sum())
    return true_positive, false_positive, false_negative, float(np.median(vertex_times))


def bench_occlusion(rng, num_frames, thresholds, update_rates):
    sequences = occlusion_sequences(rng, num_frames)
    results = []
    for update_rate in update_rates:
        for threshold in thresholds:
            config = OcclusionConfig(threshold=threshold, update_rate=update_rate)
            totals = np.zeros(3)
            per_sequence = {}
            times = []
            for sequence in sequences:
                tp, fp, fn, ms = run_occlusion(sequence, config)
                totals += (tp, fp, fn)
                times.append(ms)
                per_sequence[sequence["name"]] = (tp / max(tp + fp, 1), tp / max(tp + fn, 1))
            tp, fp, fn = totals
            precision = tp / max(tp + fp, 1)
            recall = tp / max(tp + fn, 1)
            results.append(
                {
                    "threshold": threshold,
                    "update_rate": update_rate,
                    "precision": precision,
                    "recall": recall,
                    "f1": 2 * precision * recall / max(precision + recall, 1e-12),
                    "time_ms": float(np.median(times)),
                    "per_sequence": per_sequence,
                }
            )
    return results, sequences[0]["num_vertices"]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer pairs, frames and settings")
    parser.add_argument("--output", type=Path, help="write the results as JSON")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)  # one core: timings comparable with the other cue benchmarks
    cv2.setRNGSeed(args.seed)
    rng = np.random.default_rng(args.seed)
    report = {}

    # The configurations of the module docstring, on the same pairs (same seed).
    num_pairs = 6 if args.quick else 18
    summaries = {}
    summaries["default"] = bench_sift(rng, num_pairs, SiftConfig())
    summaries["box, no octave limit"] = bench_sift(
        np.random.default_rng(args.seed),
        num_pairs,
        SiftConfig(search_shape="box", max_octave_pixels=0),
    )
    summaries["motion_prior=template"] = bench_sift(
        np.random.default_rng(args.seed), num_pairs, SiftConfig(motion_prior="template")
    )
    summaries["upsample=False"] = bench_sift(
        np.random.default_rng(args.seed), num_pairs, SiftConfig(upsample=False)
    )
    report["sift"] = summaries
    print("SIFT, pairs with known motion (medians over pairs):")
    print(f"  {'':>26}" + "".join(f"{label:>24}" for label in summaries))
    for key in next(iter(summaries.values())):
        print(f"  {key:>26}" + "".join(f"{summary[key]:>24.3f}" for summary in summaries.values()))

    thresholds = (
        [0.3, 0.4, 0.5, 0.6]
        if args.quick
        else [0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.7]
    )
    update_rates = [0.2] if args.quick else [0.05, 0.1, 0.2, 0.5]
    results, num_vertices = bench_occlusion(rng, 12 if args.quick else 24, thresholds, update_rates)
    report["occlusion"] = results
    print(
        f"\nOcclusion map vs. true occluder mask ({num_vertices} vertices, pixels inside the silhouette):"
    )
    print("  update_rate threshold precision recall    f1   ms/frame")
    for row in results:
        print(
            f"  {row['update_rate']:>11.2f} {row['threshold']:>9.2f} {row['precision']:>9.3f} "
            f"{row['recall']:>6.3f} {row['f1']:>6.3f} {row['time_ms']:>8.2f}"
        )
    best = max(results, key=lambda row: row["f1"])
    report["occlusion_best"] = {
        k: best[k] for k in ("threshold", "update_rate", "precision", "recall", "f1")
    }
    print(
        f"\nbest F1: threshold {best['threshold']}, update_rate {best['update_rate']} "
        f"(precision {best['precision']:.3f}, recall {best['recall']:.3f}); "
        f"defaults: threshold {OcclusionConfig().threshold}, update_rate {OcclusionConfig().update_rate}"
    )
    for name, (precision, recall) in best["per_sequence"].items():
        print(f"  {name:>22}: precision {precision:.3f} recall {recall:.3f}")
    if args.output:
        args.output.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
