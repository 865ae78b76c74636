"""``cuetrack demo``: a built-in synthetic sequence tracked end to end with all cues.

Writes ``<out>/sequence`` (the rendered sequence with ground truth), ``<out>/run`` (poses,
diagnostics, overlays, report.md, error plot) and prints a per-cue summary and the error
against ground truth. No arguments and no downloads needed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

DEMO_FRAMES = 40


def run_demo(out=Path("cuetrack-demo"), preset: str = "teabox-fast", frames: int | None = None, size=None) -> int:
    from cuetrack.eval import evaluate_run, write_report
    from cuetrack.eval.report import markdown_summary
    from cuetrack.io.sequence import open_sequence
    from cuetrack.synth import write_preset
    from cuetrack.tracking.config import TrackerConfig
    from cuetrack.tracking.run import track_sequence

    out = Path(out)
    frames = DEMO_FRAMES if frames is None else frames
    sequence_dir = out / "sequence"
    run_dir = out / "run"
    _clear_previous_demo(sequence_dir, run_dir)
    print(f"[1/3] synthesising `{preset}` ({frames} frames) into {sequence_dir}")
    write_preset(preset, sequence_dir, seed=0, frames=frames, size=size)
    sequence = open_sequence(sequence_dir)
    print(f"[2/3] tracking with region + flow + SIFT cues into {run_dir}")
    summary = track_sequence(sequence, run_dir, TrackerConfig(), overlays=True, video=True)
    print("[3/3] evaluating against ground truth")
    evaluation = evaluate_run(run_dir, sequence_dir)
    paths = write_report(evaluation, run_dir)

    diagnostics = [json.loads(line) for line in (run_dir / "diagnostics.jsonl").read_text().splitlines() if line]
    tracked = [d for d in diagnostics if "cues" in d]
    print()
    print("| cue | correspondences per frame (median) | total weight per frame (median) |")
    print("|---|---|---|")
    for cue in ("contour", "flow", "sift"):
        counts = [d["cues"][cue]["count"] for d in tracked]
        weights = [d["cues"][cue]["weight"] for d in tracked]
        print(f"| {cue} | {np.median(counts):.0f} | {np.median(weights):.1f} |")
    print()
    stages = ", ".join(f"{k} {v:.1f} ms" for k, v in summary.stage_ms.items())
    print(f"speed: {summary.median_ms_per_frame:.1f} ms per frame (median; {stages})")
    print(markdown_summary(evaluation))
    print()
    print(f"overlays: {run_dir / 'overlays'}   report: {run_dir / 'report.md'}")
    for p in (paths.values() if isinstance(paths, dict) else paths):
        print(f"wrote {p}")
    return 0


def _clear_previous_demo(sequence_dir: Path, run_dir: Path) -> None:
    """Remove the outputs of an earlier demo in the same folder, and nothing else.

    Only folders the demo writes are removed: a ``sequence`` folder holding a ``sequence.json``
    and a ``run`` folder holding a ``poses.jsonl``. Anything else in their place is an error,
    not deleted (empty folders are left as they are).
    """
    import shutil

    from cuetrack.errors import InputError

    for folder, marker in ((sequence_dir, "sequence.json"), (run_dir, "poses.jsonl")):
        if not folder.exists():
            continue
        if folder.is_dir() and not any(folder.iterdir()):
            continue
        if not (folder / marker).is_file():
            raise InputError(
                f"expected the folder `{folder}` to be absent or an earlier demo's output, got "
                f"other files there; move them or run the demo elsewhere"
            )
        print(f"replacing the earlier demo output in {folder}")
        shutil.rmtree(folder)
