"""Pose from 2D-3D correspondences by weighted Gauss-Newton, paper Section II-B, Eqs. (4)-(5).

Every correspondence ``i`` pairs a pixel of camera ``c_i`` with a rest-pose model point
``X_i`` on segment ``k_i``. The pixel back-projects to the Plücker line ``(n_i, m_i)``
(Eq. 3, computed once per solve); the posed point ``X'_i(chi)`` follows the forward
kinematics of Eq. (2). The solver minimises

    E(chi) = sum_i w_i |X'_i(chi) x n_i - m_i|^2                                  (Eq. 4)

over chi = (xi, theta) by linearising exp(theta xi^) ~ I + theta xi^ (Eq. 5) and iterating:

* the global increment is a world-frame left perturbation: dX' = v + omega x X';
* joint ``j`` moves the points behind it (``tree.chain[k, j]``) by its world twist
  ``zeta_j = tree.joint_world_twists(pose)[j]``: dX' = v_j + omega_j x X';
* residual Jacobian ``J_i = -[n_i]x A_i`` with ``A_i = dX'_i / dchi`` (3 x (6 + n)); the
  normal equations ``sum_i w_i A_i^T (I - n_i n_i^T) A_i delta = -sum_i w_i A_i^T (n_i x r_i)``
  are accumulated per segment in one compiled pass over the points (a 6 x 6 block and a
  6-vector per segment; the joint columns enter per segment, not per point), then solved on
  the free parameters;
* the increment is applied on the manifold: ``object2world <- exp(delta_xi^) object2world``,
  ``theta <- clip(theta + delta_theta, lower, upper)``.

Normal-only correspondences (not in the paper): a correspondence with ``info["normals"]`` (unit
image directions, e.g. contour lines, :mod:`cuetrack.cues.contour_lines`) is held only along its
normal. Its residual loses the component along the world direction T, perpendicular to the
line, in which the pixel moves along the image tangent: ``E^T (I - n n^T - T T^T) E`` in the
normal equations (:func:`_normal_only_tangents`, :func:`_accumulate`). ``linearise`` and
``normal_equations`` describe the point-to-line case.

A rigid model without priors (the usual tracking solve) runs the whole iteration in one
compiled call (:func:`_rigid_gauss_newton`: the same steps, damping and stopping rules as the
general loop, to rounding); models with joints, and the priors, use the general loop.

Joint limits are handled by a projected active set (angles clipped into their limits; a joint
at a bound whose step points outward is frozen for that iteration). Joints with no weight
behind them are held fixed and reported. Numerical trouble (degenerate point sets, an
ill-conditioned system) is a field of :class:`SolverResult`, never an exception; bad input
(camera index or segment id out of range, wrong number of joint angles) raises the project's
errors.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from numba import njit

from cuetrack.correspondences import Correspondences
from cuetrack.errors import ConfigError, InputError, check_array
from cuetrack.geometry.chain import KinematicTree, Pose
from cuetrack.geometry.twist import left_jacobian, log_rotation

__all__ = [
    "GaussNewtonSolver",
    "SolverConfig",
    "SolverResult",
    "linearise",
    "normal_equations",
    "parameter_names",
    "solve_pose",
    "stack_correspondences",
]

_ERROR_METRICS = ("distance", "reprojection")


# -- configuration and result ---------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class SolverConfig:
    """Parameters of :class:`GaussNewtonSolver`.

    Parameters
    ----------
    max_num_iter : int
        Most Gauss-Newton steps per solve (rejected damped steps count). The paper gives no
        number; 30 leaves ample room (noise-free problems converge in 4-8 steps).
    tol_translation : float
        Stop when the step moves the weighted centroid of the points by less than this, metres
        (default 1 micrometre; Gauss-Newton converges quadratically on consistent data, so
        the error left is far smaller).
    tol_rotation : float
        ... and rotates the object and every joint by less than this, radians.
    tol_cost_decrease : float
        Stop when an accepted step lowers the cost by less than this fraction of it.
    damping : float
        Levenberg-Marquardt factor lambda added to the unit diagonal of the Jacobi-scaled
        normal equations (``H + lambda diag(H)``). 0 is the paper's plain Gauss-Newton.
    adaptive_damping : bool
        When a step raises the cost, reject it and retry with ten times the damping (starting
        at ``initial_adaptive_damping``); the damping falls back tenfold after accepted steps.
        Plain Gauss-Newton steps are taken whenever they lower the cost.
    initial_adaptive_damping : float
        First damping tried after a rejected plain step.
    max_condition_number : float
        Jacobi-scaled normal equations with a larger condition number are flagged degenerate;
        their directions with relative eigenvalue below ``1 / max_condition_number`` are left
        out of the step (minimum-norm step).
    collinearity_tol : float
        The points count as lying on one line when the second largest eigenvalue of their
        weighted scatter is below this fraction of the largest.
    error_metric : {"distance", "reprojection"}
        ``"distance"``: the paper's 3D point-to-line distance (Eq. 4), which treats points of
        all cameras alike. ``"reprojection"``: each residual rescaled by ``f / z`` (focal
        length over depth at the initial pose), which makes Eq. (4) approximate the pixel
        reprojection error, as the paper notes.
    joint_prior_weight : float
        mu of a Tikhonov prior on the joint angles toward an anchor (``prior_pose`` of
        :meth:`GaussNewtonSolver.solve`, by default the initial pose): the cost gains
        ``sum_j mu H_jj^0 (theta_j - theta_j^anchor)^2``, ``H_jj^0`` the joint's diagonal of the
        normal equations at the initial pose. In the Jacobi-scaled system this adds ``mu`` to
        the diagonal of the joint block, so it barely moves well-observed joint combinations
        (eigenvalues >> mu) and holds weakly observed ones (a shoulder/elbow combination along
        which the silhouette hardly changes) near the anchor. ``cost_history`` includes the
        prior; ``final_cost`` and ``rms_residual`` are the data term alone. Not in the paper;
        0 (default) is the paper's plain least squares. Measured on running-4cam (320x240,
        4 cameras, all cues, 16 frames at 120 fps, refinement anchored at the motion-cue
        prediction), knee/elbow error in deg: mu = 0 0.60/6.45, 0.01 0.68/6.81, 0.03 1.13/5.42,
        0.1 3.07/3.10, 1 fails: the prior holds the knees as much as the elbows.
    pose_prior_weight : float
        mu of a Tikhonov prior on the rigid pose toward the anchor's ``object2world``: the
        cost gains ``sum_i mu H_ii^0 e_i^2`` over the six rigid parameters, ``e`` the offset of
        the points' weighted centroid (translation) and the rotation vector of
        ``R R_anchor^T``. As for the joints, in the Jacobi-scaled system this adds ``mu`` to
        the diagonal of the rigid block: it holds directions the correspondences hardly
        constrain near the anchor and barely moves well-observed ones. Not in the paper;
        0 (default) is the paper's plain least squares. The tracker anchors its refinement
        rounds at the frame's prediction. Measured with mu = 0.01 against 0: occluders (teapot
        behind moving bars, all cues) 0.75 -> 0.67 mm mean vertex error, but the RBOT-style
        set (4 objects x 4 variants, 100 frames) at S = 1 / 2 / 3 / 4 fell from 98.2 / 97.0 /
        94.5 / 88.0 to 97.9 / 96.2 / 93.8 / 87.0 % (noisy variant at S = 4: 86.5 -> 82.3 %):
        where the prediction is off, the prior holds the refinement back.
    """

    max_num_iter: int = 30
    tol_translation: float = 1e-6
    tol_rotation: float = 1e-6
    tol_cost_decrease: float = 1e-9
    damping: float = 0.0
    adaptive_damping: bool = True
    initial_adaptive_damping: float = 1e-4
    max_condition_number: float = 1e12
    collinearity_tol: float = 1e-10
    error_metric: str = "distance"
    joint_prior_weight: float = 0.0
    pose_prior_weight: float = 0.0

    def __post_init__(self):
        if not isinstance(self.max_num_iter, (int, np.integer)) or self.max_num_iter < 1:
            raise ConfigError(
                f"expected an integer >= 1 for `max_num_iter`, got {self.max_num_iter!r}"
            )
        for name in (
            "tol_translation", "tol_rotation", "tol_cost_decrease", "damping",
            "joint_prior_weight", "pose_prior_weight",
        ):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ConfigError(f"expected a finite value >= 0 for `{name}`, got {value!r}")
        if not np.isfinite(self.initial_adaptive_damping) or self.initial_adaptive_damping <= 0:
            raise ConfigError(
                f"expected a finite value > 0 for `initial_adaptive_damping`, "
                f"got {self.initial_adaptive_damping!r}"
            )
        if not self.max_condition_number > 1:
            raise ConfigError(
                f"expected a value > 1 for `max_condition_number`, "
                f"got {self.max_condition_number!r}"
            )
        if not 0 < self.collinearity_tol < 1:
            raise ConfigError(
                f"expected a value in (0, 1) for `collinearity_tol`, got {self.collinearity_tol!r}"
            )
        if self.error_metric not in _ERROR_METRICS:
            raise ConfigError(
                f"expected one of {_ERROR_METRICS} for `error_metric`, got {self.error_metric!r}"
            )


@dataclass(frozen=True, kw_only=True)
class SolverResult:
    """Outcome of one solve.

    Attributes
    ----------
    pose : Pose
        The estimate (the initial pose, angles clipped into their limits, when the problem is
        degenerate in its rigid part).
    converged : bool
        A stopping tolerance was met before ``max_num_iter``.
    num_iter : int
        Gauss-Newton steps taken (rejected damped steps included).
    cost_history : (num_accepted + 1,) float
        Cost of Eq. (4) at the initial pose and after every accepted step.
    final_cost : float
        Cost of Eq. (4) at ``pose``.
    rms_residual : float
        sqrt(final_cost / total weight): weighted RMS point-to-line distance, metres (with
        ``error_metric="reprojection"``, approximately the RMS reprojection error, pixels);
        NaN when the total weight is zero.
    condition_number : float
        Condition number of the Jacobi-scaled normal equations of the free parameters at the
        last linearisation (``inf`` when none was formed).
    num_points : int
        Correspondences with positive weight.
    degenerate : bool
        The set does not determine every parameter (see ``degenerate_reason``). This includes
        partial cases that still yield a pose (a joint with no points behind it is held
        fixed; an ill-conditioned system gets minimum-norm steps): use :attr:`pose_estimated`
        to tell whether ``pose`` was estimated at all.
    degenerate_reason : str or None
    frozen_parameters : tuple of str
        Joints held fixed for the whole solve (no weight behind them, or no observable
        motion).
    joints_at_limit : tuple of str
        Joints at a lower or upper limit in ``pose``.
    """

    pose: Pose
    converged: bool
    num_iter: int
    cost_history: np.ndarray
    final_cost: float
    rms_residual: float
    condition_number: float
    num_points: int
    degenerate: bool = False
    degenerate_reason: str | None = None
    frozen_parameters: tuple = ()
    joints_at_limit: tuple = ()

    @property
    def pose_estimated(self) -> bool:
        """False when the set determines no pose (no weight, < 3 points, all on one line):
        then ``pose`` is the initial pose (angles clipped into their limits)."""
        return self.num_iter > 0


# -- stacking correspondences ---------------------------------------------------------------
def _tree_of(model_or_tree) -> KinematicTree:
    if isinstance(model_or_tree, KinematicTree):
        return model_or_tree
    tree = getattr(model_or_tree, "tree", None)
    if isinstance(tree, KinematicTree):
        return tree
    raise InputError(
        f"expected a Model or a KinematicTree for `model_or_tree`, "
        f"got {type(model_or_tree).__name__}"
    )


class _LineCache:
    """Back-projected lines of recently solved pixel arrays: a frame's flow and SIFT
    correspondences enter several solves (SIFT pose, prediction, every refinement round) with
    new weights but the same pixel arrays. Entries keep their arrays, so identity checks are
    safe; correspondence arrays are never modified in place."""

    def __init__(self, max_entries: int = 32):
        self.max_entries = max_entries
        self._entries: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def lines(self, camera, pixels: np.ndarray) -> np.ndarray:
        key = (id(camera), id(pixels))
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None and entry[0] is camera and entry[1] is pixels:
                self._entries.move_to_end(key)
                return entry[2]
        lines = camera.backproject_lines(pixels)
        with self._lock:
            self._entries[key] = (camera, pixels, lines)
            while len(self._entries) > self.max_entries:
                self._entries.popitem(last=False)
        return lines


_LINES = _LineCache()


def stack_correspondences(cameras, correspondences, num_segments: int | None = None) -> dict:
    """Back-project and concatenate correspondences of any number of cameras and cues.

    Parameters
    ----------
    cameras : sequence of Camera
        The rig; ``Correspondences.camera_index`` indexes it.
    correspondences : list of Correspondences (or one)
    num_segments : int, optional
        When given, segment ids must lie in ``[0, num_segments)``.

    Returns
    -------
    dict
        ``lines`` (N, 6) Plücker lines in the world frame (Eq. 3), ``points_model`` (N, 3),
        ``segment_ids`` (N,), ``weights`` (N,), ``camera_ids`` (N,), ``tangents`` (N, 3): the
        free direction of normal-only correspondences, zeros for the others
        (:func:`_normal_only_tangents`).
    """
    if isinstance(correspondences, Correspondences):
        correspondences = [correspondences]
    try:
        correspondences = list(correspondences)
    except TypeError:
        raise InputError(
            f"expected a list of Correspondences for `correspondences`, "
            f"got {type(correspondences).__name__}"
        ) from None
    num_cameras = len(cameras)
    lines, points, segments, weights, camera_ids, tangents = [], [], [], [], [], []
    for index, item in enumerate(correspondences):
        if not isinstance(item, Correspondences):
            raise InputError(
                f"expected Correspondences for `correspondences[{index}]`, "
                f"got {type(item).__name__}"
            )
        if not 0 <= item.camera_index < num_cameras:
            raise InputError(
                f"expected camera_index in [0, {num_cameras - 1}] for "
                f"`correspondences[{index}].camera_index`, "
                f"got {item.camera_index}"
            )
        if len(item) == 0:
            continue
        if num_segments is not None and (
            item.segment_ids.min() < 0 or item.segment_ids.max() >= num_segments
        ):
            raise InputError(
                f"expected segment ids in [0, {num_segments - 1}] for "
                f"`correspondences[{index}].segment_ids`, "
                f"got [{item.segment_ids.min()}, {item.segment_ids.max()}]"
            )
        item_lines = _LINES.lines(cameras[item.camera_index], item.pixels)
        if not np.all(np.isfinite(item_lines)):
            raise InputError(
                f"expected pixels that back-project to finite lines for "
                f"`correspondences[{index}].pixels`, "
                f"got NaN or inf lines"
            )
        lines.append(item_lines)
        tangents.append(_normal_only_tangents(cameras[item.camera_index], item, item_lines))
        points.append(item.points_model)
        segments.append(item.segment_ids)
        weights.append(item.weights)
        camera_ids.append(np.full(len(item), item.camera_index, dtype=np.int64))
    if not lines:
        return {
            "lines": np.zeros((0, 6)),
            "points_model": np.zeros((0, 3)),
            "segment_ids": np.zeros(0, np.int64),
            "weights": np.zeros(0),
            "camera_ids": np.zeros(0, np.int64),
            "tangents": np.zeros((0, 3)),
        }
    return {
        "lines": np.concatenate(lines),
        "points_model": np.concatenate(points),
        "segment_ids": np.concatenate(segments),
        "weights": np.concatenate(weights),
        "camera_ids": np.concatenate(camera_ids),
        "tangents": np.concatenate(tangents),
    }


def _normal_only_tangents(camera, item: Correspondences, item_lines: np.ndarray) -> np.ndarray:
    """(N, 3) world directions T that a correspondence's residual leaves free: zeros, except
    for correspondences with ``info["normals"]`` (N, 2) unit image directions (normal-only
    matches, e.g. :mod:`cuetrack.cues.contour_lines`). For those T is the world direction,
    perpendicular to the pixel's ray, in which the pixel moves along the image tangent
    (-n_y, n_x): the match then constrains only where along the normal the point projects."""
    normals = item.info.get("normals")
    if normals is None:
        return np.zeros((len(item), 3))
    normals = check_array(normals, (len(item), 2), "info['normals']")
    tangent_pixels = item.pixels + np.stack([-normals[:, 1], normals[:, 0]], axis=1)
    moved = camera.rays_world(tangent_pixels)
    direction = item_lines[:, :3]
    moved = moved - np.einsum("ni,ni->n", moved, direction)[:, None] * direction
    norm = np.linalg.norm(moved, axis=1, keepdims=True)
    if not np.all(norm > 0):
        raise InputError("expected non-zero `info['normals']` rows, got a zero one")
    return moved / norm


def parameter_names(tree: KinematicTree) -> list[str]:
    """Names of the state's 6 + n parameters: ``v_x .. omega_z`` then the joint names."""
    return ["v_x", "v_y", "v_z", "omega_x", "omega_y", "omega_z"] + tree.joint_names


