"""Pose-tracking errors against ground truth (paper Section VI; RBOT protocol).

Per frame:

- rotation error: angle of R_gt^T R_est, degrees (the global/root rotation);
- translation error: distance between the estimated and true object origins, mm (invariant
  to the choice of world frame, so it equals RBOT's object->camera translation error);
- vertex error: mean distance between the model's vertices posed at the estimated and the true
  pose (joints included), mm — the "average deviation of all mesh points" of the paper's Fig. 6,
  and the ADD of Hinterstoisser et al. (2012);
- closest-point vertex error (ADD-S, rigid models): mean distance from each vertex at the true
  pose to the nearest vertex at the estimated one, mm — blind to the symmetries of an object
  (at most 10 000 vertices, evenly spread over the vertex list, are measured, against all of
  them; ADD-S <= ADD holds exactly for meshes up to that size, on average above it);
- silhouette IoU per camera: the tracking renderer's silhouettes at the estimated and the true
  pose (NaN where both are empty);
- joint-angle errors per joint (articulated models), degrees, wrapped to [0, 180] — the paper's
  Table II reports the mean ± std of the knee and elbow errors.

Failure frame (a documented criterion, used like the paper's Table I "frame where tracking
failed"): the first evaluated frame where the estimate is missing, or the rotation error
exceeds 10°, or the vertex error exceeds 10 % of the model diameter, or (when silhouettes are
compared) the IoU averaged over the cameras that see the object drops below 0.5.

RBOT success (Tjaden et al.): rotation error < 5° and translation error < 5 cm; the success
rate is the fraction of frames after the first (initialisation) frame that succeed.

Where a failure comes from: the tracker records, per frame, the pose its refinement started
from (``refinement_start`` in ``diagnostics.jsonl``: the motion cues' prediction, or the last
pose where the prediction was rejected). Its errors against the ground truth tell a failure the
refinement could not rescue from one the refinement made out of a good start
(:func:`start_attribution`).

Over a run, as the YCB-Video evaluations report them (PoseCNN; the trackers ICG and SRT3D): the
area under the accuracy–threshold curve of ADD and of ADD-S for thresholds 0 to 10 cm, in %
(:func:`auc_percent`; frames without an estimate count as failures), and the ADD-0.1d accuracy
(LINEMOD: the fraction of frames with ADD under 10 % of the diameter).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cuetrack.errors import FileFormatError, InputError, read_text
from cuetrack.geometry.chain import Pose

FAILURE_ROTATION_DEG = 10.0
FAILURE_VERTEX_FRACTION = 0.10
FAILURE_IOU = 0.5
RBOT_ROTATION_DEG = 5.0
RBOT_TRANSLATION_MM = 50.0
AUC_MAX_MM = 100.0
ADD_DIAMETER_FRACTION = 0.1
ADD_S_MAX_POINTS = 10000


@dataclass
class PoseErrors:
    """Per-frame errors (see the module docstring).

    Attributes
    ----------
    frames : (N,) int
    rotation_deg, translation_mm, vertex_mm : (N,) float
        NaN where the estimate is missing.
    iou : (N, C) float or None
        Silhouette IoU per camera; None when not computed.
    joint_deg : (N, J) float or None
        Absolute joint-angle errors; None for rigid models.
    joint_names : list of str
    missing : (N,) bool
        No estimate for the frame.
    diameter_mm : float
        Model diameter (the scale of the vertex-error criterion).
    closest_mm : (N,) float or None
        Closest-point vertex error (ADD-S); None for articulated models.
    start_rotation_deg, start_translation_mm : (N,) float or None
        Rotation and translation errors of the pose the refinement started from (NaN where the
        run recorded none); None when no start poses were given.
    """

    frames: np.ndarray
    rotation_deg: np.ndarray
    translation_mm: np.ndarray
    vertex_mm: np.ndarray
    iou: np.ndarray | None
    joint_deg: np.ndarray | None
    joint_names: list = field(default_factory=list)
    missing: np.ndarray | None = None
    diameter_mm: float = float("nan")
    closest_mm: np.ndarray | None = None
    start_rotation_deg: np.ndarray | None = None
    start_translation_mm: np.ndarray | None = None

    @property
    def mean_iou(self) -> np.ndarray | None:
        """(N,) IoU averaged over the cameras that see the object (NaN if none)."""
        if self.iou is None:
            return None
        with np.errstate(all="ignore"):
            valid = np.isfinite(self.iou)
            total = np.where(valid, self.iou, 0.0).sum(1)
            count = valid.sum(1)
            return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _as_pose_map(poses, joint_names) -> dict[int, Pose]:
    """dict frame -> Pose from a dict (Pose or 4x4 values), a list of PoseRecord or a pose file."""
    from cuetrack.io.sequence import PoseRecord, read_poses_jsonl

    if isinstance(poses, (str, Path)):
        poses = read_poses_jsonl(poses)
    out = {}
    if isinstance(poses, dict):
        items = poses.items()
    else:
        items = []
        for item in poses:
            if not isinstance(item, PoseRecord):
                raise InputError(
                    f"expected PoseRecord items in the pose list, got {type(item).__name__}"
                )
            items.append((item.frame, item))
    for frame, value in items:
        if isinstance(value, Pose):
            out[int(frame)] = value
        elif isinstance(value, PoseRecord):
            out[int(frame)] = value.to_pose(joint_names)
        else:
            out[int(frame)] = Pose(np.asarray(value, dtype=np.float64), np.zeros(len(joint_names)))
    return out


def rotation_error_deg(rotation_estimated, rotation_true) -> float:
    """Angle of R_true^T R_est in degrees."""
    c = (np.trace(np.asarray(rotation_true).T @ np.asarray(rotation_estimated)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def silhouette_iou(model, pose_estimated: Pose, pose_true: Pose, camera) -> float:
    """IoU of the tracking renderer's silhouettes at two poses in one camera (NaN if both empty)."""
    from cuetrack.render.tracking import render_tracking

    a = render_tracking(model, pose_estimated, camera, roi="auto", compute_sdf=False)
    b = render_tracking(model, pose_true, camera, roi="auto", compute_sdf=False)
    x0, y0 = min(a.roi[0], b.roi[0]), min(a.roi[1], b.roi[1])
    x1, y1 = max(a.roi[2], b.roi[2]), max(a.roi[3], b.roi[3])
    if x1 <= x0 or y1 <= y0:
        return float("nan")

    def crop(render):
        out = np.zeros((y1 - y0, x1 - x0), bool)
        rx0, ry0, rx1, ry1 = render.roi
        if rx1 > rx0 and ry1 > ry0:
            out[ry0 - y0 : ry1 - y0, rx0 - x0 : rx1 - x0] = render.mask
        return out

    ma, mb = crop(a), crop(b)
    union = np.count_nonzero(ma | mb)
    if union == 0:
        return float("nan")
    return float(np.count_nonzero(ma & mb) / union)


