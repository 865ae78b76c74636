"""End-to-end tracking on small rendered sequences, the CLI, and bad input (issue: combined tracker)."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from cuetrack.cli import main
from cuetrack.correspondences import Correspondences
from cuetrack.errors import ConfigError, InputError
from cuetrack.eval import evaluate_run
from cuetrack.geometry.chain import Pose
from cuetrack.io.sequence import open_sequence
from cuetrack.model.mesh import Model
from cuetrack.synth import write_preset
from cuetrack.tracking.config import TrackerConfig
from cuetrack.tracking.config_io import dump_config
from cuetrack.tracking.run import build_config, track_sequence
from cuetrack.tracking.tracker import Tracker, pose_error, to_grey

#: Tests that read the tracker's per-camera internals or measured its behaviour in the given
#: cameras' pixels keep them as given (the 320x240 fixtures' objects are small enough to be
#: upsampled by default, ``small_object_size_px``).
AS_GIVEN = {"small_object_size_px": 0.0}


@pytest.fixture(scope="module")
def teabox(tmp_path_factory):
    """teabox-fast at 320x240: 7 frames, ~14 px mean motion per frame (large for region cues)."""
    path = tmp_path_factory.mktemp("seq") / "teabox"
    write_preset("teabox-fast", path, seed=0, frames=7, size=(320, 240), progress=False)
    return path


def _tracked_rows(run_dir):
    rows = [json.loads(line) for line in (Path(run_dir) / "diagnostics.jsonl").read_text().splitlines()]
    return [r for r in rows if "rotation_error_deg" in r]


def _errors(run_dir):
    rows = _tracked_rows(run_dir)
    return np.array([r["rotation_error_deg"] for r in rows]), np.array([r["translation_error_mm"] for r in rows])


def _statuses(run_dir):
    return np.array([r["status"] for r in _tracked_rows(run_dir)])


def test_all_cues_track_large_motion_region_alone_does_not(teabox, tmp_path):
    sequence = open_sequence(teabox)
    all_cues = track_sequence(sequence, tmp_path / "all", TrackerConfig(), overlays=False, progress=False)
    rot, trans = _errors(tmp_path / "all")
    assert all_cues.num_frames == 7 and len(rot) == 6
    # Tolerances at 320x240 for a 0.21 m box ~1.2 m away: measured 1.4 deg / 1.7 mm mean.
    assert rot.max() < 4.0 and trans.max() < 6.0
    track_sequence(sequence, tmp_path / "region", TrackerConfig().with_cues("region"), overlays=False, progress=False)
    _, trans_region = _errors(tmp_path / "region")
    # Region cues alone cannot follow ~14 px per frame (paper Fig. 5): measured > 80 mm at frame 1.
    assert trans_region.max() > 30.0
    # The lost-track detector stays quiet on the tracked run and fires on the lost one.
    assert not (_statuses(tmp_path / "all") == "lost").any()
    lost_frames = trans_region > 21.0  # 10 % of the box's diameter
    assert (_statuses(tmp_path / "region")[lost_frames] == "lost").any()
    # Each frame records the pose its refinement started from. Region alone: the last pose moved
    # on by the last frame's motion (``region_only_motion_model``), the last pose itself where
    # that motion is unknown (the first frame, after a lost one); the evaluation sorts the frames
    # by it (all cues: every final pose is within the limits)
    # (with ``region_only_motion_smoothing`` below 1, the velocity an average of the motions)
    from cuetrack.geometry.twist import exp_twist, log_transform

    def check_starts(run, weight):
        rows = _tracked_rows(run)
        poses = [np.array(json.loads(line)["T_world_object"]) for line in (run / "poses.jsonl").read_text().splitlines()]
        statuses = ["initial"] + [row["status"] for row in rows]
        velocity, averaged = None, 0
        for k, row in enumerate(rows, start=1):
            expected = poses[k - 1] if velocity is None else poses[k - 1] @ velocity
            np.testing.assert_allclose(row["refinement_start"]["T_world_object"], expected, atol=1e-6)
            motion = np.linalg.solve(poses[k - 1], poses[k])
            if statuses[k] == "lost":
                velocity = None
            elif velocity is None:
                velocity = motion
            else:
                velocity = exp_twist(weight * log_transform(motion) + (1 - weight) * log_transform(velocity))
                averaged += 1
        return averaged

    check_starts(tmp_path / "region", TrackerConfig().region_only_motion_smoothing)
    smoothed = dataclasses.replace(TrackerConfig().with_cues("region"), region_only_motion_smoothing=0.5)
    track_sequence(sequence, tmp_path / "region_smoothed", smoothed, overlays=False, progress=False)
    assert check_starts(tmp_path / "region_smoothed", 0.5) > 0
    track_sequence(
        sequence, tmp_path / "region_paper", dataclasses.replace(TrackerConfig().with_cues("region"),
                                                                 region_only_motion_model=0.0),
        overlays=False, progress=False,
    )
    # as in the paper: the last pose
    for row, last in zip(_tracked_rows(tmp_path / "region_paper"),
                         [json.loads(line) for line in (tmp_path / "region_paper" / "poses.jsonl").read_text().splitlines()]):
        np.testing.assert_allclose(row["refinement_start"]["T_world_object"], last["T_world_object"])
    start = evaluate_run(tmp_path / "all", teabox, compute_iou=False).summary["refinement_start"]
    assert start["frames"] == 6 and start["kept"] + start["rescued"] == 6


def test_translation_search_extends_flow_reach_without_sift(teabox, tmp_path):
    # flow alone, no SIFT pose to seed it: the template-matched translation does, so the
    # ~14-26 px motions of this sequence are followed; without it the flow loses the box
    sequence = open_sequence(teabox)
    config = dataclasses.replace(TrackerConfig().with_cues("flow"), **AS_GIVEN)
    track_sequence(sequence, tmp_path / "search", config, overlays=False, progress=False)
    rot, trans = _errors(tmp_path / "search")
    # measured 3.7 deg / 2.6 mm at most
    assert rot.max() < 6.0 and trans.max() < 8.0
    off = dataclasses.replace(config, flow_translation_search=0.0, flow_second_pass="never")
    track_sequence(sequence, tmp_path / "off", off, overlays=False, progress=False)
    _, trans_off = _errors(tmp_path / "off")
    assert trans_off.max() > 30.0  # measured > 60 mm from frame 1
    # the second flow pass, started from the first flow's prediction, reaches the rest of the
    # motion too (measured 0.44 mm at most)
    second = dataclasses.replace(off, flow_second_pass="unseeded")
    track_sequence(sequence, tmp_path / "second", second, overlays=False, progress=False)
    assert _errors(tmp_path / "second")[1].max() < 8.0


def test_second_flow_pass_smoothed_about_the_prediction_reduces_the_rotation_lag(teabox):
    # flow alone: the first flow starts from a translation (no SIFT pose), its smoothness
    # shrinks the rotation, and the track drifts; a second flow started from and smoothed
    # about the prediction's model flow drifts less (Notes, "The flow's rotation lag"), and
    # so does a smaller smoothness weight on clean frames (``FlowConfig.clean_smoothness_weight``)
    sequence = open_sequence(teabox)
    gt = sequence.gt_poses
    base = dataclasses.replace(TrackerConfig().with_cues("flow"), **AS_GIVEN)
    assert base.flow.clean_smoothness_weight < base.flow.smoothness_weight

    def rotation_errors(second_pass, clean_weight):
        flow = dataclasses.replace(base.flow, clean_smoothness_weight=clean_weight)
        config = dataclasses.replace(base, flow_second_pass=second_pass, flow=flow)
        tracker = Tracker(sequence.model, list(sequence.cameras), config)
        tracker.start(sequence.images(0), gt[0])
        errors, passes = [], []
        for frame in range(1, sequence.num_frames):
            result = tracker.step(sequence.images(frame))
            errors.append(pose_error(result.pose, gt[frame])[0])
            passes.append(result.diagnostics.get("flow_second_pass"))
        return np.array(errors), passes

    never, passes = rotation_errors("never", None)
    assert set(passes) == {None}
    second, passes = rotation_errors("unseeded", None)
    # the silhouette check keeps the second pass in some frames (measured 5 of 6)
    assert "kept" in passes and set(passes) <= {"kept", "rejected"}
    # measured at alpha = 200: 0.87 mean / 1.24 max deg without, 0.30 / 0.37 with the second pass
    assert never.max() > 1.0 and second.max() < 0.6 and second.mean() < 0.45
    # at the clean weight (alpha = 100 on these noise-free frames): 0.59 / 0.78 without
    clean, _ = rotation_errors("never", base.flow.clean_smoothness_weight)
    assert clean.max() < 0.8 * never.max() and clean.mean() < 0.8 * never.mean()


def test_run_folder_overlays_resume_and_report(teabox, tmp_path):
    run = tmp_path / "run"
    assert main(["track", str(teabox), "--out", str(run), "--quiet", "--frames", "0:3", "--cues", "flow,sift"]) == 0
    poses = (run / "poses.jsonl").read_text().splitlines()
    assert [json.loads(p)["frame"] for p in poses] == [0, 1, 2]
    assert sorted(p.name for p in (run / "overlays" / "cam0").iterdir()) == ["000000.png", "000001.png", "000002.png"]
    assert (run / "report.md").exists() and (run / "config.yaml").exists()
    # A torn last line (crash mid-write) is dropped and tracking resumes after the last full frame.
    with (run / "poses.jsonl").open("a") as handle:
        handle.write('{"frame": 3, "T_wor')
    assert main(["track", str(teabox), "--out", str(run), "--quiet", "--frames", "0:5", "--resume",
                 "--cues", "flow,sift", "--no-overlays"]) == 0
    frames = [json.loads(p)["frame"] for p in (run / "poses.jsonl").read_text().splitlines()]
    assert frames == [0, 1, 2, 3, 4]
    # A gap or a malformed line is an error naming the file, not a guess.
    lines = (run / "poses.jsonl").read_text().splitlines()
    (run / "poses.jsonl").write_text("\n".join(lines[:2] + lines[3:4]) + "\n")
    assert main(["track", str(teabox), "--out", str(run), "--quiet", "--frames", "0:6", "--resume",
                 "--cues", "flow,sift", "--no-overlays"]) == 2
    (run / "poses.jsonl").write_text("\n".join(lines[:2] + ["7", lines[3]]) + "\n")
    assert main(["track", str(teabox), "--out", str(run), "--quiet", "--frames", "0:6", "--resume",
                 "--cues", "flow,sift", "--no-overlays"]) == 2


def test_streaming_api_and_bad_input(teabox):
    sequence = open_sequence(teabox)
    cameras, model = list(sequence.cameras), sequence.model
    tracker = Tracker(model, cameras, TrackerConfig().with_cues("sift"))
    with pytest.raises(InputError, match="start"):
        tracker.step(sequence.images(1))
    with pytest.raises(InputError, match="one per camera"):
        tracker.start(sequence.images(0)[:1], sequence.initial_pose)
    with pytest.raises(InputError, match="320x240"):
        tracker.start([im[:100] for im in sequence.images(0)], sequence.initial_pose)
    bad = sequence.initial_pose.object2world.copy()
    bad[0, 3] = np.nan
    with pytest.raises(InputError, match="finite"):
        Pose(bad)
    away = sequence.initial_pose.object2world.copy()
    away[:3, 3] += 100.0
    with pytest.raises(InputError, match="outside every view"):
        tracker.start(sequence.images(0), Pose(away))
    in_millimetres = Model(model.vertices * 1000.0, model.faces)  # a mesh read without its scale
    with pytest.raises(InputError, match="camera `cam0` inside its bounding box"):
        Tracker(in_millimetres, cameras, TrackerConfig()).start(sequence.images(0), sequence.initial_pose)
    tracker.start(sequence.images(0), sequence.initial_pose)
    result = tracker.step(sequence.images(1))
    rot, trans = pose_error(result.pose, sequence.gt_poses[1])
    assert result.status == "ok" and rot < 3.0 and trans < 0.005
    assert result.diagnostics["cues"]["sift"]["count"] > 10


def test_a_small_object_is_tracked_on_upsampled_images(teabox):
    import cv2

    from cuetrack.render.tracking import render_tracking

    sequence = open_sequence(teabox)
    cameras, model, gt = list(sequence.cameras), sequence.model, sequence.gt_poses
    sizes = [np.sqrt(render_tracking(model, gt[0], c).mask.sum()) for c in cameras]  # ~68 px
    size = sizes[0]
    config = dataclasses.replace(TrackerConfig(), small_object_size_px=2 * size)
    tracker = Tracker(model, cameras, config)
    first = tracker.start(sequence.images(0), sequence.initial_pose)
    widths = [round(c.width * 2 * size / s) for c, s in zip(cameras, sizes)]
    assert [c.width for c in tracker.cameras] == widths and widths[0] == 640
    assert first.diagnostics["working_scale"] == pytest.approx([w / c.width for w, c in zip(widths, cameras)], abs=1e-4)
    for c, camera in enumerate(cameras):
        # the result's renders are in the given cameras' pixels (overlays draw them)
        expected = render_tracking(model, first.pose, camera, margin=config.roi_margin_px)
        assert first.renders[c].roi == expected.roi and first.renders[c].mask.shape == expected.mask.shape
    for frame in (1, 2):
        result = tracker.step(sequence.images(frame))
        rot, trans = pose_error(result.pose, gt[frame])
        # measured 0.48 / 0.41 deg, 0.3 / 1.7 mm (as given: 0.47 / 0.35 deg, 0.9 / 0.3 mm)
        assert result.status == "ok" and rot < 2.0 and trans < 0.003
    with pytest.raises(InputError, match="320x240"):  # sizes are checked against the given cameras
        tracker.step([cv2.resize(im, None, fx=2.0, fy=2.0) for im in sequence.images(3)])
    # a larger object than the threshold, or switched off: the cameras as given
    for kept in (
        dataclasses.replace(config, small_object_size_px=0.5 * min(sizes)),
        dataclasses.replace(config, small_object_max_upsample=1.0),
    ):
        tracker = Tracker(model, cameras, kept)
        assert "working_scale" not in tracker.start(sequence.images(0), sequence.initial_pose).diagnostics
        assert all(a is b for a, b in zip(tracker.cameras, cameras))
    from cuetrack.cues.noise_level import estimate_noise_level

    # noisy images: upsampled, the noise level measured as given (interpolation hides it from
    # the cues' estimate) and the cues' smoothing radii scaled to the working pixels
    rng = np.random.default_rng(0)

    def noisy(frame, sigma=20.0):
        return [np.clip(im + rng.normal(0, sigma, im.shape), 0, 255).astype(np.uint8) for im in sequence.images(frame)]

    tracker = Tracker(model, cameras, config)
    first = noisy(0)
    tracker.start(first, sequence.initial_pose)
    scale = tracker._scales[0]
    assert scale == pytest.approx(2 * size / sizes[0], abs=1e-3)
    for frame in (1, 2):
        result = tracker.step(noisy(frame))
        rot, trans = pose_error(result.pose, gt[frame])
        # measured 0.24 / 0.26 deg, 1.0 / 0.2 mm (as given: 0.80 / 1.25 deg, 2.2 / 0.9 mm)
        assert result.status == "ok" and rot < 1.0 and trans < 0.003
    assert tracker._input_noise[0] == pytest.approx(20.0, rel=0.15)
    render = tracker._renders[0]
    working = tracker._working_images(noisy(3), tracker._renders, None)[0]
    assert estimate_noise_level(working, render.roi) < 0.6 * tracker._input_noise[0]
    region = tracker._region_config(0, render)
    assert region.noise_level == tracker._input_noise[0]
    assert region.denoise_per_grey_level == pytest.approx(scale * config.region.denoise_per_grey_level)
    assert region.max_denoise_sigma == pytest.approx(scale * config.region.max_denoise_sigma)
    flow = tracker._in_working_pixels(0, config.flow)
    assert flow.noise_level == tracker._input_noise[0]
    assert flow.max_denoise_sigma == pytest.approx(scale * config.flow.max_denoise_sigma)
    # impulse noise, median-filtered at the given size, is not (teapot turntable at 320x240 with
    # half the pixels replaced, 60 frames: 11.3 deg as given, 22.5 deg upsampled)
    impulses = []
    for im in sequence.images(0):
        im = im.copy()
        hit = rng.random(im.shape[:2]) < 0.3
        im[hit] = rng.integers(0, 256, (int(hit.sum()),) + im.shape[2:])
        impulses.append(im)
    tracker = Tracker(model, cameras, config)
    assert "working_scale" not in tracker.start(impulses, sequence.initial_pose).diagnostics
    assert tracker._input_noise == [None] * len(cameras)
    assert tracker._in_working_pixels(0, config.flow) is config.flow
    # nor is noise above small_object_max_noise
    louder = noisy(0, sigma=1.5 * config.small_object_max_noise)
    assert "working_scale" not in Tracker(model, cameras, config).start(louder, sequence.initial_pose).diagnostics


def test_a_run_says_when_it_tracks_on_upsampled_images(teabox, tmp_path, capsys):
    sequence = open_sequence(teabox)  # the tea box is about 68 px across at 320x240
    config = TrackerConfig().with_cues("region")
    track_sequence(sequence, tmp_path / "run", config, frames=(0, 2), overlays=False, progress=True)
    message = capsys.readouterr().err
    assert "upsampled images (`cam0` 1.4" in message and "small_object_size_px=0" in message
    as_given = dataclasses.replace(config, **AS_GIVEN)
    track_sequence(sequence, tmp_path / "given", as_given, frames=(0, 2), overlays=False, progress=True)
    assert "upsampled" not in capsys.readouterr().err


def test_missing_frame_mid_sequence_warns_and_keeps_run(teabox, tmp_path, capsys):
    import shutil

    copy = tmp_path / "seq"
    shutil.copytree(teabox, copy)
    (copy / "images" / "cam1" / "000002.png").unlink()
    run = tmp_path / "run"
    with pytest.raises(InputError):
        open_sequence(copy)  # the reader validates up front ...
    sequence = open_sequence(copy, validate=False)  # ... a live run meets it mid-sequence
    track_sequence(sequence, run, TrackerConfig().with_cues("sift"), frames=(0, 4), overlays=False, progress=False)
    assert "frame 2" in capsys.readouterr().err
    rows = [json.loads(line) for line in (run / "diagnostics.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in rows] == [0, 1, 2, 3]
    assert rows[2]["status"] == "bad_frame" and rows[3]["status"] in ("ok", "lost")


def test_frame_prefetcher_reads_in_order_and_reports_bad_frames():
    from cuetrack.tracking.run import _FramePrefetcher

    class Frames:
        def __init__(self):
            self.calls = []

        def images(self, frame):
            self.calls.append(frame)
            if frame == 2:
                raise InputError("frame 2 is unreadable")
            return [np.full((2, 2), frame)]

    frames = Frames()
    reader = _FramePrefetcher(frames, 0, 5)
    assert reader.images(0)[0][0, 0] == 0 and reader.images(1)[0][0, 0] == 1
    with pytest.raises(InputError, match="frame 2"):
        reader.images(2)
    assert reader.images(4)[0][0, 0] == 4  # out of order: read on request
    reader.close()
    assert frames.calls[:3] == [0, 1, 2] and frames.calls.count(4) == 1
    assert sorted(frames.calls) == frames.calls  # one read at a time, in order


def test_cli_errors_are_one_line(tmp_path, capsys, teabox):
    assert main(["track", str(tmp_path / "nope"), "--out", str(tmp_path / "r")]) == 2
    assert "no such sequence" in capsys.readouterr().err
    video = tmp_path / "empty.mp4"
    video.write_bytes(b"")
    (tmp_path / "pose.txt").write_text("1 0 0  0 1 0  0 0 1  0 0 1")
    code = main(["track", str(video), "--out", str(tmp_path / "r"), "--camera-file", str(teabox / "cameras.json"),
                 "--model", str(teabox / "model" / "model.obj"), "--initial-pose", str(tmp_path / "pose.txt")])
    assert code == 2 and "video" in capsys.readouterr().err
    (tmp_path / "nan.txt").write_text("nan " * 12)
    code = main(["track", str(tmp_path), "--out", str(tmp_path / "r"), "--camera-file", str(teabox / "cameras.json"),
                 "--model", str(teabox / "model" / "model.obj"), "--initial-pose", str(tmp_path / "nan.txt")])
    assert code == 2 and "finite" in capsys.readouterr().err


def test_cli_output_folders_and_files_it_cannot_use(tmp_path, capsys, teabox):
    (tmp_path / "file").write_text("x")
    with pytest.raises(SystemExit):  # argparse: exit status 2
        main(["track", str(teabox), "--out", str(tmp_path / "file")])
    assert "expected a folder, got the existing file" in capsys.readouterr().err
    code = main(["track", str(teabox), "--out", str(tmp_path / "file" / "run"), "--frames", "0:2", "--quiet"])
    assert code == 2 and "cannot use" in capsys.readouterr().err
    (tmp_path / "config.yaml").write_bytes(b"\xff\xfe\x00")
    code = main(["track", str(teabox), "--out", str(tmp_path / "r"), "--config", str(tmp_path / "config.yaml")])
    assert code == 2 and "config.yaml: expected a UTF-8 text file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["synth", "teabox-fast", "--seed", "-1", "--out", str(tmp_path / "s")])
    assert "--seed: expected an integer >= 0" in capsys.readouterr().err


def test_config_rejects_wrong_types_and_ranges():
    for key, value, message in (
        ("max_refinement_iter", 2.5, "an integer for `max_refinement_iter`"),
        ("roi_margin_px", -100, "`roi_margin_px` >= 0"),
        ("outlier_threshold_px", float("nan"), "finite number for `outlier_threshold_px`"),
        ("lost_agreement_threshold", 2.0, "`lost_agreement_threshold` <= 1.0"),
        ("occlusion_detection", "yes", "true or false for `occlusion_detection`"),
        ("region_window_range_px", (24.0, 4.0), "0 < low <= high"),
        ("region_window_range_px", (4.0,), "0 < low <= high"),
        ("region_previous_densities", "never", "'always', 'unmoved' or 'moved'"),
        ("flow_second_pass", True, "'never', 'unseeded' or 'always'"),
    ):
        with pytest.raises(ConfigError, match=message):
            TrackerConfig(**{key: value})
    with pytest.raises(ConfigError, match="max_refinement_iter"):
        build_config(None, ["max_refinement_iter=2.5"])
    assert TrackerConfig(region_window_range_px=[4, 24]).region_window_range_px == (4.0, 24.0)
    # numpy scalars are taken as Python values (config.yaml is written from them)
    from_numpy = TrackerConfig(occlusion_detection=np.bool_(False), refinement_tol=np.float64(1e-3),
                               max_refinement_iter=np.int64(8))
    assert from_numpy.occlusion_detection is False and type(from_numpy.refinement_tol) is float
    assert type(from_numpy.max_refinement_iter) is int and "max_refinement_iter: 8" in dump_config(from_numpy)


def test_config_file_and_overrides(tmp_path):
    (tmp_path / "c.yaml").write_text("cues: [region, flow]\nflow:\n  smoothness_weight: 400.0\n")
    config = build_config(tmp_path / "c.yaml", ["solver.max_num_iter=7"], None, no_occlusion=True)
    assert config.cues == ("region", "flow") and config.flow.smoothness_weight == 400.0
    assert config.solver.max_num_iter == 7 and not config.occlusion_detection
    # a section given in part keeps the rest of the tracker's default for it (texture off)
    partial = build_config(None, ["region.num_iter=5"], None)
    assert partial.region.num_iter == 5 and partial.region == dataclasses.replace(TrackerConfig().region, num_iter=5)
    with pytest.raises(ConfigError, match="unknown key `config.flow.nope`"):
        build_config(None, ["flow.nope=1"])
    with pytest.raises(ConfigError, match="cues"):
        build_config(None, [], "region,magic")
    # exponents without a dot, which YAML 1.1 reads as strings, are numbers too
    assert build_config(None, ["refinement_tol=1e-4"]).refinement_tol == 1e-4
    with pytest.raises(ConfigError, match="expected a number for `config.refinement_tol`"):
        build_config(None, ["refinement_tol=small"])
    # an optional setting is switched off with null; a required one is not
    assert build_config(None, ["flow.clean_smoothness_weight=null"]).flow.clean_smoothness_weight is None
    with pytest.raises(ConfigError, match="expected a number for `config.max_refinement_iter`"):
        build_config(None, ["max_refinement_iter=null"])
    assert main(["track", "--print-config"]) == 0  # no sequence needed
    with pytest.raises(SystemExit):
        main(["track", "--cues", "region"])  # neither a sequence nor --out


def test_demo_runs_in_clean_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["demo", "--frames", "4", "--size", "320x240"]) == 0
    out = capsys.readouterr().out
    assert "| contour |" in out and "rotation" in out.lower()
    run = tmp_path / "cuetrack-demo" / "run"
    assert (run / "poses.jsonl").exists() and (run / "report.md").exists()
    assert any((run / "overlays").rglob("*.png"))
    # a second demo in the same folder replaces its own earlier output
    assert main(["demo", "--frames", "3", "--size", "160x120"]) == 0
    assert "replacing the earlier demo output" in capsys.readouterr().out
    assert len((run / "poses.jsonl").read_text().splitlines()) == 3
    # but never deletes foreign files
    (run / "poses.jsonl").unlink()
    (run / "notes.txt").write_text("mine")
    assert main(["demo", "--frames", "3", "--size", "160x120"]) != 0
    assert (run / "notes.txt").exists()


def test_printed_config_documents_every_key_and_round_trips(tmp_path):
    import dataclasses

    from cuetrack.tracking.config_io import dump_config, field_docs

    def undocumented(config, prefix=""):
        docs, out = field_docs(type(config)), []
        for f in dataclasses.fields(config):
            value = getattr(config, f.name)
            if not docs.get(f.name):
                out.append(prefix + f.name)
            if dataclasses.is_dataclass(value):
                out += undocumented(value, prefix + f.name + ".")
        return out

    assert undocumented(TrackerConfig()) == []
    (tmp_path / "c.yaml").write_text(dump_config(TrackerConfig()))
    assert build_config(tmp_path / "c.yaml") == TrackerConfig()


def test_first_frame_sift_anchors_agree_with_ground_truth(teabox):
    sequence = open_sequence(teabox)
    gt = sequence.gt_poses
    config = dataclasses.replace(TrackerConfig().with_cues("sift"), **AS_GIVEN)
    tracker = Tracker(sequence.model, list(sequence.cameras), config)
    tracker.start(sequence.images(0), gt[0])
    tracker.step(sequence.images(1))
    # The features of frame 1 are cached under key 1; ask for the anchors of that frame.
    tracker.frame = 0
    anchors = tracker._keyframe_correspondences(0)
    assert len(anchors) >= 10 and anchors.cue == "sift"
    camera = sequence.cameras[0]
    expected = camera.project(sequence.model.tree.posed_points(gt[1], anchors.points_model, anchors.segment_ids))
    errors = np.linalg.norm(anchors.pixels - expected, axis=1)
    assert np.median(errors) < 1.0 and errors.max() < 3.5


def test_arbitration_prefers_the_pose_the_new_image_shows(teabox):
    # When the motion cues' prediction fails its consistency check the tracker keeps it only if
    # the object/background colours of the previous frame agree with it in the new frame.
    sequence = open_sequence(teabox)
    gt = sequence.gt_poses
    tracker = Tracker(sequence.model, list(sequence.cameras), TrackerConfig())
    tracker.start(sequence.images(0), gt[0])
    moved = tracker._working_images(sequence.images(1), tracker._renders, None)
    assert tracker._explains_image_better(gt[1], moved, [to_grey(im) for im in moved])
    # the object did not move (frame 0 again): the same candidate is worse than the last pose
    still = tracker._working_images(sequence.images(0), tracker._renders, None)
    assert not tracker._explains_image_better(gt[1], still, [to_grey(im) for im in still])


def test_runaway_estimate_keeps_the_last_pose(teabox):
    # A solve that throws the object out of every view (here: 1 km to the side) is not taken:
    # the frame keeps the last pose and is flagged lost.
    sequence = open_sequence(teabox)
    gt = sequence.gt_poses
    tracker = Tracker(sequence.model, list(sequence.cameras), TrackerConfig().with_cues("region"))
    tracker.start(sequence.images(0), gt[0])
    solve = tracker.solver.solve

    def runaway(*args, **kwargs):
        result = solve(*args, **kwargs)
        moved = np.array(result.pose.object2world, dtype=float)
        moved[0, 3] += 1000.0
        return dataclasses.replace(result, pose=Pose(moved, result.pose.joint_angles))

    tracker.solver.solve = runaway
    result = tracker.step(sequence.images(1))
    assert result.status == "lost" and result.diagnostics["pose_reverted"]
    np.testing.assert_array_equal(np.asarray(result.pose.object2world), np.asarray(gt[0].object2world))
    assert any(r.mask.any() for r in result.renders)


def test_impulse_noise_is_filtered_before_the_cues(tmp_path_factory, tmp_path):
    # Half the pixels replaced by uniform noise (paper Figs. 10-11): with the median filter the
    # tea box stays tracked; without it the error keeps growing. At 640x480: at 320x240 the 5x5
    # median leaves too little of the box's colours (measured 7.6 deg mean with the filter).
    # The region and flow cues' noise-adaptive smoothing also removes much of this noise when the
    # median filter is off (region alone: 2.1 deg mean); it is off in both runs to test the
    # median filter alone, and so is the second flow pass (without the median filter but with
    # it: 1.8 deg mean). After the filter the noise level (2.0) is below both thresholds and
    # SIFT seeds the flow in every frame (no second pass), so the "auto" run is the default one.
    import cv2

    from cuetrack.synth.degradations import uniform_noise_pixels

    noisy = tmp_path_factory.mktemp("seq") / "teabox-noisy"
    write_preset("teabox-fast", noisy, seed=0, frames=8, size=(640, 480), progress=False)
    rng = np.random.default_rng(1)
    for path in sorted((noisy / "images").rglob("*.png")):
        cv2.imwrite(str(path), uniform_noise_pixels(cv2.imread(str(path)), 0.5, rng))
    sequence = open_sequence(noisy)
    errors = {}
    for mode in ("auto", "never"):
        overrides = [
            f"impulse_noise.mode={mode}",
            "region.denoise_per_grey_level=0",
            "flow.denoise_per_grey_level=0",
            "flow_second_pass=never",
        ]
        track_sequence(sequence, tmp_path / mode, build_config(None, overrides),
                       overlays=False, progress=False)
        errors[mode] = _errors(tmp_path / mode)
    rows = [json.loads(line) for line in (tmp_path / "auto" / "diagnostics.jsonl").read_text().splitlines()[1:]]
    assert all(set(r["median_filter"]) == {5} for r in rows)
    rotation, translation = errors["auto"]
    # measured 1.3 deg mean, 0.9 deg / 4 mm at the last frame; without the filter 5.7 deg mean
    assert rotation.mean() < 3.0 and rotation[-1] < 3.0 and translation[-1] < 10.0
    assert errors["never"][0].mean() > 3 * rotation.mean()


@pytest.mark.parametrize("max_vertices", [0, 120])
def test_reset_keeps_the_appearance_model(teabox, max_vertices):
    # A reset (RBOT protocol) happens where tracking failed, often under an occluder: the
    # appearance model learnt before is kept, so the occluder is still found at the reset frame.
    # With 120 of the box's 294 vertices modelled, the others take the decision of the dense map.
    from cuetrack.cues.occlusion import OcclusionConfig
    from cuetrack.render.tracking import render_tracking

    sequence = open_sequence(teabox)
    gt = sequence.gt_poses
    config = TrackerConfig(occlusion=OcclusionConfig(max_vertices=max_vertices))
    tracker = Tracker(sequence.model, list(sequence.cameras), config)
    assert 60 <= tracker._appearance_vertices.sum() <= 120 if max_vertices else tracker._appearance_vertices.all()
    tracker.start(sequence.images(0), gt[0])
    tracker.step(sequence.images(1))
    images = [im.copy() for im in sequence.images(2)]
    covered = []
    for camera, image in zip(sequence.cameras, images):
        render = render_tracking(sequence.model, gt[2], camera)
        middle = int(np.median(np.nonzero(render.mask)[1])) + render.roi[0]
        stripes = (np.arange(image.shape[0])[:, None] // 4 % 2 * 255).astype(np.uint8)
        image[:, :middle] = np.broadcast_to(stripes[..., None] if image.ndim == 3 else stripes, image[:, :middle].shape)
        pixels = render.vertices_pixels
        covered.append(render.visible_vertices & (pixels[:, 0] < middle - 6))
    tracker.reset(images, gt[2], 2)
    for c, cover in enumerate(covered):
        found = tracker._occluded_vertices[c]
        assert found[cover].mean() > 0.6 and found[~cover].mean() < 0.1
    # a fresh start takes the occluded view as the object's appearance: nothing is found
    tracker.start(images, gt[2], 2)
    assert not any(v.any() for v in tracker._occluded_vertices)


def test_sift_search_narrows_with_slow_motion_and_widens_after_a_jump(teabox, monkeypatch):
    # After a still frame the SIFT search region shrinks to the minimum margin; when the object
    # then jumps beyond it, the camera is searched again with the full margin, so the frame
    # gets the same matches (and pose) as a tracker that always searches the full margin.
    import cuetrack.cues.sift as sift_module

    sequence = open_sequence(teabox)
    gt = sequence.gt_poses
    calls = []
    match_sift = sift_module.match_sift

    def counting(*args, **kwargs):
        calls.append(kwargs["config"].roi_margin_px)
        return match_sift(*args, **kwargs)

    monkeypatch.setattr(sift_module, "match_sift", counting)
    config = TrackerConfig()
    full_margin = config.sift.roi_margin_px
    results = {}
    for name, search in (("adaptive", config.sift_search_motion), ("full", (0.0, float(full_margin)))):
        tracker = Tracker(sequence.model, list(sequence.cameras), dataclasses.replace(config, sift_search_motion=search))
        tracker.start(sequence.images(0), gt[0])
        assert tracker._sift_search_margin(0) == full_margin  # no motion known yet
        tracker.step(sequence.images(0))
        if name == "adaptive":
            assert tracker._sift_search_margin(0) <= config.sift_search_motion[1] + 2
        calls.clear()
        results[name] = tracker.step(sequence.images(3))  # about 40 px at once
        if name == "adaptive":
            assert calls.count(full_margin) >= 1 and min(calls) < full_margin
    np.testing.assert_allclose(
        np.asarray(results["adaptive"].pose.object2world), np.asarray(results["full"].pose.object2world), atol=1e-9
    )
    for bad in ((-1.0, 12.0), 2.0, ("a", "b"), (1.0, float("nan"))):
        with pytest.raises(ConfigError):
            TrackerConfig(sift_search_motion=bad)


def test_first_frame_starts_from_densities_learnt_at_the_initial_pose(teabox):
    # start() and reset() learn the region densities at the given pose's silhouettes, so the
    # first step, like every later one, begins with the previous frame's densities
    sequence = open_sequence(teabox)
    gt = sequence.gt_poses
    tracker = Tracker(sequence.model, list(sequence.cameras), TrackerConfig().with_cues("region"))
    tracker.start(sequence.images(0), gt[0])
    assert all(cue.densities(c) is not None for c, cue in enumerate(tracker._cues["region"]))
    result = tracker.step(sequence.images(1))
    assert result.diagnostics["refinement_iterations"] > 1  # the flag describes the frame
    assert all(d["previous_frame_densities"] for d in result.diagnostics["region"].values())
    tracker.reset(sequence.images(3), gt[3], 3)
    result = tracker.step(sequence.images(4))
    assert all(d["previous_frame_densities"] for d in result.diagnostics["region"].values())


def test_predicted_frames_do_not_start_from_densities_left_behind_by_the_motion(teabox):
    # The previous frame's local densities were learnt around its silhouette; after a large
    # predicted motion their iterations pull the contour off the prediction. Moved with the
    # silhouette ("moved") or left out ("unmoved"), the first round's segmentation agrees with
    # the true silhouette better (measured mean IoU over frames 1-6 and both cameras: 0.936
    # "always", 0.980 "moved", 0.984 "unmoved").
    sequence = open_sequence(teabox)
    gt = sequence.gt_poses
    mean_iou = {}
    for mode in ("always", "moved", "unmoved"):
        config = dataclasses.replace(
            TrackerConfig(), region_previous_densities=mode, max_refinement_iter=1, **AS_GIVEN
        )
        tracker = Tracker(sequence.model, list(sequence.cameras), config)
        tracker.start(sequence.images(0), gt[0])
        ious = []
        for frame in range(1, 7):
            result = tracker.step(sequence.images(frame))
            assert "prediction_rejected" not in result.diagnostics
            used = [d["previous_frame_densities"] for d in result.diagnostics["region"].values()]
            assert all(used) if mode != "unmoved" else not any(used)
            for c, cue in enumerate(tracker._cues["region"]):
                phi, (x0, y0, x1, y1) = cue.segmentation(c)
                inside, truth = phi > 0, sequence.mask(frame, c)[y0:y1, x0:x1] > 0
                ious.append(np.count_nonzero(inside & truth) / np.count_nonzero(inside | truth))
        mean_iou[mode] = np.mean(ious)
    assert TrackerConfig().region_previous_densities == "moved"
    for mode in ("moved", "unmoved"):
        assert mean_iou[mode] > 0.97 and mean_iou[mode] > mean_iou["always"] + 0.02


def test_motion_model_extrapolates_the_last_motion_and_forgets_it_on_reset(teabox):
    from cuetrack.geometry.twist import rotation_angle_between
    from cuetrack.tracking.tracker import _motion_between

    sequence = open_sequence(teabox)
    gt = sequence.gt_poses
    config = dataclasses.replace(TrackerConfig().with_cues("flow"), motion_model=1.0)
    tracker = Tracker(sequence.model, list(sequence.cameras), config)
    tracker.start(sequence.images(0), gt[0])
    assert tracker._extrapolated(gt[0]) is gt[0]  # no motion known after a start
    result = tracker.step(sequence.images(1))
    relative, _ = tracker._last_motion
    np.testing.assert_allclose(gt[0].object2world @ relative, result.pose.object2world, atol=1e-9)
    # constant velocity: the root moves on in its own frame by the last frame's motion
    tracker._last_motion = _motion_between(gt[0], gt[1])
    expected = gt[1].object2world @ np.linalg.inv(gt[0].object2world) @ gt[1].object2world
    np.testing.assert_allclose(tracker._extrapolated(gt[1]).object2world, expected, atol=1e-9)
    full = rotation_angle_between(gt[1].object2world[:3, :3], expected[:3, :3])
    tracker.config = dataclasses.replace(config, motion_model=0.5)
    half = tracker._extrapolated(gt[1]).object2world
    assert rotation_angle_between(gt[1].object2world[:3, :3], half[:3, :3]) == pytest.approx(0.5 * full, rel=1e-6)
    tracker.reset(sequence.images(3), gt[3], 3)
    assert tracker._last_motion is None
    for bad in (-0.1, 1.5, "fast"):
        with pytest.raises(ConfigError, match="motion_model"):
            TrackerConfig(motion_model=bad)


def test_sift_boundary_margin_drops_keypoints_near_the_silhouette_contour(teabox):
    from cuetrack.cues.sift import SiftMatches

    sequence = open_sequence(teabox)
    tracker = Tracker(sequence.model, list(sequence.cameras), TrackerConfig().with_cues("sift"))
    tracker.start(sequence.images(0), sequence.gt_poses[0])
    render = tracker._renders[0]
    ys, xs = np.nonzero(render.mask)
    depth = render.sdf[ys, xs]
    pick = np.concatenate([np.flatnonzero(depth < 2)[:20], np.flatnonzero(depth > 6)[:20]])
    points = np.stack([xs[pick], ys[pick]], axis=1).astype(float) + render.offset
    matches = SiftMatches(points, points + (1.5, -0.5), np.full(len(pick), 0.5))
    every = Tracker._sift_pixel_correspondences(matches, render, 0)
    inner = Tracker._sift_pixel_correspondences(matches, render, 0, boundary_margin_px=3.0)
    assert len(every) == 40 and len(inner) == 20
    np.testing.assert_allclose(inner.pixels, points[20:] + (1.5, -0.5))
    tracker.close()


def test_refinement_stops_when_the_next_round_is_predicted_below_the_tolerance(teabox, monkeypatch):
    import cuetrack.tracking.tracker as tracker_module

    sequence = open_sequence(teabox)
    gt = sequence.gt_poses
    tol = TrackerConfig().refinement_tol * sequence.model.diameter

    def rounds(changes, extrapolate):
        # round k moves the pose by changes[k] tolerances (the solver runs as usual)
        script = iter(changes)
        monkeypatch.setattr(tracker_module, "largest_segment_motion", lambda *_: next(script) * tol)
        config = dataclasses.replace(TrackerConfig().with_cues("region"), refinement_extrapolate=extrapolate)
        tracker = Tracker(sequence.model, list(sequence.cameras), config)
        tracker.start(sequence.images(0), gt[0])
        return tracker.step(sequence.images(1)).diagnostics["refinement_iterations"]

    # 10 -> 1.8: the next round would move about 1.8^2 / 10 = 0.32 tolerances, so stop
    assert rounds([10, 1.8, 0.3, 0.1], True) == 2
    assert rounds([10, 1.8, 0.3, 0.1], False) == 3
    # 3 -> 1.9: predicted 1.2 tolerances, go on; 10 -> 2.5: predicted 0.63, but a round that
    # moved 2 tolerances or more is never the last before one below the tolerance
    assert rounds([3, 1.9, 1.3, 0.5, 0.1], True) == 3
    assert rounds([10, 2.5, 1.5, 0.5, 0.1], True) == 3
    assert rounds([2, 3, 2.9, 0.9, 0.1], True) == 4
    # a first round below the tolerance stops at once either way
    assert rounds([0.5, 0.1], True) == 1


def test_refinement_under_occlusion_keeps_the_pose_the_image_explains_best(teabox, monkeypatch):
    # A refinement whose rounds never settle (the motion check always says "moved a lot") while
    # each solve drifts the pose 3 mm further sideways than the last. Where the occlusion
    # detector reports hidden pixels (here a stand-in map), a refinement of at least
    # refinement_keep_best_min_rounds rounds keeps, of the rounds' starts and the last pose, the
    # one whose silhouettes the previous frame's colours explain best, not the end of the
    # drift; the frame is still flagged lost (unconverged). Without occlusion, or with the rule
    # off (0), the last pose stays unless refinement_keep_best_unsettled makes the same choice
    # for a refinement that ran all its rounds unsettled.
    import cuetrack.tracking.tracker as tracker_module

    sequence = open_sequence(teabox)
    gt = sequence.gt_poses
    settle_after = [None]  # rounds after which the motion check says "settled"
    calls = [0]

    def motion(*_):
        calls[0] += 1
        return 0.0 if settle_after[0] is not None and calls[0] > settle_after[0] else 1.0

    monkeypatch.setattr(tracker_module, "largest_segment_motion", motion)

    def track(min_rounds, occluded, unsettled=False, cues="region,flow,sift", long_rounds=0, settle=None):
        config = dataclasses.replace(
            TrackerConfig().with_cues(cues), max_refinement_iter=8,
            refinement_keep_best_min_rounds=min_rounds, refinement_keep_best_unsettled=unsettled,
            refinement_keep_best_long_rounds=long_rounds, **AS_GIVEN,
        )
        settle_after[0] = None
        tracker = Tracker(sequence.model, list(sequence.cameras), config)
        tracker.start(sequence.images(0), gt[0])
        tracker.step(sequence.images(1))  # a settled frame first
        if occluded:
            def corner_hidden(renders, grey, colour):
                hidden = [np.zeros((c.height, c.width), bool) for c in tracker.cameras]
                hidden[0][:4, :4] = True  # far from the object: masks no contour
                return hidden

            tracker._occluded_pixels = corner_hidden
        solve, drift = tracker.solver.solve, [0.0]

        def drifting(*args, **kwargs):
            result = solve(*args, **kwargs)
            drift[0] += 0.003
            moved = np.array(result.pose.object2world, dtype=float)
            moved[0, 3] += drift[0]
            return dataclasses.replace(result, pose=Pose(moved, result.pose.joint_angles))

        tracker.solver.solve = drifting
        calls[0], settle_after[0] = 0, settle
        result = tracker.step(sequence.images(2))
        _, translation = pose_error(result.pose, gt[2])
        return result, 1e3 * translation

    plain, plain_error = track(0, True)
    assert plain.diagnostics["refinement_iterations"] == 8 and plain_error > 50.0
    assert "refinement_kept_round" not in plain.diagnostics
    kept, kept_error = track(3, True)
    assert kept.diagnostics["refinement_kept_round"] <= 2
    assert kept_error < 15.0 and kept.status == "lost"
    unoccluded, unoccluded_error = track(3, False)
    assert "refinement_kept_round" not in unoccluded.diagnostics and unoccluded_error > 50.0
    beyond, _ = track(9, True)  # more rounds than ran
    assert "refinement_kept_round" not in beyond.diagnostics
    # every round unsettled (8 of 8): the choice is made without an occluder too, but only
    # where the motion cues' prediction started the rounds
    unsettled, unsettled_error = track(0, False, unsettled=True)
    assert unsettled.diagnostics["refinement_kept_round"] <= 2
    assert unsettled_error < 15.0 and unsettled.status == "lost"
    region_only, region_error = track(0, False, unsettled=True, cues="region")
    assert "refinement_kept_round" not in region_only.diagnostics and region_error > 20.0
    # rounds that settle, but only after refinement_keep_best_long_rounds of them: the same choice
    long, long_error = track(0, False, unsettled=True, long_rounds=5, settle=5)
    assert long.diagnostics["refinement_iterations"] == 6 and long.diagnostics["refinement_converged"]
    assert long.diagnostics["refinement_kept_round"] <= 2 and long_error < 15.0
    short, short_error = track(0, False, unsettled=True, long_rounds=7, settle=5)
    assert "refinement_kept_round" not in short.diagnostics and short_error > 30.0


def test_a_settled_refinement_is_not_second_guessed(teabox):
    # refinement_keep_best_unsettled acts only where every allowed round ran: frames whose
    # rounds settle keep exactly the pose they get with the rule off.
    sequence = open_sequence(teabox)
    poses = {}
    for unsettled in (False, True):
        config = dataclasses.replace(TrackerConfig(), refinement_keep_best_unsettled=unsettled, **AS_GIVEN)
        tracker = Tracker(sequence.model, list(sequence.cameras), config)
        tracker.start(sequence.images(0), sequence.gt_poses[0])
        results = [tracker.step(sequence.images(i)) for i in (1, 2, 3)]
        tracker.close()
        assert all(r.diagnostics["refinement_converged"] for r in results)
        assert not any("refinement_kept_round" in r.diagnostics for r in results)
        poses[unsettled] = [np.asarray(r.pose.object2world) for r in results]
    np.testing.assert_array_equal(poses[False], poses[True])


M3T_REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "m3t-real-sequence"


@pytest.mark.skipif(not M3T_REAL.exists(), reason="shared data not present")
def test_a_real_object_partly_hidden_at_the_start_does_not_slide_away():
    # Real frames 200 -> 201 of M3T's test sequence: a small green prism whose far corner the
    # bottle in front hides. The start pose's silhouette takes in the bottle's colours, the
    # segmentation gives the corner up and, round after round, the contour pulls the prism away
    # from the camera (67 mm after 16 unsettled rounds; with the flow at its clean smoothness
    # weight the rounds settle there after 11). Choosing among the rounds by the image's colours
    # (``refinement_keep_best_unsettled``, ``refinement_keep_best_long_rounds``) keeps a pose
    # within a few millimetres of the one M3T's own tracker (region and depth) converges to.
    from cuetrack.camera import Camera
    from cuetrack.io.inputs import read_image
    from cuetrack.model import load_mesh

    def m3t_pose(name):
        rows = [line for line in (M3T_REAL / name).read_text().splitlines()[2:] if line.strip()]
        return np.array([[float(v) for v in row.replace(",", " ").split()] for row in rows[:4]])

    mesh = load_mesh(M3T_REAL / "triangle.obj")
    model = Model(mesh.vertices + [0.0, 0.0, -0.006], mesh.faces, name="triangle")
    camera = Camera("color", 960, 540, np.array([[698.128, 0, 478.459], [0, 698.617, 274.426], [0, 0, 1.0]]))
    images = [read_image(M3T_REAL / f"color_camera_image_{i}.png") for i in (200, 201)]
    reference = Pose(m3t_pose("tracker_test_triangle_pose.txt"))
    start = Pose(m3t_pose("detector_test_triangle_pose.txt"))
    tracker = Tracker(model, [camera], TrackerConfig(**AS_GIVEN))
    tracker.start([images[0]], start)
    result = tracker.step([images[1]])
    tracker.close()
    rotation, translation = pose_error(result.pose, reference)
    assert result.diagnostics["refinement_kept_round"] == 0
    assert result.diagnostics["refinement_iterations"] >= TrackerConfig().refinement_keep_best_long_rounds
    assert rotation < 3.0 and translation < 0.010, (rotation, translation)
    # by default the prism (46 px, the square root of its area) is tracked on the images upsampled,
    # where the rounds settle nearer still (measured 0.47 deg / 2.1 mm, against 1.9 deg / 5.0 mm)
    tracker = Tracker(model, [camera], TrackerConfig())
    assert tracker.start([images[0]], start).diagnostics["working_scale"][0] > 2.0
    rotation, translation = pose_error(tracker.step([images[1]]).pose, reference)
    tracker.close()
    assert rotation < 1.5 and translation < 0.005, (rotation, translation)


def test_a_dense_mesh_is_tracked_with_its_simplified_copy(teabox, tmp_path, capsys):
    from cuetrack.eval.scaling import subdivide_model, with_model
    from cuetrack.render.tracking import render_tracking

    sequence = open_sequence(teabox)
    dense = subdivide_model(sequence.model, 8)  # the same box in 27 648 faces
    assert len(dense.faces) > TrackerConfig().max_faces
    config = dataclasses.replace(TrackerConfig(), max_faces=500)
    tracker = Tracker(dense, sequence.cameras, config)
    assert tracker.source_model is dense and len(tracker.model.faces) <= 500
    camera, pose = sequence.cameras[0], sequence.gt_poses[3]
    full = render_tracking(dense, pose, camera, roi=None).mask
    simple = render_tracking(tracker.model, pose, camera, roi=None).mask
    assert np.count_nonzero(full ^ simple) <= 0.002 * np.count_nonzero(full)
    summary = track_sequence(with_model(sequence, dense), tmp_path / "run", config, overlays=False)
    assert "tracking a" in capsys.readouterr().err and summary.num_frames == 7
    first = json.loads((tmp_path / "run" / "diagnostics.jsonl").read_text().splitlines()[0])
    assert first["model_simplified"] == {
        "faces": len(tracker.model.faces), "vertices": len(tracker.model.vertices), "source_faces": len(dense.faces),
    }
    rot, trans = _errors(tmp_path / "run")
    assert rot.max() < 4.0 and trans.max() < 6.0  # the tolerances of the original mesh


def test_bop_scene_tracks_like_the_sequence_it_was_written_from(teabox, tmp_path, capsys):
    from cuetrack.io.bop import export_bop
    from cuetrack.io.sequence import read_poses_jsonl

    scene = export_bop(teabox, tmp_path / "bop", object_id=4)
    assert main(["track", str(scene), "--out", str(tmp_path / "bop_run"), "--quiet", "--no-overlays"]) == 0
    assert "report:" in capsys.readouterr().out  # ground truth from scene_gt.json
    one_camera = open_sequence(teabox).select_cameras(["cam0"])
    track_sequence(one_camera, tmp_path / "seq_run", TrackerConfig(), overlays=False, progress=False)
    # the same images, intrinsics and start; poses in the camera frame instead of the world's
    world2camera = one_camera.cameras[0].world2camera
    for a, b in zip(read_poses_jsonl(tmp_path / "bop_run" / "poses.jsonl"),
                    read_poses_jsonl(tmp_path / "seq_run" / "poses.jsonl"), strict=True):
        np.testing.assert_allclose(a.object2world, world2camera @ b.object2world, atol=1e-6)
    assert main(["eval", str(tmp_path / "bop_run"), str(scene), "--object", "4"]) == 0
    assert main(["eval", str(tmp_path / "bop_run"), str(scene), "--object", "5"]) == 2
    assert "expected object 5" in capsys.readouterr().err
    assert main(["track", str(teabox), "--out", str(tmp_path / "x"), "--object", "4"]) == 2
    assert "not one" in capsys.readouterr().err
    assert main(["track", str(scene), "--out", str(tmp_path / "x"), "--model-scale", "0.01"]) == 2
    assert "--model-scale without --model" in capsys.readouterr().err


@pytest.fixture(scope="module")
def stereo_noise_small(tmp_path_factory):
    """stereo-noise at 320x240, 4 frames (the spot cow moves 2.2-2.4 % of its diameter per frame)."""
    path = tmp_path_factory.mktemp("seq") / "stereo-noise"
    write_preset("stereo-noise", path, seed=0, frames=4, size=(320, 240), progress=False)
    return open_sequence(path)


@pytest.mark.parametrize("cameras", [1, 2])
def test_region_only_tracking_with_contour_lines(stereo_noise_small, cameras):
    """``region.method="lines"`` (normal-only contour lines, outlier lines dropped) tracks
    region-only within 1.5 % of the diameter (mean vertex error) over 3 frames."""
    sequence = stereo_noise_small
    model, truth = sequence.model, sequence.gt_poses
    config = build_config(None, ["region.method=lines"], "region")
    tracker = Tracker(model, sequence.cameras[:cameras], config)
    tracker.start(sequence.images(0)[:cameras], truth[0])
    errors = []
    for frame in range(1, 4):
        result = tracker.step(sequence.images(frame)[:cameras])
        moved = model.tree.posed_points(result.pose, model.vertices, model.vertex_segments)
        true = model.tree.posed_points(truth[frame], model.vertices, model.vertex_segments)
        errors.append(100 * np.linalg.norm(moved - true, axis=1).mean() / model.diameter)
        region = result.diagnostics["region"]["0"]
        # measured 0.89-0.95 (a small silhouette: each line's sub-pixel jitter counts)
        assert region["num_contour"] > 100 and region["agreement"] > 0.85
        assert set(region["timings"]) == {"features", "densities", "matching"}
    tracker.close()
    # measured 0.72 / 0.67 / 1.20 % (one camera; the level set: 2.07 / 3.18 / 3.22 %) and
    # 0.17 / 0.32 / 0.75 % (two cameras; the level set: 0.42 / 0.67 / 0.50 %)
    assert max(errors) < 1.5


def test_motion_correspondences_on_the_occluder_are_left_out(teabox, monkeypatch):
    # occlusion_masks_motion: flow and SIFT correspondences landing where the detection at the
    # prediction finds the object hidden (here a stand-in map over the left half of the box)
    # leave the refinement, and the prediction is solved again without them.
    from cuetrack.tracking.tracker import _outside_masks

    sequence = open_sequence(teabox)
    gt = sequence.gt_poses
    results = {}
    for masks_motion in (False, True):
        config = dataclasses.replace(TrackerConfig(), occlusion_masks_motion=masks_motion)
        tracker = Tracker(sequence.model, list(sequence.cameras), config)
        tracker.start(sequence.images(0), gt[0])
        tracker.step(sequence.images(1))

        def left_half_hidden(renders, grey, colour):
            x0, y0, x1, y1 = renders[0].roi
            hidden = [np.zeros((c.height, c.width), bool) for c in tracker.cameras]
            hidden[0][y0:y1, x0:(x0 + x1) // 2] = True
            return hidden

        monkeypatch.setattr(tracker, "_occluded_pixels", left_half_hidden)
        results[masks_motion] = tracker.step(sequence.images(2))
    off, on = results[False].diagnostics, results[True].diagnostics
    assert "motion_masked" not in off and on["motion_masked"] > 100  # measured 189 of 730
    used_off = off["cues"]["flow"]["count"] + off["cues"]["sift"]["count"]
    used_on = on["cues"]["flow"]["count"] + on["cues"]["sift"]["count"]
    assert used_on == used_off - on["motion_masked"]
    assert on["cues"]["sift"]["count"] < off["cues"]["sift"]["count"]
    # the box is not hidden: without the left half's matches it is still tracked
    rotation, translation = pose_error(results[True].pose, gt[2])
    assert rotation < 1.0 and translation < 0.005
    # the helper: pixels inside a camera's mask go, pixels outside it or off the image stay
    mask = np.zeros((10, 10), bool)
    mask[:, :5] = True
    corr = Correspondences(0, np.array([[1.0, 1.0], [7.0, 2.0], [40.0, 3.0], [4.6, 9.4]]), np.zeros((4, 3)), 0,
                           np.ones(4), "flow")
    kept = _outside_masks([corr], [mask])
    np.testing.assert_array_equal(kept[0].pixels, [[7.0, 2.0], [40.0, 3.0], [4.6, 9.4]])
    assert _outside_masks([corr], [None])[0] is corr
    assert _outside_masks([corr.subset(np.array([0]))], [mask]) == []
