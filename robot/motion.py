"""TCP paths for the oracles: straight minimum-jerk segments, arcs about an axis, grasp frames.

Poses are (4, 4) homogeneous transforms in the base frame. The TCP frame is the Panda
hand's: z out of the palm (the approach direction), y the direction the fingers close along.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

__all__ = [
    "min_jerk",
    "linear_path",
    "arc_path",
    "pose",
    "top_down",
    "facing",
    "rot_z",
    "wrap_grasp_yaw",
    "squared_to_table",
]


def min_jerk(n: int) -> np.ndarray:
    """(n,) minimum-jerk time scaling from 0 to 1 (zero velocity and acceleration at both ends)."""
    s = np.linspace(0.0, 1.0, max(n, 2))[1:] if n > 1 else np.ones(1)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def linear_path(T0: np.ndarray, T1: np.ndarray, duration_s: float, dt_s: float) -> np.ndarray:
    """(K, 4, 4) poses from T0 (excluded) to T1 (included): position lerp, rotation slerp."""
    n = max(1, int(round(duration_s / dt_s)))
    s = min_jerk(n + 1) if n > 1 else np.ones(1)
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
    out = np.tile(np.eye(4), (len(s), 1, 1))
    out[:, :3, :3] = slerp(s).as_matrix()
    out[:, :3, 3] = T0[:3, 3] + s[:, None] * (T1[:3, 3] - T0[:3, 3])
    return out


def arc_path(
    T0: np.ndarray,
    axis_point: np.ndarray,
    axis_dir: np.ndarray,
    angle_rad: float,
    duration_s: float,
    dt_s: float,
    hand_angle_rad: float | None = None,
) -> np.ndarray:
    """(K, 4, 4) poses of T0 carried about the line (axis_point, axis_dir) by 0 → angle.

    The orientation turns about the same axis by 0 → ``hand_angle_rad`` (default: the full
    angle, a rigid carry); less lets a round handle turn between the pads where the arm cannot
    turn the hand as far as the part swings.
    """
    hand = angle_rad if hand_angle_rad is None else hand_angle_rad
    n = max(1, int(round(duration_s / dt_s)))
    s = min_jerk(n + 1) if n > 1 else np.ones(1)
    u = np.asarray(axis_dir, float) / np.linalg.norm(axis_dir)
    out = np.empty((len(s), 4, 4))
    for k, sk in enumerate(s):
        R_pos = Rotation.from_rotvec(u * angle_rad * sk).as_matrix()
        R_hand = Rotation.from_rotvec(u * hand * sk).as_matrix()
        out[k] = pose(R_hand @ T0[:3, :3], axis_point + R_pos @ (T0[:3, 3] - axis_point))
    return out


def pose(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def rot_z(yaw_rad: float) -> np.ndarray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap_grasp_yaw(yaw_rad: float, period: float = np.pi) -> float:
    """The yaw equivalent under the gripper's symmetry closest to 0 (keeps the wrist centred)."""
    return float((yaw_rad + period / 2) % period - period / 2)


def face_yaws(heading_rad: float) -> tuple[float, float]:
    """The two top-down yaws (:func:`top_down`) whose closed fingertips face ``heading_rad``: the
    wrist-centred one (:func:`wrap_grasp_yaw`) first, then the same half a turn round."""
    yaw0 = wrap_grasp_yaw(heading_rad)
    return yaw0, yaw0 - np.pi if yaw0 > 0 else yaw0 + np.pi


def top_down(yaw_rad: float) -> np.ndarray:
    """(3, 3) TCP orientation pointing straight down, fingers closing along (−sin yaw, cos yaw, 0)."""
    return rot_z(yaw_rad) @ np.diag([1.0, -1.0, -1.0])


def facing(approach: np.ndarray, close_dir: np.ndarray) -> np.ndarray:
    """(3, 3) TCP orientation with z along ``approach`` and y along ``close_dir`` (made orthogonal)."""
    z = np.asarray(approach, float)
    z = z / np.linalg.norm(z)
    y = np.asarray(close_dir, float)
    y = y - z * (y @ z)
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def squared_to_table(axis: np.ndarray, max_rad: float = 0.35) -> np.ndarray:
    """``axis`` (3,) unit, squared to the table the fixtures stand on: within ``max_rad`` of the
    vertical it becomes ±z, within ``max_rad`` of the horizontal it loses its vertical part;
    otherwise it is returned as it is. (A fixture stands upright but faces the robot at any
    yaw, so only the vertical is known.)"""
    a = np.asarray(axis, float) / max(float(np.linalg.norm(axis)), 1e-12)
    if abs(a[2]) >= np.cos(max_rad):
        return np.array([0.0, 0.0, float(np.sign(a[2]))])
    if abs(a[2]) <= np.sin(max_rad):
        h = np.array([a[0], a[1], 0.0])
        return h / np.linalg.norm(h)
    return a
