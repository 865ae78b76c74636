"""Benchmark of the optical-flow cue (Section III-A/B, Eqs. 6-8) on synthetic pairs.

A textured object region (a photo mapped onto a wobbly ellipse, about 256 x 240 pixels) moves
with a known affine motion over a different, static background; average endpoint error (EPE)
inside the object region, median run time, and the correlation between the confidence c(x)
of Eq. (8) and the true EPE (the tracker's c, from the energy averaged over a window and the
distance to the region's edge, and, rows marked "pixel energy", Eq. (8) of the pixel's own
energy). Ours (quadratic and robust smoothness) side by side with OpenCV
DIS (ultrafast, medium) and DIS (medium) + ``cv2.VariationalRefinement``.

Cases: textured object (rotation 3°, scale 1.02, translation (3, -2)); homogeneous object with
Gaussian noise σ = 20; large motion (translation (16, -12) plus 4°, about 20 px); an occluding
patch moving the other way, with r(x) from the known occluder mask versus r ≡ 1.

A third table compares, at the tracker's α = 200, the data term kept up to the mask's edge
with it faded out over the outer 4 pixels (``boundary_data_px``), on those cases and on a thin,
weakly textured, anti-aliased bar gliding over a static textured background.

A second table is the tracker's case: the flow starts from a good initial flow (the true flow,
3 % too short, offset by (0.3, -0.2) px) with a 3-level pyramid, with the harmonic extension in
a band around the mask (default) and over the whole region of interest.

Run: ``python benchmarks/bench_flow.py [--repeats N]``; prints Markdown tables. OpenCV is
limited to one thread; our kernels are single-threaded.
"""

from __future__ import annotations

import argparse
import functools
import time
from pathlib import Path

import cv2
import imageio.v3 as iio
import numpy as np
from scipy.ndimage import distance_transform_edt, map_coordinates
from scipy.stats import pearsonr, spearmanr

from cuetrack.cues.flow import FlowConfig, compute_flow, reference_flow, to_grey

PIXEL_ENERGY = ", pixel energy"
DATA = Path("/work/shared/data/skimage-backgrounds")
FRAME = 384


def _load_grey(name: str) -> np.ndarray:
    return to_grey(iio.imread(DATA / name)).astype(np.float64)


def _crop(image: np.ndarray, offset=(0, 0)) -> np.ndarray:
    y, x = offset
    return image[y : y + FRAME, x : x + FRAME]


def _object_inside(x, y):
    """Wobbly ellipse centred in the frame, about 256 x 240 pixels."""
    dx = x - FRAME / 2
    dy = y - FRAME / 2
    angle = np.arctan2(dy, dx)
    radius = np.hypot(dx / 128.0, dy / 120.0)
    return radius < 1.0 + 0.05 * np.sin(3 * angle) - 0.05


def _motion(angle_deg, scale, translation):
    """Affine map about the frame centre: x -> s R (x - c) + c + t, and its inverse."""
    a = np.deg2rad(angle_deg)
    matrix = scale * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    inverse = np.linalg.inv(matrix)
    centre = np.array([FRAME / 2, FRAME / 2])
    t = np.asarray(translation, float)

    def forward(x, y):
        px, py = x - centre[0], y - centre[1]
        return matrix[0, 0] * px + matrix[0, 1] * py + centre[0] + t[0], matrix[1, 0] * px + matrix[
            1, 1
        ] * py + centre[1] + t[1]

    def backward(x, y):
        px, py = x - centre[0] - t[0], y - centre[1] - t[1]
        return inverse[0, 0] * px + inverse[0, 1] * py + centre[0], inverse[1, 0] * px + inverse[
            1, 1
        ] * py + centre[1]

    return forward, backward


