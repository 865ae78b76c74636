"""Known occluders and several objects tracked together (cuetrack.tracking.multi; not in the paper)."""

import dataclasses

import numpy as np
import pytest

from cuetrack.errors import InputError
from cuetrack.geometry.chain import Pose
from cuetrack.synth.presets import build_preset
from cuetrack.synth.scenes import render_frame
from cuetrack.tracking.config import TrackerConfig
from cuetrack.tracking.multi import MultiObjectTracker
from cuetrack.tracking.tracker import Tracker, pose_error


@pytest.fixture(scope="module")
def occluded_box():
    """The RBOT-style tea box at 320x256, frames 24-35 of its occlusion variant: the textured box
    in front hides 11 % of the tea box's silhouette at frame 24 and 74 % at frame 35."""
    scene = build_preset("rbot-style", frames=40, size=(320, 256), object_name="tea_box")["d_occlusion"]
    frames = {f: render_frame(scene, f) for f in range(24, 36)}
    return scene, scene.written_cameras(), frames


def test_known_occluder_hides_what_it_covers(occluded_box):
    scene, cameras, frames = occluded_box
    target, occluder = scene.target, scene.others[0]
    tracker = Tracker(target.model, cameras, dataclasses.replace(TrackerConfig(), small_object_size_px=0.0))
    tracker.start(frames[24].images, target.poses[24])
    for frame in (30, 33):
        render = tracker._render_all(target.poses[frame])[0]
        known = tracker._known_occlusion([render], [(occluder.model, occluder.poses[frame])])[0]
        flagged = render.paste(known, fill=False) & render.paste(render.mask, fill=False)
        hidden = frames[frame].occlusions[0]  # ground truth: the silhouette less the visible part
        # every hidden pixel is flagged; the rest of the flagged pixels are the grown border
        # (occlusion_contour_margin_px): measured precision 0.79 / 0.91
        assert (flagged & hidden).sum() / hidden.sum() > 0.99
        assert (flagged & hidden).sum() / flagged.sum() > 0.7
        # the same occluder behind the object hides nothing
        behind = occluder.poses[frame].object2world.copy()
        behind[1, 3] += 0.6  # the camera looks along +y
        assert tracker._known_occlusion([render], [(occluder.model, Pose(behind))])[0] is None
    tracker.close()


def test_objects_tracked_together_hold_under_heavy_occlusion(occluded_box):
    scene, cameras, frames = occluded_box
    target, occluder = scene.target, scene.others[0]
    with MultiObjectTracker([target.model, occluder.model], cameras) as tracker:
        first = tracker.start(frames[24].images, [target.poses[24], occluder.poses[24]])
        assert [r.status for r in first] == ["initial", "initial"]
        for frame in range(25, 36):
            box, front = tracker.step(frames[frame].images)
            rotation, translation = pose_error(box.pose, target.poses[frame])
            # measured at most 1.8 deg / 14.5 mm with 80 % hidden (the box alone, whose
            # occlusion detector must find the occluder: 20.5 deg / 29 mm at frame 34)
            assert rotation < 4.0 and translation < 0.025, frame
            rotation, translation = pose_error(front.pose, occluder.poses[frame])
            assert rotation < 1.5 and translation < 0.003, frame  # measured 0.69 deg / 0.9 mm
            # the occluder in front is tracked first and sees nothing of the box in front of it
            assert front.diagnostics["known_occluded_fraction"] == [0.0]
        # measured 0.80 of the box's silhouette hidden at the last frame
        assert box.diagnostics["known_occluded_fraction"][0] > 0.7
        # a restart of one object keeps the other
        kept = tracker.poses[1]
        tracker.reset(0, frames[35].images, target.poses[35], 35)
        np.testing.assert_allclose(tracker.poses[0].object2world, target.poses[35].object2world)
        assert tracker.poses[1] is kept


def test_bad_occluders_and_multi_tracker_input_raise(occluded_box):
    scene, cameras, frames = occluded_box
    target, occluder = scene.target, scene.others[0]
    tracker = Tracker(target.model, cameras, TrackerConfig().with_cues("region"))
    tracker.start(frames[24].images, target.poses[24])
    for bad, message in (
        ([occluder.model], "(model, pose) pairs"),
        ([(occluder.poses[25], occluder.model)], "a Model"),
        ([(occluder.model, occluder.poses[25].object2world)], "a Pose"),
    ):
        with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
            tracker.step(frames[25].images, occluders=bad)
    for bad, message in ((occluder.model, "a list of"), ((occluder.model, occluder.poses[25]), "one pair")):
        with pytest.raises(InputError, match=message):
            tracker.step(frames[25].images, occluders=bad)
    tracker.close()
    with pytest.raises(InputError, match="at least one model"):
        MultiObjectTracker([], cameras)
    with pytest.raises(InputError, match="one per model"):
        MultiObjectTracker([target.model, occluder.model], cameras, [TrackerConfig()])
    with MultiObjectTracker([target.model, occluder.model], cameras) as multi:
        with pytest.raises(InputError, match="start"):
            multi.step(frames[25].images)
        with pytest.raises(InputError, match="one pose per model"):
            multi.start(frames[24].images, [target.poses[24]])
        with pytest.raises(InputError, match=r"poses\[1\]"):
            multi.start(frames[24].images, [target.poses[24], occluder.poses[24].object2world])
        multi.start(frames[24].images, [target.poses[24], occluder.poses[24]])
        with pytest.raises(InputError, match="object index"):
            multi.reset(2, frames[25].images, target.poses[25], 25)


