"""Tests of mocap loading, retargeting and motion synthesis (cuetrack.synth.motion)."""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cuetrack.errors import FileFormatError, InputError
from cuetrack.model.body import (
    ELBOW_JOINTS,
    KNEE_JOINTS,
    SEGMENT_NAMES,
    body_info,
    build_body_model,
    lower_body_joints,
)
from cuetrack.synth.motion import (
    MOCAP_CLIPS,
    load_bvh,
    load_mocap,
    motion_sequence,
    resample_poses,
    retarget,
    waving_motion,
)

DATA = Path(__file__).resolve().parents[1] / "src" / "cuetrack" / "data" / "motion"
CMU_BVH = Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu-bvh" / "scaled_131_01.bvh"


@pytest.fixture(scope="module")
def body():
    return build_body_model(colors=False)


@pytest.fixture(scope="module")
def run_clip():
    return load_mocap("run")


@pytest.fixture(scope="module")
def run_frames():
    return np.array(json.loads((DATA / "humanoid3d_run.txt").read_text())["Frames"])


def angles_of(poses):
    return np.array([p.joint_angles for p in poses])


def transforms_of(poses):
    return np.array([p.object2world for p in poses])


def segment_direction(model, pose, segment):
    tree = model.tree
    transform = tree.segment_transforms(pose)[SEGMENT_NAMES.index(segment)]
    return transform[:3, :3] @ body_info(model).bone_directions[segment]


# -- loading ------------------------------------------------------------------------------
def test_shipped_clips_load_with_their_skeleton(run_clip, run_frames):
    counts = {"run": 25, "jog": 26, "walk": 39}
    for name in MOCAP_CLIPS:
        clip = run_clip if name == "run" else load_mocap(name)
        assert clip.num_frames == counts[name] and clip.cyclic
        assert clip.fps == pytest.approx(30.0, abs=0.01)
        assert len(clip.joint_names) == 15 and clip.parents[0] == -1
    np.testing.assert_allclose(run_clip.root_positions, run_frames[:, 1:4])
    # Forward kinematics keeps bone lengths (knee 0.4215 m below the hip, ankle 0.4099 m below it).
    positions = run_clip.global_positions()
    hip, knee, ankle = (run_clip.joint_index(n) for n in ("right_hip", "right_knee", "right_ankle"))
    np.testing.assert_allclose(np.linalg.norm(positions[:, knee] - positions[:, hip], axis=1), 0.421546, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(positions[:, ankle] - positions[:, knee], axis=1), 0.40987, atol=1e-9)
    # The revolute knee turns about local z by the file's angle.
    rotvec = Rotation.from_matrix(run_clip.rotations[:, knee]).as_rotvec()
    np.testing.assert_allclose(rotvec[:, 2], run_frames[:, 20], atol=1e-9)


def test_loading_bad_input_raises(tmp_path):
    with pytest.raises(InputError, match="expected one of"):
        load_mocap("moonwalk")
    bad = tmp_path / "bad.txt"
    bad.write_text("{not json")
    with pytest.raises(FileFormatError, match="invalid JSON"):
        load_mocap(bad)
    short = tmp_path / "short.txt"
    short.write_text(json.dumps({"Loop": "wrap", "Frames": [[0.03] * 10, [0.0] * 10]}))
    with pytest.raises(FileFormatError, match="44 numbers"):
        load_mocap(short)
    broken = tmp_path / "broken.bvh"
    broken.write_text("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n}\n")
    with pytest.raises(FileFormatError, match="MOTION"):
        load_bvh(broken)


# -- retargeting --------------------------------------------------------------------------
def test_retargeted_run_is_within_limits_and_moves_forward(body, run_clip):
    poses = retarget(run_clip, body)
    assert len(poses) == run_clip.num_frames
    angles = angles_of(poses)
    tree = body.tree
    assert np.all(angles >= tree.lower - 1e-12) and np.all(angles <= tree.upper + 1e-12)
    transforms = transforms_of(poses)
    np.testing.assert_allclose(transforms[0, :2, 3], 0.0, atol=1e-12)
    # The body faces -y in its model frame: it runs along its own facing direction.
    facing = transforms[:, :3, :3] @ np.array([0.0, -1.0, 0.0])
    step = np.diff(transforms[:, :3, 3], axis=0)
    assert np.all(np.einsum("ij,ij->i", step, facing[:-1]) > 0.05)
    info = body_info(body)
    leg_ratio = (
        np.linalg.norm(info.landmarks["l_knee"] - info.landmarks["l_hip"])
        + np.linalg.norm(info.landmarks["l_ankle"] - info.landmarks["l_knee"])
    ) / (0.421546 + 0.40987)
    distance = np.linalg.norm(transforms[-1, :3, 3] - transforms[0, :3, 3])
    assert distance == pytest.approx(2.84544 * leg_ratio, rel=0.01)


