"""Tracking a whole sequence into a run folder (DESIGN §9), frame by frame.

The run folder gets ``poses.jsonl`` (the schema of ``gt/poses.jsonl``), ``diagnostics.jsonl``,
``config.yaml``, ``overlays/<camera>/NNNNNN.png`` (and ``overlay_<camera>.mp4`` on request)
and, where ground truth exists, ``report.md`` with an error plot. Every line is flushed as
soon as its frame is done, so a crash or Ctrl-C keeps every finished frame; ``--resume``
continues after the last one.

The next frame's images are read in a background thread while the current one is tracked
(:class:`_FramePrefetcher`). ``ms_per_frame`` in ``diagnostics.jsonl`` is the wall time of a
frame's step plus any wait for its images, so it leaves out the decoding that overlapped.
"""

from __future__ import annotations

import json
import sys
import time
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from cuetrack.errors import FileFormatError, InputError, read_text
from cuetrack.geometry.chain import Pose
from cuetrack.tracking.config import TrackerConfig
from cuetrack.tracking.config_io import (
    apply_overrides,
    config_from_dict,
    dump_config,
    load_config_file,
)
from cuetrack.tracking.overlay import draw_overlay
from cuetrack.tracking.tracker import FrameResult, Tracker, pose_error

RBOT_RESET_ROTATION_DEG = 5.0
RBOT_RESET_TRANSLATION_M = 0.05


@dataclass
class RunSummary:
    run_dir: Path
    num_frames: int
    num_lost: int
    num_failed: int
    median_ms_per_frame: float
    stage_ms: dict


def build_config(
    config_path=None, overrides=(), cues=None, no_occlusion=False, refine_initial=False
) -> TrackerConfig:
    """TrackerConfig from an optional YAML file, ``KEY=VALUE`` overrides and CLI switches."""
    data = load_config_file(config_path) if config_path else {}
    data = apply_overrides(data, list(overrides))
    if cues is not None:
        data["cues"] = [c.strip() for c in cues.split(",") if c.strip()]
    if no_occlusion:
        data["occlusion_detection"] = False
    if refine_initial:
        data["initial_refinement"] = True
    return config_from_dict(TrackerConfig, data, "config")


def _json_line(handle, record: dict) -> None:
    handle.write(json.dumps(record) + "\n")
    handle.flush()


def pose_record(frame: int, pose: Pose, joint_names: list[str]) -> dict:
    record = {"frame": int(frame), "T_world_object": np.asarray(pose.object2world).tolist()}
    if joint_names:
        record["joints"] = {name: float(a) for name, a in zip(joint_names, pose.joint_angles)}
    return record


def pose_from_record(record: dict, joint_names: list[str]) -> Pose:
    angles = np.array([record.get("joints", {}).get(n, 0.0) for n in joint_names], dtype=np.float64)
    return Pose(np.asarray(record["T_world_object"], dtype=np.float64), angles)


def _finished_records(poses_path: Path, start: int, stop: int) -> list[dict]:
    """``--resume``: the pose lines of ``poses_path`` for frames ``start``, ``start + 1``, ...
    below ``stop`` (a torn last line is dropped; any other malformed line, or a gap in the
    frames, is an error naming the file)."""
    if not poses_path.exists():
        return []
    from cuetrack.io.sequence import read_poses_jsonl

    records = [r for r in read_poses_jsonl(poses_path) if start <= r.frame < stop]
    frames = [r.frame for r in records]
    if frames != list(range(start, start + len(frames))):
        if frames[0] != start:
            raise FileFormatError(
                poses_path,
                f"expected frames from {start} on to resume, got a run that starts at frame "
                f"{frames[0]} (resume it with --frames {frames[0]}:)",
            )
        missing = sorted(set(range(start, frames[-1] + 1)) - set(frames))
        raise FileFormatError(
            poses_path,
            f"expected the frames from {start} on without gaps to resume, got none for frame(s) "
            f"{missing[:5]}",
        )
    return [r.to_json() for r in records]


def _read_jsonl(path: Path) -> list[dict]:
    """Lines of a JSONL file; a torn last line (a crash mid-write) is dropped."""
    out = []
    if not path.exists():
        return out
    for line in read_text(path).splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return out


