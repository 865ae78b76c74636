"""One-frame errors of articulated tracking from the true pose (paper Section VI-B, issue 7).

Where does a body tracker lose a limb? This benchmark takes the drift of a sequence apart into
single steps. For each chosen frame k of ``running-4cam`` (4 cameras, 120 fps), the tracker
starts at the true pose of frame k-1 and tracks frame k once. The printed errors of that one
step are:

* the root rotation error (degrees) and translation error (mm);
* the mean and the largest joint-angle error over the 26 joints (degrees) and the joint with
  the largest error.

The rows are cue sets, plus two diagnostic variants of the region cue:

* ``start pose``: no tracking at all, i.e. the motion of the frame;
* ``region, true silhouettes``: the level set's result replaced by the ground-truth mask of
  frame k before contour matching, with ``--rounds`` refinement rounds, so that matching and
  solver are measured without the segmentation;
* ``region, still frame``: frame k-1 tracked again from its own true pose (zero motion), with
  ``--rounds`` refinement rounds: the drift the segmentation adds on its own.

Then, per camera, the IoU of one round of segmentation with the true silhouette of frame k,
started from the true pose of frame k-1 (as in tracking) and from the true pose of frame k.

Measured (640x480, frames 1, 20, 36, 40; root / mean joint error in degrees): start pose 1.25 /
1.35, region 2.28 / 1.50, flow 0.46 / 0.51, region+flow 0.54 / 0.59, all cues 0.75 / 0.67,
region with true silhouettes 0.24 / 0.32, region on the still frame 1.14 / 0.94; segmentation
IoU 0.93-0.96 started at the pose of k-1 against 0.97-0.98 at the pose of k. The matching and
solver recover the step from true silhouettes; the segmentation started one frame behind
does not, and even a still frame drifts under repeated rounds.

Run ``python benchmarks/bench_articulated_step.py`` (``--size 640x480``, ``--frames 1,20,36,40``,
``--rounds 8``, ``--data DIR`` to keep the synthesised sequence, ``--set KEY=VALUE`` for
tracker config overrides as in ``cuetrack track``).
"""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

import numpy as np

import cuetrack.cues.region as region_module
from cuetrack.io.sequence import open_sequence
from cuetrack.render.tracking import signed_distance
from cuetrack.synth import write_preset
from cuetrack.tracking.run import build_config
from cuetrack.tracking.tracker import Tracker, pose_error


@contextlib.contextmanager
def true_silhouettes(sequence, frame_of_step):
    """Replace the level set's Φ by the signed distance of the true mask before matching."""
    original = region_module.contour_correspondences

    def matched_to_truth(mask, phi0, points, segments, phi, camera, roi, config):
        x0, y0, x1, y1 = roi
        truth = sequence.mask(frame_of_step[0], camera)[y0:y1, x0:x1]
        return original(mask, phi0, points, segments, signed_distance(truth), camera, roi, config)

    region_module.contour_correspondences = matched_to_truth
    try:
        yield
    finally:
        region_module.contour_correspondences = original


def one_step(sequence, config, start: int, frame: int) -> dict:
    """Track ``frame`` once from the true pose of ``start``; errors against the truth."""
    tracker = Tracker(sequence.model, list(sequence.cameras), config)
    tracker.start(sequence.images(start), sequence.gt_poses[start], frame=start)
    result = tracker.step(sequence.images(frame))
    tracker.close()
    return errors(result.pose, sequence.gt_poses[frame])


def errors(pose, truth) -> dict:
    """Root rotation (°), translation (mm) and per-joint angle errors (°) of ``pose``."""
    rotation, translation = pose_error(pose, truth)
    joint = np.degrees(np.abs(pose.joint_angles - truth.joint_angles))
    return {"rotation": rotation, "translation": 1e3 * translation, "joint": joint}