def test_retargeting_transfers_knee_and_elbow_flexion_exactly(body, run_clip, run_frames):
    info = body_info(body)
    angles = angles_of(retarget(run_clip, body, clip_to_limits=False))
    tree = body.tree
    # DeepMimic: knees flex with negative angles, elbows with positive ones; ours are relative
    # to the A-pose, whose knees and elbows are already flexed.
    columns = {"r_knee": 20, "l_knee": 34, "r_elbow": 29, "l_elbow": 43}
    for name, column in columns.items():
        mocap = -run_frames[:, column] if "knee" in name else run_frames[:, column]
        rest = info.knee_rest_flexion if "knee" in name else info.elbow_rest_flexion
        np.testing.assert_allclose(angles[:, tree.joint_index(name)], mocap - rest, atol=1e-6)


def test_retargeted_limbs_point_where_the_mocap_limbs_point(body, run_clip):
    from cuetrack.synth.motion import _mocap_to_model

    poses = retarget(run_clip, body, clip_to_limits=False)
    a = _mocap_to_model(run_clip)
    positions = run_clip.global_positions()
    pairs = {
        "l_thigh": ("left_hip", "left_knee"),
        "r_upper_arm": ("right_shoulder", "right_elbow"),
        "l_forearm": ("left_elbow", "left_wrist"),
        "r_shin": ("right_knee", "right_ankle"),
    }
    for segment, (start, end) in pairs.items():
        target = (positions[:, run_clip.joint_index(end)] - positions[:, run_clip.joint_index(start)]) @ a.T
        target /= np.linalg.norm(target, axis=1, keepdims=True)
        ours = np.array([segment_direction(body, p, segment) for p in poses])
        error = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", ours, target), -1, 1)))
        # The shin keeps the template's 2.8 degree knee offset (1-DOF knee, non-planar rest leg).
        assert error.max() < (3.5 if segment.endswith("shin") else 0.01), segment