def track_sequence(
    sequence,
    run_dir,
    config: TrackerConfig | None = None,
    *,
    frames: tuple[int | None, int | None] | None = None,
    reset_on_failure: bool = False,
    resume: bool = False,
    overlays: bool = True,
    video: bool = False,
    progress: bool = True,
    overlay_every: int = 1,
    known_objects: bool = False,
) -> RunSummary:
    """Track an opened sequence (``cuetrack.io.sequence.Sequence``) into ``run_dir``.

    ``known_objects``: also track the sequence's known objects (``sequence.known_objects``, e.g.
    an occluder whose model and poses the sequence holds), each hiding what it covers of the
    others (:class:`cuetrack.tracking.multi.MultiObjectTracker`); they start at their given poses
    (a resumed run: at their last tracked ones, ``known_objects/`` in the run folder) and, with
    ``reset_on_failure``, restart from them where they fail, as the RBOT evaluation does for its
    occluder. Their errors are in each frame's diagnostics (``known_objects``).
    """
    config = config or TrackerConfig()
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    model, cameras = sequence.model, list(sequence.cameras)
    joint_names = model.tree.joint_names
    start = frames[0] if frames and frames[0] is not None else 0
    stop = frames[1] if frames and frames[1] is not None else sequence.num_frames
    if not 0 <= start < min(stop, sequence.num_frames):
        raise InputError(f"expected a frame range within 0:{sequence.num_frames}, got {start}:{stop}")
    stop = min(stop, sequence.num_frames)
    gt = sequence.gt_poses if getattr(sequence, "gt_poses", None) else None
    if reset_on_failure and not gt:
        raise InputError("expected ground truth for --reset-on-failure, got a sequence without gt/poses.jsonl")

    poses_path, diag_path = run_dir / "poses.jsonl", run_dir / "diagnostics.jsonl"
    done: list[dict] = []
    if resume:
        done = _finished_records(poses_path, start, stop)
        diag_done = _read_jsonl(diag_path)[: len(done)]
    if not resume or not done:
        done, diag_done = [], []
    # Rewrite the files with only complete lines, then append.
    poses_file = poses_path.open("w")
    diag_file = diag_path.open("w")
    for record in done:
        _json_line(poses_file, record)
    for record in diag_done:
        _json_line(diag_file, record)
    (run_dir / "config.yaml").write_text(dump_config(config))

    if known_objects:
        known = list(getattr(sequence, "known_objects", []))
        if not known:
            raise InputError(
                f"expected known objects (sequence.json `objects` with `model` and `poses`) for "
                f"--known-objects, got none in {getattr(sequence, 'path', 'the sequence')}"
            )
        tracker = _WithKnownObjects(model, cameras, config, known, reset_on_failure)
        # their tracked poses, frame by frame like poses.jsonl (a resumed run restarts them there)
        tracker.record(run_dir / "known_objects", [r["frame"] for r in done])
    else:
        tracker = Tracker(model, cameras, config)
    if progress and tracker.model is not model:
        print(
            f"cuetrack: tracking a {len(tracker.model.faces)}-face simplification of the model's "
            f"{len(model.faces)} faces (`max_faces`; 0 keeps the mesh)",
            file=sys.stderr,
        )
    overlay_dir = run_dir / "overlays"
    writers = {}
    first = start + len(done)
    if done:
        try:
            initial = pose_from_record(done[-1], joint_names)
        except InputError as exc:
            raise FileFormatError(poses_path, f"frame {done[-1]['frame']}: {exc}") from None
        tracker.start(sequence.images(first - 1), initial, frame=first - 1, refine=False)
    else:
        # A range that starts later begins at the ground-truth pose of its first frame, if known.
        initial = gt[first] if first > 0 and gt and first in gt else sequence.initial_pose
        first_images = sequence.images(first)
        result = tracker.start(first_images, initial, frame=first)
        scales = result.diagnostics.get("working_scale")
        if progress and scales:
            upsampled = ", ".join(
                f"`{camera.name}` {scale:.2f}x" for camera, scale in zip(tracker.input_cameras, scales) if scale != 1
            )
            print(f"cuetrack: the object is under {tracker.config.small_object_size_px:g} px across; tracking on "
                  f"upsampled images ({upsampled}; small_object_size_px=0 keeps them as given)", file=sys.stderr)
        _json_line(poses_file, pose_record(first, result.pose, joint_names))
        if known_objects:
            tracker.write_known(first)
        _json_line(diag_file, {"frame": first, "status": "initial"} | result.diagnostics)
        _write_overlays(overlays, overlay_dir, sequence, cameras, result, model, first, writers, video, gt,
                        first_images, getattr(tracker, "others", ()))
        first += 1

    reader = _FramePrefetcher(sequence, first, stop)
    iterator = range(first, stop)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(iterator, desc=f"tracking {getattr(sequence, 'name', '')}", unit="frame", file=sys.stderr)
        iterator = bar
    frame_ms, num_lost, num_failed = [], 0, 0
    stage_times: dict[str, list[float]] = {}
    for frame in iterator:
        t0 = time.perf_counter()
        images = None
        try:
            images = reader.images(frame)
        except InputError as exc:
            print(f"cuetrack: warning: frame {frame}: {exc}; keeping the last pose", file=sys.stderr)
            result = tracker.skip_frame(str(exc))
        else:
            result = tracker.step(images)
        elapsed = 1e3 * (time.perf_counter() - t0)
        diag = dict(result.diagnostics)
        diag["ms_per_frame"] = round(elapsed, 2)
        if result.status == "lost":
            num_lost += 1
        if gt is not None and frame in gt:
            rot, trans = pose_error(result.pose, gt[frame])
            diag["rotation_error_deg"], diag["translation_error_mm"] = round(rot, 4), round(1e3 * trans, 3)
            if reset_on_failure and (rot > RBOT_RESET_ROTATION_DEG or trans > RBOT_RESET_TRANSLATION_M):
                diag["failed"] = True
                num_failed += 1
        _json_line(poses_file, pose_record(frame, result.pose, joint_names))
        if known_objects:
            tracker.write_known(frame)
        _json_line(diag_file, diag)
        if diag.get("failed") and images is not None:
            tracker.reset(images, gt[frame], frame)
        if result.status != "bad_frame":
            frame_ms.append(elapsed)
            for k, v in diag.get("timings_ms", {}).items():
                stage_times.setdefault(k, []).append(v)
        if overlays and images is not None and (frame % overlay_every == 0):
            _write_overlays(overlays, overlay_dir, sequence, cameras, result, model, frame, writers, video, gt,
                            images, getattr(tracker, "others", ()))
        if bar is not None and frame_ms:
            bar.set_postfix(fps=f"{1e3 / np.median(frame_ms):.1f}", status=result.status)
    reader.close()
    tracker.close()  # with known objects, closes their pose files too
    poses_file.close()
    diag_file.close()
    for writer in writers.values():
        writer.close()
    return RunSummary(
        run_dir,
        stop - start,
        num_lost,
        num_failed,
        float(np.median(frame_ms)) if frame_ms else float("nan"),
        {k: float(np.median(v)) for k, v in stage_times.items()},
    )