def pose_errors(
    estimated,
    ground_truth,
    model,
    cameras=None,
    *,
    frames=None,
    compute_iou: bool = True,
    iou_every: int = 1,
    start_poses=None,
) -> PoseErrors:
    """Per-frame errors of ``estimated`` against ``ground_truth``.

    Parameters
    ----------
    estimated, ground_truth : dict frame -> Pose (or 4x4), list of PoseRecord, or a pose file path
    model : Model
    cameras : list of Camera or None
        For the silhouette IoU (skipped when None).
    frames : iterable of int or None
        Frames to evaluate; default all ground-truth frames.
    compute_iou : bool
    iou_every : int
        Compute the IoU on every k-th evaluated frame only (NaN elsewhere), for speed.
    start_poses : dict frame -> Pose, optional
        The poses the refinement started from (:func:`refinement_start_poses`).

    Returns
    -------
    PoseErrors
    """
    names = model.tree.joint_names
    gt = _as_pose_map(ground_truth, names)
    est = _as_pose_map(estimated, names)
    frames = np.array(
        sorted(gt) if frames is None else sorted(int(f) for f in frames), dtype=np.int64
    )
    unknown = [int(f) for f in frames if int(f) not in gt]
    if unknown:
        raise InputError(
            f"expected ground truth for every evaluated frame, got none for frames {unknown[:5]}"
        )
    n = frames.size
    rotation = np.full(n, np.nan)
    translation = np.full(n, np.nan)
    vertex = np.full(n, np.nan)
    missing = np.zeros(n, bool)
    num_joints = len(names)
    joints = np.full((n, num_joints), np.nan) if num_joints else None
    use_iou = compute_iou and cameras is not None and len(cameras) > 0
    iou = np.full((n, len(cameras)), np.nan) if use_iou else None
    closest = None
    if not model.is_articulated:
        from scipy.spatial import cKDTree

        # ADD-S in the estimate's model frame: the true-pose vertices mapped there, against the
        # vertices themselves (one tree for all frames)
        tree = cKDTree(model.vertices)
        measured = model.vertices[
            np.unique(np.linspace(0, len(model.vertices) - 1, min(len(model.vertices), ADD_S_MAX_POINTS)).astype(int))
        ]
        closest = np.full(n, np.nan)
    for i, frame in enumerate(frames):
        true = gt[int(frame)]
        guess = est.get(int(frame))
        if guess is None:
            missing[i] = True
            continue
        rotation[i], translation[i] = _rigid_errors(guess, true)
        vertex[i] = 1e3 * float(
            np.linalg.norm(model.posed_vertices(guess) - model.posed_vertices(true), axis=1).mean()
        )
        if closest is not None:
            relative = np.linalg.solve(guess.object2world, true.object2world)
            mapped = measured @ relative[:3, :3].T + relative[:3, 3]
            closest[i] = 1e3 * float(tree.query(mapped)[0].mean())
        if joints is not None:
            delta = np.asarray(guess.joint_angles) - np.asarray(true.joint_angles)
            joints[i] = np.degrees(np.abs((delta + np.pi) % (2 * np.pi) - np.pi))
        if use_iou and i % max(1, int(iou_every)) == 0:
            for c, camera in enumerate(cameras):
                iou[i, c] = silhouette_iou(model, guess, true, camera)
    start_rotation = start_translation = None
    if start_poses is not None:
        start_rotation, start_translation = np.full(n, np.nan), np.full(n, np.nan)
        for i, frame in enumerate(frames):
            start = start_poses.get(int(frame))
            if start is not None:
                start_rotation[i], start_translation[i] = _rigid_errors(start, gt[int(frame)])
    return PoseErrors(
        frames,
        rotation,
        translation,
        vertex,
        iou,
        joints,
        list(names),
        missing,
        1e3 * float(model.diameter),
        closest,
        start_rotation,
        start_translation,
    )


