"""Smooth a planned joint trajectory until it respects the arm's acceleration limits.

The primitives and the IK produce joint positions per control tick whose velocity can step
(a move starting at full speed, a direction change at a solved IK tick): measured up to
230 rad/s² on the Panda, whose joints allow 7.5–20. A real arm's controller refuses such
commands, and the executors' safety gate (:mod:`sadiff_core.remote.safety`) rejects them.

:func:`smooth_to_limits` pads the trajectory with the arm at rest before and after, and
filters it with a Gaussian (``scipy.ndimage.gaussian_filter1d``) of the smallest width that
brings every joint's acceleration under ``acc_margin`` × its limit. A Gaussian is a convex,
symmetric average, so the smoothed joints stay inside the position limits, the velocity
never rises, and nothing is delayed: a tick keeps its place (shifted by the leading pad).
Measured on 20 plans of both arms: σ of 4–12 ticks, the TCP within 1–10 mm of the planned path.

Why not a time-optimal parameterisation (toppra): its reachability analysis reported these
paths "not controllable" where joints stand still, and a time-optimal profile also speeds up
the slow phases (a push, a pour) whose pace the physics relies on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

__all__ = ["SmoothingConfig", "Smoothed", "smooth_to_limits", "acceleration_rad_s2"]


@dataclass(frozen=True)
class SmoothingConfig:
    """Settings of :func:`smooth_to_limits`.

    Attributes:
        sigmas_ticks: filter widths tried, smallest first, in control ticks.
        acc_margin: the plan aims at this fraction of the limits (the gate checks the limits).
        pad_sigmas: rest ticks added before and after, in filter widths.
    """

    sigmas_ticks: tuple[float, ...] = (2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 12.0, 16.0)
    acc_margin: float = 0.9
    pad_sigmas: float = 4.0

    def __post_init__(self) -> None:
        if not self.sigmas_ticks or min(self.sigmas_ticks) <= 0:
            raise ValueError(f"sigmas_ticks must be positive widths, got {self.sigmas_ticks}")
        if not 0 < self.acc_margin <= 1:
            raise ValueError(f"acc_margin must lie in (0, 1], got {self.acc_margin}")


@dataclass
class Smoothed:
    """A smoothed trajectory.

    Attributes:
        q_rad: (P + K + P, n) joint positions per tick. pad_ticks: P, the rest ticks added at
            each end (planned tick k is now tick k + P). sigma_ticks: the filter width used
            (0: none was needed). acc_ratio: max |q̈| / limit over ticks and joints.
    """

    q_rad: np.ndarray
    pad_ticks: int
    sigma_ticks: float
    acc_ratio: float

    @property
    def within_limits(self) -> bool:
        return self.acc_ratio <= 1.0


def acceleration_rad_s2(q_rad: np.ndarray, dt_s: float, q_before: np.ndarray | None = None) -> np.ndarray:
    """(K, n) finite-difference joint accelerations of ``q_rad`` (K, n), at rest before the
    first tick (at ``q_before``, default ``q_rad[0]``) and after the last."""
    q = np.asarray(q_rad, np.float64)
    q0 = q[:1] if q_before is None else np.asarray(q_before, np.float64)[None]
    ext = np.concatenate([q0, q0, q, q[-1:]]) if len(q) else q
    return np.diff(ext, 2, axis=0)[: len(q)] / dt_s**2 if len(q) else np.zeros_like(q)


def smooth_to_limits(
    q_rad: np.ndarray,
    q_before: np.ndarray,
    dt_s: float,
    max_acc_rad_s2: np.ndarray,
    cfg: SmoothingConfig = SmoothingConfig(),
) -> Smoothed:
    """Smooth ``q_rad`` (K, n), commanded from rest at ``q_before`` (n,), to ``cfg.acc_margin``
    × ``max_acc_rad_s2`` (n,). Returns the widest width's result if none is enough (then
    :attr:`Smoothed.within_limits` may be false)."""
    q = np.asarray(q_rad, np.float64)
    a_max = np.asarray(max_acc_rad_s2, np.float64)
    if q.ndim != 2 or q.shape[1] != len(a_max) or not np.all(a_max > 0):
        raise ValueError(f"q_rad must be (K, {len(a_max)}) and the limits positive, got {q.shape}")
    if len(q) == 0:
        return Smoothed(q.copy(), 0, 0.0, 0.0)
    ratio = float(np.max(np.abs(acceleration_rad_s2(q, dt_s, q_before)) / a_max))
    if ratio <= cfg.acc_margin:
        return Smoothed(q.copy(), 0, 0.0, ratio)
    best = None
    for sigma in sorted(cfg.sigmas_ticks):
        pad = int(math.ceil(cfg.pad_sigmas * sigma))
        ext = np.concatenate([np.repeat(np.asarray(q_before, np.float64)[None], pad, 0), q, np.repeat(q[-1:], pad, 0)])
        out = gaussian_filter1d(ext, sigma, axis=0, mode="nearest")
        ratio = float(np.max(np.abs(acceleration_rad_s2(out, dt_s, q_before)) / a_max))
        best = Smoothed(out, pad, float(sigma), ratio)
        if ratio <= cfg.acc_margin:
            break
    return best