class _WithKnownObjects:
    """The tracked object's :class:`Tracker` interface (start, step, reset, skip_frame, close)
    over a :class:`~cuetrack.tracking.multi.MultiObjectTracker` that also tracks the sequence's
    known objects; with ``reset_known`` each restarts from its given pose where it fails (RBOT's
    5 deg / 5 cm), and one outside every view starts from its given pose in the first frame that
    shows it (then tracked). Each frame's diagnostics get ``known_objects``: per object its name, errors
    against its given pose and whether it was restarted; :meth:`record` and :meth:`write_known`
    keep their tracked poses in pose files (``known_objects/<k>-<name>.jsonl`` of the run)."""

    def __init__(self, model, cameras, config, known, reset_known: bool):
        from cuetrack.tracking.multi import MultiObjectTracker

        self.known = known
        self.reset_known = reset_known
        self.multi = MultiObjectTracker([model] + [k.model for k in known], cameras, config)
        self.main = self.multi.trackers[0]
        self.others: list[FrameResult] = []  # the known objects' last results (overlays)
        self._failed: set[int] = set()  # known objects over the limits in the last frame
        self._pending: list[tuple] = []  # their restarts, made at the next step (after the main one's)
        self._files = []
        self._resumed: dict[int, list[Pose]] = {}  # frame -> poses to restart from, read back

    def __getattr__(self, name):  # model, source_model, config, input_cameras, pose, frame ...
        return getattr(self.main, name)

    def record(self, folder: Path, kept_frames: list[int]) -> None:
        """Open one pose file per known object in ``folder``, keeping the lines of
        ``kept_frames`` (a resumed run's finished frames; their last poses restart it)."""
        from cuetrack.io.sequence import known_object_stem, read_poses_jsonl

        folder.mkdir(parents=True, exist_ok=True)
        last = kept_frames[-1] if kept_frames else None
        kept = set(kept_frames)
        resumed = []
        for index, known in enumerate(self.known):
            path = folder / f"{known_object_stem(index, known.name)}.jsonl"
            names = known.model.tree.joint_names
            records = [r for r in read_poses_jsonl(path) if r.frame in kept] if kept and path.exists() else []
            handle = path.open("w")
            for record in records:
                _json_line(handle, pose_record(record.frame, record.to_pose(names), names) | record.extra)
            self._files.append(handle)
            at_last = [r for r in records if r.frame == last]
            if at_last:
                # one restarted from its given pose there goes on from that pose
                failed = at_last[-1].extra.get("failed") and last in known.poses
                resumed.append(known.poses[last] if failed else at_last[-1].to_pose(names))
        if last is not None and len(resumed) == len(self.known):
            self._resumed[last] = resumed

    def write_known(self, frame: int) -> None:
        """Append each known object's pose of ``frame`` (its result, before any restart) to its
        pose file."""
        for index, (handle, known, result) in enumerate(zip(self._files, self.known, self.others), start=1):
            record = pose_record(frame, result.pose, known.model.tree.joint_names)
            _json_line(handle, record | ({"failed": True} if index in self._failed else {}))

    def _poses_at(self, frame: int) -> list[Pose]:
        if frame in self._resumed:
            return self._resumed[frame]
        missing = [k.name for k in self.known if frame not in k.poses]
        if missing:
            raise InputError(f"expected poses of the known objects {missing} at frame {frame}, got none")
        return [k.poses[frame] for k in self.known]

    def start(self, images, pose, frame: int = 0, refine=None) -> FrameResult:
        poses = [pose] + self._poses_at(frame)
        self.main._check_pose_value(pose)
        results = self.multi.start(images, poses, frame, refine=refine)
        if not self.multi.active[0]:
            raise InputError("expected the initial pose to show the object in at least one camera, got it outside every view")
        self.others = results[1:]
        return results[0]

    def step(self, images) -> FrameResult:
        for index, args in self._pending:
            # the last frame's restarts, now that the main object has had its own
            self.multi.reset(index, *args)
        self._pending, self._failed = [], set()
        results = self.multi.step(images)
        frame = self.main.frame
        report = []
        for index, (known, result) in enumerate(zip(self.known, results[1:]), start=1):
            entry = {"name": known.name, "status": result.status}
            truth = known.poses.get(frame)
            if not self.multi.active[index]:
                # outside every view so far: started from its given pose once that shows it
                if truth is not None:
                    self._pending.append((index, (images, truth, frame)))
            elif truth is not None:
                rotation, translation = pose_error(result.pose, truth)
                entry.update(rotation_error_deg=round(rotation, 4), translation_error_mm=round(1e3 * translation, 3))
                if self.reset_known and (rotation > RBOT_RESET_ROTATION_DEG or translation > RBOT_RESET_TRANSLATION_M):
                    entry["failed"] = True
                    self._failed.add(index)
                    self._pending.append((index, (images, truth, frame)))
            report.append(entry)
        results[0].diagnostics["known_objects"] = report
        self.others = results[1:]
        return results[0]

    def reset(self, images, pose, frame: int) -> FrameResult:
        return self.multi.reset(0, images, pose, frame)

    def skip_frame(self, reason: str) -> FrameResult:
        results = self.multi.skip_frame(reason)
        self.others = results[1:]
        return results[0]

    def close(self) -> None:
        self.multi.close()
        for handle in self._files:
            handle.close()
        self._files = []