def test_knees_flex_periodically_like_the_mocap(body, run_clip, run_frames):
    fps = 120.0
    poses = motion_sequence("run", body, fps=fps, num_frames=240, seed=None)
    angles = angles_of(poses)
    tree = body.tree
    info = body_info(body)
    period = round(run_clip.duration * fps)  # one stride (two steps): 0.8 s = 96 frames
    assert period == 96
    for knee, column in (("l_knee", 34), ("r_knee", 20)):
        series = angles[:, tree.joint_index(knee)]
        mocap = -run_frames[:, column] - info.knee_rest_flexion
        assert series.max() == pytest.approx(mocap.max(), abs=0.08)
        assert series.min() == pytest.approx(max(mocap.min(), tree.lower[tree.joint_index(knee)]), abs=0.05)
        np.testing.assert_allclose(series[period:], series[:-period], atol=0.02)
        # The autocorrelation of the knee angle peaks at one stride.
        centred = series - series.mean()
        lags = np.arange(48, 144)
        correlation = [centred[:-lag] @ centred[lag:] / (len(centred) - lag) for lag in lags]
        assert abs(lags[int(np.argmax(correlation))] - period) <= 1
    # Left and right alternate: half a stride apart (the source's mirrored half cycles differ
    # only next to its loop seam, by up to 0.16 rad).
    left, right = (angles[:, tree.joint_index(k)] for k in KNEE_JOINTS)
    difference = np.abs(left[period // 2 : period // 2 + period] - right[:period])
    assert np.median(difference) < 0.01 and difference.max() < 0.2


def test_motion_at_120_fps_is_smooth_including_cycle_seams(body):
    for name in ("run", "walk"):
        poses = motion_sequence(name, body, fps=120.0, num_frames=300, seed=7)
        angles = angles_of(poses)
        transforms = transforms_of(poses)
        # Knee flexion velocity in running peaks near 15 rad/s: 0.125 rad per frame at 120 fps.
        assert np.abs(np.diff(angles, axis=0)).max() < 0.2
        steps = np.linalg.norm(np.diff(transforms[:, :3, 3], axis=0), axis=1)
        assert steps.max() < 0.045  # about 4 m/s at most
        relative = np.einsum("tji,tjk->tik", transforms[:-1, :3, :3], transforms[1:, :3, :3])
        assert Rotation.from_matrix(relative).magnitude().max() < 0.08
        # Second differences stay small too: no kinks at the loop seams (the largest, 0.07 rad,
        # is the knee reaching full extension, where the angle is clipped to its limit).
        assert np.abs(np.diff(angles, 2, axis=0)).max() < 0.1


def test_motion_sequence_puts_feet_on_the_ground_and_starts_at_the_origin(body):
    poses = motion_sequence("jog", body, fps=30.0, num_frames=60, seed=1)
    soles = np.array([body.posed_vertices(p)[:, 2].min() for p in poses])
    assert -0.02 < soles.min() < 0.02 and soles.max() < 0.3
    np.testing.assert_allclose(poses[0].object2world[:2, 3], 0.0, atol=1e-12)
    turned = motion_sequence("jog", body, fps=30.0, num_frames=60, seed=1, heading=np.pi / 2)
    travel = turned[-1].object2world[:3, 3] - turned[0].object2world[:3, 3]
    assert travel[0] > 2.0 and abs(travel[1]) < 0.3  # heading +90 degrees: along +x


def test_seed_chooses_the_start_phase(body):
    a = angles_of(motion_sequence("run", body, fps=60.0, num_frames=5, seed=1))
    b = angles_of(motion_sequence("run", body, fps=60.0, num_frames=5, seed=1))
    c = angles_of(motion_sequence("run", body, fps=60.0, num_frames=5, seed=2))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.05
    with pytest.raises(InputError, match="fps"):
        motion_sequence("run", body, fps=0.0, num_frames=5)
    with pytest.raises(InputError, match="num_frames"):
        motion_sequence("run", body, fps=30.0, num_frames=0)


# -- BVH ----------------------------------------------------------------------------------
def _joint(name, offset, children, indent=1):
    pad = "  " * indent
    body = f"{pad}JOINT {name}\n{pad}{{\n{pad}  OFFSET {offset[0]} {offset[1]} {offset[2]}\n"
    body += f"{pad}  CHANNELS 3 Zrotation Yrotation Xrotation\n"
    if children:
        body += "".join(_joint(c, o, g, indent + 1) for c, o, g in children)
    else:
        body += f"{pad}  End Site\n{pad}  {{\n{pad}    OFFSET 0 0 0.05\n{pad}  }}\n"
    return body + f"{pad}}}\n"


def _t_pose_bvh(path, frames):
    """A CMU-named T-pose skeleton (y up, facing +z, left +x), metres."""

    def leg(side, sign):
        return (
            f"{side}UpLeg",
            (sign * 0.1, -0.05, 0),
            [
                (
                    f"{side}Leg",
                    (0, -0.42, 0),
                    [(f"{side}Foot", (0, -0.41, 0), [(f"{side}ToeBase", (0, -0.05, 0.12), [])])],
                )
            ],
        )

    def arm(side, sign):
        return (
            f"{side}Shoulder",
            (sign * 0.05, 0.2, 0),
            [
                (
                    f"{side}Arm",
                    (sign * 0.12, 0, 0),
                    [(f"{side}ForeArm", (sign * 0.28, 0, 0), [(f"{side}Hand", (sign * 0.25, 0, 0), [])])],
                )
            ],
        )

    spine = (
        "Spine",
        (0, 0.1, 0),
        [
            (
                "Spine1",
                (0, 0.15, 0),
                [("Neck", (0, 0.25, 0), [("Head", (0, 0.1, 0), [])]), arm("Left", 1), arm("Right", -1)],
            )
        ],
    )
    text = "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n"
    text += "".join(_joint(n, o, c) for n, o, c in (leg("Left", 1), leg("Right", -1), spine)) + "}\n"
    text += f"MOTION\nFrames: {len(frames)}\nFrame Time: 0.0333333\n"
    text += "".join(" ".join(f"{v:.6f}" for v in row) + "\n" for row in frames)
    path.write_text(text)


BVH_JOINTS = [
    "Hips",
    "LeftUpLeg",
    "LeftLeg",
    "LeftFoot",
    "LeftToeBase",
    "RightUpLeg",
    "RightLeg",
    "RightFoot",
    "RightToeBase",
    "Spine",
    "Spine1",
    "Neck",
    "Head",
    "LeftShoulder",
    "LeftArm",
    "LeftForeArm",
    "LeftHand",
    "RightShoulder",
    "RightArm",
    "RightForeArm",
    "RightHand",
]


def test_bvh_is_parsed_and_retargeted(body, tmp_path):
    num = 4
    frames = np.zeros((num, 3 + 3 * len(BVH_JOINTS)))
    frames[:, 1] = 0.93
    frames[:, 2] = 0.1 * np.arange(num)  # walks forward along +z
    column = {name: 3 + 3 * i for i, name in enumerate(BVH_JOINTS)}  # Z Y X per joint
    frames[:, column["LeftLeg"] + 2] = [0, 20, 40, 60]  # knee flexion about +x, degrees
    frames[:, column["LeftArm"]] = -70.0  # left arm down from the T-pose
    path = tmp_path / "tpose.bvh"
    _t_pose_bvh(path, frames)
    clip = load_bvh(path)
    assert clip.fps == pytest.approx(30.0, abs=1e-3) and clip.num_frames == num and not clip.cyclic
    assert clip.segment_joints["l_upper_arm"] == ("LeftArm", "LeftForeArm")
    positions = clip.global_positions()
    knee, ankle = clip.joint_index("LeftLeg"), clip.joint_index("LeftFoot")
    flexion = np.radians(frames[:, column["LeftLeg"] + 2])
    expected = positions[:, knee] + 0.41 * np.stack([np.zeros(num), -np.cos(flexion), -np.sin(flexion)], axis=1)
    np.testing.assert_allclose(positions[:, ankle], expected, atol=1e-9)
    poses = retarget(clip, body, clip_to_limits=False)
    info = body_info(body)
    knee_angles = angles_of(poses)[:, body.tree.joint_index("l_knee")]
    np.testing.assert_allclose(knee_angles, np.radians([0, 20, 40, 60]) - info.knee_rest_flexion, atol=0.03)
    # The left upper arm hangs 20 degrees from vertical, out to the left (+x).
    arm = segment_direction(body, poses[0], "l_upper_arm")
    np.testing.assert_allclose(arm, [np.sin(np.radians(20)), 0.0, -np.cos(np.radians(20))], atol=1e-6)
    # Forward (+z in the file) becomes the body's facing direction, world -y.
    travel = poses[-1].object2world[:3, 3] - poses[0].object2world[:3, 3]
    assert travel[1] < -0.25 and abs(travel[0]) < 1e-6
    # Resampling a non-cyclic clip at its own rate reproduces it; beyond its end is an error.
    again = resample_poses(poses, clip.fps, np.arange(num) / clip.fps)
    np.testing.assert_allclose(angles_of(again), angles_of(poses), atol=1e-12)
    np.testing.assert_allclose(transforms_of(again), transforms_of(poses), atol=1e-12)
    with pytest.raises(InputError, match="non-cyclic"):
        motion_sequence(clip, body, fps=30.0, num_frames=10)


@pytest.mark.skipif(not CMU_BVH.exists(), reason="CMU BVH sample not available")
def test_real_cmu_walk_retargets_within_limits(body):
    clip = load_mocap(CMU_BVH)
    assert clip.num_frames == 995 and clip.fps == pytest.approx(120.0, abs=0.01)
    poses = motion_sequence(clip, body, fps=120.0, num_frames=240, seed=None)
    angles = angles_of(poses)
    assert np.all(angles >= body.tree.lower - 1e-12) and np.all(angles <= body.tree.upper + 1e-12)
    assert np.abs(np.diff(angles, axis=0)).max() < 0.3


# -- waving -------------------------------------------------------------------------------
def test_waving_moves_the_arms_only_and_stays_within_limits(body):
    poses = waving_motion(body, fps=30.0, num_frames=90, seed=3)
    angles = angles_of(poses)
    tree = body.tree
    assert angles.shape == (90, tree.num_joints)
    assert np.all(angles >= tree.lower - 1e-12) and np.all(angles <= tree.upper + 1e-12)
    legs = [tree.joint_index(n) for n in lower_body_joints()]
    np.testing.assert_array_equal(angles[:, legs], 0.0)
    for side in "lr":
        abd = angles[:, tree.joint_index(f"{side}_shoulder_abd")]
        assert np.ptp(abd) > 1.2  # arms go well up and down
    assert np.ptp(angles[:, [tree.joint_index(e) for e in ELBOW_JOINTS]], axis=0).min() > 0.8
    transforms = transforms_of(poses)
    np.testing.assert_array_equal(transforms, np.broadcast_to(transforms[0], transforms.shape))
    assert body.posed_vertices(poses[0])[:, 2].min() == pytest.approx(0.0, abs=1e-9)
    assert np.abs(np.diff(angles, axis=0)).max() < 0.25
    other = angles_of(waving_motion(body, fps=30.0, num_frames=90, seed=4))
    assert np.abs(other - angles).max() > 0.1
    np.testing.assert_array_equal(angles_of(waving_motion(body, fps=30.0, num_frames=90, seed=3)), angles)
