import json

import numpy as np
import pytest
import trimesh

from cuetrack.errors import FileFormatError, ModelError
from cuetrack.geometry.chain import Joint, KinematicTree, Pose, Segment
from cuetrack.model import Model, load_mesh, load_model, save_model

SHARED = __import__("pathlib").Path(__file__).resolve().parents[2] / "shared" / "data"


def _box_model():
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    return Model(box.vertices, box.faces, name="box")


def test_back_face_sign_of_closed_open_and_inverted_meshes():
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    assert Model(box.vertices, box.faces).back_face_sign == 1
    assert Model(box.vertices, box.faces[:, ::-1]).back_face_sign == -1
    assert Model(box.vertices, box.faces[1:]).back_face_sign == 0  # an open border
    flipped = box.faces.copy()
    flipped[0] = flipped[0, ::-1]
    assert Model(box.vertices, flipped).back_face_sign == 0  # inconsistent winding
    # texture seams: every face with its own copies of the vertices, still one closed surface
    seams = box.vertices[box.faces].reshape(-1, 3)
    assert Model(seams, np.arange(seams.shape[0]).reshape(-1, 3)).back_face_sign == 1
    # two faces over one edge pair twice: non-manifold
    doubled = np.concatenate([box.faces, box.faces])
    assert Model(box.vertices, doubled).back_face_sign == 0


def test_box_model_diameter_and_center():
    model = _box_model()
    assert model.diameter == pytest.approx(np.sqrt(0.01 + 0.04 + 0.09), rel=1e-9)
    assert np.allclose(model.center, 0)
    assert not model.is_articulated


def test_diameter_is_exact_on_large_meshes():
    # 40k vertices, one far spike: a vertex sample would miss it, the hull does not
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=0.1)
    vertices = sphere.vertices.copy()
    tip = int(np.argmax(vertices[:, 0]))
    vertices[tip] *= 1.5
    model = Model(vertices, sphere.faces, name="spiky sphere")
    assert vertices.shape[0] > 40000
    far = np.linalg.norm(vertices - vertices[tip], axis=1).max()
    assert model.diameter == pytest.approx(far, rel=1e-9)


@pytest.mark.parametrize("suffix", ["obj", "ply", "stl", "glb"])
def test_load_mesh_formats_round_trip(tmp_path, suffix):
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    path = tmp_path / f"box.{suffix}"
    box.export(path)
    model = load_mesh(path)
    assert np.allclose(np.sort(model.vertices, axis=0).min(0), [-0.05, -0.1, -0.15], atol=1e-6)
    assert model.faces.shape[1] == 3 and len(model.faces) == 12


def test_load_mesh_scale(tmp_path):
    box = trimesh.creation.box((100.0, 200.0, 300.0))
    box.export(tmp_path / "mm.obj")
    model = load_mesh(tmp_path / "mm.obj", scale=0.001)
    assert np.ptp(model.vertices, axis=0) == pytest.approx([0.1, 0.2, 0.3])


@pytest.mark.skipif(not (SHARED / "spot-keenan-crane").exists(), reason="shared data not present")
def test_load_textured_real_mesh():
    model = load_mesh(SHARED / "spot-keenan-crane" / "spot_textured.obj")
    assert model.uv is not None and model.texture is not None
    assert model.texture.shape[2] == 3 and model.uv.shape == (len(model.vertices), 2)