def test_track_command_with_known_objects(tmp_path, capsys):
    import json

    from cuetrack.cli import main
    from cuetrack.synth import write_preset

    folder = write_preset("rbot-style", tmp_path / "set", seed=1, frames=4, size="160x128", progress=False)
    out = tmp_path / "run"
    code = main(["track", str(folder / "d_occlusion"), "--out", str(out), "--known-objects",
                 "--reset-on-failure", "--quiet"])
    assert code == 0
    # the overlays draw the occluder's contour (orange) beside the object's (green)
    import cv2

    overlay = cv2.imread(str(out / "overlays" / "cam0" / "000002.png"))
    assert np.all(overlay == (0, 165, 255), axis=2).sum() > 20
    assert np.all(overlay == (0, 255, 0), axis=2).sum() > 20
    rows = [json.loads(line) for line in (out / "diagnostics.jsonl").read_text().splitlines()]
    # every tracked frame reports the occluder's errors against its given poses
    assert [r["known_objects"][0]["name"] for r in rows[1:]] == ["occluder"] * 3
    assert all(r["known_objects"][0]["rotation_error_deg"] < 5 for r in rows[1:])
    assert all("known_occluded_fraction" in r for r in rows[1:])
    # the occluder's tracked poses are kept frame by frame; --resume restarts it from the last
    from cuetrack.io.sequence import read_poses_jsonl

    (kept,) = sorted((out / "known_objects").iterdir())
    occluder = read_poses_jsonl(kept)
    assert kept.name == "0-occluder.jsonl" and [r.frame for r in occluder] == [0, 1, 2, 3]
    lines = (out / "poses.jsonl").read_text().splitlines()
    (out / "poses.jsonl").write_text("\n".join(lines[:3]) + "\n")  # as if stopped after frame 2
    assert main(["track", str(folder / "d_occlusion"), "--out", str(out), "--known-objects",
                 "--resume", "--no-overlays", "--quiet"]) == 0
    again = read_poses_jsonl(kept)
    assert [r.frame for r in again] == [0, 1, 2, 3]
    np.testing.assert_allclose(again[2].object2world, occluder[2].object2world)
    # a sequence without known objects says so
    assert main(["track", str(folder / "a_regular"), "--out", str(tmp_path / "x"), "--known-objects",
                 "--quiet"]) == 2
    assert "expected known objects" in capsys.readouterr().err


def test_bop_scene_objects_are_each_others_known_objects(tmp_path):
    from cuetrack.cli import main
    from cuetrack.io.bop import export_bop, objects_in_first_image, open_bop
    from cuetrack.io.sequence import open_sequence
    from cuetrack.synth import write_preset

    folder = write_preset("rbot-style", tmp_path / "set", seed=1, frames=3, size="160x128", progress=False)
    scene = export_bop(folder / "d_occlusion", tmp_path / "bop", scene_id=1, object_id=4)
    # the occluder is annotated as object 5, with its mesh in models/
    assert objects_in_first_image(scene) == [(4, 0), (5, 0)]
    source = open_sequence(folder / "d_occlusion")
    (occluder,) = source.known_objects
    (known,) = open_bop(scene, 4).known_objects
    assert known.name == "obj5" and sorted(known.poses) == [0, 1, 2]
    to_camera = source.cameras[0].world2camera
    np.testing.assert_allclose(known.poses[2].object2world, to_camera @ occluder.poses[2].object2world, atol=1e-9)
    np.testing.assert_allclose(known.model.vertices, occluder.model.vertices, atol=1e-6)
    (other,) = open_bop(scene, 5).known_objects  # and the other way round
    np.testing.assert_allclose(other.poses[1].object2world, to_camera @ source.gt_poses[1].object2world, atol=1e-9)
    assert main(["track", str(scene), "--object", "4", "--known-objects", "--out", str(tmp_path / "run"),
                 "--no-overlays", "--quiet"]) == 0
    assert (tmp_path / "run" / "known_objects" / "0-obj5.jsonl").is_file()
    # the bop suite tracks each object alone and, in scenes with several, with the others
    from cuetrack.eval.experiments import bop_experiments

    alone, together = bop_experiments("full", data=tmp_path / "bop")
    assert [s.object_name for s in alone.runs] == ["4", "5"] and not any(s.known_objects for s in alone.runs)
    assert together.key == "bop_known" and [s.known_objects for s in together.runs] == [True, True]


