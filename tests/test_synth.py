"""Synthetic sequences: objects, trajectories, degradations, scenes and presets."""

import hashlib
import json

import cv2
import numpy as np
import pytest

from cuetrack.camera import Camera, look_at
from cuetrack.errors import ConfigError, InputError
from cuetrack.io.rbot import export_rbot, import_rbot
from cuetrack.io.sequence import open_sequence
from cuetrack.render.tracking import render_tracking
from cuetrack.synth import objects as objs
from cuetrack.synth.degradations import (
    Degradations,
    dynamic_light_directions,
    frame_rng,
    gaussian_noise,
    jpeg_compress,
    occlusion_mask,
    subsample_sequence,
    uniform_noise_pixels,
)
from cuetrack.synth.presets import build_preset, list_presets, write_preset
from cuetrack.synth.rigs import ring_rig, stereo_rig
from cuetrack.synth.scenes import (
    BackgroundPlane,
    Scene,
    SceneObject,
    _interpolated_transform,
    _motion_blur_samples,
    render_frame,
    write_scene,
)
from cuetrack.synth.trajectories import (
    compose,
    linear_sweep,
    pixel_motion,
    random_smooth_motion,
    smooth_signal,
    turntable,
)

SMALL = "160x120"


def _hash_folder(folder):
    digest = {}
    for path in sorted(folder.rglob("*")):
        if path.is_file():
            digest[str(path.relative_to(folder))] = hashlib.sha256(path.read_bytes()).hexdigest()
    return digest


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """Small versions of three presets (static stereo, moving camera, occluders)."""
    root = tmp_path_factory.mktemp("synth")
    out = {}
    for name, frames in (("teabox-fast", 4), ("puncher-noise", 3), ("occluders", 3)):
        out[name] = write_preset(
            name, root / name, seed=3, frames=frames, size=SMALL, progress=False
        )
    return out


def _silhouette(model, pose, camera):
    render = render_tracking(model, pose, camera, roi=None, compute_sdf=False)
    return render


def _iou(a, b):
    union = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / union if union else 1.0


# -- objects ------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(objs.OBJECTS))
def test_objects_are_metric_and_closed(name):
    model = objs.make_object(name)
    extent = np.ptp(model.vertices, axis=0)
    assert 0.05 < extent.max() < 0.25  # metres, object-sized
    np.testing.assert_allclose(model.center, 0, atol=1e-9)
    if name in ("tea_box", "puncher", "toy_car"):
        import trimesh

        assert (
            trimesh.Trimesh(model.vertices, model.faces, process=True).volume > 0
        )  # outward faces
    assert model.texture is not None or model.vertex_colors is not None


def test_tea_box_texture_has_sift_features_and_puncher_does_not():
    box = objs.tea_box(0)
    sift = cv2.SIFT_create()
    grey = cv2.cvtColor(box.texture, cv2.COLOR_RGB2GRAY)
    assert len(sift.detect(grey, None)) > 200
    assert objs.puncher().texture is None
    assert len(np.unique(objs.puncher().vertex_colors, axis=0)) <= 2


def test_make_object_rejects_unknown():
    with pytest.raises(InputError, match="expected an object name"):
        objs.make_object("banana")
    with pytest.raises(InputError, match="no such file"):
        objs.make_object("missing/banana.obj")


def _coloured_box_file(path, extents=(0.3, 0.2, 0.1)):
    import trimesh

    box = trimesh.creation.box(extents=extents)
    box.apply_translation((1.0, 2.0, 3.0))  # off centre
    box.visual.vertex_colors = np.tile([200, 40, 40, 255], (len(box.vertices), 1))
    box.export(path)
    return path


def test_a_mesh_file_of_ones_own_becomes_an_object(tmp_path):
    model = objs.make_object(str(_coloured_box_file(tmp_path / "brick.ply")))
    assert model.name == "brick"
    np.testing.assert_allclose(np.ptp(model.vertices, axis=0), [0.15, 0.10, 0.05], atol=1e-6)
    np.testing.assert_allclose(model.vertices.min(axis=0) + model.vertices.max(axis=0), 0.0, atol=1e-6)
    assert model.vertex_colors is not None and tuple(model.vertex_colors[0]) == (200, 40, 40)
    # glTF files are y up: their y axis becomes z
    gltf = objs.make_object(str(_coloured_box_file(tmp_path / "brick.glb")))
    np.testing.assert_allclose(np.ptp(gltf.vertices, axis=0), [0.15, 0.05, 0.10], atol=1e-6)


