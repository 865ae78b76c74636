"""Weighted Gauss-Newton pose solver, Section II-B, Eqs. (4)-(5)."""

from __future__ import annotations

import numpy as np
import pytest

from cuetrack.camera import Camera, intrinsics_from_fov, look_at
from cuetrack.correspondences import Correspondences
from cuetrack.errors import ConfigError, InputError, ShapeError
from cuetrack.geometry.chain import Joint, KinematicTree, Pose, rigid_tree
from cuetrack.geometry.plucker import point_line_distances
from cuetrack.geometry.twist import exp_twist, invert_transform, log_transform
from cuetrack.model.mesh import Model
from cuetrack.solver import (
    GaussNewtonSolver,
    SolverConfig,
    SolverResult,
    linearise,
    normal_equations,
    parameter_names,
    solve_pose,
    stack_correspondences,
)


# -- procedural fixtures ---------------------------------------------------------------------
def random_tree(rng, num_joints, limits=None) -> KinematicTree:
    """A random tree of revolute joints (random parents, axes, points); one segment per joint."""
    joints = []
    for j in range(num_joints):
        parent = int(rng.integers(-1, j)) if j else -1
        base = np.zeros(3) if parent < 0 else joints[parent].point
        axis = rng.normal(size=3)
        lower, upper = limits if limits is not None else (-np.inf, np.inf)
        joints.append(
            Joint(
                f"j{j}",
                parent,
                axis / np.linalg.norm(axis),
                base + rng.normal(scale=0.12, size=3),
                lower,
                upper,
            )
        )
    return KinematicTree(joints)


def branching(tree: KinematicTree) -> int:
    """Number of joints with more than one child joint (0 for a plain line)."""
    parents = [j.parent for j in tree.joints if j.parent >= 0]
    return sum(parents.count(p) > 1 for p in set(parents))


def scatter_points(rng, tree: KinematicTree, per_segment: int):
    """Points scattered around each segment's joint (the root around the origin)."""
    points, segments = [], []
    for k, segment in enumerate(tree.segments):
        center = np.zeros(3) if segment.joint < 0 else tree.joints[segment.joint].point
        points.append(center + rng.normal(scale=0.06, size=(per_segment, 3)))
        segments.append(np.full(per_segment, k))
    return np.concatenate(points), np.concatenate(segments)


def ring_cameras(num: int, distance: float = 3.0) -> list[Camera]:
    k = intrinsics_from_fov(640, 480, 60)
    cameras = []
    for c in range(num):
        angle = 2 * np.pi * c / num
        eye = [distance * np.cos(angle), distance * np.sin(angle), 0.8]
        cameras.append(Camera(f"cam{c}", 640, 480, k, np.zeros(0), look_at(eye, [0, 0, 0])))
    return cameras


def random_pose(rng, tree: KinematicTree, angle_range=0.6) -> Pose:
    xi = np.concatenate([rng.normal(scale=0.1, size=3), rng.normal(scale=0.5, size=3)])
    return Pose(exp_twist(xi), rng.uniform(-angle_range, angle_range, tree.num_joints))


def perturb(rng, pose: Pose, translation=0.05, rotation=0.15, angles=0.2) -> Pose:
    xi = np.concatenate([rng.normal(size=3), rng.normal(size=3)])
    xi[:3] *= translation / np.linalg.norm(xi[:3])
    xi[3:] *= rotation / np.linalg.norm(xi[3:])
    return Pose(
        exp_twist(xi) @ pose.object2world,
        pose.joint_angles + rng.uniform(-angles, angles, pose.joint_angles.size),
    )


def observe(tree, cameras, pose, points, segments, noise_px=0.0, rng=None, weights=None):
    """One Correspondences per camera: every point's projection at ``pose`` (plus pixel noise)."""
    world = tree.posed_points(pose, points, segments)
    out = []
    for index, camera in enumerate(cameras):
        pixels = camera.project(world)
        if noise_px:
            pixels = pixels + rng.normal(scale=noise_px, size=pixels.shape)
        out.append(
            Correspondences(
                index,
                pixels,
                points,
                segments,
                np.ones(len(points)) if weights is None else weights,
                "test",
            )
        )
    return out


def pose_error(truth: Pose, estimate: Pose) -> tuple[float, float, float]:
    """(translation m, rotation rad, max joint angle rad) errors."""
    relative = invert_transform(truth.object2world) @ estimate.object2world
    xi = log_transform(relative)
    joints = (
        np.abs(truth.joint_angles - estimate.joint_angles).max() if truth.joint_angles.size else 0.0
    )
    return float(np.linalg.norm(relative[:3, 3])), float(np.linalg.norm(xi[3:])), float(joints)


def stacked_arrays(tree, cameras, correspondences):
    stacked = stack_correspondences(cameras, correspondences, tree.num_segments)
    return stacked["lines"], stacked["points_model"], stacked["segment_ids"], stacked["weights"]


def numeric_jacobian(tree, arrays, pose, eps=1e-6):
    """Central differences of the residuals along the solver's parameterisation."""
    _, residuals, _ = linearise(tree, *arrays, pose)
    dim = 6 + tree.num_joints
    out = np.zeros(residuals.shape + (dim,))
    for k in range(dim):
        evaluations = []
        for sign in (1.0, -1.0):
            if k < 6:
                xi = np.zeros(6)
                xi[k] = sign * eps
                shifted = Pose(exp_twist(xi) @ pose.object2world, pose.joint_angles)
            else:
                angles = pose.joint_angles.copy()
                angles[k - 6] += sign * eps
                shifted = Pose(pose.object2world, angles)
            evaluations.append(linearise(tree, *arrays, shifted)[1])
        out[:, :, k] = (evaluations[0] - evaluations[1]) / (2 * eps)
    return out


