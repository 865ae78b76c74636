"""Kinematic trees and forward kinematics, paper Section II-A, Eq. (2).

A point X (rest-pose model frame, all angles zero) on segment k moves as

    X' = exp(xi^) * prod_{j in J(k)} exp(theta_j xi_j^) * X            (Eq. 2)

where exp(xi^) = ``object2world`` is the global rigid motion, J(k) the joints from the root
(torso) to segment k, and xi_j zero-pitch joint twists in the rest-pose model frame.
The state chi = (xi, theta) is a :class:`Pose`. A rigid model is a tree with no joints.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cuetrack.errors import InputError, ModelError, check_array
from cuetrack.geometry.twist import adjoint, exp_twist, joint_twist


@dataclass(frozen=True)
class Joint:
    """A revolute joint: rotates about the unit ``axis`` through ``point`` (rest-pose model frame).

    ``parent`` is the index of the parent joint, -1 when the joint hangs off the root segment.
    ``lower``/``upper`` are limits in radians (±inf for none).
    """

    name: str
    parent: int
    axis: np.ndarray
    point: np.ndarray
    lower: float = -np.inf
    upper: float = np.inf


@dataclass(frozen=True)
class Segment:
    """A rigid part of the model, moved by ``joint`` and its ancestors (-1: the root/torso)."""

    name: str
    joint: int


_EYE3 = np.eye(3)
_ORTHONORMAL_TOLERANCE = 1e-5 + 1e-5 * _EYE3  # np.allclose: atol + rtol * |b|
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_LAST_ROW_TOLERANCE = 1e-8 + 1e-5 * _LAST_ROW


@dataclass(frozen=True)
class Pose:
    """The state chi = (xi, theta): global rigid motion and joint angles.

    Attributes
    ----------
    object2world : (4, 4) float
        Rest-pose model frame -> world.
    joint_angles : (n,) float
        Radians, in the tree's joint order; empty for rigid models.
    """

    object2world: np.ndarray
    joint_angles: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        t = check_array(self.object2world, (4, 4), "object2world")
        r = t[:3, :3]
        # np.allclose(r @ r.T, I, atol=1e-5) and det(r) >= 0, without their overhead (a pose
        # is built several times per solver iteration)
        if not (np.abs(r @ r.T - _EYE3) <= _ORTHONORMAL_TOLERANCE).all() or np.linalg.det(r) < 0:
            raise InputError("expected a rotation matrix in `object2world`, got a non-orthonormal one")
        if not (np.abs(t[3] - _LAST_ROW) <= _LAST_ROW_TOLERANCE).all():
            raise InputError("expected last row (0, 0, 0, 1) in `object2world`")
        angles = check_array(np.atleast_1d(self.joint_angles), (None,), "joint_angles")
        object.__setattr__(self, "object2world", t)
        object.__setattr__(self, "joint_angles", angles)

    def copy(self) -> Pose:
        return Pose(self.object2world.copy(), self.joint_angles.copy())


class KinematicTree:
    """Joints and segments of a model, with forward kinematics (Eq. 2) and joint twists.

    Parameters
    ----------
    joints : list of Joint
        Any order with parents before children is accepted; parents are indices into this list.
    segments : list of Segment
        Segment 0 should be the root (``joint == -1``). Defaults to a root plus one segment per
        joint, named after the joint.
    """

    def __init__(self, joints: list[Joint] | None = None, segments: list[Segment] | None = None):
        joints = list(joints or [])
        n = len(joints)
        for index, joint in enumerate(joints):
            if not (-1 <= joint.parent < n):
                raise ModelError(f"expected parent in [-1, {n - 1}] for joint `{joint.name}`, got {joint.parent}")
            if joint.parent >= index:
                # Parents must come first; this also rules out cycles.
                raise ModelError(
                    f"expected joints ordered parents-first (no cycles), got joint `{joint.name}` "
                    f"before its parent"
                )
            if not joint.lower <= joint.upper:
                raise ModelError(f"expected lower <= upper limit for joint `{joint.name}`")
        names = [j.name for j in joints]
        if len(set(names)) != len(names):
            raise ModelError("expected unique joint names, got duplicates")
        if segments is None:
            segments = [Segment("root", -1)] + [Segment(j.name, i) for i, j in enumerate(joints)]
        for segment in segments:
            if not (-1 <= segment.joint < n):
                raise ModelError(f"expected joint in [-1, {n - 1}] for segment `{segment.name}`, got {segment.joint}")
        self.joints = joints
        self.segments = list(segments)
        self.twists = (
            np.array([joint_twist(j.axis, j.point) for j in joints]) if n else np.zeros((0, 6))
        )
        self.lower = np.array([j.lower for j in joints], dtype=np.float64)
        self.upper = np.array([j.upper for j in joints], dtype=np.float64)
        # chain[k, j]: joint j is on the path root -> segment k (J(k) in Eq. 2).
        self.chain = np.zeros((len(self.segments), n), dtype=bool)
        for k, segment in enumerate(self.segments):
            j = segment.joint
            while j >= 0:
                self.chain[k, j] = True
                j = joints[j].parent
        # Joint j's own ancestors (excluding j).
        self.joint_ancestors = np.zeros((n, n), dtype=bool)
        for j in range(n):
            p = joints[j].parent
            while p >= 0:
                self.joint_ancestors[j, p] = True
                p = joints[p].parent

    @property
    def num_joints(self) -> int:
        return len(self.joints)

    @property
    def num_segments(self) -> int:
        return len(self.segments)

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    def joint_index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise InputError(f"expected a joint name of this model, got `{name}`") from None

    def check_angles(self, angles) -> np.ndarray:
        return check_array(np.atleast_1d(np.asarray(angles, dtype=np.float64)), (self.num_joints,), "joint_angles")

    def clip_to_limits(self, angles) -> np.ndarray:
        return np.clip(self.check_angles(angles), self.lower, self.upper)

    def joint_transforms(self, angles) -> np.ndarray:
        """(n, 4, 4): G_j = G_parent(j) exp(theta_j xi_j^), products of Eq. (2) up to joint j."""
        angles = self.check_angles(angles)
        out = np.empty((self.num_joints, 4, 4))
        for j, joint in enumerate(self.joints):
            local = exp_twist(self.twists[j] * angles[j])
            out[j] = local if joint.parent < 0 else out[joint.parent] @ local
        return out

    def segment_transforms(self, pose: Pose) -> np.ndarray:
        """(S, 4, 4): rest-pose model frame -> world for every segment (Eq. 2)."""
        g = self.joint_transforms(pose.joint_angles)
        out = np.empty((self.num_segments, 4, 4))
        for k, segment in enumerate(self.segments):
            out[k] = pose.object2world if segment.joint < 0 else pose.object2world @ g[segment.joint]
        return out

    def joint_world_twists(self, pose: Pose) -> np.ndarray:
        """(n, 6): each joint's twist in the world frame at ``pose``.

        d X'/d theta_j = (Ad(object2world G_parent(j)) xi_j)^ X' for every X' behind joint j,
        which is what the linearisation exp(theta xi^) ~ I + theta xi^ of Eq. (5) differentiates.
        """
        g = self.joint_transforms(pose.joint_angles)
        out = np.empty((self.num_joints, 6))
        for j, joint in enumerate(self.joints):
            base = pose.object2world if joint.parent < 0 else pose.object2world @ g[joint.parent]
            out[j] = adjoint(base) @ self.twists[j]
        return out

    def joint_positions_world(self, pose: Pose) -> np.ndarray:
        """(n, 3): world position of each joint's point q_j at ``pose``."""
        g = self.joint_transforms(pose.joint_angles)
        out = np.empty((self.num_joints, 3))
        for j, joint in enumerate(self.joints):
            base = pose.object2world if joint.parent < 0 else pose.object2world @ g[joint.parent]
            out[j] = base[:3, :3] @ joint.point + base[:3, 3]
        return out

    def posed_points(self, pose: Pose, points_model, segment_ids) -> np.ndarray:
        """World positions (N, 3) of rest-pose model points on their segments."""
        points_model = np.asarray(points_model, dtype=np.float64)
        segment_ids = np.asarray(segment_ids, dtype=np.int64)
        transforms = self.segment_transforms(pose)
        if len(transforms) == 1:  # rigid: one transform for every point
            t = transforms[0]
            return points_model @ t[:3, :3].T + t[:3, 3]
        t = transforms[segment_ids]
        return np.einsum("nij,nj->ni", t[:, :3, :3], points_model) + t[:, :3, 3]


def rigid_tree() -> KinematicTree:
    """The tree of a rigid model: one root segment, no joints."""
    return KinematicTree([], [Segment("root", -1)])
