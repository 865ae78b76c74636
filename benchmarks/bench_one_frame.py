"""One-frame errors: every frame tracked from the true pose of the frame before.

The tracker is reset to the ground truth before each frame (``Tracker.reset``, which keeps the
appearance model), so that each frame's error is what one tracking step adds, not what earlier
frames left. A step whose error is small but of a consistent sign still drifts in a normal run;
this separates the two, and compares settings on the same frames fast. (Found with it: under
the RBOT-style occluder the refinement moves the pose 1° per frame away from the truth, against
0.2-0.3° without the occluder.)

Default sequences (synthesised here, 640x512, one camera): the ``rbot-style`` teapot and toy car,
variants ``a_regular`` and ``d_occlusion``, the first ``--frames`` frames. ``--sequences DIR ...``
tracks sequence folders instead. ``--set KEY=VALUE`` (repeatable) adds a second column with those
tracker overrides, on the same frames. ``--cues`` picks the cues (e.g. ``flow``: the motion cues'
step alone); ``--every`` and ``--motion-blur`` write the default sequences at every k-th frame
and with the shutter open that fraction of the (written) frame interval. The flow-only numbers
of ``FlowConfig.clean_smoothness_weight`` come from ``--objects teapot tea_box spot toy_car
--variants a_regular --every 4 --motion-blur 0.5 --cues flow --set
flow.clean_smoothness_weight=null``.

Printed as Markdown: per sequence, the mean, median and largest one-frame rotation error and
the mean translation error, for the defaults and (with ``--set``) the overrides.

Run: ``python benchmarks/bench_one_frame.py [--frames 26] [--data DIR] [--set KEY=VALUE ...]
[--cues region,flow,sift] [--objects NAME ...] [--variants NAME ...] [--every K]
[--motion-blur F]``.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from cuetrack.io.sequence import open_sequence
from cuetrack.synth import write_preset
from cuetrack.tracking.run import build_config
from cuetrack.tracking.tracker import Tracker, pose_error

OBJECTS = ("teapot", "toy_car")
VARIANTS = ("a_regular", "d_occlusion")


def one_frame_errors(sequence, config, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """(rotation deg, translation mm) of frames 1 .. frames-1, each tracked from the true pose
    of the frame before."""
    gt = sequence.gt_poses
    tracker = Tracker(sequence.model, list(sequence.cameras), config)
    tracker.start(sequence.images(0), gt[0], refine=False)
    rotation, translation = [], []
    try:
        for frame in range(1, min(frames, sequence.num_frames)):
            result = tracker.step(sequence.images(frame))
            r, t = pose_error(result.pose, gt[frame])
            rotation.append(r)
            translation.append(1e3 * t)
            tracker.reset(sequence.images(frame), gt[frame], frame)
    finally:
        tracker.close()
    return np.array(rotation), np.array(translation)


def default_sequences(
    data: Path, frames: int, objects=OBJECTS, variants=VARIANTS, every: int = 1,
    motion_blur: float = 0.0,
) -> list[Path]:
    out = []
    for name in objects:
        # named by everything that shapes it, so that a kept --data folder is reused only as is
        folder = data / f"rbot-style-{name}-{frames}f-every{every}-blur{motion_blur:g}"
        if not (folder / "rbot_set.json").exists():
            write_preset(
                "rbot-style", folder, seed=0, frames=(frames - 1) * every + 1, object_name=name,
                every=every, motion_blur=motion_blur, progress=False,
            )
        out += [folder / variant for variant in variants]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=26, help="frames per sequence, frame 0 included")
    parser.add_argument("--data", type=Path, default=None, help="folder to keep the synthesised sequences")
    parser.add_argument("--sequences", type=Path, nargs="*", default=None, help="sequence folders instead")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="tracker override")
    parser.add_argument("--cues", default=None, help="comma list of region, flow, sift (default all)")
    parser.add_argument("--objects", nargs="*", default=list(OBJECTS), help="rbot-style objects")
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS), help="rbot-style variants")
    parser.add_argument("--every", type=int, default=1, help="write every k-th frame")
    parser.add_argument("--motion-blur", type=float, default=0.0, help="shutter fraction")
    args = parser.parse_args()
    configs = {"defaults": build_config(None, [], args.cues)}
    if args.set:
        configs[" ".join(args.set)] = build_config(None, args.set, args.cues)
    with tempfile.TemporaryDirectory() as tmp:
        folders = args.sequences or default_sequences(
            args.data or Path(tmp), args.frames, args.objects, args.variants, args.every, args.motion_blur
        )
        rows = []
        for folder in folders:
            sequence = open_sequence(folder)
            cells = []
            for config in configs.values():
                rotation, translation = one_frame_errors(sequence, config, args.frames)
                cells.append(
                    f"{rotation.mean():.2f} / {np.median(rotation):.2f} / {rotation.max():.2f}° ; "
                    f"{translation.mean():.1f} mm"
                )
            rows.append(f"| {folder.parent.name}/{folder.name} | " + " | ".join(cells) + " |")
            print(rows[-1], flush=True)
    print()
    print("One-frame error from the true previous pose: rotation mean / median / max ; translation mean")
    print()
    print("| sequence | " + " | ".join(configs) + " |")
    print("|---" * (len(configs) + 1) + "|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