# -- Jacobians --------------------------------------------------------------------------------
def test_rigid_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    tree = rigid_tree()
    points, segments = scatter_points(rng, tree, 40)
    cameras = ring_cameras(2)
    truth = random_pose(rng, tree)
    arrays = stacked_arrays(tree, cameras, observe(tree, cameras, truth, points, segments))
    pose = perturb(rng, truth)
    jacobian, residuals, _ = linearise(tree, *arrays, pose)
    assert jacobian.shape == (80, 3, 6)
    assert np.abs(residuals).max() > 1e-3  # away from the solution: a real test of J
    numeric = numeric_jacobian(tree, arrays, pose)
    np.testing.assert_allclose(jacobian, numeric, atol=1e-8 * np.abs(numeric).max())


def test_chain_jacobian_matches_finite_differences():
    rng = np.random.default_rng(1)
    tree = random_tree(rng, 22)
    assert branching(tree) >= 2  # a tree, not only a line
    assert tree.chain.sum(1).max() >= 4  # with deep paths
    points, segments = scatter_points(rng, tree, 4)
    cameras = ring_cameras(2)
    truth = random_pose(rng, tree)
    arrays = stacked_arrays(tree, cameras, observe(tree, cameras, truth, points, segments))
    pose = perturb(rng, truth)
    jacobian, _, _ = linearise(tree, *arrays, pose)
    numeric = numeric_jacobian(tree, arrays, pose)
    np.testing.assert_allclose(jacobian, numeric, atol=1e-8 * np.abs(numeric).max())
    # Joints not on a point's path have zero columns.
    behind = tree.chain[arrays[2]]
    assert np.all(jacobian[:, :, 6:][~np.repeat(behind[:, None, :], 3, axis=1)] == 0)