def test_degenerate_meshes_raise():
    with pytest.raises(ModelError, match="non-zero area"):
        Model(np.zeros((3, 3)), [[0, 1, 2]])
    with pytest.raises(ModelError, match="flat"):
        Model([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(ModelError, match="face indices"):
        Model(np.eye(3), [[0, 1, 5]])
    with pytest.raises(ModelError, match="finite"):
        Model([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(ModelError, match="triangle faces"):
        Model(np.eye(3), np.zeros((0, 3), int))


def test_empty_and_unreadable_mesh_files(tmp_path):
    (tmp_path / "empty.obj").write_text("# nothing\n")
    with pytest.raises(FileFormatError, match="empty.obj"):
        load_mesh(tmp_path / "empty.obj")
    with pytest.raises(FileFormatError, match="not found"):
        load_mesh(tmp_path / "missing.obj")


def test_wrong_labels_raise():
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    tree = KinematicTree([Joint("j", -1, np.array([0, 0, 1.0]), np.zeros(3))])
    with pytest.raises(ModelError, match="one segment label per vertex"):
        Model(box.vertices, box.faces, tree, np.zeros(3, int))
    with pytest.raises(ModelError, match="segment labels"):
        Model(box.vertices, box.faces, tree, np.full(len(box.vertices), 7))


def _two_link(tmp_path, joints_json, labels=None):
    box = trimesh.creation.box((0.1, 0.1, 0.4))
    box.export(tmp_path / "mesh.obj")
    n = len(load_mesh(tmp_path / "mesh.obj").vertices)
    if labels is None:
        labels = [0] * (n // 2) + [1] * (n - n // 2)
    (tmp_path / "skeleton.json").write_text(json.dumps({"joints": joints_json, "vertex_segments": labels}))
    return tmp_path / "mesh.obj"


def test_skeleton_load_and_save_round_trip(tmp_path):
    path = _two_link(tmp_path, [{"name": "elbow", "parent": None, "axis": [1, 0, 0], "point": [0, 0, 0],
                                 "lower": 0.0, "upper": 2.5}])
    model = load_model(path)
    assert model.is_articulated and model.tree.joint_names == ["elbow"]
    assert model.tree.upper[0] == 2.5
    save_model(tmp_path / "copy", model)
    again = load_model(tmp_path / "copy" / "model.obj")
    assert again.tree.joint_names == ["elbow"]
    assert np.array_equal(np.sort(again.vertex_segments), np.sort(model.vertex_segments))


def test_skeleton_cycle_and_bad_fields(tmp_path):
    path = _two_link(tmp_path, [
        {"name": "a", "parent": "b", "axis": [1, 0, 0]},
        {"name": "b", "parent": "a", "axis": [0, 1, 0]},
    ])
    with pytest.raises(FileFormatError, match="cycle"):
        load_model(path)
    path = _two_link(tmp_path, [{"name": "a", "parent": "zzz", "axis": [1, 0, 0]}])
    with pytest.raises(FileFormatError, match="unknown parent"):
        load_model(path)
    path = _two_link(tmp_path, [{"name": "a", "parent": None, "axis": [0, 0, 0]}])
    with pytest.raises(FileFormatError, match="non-zero axis"):
        load_model(path)
    path = _two_link(tmp_path, [{"name": "a", "parent": None, "axis": [1, 0, 0]}], labels=[0, 1])
    with pytest.raises(FileFormatError, match="vertex_segments"):
        load_model(path)
    path = _two_link(tmp_path, [{"name": "a", "parent": None, "axis": [1, 0, 0], "lower": "abc"}])
    with pytest.raises(FileFormatError, match=r"joints\[0\]\.lower/upper"):
        load_model(path)
    path = _two_link(tmp_path, [{"name": "a", "parent": None, "axis": [1, 0, 0]}], labels=[[0], [0, 1]])
    with pytest.raises(FileFormatError, match="flat list of integers"):
        load_model(path)
    data = json.loads((tmp_path / "skeleton.json").read_text()) | {"segments": 5}
    (tmp_path / "skeleton.json").write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match="`segments`: expected a list"):
        load_model(path)
    (tmp_path / "skeleton.json").write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(FileFormatError, match="skeleton.json: expected a UTF-8 text file"):
        load_model(path)


def test_posed_vertices_follow_segments():
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    v = np.vstack([box.vertices, box.vertices + [0, 0, 0.2]])
    f = np.vstack([box.faces, box.faces + len(box.vertices)])
    labels = np.r_[np.zeros(8, int), np.ones(8, int)]
    tree = KinematicTree([Joint("hinge", -1, np.array([1.0, 0, 0]), np.array([0, 0, 0.1]))],
                         [Segment("base", -1), Segment("arm", 0)])
    model = Model(v, f, tree, labels)
    posed = model.posed_vertices(Pose(np.eye(4), [np.pi / 2]))
    assert np.allclose(posed[:8], v[:8])
    # The arm rotates 90 degrees about the x axis through (0, 0, 0.1).
    assert np.allclose(posed[8:].mean(0), [0, -0.1, 0.1], atol=1e-12)


def test_simplified_model_keeps_the_surface_and_its_frame():
    from cuetrack.model.mesh import simplified_model

    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.1)  # 20 480 faces
    centre = np.array([0.3, -0.2, 0.5])
    dense = Model(sphere.vertices + centre, sphere.faces, name="sphere")
    small = simplified_model(dense, 2000)
    assert 1500 <= len(small.faces) <= 2000 and small.name == "sphere"
    assert trimesh.Trimesh(small.vertices, small.faces, process=False).is_watertight
    radii = np.linalg.norm(small.vertices - centre, axis=1)
    assert np.abs(radii - 0.1).max() < 1e-3  # same surface, same model frame
    # texture seams (each face with its own vertices) are merged first: still one closed surface
    split = Model(sphere.vertices[sphere.faces].reshape(-1, 3), np.arange(3 * len(sphere.faces)).reshape(-1, 3))
    closed = simplified_model(split, 2000)
    assert trimesh.Trimesh(closed.vertices, closed.faces, process=False).is_watertight
    # an open surface keeps its border (vertices of the border loop stay where they are)
    upper = sphere.faces[sphere.vertices[sphere.faces].mean(axis=1)[:, 2] > 0]
    half = trimesh.Trimesh(sphere.vertices, upper)
    half.remove_unreferenced_vertices()

    def border(mesh):
        edges = mesh.edges[trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)]
        return mesh.vertices[np.unique(edges)]

    cut = simplified_model(Model(half.vertices, half.faces), 1000)
    assert len(cut.faces) <= 1000
    cut_border = border(trimesh.Trimesh(cut.vertices, cut.faces, process=False))
    before = border(half)
    assert len(cut_border) == len(before)
    assert np.abs(cut_border[:, None, :] - before[None, :, :]).max(axis=2).min(axis=1).max() < 1e-12
    # small, articulated and max_faces = 0: unchanged
    assert simplified_model(dense, 30000) is dense and simplified_model(dense, 0) is dense
    tree = KinematicTree([Joint("j", -1, np.array([0, 0, 1.0]), centre)], [Segment("a", -1), Segment("b", 0)])
    labels = (dense.vertices[:, 0] > centre[0]).astype(int)
    body = Model(dense.vertices, dense.faces, tree=tree, vertex_segments=labels)
    assert simplified_model(body, 2000) is body
