"""Benchmark of the synthetic-sequence writer (the paper's Section VI experiments, our analogues).

Rows:
* per preset, the render of one frame (all cameras, background, lighting, degradations and
  occlusion ground truth) and the render of one 640x480 view — the target is <= 100 ms per view
  on one core;
* per preset, the time to write the sequence folder (PNG images, masks, gt), measured on
  ``--frames`` frames (default 6) at the default size and extrapolated linearly to the preset's
  default frame count (the recipe itself — trajectory design, model loading — is counted once).

Single-threaded: OpenCV is set to one thread, numba kernels are serial. Timings are medians
(wall clock) after a warm-up. Run ``python benchmarks/bench_synth.py`` (``--frames N``,
``--presets a,b``, ``--quick``).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from cuetrack.synth.presets import PRESETS, build_preset, write_preset
from cuetrack.synth.scenes import render_frame


def _scenes(built):
    return list(built.values()) if isinstance(built, dict) else [built]


def bench_preset(name: str, frames: int, repeat: int) -> dict:
    start = time.perf_counter()
    built = build_preset(name)
    recipe_s = time.perf_counter() - start
    scene = _scenes(built)[-1]  # rbot-style: the occlusion variant (the slowest)
    render_frame(scene, 0)  # warm-up
    frame_times = []
    for frame in range(1, 1 + repeat):
        t = time.perf_counter()
        render_frame(scene, frame % scene.num_frames)
        frame_times.append(time.perf_counter() - t)
    per_frame = float(np.median(frame_times))
    views = len(scene.cameras)
    folder = Path(tempfile.mkdtemp(prefix=f"bench_{name}_"))
    try:
        t = time.perf_counter()
        write_preset(name, folder / "seq", frames=frames, progress=False)
        write_s = time.perf_counter() - t
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    variants = len(_scenes(built))
    default_frames = PRESETS[name].default_frames
    # Recipe time is part of write_s once (per variant set); extrapolate only the per-frame part.
    per_written_frame = max(write_s - recipe_s, 0.0) / frames
    total = recipe_s + per_written_frame * default_frames
    return {
        "name": name,
        "views": views,
        "variants": variants,
        "recipe_s": recipe_s,
        "frame_ms": 1e3 * per_frame,
        "view_ms": 1e3 * per_frame / views,
        "write_frame_ms": 1e3 * per_written_frame,
        "default_frames": default_frames,
        "write_total_s": total,
        "size": f"{scene.cameras[0].width}x{scene.cameras[0].height}",
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--frames", type=int, default=6, help="frames written per preset (extrapolated)"
    )
    parser.add_argument("--repeat", type=int, default=5, help="frames rendered for the median")
    parser.add_argument("--presets", default=",".join(PRESETS), help="comma-separated preset names")
    parser.add_argument("--quick", action="store_true", help="3 frames, 3 repeats")
    args = parser.parse_args(argv)
    if args.quick:
        args.frames, args.repeat = 3, 3
    cv2.setNumThreads(1)
    rows = [
        bench_preset(name.strip(), args.frames, args.repeat)
        for name in args.presets.split(",")
        if name.strip()
    ]
    print(
        f"Synthetic sequences: render and write times (single thread, medians of {args.repeat} frames; "
        f"writing measured on {args.frames} frames and extrapolated)\n"
    )
    print(
        "| preset | size | views x variants | recipe (s) | render / frame (ms) | render / view (ms) | "
        "write / frame (ms) | default frames | write, default length (s, extrapolated) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['name']} | {r['size']} | {r['views']} x {r['variants']} | {r['recipe_s']:.2f} | "
            f"{r['frame_ms']:.0f} | {r['view_ms']:.0f} | {r['write_frame_ms']:.0f} | {r['default_frames']} | "
            f"{r['write_total_s']:.0f} |"
        )


if __name__ == "__main__":
    main()