def _rigid_errors(guess: Pose, true: Pose) -> tuple[float, float]:
    """Rotation error (degrees) and translation error (mm) of the global pose."""
    rotation = rotation_error_deg(guess.object2world[:3, :3], true.object2world[:3, :3])
    translation = 1e3 * float(np.linalg.norm(guess.object2world[:3, 3] - true.object2world[:3, 3]))
    return rotation, translation


def auc_percent(errors_mm, max_mm: float = AUC_MAX_MM) -> float:
    """Area under the accuracy–threshold curve for thresholds 0 to ``max_mm``, in %.

    The accuracy at threshold τ is the fraction of frames with an error below τ; averaged over τ
    in [0, max] this is the mean of ``1 - min(e, max) / max`` over the frames. NaN errors (no
    estimate) count as failures. NaN for no frames.
    """
    errors = np.asarray(errors_mm, dtype=np.float64).reshape(-1)
    if errors.size == 0:
        return float("nan")
    clipped = np.where(np.isfinite(errors), np.minimum(errors, max_mm), max_mm)
    return float(100.0 * np.mean(1.0 - clipped / max_mm))


def failure_frame(
    errors: PoseErrors,
    *,
    rotation_deg: float = FAILURE_ROTATION_DEG,
    vertex_fraction: float = FAILURE_VERTEX_FRACTION,
    iou: float = FAILURE_IOU,
):
    """The first failed frame and the reason (see the module docstring), or ``(None, None)``."""
    mean_iou = errors.mean_iou
    for i, frame in enumerate(errors.frames):
        if errors.missing is not None and errors.missing[i]:
            return int(frame), "no estimate"
        if errors.rotation_deg[i] > rotation_deg:
            return int(
                frame
            ), f"rotation error {errors.rotation_deg[i]:.1f} deg > {rotation_deg:g} deg"
        limit = vertex_fraction * errors.diameter_mm
        if errors.vertex_mm[i] > limit:
            return (
                int(frame),
                f"vertex error {errors.vertex_mm[i]:.1f} mm > {limit:.1f} mm ({vertex_fraction:.0%} of diameter)",
            )
        if mean_iou is not None and np.isfinite(mean_iou[i]) and mean_iou[i] < iou:
            return int(frame), f"silhouette IoU {mean_iou[i]:.2f} < {iou:g}"
    return None, None