def segmentation_iou(sequence, config, start: int, frame: int) -> list[float]:
    """Per camera: IoU with the true mask of ``frame`` of one round of segmentation started
    at the true pose of ``start``."""
    captured = {}
    original = region_module.contour_correspondences

    def capture(mask, phi0, points, segments, phi, camera, roi, config_):
        captured.setdefault(camera, (phi.copy(), roi))
        return original(mask, phi0, points, segments, phi, camera, roi, config_)

    region_module.contour_correspondences = capture
    try:
        tracker = Tracker(sequence.model, list(sequence.cameras), config)
        tracker.start(sequence.images(start), sequence.gt_poses[start], frame=start)
        tracker.step(sequence.images(frame))
        tracker.close()
    finally:
        region_module.contour_correspondences = original
    out = []
    for camera in sorted(captured):
        phi, (x0, y0, x1, y1) = captured[camera]
        truth = sequence.mask(frame, camera)[y0:y1, x0:x1]
        segmented = phi > 0
        out.append(float((segmented & truth).sum() / max((segmented | truth).sum(), 1)))
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="640x480")
    parser.add_argument("--frames", default="1,20,36,40", help="frames k (k >= 1)")
    parser.add_argument("--rounds", type=int, default=8, help="rounds of the diagnostic rows")
    parser.add_argument("--data", default=None, help="folder to keep the sequence in")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args(argv)
    frames = [int(f) for f in args.frames.split(",")]
    if min(frames) < 1:
        parser.error("frames must be >= 1")
    width, height = (int(v) for v in args.size.lower().split("x"))
    folder = Path(args.data or "/tmp/cuetrack-articulated-step") / f"running-4cam-{args.size}"
    if not (folder / "sequence.json").exists():
        write_preset("running-4cam", folder, seed=0, frames=max(frames) + 1,
                     size=(width, height), progress=False)
    sequence = open_sequence(folder)
    if sequence.num_frames <= max(frames):
        parser.error(f"{folder} has {sequence.num_frames} frames; delete it or use --data")
    names = sequence.model.tree.joint_names
    overrides = tuple(args.set)
    fixed = (f"max_refinement_iter={args.rounds}", "refinement_tol=0.000001")

    rows = {"start pose": [errors(sequence.gt_poses[k - 1], sequence.gt_poses[k]) for k in frames]}
    for label, cues in (("region", "region"), ("flow", "flow"), ("region+flow", "region,flow"),
                        ("all cues", "region,flow,sift")):
        config = build_config(None, overrides, cues)
        rows[label] = [one_step(sequence, config, k - 1, k) for k in frames]
    config = build_config(None, overrides + fixed, "region")
    current = [0]
    with true_silhouettes(sequence, current):
        truth_rows = []
        for k in frames:
            current[0] = k
            truth_rows.append(one_step(sequence, config, k - 1, k))
    rows[f"region, true silhouettes, {args.rounds} rounds"] = truth_rows
    # frame k-1 again from its own true pose: what the segmentation adds without motion
    rows[f"region, still frame, {args.rounds} rounds"] = [
        one_step(sequence, config, k - 1, k - 1) for k in frames
    ]

    print(f"### One step from the true pose, running-4cam {args.size}, frames {args.frames}\n")
    print("| cues | root rotation ° | root translation mm | mean joint ° | largest joint ° | worst joints |")
    print("|---|---|---|---|---|---|")
    for label, results in rows.items():
        worst = ", ".join(dict.fromkeys(names[int(np.argmax(r["joint"]))] for r in results))
        print(
            f"| {label} | {np.mean([r['rotation'] for r in results]):.2f} | "
            f"{np.mean([r['translation'] for r in results]):.1f} | "
            f"{np.mean([r['joint'].mean() for r in results]):.2f} | "
            f"{np.mean([r['joint'].max() for r in results]):.1f} | {worst} |"
        )
    config = build_config(None, overrides + ("max_refinement_iter=1",), "region")
    print("\n### Segmentation IoU with the true silhouette of frame k after one round\n")
    print("| started at | " + " | ".join(c.name for c in sequence.cameras) + " |")
    print("|---" * (len(sequence.cameras) + 1) + "|")
    for label, offset in (("true pose of k-1 (tracking)", 1), ("true pose of k", 0)):
        ious = np.mean([segmentation_iou(sequence, config, k - offset, k) for k in frames], axis=0)
        print(f"| {label} | " + " | ".join(f"{v:.3f}" for v in ious) + " |")


if __name__ == "__main__":
    main()
