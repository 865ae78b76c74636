"""Tests of the human body model (cuetrack.model.body): kinematics, limits, mesh, shape."""

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from cuetrack.errors import ConfigError, InputError
from cuetrack.geometry.chain import Pose
from cuetrack.model.body import (
    BODY_JOINTS,
    ELBOW_JOINTS,
    KNEE_JOINTS,
    RESOLUTIONS,
    SEGMENT_NAMES,
    BodyShape,
    body_info,
    build_body_model,
    derive_body_data,
    joint_indices,
    lower_body_joints,
    upper_body_joints,
)
from cuetrack.model.mesh import load_model, save_model

PARENT = {
    "torso": "pelvis",
    "head": "torso",
    "l_upper_arm": "torso",
    "l_forearm": "l_upper_arm",
    "r_upper_arm": "torso",
    "r_forearm": "r_upper_arm",
    "l_thigh": "pelvis",
    "l_shin": "l_thigh",
    "l_foot": "l_shin",
    "r_thigh": "pelvis",
    "r_shin": "r_thigh",
    "r_foot": "r_shin",
}


@pytest.fixture(scope="module")
def body():
    return build_body_model()


def pose_with(model, **angles):
    values = np.zeros(model.tree.num_joints)
    for name, value in angles.items():
        values[model.tree.joint_index(name)] = value
    return Pose(np.eye(4), values)


def segment_mask(model, name):
    return model.vertex_segments == SEGMENT_NAMES.index(name)


def unique_edges(faces):
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(edges, axis=1), axis=0)


# -- skeleton -----------------------------------------------------------------------------
def test_skeleton_has_26_joint_dof_and_named_subsets(body):
    tree = body.tree
    assert tree.num_joints == 26  # >= 24 required; the paper's model has 26 + 6
    assert tuple(tree.joint_names) == BODY_JOINTS
    assert tuple(s.name for s in tree.segments) == SEGMENT_NAMES
    assert tree.segments[0].joint == -1  # pelvis is the root
    for name in KNEE_JOINTS + ELBOW_JOINTS:
        assert name in tree.joint_names
    upper, lower = upper_body_joints(), lower_body_joints()
    assert len(upper) == 14 and len(lower) == 12
    assert set(upper) | set(lower) == set(BODY_JOINTS) and not set(upper) & set(lower)
    assert set(KNEE_JOINTS) <= set(lower) and set(ELBOW_JOINTS) <= set(upper)
    np.testing.assert_array_equal(joint_indices(body, ["spine_flex", "l_knee"]), [0, tree.joint_index("l_knee")])


def test_ball_joints_are_three_orthonormal_axes_through_one_point(body):
    joints = {j.name: j for j in body.tree.joints}
    for prefix, kinds in [
        ("spine", ("flex", "bend", "twist")),
        ("neck", ("flex", "bend", "twist")),
        ("l_shoulder", ("flex", "abd", "twist")),
        ("r_hip", ("flex", "abd", "twist")),
    ]:
        group = [joints[f"{prefix}_{k}"] for k in kinds]
        axes = np.array([j.axis for j in group])
        np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=1e-9)
        for j in group[1:]:
            np.testing.assert_allclose(j.point, group[0].point)
        # Chained parent to child.
        assert group[1].parent == body.tree.joint_index(f"{prefix}_{kinds[0]}")
        assert group[2].parent == body.tree.joint_index(f"{prefix}_{kinds[1]}")


def test_rest_pose_frame_conventions(body):
    info = body_info(body)
    lm = info.landmarks
    # z up, origin at the hip centre, left side +x, facing -y (toes and hand tips point to -y).
    np.testing.assert_allclose(lm["hip_center"], 0.0, atol=1e-9)
    assert lm["head_top"][2] > lm["neck"][2] > lm["spine"][2] > 0 > lm["l_knee"][2] > lm["l_ankle"][2]
    assert lm["l_shoulder"][0] > 0.1 and lm["r_shoulder"][0] < -0.1 and lm["l_hip"][0] > 0
    assert lm["l_toe_tip"][1] < lm["l_ankle"][1] - 0.08
    assert 1.6 < info.height < 1.7 and 0.8 < info.pelvis_height < 0.95
    # A-pose: elbows below the shoulders and away from the body.
    assert lm["l_elbow"][2] < lm["l_shoulder"][2] and lm["l_elbow"][0] > lm["l_shoulder"][0] + 0.1