def rbot_success(
    errors: PoseErrors,
    *,
    rotation_deg: float = RBOT_ROTATION_DEG,
    translation_mm: float = RBOT_TRANSLATION_MM,
) -> np.ndarray:
    """(N,) bool: RBOT's per-frame success, rotation < 5° and translation < 5 cm."""
    with np.errstate(invalid="ignore"):
        return (errors.rotation_deg < rotation_deg) & (errors.translation_mm < translation_mm)


def start_attribution(
    errors: PoseErrors,
    *,
    rotation_deg: float = RBOT_ROTATION_DEG,
    translation_mm: float = RBOT_TRANSLATION_MM,
) -> dict | None:
    """Which stage a frame's success or failure (the RBOT limits) comes from, over the frames
    after the first with both an estimate and a recorded refinement start.

    Returns None without start errors, else a dict: ``frames``; ``kept`` (the start and the
    result within the limits), ``rescued`` (the start outside, the result within),
    ``lost_by_refinement`` (the start within, the result outside), ``not_rescued`` (both
    outside); and the ``rotation_deg`` and ``translation_mm`` statistics of the start.
    """
    if errors.start_rotation_deg is None:
        return None
    later = errors.frames > errors.frames.min() if errors.frames.size else np.zeros(0, bool)
    use = later & np.isfinite(errors.start_rotation_deg) & np.isfinite(errors.rotation_deg)
    if not use.any():
        return None
    final_ok = rbot_success(errors, rotation_deg=rotation_deg, translation_mm=translation_mm)[use]
    start_ok = (errors.start_rotation_deg[use] < rotation_deg) & (
        errors.start_translation_mm[use] < translation_mm
    )
    return {
        "frames": int(use.sum()),
        "kept": int((start_ok & final_ok).sum()),
        "rescued": int((~start_ok & final_ok).sum()),
        "lost_by_refinement": int((start_ok & ~final_ok).sum()),
        "not_rescued": int((~start_ok & ~final_ok).sum()),
        "rotation_deg": _stats(errors.start_rotation_deg[use]),
        "translation_mm": _stats(errors.start_translation_mm[use]),
    }


def _stats(values) -> dict:
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return {"mean": None, "median": None, "std": None, "max": None}
    return {
        "mean": float(values.mean()),
        "median": float(np.median(values)),
        "std": float(values.std()),
        "max": float(values.max()),
    }


