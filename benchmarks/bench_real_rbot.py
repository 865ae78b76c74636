"""Real image: region-only refinement of RBOT's hand-set squirrel pose on RBOT's demo frame.

``../shared/data/rbot-squirrel-demo`` holds one real 640x512 photo of a cluttered desk with the
painted squirrel figurine, its untextured mesh (mm) and the rough pose RBOT's demo starts from
(``Object3D(15, -35, 515, 55, -20, 205)``, :func:`cuetrack.io.rbot.object3d_pose`). There is no
ground truth: the check is that the refinement converges onto the figurine (overlays, and the
IoU of the final segmentation with the projected silhouette) and that it ends at the same
pose from starts perturbed around RBOT's (random rotation axis and translation direction).

Two settings: **paper** (:func:`cuetrack.tracking.refine.refine_pose` at full size, 30 rounds,
``TrackerConfig.refinement_tol``) and **initial refinement** (what
``TrackerConfig.initial_refinement`` runs, :func:`~cuetrack.tracking.refine.refine_initial_pose`:
coarse to fine, the ``initial_refinement_*`` settings). The
reference pose is the initial refinement's from RBOT's start. Prints Markdown tables; writes
overlays (the start and each setting's result) to ``--out``.

    python benchmarks/bench_real_rbot.py [--data ../shared/data/rbot-squirrel-demo] [--out rbot-real]
        [--samples 20]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from cuetrack.camera import Camera
from cuetrack.geometry.chain import Pose
from cuetrack.geometry.twist import exp_twist
from cuetrack.io.inputs import read_image
from cuetrack.io.rbot import object3d_pose
from cuetrack.model import load_mesh
from cuetrack.model.mesh import Model
from cuetrack.render.tracking import render_tracking
from cuetrack.tracking.config import TrackerConfig
from cuetrack.tracking.overlay import draw_overlay
from cuetrack.tracking.refine import mean_vertex_motion, refine_initial_pose, refine_pose
from cuetrack.tracking.tracker import pose_error

RBOT_K = np.array([[650.048, 0, 324.328], [0, 647.183, 257.323], [0, 0, 1.0]])
RBOT_START = ((0.015, -0.035, 0.515), (55.0, -20.0, 205.0))  # metres, degrees
PERTURBATIONS = ((5.0, 10.0), (10.0, 20.0))  # degrees, mm


SETTINGS = {
    "paper": lambda model, camera, image, pose, config: refine_pose(
        model, [camera], [image], pose, config, scales=(1.0,), max_rounds=30
    ),
    "initial refinement": lambda model, camera, image, pose, config: refine_initial_pose(
        model, [camera], [image], pose, config
    ),
}


def perturbed(pose: Pose, degrees: float, mm: float, rng) -> Pose:
    """``pose`` turned by ``degrees`` about a random axis through the model's frame origin and
    shifted by ``mm`` in a random direction (camera frame)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    shift = rng.normal(size=3)
    shift /= np.linalg.norm(shift)
    moved = pose.object2world @ exp_twist(np.concatenate([np.zeros(3), np.radians(degrees) * axis]))
    moved[:3, 3] += 1e-3 * mm * shift
    return Pose(moved)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve().parents[1]
    parser.add_argument("--data", type=Path, default=here.parent / "shared" / "data" / "rbot-squirrel-demo")
    parser.add_argument("--out", type=Path, default=Path("rbot-real"))
    parser.add_argument("--samples", type=int, default=20, help="perturbed starts per size")
    args = parser.parse_args(argv)
    image = read_image(args.data / "frame.png")
    mesh = load_mesh(args.data / "squirrel_demo_low.obj", scale=0.001)
    # the model's frame at its bounding-box centre, as RBOT normalises it
    centre = 0.5 * (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0))
    model = Model(mesh.vertices - centre, mesh.faces, name="squirrel")
    camera = Camera("rbot", 640, 512, RBOT_K)
    start = Pose(object3d_pose(*RBOT_START, model.vertices))
    config = TrackerConfig()
    args.out.mkdir(parents=True, exist_ok=True)

    results = {name: run(model, camera, image, start, config) for name, run in SETTINGS.items()}
    reference = results["initial refinement"].pose
    print(f"squirrel: {len(model.vertices)} vertices, diameter {1e3 * model.diameter:.0f} mm; "
          f"640x512 real frame, one camera; initial refinement scales "
          f"{', '.join(f'{v:g}' for v in results['initial refinement'].scales)}\n")
    print("| from RBOT's start | rounds | change from the start (deg / mean vertex mm) | "
          "to the reference (deg / mm) | final IoU | ms |")
    print("|---|---|---|---|---|---|")
    for name, result in results.items():
        rotation, _ = pose_error(result.pose, start)
        to_ref, to_ref_t = pose_error(result.pose, reference)
        print(f"| {name} | {result.rounds} | {rotation:.2f} / {1e3 * mean_vertex_motion(model, start, result.pose):.1f} "
              f"| {to_ref:.2f} / {1e3 * to_ref_t:.1f} | {result.agreement[-1]:.3f} | {sum(result.round_ms):.0f} |")

    rng = np.random.default_rng(0)
    print(f"\nStarts perturbed around RBOT's ({args.samples} per size, random axis and direction): "
          "converged within 2 deg and 5 mm of the reference, median difference, median rounds\n")
    print("| perturbation | setting | within 2 deg / 5 mm | median deg / mm | worst deg / mm | rounds "
          "(of the result) | refinements (search), mean | ms, median / max |")
    print("|---|---|---|---|---|---|---|---|")
    for degrees, mm in PERTURBATIONS:
        starts = [perturbed(start, degrees, mm, rng) for _ in range(args.samples)]
        for name, run in SETTINGS.items():
            rows = []
            for pose in starts:
                clock = time.perf_counter()
                result = run(model, camera, image, pose, config)
                wall_ms = 1e3 * (time.perf_counter() - clock)
                rotation, translation = pose_error(result.pose, reference)
                rows.append((rotation, 1e3 * translation, result.rounds, result.starts, wall_ms))
            rows = np.array(rows)
            ok = (rows[:, 0] < 2) & (rows[:, 1] < 5)
            print(f"| {degrees:g} deg, {mm:g} mm | {name} | {ok.sum()}/{len(rows)} | "
                  f"{np.median(rows[:, 0]):.2f} / {np.median(rows[:, 1]):.1f} | "
                  f"{rows[:, 0].max():.1f} / {rows[:, 1].max():.0f} | {np.median(rows[:, 2]):.0f} | "
                  f"{rows[:, 3].mean():.1f} | {np.median(rows[:, 4]):.0f} / {rows[:, 4].max():.0f} |")

    tiles = []
    for label, pose in [("RBOT's start", start)] + [(name, r.pose) for name, r in results.items()]:
        render = render_tracking(model, pose, camera)
        tile = draw_overlay(image, camera, pose, render.mask, render.roi, 0.04, label=label)
        cv2.imwrite(str(args.out / f"{label.replace(' ', '_').replace(chr(39), '')}.png"), tile)
        tiles.append(tile[60:420, 160:480])
    cv2.imwrite(str(args.out / "side_by_side.png"), np.hstack(tiles))
    print(f"\noverlays in {args.out} (side_by_side.png: start, paper, initial refinement)")


if __name__ == "__main__":
    main()
