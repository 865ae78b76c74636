"""The RBOT dataset layout (Tjaden et al., region-based object tracking benchmark).

Layout (as distributed, and as :func:`export_rbot` writes it)::

    RBOT_ROOT/
      camera_calibration.txt       a header line, "fx fy cx cy", a header line, "k1 k2 p1 p2"
      poses_first.txt              a header line, then per frame 12 tab-separated numbers:
                                   r11 r12 r13 r21 r22 r23 r31 r32 r33 tx ty tz
                                   (object -> camera, rotation row-major, translation in mm)
      <object>/
        <object>.obj               mesh in millimetres (the poses map its coordinates directly)
        frames/<variant>NNNN.png   variants a_regular, b_dynamiclight, c_noisy, d_occlusion

All variants of one object share the poses of ``poses_first.txt``. In ``d_occlusion`` a squirrel
(``squirrel_small.obj`` in the root, millimetres) moves in front with the poses of
``poses_second.txt``; where both files are found (object folder first, then its parent) it is the
sequence's known object (:attr:`RbotSequence.known_objects`), tracked alongside with
``cuetrack track --known-objects``, as in the "modeled" occlusion runs of SRT3D's RBOT
evaluation. RBOT images are 640x512; other sizes are kept as they are (the calibration's image
size is taken from the frames). :func:`export_rbot` also puts copies of ``camera_calibration.txt`` and
``poses_first.txt`` in the object folder so that the folder is self-contained; readers look in
the object folder first, then in its parent.

Mapping to sequence folders: one camera ``cam0`` with identity extrinsics (the world frame is
the camera frame), ``T_world_object`` = the RBOT pose with the translation in metres, the mesh
scaled by 0.001.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np

from cuetrack.camera import (
    Camera,
    CameraRig,
    load_rbot_calibration,
    save_cameras,
    save_rbot_calibration,
)
from cuetrack.errors import FileFormatError, InputError, read_text
from cuetrack.geometry.chain import Pose
from cuetrack.io.sequence import (
    FRAME_DIGITS,
    DatasetSequence,
    PoseRecord,
    PoseWriter,
    frame_name,
    open_sequence,
    read_image,
    write_sequence_json,
)

RBOT_VARIANTS = ("a_regular", "b_dynamiclight", "c_noisy", "d_occlusion")
POSES_HEADER = "r11\tr12\tr13\tr21\tr22\tr23\tr31\tr32\tr33\ttx\tty\ttz"


# -- poses ----------------------------------------------------------------------------------
def read_rbot_poses(path) -> np.ndarray:
    """Read ``poses_first.txt`` -> (N, 4, 4) object2camera, metres.

    The first line is a header; each further non-empty line holds 12 numbers (tabs or spaces).
    """
    path = Path(path)
    lines = read_text(path).splitlines()
    out = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        try:
            values = [float(v) for v in line.replace(",", " ").split()]
        except ValueError:
            raise FileFormatError(
                path, f"expected 12 numbers on line {number}, got {line[:60]!r}"
            ) from None
        if len(values) != 12:
            raise FileFormatError(path, f"expected 12 numbers on line {number}, got {len(values)}")
        if not np.all(np.isfinite(values)):
            raise FileFormatError(path, f"expected finite numbers on line {number}, got NaN or inf")
        t = np.eye(4)
        t[:3, :3] = np.reshape(values[:9], (3, 3))
        t[:3, 3] = np.asarray(values[9:]) * 1e-3
        out.append(t)
    if not out:
        raise FileFormatError(path, "expected at least one pose line after the header")
    return np.stack(out)


def write_rbot_poses(path, object2camera) -> None:
    """Write ``poses_first.txt`` from (N, 4, 4) object2camera poses in metres."""
    poses = np.asarray(object2camera, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise InputError(f"expected (N, 4, 4) poses for `object2camera`, got shape {poses.shape}")
    lines = [POSES_HEADER]
    for t in poses:
        values = list(t[:3, :3].ravel()) + list(t[:3, 3] * 1e3)
        lines.append("\t".join(format(float(v), ".17g") for v in values))
    Path(path).write_text("\n".join(lines) + "\n")


def object3d_pose(translation, angles_deg, vertices, scale: float = 1.0) -> np.ndarray:
    """object2camera (4, 4) of RBOT's ``Object3D(tx, ty, tz, alpha, beta, gamma, scale)``.

    RBOT applies ``T(t) Rx(alpha) Ry(beta) Rz(gamma)`` (degrees, OpenCV camera axes) after
    its normalisation ``S(scale) T(-c)``, with ``c`` the centre of the mesh's axis-aligned
    bounding box; the result maps the mesh as loaded (``vertices``) into the camera.

    Parameters
    ----------
    translation : (3,) float
        ``(tx, ty, tz)`` in the units of ``vertices``.
    angles_deg : (3,) float
        ``(alpha, beta, gamma)``.
    vertices : (V, 3) float
        The mesh's vertices, for its bounding box.
    scale : float
        RBOT's scale; default 1.
    """
    translation = np.asarray(translation, dtype=np.float64).reshape(-1)
    angles = np.radians(np.asarray(angles_deg, dtype=np.float64).reshape(-1))
    vertices = np.asarray(vertices, dtype=np.float64)
    if translation.shape != (3,) or angles.shape != (3,) or not (
        np.all(np.isfinite(translation)) and np.all(np.isfinite(angles))
    ):
        raise InputError(f"expected three finite numbers each for `translation` and `angles_deg`, "
                         f"got {translation.tolist()} and {np.degrees(angles).tolist()}")
    if vertices.ndim != 2 or vertices.shape[1] != 3 or not len(vertices):
        raise InputError(f"expected (V, 3) vertices for `vertices`, got shape {vertices.shape}")

    def rotation(axis: int, angle: float) -> np.ndarray:
        c, s = np.cos(angle), np.sin(angle)
        i, j = [k for k in range(3) if k != axis]
        out = np.eye(3)
        out[i, i], out[i, j], out[j, i], out[j, j] = c, -s, s, c
        return out if axis != 1 else out.T  # Ry(beta) = [[c, 0, s], [0, 1, 0], [-s, 0, c]]

    object2camera = np.eye(4)
    object2camera[:3, :3] = rotation(0, angles[0]) @ rotation(1, angles[1]) @ rotation(2, angles[2])
    object2camera[:3, 3] = translation
    normalise = np.eye(4)
    normalise[:3, :3] *= scale
    normalise[:3, 3] = -scale * 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    return object2camera @ normalise


def _find(folder: Path, name: str) -> Path | None:
    for candidate in (folder / name, folder.parent / name):
        if candidate.is_file():
            return candidate
    return None


def _variant_frames(frames_dir: Path, variant: str) -> int:
    """Number of consecutive frames ``<variant>0000.png``, ``<variant>0001.png``, … from 0."""
    pattern = re.compile(re.escape(variant) + r"(\d{4,})\.png$")
    numbers = sorted(int(m.group(1)) for p in frames_dir.iterdir() if (m := pattern.match(p.name)))
    count = 0
    for n in numbers:
        if n != count:
            break
        count += 1
    return count


# -- reading --------------------------------------------------------------------------------
class RbotSequence(DatasetSequence):
    """An RBOT object folder read in place, with the :class:`Sequence` interface (no masks)."""

    def __init__(
        self,
        object_dir,
        *,
        variant: str = "a_regular",
        camera_file=None,
        model_file=None,
        poses_file=None,
        num_frames: int | None = None,
    ):
        object_dir = Path(object_dir)
        frames_dir = object_dir / "frames"
        if not frames_dir.is_dir():
            raise InputError(f"expected an RBOT object folder with frames/, got {object_dir}")
        self.variant = variant
        self.frames_dir = frames_dir
        count = _variant_frames(frames_dir, variant)
        if count == 0:
            raise InputError(f"expected frames {variant}0000.png ... in {frames_dir}, got none")
        poses_file = (
            Path(poses_file) if poses_file is not None else _find(object_dir, "poses_first.txt")
        )
        self._object2camera = read_rbot_poses(poses_file) if poses_file is not None else None
        if self._object2camera is not None:
            count = min(count, self._object2camera.shape[0])
        if num_frames is not None:
            count = min(count, int(num_frames))
        camera_file = (
            Path(camera_file)
            if camera_file is not None
            else _find(object_dir, "camera_calibration.txt")
        )
        if camera_file is None:
            raise InputError(
                f"expected camera_calibration.txt in {object_dir} or its parent, got none"
            )
        first = read_image(frames_dir / f"{variant}{0:04d}.png")
        calibration = load_rbot_calibration(camera_file)
        camera = Camera(
            "cam0", first.shape[1], first.shape[0], calibration.K, calibration.dist, np.eye(4)
        )
        self._model_file = (
            Path(model_file) if model_file is not None else object_dir / f"{object_dir.name}.obj"
        )
        meta = {
            "name": f"{object_dir.name}-{variant}",
            "num_frames": count,
            "fps": 30.0,
            "source": "rbot",
            "rbot_variant": variant,
            "articulated": False,
        }
        super().__init__(object_dir, meta, CameraRig([camera]))

    def image_path(self, frame: int, camera: str) -> Path:
        return self.frames_dir / f"{self.variant}{int(frame):04d}.png"

    def mask_path(self, frame: int, camera: str) -> Path:
        return self.path / "__no_masks__" / frame_name(frame)

    def occlusion_path(self, frame: int, camera: str) -> Path:
        return self.mask_path(frame, camera)

    @property
    def has_ground_truth(self) -> bool:
        return self._object2camera is not None

    def gt_records(self) -> list[PoseRecord]:
        if self._object2camera is None:
            return []
        return [PoseRecord(i, self._object2camera[i]) for i in range(self.num_frames)]

    @property
    def initial_pose(self) -> Pose:
        if self._object2camera is None:
            raise InputError(
                f"expected poses_first.txt for the initial pose of {self.path}, got none"
            )
        return Pose(self._object2camera[0])

    @property
    def known_objects(self):
        """``d_occlusion``: the occluding squirrel (``squirrel_small.obj``, ``poses_second.txt``)
        where both files are found; otherwise none."""
        cached = getattr(self, "_known", None)
        if cached is not None:
            return cached
        from cuetrack.io.sequence import KnownObject
        from cuetrack.model.mesh import load_model

        self._known = []
        mesh, poses_file = _find(self.path, "squirrel_small.obj"), _find(self.path, "poses_second.txt")
        if self.variant == "d_occlusion" and mesh is not None and poses_file is not None:
            poses = read_rbot_poses(poses_file)
            count = min(self.num_frames, poses.shape[0])
            model = load_model(mesh, scale=self._model_scale)
            self._known = [KnownObject("squirrel_small", "occluder", model, {i: Pose(poses[i]) for i in range(count)})]
        return self._known


def open_rbot(
    path,
    camera_file=None,
    model_file=None,
    *,
    variant: str = "a_regular",
    object_name: str | None = None,
) -> RbotSequence:
    """Open an RBOT object folder (or a dataset root with ``object_name``) in place."""
    path = Path(path)
    object_dir = _object_dir(path, object_name)
    return RbotSequence(object_dir, variant=variant, camera_file=camera_file, model_file=model_file)


def _object_dir(path: Path, object_name: str | None) -> Path:
    if (path / "frames").is_dir():
        return path
    if object_name is not None:
        if not (path / object_name / "frames").is_dir():
            raise InputError(
                f"expected an RBOT object folder {path / object_name} with frames/, got none"
            )
        return path / object_name
    candidates = (
        [p for p in sorted(path.iterdir()) if (p / "frames").is_dir()] if path.is_dir() else []
    )
    if len(candidates) != 1:
        raise InputError(
            f"expected an RBOT object folder or a root with exactly one object, got {len(candidates)} objects in "
            f"{path} (give `object_name`)"
        )
    return candidates[0]


def import_rbot(
    rbot_dir,
    out_dir=None,
    *,
    object_name: str | None = None,
    variant: str = "a_regular",
    model_path=None,
    camera_file=None,
    frames: int | None = None,
):
    """Read an RBOT object (in place) or convert it into a sequence folder.

    Parameters
    ----------
    rbot_dir : path-like
        An object folder (holding ``frames/``) or the dataset root (then ``object_name``).
    out_dir : path-like or None
        None: return an :class:`RbotSequence` reading the RBOT files in place. Else write a
        sequence folder there (images copied, mesh scaled to metres) and return its path.
    variant : str
        ``a_regular``, ``b_dynamiclight``, ``c_noisy`` or ``d_occlusion``.
    model_path, camera_file : path-like or None
        Override ``<object>/<object>.obj`` (millimetres) and ``camera_calibration.txt``.
    frames : int or None
        Keep only the first ``frames`` frames.
    """
    object_dir = _object_dir(Path(rbot_dir), object_name)
    sequence = RbotSequence(
        object_dir,
        variant=variant,
        camera_file=camera_file,
        model_file=model_path,
        num_frames=frames,
    )
    if out_dir is None:
        return sequence
    from cuetrack.model.mesh import save_model

    out_dir = Path(out_dir)
    if (out_dir / "sequence.json").exists():
        raise InputError(
            f"expected a new or empty folder for `out_dir`, got an existing sequence in {out_dir}"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    save_model(out_dir / "model", sequence.model, "model.obj")
    save_cameras(out_dir / "cameras.json", sequence.cameras)
    images = out_dir / "images" / "cam0"
    images.mkdir(parents=True, exist_ok=True)
    for frame in range(sequence.num_frames):
        shutil.copy2(sequence.image_path(frame, "cam0"), images / frame_name(frame))
    records = sequence.gt_records()
    if records:
        with PoseWriter(out_dir / "gt" / "poses.jsonl") as writer:
            for record in records:
                writer.write(record.frame, record.object2world)
    write_sequence_json(
        out_dir / "sequence.json",
        name=sequence.name,
        num_frames=sequence.num_frames,
        fps=sequence.fps,
        cameras=sequence.cameras,
        model="model/model.obj",
        initial_pose=records[0] if records else None,
        source="rbot",
        rbot_variant=variant,
        rbot_object=object_dir.name,
        world_frame="camera",
    )
    return out_dir


# -- writing --------------------------------------------------------------------------------
def export_rbot(
    seq_dir, out_dir, *, object_name: str | None = None, camera=0, variant: str | None = None
) -> Path:
    """Write a sequence folder (or an ``rbot-style`` set of variant folders) in the RBOT layout.

    Parameters
    ----------
    seq_dir : path-like
        A sequence folder, or a folder with ``rbot_set.json`` and one sequence folder per variant
        (all variants must share the ground truth).
    out_dir : path-like
        The RBOT root to write (``camera_calibration.txt``, ``poses_first.txt``, ``<object>/``;
        with a ``d_occlusion`` variant whose occluder is known, ``squirrel_small.obj`` and
        ``poses_second.txt`` as RBOT has them).
    object_name : str or None
        Default: the model name.
    camera : int or str
        The camera to export (RBOT has one).
    variant : str or None
        Frame prefix for a single sequence; default its ``rbot_variant`` or ``a_regular``.

    Returns
    -------
    Path of the object folder.
    """
    seq_dir = Path(seq_dir)
    if (seq_dir / "rbot_set.json").exists():
        info = json.loads((seq_dir / "rbot_set.json").read_text())
        parts = [(v, open_sequence(seq_dir / v)) for v in info.get("variants", [])]
        if not parts:
            raise FileFormatError(
                seq_dir / "rbot_set.json", "expected a non-empty list", field="variants"
            )
    else:
        seq = open_sequence(seq_dir)
        parts = [(variant or seq.meta.get("rbot_variant", "a_regular"), seq)]
    reference = parts[0][1]
    if not reference.has_ground_truth:
        raise InputError(
            f"expected ground truth (gt/poses.jsonl) in {reference.path} for the RBOT poses, got none"
        )
    cam = reference.cameras[reference.camera_index(camera)]
    poses = np.stack([cam.world2camera @ r.object2world for r in reference.gt_records()])
    if poses.shape[0] != reference.num_frames:
        raise InputError(
            f"expected one gt pose per frame ({reference.num_frames}) in {reference.path}, "
            f"got {poses.shape[0]}"
        )
    for name, seq in parts[1:]:
        other = np.stack(
            [
                seq.cameras[seq.camera_index(camera)].world2camera @ r.object2world
                for r in seq.gt_records()
            ]
        )
        if other.shape != poses.shape or not np.allclose(other, poses, atol=1e-9):
            raise InputError(
                f"expected all variants to share the ground truth, got different poses in {seq.path}"
            )
    model = reference.model
    targets = [
        o.get("name") for o in reference.meta.get("objects", []) if o.get("role") == "target"
    ]
    name = (
        object_name
        or reference.meta.get("rbot_object")
        or (targets[0] if targets else None)
        or model.name
    )
    out_dir = Path(out_dir)
    object_dir = out_dir / name
    (object_dir / "frames").mkdir(parents=True, exist_ok=True)
    from cuetrack.model.mesh import Model, save_model

    scaled = Model(
        model.vertices * 1e3,
        model.faces,
        uv=model.uv,
        texture=model.texture,
        vertex_colors=model.vertex_colors,
        name=name,
    )
    save_model(object_dir, scaled, f"{name}.obj")
    for folder in (out_dir, object_dir):
        save_rbot_calibration(folder / "camera_calibration.txt", cam)
        write_rbot_poses(folder / "poses_first.txt", poses)
    for variant_name, seq in parts:
        seq_cam = seq.cameras[seq.camera_index(camera)]
        for frame in range(seq.num_frames):
            shutil.copy2(
                seq.image_path(frame, seq_cam.name),
                object_dir / "frames" / f"{variant_name}{frame:04d}.png",
            )
        known = seq.known_objects if variant_name == "d_occlusion" else []
        if known:
            # the occluder as RBOT has its squirrel: squirrel_small.obj (mm) and poses_second.txt in
            # the root (shared by the objects; the rbot-style set's occluder is the same for all)
            occluder = known[0]
            occluder_poses = np.stack([seq_cam.world2camera @ occluder.poses[f].object2world for f in range(seq.num_frames)])
            save_model(out_dir, Model(occluder.model.vertices * 1e3, occluder.model.faces, uv=occluder.model.uv,
                                         texture=occluder.model.texture, vertex_colors=occluder.model.vertex_colors,
                                         name="squirrel_small"), "squirrel_small.obj")
            write_rbot_poses(out_dir / "poses_second.txt", occluder_poses)
    return object_dir


__all__ = [
    "FRAME_DIGITS",
    "RBOT_VARIANTS",
    "RbotSequence",
    "export_rbot",
    "import_rbot",
    "open_rbot",
    "read_rbot_poses",
    "write_rbot_poses",
]
