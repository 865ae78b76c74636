"""Benchmark of the renderers (the per-frame render of paper Fig. 2, step 1; Sections III-IV).

Rows:
* rasteriser alone (z-buffer + perspective-correct barycentrics) of a ~20k-triangle mesh over
  a full 640x480 image;
* tracking render (silhouette, depth, surface points, visible vertices, Phi0) of the same
  mesh, full image and automatic ROI, pinhole and distorted camera;
* tracking render of a real scanned mesh (YCB banana, ~16k triangles) at its usual size, and
  the same with its back faces drawn (the render culls them on a closed mesh,
  ``Model.back_face_sign``);
* shaded render at 640x480, supersample 2: the textured banana or a textured cow with a box
  occluder over a photo background.

Everything runs single-threaded (numba kernels are serial; OpenCV is set to one thread).
Timings are medians after a numba warm-up, wall clock and process CPU time.
Run ``python benchmarks/bench_render.py``
(``--repeat N``, ``--quick``).
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import cv2
import numpy as np
import trimesh

from cuetrack.camera import Camera, intrinsics_from_fov, look_at
from cuetrack.geometry.chain import Pose
from cuetrack.model.mesh import Model, load_mesh
from cuetrack.render.rasterizer import rasterize
from cuetrack.render.shaded import Lighting, render_shaded
from cuetrack.render.tracking import project_model, render_tracking

DATA_CANDIDATES = [
    Path(__file__).resolve().parents[1] / ".." / "shared" / "data",
    Path("/work/shared/data"),
    Path.cwd() / "shared" / "data",
]


def data_root() -> Path | None:
    for candidate in DATA_CANDIDATES:
        if (candidate / "ycb-banana").exists():
            return candidate
    return None


def median_ms(function, repeat: int) -> tuple[float, float]:
    """Median wall-clock and CPU (this process) milliseconds after one warm-up call.

    The CPU time excludes time spent waiting for a core, so it is the better number on a
    busy machine; both agree on an idle one.
    """
    function()  # warm-up (numba compilation / caches)
    wall, cpu = [], []
    for _ in range(repeat):
        start_wall, start_cpu = time.perf_counter(), time.process_time()
        function()
        wall.append(time.perf_counter() - start_wall)
        cpu.append(time.process_time() - start_cpu)
    return 1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20)
    parser.add_argument("--quick", action="store_true", help="5 repetitions")
    args = parser.parse_args(argv)
    repeat = 5 if args.quick else args.repeat
    cv2.setNumThreads(1)

    rows = []
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.3)
    sphere_model = Model(sphere.vertices, sphere.faces, name="icosphere-5")
    camera = Camera(
        "pinhole",
        640,
        480,
        intrinsics_from_fov(640, 480, 60.0),
        world2camera=look_at([0.0, -1.4, 0.3], [0.0, 0.0, 0.0]),
    )
    distorted = Camera(
        "distorted",
        640,
        480,
        camera.K,
        dist=np.array([-0.15, 0.05, 0.001, -0.001, 0.0]),
        world2camera=camera.world2camera,
    )
    pose = Pose(np.eye(4))

    def add(name, faces, size, function, covered):
        rows.append((name, faces, size, median_ms(function, repeat), covered))

    _, vertices_camera, vertices_pixels = project_model(sphere_model, pose, camera)
    covered = int(
        rasterize(
            vertices_camera, vertices_pixels, sphere_model.faces, (0, 0, 640, 480), camera=camera
        ).mask.sum()
    )
    add(
        "rasterize (z-buffer + barycentrics)",
        len(sphere.faces),
        "640x480 full",
        lambda: rasterize(
            vertices_camera, vertices_pixels, sphere_model.faces, (0, 0, 640, 480), camera=camera
        ),
        covered,
    )
    for cam in (camera, distorted):
        for roi, label in ((None, "full"), ("auto", "auto ROI")):
            render = render_tracking(sphere_model, pose, cam, roi=roi)
            x0, y0, x1, y1 = render.roi
            add(
                f"render_tracking, {cam.name}",
                len(sphere.faces),
                f"640x480 {label} ({x1 - x0}x{y1 - y0})",
                lambda cam=cam, roi=roi: render_tracking(sphere_model, pose, cam, roi=roi),
                int(render.mask.sum()),
            )

    root = data_root()
    banana = None
    if root is not None:
        banana = load_mesh(root / "ycb-banana" / "textured_simple_reoriented.obj")
        banana_camera = Camera(
            "pinhole",
            640,
            480,
            intrinsics_from_fov(640, 480, 40.0),
            world2camera=look_at([0.15, -0.35, 0.2], [0.0, 0.0, 0.0]),
        )
        banana_pose = Pose(np.eye(4))
        for roi, label in ((None, "full"), ("auto", "auto ROI")):
            render = render_tracking(banana, banana_pose, banana_camera, roi=roi)
            x0, y0, x1, y1 = render.roi
            add(
                "render_tracking, YCB banana",
                len(banana.faces),
                f"640x480 {label} ({x1 - x0}x{y1 - y0})",
                lambda roi=roi: render_tracking(banana, banana_pose, banana_camera, roi=roi),
                int(render.mask.sum()),
            )
        drawn = copy.copy(banana)  # the same mesh with its back faces drawn
        drawn.__dict__["back_face_sign"] = 0
        render = render_tracking(drawn, banana_pose, banana_camera)
        x0, y0, x1, y1 = render.roi
        add(
            f"render_tracking, YCB banana, back faces drawn (culled: {banana.back_face_sign != 0})",
            len(banana.faces),
            f"640x480 auto ROI ({x1 - x0}x{y1 - y0})",
            lambda: render_tracking(drawn, banana_pose, banana_camera),
            int(render.mask.sum()),
        )
        shaded = render_shaded([(banana, banana_pose)], banana_camera)
        add(
            "render_shaded, textured banana, s=2",
            len(banana.faces),
            "640x480",
            lambda: render_shaded([(banana, banana_pose)], banana_camera),
            int((shaded.object_ids >= 0).sum()),
        )
        spot = load_mesh(root / "spot-keenan-crane" / "spot_textured.obj")
        y_up_to_z_up = np.eye(4)
        y_up_to_z_up[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
        box = trimesh.creation.box(extents=[0.3, 0.3, 0.3])
        box.apply_translation([0.5, -0.6, 0.2])
        scene = [
            (spot, Pose(y_up_to_z_up)),
            (Model(box.vertices, box.faces, name="box"), Pose(np.eye(4))),
        ]
        scene_camera = Camera(
            "pinhole",
            640,
            480,
            intrinsics_from_fov(640, 480, 50.0),
            world2camera=look_at([1.2, -2.0, 1.0], [0.0, 0.0, 0.3]),
        )
        background = cv2.cvtColor(
            cv2.imread(str(root / "skimage-backgrounds" / "brick.png")), cv2.COLOR_BGR2RGB
        )
        lighting = Lighting(specular=0.3)
        shaded = render_shaded(scene, scene_camera, background=background, lighting=lighting)
        add(
            "render_shaded, textured cow + box occluder + background, s=2",
            sum(len(m.faces) for m, _ in scene),
            "640x480",
            lambda: render_shaded(scene, scene_camera, background=background, lighting=lighting),
            int((shaded.object_ids >= 0).sum()),
        )
    shaded = render_shaded([(sphere_model, pose)], camera)
    add(
        "render_shaded, icosphere, default colour, s=2",
        len(sphere.faces),
        "640x480",
        lambda: render_shaded([(sphere_model, pose)], camera),
        int((shaded.object_ids >= 0).sum()),
    )

    print(f"Median over {repeat} runs after warm-up, single thread.\n")
    print("| what | triangles | image / ROI | covered px | median wall ms | median CPU ms |")
    print("|---|---:|---|---:|---:|---:|")
    for name, faces, size, (wall, cpu), covered_px in rows:
        print(f"| {name} | {faces} | {size} | {covered_px} | {wall:.1f} | {cpu:.1f} |")


if __name__ == "__main__":
    main()