def make_pair(texture, background, motion, noise_sigma=0.0, occluder=None, rng=None):
    """Frames, object mask at t, ground-truth flow and the occlusion weight r(x).

    ``texture`` and ``background`` are full-size grey arrays (sampled with cubic splines);
    ``occluder`` = (texture, (x0, y0, size), (dx, dy)) pastes a square patch on top that moves by
    (dx, dy).
    """
    forward, backward = motion
    ys, xs = np.mgrid[0:FRAME, 0:FRAME].astype(np.float64)
    mask0 = _object_inside(xs, ys)
    source_x, source_y = backward(xs, ys)
    mask1 = _object_inside(source_x, source_y)
    object1 = map_coordinates(texture, [source_y, source_x], order=3, mode="mirror")
    image0 = np.where(mask0, texture[:FRAME, :FRAME], background[:FRAME, :FRAME])
    image1 = np.where(mask1, object1, background[:FRAME, :FRAME])
    forward_x, forward_y = forward(xs, ys)
    flow = np.stack([forward_x - xs, forward_y - ys], axis=-1)
    weights = np.ones((FRAME, FRAME))
    if occluder is not None:
        patch_texture, (px, py, size), (dx, dy) = occluder
        occ0 = (xs >= px) & (xs < px + size) & (ys >= py) & (ys < py + size)
        occ1 = (xs >= px + dx) & (xs < px + dx + size) & (ys >= py + dy) & (ys < py + dy + size)
        image0 = np.where(occ0, patch_texture[:FRAME, :FRAME], image0)
        moved = map_coordinates(patch_texture, [ys - dy, xs - dx], order=3, mode="mirror")
        image1 = np.where(occ1, moved, image1)
        # r = 0 where x is occluded at t or its destination φ(x) is occluded at t+1.
        dest_occluded = (
            (forward_x >= px + dx)
            & (forward_x < px + dx + size)
            & (forward_y >= py + dy)
            & (forward_y < py + dy + size)
        )
        weights = np.where(occ0 | dest_occluded, 0.0, 1.0)
    if noise_sigma > 0:
        rng = rng or np.random.default_rng(0)
        image0 = image0 + rng.normal(0, noise_sigma, image0.shape)
        image1 = image1 + rng.normal(0, noise_sigma, image1.shape)
    image0 = np.clip(image0, 0, 255).astype(np.float32)
    image1 = np.clip(image1, 0, 255).astype(np.float32)
    return image0, image1, mask0, flow, weights


def cases():
    astronaut = _load_grey("astronaut.png")
    coffee = _load_grey("coffee.png")
    brick = _load_grey("brick.png")
    gravel = _load_grey("gravel.png")
    grass = _load_grey("grass.png")
    rng = np.random.default_rng(1)
    yield (
        "textured (3°, ×1.02, (3,−2))",
        make_pair(astronaut, brick, _motion(3.0, 1.02, (3.0, -2.0))),
        None,
    )
    homogeneous = np.full_like(astronaut, 90.0)
    yield (
        "homogeneous + noise σ=20",
        make_pair(homogeneous, gravel, _motion(2.0, 1.0, (4.0, 2.0)), noise_sigma=20.0, rng=rng),
        None,
    )
    yield (
        "large motion ((16,−12), 4°)",
        make_pair(coffee[8:, 60:], grass, _motion(4.0, 1.0, (16.0, -12.0))),
        None,
    )
    occluded = make_pair(
        astronaut[60:, 30:],
        brick,
        _motion(2.0, 1.0, (5.0, 3.0)),
        occluder=(gravel, (150, 140, 80), (-10.0, 6.0)),
    )
    yield "occluder, r from mask", occluded, "weights"
    yield "occluder, r ≡ 1", occluded, None


def thin_case():
    """A thin (≈ 140 × 24 px), weakly textured bar gliding over a static, textured background,
    its edges anti-aliased (coverage of 4 × 4 samples per pixel): the pixels along the mask's
    edge mix the two, which ``FlowConfig.boundary_data_px`` is for."""
    rng = np.random.default_rng(2)
    background = _crop(_load_grey("coffee.png"), (0, 100)).astype(np.float64)
    noise = cv2.GaussianBlur(rng.standard_normal((FRAME, FRAME)).astype(np.float32), (0, 0), 4.0)
    texture = 150.0 + 12.0 * noise / noise.std()
    shift = np.array([3.0, 1.5])

    def coverage(cx, cy, samples=4):
        ys, xs = np.mgrid[0 : FRAME * samples, 0 : FRAME * samples].astype(np.float64)
        xs, ys = (xs + 0.5) / samples - 0.5, (ys + 0.5) / samples - 0.5
        inside = ((xs - cx) / 70.0) ** 2 + ((ys - cy) / 12.0) ** 2 < 1
        return inside.reshape(FRAME, samples, FRAME, samples).mean(axis=(1, 3))

    centre = FRAME / 2
    a0, a1 = coverage(centre, centre), coverage(centre + shift[0], centre + shift[1])
    ys, xs = np.mgrid[0:FRAME, 0:FRAME].astype(np.float64)
    moved = map_coordinates(texture, [ys - shift[1], xs - shift[0]], order=3, mode="mirror")
    image0 = (background * (1 - a0) + texture * a0).astype(np.float32)
    image1 = (background * (1 - a1) + moved * a1).astype(np.float32)
    flow = np.broadcast_to(shift, (FRAME, FRAME, 2)).copy()
    return image0, image1, a0 >= 0.5, flow, np.ones((FRAME, FRAME))