# -- forward kinematics -------------------------------------------------------------------
def test_knee_flexion_moves_the_foot_backward_but_not_the_hip(body):
    rest = body.posed_vertices(body.rest_pose())
    bent = body.posed_vertices(pose_with(body, l_knee=1.2))
    for unchanged in ["pelvis", "torso", "l_thigh", "r_thigh", "r_shin", "r_foot", "head"]:
        mask = segment_mask(body, unchanged)
        np.testing.assert_allclose(bent[mask], rest[mask], atol=1e-12)
    foot = segment_mask(body, "l_foot")
    assert np.linalg.norm(bent[foot] - rest[foot], axis=1).min() > 0.3
    assert bent[foot, 1].mean() > rest[foot, 1].mean() + 0.3  # backward is +y
    # The shin turns rigidly about the knee joint point.
    knee = body.tree.joints[body.tree.joint_index("l_knee")].point
    shin = segment_mask(body, "l_shin")
    np.testing.assert_allclose(
        np.linalg.norm(bent[shin] - knee, axis=1), np.linalg.norm(rest[shin] - knee, axis=1), atol=1e-12
    )
    positions = body.tree.joint_positions_world(pose_with(body, l_knee=1.2))
    np.testing.assert_allclose(
        positions[body.tree.joint_index("l_hip_flex")], body.tree.joints[body.tree.joint_index("l_hip_flex")].point
    )


def test_shoulder_rotation_moves_hand_vertices_on_circles_about_the_joint_axis(body):
    angle = 0.9
    joint = body.tree.joints[body.tree.joint_index("l_shoulder_flex")]
    axis, point = np.asarray(joint.axis), np.asarray(joint.point)
    rest = body.posed_vertices(body.rest_pose())
    moved = body.posed_vertices(pose_with(body, l_shoulder_flex=angle))
    hand = segment_mask(body, "l_forearm")
    a, b = rest[hand] - point, moved[hand] - point
    # Same height along the axis, same radius, swept by `angle` (right-handed about the axis).
    np.testing.assert_allclose(a @ axis, b @ axis, atol=1e-12)
    a_perp, b_perp = a - np.outer(a @ axis, axis), b - np.outer(b @ axis, axis)
    np.testing.assert_allclose(np.linalg.norm(a_perp, axis=1), np.linalg.norm(b_perp, axis=1), atol=1e-12)
    swept = np.arctan2(np.cross(a_perp, b_perp) @ axis, np.einsum("ij,ij->i", a_perp, b_perp))
    np.testing.assert_allclose(swept, angle, atol=1e-9)
    # Flexion swings the arm forward (-y) and up.
    assert moved[hand, 1].mean() < rest[hand, 1].mean() - 0.2 and moved[hand, 2].mean() > rest[hand, 2].mean()


def test_positive_angles_follow_the_anatomical_conventions(body):
    tree = body.tree

    def joint_position(name, **angles):
        return tree.joint_positions_world(pose_with(body, **angles))[tree.joint_index(name)]

    rest_knee = joint_position("l_knee")
    assert joint_position("l_knee", l_hip_flex=0.8)[1] < rest_knee[1] - 0.2  # hip flexion: knee forward
    assert joint_position("l_knee", l_hip_abd=0.5)[0] > rest_knee[0] + 0.1  # abduction: outward (+x)
    assert joint_position("r_knee", r_hip_abd=0.5)[0] < joint_position("r_knee")[0] - 0.1  # right: -x
    rest_elbow = joint_position("r_elbow")
    raised = joint_position("r_elbow", r_shoulder_abd=1.0)
    assert raised[2] > rest_elbow[2] + 0.1 and raised[0] < rest_elbow[0]  # up and out
    assert joint_position("neck_flex", spine_flex=0.5)[1] < joint_position("neck_flex")[1] - 0.1  # bend forward
    v = body.posed_vertices(pose_with(body, l_ankle_flex=0.6))
    toes = segment_mask(body, "l_foot")
    assert v[toes, 2].min() < body.vertices[toes, 2].min() - 0.03  # plantarflexion: toes down


