"""Geometry of Section II: twists (Eq. 1), trees (Eq. 2), Plücker lines (Eq. 3), cameras."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cuetrack.camera import (
    Camera,
    CameraRig,
    intrinsics_from_fov,
    load_cameras,
    load_rbot_calibration,
    look_at,
    save_cameras,
)
from cuetrack.errors import FileFormatError, InputError, ModelError, ShapeError
from cuetrack.geometry.chain import Joint, KinematicTree, Pose, Segment, rigid_tree
from cuetrack.geometry.plucker import lines_from_rays, point_line_distances, point_line_residuals
from cuetrack.geometry.twist import (
    adjoint,
    exp_rotation,
    exp_twist,
    hat,
    invert_transform,
    joint_twist,
    log_rotation,
    log_transform,
    skew,
    skew_batch,
    transform_points,
    vee,
)


def random_unit(rng, size=None):
    v = rng.normal(size=(3,) if size is None else (size, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_twist(rng, max_angle=np.pi * 0.999):
    omega = random_unit(rng) * rng.uniform(0.0, max_angle)
    return np.concatenate([rng.normal(size=3), omega])


def is_rigid(transform, atol=1e-12):
    r = transform[:3, :3]
    return (
        np.allclose(r @ r.T, np.eye(3), atol=atol)
        and np.isclose(np.linalg.det(r), 1.0)
        and np.allclose(transform[3], [0, 0, 0, 1])
    )


# -- twists (Eq. 1) ---------------------------------------------------------------------------
def test_log_of_exp_recovers_random_twists():
    rng = np.random.default_rng(0)
    for _ in range(300):
        xi = random_twist(rng)
        transform = exp_twist(xi)
        assert is_rigid(transform)
        np.testing.assert_allclose(log_transform(transform), xi, atol=1e-9)


def test_exp_of_log_recovers_random_transforms():
    rng = np.random.default_rng(1)
    for _ in range(300):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        rotation = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        transform = np.eye(4)
        transform[:3, :3] = rotation
        transform[:3, 3] = rng.normal(size=3) * 3
        xi = log_transform(transform)
        assert np.linalg.norm(xi[3:]) <= np.pi + 1e-12
        np.testing.assert_allclose(exp_twist(xi), transform, atol=1e-10)


def test_exp_log_at_zero_is_identity():
    np.testing.assert_array_equal(exp_twist(np.zeros(6)), np.eye(4))
    np.testing.assert_allclose(log_transform(np.eye(4)), np.zeros(6), atol=1e-15)


@pytest.mark.parametrize("angle", [1e-10, 1e-8, 1e-6, 1e-5 * 0.999, 1e-5 * 1.001])
def test_exp_log_tiny_rotations(angle):
    rng = np.random.default_rng(2)
    for _ in range(20):
        omega = random_unit(rng) * angle
        xi = np.concatenate([rng.normal(size=3), omega])
        transform = exp_twist(xi)
        assert is_rigid(transform)
        # First order: R = I + [omega]x to within |omega|^2.
        np.testing.assert_allclose(
            transform[:3, :3], np.eye(3) + skew(omega), atol=angle**2 + 1e-16
        )
        recovered = log_transform(transform)
        np.testing.assert_allclose(recovered[3:], omega, rtol=1e-6, atol=1e-17)
        np.testing.assert_allclose(recovered[:3], xi[:3], atol=1e-12)


@pytest.mark.parametrize("gap", [1e-2, 2e-3, 1e-3, 5e-4, 1e-5, 1e-7])
def test_exp_log_near_pi(gap):
    rng = np.random.default_rng(3)
    for _ in range(30):
        omega = random_unit(rng) * (np.pi - gap)
        xi = np.concatenate([rng.normal(size=3), omega])
        transform = exp_twist(xi)
        np.testing.assert_allclose(log_rotation(transform[:3, :3]), omega, atol=1e-9)
        np.testing.assert_allclose(log_transform(transform), xi, atol=1e-7)
        np.testing.assert_allclose(exp_twist(log_transform(transform)), transform, atol=1e-10)


def test_exp_log_exactly_pi():
    rng = np.random.default_rng(4)
    axes = [np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])] + list(
        random_unit(rng, 20)
    )
    for axis in axes:
        omega = axis * np.pi
        xi = np.concatenate([rng.normal(size=3), omega])
        transform = exp_twist(xi)
        recovered = log_transform(transform)
        # At pi the axis sign is ambiguous: +omega and -omega give the same rotation.
        assert np.isclose(np.linalg.norm(recovered[3:]), np.pi, atol=1e-9)
        assert min(np.abs(recovered[3:] - omega).max(), np.abs(recovered[3:] + omega).max()) < 1e-8
        np.testing.assert_allclose(exp_twist(recovered), transform, atol=1e-10)


def test_pure_translation():
    v = np.array([0.3, -1.2, 2.5])
    transform = exp_twist(np.concatenate([v, np.zeros(3)]))
    np.testing.assert_array_equal(transform[:3, :3], np.eye(3))
    np.testing.assert_allclose(transform[:3, 3], v, atol=1e-15)
    np.testing.assert_allclose(
        log_transform(transform), np.concatenate([v, np.zeros(3)]), atol=1e-15
    )


def test_exp_rotation_is_rodrigues_about_axis():
    # A quarter turn about z maps x to y.
    rotation = exp_rotation([0, 0, np.pi / 2])
    np.testing.assert_allclose(rotation @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_exp_twist_equals_matrix_exponential():
    from scipy.linalg import expm

    rng = np.random.default_rng(5)
    for _ in range(20):
        xi = random_twist(rng)
        np.testing.assert_allclose(exp_twist(xi), expm(hat(xi)), atol=1e-10)


def test_hat_vee_inverse():
    rng = np.random.default_rng(6)
    for _ in range(50):
        xi = rng.normal(size=6)
        m = hat(xi)
        np.testing.assert_array_equal(vee(m), xi)
        # hat: rotation block antisymmetric, translation in the last column, zero last row.
        np.testing.assert_array_equal(m[:3, :3], -m[:3, :3].T)
        np.testing.assert_array_equal(m[:3, 3], xi[:3])
        np.testing.assert_array_equal(m[3], np.zeros(4))
        np.testing.assert_array_equal(hat(vee(m)), m)
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b))
    np.testing.assert_allclose(skew_batch(np.stack([a, b]))[1], skew(b))


def test_adjoint_identity():
    rng = np.random.default_rng(7)
    for _ in range(50):
        g = exp_twist(random_twist(rng))
        xi = rng.normal(size=6)
        np.testing.assert_allclose(
            g @ hat(xi) @ invert_transform(g), hat(adjoint(g) @ xi), atol=1e-12
        )
        # exp(Ad_g xi) = g exp(xi) g^-1
        np.testing.assert_allclose(
            exp_twist(adjoint(g) @ xi), g @ exp_twist(xi) @ invert_transform(g), atol=1e-10
        )


def test_joint_twist_moves_axis_points_nowhere():
    rng = np.random.default_rng(8)
    for _ in range(30):
        axis = random_unit(rng)
        point = rng.normal(size=3)
        xi = joint_twist(axis, point)
        np.testing.assert_allclose(xi[3:], axis)
        angle = rng.uniform(-3, 3)
        motion = exp_twist(xi * angle)
        on_axis = point + np.outer(rng.normal(size=5), axis)
        np.testing.assert_allclose(transform_points(motion, on_axis), on_axis, atol=1e-12)
        # A point off the axis keeps its distance to the axis and turns by `angle`.
        off = point + rng.normal(size=3)
        moved = transform_points(motion, off[None])[0]
        radial_before = (off - point) - np.dot(off - point, axis) * axis
        radial_after = (moved - point) - np.dot(moved - point, axis) * axis
        np.testing.assert_allclose(
            np.linalg.norm(radial_after), np.linalg.norm(radial_before), rtol=1e-12
        )
        cos = np.dot(radial_before, radial_after) / np.dot(radial_before, radial_before)
        sin = np.dot(np.cross(radial_before, radial_after), axis) / np.dot(
            radial_before, radial_before
        )
        assert np.isclose(
            np.arctan2(sin, cos), np.arctan2(np.sin(angle), np.cos(angle)), atol=1e-10
        )


def test_joint_twist_normalises_axis_and_rejects_zero_axis():
    np.testing.assert_allclose(
        joint_twist([0, 0, 5.0], [1, 0, 0]), joint_twist([0, 0, 1.0], [1, 0, 0])
    )
    with pytest.raises(ModelError, match="non-zero joint axis"):
        joint_twist([0, 0, 0], [1, 0, 0])
    with pytest.raises(ShapeError, match="axis"):
        joint_twist([0, 1], [1, 0, 0])


def test_twist_bad_input():
    with pytest.raises(ShapeError, match="expected shape"):
        hat(np.zeros(5))
    with pytest.raises(ShapeError):
        vee(np.zeros((3, 3)))
    with pytest.raises(InputError, match="finite"):
        exp_twist([np.nan, 0, 0, 0, 0, 0])


# -- kinematic trees (Eq. 2) ---------------------------------------------------------------------
def small_chain():
    """Joint 0 about z through the origin; joint 1 (child) about z through (1, 0, 0);
    joint 2 (a second branch off the root) about x through (0, 0, 1)."""
    joints = [
        Joint("shoulder", -1, np.array([0, 0, 1.0]), np.array([0, 0, 0.0])),
        Joint("elbow", 0, np.array([0, 0, 1.0]), np.array([1.0, 0, 0])),
        Joint("neck", -1, np.array([1.0, 0, 0]), np.array([0, 0, 1.0])),
    ]
    return KinematicTree(joints)


def test_forward_kinematics_of_hand_computed_chain():
    tree = small_chain()
    object2world = np.eye(4)
    object2world[:3, 3] = [0, 0, 1]
    pose = Pose(object2world, [np.pi / 2, np.pi / 2, np.pi / 2])
    points = np.array([[0.5, 0, 0], [2.0, 0, 0], [2.0, 0, 0], [0, 1.0, 1.0], [0.2, 0.3, 0.4]])
    segments = np.array([1, 1, 2, 3, 0])
    posed = tree.posed_points(pose, points, segments)
    expected = np.array(
        [
            [0, 0.5, 1],  # upper arm: shoulder turns x to y
            [0, 2.0, 1],
            [-1.0, 1.0, 1],  # forearm: elbow about (1,0,0) gives (1,1,0), shoulder gives (-1,1,0)
            [0, 0, 3.0],  # head: about x through (0,0,1), (0,1,1) -> (0,0,2), then lifted
            [0.2, 0.3, 1.4],  # root: rigid motion only
        ]
    )
    np.testing.assert_allclose(posed, expected, atol=1e-12)
    # Joint positions and world twists follow the parents.
    np.testing.assert_allclose(
        tree.joint_positions_world(pose), [[0, 0, 1], [0, 1, 1], [0, 0, 2]], atol=1e-12
    )
    world_twists = tree.joint_world_twists(pose)
    np.testing.assert_allclose(world_twists[1], joint_twist([0, 0, 1], [0, 1, 1]), atol=1e-12)
    np.testing.assert_allclose(tree.chain, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 1]])


def test_tree_with_zero_angles_equals_rigid_motion():
    rng = np.random.default_rng(9)
    tree = small_chain()
    for _ in range(10):
        object2world = exp_twist(random_twist(rng))
        points = rng.normal(size=(40, 3))
        segments = rng.integers(0, tree.num_segments, 40)
        posed = tree.posed_points(Pose(object2world, np.zeros(3)), points, segments)
        np.testing.assert_allclose(posed, transform_points(object2world, points), atol=1e-12)
        rigid = rigid_tree().posed_points(Pose(object2world), points, np.zeros(40, int))
        np.testing.assert_allclose(rigid, transform_points(object2world, points), atol=1e-12)


def test_world_twists_are_derivatives_of_forward_kinematics():
    rng = np.random.default_rng(10)
    tree = small_chain()
    pose = Pose(exp_twist(random_twist(rng)), rng.uniform(-1, 1, 3))
    point = rng.normal(size=(1, 3))
    twists = tree.joint_world_twists(pose)
    for j in range(3):
        eps = 1e-6
        plus, minus = pose.joint_angles.copy(), pose.joint_angles.copy()
        plus[j] += eps
        minus[j] -= eps
        segment = np.array([2 if j < 2 else 3])
        numeric = (
            tree.posed_points(Pose(pose.object2world, plus), point, segment)
            - tree.posed_points(Pose(pose.object2world, minus), point, segment)
        ) / (2 * eps)
        x = tree.posed_points(pose, point, segment)[0]
        np.testing.assert_allclose(
            numeric[0], twists[j, :3] + np.cross(twists[j, 3:], x), atol=1e-8
        )


def test_kinematic_tree_bad_input():
    axis, point = np.array([0, 0, 1.0]), np.zeros(3)
    with pytest.raises(ModelError, match="parents-first"):
        KinematicTree([Joint("a", 1, axis, point), Joint("b", 0, axis, point)])  # a cycle a <-> b
    with pytest.raises(ModelError, match="parents-first"):
        KinematicTree([Joint("a", 0, axis, point)])  # its own parent
    with pytest.raises(ModelError, match="parent"):
        KinematicTree([Joint("a", 5, axis, point)])
    with pytest.raises(ModelError, match="non-zero joint axis"):
        KinematicTree([Joint("a", -1, np.zeros(3), point)])
    with pytest.raises(ModelError, match="unique"):
        KinematicTree([Joint("a", -1, axis, point), Joint("a", 0, axis, point)])
    with pytest.raises(ModelError, match="lower <= upper"):
        KinematicTree([Joint("a", -1, axis, point, lower=1.0, upper=0.0)])
    with pytest.raises(ModelError, match="segment"):
        KinematicTree([Joint("a", -1, axis, point)], [Segment("root", -1), Segment("x", 3)])
    tree = small_chain()
    with pytest.raises(ShapeError, match="joint_angles"):
        tree.posed_points(Pose(np.eye(4), np.zeros(2)), np.zeros((1, 3)), [0])


def test_pose_rejects_nan_and_non_rigid():
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(InputError, match="finite"):
        Pose(bad)
    with pytest.raises(InputError, match="finite"):
        Pose(np.eye(4), [0.0, np.nan])
    with pytest.raises(InputError, match="rotation"):
        Pose(np.diag([2.0, 1, 1, 1]))
    with pytest.raises(InputError, match="rotation"):
        Pose(np.diag([-1.0, 1, 1, 1]))  # a reflection
    with pytest.raises(ShapeError):
        Pose(np.eye(3))


# -- Plücker lines (Eq. 3) -------------------------------------------------------------------
def test_plucker_distance_matches_brute_force():
    rng = np.random.default_rng(11)
    origins = rng.normal(size=(20, 3))
    directions = rng.normal(size=(20, 3)) * rng.uniform(0.1, 10, (20, 1))  # not unit
    lines = lines_from_rays(origins, directions)
    np.testing.assert_allclose(np.linalg.norm(lines[:, :3], axis=1), 1.0)
    points = rng.normal(size=(20, 3)) * 2
    distances = point_line_distances(points, lines)
    unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    t = np.linspace(-20, 20, 400001)  # spacing 1e-4
    for i in range(20):
        samples = origins[i] + t[:, None] * unit[i]
        brute = np.linalg.norm(samples - points[i], axis=1).min()
        assert abs(brute - distances[i]) < 1e-6 + 1e-8 / max(distances[i], 1e-3)
    residuals = point_line_residuals(points, lines)
    np.testing.assert_allclose(np.einsum("ni,ni->n", residuals, lines[:, :3]), 0, atol=1e-12)
    # The moment does not depend on the point chosen on the line.
    shifted = lines_from_rays(origins + 3.7 * unit, directions)
    np.testing.assert_allclose(shifted, lines, atol=1e-12)


def test_points_on_lines_have_zero_distance():
    rng = np.random.default_rng(12)
    origins, directions = rng.normal(size=(10, 3)), rng.normal(size=(10, 3))
    lines = lines_from_rays(origins, directions)
    on_line = origins + rng.normal(size=(10, 1)) * directions
    np.testing.assert_allclose(point_line_distances(on_line, lines), 0, atol=1e-12)


# -- cameras -----------------------------------------------------------------------------------
def distorted_camera(name="cam0"):
    k = np.array([[520.0, 0.5, 321.3], [0, 515.0, 238.7], [0, 0, 1]])
    dist = np.array([-0.21, 0.08, 0.0012, -0.0007, -0.012])
    return Camera(name, 640, 480, k, dist, look_at([1.5, -2.0, 1.2], [0.1, 0.2, 0.3]))


def test_project_backproject_consistency_with_distortion():
    rng = np.random.default_rng(13)
    camera = distorted_camera()
    # Points in front of the camera that project inside the image.
    pixels = rng.uniform([20, 20], [620, 460], size=(300, 2))
    rays = camera.rays_world(pixels)
    depth = rng.uniform(0.5, 6.0, (300, 1))
    points = camera.center_world + depth * rays
    np.testing.assert_allclose(camera.project(points), pixels, atol=1e-6)
    # And the other way round: a point lies on the back-projected line of its projection.
    points = rng.normal(size=(300, 3)) * 0.5 + [0.1, 0.2, 0.3]
    projected = camera.project(points)
    lines = camera.backproject_lines(projected)
    distances = point_line_distances(points, lines)
    assert distances.max() < 1e-9
    np.testing.assert_allclose(
        point_line_distances(camera.center_world[None].repeat(5, 0), lines[:5]), 0, atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0)
    # Distortion matters: the undistorted model would put these points off their lines.
    plain = Camera("plain", 640, 480, camera.K, np.zeros(0), camera.world2camera)
    assert point_line_distances(points, plain.backproject_lines(projected)).max() > 1e-3


def test_camera_world_frame():
    camera = Camera(
        "c",
        640,
        480,
        intrinsics_from_fov(640, 480, 60),
        world2camera=look_at([0, -3, 0], [0, 0, 0]),
    )
    np.testing.assert_allclose(camera.center_world, [0, -3, 0], atol=1e-12)
    # Looking along +y with z up: the target is at the principal point, world up is image up.
    np.testing.assert_allclose(camera.project(np.array([[0, 0, 0.0]])), [[319.5, 239.5]], atol=1e-9)
    above = camera.project(np.array([[0, 0, 0.5]]))[0]
    assert above[1] < 239.5


def test_cameras_json_round_trip(tmp_path):
    rig = CameraRig(
        [distorted_camera("left"), Camera("right", 320, 240, intrinsics_from_fov(320, 240, 50))]
    )
    path = tmp_path / "cameras.json"
    save_cameras(path, rig)
    loaded = load_cameras(path)
    assert [c.name for c in loaded] == ["left", "right"]
    for a, b in zip(rig, loaded):
        assert (a.width, a.height) == (b.width, b.height)
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.dist, b.dist)
        np.testing.assert_allclose(a.world2camera, b.world2camera, atol=1e-15)
    assert loaded.index("right") == 1
    # A top-level object with a "cameras" list is accepted too.
    path.write_text(json.dumps({"cameras": [rig[1].to_dict()]}))
    assert load_cameras(path)[0].name == "right"


def write_cameras(path, entries):
    path.write_text(json.dumps(entries))
    return path


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda d: d.pop("K"), "cameras[0].K"),
        (lambda d: d.update(K=[[1, 0, 0], [0, 1, 0]]), "cameras[0].K"),
        (lambda d: d.update(K=[[float("nan"), 0, 0], [0, 1, 0], [0, 0, 1]]), "cameras[0].K"),
        (lambda d: d.update(K="not numbers"), "cameras[0].K"),
        (lambda d: d.update(t=[0, 0]), "cameras[0].t"),
        (lambda d: d.update(width=0), "cameras[0].width"),
        (lambda d: d.pop("height"), "cameras[0].height"),
        (lambda d: d.update(R=[[2, 0, 0], [0, 1, 0], [0, 0, 1]]), "cameras[0]"),
    ],
)
def test_cameras_json_malformed_fields(tmp_path, mutate, field):
    entry = distorted_camera().to_dict()
    mutate(entry)
    path = write_cameras(tmp_path / "cameras.json", [entry])
    with pytest.raises(FileFormatError) as info:
        load_cameras(path)
    assert info.value.field == field
    assert str(path) in str(info.value)


def test_cameras_json_not_json_or_missing(tmp_path):
    path = tmp_path / "cameras.json"
    path.write_text("{ this is not json")
    with pytest.raises(FileFormatError, match="invalid JSON") as info:
        load_cameras(path)
    assert str(path) in str(info.value)
    with pytest.raises(FileFormatError, match="not found"):
        load_cameras(tmp_path / "missing.json")
    path.write_text("[]")
    with pytest.raises(FileFormatError, match="non-empty list"):
        load_cameras(path)
    entry = distorted_camera().to_dict()
    write_cameras(path, [entry, entry])
    with pytest.raises(FileFormatError, match="unique"):
        load_cameras(path)


def test_rbot_calibration_read(tmp_path):
    path = tmp_path / "camera_calibration.txt"
    # RBOT's layout: a header line, then fx fy cx cy, a header line, then k1 k2 p1 p2.
    path.write_text(
        "fx fy cx cy\n650.048 647.183 324.328 257.323\nk1 k2 p1 p2\n0.01 -0.02 0.001 0.002\n"
    )
    camera = load_rbot_calibration(path)
    np.testing.assert_allclose(camera.K, [[650.048, 0, 324.328], [0, 647.183, 257.323], [0, 0, 1]])
    np.testing.assert_allclose(camera.dist, [0.01, -0.02, 0.001, 0.002])
    assert camera.size == (640, 512)
    np.testing.assert_array_equal(camera.world2camera, np.eye(4))
    path.write_text("fx fy cx cy\n650.048 647.183 324.328 257.323\n")
    assert load_rbot_calibration(path).dist.size == 0
    path.write_text("fx fy cx cy\n650.048 647.183\n")
    with pytest.raises(FileFormatError, match="at least 4 numbers"):
        load_rbot_calibration(path)
    with pytest.raises(FileFormatError, match="not found"):
        load_rbot_calibration(tmp_path / "nothing.txt")


def test_camera_bad_input():
    k = intrinsics_from_fov(640, 480, 60)
    with pytest.raises(InputError, match="focal"):
        Camera("c", 640, 480, np.diag([-1.0, 1, 1]))
    with pytest.raises(ShapeError, match="distortion"):
        Camera("c", 640, 480, k, np.zeros(3))
    with pytest.raises(InputError, match="rotation"):
        Camera("c", 640, 480, k, world2camera=np.diag([1.0, 1, -1, 1]))
    with pytest.raises(InputError, match="image size"):
        Camera("c", 0, 480, k)
    with pytest.raises(InputError, match="unique"):
        CameraRig([Camera("c", 640, 480, k), Camera("c", 640, 480, k)])
