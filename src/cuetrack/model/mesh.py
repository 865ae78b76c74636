"""Object models: a triangle mesh in its rest pose, a kinematic tree and vertex labels.

Paper Section II-A: a rigid model is a surface mesh; an articulated one adds a kinematic
chain whose segments own the vertices (Eq. 2). Units are metres. Axes are the mesh file's
own (the model frame); the pose ``object2world`` places it in the world.

``skeleton.json`` (articulated models)::

    {"joints":   [{"name": "l_knee", "parent": "l_hip_z" | null, "axis": [x, y, z],
                   "point": [x, y, z], "lower": -2.3, "upper": 0.0}, ...],   # radians, metres
     "segments": [{"name": "torso", "joint": null}, {"name": "l_shin", "joint": "l_knee"}, ...],
     "vertex_segments": [0, 0, 3, ...]}         # one segment index per mesh vertex

``parent: null`` hangs a joint off the root segment; ``point``/``axis`` are in the rest-pose
model frame; limits default to none. ``segments`` defaults to a root plus one per joint.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from cuetrack.errors import FileFormatError, ModelError, read_json
from cuetrack.geometry.chain import Joint, KinematicTree, Pose, Segment, rigid_tree


@dataclass(eq=False)
class Model:
    """A mesh model, rigid or articulated.

    Attributes
    ----------
    vertices : (V, 3) float
        Rest-pose vertices in the model frame, metres.
    faces : (F, 3) int
        Triangles, counter-clockwise seen from outside.
    tree : KinematicTree
        Joints and segments; :func:`rigid_tree` for rigid models.
    vertex_segments : (V,) int
        Segment of every vertex (all 0 for rigid models).
    uv : (V, 2) float or None
        Texture coordinates in [0, 1], v up (OBJ convention).
    texture : (H, W, 3) uint8 or None
    vertex_colors : (V, 3) uint8 or None
    name : str
    """

    vertices: np.ndarray
    faces: np.ndarray
    tree: KinematicTree = field(default_factory=rigid_tree)
    vertex_segments: np.ndarray | None = None
    uv: np.ndarray | None = None
    texture: np.ndarray | None = None
    vertex_colors: np.ndarray | None = None
    name: str = "model"

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=np.float64)
        f = np.asarray(self.faces)
        if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 3:
            raise ModelError(f"expected (V >= 3, 3) vertices for model `{self.name}`, got shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ModelError(f"expected finite vertices for model `{self.name}`, got NaN or inf")
        if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 1:
            raise ModelError(f"expected (F >= 1, 3) triangle faces for model `{self.name}`, got shape {f.shape}")
        f = f.astype(np.int64)
        if f.min() < 0 or f.max() >= v.shape[0]:
            raise ModelError(f"expected face indices in [0, {v.shape[0] - 1}] for model `{self.name}`")
        areas = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
        if areas.sum() <= 1e-12:
            raise ModelError(f"expected a mesh with non-zero area for model `{self.name}`, got a degenerate one")
        if np.ptp(v, axis=0).min() <= 1e-9 * max(np.ptp(v, axis=0).max(), 1e-300):
            raise ModelError(f"expected a 3D mesh for model `{self.name}`, got a flat one (zero extent along an axis)")
        self.vertices, self.faces = v, f
        if self.vertex_segments is None:
            self.vertex_segments = np.zeros(v.shape[0], dtype=np.int64)
        labels = np.asarray(self.vertex_segments)
        if labels.shape != (v.shape[0],):
            raise ModelError(f"expected one segment label per vertex ({v.shape[0]}), got shape {labels.shape}")
        labels = labels.astype(np.int64)
        if labels.min() < 0 or labels.max() >= self.tree.num_segments:
            raise ModelError(
                f"expected segment labels in [0, {self.tree.num_segments - 1}], got [{labels.min()}, {labels.max()}]"
            )
        self.vertex_segments = labels
        if self.uv is not None:
            self.uv = np.asarray(self.uv, dtype=np.float64)
            if self.uv.shape != (v.shape[0], 2):
                raise ModelError(f"expected (V, 2) uv coordinates, got shape {self.uv.shape}")

    # -- derived quantities ---------------------------------------------------------------
    @property
    def is_articulated(self) -> bool:
        return self.tree.num_joints > 0

    @cached_property
    def face_segments(self) -> np.ndarray:
        """(F,) segment of each triangle (its first vertex's label)."""
        return self.vertex_segments[self.faces[:, 0]]

    @cached_property
    def diameter(self) -> float:
        """Largest distance between two rest-pose vertices, metres.

        The farthest pair lies on the convex hull, so only the hull's vertices are compared:
        exactly up to 4000 of them; for larger hulls the best of all pairs in a 4000-vertex
        sample and of farthest-point walks from the six axis-extreme vertices (each walk
        jumps to the vertex farthest from the current one until the distance stops growing),
        which catches isolated far vertices that a sample misses.
        """
        v = self.vertices
        if v.shape[0] > 64:
            try:
                from scipy.spatial import ConvexHull

                v = v[ConvexHull(v).vertices]
            except Exception:  # flat or degenerate point sets: every vertex is a candidate
                pass
        if v.shape[0] <= 4000:
            return _max_pairwise_distance(v)
        best = _max_pairwise_distance(v[np.random.default_rng(0).choice(v.shape[0], 4000, replace=False)])
        for start in np.concatenate([v.argmin(0), v.argmax(0)]):
            current, reach = int(start), 0.0
            for _ in range(16):
                distances = np.linalg.norm(v - v[current], axis=1)
                farthest = int(np.argmax(distances))
                if distances[farthest] <= reach:
                    break
                current, reach = farthest, float(distances[farthest])
            best = max(best, reach)
        return best

    @cached_property
    def back_face_sign(self) -> int:
        """+1 for a closed, consistently wound mesh with outward normals (counter-clockwise
        seen from outside), -1 for one wound the other way, 0 otherwise (open borders,
        edges of more than two faces, inconsistent winding, zero volume).

        Vertices at the same position (texture seams) count as one. For a closed mesh the
        first surface a ray from outside meets faces the camera, so the tracking render may
        skip the faces turned away from it (the sign of their projected area, in the
        rasteriser's convention, is this value).
        """
        _, merged = np.unique(self.vertices, axis=0, return_inverse=True)
        faces = merged.reshape(-1)[self.faces]
        a, b, c = faces.T
        if np.any((a == b) | (b == c) | (c == a)):
            return 0  # a face collapsed by the merge
        count = int(faces.max()) + 1
        edges = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        codes = np.sort(edges[:, 0] * count + edges[:, 1])
        if np.any(codes[1:] == codes[:-1]):
            return 0  # an edge walked twice the same way: non-manifold or inconsistent
        reverse = edges[:, 1] * count + edges[:, 0]
        found = np.minimum(np.searchsorted(codes, reverse), codes.size - 1)
        if np.any(codes[found] != reverse):
            return 0  # an edge with no opposite: an open border
        v = self.vertices
        f = self.faces
        volume = float(np.einsum("ij,ij->", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]]))) / 6.0
        scale = float(np.ptp(v, axis=0).prod())
        if not abs(volume) > 1e-9 * scale:
            return 0
        return 1 if volume > 0 else -1

    @cached_property
    def center(self) -> np.ndarray:
        """(3,) centre of the rest-pose bounding box."""
        return 0.5 * (self.vertices.min(0) + self.vertices.max(0))

    def rest_pose(self, object2world=None) -> Pose:
        return Pose(np.eye(4) if object2world is None else object2world, np.zeros(self.tree.num_joints))

    def posed_vertices(self, pose: Pose) -> np.ndarray:
        """(V, 3) world positions of the vertices at ``pose`` (Eq. 2)."""
        return self.tree.posed_points(pose, self.vertices, self.vertex_segments)

    def vertex_normals(self, vertices=None) -> np.ndarray:
        """(V, 3) area-weighted unit normals of the mesh with the given vertex positions."""
        v = self.vertices if vertices is None else vertices
        f = self.faces
        n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        out = np.zeros_like(v)
        for i in range(3):
            np.add.at(out, f[:, i], n)
        norm = np.linalg.norm(out, axis=1, keepdims=True)
        return out / np.maximum(norm, 1e-300)