@pytest.mark.parametrize("num_joints", [0, 12])
def test_normal_equations_equal_jacobian_products(num_joints):
    rng = np.random.default_rng(2)
    tree = random_tree(rng, num_joints) if num_joints else rigid_tree()
    points, segments = scatter_points(rng, tree, 10)
    cameras = ring_cameras(3)
    truth = random_pose(rng, tree)
    correspondences = observe(tree, cameras, truth, points, segments, noise_px=2.0, rng=rng)
    weights = rng.uniform(0.1, 2.0, len(points))
    correspondences = [c.with_weights(weights) for c in correspondences]
    arrays = stacked_arrays(tree, cameras, correspondences)
    pose = perturb(rng, truth)
    jacobian, residuals, w = linearise(tree, *arrays, pose)
    flat = jacobian * np.sqrt(w)[:, None, None]
    flat = flat.reshape(-1, jacobian.shape[2])
    h, g, cost = normal_equations(tree, *arrays, pose)
    np.testing.assert_allclose(h, flat.T @ flat, rtol=1e-10, atol=1e-12 * np.abs(h).max())
    np.testing.assert_allclose(
        g,
        jacobian.reshape(-1, h.shape[0]).T @ (w[:, None] * residuals).reshape(-1),
        atol=1e-10 * np.abs(g).max(),
    )
    np.testing.assert_allclose(
        cost, np.sum(w * np.einsum("ni,ni->n", residuals, residuals)), rtol=1e-12
    )
    # Expressed about another centre (the solver uses the weighted centroid) the step is the
    # same rigid motion: v' = v + omega x c.
    center = rng.normal(size=3)
    h_c, g_c, cost_c = normal_equations(tree, *arrays, pose, center=center)
    step = np.linalg.solve(h, -g)
    step_c = np.linalg.solve(h_c, -g_c)
    np.testing.assert_allclose(step_c[3:], step[3:], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(
        step_c[:3], step[:3] + np.cross(step[3:6], center), rtol=1e-8, atol=1e-12
    )
    assert np.isclose(cost_c, cost)


def test_solver_kinematics_match_tree():
    from cuetrack.solver import _Kinematics

    rng = np.random.default_rng(3)
    tree = random_tree(rng, 15)
    pose = random_pose(rng, tree, angle_range=3.0)
    pose.joint_angles[:3] = [0.0, 1e-7, np.pi]
    transforms, twists = _Kinematics(tree)(pose)
    np.testing.assert_allclose(transforms, tree.segment_transforms(pose), atol=1e-12)
    np.testing.assert_allclose(twists, tree.joint_world_twists(pose), atol=1e-12)


# -- recovery ----------------------------------------------------------------------------------
@pytest.mark.parametrize("num_cameras", [1, 2, 4])
def test_recovers_rigid_pose(num_cameras):
    rng = np.random.default_rng(10 + num_cameras)
    tree = rigid_tree()
    points, segments = scatter_points(rng, tree, 60)
    cameras = ring_cameras(num_cameras)
    for _ in range(3):
        truth = random_pose(rng, tree)
        correspondences = observe(tree, cameras, truth, points, segments)
        start = perturb(rng, truth, translation=0.08, rotation=0.25)
        result = GaussNewtonSolver().solve(tree, cameras, correspondences, start)
        assert isinstance(result, SolverResult)
        assert result.converged and not result.degenerate
        assert max(pose_error(truth, result.pose)) < 1e-6
        assert result.rms_residual < 1e-8
        assert result.num_points == 60 * num_cameras
        assert result.cost_history[0] > 1e3 * result.final_cost
        assert np.isfinite(result.condition_number) and result.condition_number > 1


@pytest.mark.parametrize("num_cameras", [1, 2, 4])
def test_recovers_articulated_pose(num_cameras):
    rng = np.random.default_rng(20 + num_cameras)
    tree = random_tree(rng, 26)
    assert branching(tree) >= 2
    points, segments = scatter_points(rng, tree, 12)
    cameras = ring_cameras(num_cameras)
    truth = random_pose(rng, tree)
    correspondences = observe(tree, cameras, truth, points, segments)
    start = perturb(rng, truth, translation=0.05, rotation=0.15, angles=0.2)
    assert max(pose_error(truth, start)) > 0.05
    result = solve_pose(tree, cameras, correspondences, start)
    assert result.converged and not result.degenerate
    assert result.frozen_parameters == ()
    assert max(pose_error(truth, result.pose)) < 1e-6
    assert result.num_iter <= 15


def test_accepts_a_model_and_mixed_cues():
    rng = np.random.default_rng(4)
    vertices = rng.normal(scale=0.1, size=(200, 3))
    model = Model(vertices, np.array([[0, 1, 2], [2, 3, 4]]))
    cameras = ring_cameras(2)
    truth = random_pose(rng, model.tree)
    world = model.posed_vertices(truth)
    # Contour-like correspondences in camera 0, flow-like ones (other weights) in camera 1.
    a = Correspondences(0, cameras[0].project(world[:120]), vertices[:120], 0, 1.0, "contour")
    b = Correspondences(
        1, cameras[1].project(world[80:]), vertices[80:], 0, rng.uniform(0.2, 1, 120), "flow"
    )
    empty = Correspondences.empty(1, "sift")
    result = solve_pose(model, cameras, [a, empty, b], perturb(rng, truth))
    assert result.converged
    assert max(pose_error(truth, result.pose)) < 1e-6
    assert result.num_points == 240


def test_rms_residual_is_the_weighted_point_line_distance():
    rng = np.random.default_rng(5)
    tree = rigid_tree()
    points, segments = scatter_points(rng, tree, 50)
    cameras = ring_cameras(2)
    truth = random_pose(rng, tree)
    weights = rng.uniform(0.5, 2.0, 50)
    correspondences = observe(
        tree, cameras, truth, points, segments, noise_px=3.0, rng=rng, weights=weights
    )
    result = solve_pose(tree, cameras, correspondences, truth)
    world = tree.posed_points(result.pose, points, segments)
    distances = np.concatenate(
        [
            point_line_distances(world, cameras[c].backproject_lines(correspondences[c].pixels))
            for c in range(2)
        ]
    )
    w = np.concatenate([weights, weights])
    assert np.isclose(result.final_cost, np.sum(w * distances**2), rtol=1e-9)
    assert np.isclose(result.rms_residual, np.sqrt(np.sum(w * distances**2) / w.sum()), rtol=1e-9)
    # 3 px of 2D noise at 3 m with f ~ 554 px is ~2.3 cm; the fit absorbs a little of it.
    assert 0.01 < result.rms_residual < 0.03
    # With noise the minimiser is not the truth, and the cost there is lower than at the truth.
    assert result.final_cost < result.cost_history[0]
    assert np.all(np.diff(result.cost_history) <= 1e-15)


def test_noise_error_shrinks_with_more_points():
    cameras = ring_cameras(2)
    tree = rigid_tree()
    errors = {}
    for num_points in (50, 5000):
        per_seed = []
        for seed in range(7):
            rng = np.random.default_rng(100 + seed)
            points, segments = scatter_points(rng, tree, num_points)
            truth = random_pose(rng, tree)
            correspondences = observe(tree, cameras, truth, points, segments, noise_px=1.0, rng=rng)
            result = solve_pose(tree, cameras, correspondences, perturb(rng, truth))
            assert result.converged
            translation, rotation, _ = pose_error(truth, result.pose)
            per_seed.append(translation + 0.1 * rotation)
        errors[num_points] = np.median(per_seed)
    # Expected ~ 1/sqrt(N): a factor 10 for 100 times the points.
    assert errors[5000] < 0.3 * errors[50]
    assert errors[50] < 5e-3  # 1 px noise: millimetres, not centimetres


def test_noisy_articulated_estimate_is_close():
    rng = np.random.default_rng(6)
    tree = random_tree(rng, 24)
    points, segments = scatter_points(rng, tree, 60)
    cameras = ring_cameras(4)
    truth = random_pose(rng, tree)
    correspondences = observe(tree, cameras, truth, points, segments, noise_px=1.0, rng=rng)
    result = solve_pose(tree, cameras, correspondences, perturb(rng, truth))
    assert result.converged
    translation, rotation, joints = pose_error(truth, result.pose)
    assert translation < 5e-3 and rotation < 0.01 and joints < 0.05


# -- joint limits ------------------------------------------------------------------------------
def test_joint_limits_are_respected():
    rng = np.random.default_rng(7)
    tree = random_tree(rng, 10, limits=(-0.3, 0.3))
    points, segments = scatter_points(rng, tree, 15)
    cameras = ring_cameras(2)
    # The truth leaves the limits for some joints.
    truth = Pose(exp_twist(np.array([0.05, 0, 0.02, 0.1, 0.2, 0.0])), rng.uniform(-0.6, 0.6, 10))
    outside = np.abs(truth.joint_angles) > 0.3
    assert outside.any() and (~outside).any()
    correspondences = observe(tree, cameras, truth, points, segments)
    # Start outside the limits too: the start is clipped.
    start = Pose(truth.object2world, np.full(10, 0.9))
    result = solve_pose(tree, cameras, correspondences, start)
    angles = result.pose.joint_angles
    assert np.all(angles >= -0.3) and np.all(angles <= 0.3)
    # Joints whose true angle is outside end on the nearest bound.
    np.testing.assert_allclose(
        angles[outside], np.clip(truth.joint_angles[outside], -0.3, 0.3), atol=1e-9
    )
    assert set(result.joints_at_limit) >= {f"j{j}" for j in np.flatnonzero(outside)}
    # The constrained optimum is worse than the truth's zero cost but better than the start.
    assert result.final_cost > 0
    assert result.final_cost < result.cost_history[0]
    # It is the optimum with the active joints fixed at their bounds (a stationary point of
    # the constrained problem, not just a clipped iterate).
    at_limit = np.array([f"j{j}" in result.joints_at_limit for j in range(10)])
    fixed = KinematicTree(
        [
            Joint(j.name, j.parent, j.axis, j.point, a, a) if active else j
            for j, a, active in zip(tree.joints, angles, at_limit)
        ]
    )
    reference = solve_pose(fixed, cameras, correspondences, result.pose)
    assert reference.final_cost <= result.final_cost * (1 + 1e-9)
    assert max(pose_error(reference.pose, result.pose)) < 1e-6


def test_joint_inside_limits_is_unaffected():
    rng = np.random.default_rng(8)
    tree = random_tree(rng, 6, limits=(-1.0, 1.0))
    points, segments = scatter_points(rng, tree, 15)
    cameras = ring_cameras(2)
    truth = random_pose(rng, tree, angle_range=0.5)
    correspondences = observe(tree, cameras, truth, points, segments)
    result = solve_pose(tree, cameras, correspondences, perturb(rng, truth))
    assert max(pose_error(truth, result.pose)) < 1e-6
    assert result.joints_at_limit == ()
    # Starting on a bound with the optimum inside: the joint leaves the bound.
    start = perturb(rng, truth)
    start.joint_angles[:3] = [1.0, -1.0, 1.0]
    result = solve_pose(tree, cameras, correspondences, start)
    assert max(pose_error(truth, result.pose)) < 1e-6
    assert result.joints_at_limit == ()


# -- degenerate sets -----------------------------------------------------------------------------
def test_three_collinear_points_are_degenerate():
    rng = np.random.default_rng(9)
    tree = rigid_tree()
    points = np.array([[0.0, 0, 0], [0.1, 0.05, 0.02], [0.3, 0.15, 0.06]])
    cameras = ring_cameras(2)
    truth = random_pose(rng, tree)
    start = perturb(rng, truth)
    result = solve_pose(
        tree, cameras, observe(tree, cameras, truth, points, np.zeros(3, int)), start
    )
    assert result.degenerate and not result.converged and not result.pose_estimated
    assert "line" in result.degenerate_reason
    np.testing.assert_array_equal(result.pose.object2world, start.object2world)
    # Three non-collinear points are enough.
    points[2] += [0, 0.1, 0]
    result = solve_pose(
        tree, cameras, observe(tree, cameras, truth, points, np.zeros(3, int)), start
    )
    assert not result.degenerate and result.converged
    assert max(pose_error(truth, result.pose)) < 1e-6


def test_zero_weights_and_too_few_points_are_degenerate():
    rng = np.random.default_rng(10)
    tree = rigid_tree()
    points, segments = scatter_points(rng, tree, 30)
    cameras = ring_cameras(2)
    truth = random_pose(rng, tree)
    correspondences = observe(tree, cameras, truth, points, segments, weights=np.zeros(30))
    result = solve_pose(tree, cameras, correspondences, truth)
    assert result.degenerate and "zero total weight" in result.degenerate_reason
    assert result.num_points == 0 and result.num_iter == 0 and not result.pose_estimated
    assert np.isnan(result.rms_residual)
    # No correspondences at all.
    result = solve_pose(tree, cameras, [], truth)
    assert result.degenerate and "zero total weight" in result.degenerate_reason
    weights = np.zeros(30)
    weights[:1] = 1.0
    result = solve_pose(
        tree, cameras, observe(tree, cameras, truth, points, segments, weights=weights), truth
    )
    assert result.degenerate and "too few points" in result.degenerate_reason
    assert result.num_points == 2


def test_joint_without_points_is_held_fixed():
    rng = np.random.default_rng(11)
    tree = random_tree(rng, 12)
    points, segments = scatter_points(rng, tree, 12)
    # Remove every point on the subtree of one leaf joint.
    leaf = next(j for j in range(12) if not any(joint.parent == j for joint in tree.joints))
    keep = ~tree.chain[segments, leaf]
    points, segments = points[keep], segments[keep]
    cameras = ring_cameras(2)
    truth = random_pose(rng, tree)
    start = perturb(rng, truth)
    correspondences = observe(tree, cameras, truth, points, segments)
    result = solve_pose(tree, cameras, correspondences, start)
    assert result.degenerate and f"j{leaf}" in result.degenerate_reason
    assert result.pose_estimated  # a partial degeneracy still gives a pose
    assert result.frozen_parameters == (f"j{leaf}",)
    assert result.pose.joint_angles[leaf] == start.joint_angles[leaf]
    # Everything else is still recovered.
    others = np.arange(12) != leaf
    assert result.converged
    np.testing.assert_allclose(
        result.pose.joint_angles[others], truth.joint_angles[others], atol=1e-6
    )
    assert max(pose_error(truth, result.pose)[:2]) < 1e-6
    # Zero weight behind a joint is the same as no points.
    correspondences = observe(tree, cameras, truth, *scatter_points(rng, tree, 12))
    weights = (~tree.chain[correspondences[0].segment_ids, leaf]).astype(float)
    result = solve_pose(tree, cameras, [c.with_weights(weights) for c in correspondences], start)
    assert result.frozen_parameters == (f"j{leaf}",)


def test_ill_conditioned_set_is_flagged_not_raised():
    rng = np.random.default_rng(12)
    # Two joints about the same axis and no points that move with the first alone: only the
    # sum of their angles is observable.
    joints = [
        Joint("a", -1, np.array([0, 0, 1.0]), np.zeros(3)),
        Joint("b", 0, np.array([0, 0, 1.0]), np.zeros(3)),  # the same axis as "a"
    ]
    tree = KinematicTree(joints)
    points, segments = scatter_points(rng, tree, 20)
    segments[segments == 1] = 2  # nothing moves with "a" alone
    cameras = ring_cameras(2)
    truth = Pose(np.eye(4), [0.1, 0.2])
    result = solve_pose(
        tree, cameras, observe(tree, cameras, truth, points, segments), Pose(np.eye(4), [0.0, 0.0])
    )
    assert result.degenerate and "ill-conditioned" in result.degenerate_reason
    # The sum of the two angles is determined; the step is the minimum-norm one.
    assert np.isclose(result.pose.joint_angles.sum(), 0.3, atol=1e-6)
    assert np.isclose(result.pose.joint_angles[0], result.pose.joint_angles[1], atol=1e-6)


# -- options -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "config",
    [
        SolverConfig(damping=1e-3),
        SolverConfig(adaptive_damping=False),
        SolverConfig(error_metric="reprojection"),
    ],
)
def test_options_recover_the_pose(config):
    rng = np.random.default_rng(13)
    tree = random_tree(rng, 8)
    points, segments = scatter_points(rng, tree, 15)
    cameras = ring_cameras(2)
    truth = random_pose(rng, tree)
    result = solve_pose(
        tree, cameras, observe(tree, cameras, truth, points, segments), perturb(rng, truth), config
    )
    assert result.converged
    assert max(pose_error(truth, result.pose)) < 1e-6


