"""Benchmark of the whole tracking loop (paper Fig. 2, Sections III-V) on synthetic presets.

For each preset (default ``teabox-fast`` and ``stereo-noise``, 640x480, 15 frames) the
sequence is synthesised into a temporary folder and tracked with
:func:`cuetrack.tracking.run.track_sequence` for the cue sets ``region`` and
``region,flow,sift``, with one camera (``cam0``) and with all cameras. Printed as Markdown:

* ms per frame (median wall clock over the tracked frames; CPU ms per frame: process time
  of the whole run over the tracked frames, the better number on a busy machine) and the
  per-stage medians of the tracker's ``timings_ms`` diagnostics, with the mean refinement
  rounds per frame and the last frame's pose error;
* the median time per call of the stages' entry points (``render_tracking``,
  ``RegionCue.step``, ``compute_flow``, ``match_sift``) and their number of calls per frame.

Everything runs on one core: ``NUMBA_NUM_THREADS=1`` and ``OMP_NUM_THREADS=1`` are set before
numba and OpenCV load and ``cv2.setNumThreads(1)``. A first short run compiles and warms the
numba kernels. ``--json`` writes the numbers and the tracked poses; ``--compare OLD.json`` prints
the speed-ups and the largest pose differences against such a file (two versions of the code
on the same data).

Run ``python benchmarks/bench_tracker.py`` (``--frames N``, ``--presets a,b``,
``--cues "region;region,flow,sift"``, ``--data DIR`` to keep/reuse the synthesised sequences,
``--set KEY=VALUE`` for tracker config overrides as in ``cuetrack track``).
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

import cuetrack.cues.flow as flow_module
import cuetrack.cues.sift as sift_module
import cuetrack.tracking.tracker as tracker_module
from cuetrack.cues.region import RegionCue
from cuetrack.errors import CuetrackError
from cuetrack.io.sequence import open_sequence
from cuetrack.synth import write_preset
from cuetrack.tracking.run import build_config, track_sequence

STAGES = (
    "input",
    "sift",
    "sift_pose",
    "flow",
    "prediction",
    "contour_occlusion",
    "refinement",
    "occlusion",
)


class CallTimer:
    """Wraps the stages' entry points and records wall-clock ms per call."""

    def __init__(self):
        self.calls: dict[str, list[float]] = {}
        self._undo = []

    def _wrap(self, owner, attribute, label):
        original = getattr(owner, attribute)
        calls = self.calls.setdefault(label, [])

        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                calls.append(1e3 * (time.perf_counter() - start))

        setattr(owner, attribute, timed)
        self._undo.append((owner, attribute, original))

    def __enter__(self):
        self._wrap(tracker_module, "render_tracking", "render_tracking")
        self._wrap(RegionCue, "step", "RegionCue.step")
        self._wrap(flow_module, "compute_flow", "compute_flow")
        self._wrap(sift_module, "match_sift", "match_sift")
        return self

    def __exit__(self, *exc):
        for owner, attribute, original in reversed(self._undo):
            setattr(owner, attribute, original)
        self._undo.clear()


def synthesise(preset: str, folder: Path, frames: int) -> Path:
    out = folder / f"{preset}-{frames}"
    if not (out / "sequence.json").exists():
        write_preset(preset, out, seed=0, frames=frames, size=(640, 480), progress=False)
    return out


def run_case(sequence, cues: str, run_dir: Path, frames: int, overrides=()) -> dict:
    config = build_config(None, overrides, cues)
    cpu_start = time.process_time()
    with CallTimer() as timer:
        summary = track_sequence(
            sequence, run_dir, config, frames=(0, frames), overlays=False, progress=False
        )
    cpu_ms = 1e3 * (time.process_time() - cpu_start)
    diagnostics = [
        json.loads(line) for line in (run_dir / "diagnostics.jsonl").read_text().splitlines()
    ]
    tracked = [d for d in diagnostics if "ms_per_frame" in d]
    num_frames = max(len(tracked), 1)
    poses = [
        json.loads(line)["T_world_object"]
        for line in (run_dir / "poses.jsonl").read_text().splitlines()
    ]
    errors = [
        (d.get("rotation_error_deg"), d.get("translation_error_mm"))
        for d in tracked
        if d.get("rotation_error_deg") is not None
    ]
    return {
        "ms_per_frame": summary.median_ms_per_frame,
        # whole run (start frame and I/O included) / tracked frames: robust on a busy machine
        "cpu_ms_per_frame": cpu_ms / num_frames,
        "stages": summary.stage_ms,
        "refinements": float(np.mean([d.get("refinement_iterations", 0) for d in tracked]))
        if tracked
        else 0.0,
        "calls": {
            name: {
                "median_ms": float(np.median(values)) if values else float("nan"),
                "per_frame": len(values) / num_frames,
            }
            for name, values in timer.calls.items()
        },
        "final_error": errors[-1] if errors else None,
        "poses": poses,
    }