# -- tracking mesh --------------------------------------------------------------------------
def simplified_model(model: Model, max_faces: int) -> Model:
    """A rigid model's mesh reduced to about ``max_faces`` triangles, for tracking.

    Not in the paper. The tracker renders the model several times per frame and camera, and
    the rasteriser's cost grows with the number of triangles however small they project
    (a 375 000-face mesh renders in 30 ms at 640x480, its 5 856-face original in 3 ms). A scanned
    or CAD mesh of hundreds of thousands of faces has far more triangles than its silhouette has
    pixels; a simplified copy draws the same silhouette for a fraction of the cost.

    Vertices at the same position (texture seams) are merged first, then edges are collapsed by
    quadric error (``fast_simplification``), open borders kept. The model frame, and so every
    pose, is the original's. Texture coordinates and colours are dropped: the tracker learns the
    object's appearance from the images. Models with at most ``max_faces`` faces, articulated
    models (whose segment labels would have to follow the collapses) and ``max_faces`` 0 come
    back unchanged.
    """
    max_faces = int(max_faces)
    if max_faces <= 0 or model.is_articulated or len(model.faces) <= max_faces:
        return model
    import fast_simplification
    import trimesh

    mesh = trimesh.Trimesh(model.vertices, model.faces, process=True)
    mesh.remove_unreferenced_vertices()
    vertices, faces = fast_simplification.simplify(
        np.asarray(mesh.vertices, np.float64),
        np.asarray(mesh.faces, np.int64),
        target_count=max_faces,
        preserve_border=True,
    )
    used = np.unique(faces)
    remap = np.full(len(vertices), -1, np.int64)
    remap[used] = np.arange(len(used))
    try:
        return Model(vertices[used], remap[faces], name=model.name)
    except ModelError as exc:
        raise ModelError(
            f"simplifying model `{model.name}` to {max_faces} faces gave a degenerate mesh ({exc}); "
            "raise `max_faces` or set it to 0"
        ) from None


