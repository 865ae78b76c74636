"""Evaluation: pose errors, failure frame, RBOT success, run evaluation and reports."""

import json

import numpy as np
import pytest

from cuetrack.camera import Camera, look_at, save_cameras
from cuetrack.errors import FileFormatError, InputError
from cuetrack.eval import (
    auc_percent,
    evaluate,
    evaluate_run,
    failure_frame,
    pose_errors,
    rbot_success,
    refinement_start_poses,
    write_report,
)
from cuetrack.geometry.chain import Joint, KinematicTree, Pose
from cuetrack.geometry.twist import exp_rotation
from cuetrack.io.sequence import (
    PoseWriter,
    frame_name,
    pose_record,
    read_poses_jsonl,
    write_image,
    write_sequence_json,
)
from cuetrack.model.mesh import Model, save_model
from cuetrack.synth.objects import box_mesh

SIZE = (0.1, 0.06, 0.08)


@pytest.fixture
def box():
    vertices, faces, _ = box_mesh(SIZE, 2)
    return Model(vertices, faces, name="box")


@pytest.fixture
def camera():
    k = np.array([[200.0, 0, 79.5], [0, 200.0, 59.5], [0, 0, 1]])
    return Camera("cam0", 160, 120, k, np.zeros(0), look_at((0.0, -0.5, 0.1), (0, 0, 0)))


def _trajectory(n, rng):
    out = {}
    for i in range(n):
        t = np.eye(4)
        t[:3, :3] = exp_rotation(rng.normal(0, 0.3, 3))
        t[:3, 3] = rng.normal(0, 0.02, 3)
        out[i] = Pose(t)
    return out


def _perturb(pose: Pose, degrees: float, shift_m, axis=(0, 0, 1)) -> Pose:
    t = pose.object2world.copy()
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    t[:3, :3] = exp_rotation(axis * np.radians(degrees)) @ t[:3, :3]
    t[:3, 3] = t[:3, 3] + np.asarray(shift_m, float)
    return Pose(t, pose.joint_angles)


def test_zero_error_on_ground_truth(box, camera, rng):
    gt = _trajectory(5, rng)
    errors = pose_errors(gt, gt, box, [camera])
    np.testing.assert_allclose(errors.rotation_deg, 0, atol=1e-5)
    np.testing.assert_allclose(errors.translation_mm, 0, atol=1e-9)
    np.testing.assert_allclose(errors.vertex_mm, 0, atol=1e-9)
    np.testing.assert_allclose(errors.iou, 1.0)
    assert failure_frame(errors) == (None, None)
    assert rbot_success(errors).all()


def test_known_perturbation(box, camera, rng):
    gt = _trajectory(4, rng)
    est = {f: _perturb(p, 3.0, (0.007, 0, 0)) for f, p in gt.items()}
    errors = pose_errors(est, gt, box, [camera])
    np.testing.assert_allclose(errors.rotation_deg, 3.0, atol=1e-9)
    np.testing.assert_allclose(errors.translation_mm, 7.0, atol=1e-9)
    assert np.all(errors.iou < 0.98) and np.all(errors.iou > 0.5)
    # A pure shift moves every vertex by the same distance.
    shifted = {f: _perturb(p, 0.0, (0, 0.004, -0.003)) for f, p in gt.items()}
    errors = pose_errors(shifted, gt, box, None)
    np.testing.assert_allclose(errors.vertex_mm, 5.0, atol=1e-9)
    assert errors.iou is None
    # A rotation about the origin: mean vertex distance = mean of 2 r sin(angle / 2).
    rotated = {f: _perturb(p, 3.0, -p.object2world[:3, :3] @ np.zeros(3)) for f, p in gt.items()}
    errors = pose_errors(rotated, gt, box)
    for f, p in gt.items():
        world = box.posed_vertices(p) - p.object2world[:3, 3]
        axis_distance = np.linalg.norm(
            world[:, :2], axis=1
        )  # rotation about world z through the origin
        expected = 1e3 * np.mean(2 * axis_distance * np.sin(np.radians(1.5)))
        assert errors.vertex_mm[f] == pytest.approx(expected, rel=1e-9)


