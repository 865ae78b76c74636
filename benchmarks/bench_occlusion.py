"""Occlusion detector (Section III-C, Eqs. 9-10) on rendered 3D objects, along their true poses.

The tracker's own detection pipeline (appearance model at the modelled vertices, detection and
update after each frame, the dense map r(x) of Eq. 7) runs frame by frame at the ground-truth
pose, so what is measured is the detector alone, not the tracking errors it would cause or
suffer. Against the true occlusion masks (``gt/occlusion``) of the ``rbot-style`` set's
``d_occlusion`` variant it reports pixel precision and recall of r(x) = 0 inside the silhouette;
on the ``a_regular`` variant, where nothing hides the object, every flagged pixel is a false
alarm: reported as a fraction of the silhouette.

``bench_sift.py`` has the detector's other benchmark: planar textured objects under a moving
board. Here the objects are shaded, turn under a fixed light and have large untextured faces,
and the occluder moves with the object, hiding the same part for many frames.

Default sequences (synthesised here, 640x512, one camera): the four ``rbot-style`` objects, the
first ``--frames`` frames of both variants. ``--set KEY=VALUE`` (repeatable) adds a second row
per object with those tracker overrides (e.g. ``occlusion.max_occluded_frames=0``).

Printed as Markdown: per object and setting, precision / recall / F1 under the occluder, the
occluded fraction of the silhouette, and the false-alarm fraction without the occluder; then the
pooled figures.

Run: ``python benchmarks/bench_occlusion.py [--frames 60] [--data DIR] [--set KEY=VALUE ...]``.
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from cuetrack.cues.occlusion import to_grey
from cuetrack.io.sequence import open_sequence
from cuetrack.synth import write_preset
from cuetrack.tracking.run import build_config
from cuetrack.tracking.tracker import Tracker

OBJECTS = ("teapot", "toy_car", "spot", "tea_box")


def detector_counts(sequence, config, frames: int) -> np.ndarray:
    """(true positives, false positives, false negatives, silhouette pixels) of r(x) = 0 over
    frames 1 .. frames-1 of camera 0, the detector run along the true poses."""
    gt = sequence.gt_poses
    folder = Path(sequence.path)
    camera = sequence.cameras[0].name
    # the detector's maps are compared with the true masks in the given cameras' pixels
    config = replace(config, small_object_size_px=0.0)
    tracker = Tracker(sequence.model, list(sequence.cameras), config)
    counts = np.zeros(4, np.int64)
    try:
        tracker.start(sequence.images(0), gt[0], refine=False)
        for frame in range(1, min(frames, sequence.num_frames)):
            renders = tracker._render_all(gt[frame])
            images = tracker._condition(tracker._check_images(sequence.images(frame)), None)
            grey = [to_grey(image) for image in images]
            # the tracker's step 6: detection, appearance update and r(x) for the next frame
            tracker._update_appearance(renders, tracker._appearance_inputs(images, grey), images)
            render, keep = renders[0], tracker._keep_maps[0]
            silhouette = render.mask
            flagged = np.zeros_like(silhouette) if keep is None else (keep == 0) & silhouette
            truth_file = folder / "gt" / "occlusion" / camera / f"{frame:06d}.png"
            truth = np.zeros_like(silhouette)
            if truth_file.exists():
                x0, y0, x1, y1 = render.roi
                truth = (cv2.imread(str(truth_file), cv2.IMREAD_GRAYSCALE)[y0:y1, x0:x1] > 0) & silhouette
            counts += (
                np.count_nonzero(flagged & truth),
                np.count_nonzero(flagged & ~truth),
                np.count_nonzero(~flagged & truth),
                np.count_nonzero(silhouette),
            )
    finally:
        tracker.close()
    return counts


def scores(occluded: np.ndarray, regular: np.ndarray) -> str:
    tp, fp, fn, silhouette = occluded
    precision = tp / max(tp + fp, 1)
    recall = tp / max(tp + fn, 1)
    f1 = 2 * precision * recall / max(precision + recall, 1e-12)
    return (
        f"{precision:.3f} | {recall:.3f} | {f1:.3f} | {(tp + fn) / max(silhouette, 1):.3f} | "
        f"{regular[1] / max(regular[3], 1):.3f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60, help="frames per sequence, frame 0 included")
    parser.add_argument("--data", type=Path, default=None, help="folder to keep the synthesised sequences")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="tracker override")
    args = parser.parse_args()
    configs = {"defaults": build_config(None, [], None)}
    if args.set:
        configs[" ".join(args.set)] = build_config(None, args.set, None)
    pooled = {name: np.zeros((2, 4), np.int64) for name in configs}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        data = args.data or Path(tmp)
        for object_name in OBJECTS:
            folder = data / f"rbot-style-{object_name}"
            if not (folder / "rbot_set.json").exists():
                write_preset("rbot-style", folder, seed=0, frames=args.frames, object_name=object_name,
                             progress=False)
            occluded_sequence = open_sequence(folder / "d_occlusion")
            regular_sequence = open_sequence(folder / "a_regular")
            for name, config in configs.items():
                occluded = detector_counts(occluded_sequence, config, args.frames)
                regular = detector_counts(regular_sequence, config, args.frames)
                pooled[name] += (occluded, regular)
                rows.append(f"| {object_name} | {name} | {scores(occluded, regular)} |")
                print(rows[-1], flush=True)
    for name, (occluded, regular) in pooled.items():
        rows.append(f"| **all** | {name} | {scores(occluded, regular)} |")
    print()
    print(f"Occlusion detector along the true poses, frames 1-{args.frames - 1}, pixels of the silhouette")
    print()
    print("| object | setting | precision | recall | F1 | occluded | false alarms without occluder |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
