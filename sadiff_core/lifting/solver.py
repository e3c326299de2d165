"""Per-frame rigid motion from 2D flow: batched Levenberg–Marquardt with a trajectory prior.

For every frame t (and every flow sample) it minimises the paper's objective

    E_t(T) = Σ_n w_n ρ(‖P_{t,n} − π(K T 𝒫_{1,n})‖) + λ s² Σ_n ‖T 𝒫_{1,n} − φ_t‖²

over T = T_{1→t} ∈ SE(3), where 𝒫_1 are the first-frame keypoints back-projected with the
first depth frame (camera frame, metres), P_t the flow's pixels, φ_t the skill prior's waypoint
(camera frame), ρ a Huber loss (squares below ``huber_px``) and w_n the point's weight (0 for
depth holes and invisible points). Two choices of our own, both said where they are made:

- λ is dimensionless: the prior's metres are converted to pixels at the object's depth,
  s = f / z̄₁ (mean focal length over the points' mean first-frame depth), so λ = 1 weighs a
  centimetre off the prior like a centimetre of image-plane motion. The paper's λ equals
  λ·s².
- For a rigid T, Σ_n ‖T𝒫_{1,n} − φ_t‖² = N‖T c − φ_t‖² + a constant (c the centroid), so the
  prior enters as one 3-vector residual √(λN)·s·(Tc − φ_t) instead of N of them: the same
  minimiser, a third of the work.

An optional rotation prior adds λ_R s_R² N ‖log(R_t R̄_tᵀ)‖² toward prior orientations R̄_t,
s_R = f ρ / z̄₁ with ρ the points' RMS distance from their centroid: a radian off weighs like
the pixels a point at the object's radius moves. Its Jacobian uses the exact inverse left
Jacobian of SO(3).

Why our own solver rather than a library's: ``scipy.optimize.least_squares`` and OpenCV's
``solvePnP`` solve one frame per call (a Python loop over T × samples, ~100 ms per plan),
neither takes the prior term, and ``solvePnP`` has no robust loss. Here all frames and samples
are one batch, solved by one compiled call (:mod:`sadiff_core.lifting.lm_kernel`) in which each
problem iterates and stops on its own. The tests check it against both references at λ = 0.

Pose parameterisation: q = R (p − c) + c + u, rotation about the first-frame centroid c (so
rotation and translation are not coupled through the camera's far-away origin); updates are
left-multiplicative, q' = Exp(ω)(q − c') + c' + v with c' = c + u, from identity (the paper's
initialisation) or from a caller's guess.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sadiff_core.lifting.lm_kernel import LMSettings, lm_solve

__all__ = ["LiftConfig", "LiftResult", "fit_rigid_motion", "LiftError"]


class LiftError(ValueError):
    """Inputs the lifting cannot use (shapes, no valid points, bad settings)."""


@dataclass(frozen=True)
class LiftConfig:
    """Solver settings.

    Attributes:
        max_iterations: LM iterations per problem.
        huber_px: reprojection residual (px) above which the loss grows linearly; None = plain
            least squares (what the reference solvers minimise).
        min_points: fewer valid points than this in a problem → not converged.
        step_tol: stop when the update's norm (rad and m) falls below this.
        cost_rtol: stop when an accepted step lowers the cost by less than this fraction.
        damping0: initial Marquardt damping μ (on the diagonal of JᵀJ).
        min_depth_m: transformed points nearer the camera than this are dropped for that iteration.
        neighbour_passes: rounds of restarts from a neighbouring frame's pose (0 = none, the
            paper's plain per-frame solve from identity).
        restart_ratio: a frame restarts from a neighbour whose RMS is below this fraction of its own.
    """

    max_iterations: int = 30
    huber_px: float | None = 2.0
    min_points: int = 4
    step_tol: float = 1e-7
    cost_rtol: float = 1e-8
    damping0: float = 1e-3
    min_depth_m: float = 1e-3
    neighbour_passes: int = 16
    restart_ratio: float = 0.7

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            raise LiftError(f"max_iterations must be ≥ 1, got {self.max_iterations}")
        if self.huber_px is not None and self.huber_px <= 0:
            raise LiftError(f"huber_px must be > 0 or None, got {self.huber_px}")
        if self.min_points < 3:
            raise LiftError(f"min_points must be ≥ 3 (a rigid motion needs three points), got {self.min_points}")


@dataclass
class LiftResult:
    """Per-frame rigid motions of the object.

    Attributes:
        T_cam: (..., T, 4, 4) T_{1→t} in the camera frame (maps first-frame camera points to frame t).
        residual_px: (..., T) RMS reprojection error over the weighted points, px.
        prior_dist_m: (..., T) distance of the moved centroid from the prior waypoint (NaN without prior).
        converged: (..., T) the solver met its stopping test (False: iteration cap, or too few
            points — such a frame holds the pose of the nearest frame that had enough).
        iterations: (..., T) LM iterations used.
        n_points: (..., T) points with non-zero weight.
    """

    T_cam: np.ndarray
    residual_px: np.ndarray
    prior_dist_m: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    n_points: np.ndarray


_BEHIND_PX = 1e3


def _penalty(huber_px: float | None) -> float:
    e = _BEHIND_PX
    return e * e if huber_px is None else 2.0 * huber_px * e - huber_px**2


class _Problem:
    """The flattened batch: B problems of N points."""

    def __init__(
        self,
        X: np.ndarray,
        uv: np.ndarray,
        w: np.ndarray,
        K: np.ndarray,
        prior: np.ndarray | None,
        lam: np.ndarray,
        cfg: LiftConfig,
        prior_R: np.ndarray | None = None,
        lam_R: np.ndarray | None = None,
    ) -> None:
        self.uv, self.w = uv, w
        f_px = 0.5 * (K[0, 0] + K[1, 1])
        wsum = np.maximum(w.sum(1), 1e-12)
        self.c = (X * w[..., None]).sum(1) / wsum[:, None]  # (B, 3) weighted first-frame centroid
        self.d = X - self.c[:, None]  # (B, N, 3)
        self.prior, self.prior_scale = prior, None
        if prior is not None:
            n_eff = np.count_nonzero(w > 0, axis=1)
            s = f_px / np.maximum(self.c[:, 2], cfg.min_depth_m)
            self.prior_scale = np.sqrt(lam * n_eff) * s  # (B,); lam (B,) per problem
        self.prior_R, self.rot_scale = prior_R, None
        if prior_R is not None:
            n_eff = np.count_nonzero(w > 0, axis=1)
            rho = np.sqrt((w * np.sum(self.d**2, -1)).sum(1) / wsum)
            s = f_px * rho / np.maximum(self.c[:, 2], cfg.min_depth_m)
            self.rot_scale = np.sqrt(lam_R * n_eff) * s

    def from_T(self, T: np.ndarray, idx: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(R, u) of poses T (b, 4, 4) for problems ``idx`` (all when None): q = R p + t = R (p − c) + c + u."""
        c = self.c if idx is None else self.c[idx]
        R = T[:, :3, :3].copy()
        return R, np.einsum("bij,bj->bi", R, c) + T[:, :3, 3] - c

    def to_T(self, R: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Poses (B, 4, 4) of (R, u)."""
        T = np.tile(np.eye(4), (len(R), 1, 1))
        T[:, :3, :3] = R
        T[:, :3, 3] = self.c + u - np.einsum("bij,bj->bi", R, self.c)
        return T


def fit_rigid_motion(
    points_cam_m: np.ndarray,
    flow_px: np.ndarray,
    K: np.ndarray,
    *,
    weights: np.ndarray | None = None,
    prior_cam_m: np.ndarray | None = None,
    lam: float = 0.0,
    prior_weights: np.ndarray | None = None,
    prior_R_cam: np.ndarray | None = None,
    prior_R_weights: np.ndarray | None = None,
    init_T_cam: np.ndarray | None = None,
    config: LiftConfig | None = None,
) -> LiftResult:
    """Fit T_{1→t} for every frame (and sample) of a flow at once.

    Args:
        points_cam_m: (N, 3) or (..., N, 3) first-frame points, camera frame, metres; rows with
            NaN or z ≤ 0 (depth holes) get weight 0.
        flow_px: (..., T, N, 2) the flow's pixel positions (x right, y down).
        K: (3, 3) intrinsics.
        weights: (..., T, N) per-point weights ≥ 0 (e.g. visibility); None = all 1.
        prior_cam_m: (..., T, 3) prior waypoints φ_t in the camera frame, or None (no prior).
        lam: the prior weight λ ≥ 0 (dimensionless, see the module docstring).
        prior_weights: (..., T) factors ≥ 0 on λ per frame (e.g. the template's confidence); None = 1.
        prior_R_cam: (..., T, 3, 3) prior orientations R̄_t of T_{1→t} (camera frame), or None.
        prior_R_weights: (..., T) factors ≥ 0 on λ for the rotation prior; None = 1.
        init_T_cam: (..., T, 4, 4) starting poses; None = identity (the paper's).
        config: :class:`LiftConfig`.

    Returns:
        :class:`LiftResult` with leading shape ``flow_px.shape[:-2]``.
    """
    cfg = config or LiftConfig()
    flow = np.asarray(flow_px, np.float64)
    K = np.asarray(K, np.float64)
    if flow.ndim < 3 or flow.shape[-1] != 2:
        raise LiftError(f"flow_px must be (..., T, N, 2), got {flow.shape}")
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise LiftError(f"K must be a finite (3, 3) pinhole matrix with positive focal lengths, got {K!r}")
    if not np.isfinite(lam) or lam < 0:
        raise LiftError(f"lam must be a finite number ≥ 0, got {lam}")
    lead, (T, N) = flow.shape[:-3], flow.shape[-3:-1]
    X = np.asarray(points_cam_m, np.float64)
    if X.shape[-2:] != (N, 3):
        raise LiftError(f"points_cam_m must be (..., {N}, 3) to match the flow's {N} points, got {X.shape}")
    X = np.broadcast_to(X[..., None, :, :], (*lead, T, N, 3))
    w = np.ones((*lead, T, N)) if weights is None else np.asarray(weights, np.float64)
    if w.shape != (*lead, T, N):
        raise LiftError(f"weights must be {(*lead, T, N)}, got {w.shape}")
    if np.any(w < 0) or not np.all(np.isfinite(w)):
        raise LiftError("weights must be finite and ≥ 0")
    usable = np.all(np.isfinite(X), -1) & (np.nan_to_num(X[..., 2]) > 0) & np.all(np.isfinite(flow), -1)
    w = np.where(usable, w, 0.0)
    prior = None
    if prior_cam_m is not None:
        prior = np.asarray(prior_cam_m, np.float64)
        if prior.shape != (*lead, T, 3) or not np.all(np.isfinite(prior)):
            raise LiftError(f"prior_cam_m must be finite and {(*lead, T, 3)}, got {prior.shape}")
        prior = prior.reshape(-1, 3)
    lam_b = np.full(int(np.prod(lead, dtype=int)) * T, float(lam))
    if prior_weights is not None:
        pw = np.asarray(prior_weights, np.float64)
        if pw.shape != (*lead, T) or np.any(pw < 0) or not np.all(np.isfinite(pw)):
            raise LiftError(f"prior_weights must be finite, ≥ 0 and {(*lead, T)}, got shape {pw.shape}")
        lam_b = lam_b * pw.reshape(-1)

    S = int(np.prod(lead, dtype=int))
    B = S * T
    prior_R, lam_R = None, None
    if prior_R_cam is not None:
        prior_R = np.asarray(prior_R_cam, np.float64)
        if prior_R.shape != (*lead, T, 3, 3) or not np.all(np.isfinite(prior_R)):
            raise LiftError(f"prior_R_cam must be finite and {(*lead, T, 3, 3)}, got {prior_R.shape}")
        prior_R = prior_R.reshape(B, 3, 3)
        lam_R = np.full(B, float(lam))
        if prior_R_weights is not None:
            rw = np.asarray(prior_R_weights, np.float64)
            if rw.shape != (*lead, T) or np.any(rw < 0) or not np.all(np.isfinite(rw)):
                raise LiftError(f"prior_R_weights must be finite, ≥ 0 and {(*lead, T)}, got shape {rw.shape}")
            lam_R = lam_R * rw.reshape(-1)
    prob = _Problem(
        np.nan_to_num(X).reshape(B, N, 3),
        np.nan_to_num(flow).reshape(B, N, 2),
        w.reshape(B, N),
        K,
        prior,
        lam_b,
        cfg,
        prior_R,
        lam_R,
    )
    R = np.tile(np.eye(3), (B, 1, 1))
    u = np.zeros((B, 3))
    if init_T_cam is not None:
        R, u = prob.from_T(np.asarray(init_T_cam, np.float64).reshape(B, 4, 4))
    n_pts = np.count_nonzero(prob.w > 0, axis=1)
    enough = n_pts >= cfg.min_points
    kernel = LMSettings(
        prob.d, prob.c, prob.w, prob.uv, K, prob.prior, prob.prior_scale, prob.prior_R, prob.rot_scale,
        min_depth_m=cfg.min_depth_m, huber_px=cfg.huber_px, behind_cost=_penalty(cfg.huber_px),
        max_iterations=cfg.max_iterations, damping0=cfg.damping0, step_tol=cfg.step_tol, cost_rtol=cfg.cost_rtol,
    )  # fmt: skip
    cost, sq, wsum = np.full(B, np.inf), np.zeros(B), np.zeros(B)
    iters, conv = np.zeros(B, int), np.zeros(B, bool)
    rows = np.nonzero(enough)[0]
    R[rows], u[rows], cost[rows], sq[rows], wsum[rows], iters[rows], conv[rows] = lm_solve(
        kernel, rows, R[rows], u[rows]
    )
    # Restarts from a neighbouring frame's solution: a large motion (a door swinging open, a
    # cup tilting to pour) can leave a frame solved from identity in a wrong local minimum
    # while the frame next to it, nearer identity, solved correctly. A frame whose neighbour
    # fits its own frame clearly better (RMS below ``restart_ratio`` × this frame's) is solved
    # again from that neighbour's pose and keeps whichever solution costs less. Each round
    # looks only at the neighbours of frames that changed in the round before, so a chain of
    # bad frames is repaired one frame per round, from its good end.
    frame = np.tile(np.arange(T), S)
    changed = enough.copy()
    for _ in range(cfg.neighbour_passes):
        rms_now = np.where(enough, np.sqrt(sq / np.maximum(wsum, 1e-12)), np.inf)
        Tsol = prob.to_T(R, u)
        improved = np.zeros(B, bool)
        for shift in (1, -1):
            src = np.arange(B) - shift
            ok = enough & (frame - shift >= 0) & (frame - shift < T)
            idx = np.nonzero(ok)[0]
            idx = idx[changed[src[idx]] & (rms_now[src[idx]] < cfg.restart_ratio * rms_now[idx])]
            if idx.size == 0:
                continue
            Rt, ut, ct, sqt, wt, it, cv = lm_solve(kernel, idx, *prob.from_T(Tsol[src[idx]], idx))
            win = ct < cost[idx]
            j = idx[win]
            R[j], u[j], cost[j], sq[j], wsum[j], conv[j] = Rt[win], ut[win], ct[win], sqt[win], wt[win], cv[win]
            iters[idx] += it
            improved[j] = True
        if not improved.any():
            break
        changed = improved
    converged = conv & enough

    T_out = prob.to_T(R, u)
    # Frames with too few points (occluded, out of view) hold the nearest solved frame's pose.
    for s_ in range(S):
        rows = np.arange(s_ * T, (s_ + 1) * T)
        good = rows[enough[rows]]
        if good.size and good.size < T:
            bad = rows[~enough[rows]]
            nearest = good[np.abs(good[None, :] - bad[:, None]).argmin(1)]
            T_out[bad] = T_out[nearest]
    rms = np.sqrt(sq / np.maximum(wsum, 1e-12))
    rms = np.where(enough, rms, np.nan)
    pd = (
        np.full(B, np.nan)
        if prior is None
        else np.linalg.norm(T_out[:, :3, :3] @ prob.c[..., None] + T_out[:, :3, 3:] - prior[..., None], axis=(1, 2))
    )
    shape = (*lead, T)
    return LiftResult(
        T_out.reshape(*shape, 4, 4),
        rms.reshape(shape),
        pd.reshape(shape),
        converged.reshape(shape),
        iters.reshape(shape),
        n_pts.reshape(shape),
    )