# -- loading ------------------------------------------------------------------------------
def load_mesh(path, scale: float = 1.0, name: str | None = None) -> Model:
    """Read a rigid model from OBJ, PLY, STL, GLB/GLTF or OFF with trimesh.

    Parameters
    ----------
    path : path-like
        Mesh file. Multiple meshes in one file are merged.
    scale : float
        Multiplies coordinates, e.g. 0.001 for millimetre files.
    """
    import trimesh

    path = Path(path)
    if not path.exists():
        raise FileFormatError(path, "file not found")
    try:
        loaded = trimesh.load(path, process=False, force=None)
    except Exception as exc:  # trimesh raises many types on bad files
        raise FileFormatError(path, f"cannot read mesh: {exc}") from None
    if isinstance(loaded, trimesh.Scene):
        geometries = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)] if loaded.geometry else []
        if not geometries:
            raise FileFormatError(path, "no triangle mesh in the file")
        mesh = geometries[0] if len(geometries) == 1 else trimesh.util.concatenate(geometries)
    elif isinstance(loaded, trimesh.Trimesh):
        mesh = loaded
    else:
        raise FileFormatError(path, f"expected a triangle mesh, got {type(loaded).__name__}")
    if len(mesh.faces) == 0 or len(mesh.vertices) < 3:
        raise FileFormatError(path, "the mesh is empty (no faces)")
    uv = texture = colors = None
    visual = mesh.visual
    try:
        if getattr(visual, "kind", None) == "texture" and visual.uv is not None and len(visual.uv) == len(mesh.vertices):
            uv = np.asarray(visual.uv, dtype=np.float64)
            image = getattr(visual.material, "image", None)
            if image is None and hasattr(visual.material, "baseColorTexture"):
                image = visual.material.baseColorTexture
            if image is not None:
                texture = np.asarray(image.convert("RGB"))
        elif getattr(visual, "kind", None) == "vertex":
            colors = np.asarray(visual.vertex_colors)[:, :3].astype(np.uint8)
    except Exception:  # a broken material should not stop geometry loading
        uv = texture = colors = None
    try:
        return Model(
            np.asarray(mesh.vertices, dtype=np.float64) * scale,
            np.asarray(mesh.faces, dtype=np.int64),
            uv=uv if texture is not None else None,
            texture=texture,
            vertex_colors=colors,
            name=name or path.stem,
        )
    except ModelError as exc:
        raise ModelError(f"{path}: {exc}") from None