def test_mesh_files_of_the_same_name_get_labels_apart():
    names = ["spot", "ycb/011_banana/textured.obj", "ycb/035_drill/textured.obj", "duck.glb"]
    assert objs.object_labels(names) == ["spot", "011_banana/textured", "035_drill/textured", "duck"]


def test_rbot_style_set_of_a_mesh_file(tmp_path):
    mesh = _coloured_box_file(tmp_path / "brick.ply")
    folder = write_preset(
        "rbot-style", tmp_path / "set", seed=1, frames=2, size="128x102", object_name=str(mesh),
        progress=False,
    )
    sequence = open_sequence(folder / "a_regular")
    assert "brick" in json.loads((folder / "a_regular" / "sequence.json").read_text())["description"]
    assert sequence.mask(1).sum() > 50  # the object is in view
    np.testing.assert_allclose(np.ptp(sequence.model.vertices, axis=0), [0.15, 0.10, 0.05], atol=1e-6)
    with pytest.raises(InputError, match="no such file"):
        build_preset("rbot-style", object_name=str(tmp_path / "none.obj"))


# -- trajectories and rigs ------------------------------------------------------------------------
def test_smooth_signal_is_bounded_seeded_and_prefix_stable():
    a = smooth_signal(200, 4, 1)
    assert np.abs(np.diff(a, axis=0)).max() <= 1.0 + 1e-9
    np.testing.assert_array_equal(a[0], 0)
    np.testing.assert_array_equal(smooth_signal(50, 4, 1), a[:50])
    assert not np.allclose(smooth_signal(200, 4, 2), a)


def test_random_motion_steps_and_turntable():
    start = compose(np.eye(3), (0.1, 0.2, 0.3))
    poses = random_smooth_motion(50, start, 0, translation_step=0.01, rotation_step_deg=2.0)
    np.testing.assert_allclose(poses[0], start)
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    assert steps.max() <= 0.01 * np.sqrt(3) + 1e-12
    table = turntable(10, (0, 0, 0.1), degrees_per_frame=2.0)
    angles = np.degrees(np.arctan2(table[:, 1, 0], table[:, 0, 0]))
    np.testing.assert_allclose(np.diff(angles), 2.0, atol=1e-9)
    np.testing.assert_allclose(table[:, :3, 3], [[0, 0, 0.1]] * 10)
    sweep = linear_sweep(5, (0, 0, 0), (1, 0, 0), ease=False)
    np.testing.assert_allclose(sweep[:, 0, 3], [0, 0.25, 0.5, 0.75, 1.0])


def test_pixel_motion_of_a_known_translation():
    camera = Camera("c", 100, 100, np.array([[100.0, 0, 49.5], [0, 100, 49.5], [0, 0, 1]]))
    poses = np.stack([compose(np.eye(3), (0.01 * i, 0, 1.0)) for i in range(4)])
    motion = pixel_motion(np.zeros((1, 3)), poses, camera)
    assert motion["mean"] == pytest.approx(1.0) and motion["max"] == pytest.approx(1.0)


def test_rigs_look_at_their_target():
    for rig in (stereo_rig(target=(0, 0, 0.1)), ring_rig(4, 3.0, 1.5, (0, 0, 1.0))):
        target = np.array([0, 0, 0.1]) if len(rig) == 2 else np.array([0, 0, 1.0])
        for camera in rig:
            px = camera.project(target[None])[0]
            np.testing.assert_allclose(
                px, [(camera.width - 1) / 2, (camera.height - 1) / 2], atol=1e-6
            )
    stereo = stereo_rig(baseline=0.2)
    assert np.linalg.norm(stereo[0].center_world - stereo[1].center_world) == pytest.approx(0.2)
    ring = ring_rig(4, 3.0, 1.5)
    assert len({c.name for c in ring}) == 4
    np.testing.assert_allclose([np.linalg.norm(c.center_world[:2]) for c in ring], 3.0)


