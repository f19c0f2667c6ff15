"""The NED world frame and the cluster frame of the virtual navigator (paper eq. 1-6).

World frame: north-east-down (NED), origin at the launch point. Cluster frame o_xyz: origin at
the virtual navigator, x along the navigator's velocity v_o, z in the vertical plane through x
pointing down, y completing a right-handed frame.

Column-vector convention: a world vector ``w`` has cluster coordinates ``M @ w`` with
``M = M2(beta) @ M3(zeta)`` (eq. 2-4), the flight-path angle ``beta = asin(-v_D / |v|)`` and the
heading ``zeta = atan2(v_E, v_N)``, so that ``M @ v_o = |v_o| e_x``. On row arrays of shape
(..., 3) this is ``w @ M.T``; eq. (5) writes the same product with row vectors. M is orthonormal,
so the inverse is ``M.T``.
"""

from __future__ import annotations

import numpy as np


def m2(beta: float) -> np.ndarray:
    """Rotation M2(beta) about the y axis (eq. 3)."""
    c, s = np.cos(beta), np.sin(beta)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def m3(zeta: float) -> np.ndarray:
    """Rotation M3(zeta) about the z axis (eq. 4)."""
    c, s = np.cos(zeta), np.sin(zeta)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def velocity_angles(velocity_ned: np.ndarray) -> tuple[float, float]:
    """
    Flight-path angle and heading of a world (NED) velocity.

    :param velocity_ned: velocity (v_N, v_E, v_D), non-zero
    :return: (beta, zeta) with beta = asin(-v_D / |v|) in [-pi/2, pi/2] and zeta = atan2(v_E, v_N)
    """
    v = np.asarray(velocity_ned, dtype=np.float64)
    speed = float(np.linalg.norm(v))
    if v.shape != (3,) or not np.isfinite(speed) or speed == 0.0:
        raise ValueError(f"velocity_ned must be a finite non-zero 3-vector, got {velocity_ned!r}")
    beta = float(np.arcsin(np.clip(-v[2] / speed, -1.0, 1.0)))
    zeta = float(np.arctan2(v[1], v[0]))
    return beta, zeta


def world_to_cluster_matrix(velocity_ned: np.ndarray) -> np.ndarray:
    """The conversion matrix M = M2(beta) M3(zeta) of the given navigator velocity (eq. 2)."""
    beta, zeta = velocity_angles(velocity_ned)
    return m2(beta) @ m3(zeta)


def polar_direction(beta: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """
    Unit vector of flight-path angle beta and heading zeta, in the frame the angles refer to.

    ``(cos(beta) cos(zeta), cos(beta) sin(zeta), -sin(beta))``; shape ``beta.shape + (3,)``.
    """
    beta = np.asarray(beta, dtype=np.float64)
    zeta = np.asarray(zeta, dtype=np.float64)
    cb = np.cos(beta)
    return np.stack([cb * np.cos(zeta), cb * np.sin(zeta), -np.sin(beta)], axis=-1)


def world_to_cluster(points_ned: np.ndarray, origin_ned: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Cluster coordinates R' = M (p - p_o) of world points, rows of shape (..., 3) (eq. 5)."""
    return (np.asarray(points_ned) - np.asarray(origin_ned)) @ matrix.T


def cluster_to_world(points_cluster: np.ndarray, origin_ned: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """World points p = p_o + M^T R' of cluster coordinates, rows of shape (..., 3)."""
    return np.asarray(points_cluster) @ matrix + np.asarray(origin_ned)


def cluster_velocity_to_world(
    velocity_cluster: np.ndarray, navigator_velocity_ned: np.ndarray, matrix: np.ndarray
) -> np.ndarray:
    """
    World (NED) velocity command of a velocity relative to the navigator in the cluster frame.

    Inverts eq. (6): ``v' = M (v - v_o)`` gives ``v = v_o + M^T v'``; rows of shape (..., 3).
    """
    return np.asarray(velocity_cluster) @ matrix + np.asarray(navigator_velocity_ned)