def test_add_s_ignores_symmetries_and_auc_counts_failures(rng):
    import trimesh

    # a cylinder turned about its axis by half its facet angle plus whole facets: the vertices
    # land between vertices (ADD large), the surface stays (ADD-S of about the vertex spacing);
    # turned by whole facets, ADD-S is zero
    cylinder = trimesh.creation.cylinder(radius=0.05, height=0.2, sections=64)
    model = Model(cylinder.vertices, cylinder.faces)
    gt = {0: Pose(np.eye(4)), 1: Pose(np.eye(4))}
    step = 2 * np.pi / 64
    turned = {f: _perturb(p, np.degrees(10 * step + (0.5 * step if f else 0)), (0, 0, 0)) for f, p in gt.items()}
    errors = pose_errors(turned, gt, model)
    assert np.all(errors.vertex_mm > 40)  # about 2 r sin(half the angle) at r = 5 cm
    np.testing.assert_allclose(errors.closest_mm[0], 0.0, atol=1e-9)
    spacing = 2 * 50 * np.sin(step / 2)  # mm between neighbouring rim vertices
    assert 0.3 * spacing < errors.closest_mm[1] <= 0.51 * spacing
    # identical poses -> both zero; ADD-S <= ADD always
    same = pose_errors(gt, gt, model)
    np.testing.assert_allclose(same.closest_mm, 0, atol=1e-9)
    moved = {f: _perturb(p, 4.0, (0.01, 0, 0.002), axis=(1, 0, 0)) for f, p in gt.items()}
    errors = pose_errors(moved, gt, model)
    assert np.all(errors.closest_mm <= errors.vertex_mm + 1e-9)
    # AUC over 0-10 cm: mean of 1 - min(e, 100) / 100, a missing estimate a failure
    assert auc_percent([0.0, 50.0, 200.0, np.nan]) == pytest.approx(37.5)
    assert np.isnan(auc_percent([]))
    summary = evaluate(moved, gt, model).summary
    assert summary["accuracy"]["add_auc_percent"] == pytest.approx(auc_percent(errors.vertex_mm[1:]))
    assert summary["accuracy"]["add_01d_percent"] == (100.0 if errors.vertex_mm[1] < 0.1 * errors.diameter_mm else 0.0)


def test_failure_frame_of_diverging_run(box, camera, rng):
    gt = _trajectory(12, rng)
    # Diverging from frame 7 on by 3 deg per frame: 3, 6, 9, 12 deg -> fails at frame 10 (> 10 deg);
    # the vertex error stays below 10 % of the diameter (about 9 mm of 141 mm at 12 deg).
    est = {f: _perturb(p, 0.0 if f < 7 else 3.0 * (f - 6), (0, 0, 0)) for f, p in gt.items()}
    errors = pose_errors(est, gt, box)
    assert errors.vertex_mm.max() < 0.1 * errors.diameter_mm
    frame, reason = failure_frame(errors)
    assert frame == 10 and reason.startswith("rotation error 12.0 deg")
    # A jump at a known frame.
    est = {f: _perturb(p, 0.0 if f < 5 else 25.0, (0, 0, 0)) for f, p in gt.items()}
    frame, reason = failure_frame(pose_errors(est, gt, box))
    assert frame == 5 and "rotation error 25.0 deg" in reason
    # A 3 cm shift (> 10 % of the 141 mm diameter) from frame 3 on.
    est = {f: _perturb(p, 0.0, (0.03 if f >= 3 else 0.0, 0, 0)) for f, p in gt.items()}
    frame, reason = failure_frame(pose_errors(est, gt, box, [camera]))
    assert frame == 3 and "vertex error" in reason
    # The silhouette criterion, with a stricter threshold: a 7 mm shift keeps rotation and vertex
    # errors below their limits but lowers the IoU below 0.95.
    est = {f: _perturb(p, 0.0, (0.007 if f >= 2 else 0.0, 0, 0)) for f, p in gt.items()}
    errors = pose_errors(est, gt, box, [camera])
    assert failure_frame(errors) == (None, None)
    frame, reason = failure_frame(errors, iou=0.95)
    assert frame == 2 and reason.startswith("silhouette IoU")
    # Missing frames fail.
    est = {f: p for f, p in gt.items() if f != 4}
    assert failure_frame(pose_errors(est, gt, box)) == (4, "no estimate")


