"""From the lifted per-frame motion to a TCP path at the control rate.

The flow's T frames span a whole demonstration, most of it the hand approaching while the
object rests. :func:`moving_span` finds the frames where the object moves; :func:`retime`
gives each frame-to-frame step the time its translation and rotation need at the configured
speeds, smooths the positions over frames (a generated flow jitters), and samples the path
every control tick: a clamped cubic spline through the positions (zero velocity at both ends)
and spherical interpolation between the orientations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import savgol_filter
from scipy.spatial.transform import Rotation, Slerp

__all__ = ["RetimeConfig", "moving_span", "retime"]


@dataclass(frozen=True)
class RetimeConfig:
    """Speeds and tolerances of a followed object path.

    Attributes:
        speed_m_s: TCP translation speed between frames. turn_rad_s: rotation speed.
        min_step_s: shortest time between two frames. dt_s: control tick.
        still_m, still_rad: a frame counts as moved once it is this far from the first.
        smooth_window: frames in the Savitzky–Golay smoothing of positions (odd, 0 = none).
    """

    speed_m_s: float = 0.12
    turn_rad_s: float = 0.8
    min_step_s: float = 0.04
    dt_s: float = 0.01
    still_m: float = 0.004
    still_rad: float = 0.05
    smooth_window: int = 5


def _angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(np.einsum("...ji,...jk->...ik", Ra, Rb)).magnitude()


def moving_span(T_rel: np.ndarray, cfg: RetimeConfig = RetimeConfig()) -> tuple[int, int]:
    """(first, last) frame indices bracketing the object's motion in T_rel (T, 4, 4).

    ``first`` is the last frame before the object has moved by ``still_m`` / ``still_rad``
    from frame 0; ``last`` the first frame after which it stays within that of the final pose.
    """
    d0 = np.linalg.norm(T_rel[:, :3, 3] - T_rel[0, :3, 3], axis=1)
    a0 = _angle(T_rel[:, :3, :3], np.broadcast_to(T_rel[0, :3, :3], T_rel[:, :3, :3].shape))
    moved = (d0 > cfg.still_m) | (a0 > cfg.still_rad)
    if not moved.any():
        return 0, 0
    first = max(int(np.argmax(moved)) - 1, 0)
    dT = np.linalg.norm(T_rel[:, :3, 3] - T_rel[-1, :3, 3], axis=1)
    aT = _angle(T_rel[:, :3, :3], np.broadcast_to(T_rel[-1, :3, :3], T_rel[:, :3, :3].shape))
    away = (dT > cfg.still_m) | (aT > cfg.still_rad)
    last = int(len(T_rel) - 1 - np.argmax(away[::-1])) + 1 if away.any() else len(T_rel) - 1
    return first, min(last, len(T_rel) - 1)


def retime(T_frames: np.ndarray, cfg: RetimeConfig = RetimeConfig()) -> np.ndarray:
    """TCP poses (F, 4, 4), one per flow frame → (K, 4, 4), one per control tick (the first excluded).

    The positions are smoothed first (when F ≥ ``smooth_window``), keeping the two end poses.
    """
    T = np.asarray(T_frames, np.float64)
    if len(T) < 2:
        return T[1:].copy()
    p = T[:, :3, 3].copy()
    w = cfg.smooth_window
    if w >= 3 and len(p) >= w:
        sm = savgol_filter(p, w, 2, axis=0, mode="interp")
        sm[0], sm[-1] = p[0], p[-1]
        p = sm
    R = Rotation.from_matrix(T[:, :3, :3])
    step_m = np.linalg.norm(np.diff(p, axis=0), axis=1)
    step_rad = (R[:-1].inv() * R[1:]).magnitude()
    dt = np.maximum.reduce([step_m / cfg.speed_m_s, step_rad / cfg.turn_rad_s, np.full(len(step_m), cfg.min_step_s)])
    t = np.r_[0.0, np.cumsum(dt)]
    ticks = np.arange(1, int(np.ceil(t[-1] / cfg.dt_s)) + 1) * cfg.dt_s
    ticks = np.minimum(ticks, t[-1])
    spline = CubicSpline(t, p, bc_type="clamped", axis=0)
    out = np.tile(np.eye(4), (len(ticks), 1, 1))
    out[:, :3, 3] = spline(ticks)
    out[:, :3, :3] = Slerp(t, R)(ticks).as_matrix()
    return out