@dataclass
class Evaluation:
    """The evaluation of one run against one sequence.

    Attributes
    ----------
    sequence, run : str
        Names (or paths) of the sequence and the run.
    errors : PoseErrors
    failure_frame : int or None
    failure_reason : str or None
    success_rate : float
        RBOT success rate over the frames after the first.
    summary : dict
        Statistics (mean, median, std, max) per metric, and per joint.
    diagnostics : dict
        Summary of the run's ``diagnostics.jsonl`` (when present).
    criteria : dict
        The thresholds used.
    """

    sequence: str
    run: str
    errors: PoseErrors
    failure_frame: int | None
    failure_reason: str | None
    success_rate: float
    summary: dict
    diagnostics: dict = field(default_factory=dict)
    criteria: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        e = self.errors
        return {
            "sequence": self.sequence,
            "run": self.run,
            "failure_frame": self.failure_frame,
            "failure_reason": self.failure_reason,
            "rbot_success_rate": self.success_rate,
            "summary": self.summary,
            "diagnostics": self.diagnostics,
            "criteria": self.criteria,
            "num_frames": int(e.frames.size),
            "num_missing": int(e.missing.sum()) if e.missing is not None else 0,
        }


def evaluate(
    estimated,
    ground_truth,
    model,
    cameras=None,
    *,
    sequence: str = "",
    run: str = "",
    compute_iou: bool = True,
    iou_every: int = 1,
    frames=None,
    diagnostics=None,
    start_poses=None,
) -> Evaluation:
    """:func:`pose_errors` plus failure frame, RBOT success rate and summary statistics
    (with ``start_poses``, :func:`start_attribution` as ``summary["refinement_start"]``)."""
    errors = pose_errors(
        estimated,
        ground_truth,
        model,
        cameras,
        frames=frames,
        compute_iou=compute_iou,
        iou_every=iou_every,
        start_poses=start_poses,
    )
    frame, reason = failure_frame(errors)
    success = rbot_success(errors)
    later = errors.frames > errors.frames.min() if errors.frames.size else np.zeros(0, bool)
    rate = (
        float(success[later].mean())
        if later.any()
        else float(success.mean())
        if success.size
        else float("nan")
    )
    summary = {
        "rotation_deg": _stats(errors.rotation_deg),
        "translation_mm": _stats(errors.translation_mm),
        "vertex_mm": _stats(errors.vertex_mm),
    }
    if errors.closest_mm is not None:
        summary["closest_mm"] = _stats(errors.closest_mm)
    if errors.iou is not None:
        summary["iou"] = _stats(errors.mean_iou)
    # the curves over the frames after the first (initialisation) frame, as the success rate
    tracked = later if later.any() else np.ones(errors.frames.size, bool)
    if tracked.any():
        add = errors.vertex_mm[tracked]
        summary["accuracy"] = {
            "add_auc_percent": auc_percent(add),
            "add_s_auc_percent": auc_percent(errors.closest_mm[tracked]) if errors.closest_mm is not None else None,
            "add_01d_percent": float(
                100.0 * np.mean(np.nan_to_num(add, nan=np.inf) < ADD_DIAMETER_FRACTION * errors.diameter_mm)
            ),
        }
    if errors.joint_deg is not None:
        summary["joints_deg"] = {
            name: _stats(errors.joint_deg[:, j]) for j, name in enumerate(errors.joint_names)
        }
        summary["all_joints_deg"] = _stats(errors.joint_deg.ravel())
    attribution = start_attribution(errors)
    if attribution is not None:
        summary["refinement_start"] = attribution
    flagged = (diagnostics or {}).get("lost_frame_numbers")
    if flagged is not None and errors.frames.size:
        summary["lost_detector"] = _lost_detector_check(errors, {int(f) for f in flagged})
    criteria = {
        "failure": f"first frame with no estimate, rotation error > {FAILURE_ROTATION_DEG:g} deg, vertex error > "
        f"{FAILURE_VERTEX_FRACTION:.0%} of the diameter ({FAILURE_VERTEX_FRACTION * errors.diameter_mm:.1f}"
        f" mm), or mean silhouette IoU < {FAILURE_IOU:g}",
        "rbot_success": f"rotation error < {RBOT_ROTATION_DEG:g} deg and translation error < "
        f"{RBOT_TRANSLATION_MM / 10:g} cm, over frames after the first",
        "diameter_mm": errors.diameter_mm,
        "accuracy": f"ADD and ADD-S AUC over thresholds 0-{AUC_MAX_MM / 10:g} cm; ADD-0.1d: ADD < "
        f"{ADD_DIAMETER_FRACTION:.0%} of the diameter; over frames after the first",
    }
    return Evaluation(
        sequence, run, errors, frame, reason, rate, summary, diagnostics or {}, criteria
    )