class _FramePrefetcher:
    """Reads frame ``k + 1``'s images in a background thread while frame ``k`` is tracked.

    Image decoding (about 10 ms per 640x480 PNG) releases the GIL, so on a machine with a
    second core it overlaps the tracking instead of adding to it. Frames are read strictly in
    order, one at a time, so sequential readers (videos) see the same calls as without it; an
    unreadable frame raises its ``InputError`` from :meth:`images`, as ``sequence.images`` would.
    """

    def __init__(self, sequence, first: int, stop: int):
        self._sequence, self._stop = sequence, stop
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cuetrack-read")
        self._pending = self._submit(first)

    def _submit(self, frame: int):
        if frame >= self._stop:
            return None
        return frame, self._pool.submit(self._sequence.images, frame)

    def images(self, frame: int) -> list[np.ndarray]:
        pending, self._pending = self._pending, None
        if pending is None or pending[0] != frame:  # out of order: read it here
            if pending is not None and not pending[1].cancel():
                wait([pending[1]])  # a read already running finishes before the next one starts
            pending = frame, self._pool.submit(self._sequence.images, frame)
        try:
            return pending[1].result()
        finally:
            self._pending = self._submit(frame + 1)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def _write_overlays(enabled, folder, sequence, cameras, result: FrameResult, model, frame, writers, video, gt,
                    images, others=()):
    """Overlay images (and video frames) of a result; ``others``: the results of the known
    objects tracked alongside, whose contours are drawn too."""
    if not enabled or not result.renders:
        return
    for c, (camera, render) in enumerate(zip(cameras, result.renders)):
        other_masks = [(o.renders[c].mask, o.renders[c].roi) for o in others if c < len(o.renders)]
        reference = None
        if hasattr(sequence, "mask"):
            try:
                reference = sequence.mask(frame, c)
            except InputError:  # a missing mask only drops the reference contour
                reference = None
        label = f"frame {frame}  {result.status}"
        out = draw_overlay(images[c], camera, result.pose, render.mask, render.roi, 0.5 * model.diameter,
                           reference_mask=reference, label=label, others=other_masks)
        path = folder / camera.name / f"{frame:06d}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), out)
        if video:
            if camera.name not in writers:
                import imageio.v2 as imageio

                writers[camera.name] = imageio.get_writer(
                    str(folder.parent / f"overlay_{camera.name}.mp4"), fps=getattr(sequence, "fps", 25) or 25,
                    macro_block_size=1,
                )
            writers[camera.name].append_data(cv2.cvtColor(out, cv2.COLOR_BGR2RGB))


