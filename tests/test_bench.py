"""Benchmark suite: experiment registry, resume, crash recording, Dask vs one process, reports."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cuetrack.errors import ConfigError, InputError
from cuetrack.eval.bench import RunOutcome, build_suite, execute_runs, run_bench
from cuetrack.eval.experiments import (
    SCALES,
    TIMING_KEYS,
    Experiment,
    RunSpec,
    SteppedSequence,
    available_presets,
    paper_experiments,
    perturbation_twist,
    perturbed_pose,
    rbot_experiments,
)
from cuetrack.eval.html import Document
from cuetrack.model.mesh import Model

# One run per experiment at 160x120 and 4-6 frames keeps the whole suite to seconds.
TINY = replace(SCALES["tiny"], subset=1)


def _strip_timings(result: dict) -> dict:
    out = {k: v for k, v in result.items() if k not in TIMING_KEYS and k != "sequence_dir"}
    return out


@pytest.fixture(scope="module")
def tiny_bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    result = run_bench("paper", out, scale=TINY, progress=False)
    return out, result


# -- registry -------------------------------------------------------------------------------
def test_paper_registry_covers_the_experiments():
    experiments = {e.key: e for e in paper_experiments("full")}
    for key in (
        "fig5",
        "fig6",
        "fig7",
        "table1",
        "turntable",
        "occlusion",
        "table2",
        "fig14",
        "scaling",
    ):
        assert key in experiments
    assert {s.group["cues"] for s in experiments["fig5"].runs} == {
        "region",
        "flow",
        "sift",
        "region+flow",
        "region+sift",
        "flow+sift",
        "all",
    }
    table1 = experiments["table1"].runs
    assert len(table1) == 20
    assert {s.group["noise"] for s in table1} == {0, 20, 40, 60, 80}
    assert all(s.synth["noise"] == s.group["noise"] for s in table1)
    assert [
        s.group["theta"] for s in experiments["fig6"].runs if s.group["object"] == "textured"
    ] == list(range(1, 41))
    turntable = {s.group["case"]: s for s in experiments["turntable"].runs}
    assert turntable["teapot-noise"].synth["uniform_noise"] == 0.5
    occlusion = {s.occlusion_detection for s in experiments["occlusion"].runs}
    assert occlusion == {True, False}
    # articulated experiments follow the presets that exist
    assert experiments["table2"].available == ("running-4cam" in available_presets())
    # run ids are unique within the suite, except the points the scaling sweeps share
    ids = [s.run_id for e in experiments.values() if e.key != "scaling" for s in e.runs]
    assert len(ids) == len(set(ids))
    scaling = experiments["scaling"].runs
    assert {s.group["sweep"] for s in scaling} == {"size", "cameras", "faces", "dof"}
    assert all(s.kind == "scaling" and s.cues == ("region", "flow", "sift") for s in scaling)
    computations = {}
    for s in scaling:
        assert computations.setdefault(s.run_id, s.computation()) == s.computation()
    assert len(computations) < len(scaling)  # the base rigid point runs once
    sizes = [s.synth["size"] for s in scaling if s.group["sweep"] == "size"]
    assert sizes == ["320x240", "640x480", "1280x960"]
    # the faces sweep tracks the mesh as given; above the default max_faces also simplified
    faces = [(s.params["faces"], s.config) for s in scaling if s.group["sweep"] == "faces"]
    given = ("max_faces=0",)
    assert faces == [(None, given), (1000, given), (5000, given), (20000, given), (80000, given), (80000, ())]
    assert len({s.run_id for s in scaling if s.group["sweep"] == "faces"}) == 6


def test_run_id_and_sequence_key_follow_the_computation():
    a = RunSpec(
        "x", "a", preset="teabox-fast", synth={"seed": 0, "size": "160x120"}, cues=("region",)
    )
    b = replace(a, label="renamed", group={"k": 1})
    c = replace(a, synth={"seed": 1, "size": "160x120"})
    d = replace(a, cues=("region", "flow"))
    assert (
        a.run_id.split("-")[-1] == b.run_id.split("-")[-1]
    )  # label and group do not change the hash
    assert a.run_id != c.run_id and a.run_id != d.run_id
    assert a.sequence_key == d.sequence_key != c.sequence_key
    assert RunSpec.from_dict(json.loads(json.dumps(a.to_dict()))) == a
    with pytest.raises(ConfigError):
        RunSpec("x", "bad", kind="nope", preset="teabox-fast")
    with pytest.raises(ConfigError):
        RunSpec("x", "bad")


def test_quick_scale_is_smaller_than_full():
    quick = {s.run_id: s for e in paper_experiments("quick") for s in e.runs}
    full = {s.run_id: s for e in paper_experiments("full") for s in e.runs}
    assert all(s.synth["size"] == "320x240" for s in quick.values() if s.kind == "track")
    assert sum(s.cost for s in quick.values()) < 0.2 * sum(s.cost for s in full.values())


def test_subdivided_model_keeps_the_surface():
    import trimesh

    from cuetrack.eval.scaling import subdivide_model, subdivisions_for
    from cuetrack.synth.objects import tea_box

    model = tea_box(0)
    assert subdivisions_for(len(model.faces), None) == 1
    assert subdivisions_for(len(model.faces), 20000) == 7  # 432 * 49 = 21168 faces
    finer = subdivide_model(model, 3)
    assert len(finer.faces) == 9 * len(model.faces)
    coarse = trimesh.Trimesh(model.vertices, model.faces, process=False)
    fine = trimesh.Trimesh(finer.vertices, finer.faces, process=False)
    assert fine.area == pytest.approx(coarse.area, rel=1e-12)
    assert fine.volume == pytest.approx(coarse.volume, rel=1e-12)
    half = 0.5 * np.ptp(model.vertices, axis=0)  # every new vertex on the box's surface
    on_face = np.isclose(np.abs(finer.vertices - model.center), half, atol=1e-12).any(axis=1)
    assert on_face.all() and np.all(np.abs(finer.vertices - model.center) <= half + 1e-12)
    parents = np.repeat(np.arange(len(model.faces)), 9)  # same orientation as the parent
    np.testing.assert_allclose(fine.face_normals, coarse.face_normals[parents], atol=1e-9)
    assert finer.uv.min() >= model.uv.min() and finer.uv.max() <= model.uv.max()
    assert finer.diameter == model.diameter and finer.texture is model.texture
    sphere = trimesh.creation.icosphere(1)  # shared edges stay shared: still watertight
    split = subdivide_model(Model(sphere.vertices, sphere.faces), 4)
    closed = trimesh.Trimesh(split.vertices, split.faces, process=False)
    assert closed.is_watertight and closed.volume == pytest.approx(sphere.volume, rel=1e-12)


def test_frozen_joints_move_like_the_full_model():
    from cuetrack.eval.scaling import freeze_joints, joint_set, loglog_slope
    from cuetrack.geometry.chain import Pose
    from cuetrack.model.body import build_body_model

    body = build_body_model(resolution="low", colors=False)
    upper = joint_set(body, "upper")
    assert len(upper) == 14 and joint_set(body, "none") == []
    reduced = freeze_joints(body, upper)
    assert reduced.tree.joint_names == upper and reduced.tree.num_segments == body.tree.num_segments
    rng = np.random.default_rng(0)
    angles = np.zeros(body.tree.num_joints)
    index = [body.tree.joint_index(n) for n in upper]
    angles[index] = rng.uniform(-0.4, 0.4, len(index))
    place = np.eye(4)
    place[:3, 3] = (0.1, -0.2, 1.0)
    np.testing.assert_allclose(
        reduced.posed_vertices(Pose(place, angles[index])),
        body.posed_vertices(Pose(place, angles)),
        atol=1e-12,
    )
    rigid = freeze_joints(body, [])
    assert not rigid.is_articulated and rigid.tree.num_segments == 1
    assert loglog_slope([1, 2, 4], [3.0, 3.0 * 2**1.5, 3.0 * 4**1.5]) == pytest.approx(1.5)
    assert loglog_slope([2, 2], [1.0, 5.0]) is None


def test_perturbation_twist_matches_the_paper():
    xi = perturbation_twist(10, diameter=0.2)
    # rotation part 0.016 * 0.5 * theta, translation 0.016 * 10 * theta paper units of d / 20
    np.testing.assert_allclose(xi[3:], 0.08)
    np.testing.assert_allclose(xi[:3], 0.016 * 10 * 10 * 0.01)
    np.testing.assert_allclose(perturbation_twist(20, 0.4)[:3], 4 * xi[:3])

    from cuetrack.geometry.chain import Pose
    from cuetrack.synth.objects import tea_box

    model = tea_box(0)
    truth = Pose(np.eye(4))
    moved = perturbed_pose(truth, 10, model)
    angle = np.degrees(np.arccos((np.trace(moved.object2world[:3, :3]) - 1) / 2))
    np.testing.assert_allclose(angle, np.degrees(np.linalg.norm(xi[3:])), rtol=1e-6)
    # the rotation acts about the model centre: the centre moves by the translation part only
    center = np.append(model.center, 1.0)
    shift = (moved.object2world @ center)[:3] - model.center
    np.testing.assert_allclose(
        np.linalg.norm(shift), np.linalg.norm(perturbation_twist(10, model.diameter)[:3]), rtol=1e-6
    )


def test_stepped_sequence_renumbers_frames():
    class Base:
        num_frames = 10
        cameras = []
        name = "base"
        fps = 30.0
        path = Path(".")
        model = None
        gt_poses = {i: f"pose{i}" for i in range(10)}
        initial_pose = "pose0"

        def images(self, frame, grey=False):
            return [frame]

    stepped = SteppedSequence(Base(), 3)
    assert stepped.num_frames == 4  # frames 0, 3, 6, 9
    assert stepped.images(2) == [6]
    assert stepped.gt_poses == {0: "pose0", 1: "pose3", 2: "pose6", 3: "pose9"}
    assert stepped.fps == pytest.approx(10.0)


def test_document_writes_markdown_and_self_contained_html(tmp_path):
    doc = Document("t")
    doc.heading("Section")
    doc.table(["a", "b"], [[1, 2.5], ["x|y", None]])
    doc.image(b"\x89PNG-fake", "p.png", "caption")
    paths = doc.write(tmp_path)
    md = paths["markdown"].read_text()
    page = paths["html"].read_text()
    assert "| a | b |" in md and "x\\|y" in md and "plots/p.png" in md
    assert (tmp_path / "plots" / "p.png").read_bytes() == b"\x89PNG-fake"
    assert "data:image/png;base64," in page and "<th>a</th>" in page and "plots/p.png" not in page


# -- end to end -----------------------------------------------------------------------------
def test_tiny_paper_suite_end_to_end(tiny_bench):
    out, result = tiny_bench
    assert result.exit_code == 0, [o.error for o in result.failed]
    report = (out / "report.md").read_text()
    page = (out / "report.html").read_text()
    for experiment in result.experiments:
        if experiment.available:
            assert experiment.title in report
            assert experiment.title.replace("&", "&amp;") in page
        else:
            assert "Not available" in report
    # each table next to the paper's numbers
    assert "paper (Fig. 5)" in report and "/ 194" in report and "paper: mean angle error" in report
    assert "## Performance" in report and "ms / frame" in report and "## Machine" in report
    # the scaling part: a table and the slopes per sweep, one log-log plot
    for sweep in ("image size", "number of cameras", "mesh size", "degrees of freedom"):
        assert f"### Scaling: {sweep}" in report and f"Scaling: {sweep}" in page
    assert report.count("| series | points | slope k (ms / frame) |") == 4
    assert "| teabox-fast, 1 camera | 160x120 (19 k) |" in report
    assert "plots/scaling.png" in report and (out / "plots" / "scaling.png").exists()
    assert "data:image/png;base64," in page
    for outcome in result.outcomes.values():
        r = outcome.result
        run_dir = out / "runs" / outcome.spec.run_id
        assert (run_dir / "result.json").exists()
        if r["kind"] == "scaling":
            assert r["frames_timed"] >= 1 and r["ms_per_frame_median"] > 0
            assert r["frames_tracked"] == r["frames_timed"] + r["warmup"]
            joints = {"all": 26, "upper": 14, "none": 0}[r["joints"]]
            assert r["dof"] == (6 + joints if "waving" in r["sequence"] else 6)
        elif r["kind"] == "track":
            assert (run_dir / "poses.jsonl").exists() and (run_dir / "diagnostics.jsonl").exists()
            assert r["num_frames"] >= 4 and r["ms_per_frame_median"] > 0
            assert len(r["curves"]["rotation_deg"]) == r["num_frames"]
            assert r["curves"]["rotation_deg"][0] == pytest.approx(
                0.0, abs=1e-6
            )  # frame 0 = given pose
            assert 0.0 <= r["success_rate"] <= 1.0
        else:
            assert r["initial_vertex_mm"] > 0 and r["final_vertex_mm"] is not None
    # sequences are synthesised once and cached by options
    cached = [p for p in (out / "cache").iterdir() if p.is_dir() and not p.name.startswith(".")]
    keys = {o.spec.sequence_key for o in result.outcomes.values()}
    assert {p.name for p in cached} == keys
    saved = json.loads((out / "results.json").read_text())
    assert len(saved["runs"]) == len(result.outcomes)


def test_dask_cluster_and_one_process_give_identical_results(tiny_bench, tmp_path):
    pytest.importorskip("dask.distributed")
    out, single = tiny_bench
    picked = [
        o.spec for o in single.outcomes.values() if o.spec.experiment in ("fig5", "fig6", "fig7")
    ]
    outcomes = execute_runs(picked, tmp_path, cache_dir=out / "cache", workers=2, progress=False)
    assert all(o.status == "done" for o in outcomes.values()), [o.error for o in outcomes.values()]
    for run_id, outcome in outcomes.items():
        assert (
            outcome.result["pid"] != single.outcomes[run_id].result["pid"]
        )  # ran in a worker process
        assert _strip_timings(outcome.result) == _strip_timings(single.outcomes[run_id].result)
        assert (tmp_path / "runs" / run_id / "poses.jsonl").read_text() == (
            out / "runs" / run_id / "poses.jsonl"
        ).read_text()


def test_config_overrides_reach_every_run_and_get_their_own_ids(tiny_bench, tmp_path):
    out, single = tiny_bench
    spec = next(o.spec for o in single.outcomes.values() if o.spec.experiment == "fig7")
    # runs without overrides keep the ids they had before overrides existed
    assert "config" not in spec.computation()
    experiments = [Experiment("fig7", "Fig. 7", "", [spec])]
    with pytest.raises(ConfigError):
        run_bench("paper", tmp_path, scale=TINY, experiments=experiments, config=("nope=1",))
    result = run_bench(
        "paper",
        tmp_path,
        scale=TINY,
        experiments=experiments,
        cache_dir=out / "cache",
        progress=False,
        config=("max_refinement_iter=1",),
    )
    (outcome,) = result.outcomes.values()
    assert outcome.status == "done" and outcome.spec.config == ("max_refinement_iter=1",)
    assert outcome.spec.run_id != spec.run_id
    run_dir = tmp_path / "runs" / outcome.spec.run_id
    assert "max_refinement_iter: 1" in (run_dir / "config.yaml").read_text()
    rows = [json.loads(line) for line in (run_dir / "diagnostics.jsonl").read_text().splitlines()]
    assert max(r.get("refinement_iterations", 0) for r in rows) == 1
    assert "`max_refinement_iter=1`" in (tmp_path / "report.md").read_text()


def test_local_cluster_workers_are_single_threaded_without_malloc_trimming():
    pytest.importorskip("dask.distributed")
    import os

    from dask.distributed import Client

    from cuetrack.eval.bench import local_cluster

    def environment():
        return os.environ.get("MALLOC_TRIM_THRESHOLD_"), os.environ.get("OPENBLAS_NUM_THREADS")

    cluster = local_cluster(1)
    try:
        with Client(cluster) as client:
            (values,) = client.run(environment).values()
    finally:
        cluster.close()
    # Dask's default 65536 made the tracker's runs 1.33x slower through page faults
    assert values == (None, "1")


def test_crashing_run_is_recorded_and_finished_runs_are_kept(tiny_bench, tmp_path):
    out, single = tiny_bench
    good = next(o.spec for o in single.outcomes.values() if o.spec.experiment == "fig7")
    bad = RunSpec(
        "fig7",
        "broken",
        preset="no-such-preset",
        synth={"seed": 0},
        cues=("region",),
        group={"cues": "broken"},
    )
    experiments = [Experiment("fig7", "Fig. 7 (with an injected crash)", "", [good, bad])]
    first = run_bench(
        "paper",
        tmp_path,
        scale=TINY,
        experiments=experiments,
        cache_dir=out / "cache",
        progress=False,
        retries=1,
    )
    assert first.exit_code == 1
    assert [o.spec.run_id for o in first.failed] == [bad.run_id]
    assert "no-such-preset" in first.failed[0].error
    report = (tmp_path / "report.md").read_text()
    assert "## Crashed runs" in report and bad.run_id in report
    good_result = tmp_path / "runs" / good.run_id / "result.json"
    stamp = good_result.stat().st_mtime_ns
    second = run_bench(
        "paper",
        tmp_path,
        scale=TINY,
        experiments=experiments,
        cache_dir=out / "cache",
        progress=False,
    )
    assert second.outcomes[good.run_id].status == "resumed"
    assert good_result.stat().st_mtime_ns == stamp
    assert second.outcomes[bad.run_id].status == "error" and second.exit_code == 1


def test_rbot_suite_on_synthetic_and_rbot_layout_data(tmp_path):
    from cuetrack.io.rbot import export_rbot

    experiment = rbot_experiments(TINY)[0]
    assert {s.group["variant"] for s in experiment.runs} == {
        "a_regular",
        "b_dynamiclight",
        "c_noisy",
        "d_occlusion",
        "d_occlusion_modelled",  # the same images, the occluder tracked alongside
    }
    assert all(s.reset_on_failure for s in experiment.runs)
    assert {s.variant for s in experiment.runs if s.known_objects} == {"d_occlusion"}
    picked = [
        s
        for s in experiment.runs
        if (s.group["variant"], s.group["step"])
        in {("a_regular", 1), ("d_occlusion", 2), ("d_occlusion_modelled", 2)}
    ]
    synthetic = run_bench(
        "rbot",
        tmp_path / "synthetic",
        scale=TINY,
        experiments=[replace(experiment, runs=picked)],
        progress=False,
    )
    assert synthetic.exit_code == 0, [o.error for o in synthetic.failed]
    stepped = synthetic.outcomes[picked[1].run_id].result
    assert stepped["num_frames"] == 3  # 6 frames, every second one
    report = (tmp_path / "synthetic" / "report.md").read_text()
    assert (
        "Success rate (%), frame step S = 1" in report and "| variant | spot | average |" in report
    )
    # each run sorts its frames by where the refinement started; the report sums them
    start = stepped["refinement_start"]
    assert start["frames"] == 2
    assert start["kept"] + start["rescued"] + start["lost_by_refinement"] + start["not_rescued"] == 2
    assert "Where the failures come from" in report and "| d_occlusion | 2 |" in report
    # the modelled run tracks the occluder too and reports its errors per frame
    modelled = synthetic.outcomes[picked[2].run_id].result
    assert modelled["sequence_dir"] == stepped["sequence_dir"] and "| d_occlusion_modelled |" in report
    rows = [json.loads(line) for line in (tmp_path / "synthetic" / "runs" / picked[2].run_id / "diagnostics.jsonl")
            .read_text().splitlines()][1:]
    assert all(len(r["known_objects"]) == 1 and r["known_objects"][0]["rotation_error_deg"] < 5 for r in rows)

    # the same set in RBOT's own layout, read in place
    set_dir = Path(synthetic.outcomes[picked[0].run_id].result["sequence_dir"])
    root = tmp_path / "RBOT"
    export_rbot(set_dir, root, object_name="spot")
    real = rbot_experiments(TINY, data=root)[0]
    assert {s.object_name for s in real.runs} == {"spot"} and all(s.data for s in real.runs)
    # the occluder exported as RBOT's squirrel_small.obj and poses_second.txt: modelled runs too
    assert (root / "poses_second.txt").is_file() and (root / "squirrel_small.obj").is_file()
    assert {s.variant for s in real.runs if s.known_objects} == {"d_occlusion"}
    one = [s for s in real.runs if s.variant == "a_regular" and s.step == 1]
    outcome = execute_runs(one, tmp_path / "real", progress=False)[one[0].run_id]
    assert outcome.status == "done", outcome.error
    ours = synthetic.outcomes[picked[0].run_id].result
    assert outcome.result["num_frames"] == ours["num_frames"]
    assert outcome.result["success_rate"] == pytest.approx(ours["success_rate"], abs=0.2)


def test_bop_suite_tracks_every_object_of_the_first_images(tmp_path):
    from cuetrack.eval.experiments import bop_experiments
    from cuetrack.io.bop import export_bop
    from cuetrack.synth import write_preset

    write_preset("teabox-fast", tmp_path / "seq", seed=0, frames=6, size=(160, 120), progress=False)
    root = tmp_path / "bop"
    export_bop(tmp_path / "seq", root, scene_id=1, object_id=3)
    scene = export_bop(tmp_path / "seq", root, scene_id=2, object_id=3)
    # a second object in scene 2, annotated from its second image on only: not a run
    gt = json.loads((scene / "scene_gt.json").read_text())
    gt["1"].append(dict(gt["1"][0], obj_id=9))
    (scene / "scene_gt.json").write_text(json.dumps(gt))
    assert len(bop_experiments(TINY, data=root)[0].runs) == 1  # the tiny scale's one run
    scale = replace(TINY, rbot_real_objects=None)
    experiment = bop_experiments(scale, data=root)[0]
    assert [(s.group["scene"], s.group["object"]) for s in experiment.runs] == [
        ("test/000001", 3), ("test/000002", 3)
    ]
    assert not any(s.reset_on_failure for s in experiment.runs)
    result = run_bench("bop", tmp_path / "out", scale=scale, data=root, progress=False)
    assert result.exit_code == 0, [o.error for o in result.failed]
    results = [o.result for o in result.outcomes.values()]
    # the same images twice: the same tracking, ADD-S never above ADD
    assert results[0]["add_auc_percent"] == pytest.approx(results[1]["add_auc_percent"])
    from cuetrack.eval.metrics import auc_percent

    curves = results[0]["curves"]
    assert results[0]["add_auc_percent"] == pytest.approx(auc_percent(curves["vertex_mm"][1:]))
    assert results[0]["add_auc_percent"] <= results[0]["add_s_auc_percent"] + 1e-9 <= 100
    assert np.all(np.array(curves["closest_mm"]) <= np.array(curves["vertex_mm"]) + 1e-9)
    report = (tmp_path / "out" / "report.md").read_text()
    assert "ADD and ADD-S AUC (%) per object" in report and "| 3 | 2 | 2 | 10 |" in report
    with pytest.raises(InputError, match="BOP scenes"):
        bop_experiments(TINY, data=tmp_path / "seq")
    # a scene whose ground truth is withheld is left out, and said so
    (scene / "scene_gt.json").unlink()
    withheld = bop_experiments(scale, data=root)[0]
    assert [s.group["scene"] for s in withheld.runs] == ["test/000001"] and "000002" in withheld.paper


def test_bad_arguments_raise(tmp_path):
    with pytest.raises(ConfigError):
        build_suite("nope")
    with pytest.raises(ConfigError):
        execute_runs([], ".", workers=0)
    # a suite's runs set their own cues: an override of them would be silently ignored
    with pytest.raises(ConfigError, match="cues"):
        run_bench("rbot", tmp_path, config=("cues=[region]",))
    assert isinstance(RunOutcome(RunSpec("x", "y", preset="p"), "done"), RunOutcome)


def test_one_process_mode_needs_no_dask(tiny_bench, tmp_path, monkeypatch):
    out, single = tiny_bench
    specs = [o.spec for o in single.outcomes.values()][:3]
    for name in ("dask", "dask.distributed", "distributed"):
        monkeypatch.setitem(__import__("sys").modules, name, None)  # import fails
    again = execute_runs(specs, out, workers=1, progress=False)
    assert all(o.status == "resumed" for o in again.values())
    assert [o.result for o in again.values()] == [single.outcomes[s.run_id].result for s in specs]
    with pytest.raises(ConfigError, match="Dask"):
        execute_runs(specs, tmp_path, workers=2, progress=False)


def test_default_workers_use_every_core_only_with_dask(monkeypatch):
    import os
    import sys

    from cuetrack.eval.bench import default_workers

    assert default_workers(3) == 3
    assert default_workers(None, scheduler="tcp://host:8786") == 1
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2}, raising=False)
    assert default_workers(None) == 3
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails
    assert default_workers(None) == 1
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert default_workers(None) == 1


def test_bench_objects_option_is_checked_before_anything_runs(tmp_path, capsys):
    from cuetrack.cli import main

    out = tmp_path / "bench"
    assert main(["bench", "--suite", "paper", "--objects", "spot", "--out", str(out)]) == 2
    assert "--objects with --suite rbot" in capsys.readouterr().err
    assert main(["bench", "--suite", "rbot", "--objects", "spot,nope.obj", "--out", str(out)]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["bench", "--suite", "rbot", "--objects", "banana", "--out", str(out)]) == 2
    assert "expected an object name" in capsys.readouterr().err
    assert not (out / "runs").exists()


def test_bench_size_option_sets_the_synthetic_set_size(tmp_path, capsys, monkeypatch):
    from cuetrack.cli import main
    from cuetrack.eval import bench as bench_module

    seen = {}

    def fake_run_bench(suite, out, *, scale, **kwargs):
        seen["experiment"] = rbot_experiments(scale)[0]
        raise SystemExit(0)

    monkeypatch.setattr(bench_module, "run_bench", fake_run_bench)
    with pytest.raises(SystemExit):
        main(["bench", "--suite", "rbot", "--size", "320x256", "--out", str(tmp_path / "b")])
    experiment = seen["experiment"]
    assert all(r.synth["size"] == "320x256" for r in experiment.runs)
    assert "at 320x256" in experiment.paper
    out = tmp_path / "bench"
    for bad, message in (
        (["--size", "4x4"], ">= 8"),
        (["--size", "320x256", "--data", str(tmp_path)], "--size with --suite rbot"),
    ):
        assert main(["bench", "--suite", "rbot", "--out", str(out), *bad]) == 2
        assert message in capsys.readouterr().err
    assert main(["bench", "--suite", "paper", "--size", "320x256", "--out", str(out)]) == 2
    assert "--size with --suite rbot" in capsys.readouterr().err
    assert not (out / "runs").exists()


def test_bench_degrade_option_writes_the_synthetic_set_degraded(tmp_path, capsys):
    from cuetrack.cli import main
    from cuetrack.eval.bench import parse_rbot_synth

    options = parse_rbot_synth(["motion_blur=0.5", "jpeg-quality=30", "every=2"])
    assert options == (("every", 2), ("jpeg_quality", 30), ("motion_blur", 0.5))
    experiment = rbot_experiments(replace(TINY, rbot_synth=options))[0]
    assert all(
        r.synth["motion_blur"] == 0.5 and r.synth["jpeg_quality"] == 30 and r.synth["every"] == 2
        for r in experiment.runs
    )
    assert "motion_blur = 0.5" in experiment.paper
    # another set of options is another synthesised sequence
    assert experiment.runs[0].sequence_key != rbot_experiments(TINY)[0].runs[0].sequence_key
    out = tmp_path / "bench"
    for bad, message in (
        (["--degrade", "motion_blur=2"], "motion_blur in"),
        (["--degrade", "jpeg_quality=high"], "expected int"),
        (["--degrade", "sharpen=1"], "KEY one of"),
        (["--degrade", "every=0"], "every >= 1"),
        (["--degrade", "noise=5", "--data", str(tmp_path)], "--degrade with --suite rbot"),
    ):
        assert main(["bench", "--suite", "rbot", "--out", str(out), *bad]) == 2
        assert message in capsys.readouterr().err
    assert not (out / "runs").exists()