def test_rbot_success_rate(box, rng):
    gt = _trajectory(11, rng)
    # Frames 1..10 evaluated: 6 good, 2 rotated 6 deg, 2 shifted 6 cm.
    est = {}
    for f, p in gt.items():
        if f in (3, 4):
            est[f] = _perturb(p, 6.0, (0, 0, 0))
        elif f in (7, 8):
            est[f] = _perturb(p, 0.0, (0.06, 0, 0))
        else:
            est[f] = _perturb(p, 4.0, (0.03, 0.0, 0.0))
    evaluation = evaluate(est, gt, box)
    assert evaluation.success_rate == pytest.approx(0.6)


def test_joint_angle_errors(rng):
    vertices, faces, _ = box_mesh((0.1, 0.1, 0.1), 1)
    tree = KinematicTree(
        [
            Joint("hinge", -1, np.array([0, 0, 1.0]), np.zeros(3)),
            Joint("wrist", 0, np.array([1.0, 0, 0]), np.zeros(3)),
        ]
    )
    labels = np.r_[np.zeros(8, int), np.ones(8, int), 2 * np.ones(8, int)]
    model = Model(vertices, faces, tree, labels)
    gt = {i: Pose(np.eye(4), [0.1 * i, -0.2]) for i in range(3)}
    est = {
        i: Pose(np.eye(4), [0.1 * i + np.radians(5), -0.2 + 2 * np.pi - np.radians(1)])
        for i in range(3)
    }
    errors = pose_errors(est, gt, model)
    np.testing.assert_allclose(errors.joint_deg[:, 0], 5.0, atol=1e-9)
    np.testing.assert_allclose(errors.joint_deg[:, 1], 1.0, atol=1e-9)  # wrapped
    np.testing.assert_allclose(errors.rotation_deg, 0.0, atol=1e-6)
    assert errors.vertex_mm.min() > 0
    evaluation = evaluate(est, gt, model)
    assert evaluation.summary["joints_deg"]["hinge"]["mean"] == pytest.approx(5.0)


def _write_sequence(folder, box, camera, gt):
    folder.mkdir(parents=True)
    save_model(folder / "model", box)
    save_cameras(folder / "cameras.json", [camera])
    with PoseWriter(folder / "gt" / "poses.jsonl") as writer:
        for frame, pose in gt.items():
            writer.write(frame, pose)
            write_image(
                folder / "images" / camera.name / frame_name(frame),
                np.zeros((120, 160, 3), np.uint8),
            )
    write_sequence_json(
        folder / "sequence.json",
        name="boxseq",
        num_frames=len(gt),
        fps=30,
        cameras=[camera],
        initial_pose=pose_record(0, gt[0]),
    )


def test_evaluate_run_and_report(tmp_path, box, camera, rng):
    gt = _trajectory(10, rng)
    _write_sequence(tmp_path / "seq", box, camera, gt)
    run = tmp_path / "run"
    with PoseWriter(run / "poses.jsonl") as writer:
        for frame, pose in gt.items():
            if frame > 8:
                break  # the run stopped early: frame 9 missing
            writer.write(frame, _perturb(pose, 0.0 if frame < 6 else 15.0, (0, 0, 0)))
    (run / "diagnostics.jsonl").write_text(
        "\n".join(
            json.dumps(
                {
                    "frame": f,
                    "status": "lost" if f in (2, 6, 7) else "ok",
                    "timings_ms": {"flow": 500.0},
                    "ms_per_frame": 1500.0,
                }
            )
            for f in range(9)
        )
        + "\n"
    )
    evaluation = evaluate_run(run, tmp_path / "seq")
    assert evaluation.failure_frame == 6
    assert evaluation.errors.missing.tolist() == [False] * 9 + [True]
    assert evaluation.diagnostics["lost_frames"] == 3
    # frames 6-8 are over the failure limits, 1-5 within them (0 is the start, 9 missing)
    assert evaluation.summary["lost_detector"] == {
        "frames_over_limits": 3,
        "flagged_over_limits": 2,
        "frames_within_limits": 5,
        "flagged_within_limits": 1,
    }
    assert evaluation.diagnostics["mean_timings_ms"] == {"flow": 500.0, "per_frame": 1500.0}
    paths = write_report(evaluation, run)
    text = paths["markdown"].read_text()
    assert "failed at frame: **6**" in text and "rotation error 15.0 deg" in text
    assert "flagged 2 of 3 frames over them and 1 of 5 frames within them" in text
    assert paths["plot"].stat().st_size > 1000
    lines = paths["csv"].read_text().splitlines()
    assert (
        lines[0].startswith("frame,rotation_deg,translation_mm,vertex_mm,iou_cam0")
        and len(lines) == 11
    )
    assert '"failure_frame": 6' in paths["json"].read_text()
    with pytest.raises(InputError, match="poses.jsonl"):
        evaluate_run(tmp_path / "nothing", tmp_path / "seq")
    with pytest.raises(InputError, match="a missing folder"):
        evaluate_run(run, tmp_path / "no-such-sequence")
    with PoseWriter(run / "poses.jsonl") as writer:
        writer.write(12, gt[0])  # frames the sequence has no ground truth for
        writer.write(13, gt[1])
    with pytest.raises(InputError, match=r"frames 12-13 \(a run of another sequence\?\)"):
        evaluate_run(run, tmp_path / "seq")