def markdown(results: dict) -> str:
    lines = [
        "| case | ms/frame | CPU ms/frame | refinements | "
        + " | ".join(STAGES)
        + " | rot err deg | trans err mm |",
        "|---" * (6 + len(STAGES)) + "|",
    ]
    for case, r in results.items():
        stage = " | ".join(f"{r['stages'].get(s, float('nan')):.1f}" for s in STAGES)
        err = r["final_error"] or (float("nan"), float("nan"))
        lines.append(
            f"| {case} | {r['ms_per_frame']:.1f} | {r['cpu_ms_per_frame']:.1f} | "
            f"{r['refinements']:.1f} | {stage} | "
            f"{err[0]:.2f} | {err[1]:.1f} |"
        )
    calls = ("render_tracking", "RegionCue.step", "compute_flow", "match_sift")
    lines += ["", f"| case | {' | '.join(calls)} |", "|---" * (1 + len(calls)) + "|"]
    for case, r in results.items():
        cells = []
        for name in calls:
            c = r["calls"].get(name)
            if c is None or c["per_frame"] == 0:
                cells.append("-")
            else:
                cells.append(f"{c['median_ms']:.1f} ms x {c['per_frame']:.1f}")
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _rotation_deg(a: np.ndarray, b: np.ndarray) -> float:
    cosine = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


def comparison(reference: dict, results: dict) -> str:
    """Markdown table of ``results`` against ``reference`` (an earlier ``--json`` output)."""
    header = (
        "| case | ms/frame ref -> now | CPU ms/frame ref -> now (speed-up) | refinements ref / now "
        "| max pose difference (deg / mm) |"
    )
    lines = [header, "|---|---|---|---|---|"]
    for case, now in results.items():
        ref = reference.get(case)
        if ref is None:
            continue
        differences = [
            (
                _rotation_deg(np.array(p), np.array(q)),
                1e3 * np.linalg.norm(np.subtract(p, q)[:3, 3]),
            )
            for p, q in zip(ref["poses"], now["poses"])
        ]
        rot = max((d[0] for d in differences), default=0.0)
        trans = max((d[1] for d in differences), default=0.0)
        lines.append(
            f"| {case} | {ref['ms_per_frame']:.1f} -> {now['ms_per_frame']:.1f} | "
            f"{ref['cpu_ms_per_frame']:.1f} -> {now['cpu_ms_per_frame']:.1f} "
            f"({ref['cpu_ms_per_frame'] / now['cpu_ms_per_frame']:.2f}x) | "
            f"{ref['refinements']:.1f} / {now['refinements']:.1f} | {rot:.3f} / {trans:.2f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=15)
    parser.add_argument("--presets", default="teabox-fast,stereo-noise")
    parser.add_argument(
        "--cues", default="region;region,flow,sift",
        help="cue sets separated by ';', each a comma list of region, flow, sift",
    )
    parser.add_argument("--cameras", default="1,2", help="camera counts to run, e.g. 1,2")
    parser.add_argument("--data", default=None, help="folder for the synthesised sequences")
    parser.add_argument("--json", default=None, help="write the results (and poses) here")
    parser.add_argument(
        "--compare", default=None, help="an earlier --json file: print the speed-ups against it"
    )
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="tracker config override, as for `cuetrack track --set`",
    )
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)

    data = Path(args.data) if args.data else Path(tempfile.mkdtemp(prefix="bench_tracker_"))
    data.mkdir(parents=True, exist_ok=True)
    presets = [p.strip() for p in args.presets.split(",") if p.strip()]
    cue_sets = [c.strip() for c in args.cues.split(";") if c.strip()]
    for cues in cue_sets:
        try:
            build_config(None, args.set, cues)
        except CuetrackError as exc:
            parser.error(str(exc))
    camera_counts = [int(c) for c in args.cameras.split(",") if c.strip()]
    paths = {p: synthesise(p, data, args.frames) for p in presets}

    with tempfile.TemporaryDirectory() as runs:
        runs = Path(runs)
        # warm-up: numba compilation and OpenCV/cache initialisation
        warm = open_sequence(paths[presets[0]])
        run_case(warm, "region,flow,sift", runs / "warm", min(3, args.frames), args.set)
        results = {}
        for preset in presets:
            sequence = open_sequence(paths[preset])
            for count in camera_counts:
                names = [c.name for c in sequence.cameras][:count]
                selected = (
                    sequence.select_cameras(names) if count < len(sequence.cameras) else sequence
                )
                for cues in cue_sets:
                    case = f"{preset} {count}cam {cues}"
                    results[case] = run_case(
                        selected, cues, runs / case.replace(" ", "_"), args.frames, args.set
                    )
    print(markdown(results))
    if args.json:
        Path(args.json).write_text(json.dumps(results))
    if args.compare:
        print()
        print(comparison(json.loads(Path(args.compare).read_text()), results))


if __name__ == "__main__":
    main()