def _lost_detector_check(errors: PoseErrors, flagged: set) -> dict:
    """How the tracker's lost-track flags (frame numbers) match the frames over the failure
    limits (rotation or vertex error, as in :func:`failure_frame`; the first frame and frames
    without an estimate left out)."""
    later = errors.frames > errors.frames.min()
    if errors.missing is not None:
        later &= ~errors.missing
    with np.errstate(invalid="ignore"):
        over = (errors.rotation_deg > FAILURE_ROTATION_DEG) | (
            errors.vertex_mm > FAILURE_VERTEX_FRACTION * errors.diameter_mm
        )
    is_flagged = np.array([int(f) in flagged for f in errors.frames], bool)
    return {
        "frames_over_limits": int((over & later).sum()),
        "flagged_over_limits": int((over & later & is_flagged).sum()),
        "frames_within_limits": int((~over & later).sum()),
        "flagged_within_limits": int((~over & later & is_flagged).sum()),
    }


def summarize_diagnostics(path) -> dict:
    """Summary of a run's ``diagnostics.jsonl``: frames, lost-track count and frame numbers,
    mean timings (ms).

    Recognised keys (all optional): ``status`` (``"lost"``, ``"bad_frame"``), ``lost`` /
    ``lost_track`` (bool), ``timings_ms`` (dict, milliseconds per stage), ``timings`` (dict,
    seconds), ``ms_per_frame`` (total, milliseconds).
    """
    path = Path(path)
    if not path.exists():
        return {}
    return _summarize_records(_diagnostics_records(path))


def _summarize_records(records: list[dict]) -> dict:
    """:func:`summarize_diagnostics` of records already read."""
    lost_records = [
        r for r in records if r.get("lost") or r.get("lost_track") or r.get("status") == "lost"
    ]
    lost = len(lost_records)
    bad = sum(1 for r in records if r.get("status") == "bad_frame")
    timings: dict[str, list] = {}
    for r in records:
        for key, scale in (("timings_ms", 1.0), ("timings", 1e3)):
            stage_times = r.get(key)
            if isinstance(stage_times, dict):
                for stage, value in stage_times.items():
                    if isinstance(value, (int, float)):
                        timings.setdefault(stage, []).append(scale * float(value))
        if isinstance(r.get("ms_per_frame"), (int, float)):
            timings.setdefault("per_frame", []).append(float(r["ms_per_frame"]))
    return {
        "frames": len(records),
        "lost_frames": lost,
        "lost_frame_numbers": [int(r["frame"]) for r in lost_records if isinstance(r.get("frame"), int)],
        "bad_frames": bad,
        "mean_timings_ms": {k: float(np.mean(v)) for k, v in timings.items()},
    }


def _diagnostics_records(path: Path) -> list[dict]:
    """The JSON objects of a ``diagnostics.jsonl`` (a torn last line is dropped)."""
    lines = read_text(path).splitlines()
    records = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            if number == len(lines):
                break  # interrupted write
            raise FileFormatError(path, f"invalid JSON on line {number}") from None
        if not isinstance(record, dict):
            raise FileFormatError(
                path, f"expected a JSON object on line {number}, got {type(record).__name__}"
            )
        records.append(record)
    return records


def refinement_start_poses(path, joint_names=()) -> dict[int, Pose]:
    """dict frame -> the pose the refinement started from, from a run's ``diagnostics.jsonl``
    (its ``refinement_start`` entries; empty without the file or the entries)."""
    path = Path(path)
    if not path.exists():
        return {}
    return _start_poses_of(_diagnostics_records(path), path, joint_names)


