"""Fig. 6 analogue: region-only refinement from perturbed poses (Section IV, Eqs. 11-15).

For a textured object (``teabox-fast``, stereo) and a homogeneous one (``puncher-noise`` without
noise, one camera), frame 0 is refined from the true pose moved by the paper's twist
0.016·(10, 10, 10, 0.5, 0.5, 0.5)·θ (translation unit 1/20 of the object's diameter, see
:func:`cuetrack.eval.experiments.perturbed_pose`). A round renders the model at the current
pose in every camera, runs one :meth:`RegionCue.step` per camera (the tracker's region config:
CIELAB colour channels, the density window ρ = clip(0.05 sqrt(silhouette area), 4, 24) px per
render, :meth:`TrackerConfig.region_for_silhouette`),
fuses the contour correspondences and solves for the pose (Gauss-Newton); rounds repeat until
the mean vertex motion of a round is below 5e-4 of the diameter or 15 rounds.

Prints a Markdown table (θ × object: mean vertex error before / after in mm and % of the
diameter, rounds used, median time per region step) and writes a plot of error against θ.

Run: ``python benchmarks/bench_fig6.py [--quick] [--plot fig6.png] [--json out.json]
[--set field=value ...]`` (``--set`` overrides RegionConfig fields, e.g. ``--set
num_iter=10``; ``--compare before.json`` adds the columns of an earlier run).

``--scales 0.25,0.5,1`` refines coarse to fine instead (not what the tracker does): the same
rounds on images and cameras scaled to 1/4, then 1/2, then full size, each level from the
pose of the coarser one; ``--rounds`` and ``--tol`` set each level's limits. Measured (30
rounds, tol 2e-4, % of the diameter after refinement, θ = 1 / 2 / 5 / 10 / 15 / 20): puncher
0.44 / 0.42 / 1.08 / 1.08 / 0.98 / 0.99 against 0.43 / 0.44 / 0.35 / 3.31 / 39.2 / 30.7 at full
size only (15 rounds); the tea box does not gain (its bottom band has the table's colour at
every scale).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import cv2
import numpy as np

from cuetrack.cues.region import RegionConfig, RegionCue
from cuetrack.eval.experiments import perturbed_pose
from cuetrack.fusion import fuse
from cuetrack.io.sequence import open_sequence
from cuetrack.render.tracking import render_tracking
from cuetrack.solver import GaussNewtonSolver
from cuetrack.synth import write_preset
from cuetrack.tracking.config import TrackerConfig

THETAS = (1, 2, 5, 10, 15, 20, 30, 40)
OBJECTS = {
    "teabox (textured)": ("teabox-fast", {}),
    "puncher (homogeneous)": ("puncher-noise", {"noise": 0}),
}
MAX_ROUNDS = 15


def sequence_dir(preset: str, options: dict, cache: Path) -> Path:
    """Frame 0-1 of a preset, written once into ``cache``."""
    key = preset + "".join(f"-{k}{v}" for k, v in sorted(options.items()))
    folder = cache / key
    if not (folder / "done").exists():
        write_preset(preset, folder, seed=0, frames=2, progress=False, **options)
        (folder / "done").write_text("ok")
    return folder


WINDOW = {}  # TrackerConfig overrides of the window rule (--window)


def region_config(base: RegionConfig, render) -> RegionConfig:
    """ρ scaled with the silhouette's size, as the tracker does."""
    tracker = dataclasses.replace(TrackerConfig(), region=base, **WINDOW)
    return tracker.region_for_silhouette(int(np.count_nonzero(render.mask)))


def vertex_error_mm(model, a, b) -> float:
    return 1e3 * float(
        np.linalg.norm(model.posed_vertices(a) - model.posed_vertices(b), axis=1).mean()
    )


def scaled_views(cameras, images, scale: float):
    """The cameras and images of a coarser level: sizes times ``scale`` (area averaging)."""
    if scale == 1:
        return list(cameras), list(images)
    views = [
        c.with_size(max(round(c.width * scale), 1), max(round(c.height * scale), 1))
        for c in cameras
    ]
    resized = [
        cv2.resize(np.asarray(image), (view.width, view.height), interpolation=cv2.INTER_AREA)
        for image, view in zip(images, views)
    ]
    return views, resized