# -- the linearised problem -----------------------------------------------------------------
def _cross(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Row-wise cross products of (N, 3) arrays (``b`` may be (3,)); faster than np.cross."""
    if out is None:
        out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def _exp_twists(xi: np.ndarray) -> np.ndarray:
    """Vectorised Eq. (1): (n, 6) twists -> (n, 4, 4) rigid motions (Rodrigues)."""
    v, omega = xi[:, :3], xi[:, 3:]
    theta = np.linalg.norm(omega, axis=1)
    small = theta < 1e-5
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(t)) / (t * t))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0, (t - np.sin(t)) / (t * t * t))
    k = _skew_rows(omega)
    kk = k @ k
    eye = np.eye(3)
    out = np.zeros((xi.shape[0], 4, 4))
    out[:, :3, :3] = eye + a[:, None, None] * k + b[:, None, None] * kk
    left_jacobian = eye + b[:, None, None] * k + c[:, None, None] * kk
    out[:, :3, 3] = np.einsum("nij,nj->ni", left_jacobian, v)
    out[:, 3, 3] = 1.0
    return out


class _Kinematics:
    """Forward kinematics of Eq. (2) for one pose, computed once and shared.

    Equal to ``tree.segment_transforms`` and ``tree.joint_world_twists`` (one batched
    exponential for all joints instead of one call per joint and method).
    """

    def __init__(self, tree: KinematicTree):
        self.tree = tree
        self.parents = [j.parent for j in tree.joints]
        self.segment_joints = [s.joint for s in tree.segments]

    def __call__(self, pose: Pose):
        tree = self.tree
        object2world = pose.object2world
        if not tree.num_joints:
            return object2world[None], np.zeros((0, 6))
        local = _exp_twists(tree.twists * pose.joint_angles[:, None])
        # World transforms of every joint: object2world G_j.
        world = np.empty_like(local)
        for j, parent in enumerate(self.parents):
            world[j] = (object2world if parent < 0 else world[parent]) @ local[j]
        segments = np.empty((tree.num_segments, 4, 4))
        for k, joint in enumerate(self.segment_joints):
            segments[k] = object2world if joint < 0 else world[joint]
        # World twists: Ad(object2world G_parent(j)) xi_j.
        base = np.empty_like(local)
        for j, parent in enumerate(self.parents):
            base[j] = object2world if parent < 0 else world[parent]
        rotation, position = base[:, :3, :3], base[:, :3, 3]
        v, omega = tree.twists[:, :3], tree.twists[:, 3:]
        omega_world = np.einsum("nij,nj->ni", rotation, omega)
        v_world = np.einsum("nij,nj->ni", rotation, v) + _cross(position, omega_world)
        return segments, np.concatenate([v_world, omega_world], axis=1)


def _fast_pose(object2world: np.ndarray, joint_angles: np.ndarray) -> Pose:
    """A Pose from values known to be valid (skips the orthonormality checks)."""
    pose = object.__new__(Pose)
    object.__setattr__(pose, "object2world", object2world)
    object.__setattr__(pose, "joint_angles", joint_angles)
    return pose


@njit(cache=True, nogil=True)
def _accumulate(
    points_model, directions, moments, tangents, weights, starts, stops, transforms, center
):
    """One pass over the points: per-segment blocks of the normal equations of Eq. (5).

    For every point: X' = R_s X + t_s (Eq. 2), x = X' - c, r = x x n - (m - c x n) (Eq. 3),
    d = n x r, q = (n, x x n). Per segment: blocks sum w (E^T E - q q^T) (6, 6) with
    E = [I, -[x]x], gradients sum w E^T d = sum w (d, x x d) (6,); and the cost sum w |r|^2.

    A point with a non-zero unit ``tangents`` row T (perpendicular to n) is held to the plane
    through its line spanned by n and T instead (a normal-only correspondence): the component
    T (T . d) of d leaves the residual, i.e. E^T (I - n n^T - T T^T) E and E^T (d - T (T . d)).
    """
    num_segments = starts.shape[0]
    blocks = np.zeros((num_segments, 6, 6))
    gradients = np.zeros((num_segments, 6))
    cost = 0.0
    q = np.empty(6)
    for s in range(num_segments):
        t = transforms[s]
        weight = 0.0
        s1 = np.zeros(3)
        s2 = np.zeros((3, 3))
        qq = np.zeros((6, 6))
        g = np.zeros(6)
        for i in range(starts[s], stops[s]):
            w = weights[i]
            p0, p1, p2 = points_model[i, 0], points_model[i, 1], points_model[i, 2]
            x0 = t[0, 0] * p0 + t[0, 1] * p1 + t[0, 2] * p2 + t[0, 3] - center[0]
            x1 = t[1, 0] * p0 + t[1, 1] * p1 + t[1, 2] * p2 + t[1, 3] - center[1]
            x2 = t[2, 0] * p0 + t[2, 1] * p1 + t[2, 2] * p2 + t[2, 3] - center[2]
            n0, n1, n2 = directions[i, 0], directions[i, 1], directions[i, 2]
            # Moment about the centre: m - c x n.
            m0 = moments[i, 0] - (center[1] * n2 - center[2] * n1)
            m1 = moments[i, 1] - (center[2] * n0 - center[0] * n2)
            m2 = moments[i, 2] - (center[0] * n1 - center[1] * n0)
            c0 = x1 * n2 - x2 * n1
            c1 = x2 * n0 - x0 * n2
            c2 = x0 * n1 - x1 * n0
            r0, r1, r2 = c0 - m0, c1 - m1, c2 - m2
            d0 = n1 * r2 - n2 * r1
            d1 = n2 * r0 - n0 * r2
            d2 = n0 * r1 - n1 * r0
            cost += w * (r0 * r0 + r1 * r1 + r2 * r2)
            a0, a1, a2 = tangents[i, 0], tangents[i, 1], tangents[i, 2]
            if a0 != 0.0 or a1 != 0.0 or a2 != 0.0:
                along = a0 * d0 + a1 * d1 + a2 * d2
                cost -= w * along * along
                d0 -= a0 * along
                d1 -= a1 * along
                d2 -= a2 * along
                q[0], q[1], q[2] = a0, a1, a2
                q[3] = x1 * a2 - x2 * a1
                q[4] = x2 * a0 - x0 * a2
                q[5] = x0 * a1 - x1 * a0
                for a in range(6):
                    wa = w * q[a]
                    for b in range(a, 6):
                        qq[a, b] += wa * q[b]
            weight += w
            s1[0] += w * x0
            s1[1] += w * x1
            s1[2] += w * x2
            s2[0, 0] += w * x0 * x0
            s2[0, 1] += w * x0 * x1
            s2[0, 2] += w * x0 * x2
            s2[1, 1] += w * x1 * x1
            s2[1, 2] += w * x1 * x2
            s2[2, 2] += w * x2 * x2
            q[0], q[1], q[2], q[3], q[4], q[5] = n0, n1, n2, c0, c1, c2
            for a in range(6):
                wa = w * q[a]
                for b in range(a, 6):
                    qq[a, b] += wa * q[b]
            g[0] += w * d0
            g[1] += w * d1
            g[2] += w * d2
            g[3] += w * (x1 * d2 - x2 * d1)
            g[4] += w * (x2 * d0 - x0 * d2)
            g[5] += w * (x0 * d1 - x1 * d0)
        s2[1, 0], s2[2, 0], s2[2, 1] = s2[0, 1], s2[0, 2], s2[1, 2]
        for a in range(6):
            for b in range(a):
                qq[a, b] = qq[b, a]
        trace = s2[0, 0] + s2[1, 1] + s2[2, 2]
        block = blocks[s]
        for a in range(6):
            for b in range(6):
                block[a, b] = -qq[a, b]
        for a in range(3):
            block[a, a] += weight
            block[3 + a, 3 + a] += trace
            for b in range(3):
                block[3 + a, 3 + b] -= s2[a, b]
        # Off-diagonal blocks -[S1]x (upper right) and [S1]x (lower left).
        block[0, 4] += s1[2]
        block[0, 5] -= s1[1]
        block[1, 3] -= s1[2]
        block[1, 5] += s1[0]
        block[2, 3] += s1[1]
        block[2, 4] -= s1[0]
        block[4, 0] += s1[2]
        block[5, 0] -= s1[1]
        block[3, 1] -= s1[2]
        block[5, 1] += s1[0]
        block[3, 2] += s1[1]
        block[4, 2] -= s1[0]
        gradients[s] = g
    return blocks, gradients, cost


@njit(cache=True, nogil=True)
def _cholesky_solve(system, rhs):
    """Cholesky factorisation of a small SPD ``system`` and the solution of system x = rhs.

    Returns ``(x, smallest pivot)``; a pivot <= 0 or NaN (not positive definite, as LAPACK's
    potrf decides) gives ``(zeros, -1)``."""
    n = system.shape[0]
    lower = np.zeros((n, n))
    smallest = np.inf
    for j in range(n):
        pivot = system[j, j]
        for k in range(j):
            pivot -= lower[j, k] * lower[j, k]
        if not pivot > 0.0:
            return np.zeros(n), -1.0
        smallest = min(smallest, pivot)
        diagonal = np.sqrt(pivot)
        lower[j, j] = diagonal
        for i in range(j + 1, n):
            value = system[i, j]
            for k in range(j):
                value -= lower[i, k] * lower[j, k]
            lower[i, j] = value / diagonal
    y = np.empty(n)
    for i in range(n):
        value = rhs[i]
        for k in range(i):
            value -= lower[i, k] * y[k]
        y[i] = value / lower[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        value = y[i]
        for k in range(i + 1, n):
            value -= lower[k, i] * x[k]
        x[i] = value / lower[i, i]
    return x, smallest


@njit(cache=True, nogil=True)
def _jacobi_scaled(h):
    """``(D H D, diag(D))`` with D = diag(H)^(-1/2): the system on the parameters' scales."""
    n = h.shape[0]
    scale = np.empty(n)
    for i in range(n):
        scale[i] = 1.0 / np.sqrt(max(h[i, i], 1e-300))
    scaled = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            scaled[i, j] = h[i, j] * scale[i] * scale[j]
    return scaled, scale


@njit(cache=True, nogil=True)
def _scaled_condition_number(h):
    """Condition number of the Jacobi-scaled ``h`` (inf unless positive definite)."""
    scaled, _ = _jacobi_scaled(h)
    eigenvalues = np.linalg.eigvalsh(scaled)
    return np.inf if eigenvalues[0] <= 0 else eigenvalues[-1] / eigenvalues[0]


@njit(cache=True, nogil=True)
def _solve_scaled_compiled(h, g, damping, max_condition_number):
    """:func:`_solve_scaled` in compiled code: ``(x, truncated)``."""
    n = h.shape[0]
    scaled, scale = _jacobi_scaled(h)
    rhs = -g * scale
    system = scaled.copy()
    if damping:
        for i in range(n):
            system[i, i] += damping
    x, smallest = _cholesky_solve(system, rhs)
    if smallest > 0.0 and smallest * max_condition_number > 1.0:
        return scale * x, False
    eigenvalues, eigenvectors = np.linalg.eigh(scaled)
    top = max(eigenvalues[-1], 1e-300)
    coefficients = eigenvectors.T @ rhs
    solution = np.zeros(n)
    truncated = False
    for i in range(n):
        if eigenvalues[i] > top / max_condition_number:
            solution[i] = coefficients[i] / (eigenvalues[i] + damping)
        else:
            truncated = True
    return scale * (eigenvectors @ solution), truncated


@njit(cache=True, nogil=True)
def _rigid_motion(delta, center):
    """exp of the twist ``delta`` (v, omega) about ``center`` as a 4 x 4 motion: rotate about
    the centre, then translate by J(omega) v."""
    v0, v1, v2 = delta[0], delta[1], delta[2]
    w0, w1, w2 = delta[3], delta[4], delta[5]
    theta = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    k = np.array([[0.0, -w2, w1], [w2, 0.0, -w0], [-w1, w0, 0.0]])
    kk = k @ k
    if theta < 1e-5:
        a, b, c = 1.0 - theta**2 / 6.0, 0.5 - theta**2 / 24.0, 1.0 / 6.0 - theta**2 / 120.0
    else:
        a = np.sin(theta) / theta
        b = (1.0 - np.cos(theta)) / theta**2
        c = (theta - np.sin(theta)) / theta**3
    v = np.array([v0, v1, v2])
    rotation = np.eye(3) + a * k + b * kk
    motion = np.eye(4)
    motion[:3, :3] = rotation
    motion[:3, 3] = center - rotation @ center + (v + b * (k @ v) + c * (kk @ v))
    return motion


@njit(cache=True, nogil=True)
def _rigid_normal_equations(
    points_model, directions, moments, tangents, weights, point_sum, total_weight, object2world
):
    """:meth:`_Problem.normal_equations` of a rigid problem: ``(H, g, cost, center)``."""
    transforms = np.empty((1, 4, 4))
    transforms[0] = object2world
    center = np.empty(3)
    for a in range(3):
        value = total_weight * object2world[a, 3]
        for b in range(3):
            value += object2world[a, b] * point_sum[b]
        center[a] = value / total_weight
    starts = np.zeros(1, np.int64)
    stops = np.full(1, points_model.shape[0], np.int64)
    blocks, gradients, cost = _accumulate(
        points_model, directions, moments, tangents, weights, starts, stops, transforms, center
    )
    h = 0.5 * (blocks[0] + blocks[0].T)
    return h, gradients[0].copy(), cost, center


@njit(cache=True, nogil=True)
def _rigid_gauss_newton(
    points_model, directions, moments, tangents, weights, object2world,
    max_num_iter, tol_translation, tol_rotation, tol_cost_decrease, base_damping,
    adaptive_damping, initial_adaptive_damping, max_condition_number,
):
    """The iteration of :meth:`GaussNewtonSolver._solve_problem` for a rigid model without
    priors, in one compiled call (the same steps, damping schedule and stopping rules).

    Returns ``(object2world, num_iter, converged, cost_history, condition number,
    truncated)``: the pose with its rotation projected back onto SO(3), and the condition
    number of the last accepted linearisation (:func:`_condition_number`)."""
    point_sum = np.zeros(3)
    total_weight = 0.0
    for i in range(points_model.shape[0]):
        w = weights[i]
        total_weight += w
        for a in range(3):
            point_sum[a] += w * points_model[i, a]
    pose = object2world.copy()
    h, g, cost, center = _rigid_normal_equations(
        points_model, directions, moments, tangents, weights, point_sum, total_weight, pose
    )
    history = np.empty(max_num_iter + 1)
    history[0] = cost
    count = 1
    damping = base_damping
    converged = False
    truncated_any = False
    num_iter = 0
    while num_iter < max_num_iter:
        num_iter += 1
        delta, truncated = _solve_scaled_compiled(h, g, damping, max_condition_number)
        truncated_any = truncated_any or truncated
        new_pose = _rigid_motion(delta, center) @ pose
        small = (
            np.sqrt(delta[0] ** 2 + delta[1] ** 2 + delta[2] ** 2) <= tol_translation
            and np.sqrt(delta[3] ** 2 + delta[4] ** 2 + delta[5] ** 2) <= tol_rotation
        )
        new_h, new_g, new_cost, new_center = _rigid_normal_equations(
            points_model, directions, moments, tangents, weights, point_sum, total_weight,
            new_pose,
        )
        if small:
            pose = new_pose
            history[count] = new_cost
            count += 1
            converged = True
            break
        if new_cost <= cost * (1.0 + 1e-12) or not adaptive_damping:
            decrease = (cost - new_cost) / cost if cost > 0 else 0.0
            pose, h, g, center, cost = new_pose, new_h, new_g, new_center, new_cost
            history[count] = cost
            count += 1
            if adaptive_damping:
                damping = damping / 10.0
                if damping < max(base_damping, initial_adaptive_damping):
                    damping = base_damping
            if 0 <= decrease <= tol_cost_decrease:
                converged = True
                break
        else:
            damping = max(damping * 10.0, initial_adaptive_damping)
            if damping > 1e12:
                converged = True
                break
    condition_number = _scaled_condition_number(h)  # all six parameters free
    # the rotation projected back onto SO(3), once per solve
    u, _, vt = np.linalg.svd(np.ascontiguousarray(pose[:3, :3]))
    pose[:3, :3] = u @ vt
    return pose, num_iter, converged, history[:count].copy(), condition_number, truncated_any


@njit(cache=True, nogil=True)
def _rigid_collinear(points_model, weights, tol):
    """:func:`_collinear` of a rigid problem's points (collinearity does not depend on the
    pose)."""
    total = 0.0
    centroid = np.zeros(3)
    for i in range(points_model.shape[0]):
        total += weights[i]
        for a in range(3):
            centroid[a] += weights[i] * points_model[i, a]
    centroid /= total
    scatter = np.zeros((3, 3))
    for i in range(points_model.shape[0]):
        for a in range(3):
            xa = points_model[i, a] - centroid[a]
            for b in range(3):
                scatter[a, b] += weights[i] * xa * (points_model[i, b] - centroid[b])
    eigenvalues = np.linalg.eigvalsh(scatter / total)
    return eigenvalues[1] <= tol * max(eigenvalues[2], 1e-300) or eigenvalues[2] <= 0


class _Problem:
    """Correspondences prepared once per solve: sorted by segment, zero weights dropped.

    Per Gauss-Newton step one compiled pass over the points forms a 6 x 6 block and a
    6-vector per segment (:func:`_accumulate`); the joint columns enter per segment only.
    """

    def __init__(self, tree: KinematicTree, lines, points_model, segment_ids, weights, tangents=None):
        self.tree = tree
        lines = check_array(lines, (None, 6), "lines")
        n = lines.shape[0]
        tangents = np.zeros((n, 3)) if tangents is None else check_array(tangents, (n, 3), "tangents")
        points_model = check_array(points_model, (n, 3), "points_model")
        segment_ids = check_array(segment_ids, (n,), "segment_ids", dtype=np.int64)
        weights = check_array(weights, (n,), "weights")
        if np.any(weights < 0):
            raise InputError("expected non-negative values for `weights`, got negative ones")
        if n and (segment_ids.min() < 0 or segment_ids.max() >= tree.num_segments):
            raise InputError(
                f"expected segment ids in [0, {tree.num_segments - 1}] for `segment_ids`, "
                f"got [{segment_ids.min()}, {segment_ids.max()}]"
            )
        keep = weights > 0
        if tree.num_segments == 1:
            self.index = np.flatnonzero(keep)  # one segment: nothing to sort
        else:
            self.index = np.flatnonzero(keep)[np.argsort(segment_ids[keep], kind="stable")]
        self.directions = np.ascontiguousarray(lines[self.index, :3])
        self.moments = np.ascontiguousarray(lines[self.index, 3:])
        self.tangents = np.ascontiguousarray(tangents[self.index])
        self.points_model = np.ascontiguousarray(points_model[self.index])
        self.weights = weights[self.index]
        segments = segment_ids[self.index]
        self.num_points = segments.size
        self.total_weight = float(self.weights.sum())
        self.reference_weight = self.total_weight
        # Contiguous runs of one segment each.
        if tree.num_segments == 1:
            self.segments = np.zeros(min(self.num_points, 1), np.int64)
            self.starts = np.zeros(min(self.num_points, 1), np.int64)
        else:
            self.segments, self.starts = np.unique(segments, return_index=True)
        self.stops = np.append(self.starts[1:], self.num_points)
        self.chain = tree.chain[self.segments]  # (S', n)
        self.segment_weights = (
            np.add.reduceat(self.weights, self.starts) if self.num_points else np.zeros(0)
        )
        # Weight behind every joint; joints with none cannot be estimated.
        self.joint_weights = (
            self.segment_weights @ self.chain if self.num_points else np.zeros(tree.num_joints)
        )
        self.kinematics = _Kinematics(tree)
        self.starts = self.starts.astype(np.int64)
        self.stops = self.stops.astype(np.int64)
        weighted = self.weights[:, None] * self.points_model
        self.segment_point_sums = (
            np.add.reduceat(weighted, self.starts, axis=0) if self.num_points else np.zeros((0, 3))
        )

    def posed_points(self, pose: Pose, transforms=None) -> np.ndarray:
        """(N', 3) world points X' (Eq. 2) in the sorted order."""
        if transforms is None:
            transforms = self.kinematics(pose)[0]
        out = np.empty_like(self.points_model)
        for segment, start, stop in zip(self.segments, self.starts, self.stops):
            t = transforms[segment]
            np.add(self.points_model[start:stop] @ t[:3, :3].T, t[:3, 3], out=out[start:stop])
        return out

    def cost(self, pose: Pose) -> float:
        """Eq. (4) at ``pose``."""
        residuals = _cross(self.posed_points(pose), self.directions) - self.moments
        squares = np.einsum("ni,ni->n", residuals, residuals)
        # normal-only rows: less the squared tangential component of d = n x r
        along = np.einsum("ni,ni->n", _cross(self.directions, residuals), self.tangents)
        return float(self.weights @ (squares - along * along))

    def normal_equations(self, pose: Pose, center=None):
        """Normal equations of Eq. (5) about ``center`` (default: the points' weighted centroid).

        Returns ``(H, g, cost, center)``: ``H`` (D, D) = sum w A^T (I - n n^T) A and ``g`` (D,)
        = sum w A^T (n x r), with the global twist expressed about ``center``, i.e. the
        increment moves a point by ``v + omega x (X' - center)``.
        """
        transforms, zeta = self.kinematics(pose)
        transforms = transforms[self.segments]
        if center is None:
            # Weighted centroid of the posed points from per-segment sums of the model points.
            center = (
                np.einsum("sij,sj->i", transforms[:, :3, :3], self.segment_point_sums)
                + self.segment_weights @ transforms[:, :3, 3]
            ) / self.total_weight
        center = np.ascontiguousarray(center, dtype=np.float64)
        blocks, gradients, cost = _accumulate(
            self.points_model,
            self.directions,
            self.moments,
            self.tangents,
            self.weights,
            self.starts,
            self.stops,
            np.ascontiguousarray(transforms),
            center,
        )
        num_segments = blocks.shape[0]
        if not self.tree.num_joints:
            h = blocks.sum(0)
            return 0.5 * (h + h.T), gradients.sum(0), cost, center
        # Columns of A per segment: A = E C_s, C_s = [I_6 | zeta_j for joints j behind s],
        # the world twists re-expressed about the centre:
        # v + omega x X = (v + omega x c) + omega x (X - c).
        zeta = zeta.copy()
        zeta[:, :3] += _cross(zeta[:, 3:], center)
        dim = 6 + self.tree.num_joints
        columns = np.zeros((num_segments, 6, dim))
        columns[:, :, :6] = np.eye(6)
        columns[:, :, 6:] = self.chain[:, None, :] * zeta.T[None]
        block_columns = blocks @ columns  # (S', 6, D)
        flat = columns.reshape(num_segments * 6, dim)
        h = flat.T @ block_columns.reshape(num_segments * 6, dim)
        g = flat.T @ gradients.reshape(-1)
        return 0.5 * (h + h.T), g, cost, center


def linearise(tree: KinematicTree, lines, points_model, segment_ids, weights, pose: Pose):
    """Residuals of Eq. (4) and their Jacobian under the linearisation of Eq. (5).

    Parameters
    ----------
    tree : KinematicTree
    lines : (N, 6) float
        Plücker lines (n, m) in the world frame.
    points_model : (N, 3) float
        Rest-pose model points.
    segment_ids : (N,) int
    weights : (N,) float
    pose : Pose

    Returns
    -------
    jacobian : (N, 3, 6 + n) float
        ``J_i = -[n_i]x dX'_i/dchi``; columns: a world-frame left twist increment (v, omega)
        about the world origin, ``pose.object2world <- exp(delta^) pose.object2world``, then
        the joint angles.
    residuals : (N, 3) float
        ``r_i = X'_i x n_i - m_i``.
    weights : (N,) float
    """
    lines = check_array(lines, (None, 6), "lines")
    num = lines.shape[0]
    points_model = check_array(points_model, (num, 3), "points_model")
    segment_ids = check_array(segment_ids, (num,), "segment_ids", dtype=np.int64)
    weights = check_array(weights, (num,), "weights")
    if num and (segment_ids.min() < 0 or segment_ids.max() >= tree.num_segments):
        raise InputError(
            f"expected segment ids in [0, {tree.num_segments - 1}] for `segment_ids`, "
            f"got [{segment_ids.min()}, {segment_ids.max()}]"
        )
    tree.check_angles(pose.joint_angles)
    points = tree.posed_points(pose, points_model, segment_ids)
    n, m = lines[:, :3], lines[:, 3:]
    residuals = np.cross(points, n) - m
    # dX'/dchi: [I, -[X']x] for the global twist, v_j + omega_j x X' for joints behind.
    derivative = np.zeros((num, 3, 6 + tree.num_joints))
    derivative[:, :, :3] = np.eye(3)
    derivative[:, :, 3:6] = -_skew_rows(points)
    if tree.num_joints:
        zeta = tree.joint_world_twists(pose)
        motion = zeta[None, :, :3] + np.cross(zeta[None, :, 3:], points[:, None, :])  # (N, n, 3)
        motion *= tree.chain[segment_ids][:, :, None]
        derivative[:, :, 6:] = motion.transpose(0, 2, 1)
    jacobian = -np.einsum("nij,njk->nik", _skew_rows(n), derivative)
    return jacobian, residuals, weights


def normal_equations(
    tree: KinematicTree, lines, points_model, segment_ids, weights, pose: Pose, center=None
):
    """The solver's normal equations of Eq. (5), as used in every Gauss-Newton step.

    Returns ``(H, g, cost)`` with ``H = J^T W J`` (D, D), ``g = J^T W r`` (D,) and the cost of
    Eq. (4), for the parameterisation of :func:`linearise` when ``center`` is the origin
    (the default here); the solver itself expresses the global twist about the points'
    weighted centroid for better conditioning (same step).
    """
    problem = _Problem(tree, lines, points_model, segment_ids, weights)
    tree.check_angles(pose.joint_angles)
    if problem.num_points == 0:
        dim = 6 + tree.num_joints
        return np.zeros((dim, dim)), np.zeros(dim), 0.0
    h, g, cost, _ = problem.normal_equations(pose, np.zeros(3) if center is None else center)
    return h, g, cost


def _skew_rows(w: np.ndarray) -> np.ndarray:
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


# -- the solver -----------------------------------------------------------------------------
@dataclass
class _Step:
    delta: np.ndarray  # (D,) full, zeros at frozen parameters
    free: np.ndarray  # (D,) bool, the parameters solved for
    truncated: bool


class GaussNewtonSolver:
    """Weighted Gauss-Newton over correspondences of any cameras and cues, Eqs. (4)-(5).

    Parameters
    ----------
    config : SolverConfig, optional

    Notes
    -----
    The paper solves the linear system of Eq. (5) with Householder QR. We solve the
    Jacobi-scaled normal equations by Cholesky, falling back to an eigendecomposition with a
    minimum-norm step when they are ill-conditioned; the global twist is expressed about the
    points' weighted centroid (the same step, better conditioned). Joint limits, damping,
    the cost-decrease safeguard and the degeneracy checks are additions the paper does not
    discuss. The default is plain Gauss-Newton (``damping=0``): measured on random rigid and
    24-joint problems from 1, 2 and 4 cameras, a fixed damping of 1e-3 roughly doubles the
    number of steps for monocular sets without converging more often; the adaptive
    safeguard costs nothing on well-behaved sets and converges more often with outliers.
    """

    def __init__(self, config: SolverConfig | None = None):
        if config is None:
            config = SolverConfig()
        if not isinstance(config, SolverConfig):
            raise ConfigError(f"expected a SolverConfig for `config`, got {type(config).__name__}")
        self.config = config

    def solve(
        self, model_or_tree, cameras, correspondences, initial_pose: Pose, prior_pose=None
    ) -> SolverResult:
        """Estimate the pose from correspondences.

        Parameters
        ----------
        model_or_tree : Model or KinematicTree
        cameras : sequence of Camera
        correspondences : list of Correspondences
            Any number of cameras and cues; all enter the same sum of Eq. (4).
        initial_pose : Pose
            Start of the iteration (the previous frame's or the predicted pose).
        prior_pose : Pose, optional
            Anchor of the joint-angle and rigid-pose priors (``SolverConfig.joint_prior_weight``,
            ``pose_prior_weight``), e.g. the pose predicted from the motion cues; default
            ``initial_pose``.

        Returns
        -------
        SolverResult
        """
        tree = _tree_of(model_or_tree)
        _check_pose(initial_pose)
        stacked = stack_correspondences(cameras, correspondences, tree.num_segments)
        return self.solve_stacked(tree, cameras, stacked, initial_pose, prior_pose)

    def solve_stacked(
        self, model_or_tree, cameras, stacked: dict, initial_pose: Pose, prior_pose=None
    ) -> SolverResult:
        """:meth:`solve` of correspondences already stacked by :func:`stack_correspondences`.

        Solving one set again with some rows' ``weights`` set to 0 gives the result of
        solving it without those rows, and skips their back-projection
        (:func:`cuetrack.cues.contour_lines.solve_without_outlier_lines`).
        """
        tree = _tree_of(model_or_tree)
        _check_pose(initial_pose)
        angles = tree.clip_to_limits(initial_pose.joint_angles)
        pose = Pose(initial_pose.object2world, angles)
        weights = stacked["weights"]
        total_weight = float(weights.sum())
        if self.config.error_metric == "reprojection" and weights.size:
            weights = weights * _reprojection_scale(tree, cameras, stacked, pose)
        problem = _Problem(
            tree, stacked["lines"], stacked["points_model"], stacked["segment_ids"], weights,
            stacked["tangents"],
        )
        # RMS normaliser: the weights before any rescaling (so "reprojection" reports pixels).
        problem.reference_weight = total_weight
        anchor = None
        if prior_pose is not None and not isinstance(prior_pose, Pose):
            raise InputError(
                f"expected a Pose or None for `prior_pose`, got {type(prior_pose).__name__}"
            )
        if self.config.joint_prior_weight > 0 and tree.num_joints:
            anchor = angles if prior_pose is None else tree.clip_to_limits(prior_pose.joint_angles)
        rigid_anchor = None
        if self.config.pose_prior_weight > 0:
            rigid_anchor = (pose if prior_pose is None else prior_pose).object2world
        return self._solve_problem(problem, pose, anchor, rigid_anchor)

    # -- internals -----------------------------------------------------------------------
    def _degenerate_result(self, problem: _Problem, pose: Pose, reason: str) -> SolverResult:
        cost = problem.cost(pose) if problem.num_points else 0.0
        rms = (
            float(np.sqrt(cost / problem.reference_weight))
            if problem.total_weight > 0
            else float("nan")
        )
        return SolverResult(
            pose=pose,
            converged=False,
            num_iter=0,
            cost_history=np.array([cost]),
            final_cost=cost,
            rms_residual=rms,
            condition_number=float("inf"),
            num_points=problem.num_points,
            degenerate=True,
            degenerate_reason=reason,
            frozen_parameters=tuple(problem.tree.joint_names),
            joints_at_limit=_joints_at_limit(problem.tree, pose),
        )

    def _solve_problem(
        self, problem: _Problem, pose: Pose, anchor=None, rigid_anchor=None, compiled=True
    ) -> SolverResult:
        """The iteration; ``compiled`` False keeps a rigid problem without priors in Python
        (the reference the compiled loop is tested against)."""
        config = self.config
        tree = problem.tree
        if problem.num_points == 0:
            return self._degenerate_result(
                problem, pose, "zero total weight (no correspondences with weight > 0)"
            )
        if problem.num_points < 3:
            return self._degenerate_result(
                problem,
                pose,
                f"too few points: {problem.num_points} with weight > 0, need >= 3 non-collinear",
            )
        rigid = compiled and not tree.num_joints and anchor is None and rigid_anchor is None
        if rigid:
            collinear = _rigid_collinear(
                problem.points_model, problem.weights, float(config.collinearity_tol)
            )
        else:
            collinear = _collinear(
                problem.posed_points(pose), problem.weights, config.collinearity_tol
            )
        if collinear:
            return self._degenerate_result(
                problem, pose, "all points lie on one 3D line (rotation about it is free)"
            )

        reasons = []
        frozen = problem.joint_weights <= 0
        if np.any(frozen):
            names = [tree.joint_names[j] for j in np.flatnonzero(frozen)]
            reasons.append(
                f"no correspondences (or zero weight) behind joint(s) {', '.join(names)}: "
                "held fixed"
            )

        if rigid:
            return self._solve_rigid(problem, pose)
        h, g, cost, center = problem.normal_equations(pose)
        # Joints whose motion no point observes (e.g. all points on the joint axis).
        if tree.num_joints:
            scale = max(np.trace(h[:6, :6]), 1e-300)
            unobserved = (np.diag(h)[6:] <= 1e-24 * scale) & ~frozen
            if np.any(unobserved):
                names = [tree.joint_names[j] for j in np.flatnonzero(unobserved)]
                reasons.append(f"no observable motion for joint(s) {', '.join(names)}: held fixed")
                frozen |= unobserved
        frozen_names = tuple(tree.joint_names[j] for j in np.flatnonzero(frozen))

        # Tikhonov priors (SolverConfig.joint_prior_weight, pose_prior_weight): fixed
        # strengths from the first linearisation, so that the augmented cost is one function
        # of the pose.
        prior = _Prior.build(config, h, frozen, pose, center, anchor, rigid_anchor)
        if prior is not None:
            h, g, cost = prior.augment(h, g, cost, pose)

        def total_cost(pose):
            value = problem.cost(pose)
            return value if prior is None else value + prior.cost(pose)

        cost_history = [cost]
        damping = config.damping
        converged = False
        num_iter = 0
        ill_conditioned = False
        while num_iter < config.max_num_iter:
            num_iter += 1
            step = self._step(h, g, pose, frozen, damping, tree)
            ill_conditioned |= step.truncated
            delta = step.delta
            new_pose = _apply_step(pose, delta, center, tree)
            # Actual angle change (clipping may shorten the step).
            delta_angles = new_pose.joint_angles - pose.joint_angles
            small = (
                np.linalg.norm(delta[:3]) <= config.tol_translation
                and np.linalg.norm(delta[3:6]) <= config.tol_rotation
                and (delta_angles.size == 0 or np.abs(delta_angles).max() <= config.tol_rotation)
            )
            if small:
                pose = new_pose
                cost = total_cost(pose)
                cost_history.append(cost)
                converged = True
                break
            new_h, new_g, new_cost, new_center = problem.normal_equations(new_pose)
            if prior is not None:
                new_h, new_g, new_cost = prior.augment(new_h, new_g, new_cost, new_pose)
            if new_cost <= cost * (1.0 + 1e-12) or not config.adaptive_damping:
                decrease = (cost - new_cost) / cost if cost > 0 else 0.0
                pose, h, g, center = new_pose, new_h, new_g, new_center
                cost = new_cost
                cost_history.append(cost)
                if config.adaptive_damping:
                    damping = damping / 10.0
                    if damping < max(config.damping, config.initial_adaptive_damping):
                        damping = config.damping
                if 0 <= decrease <= config.tol_cost_decrease:
                    converged = True
                    break
            else:
                damping = max(damping * 10.0, config.initial_adaptive_damping)
                if damping > 1e12:
                    # No step lowers the cost: a minimum to numerical precision.
                    converged = True
                    break
        return self._result(
            problem, pose, converged, num_iter, cost_history, h, ill_conditioned, frozen, reasons,
            frozen_names, prior,
        )

    def _solve_rigid(self, problem: _Problem, pose: Pose) -> SolverResult:
        """The iteration of :meth:`_solve_problem` for a rigid model without priors, as one
        compiled call (:func:`_rigid_gauss_newton`, the same steps and stopping rules): a
        tracking round's solve then costs tens of microseconds instead of about a
        millisecond of per-step overhead."""
        config = self.config
        object2world, num_iter, converged, cost_history, condition_number, truncated = (
            _rigid_gauss_newton(
                problem.points_model, problem.directions, problem.moments, problem.tangents,
                problem.weights, np.ascontiguousarray(pose.object2world, dtype=np.float64),
                int(config.max_num_iter), float(config.tol_translation),
                float(config.tol_rotation), float(config.tol_cost_decrease),
                float(config.damping), bool(config.adaptive_damping),
                float(config.initial_adaptive_damping), float(config.max_condition_number),
            )
        )
        reason = None
        if truncated or condition_number > config.max_condition_number:
            reason = _ill_conditioned_reason(condition_number, config.max_condition_number)
        cost = float(cost_history[-1])
        return SolverResult(
            pose=_fast_pose(object2world, pose.joint_angles),
            converged=bool(converged),
            num_iter=int(num_iter),
            cost_history=cost_history,
            final_cost=cost,
            rms_residual=float(np.sqrt(max(cost, 0.0) / problem.reference_weight)),
            condition_number=float(condition_number),
            num_points=problem.num_points,
            degenerate=reason is not None,
            degenerate_reason=reason,
            frozen_parameters=(),
            joints_at_limit=(),
        )

    def _result(
        self, problem, pose, converged, num_iter, cost_history, h, ill_conditioned, frozen,
        reasons, frozen_names, prior=None,
    ) -> SolverResult:
        """The :class:`SolverResult` of a finished iteration: condition number, RMS of the
        data term, rotation projected back onto SO(3)."""
        config = self.config
        tree = problem.tree
        condition_number = _condition_number(h, np.concatenate([np.ones(6, bool), ~frozen]))
        if ill_conditioned or condition_number > config.max_condition_number:
            reasons.append(_ill_conditioned_reason(condition_number, config.max_condition_number))
        cost = float(cost_history[-1])
        if prior is not None:
            # Report the data term of Eq. (4) alone.
            cost = problem.cost(pose)
        rms = float(np.sqrt(max(cost, 0.0) / problem.reference_weight))
        # Project the rotation back onto SO(3) once per solve (no drift over long sequences).
        u, _, vt = np.linalg.svd(pose.object2world[:3, :3])
        object2world = pose.object2world.copy()
        object2world[:3, :3] = u @ vt
        pose = _fast_pose(object2world, pose.joint_angles)
        return SolverResult(
            pose=pose,
            converged=converged,
            num_iter=num_iter,
            cost_history=np.asarray(cost_history),
            final_cost=float(cost),
            rms_residual=rms,
            condition_number=condition_number,
            num_points=problem.num_points,
            degenerate=bool(reasons),
            degenerate_reason="; ".join(reasons) if reasons else None,
            frozen_parameters=frozen_names,
            joints_at_limit=_joints_at_limit(tree, pose),
        )

    def _step(self, h, g, pose: Pose, frozen, damping: float, tree: KinematicTree) -> _Step:
        """Solve (H + damping diag H) delta = -g on the free parameters, honouring joint limits.

        Active set: a joint at a limit whose step points outward is frozen and the system is
        solved again without it.
        """
        num_joints = frozen.size
        free = np.concatenate([np.ones(6, bool), ~frozen])
        angles = pose.joint_angles
        at_lower = angles <= tree.lower + 1e-12
        at_upper = angles >= tree.upper - 1e-12
        if not num_joints:
            delta, truncated = _solve_scaled(h, g, damping, self.config.max_condition_number)
            return _Step(delta, free, truncated)
        for _ in range(num_joints + 1):
            index = np.flatnonzero(free)
            delta = np.zeros(h.shape[0])
            delta[index], truncated = _solve_scaled(
                h[np.ix_(index, index)], g[index], damping, self.config.max_condition_number
            )
            joint_delta = delta[6:]
            outward = free[6:] & ((at_lower & (joint_delta < 0)) | (at_upper & (joint_delta > 0)))
            if not np.any(outward):
                break
            free[6:] &= ~outward
        return _Step(delta, free, truncated)


class _Prior:
    """Tikhonov terms of :class:`SolverConfig` ``joint_prior_weight`` / ``pose_prior_weight``.

    Offsets are in the step's parameters: the centroid's translation, the rotation vector,
    the joint angles. Their Jacobian is the identity except for the rotation's, the inverse
    left Jacobian of SO(3)."""

    def __init__(self, strength, anchor, rigid_anchor, centroid_in_object):
        self.strength = strength  # (D,) zero where no prior acts
        self.anchor = anchor  # joint angles or None
        self.rigid_anchor = rigid_anchor  # 4x4 or None
        self.centroid = centroid_in_object  # homogeneous (4,)

    @classmethod
    def build(cls, config, h, frozen, pose, center, anchor, rigid_anchor):
        if anchor is None and rigid_anchor is None:
            return None
        strength = np.zeros(h.shape[0])
        if anchor is not None:
            strength[6:] = config.joint_prior_weight * np.where(frozen, 0.0, np.diag(h)[6:])
        centroid = None
        if rigid_anchor is not None:
            strength[:6] = config.pose_prior_weight * np.diag(h)[:6]
            centroid = np.linalg.solve(pose.object2world, np.append(center, 1.0))
        return cls(strength, anchor, rigid_anchor, centroid)

    def offset(self, pose: Pose):
        """Offsets from the anchor and the Jacobian of the rotation's (the rest: identity)."""
        out = np.zeros(self.strength.size)
        rotation_jacobian = None
        if self.rigid_anchor is not None:
            out[:3] = (pose.object2world @ self.centroid - self.rigid_anchor @ self.centroid)[:3]
            out[3:6] = log_rotation(pose.object2world[:3, :3] @ self.rigid_anchor[:3, :3].T)
            # d log(exp(omega) R R_anchor^T) / d omega = J_l(log)^-1
            rotation_jacobian = np.linalg.inv(left_jacobian(out[3:6]))
        if self.anchor is not None:
            out[6:] = pose.joint_angles - self.anchor
        return out, rotation_jacobian

    def cost(self, pose: Pose) -> float:
        return float(self.strength @ self.offset(pose)[0] ** 2)

    def augment(self, h, g, cost, pose: Pose):
        offset, rotation_jacobian = self.offset(pose)
        h = h + np.diag(self.strength)
        g = g + self.strength * offset
        if rotation_jacobian is not None:
            weighted = self.strength[3:6, None] * rotation_jacobian
            h[3:6, 3:6] += rotation_jacobian.T @ weighted - np.diag(self.strength[3:6])
            g[3:6] += rotation_jacobian.T @ (self.strength[3:6] * offset[3:6]) - (
                self.strength[3:6] * offset[3:6]
            )
        return h, g, cost + float(self.strength @ offset**2)


def _solve_scaled(h: np.ndarray, g: np.ndarray, damping: float, max_condition_number: float):
    """Solve (H + damping diag H) x = -g via the Jacobi-scaled system.

    Cholesky when the scaled system is safely positive definite (every pivot above
    1 / max_condition_number, a lower bound on the smallest eigenvalue's scale); otherwise an
    eigendecomposition with the directions below the bound left out (minimum-norm step).
    Returns ``(x, truncated)`` (:func:`_solve_scaled_compiled`).
    """
    return _solve_scaled_compiled(
        np.ascontiguousarray(h, dtype=np.float64), np.ascontiguousarray(g, dtype=np.float64),
        float(damping), float(max_condition_number),
    )


def _condition_number(h: np.ndarray, free: np.ndarray) -> float:
    """Condition number of the Jacobi-scaled normal equations of the free parameters."""
    index = np.flatnonzero(free)
    return float(_scaled_condition_number(np.ascontiguousarray(h[np.ix_(index, index)])))


def _apply_step(pose: Pose, delta: np.ndarray, center: np.ndarray, tree: KinematicTree) -> Pose:
    """object2world <- exp(xi^) object2world, xi the world twist of ``delta`` about ``center``."""
    motion = _rigid_motion(
        np.ascontiguousarray(delta[:6], dtype=np.float64),
        np.ascontiguousarray(center, dtype=np.float64),
    )
    object2world = motion @ pose.object2world
    angles = pose.joint_angles
    if angles.size:
        angles = np.minimum(np.maximum(angles + delta[6:], tree.lower), tree.upper)
    return _fast_pose(object2world, angles)


def _ill_conditioned_reason(condition_number: float, limit: float) -> str:
    return (
        f"ill-conditioned normal equations (condition number {condition_number:.3g}, "
        f"limit {limit:.3g}): minimum-norm steps"
    )


def _joints_at_limit(tree: KinematicTree, pose: Pose) -> tuple:
    angles = pose.joint_angles
    at = (angles <= tree.lower + 1e-12) | (angles >= tree.upper - 1e-12)
    return tuple(tree.joint_names[j] for j in np.flatnonzero(at))


def _collinear(points: np.ndarray, weights: np.ndarray, tol: float) -> bool:
    """True when the weighted points lie on one line (or coincide)."""
    total = weights.sum()
    centroid = weights @ points / total
    x = points - centroid
    scatter = (weights[:, None] * x).T @ x / total
    eigenvalues = np.linalg.eigvalsh(scatter)
    return bool(eigenvalues[1] <= tol * max(eigenvalues[2], 1e-300) or eigenvalues[2] <= 0)


def _reprojection_scale(tree: KinematicTree, cameras, stacked: dict, pose: Pose) -> np.ndarray:
    """(N,) (f / z)^2 at ``pose``: rescales Eq. (4) towards the reprojection error in pixels."""
    points = tree.posed_points(pose, stacked["points_model"], stacked["segment_ids"])
    scale = np.empty(points.shape[0])
    for index in np.unique(stacked["camera_ids"]):
        rows = stacked["camera_ids"] == index
        camera = cameras[index]
        depth = camera.world_to_camera(points[rows])[:, 2]
        focal = np.sqrt(camera.K[0, 0] * camera.K[1, 1])
        scale[rows] = (focal / np.maximum(depth, 1e-9)) ** 2
    return scale


def _check_pose(initial_pose) -> None:
    if not isinstance(initial_pose, Pose):
        raise InputError(f"expected a Pose for `initial_pose`, got {type(initial_pose).__name__}")


def solve_pose(
    model_or_tree, cameras, correspondences, initial_pose: Pose, config: SolverConfig | None = None
):
    """Functional form of :meth:`GaussNewtonSolver.solve`; returns a :class:`SolverResult`."""
    return GaussNewtonSolver(config).solve(model_or_tree, cameras, correspondences, initial_pose)
