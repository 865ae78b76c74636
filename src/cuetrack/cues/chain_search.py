"""Photometric search over the joint angles of a limb: large limb motions (not in the paper).

The variational flow of Section III-B finds motions up to its coarse-to-fine reach. A thin
limb loses its coarse pyramid levels, and at low frame rates a swinging arm or leg moves 20 to
60 px between frames. The flow then finds a fraction of that motion, or nothing. The region cue
cannot recover a limb that far off either: its level set starts from the model's silhouette
and moves a few pixels per round.

This module searches the limb's joint angles directly, with the assumption the flow makes
(brightness constancy, Eq. 6 without the gradient and smoothness terms). The limb's visible
surface points in frame t, each with its grey value, are posed with a hypothesis for frame
t+1, projected into every camera and compared with frame t+1:

    E(theta) = mean over points and cameras of min(|I_{t+1}(pi(X(theta))) - I_t(x)|, tau)

The truncation tau keeps points that a hypothesis moves onto the background, or that other
parts hide, from dominating. The search:

1. evaluates a few candidate angle vectors, typically the motion cues' prediction, the
   constant-velocity extrapolation and the last frame's angles, and keeps the two cheapest;
2. from each, runs a compass (pattern) search over the chain's joints: every joint is tried at
   plus and minus the step (all 2J trials evaluated in one batch), the best improvement is
   taken, and the step halves when none improves, from ``initial_step_deg`` down to
   ``final_step_deg``; and (``proximal_first``) the same search first over the joints of the
   chain's first segment on that segment's samples alone, then over the whole chain;
3. runs the same search on frames smoothed more (``coarse_sigma``: a wider basin around the
   minimum, for limbs whose start lies beyond a local minimum of the fine cost) from the
   cheapest candidate there, and polishes its end point on the fine cost;
4. returns the cheapest end point on the fine cost.

A chain is a limb hanging from the model's core (an arm, a leg, the head:
:func:`cuetrack.tracking.tracker.flow_groups`, mode ``"chains"``); its joints are those that
move its segments and no core segment. The core (root and torso) stays at the prediction,
whose flow covers most of the silhouette and is reliable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from cuetrack.camera import Camera
from cuetrack.errors import ConfigError
from cuetrack.geometry.chain import KinematicTree, Pose
from cuetrack.geometry.twist import skew


@dataclass(frozen=True, kw_only=True)
class ChainSearchConfig:
    """Settings of the limb search.

    Attributes
    ----------
    initial_step_deg, final_step_deg : float
        The compass search starts with steps of ``initial_step_deg`` on every joint and stops
        once the step has halved below ``final_step_deg``. Defaults 16 and 0.7 degrees (the
        refinement removes the remaining fraction of a degree). An initial step of 8 degrees
        was as fast and lost an arm at 24 fps on the Table II analogue (the tracker's Notes).
    truncation : float
        tau, the largest cost of one point, grey levels; default 40.
    max_samples : int
        Surface points per chain and camera (a regular subset of the limb's pixels); default 800.
    smoothing_sigma : float
        Gaussian smoothing of both frames before sampling, pixels; default 1.
    coarse_sigma : float
        A second search on frames smoothed by this much (pixels; 0: none), whose cost has a
        wider basin, polished on the finely smoothed frames; the cheaper end point wins.
        Default 0: with 3 (and an initial step of 8 degrees) the Table II analogue at 24 / 30
        fps, restarted after failures, had 1 / 0 failures instead of 2 / 0 and a mean knee and
        elbow error of 1.53 / 1.34 deg instead of 1.49 / 1.08, for one more search per limb.
    min_shift_px : float
        The tracker takes a limb's search result only where it moves the limb's samples by
        more than this in some camera (90th percentile over the samples, so that a forearm
        moving on a still upper arm counts); smaller corrections are left to the flow and the
        refinement. Default 0.5 (2 lost an elbow at 120 fps and an arm at 24 fps on the Table
        II analogue; the tracker's Notes).
    proximal_first : bool
        From each start the search also runs in two stages: first over the joints of the
        chain's first segment (the shoulder's for an arm, the hip's for a leg) on that
        segment's samples alone, then over the whole chain; the cheaper end point wins. Where
        the first segment is far off, the whole-chain search can settle by bending the distal
        joints instead (at 320x240, an elbow bent by 49 degrees with the upper arm 18 degrees
        off); the first segment's samples alone have no such way out. Default True.
    after_refinement : bool
        The tracker searches the limbs a second time after the refinement, from the refined
        pose (its angles are the candidate named ``"prediction"`` then; the tracker's
        diagnostics ``chain_search_after_refinement``), and where a limb takes the result, the
        refinement runs again from there with the same cues (its flow correspondences are not
        moved to the result, unlike after the first search). The first search works with the
        torso the motion cues predicted; where that is off, the limb's true angles do not put
        it where the image shows it, and the search can settle in a wrong basin that the
        refinement then keeps. The refinement corrects the torso first. Default True
        (measurements in the tracker's Notes, "Searched twice").
    retarget_flow : bool
        What the tracker does with the flow correspondences of a limb that takes the search's
        result: True (default) keeps them, each pixel moved to where the searched angles
        project its model point, so that the refinement starts from the searched limb with the
        flow's weight behind it; False leaves them out, so that the contour alone refines the
        limb. The SIFT matches of such a limb are left out either way.
    """

    initial_step_deg: float = 16.0
    final_step_deg: float = 0.7
    truncation: float = 40.0
    max_samples: int = 800
    smoothing_sigma: float = 1.0
    coarse_sigma: float = 0.0
    min_shift_px: float = 0.5
    proximal_first: bool = True
    after_refinement: bool = True
    retarget_flow: bool = True

    def __post_init__(self):
        if not (0 < self.final_step_deg <= self.initial_step_deg <= 90):
            raise ConfigError(
                "expected 0 < final_step_deg <= initial_step_deg <= 90, got "
                f"{self.final_step_deg} and {self.initial_step_deg}"
            )
        if not self.truncation > 0:
            raise ConfigError(f"expected truncation > 0, got {self.truncation}")
        if self.max_samples < 1:
            raise ConfigError(f"expected max_samples >= 1, got {self.max_samples}")
        if not self.min_shift_px >= 0:
            raise ConfigError(f"expected min_shift_px >= 0, got {self.min_shift_px}")
        if self.smoothing_sigma < 0:
            raise ConfigError(f"expected smoothing_sigma >= 0, got {self.smoothing_sigma}")
        if self.coarse_sigma < 0:
            raise ConfigError(f"expected coarse_sigma >= 0, got {self.coarse_sigma}")


def chain_joints(tree: KinematicTree, groups: np.ndarray, group: int) -> list[int]:
    """Joints that move the segments of ``group`` and no segment of the core (group 0),
    parents first."""
    core = {tree.segments[i].joint for i in np.flatnonzero(groups == 0)}
    out: set[int] = set()
    for i in np.flatnonzero(groups == group):
        joint = tree.segments[i].joint
        while joint >= 0 and joint not in core:
            out.add(joint)
            joint = tree.joints[joint].parent
    return sorted(out, key=lambda j: _joint_depth(tree, j))


def _joint_depth(tree: KinematicTree, joint: int) -> int:
    depth = 0
    while tree.joints[joint].parent >= 0:
        joint, depth = tree.joints[joint].parent, depth + 1
    return depth


def smooth_for_search(grey: np.ndarray, config: ChainSearchConfig, sigma: float | None = None) -> np.ndarray:
    """The grey frame as the search samples it (float32, smoothed by ``sigma``, default
    ``config.smoothing_sigma``)."""
    sigma = config.smoothing_sigma if sigma is None else sigma
    image = np.asarray(grey, np.float32)
    if sigma > 0:
        image = cv2.GaussianBlur(image, (0, 0), sigma)
    return image


@dataclass
class ChainSamples:
    """A chain's visible surface points in frame t, per camera.

    ``points[c]`` (N, 3) rest-pose model points, ``segments[c]`` (N,) their segments and
    ``values[c]`` (N,) float32 grey values of frame t (smoothed as the search samples).
    """

    points: dict
    segments: dict
    values: dict

    @property
    def count(self) -> int:
        return sum(len(v) for v in self.values.values())


def chain_samples(renders, smoothed_frame_t, segment_ids, config: ChainSearchConfig) -> ChainSamples:
    """Samples of the chain's segments from the renders of frame t (one per camera).

    Pixels on the chain's segments, eroded by one pixel (contour pixels mix in the
    background), at most ``config.max_samples`` per camera on a regular subset.
    """
    points, segments, values = {}, {}, {}
    kernel = np.ones((3, 3), np.uint8)
    for c, render in enumerate(renders):
        if render is None or not render.mask.any():
            continue
        on_chain = render.mask & np.isin(render.segment_ids, segment_ids)
        on_chain = cv2.erode(on_chain.astype(np.uint8), kernel).astype(bool)
        ys, xs = np.nonzero(on_chain)
        if len(ys) == 0:
            continue
        if len(ys) > config.max_samples:
            keep = np.linspace(0, len(ys) - 1, config.max_samples).round().astype(int)
            ys, xs = ys[keep], xs[keep]
        x0, y0 = render.roi[0], render.roi[1]
        points[c] = render.points_model[ys, xs].astype(np.float64)
        segments[c] = render.segment_ids[ys, xs].astype(np.int64)
        values[c] = smoothed_frame_t[c][ys + y0, xs + x0].astype(np.float32)
    return ChainSamples(points, segments, values)


class ChainCost:
    """E(theta) of one chain: the truncated photometric cost of its frame-t samples in frame
    t+1 when its joints take the angles ``theta`` and the rest of the model stays at ``base``.

    :meth:`batch` evaluates many angle vectors at once (the rotations about the joints' axes
    by Rodrigues' formula, every hypothesis's points projected and sampled in one call per
    camera); calling the object evaluates one.
    """

    def __init__(
        self,
        tree: KinematicTree,
        base: Pose,
        joints: list[int],
        cameras: list[Camera],
        samples: ChainSamples,
        smoothed_frame_next: list[np.ndarray],
        config: ChainSearchConfig,
    ):
        self.tree, self.joints, self.cameras = tree, list(joints), cameras
        self.samples, self.frames, self.config = samples, smoothed_frame_next, config
        self.object2world = np.asarray(base.object2world, np.float64)
        self.base_angles = np.asarray(base.joint_angles, np.float64)
        chain = set(self.joints)
        # world transforms of the chain joints' parents outside the chain stay at the base pose
        g = tree.joint_transforms(self.base_angles)
        self._fixed = {}
        for j in self.joints:
            parent = tree.joints[j].parent
            if parent not in chain:
                self._fixed[j] = self.object2world if parent < 0 else self.object2world @ g[parent]
        self._axes = [np.asarray(tree.joints[j].axis, np.float64) for j in self.joints]
        self._points = [np.asarray(tree.joints[j].point, np.float64) for j in self.joints]
        base_segments = tree.segment_transforms(base)
        # per camera, the samples grouped by segment: (start, stop, joint or None, fixed transform)
        self._groups = {}
        self._sorted = {}
        for c, segments in samples.segments.items():
            order = np.argsort(segments, kind="stable")
            sorted_segments = segments[order]
            self._sorted[c] = (samples.points[c][order], samples.values[c][order])
            groups = []
            for k in np.unique(sorted_segments):
                start, stop = np.searchsorted(sorted_segments, [k, k + 1])
                joint = tree.segments[int(k)].joint
                groups.append((int(start), int(stop), joint if joint in chain else None, base_segments[int(k)]))
            self._groups[c] = groups
        self.evaluations = 0

    def pose(self, chain_angles) -> Pose:
        angles = self.base_angles.copy()
        angles[self.joints] = chain_angles
        return Pose(self.object2world, angles)

    def _transforms(self, angles: np.ndarray) -> dict:
        """Joint -> (H, 4, 4) world transforms for the (H, J) angle vectors."""
        count = angles.shape[0]
        out = {}
        for i, j in enumerate(self.joints):
            axis, point = self._axes[i], self._points[i]
            k = skew(axis)
            theta = angles[:, i][:, None, None]
            rotation = np.eye(3) + np.sin(theta) * k + (1 - np.cos(theta)) * (k @ k)
            local = np.zeros((count, 4, 4))
            local[:, :3, :3] = rotation
            local[:, :3, 3] = point - rotation @ point
            local[:, 3, 3] = 1.0
            parent = self.tree.joints[j].parent
            out[j] = (self._fixed[j] if j in self._fixed else out[parent]) @ local
        return out

    def batch_project(self, angles) -> dict:
        """Camera -> (H, N, 2) float32 pixels of the samples (in :attr:`samples` order per
        segment) for each of the (H, J) angle vectors; points behind a camera get a position
        far outside the image."""
        angles = np.atleast_2d(np.asarray(angles, np.float64))
        transforms = self._transforms(angles)
        count = angles.shape[0]
        out = {}
        for c, groups in self._groups.items():
            points = self._sorted[c][0]
            camera = self.cameras[c]
            local = np.empty((count, len(points), 3))
            for start, stop, joint, fixed in groups:
                t = camera.world2camera @ (transforms[joint] if joint is not None else fixed)
                t = np.broadcast_to(t, (count, 4, 4))
                local[:, start:stop] = points[start:stop] @ t[:, :3, :3].transpose(0, 2, 1) + t[:, None, :3, 3]
            local = local.reshape(-1, 3)
            ahead = local[:, 2] > 1e-6
            pixels = np.full((len(local), 2), -1e6, np.float32)
            pixels[ahead] = camera.project_camera_points(local[ahead])
            out[c] = pixels.reshape(count, len(points), 2)
        return out

    def project(self, chain_angles) -> dict:
        """Camera -> (N, 2) pixels of the samples for one angle vector (see :meth:`batch_project`)."""
        return {c: p[0] for c, p in self.batch_project(chain_angles).items()}

    def batch(self, angles) -> np.ndarray:
        """E for each of the (H, J) angle vectors."""
        angles = np.atleast_2d(np.asarray(angles, np.float64))
        self.evaluations += angles.shape[0]
        tau = self.config.truncation
        total = np.zeros(angles.shape[0])
        count = 0
        for c, pixels in self.batch_project(angles).items():
            flat = pixels.reshape(-1, 2)
            sampled = cv2.remap(
                self.frames[c], flat[:, :1], flat[:, 1:], cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan,
            ).reshape(pixels.shape[:2])
            cost = np.abs(sampled - self._sorted[c][1][None, :])
            total += np.where(np.isfinite(cost), np.minimum(cost, tau), tau).sum(axis=1)
            count += pixels.shape[1]
        return total / count if count else np.full(angles.shape[0], math.inf)

    def __call__(self, chain_angles) -> float:
        return float(self.batch(chain_angles)[0])


@dataclass
class ChainSearchResult:
    """The search's end: chain angles, their cost, the candidate it started from and the cost
    of each candidate, and the number of cost evaluations."""

    angles: np.ndarray
    cost: float
    start: str
    candidate_costs: dict
    evaluations: int


def _compass(cost: ChainCost, angles, value: float, initial_step: float, final_step: float):
    """Compass search of ``cost`` from ``angles`` (cost ``value``) within the joint limits, steps
    in radians; returns the end point and its cost."""
    joints = cost.joints
    lower, upper = cost.tree.lower[joints], cost.tree.upper[joints]
    offsets = np.concatenate([np.eye(len(joints)), -np.eye(len(joints))])
    step = initial_step
    while step >= final_step:
        trials = np.clip(angles[None, :] + offsets * step, lower, upper)
        trials = trials[np.any(trials != angles, axis=1)]
        trial_values = cost.batch(trials) if len(trials) else np.empty(0)
        if len(trials) and trial_values.min() < value:
            k = int(np.argmin(trial_values))
            angles, value = trials[k], float(trial_values[k])
        else:
            step /= 2
    return angles, value


#: A first segment seen in fewer samples is not searched on its own.
_MIN_FIRST_SEGMENT_SAMPLES = 20


def first_segment_cost(cost: ChainCost, chain_angles) -> tuple[ChainCost, np.ndarray] | None:
    """The cost of the chain's first sampled segment alone (the one nearest the core: an upper
    arm, a thigh) over the chain joints that move it, the other joints at ``chain_angles``,
    and the positions of those joints in ``cost.joints``; None where they are all of the
    chain's joints or the segment has fewer than ``_MIN_FIRST_SEGMENT_SAMPLES`` samples."""
    tree, order = cost.tree, {j: i for i, j in enumerate(cost.joints)}
    sampled = [int(k) for k in np.unique(np.concatenate(list(cost.samples.segments.values())))]
    sampled = [k for k in sampled if tree.segments[k].joint in order]
    if not sampled:
        return None
    first = min(sampled, key=lambda k: order[tree.segments[k].joint])
    positions, joint = [], tree.segments[first].joint
    while joint in order:
        positions.append(order[joint])
        joint = tree.joints[joint].parent
    if len(positions) == len(cost.joints):
        return None
    positions = np.sort(positions)
    keep = {c: segments == first for c, segments in cost.samples.segments.items()}
    keep = {c: k for c, k in keep.items() if k.any()}
    samples = ChainSamples(
        {c: cost.samples.points[c][k] for c, k in keep.items()},
        {c: cost.samples.segments[c][k] for c, k in keep.items()},
        {c: cost.samples.values[c][k] for c, k in keep.items()},
    )
    if samples.count < _MIN_FIRST_SEGMENT_SAMPLES:
        return None
    joints = [cost.joints[i] for i in positions]
    base = cost.pose(chain_angles)
    return ChainCost(tree, base, joints, cost.cameras, samples, cost.frames, cost.config), positions


def _compass_first_segment_first(cost: ChainCost, angles, initial_step: float, final_step: float):
    """``proximal_first``: the compass search over the first segment's joints on its samples,
    then over the whole chain from there; None where :func:`first_segment_cost` is None.
    Returns the end point, its cost and the first stage's evaluations."""
    first = first_segment_cost(cost, angles)
    if first is None:
        return None
    first_cost, positions = first
    sub = angles[positions]
    sub, _ = _compass(first_cost, sub, first_cost(sub), initial_step, final_step)
    start = angles.copy()
    start[positions] = sub
    end, value = _compass(cost, start, cost(start), initial_step, final_step)
    return end, value, first_cost.evaluations


def search_chain(
    cost: ChainCost, candidates: dict, config: ChainSearchConfig, coarse: ChainCost | None = None
) -> ChainSearchResult:
    """Compass search of ``cost`` from the two cheapest of ``candidates`` (name -> chain angles
    of ``cost.joints``), within the joint limits: all 2J neighbours at the current step are
    evaluated together and the best one taken if it improves, otherwise the step halves.
    With ``config.proximal_first`` each of the two also starts a two-stage search (first
    segment, then the whole chain; ``start`` then ends in ``", first segment first"``).

    With ``coarse`` (the same cost on more smoothed frames, whose minimum has a wider basin)
    the search also runs on it from the cheapest candidate there, and its end point is polished
    on ``cost`` from a step of four times ``final_step_deg``; the cheaper end point on ``cost``
    is the result (``start`` then reads ``"coarse"``)."""
    joints = cost.joints
    lower, upper = cost.tree.lower[joints], cost.tree.upper[joints]
    names = list(candidates)
    starts = np.clip(np.array([candidates[n] for n in names], np.float64), lower, upper)
    values = cost.batch(starts)
    costs = {n: float(v) for n, v in zip(names, values)}
    initial, final = math.radians(config.initial_step_deg), math.radians(config.final_step_deg)
    ends = []
    extra_evaluations = 0
    for index in np.argsort(values, kind="stable")[:2]:
        ends.append((*_compass(cost, starts[index], float(values[index]), initial, final), names[index]))
        if config.proximal_first:
            staged = _compass_first_segment_first(cost, starts[index], initial, final)
            if staged is not None:
                ends.append((staged[0], staged[1], names[index] + ", first segment first"))
                extra_evaluations += staged[2]
    if coarse is not None:
        coarse_values = coarse.batch(starts)
        index = int(np.argmin(coarse_values))
        angles, _ = _compass(coarse, starts[index], float(coarse_values[index]), initial, 2 * final)
        ends.append((*_compass(cost, angles, cost(angles), 4 * final, final), "coarse"))
    angles, value, start = min(ends, key=lambda end: end[1])
    evaluations = cost.evaluations + extra_evaluations
    evaluations += coarse.evaluations if coarse is not None else 0
    return ChainSearchResult(angles, value, start, costs, evaluations)