def refine(
    sequence, theta: float, base: RegionConfig, tracker: TrackerConfig, *,
    scales=(1.0,), max_rounds: int = MAX_ROUNDS, tol: float | None = None,
) -> dict:
    """One Fig. 6 refinement of frame 0; errors in mm, rounds, step times. With several
    ``scales`` (e.g. 0.25, 0.5, 1), the rounds run on images and cameras scaled down first,
    each level starting from the pose of the coarser one (``max_rounds`` per level)."""
    model = sequence.model
    truth = sequence.gt_poses[0]
    full_images = sequence.images(0)
    solver = GaussNewtonSolver(tracker.solver)
    pose = perturbed_pose(truth, theta, model)
    initial = vertex_error_mm(model, pose, truth)
    tol = (tracker.refinement_tol if tol is None else tol) * model.diameter
    curve = [initial]
    step_ms = []
    rounds = 0
    for scale in scales:
        cameras, images = scaled_views(sequence.cameras, full_images, scale)
        cues = [RegionCue(base) for _ in cameras]
        margin = max(4, round(tracker.roi_margin_px * scale))
        for _ in range(max_rounds):
            contour = []
            for c, camera in enumerate(cameras):
                render = render_tracking(model, pose, camera, margin=margin)
                if not render.mask.any():
                    continue
                cues[c].config = region_config(base, render)
                start = time.perf_counter()
                correspondences, _ = cues[c].step(c, images[c], render)
                step_ms.append(1e3 * (time.perf_counter() - start))
                contour.append(correspondences)
            fused = fuse(contour, [], [], tracker.fusion)
            if not fused:
                break
            result = solver.solve(model, cameras, fused, pose)
            if not result.pose_estimated:
                break
            rounds += 1
            moved = 1e-3 * vertex_error_mm(model, pose, result.pose)
            pose = result.pose
            curve.append(vertex_error_mm(model, pose, truth))
            if moved < tol:
                break
    return {
        "initial_mm": initial,
        "final_mm": curve[-1],
        "rounds": rounds,
        "curve_mm": curve,
        "step_ms": step_ms,
        "diameter_mm": 1e3 * float(model.diameter),
    }


