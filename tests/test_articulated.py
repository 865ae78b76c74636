"""Articulated sequences (paper Sections II-A, VI-B): presets, ground truth, subsampling, tracking."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from cuetrack.cues.flow import FlowConfig
from cuetrack.cues.sift import SiftConfig
from cuetrack.errors import ConfigError, InputError
from cuetrack.geometry.chain import Joint, KinematicTree, Pose
from cuetrack.io.sequence import open_sequence
from cuetrack.model.body import (
    BODY_JOINTS,
    ELBOW_JOINTS,
    KNEE_JOINTS,
    build_body_model,
    lower_body_joints,
)
from cuetrack.render.tracking import render_tracking
from cuetrack.synth import build_preset, list_presets, write_preset
from cuetrack.synth.human import (
    GreyDegradations,
    articulated_in_view,
    dark_clothing,
    on_the_spot,
    photo_plane,
)
from cuetrack.synth.scenes import render_frame
from cuetrack.tracking.config import TrackerConfig
from cuetrack.tracking.tracker import Tracker, flow_groups, segment_parents

SIZE = (160, 120)
FRAMES = 7

# tests that read the tracker's per-camera internals, or measure in the fixtures' own pixels,
# keep the cameras as given (``small_object_size_px`` would upsample these small bodies)
AS_GIVEN = {"small_object_size_px": 0.0}


@pytest.fixture(scope="module")
def running_folder(tmp_path_factory):
    return write_preset(
        "running-4cam",
        tmp_path_factory.mktemp("run") / "seq",
        frames=FRAMES,
        size=SIZE,
        progress=False,
    )


def _gt_lines(folder):
    return [json.loads(line) for line in (folder / "gt" / "poses.jsonl").read_text().splitlines()]


def test_presets_registered():
    names = [name for name, _ in list_presets()]
    for name in ("running-4cam", "running-4cam-dark", "running-4cam-plain", "waving-2cam"):
        assert name in names


def test_running_preset_reloads_articulated(running_folder):
    sequence = open_sequence(running_folder)
    assert sequence.is_articulated
    assert (running_folder / "model" / "skeleton.json").is_file()
    assert len(sequence.cameras) == 4
    assert sequence.fps == 120.0
    assert sequence.num_frames == FRAMES
    model, reference = sequence.model, build_body_model(resolution="medium")
    assert model.is_articulated
    assert tuple(model.tree.joint_names) == BODY_JOINTS
    np.testing.assert_allclose(model.vertices, reference.vertices, atol=1e-6)
    np.testing.assert_array_equal(model.vertex_segments, reference.vertex_segments)
    for joint, expected in zip(model.tree.joints, reference.tree.joints):
        np.testing.assert_allclose(joint.axis, expected.axis, atol=1e-9)
        np.testing.assert_allclose(joint.point, expected.point, atol=1e-9)
    np.testing.assert_allclose(model.tree.lower, reference.tree.lower)
    # Grey-scale cameras: single-channel images.
    image = cv2.imread(str(sequence.image_path(0, "cam0")), cv2.IMREAD_UNCHANGED)
    assert image.shape == (SIZE[1], SIZE[0])


def test_gt_carries_all_joints(running_folder):
    lines = _gt_lines(running_folder)
    assert [line["frame"] for line in lines] == list(range(FRAMES))
    scene = build_preset("running-4cam", frames=FRAMES, size=SIZE)
    for line, pose in zip(lines, scene.target.poses):
        assert list(line["joints"]) == list(BODY_JOINTS)
        np.testing.assert_allclose(
            [line["joints"][n] for n in BODY_JOINTS], pose.joint_angles, atol=1e-12
        )
        np.testing.assert_allclose(np.array(line["T_world_object"]), pose.object2world, atol=1e-12)
    knees = np.array([[line["joints"][n] for n in KNEE_JOINTS] for line in lines])
    assert np.ptp(knees, axis=0).max() > np.radians(10)  # the legs really run


def test_gt_masks_match_tracking_renderer(running_folder):
    sequence = open_sequence(running_folder)
    gt = sequence.gt_poses
    for frame in (0, FRAMES - 1):
        for c, camera in enumerate(sequence.cameras):
            render = render_tracking(sequence.model, gt[frame], camera)
            mask = render.paste(render.mask, fill=False)
            written = sequence.mask(frame, c)
            assert mask.sum() > 200
            assert (mask & written).sum() / (mask | written).sum() > 0.99


def test_frame_rate_subsampling_keeps_joints(running_folder, tmp_path):
    folder = write_preset(
        "running-4cam", tmp_path / "sub", frames=FRAMES, every=3, size=(64, 48), progress=False
    )
    sequence = open_sequence(folder)
    assert sequence.fps == pytest.approx(40.0)
    assert sequence.num_frames == 3
    full, sub = _gt_lines(running_folder), _gt_lines(folder)
    for i, line in enumerate(sub):
        assert line["frame"] == i
        assert line["joints"] == full[3 * i]["joints"]
        assert line["T_world_object"] == full[3 * i]["T_world_object"]


def test_running_stays_on_the_spot_and_in_view():
    scene = build_preset("running-4cam", frames=180)
    assert scene.meta["in_all_views"]
    root = np.stack([p.object2world[:2, 3] for p in scene.target.poses])
    assert np.linalg.norm(root - root.mean(0), axis=1).max() < 0.35  # free running covers > 4 m
    assert articulated_in_view(scene.target.model, scene.target.poses, scene.cameras)


def test_on_the_spot_removes_only_the_drift():
    model = build_body_model(resolution="low")
    angles = np.linspace(0, 1, model.tree.num_joints)
    poses = []
    for i in range(10):
        transform = np.eye(4)
        transform[:3, 3] = [0.3 * i, -0.1 * i + 0.02 * np.sin(i), 0.9 + 0.01 * i]
        poses.append(Pose(transform, angles * i / 10))
    out = on_the_spot(poses)
    xy = np.stack([p.object2world[:2, 3] for p in out])
    assert np.abs(np.polyfit(np.arange(10), xy, 1)[0]).max() < 1e-12
    for before, after in zip(poses, out):
        np.testing.assert_array_equal(before.joint_angles, after.joint_angles)
        assert after.object2world[2, 3] == before.object2world[2, 3]


def test_waving_preset_moves_arms_only():
    scene = build_preset("waving-2cam", frames=20)
    assert len(scene.cameras) == 2 and scene.fps == 30.0
    tree = scene.target.model.tree
    angles = np.stack([p.joint_angles for p in scene.target.poses])
    legs = [tree.joint_index(n) for n in lower_body_joints()]
    elbows = [tree.joint_index(n) for n in ELBOW_JOINTS]
    assert np.all(angles[:, legs] == 0)
    assert np.ptp(angles[:, elbows], axis=0).min() > np.radians(5)
    assert scene.meta["in_all_views"]


def test_dark_clothing_has_fewer_features():
    counts = {}
    for name in ("running-4cam", "running-4cam-dark"):
        scene = build_preset(name, frames=1, size=(320, 240))
        rendered = render_frame(scene, 0)
        sift = cv2.SIFT_create()
        total = 0
        for image, mask in zip(rendered.images, rendered.masks):
            inner = cv2.erode(mask.astype(np.uint8), np.ones((5, 5), np.uint8))
            total += len(sift.detect(image, inner * 255))
        counts[name] = total
    assert counts["running-4cam-dark"] < 0.75 * counts["running-4cam"]


def test_plain_variant_moves_the_same_body_before_a_plainer_background():
    """``running-4cam-plain``: the same motion and cameras, without walls or boxes; the background
    next to the body varies less than in the cluttered scene."""
    spreads, scenes = {}, {}
    for name in ("running-4cam", "running-4cam-plain"):
        scenes[name] = scene = build_preset(name, frames=2, size=(320, 240))
        rendered = render_frame(scene, 1)
        values = []
        for image, mask in zip(rendered.images, rendered.masks):
            near = cv2.dilate(mask.astype(np.uint8), np.ones((25, 25), np.uint8)).astype(bool) & ~mask
            values.append(np.asarray(image, np.float64)[near])
        spreads[name] = float(np.std(np.concatenate(values)))
    plain, cluttered = scenes["running-4cam-plain"], scenes["running-4cam"]
    assert [o.model.name for o in plain.others] == ["ground"]
    np.testing.assert_allclose(plain.target.poses[1].joint_angles, cluttered.target.poses[1].joint_angles)
    # measured: std 45.0 (clutter) -> 25.4 (plain)
    assert spreads["running-4cam-plain"] < 0.75 * spreads["running-4cam"]


def test_grey_degradations_and_bad_input():
    rgb = np.zeros((6, 8, 3), np.uint8)
    rgb[..., 0] = 200
    out = GreyDegradations().apply(rgb, np.random.default_rng(0))
    assert out.shape == (6, 8) and int(out[0, 0]) == round(0.299 * 200)
    noisy = GreyDegradations(noise_sigma=20.0).apply(rgb, np.random.default_rng(0))
    assert noisy.shape == (6, 8) and noisy.std() > 5
    model = build_body_model(resolution="low", colors=False)
    with pytest.raises(InputError, match="vertex colours"):
        dark_clothing(model)
    wall = photo_plane(
        np.zeros((4, 4), np.uint8), (0, 0, 0), (1, 0, 0), (0, 0, 1), (2.0, 1.0), subdivisions=2
    )
    assert wall.texture.shape == (4, 4, 3) and wall.vertices.shape == (18, 3)


# -- tracking -------------------------------------------------------------------------------
TRACK_SIZE = (200, 150)
TRACK_FRAMES = 8


@pytest.fixture(scope="module")
def running_track():
    """Track 8 frames of running-4cam (120 fps, 2 cameras, 200x150) with all cues."""
    scene = build_preset("running-4cam", frames=TRACK_FRAMES, size=TRACK_SIZE)
    cameras = list(scene.cameras)[:2]
    config = dataclasses.replace(
        TrackerConfig(),
        flow=FlowConfig(robust_smoothness=True),
        sift=SiftConfig(geometric_model="none"),
        region_grey=True,
        flow_sampling="vertices",
    )
    tracker = Tracker(scene.target.model, cameras, config)
    tracker.start(render_frame(scene, 0).images[:2], scene.target.poses[0])
    estimates = [
        tracker.step(render_frame(scene, f).images[:2]).pose for f in range(1, scene.num_frames)
    ]
    return scene, estimates


def _errors(scene, estimates, names):
    tree = scene.target.model.tree
    index = [tree.joint_index(n) for n in names]
    truth = scene.target.poses[1:]
    tracked = np.degrees(
        [np.abs(e.joint_angles[index] - t.joint_angles[index]) for e, t in zip(estimates, truth)]
    )
    still = np.degrees(
        [np.abs(scene.target.poses[0].joint_angles[index] - t.joint_angles[index]) for t in truth]
    )
    return tracked, still


def _joint_mm(scene, poses):
    tree = scene.target.model.tree
    return np.mean(
        [
            1e3
            * np.linalg.norm(
                tree.joint_positions_world(p) - tree.joint_positions_world(t), axis=1
            ).mean()
            for p, t in zip(poses, scene.target.poses[1:])
        ]
    )


def test_tracks_running_knees(running_track):
    """Knees: mean error below 5 deg, while keeping the first pose would be off by ~16 deg."""
    scene, estimates = running_track
    tracked, still = _errors(scene, estimates, KNEE_JOINTS)
    assert still.mean() > 10.0  # the test sequence really moves
    assert tracked.mean() < 5.0
    assert tracked.max() < 10.0


def test_tracks_running_joint_positions(running_track):
    """Mean 3D joint position error below 25 mm (keeping the first pose: ~54 mm)."""
    scene, estimates = running_track
    tracked = _joint_mm(scene, estimates)
    still = _joint_mm(scene, [scene.target.poses[0]] * len(estimates))
    assert still > 40.0
    assert tracked < 25.0


def test_tracks_running_elbows(running_track):
    """Elbows: tracked error below half of the error of keeping the first pose (measured: 3.0
    vs 6.8 deg; 5.2 without the limb search, whose region cue drifted an elbow along the
    shoulder-flexion/elbow silhouette ambiguity; 12.8 without ``articulated_min_part_width_px``,
    the arms being 2-3 px wide here)."""
    scene, estimates = running_track
    tracked, still = _errors(scene, estimates, ELBOW_JOINTS)
    assert tracked.mean() < 0.5 * still.mean()


def test_refinement_of_a_body_stops_when_its_rounds_move_more(running_track):
    """``articulated_stop_when_motion_grows``: from the third round on, a round that moves the
    body more than the one before is discarded and the refinement stops there."""
    scene, _ = running_track
    model, truth = scene.target.model, scene.target.poses
    elbow = model.tree.joint_names.index("l_elbow")
    images = [render_frame(scene, f).images[:2] for f in (0, 1)]

    def refine(stop):
        config = dataclasses.replace(
            TrackerConfig().with_cues("region"), region_grey=True, articulated_stop_when_motion_grows=stop
        )
        tracker = Tracker(model, list(scene.cameras)[:2], config)
        tracker.start(images[0], truth[0])
        solve, steps, solved = tracker.solver.solve, [], []

        def growing(m, cameras, fused, pose, *args, **kwargs):
            # each round bends the elbow 0.02 rad more than the round before
            result = solve(m, cameras, fused, pose, *args, **kwargs)
            solved.append(result)
            steps.append(0.02 * (len(steps) + 1))
            angles = pose.joint_angles.copy()
            angles[elbow] += steps[-1]
            return dataclasses.replace(result, pose=Pose(pose.object2world, angles))

        tracker.solver.solve = growing
        result = tracker.step(images[1])
        tracker.close()
        return result, result.pose.joint_angles[elbow] - truth[0].joint_angles[elbow], solved

    stopped, bent, solved = refine(True)
    assert stopped.diagnostics["refinement_stopped_growing"] == 2
    assert stopped.diagnostics["refinement_iterations"] == 3
    # the reported solve is the kept (second) round's, not the discarded one's
    assert solved[1].rms_residual != solved[2].rms_residual
    assert stopped.diagnostics["solver"]["rms_residual_m"] == solved[1].rms_residual
    np.testing.assert_allclose(bent, 0.02 + 0.04, atol=1e-9)  # the third round is discarded
    carried, bent, _ = refine(False)
    assert "refinement_stopped_growing" not in carried.diagnostics
    assert carried.diagnostics["refinement_iterations"] == TrackerConfig().max_refinement_iter
    assert bent > 1.0


def test_limbs_are_searched_again_after_the_refinement(running_track):
    """``chain_search.after_refinement``: a limb that the refinement left in a wrong basin (here
    the first refinement's result has the left elbow bent 0.5 rad off) is searched again from
    the refined pose, taken back near the truth, and refined again (measured: 1.9 deg off
    after, against the 28.6 deg it is left at without the second search)."""
    scene, _ = running_track
    model, truth = scene.target.model, scene.target.poses
    tree = model.tree
    elbow = tree.joint_names.index("l_elbow")
    images = [render_frame(scene, f).images[:2] for f in (0, 1)]
    wrong = truth[1].joint_angles[elbow] + 0.5
    if wrong > tree.upper[elbow]:
        wrong = truth[1].joint_angles[elbow] - 0.5

    def track(after):
        base = TrackerConfig()
        config = dataclasses.replace(
            base, region_grey=True,
            chain_search=dataclasses.replace(base.chain_search, after_refinement=after),
        )
        tracker = Tracker(model, list(scene.cameras)[:2], config)
        tracker.start(images[0], truth[0])
        rounds, passes = tracker._refinement_rounds, []

        def first_pass_bends_the_elbow(pose, *args):
            result = rounds(pose, *args)
            passes.append(result.num_rounds)
            if len(passes) == 1:
                angles = result.pose.joint_angles.copy()
                angles[elbow] = wrong
                result.pose = Pose(result.pose.object2world, angles)
            return result

        tracker._refinement_rounds = first_pass_bends_the_elbow
        result = tracker.step(images[1])
        tracker.close()
        return result, abs(result.pose.joint_angles[elbow] - truth[1].joint_angles[elbow]), passes

    searched, error, passes = track(True)
    assert len(passes) == 2  # refined again after the search
    assert searched.diagnostics["chain_search_after_refinement"]["l_upper_arm"]["taken"]
    assert searched.diagnostics["refinement_iterations"] == sum(passes)
    assert error < 0.1
    kept, error, passes = track(False)
    assert len(passes) == 1
    assert "chain_search_after_refinement" not in kept.diagnostics
    np.testing.assert_allclose(error, 0.5, atol=1e-9)


def test_articulated_flow_smoothness_applies_to_bodies_only(running_track, monkeypatch):
    import cuetrack.cues.flow as flow_module

    used, fades = [], []
    compute_flow = flow_module.compute_flow

    def recording(*args, **kwargs):
        used.append(kwargs["config"].smoothness_weight)
        fades.append(kwargs["config"].boundary_data_px)
        return compute_flow(*args, **kwargs)

    monkeypatch.setattr(flow_module, "compute_flow", recording)
    scene, _ = running_track
    config = dataclasses.replace(TrackerConfig().with_cues("flow"), articulated_flow_smoothness=50.0)
    tracker = Tracker(scene.target.model, list(scene.cameras)[:1], config)
    tracker.start(render_frame(scene, 0).images[:1], scene.target.poses[0])
    tracker.step(render_frame(scene, 1).images[:1])
    tracker.close()
    assert used and set(used) == {50.0}  # one flow per segment chain, all with the body's alpha
    assert TrackerConfig().flow.smoothness_weight != 50.0  # rigid models keep the flow's own
    # the data term's fade at the mask edge: the body's own value (off), not the rigid default
    assert set(fades) == {0.0} and TrackerConfig().flow.boundary_data_px > 0
    with pytest.raises(ConfigError, match="articulated_flow_smoothness"):
        TrackerConfig(articulated_flow_smoothness=-1.0)
    with pytest.raises(ConfigError, match="articulated_flow_boundary_data_px"):
        TrackerConfig(articulated_flow_boundary_data_px=float("nan"))


def test_sift_pose_seeds_the_flow_of_a_body_only_when_asked(running_track, monkeypatch):
    scene, _ = running_track
    seeds = []
    flow_correspondences = Tracker._flow_correspondences

    def recording(self, grey, guess=None, images=None):
        seeds.append(guess)
        return flow_correspondences(self, grey, guess, images)

    monkeypatch.setattr(Tracker, "_flow_correspondences", recording)
    for seeded in (False, True):
        config = dataclasses.replace(TrackerConfig(), articulated_sift_guess=seeded, min_sift_for_flow_guess=4)
        tracker = Tracker(scene.target.model, list(scene.cameras), config)
        tracker.start(render_frame(scene, 0).images, scene.target.poses[0])
        result = tracker.step(render_frame(scene, 1).images)
        tracker.close()
        assert result.diagnostics["cues"]["sift"]["count"] >= 4
        assert (seeds[-1] is not None) == seeded


def test_flow_groups_split_a_body_into_its_core_and_chains():
    tree = build_body_model().tree
    names = [s.name for s in tree.segments]
    group = dict(zip(names, flow_groups(tree, "chains")))
    assert group["pelvis"] == group["torso"]
    assert group["l_upper_arm"] == group["l_forearm"] != group["r_upper_arm"] == group["r_forearm"]
    assert group["l_thigh"] == group["l_shin"] == group["l_foot"] != group["r_thigh"]
    limbs = ["pelvis", "head", "l_upper_arm", "r_upper_arm", "l_thigh", "r_thigh"]
    assert len({group[n] for n in limbs}) == 6 == len(set(group.values()))
    assert list(flow_groups(tree, "segments")) == list(range(len(names)))
    assert not flow_groups(tree, "none").any()
    # a serial chain: the root alone, and everything hanging from it
    axis, point = np.array([0.0, 0.0, 1.0]), np.zeros(3)
    chain = KinematicTree([Joint(f"j{i}", i - 1, axis, point) for i in range(3)])
    assert list(segment_parents(chain)) == [-1, 0, 1, 2]
    assert list(flow_groups(chain, "chains")) == [0, 1, 1, 1]


def test_grouped_flow_smooths_within_each_group(running_track, monkeypatch):
    import cuetrack.cues.flow as flow_module

    calls = []
    compute_flow = flow_module.compute_flow

    def recording(*args, **kwargs):
        result = compute_flow(*args, **kwargs)
        calls.append((kwargs["mask"].copy(), kwargs.get("initial_flow"), result))
        return result

    monkeypatch.setattr(flow_module, "compute_flow", recording)
    scene, _ = running_track
    model, camera = scene.target.model, next(iter(scene.cameras))
    config = dataclasses.replace(TrackerConfig().with_cues("flow"), articulated_flow_groups="chains", **AS_GIVEN)
    tracker = Tracker(model, [camera], config)
    tracker.start(render_frame(scene, 0).images[:1], scene.target.poses[0])
    result = tracker.step(render_frame(scene, 1).images[:1])
    tracker.close()
    render = render_tracking(model, scene.target.poses[0], camera, roi=None, compute_sdf=False)
    pixel_groups = np.where(render.mask, flow_groups(model.tree, "chains")[np.maximum(render.segment_ids, 0)], -1)
    # first the whole silhouette (articulated_flow_group_seed), then one flow per group from it
    (whole_mask, _, whole), groups = calls[0], calls[1:]
    np.testing.assert_array_equal(whole_mask, render.mask)
    masks = [m for m, _, _ in groups]
    assert len(masks) >= 4
    assert sum(m.astype(int) for m in masks).max() == 1  # disjoint
    for m in masks:
        assert len(np.unique(pixel_groups[m])) == 1 and pixel_groups[m][0] >= 0  # one group each
    covered = np.logical_or.reduce(masks)
    assert np.count_nonzero(covered) >= 0.95 * np.count_nonzero(render.mask)
    seed = np.nan_to_num(whole.full_flow(fill=0.0))
    for _, start, _ in groups:
        np.testing.assert_allclose(start, seed)
    assert result.diagnostics["cues"]["flow"]["count"] > 50
    with pytest.raises(ConfigError, match="articulated_flow_groups"):
        TrackerConfig(articulated_flow_groups="limbs")


def _arm_flow_error(scene, config, step: int) -> tuple[float, float]:
    """Median endpoint error (px) of the flow correspondences on the arms, one step of ``step``
    frames from the true pose, 2 cameras; and the median true motion (px) of those points."""
    captured = []
    original = Tracker._flow_correspondences

    def capture(self, grey, guess=None, images=None):
        captured.append(original(self, grey, guess, images))
        return captured[-1]

    model, cameras = scene.target.model, list(scene.cameras)[:2]
    tree, truth = model.tree, scene.target.poses
    names = [s.name for s in tree.segments]
    arms = [names.index(n) for n in ("l_upper_arm", "l_forearm", "r_upper_arm", "r_forearm")]
    tracker = Tracker(model, cameras, config)
    tracker._flow_correspondences = capture.__get__(tracker)
    tracker.start(render_frame(scene, 0).images[:2], truth[0])
    tracker.step(render_frame(scene, step).images[:2])
    tracker.close()
    errors, motions = [], []
    for corr in captured[0]:
        on_arm = np.isin(corr.segment_ids, arms)
        points, segments = corr.points_model[on_arm], corr.segment_ids[on_arm]
        target = cameras[corr.camera_index].project(tree.posed_points(truth[step], points, segments))
        start = cameras[corr.camera_index].project(tree.posed_points(truth[0], points, segments))
        errors.append(np.linalg.norm(corr.pixels[on_arm] - target, axis=1))
        motions.append(np.linalg.norm(target - start, axis=1))
    return float(np.median(np.concatenate(errors))), float(np.median(np.concatenate(motions)))


@pytest.fixture(scope="module")
def running_fast_step():
    """Frames 0 and 5 of running-4cam at 400x300: one 24 fps step."""
    return build_preset("running-4cam", frames=6, size=(400, 300))


def test_seeded_group_flows_reach_a_fast_arm(running_fast_step):
    """Five 120 fps frames in one step (24 fps): an arm's own flow pyramid, cut short by its
    small ROI, misses most of the swing; started from the whole silhouette's flow it does not."""
    scene = running_fast_step
    config = dataclasses.replace(TrackerConfig().with_cues("flow"), **AS_GIVEN)
    seeded, motion = _arm_flow_error(scene, config, 5)
    alone, _ = _arm_flow_error(scene, dataclasses.replace(config, articulated_flow_group_seed=False), 5)
    # measured: true motion 14.5 px, seeded 3.5 px, alone 17.5 px
    assert motion > 8.0
    assert seeded < 0.4 * motion and seeded < 0.5 * alone


def test_articulated_defaults_apply_to_bodies_only(running_track):
    from cuetrack.synth.objects import occluder_box

    scene, _ = running_track
    camera = next(iter(scene.cameras))
    config = dataclasses.replace(TrackerConfig(), motion_model=0.25, articulated_motion_model=0.75)
    body = Tracker(scene.target.model, [camera], config)
    rigid = Tracker(occluder_box(), [camera], config)
    render = render_tracking(scene.target.model, scene.target.poses[0], camera, compute_sdf=False)
    assert body._motion_factor() == 0.75 and rigid._motion_factor() == 0.25
    # a rigid model tracked without a motion cue takes region_only_motion_model; a body does not
    region_only = dataclasses.replace(config.with_cues("region"), region_only_motion_model=0.5)
    rigid_region = Tracker(occluder_box(), [camera], region_only)
    body_region = Tracker(scene.target.model, [camera], region_only)
    assert rigid_region._motion_factor() == 0.5 and body_region._motion_factor() == 0.75
    rigid_region.close()
    body_region.close()
    assert body._region_config(0, render).prior_relative_curvature
    assert not rigid._region_config(0, render).prior_relative_curvature
    assert body._region_config(0, render).min_part_width_px == config.articulated_min_part_width_px > 0
    assert rigid._region_config(0, render).min_part_width_px == config.region.min_part_width_px == 0
    # bodies keep the level set whatever region.method says, unless asked
    lines = dataclasses.replace(config, region=dataclasses.replace(config.region, method="lines"))
    assert TrackerConfig().region_for_silhouette(900, True).method == "level_set"
    assert lines.region_for_silhouette(900, True).method == "level_set"
    assert lines.region_for_silhouette(900, False).method == "lines"
    assert dataclasses.replace(lines, articulated_region_method="").region_for_silhouette(900, True).method == "lines"
    body.close()
    rigid.close()
    with pytest.raises(ConfigError, match="articulated_region_method"):
        TrackerConfig(articulated_region_method="snake")
    with pytest.raises(ConfigError, match="articulated_motion_model"):
        TrackerConfig(articulated_motion_model=1.5)
    with pytest.raises(ConfigError, match="region_only_motion_model"):
        TrackerConfig(region_only_motion_model=-0.5)
    with pytest.raises(ConfigError, match="articulated_min_part_width_px"):
        TrackerConfig(articulated_min_part_width_px=float("nan"))


def test_chain_joints_of_a_body():
    """Each limb's search moves its own joints only, parents first; the spine stays with the core."""
    from cuetrack.cues.chain_search import chain_joints

    tree = build_body_model().tree
    groups = flow_groups(tree, "chains")
    names = [s.name for s in tree.segments]
    joint_names = {
        names[int(np.flatnonzero(groups == g)[0])]: [tree.joints[j].name for j in chain_joints(tree, groups, g)]
        for g in range(1, groups.max() + 1)
    }
    assert joint_names["l_upper_arm"] == ["l_shoulder_flex", "l_shoulder_abd", "l_shoulder_twist", "l_elbow"]
    assert joint_names["r_thigh"][:3] == ["r_hip_flex", "r_hip_abd", "r_hip_twist"]
    assert set(joint_names["r_thigh"][3:]) == {"r_knee", "r_ankle_flex", "r_ankle_inv"}
    assert joint_names["head"] == ["neck_flex", "neck_bend", "neck_twist"]
    assert not any(n.startswith("spine") for joints in joint_names.values() for n in joints)


def test_chain_search_finds_a_fast_arm(running_fast_step):
    """One 24 fps step (five 120 fps frames): from the arm's angles of frame 0, with the rest of
    the body at frame 5, the photometric search ends at frame 5's arm, which is cheaper than the
    start."""
    import sys
    from pathlib import Path

    from cuetrack.cues.chain_search import (
        ChainCost,
        ChainSearchConfig,
        chain_joints,
        chain_samples,
        search_chain,
        smooth_for_search,
    )
    from cuetrack.tracking.tracker import to_grey

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from bench_table2 import limb_vertex_errors

    scene = running_fast_step
    model, truth = scene.target.model, scene.target.poses
    tree, cameras = model.tree, list(scene.cameras)[:2]
    config = ChainSearchConfig()
    groups = flow_groups(tree, "chains")
    group = groups[[s.name for s in tree.segments].index("l_upper_arm")]
    joints = chain_joints(tree, groups, group)
    frame0 = [smooth_for_search(to_grey(im), config) for im in render_frame(scene, 0).images[:2]]
    frame5 = [smooth_for_search(to_grey(im), config) for im in render_frame(scene, 5).images[:2]]
    renders = [render_tracking(model, truth[0], camera) for camera in cameras]
    samples = chain_samples(renders, frame0, np.flatnonzero(groups == group), config)
    assert 0 < max(len(v) for v in samples.values.values()) <= config.max_samples
    angles = truth[5].joint_angles.copy()
    angles[joints] = truth[0].joint_angles[joints]
    cost = ChainCost(tree, Pose(truth[5].object2world, angles), joints, cameras, samples, frame5, config)
    result = search_chain(cost, {"prediction": truth[0].joint_angles[joints]}, config)
    start_error = limb_vertex_errors(model, cost.pose(truth[0].joint_angles[joints]), truth[5])["l_arm"]
    end_error = limb_vertex_errors(model, cost.pose(result.angles), truth[5])["l_arm"]
    # measured: 7.4 cm -> 2.6 cm (the rest is the shoulder twist of a nearly straight arm,
    # which the tracker's refinement removes), cost 17.9 -> 4.1 (the true angles: 3.9)
    assert start_error > 0.05
    assert end_error < 0.5 * start_error
    assert result.cost < 0.3 * result.candidate_costs["prediction"]
    assert result.cost <= cost(truth[5].joint_angles[joints]) * 1.15
    # the coarse-to-fine variant (coarse_sigma) ends no worse on the fine cost
    coarse_config = ChainSearchConfig(coarse_sigma=3.0)
    coarse_t = [smooth_for_search(f, coarse_config, 3.0) for f in frame0]
    coarse_next = [smooth_for_search(f, coarse_config, 3.0) for f in frame5]
    coarse_samples = chain_samples(renders, coarse_t, np.flatnonzero(groups == group), coarse_config)
    coarse = ChainCost(tree, cost.pose(truth[5].joint_angles[joints]), joints, cameras, coarse_samples,
                       coarse_next, coarse_config)
    both = search_chain(cost, {"prediction": truth[0].joint_angles[joints]}, coarse_config, coarse)
    assert both.cost <= result.cost + 1e-9
    assert limb_vertex_errors(model, cost.pose(both.angles), truth[5])["l_arm"] < 0.5 * start_error
    with pytest.raises(ConfigError, match="final_step_deg"):
        ChainSearchConfig(initial_step_deg=1.0, final_step_deg=2.0)
    with pytest.raises(ConfigError, match="coarse_sigma"):
        ChainSearchConfig(coarse_sigma=-1.0)
    with pytest.raises(ConfigError, match="truncation"):
        ChainSearchConfig(truncation=0.0)


def test_first_segment_search_moves_the_upper_arm_on_its_own_samples(running_fast_step):
    """``chain_search.proximal_first``: the first stage searches the shoulder's joints on the
    upper arm's samples alone and brings the upper arm to frame 5's; a one-segment chain (the
    head) has no such stage; the search with it ends no worse than without."""
    from cuetrack.cues.chain_search import (
        ChainCost,
        ChainSearchConfig,
        _compass,
        chain_joints,
        chain_samples,
        first_segment_cost,
        search_chain,
        smooth_for_search,
    )
    from cuetrack.tracking.tracker import to_grey

    scene = running_fast_step
    model, truth = scene.target.model, scene.target.poses
    tree, cameras = model.tree, list(scene.cameras)[:2]
    names = [s.name for s in tree.segments]
    config = ChainSearchConfig()
    groups = flow_groups(tree, "chains")
    frame0 = [smooth_for_search(to_grey(im), config) for im in render_frame(scene, 0).images[:2]]
    frame5 = [smooth_for_search(to_grey(im), config) for im in render_frame(scene, 5).images[:2]]
    renders = [render_tracking(model, truth[0], camera) for camera in cameras]

    def chain_cost(segment_name):
        group = groups[names.index(segment_name)]
        joints = chain_joints(tree, groups, group)
        samples = chain_samples(renders, frame0, np.flatnonzero(groups == group), config)
        angles = truth[5].joint_angles.copy()
        angles[joints] = truth[0].joint_angles[joints]
        base = Pose(truth[5].object2world, angles)
        return ChainCost(tree, base, joints, cameras, samples, frame5, config), joints

    cost, joints = chain_cost("l_upper_arm")
    start = truth[0].joint_angles[joints]
    first, positions = first_segment_cost(cost, start)
    assert [tree.joints[j].name for j in first.joints] == ["l_shoulder_flex", "l_shoulder_abd", "l_shoulder_twist"]
    assert positions.tolist() == [0, 1, 2]
    upper = names.index("l_upper_arm")
    assert all(np.all(s == upper) for s in first.samples.segments.values())
    assert first.samples.count == sum(np.count_nonzero(s == upper) for s in cost.samples.segments.values())

    def upper_arm_error(pose):
        index = np.flatnonzero(model.vertex_segments == upper)
        posed = tree.posed_points(pose, model.vertices[index], model.vertex_segments[index])
        true = tree.posed_points(truth[5], model.vertices[index], model.vertex_segments[index])
        return float(np.linalg.norm(posed - true, axis=1).mean())

    end, _ = _compass(first, start[positions], first(start[positions]), np.radians(16), np.radians(0.7))
    searched = start.copy()
    searched[positions] = end
    before, after = upper_arm_error(cost.pose(start)), upper_arm_error(cost.pose(searched))
    # measured: 1.8 cm -> 0.3 cm
    assert before > 0.01
    assert after < 0.3 * before
    plain = search_chain(cost, {"prediction": start}, dataclasses.replace(config, proximal_first=False))
    staged = search_chain(cost, {"prediction": start}, config)
    assert staged.cost <= plain.cost + 1e-9 and staged.evaluations > plain.evaluations
    head, head_joints = chain_cost("head")
    assert first_segment_cost(head, truth[0].joint_angles[head_joints]) is None


def test_searched_limb_keeps_its_flow_correspondences_moved_to_the_searched_pose(running_fast_step):
    """``chain_search.retarget_flow``: a searched limb's flow correspondences point where the
    searched angles project their model points; other segments' stay as they were."""
    from cuetrack.correspondences import Correspondences

    scene = running_fast_step
    model, camera = scene.target.model, scene.cameras[0]
    tracker = Tracker(model, [camera], TrackerConfig())
    names = [segment.name for segment in model.tree.segments]
    forearm, torso = names.index("l_forearm"), names.index("torso")
    on_forearm = np.flatnonzero(model.vertex_segments == forearm)[:5]
    on_torso = np.flatnonzero(model.vertex_segments == torso)[:5]
    rows = np.r_[on_forearm, on_torso]
    flow = Correspondences(
        0, np.zeros((10, 2)), model.vertices[rows], model.vertex_segments[rows],
        np.linspace(0.5, 1.0, 10), cue="flow",
    )
    searched = scene.target.poses[0].copy()
    searched.joint_angles[model.tree.joint_index("l_elbow")] += np.radians(30)
    moved = tracker._retargeted(flow, searched, [forearm])
    expected = camera.project(model.tree.posed_points(searched, model.vertices[on_forearm], model.vertex_segments[on_forearm]))
    np.testing.assert_allclose(moved.pixels[:5], expected, atol=1e-9)
    np.testing.assert_array_equal(moved.pixels[5:], 0.0)
    np.testing.assert_array_equal(moved.weights, flow.weights)
    tracker.close()


def test_tracker_chain_search_recovers_fast_limbs(running_fast_step):
    """One 24 fps step from the true pose, all cues: without the search the left arm and the
    right leg stay behind by most of their motion; with it, every limb ends within 5 cm, and
    the searched limbs are those that moved."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from bench_table2 import limb_vertex_errors

    scene = running_fast_step
    model, truth, cameras = scene.target.model, scene.target.poses, list(scene.cameras)[:2]
    frame0, frame5 = render_frame(scene, 0).images[:2], render_frame(scene, 5).images[:2]
    errors, reports = {}, {}
    for search in (True, False):
        config = dataclasses.replace(TrackerConfig(), articulated_chain_search=search, **AS_GIVEN)
        tracker = Tracker(model, cameras, config)
        tracker.start(frame0, truth[0])
        result = tracker.step(frame5)
        tracker.close()
        errors[search] = limb_vertex_errors(model, result.pose, truth[5])
        reports[search] = result.diagnostics.get("chain_search")
        assert "chain_search" in result.diagnostics["timings_ms"]
    # measured (cm) with the search: l_arm 1.8, r_arm 1.6, l_leg 0.4, r_leg 0.6;
    # without: 7.9, 1.4, 0.5, 8.1; shifts (px) of the searched limbs 11.3 and 6.7
    assert errors[False]["l_arm"] > 0.06 and errors[False]["r_leg"] > 0.06
    assert max(errors[True].values()) < 0.05
    assert errors[True]["l_arm"] < 0.3 * errors[False]["l_arm"]
    assert errors[True]["r_leg"] < 0.3 * errors[False]["r_leg"]
    assert reports[False] is None
    assert reports[True]["l_upper_arm"]["taken"] and reports[True]["r_thigh"]["taken"]
    assert reports[True]["r_thigh"]["shift_px"] > 3
    assert reports[True]["l_thigh"]["shift_px"] < 2  # the left leg barely moves (0.4 px)
