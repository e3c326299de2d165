"""The lifting's Levenberg–Marquardt iterations, compiled: one call solves every problem.

:mod:`sadiff_core.lifting.solver` sets the problems up (the points about their centroid, the
weights, the priors' scales) and this module runs the iterations. For problem b and its pose
(R, u), with d = 𝒫₁ − c the first-frame points about their centroid and q = R d + c + u the moved
points (camera frame, m), the cost is

    Σ_n w_n ρ(‖π(K q_n) − P_n‖)  +  ‖s_b (c + u − φ_b)‖²  +  ‖s_R,b log(R R̄_bᵀ)‖²

(reprojection with the Huber ρ, the translation prior, the rotation prior; either prior may be
absent). The normal equations use the Gauss–Newton matrix JᵀWJ, with W the Huber IRLS weight,
for the left update ξ = (ω, v) about c + u. A moved point nearer the camera than
``min_depth_m`` costs ``w · behind_cost`` and adds nothing else. Marquardt's damping scales the
diagonal. A step is kept when it lowers the cost. The solve stops when the step is shorter than
``step_tol``, when a kept step gains less than ``cost_rtol`` of the cost, or when the damping
passes 1e12 (not converged).

Why compiled rather than numpy: with numpy, each iteration of the batch is about 80 array
operations on (B, N) temporaries plus the Python loop around them. For one plan's batch
(B = 32 frames × K samples, N = 256 points) that took about 5 ms of a 6 ms solve. Here each
point is read once per iteration, its products are summed in registers, and the loop over
iterations runs in machine code, each problem stopping on its own. The numpy statement of the
normal equations (:func:`normal_equations_numpy`) is kept as the reference the tests check the
kernel against.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["LMSettings", "lm_solve", "normal_equations", "normal_equations_numpy"]

_JIT = dict(cache=True, nogil=True)


@numba.njit(**_JIT)
def _skew(p):  # pragma: no cover - compiled
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


@numba.njit(**_JIT)
def _exp_so3(w):  # pragma: no cover - compiled
    """Rodrigues: Exp(ω) (3, 3)."""
    th = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    P = _skew(w)
    if th < 1e-8:
        return np.eye(3) + P + 0.5 * (P @ P)
    return np.eye(3) + (np.sin(th) / th) * P + ((1.0 - np.cos(th)) / (th * th)) * (P @ P)


@numba.njit(**_JIT)
def _log_so3(M):  # pragma: no cover - compiled
    """log(M) (3,) of a rotation matrix, through its unit quaternion (robust near π)."""
    tr = M[0, 0] + M[1, 1] + M[2, 2]
    q = np.empty(4)  # (x, y, z, w)
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q[3], q[0], q[1], q[2] = 0.25 * s, (M[2, 1] - M[1, 2]) / s, (M[0, 2] - M[2, 0]) / s, (M[1, 0] - M[0, 1]) / s
    elif M[0, 0] > M[1, 1] and M[0, 0] > M[2, 2]:
        s = 2.0 * np.sqrt(1.0 + M[0, 0] - M[1, 1] - M[2, 2])
        q[3], q[0], q[1], q[2] = (M[2, 1] - M[1, 2]) / s, 0.25 * s, (M[0, 1] + M[1, 0]) / s, (M[0, 2] + M[2, 0]) / s
    elif M[1, 1] > M[2, 2]:
        s = 2.0 * np.sqrt(1.0 + M[1, 1] - M[0, 0] - M[2, 2])
        q[3], q[0], q[1], q[2] = (M[0, 2] - M[2, 0]) / s, (M[0, 1] + M[1, 0]) / s, 0.25 * s, (M[1, 2] + M[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + M[2, 2] - M[0, 0] - M[1, 1])
        q[3], q[0], q[1], q[2] = (M[1, 0] - M[0, 1]) / s, (M[0, 2] + M[2, 0]) / s, (M[1, 2] + M[2, 1]) / s, 0.25 * s
    q /= np.sqrt(np.sum(q * q))
    if q[3] < 0.0:
        q = -q
    v = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
    angle = 2.0 * np.arctan2(v, q[3])
    if angle < 1e-3:  # angle / sin(angle / 2), by its series
        scale = 2.0 + angle * angle / 12.0 + 7.0 * angle**4 / 2880.0
    else:
        scale = angle / np.sin(angle / 2.0)
    return scale * q[:3]


@numba.njit(**_JIT)
def _left_jacobian_inv(phi):  # pragma: no cover - compiled
    """J_l⁻¹(φ) = I − ½[φ]× + (1/θ² − (1 + cos θ)/(2θ sin θ)) [φ]×² (→ 1/12 as θ → 0)."""
    th = np.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    P = _skew(phi)
    if th < 1e-4:
        coef = 1.0 / 12.0
    else:
        t = min(th, np.pi - 1e-3)
        coef = 1.0 / (t * t) - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t))
    return np.eye(3) - 0.5 * P + coef * (P @ P)


@numba.njit(**_JIT)
def _evaluate(b, R, u, d, c, w, uv, K, prior, prior_scale, prior_R, rot_scale, min_depth_m, huber_px, behind_cost):
    """Problem b at (R, u): cost, JᵀWJ (6, 6), JᵀWr (6,), Σ w e², Σ w over points in front."""  # pragma: no cover
    fx, fy, cx, cy = K[0], K[1], K[2], K[3]
    cu0, cu1, cu2 = c[b, 0] + u[0], c[b, 1] + u[1], c[b, 2] + u[2]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
        R[0, 0],
        R[0, 1],
        R[0, 2],
        R[1, 0],
        R[1, 1],
        R[1, 2],
        R[2, 0],
        R[2, 1],
        R[2, 2],
    )
    cost = 0.0
    sq = 0.0
    wsum = 0.0
    # JᵀWJ's upper triangle and JᵀWr, summed in registers (h34 stays 0: ∂u/∂v_y = ∂v/∂v_x = 0)
    h00 = h01 = h02 = h03 = h04 = h05 = h11 = h12 = h13 = h14 = h15 = 0.0
    h22 = h23 = h24 = h25 = h33 = h34 = h35 = h44 = h45 = h55 = 0.0
    g0, g1, g2, g3, g4, g5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for n in range(w.shape[1]):
        wn = w[b, n]
        if wn == 0.0:
            continue
        d0, d1, d2 = d[b, n, 0], d[b, n, 1], d[b, n, 2]
        dx = r00 * d0 + r01 * d1 + r02 * d2
        dy = r10 * d0 + r11 * d1 + r12 * d2
        dz = r20 * d0 + r21 * d1 + r22 * d2
        x, y, z = dx + cu0, dy + cu1, dz + cu2
        if z <= min_depth_m:
            cost += wn * behind_cost
            continue
        zi = 1.0 / z
        ru = fx * x * zi + cx - uv[b, n, 0]
        rv = fy * y * zi + cy - uv[b, n, 1]
        e2 = ru * ru + rv * rv
        iw = wn
        rho = e2
        if huber_px > 0.0:
            e = np.sqrt(e2)
            if e > huber_px:
                rho = 2.0 * huber_px * e - huber_px * huber_px
                iw = wn * huber_px / max(e, 1e-12)
        cost += wn * rho
        sq += wn * e2
        wsum += wn
        a, du = fx * zi, -fx * x * zi * zi
        bb, dv = fy * zi, -fy * y * zi * zi
        u0, u1, u2, u3, u5 = du * dy, a * dz - du * dx, -a * dy, a, du  # ∂u/∂ξ (its 5th is 0)
        v0, v1, v2, v4, v5 = dv * dy - bb * dz, -dv * dx, bb * dx, bb, dv  # ∂v/∂ξ (its 4th is 0)
        wu, wv = iw * ru, iw * rv
        g0 += u0 * wu + v0 * wv
        g1 += u1 * wu + v1 * wv
        g2 += u2 * wu + v2 * wv
        g3 += u3 * wu
        g4 += v4 * wv
        g5 += u5 * wu + v5 * wv
        h00 += iw * (u0 * u0 + v0 * v0)
        h01 += iw * (u0 * u1 + v0 * v1)
        h02 += iw * (u0 * u2 + v0 * v2)
        h03 += iw * (u0 * u3)
        h04 += iw * (v0 * v4)
        h05 += iw * (u0 * u5 + v0 * v5)
        h11 += iw * (u1 * u1 + v1 * v1)
        h12 += iw * (u1 * u2 + v1 * v2)
        h13 += iw * (u1 * u3)
        h14 += iw * (v1 * v4)
        h15 += iw * (u1 * u5 + v1 * v5)
        h22 += iw * (u2 * u2 + v2 * v2)
        h23 += iw * (u2 * u3)
        h24 += iw * (v2 * v4)
        h25 += iw * (u2 * u5 + v2 * v5)
        h33 += iw * (u3 * u3)
        h35 += iw * (u3 * u5)
        h44 += iw * (v4 * v4)
        h45 += iw * (v4 * v5)
        h55 += iw * (u5 * u5 + v5 * v5)
    upper = (h00, h01, h02, h03, h04, h05, h11, h12, h13, h14, h15, h22, h23, h24, h25, h33, h34, h35, h44, h45, h55)  # fmt: skip
    H = np.empty((6, 6))
    k = 0
    for i in range(6):
        for j in range(i, 6):
            H[i, j] = H[j, i] = upper[k]
            k += 1
    g = np.array([g0, g1, g2, g3, g4, g5])
    if prior.shape[0]:  # the translation prior: √(λN)·s·(c + u − φ); the centroid does not move under ω
        s = prior_scale[b]
        for k in range(3):
            rp = s * (c[b, k] + u[k] - prior[b, k])
            cost += rp * rp
            H[3 + k, 3 + k] += s * s
            g[3 + k] += s * rp
    if prior_R.shape[0]:  # the rotation prior: s_R · log(R R̄ᵀ), Jacobian s_R J_l⁻¹ in ω
        sr = rot_scale[b]
        phi = _log_so3(R @ prior_R[b].T)
        rr = sr * phi
        cost += np.sum(rr * rr)
        Jr = sr * _left_jacobian_inv(phi)
        H[:3, :3] += Jr.T @ Jr
        g[:3] += Jr.T @ rr
    return cost, H, g, sq, wsum


@numba.njit(**_JIT)
def _lm_rows(
    rows, R, u, d, c, w, uv, K, prior, prior_scale, prior_R, rot_scale, settings
):  # pragma: no cover - compiled
    """LM on problems ``rows`` from poses R (len(rows), 3, 3), u (len(rows), 3), in place."""
    min_depth_m, huber_px, behind_cost = settings[0], settings[1], settings[2]
    max_iterations, damping0, step_tol, cost_rtol = int(settings[3]), settings[4], settings[5], settings[6]
    m = rows.shape[0]
    cost = np.empty(m)
    sq = np.empty(m)
    wsum = np.empty(m)
    iters = np.zeros(m, np.int64)
    converged = np.zeros(m, np.bool_)
    eye = np.eye(6)
    for k in range(m):
        b = rows[k]
        Rk, uk = R[k].copy(), u[k].copy()
        ck, H, g, sqk, wk = _evaluate(
            b, Rk, uk, d, c, w, uv, K, prior, prior_scale, prior_R, rot_scale, min_depth_m, huber_px, behind_cost
        )
        mu = damping0
        for _ in range(max_iterations):
            iters[k] += 1
            A = H + mu * (H * eye) + 1e-12 * eye
            step = -np.linalg.solve(A, g)
            Rn = _exp_so3(step[:3]) @ Rk
            un = uk + step[3:]  # the centroid c' = c + u moves by v; rotation is about c'
            cn, Hn, gn, sqn, wn = _evaluate(
                b, Rn, un, d, c, w, uv, K, prior, prior_scale, prior_R, rot_scale, min_depth_m, huber_px, behind_cost
            )
            better = cn < ck
            small = np.sqrt(np.sum(step * step)) < step_tol
            flat = better and (ck - cn <= cost_rtol * max(ck, 1e-300))
            if better:
                Rk, uk, ck, H, g, sqk, wk = Rn, un, cn, Hn, gn, sqn, wn
                mu /= 3.0
            else:
                mu *= 4.0
            if small or flat or mu > 1e12:
                converged[k] = small or flat
                break
        R[k], u[k], cost[k], sq[k], wsum[k] = Rk, uk, ck, sqk, wk
    return cost, sq, wsum, iters, converged


@numba.njit(**_JIT)
def _normal_equations(R, u, d, c, w, uv, K, prior, prior_scale, prior_R, rot_scale, min_depth_m, huber_px, behind_cost):
    B = w.shape[0]  # pragma: no cover - compiled
    cost, sq, wsum = np.empty(B), np.empty(B), np.empty(B)
    H, g = np.empty((B, 6, 6)), np.empty((B, 6))
    for b in range(B):
        cost[b], H[b], g[b], sq[b], wsum[b] = _evaluate(
            b, R[b], u[b], d, c, w, uv, K, prior, prior_scale, prior_R, rot_scale, min_depth_m, huber_px, behind_cost
        )
    return cost, H, g, sq, wsum


class LMSettings:
    """The kernel's view of a problem set: its arrays, contiguous float64, and the settings.

    Args:
        d: (B, N, 3) first-frame points minus their centroid, camera frame, m. c: (B, 3) the centroids.
        w: (B, N) weights ≥ 0. uv: (B, N, 2) the flow's pixels. K: (3, 3) intrinsics.
        prior: (B, 3) translation prior waypoints φ (camera frame) or None; prior_scale: (B,).
        prior_R: (B, 3, 3) rotation priors R̄ or None; rot_scale: (B,).
        min_depth_m, huber_px (None = plain squares), behind_cost: the cost's settings (module docstring).
        max_iterations, damping0, step_tol, cost_rtol: the iterations' settings.
    """

    def __init__(
        self, d, c, w, uv, K, prior, prior_scale, prior_R, rot_scale, *,
        min_depth_m, huber_px, behind_cost, max_iterations, damping0, step_tol, cost_rtol,
    ) -> None:  # fmt: skip
        f = lambda a: np.ascontiguousarray(a, np.float64)  # noqa: E731
        self.arrays = (
            f(d), f(c), f(w), f(uv),
            np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]], np.float64),
            f(prior) if prior is not None else np.empty((0, 3)),
            f(prior_scale) if prior is not None else np.empty(0),
            f(prior_R) if prior_R is not None else np.empty((0, 3, 3)),
            f(rot_scale) if prior_R is not None else np.empty(0),
        )  # fmt: skip
        self.cost_settings = (float(min_depth_m), -1.0 if huber_px is None else float(huber_px), float(behind_cost))
        self.settings = np.array([*self.cost_settings, max_iterations, damping0, step_tol, cost_rtol], np.float64)


def lm_solve(s: LMSettings, rows: np.ndarray, R: np.ndarray, u: np.ndarray):
    """Levenberg–Marquardt on problems ``rows`` of ``s`` from poses R (m, 3, 3), u (m, 3).

    Returns:
        (R, u, cost, sq, wsum, iterations, converged) per row: the solution, its cost, Σ w e²
        and Σ w of the points in front, the iterations taken, and whether it met a stopping test.
    """
    R = np.array(R, np.float64, order="C")
    u = np.array(u, np.float64, order="C")
    out = _lm_rows(np.ascontiguousarray(rows, np.int64), R, u, *s.arrays, s.settings)
    return (R, u, *out)


def normal_equations(s: LMSettings, R: np.ndarray, u: np.ndarray):
    """Every problem's cost, JᵀWJ (B, 6, 6), JᵀWr (B, 6), Σ w e² and Σ w at poses (R, u) (what
    an iteration solves with; the tests compare it with :func:`normal_equations_numpy`)."""
    return _normal_equations(
        np.ascontiguousarray(R, np.float64), np.ascontiguousarray(u, np.float64), *s.arrays, *s.cost_settings
    )


def normal_equations_numpy(s: LMSettings, R: np.ndarray, u: np.ndarray):
    """:func:`normal_equations` written with numpy array operations (the reference)."""
    from scipy.spatial.transform import Rotation

    d, c, w, uv, K4, prior, prior_scale, prior_R, rot_scale = s.arrays
    min_depth_m, huber_px, behind_cost = s.cost_settings
    fx, fy, cx, cy = K4
    rd = d @ R.transpose(0, 2, 1)
    q = rd + (c + u)[:, None]
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    front = z > min_depth_m
    zi = 1.0 / np.where(front, z, 1.0)
    ru = fx * x * zi + cx - uv[..., 0]
    rv = fy * y * zi + cy - uv[..., 1]
    wf = np.where(front, w, 0.0)
    e2 = ru * ru + rv * rv
    if huber_px <= 0:
        rho, irls = e2, wf
    else:
        e = np.sqrt(e2)
        big = e > huber_px
        rho = np.where(big, 2.0 * huber_px * e - huber_px**2, e2)
        irls = wf * np.where(big, huber_px / np.maximum(e, 1e-12), 1.0)
    cost = (wf * rho).sum(1) + np.where(front, 0.0, w).sum(1) * behind_cost
    a, du = fx * zi, -fx * x * zi * zi
    b, dv = fy * zi, -fy * y * zi * zi
    dx, dy, dz = rd[..., 0], rd[..., 1], rd[..., 2]
    J = np.empty((*x.shape, 2, 6))
    J[..., 0, 0], J[..., 0, 1], J[..., 0, 2] = du * dy, a * dz - du * dx, -a * dy
    J[..., 0, 3], J[..., 0, 4], J[..., 0, 5] = a, 0.0, du
    J[..., 1, 0], J[..., 1, 1], J[..., 1, 2] = dv * dy - b * dz, -dv * dx, b * dx
    J[..., 1, 3], J[..., 1, 4], J[..., 1, 5] = 0.0, b, dv
    J = J.reshape(J.shape[0], -1, 6)
    r = np.stack([ru, rv], -1).reshape(J.shape[0], -1)
    JwT = (J.reshape(*x.shape, 2, 6) * irls[..., None, None]).reshape(J.shape).transpose(0, 2, 1)
    H, g = JwT @ J, (JwT @ r[..., None])[..., 0]
    if prior.shape[0]:
        rp = prior_scale[:, None] * (c + u - prior)
        cost = cost + (rp * rp).sum(1)
        H[:, 3:, 3:] += (prior_scale**2)[:, None, None] * np.eye(3)
        g[:, 3:] += prior_scale[:, None] * rp
    if prior_R.shape[0]:
        phi = Rotation.from_matrix(R @ prior_R.transpose(0, 2, 1)).as_rotvec()
        rr = rot_scale[:, None] * phi
        cost = cost + (rr * rr).sum(1)
        th = np.linalg.norm(phi, axis=1)
        P = np.zeros((len(phi), 3, 3))
        P[:, 0, 1], P[:, 0, 2], P[:, 1, 2] = -phi[:, 2], phi[:, 1], -phi[:, 0]
        P[:, 1, 0], P[:, 2, 0], P[:, 2, 1] = phi[:, 2], -phi[:, 1], phi[:, 0]
        t = np.where(th < 1e-4, 1.0, np.minimum(th, np.pi - 1e-3))
        coef = np.where(th < 1e-4, 1.0 / 12.0, 1.0 / t**2 - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t)))
        Jr = rot_scale[:, None, None] * (np.eye(3) - 0.5 * P + coef[:, None, None] * (P @ P))
        H[:, :3, :3] += Jr.transpose(0, 2, 1) @ Jr
        g[:, :3] += (Jr.transpose(0, 2, 1) @ rr[..., None])[..., 0]
    return cost, H, g, (wf * e2).sum(1), wf.sum(1)