def parse_value(text: str):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="θ = 1, 5, 20 only")
    parser.add_argument("--cache", default="/tmp/cuetrack-fig6", help="sequence folder")
    parser.add_argument("--plot", default="fig6.png", help="output plot ('' for none)")
    parser.add_argument("--json", default="", help="write the results here")
    parser.add_argument("--compare", default="", help="results of an earlier run (--json)")
    parser.add_argument("--objects", default="", help="comma-separated subset of presets")
    parser.add_argument("--thetas", default="", help="comma-separated θ values")
    parser.add_argument("--set", action="append", default=[], help="RegionConfig field=value")
    parser.add_argument(
        "--window", default="", help="ρ relative to sqrt(area) and its upper bound, e.g. 0.09,24"
    )
    parser.add_argument(
        "--scales", default="1", help="image scales refined in turn, coarse first, e.g. 0.25,0.5,1"
    )
    parser.add_argument("--rounds", type=int, default=MAX_ROUNDS, help="most rounds per scale")
    parser.add_argument(
        "--tol", type=float, default=None,
        help="stop a scale when a round moves the vertices less than this times the diameter "
        "(default: TrackerConfig.refinement_tol)",
    )
    args = parser.parse_args(argv)
    if args.window:
        relative, high = (float(v) for v in args.window.split(","))
        low = TrackerConfig().region_window_range_px[0]
        WINDOW.update(region_window_relative=relative, region_window_range_px=(low, high))

    tracker = TrackerConfig()
    overrides = {}
    for item in args.set:
        name, _, value = item.partition("=")
        overrides[name] = parse_value(value)
    base = dataclasses.replace(tracker.region, **overrides)
    thetas = (1, 5, 20) if args.quick else THETAS
    if args.thetas:
        thetas = tuple(float(t) for t in args.thetas.split(","))
    objects = {
        label: spec
        for label, spec in OBJECTS.items()
        if not args.objects or spec[0] in args.objects.split(",")
    }
    scales = tuple(float(v) for v in args.scales.split(","))
    if not all(0 < v <= 1 for v in scales):
        parser.error(f"expected scales in (0, 1], got {args.scales!r}")
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    results = {"config": {k: str(v) for k, v in overrides.items()}, "runs": {}}
    for label, (preset, options) in objects.items():
        sequence = open_sequence(sequence_dir(preset, options, cache))
        # warm up the compiled kernels outside the timings
        refine(sequence, 1, base, tracker)
        options = {"scales": scales, "max_rounds": args.rounds, "tol": args.tol}
        results["runs"][label] = {
            str(t): refine(sequence, t, base, tracker, **options) for t in thetas
        }

    previous = json.loads(Path(args.compare).read_text())["runs"] if args.compare else {}
    print(f"RegionConfig overrides: {overrides or 'none'}; scales {args.scales}, at most "
          f"{args.rounds} rounds per scale, tol {args.tol or tracker.refinement_tol:g}\n")
    header = "| object | θ | before mm (%d) | after mm (%d) | rounds | step ms |"
    rule = "|---|---|---|---|---|---|"
    if previous:
        header += " earlier after mm (%d) | earlier rounds |"
        rule += "---|---|"
    print(header)
    print(rule)
    for label, runs in results["runs"].items():
        for t, run in runs.items():
            d = run["diameter_mm"]
            row = (
                f"| {label} | {float(t):g} | {run['initial_mm']:.1f} "
                f"({100 * run['initial_mm'] / d:.1f}%) | {run['final_mm']:.2f} "
                f"({100 * run['final_mm'] / d:.2f}%) | {run['rounds']} | "
                f"{np.median(run['step_ms']) if run['step_ms'] else float('nan'):.1f} |"
            )
            old = previous.get(label, {}).get(t)
            if previous:
                row += (
                    f" {old['final_mm']:.2f} ({100 * old['final_mm'] / d:.2f}%) | {old['rounds']} |"
                    if old
                    else " - | - |"
                )
            print(row)
    print()
    for label, runs in results["runs"].items():
        ok = [
            float(t)
            for t, r in runs.items()
            if float(t) <= 20 and r["final_mm"] <= 0.01 * r["diameter_mm"]
        ]
        total = [float(t) for t in runs if float(t) <= 20]
        print(f"{label}: target (≤ 1% of diameter for θ ≤ 20) met for {len(ok)}/{len(total)} θ")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for i, (label, runs) in enumerate(results["runs"].items()):
            ts = [float(t) for t in runs]
            d = next(iter(runs.values()))["diameter_mm"]
            colour = f"C{i}"
            ax.plot(
                ts,
                [100 * r["initial_mm"] / d for r in runs.values()],
                ":",
                color=colour,
                label=f"{label}, before",
            )
            ax.plot(
                ts,
                [100 * r["final_mm"] / d for r in runs.values()],
                "o-",
                color=colour,
                label=f"{label}, after",
            )
            old = previous.get(label)
            if old:
                ax.plot(
                    [float(t) for t in old],
                    [100 * r["final_mm"] / d for r in old.values()],
                    "x--",
                    color=colour,
                    alpha=0.6,
                    label=f"{label}, after (earlier)",
                )
        ax.axhline(1.0, color="k", lw=0.8, label="1% of diameter")
        ax.set_xlabel("θ")
        ax.set_ylabel("mean vertex error, % of diameter")
        ax.set_yscale("log")
        ax.legend(fontsize=7)
        ax.set_title("Region-only refinement from perturbed poses (Fig. 6)")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"plot: {args.plot}")
    return results


if __name__ == "__main__":
    main()
