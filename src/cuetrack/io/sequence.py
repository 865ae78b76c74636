"""Sequence folders and pose files (the files a user sees, DESIGN §9).

A sequence folder::

    SEQ/
      sequence.json        name, fps, num_frames, model path, articulated, initial pose, ...
      cameras.json         list of cameras (see :func:`cuetrack.camera.load_cameras`)
      model/               mesh in metres (+ skeleton.json for articulated models)
      images/<camera>/000000.png ...
      gt/poses.jsonl       one JSON object a line (schema below)
      gt/masks/<camera>/000000.png        visible-object masks (0 / 255)
      gt/occlusion/<camera>/000000.png    where occluders hide the object (0 / 255)
      objects/<k>-<name>/model.obj, poses.jsonl   known occluders (optional, see below)

``sequence.json``'s ``objects`` lists the scene's objects (``name``, ``role``); an entry with
``model`` and ``poses`` (paths relative to the folder) is a *known object*, e.g. an occluder whose
mesh and poses are known, which ``cuetrack track --known-objects`` tracks alongside
(:attr:`Sequence.known_objects`).

Pose lines (``gt/poses.jsonl`` and a run's ``poses.jsonl``)::

    {"frame": i, "T_world_object": [[r11, r12, r13, tx], ..., [0, 0, 0, 1]], "joints": {"name": rad}}

``T_world_object`` is ``object2world`` (row-major, metres); ``joints`` only for articulated models.
Extra keys are allowed and kept in :attr:`PoseRecord.extra`. :class:`PoseWriter` appends and flushes
one line per frame, so a crash keeps every finished frame; :func:`read_poses_jsonl` ignores a
truncated last line.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from cuetrack.camera import CameraRig, load_cameras
from cuetrack.errors import FileFormatError, InputError, read_json, read_text
from cuetrack.geometry.chain import Pose

FRAME_DIGITS = 6
SEQUENCE_FORMAT = "cuetrack-sequence"


def frame_name(frame: int, ext: str = ".png") -> str:
    return f"{int(frame):0{FRAME_DIGITS}d}{ext}"


# -- pose files -----------------------------------------------------------------------------
@dataclass
class PoseRecord:
    """One line of a pose file.

    Attributes
    ----------
    frame : int
    object2world : (4, 4) float
    joints : dict of str -> float
        Joint angles in radians (empty for rigid models).
    extra : dict
        Any other keys of the line.
    """

    frame: int
    object2world: np.ndarray
    joints: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def to_pose(self, joint_names=None) -> Pose:
        """The :class:`Pose`, joint angles in the order ``joint_names`` (missing joints -> 0)."""
        names = list(self.joints) if joint_names is None else list(joint_names)
        angles = np.array([float(self.joints.get(n, 0.0)) for n in names], dtype=np.float64)
        return Pose(self.object2world, angles)

    def to_json(self) -> dict:
        out = {
            "frame": int(self.frame),
            "T_world_object": np.asarray(self.object2world, float).tolist(),
        }
        if self.joints:
            out["joints"] = {str(k): float(v) for k, v in self.joints.items()}
        out.update(self.extra)
        return out


def pose_record(frame: int, pose, joint_names=None, **extra) -> PoseRecord:
    """A :class:`PoseRecord` from a :class:`Pose` (with the model's joint names) or a 4x4 array."""
    if isinstance(pose, Pose):
        matrix, angles = pose.object2world, pose.joint_angles
    else:
        matrix, angles = np.asarray(pose, dtype=np.float64), np.zeros(0)
    if matrix.shape != (4, 4):
        raise InputError(f"expected a (4, 4) transform for `pose`, got shape {matrix.shape}")
    if angles.size and (joint_names is None or len(joint_names) != angles.size):
        raise InputError(
            f"expected {angles.size} joint names for `joint_names`, got "
            f"{None if joint_names is None else len(joint_names)}"
        )
    joints = {str(n): float(a) for n, a in zip(joint_names or [], angles)}
    return PoseRecord(int(frame), matrix, joints, dict(extra))


def _parse_record(data, path, where: str) -> PoseRecord:
    """A :class:`PoseRecord` from one parsed JSON object; ``where`` ("line 3") names it in errors."""
    if not isinstance(data, dict):
        raise FileFormatError(path, f"expected a JSON object on {where}, got {type(data).__name__}")
    frame = data.get("frame")
    if not isinstance(frame, int) or isinstance(frame, bool) or frame < 0:
        raise FileFormatError(
            path,
            f"expected a non-negative integer on {where}, got {data.get('frame')!r}",
            field="frame",
        )
    try:
        matrix = np.asarray(data["T_world_object"], dtype=np.float64)
    except KeyError:
        raise FileFormatError(path, f"missing on {where}", field="T_world_object") from None
    except (TypeError, ValueError):
        raise FileFormatError(
            path, f"expected numbers on {where}", field="T_world_object"
        ) from None
    if matrix.shape != (4, 4):
        raise FileFormatError(
            path, f"expected a 4x4 nested list on {where}, got shape {matrix.shape}",
            field="T_world_object",
        )
    if not np.all(np.isfinite(matrix)):
        raise FileFormatError(
            path, f"expected finite numbers on {where}, got NaN or inf", field="T_world_object"
        )
    try:
        Pose(matrix)
    except InputError:
        raise FileFormatError(
            path,
            f"expected a rigid transform on {where} (orthonormal rotation with determinant +1, "
            "last row 0 0 0 1)",
            field="T_world_object",
        ) from None
    joints = data.get("joints") or {}
    if not isinstance(joints, dict) or not all(
        isinstance(v, (int, float)) for v in joints.values()
    ):
        raise FileFormatError(
            path, f"expected an object of joint angles (radians) on {where}", field="joints"
        )
    extra = {k: v for k, v in data.items() if k not in ("frame", "T_world_object", "joints")}
    return PoseRecord(data["frame"], matrix, {k: float(v) for k, v in joints.items()}, extra)


def read_poses_jsonl(path) -> list[PoseRecord]:
    """Read a pose file (schema in the module docstring), sorted by frame.

    A last line without its newline that does not parse (an interrupted write) is ignored;
    any other malformed line raises :class:`FileFormatError` naming the line.
    """
    path = Path(path)
    text = read_text(path)
    lines = text.split("\n")
    records = {}
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            data = json.loads(line)
        except json.JSONDecodeError as exc:
            if number == len(lines) and not text.endswith("\n"):
                break  # interrupted write of the last frame
            raise FileFormatError(path, f"invalid JSON on line {number}: {exc.msg}") from None
        record = _parse_record(data, path, f"line {number}")
        records[record.frame] = record
    return [records[k] for k in sorted(records)]


class PoseWriter:
    """Append pose lines to a file, one per frame, flushed after each line.

    Use as a context manager or call :meth:`close`. ``append=False`` truncates the file first.
    """

    def __init__(self, path, joint_names=None, *, append: bool = False):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.joint_names = list(joint_names) if joint_names is not None else None
        self._file = open(self.path, "a" if append else "w")  # noqa: SIM115 (kept open across frames)

    def write(self, frame: int, pose, joints: dict | None = None, **extra) -> None:
        """Write one frame. ``pose``: a :class:`Pose`, a 4x4 array or a :class:`PoseRecord`."""
        if isinstance(pose, PoseRecord):
            record = pose
        else:
            record = pose_record(frame, pose, self.joint_names, **extra)
            if joints:
                record.joints.update({str(k): float(v) for k, v in joints.items()})
        self._file.write(json.dumps(record.to_json()) + "\n")
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# -- images ---------------------------------------------------------------------------------
def write_image(path, image: np.ndarray) -> None:
    """Write an RGB (H, W, 3) or grey (H, W) uint8 image as PNG."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    array = np.asarray(image)
    if array.ndim == 3:
        array = cv2.cvtColor(array, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(path), array, [cv2.IMWRITE_PNG_COMPRESSION, 3]):
        raise InputError(f"could not write image {path}")


def write_mask(path, mask: np.ndarray) -> None:
    """Write a boolean mask as an 8-bit PNG (0 / 255)."""
    write_image(path, np.asarray(mask, bool).astype(np.uint8) * 255)


def read_image(path, grey: bool = False) -> np.ndarray:
    """Read an image as RGB (H, W, 3) uint8, or grey (H, W) when ``grey``."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"expected an image file, got a missing file {path}")
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
    if image is None:
        raise FileFormatError(path, "cannot read the image (corrupt or not an image)")
    return image if grey else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


# -- sequences ------------------------------------------------------------------------------
def known_object_stem(index: int, name: str) -> str:
    """``<index>-<name>`` with the name's characters kept to letters, digits and ``._-``: the
    folder (synthetic scenes) or pose file (runs) of the ``index``-th known object."""
    return f"{int(index)}-{re.sub(r'[^A-Za-z0-9._-]+', '-', str(name)).strip('-') or 'object'}"


@dataclass
class KnownObject:
    """Another object of a sequence whose model and poses are known (e.g. an occluder).

    Attributes
    ----------
    name : str
    role : str
        ``"occluder"`` for the synthetic scenes' occluders.
    model : Model
    poses : dict of int -> Pose
        Ground-truth poses by frame (object -> world, the sequence's world frame).
    """

    name: str
    role: str
    model: object
    poses: dict


class Sequence:
    """A sequence folder, opened and validated (see the module docstring).

    Attributes
    ----------
    path : Path
    meta : dict
        The content of ``sequence.json``.
    cameras : CameraRig
    num_frames : int
    fps : float
    name : str
    """

    def __init__(self, path, meta: dict, cameras: CameraRig, *, validate: bool = True):
        self.path = Path(path)
        self.meta = meta
        self.cameras = cameras
        self.num_frames = int(meta["num_frames"])
        self.fps = float(meta.get("fps", 30.0))
        self.name = str(meta.get("name", self.path.name))
        self._model = None
        self._gt = None
        if validate:
            self.validate()

    # -- paths (overridden by other layouts, e.g. RBOT) -----------------------------------
    def image_path(self, frame: int, camera: str) -> Path:
        return self.path / "images" / camera / frame_name(frame)

    def mask_path(self, frame: int, camera: str) -> Path:
        return self.path / "gt" / "masks" / camera / frame_name(frame)

    def occlusion_path(self, frame: int, camera: str) -> Path:
        return self.path / "gt" / "occlusion" / camera / frame_name(frame)

    @property
    def gt_path(self) -> Path:
        return self.path / "gt" / "poses.jsonl"

    # -- checks ---------------------------------------------------------------------------
    def validate(self) -> None:
        """Check that every frame's image exists for every camera and that sizes match cameras.json.

        Reads the first image of each camera (size check); later frames are checked when read.
        """
        if self.num_frames < 1:
            raise FileFormatError(
                self.path / "sequence.json",
                f"expected num_frames >= 1, got {self.num_frames}",
                field="num_frames",
            )
        for camera in self.cameras:
            missing = [
                f for f in range(self.num_frames) if not self.image_path(f, camera.name).is_file()
            ]
            if missing:
                shown = ", ".join(str(f) for f in missing[:5]) + (
                    " ..." if len(missing) > 5 else ""
                )
                raise InputError(
                    f"expected {self.num_frames} frames for camera `{camera.name}` in {self.path}, "
                    f"got {len(missing)} missing (frames {shown}; first missing file "
                    f"{self.image_path(missing[0], camera.name)})"
                )
            self.image(0, camera.name)

    def camera_index(self, camera) -> int:
        return camera if isinstance(camera, int) else self.cameras.index(camera)

    def _camera_name(self, camera) -> str:
        return (
            self.cameras[camera].name
            if isinstance(camera, int)
            else self.cameras[self.cameras.index(camera)].name
        )

    def _check_frame(self, frame: int) -> int:
        if not 0 <= int(frame) < self.num_frames:
            raise InputError(
                f"expected a frame in [0, {self.num_frames - 1}] for `frame`, got {frame}"
            )
        return int(frame)

    # -- data -----------------------------------------------------------------------------
    def image(self, frame: int, camera=0, grey: bool = False) -> np.ndarray:
        """The image of ``frame`` in ``camera`` (name or index): (H, W, 3) RGB or (H, W) grey uint8."""
        frame = self._check_frame(frame)
        cam = self.cameras[self.camera_index(camera)]
        path = self.image_path(frame, cam.name)
        image = read_image(path, grey=grey)
        if image.shape[:2] != (cam.height, cam.width):
            raise FileFormatError(
                path,
                f"expected image size {cam.width}x{cam.height} (cameras.json, camera `{cam.name}`), "
                f"got {image.shape[1]}x{image.shape[0]}",
            )
        return image

    def images(self, frame: int, grey: bool = False) -> list[np.ndarray]:
        """All cameras' images of ``frame``, in camera order."""
        return [self.image(frame, i, grey=grey) for i in range(len(self.cameras))]

    def frames(
        self, grey: bool = False, start: int = 0, stop: int | None = None
    ) -> Iterator[tuple[int, list]]:
        """Iterate ``(frame, [image per camera])``."""
        stop = self.num_frames if stop is None else min(stop, self.num_frames)
        for frame in range(start, stop):
            yield frame, self.images(frame, grey=grey)

    def __len__(self) -> int:
        return self.num_frames

    def _read_mask(self, path) -> np.ndarray | None:
        if not Path(path).exists():
            return None
        return read_image(path, grey=True) > 127

    def mask(self, frame: int, camera=0) -> np.ndarray | None:
        """Ground-truth visible-object mask (H, W) bool, or None when the sequence has none."""
        return self._read_mask(self.mask_path(self._check_frame(frame), self._camera_name(camera)))

    def occlusion(self, frame: int, camera=0) -> np.ndarray | None:
        """Ground-truth occlusion mask (H, W) bool (object hidden by an occluder), or None."""
        return self._read_mask(
            self.occlusion_path(self._check_frame(frame), self._camera_name(camera))
        )

    @property
    def has_ground_truth(self) -> bool:
        return self.gt_path.exists()

    def gt_records(self) -> list[PoseRecord]:
        return read_poses_jsonl(self.gt_path)

    @property
    def gt_poses(self) -> dict[int, Pose] | None:
        """Ground-truth poses by frame (joint angles in the model's joint order), None without gt."""
        if self._gt is None and self.has_ground_truth:
            names = self.model.tree.joint_names if self.model_path is not None else None
            self._gt = {r.frame: r.to_pose(names) for r in self.gt_records()}
        return self._gt

    @property
    def model_path(self) -> Path | None:
        name = self.meta.get("model")
        if name is not None and not isinstance(name, str):
            raise FileFormatError(
                self.path / "sequence.json",
                f"expected a path relative to the sequence folder, got {type(name).__name__}",
                field="model",
            )
        return None if name is None else self.path / name

    @property
    def model(self):
        """The object model (:class:`~cuetrack.model.mesh.Model`), loaded on first use."""
        if self._model is None:
            from cuetrack.model.mesh import load_model

            if self.model_path is None:
                raise FileFormatError(self.path / "sequence.json", "missing", field="model")
            self._model = load_model(self.model_path)
        return self._model

    @property
    def is_articulated(self) -> bool:
        return bool(self.meta.get("articulated", False))

    @property
    def known_objects(self) -> list[KnownObject]:
        """The objects of ``sequence.json``'s ``objects`` with a ``model`` and ``poses`` file,
        loaded on first use (empty when there are none)."""
        cached = getattr(self, "_known", None)
        if cached is not None:
            return cached
        from cuetrack.model.mesh import load_model

        path = self.path / "sequence.json"
        entries = self.meta.get("objects", [])
        if not isinstance(entries, list):
            raise FileFormatError(path, f"expected a list, got {type(entries).__name__}", field="objects")
        out = []
        for index, entry in enumerate(entries):
            if not isinstance(entry, dict) or ("model" not in entry and "poses" not in entry):
                continue
            where = f"objects[{index}]"
            for key in ("model", "poses"):
                if not isinstance(entry.get(key), str):
                    raise FileFormatError(path, f"expected a path relative to the sequence folder for `{key}`",
                                          field=where)
            model = load_model(self.path / entry["model"])
            names = model.tree.joint_names
            poses = {r.frame: r.to_pose(names) for r in read_poses_jsonl(self.path / entry["poses"])}
            if not poses:
                raise FileFormatError(self.path / entry["poses"], "expected at least one pose line, got none")
            out.append(KnownObject(str(entry.get("name", f"object{index}")), str(entry.get("role", "")), model, poses))
        self._known = out
        return out

    def select_cameras(self, names) -> Sequence:
        """The same sequence restricted to the cameras ``names`` (names or indices), in that order."""
        selected = CameraRig([self.cameras[self.camera_index(n)] for n in names])
        out = self.__class__.__new__(self.__class__)
        out.__dict__.update(self.__dict__)
        out.cameras = selected
        return out

    @property
    def initial_pose(self) -> Pose:
        """The pose of frame 0: ``sequence.json``'s ``initial_pose``, else gt frame 0."""
        names = self.model.tree.joint_names if self.model_path is not None else None
        data = self.meta.get("initial_pose")
        if data is not None:
            path = self.path / "sequence.json"
            if not isinstance(data, dict):
                raise FileFormatError(
                    path, f"expected an object with `T_world_object`, got {type(data).__name__}",
                    field="initial_pose",
                )
            return _parse_record({"frame": 0, **data}, path, "`initial_pose`").to_pose(names)
        records = self.gt_records() if self.has_ground_truth else []
        if records and records[0].frame == 0:
            return records[0].to_pose(names)
        raise InputError(
            f"expected an initial pose in sequence.json or gt frame 0 in {self.path}, got neither"
        )


class DatasetSequence(Sequence):
    """Base of the layouts of other datasets read in place (RBOT, BOP): the mesh is the file
    ``_model_file`` in units of ``_model_scale`` metres (their millimetres: 0.001), set by the
    subclass before :meth:`Sequence.__init__`."""

    _model_file: Path
    _model_scale: float = 1e-3

    @property
    def model_path(self) -> Path | None:
        return self._model_file

    @property
    def model(self):
        if self._model is None:
            from cuetrack.model.mesh import load_model

            self._model = load_model(self._model_file, scale=self._model_scale)
        return self._model


def open_sequence(path, *, validate: bool = True) -> Sequence:
    """Open and validate a sequence folder.

    Raises
    ------
    InputError
        Missing folder or frames.
    FileFormatError
        Malformed ``sequence.json``/``cameras.json``, unreadable image, image size differing
        from ``cameras.json``.
    """
    path = Path(path)
    if not path.is_dir():
        raise InputError(f"expected a sequence folder, got a missing folder {path}")
    meta_path = path / "sequence.json"
    meta = read_json(meta_path)
    if not isinstance(meta, dict):
        raise FileFormatError(meta_path, "expected a JSON object")
    num = meta.get("num_frames")
    if not isinstance(num, int) or isinstance(num, bool) or num < 1:
        raise FileFormatError(
            meta_path, f"expected a positive integer, got {num!r}", field="num_frames"
        )
    fps = meta.get("fps", 30.0)
    if not isinstance(fps, (int, float)) or isinstance(fps, bool) or not math.isfinite(fps) or fps <= 0:
        raise FileFormatError(meta_path, f"expected a positive number, got {fps!r}", field="fps")
    cameras = load_cameras(path / "cameras.json")
    return Sequence(path, meta, cameras, validate=validate)


def write_sequence_json(
    path,
    *,
    name: str,
    num_frames: int,
    fps: float,
    cameras,
    model: str | None = "model/model.obj",
    articulated: bool = False,
    initial_pose: PoseRecord | None = None,
    **extra,
) -> Path:
    """Write ``sequence.json`` (see the module docstring); extra keys are stored as given."""
    meta = {
        "format": SEQUENCE_FORMAT,
        "version": 1,
        "name": name,
        "num_frames": int(num_frames),
        "fps": float(fps),
        "cameras": [c.name for c in cameras],
        "model": model,
        "articulated": bool(articulated),
    }
    if initial_pose is not None:
        data = initial_pose.to_json()
        data.pop("frame", None)
        meta["initial_pose"] = data
    meta.update(extra)
    path = Path(path)
    path.write_text(json.dumps(meta, indent=2))
    return path