def _start_poses_of(records: list[dict], path: Path, joint_names) -> dict[int, Pose]:
    """:func:`refinement_start_poses` of records already read from ``path``."""
    from cuetrack.io.sequence import PoseRecord

    out = {}
    for record in records:
        start = record.get("refinement_start")
        if not isinstance(start, dict) or not isinstance(record.get("frame"), int):
            continue
        try:
            matrix = np.asarray(start["T_world_object"], dtype=np.float64)
        except (KeyError, TypeError, ValueError):
            matrix = None
        if matrix is None or matrix.shape != (4, 4):
            raise FileFormatError(
                path, f"expected a 4x4 T_world_object in refinement_start of frame {record['frame']}"
            )
        joints = start.get("joints") or {}
        out[int(record["frame"])] = PoseRecord(record["frame"], matrix, joints).to_pose(list(joint_names))
    return out


def evaluate_run(
    run_dir, seq_dir, *, compute_iou: bool = True, iou_every: int = 1, object_id: int | str | None = None
) -> Evaluation:
    """Evaluate a run folder (``poses.jsonl``, ``diagnostics.jsonl``) against a sequence folder.

    Parameters
    ----------
    run_dir : path-like
        Written by ``cuetrack track``.
    seq_dir : path-like or Sequence
        The sequence folder with ``gt/poses.jsonl`` (or an RBOT object folder, or a BOP scene),
        or the opened sequence that was tracked.
    compute_iou, iou_every : see :func:`pose_errors`.
    object_id : int, str or None
        The object of a BOP scene that annotates several: its obj_id, or ``"ID:INSTANCE"``.

    Returns
    -------
    Evaluation
        Frames of the ground truth from the run's first frame on are evaluated; frames the run
        did not reach count as missing.
    """
    from cuetrack.io.bop import is_bop_scene, open_bop
    from cuetrack.io.sequence import Sequence, open_sequence, read_poses_jsonl

    run_dir = Path(run_dir)
    poses_file = run_dir / "poses.jsonl"
    if not poses_file.exists():
        raise InputError(f"expected a run folder with poses.jsonl, got {run_dir}")
    if isinstance(seq_dir, Sequence):
        if object_id is not None:
            raise InputError("expected `object_id` with a BOP scene folder, got an opened sequence")
        sequence, seq_dir = seq_dir, seq_dir.path
    else:
        seq_dir = Path(seq_dir)
        if not seq_dir.is_dir():
            raise InputError(f"expected a sequence folder, got a missing folder {seq_dir}")
        if object_id is not None and not is_bop_scene(seq_dir):
            raise InputError(f"`object_id` picks an object of a BOP scene, but {seq_dir} is not one")
        if (seq_dir / "sequence.json").exists():
            sequence = open_sequence(seq_dir, validate=False)
        elif is_bop_scene(seq_dir):
            sequence = open_bop(seq_dir, None if object_id is None else str(object_id))
        else:
            from cuetrack.io.rbot import open_rbot

            sequence = open_rbot(seq_dir)
    if not sequence.has_ground_truth:
        raise InputError(f"expected ground truth (gt/poses.jsonl) in {seq_dir}, got none")
    estimated = read_poses_jsonl(poses_file)
    if not estimated:
        raise InputError(f"expected at least one pose in {poses_file}, got none")
    gt = sequence.gt_poses
    if not any(r.frame in gt for r in estimated):
        # sparse ground truth is fine; none for any frame of the run is a mix-up
        raise InputError(
            f"expected ground truth for some frame of {poses_file}, got none in {seq_dir} for "
            f"frames {estimated[0].frame}-{estimated[-1].frame} (a run of another sequence?)"
        )
    first = min(r.frame for r in estimated)
    frames = [f for f in sorted(gt) if f >= first]
    diagnostics_path = run_dir / "diagnostics.jsonl"
    records = _diagnostics_records(diagnostics_path) if diagnostics_path.exists() else None
    return evaluate(
        estimated,
        gt,
        sequence.model,
        list(sequence.cameras),
        sequence=sequence.name,
        run=str(run_dir),
        compute_iou=compute_iou,
        iou_every=iou_every,
        frames=frames,
        diagnostics=_summarize_records(records) if records is not None else {},
        start_poses=_start_poses_of(records or [], diagnostics_path, sequence.model.tree.joint_names)
        or None,
    )