def _timed(function, repeats):
    """Result and median wall time; the median CPU time of this process is kept in ``CPU_TIMES``."""
    times = []
    cpu_times = []
    result = None
    for _ in range(repeats):
        start = time.perf_counter()
        cpu_start = time.process_time()
        result = function()
        cpu_times.append(time.process_time() - cpu_start)
        times.append(time.perf_counter() - start)
    CPU_TIMES.append(float(np.median(cpu_times)))
    return result, float(np.median(times))


CPU_TIMES: list = []
BANDS = ((0, 3), (3, 12), (12, 25), (25, 10_000))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--repeats", type=int, default=5, help="timing repeats per method (median reported)"
    )
    parser.add_argument(
        "--alphas",
        type=lambda text: [float(v) for v in text.split(",") if v.strip()],
        default=[],
        help="extra quadratic smoothness weights to compare, e.g. 200,400",
    )
    args = parser.parse_args(argv)
    # One core for everything (OpenCV would otherwise thread its filters and DIS).
    cv2.setNumThreads(1)
    methods = {
        "ours quadratic α=800": FlowConfig(),
        "ours robust α=50": FlowConfig(robust_smoothness=True),
    }
    for alpha in args.alphas:
        methods[f"ours quadratic α={alpha:g}"] = FlowConfig(smoothness_weight=alpha)
    references = ["dis_ultrafast", "dis_medium", "dis_variational"]
    # Compile the kernels outside the timings.
    warm = next(cases())[1]
    for config in methods.values():
        compute_flow(warm[0], warm[1], mask=warm[2], config=config)
    rows = []
    correlations = []
    bands = []
    pooled = {key: ([], []) for label in methods for key in (label, label + PIXEL_ENERGY)}
    for name, (image0, image1, mask, flow_true, weights), weight_mode in cases():
        row = {"case": name}
        for label, config in methods.items():
            run = functools.partial(
                compute_flow,
                image0,
                image1,
                mask=mask,
                weights=weights if weight_mode else None,
                config=config,
            )
            result, seconds = _timed(run, args.repeats)
            x0, y0, x1, y1 = result.roi
            error = np.linalg.norm(result.flow - flow_true[y0:y1, x0:x1], axis=-1)[result.mask]
            row[label] = (float(error.mean()), seconds, CPU_TIMES[-1])
            distance = distance_transform_edt(result.mask)[result.mask]
            # c as the tracker uses it, and Eq. (8) of the pixel's own energy (no window, no
            # boundary factor; the texture factor in both)
            texture = 1.0 if result.texture_weight is None else result.texture_weight[result.mask]
            energy = result.energy_density[result.mask]
            pixel = np.nan_to_num(config.confidence_scale / (1.0 + energy))
            for key, confidence in (
                (label, result.confidence[result.mask]),
                (label + PIXEL_ENERGY, pixel * texture),
            ):
                pooled[key][0].append(confidence)
                pooled[key][1].append(error)
                correlations.append(
                    (
                        name,
                        key,
                        pearsonr(confidence, error)[0],
                        spearmanr(confidence, error)[0],
                        float(np.median(confidence)),
                    )
                )
            bands.append(
                (name, label)
                + tuple(float(error[(distance > lo) & (distance <= hi)].mean()) for lo, hi in BANDS)
            )
            if name.startswith("large"):
                row["roi"] = f"{x1 - x0}×{y1 - y0}"
        ys, xs = np.nonzero(mask)
        roi = (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
        for method in references:
            run = functools.partial(reference_flow, image0, image1, method=method, roi=roi)
            flow, seconds = _timed(run, args.repeats)
            error = np.linalg.norm(flow - flow_true[roi[1] : roi[3], roi[0] : roi[2]], axis=-1)[
                mask[roi[1] : roi[3], roi[0] : roi[2]]
            ]
            row[method] = (float(error.mean()), seconds, CPU_TIMES[-1])
        rows.append(row)
    # The tracker's case: a start value from the SIFT pose (here the true flow, 3 % too short and
    # offset by (0.3, -0.2) px) and a shallow pyramid (3 levels); the harmonic extension in a
    # band around the mask (default) against the whole ROI.
    guess_methods = {
        "guess, 3 levels": FlowConfig(max_levels=3),
        "guess, 3 levels, extension_band=None": FlowConfig(max_levels=3, extension_band=None),
    }
    guess_rows = []
    for name, (image0, image1, mask, flow_true, weights), weight_mode in cases():
        guess = flow_true * 0.97 + np.array([0.3, -0.2])
        row = {"case": name}
        for label, config in guess_methods.items():
            run = functools.partial(
                compute_flow,
                image0,
                image1,
                mask=mask,
                weights=weights if weight_mode else None,
                config=config,
                initial_flow=guess,
            )
            result, seconds = _timed(run, args.repeats)
            x0, y0, x1, y1 = result.roi
            error = np.linalg.norm(result.flow - flow_true[y0:y1, x0:x1], axis=-1)[result.mask]
            row[label] = (float(error.mean()), seconds)
        guess_rows.append(row)
    # The data term faded out at the mask's edge, at the tracker's alpha: every case above and
    # the thin bar over a static background.
    fade_methods = {
        "α=200": FlowConfig(smoothness_weight=200.0),
        "α=200, boundary_data_px=4": FlowConfig(smoothness_weight=200.0, boundary_data_px=4.0),
    }
    fade_rows = []
    all_cases = list(cases()) + [("thin weak bar over a static background", thin_case(), None)]
    for name, (image0, image1, mask, flow_true, weights), weight_mode in all_cases:
        row = {"case": name}
        for label, config in fade_methods.items():
            result = compute_flow(
                image0, image1, mask=mask, weights=weights if weight_mode else None, config=config
            )
            x0, y0, x1, y1 = result.roi
            error = np.linalg.norm(result.flow - flow_true[y0:y1, x0:x1], axis=-1)[result.mask]
            row[label] = float(error.mean())
        fade_rows.append(row)
    labels = list(methods) + references
    print("| case | " + " | ".join(labels) + " |")
    print("|---|" + "---|" * len(labels))
    for row in rows:
        cells = [f"{row[label][0]:.3f} px / {row[label][1] * 1e3:.0f} ms" for label in labels]
        print(f"| {row['case']} | " + " | ".join(cells) + " |")
    print()
    print(
        "Mean EPE inside the object region / median wall time (region of interest plus search margin)."
    )
    print()
    large = next(row for row in rows if "roi" in row)
    print(
        f"Median CPU time (one thread), large-motion case, region {large['roi']}: "
        + ", ".join(f"{label} {large[label][2] * 1e3:.0f} ms" for label in labels)
    )
    print()
    print("Tracker case (initial flow given, 3 levels), mean EPE / median wall time:")
    print()
    print("| case | " + " | ".join(guess_methods) + " |")
    print("|---|" + "---|" * len(guess_methods))
    for row in guess_rows:
        cells = [
            f"{row[label][0]:.3f} px / {row[label][1] * 1e3:.0f} ms" for label in guess_methods
        ]
        print(f"| {row['case']} | " + " | ".join(cells) + " |")
    print()
    print("The data term faded out over the mask's outer pixels (`boundary_data_px`), mean EPE:")
    print()
    print("| case | " + " | ".join(fade_methods) + " |")
    print("|---|" + "---|" * len(fade_methods))
    for row in fade_rows:
        print(f"| {row['case']} | " + " | ".join(f"{row[label]:.3f} px" for label in fade_methods) + " |")
    print()
    print("| case | method | Pearson(c, EPE) | Spearman(c, EPE) | median c |")
    print("|---|---|---|---|---|")
    for name, label, pearson, spearman, median in correlations:
        print(f"| {name} | {label} | {pearson:+.2f} | {spearman:+.2f} | {median:.2f} |")
    for label, (confidences, errors) in pooled.items():
        confidence = np.concatenate(confidences)
        error = np.concatenate(errors)
        print(
            f"| all cases pooled | {label} | {pearsonr(confidence, error)[0]:+.2f} | "
            f"{spearmanr(confidence, error)[0]:+.2f} | {np.median(confidence):.2f} |"
        )
    print()
    print("Mean EPE of ours by distance to the mask boundary (px):")
    print()
    print(
        "| case | method | "
        + " | ".join(f"{lo}–{hi}" if hi < 10_000 else f"> {lo}" for lo, hi in BANDS)
        + " |"
    )
    print("|---|---|" + "---|" * len(BANDS))
    for name, label, *values in bands:
        print(f"| {name} | {label} | " + " | ".join(f"{value:.3f}" for value in values) + " |")


if __name__ == "__main__":
    main()