def test_reprojection_metric_is_more_accurate_under_pixel_noise():
    # A near (1 m) and a far (8 m) camera: the 3D distance of Eq. (4) over-weights the far
    # camera's points; rescaled to pixels it approximates the maximum-likelihood estimate.
    cameras = [ring_cameras(1, distance=1.0)[0], ring_cameras(4, distance=8.0)[1]]
    tree = rigid_tree()
    errors = []
    for seed in range(7):
        rng = np.random.default_rng(200 + seed)
        points, segments = scatter_points(rng, tree, 40)
        truth = random_pose(rng, tree)
        correspondences = observe(tree, cameras, truth, points, segments, noise_px=1.0, rng=rng)
        plain = solve_pose(tree, cameras, correspondences, truth)
        rescaled = solve_pose(
            tree, cameras, correspondences, truth, SolverConfig(error_metric="reprojection")
        )
        assert plain.converged and rescaled.converged
        # In pixel units the residual is about the 2D noise level, sqrt(2) px.
        assert 0.8 < rescaled.rms_residual < 1.8
        assert plain.rms_residual < 0.03  # metres
        errors.append(
            (sum(pose_error(truth, plain.pose)[:2]), sum(pose_error(truth, rescaled.pose)[:2]))
        )
    median_plain, median_rescaled = np.median(errors, axis=0)
    assert median_rescaled < 0.7 * median_plain