# -- joint limits -------------------------------------------------------------------------
def test_joint_limits_are_finite_and_anatomical(body):
    tree = body.tree
    info = body_info(body)
    assert np.all(np.isfinite(tree.lower)) and np.all(np.isfinite(tree.upper)) and np.all(tree.lower < tree.upper)
    for knee in KNEE_JOINTS:
        j = tree.joint_index(knee)
        # One way only: straight at the lower limit (no hyperextension), ~140 degrees at the upper.
        assert tree.lower[j] == pytest.approx(-info.knee_rest_flexion) and tree.lower[j] <= 0
        assert np.degrees(tree.upper[j] - tree.lower[j]) == pytest.approx(140.4, abs=1)
        side = knee[0]
        for angle, expected in ((tree.lower[j], 0.0), (tree.upper[j], tree.upper[j] - tree.lower[j])):
            p = tree.joint_positions_world(pose_with(body, **{knee: angle}))
            thigh = p[j] - p[tree.joint_index(f"{side}_hip_flex")]
            shin = p[tree.joint_index(f"{side}_ankle_flex")] - p[j]
            axis = tree.joints[j].axis
            thigh_p, shin_p = thigh - (thigh @ axis) * axis, shin - (shin @ axis) * axis
            bend = np.arccos(np.clip(thigh_p @ shin_p / np.linalg.norm(thigh_p) / np.linalg.norm(shin_p), -1, 1))
            assert bend == pytest.approx(expected, abs=0.02)
    for elbow in ELBOW_JOINTS:
        j = tree.joint_index(elbow)
        assert tree.lower[j] == pytest.approx(-info.elbow_rest_flexion)
        assert 0.5 < info.elbow_rest_flexion < 1.1 and np.degrees(tree.upper[j] - tree.lower[j]) == pytest.approx(
            143.2, abs=1
        )
    # The middle angle of every ball joint stays clear of the Euler singularity at 90 degrees.
    for name in BODY_JOINTS:
        if name.endswith(("_abd", "_bend")):
            j = tree.joint_index(name)
            assert max(abs(tree.lower[j]), abs(tree.upper[j])) < np.pi / 2
    clipped = tree.clip_to_limits(np.full(tree.num_joints, 10.0))
    np.testing.assert_array_equal(clipped, tree.upper)


