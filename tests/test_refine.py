"""Region-only refinement of a rough pose on one frame, and the tracker's initial refinement."""

import json
from pathlib import Path

import numpy as np
import pytest

from cuetrack.camera import Camera
from cuetrack.cli import main
from cuetrack.errors import ConfigError, InputError
from cuetrack.eval.experiments import perturbed_pose
from cuetrack.geometry.chain import Pose
from cuetrack.geometry.twist import exp_twist
from cuetrack.io.inputs import read_image
from cuetrack.io.rbot import object3d_pose
from cuetrack.io.sequence import open_sequence
from cuetrack.model import load_mesh
from cuetrack.model.body import build_body_model
from cuetrack.model.mesh import Model
from cuetrack.synth import write_preset
from cuetrack.tracking.config import TrackerConfig
from cuetrack.tracking.refine import (
    largest_segment_motion,
    mean_vertex_motion,
    pyramid_scales,
    refine_initial_pose,
    refine_pose,
    search_starts,
)
from cuetrack.tracking.run import build_config, track_sequence
from cuetrack.tracking.tracker import Tracker, pose_error

SQUIRREL = Path(__file__).resolve().parents[2] / "shared" / "data" / "rbot-squirrel-demo"


@pytest.fixture(scope="module")
def teabox(tmp_path_factory):
    """Frames 0-1 of teabox-fast at 320x240 (stereo; the box is about 70 px across)."""
    path = tmp_path_factory.mktemp("seq") / "teabox"
    write_preset("teabox-fast", path, seed=0, frames=2, size=(320, 240), progress=False)
    return open_sequence(path)


def _error_percent(sequence, pose) -> float:
    model = sequence.model
    return 100 * mean_vertex_motion(model, pose, sequence.gt_poses[0]) / model.diameter


def test_largest_segment_motion_sees_one_limb_that_the_mean_hides(teabox):
    body = build_body_model()
    rest = Pose(np.eye(4), np.zeros(body.tree.num_joints))
    bent = rest.copy()
    bent.joint_angles[body.tree.joint_index("l_elbow")] = np.radians(20)
    forearm = [segment.name for segment in body.tree.segments].index("l_forearm")
    on_forearm = body.vertex_segments == forearm
    moved = np.linalg.norm(body.posed_vertices(bent) - body.posed_vertices(rest), axis=1)
    # the forearm (and nothing else) moves: its mean displacement is the largest
    assert moved[~on_forearm].max() < 1e-9
    assert largest_segment_motion(body, rest, bent) == pytest.approx(moved[on_forearm].mean(), rel=1e-9)
    assert largest_segment_motion(body, rest, bent) > 5 * mean_vertex_motion(body, rest, bent)
    # a rigid model: the mean vertex motion
    turned = Pose(teabox.gt_poses[0].object2world @ exp_twist(np.r_[0, 0, 0, 0.01, 0, 0]))
    assert largest_segment_motion(teabox.model, teabox.gt_poses[0], turned) == pytest.approx(
        mean_vertex_motion(teabox.model, teabox.gt_poses[0], turned)
    )


def test_coarse_to_fine_refinement_recovers_a_pose_one_scale_does_not(teabox):
    start = perturbed_pose(teabox.gt_poses[0], 8, teabox.model)  # the paper's θ = 8: 12 % of the diameter
    assert _error_percent(teabox, start) > 10
    config = TrackerConfig()
    assert pyramid_scales(teabox.model, teabox.cameras, start, config.initial_refinement_min_size_px) == (0.5, 1.0)
    refined = refine_initial_pose(teabox.model, teabox.cameras, teabox.images(0), start, config)
    # measured 1.5 % (1/2 then full size); one scale ends at 10.6 %
    assert refined.converged and _error_percent(teabox, refined.pose) < 2.5
    assert refined.scales == (0.5, 1.0) and set(refined.scale_of_round) == {0.5, 1.0}
    assert len(refined.poses) == refined.rounds == len(refined.motion_mm) == len(refined.agreement)
    assert refined.agreement[-1] > 0.9
    one_scale = refine_pose(teabox.model, teabox.cameras, teabox.images(0), start, config, max_rounds=30)
    assert _error_percent(teabox, one_scale.pose) > 5


def test_coarse_to_fine_refinement_with_contour_lines(teabox):
    """``region.method="lines"``: the rounds learn the lines' densities anew from their own
    silhouettes, so a start 12 % of the diameter off still comes in (measured 2.2 %, the level
    set 1.5 %; one scale 8.4 %)."""
    start = perturbed_pose(teabox.gt_poses[0], 8, teabox.model)
    config = build_config(None, ["region.method=lines"], "region")
    refined = refine_initial_pose(teabox.model, teabox.cameras, teabox.images(0), start, config)
    assert _error_percent(teabox, refined.pose) < 3.0