def test_background_plane_homography():
    photo = np.zeros((40, 60, 3), np.uint8)
    plane = BackgroundPlane(
        photo, np.array([0, 1.0, 0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), (0.6, 0.4)
    )
    camera = Camera(
        "c",
        64,
        48,
        np.array([[60.0, 0, 31.5], [0, 60, 23.5], [0, 0, 1]]),
        np.zeros(0),
        look_at((0.1, -0.5, 0.05), (0, 0, 0)),
    )
    h = plane.homography(camera)
    # Photo pixel (u, v) -> plane point: the top-left pixel centre and the photo centre.
    for (u, v), point in (((29.5, 19.5), (0, 1.0, 0)), ((0, 0), (-0.3 + 0.005, 1.0, 0.2 - 0.005))):
        mapped = h @ [u, v, 1.0]
        np.testing.assert_allclose(
            mapped[:2] / mapped[2], camera.project(np.array([point]))[0], atol=1e-9
        )


# -- degradations -----------------------------------------------------------------------------------
def test_noise_statistics_and_determinism():
    image = np.full((200, 200), 128, np.uint8)
    noisy = gaussian_noise(image, 20.0, frame_rng(0, 1, 0))
    assert noisy.astype(float).std() == pytest.approx(20.0, rel=0.05)
    np.testing.assert_array_equal(noisy, gaussian_noise(image, 20.0, frame_rng(0, 1, 0)))
    assert not np.array_equal(noisy, gaussian_noise(image, 20.0, frame_rng(0, 2, 0)))
    replaced = uniform_noise_pixels(np.full((200, 200, 3), 128, np.uint8), 0.5, frame_rng(0, 0, 0))
    changed = np.any(replaced != 128, axis=2).mean()
    assert changed == pytest.approx(0.5 * 253 / 256, abs=0.02)
    blurred = Degradations(blur_sigma=2.0).apply(
        np.pad(np.full((5, 5), 255, np.uint8), 10), frame_rng(0, 0, 0)
    )
    assert 0 < blurred.max() < 255
    with pytest.raises(ConfigError, match="uniform_noise_fraction"):
        Degradations(uniform_noise_fraction=1.5)


def test_jpeg_compression_loses_more_at_lower_quality():
    rng = np.random.default_rng(0)
    image = cv2.GaussianBlur(rng.integers(0, 256, (64, 80, 3), dtype=np.uint8), (0, 0), 1.5)
    errors = []
    for quality in (10, 50, 95):
        out = jpeg_compress(image, quality)
        assert out.shape == image.shape and out.dtype == np.uint8
        errors.append(np.abs(out.astype(int) - image).mean())
    assert errors[0] > errors[1] > errors[2] > 0
    grey = Degradations(jpeg_quality=30).apply(image[..., 0], frame_rng(0, 0, 0))
    assert grey.shape == image.shape[:2] and not np.array_equal(grey, image[..., 0])
    with pytest.raises(InputError, match="quality"):
        jpeg_compress(image, 0)
    with pytest.raises(ConfigError, match="jpeg_quality"):
        Degradations(jpeg_quality=101)


def test_motion_blur_smears_along_the_motion_and_keeps_the_frames_masks():
    # a box moving 8 px per frame along the image's x axis, shutter open the whole interval
    camera = Camera("cam0", 96, 72, np.array([[100.0, 0, 48], [0, 100.0, 36], [0, 0, 1]]),
                    np.zeros(0), look_at((0, -0.8, 0), (0, 0, 0)))
    poses = [compose(np.eye(3), (0.064 * (f - 1), 0, 0)) for f in range(3)]
    degradations = Degradations(motion_blur=1.0)  # sub-frames picked per frame
    scene = Scene(
        name="blur", description="test", target=SceneObject(objs.tea_box(0), poses, "target"),
        cameras=[camera], background=(40, 40, 40), degradations=degradations,
    )
    sharp, blurred = render_frame(scene, 1, degrade=False), render_frame(scene, 1)
    np.testing.assert_array_equal(sharp.masks[0], blurred.masks[0])
    mask = sharp.masks[0]
    ys, xs = np.nonzero(mask)
    changed = np.abs(blurred.images[0].astype(int) - sharp.images[0]).max(axis=2) > 8
    beside = changed.copy()
    beside[:, xs.min() - 5 : xs.max() + 6] = False  # more than the 4 px half-smear away
    rows = slice(ys.min() + 2, ys.max() - 1)
    # the smear reaches past the silhouette's sides (within half the motion), not above or below
    assert changed[rows, xs.min() - 4 : xs.min()].mean() > 0.5
    assert changed[rows, xs.max() + 1 : xs.max() + 5].mean() > 0.5
    assert not beside.any()
    assert not changed[: ys.min() - 2].any() and not changed[ys.max() + 3 :].any()
    # frame 0's exposure reaches before the first frame (the motion extrapolated)
    first = render_frame(scene, 0)
    left = render_frame(scene, 0, degrade=False).masks[0].nonzero()[1].min()
    assert np.abs(first.images[0].astype(int) - 40).max(axis=2)[rows, left - 4 : left].mean() > 0.5
    # 8 px of motion: 9 sub-frames keep each vertex within 1 px of the next (a box corner a little
    # more, it moves in depth too)
    assert _motion_blur_samples(scene, 1) in (9, 11)
    assert degradations.motion_blur_offsets(9) == pytest.approx(np.linspace(-4, 4, 9) / 9)
    with pytest.raises(ConfigError, match="motion_blur_samples"):
        Degradations(motion_blur=0.5, motion_blur_samples=4)


def test_sub_frame_transforms_are_interpolated_and_extrapolated():
    from scipy.spatial.transform import Rotation

    def turned(deg, x):
        return compose(Rotation.from_euler("z", deg, degrees=True).as_matrix(), (x, 0, 0))

    # two frames: the straight line through them, extrapolated beyond
    cases = ((0, 0.5, 45, 0.5), (0, -0.5, -45, -0.5), (1, 0.25, 112.5, 1.25))
    for frame, offset, angle, x in cases:
        t = _interpolated_transform([turned(0, 0), turned(90, 1)], frame, offset)
        np.testing.assert_allclose(t, turned(angle, x), atol=1e-12)
    # more: the quadratic through the frame and its neighbours, so a uniformly accelerated
    # motion (x = t^2) and a uniform turn are followed exactly between and beyond the frames
    frames = [turned(10 * f, f * f) for f in range(4)]
    for frame, offset in ((1, -0.3), (1, 0.4), (2, 0.5), (0, -0.5), (3, 0.25)):
        time = frame + offset
        t = _interpolated_transform(frames, frame, offset)
        np.testing.assert_allclose(t, turned(10 * time, time * time), atol=1e-9)


def test_occlusion_mask_and_dynamic_light():
    silhouette = np.zeros((4, 4), bool)
    silhouette[1:3, 1:3] = True
    visible = silhouette.copy()
    visible[1, 1] = False
    assert (
        occlusion_mask(silhouette, visible).sum() == 1 and occlusion_mask(silhouette, visible)[1, 1]
    )
    light = dynamic_light_directions(50, 0)
    np.testing.assert_allclose(np.linalg.norm(light, axis=1), 1.0)
    assert np.degrees(np.arccos(np.clip(light @ light[0], -1, 1))).max() > 20


# -- presets ----------------------------------------------------------------------------------------
def test_list_presets_and_bad_options():
    names = [n for n, _ in list_presets()]
    # The rigid presets of the paper's Section VI-A, in order (articulated ones follow).
    assert names[:7] == [
        "teabox-fast",
        "puncher-noise",
        "stereo-noise",
        "teapot-turntable",
        "car-turntable",
        "occluders",
        "rbot-style",
    ]
    with pytest.raises(ConfigError, match="preset name"):
        build_preset("nope")
    with pytest.raises(ConfigError, match="size"):
        build_preset("teabox-fast", size="big")
    with pytest.raises(ConfigError, match="every"):
        build_preset("teabox-fast", every=0)


def test_preset_motion_magnitudes_match_the_paper_setups():
    """Designed at the default size: ~30 px for the tea box, ~0.8 x object size peaks for the puncher."""
    tea = build_preset("teabox-fast")
    assert tea.meta["motion_px_per_frame"]["mean"] == pytest.approx(30.0, rel=0.02)
    puncher = build_preset("puncher-noise")
    design = puncher.meta["motion_design"]
    assert puncher.meta["motion_px_per_frame"]["max"] == pytest.approx(
        design["target_max_px"], rel=0.02
    )
    assert puncher.degradations.noise_sigma == 60.0 and puncher.num_frames == 140
    stereo = build_preset("stereo-noise", noise=40)
    assert (
        stereo.num_frames == 196
        and len(stereo.cameras) == 2
        and stereo.degradations.noise_sigma == 40
    )


def test_masks_agree_with_tracking_renderer(written):
    for name in ("teabox-fast", "puncher-noise"):
        seq = open_sequence(written[name])
        model = seq.model
        for frame in range(seq.num_frames):
            for c, camera in enumerate(seq.cameras):
                mask = seq.mask(frame, c)
                render = _silhouette(model, seq.gt_poses[frame], camera)
                assert mask.any()
                assert _iou(mask, render.mask) > 0.99, (name, frame, c)
                # Visible gt vertices re-project inside the mask (1 px tolerance at the boundary).
                pixels = render.vertices_pixels[render.visible_vertices]
                grown = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
                cols, rows = np.rint(pixels[:, 0]).astype(int), np.rint(pixels[:, 1]).astype(int)
                assert grown[rows, cols].mean() > 0.99


def test_occluder_masks(written):
    seq = open_sequence(written["occluders"])
    assert seq.meta["has_occlusion_gt"]
    for frame in range(seq.num_frames):
        for c, camera in enumerate(seq.cameras):
            mask, occlusion = seq.mask(frame, c), seq.occlusion(frame, c)
            silhouette = _silhouette(seq.model, seq.gt_poses[frame], camera).mask
            assert not np.any(mask & occlusion)
            assert _iou(mask | occlusion, silhouette) > 0.99


def test_scene_with_occluder_in_front(tmp_path):
    """Occlusion gt = silhouette minus visible mask, non-empty for a box right in front."""
    rig = stereo_rig(image_size=(96, 72), distance=0.5)
    target = objs.tea_box(0)
    occluder = objs.occluder_box((0.03, 0.03, 0.3), color=(250, 0, 0))
    scene = Scene(
        name="front",
        description="test",
        target=SceneObject(target, [np.eye(4)] * 2, "target"),
        cameras=rig,
        others=[SceneObject(occluder, [compose(np.eye(3), (0, -0.15, 0))] * 2, "occluder")],
    )
    seq = open_sequence(write_scene(scene, tmp_path / "front", progress=False))
    for c, camera in enumerate(seq.cameras):
        occlusion, mask = seq.occlusion(1, c), seq.mask(1, c)
        assert occlusion.sum() > 50
        silhouette = _silhouette(seq.model, seq.gt_poses[1], camera).mask
        np.testing.assert_array_equal(silhouette & ~mask, occlusion)
        # The occluder is red where it hides the object.
        assert seq.image(1, c)[occlusion][:, 0].mean() > 150


def test_moving_camera_sequence_frame(written):
    seq = open_sequence(written["puncher-noise"])
    assert seq.meta["camera_motion"] == "moving"
    np.testing.assert_allclose(seq.cameras[0].world2camera, np.eye(4))
    poses = [seq.gt_poses[f].object2world for f in range(seq.num_frames)]
    assert not np.allclose(poses[0], poses[1])  # the object moves relative to the camera
    assert seq.meta["degradations"]["noise_sigma"] == 60.0
    assert (written["puncher-noise"] / "gt" / "camera_poses.jsonl").exists()


def test_same_seed_same_files_other_seed_other_trajectory(written, tmp_path):
    again = write_preset(
        "teabox-fast", tmp_path / "again", seed=3, frames=4, size=SMALL, progress=False
    )
    assert _hash_folder(again) == _hash_folder(written["teabox-fast"])
    other = write_preset(
        "teabox-fast", tmp_path / "other", seed=4, frames=4, size=SMALL, progress=False
    )
    a, b = open_sequence(again).gt_poses, open_sequence(other).gt_poses
    assert not np.allclose(a[3].object2world, b[3].object2world)


def test_subsampling_keeps_every_kth_frame(written, tmp_path):
    sub = open_sequence(
        write_preset(
            "teabox-fast", tmp_path / "sub", seed=3, frames=4, every=2, size=SMALL, progress=False
        )
    )
    full = open_sequence(written["teabox-fast"])
    assert sub.num_frames == 2 and sub.fps == pytest.approx(full.fps / 2)
    for new, old in ((0, 0), (1, 2)):
        np.testing.assert_allclose(
            sub.gt_poses[new].object2world, full.gt_poses[old].object2world, atol=1e-12
        )
        np.testing.assert_array_equal(sub.image(new, 1), full.image(old, 1))
    folder = subsample_sequence(written["teabox-fast"], tmp_path / "sub2", 2)
    sub2 = open_sequence(folder)
    assert sub2.num_frames == 2 and sub2.fps == pytest.approx(full.fps / 2)
    np.testing.assert_array_equal(sub2.image(1, 0), full.image(2, 0))
    np.testing.assert_array_equal(sub2.mask(1, 0), full.mask(2, 0))
    np.testing.assert_allclose(sub2.gt_poses[1].object2world, full.gt_poses[2].object2world)


def test_subsampling_a_moving_camera_sequence(written, tmp_path):
    full = open_sequence(written["puncher-noise"])
    sub = open_sequence(subsample_sequence(written["puncher-noise"], tmp_path / "sub", 2))
    assert sub.num_frames == 2
    lines = (tmp_path / "sub" / "gt" / "camera_poses.jsonl").read_text().splitlines()
    assert [json.loads(line)["frame"] for line in lines] == [0, 1]
    source = (written["puncher-noise"] / "gt" / "camera_poses.jsonl").read_text().splitlines()
    assert json.loads(lines[1])["T_world_camera"] == json.loads(source[2])["T_world_camera"]
    np.testing.assert_allclose(sub.gt_poses[1].object2world, full.gt_poses[2].object2world)


def test_noise_option_changes_images_not_ground_truth(written, tmp_path):
    noisy = open_sequence(
        write_preset(
            "teabox-fast",
            tmp_path / "noisy",
            seed=3,
            frames=2,
            size=SMALL,
            noise=40,
            progress=False,
        )
    )
    clean = open_sequence(written["teabox-fast"])
    difference = noisy.image(1, 0).astype(float) - clean.image(1, 0).astype(float)
    assert 30 < difference.std() < 45
    np.testing.assert_array_equal(noisy.mask(1, 0), clean.mask(1, 0))
    np.testing.assert_allclose(noisy.gt_poses[1].object2world, clean.gt_poses[1].object2world)
    assert (
        json.loads((tmp_path / "noisy" / "sequence.json").read_text())["degradations"][
            "noise_sigma"
        ]
        == 40
    )


def test_rbot_style_set_round_trip(tmp_path):
    folder = write_preset(
        "rbot-style", tmp_path / "rbot_set", seed=1, frames=2, size="128x102", progress=False
    )
    info = json.loads((folder / "rbot_set.json").read_text())
    assert info["variants"] == ["a_regular", "b_dynamiclight", "c_noisy", "d_occlusion"]
    regular = open_sequence(folder / "a_regular")
    dynamic = open_sequence(folder / "b_dynamiclight")
    assert not np.array_equal(regular.image(1), dynamic.image(1))  # light differs
    np.testing.assert_array_equal(regular.mask(1), dynamic.mask(1))
    assert (folder / "d_occlusion" / "gt" / "occlusion").is_dir()
    # the occluder's model and poses are written: it can be tracked as a known object
    scene = build_preset("rbot-style", seed=1, frames=2, size="128x102")["d_occlusion"]
    (known,) = open_sequence(folder / "d_occlusion").known_objects
    assert known.role == "occluder" and sorted(known.poses) == [0, 1]
    for f in (0, 1):
        np.testing.assert_allclose(known.poses[f].object2world, scene.others[0].poses[f].object2world, atol=1e-12)
    np.testing.assert_allclose(known.model.vertices, scene.others[0].model.vertices, atol=1e-6)
    assert regular.known_objects == []
    object_dir = export_rbot(folder, tmp_path / "RBOT")
    assert object_dir.name == "spot"
    # in RBOT's layout it is the squirrel of d_occlusion (squirrel_small.obj, poses_second.txt)
    (squirrel,) = import_rbot(tmp_path / "RBOT", variant="d_occlusion").known_objects
    to_camera = open_sequence(folder / "d_occlusion").cameras[0].world2camera  # RBOT: the camera frame
    np.testing.assert_allclose(squirrel.poses[1].object2world, to_camera @ known.poses[1].object2world, atol=1e-9)
    assert import_rbot(tmp_path / "RBOT", variant="a_regular").known_objects == []
    for variant in info["variants"]:
        back = import_rbot(tmp_path / "RBOT", variant=variant)
        seq = open_sequence(folder / variant)
        np.testing.assert_allclose(back.cameras[0].K, seq.cameras[0].K, atol=1e-12)
        for f in range(seq.num_frames):
            expected = seq.cameras[0].world2camera @ seq.gt_poses[f].object2world
            np.testing.assert_allclose(back.gt_poses[f].object2world, expected, atol=1e-12)
            np.testing.assert_array_equal(back.image(f), seq.image(f))


def test_write_scene_refuses_existing_sequence(written):
    with pytest.raises(InputError, match="existing sequence"):
        write_preset("teabox-fast", written["teabox-fast"], frames=1, size=SMALL, progress=False)
