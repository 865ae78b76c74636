"""Motion-only tracking drifts (paper Fig. 18): error against frame for flow, SIFT, flow + SIFT and
all cues on one 150-frame sequence, side by side in one run. Prints a Markdown table and writes a
plot ``drift.png``.

    python benchmarks/bench_motion_drift.py [--preset stereo-noise] [--frames 150] [--size 640x480] [--out drift]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from cuetrack.io.sequence import open_sequence
from cuetrack.synth import write_preset
from cuetrack.tracking.config import TrackerConfig
from cuetrack.tracking.run import track_sequence

CUE_SETS = ["flow", "sift", "flow,sift", "region,flow,sift"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="stereo-noise")
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--size", default=None, help="WxH, default: the preset's")
    parser.add_argument("--out", type=Path, default=Path("drift"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    size = tuple(int(v) for v in args.size.split("x")) if args.size else None
    with tempfile.TemporaryDirectory() as tmp:
        seq_dir = Path(tmp) / "seq"
        write_preset(args.preset, seq_dir, seed=0, frames=args.frames, size=size, progress=False)
        sequence = open_sequence(seq_dir)
        curves = {}
        timing = {}
        for cues in CUE_SETS:
            run = args.out / cues.replace(",", "+")
            summary = track_sequence(sequence, run, TrackerConfig().with_cues(cues), overlays=False, progress=True)
            rows = [json.loads(line) for line in (run / "diagnostics.jsonl").read_text().splitlines()]
            rows = [r for r in rows if "rotation_error_deg" in r]
            curves[cues] = (np.array([r["frame"] for r in rows]), np.array([r["rotation_error_deg"] for r in rows]),
                            np.array([r["translation_error_mm"] for r in rows]))
            timing[cues] = summary.median_ms_per_frame
    marks = [m for m in (10, 25, 50, 100, 149) if m < args.frames]
    print(f"\n{args.preset}, {args.frames} frames: rotation error (deg) / translation error (mm) at frame\n")
    print("| cues | " + " | ".join(str(m) for m in marks) + " | ms/frame |")
    print("|---|" + "---|" * (len(marks) + 1))
    for cues, (frames, rot, trans) in curves.items():
        cells = []
        for m in marks:
            i = int(np.searchsorted(frames, m))
            cells.append(f"{rot[i]:.2f} / {trans[i]:.1f}" if i < len(frames) else "-")
        print(f"| {cues} | " + " | ".join(cells) + f" | {timing[cues]:.0f} |")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for cues, (frames, rot, trans) in curves.items():
        axes[0].plot(frames, rot, label=cues)
        axes[1].plot(frames, trans, label=cues)
    axes[0].set_ylabel("rotation error (deg)")
    axes[1].set_ylabel("translation error (mm)")
    for ax in axes:
        ax.set_xlabel("frame")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(f"motion-only drift vs all cues ({args.preset})")
    fig.tight_layout()
    fig.savefig(args.out / "drift.png", dpi=120)
    print(f"\nplot: {args.out / 'drift.png'}")


if __name__ == "__main__":
    main()