def test_search_turns_and_shifts_the_start_along_the_camera_axes_and_keeps_the_best_agreement(teabox):
    pose, camera = teabox.gt_poses[0], teabox.cameras[0]
    starts = search_starts(teabox.model, pose, camera, 10.0, 0.15)
    assert len(starts) == 12
    centre = pose.object2world[:3, :3] @ teabox.model.center + pose.object2world[:3, 3]
    axes = set()
    for start in starts[:6]:
        assert pose_error(start, pose)[0] == pytest.approx(10.0)
        assert np.allclose(start.object2world[:3, :3] @ teabox.model.center + start.object2world[:3, 3], centre)
        # the turn's axis in the camera frame is one of the camera's axes
        world2camera = camera.world2camera[:3, :3]
        relative = world2camera @ start.object2world[:3, :3] @ pose.object2world[:3, :3].T @ world2camera.T
        axis = np.array([relative[2, 1] - relative[1, 2], relative[0, 2] - relative[2, 0], relative[1, 0] - relative[0, 1]])
        axes.add(tuple(np.round(axis / np.linalg.norm(axis)).astype(int)))
    assert len(axes) == 6
    shifts = set()
    for start in starts[6:]:
        assert np.allclose(start.object2world[:3, :3], pose.object2world[:3, :3])
        moved = camera.world2camera[:3, :3] @ (start.object2world[:3, 3] - pose.object2world[:3, 3])
        assert np.linalg.norm(moved) == pytest.approx(0.15 * teabox.model.diameter)
        shifts.add(tuple(np.round(moved / np.linalg.norm(moved)).astype(int)))
    assert len(shifts) == 6
    assert len(search_starts(teabox.model, pose, camera, 0.0, 0.15)) == 6
    start = perturbed_pose(pose, 3, teabox.model)
    config = TrackerConfig(initial_refinement_search_below=1.0)  # always search
    searched = refine_initial_pose(teabox.model, teabox.cameras, teabox.images(0), start, config)
    plain = refine_initial_pose(
        teabox.model, teabox.cameras, teabox.images(0), start, TrackerConfig(initial_refinement_search_below=0)
    )
    assert searched.starts == 14 and plain.starts == 2  # coarse to fine, one scale, 12 search starts
    assert searched.agreement[-1] >= plain.agreement[-1]


def test_tracker_start_refines_a_rough_pose_and_reports_it(teabox):
    start = perturbed_pose(teabox.gt_poses[0], 5, teabox.model)
    # the cameras as given (the 320x240 box would be upsampled, with one more pyramid scale)
    config = TrackerConfig(initial_refinement=True, small_object_size_px=0.0)
    tracker = Tracker(teabox.model, teabox.cameras, config)
    result = tracker.start(teabox.images(0), start)
    assert _error_percent(teabox, result.pose) < 2.5 < _error_percent(teabox, start)
    info = result.diagnostics["initial_refinement"]
    assert info["converged"] and info["rounds"] > 1 and info["scales"] == [0.5, 1.0] and info["starts"] >= 1
    assert info["vertex_change_mm"] > 5 and info["agreement"] > 0.9
    # the tracker goes on from the refined pose
    assert tracker.pose is result.pose
    step = tracker.step(teabox.images(1))
    assert pose_error(step.pose, teabox.gt_poses[1])[1] < 0.01
    # refine=False (a resumed run) keeps the given pose
    kept = Tracker(teabox.model, teabox.cameras, config).start(teabox.images(0), start, refine=False)
    assert kept.pose is start and "initial_refinement" not in kept.diagnostics


def test_run_with_refine_initial_writes_the_refined_first_pose(teabox, tmp_path):
    start = perturbed_pose(teabox.gt_poses[0], 5, teabox.model)
    teabox.meta["initial_pose"] = {"T_world_object": start.object2world.tolist()}
    try:
        config = build_config(None, [], "region", refine_initial=True)
        assert config.initial_refinement
        track_sequence(teabox, tmp_path, config, overlays=False, progress=False)
    finally:
        del teabox.meta["initial_pose"]
    first_pose = json.loads((tmp_path / "poses.jsonl").read_text().splitlines()[0])
    assert _error_percent(teabox, Pose(np.array(first_pose["T_world_object"]))) < 2.5
    first_diag = json.loads((tmp_path / "diagnostics.jsonl").read_text().splitlines()[0])
    assert first_diag["status"] == "initial" and first_diag["initial_refinement"]["converged"]
    # the CLI flag: the sequence's own initial pose (the truth) is refined too, and stays put
    out = tmp_path / "cli"
    assert main(["track", str(teabox.path), "--out", str(out), "--cues", "region", "--refine-initial",
                 "--no-overlays", "--quiet"]) == 0
    first_diag = json.loads((out / "diagnostics.jsonl").read_text().splitlines()[0])
    assert first_diag["initial_refinement"]["vertex_change_mm"] < 3.0


