"""The BOP dataset layout (Hodaň et al., Benchmark for 6D Object Pose Estimation).

A BOP scene is a folder of one camera's frames with per-image intrinsics and the ground-truth
pose of every annotated object; its dataset root holds the meshes::

    DATASET/
      models/obj_000005.ply             mesh in millimetres (models_eval/ and models_cad/ too)
      test/000048/                       a scene (train_*/ and val/ scenes alike)
        scene_camera.json                {"1": {"cam_K": [9 numbers, row-major], "depth_scale": ...}, ...}
        scene_gt.json                    {"1": [{"obj_id": 5, "cam_R_m2c": [9], "cam_t_m2c": [3]}, ...], ...}
        rgb/000001.png                   (or .jpg; gray/ for grey-level datasets)
        mask_visib/000001_000000.png     visible mask of annotation 0 of image 1 (optional)

``cam_t_m2c`` is in millimetres and maps the model's (millimetre) coordinates into the camera,
``cam_R_m2c`` row-major. Images are undistorted (BOP's convention).

Mapping to the :class:`~cuetrack.io.sequence.Sequence` interface: the scene's image ids in
increasing order are frames 0, 1, ...; one camera ``cam0`` with identity extrinsics (the world
frame is the camera frame, as for RBOT; a moving camera's ``cam_R_w2c`` is not used, the object's
pose relative to the camera is what is tracked); ``T_world_object`` = the object's ``m2c`` pose
with the translation in metres; the mesh scaled by 0.001. One object is tracked: ``object_id``
(BOP's ``obj_id``), by default the scene's only one; where an image holds several instances of
it, ``instance`` k is its k-th annotation in every image (0, the first, by default; BOP lists a
scene's instances in the same order in each image). Frames where the object is not annotated have no ground truth. The
other objects annotated in the first image are the scene's known objects
(:attr:`BopSequence.known_objects`: ``cuetrack track --known-objects`` tracks them alongside,
each hiding what it covers of the others). The
intrinsics must be the same in every image (a varying ``cam_K`` is refused). Depth is not used.
The single-sensor layout is read (the classic datasets: LM, LM-O, T-LESS, YCB-V, HB, IC-BIN,
TUD-L, ITODD); the per-sensor files of the newer multi-sensor datasets
(``scene_camera_<sensor>.json``, ``rgb_<sensor>/``) are not.

:func:`export_bop` writes a synthetic sequence in this layout, so that other tools that read BOP
can run on the same data.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from cuetrack.camera import Camera, CameraRig
from cuetrack.errors import FileFormatError, InputError, read_json
from cuetrack.geometry.chain import Pose
from cuetrack.io.sequence import DatasetSequence, PoseRecord, open_sequence, read_image

#: Image folders of a BOP scene, in the order looked for.
IMAGE_FOLDERS = ("rgb", "gray")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff")


def _read_json(path: Path) -> dict:
    data = read_json(path)
    if not isinstance(data, dict):
        raise FileFormatError(path, "expected a JSON object keyed by image id")
    return data


def _by_image_id(data: dict, path: Path) -> dict[int, object]:
    """The entries of a per-image BOP file keyed by integer image id, in increasing order."""
    out = {}
    for key, value in data.items():
        try:
            out[int(key)] = value
        except ValueError:
            raise FileFormatError(path, f"expected integer image ids as keys, got {key!r}") from None
    return dict(sorted(out.items()))


def _numbers(value, count: int, path: Path, where: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        array = np.zeros(0)
    if array.shape != (count,) or not np.all(np.isfinite(array)):
        raise FileFormatError(path, f"expected {count} finite numbers, got {value!r}"[:200], field=where)
    return array


def read_scene_camera(path) -> tuple[list[int], np.ndarray]:
    """``scene_camera.json`` -> (image ids in increasing order, the (3, 3) intrinsics K).

    Raises ``FileFormatError`` when ``cam_K`` is missing, malformed or differs between images.
    """
    path = Path(path)
    entries = _by_image_id(_read_json(path), path)
    ids = list(entries)
    if not ids:
        raise FileFormatError(path, "expected at least one image")
    matrices = []
    for image_id, entry in entries.items():
        if not isinstance(entry, dict) or "cam_K" not in entry:
            raise FileFormatError(path, "missing", field=f"{image_id}.cam_K")
        matrices.append(_numbers(entry["cam_K"], 9, path, f"{image_id}.cam_K").reshape(3, 3))
    reference = matrices[0]
    for image_id, k in zip(ids, matrices):
        if not np.allclose(k, reference, rtol=1e-6, atol=1e-6):
            raise FileFormatError(
                path,
                f"expected the same intrinsics in every image, got cam_K of image {image_id} "
                f"different from image {ids[0]} (a zooming camera is not supported)",
            )
    return ids, reference


def read_scene_gt(path, object_id: int | None = None, instance: int = 0) -> tuple[int, dict[int, np.ndarray]]:
    """``scene_gt.json`` -> (the object id, {image id: (4, 4) object2camera in metres}).

    ``object_id`` None: the scene must annotate exactly one object id. Of several instances of
    the object in one image, the ``instance``-th annotation is taken (images with fewer have no
    pose).
    """
    object_id, poses, _ = _scene_gt(Path(path), object_id, instance)
    return object_id, poses


def _scene_gt(path: Path, object_id: int | None, instance: int = 0):
    """:func:`read_scene_gt` plus {image id: index of the object's annotation in that image}."""
    entries = _by_image_id(_read_json(path), path)
    present: set[int] = set()
    for image_id, listed in entries.items():
        if not isinstance(listed, list):
            raise FileFormatError(path, "expected a list of annotations", field=str(image_id))
        for a in listed:
            if not isinstance(a, dict) or not isinstance(a.get("obj_id"), int):
                raise FileFormatError(path, "expected annotations with an integer obj_id", field=str(image_id))
            present.add(int(a["obj_id"]))
    if object_id is None:
        if len(present) != 1:
            raise InputError(
                f"expected a scene with one object or an object id (--object), got objects "
                f"{sorted(present)} in {path}"
            )
        object_id = present.pop()
    elif int(object_id) not in present:
        raise InputError(f"expected object {object_id} in {path}, got objects {sorted(present)}")
    object_id = int(object_id)
    poses, indices = {}, {}
    for image_id, listed in entries.items():
        seen = 0
        for index, a in enumerate(listed):
            if a["obj_id"] != object_id:
                continue
            seen += 1
            if seen <= instance:
                continue
            t = np.eye(4)
            t[:3, :3] = _numbers(a.get("cam_R_m2c"), 9, path, f"{image_id}.cam_R_m2c").reshape(3, 3)
            t[:3, 3] = _numbers(a.get("cam_t_m2c"), 3, path, f"{image_id}.cam_t_m2c") * 1e-3
            poses[image_id], indices[image_id] = t, index
            break
    if not poses:
        raise InputError(f"expected instance {instance} of object {object_id} in {path}, got fewer instances")
    return object_id, poses, indices


def _find_model(scene_dir: Path, object_id: int) -> Path | None:
    name = f"obj_{object_id:06d}.ply"
    for root in (scene_dir.parent.parent, scene_dir.parent, scene_dir):
        for folder in ("models", "models_cad", "models_eval"):
            if (root / folder / name).is_file():
                return root / folder / name
    return None


class BopSequence(DatasetSequence):
    """A BOP scene read in place, one object tracked, with the :class:`Sequence` interface."""

    def __init__(
        self, scene_dir, object_id: int | None = None, *, instance: int = 0, model_file=None,
        model_scale: float = 1e-3, num_frames: int | None = None, initial_pose: Pose | None = None,
    ):
        scene_dir = Path(scene_dir)
        camera_file = scene_dir / "scene_camera.json"
        if not camera_file.is_file():
            raise InputError(f"expected a BOP scene folder with scene_camera.json, got {scene_dir}")
        self.image_ids, k = read_scene_camera(camera_file)
        if num_frames is not None:
            self.image_ids = self.image_ids[: max(int(num_frames), 1)]
        #: the largest step between consecutive image ids (1: every image of the video)
        self.largest_image_step = int(np.diff(self.image_ids).max()) if len(self.image_ids) > 1 else 1
        folder = next((scene_dir / f for f in IMAGE_FOLDERS if (scene_dir / f).is_dir()), None)
        if folder is None:
            raise InputError(f"expected an image folder ({' or '.join(IMAGE_FOLDERS)}/) in {scene_dir}")
        self.images_dir = folder
        self._suffix = self._image_suffix(folder, self.image_ids[0])
        gt_file = scene_dir / "scene_gt.json"
        self._object2camera: dict[int, np.ndarray] = {}
        self._annotation: dict[int, int] = {}
        if gt_file.is_file():
            object_id, self._object2camera, self._annotation = _scene_gt(gt_file, object_id, int(instance))
        elif object_id is None or initial_pose is None:
            raise InputError(
                f"expected scene_gt.json in {scene_dir}, or an object id (--object) and an initial pose "
                "(--initial-pose) for a scene without ground truth"
            )
        self._initial_pose = initial_pose
        self.object_id = int(object_id)
        self.instance = int(instance)
        if model_file is None:
            model_file = _find_model(scene_dir, self.object_id)
            if model_file is None:
                raise InputError(
                    f"expected models/obj_{self.object_id:06d}.ply in the dataset root of {scene_dir} "
                    "(two folders up), got none; give the mesh with --model"
                )
        self._model_file = Path(model_file)
        self._model_scale = float(model_scale)
        first = read_image(self.image_path(0, "cam0"))
        camera = Camera("cam0", first.shape[1], first.shape[0], k, np.zeros(0), np.eye(4))
        meta = {
            "name": f"{scene_dir.parent.name}-{scene_dir.name}-obj{self.object_id}"
            + (f"-{self.instance}" if self.instance else ""),
            "num_frames": len(self.image_ids),
            "fps": 30.0,
            "source": "bop",
            "bop_object": self.object_id,
            "articulated": False,
        }
        self._gt_file = gt_file
        super().__init__(scene_dir, meta, CameraRig([camera]))

    @staticmethod
    def _image_suffix(folder: Path, image_id: int) -> str:
        for suffix in IMAGE_SUFFIXES:
            if (folder / f"{image_id:06d}{suffix}").is_file():
                return suffix
        raise InputError(f"expected image {image_id:06d}.png (or .jpg) in {folder}, got none")

    def image_path(self, frame: int, camera: str) -> Path:
        return self.images_dir / f"{self.image_ids[int(frame)]:06d}{self._suffix}"

    def mask_path(self, frame: int, camera: str) -> Path:
        image_id = self.image_ids[int(frame)]
        index = self._annotation.get(image_id)
        if index is None:
            return self.path / "__no_masks__" / f"{image_id:06d}.png"
        return self.path / "mask_visib" / f"{image_id:06d}_{index:06d}.png"

    def occlusion_path(self, frame: int, camera: str) -> Path:
        return self.path / "__no_masks__" / f"{int(frame):06d}.png"

    @property
    def has_ground_truth(self) -> bool:
        return bool(self._object2camera)

    def gt_records(self) -> list[PoseRecord]:
        return [
            PoseRecord(frame, self._object2camera[image_id])
            for frame, image_id in enumerate(self.image_ids)
            if image_id in self._object2camera
        ]

    @property
    def known_objects(self):
        """The other objects annotated in the scene's first image (every instance), with their
        ground-truth poses by frame and their meshes from the dataset's ``models/``: a scene's
        objects that hide one another, tracked alongside with ``cuetrack track --known-objects``.
        Objects without a mesh are left out; none without ``scene_gt.json``."""
        cached = getattr(self, "_known", None)
        if cached is not None:
            return cached
        from cuetrack.io.sequence import KnownObject
        from cuetrack.model.mesh import load_model

        self._known = []
        if not self._gt_file.is_file():
            return self._known
        models = {}
        for object_id, instance in objects_in_first_image(self.path):
            if (object_id, instance) == (self.object_id, self.instance):
                continue
            mesh = _find_model(self.path, object_id)
            if mesh is None:
                continue
            if object_id not in models:
                models[object_id] = load_model(mesh, scale=1e-3)  # the dataset's meshes: mm
            _, poses, _ = _scene_gt(self._gt_file, object_id, instance)
            by_frame = {f: Pose(poses[i]) for f, i in enumerate(self.image_ids) if i in poses}
            name = f"obj{object_id}" + (f"-{instance}" if instance else "")
            self._known.append(KnownObject(name, "object", models[object_id], by_frame))
        return self._known

    @property
    def initial_pose(self) -> Pose:
        if self._initial_pose is not None:
            return self._initial_pose
        first = self.image_ids[0]
        if first not in self._object2camera:
            raise InputError(
                f"expected the pose of object {self.object_id} in the first image ({first}) of "
                f"{self._gt_file} for the initial pose, got none"
            )
        return Pose(self._object2camera[first])


def open_bop(
    scene_dir, object_id: int | str | None = None, model_file=None, *, instance: int = 0,
    num_frames: int | None = None, initial_pose: Pose | None = None, model_scale: float = 1e-3,
) -> BopSequence:
    """Open a BOP scene folder in place (see the module docstring and :class:`BopSequence`);
    ``object_id`` may also be the text ``"ID"`` or ``"ID:INSTANCE"`` (:func:`parse_object`)."""
    if isinstance(object_id, str):
        object_id, instance = parse_object(object_id)
    return BopSequence(
        scene_dir, object_id, instance=instance, model_file=model_file, num_frames=num_frames,
        initial_pose=initial_pose, model_scale=model_scale,
    )


def parse_object(text: str) -> tuple[int, int]:
    """``"ID"`` or ``"ID:K"`` (obj_id, instance k from 0) -> (obj_id, k)."""
    try:
        parts = [int(v) for v in str(text).split(":")]
    except ValueError:
        parts = []
    if len(parts) not in (1, 2) or parts[0] < 1 or (len(parts) == 2 and parts[1] < 0):
        raise InputError(f"expected an object id ID or ID:INSTANCE (ID >= 1, INSTANCE >= 0), got {text!r}")
    return parts[0], parts[1] if len(parts) == 2 else 0


def is_bop_scene(path) -> bool:
    path = Path(path)
    return path.is_dir() and (path / "scene_camera.json").is_file()


def bop_scenes(path) -> list[Path]:
    """The scene folders at ``path``: a scene, a split folder of scenes (``test/``), or a
    dataset root with a ``test/`` split; sorted by name."""
    path = Path(path)
    if is_bop_scene(path):
        return [path]
    for folder in (path, path / "test"):
        if folder.is_dir():
            scenes = sorted(p for p in folder.iterdir() if is_bop_scene(p))
            if scenes:
                return scenes
    return []


def objects_in_first_image(scene_dir) -> list[tuple[int, int]]:
    """(obj_id, instance) of every annotation in a scene's first image (those a tracker can
    start on), sorted."""
    path = Path(scene_dir) / "scene_gt.json"
    entries = _by_image_id(_read_json(path), path)
    if not entries:
        return []
    first = next(iter(entries.values()))
    if not isinstance(first, list):
        raise FileFormatError(path, "expected a list of annotations for the first image")
    ids = [int(a["obj_id"]) for a in first if isinstance(a, dict) and isinstance(a.get("obj_id"), int)]
    return sorted((i, k) for i in set(ids) for k in range(ids.count(i)))


# -- writing --------------------------------------------------------------------------------
def export_bop(seq_dir, out_dir, *, scene_id: int = 0, object_id: int = 1, camera=0) -> Path:
    """Write one camera of a sequence folder as a BOP dataset: ``models/`` and ``test/<scene>/``.

    Parameters
    ----------
    seq_dir : path-like
        A rigid sequence folder with ground truth, or a set of them (``rbot_set.json``, as the
        ``rbot-style`` preset writes): then each variant becomes a scene, ``scene_id`` upwards,
        and the split folder ``test/`` is returned.
    out_dir : path-like
        The dataset root to write.
    scene_id, object_id : int
        BOP's scene and object ids.
    camera : int or str
        The camera to export (a BOP scene has one).

    Returns
    -------
    Path of the scene folder. Image ids start at 0 (frame k is image k); the mesh goes to
    ``models/obj_<id>.ply`` in millimetres, with ``models_info.json``; the visible masks to
    ``mask_visib/`` where the sequence has them. The sequence's known objects (its occluders'
    meshes and poses, :attr:`cuetrack.io.sequence.Sequence.known_objects`) are annotated too,
    as new objects numbered after the largest id in ``models/`` and ``object_id`` (no masks).
    """
    import trimesh

    if (Path(seq_dir) / "rbot_set.json").is_file():
        info_file = Path(seq_dir) / "rbot_set.json"
        info = read_json(info_file)
        variants = info.get("variants") if isinstance(info, dict) else None
        if not isinstance(variants, list) or not variants:
            raise FileFormatError(info_file, "expected a non-empty list", field="variants")
        for k, variant in enumerate(variants):
            export_bop(Path(seq_dir) / str(variant), out_dir, scene_id=scene_id + k, object_id=object_id, camera=camera)
        return Path(out_dir) / "test"
    seq = open_sequence(seq_dir)
    if seq.is_articulated:
        raise InputError(f"expected a rigid sequence for the BOP layout, got an articulated one in {seq.path}")
    if not seq.has_ground_truth:
        raise InputError(f"expected ground truth (gt/poses.jsonl) in {seq.path} for scene_gt.json, got none")
    cam = seq.cameras[seq.camera_index(camera)]
    if np.any(np.abs(cam.dist) > 0):
        raise InputError(
            f"expected an undistorted camera for the BOP layout, got distortion {cam.dist.tolist()} for `{cam.name}`"
        )
    out_dir = Path(out_dir)
    scene = out_dir / "test" / f"{int(scene_id):06d}"
    if (scene / "scene_camera.json").exists():
        raise InputError(f"expected a new scene folder, got an existing BOP scene in {scene}")
    (scene / "rgb").mkdir(parents=True, exist_ok=True)
    models = out_dir / "models"
    models.mkdir(parents=True, exist_ok=True)
    info_path = models / "models_info.json"
    info = read_json(info_path) if info_path.is_file() else {}  # other objects' entries kept
    known = seq.known_objects
    # the known objects' ids follow every id already there, so that no other export's mesh is replaced
    taken = [int(key) for key in info if str(key).isdigit()] + [int(object_id)]
    known_ids = [max(taken) + 1 + index for index in range(len(known))]
    for obj_id, model in zip([int(object_id)] + known_ids, [seq.model] + [o.model for o in known]):
        mesh = trimesh.Trimesh(model.vertices * 1e3, model.faces, process=False)
        if model.vertex_colors is not None:
            mesh.visual.vertex_colors = model.vertex_colors
        mesh.export(models / f"obj_{obj_id:06d}.ply")
        lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
        info[str(obj_id)] = {
            "diameter": float(model.diameter * 1e3),
            "min_x": float(lo[0]), "min_y": float(lo[1]), "min_z": float(lo[2]),
            "size_x": float(hi[0] - lo[0]), "size_y": float(hi[1] - lo[1]), "size_z": float(hi[2] - lo[2]),
        }
    info_path.write_text(json.dumps(info, indent=1))
    k = [float(v) for v in cam.K.ravel()]
    cameras, gt = {}, {}
    poses = {r.frame: cam.world2camera @ r.object2world for r in seq.gt_records()}

    def annotation(t, obj_id):
        return {
            "cam_R_m2c": [float(v) for v in t[:3, :3].ravel()],
            "cam_t_m2c": [float(v) * 1e3 for v in t[:3, 3]],
            "obj_id": int(obj_id),
        }

    for frame in range(seq.num_frames):
        source = seq.image_path(frame, cam.name)
        shutil.copy2(source, scene / "rgb" / f"{frame:06d}{source.suffix.lower()}")
        cameras[str(frame)] = {"cam_K": k, "depth_scale": 1.0}
        if frame in poses:
            gt[str(frame)] = [annotation(poses[frame], object_id)] + [
                annotation(cam.world2camera @ o.poses[frame].object2world, obj_id)
                for obj_id, o in zip(known_ids, known)
                if frame in o.poses
            ]
            mask = seq.mask(frame, cam.name)
            if mask is not None:
                (scene / "mask_visib").mkdir(exist_ok=True)
                from cuetrack.io.sequence import write_mask

                write_mask(scene / "mask_visib" / f"{frame:06d}_{0:06d}.png", mask)
    (scene / "scene_camera.json").write_text(json.dumps(cameras, indent=1))
    (scene / "scene_gt.json").write_text(json.dumps(gt, indent=1))
    return scene


__all__ = [
    "BopSequence",
    "bop_scenes",
    "export_bop",
    "is_bop_scene",
    "objects_in_first_image",
    "open_bop",
    "parse_object",
    "read_scene_camera",
    "read_scene_gt",
]