def load_skeleton(path, num_vertices: int) -> tuple[KinematicTree, np.ndarray]:
    """Read ``skeleton.json`` (see the module docstring) -> (tree, vertex_segments)."""
    path = Path(path)
    data = read_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("joints"), list):
        raise FileFormatError(path, "expected an object with a `joints` list", field="joints")
    raw = data["joints"]
    names = []
    for i, item in enumerate(raw):
        if not isinstance(item, dict) or not isinstance(item.get("name"), str):
            raise FileFormatError(path, "expected an object with a string `name`", field=f"joints[{i}]")
        names.append(item["name"])
    if len(set(names)) != len(names):
        raise FileFormatError(path, "duplicate joint names", field="joints")
    parents = {}
    for i, item in enumerate(raw):
        parent = item.get("parent")
        if parent is not None and parent not in names:
            raise FileFormatError(path, f"unknown parent `{parent}`", field=f"joints[{i}].parent")
        parents[item["name"]] = parent
    # Order parents first; detect cycles.
    order, state = [], {}

    def visit(name, trail):
        if state.get(name) == "done":
            return
        if state.get(name) == "open":
            raise FileFormatError(path, f"cycle in the skeleton: {' -> '.join(trail + [name])}", field="joints")
        state[name] = "open"
        if parents[name] is not None:
            visit(parents[name], trail + [name])
        state[name] = "done"
        order.append(name)

    for name in names:
        visit(name, [])
    new_index = {name: i for i, name in enumerate(order)}
    joints = []
    for name in order:
        i = names.index(name)
        item = raw[i]
        try:
            axis = np.asarray(item["axis"], dtype=np.float64)
            point = np.asarray(item.get("point", [0, 0, 0]), dtype=np.float64)
        except KeyError:
            raise FileFormatError(path, "missing", field=f"joints[{i}].axis") from None
        except (TypeError, ValueError):
            raise FileFormatError(path, "expected numbers", field=f"joints[{i}].axis/point") from None
        if axis.shape != (3,) or point.shape != (3,) or not np.all(np.isfinite(axis)) or not np.all(np.isfinite(point)):
            raise FileFormatError(path, "expected 3 finite numbers each", field=f"joints[{i}].axis/point")
        if np.linalg.norm(axis) < 1e-12:
            raise FileFormatError(path, "expected a non-zero axis", field=f"joints[{i}].axis")
        try:
            lower = float(item["lower"]) if item.get("lower") is not None else -np.inf
            upper = float(item["upper"]) if item.get("upper") is not None else np.inf
        except (TypeError, ValueError):
            raise FileFormatError(path, "expected numbers (radians) or null", field=f"joints[{i}].lower/upper") from None
        if not lower <= upper:
            raise FileFormatError(path, f"expected lower <= upper, got {lower} > {upper}", field=f"joints[{i}].lower")
        parent = parents[name]
        joints.append(Joint(name, -1 if parent is None else new_index[parent], axis, point, lower, upper))
    raw_segments = data.get("segments")
    if raw_segments is None:
        segments = None
    else:
        if not isinstance(raw_segments, list):
            raise FileFormatError(path, f"expected a list, got {type(raw_segments).__name__}", field="segments")
        segments = []
        for i, item in enumerate(raw_segments):
            joint = item.get("joint") if isinstance(item, dict) else None
            if not isinstance(item, dict) or "name" not in item:
                raise FileFormatError(path, "expected an object with `name`", field=f"segments[{i}]")
            if joint is not None and joint not in new_index:
                raise FileFormatError(path, f"unknown joint `{joint}`", field=f"segments[{i}].joint")
            segments.append(Segment(str(item["name"]), -1 if joint is None else new_index[joint]))
    tree = KinematicTree(joints, segments)
    labels = data.get("vertex_segments")
    if labels is None:
        raise FileFormatError(path, "missing", field="vertex_segments")
    try:
        labels = np.asarray(labels)
    except ValueError:
        raise FileFormatError(path, "expected a flat list of integers", field="vertex_segments") from None
    if labels.shape != (num_vertices,) or labels.dtype.kind not in "iu":
        raise FileFormatError(
            path, f"expected {num_vertices} integer labels (one per mesh vertex), got shape {labels.shape}",
            field="vertex_segments",
        )
    if labels.min() < 0 or labels.max() >= tree.num_segments:
        raise FileFormatError(path, f"expected labels in [0, {tree.num_segments - 1}]", field="vertex_segments")
    return tree, labels.astype(np.int64)