def test_where_the_results_come_from(tmp_path, box, camera, rng):
    """The poses the refinement started from (``refinement_start`` in the diagnostics) sort
    the frames into kept, rescued, lost by the refinement and not rescued."""
    gt = _trajectory(9, rng)
    _write_sequence(tmp_path / "seq", box, camera, gt)
    run = tmp_path / "run"
    # frame: (start rotation deg, start shift m, final rotation deg); frame 8 has no start
    plan = {1: (1, 0, 1), 2: (1, 0, 2), 3: (2, 0, 1), 4: (8, 0, 1), 5: (1, 0, 8),
            6: (8, 0, 7), 7: (0, 0.06, 6), 8: (None, 0, 1)}
    records = [{"frame": 0, "status": "initial"}]
    with PoseWriter(run / "poses.jsonl") as writer:
        writer.write(0, gt[0])
        for frame, (start, shift, final) in plan.items():
            writer.write(frame, _perturb(gt[frame], final, (0, 0, 0)))
            record = {"frame": frame, "status": "ok"}
            if start is not None:
                line = pose_record(frame, _perturb(gt[frame], start, (shift, 0, 0))).to_json()
                record["refinement_start"] = {"T_world_object": line["T_world_object"]}
            records.append(record)
    (run / "diagnostics.jsonl").write_text("\n".join(json.dumps(r) for r in records) + "\n")
    starts = refinement_start_poses(run / "diagnostics.jsonl")
    assert sorted(starts) == [1, 2, 3, 4, 5, 6, 7]
    evaluation = evaluate_run(run, tmp_path / "seq")
    start = evaluation.summary["refinement_start"]
    assert {k: start[k] for k in ("frames", "kept", "rescued", "lost_by_refinement", "not_rescued")} == {
        "frames": 7, "kept": 3, "rescued": 1, "lost_by_refinement": 1, "not_rescued": 2,
    }
    assert start["rotation_deg"]["median"] == pytest.approx(1.0, abs=1e-6)
    assert start["translation_mm"]["max"] == pytest.approx(60.0, abs=1e-6)
    errors = evaluation.errors
    assert errors.start_rotation_deg[4] == pytest.approx(8.0, abs=1e-6)
    assert np.isnan(errors.start_rotation_deg[[0, 8]]).all()
    paths = write_report(evaluation, run)
    text = paths["markdown"].read_text()
    assert "| start within the limits | 3 kept | 1 lost by the refinement |" in text
    assert "| start outside | 1 rescued by the refinement | 2 not rescued |" in text
    header, *rows = paths["csv"].read_text().splitlines()
    assert header.startswith("frame,rotation_deg,translation_mm,vertex_mm,start_rotation_deg,start_translation_mm")
    assert rows[4].split(",")[4] == "8"
    # without any recorded start the report has no such table
    plain = evaluate(read_poses_jsonl(run / "poses.jsonl"), gt, box)
    assert "refinement_start" not in plain.summary and plain.errors.start_rotation_deg is None
    records[3]["refinement_start"] = {"T_world_object": [[1, 0], [0, 1]]}
    (run / "diagnostics.jsonl").write_text("\n".join(json.dumps(r) for r in records) + "\n")
    with pytest.raises(FileFormatError, match="4x4 T_world_object in refinement_start of frame 3"):
        refinement_start_poses(run / "diagnostics.jsonl")