def test_refinement_rejects_bad_input(teabox):
    images, pose = teabox.images(0), teabox.gt_poses[0]
    with pytest.raises(InputError, match="expected 2 images"):
        refine_pose(teabox.model, teabox.cameras, images[:1], pose)
    with pytest.raises(InputError, match="expected a 320x240 image"):
        refine_pose(teabox.model, teabox.cameras, [images[0][:100], images[1]], pose)
    with pytest.raises(ConfigError, match="scales in"):
        refine_pose(teabox.model, teabox.cameras, images, pose, scales=(0.0, 1.0))
    with pytest.raises(InputError, match="expected a Pose"):
        refine_pose(teabox.model, teabox.cameras, images, np.eye(4))
    with pytest.raises(InputError, match="finite"):
        Pose(np.full((4, 4), np.nan))
    with pytest.raises(ConfigError, match="region cue"):
        TrackerConfig(initial_refinement=True, cues=("flow", "sift"))
    with pytest.raises(ConfigError, match="initial_refinement_min_size_px"):
        TrackerConfig(initial_refinement_min_size_px=0)
    with pytest.raises(ConfigError, match="initial_refinement_rounds"):
        TrackerConfig(initial_refinement_rounds=0)


def test_object3d_pose_follows_rbot_conventions():
    vertices = np.array([[0.0, 0.0, 0.0], [2.0, 4.0, 6.0]])  # bounding-box centre (1, 2, 3)
    pose = object3d_pose((0.1, 0.2, 0.3), (0, 0, 0), vertices)
    assert np.allclose(pose[:3, :3], np.eye(3)) and np.allclose(pose[:3, 3], [0.1 - 1, 0.2 - 2, 0.3 - 3])
    # Rx(90) maps y to z; the rotations compose as Rx Ry Rz
    rx = object3d_pose((0, 0, 0), (90, 0, 0), np.zeros((1, 3)))[:3, :3]
    assert np.allclose(rx @ [0, 1, 0], [0, 0, 1])
    ry = object3d_pose((0, 0, 0), (0, 90, 0), np.zeros((1, 3)))[:3, :3]
    assert np.allclose(ry @ [0, 0, 1], [1, 0, 0])
    both = object3d_pose((0, 0, 0), (90, 90, 0), np.zeros((1, 3)))[:3, :3]
    assert np.allclose(both, rx @ ry)
    with pytest.raises(InputError, match="finite"):
        object3d_pose((0, 0, np.nan), (0, 0, 0), vertices)


@pytest.mark.skipif(not SQUIRREL.exists(), reason="shared data not present")
def test_real_rbot_frame_refinement_converges_from_rbot_start_and_from_perturbed_ones():
    image = read_image(SQUIRREL / "frame.png")
    mesh = load_mesh(SQUIRREL / "squirrel_demo_low.obj", scale=0.001)
    model = Model(mesh.vertices - 0.5 * (mesh.vertices.min(0) + mesh.vertices.max(0)), mesh.faces)
    camera = Camera("rbot", 640, 512, np.array([[650.048, 0, 324.328], [0, 647.183, 257.323], [0, 0, 1.0]]))
    start = Pose(object3d_pose((0.015, -0.035, 0.515), (55, -20, 205), model.vertices))
    config = TrackerConfig()
    reference = refine_initial_pose(model, [camera], [image], start, config)
    # RBOT's hand-set start is 15 deg and 45 mm (mean vertex) off; the segmentation then agrees
    # with the silhouette (measured IoU 0.98)
    assert reference.converged and reference.agreement[-1] > 0.95
    assert pose_error(reference.pose, start)[0] > 10
    rng = np.random.default_rng(3)
    for _ in range(2):
        axis, shift = rng.normal(size=3), rng.normal(size=3)
        # 5 deg about a random axis and 10 mm in a random direction
        moved = start.object2world @ exp_twist(np.r_[0, 0, 0, np.radians(5) * axis / np.linalg.norm(axis)])
        moved[:3, 3] += 0.01 * shift / np.linalg.norm(shift)
        again = refine_initial_pose(model, [camera], [image], Pose(moved), config)
        rotation, translation = pose_error(again.pose, reference.pose)
        # measured with these perturbations: 110 of 110 starts within 2 deg / 5 mm of the reference
        assert rotation < 1.0 and translation < 0.003

