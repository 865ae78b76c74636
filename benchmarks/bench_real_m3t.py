"""Real images: two calibrated frames (200 -> 201) of M3T's test sequence (issue: combined tracker, item 6).

Tracks the green triangular prism (its far corner hidden by the bottle in front) from M3T's
detector pose and compares the result with the pose M3T's own tracker converges to on the same
frames (another tracker's estimate, not ground truth), and tracks the shampoo bottle from the pose
M3T's tests use. Writes overlays to ``--out``.

A second table tracks a static scene made of the same two frames: 200, 201, 200, 201, ... (12
steps after the start, each with Gaussian noise of sigma 2 grey levels, seeded), so every pose
should stay where the first one is. It gives the largest and the last difference to the reference
(the prism: M3T's result; the bottle: the start pose) and the first step more than 10 mm off.

    python benchmarks/bench_real_m3t.py [--data ../shared/data/m3t-real-sequence] [--out m3t-real]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from cuetrack.camera import Camera
from cuetrack.geometry.chain import Pose
from cuetrack.geometry.twist import invert_transform
from cuetrack.io.inputs import read_image
from cuetrack.model import load_mesh
from cuetrack.model.mesh import Model
from cuetrack.render.tracking import render_tracking
from cuetrack.tracking.config import TrackerConfig
from cuetrack.tracking.overlay import draw_overlay
from cuetrack.tracking.tracker import Tracker, pose_error

SCHAUMA_WORLD2BODY = np.array([
    [0.607676, 0.408914, -0.680823, 0.297794],
    [0.786584, -0.428213, 0.444880, -0.189009],
    [-0.109620, -0.805867, -0.581860, 0.255284],
    [0, 0, 0, 1],
])


def read_m3t_pose(path: Path) -> np.ndarray:
    rows = [line for line in path.read_text().splitlines()[2:] if line.strip()]
    return np.array([[float(v) for v in row.replace(",", " ").split()] for row in rows[:4]])


def body_model(path: Path, z_offset: float) -> Model:
    """M3T's geometry2body shift: p_body = p_geometry + (0, 0, z_offset)."""
    mesh = load_mesh(path)
    return Model(mesh.vertices + [0.0, 0.0, z_offset], mesh.faces, name=mesh.name)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve().parents[1]
    parser.add_argument("--data", type=Path, default=here.parent / "shared" / "data" / "m3t-real-sequence")
    parser.add_argument("--out", type=Path, default=Path("m3t-real"))
    args = parser.parse_args()
    data = args.data
    images = [read_image(data / f"color_camera_image_{i}.png") for i in (200, 201)]
    camera = Camera("color", 960, 540, np.array([[698.128, 0, 478.459], [0, 698.617, 274.426], [0, 0, 1.0]]))
    args.out.mkdir(parents=True, exist_ok=True)
    cases = [
        ("triangle", body_model(data / "triangle.obj", -0.006), read_m3t_pose(data / "detector_test_triangle_pose.txt"),
         read_m3t_pose(data / "tracker_test_triangle_pose.txt")),
        ("schauma", body_model(data / "schauma.obj", -0.097), invert_transform(SCHAUMA_WORLD2BODY), None),
    ]
    print("| object | cues | change from start (deg / mm) | difference to M3T's result (deg / mm) | ms |")
    print("|---|---|---|---|---|")
    for name, model, start, reference in cases:
        for cues in ("region", "region,flow,sift"):
            tracker = Tracker(model, [camera], TrackerConfig().with_cues(cues))
            tracker.start([images[0]], Pose(start))
            t0 = time.perf_counter()
            result = tracker.step([images[1]])
            ms = 1e3 * (time.perf_counter() - t0)
            rot, trans = pose_error(result.pose, Pose(start))
            if reference is not None:
                rr, rt = pose_error(result.pose, Pose(reference))
                ref = f"{rr:.2f} / {1e3 * rt:.1f}"
            else:
                ref = "n/a (no reference)"
            print(f"| {name} | {cues} | {rot:.2f} / {1e3 * trans:.1f} | {ref} | {ms:.0f} |")
            render = render_tracking(model, result.pose, camera)
            overlay = draw_overlay(images[1], camera, result.pose, render.mask, render.roi, 0.05,
                                   label=f"{name} {cues} frame 201")
            if reference is not None:
                ref_render = render_tracking(model, Pose(reference), camera)
                contours, _ = cv2.findContours(ref_render.paste(ref_render.mask, False).astype(np.uint8),
                                               cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
                cv2.drawContours(overlay, contours, -1, (255, 0, 255), 1, cv2.LINE_AA)
            cv2.imwrite(str(args.out / f"{name}_{cues.replace(',', '+')}.png"), overlay)
    print(f"\noverlays in {args.out} (green: ours, magenta: M3T's result where given)")
    print()
    print("Static scene, frames 200 / 201 alternating, 12 steps (noise sigma 2):")
    print()
    print("| object | cues | largest / last difference to the reference (deg / mm) | first step > 10 mm off | frames flagged lost |")
    print("|---|---|---|---|---|")
    for name, model, start, reference in cases:
        target = Pose(start if reference is None else reference)
        for cues in ("region", "region,flow,sift"):
            rng = np.random.default_rng(0)
            tracker = Tracker(model, [camera], TrackerConfig().with_cues(cues))
            tracker.start([images[0]], Pose(start))
            errors, lost = [], 0
            for step in range(1, 13):
                noisy = images[step % 2].astype(np.float32) + rng.normal(0.0, 2.0, images[0].shape)
                result = tracker.step([np.clip(noisy, 0, 255).astype(np.uint8)])
                rot, trans = pose_error(result.pose, target)
                errors.append((rot, 1e3 * trans))
                lost += result.status == "lost"
            tracker.close()
            worst = max(errors, key=lambda e: e[1])
            first = next((i + 1 for i, e in enumerate(errors) if e[1] > 10.0), None)
            print(
                f"| {name} | {cues} | {worst[0]:.2f} / {worst[1]:.1f}, {errors[-1][0]:.2f} / "
                f"{errors[-1][1]:.1f} | {first if first is not None else '-'} | {lost} of 12 |"
            )


if __name__ == "__main__":
    main()
