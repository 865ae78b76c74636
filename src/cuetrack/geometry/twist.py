"""Twists and rigid motions, paper Section II, Eq. (1).

Convention (used throughout the package): a twist is ``xi = (v, omega)`` in R^6,
translation part first, as the paper writes it. ``hat(xi)`` is the 4x4 matrix in se(3);
``exp_twist(xi)`` the rigid motion exp(xi^) in SE(3) (Rodrigues). A zero-pitch joint twist
about the unit axis ``omega`` through the point ``q`` is ``(-omega x q, omega)``.
Transforms are 4x4 arrays named ``a2b`` (``object2world``): they map points in frame a to
frame b.
"""

from __future__ import annotations

import numpy as np

from cuetrack.errors import check_array

_SMALL = 1e-8


def skew(w) -> np.ndarray:
    """The 3x3 cross-product matrix [w]x, so that ``skew(w) @ x == cross(w, x)``."""
    w = np.asarray(w, dtype=np.float64)
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def skew_batch(w: np.ndarray) -> np.ndarray:
    """(N, 3) -> (N, 3, 3) cross-product matrices."""
    w = np.asarray(w, dtype=np.float64)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1] = -w[..., 2]
    out[..., 0, 2] = w[..., 1]
    out[..., 1, 0] = w[..., 2]
    out[..., 1, 2] = -w[..., 0]
    out[..., 2, 0] = -w[..., 1]
    out[..., 2, 1] = w[..., 0]
    return out


def hat(xi) -> np.ndarray:
    """Eq. (1): the 4x4 se(3) matrix of the twist ``xi = (v, omega)``."""
    xi = check_array(xi, (6,), "xi")
    out = np.zeros((4, 4))
    out[:3, :3] = skew(xi[3:])
    out[:3, 3] = xi[:3]
    return out


def vee(xi_hat) -> np.ndarray:
    """Inverse of :func:`hat`: (4, 4) se(3) matrix -> twist (6,)."""
    m = check_array(xi_hat, (4, 4), "xi_hat")
    return np.array([m[0, 3], m[1, 3], m[2, 3], m[2, 1], m[0, 2], m[1, 0]])


def exp_rotation(omega) -> np.ndarray:
    """Rodrigues' formula: rotation vector (3,) -> rotation matrix (3, 3)."""
    omega = np.asarray(omega, dtype=np.float64)
    theta = float(np.linalg.norm(omega))
    k = skew(omega)
    if theta < _SMALL:
        # Taylor: sin(t)/t ~ 1 - t^2/6, (1 - cos t)/t^2 ~ 1/2 - t^2/24
        a = 1.0 - theta**2 / 6.0
        b = 0.5 - theta**2 / 24.0
    else:
        a = np.sin(theta) / theta
        b = (1.0 - np.cos(theta)) / theta**2
    return np.eye(3) + a * k + b * (k @ k)


def log_rotation(rotation) -> np.ndarray:
    """Rotation matrix (3, 3) -> rotation vector (3,), stable near 0 and near pi."""
    r = check_array(rotation, (3, 3), "rotation")
    cos_theta = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    theta = float(np.arccos(cos_theta))
    axis_sin = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2.0
    if theta < 1e-6:
        return axis_sin * (1.0 + theta**2 / 6.0)
    if np.pi - theta < 1e-3:
        # Near pi: the symmetric part (R + R^T)/2 = cos(t) I + (1 - cos(t)) n n^T; take the
        # best-conditioned column of n n^T (the antisymmetric part, O(sin t), is left out).
        b = ((r + r.T) / 2.0 - cos_theta * np.eye(3)) / (1.0 - cos_theta)
        i = int(np.argmax(np.diag(b)))
        n = b[:, i] / np.sqrt(max(b[i, i], 1e-300))
        n /= np.linalg.norm(n)
        # Fix the sign with the antisymmetric part (zero exactly at pi).
        if np.dot(n, axis_sin) < 0:
            n = -n
        # Refine the angle from sin and cos together.
        theta = float(np.arctan2(np.linalg.norm(axis_sin), cos_theta))
        return n * theta
    return axis_sin * (theta / np.sin(theta))


def left_jacobian(omega: np.ndarray) -> np.ndarray:
    """Left Jacobian of SO(3) at the rotation vector ``omega``:
    ``exp(omega + d) ~ exp(left_jacobian(omega) d) exp(omega)``."""
    theta = float(np.linalg.norm(omega))
    k = skew(omega)
    if theta < 1e-5:
        b = 0.5 - theta**2 / 24.0
        c = 1.0 / 6.0 - theta**2 / 120.0
    else:
        b = (1.0 - np.cos(theta)) / theta**2
        c = (theta - np.sin(theta)) / theta**3
    return np.eye(3) + b * k + c * (k @ k)


def exp_twist(xi) -> np.ndarray:
    """Eq. (1): twist (6,) -> rigid motion exp(xi^) as a 4x4 matrix."""
    xi = check_array(xi, (6,), "xi")
    out = np.eye(4)
    out[:3, :3] = exp_rotation(xi[3:])
    out[:3, 3] = left_jacobian(xi[3:]) @ xi[:3]
    return out


def log_transform(transform) -> np.ndarray:
    """Inverse of :func:`exp_twist`: 4x4 rigid motion -> twist (6,) with |omega| <= pi."""
    t = check_array(transform, (4, 4), "transform")
    omega = log_rotation(t[:3, :3])
    v = np.linalg.solve(left_jacobian(omega), t[:3, 3])
    return np.concatenate([v, omega])


def adjoint(transform) -> np.ndarray:
    """6x6 adjoint of a rigid motion g, so that (g xi^ g^-1)^vee = adjoint(g) @ xi."""
    t = check_array(transform, (4, 4), "transform")
    r, p = t[:3, :3], t[:3, 3]
    out = np.zeros((6, 6))
    out[:3, :3] = r
    out[:3, 3:] = skew(p) @ r
    out[3:, 3:] = r
    return out


def joint_twist(axis, point) -> np.ndarray:
    """Zero-pitch twist of a revolute joint: unit ``axis`` omega through ``point`` q.

    Returns ``(-omega x q, omega)`` (6,). The axis is normalised.
    """
    axis = check_array(axis, (3,), "axis")
    point = check_array(point, (3,), "point")
    norm = np.linalg.norm(axis)
    if norm < 1e-12:
        from cuetrack.errors import ModelError

        raise ModelError("expected a non-zero joint axis, got (0, 0, 0)")
    omega = axis / norm
    return np.concatenate([-np.cross(omega, point), omega])


def exp_joint(xi, angle: float) -> np.ndarray:
    """exp(angle * xi^) for a joint twist: the joint's rigid motion."""
    return exp_twist(np.asarray(xi, dtype=np.float64) * float(angle))


def invert_transform(transform) -> np.ndarray:
    """Inverse of a 4x4 rigid motion."""
    t = np.asarray(transform, dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def transform_points(transform, points) -> np.ndarray:
    """Apply a 4x4 rigid motion to (N, 3) points."""
    t = np.asarray(transform, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ t[:3, :3].T + t[:3, 3]


def rotation_angle_between(r_a, r_b) -> float:
    """Angle (radians) of the relative rotation r_a^T r_b."""
    c = (np.trace(np.asarray(r_a).T @ np.asarray(r_b)) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))
