"""Table II analogue (paper Section VI-B, Figs. 14-17): articulated tracking at 120/40/30/24 fps.

The ``running-4cam`` preset (26-DOF body, DeepMimic running mocap, four grey-scale cameras,
120 fps) is tracked at its full rate and subsampled to 40, 30 and 24 fps (``every`` = 3, 4, 5
over the same stretch of motion) with five cue combinations: flow only, region only,
region+SIFT, region+flow and all cues. For every run it prints

* mean ± std over the tracked frames of the absolute knee and elbow angle errors (degrees,
  the four joints ``l_knee``, ``r_knee``, ``l_elbow``, ``r_elbow`` pooled, as in Table II);
* the frame where a limb failed, if one did. **Failure criterion**: a knee or elbow angle error
  above 30 degrees, or a limb (upper arm + forearm, thigh + shin + foot) whose mean vertex
  error exceeds 10 cm, for 3 consecutive frames; the first of those frames is reported, counted
  in frames of the 120 fps source (``@120``) so that rates compare. A first failure moves by
  tens of frames with small changes of the input; ``--reset`` measures more steadily: every
  frame over the limits (one frame is enough) is counted as a failure and the tracker restarts
  from the true pose there (the RBOT protocol), and the cell gives the number of failures;
* knees and elbows apart (the pooled number hides which limb fails);
* the mean 3D error of the 26 joint positions (``KinematicTree.joint_positions_world``), mm;
* per-frame errors of every run in ``OUT/table2_errors.json``.

Then the median time per frame (all cues) for the full body in four views and the upper body
(``waving-2cam``) in two views, and a plot of the elbow and knee angles against ground truth
(paper Fig. 17) for all cues at 120 fps and at the lowest rate.

Configuration: the tracker's defaults (those of ``cuetrack bench --suite paper``), with the region
cue on grey values for the grey-scale sequence. ``--paper-config`` uses the paper's VI-B settings
instead: robust flow smoothness (alpha = 50, beta = 3) and SIFT without the homography check
(``geometric_model="none"``: one homography cannot describe articulated motion).

Two options try changes beyond the paper:

* ``--prediction-passes N`` iterates the motion-cue prediction (paper Fig. 2, step 4): the
  flow is recomputed N-1 more times, each time started from the projected motion of the model
  at the pose the previous pass predicted (shallow pyramid), so the flow only has to find the
  residual motion. :class:`PredictionTracker` prototypes this on top of
  :class:`~cuetrack.tracking.tracker.Tracker`; 1 is the tracker as it is.
* ``--flow-weight F`` sets ``FusionConfig.flow_weight_factor`` (the flow's weight against the
  contour in the refinement; paper: 1).

``--set KEY=VALUE`` (repeatable) overrides any tracker config key as in ``cuetrack track``, e.g.
``--set articulated_chain_search=false`` to measure the tracker without one of its body options.
``--seed`` picks another stretch of the mocap, heading and surroundings; ``--preset
running-4cam-dark`` the same run in dark, low-contrast clothing.

Measured (320x240, 4 cameras, all cues, knees / elbows in deg), the effect depends on the
version of the cue modules (flow, region, SIFT). On one version: at 24 fps (12 frames)
3 prediction passes took the knees from 24.2 to 2.8; at 120 fps (16 frames) they changed nothing; flow weight 3 took the 120 fps elbows
from 6.5 to 2.4. On a later version (60 frames): prediction passes 1 -> 3 gave 3.0 / 13.1 ->
3.1 / 15.9 at 120 fps and 11.0 / 26.4 -> 11.8 / 33.5 at 24 fps (joint error 72.5 -> 43.9 mm);
with flow weight 3 as well, 2.9 / 11.0 and 9.9 / 40.1. On two cameras at 200x150 flow weight 3
made the knees worse (1.9 -> 4.9). Neither is the default.

Measured with the defaults (``--size 640x480 --frames 180``, with the photometric limb search
of ``articulated_chain_search`` and its first-segment stage, the per-segment
``refinement_tol`` and ``articulated_min_part_width_px``), mean knee+elbow error (deg) or the
first failure (120 fps numbering, limbs over the limits):

| cues | 120 fps | 40 fps | 30 fps | 24 fps |
|---|---|---|---|---|
| flow only | fails at 123 (left leg) | 2.42 ± 2.29 | 2.14 ± 2.31 | 2.70 ± 2.61 |
| region only | fails at 24 (left arm) | fails at 6 | fails at 8 | fails at 5 |
| region+SIFT | fails at 4 (left arm) | fails at 9 | fails at 8 | fails at 5 |
| region+flow | 0.78 ± 0.93 | 0.78 ± 0.71 | 0.85 ± 1.11 | 1.18 ± 1.84 |
| all | 0.75 ± 0.80 | 0.90 ± 1.13 | 0.72 ± 0.73 | 0.85 ± 1.05 |

(Before the first-segment stage: flow only fails at 125 / 2.94 / 3.03 / 3.72, region+flow 0.77 /
0.77 / 0.80 / 1.12, all 0.78 / 0.83 / 1.03 / 1.12; region only and region+SIFT do not run the
search. The rows other than all cues predate ``articulated_stop_when_motion_grows``, which left
all cues unchanged at 120 / 40 / 30 fps and took 24 fps from 1.01 to 0.98, and the second search
after the refinement (``chain_search.after_refinement``), which took all cues from 0.88 / 0.82 /
0.91 / 0.98 to the row above; flow only has no refinement and so no second search.) Paper: flow only fails at every rate (30 / 30 / 33 / 21); region
only tracks at 120 fps (4.29) and fails at 40 / 30 / 24 fps; region+SIFT fails at 24 fps only;
all cues 4.46 / 4.29 / 4.73 / 5.83. Flow only tracks here at the lower rates because the limb
search (not in the paper) runs with the flow cue. Region only and region+SIFT, without a motion
cue that reaches the limbs, lose an arm within 4-24 frames even at 120 fps, earlier than the
paper's; region only follows the legs (knees 0.6 deg at 120 fps). ``--contrast`` shows why: in
this scene the arms hardly differ from what lies behind them, the shins do (d' of each part
against the background within 12 px, frame 1, cameras 0-3):

| part | cam 0 | cam 1 | cam 2 | cam 3 |
|---|---|---|---|---|
| l_upper_arm | 1.0 | 0.1 | hidden | 0.1 |
| l_forearm | 0.4 | 0.5 | 1.7 | 0.4 |
| r_upper_arm | hidden | 0.7 | 1.4 | 1.4 |
| r_forearm | hidden | 1.0 | 0.4 | 0.3 |
| l_shin | 3.2 | 2.8 | 3.1 | 3.9 |
| r_shin | 2.9 | 3.1 | 3.5 | 3.3 |

Where a part's d' is well below 1 the level set cannot separate it from the background and
stays at the projected model: the region cue has nothing to pull the arm with. The left arm,
below 0.5 in three of four views, is the one lost. In view 0, for instance, the arm passes in
front of the dark sky.

``--preset running-4cam-plain`` keeps the ground and removes the walls and boxes, so that the
arms are seen against a plain sky: upper arms d' 3.4-6.2, forearms 0.2-3.1 (frame 1; the
low values where a forearm lies in front of the torso, of the same clothing). Region only then
fails at 36 / 9 / 8 / 5 and region+SIFT at 35 / 6 / 4 / 5 (120 fps numbering; the right arm
at 120 fps): an arm lasts 12 frames longer at 120 fps, and is still lost. Inside the
silhouette the region cue has no contour to pull a limb with. With the flow: region+flow 0.63 /
0.60 / 0.70 / 0.90, all cues 0.77 / 0.82 / 0.74 / 1.30 deg.

Usage::

    python benchmarks/bench_table2.py --quick            # 320x240, 12 frames, 2 cameras
    python benchmarks/bench_table2.py --size 320x240 --frames 60 --out table2_out
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from cuetrack.cues.flow import FlowConfig
from cuetrack.cues.sift import SiftConfig
from cuetrack.model.body import ELBOW_JOINTS, KNEE_JOINTS
from cuetrack.render.tracking import render_tracking
from cuetrack.synth import build_preset
from cuetrack.synth.scenes import render_frame
from cuetrack.tracking.config import TrackerConfig
from cuetrack.tracking.run import build_config
from cuetrack.tracking.tracker import Tracker

COMBINATIONS = {
    "flow only": ("flow",),
    "region only": ("region",),
    "region+SIFT": ("region", "sift"),
    "region+flow": ("region", "flow"),
    "all": ("region", "flow", "sift"),
}
RATES = {120: 1, 40: 3, 30: 4, 24: 5}
LIMB_JOINTS = KNEE_JOINTS + ELBOW_JOINTS
FAIL_ANGLE_DEG = 30.0
FAIL_LIMB_M = 0.10
FAIL_CONSECUTIVE = 3
LIMBS = {
    "l_arm": ("l_upper_arm", "l_forearm"),
    "r_arm": ("r_upper_arm", "r_forearm"),
    "l_leg": ("l_thigh", "l_shin", "l_foot"),
    "r_leg": ("r_thigh", "r_shin", "r_foot"),
}


def articulated_config(
    cues,
    *,
    grey: bool,
    flow_sampling: str | None = None,
    flow_weight: float | None = None,
    paper: bool = False,
    overrides=(),
) -> TrackerConfig:
    """The tracker's defaults for these cues (after ``overrides``, ``KEY=VALUE`` as in
    ``cuetrack track --set``), grey region statistics for grey cameras; ``flow_sampling`` and
    ``flow_weight`` (``FusionConfig.flow_weight_factor``) replace the config's where given; with
    ``paper``, robust flow smoothness and no SIFT homography check (see the module docstring)."""
    config = build_config(None, list(overrides), ",".join(cues))
    config = dataclasses.replace(config, region_grey=grey)
    if flow_sampling is not None:
        config = dataclasses.replace(config, flow_sampling=flow_sampling)
    if flow_weight is not None:
        config = dataclasses.replace(
            config, fusion=dataclasses.replace(config.fusion, flow_weight_factor=flow_weight)
        )
    if paper:
        config = dataclasses.replace(
            config, flow=FlowConfig(robust_smoothness=True), sift=SiftConfig(geometric_model="none")
        )
    return config


class PredictionTracker(Tracker):
    """:class:`Tracker` with an iterated motion-cue prediction (see the module docstring).

    After the flow of the first pass, the pose is predicted from the flow alone
    (``Tracker._robust_solve``) and the flow recomputed from the projected motion of the model
    at that pose (``Tracker._flow_correspondences(grey, guess)``, which already serves the
    SIFT-seeded start); ``prediction_passes`` passes in all.
    """

    def __init__(self, model, cameras, config=None, *, prediction_passes: int = 1):
        super().__init__(model, cameras, config)
        if prediction_passes < 1:
            raise ValueError(f"expected prediction_passes >= 1, got {prediction_passes}")
        self.prediction_passes = int(prediction_passes)

    def _flow_correspondences(self, grey, guess=None, images=None):
        corrs = super()._flow_correspondences(grey, guess, images)
        start = guess if guess is not None else self.pose
        for _ in range(self.prediction_passes - 1):
            if not corrs:
                break
            result, _ = self._robust_solve([], corrs, [], start)
            if result is None or not result.pose_estimated:
                break
            start = result.pose
            corrs = super()._flow_correspondences(grey, start, images)
        return corrs


def render_sequence(scene, num_cameras: int | None = None):
    """Images of every frame of a scene (list over frames of lists over cameras)."""
    return [render_frame(scene, f).images[:num_cameras] for f in range(scene.num_frames)]


def limb_vertex_errors(model, estimate, truth) -> dict:
    """Mean vertex error (m) of each limb of :data:`LIMBS` between two poses."""
    names = [s.name for s in model.tree.segments]
    a = model.tree.posed_points(estimate, model.vertices, model.vertex_segments)
    b = model.tree.posed_points(truth, model.vertices, model.vertex_segments)
    error = np.linalg.norm(a - b, axis=1)
    out = {}
    for limb, segments in LIMBS.items():
        ids = [names.index(s) for s in segments]
        out[limb] = float(error[np.isin(model.vertex_segments, ids)].mean())
    return out


CONTRAST_PARTS = ("l_upper_arm", "l_forearm", "r_upper_arm", "r_forearm", "l_shin", "r_shin", "torso")


def limb_contrast(scene, images, cameras, frame: int) -> dict:
    """Part -> per camera d' = |mean(part) - mean(background near it)| / pooled std of the grey
    values at the true pose of ``frame`` (background: pixels off the body within 12 px of the
    part); None where fewer than 20 of the part's pixels are visible. A part with d' well below 1
    hardly differs from its surroundings: the region cue has little to follow there."""
    model, pose = scene.target.model, scene.target.poses[frame]
    names = [segment.name for segment in model.tree.segments]
    out = {part: [] for part in CONTRAST_PARTS}
    for c, camera in enumerate(cameras):
        grey = np.asarray(images[frame][c], np.float64)
        grey = grey.mean(axis=2) if grey.ndim == 3 else grey
        render = render_tracking(model, pose, camera, compute_sdf=False)
        body = render.paste(render.mask, fill=False)
        for part in CONTRAST_PARTS:
            on_part = render.paste(render.mask & (render.segment_ids == names.index(part)), fill=False)
            near = cv2.dilate(on_part.astype(np.uint8), np.ones((25, 25), np.uint8)).astype(bool) & ~body
            if on_part.sum() < 20 or near.sum() < 20:
                out[part].append(None)
                continue
            a, b = grey[on_part], grey[near]
            out[part].append(float(abs(a.mean() - b.mean()) / np.sqrt(0.5 * (a.var() + b.var()) + 1e-9)))
    return out


def track(
    scene, images, cameras, config, *, every: int, prediction_passes: int = 1, reset: bool = False
) -> dict:
    """Track the rendered ``images``; per-frame errors, the failure frame and timings. With
    ``reset``, every frame over the failure limits is a failure, and the tracker restarts from
    the true pose of that frame (the RBOT protocol)."""
    model = scene.target.model
    tree = model.tree
    limb_index = [tree.joint_index(n) for n in LIMB_JOINTS]
    tracker = PredictionTracker(model, cameras, config, prediction_passes=prediction_passes)
    tracker.start(images[0], scene.target.poses[0])
    angle_errors, joint_mm, estimates, times = [], [], [scene.target.poses[0]], []
    bad_run, failure, failure_cause, resets = 0, None, None, []
    for frame in range(1, len(images)):
        t0 = time.perf_counter()
        result = tracker.step(images[frame])
        times.append(time.perf_counter() - t0)
        truth = scene.target.poses[frame]
        delta = result.pose.joint_angles[limb_index] - truth.joint_angles[limb_index]
        errors = np.degrees(np.abs((delta + np.pi) % (2 * np.pi) - np.pi))
        angle_errors.append(errors)
        positions = tree.joint_positions_world(result.pose) - tree.joint_positions_world(truth)
        joint_mm.append(1e3 * float(np.linalg.norm(positions, axis=1).mean()))
        estimates.append(result.pose)
        limbs = limb_vertex_errors(model, result.pose, truth)
        causes = [n for n, e in zip(LIMB_JOINTS, errors) if e > FAIL_ANGLE_DEG]
        causes += [n for n, e in limbs.items() if e > FAIL_LIMB_M]
        if reset:
            if causes:
                resets.append({"frame": frame, "source_frame": frame * every, "cause": causes})
                tracker.start(images[frame], truth, frame=frame)
            continue
        bad_run = bad_run + 1 if causes else 0
        if bad_run >= FAIL_CONSECUTIVE and failure is None:
            failure, failure_cause = frame - FAIL_CONSECUTIVE + 1, causes
    angle_errors = np.array(angle_errors)
    return {
        "angle_errors": angle_errors,
        "joint_mm": np.array(joint_mm),
        "failure": failure,
        "failure_cause": failure_cause,
        "failure_source_frame": None if failure is None else failure * every,
        "estimates": estimates,
        "median_s": float(np.median(times)) if times else float("nan"),
        "resets": resets if reset else None,
    }


def _cell(result) -> str:
    errors = result["angle_errors"]
    text = f"{errors.mean():.2f} ± {errors.std():.2f}"
    if result["resets"] is not None:
        count = len(result["resets"])
        text += f" ({count} failure{'s' if count != 1 else ''} in {len(errors)} frames)"
    elif result["failure"] is not None:
        cause = "/".join(result["failure_cause"])
        text += f" (fails at {result['failure']}, @120: {result['failure_source_frame']}, {cause})"
    return text


def plot_angles(scene_by_rate, results, out_path, rates) -> None:
    """Fig. 17 analogue: elbow and knee angles, estimate (all cues) vs ground truth."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(LIMB_JOINTS), 1, figsize=(8, 2.2 * len(LIMB_JOINTS)), sharex=True)
    for rate in rates:
        scene = scene_by_rate[rate]
        tree = scene.target.model.tree
        every = RATES[rate]
        frames = np.arange(scene.num_frames) * every
        estimates = results[(rate, "all")]["estimates"]
        for ax, name in zip(axes, LIMB_JOINTS):
            j = tree.joint_index(name)
            if rate == rates[0]:
                truth = [p.joint_angles[j] for p in scene.target.poses]
                ax.plot(frames, np.degrees(truth), "k-", lw=2, label="ground truth")
            ax.plot(
                frames[: len(estimates)],
                np.degrees([p.joint_angles[j] for p in estimates]),
                "o-" if every > 1 else "-",
                ms=3,
                label=f"all cues, {rate} fps",
            )
            ax.set_ylabel(f"{name} (deg)")
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("frame (120 fps numbering)")
    fig.suptitle("running-4cam: knee and elbow angles (paper Fig. 17 analogue)")
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="320x240, 12 source frames, 2 cameras")
    parser.add_argument(
        "--frames", type=int, default=None, help="source frames at 120 fps (default 60)"
    )
    parser.add_argument("--size", default=None, help="image size WxH (default 320x240)")
    parser.add_argument(
        "--cameras", type=int, default=None, help="number of cameras used (default 4)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--preset", default="running-4cam",
        choices=("running-4cam", "running-4cam-dark", "running-4cam-plain"),
        help="the sequence (running-4cam-dark: dark, low-contrast clothing; running-4cam-plain: "
        "the ground before a plain sky, no walls or boxes)",
    )
    parser.add_argument("--rates", default="120,40,30,24")
    parser.add_argument("--combinations", default=",".join(COMBINATIONS))
    parser.add_argument(
        "--flow-sampling", default=None, choices=("auto", "vertices", "pixels"),
        help="TrackerConfig.flow_sampling (default: the config's)",
    )
    parser.add_argument(
        "--paper-config", action="store_true",
        help="robust flow smoothness and no SIFT homography check instead of the tracker's defaults",
    )
    parser.add_argument(
        "--prediction-passes", type=int, default=1,
        help="flow passes of the motion-cue prediction (1: the tracker as it is)",
    )
    parser.add_argument(
        "--flow-weight", type=float, default=None,
        help="FusionConfig.flow_weight_factor (default: the config's, 1 as in the paper)",
    )
    parser.add_argument("--out", type=Path, default=Path("table2_out"), help="folder for the plot")
    parser.add_argument("--no-timing", action="store_true", help="skip the per-frame timing runs")
    parser.add_argument(
        "--reset", action="store_true",
        help="restart from the true pose after every failed frame and count the failures",
    )
    parser.add_argument(
        "--contrast", action="store_true",
        help="also print each limb's contrast with its surroundings (d') per camera in frame 1",
    )
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="tracker config override, as for `cuetrack track --set` (repeatable)",
    )
    args = parser.parse_args(argv)
    size = args.size or "320x240"
    frames = args.frames or (12 if args.quick else 60)
    num_cameras = args.cameras or (2 if args.quick else 4)
    rates = [int(r) for r in args.rates.split(",")]
    combinations = [c.strip() for c in args.combinations.split(",")]
    for rate in rates:
        if rate not in RATES:
            parser.error(f"expected rates among {sorted(RATES)}, got {rate}")
    for combination in combinations:
        if combination not in COMBINATIONS:
            parser.error(f"expected combinations among {list(COMBINATIONS)}, got {combination!r}")
    args.out.mkdir(parents=True, exist_ok=True)

    print(
        f"# Table II analogue: {args.preset}, {size}, {num_cameras} cameras, {frames} source frames "
        f"at 120 fps, seed {args.seed}, flow sampling {args.flow_sampling or 'default'}, "
        f"prediction passes {args.prediction_passes}, flow weight "
        f"{'default' if args.flow_weight is None else f'{args.flow_weight:g}'}"
        + "".join(f", {o}" for o in args.set)
        + "\n"
    )
    scenes, results = {}, {}
    for rate in rates:
        every = RATES[rate]
        scene = build_preset(args.preset, seed=args.seed, frames=frames, every=every, size=size)
        scenes[rate] = scene
        t0 = time.perf_counter()
        images = render_sequence(scene, num_cameras)
        cameras = list(scene.cameras)[:num_cameras]
        print(
            f"{rate} fps: {scene.num_frames} frames rendered in {time.perf_counter() - t0:.1f} s, "
            f"mean motion {scene.meta['motion_px_per_frame']['mean']:.1f} px/frame (cam0)",
            file=sys.stderr,
        )
        if args.contrast:
            print(f"## Contrast d' of each part with its surroundings, frame 1 at {rate} fps\n")
            print("| part | " + " | ".join(f"cam {c}" for c in range(len(cameras))) + " |")
            print("|---|" + "---|" * len(cameras))
            for part, values in limb_contrast(scene, images, cameras, 1).items():
                cells = ["hidden" if v is None else f"{v:.1f}" for v in values]
                print(f"| {part} | " + " | ".join(cells) + " |")
            print()
        for combination in combinations:
            config = articulated_config(
                COMBINATIONS[combination], grey=True, flow_sampling=args.flow_sampling,
                flow_weight=args.flow_weight, paper=args.paper_config, overrides=args.set,
            )
            t0 = time.perf_counter()
            results[(rate, combination)] = track(
                scene, images, cameras, config, every=every,
                prediction_passes=args.prediction_passes, reset=args.reset,
            )
            print(
                f"  {combination}: {_cell(results[(rate, combination)])} "
                f"[{time.perf_counter() - t0:.0f} s]",
                file=sys.stderr,
                flush=True,
            )

    print("## Knee and elbow angle error (deg), mean ± std over the tracked frames\n")
    print("| cues | " + " | ".join(f"{r} fps" for r in rates) + " |")
    print("|---|" + "---|" * len(rates))
    for combination in combinations:
        print(
            f"| {combination} | "
            + " | ".join(_cell(results[(r, combination)]) for r in rates)
            + " |"
        )
    limits = (
        f"a knee/elbow error > {FAIL_ANGLE_DEG:.0f} deg or a limb's mean vertex error > "
        f"{100 * FAIL_LIMB_M:.0f} cm"
    )
    if args.reset:
        failure = (f"\nFailure: {limits} in a frame; the tracker then restarts from the true pose "
                   "of that frame (the mean includes the failed frames).")
    else:
        failure = (f"\nFailure: {limits} for {FAIL_CONSECUTIVE} consecutive frames (first such "
                   "frame; @120: in 120 fps frames).")
    print(
        failure + " Paper (all cues): 4.46±3.38 / 4.29±3.38 / 4.73±3.99 / 5.83±4.91; "
        "region only fails at 40 fps.\n"
    )
    print("## Knees and elbows apart (deg, mean over the tracked frames): knees / elbows\n")
    print("| cues | " + " | ".join(f"{r} fps" for r in rates) + " |")
    print("|---|" + "---|" * len(rates))
    for combination in combinations:
        cells = []
        for rate in rates:
            errors = results[(rate, combination)]["angle_errors"]
            cells.append(f"{errors[:, :2].mean():.1f} / {errors[:, 2:].mean():.1f}")
        print(f"| {combination} | " + " | ".join(cells) + " |")
    print()
    print("## Mean 3D joint position error (mm, 26 joints)\n")
    print("| cues | " + " | ".join(f"{r} fps" for r in rates) + " |")
    print("|---|" + "---|" * len(rates))
    for combination in combinations:
        print(
            f"| {combination} | "
            + " | ".join(f"{results[(r, combination)]['joint_mm'].mean():.1f}" for r in rates)
            + " |"
        )

    records = {
        f"{rate}fps/{combination}": {
            "angle_errors_deg": {
                name: np.round(result["angle_errors"][:, i], 3).tolist()
                for i, name in enumerate(LIMB_JOINTS)
            },
            "joint_mm": np.round(result["joint_mm"], 2).tolist(),
            "failure": result["failure"],
            "failure_source_frame": result["failure_source_frame"],
            "failure_cause": result["failure_cause"],
            "resets": result["resets"],
        }
        for (rate, combination), result in results.items()
    }
    (args.out / "table2_errors.json").write_text(json.dumps(records, indent=1))
    print(f"\nPer-frame errors: {args.out / 'table2_errors.json'}")

    if "all" in combinations:
        plot_rates = [rates[0]] + ([rates[-1]] if len(rates) > 1 else [])
        plot_path = args.out / "table2_angles.png"
        plot_angles(scenes, results, plot_path, plot_rates)
        print(f"\nPlot (Fig. 17 analogue): {plot_path}")

    if not args.no_timing:
        print("\n## Time per frame, all cues (median)\n")
        print("| sequence | views | size | s/frame |")
        print("|---|---|---|---|")
        timing_frames = 6 if args.quick else 10
        if 120 in rates and "all" in combinations:
            full = results[(120, "all")]["median_s"]
        else:
            scene = build_preset("running-4cam", seed=args.seed, frames=timing_frames, size=size)
            config = articulated_config(
                COMBINATIONS["all"], grey=True, flow_sampling=args.flow_sampling,
                flow_weight=args.flow_weight, paper=args.paper_config, overrides=args.set,
            )
            full = track(
                scene,
                render_sequence(scene, num_cameras),
                list(scene.cameras)[:num_cameras],
                config,
                every=1,
                prediction_passes=args.prediction_passes,
            )["median_s"]
        print(f"| running-4cam (full body) | {num_cameras} | {size} | {full:.2f} |")
        scene = build_preset("waving-2cam", seed=args.seed, frames=timing_frames, size=size)
        config = articulated_config(
            COMBINATIONS["all"], grey=False, flow_sampling=args.flow_sampling,
            flow_weight=args.flow_weight, paper=args.paper_config, overrides=args.set,
        )
        upper = track(
            scene, render_sequence(scene), list(scene.cameras), config, every=1,
            prediction_passes=args.prediction_passes,
        )
        print(f"| waving-2cam (upper body) | 2 | {size} | {upper['median_s']:.2f} |")
        print("\nPaper: 4 min/frame full body 4 views, 80 s/frame upper body 2 views.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