def track_command(args) -> int:
    """``cuetrack track``: see ``cuetrack track --help``."""
    if args.print_config:
        print(dump_config(build_config()))
        return 0
    from cuetrack.io.inputs import open_any

    config = build_config(args.config, args.set, args.cues, args.no_occlusion, args.refine_initial)
    sequence = open_any(
        args.sequence, camera_file=args.camera_file, model_file=args.model, model_scale=args.model_scale,
        initial_pose_file=args.initial_pose, object_id=args.object,
    )
    if args.cameras is not None:
        names = [c.strip() for c in args.cameras.split(",") if c.strip()]
        if not names:
            raise InputError(f"expected camera names for --cameras, got {args.cameras!r}")
        sequence = sequence.select_cameras(names)
    step = getattr(sequence, "largest_image_step", 1)
    if step > 1:
        print(f"cuetrack: warning: the scene's image ids skip up to {step - 1} images (a subset of a "
              "video?); each tracked frame follows the previous image id", file=sys.stderr)
    counts = getattr(sequence, "frame_counts", None)
    if counts and len(set(counts.values())) > 1:
        print(f"cuetrack: warning: the cameras hold different numbers of frames {counts}; "
              f"tracking the first {sequence.num_frames}", file=sys.stderr)
    summary = track_sequence(
        sequence, args.out, config, frames=args.frames, reset_on_failure=args.reset_on_failure,
        resume=args.resume, overlays=not args.no_overlays, video=args.video, progress=not args.quiet,
        known_objects=args.known_objects,
    )
    print(f"tracked {summary.num_frames} frames into {summary.run_dir}: "
          f"{summary.median_ms_per_frame:.1f} ms/frame median, {summary.num_lost} flagged lost"
          + (f", {summary.num_failed} failed (reset)" if args.reset_on_failure else ""))
    stages = ", ".join(f"{k} {v:.1f}" for k, v in summary.stage_ms.items())
    if stages:
        print(f"per-stage medians (ms): {stages}")
    if getattr(sequence, "gt_poses", None):
        from cuetrack.eval import evaluate_run, write_report

        evaluation = evaluate_run(args.out, sequence)
        write_report(evaluation, args.out)
        print(f"report: {Path(args.out) / 'report.md'}")
    return 0