def test_stopping_rules():
    rng = np.random.default_rng(15)
    tree = rigid_tree()
    points, segments = scatter_points(rng, tree, 50)
    cameras = ring_cameras(2)
    truth = random_pose(rng, tree)
    correspondences = observe(tree, cameras, truth, points, segments, noise_px=1.0, rng=rng)
    start = perturb(rng, truth)
    one = solve_pose(tree, cameras, correspondences, start, SolverConfig(max_num_iter=1))
    assert one.num_iter == 1 and not one.converged
    loose = solve_pose(
        tree, cameras, correspondences, start, SolverConfig(tol_translation=1e-2, tol_rotation=1e-2)
    )
    tight = solve_pose(tree, cameras, correspondences, start)
    assert loose.converged and tight.converged
    assert loose.num_iter < tight.num_iter
    assert len(tight.cost_history) >= 2


@pytest.mark.parametrize(
    "config",
    [
        SolverConfig(),
        SolverConfig(damping=1e-3),
        SolverConfig(adaptive_damping=False),
        SolverConfig(max_num_iter=2),
        SolverConfig(tol_translation=1e-3, tol_rotation=1e-3),
        SolverConfig(max_condition_number=30.0),
    ],
)
def test_compiled_rigid_iteration_matches_the_python_loop(config):
    # A rigid model without priors is solved in one compiled call; the general loop (joints,
    # priors) is the reference: the same iterations, stopping decision, cost and pose.
    from cuetrack.solver import _Problem

    rng = np.random.default_rng(17)
    tree = rigid_tree()
    solver = GaussNewtonSolver(config)
    cameras = ring_cameras(2)
    flagged = []
    for trial in range(12):
        points, segments = scatter_points(rng, tree, int(rng.integers(5, 200)))
        if trial % 4 == 3:
            points[:, 1:] *= 0.1  # a flat, elongated cloud: a worse-conditioned system
        truth = random_pose(rng, tree)
        correspondences = observe(
            tree, cameras, truth, points, segments, noise_px=float(trial % 3), rng=rng,
            weights=rng.uniform(0.1, 1.0, len(points)),
        )
        stacked = stack_correspondences(cameras, correspondences, tree.num_segments)
        tangents = np.zeros_like(stacked["tangents"])
        if trial % 2:
            # normal-only rows: a unit direction perpendicular to each line
            free = np.cross(stacked["lines"][:, :3], rng.normal(size=tangents.shape))
            half = len(free) // 2
            tangents[:half] = free[:half] / np.linalg.norm(free[:half], axis=1, keepdims=True)
        problem = _Problem(
            tree, stacked["lines"], stacked["points_model"], stacked["segment_ids"],
            stacked["weights"], tangents,
        )
        start = perturb(rng, truth, translation=0.1, rotation=0.4)
        compiled = solver._solve_problem(problem, start)
        reference = solver._solve_problem(problem, start, compiled=False)
        assert compiled.num_iter == reference.num_iter
        assert compiled.converged == reference.converged
        assert compiled.degenerate == reference.degenerate
        # the same arithmetic in another order: equal to rounding (of the start's cost)
        scale = reference.cost_history[0]
        assert np.allclose(compiled.cost_history, reference.cost_history, rtol=0, atol=1e-9 * scale)
        assert np.allclose(
            compiled.pose.object2world, reference.pose.object2world, rtol=0, atol=1e-10
        )
        assert compiled.condition_number == pytest.approx(reference.condition_number, rel=1e-6)
        assert compiled.rms_residual == pytest.approx(reference.rms_residual, rel=1e-6, abs=1e-12)
        rotation = compiled.pose.object2world[:3, :3]
        assert np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
        flagged.append(compiled.degenerate)
    # the low condition-number bound takes the truncated (eigen-decomposition) steps
    assert any(flagged) == (config.max_condition_number < 1e6)