def test_a_frame_without_occluders_forgets_them(occluded_box):
    # without the occlusion detector nothing else clears r(x): the next frame without occluders
    # must not keep the last frame's hidden pixels (their ROI no longer fits)
    scene, cameras, frames = occluded_box
    target, occluder = scene.target, scene.others[0]
    config = dataclasses.replace(TrackerConfig(), occlusion_detection=False)
    tracker = Tracker(target.model, cameras, config)
    tracker.start(frames[24].images, target.poses[24])
    tracker.step(frames[25].images, occluders=[(occluder.model, occluder.poses[25])])
    assert any(k is not None for k in tracker._keep_maps) and any(v.any() for v in tracker._occluded_vertices)
    for frame in (26, 27):
        tracker.step(frames[frame].images)
        assert all(k is None for k in tracker._keep_maps) and not any(v.any() for v in tracker._occluded_vertices)
    tracker.reset(frames[28].images, target.poses[28], 28)
    assert all(k is None for k in tracker._keep_maps)
    tracker.close()


def test_resumed_known_object_restarts_from_its_given_pose_where_it_failed(occluded_box, tmp_path):
    import json

    from cuetrack.io.sequence import KnownObject
    from cuetrack.tracking.run import _WithKnownObjects

    scene, cameras, frames = occluded_box
    target, occluder = scene.target, scene.others[0]
    known = KnownObject("box", "occluder", occluder.model, {f: occluder.poses[f] for f in range(24, 36)})
    folder = tmp_path / "known_objects"
    folder.mkdir()
    far = occluder.poses[25].object2world.copy()
    far[0, 3] += 0.2  # a failed estimate
    lines = [{"frame": 24, "T_world_object": occluder.poses[24].object2world.tolist()},
             {"frame": 25, "T_world_object": far.tolist(), "failed": True}]
    (folder / "0-box.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    for flagged, expected in ((True, occluder.poses[25].object2world), (False, far)):
        if not flagged:
            lines[1].pop("failed")
            (folder / "0-box.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
        adapter = _WithKnownObjects(target.model, cameras, TrackerConfig(), [known], True)
        adapter.record(folder, [24, 25])
        np.testing.assert_allclose(adapter._poses_at(25)[0].object2world, expected)
        adapter.close()
    # a malformed line is a file-format error naming the file
    (folder / "0-box.jsonl").write_text('{"frame": 24}\n')
    adapter = _WithKnownObjects(target.model, cameras, TrackerConfig(), [known], True)
    from cuetrack.errors import FileFormatError

    with pytest.raises(FileFormatError, match="0-box.jsonl"):
        adapter.record(folder, [24])
    adapter.close()


def test_an_object_outside_every_view_waits_until_shown_wholly(occluded_box):
    scene, cameras, frames = occluded_box
    target, occluder = scene.target, scene.others[0]
    away = occluder.poses[24].object2world.copy()
    away[0, 3] += 3.0  # far to the side of the camera's view
    with MultiObjectTracker([target.model, occluder.model], cameras) as tracker:
        box, waiting = tracker.start(frames[24].images, [target.poses[24], Pose(away)])
        assert box.status == "initial" and waiting.status == "outside" and tracker.active == [True, False]
        box, waiting = tracker.step(frames[25].images)
        assert waiting.status == "outside" and "known_occluded_fraction" not in box.diagnostics
        # a pose cut by the image border does not start it (frame 26: the box reaches 12 px
        # beyond the right border), one wholly in view does (frame 30)
        for frame in range(26, 30):
            tracker.step(frames[frame].images)
        assert not tracker._wholly_in_view(1, occluder.poses[26])
        assert tracker.reset(1, frames[29].images, occluder.poses[26], 29).status == "outside"
        tracker.step(frames[30].images)
        assert tracker.reset(1, frames[30].images, occluder.poses[30], 30).status == "initial"
        box, front = tracker.step(frames[31].images)
        assert tracker.active == [True, True] and box.diagnostics["known_occluded_fraction"][0] > 0.1
        rotation, translation = pose_error(front.pose, occluder.poses[31])
        assert rotation < 2.0 and translation < 0.005
        # an unusable frame for both
        assert [r.status for r in tracker.skip_frame("unreadable")] == ["bad_frame", "bad_frame"]


def test_one_frame_refinement_leaves_out_what_a_known_occluder_hides(occluded_box):
    from cuetrack.geometry.twist import exp_twist
    from cuetrack.tracking.refine import refine_pose

    scene, cameras, frames = occluded_box
    target, occluder = scene.target, scene.others[0]
    truth = target.poses[33]  # about 60 % of the tea box hidden
    start = Pose(exp_twist(np.array([0.004, -0.003, 0.003, 0.03, -0.02, 0.02])) @ truth.object2world)
    errors = {}
    for known in (False, True):
        occluders = [(occluder.model, occluder.poses[33])] if known else ()
        result = refine_pose(target.model, cameras, frames[33].images, start, TrackerConfig(), occluders=occluders)
        errors[known] = pose_error(result.pose, truth)
    # measured 3.95 deg / 9.0 mm with the occluder known, 12.4 deg / 40.9 mm without (the
    # occluder's outline taken for the box's), from 2.4 deg / 9 mm
    assert errors[True][0] < 6.0 and errors[True][1] < 0.015
    assert errors[False][0] > errors[True][0] + 3.0