def save_skeleton(path, tree: KinematicTree, vertex_segments) -> None:
    """Write ``skeleton.json`` for a tree and per-vertex labels."""

    def limit(x):
        return None if not np.isfinite(x) else float(x)

    data = {
        "joints": [
            {
                "name": j.name,
                "parent": None if j.parent < 0 else tree.joints[j.parent].name,
                "axis": np.asarray(j.axis, float).tolist(),
                "point": np.asarray(j.point, float).tolist(),
                "lower": limit(j.lower),
                "upper": limit(j.upper),
            }
            for j in tree.joints
        ],
        "segments": [
            {"name": s.name, "joint": None if s.joint < 0 else tree.joints[s.joint].name} for s in tree.segments
        ],
        "vertex_segments": np.asarray(vertex_segments).astype(int).tolist(),
    }
    Path(path).write_text(json.dumps(data))


def load_model(path, skeleton=None, scale: float = 1.0) -> Model:
    """Read a rigid model (mesh file) or an articulated one (mesh + ``skeleton.json``).

    If ``skeleton`` is None and a ``skeleton.json`` lies beside the mesh, it is used.
    """
    model = load_mesh(path, scale=scale)
    if skeleton is None:
        candidate = Path(path).with_name("skeleton.json")
        skeleton = candidate if candidate.exists() else None
    if skeleton is None:
        return model
    tree, labels = load_skeleton(skeleton, model.vertices.shape[0])
    # Joint points are in the mesh frame: scale them with the mesh.
    if scale != 1.0:
        tree = KinematicTree(
            [Joint(j.name, j.parent, j.axis, np.asarray(j.point) * scale, j.lower, j.upper) for j in tree.joints],
            tree.segments,
        )
    return Model(model.vertices, model.faces, tree, labels, model.uv, model.texture, model.vertex_colors, model.name)


def save_model(folder, model: Model, mesh_name: str = "model.obj") -> Path:
    """Write a model's mesh (OBJ, with texture when present) and ``skeleton.json`` into ``folder``."""
    import trimesh
    from PIL import Image

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if model.uv is not None and model.texture is not None:
        material = trimesh.visual.material.SimpleMaterial(image=Image.fromarray(model.texture))
        visual = trimesh.visual.TextureVisuals(uv=model.uv, image=Image.fromarray(model.texture), material=material)
        mesh = trimesh.Trimesh(model.vertices, model.faces, visual=visual, process=False)
    elif model.vertex_colors is not None:
        mesh = trimesh.Trimesh(model.vertices, model.faces, vertex_colors=model.vertex_colors, process=False)
    else:
        mesh = trimesh.Trimesh(model.vertices, model.faces, process=False)
    path = folder / mesh_name
    mesh.export(path)
    if model.is_articulated:
        save_skeleton(folder / "skeleton.json", model.tree, model.vertex_segments)
    return path


def _max_pairwise_distance(points: np.ndarray) -> float:
    """Largest distance between two of the points (all pairs)."""
    d2 = (points * points).sum(1)
    return float(np.sqrt(max((d2[:, None] + d2[None, :] - 2 * points @ points.T).max(), 0.0)))
