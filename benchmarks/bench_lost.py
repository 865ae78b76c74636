"""Lost-track detector (the tracker's ``status == "lost"``): how often it fires on frames that are
lost and on frames that are tracked, on synthetic runs with ground truth.

A frame counts as **lost** when its rotation error is over 10° or its translation error over 10 %
of the object's diameter, as **tracked** when they are under 5° and 5 %; frames in between are
left out. The default runs (each synthesised and tracked here, 640x480):

* ``teabox-fast`` (40 frames), all cues and region only (region alone loses the box);
* ``stereo-noise`` at σ = 80 (80 frames), all cues and region only;
* ``occluders`` (80 frames), with and without occlusion detection;
* ``puncher-noise`` (40 frames; a homogeneous object whose silhouette leaves its depth ambiguous);
* ``teabox-fast`` seen by a camera whose principal point is moved by 0.45 of the image width, so
  that the box leaves the frame within a few frames (``edge``), and by a camera with a fifth of
  the focal length, the box about 30 px wide (``small``).

``--runs DIR [DIR ...]`` adds run folders tracked elsewhere (``diagnostics.jsonl`` with the
errors, e.g. the runs of ``cuetrack bench --suite rbot``; their diameter is taken from
``evaluation.json`` or the bench's ``result.json``, else from the sequence named in
``--runs-sequence``).

Printed as Markdown: per run, the lost and tracked frames and how many the detector flagged, the
first lost frame and the first flagged frame from there on; then the detection and false-alarm
rates over all runs for the tracker's rule and for its parts recomputed from the diagnostics
(IoU of segmentation and projected silhouette under 0.5 / under 0.9, the refinement using every
round without settling).

Run: ``python benchmarks/bench_lost.py [--data DIR] [--runs DIR ...]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path

from cuetrack.camera import Camera, CameraRig
from cuetrack.io.sequence import open_sequence
from cuetrack.synth import build_preset, write_preset
from cuetrack.synth.scenes import write_scene
from cuetrack.tracking.run import build_config, track_sequence

LOST_ROTATION_DEG, LOST_FRACTION = 10.0, 0.10
TRACKED_ROTATION_DEG, TRACKED_FRACTION = 5.0, 0.05

#: name -> (sequence recipe, cues, tracker overrides)
RUNS = {
    "teabox-fast all": ("teabox-fast", "region,flow,sift", ()),
    "teabox-fast region": ("teabox-fast", "region", ()),
    "stereo-noise σ=80 all": ("stereo-noise-80", "region,flow,sift", ()),
    "stereo-noise σ=80 region": ("stereo-noise-80", "region", ()),
    "occluders all": ("occluders", "region,flow,sift", ()),
    "occluders no occlusion detection": ("occluders", "region,flow,sift", ("occlusion_detection=false",)),
    "puncher-noise all": ("puncher-noise", "region,flow,sift", ()),
    "teabox leaving the frame all": ("edge", "region,flow,sift", ()),
    "teabox at a fifth of the size all": ("small", "region,flow,sift", ()),
}


def synthesise(recipe: str, folder: Path) -> Path:
    out = folder / recipe
    if (out / "sequence.json").exists():
        return out
    if recipe == "teabox-fast":
        write_preset("teabox-fast", out, seed=0, frames=40, progress=False)
    elif recipe == "stereo-noise-80":
        write_preset("stereo-noise", out, seed=0, frames=80, noise=80.0, progress=False)
    elif recipe in ("occluders", "puncher-noise"):
        write_preset(recipe, out, seed=0, frames=80 if recipe == "occluders" else 40, progress=False)
    else:
        scene = build_preset("teabox-fast", seed=0, frames=30)
        camera = scene.cameras[0]
        k = camera.K.copy()
        if recipe == "edge":
            k[0, 2] += 0.45 * camera.width
        else:  # small
            k[0, 0] *= 0.2
            k[1, 1] *= 0.2
        moved = Camera(camera.name, camera.width, camera.height, k, camera.dist, camera.world2camera)
        write_scene(dataclasses.replace(scene, cameras=CameraRig([moved])), out, progress=False)
    return out


def frame_rows(run_dir: Path, diameter_mm: float) -> list[dict]:
    rows = []
    for line in (run_dir / "diagnostics.jsonl").read_text().splitlines():
        d = json.loads(line)
        if d.get("rotation_error_deg") is None or "region" not in d:
            continue
        rot, trans = d["rotation_error_deg"], d["translation_error_mm"]
        lost = rot > LOST_ROTATION_DEG or trans > LOST_FRACTION * diameter_mm
        tracked = rot < TRACKED_ROTATION_DEG and trans < TRACKED_FRACTION * diameter_mm
        if not (lost or tracked):
            continue
        agreement = [c["agreement"] for c in d["region"].values() if c.get("agreement") is not None]
        rows.append(
            {
                "frame": d["frame"],
                "lost": lost,
                "flagged": d.get("status") == "lost",
                "iou": min(agreement) if agreement else None,
                "unconverged": d.get("refinement_converged") is False,
            }
        )
    return rows


def run_diameter(run_dir: Path, fallback: float | None) -> float:
    evaluation = run_dir / "evaluation.json"
    if evaluation.exists():
        criteria = json.loads(evaluation.read_text()).get("criteria", {})
        if criteria.get("diameter_mm"):
            return float(criteria["diameter_mm"])
    result = run_dir / "result.json"  # a `cuetrack bench` run
    if result.exists() and json.loads(result.read_text()).get("diameter_mm"):
        return float(json.loads(result.read_text())["diameter_mm"])
    if fallback is None:
        raise SystemExit(f"no diameter for {run_dir}: give --runs-sequence")
    return fallback


def per_run_table(results: dict) -> str:
    lines = [
        "| run | lost frames | flagged | tracked frames | flagged | first lost | first flag from there |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, rows in results.items():
        lost = [r for r in rows if r["lost"]]
        tracked = [r for r in rows if not r["lost"]]
        first = lost[0]["frame"] if lost else None
        flag = next((r["frame"] for r in rows if first is not None and r["frame"] >= first and r["flagged"]), None)
        lines.append(
            f"| {name} | {len(lost)} | {sum(r['flagged'] for r in lost)} | {len(tracked)} | "
            f"{sum(r['flagged'] for r in tracked)} | {first if first is not None else '-'} | "
            f"{flag if flag is not None else '-'} |"
        )
    return "\n".join(lines)


def rule_table(results: dict) -> str:
    rows = [r for run in results.values() for r in run]
    lost = [r for r in rows if r["lost"]]
    tracked = [r for r in rows if not r["lost"]]
    rules = {
        "the tracker's status": lambda r: r["flagged"],
        "IoU < 0.5": lambda r: r["iou"] is not None and r["iou"] < 0.5,
        "IoU < 0.9": lambda r: r["iou"] is not None and r["iou"] < 0.9,
        "refinement did not settle": lambda r: r["unconverged"],
    }
    lines = [
        f"{len(lost)} lost and {len(tracked)} tracked frames in {len(results)} runs.",
        "",
        "| rule | lost frames flagged | tracked frames flagged |",
        "|---|---|---|",
    ]
    for name, rule in rules.items():
        hits = sum(rule(r) for r in lost)
        alarms = sum(rule(r) for r in tracked)
        lines.append(
            f"| {name} | {hits} ({100 * hits / max(len(lost), 1):.1f} %) | "
            f"{alarms} ({100 * alarms / max(len(tracked), 1):.2f} %) |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None, help="folder to keep the synthesised sequences")
    parser.add_argument("--runs", type=Path, nargs="*", default=[], help="extra run folders")
    parser.add_argument("--runs-sequence", type=Path, default=None, help="sequence of the extra runs (diameter)")
    parser.add_argument("--only-runs", action="store_true", help="skip the default runs")
    args = parser.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        data = args.data or Path(tmp) / "data"
        runs = Path(tmp) / "runs"
        for name, (recipe, cues, overrides) in ({} if args.only_runs else RUNS).items():
            sequence = open_sequence(synthesise(recipe, data))
            run_dir = runs / name.replace(" ", "_")
            track_sequence(
                sequence, run_dir, build_config(None, list(overrides), cues), overlays=False, progress=False
            )
            results[name] = frame_rows(run_dir, 1e3 * sequence.model.diameter)
            print(f"{name}: {len(results[name])} frames", flush=True)
    fallback = None
    if args.runs_sequence is not None:
        fallback = 1e3 * open_sequence(args.runs_sequence).model.diameter
    for run_dir in args.runs:
        if (run_dir / "diagnostics.jsonl").exists():
            results[run_dir.name] = frame_rows(run_dir, run_diameter(run_dir, fallback))
    print()
    print(per_run_table(results))
    print()
    print(rule_table(results))


if __name__ == "__main__":
    main()