def test_parameter_names():
    tree = random_tree(np.random.default_rng(16), 3)
    assert parameter_names(tree) == [
        "v_x",
        "v_y",
        "v_z",
        "omega_x",
        "omega_y",
        "omega_z",
        "j0",
        "j1",
        "j2",
    ]


# -- bad input -----------------------------------------------------------------------------------
def test_bad_input_raises():
    rng = np.random.default_rng(17)
    tree = random_tree(rng, 3)
    points, segments = scatter_points(rng, tree, 5)
    cameras = ring_cameras(2)
    truth = random_pose(rng, tree)
    good = observe(tree, cameras, truth, points, segments)
    bad_camera = Correspondences(2, good[0].pixels, points, segments, 1.0)
    with pytest.raises(InputError, match=r"expected camera_index in \[0, 1\].*got 2"):
        solve_pose(tree, cameras, good + [bad_camera], truth)
    bad_segment = Correspondences(0, good[0].pixels, points, np.full(len(points), 7), 1.0)
    with pytest.raises(InputError, match=r"segment ids in \[0, 3\]"):
        solve_pose(tree, cameras, [bad_segment], truth)
    with pytest.raises(ShapeError, match="joint_angles"):
        solve_pose(tree, cameras, good, Pose(truth.object2world, np.zeros(2)))
    with pytest.raises(InputError, match="Pose"):
        solve_pose(tree, cameras, good, truth.object2world)
    with pytest.raises(InputError, match="Model or a KinematicTree"):
        solve_pose("tree", cameras, good, truth)
    with pytest.raises(InputError, match="Correspondences"):
        solve_pose(tree, cameras, [good[0].pixels], truth)
    with pytest.raises(InputError, match="finite"):
        Correspondences(0, np.full((2, 2), np.nan), np.zeros((2, 3)), 0, 1.0)
    lines, points_model, segment_ids, weights = stacked_arrays(tree, cameras, good)
    lines[0, 0] = np.nan
    with pytest.raises(InputError, match="finite"):
        linearise(tree, lines, points_model, segment_ids, weights, truth)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"max_num_iter": 0}, "max_num_iter"),
        ({"max_num_iter": 2.5}, "max_num_iter"),
        ({"tol_translation": -1.0}, "tol_translation"),
        ({"tol_rotation": np.nan}, "tol_rotation"),
        ({"damping": -0.1}, "damping"),
        ({"max_condition_number": 0.5}, "max_condition_number"),
        ({"collinearity_tol": 0.0}, "collinearity_tol"),
        ({"error_metric": "pixels"}, "error_metric"),
        ({"initial_adaptive_damping": 0.0}, "initial_adaptive_damping"),
    ],
)
def test_config_validation(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        SolverConfig(**kwargs)


def test_solver_rejects_wrong_config_type():
    with pytest.raises(ConfigError, match="SolverConfig"):
        GaussNewtonSolver({"max_num_iter": 3})


# -- joint-angle prior (SolverConfig.joint_prior_weight) -------------------------------------
def _prior_problem(seed=31, num_joints=8):
    rng = np.random.default_rng(seed)
    tree = random_tree(rng, num_joints)
    points, segments = scatter_points(rng, tree, 12)
    cameras = ring_cameras(2)
    truth = random_pose(rng, tree)
    start = perturb(rng, truth, translation=0.02, rotation=0.05, angles=0.15)
    return tree, cameras, truth, start, observe(tree, cameras, truth, points, segments)


def test_joint_prior_zero_is_plain_least_squares():
    tree, cameras, truth, start, corrs = _prior_problem()
    plain = solve_pose(tree, cameras, corrs, start)
    anchored = solve_pose(tree, cameras, corrs, start, SolverConfig(joint_prior_weight=0.0))
    np.testing.assert_array_equal(plain.pose.joint_angles, anchored.pose.joint_angles)
    # Data and prior agree: the prior does not move the exact solution.
    agree = GaussNewtonSolver(SolverConfig(joint_prior_weight=0.5)).solve(
        tree, cameras, corrs, start, prior_pose=truth
    )
    assert max(pose_error(truth, agree.pose)) < 1e-6


def test_joint_prior_result_minimises_the_augmented_cost():
    tree, cameras, truth, start, corrs = _prior_problem()
    mu = 0.3
    result = GaussNewtonSolver(SolverConfig(joint_prior_weight=mu)).solve(
        tree, cameras, corrs, start
    )
    assert result.converged and result.pose_estimated
    arrays = stacked_arrays(tree, cameras, corrs)
    strength = mu * np.diag(normal_equations(tree, *arrays, start)[0])[6:]

    def total(angles):
        data = normal_equations(tree, *arrays, Pose(result.pose.object2world, angles))[2]
        return data + strength @ (angles - start.joint_angles) ** 2

    angles = result.pose.joint_angles
    best = total(angles)
    for j in range(tree.num_joints):
        for sign in (1.0, -1.0):
            moved = angles.copy()
            moved[j] += sign * 1e-3
            assert total(moved) >= best
    # Between the anchor and the data's optimum, and the reported cost is the data term.
    error_start = np.abs(start.joint_angles - truth.joint_angles).max()
    error = np.abs(angles - truth.joint_angles).max()
    assert 1e-4 < error < error_start
    assert result.final_cost == pytest.approx(normal_equations(tree, *arrays, result.pose)[2])


def test_strong_joint_prior_holds_angles_and_estimates_the_rest():
    tree, cameras, truth, start, corrs = _prior_problem(seed=32)
    rigid_start = Pose(start.object2world, truth.joint_angles)
    result = GaussNewtonSolver(SolverConfig(joint_prior_weight=1e8)).solve(
        tree, cameras, corrs, rigid_start, prior_pose=truth
    )
    np.testing.assert_allclose(result.pose.joint_angles, truth.joint_angles, atol=1e-6)
    assert max(pose_error(truth, result.pose)[:2]) < 1e-6
    with pytest.raises(InputError, match="prior_pose"):
        GaussNewtonSolver(SolverConfig(joint_prior_weight=1.0)).solve(
            tree, cameras, corrs, start, prior_pose=truth.joint_angles
        )
    with pytest.raises(ConfigError, match="joint_prior_weight"):
        SolverConfig(joint_prior_weight=-1.0)


# -- rigid-pose prior (SolverConfig.pose_prior_weight) ---------------------------------------
def _rigid_prior_problem(seed=41):
    rng = np.random.default_rng(seed)
    tree = rigid_tree()
    points = rng.normal(scale=0.08, size=(40, 3))
    segments = np.zeros(len(points), int)
    cameras = ring_cameras(1)
    truth = random_pose(rng, tree)
    start = perturb(rng, truth, translation=0.03, rotation=0.08)
    corrs = observe(tree, cameras, truth, points, segments)
    return tree, cameras, truth, start, corrs, points


def test_pose_prior_result_minimises_the_augmented_cost():
    tree, cameras, truth, start, corrs, points = _rigid_prior_problem()
    mu = 0.2
    result = GaussNewtonSolver(SolverConfig(pose_prior_weight=mu)).solve(
        tree, cameras, corrs, start
    )
    assert result.converged and result.pose_estimated
    arrays = stacked_arrays(tree, cameras, corrs)
    centroid = np.append(points.mean(0), 1.0)  # equal weights: the model-frame centroid
    center = (start.object2world @ centroid)[:3]
    strength = mu * np.diag(normal_equations(tree, *arrays, start, center=center)[0])

    def total(pose):
        offset = np.concatenate([
            (pose.object2world @ centroid - start.object2world @ centroid)[:3],
            log_transform(pose.object2world @ invert_transform(start.object2world))[3:],
        ])
        return normal_equations(tree, *arrays, pose)[2] + strength @ offset**2

    best = total(result.pose)
    here = (result.pose.object2world @ centroid)[:3]
    for k in range(6):
        for sign in (1.0, -1.0):
            xi = np.zeros(6)
            xi[k] = sign * 1e-4
            # a twist about the centroid: translation k < 3, rotation k >= 3
            move = exp_twist(np.concatenate([xi[:3] - np.cross(xi[3:], here), xi[3:]]))
            assert total(Pose(move @ result.pose.object2world)) >= best * (1 - 1e-9)
    # between the anchor and the data's optimum; the reported cost is the data term alone
    error = pose_error(truth, result.pose)
    error_start = pose_error(truth, start)
    assert 1e-5 < error[0] < error_start[0] and error[1] < error_start[1]
    assert result.final_cost == pytest.approx(normal_equations(tree, *arrays, result.pose)[2])


def test_pose_prior_holds_weak_directions_and_leaves_agreeing_data_alone():
    tree, cameras, truth, start, corrs, _ = _rigid_prior_problem(seed=42)
    plain = solve_pose(tree, cameras, corrs, start)
    zero = solve_pose(tree, cameras, corrs, start, SolverConfig(pose_prior_weight=0.0))
    np.testing.assert_array_equal(plain.pose.object2world, zero.pose.object2world)
    # data and prior agree: the exact solution stays
    agree = GaussNewtonSolver(SolverConfig(pose_prior_weight=0.5)).solve(
        tree, cameras, corrs, start, prior_pose=truth
    )
    assert max(pose_error(truth, agree.pose)[:2]) < 1e-7
    # a very strong prior keeps the anchor
    held = GaussNewtonSolver(SolverConfig(pose_prior_weight=1e8)).solve(
        tree, cameras, corrs, truth, prior_pose=start
    )
    assert max(pose_error(start, held.pose)[:2]) < 1e-6
    # a moderate one moves the well-observed directions (across the view) to the data and
    # holds the weak one (depth, seen only through the pattern's scale) nearer the anchor
    moderate = GaussNewtonSolver(SolverConfig(pose_prior_weight=0.05)).solve(
        tree, cameras, corrs, start
    )
    camera = cameras[0]
    to_camera = camera.world2camera[:3, :3]
    gap_start = to_camera @ (start.object2world[:3, 3] - truth.object2world[:3, 3])
    gap = to_camera @ (moderate.pose.object2world[:3, 3] - truth.object2world[:3, 3])
    assert np.abs(gap[:2]).max() < 0.2 * np.abs(gap_start[:2]).max()
    assert abs(gap[2]) > 0.3 * abs(gap_start[2])
    with pytest.raises(ConfigError, match="pose_prior_weight"):
        SolverConfig(pose_prior_weight=-1.0)


def test_stacked_lines_are_the_cameras_back_projections_across_repeated_solves(rng):
    # the solver keeps the lines of pixel arrays it has seen (a frame's flow and SIFT enter
    # several solves); a new array, or another camera, is back-projected afresh
    cameras = ring_cameras(2)
    pixels = rng.uniform([0, 0], [640, 480], size=(50, 2))
    corr = Correspondences(0, pixels, rng.normal(size=(50, 3)), 0, 1.0, "flow")
    first = stack_correspondences(cameras, [corr])["lines"]
    again = stack_correspondences(cameras, [corr.with_weights(2.0)])["lines"]
    np.testing.assert_array_equal(first, cameras[0].backproject_lines(pixels))
    np.testing.assert_array_equal(again, first)
    other_camera = stack_correspondences(
        cameras, [Correspondences(1, pixels, corr.points_model, 0, 1.0)]
    )
    np.testing.assert_array_equal(other_camera["lines"], cameras[1].backproject_lines(pixels))
    moved = pixels + 5.0
    fresh = stack_correspondences(cameras, [Correspondences(0, moved, corr.points_model, 0, 1.0)])
    np.testing.assert_array_equal(fresh["lines"], cameras[0].backproject_lines(moved))


def test_normal_only_correspondences_leave_the_tangent_free():
    """Matches that carry ``info["normals"]`` constrain only the normal component: targets slid
    along their tangents by pixels still give the true pose, as point targets do not; the
    cost is the squared normal distance alone."""
    rng = np.random.default_rng(31)
    tree = rigid_tree()
    points, segments = scatter_points(rng, tree, 120)
    cameras = ring_cameras(2)
    truth = random_pose(rng, tree)
    slid = []
    for corr in observe(tree, cameras, truth, points, segments):
        angle = rng.uniform(0, 2 * np.pi, len(corr))
        normals = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        tangents = np.stack([-normals[:, 1], normals[:, 0]], axis=1)
        pixels = corr.pixels + rng.uniform(-4, 4, (len(corr), 1)) * tangents
        slid.append(
            Correspondences(corr.camera_index, pixels, points, segments, corr.weights, "contour",
                            info={"normals": normals})
        )
    start = perturb(rng, truth, translation=0.03, rotation=0.08)
    result = GaussNewtonSolver().solve(tree, cameras, slid, start)
    assert result.converged and not result.degenerate
    translation, rotation, _ = pose_error(truth, result.pose)
    assert translation < 1e-6 and rotation < 1e-6
    assert result.rms_residual < 1e-8
    # the same targets as points pull the pose off
    as_points = [
        Correspondences(c.camera_index, c.pixels, c.points_model, c.segment_ids, c.weights, "contour")
        for c in slid
    ]
    off = GaussNewtonSolver().solve(tree, cameras, as_points, start)
    assert max(pose_error(truth, off.pose)[:2]) > 1e-4
    # stacked tangents: unit, perpendicular to the rays; zeros for point matches
    stacked = stack_correspondences(cameras, slid + as_points[:1], tree.num_segments)
    tangent = stacked["tangents"]
    n = len(points)
    assert np.allclose(np.linalg.norm(tangent[: 2 * n], axis=1), 1.0)
    assert np.allclose(np.einsum("ni,ni->n", tangent[: 2 * n], stacked["lines"][: 2 * n, :3]), 0.0)
    assert np.all(tangent[2 * n :] == 0)
    bad = Correspondences(0, slid[0].pixels, points, segments, slid[0].weights, "contour",
                          info={"normals": np.zeros((n, 2))})
    with pytest.raises(InputError, match="normals"):
        stack_correspondences(cameras, [bad])


def test_outlier_lines_are_dropped_and_the_pose_solved_again():
    """Contour lines confidently wrong over one stretch (12 % of them 6 px out along their
    normals) pull a plain solve off; re-solving without the lines the pose leaves far off
    recovers the truth."""
    from types import SimpleNamespace

    from cuetrack.cues.contour_lines import outlier_lines, solve_without_outlier_lines

    rng = np.random.default_rng(5)
    tree = rigid_tree()
    model = SimpleNamespace(tree=tree)  # what the functions use of a Model
    points, segments = scatter_points(rng, tree, 200)
    cameras = ring_cameras(1)
    truth = random_pose(rng, tree)
    (corr,) = observe(tree, cameras, truth, points, segments, noise_px=0.02, rng=rng)
    angle = rng.uniform(0, 2 * np.pi, len(corr))
    normals = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    wrong = np.arange(len(corr)) < 24
    pixels = corr.pixels + 6.0 * wrong[:, None] * normals
    lines = Correspondences(0, pixels, points, segments, corr.weights, "contour",
                            info={"normals": normals, "row": np.arange(len(corr))})
    solver = GaussNewtonSolver()
    plain = solver.solve(tree, cameras, [lines], truth)
    robust = solve_without_outlier_lines(solver, model, cameras, [lines], plain)
    plain_error, robust_error = pose_error(truth, plain.pose), pose_error(truth, robust.pose)
    # measured: 177 mm / 0.41 deg plain, 0.10 mm / 0.024 deg without the outliers
    assert plain_error[0] > 0.05 and robust_error[0] < 1e-3 and robust_error[1] < 0.1 * plain_error[1]
    (kept,), dropped = outlier_lines(model, cameras, [lines], robust.pose)
    assert dropped and set(np.flatnonzero(wrong)) <= set(np.setdiff1d(np.arange(len(lines)), kept.info["row"]))
    assert len(kept) >= len(lines) - 40
    # correspondences without normals are left alone
    (same,), dropped = outlier_lines(model, cameras, [corr], robust.pose)
    assert same is corr and dropped == ()
    # solving the stacked set with the dropped rows' weights at 0 is solving the kept rows
    stacked = stack_correspondences(cameras, [lines], tree.num_segments)
    weights = np.where(np.isin(np.arange(len(lines)), kept.info["row"]), stacked["weights"], 0.0)
    zeroed = solver.solve_stacked(tree, cameras, stacked | {"weights": weights}, plain.pose)
    subset = solver.solve(tree, cameras, [kept], plain.pose)
    np.testing.assert_allclose(zeroed.pose.object2world, subset.pose.object2world, atol=1e-12)
    assert zeroed.num_points == len(kept) and zeroed.final_cost == pytest.approx(subset.final_cost)
    # a pass that says the pose has settled is the last one: with a second stretch 2.5 px out,
    # found only once the first has gone, the passes go on
    second = (np.arange(len(corr)) >= 24) & (np.arange(len(corr)) < 48)
    lines = Correspondences(0, pixels + 2.5 * second[:, None] * normals, points, segments,
                            corr.weights, "contour", info={"normals": normals})
    plain = solver.solve(tree, cameras, [lines], truth)
    calls = []

    class Counting(GaussNewtonSolver):
        def solve_stacked(self, *args, **kwargs):
            calls.append(1)
            return super().solve_stacked(*args, **kwargs)

    solve_without_outlier_lines(Counting(), model, cameras, [lines], plain)
    passes = len(calls)
    calls.clear()
    solve_without_outlier_lines(Counting(), model, cameras, [lines], plain, settled=lambda a, b: True)
    assert passes > 1 and len(calls) == 1
