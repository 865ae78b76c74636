"""Fig. 6 analogue: region-only refinement from perturbed poses (Section IV, Eqs. 11-15).

For a textured object (``teabox-fast``, stereo) and a homogeneous one (``puncher-noise`` without
noise, one camera), frame 0 is refined from the true pose moved by the paper's twist
0.016·(10, 10, 10, 0.5, 0.5, 0.5)·θ (translation unit 1/20 of the object's diameter, see
:func:`cuetrack.eval.experiments.perturbed_pose`) with
:func:`cuetrack.tracking.refine.refine_pose`: a round renders the model at the current pose in
every camera, runs one :meth:`RegionCue.step` per camera (the tracker's region config: CIELAB
colour channels, the density window ρ = clip(0.05 sqrt(silhouette area), 4, 24) px per render,
:meth:`TrackerConfig.region_for_silhouette`), fuses the contour correspondences and solves for
the pose (Gauss-Newton). Two settings side by side:

* **paper**: full size only, rounds until the mean vertex motion of a round is below
  ``TrackerConfig.refinement_tol`` (2e-3 of the diameter) or 15 rounds; ``--scales``,
  ``--rounds``, ``--tol`` and ``--set`` (RegionConfig fields, e.g. ``--set num_iter=10``)
  change it;
* **initial refinement**: what ``TrackerConfig.initial_refinement`` runs on a tracker's first
  frame (:func:`cuetrack.tracking.refine.refine_initial_pose`): coarse to fine on images halved
  while the silhouette stays at least ``initial_refinement_min_size_px`` (here 1/4, 1/2, full
  size), up to ``initial_refinement_rounds`` rounds per scale, ``initial_refinement_tol``, and
  ``initial_refinement_density_margin`` (the first densities of each scale leave out the pixels
  near the contour of the perturbed silhouette), and the search from turned starts when the
  result's IoU is low (``initial_refinement_search_*``); ``--set`` applies too.

Prints a Markdown table (θ × object: mean vertex error before and after in mm and % of the
diameter, rounds, median time per region step, for both settings) and writes a plot of error
against θ.

Run: ``python benchmarks/bench_fig6.py [--quick] [--plot fig6.png] [--json out.json]
[--set field=value ...]`` (``--compare before.json`` adds the columns of an earlier run).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from cuetrack.cues.region import RegionConfig
from cuetrack.eval.experiments import perturbed_pose
from cuetrack.io.sequence import open_sequence
from cuetrack.synth import write_preset
from cuetrack.tracking.config import TrackerConfig
from cuetrack.tracking.refine import refine_initial_pose, refine_pose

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


def vertex_error_mm(model, a, b) -> float:
    return 1e3 * float(
        np.linalg.norm(model.posed_vertices(a) - model.posed_vertices(b), axis=1).mean()
    )


def _summary(result, model, start, truth) -> dict:
    """Errors in mm, rounds and step times of a :class:`RefinementResult`."""
    curve = [vertex_error_mm(model, p, truth) for p in [start, *result.poses]]
    return {
        "initial_mm": curve[0],
        "final_mm": curve[-1],
        "rounds": result.rounds,
        "curve_mm": curve,
        "step_ms": result.step_ms,
        "scales": list(result.scales),
        "starts": result.starts,
        "diameter_mm": 1e3 * float(model.diameter),
    }


def refine(
    sequence, theta: float, base: RegionConfig, tracker: TrackerConfig, *,
    scales=(1.0,), max_rounds: int = MAX_ROUNDS, tol: float | None = None,
) -> dict:
    """One Fig. 6 refinement of frame 0 (:func:`refine_pose`)."""
    truth = sequence.gt_poses[0]
    start = perturbed_pose(truth, theta, sequence.model)
    config = dataclasses.replace(tracker, region=base, **WINDOW)
    result = refine_pose(
        sequence.model, sequence.cameras, sequence.images(0), start, config,
        scales=scales, max_rounds=max_rounds, tol=tol,
    )
    return _summary(result, sequence.model, start, truth)


def initial_refinement(sequence, theta: float, base: RegionConfig, tracker: TrackerConfig) -> dict:
    """The same with the tracker's initial refinement (:func:`refine_initial_pose`)."""
    truth = sequence.gt_poses[0]
    start = perturbed_pose(truth, theta, sequence.model)
    config = dataclasses.replace(tracker, region=base, **WINDOW)
    result = refine_initial_pose(sequence.model, sequence.cameras, sequence.images(0), start, config)
    return _summary(result, sequence.model, start, truth)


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
    results = {"config": {k: str(v) for k, v in overrides.items()}, "runs": {}, "initial_refinement": {}}
    for label, (preset, options) in objects.items():
        sequence = open_sequence(sequence_dir(preset, options, cache))
        # warm up the compiled kernels outside the timings
        refine(sequence, 1, base, tracker)
        options = {"scales": scales, "max_rounds": args.rounds, "tol": args.tol}
        results["runs"][label] = {
            str(t): refine(sequence, t, base, tracker, **options) for t in thetas
        }
        results["initial_refinement"][label] = {
            str(t): initial_refinement(sequence, t, base, tracker) for t in thetas
        }

    previous = json.loads(Path(args.compare).read_text())["runs"] if args.compare else {}
    scales_used = {
        label: ",".join(f"{v:g}" for v in next(iter(runs.values()))["scales"])
        for label, runs in results["initial_refinement"].items()
    }
    print(f"RegionConfig overrides: {overrides or 'none'}. Paper: scales {args.scales}, at most "
          f"{args.rounds} rounds per scale, tol {args.tol or tracker.refinement_tol:g}. Initial "
          f"refinement: scales halved while the silhouette is >= "
          f"{tracker.initial_refinement_min_size_px:g} px ({scales_used}), at most "
          f"{tracker.initial_refinement_rounds} rounds per scale, tol "
          f"{tracker.initial_refinement_tol:g}, density margin "
          f"{tracker.initial_refinement_density_margin:g} ρ\n")

    def after(run, d):
        return f"{run['final_mm']:.2f} ({100 * run['final_mm'] / d:.2f}%)"

    header = (
        "| object | θ | before mm (%d) | paper: after mm (%d) | rounds | step ms "
        "| initial refinement: after mm (%d) | rounds (starts) |"
    )
    rule = "|---|---|---|---|---|---|---|---|"
    if previous:
        header += " earlier paper after mm (%d) | earlier rounds |"
        rule += "---|---|"
    print(header)
    print(rule)
    for label, runs in results["runs"].items():
        for t, run in runs.items():
            d = run["diameter_mm"]
            coarse = results["initial_refinement"][label][t]
            row = (
                f"| {label} | {float(t):g} | {run['initial_mm']:.1f} "
                f"({100 * run['initial_mm'] / d:.1f}%) | {after(run, d)} | {run['rounds']} | "
                f"{np.median(run['step_ms']) if run['step_ms'] else float('nan'):.1f} | "
                f"{after(coarse, d)} | {coarse['rounds']} ({coarse['starts']}) |"
            )
            old = previous.get(label, {}).get(t)
            if previous:
                row += f" {after(old, d)} | {old['rounds']} |" if old else " - | - |"
            print(row)
    print()
    for setting in ("runs", "initial_refinement"):
        name = "paper" if setting == "runs" else "initial refinement"
        for label, runs in results[setting].items():
            ok = [
                float(t)
                for t, r in runs.items()
                if float(t) <= 20 and r["final_mm"] <= 0.01 * r["diameter_mm"]
            ]
            total = [float(t) for t in runs if float(t) <= 20]
            print(f"{name}, {label}: target (≤ 1% of diameter for θ ≤ 20) met for "
                  f"{len(ok)}/{len(total)} θ")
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
                label=f"{label}, after (paper)",
            )
            coarse = results["initial_refinement"][label]
            ax.plot(
                [float(t) for t in coarse],
                [100 * r["final_mm"] / d for r in coarse.values()],
                "s-.",
                color=colour,
                label=f"{label}, after (initial refinement)",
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