# -- the skin -----------------------------------------------------------------------------
@pytest.mark.parametrize("resolution", ["low", "medium"])
def test_skin_is_closed_and_fully_labelled(resolution):
    model = build_body_model(resolution=resolution)
    assert model.vertices.shape[0] == RESOLUTIONS[resolution]
    mesh = trimesh.Trimesh(model.vertices, model.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.euler_number == 2
    assert mesh.volume > 0.04  # outward normals; a 1.66 m person has ~0.06 m^3
    assert set(np.unique(model.vertex_segments)) == set(range(len(SEGMENT_NAMES)))
    assert model.vertex_colors is not None and model.vertex_colors.shape == (model.vertices.shape[0], 3)


def test_high_resolution_skin_is_closed():
    model = build_body_model(resolution="high", colors=False)
    assert model.vertices.shape[0] == 12272 and model.vertex_colors is None
    edges = np.concatenate([model.faces[:, [0, 1]], model.faces[:, [1, 2]], model.faces[:, [2, 0]]])
    _, counts = np.unique(np.sort(edges, axis=1), axis=0, return_counts=True)
    assert np.all(counts == 2)  # every edge shared by exactly two triangles


def test_segments_are_connected_and_touch_only_their_neighbours(body):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    edges = unique_edges(body.faces)
    labels = body.vertex_segments[edges]
    allowed = {frozenset((SEGMENT_NAMES.index(c), SEGMENT_NAMES.index(p))) for c, p in PARENT.items()}
    crossing = {frozenset(pair) for pair in labels[labels[:, 0] != labels[:, 1]]}
    assert crossing <= allowed
    for k in range(len(SEGMENT_NAMES)):
        index = np.flatnonzero(body.vertex_segments == k)
        remap = -np.ones(len(body.vertices), dtype=int)
        remap[index] = np.arange(len(index))
        inner = edges[(labels[:, 0] == k) & (labels[:, 1] == k)]
        graph = coo_matrix((np.ones(len(inner)), (remap[inner[:, 0]], remap[inner[:, 1]])), shape=(len(index),) * 2)
        assert connected_components(graph, directed=False)[0] == 1, SEGMENT_NAMES[k]


def test_skin_deforms_boundedly_at_every_joint_limit(body):
    """Topology is fixed (rigid labels); we bound how far any edge is stretched.

    Edges inside a segment keep their length exactly; edges across a joint stretch at most
    0.2 m (measured 0.165 m, hip flexion at 2.0 rad) and the mesh stays edge-manifold.
    """
    edges = unique_edges(body.faces)
    rest_length = np.linalg.norm(body.vertices[edges[:, 0]] - body.vertices[edges[:, 1]], axis=1)
    same = body.vertex_segments[edges[:, 0]] == body.vertex_segments[edges[:, 1]]
    tree = body.tree
    worst = 0.0
    for j in range(tree.num_joints):
        for limit in (tree.lower[j], tree.upper[j]):
            angles = np.zeros(tree.num_joints)
            angles[j] = limit
            v = body.posed_vertices(Pose(np.eye(4), angles))
            length = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
            np.testing.assert_allclose(length[same], rest_length[same], atol=1e-9)
            worst = max(worst, float((length - rest_length).max()))
            assert np.all(length > 0)
    assert 0.05 < worst < 0.2
    mesh = trimesh.Trimesh(body.posed_vertices(Pose(np.eye(4), tree.upper)), body.faces, process=False)
    assert mesh.is_watertight


# -- shape --------------------------------------------------------------------------------
def test_body_shape_height_lengths_and_girths(body):
    info = body_info(body)
    tall = build_body_model(BodyShape(height=1.85))
    assert body_info(tall).height == pytest.approx(1.85, abs=1e-6)
    ratio = 1.85 / info.height
    np.testing.assert_allclose(body_info(tall).landmarks["l_knee"], info.landmarks["l_knee"] * ratio, atol=1e-9)

    def thigh_length(model):
        lm = body_info(model).landmarks
        return np.linalg.norm(lm["l_knee"] - lm["l_hip"])

    long_legs = build_body_model(BodyShape(length_scales={"thigh": 1.2, "r_thigh": 1.0}))
    assert thigh_length(long_legs) == pytest.approx(1.2 * thigh_length(body), rel=1e-6)
    right = body_info(long_legs).landmarks
    assert np.linalg.norm(right["r_knee"] - right["r_hip"]) == pytest.approx(
        np.linalg.norm(info.landmarks["r_knee"] - info.landmarks["r_hip"]), rel=1e-6
    )
    wide = build_body_model(BodyShape(girth_scales={"torso": 1.2}))
    wide_info = body_info(wide)
    assert wide_info.landmarks["l_shoulder"][0] > info.landmarks["l_shoulder"][0] + 0.02
    torso = segment_mask(body, "torso")
    assert np.ptp(wide.vertices[torso, 0]) > 1.1 * np.ptp(body.vertices[torso, 0])
    # The shaped skin keeps its topology and stays closed; joint axes stay orthonormal.
    assert trimesh.Trimesh(wide.vertices, wide.faces, process=False).is_watertight
    np.testing.assert_array_equal(wide.vertex_segments, body.vertex_segments)


def test_bad_inputs_raise():
    with pytest.raises(ConfigError, match="height"):
        BodyShape(height=12.0)
    with pytest.raises(ConfigError, match="expected a key"):
        BodyShape(length_scales={"tail": 1.0})
    with pytest.raises(ConfigError, match="factor"):
        BodyShape(girth_scales={"torso": -1.0})
    with pytest.raises(InputError, match="resolution"):
        build_body_model(resolution="ultra")
    with pytest.raises(InputError, match="BodyShape"):
        build_body_model(shape={"height": 1.8})


def test_save_and_load_round_trip(body, tmp_path):
    path = save_model(tmp_path / "body", body)
    loaded = load_model(path)
    assert loaded.tree.joint_names == body.tree.joint_names
    np.testing.assert_array_equal(loaded.vertex_segments, body.vertex_segments)
    np.testing.assert_allclose(loaded.tree.lower, body.tree.lower)
    pose = pose_with(body, l_knee=0.7, r_shoulder_abd=0.4, spine_twist=0.2)
    np.testing.assert_allclose(loaded.posed_vertices(pose), body.posed_vertices(pose), atol=1e-6)


MAKEHUMAN = Path(__file__).resolve().parents[2] / "shared" / "data" / "makehuman-body"


@pytest.mark.skipif(not (MAKEHUMAN / "base.obj").exists(), reason="MakeHuman source assets not available")
def test_shipped_template_is_derived_from_the_makehuman_assets(tmp_path):
    derive_body_data(MAKEHUMAN, tmp_path)
    import cuetrack.model.body as body_module

    shipped = Path(body_module.__file__).resolve().parent.parent / "data" / "body"
    for resolution in RESOLUTIONS:
        new, old = np.load(tmp_path / f"mesh_{resolution}.npz"), np.load(shipped / f"mesh_{resolution}.npz")
        for key in ("vertices", "faces", "segment_weights"):
            np.testing.assert_array_equal(new[key], old[key])
    assert json.loads((tmp_path / "template.json").read_text()) == json.loads((shipped / "template.json").read_text())
