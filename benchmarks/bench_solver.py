"""Timing of the pose solver (Section II-B, Eqs. 4-5): milliseconds per Gauss-Newton step.

Two cases: a rigid object with 2,000 correspondences in one camera (target <= 1 ms per
step) and a 30-joint tree (36 DOF) with 20,000 correspondences in 4 cameras (target
<= 30 ms per step). One core: BLAS threads are limited to one before numpy loads.

Run ``python benchmarks/bench_solver.py [--repeats 15]``; prints a Markdown table. A step
is one linearisation (normal equations of Eq. 5), one solve and one update on the manifold;
the per-solve set-up (back-projection of every pixel to a Plücker line, sorting by segment)
is reported separately.

A second table times whole rigid solves with the default settings, as the tracker runs them
(a few hundred to a few thousand correspondences, started 2-3 degrees and centimetres off):
the compiled rigid loop against the general loop on the same problems, alternated, with the
largest difference of their poses.
"""

from __future__ import annotations

import os

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse
import time

import numpy as np

from cuetrack.camera import Camera, intrinsics_from_fov, look_at
from cuetrack.correspondences import Correspondences
from cuetrack.geometry.chain import Joint, KinematicTree, Pose, rigid_tree
from cuetrack.geometry.twist import exp_twist
from cuetrack.solver import GaussNewtonSolver, SolverConfig, stack_correspondences


def make_case(num_joints: int, num_cameras: int, num_correspondences: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    joints = []
    for j in range(num_joints):
        parent = int(rng.integers(-1, j)) if j else -1
        base = np.zeros(3) if parent < 0 else joints[parent].point
        axis = rng.normal(size=3)
        joints.append(
            Joint(
                f"j{j}", parent, axis / np.linalg.norm(axis), base + rng.normal(scale=0.12, size=3)
            )
        )
    tree = KinematicTree(joints) if num_joints else rigid_tree()
    per_camera = num_correspondences // num_cameras
    k = intrinsics_from_fov(640, 480, 60)
    cameras = []
    for c in range(num_cameras):
        angle = 2 * np.pi * c / num_cameras
        eye = [3 * np.cos(angle), 3 * np.sin(angle), 0.8]
        cameras.append(Camera(f"cam{c}", 640, 480, k, np.zeros(0), look_at(eye, [0, 0, 0])))
    truth = Pose(
        exp_twist(np.concatenate([rng.normal(scale=0.1, size=3), rng.normal(scale=0.5, size=3)])),
        rng.uniform(-0.6, 0.6, tree.num_joints),
    )
    centers = np.array([np.zeros(3)] + [j.point for j in joints])
    correspondences = []
    for c, camera in enumerate(cameras):
        segments = rng.integers(0, tree.num_segments, per_camera)
        points = centers[np.array([0] + [i + 1 for i in range(num_joints)])[segments]]
        points = points + rng.normal(scale=0.06, size=(per_camera, 3))
        pixels = camera.project(tree.posed_points(truth, points, segments)) + rng.normal(
            size=(per_camera, 2)
        )
        correspondences.append(
            Correspondences(c, pixels, points, segments, np.ones(per_camera), "bench")
        )
    start = Pose(
        exp_twist(np.array([0.03, -0.02, 0.02, 0.05, -0.08, 0.06])) @ truth.object2world,
        truth.joint_angles + rng.uniform(-0.15, 0.15, tree.num_joints),
    )
    return tree, cameras, correspondences, start


def time_solve(tree, cameras, correspondences, start, num_iter, repeats):
    config = SolverConfig(
        max_num_iter=num_iter,
        tol_translation=0.0,
        tol_rotation=0.0,
        tol_cost_decrease=0.0,
        adaptive_damping=False,
    )
    solver = GaussNewtonSolver(config)
    times, iterations = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = solver.solve(tree, cameras, correspondences, start)
        times.append(time.perf_counter() - t0)
        iterations.append(result.num_iter)
    return np.array(times), np.array(iterations)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args(argv)
    cases = [
        ("rigid", 0, 1, 2000, 1.0),
        ("30-joint tree", 30, 4, 20000, 30.0),
    ]
    rows = []
    for name, num_joints, num_cameras, num_correspondences, target in cases:
        tree, cameras, correspondences, start = make_case(
            num_joints, num_cameras, num_correspondences
        )
        time_solve(tree, cameras, correspondences, start, 2, 2)  # warm-up
        long_times, long_iter = time_solve(tree, cameras, correspondences, start, 10, args.repeats)
        short_times, short_iter = time_solve(tree, cameras, correspondences, start, 2, args.repeats)
        # Marginal cost of one step: the difference of a 10-step and a 2-step solve.
        per_step = (np.median(long_times) - np.median(short_times)) / (
            np.median(long_iter) - np.median(short_iter)
        )
        setups = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            stack_correspondences(cameras, correspondences, tree.num_segments)
            setups.append(time.perf_counter() - t0)
        rows.append(
            (
                name,
                6 + tree.num_joints,
                num_cameras,
                sum(len(c) for c in correspondences),
                1e3 * per_step,
                1e3 * np.median(long_times) / np.median(long_iter),
                1e3 * np.median(setups),
                target,
            )
        )
    print(
        "| case | DOF | cameras | correspondences | ms per step (median) | "
        "ms per step incl. set-up | "
        "back-projection ms per solve | target ms per step |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, dof, cams, num, step, whole, setup, target in rows:
        print(
            f"| {name} | {dof} | {cams} | {num} | {step:.3f} | {whole:.3f} | "
            f"{setup:.2f} | {target:g} |"
        )
    compare_rigid_loops(args.repeats)


def compare_rigid_loops(repeats: int) -> None:
    """Whole default solves of rigid problems: compiled loop vs the general Python loop."""
    from cuetrack.solver import _Problem

    print()
    print("| correspondences | compiled rigid loop ms per solve | general loop ms per solve "
          "| speed-up | iterations | largest pose difference |")
    print("|---|---|---|---|---|---|")
    solver = GaussNewtonSolver()
    for count in (200, 600, 2000, 10000):
        tree, cameras, correspondences, start = make_case(0, 1, count, seed=count)
        stacked = stack_correspondences(cameras, correspondences, tree.num_segments)
        problem = _Problem(
            tree, stacked["lines"], stacked["points_model"], stacked["segment_ids"],
            stacked["weights"], stacked["tangents"],
        )
        times = {True: [], False: []}
        results = {}
        for _ in range(repeats + 1):  # the first round warms up
            for compiled in (True, False):
                t0 = time.perf_counter()
                results[compiled] = solver._solve_problem(problem, start, compiled=compiled)
                times[compiled].append(time.perf_counter() - t0)
        fast, slow = np.median(times[True][1:]), np.median(times[False][1:])
        difference = np.abs(
            results[True].pose.object2world - results[False].pose.object2world
        ).max()
        print(
            f"| {count} | {1e3 * fast:.3f} | {1e3 * slow:.3f} | {slow / fast:.1f}x | "
            f"{results[True].num_iter} / {results[False].num_iter} | {difference:.1e} |"
        )


if __name__ == "__main__":
    main()
