"""Region-only refinement of a rough pose on one frame (paper Section IV, Eqs. 11-15; Fig. 6).

A round renders the model at the current pose in every camera, runs one
:meth:`~cuetrack.cues.region.RegionCue.step` per camera (level set with the projected model as
shape prior, contour matching), fuses the contour correspondences (Section V) and solves for
the pose (Gauss-Newton over twists). Rounds repeat on the same images until the pose settles:
segmentation and pose alternate as in the paper's refinement, from a pose that may be far off.

This is the paper's Fig. 6 experiment (``benchmarks/bench_fig6.py``, ``cuetrack bench --suite
paper``) and what :meth:`Tracker.start <cuetrack.tracking.tracker.Tracker.start>` runs on the
first frame with ``TrackerConfig.initial_refinement``: a hand-set or detector pose is
brought onto the image before tracking starts, so the first frame's region densities are
learnt at a pose that fits it.

``scales`` runs the rounds coarse to fine (not in the paper): first on the images and cameras
scaled down (area averaging), each level from the pose of the coarser one. At a coarser scale a
pose error covers fewer pixels, so the level set, which moves the contour by about a pixel per
iteration, and the density windows reach it in fewer rounds.

:func:`refine_initial_pose` adds a small search (not in the paper): when the result's
segmentation agrees poorly with its silhouette, the refinement is run again from starts turned
and moved along the camera's axes, and the result that agrees best is kept.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from cuetrack.camera import Camera
from cuetrack.cues.contour_lines import solve_without_outlier_lines
from cuetrack.cues.region import RegionCue
from cuetrack.errors import ConfigError, InputError
from cuetrack.fusion import fuse
from cuetrack.geometry.chain import Pose
from cuetrack.geometry.twist import exp_twist
from cuetrack.model.mesh import Model
from cuetrack.render.tracking import hidden_by, render_tracking
from cuetrack.solver import GaussNewtonSolver
from cuetrack.tracking.config import TrackerConfig


@dataclass
class RefinementResult:
    """What :func:`refine_pose` returns.

    Attributes
    ----------
    pose : Pose
        The refined pose (the start pose when no round could solve).
    rounds : int
        Rounds run over all scales.
    converged : bool
        The finest scale stopped because a round moved the pose by less than the tolerance.
    stop_reason : str
        ``"converged"``, ``"max_rounds"``, ``"no contour correspondences"`` or
        ``"degenerate solve"`` (of the finest scale).
    motion_mm : list of float
        Mean vertex motion of each round, millimetres.
    agreement : list of float
        Per round, the lowest IoU over the cameras of the segmentation with the projected
        silhouette (low values: the image disagrees with the pose).
    scales : tuple of float
        The scales refined at, coarse to fine.
    scale_of_round : list of float
        The image scale each round ran at.
    round_ms : list of float
        Wall-clock time of each round (render, region step and solve).
    step_ms : list of float
        Wall-clock time of each :meth:`RegionCue.step` (one per camera and round).
    poses : list of Pose
        The pose after each round.
    starts : int
        Refinements run from different starts (:func:`refine_initial_pose`'s search); the
        other fields are those of the one returned.
    """

    pose: Pose
    rounds: int = 0
    converged: bool = False
    stop_reason: str = "max_rounds"
    motion_mm: list = field(default_factory=list)
    agreement: list = field(default_factory=list)
    scales: tuple = (1.0,)
    scale_of_round: list = field(default_factory=list)
    round_ms: list = field(default_factory=list)
    step_ms: list = field(default_factory=list)
    poses: list = field(default_factory=list)
    starts: int = 1

    def summary(self) -> dict:
        """JSON-friendly scalars (the tracker's diagnostics)."""
        return {
            "rounds": self.rounds,
            "converged": self.converged,
            "stop_reason": self.stop_reason,
            "scales": list(self.scales),
            "starts": self.starts,
            "last_motion_mm": round(self.motion_mm[-1], 4) if self.motion_mm else None,
            "agreement": round(self.agreement[-1], 4) if self.agreement else None,
            "ms": round(float(sum(self.round_ms)), 1),
        }


def mean_vertex_motion(model: Model, a: Pose, b: Pose) -> float:
    """Mean displacement of the model's vertices between two poses (metres), on a subset of at
    most about 500 vertices."""
    index = slice(None, None, max(1, model.vertices.shape[0] // 500))
    va = model.tree.posed_points(a, model.vertices[index], model.vertex_segments[index])
    vb = model.tree.posed_points(b, model.vertices[index], model.vertex_segments[index])
    return float(np.linalg.norm(va - vb, axis=1).mean())


def largest_segment_motion(model: Model, a: Pose, b: Pose) -> float:
    """The largest over the model's segments of the mean displacement of its vertices between
    two poses (metres); for a rigid model :func:`mean_vertex_motion`.

    A limb still moving by centimetres moves a whole body's vertices by millimetres on average,
    so a refinement that stops on the mean stops before the limb has settled.
    """
    if not model.is_articulated:
        return mean_vertex_motion(model, a, b)
    index = slice(None, None, max(1, model.vertices.shape[0] // 5000))  # about 5000 vertices
    labels = model.vertex_segments[index]
    va = model.tree.posed_points(a, model.vertices[index], labels)
    vb = model.tree.posed_points(b, model.vertices[index], labels)
    moved = np.linalg.norm(va - vb, axis=1)
    counts = np.bincount(labels)
    sums = np.bincount(labels, weights=moved, minlength=counts.size)
    return float(np.max(sums[counts > 0] / counts[counts > 0]))


def scaled_views(cameras, images, scale: float) -> tuple[list[Camera], list[np.ndarray]]:
    """The cameras and images of a coarser level: sizes times ``scale`` (area averaging)."""
    if scale == 1:
        return list(cameras), list(images)
    views = [
        c.with_size(max(round(c.width * scale), 1), max(round(c.height * scale), 1)) for c in cameras
    ]
    resized = [
        cv2.resize(np.asarray(image), (view.width, view.height), interpolation=cv2.INTER_AREA)
        for image, view in zip(images, views)
    ]
    return views, resized


def pyramid_scales(model: Model, cameras, pose: Pose, min_size_px: float) -> tuple[float, ...]:
    """Scales 1/2^k, ..., 1/2, 1 of a coarse-to-fine refinement: halved while the object's
    smallest silhouette over the cameras at ``pose`` (square root of its area) stays at least
    ``min_size_px`` pixels (full size only when no camera sees it)."""
    sizes = [
        np.sqrt(np.count_nonzero(render_tracking(model, pose, camera, compute_sdf=False).mask))
        for camera in cameras
    ]
    sizes = [size for size in sizes if size > 0]
    scales = [1.0]
    if sizes:
        while min(sizes) * scales[0] / 2 >= min_size_px and scales[0] > 1 / 64:
            scales.insert(0, scales[0] / 2)
    return tuple(scales)


def _check_inputs(model, cameras, images, pose, scales, max_rounds):
    if not isinstance(model, Model):
        raise InputError(f"expected a Model for `model`, got {type(model).__name__}")
    if not isinstance(pose, Pose):
        raise InputError(f"expected a Pose for `pose`, got {type(pose).__name__}")
    model.tree.check_angles(pose.joint_angles)
    cameras = list(cameras)
    images = [np.asarray(image) for image in images]
    if not cameras:
        raise InputError("expected at least one camera, got none")
    if len(images) != len(cameras):
        raise InputError(f"expected {len(cameras)} images (one per camera), got {len(images)}")
    for camera, image in zip(cameras, images):
        if image.ndim not in (2, 3) or image.shape[:2] != (camera.height, camera.width):
            raise InputError(
                f"expected a {camera.width}x{camera.height} image for camera `{camera.name}`, "
                f"got shape {image.shape}"
            )
    scales = tuple(float(s) for s in scales)
    if not scales or not all(0 < s <= 1 for s in scales):
        raise ConfigError(f"expected scales in (0, 1], got {scales!r}")
    if int(max_rounds) < 1:
        raise ConfigError(f"expected max_rounds >= 1, got {max_rounds!r}")
    return cameras, images, scales


def refine_pose(
    model: Model,
    cameras,
    images,
    pose: Pose,
    config: TrackerConfig | None = None,
    *,
    scales=(1.0,),
    max_rounds: int = 30,
    tol: float | None = None,
    occluders=(),
) -> RefinementResult:
    """Refine ``pose`` on one frame with the region cue alone (Section IV).

    Parameters
    ----------
    model : Model
    cameras : sequence of Camera
    images : sequence of (H, W) or (H, W, 3) arrays
        One per camera, 0-255 scale (turned grey with ``config.region_grey``).
    pose : Pose
        The start, e.g. a hand-set or detector pose, or a perturbed true pose (Fig. 6).
    config : TrackerConfig, optional
        Uses ``region`` (as the tracker does: the density window scaled to each render's
        silhouette, :meth:`TrackerConfig.region_for_silhouette`), ``region_grey``, ``roi_margin_px``
        (scaled with the images), ``fusion`` and ``solver``. Default ``TrackerConfig()``.
    scales : sequence of float in (0, 1]
        Image scales, coarse to fine, each run for up to ``max_rounds`` rounds; default
        full size only (the paper).
    max_rounds : int
        Rounds per scale; default 30.
    tol : float, optional
        A scale stops when a round moves the vertices by less than this fraction of the
        model's diameter on average, divided by the scale (the same motion in that scale's
        pixels); default ``config.refinement_tol``.
    occluders : sequence of (Model, Pose), optional
        Other objects known to lie in front (not in the paper): where they hide the object
        (:func:`cuetrack.render.tracking.hidden_by`, grown by ``occlusion_contour_margin_px``)
        the level set sees no region term and no contour correspondence is taken, as in the
        tracker's refinement.

    Returns
    -------
    RefinementResult
    """
    config = TrackerConfig() if config is None else config
    if not isinstance(config, TrackerConfig):
        raise ConfigError(f"expected a TrackerConfig for `config`, got {type(config).__name__}")
    cameras, images, scales = _check_inputs(model, cameras, images, pose, scales, max_rounds)
    if config.region_grey:
        from cuetrack.tracking.tracker import to_grey  # the tracker imports this module

        images = [to_grey(image) for image in images]
    tolerance = (config.refinement_tol if tol is None else float(tol)) * model.diameter
    solver = GaussNewtonSolver(config.solver)
    result = RefinementResult(pose=pose, scales=scales)
    for scale in scales:
        views, level_images = scaled_views(cameras, images, scale)
        cue = RegionCue(config.region)  # fresh densities at every scale
        margin = max(4, round(config.roi_margin_px * scale))
        result.converged, result.stop_reason = False, "max_rounds"
        for _ in range(int(max_rounds)):
            start = time.perf_counter()
            contour, agreement = [], []
            for c, view in enumerate(views):
                render = render_tracking(model, result.pose, view, margin=margin)
                if not render.mask.any():
                    continue
                cue.config = config.region_for_silhouette(
                    int(np.count_nonzero(render.mask)), model.is_articulated
                )
                hidden = hidden_by(render, occluders, int(config.occlusion_contour_margin_px)) if occluders else None
                step_start = time.perf_counter()
                correspondences, diagnostics = cue.step(c, level_images[c], render, hidden)
                result.step_ms.append(1e3 * (time.perf_counter() - step_start))
                if hidden is not None and len(correspondences):
                    # contour correspondences along an occluder's outline describe the occluder
                    source = np.round(correspondences.info["source_pixels"] - render.offset).astype(int)
                    correspondences = correspondences.subset(~hidden[source[:, 1], source[:, 0]])
                contour.append(correspondences)
                if diagnostics["agreement"] is not None:
                    agreement.append(diagnostics["agreement"])
            # contour lines read stored densities: learn them anew from this round's silhouettes
            # (the level set re-estimates them in every step)
            cue.new_frame()
            fused = fuse(contour, [], [], config.fusion)
            if not fused:
                result.stop_reason = "no contour correspondences"
                break
            solved = solver.solve(model, views, fused, result.pose)
            if solved.pose_estimated:
                # contour lines (region.method="lines"): re-solved without the outlier lines
                solved = solve_without_outlier_lines(
                    solver, model, views, fused, solved,
                    settled=lambda a, b: mean_vertex_motion(model, a, b) < tolerance / scale,
                )
            if not solved.pose_estimated:
                result.stop_reason = "degenerate solve"
                break
            result.round_ms.append(1e3 * (time.perf_counter() - start))
            motion = mean_vertex_motion(model, result.pose, solved.pose)
            result.pose = solved.pose
            result.poses.append(solved.pose)
            result.rounds += 1
            result.motion_mm.append(1e3 * motion)
            result.agreement.append(min(agreement) if agreement else float("nan"))
            result.scale_of_round.append(scale)
            if motion < tolerance / scale:
                result.converged, result.stop_reason = True, "converged"
                break
    return result


def search_starts(model: Model, pose: Pose, camera: Camera, degrees: float, shift: float) -> list[Pose]:
    """``pose`` turned by ±``degrees`` about each axis of ``camera`` through the model's centre,
    then moved by ±``shift`` times the model's diameter along each camera axis (twelve poses, or
    six when one of the two is 0; the joint angles kept)."""
    object2world = np.asarray(pose.object2world)
    centre = object2world[:3, :3] @ np.asarray(model.center) + object2world[:3, 3]
    camera2world = np.asarray(camera.world2camera)[:3, :3].T
    motions = []
    for axis in np.eye(3):
        for sign in (1.0, -1.0):
            if degrees > 0:
                turn = exp_twist(np.concatenate([np.zeros(3), sign * np.radians(degrees) * axis]))[:3, :3]
                rotation = camera2world @ turn @ camera2world.T
                motion = np.eye(4)
                motion[:3, :3] = rotation
                motion[:3, 3] = centre - rotation @ centre
                motions.append(motion)
    for axis in np.eye(3):
        for sign in (1.0, -1.0):
            if shift > 0:
                motion = np.eye(4)
                motion[:3, 3] = camera2world @ (sign * shift * model.diameter * axis)
                motions.append(motion)
    return [Pose(motion @ object2world, np.array(pose.joint_angles, copy=True)) for motion in motions]


def refine_initial_pose(
    model: Model, cameras, images, pose: Pose, config: TrackerConfig, occluders=()
) -> RefinementResult:
    """:func:`refine_pose` with the tracker's ``initial_refinement_*`` settings (what
    :meth:`Tracker.start <cuetrack.tracking.tracker.Tracker.start>` runs with
    ``TrackerConfig.initial_refinement``): scales from :func:`pyramid_scales`
    (``initial_refinement_min_size_px``), ``initial_refinement_rounds`` per scale,
    ``initial_refinement_tol``, and ``region.initial_density_margin`` set to
    ``initial_refinement_density_margin``.

    The paper's refinement from the same start (:func:`refine_pose` at full size with
    ``refinement_tol``) runs too, and its result is kept when its segmentation agrees with its
    silhouette (IoU, lowest over the cameras) at least as well. When the result's
    segmentation agrees with its silhouette by less than
    ``initial_refinement_search_below`` (IoU, lowest over the cameras), the refinement also
    runs from the pose turned by ±``initial_refinement_search_deg`` about the first camera's
    axes and moved by ±``initial_refinement_search_shift`` diameters along them
    (:func:`search_starts`), and returns the result that agrees best if that beats the given
    start's by at least ``initial_refinement_search_gain``; ``starts`` of the returned result
    counts the refinements run. ``occluders``: as for :func:`refine_pose`."""
    if not isinstance(config, TrackerConfig):
        raise ConfigError(f"expected a TrackerConfig for `config`, got {type(config).__name__}")
    cameras, images, _ = _check_inputs(model, cameras, images, pose, (1.0,), config.initial_refinement_rounds)
    region = replace(config.region, initial_density_margin=config.initial_refinement_density_margin)
    settings = replace(config, region=region)

    def refine(start: Pose) -> RefinementResult:
        return refine_pose(
            model, cameras, images, start, settings,
            scales=pyramid_scales(model, cameras, start, config.initial_refinement_min_size_px),
            max_rounds=config.initial_refinement_rounds,
            tol=config.initial_refinement_tol,
            occluders=occluders,
        )

    def agreement(result: RefinementResult) -> float:
        value = result.agreement[-1] if result.agreement else float("nan")
        return value if np.isfinite(value) else -1.0

    best = refine(pose)
    # the paper's refinement (one scale, the tracker's tolerance) as a candidate too: where the
    # coarse scales or the density margin mislead (a small object with thin parts), it holds
    plain = refine_pose(
        model, cameras, images, pose, config, max_rounds=config.initial_refinement_rounds,
        occluders=occluders,
    )
    plain.starts = best.starts + 1
    if agreement(plain) >= agreement(best):
        best = plain
    else:
        best.starts = plain.starts
    if agreement(best) < config.initial_refinement_search_below:
        # another start wins only when it agrees clearly better than the given one's result
        bar = agreement(best) + config.initial_refinement_search_gain
        starts = search_starts(
            model, pose, cameras[0], config.initial_refinement_search_deg,
            config.initial_refinement_search_shift,
        )
        for start in starts:
            candidate = refine(start)
            candidate.starts = best.starts + 1
            if agreement(candidate) >= bar and agreement(candidate) > agreement(best):
                best = candidate
            else:
                best.starts = candidate.starts
    return best
