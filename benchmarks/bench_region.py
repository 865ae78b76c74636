"""Benchmark of the region cue (Section IV): speed, contour matching accuracy, choice of ν.

Prints Markdown tables:

1. time of one refinement step (features, densities, level-set iterations, matching) for an
   object of about 200 x 200 pixels, median over repetitions, wall clock and CPU time;
2. closest-point (Eq. 14) against regularised (Eq. 15) matching on contours segmented from
   noisy images (Gaussian noise σ 0-60): error of single correspondences against the known
   motion, and the pose error of a 2D region-only tracker (render, segment, match, fit a
   rigid motion, repeat) started 8 px and 4° off;
3. the contour-length weight ν (Eq. 11): segmentation overlap with the true silhouette from a
   shifted shape prior, and the drift away from the prior on a featureless image;
4. a region-only 3D refinement (tracking render, region step, Gauss-Newton solver, repeated)
   of a textured box in one camera, closest against regularised matching;
5. noise-adaptive pre-smoothing of the features (``denoise_per_grey_level``) against noise σ
   0-80: the estimated noise level, the smoothing, the segmentation's overlap and the 2D
   tracker's error, with the tracker's region config.

Run: ``python benchmarks/bench_region.py [--quick]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import cv2
import numpy as np

from cuetrack.cues.noise_level import estimate_noise_level
from cuetrack.cues.region import (
    RegionConfig,
    RegionCue,
    RegionRenderArrays,
    denoise_sigma,
    estimate_densities,
    evolve_level_set,
    image_features,
    signed_distance,
)
from cuetrack.cues.shape_match import contour_correspondences
from cuetrack.tracking.config import TrackerConfig

HEIGHT, WIDTH = 360, 480
MARGIN = 20


# --------------------------------------------------------------------------- synthetic scene


def blob_polygon(mean_radius: float = 90.0, num: int = 360) -> np.ndarray:
    """A smooth non-convex outline in model coordinates (about 200 x 200 px), (num, 2)."""
    theta = np.linspace(0, 2 * np.pi, num, endpoint=False)
    radius = mean_radius * (1 + 0.12 * np.cos(3 * theta) + 0.06 * np.sin(5 * theta + 0.4))
    return np.stack([radius * np.cos(theta), radius * np.sin(theta)], axis=1)


def pose_matrix(tx: float, ty: float, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, tx], [s, c, ty], [0, 0, 1.0]])


def rasterise(polygon: np.ndarray, pose: np.ndarray, shape=(HEIGHT, WIDTH)) -> np.ndarray:
    """Filled polygon under a 2D pose, 1/16 px vertex precision, (H, W) bool."""
    points = polygon @ pose[:2, :2].T + pose[:2, 2]
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, [np.round(points * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def textured_image(rng, mask: np.ndarray, noise: float) -> np.ndarray:
    """Object with a reddish fine texture over a bluish coarser one, Gaussian noise σ."""

    def texture(sigma, amplitude):
        field = cv2.GaussianBlur(rng.normal(size=mask.shape).astype(np.float32), (0, 0), sigma)
        return (field / field.std() * amplitude)[..., None]

    background = np.array([90.0, 110.0, 130.0]) + texture(3.0, 25.0)
    foreground = np.array([150.0, 100.0, 90.0]) + texture(1.5, 25.0)
    image = np.where(mask[..., None], foreground, background)
    return np.clip(image + rng.normal(0, noise, image.shape), 0, 255).astype(np.float32)


def render(polygon: np.ndarray, pose: np.ndarray) -> RegionRenderArrays:
    """Tracking render of the 2D model: silhouette, Φ0, model points (x_m, y_m, 0), ROI."""
    mask = rasterise(polygon, pose)
    ys, xs = np.nonzero(mask)
    x0, y0 = max(xs.min() - MARGIN, 0), max(ys.min() - MARGIN, 0)
    x1, y1 = min(xs.max() + MARGIN + 1, WIDTH), min(ys.max() + MARGIN + 1, HEIGHT)
    local = mask[y0:y1, x0:x1]
    yy, xx = np.mgrid[y0:y1, x0:x1]
    pixels = np.stack([xx.ravel(), yy.ravel(), np.ones(xx.size)])
    model = (np.linalg.inv(pose) @ pixels)[:2].T.reshape(y1 - y0, x1 - x0, 2)
    points = np.dstack([model, np.zeros(local.shape)])
    return RegionRenderArrays(
        local, signed_distance(local), points, np.where(local, 0, -1), (x0, y0, x1, y1)
    )


def fit_pose(points_model: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Least-squares 2D rigid motion model -> image (Procrustes)."""
    a = points_model[:, :2]
    mean_a, mean_b = a.mean(0), pixels.mean(0)
    u, _, vt = np.linalg.svd((a - mean_a).T @ (pixels - mean_b))
    rotation = (u @ vt).T
    if np.linalg.det(rotation) < 0:
        vt[-1] *= -1
        rotation = (u @ vt).T
    pose = np.eye(3)
    pose[:2, :2] = rotation
    pose[:2, 2] = mean_b - rotation @ mean_a
    return pose


