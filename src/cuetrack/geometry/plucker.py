"""Plücker lines and the point-to-line distance, paper Section II, Eq. (3).

A line is stored as (n, m) in an (N, 6) array: unit direction n and moment m = p x n for
any point p on the line. The distance of a point X to the line is |X x n - m|.
"""

from __future__ import annotations

import numpy as np

from cuetrack.errors import check_array


def lines_from_rays(origins, directions) -> np.ndarray:
    """Plücker lines (N, 6) through ``origins`` (N, 3) or (3,) along ``directions`` (N, 3)."""
    directions = check_array(directions, (None, 3), "directions")
    origins = np.broadcast_to(np.asarray(origins, dtype=np.float64), directions.shape)
    n = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    lines = np.empty((n.shape[0], 6))
    lines[:, :3] = n
    # origins x n, component-wise as np.cross computes it (same values, without its overhead)
    o0, o1, o2 = origins[:, 0], origins[:, 1], origins[:, 2]
    n0, n1, n2 = n[:, 0], n[:, 1], n[:, 2]
    np.subtract(o1 * n2, o2 * n1, out=lines[:, 3])
    np.subtract(o2 * n0, o0 * n2, out=lines[:, 4])
    np.subtract(o0 * n1, o1 * n0, out=lines[:, 5])
    return lines


def point_line_residuals(points_world, lines) -> np.ndarray:
    """Residual vectors between 3D points and Plücker lines, Eq. (3): X x n - m.

    Parameters
    ----------
    points_world : (N, 3) float
        Points in the world frame, metres.
    lines : (N, 6) float
        Plücker lines (n, m), unit direction n.

    Returns
    -------
    (N, 3) float
        Vectors whose norm is the point-to-line distance, perpendicular to n.
    """
    points_world = np.asarray(points_world, dtype=np.float64)
    lines = np.asarray(lines, dtype=np.float64)
    return np.cross(points_world, lines[:, :3]) - lines[:, 3:]


def point_line_distances(points_world, lines) -> np.ndarray:
    """Distances (N,) of points to lines, Eq. (3)."""
    return np.linalg.norm(point_line_residuals(points_world, lines), axis=1)