def pose_error(pose: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    delta = np.linalg.inv(truth) @ pose
    return float(np.hypot(*(pose[:2, 2] - truth[:2, 2]))), float(
        np.degrees(abs(np.arctan2(delta[1, 0], delta[0, 0])))
    )


def displaced_prior_scene():
    """The blob at its true pose and a render 7.8 px and 3° off: polygon, true pose, true mask
    (full image), the render (the shape prior) and the true mask in the render's roi."""
    polygon = blob_polygon()
    truth = pose_matrix(240, 180, 0.0)
    true_mask = rasterise(polygon, truth)
    arrays = render(polygon, pose_matrix(246, 175, np.radians(3.0)))
    x0, y0, x1, y1 = arrays.roi
    return polygon, truth, true_mask, arrays, true_mask[y0:y1, x0:x1]


def track_2d(polygon, image, truth, config: RegionConfig, iterations: int) -> tuple[float, float]:
    """A 2D region-only tracker (render, one refinement step, fit a rigid motion; repeated)
    started 8 px and 4° off: its translation (px) and angle (°) errors."""
    pose = pose_matrix(248, 174, np.radians(4.0))
    cue = RegionCue(config)
    for _ in range(iterations):
        correspondences, _ = cue.step(0, image, render(polygon, pose))
        if len(correspondences) < 10:
            break
        pose = fit_pose(correspondences.points_model, correspondences.pixels)
    return pose_error(pose, truth)


# --------------------------------------------------------------------------- 1. timing


def bench_timing(repeats: int) -> None:
    rng = np.random.default_rng(0)
    polygon = blob_polygon()
    truth = pose_matrix(240, 180, 0.0)
    image = textured_image(rng, rasterise(polygon, truth), noise=20.0)
    arrays = render(polygon, pose_matrix(246, 176, 0.03))
    x0, y0, x1, y1 = arrays.roi
    print(
        f"### One refinement step, object {int(np.ptp(polygon[:, 0]))}x"
        f"{int(np.ptp(polygon[:, 1]))} px, ROI {x1 - x0}x{y1 - y0}\n"
    )
    print(
        "| configuration | channels | step wall ms | step CPU ms | features | previous-density"
        " iter. | densities | level set | matching |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    variants = [
        ("default (regularised, rgb+texture, stats 1/4)", {}),
        (
            "the tracker's (CIELAB, no texture)",
            {
                field.name: getattr(TrackerConfig().region, field.name)
                for field in dataclasses.fields(RegionConfig)
            },
        ),
        ("closest point", {"matching": "closest"}),
        ("regularised, finest level 1/2", {"matching_finest_level": 1}),
        ("regularised, 5 SOR sweeps", {"matching_sor_iter": 5}),
        ("re-initialise every 3 iterations", {"reinit_interval": 3}),
        ("6 + 3 level-set iterations", {"num_iter": 6, "num_iter_previous": 3}),
        ("no texture channels", {"texture": False}),
        ("closest, no texture", {"matching": "closest", "texture": False}),
        ("statistics at full resolution", {"statistics_downsample": 1}),
        ("statistics at 1/2", {"statistics_downsample": 2}),
    ]
    for name, overrides in variants:
        cue = RegionCue(RegionConfig(**overrides))
        cue.step(0, image, arrays)  # compile / warm up, stores densities
        walls, cpus, stages = [], [], {}
        for _ in range(repeats):
            wall, cpu = time.perf_counter(), time.process_time()
            correspondences, diagnostics = cue.step(0, image, arrays)
            walls.append(time.perf_counter() - wall)
            cpus.append(time.process_time() - cpu)
            for key, value in diagnostics["timings"].items():
                stages.setdefault(key, []).append(value)
        channels = image_features(image, arrays.roi, cue.config).shape[2]
        median = {key: 1e3 * np.median(value) for key, value in stages.items()}
        print(
            f"| {name} | {channels} | {1e3 * np.median(walls):.1f} | {1e3 * np.median(cpus):.1f}"
            f" | {median['features']:.1f} | {median['level_set_previous']:.1f} | "
            f"{median['densities']:.1f} | {median['level_set']:.1f} | {median['matching']:.1f} |"
        )
    print(
        f"\n{len(correspondences)} contour correspondences; stage columns are wall ms; median of",
        repeats,
        "steps.\n",
    )


# --------------------------------------------------------------------------- 2. matching


def bench_matching(noises, seeds: int, tracker_iterations: int) -> None:
    polygon = blob_polygon()
    truth = pose_matrix(240, 180, 0.0)
    true_mask = rasterise(polygon, truth)
    model_pose = pose_matrix(246, 175, np.radians(3.0))  # the model is off the true pose
    motion = truth @ np.linalg.inv(model_pose)  # model pixel -> its true position
    print("### Contour matching on segmentations of noisy images\n")
    print(
        "Single matching: the projected model is 7.8 px and 3° off; Φ is segmented from the"
        " noisy image without shape prior (λ = 0) starting at the true silhouette, so its contour"
        " is the true one plus image noise. Error: distance of each correspondence to the true"
        " position of its model pixel, and its component along the contour normal (the part a"
        " contour determines; the tangential part of a rotation is not observable from a single"
        " match of a roundish shape). Tracker: a 2D region-only tracker (render, 1 refinement"
        f" step, fit a rigid motion; {tracker_iterations} iterations, default λ) from a pose 8 px"
        " and 4° off.\n"
    )
    print(
        "| noise σ | matching | median error px | normal error median px | normal error mean px"
        " | normal error 90% px | tracker translation error px | tracker angle error ° |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for noise in noises:
        rows = {m: [[], [], [], []] for m in ("closest", "regularised")}
        for seed in range(seeds):
            rng = np.random.default_rng(100 + seed)
            image = textured_image(rng, true_mask, noise)
            arrays = render(polygon, model_pose)
            x0, y0, x1, y1 = arrays.roi
            gy, gx = np.gradient(arrays.sdf)  # contour normals of the model silhouette
            free = RegionConfig(shape_weight=0.0)
            features = image_features(image, arrays.roi, free)
            phi_true = signed_distance(true_mask[y0:y1, x0:x1])
            densities = estimate_densities(features, phi_true, free, roi=arrays.roi)
            phi = evolve_level_set(features, phi_true, densities, free, roi=arrays.roi)
            for matching in rows:
                config = RegionConfig(matching=matching)
                result = contour_correspondences(
                    arrays.mask,
                    arrays.sdf,
                    arrays.points_model,
                    arrays.segment_ids,
                    phi,
                    0,
                    arrays.roi,
                    config,
                )
                source = result.info["source_pixels"].astype(float)
                expected = source @ motion[:2, :2].T + motion[:2, 2]
                error = result.pixels - expected
                local = result.info["source_pixels"] - np.array([x0, y0])
                normal = np.stack([gx[local[:, 1], local[:, 0]], gy[local[:, 1], local[:, 0]]], 1)
                normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-12
                rows[matching][0].append(np.linalg.norm(error, axis=1))
                rows[matching][3].append(np.abs(np.sum(error * normal, axis=1)))
                translation, angle = track_2d(polygon, image, truth, config, tracker_iterations)
                rows[matching][1].append(translation)
                rows[matching][2].append(angle)
        for matching, (errors, translations, angles, normal_errors) in rows.items():
            errors = np.concatenate(errors)
            normal_errors = np.concatenate(normal_errors)
            print(
                f"| {noise:.0f} | {matching} | {np.median(errors):.2f} | "
                f"{np.median(normal_errors):.2f} | {np.mean(normal_errors):.2f} | "
                f"{np.percentile(normal_errors, 90):.2f} | {np.mean(translations):.2f} | "
                f"{np.mean(angles):.2f} |"
            )
    print()


# --------------------------------------------------------------------------- 3. nu


def bench_curvature_weight(weights, noises, seeds: int) -> None:
    _, _, true_mask, arrays, true_local = displaced_prior_scene()
    print("### Contour-length weight ν\n")
    print(
        "IoU of the segmentation with the true silhouette after 3 refinement steps from the"
        " shape prior 7.8 px and 3° off (IoU of the prior itself: "
        f"{_iou(arrays.mask, true_local):.3f}); last column: IoU with the prior on a featureless"
        " image (object and background the same noise, σ = 40), 1 = no drift.\n"
    )
    print("| ν | " + " | ".join(f"IoU σ={n:.0f}" for n in noises) + " | featureless IoU with Φ0 |")
    print("|---" * (len(noises) + 2) + "|")
    for nu in weights:
        config = RegionConfig(curvature_weight=nu)
        cells = []
        for noise in noises:
            values = []
            for seed in range(seeds):
                image = textured_image(np.random.default_rng(200 + seed), true_mask, noise)
                cue = RegionCue(config)
                for _ in range(3):
                    cue.step(0, image, arrays)
                values.append(_iou(cue.segmentation(0)[0] > 0, true_local))
            cells.append(f"{np.mean(values):.4f}")
        flat = []
        for seed in range(seeds):
            rng = np.random.default_rng(300 + seed)
            image = np.clip(rng.normal(128, 40, (HEIGHT, WIDTH, 3)), 0, 255).astype(np.float32)
            cue = RegionCue(config)
            for _ in range(3):
                cue.step(0, image, arrays)
            flat.append(_iou(cue.segmentation(0)[0] > 0, arrays.mask))
        print(f"| {nu:g} | " + " | ".join(cells) + f" | {np.mean(flat):.4f} |")
    print()


# --------------------------------------------------------------------------- 4. 3D prototype


def bench_region_only_3d(noises, iterations: int) -> None:
    """Region-only pose refinement of a textured box in one camera (cf. the paper's Fig. 6)."""
    import imageio.v3 as iio

    from cuetrack.camera import Camera, intrinsics_from_fov, look_at
    from cuetrack.geometry.chain import Pose
    from cuetrack.geometry.twist import exp_twist
    from cuetrack.render.shaded import render_shaded
    from cuetrack.render.tracking import render_tracking
    from cuetrack.solver import GaussNewtonSolver
    from cuetrack.synth.objects import tea_box

    model = tea_box()
    camera = Camera(
        "c0",
        640,
        480,
        intrinsics_from_fov(640, 480, 50),
        np.zeros(0),
        look_at([0.0, -0.5, 0.2], [0, 0, 0]),
    )
    truth = Pose(np.eye(4))
    try:
        background = iio.imread("/work/shared/data/skimage-backgrounds/gravel.png")
    except OSError:
        background = textured_image(np.random.default_rng(5), np.zeros((480, 640), bool), 0)
        background = background.astype(np.uint8)
    if background.ndim == 2:
        background = np.dstack([background] * 3)
    clean = render_shaded([(model, truth)], camera, background=background).image
    start = Pose(exp_twist(np.array([0.008, 0.008, -0.008, 0.04, -0.04, 0.04])))
    solver = GaussNewtonSolver()

    def error(pose):
        delta = np.linalg.inv(truth.object2world) @ pose.object2world
        cos = np.clip((np.trace(delta[:3, :3]) - 1) / 2, -1, 1)
        return 1e3 * np.linalg.norm(delta[:3, 3]), np.degrees(np.arccos(cos))

    print("### Region-only 3D refinement (render, region step, Gauss-Newton solve; repeated)\n")
    print(
        f"Textured tea box (16 cm) 0.54 m from one 640x480 camera over a gravel photo; start "
        f"{error(start)[0]:.1f} mm and {error(start)[1]:.1f}° off. Error after k iterations"
        " (translation mm / rotation °).\n"
    )
    steps = list(range(0, iterations + 1, 3))
    print("| noise σ | matching | " + " | ".join(f"k={k}" for k in steps) + " | ms per iteration |")
    print("|---|---" + "|---" * len(steps) + "|---|")
    rng = np.random.default_rng(0)
    for noise in noises:
        noisy = clean.astype(np.float32) + rng.normal(0, noise, clean.shape)
        image = np.clip(noisy, 0, 255).astype(np.float32)
        for matching in ("closest", "regularised"):
            cue = RegionCue(RegionConfig(matching=matching))
            pose, history, times = start, [error(start)], []
            for _ in range(iterations):
                tic = time.perf_counter()
                arrays = render_tracking(model, pose, camera)
                correspondences, _ = cue.step(0, image, arrays)
                pose = solver.solve(model, [camera], [correspondences], pose).pose
                times.append(time.perf_counter() - tic)
                history.append(error(pose))
            cells = " | ".join("{:.1f} / {:.1f}".format(*history[k]) for k in steps)
            print(f"| {noise:.0f} | {matching} | {cells} | {1e3 * np.median(times):.0f} |")
    print()


# --------------------------------------------------------------------------- 5. denoising


def bench_denoising(factors, noises, seeds: int, tracker_iterations: int) -> None:
    polygon, truth, true_mask, arrays, true_local = displaced_prior_scene()
    base = TrackerConfig().region_for_silhouette(int(np.count_nonzero(true_mask)))
    print("### Noise-adaptive pre-smoothing of the features\n")
    print(
        "The tracker's region config (CIELAB, no texture, ρ = "
        f"{base.window_sigma} px) with ``denoise_per_grey_level`` f: estimated noise level of the"
        " region of interest, the smoothing σ it gives, IoU of the segmentation with the true"
        " silhouette after 3 steps from the prior 7.8 px and 3° off (prior's IoU "
        f"{_iou(arrays.mask, true_local):.3f}), and the 2D region-only tracker (as in the matching"
        f" table, {tracker_iterations} steps from 8 px and 4° off), mean over {seeds} seeds.\n"
    )
    print("| noise σ | estimate | f | smoothing px | IoU | tracker px | tracker ° |")
    print("|---|---|---|---|---|---|---|")
    for noise in noises:
        images = [
            textured_image(np.random.default_rng(400 + seed), true_mask, noise)
            for seed in range(seeds)
        ]
        estimate = np.mean([estimate_noise_level(im, arrays.roi) for im in images])
        for factor in factors:
            config = dataclasses.replace(base, denoise_per_grey_level=factor)
            ious, translations, angles, sigmas = [], [], [], []
            for image in images:
                sigmas.append(denoise_sigma(image, arrays.roi, config))
                cue = RegionCue(config)
                for _ in range(3):
                    cue.step(0, image, arrays)
                ious.append(_iou(cue.segmentation(0)[0] > 0, true_local))
                translation, angle = track_2d(polygon, image, truth, config, tracker_iterations)
                translations.append(translation)
                angles.append(angle)
            print(
                f"| {noise:.0f} | {estimate:.1f} | {factor:g} | {np.mean(sigmas):.2f} | "
                f"{np.mean(ious):.4f} | {np.mean(translations):.2f} | {np.mean(angles):.2f} |"
            )
    print()


def _iou(a, b) -> float:
    return float(np.count_nonzero(a & b) / np.count_nonzero(a | b))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions and seeds")
    parser.add_argument(
        "--sections",
        default="timing,matching,nu,3d,denoise",
        help="comma-separated subset of timing, matching, nu, 3d, denoise",
    )
    args = parser.parse_args()
    quick = args.quick
    sections = set(args.sections.split(","))
    print("## Region cue benchmark\n")
    print(f"Defaults: {dataclasses.asdict(RegionConfig())}\n")
    if "timing" in sections:
        bench_timing(repeats=10 if quick else 30)
    if "matching" in sections:
        bench_matching([0, 20, 40, 60], seeds=1 if quick else 3, tracker_iterations=10)
    if "nu" in sections:
        bench_curvature_weight([0, 0.5, 1, 2, 4, 8], [20, 40, 60], seeds=1 if quick else 2)
    if "3d" in sections:
        bench_region_only_3d([0, 40], iterations=15)
    if "denoise" in sections:
        bench_denoising(
            [0, 0.015, 0.025], [0, 20, 40, 60, 80], seeds=2 if quick else 4, tracker_iterations=10
        )


if __name__ == "__main__":
    main()
