"""The reprojection term of the lifting's normal equations, one compiled pass over the points.

For every problem b of a batch and its pose (R_b, u_b), with d = 𝒫₁ − c the first-frame points
about their centroid and q = R d + c + u the moved points (camera frame, metres), this returns
the reprojection cost Σ w ρ(‖π(K q) − P‖), the Gauss–Newton matrix JᵀWJ (6 × 6), the gradient
JᵀWr (6,), and the sum of squared residuals and of weights. W is the Huber IRLS weight (ρ
squares below ``huber_px``, grows linearly above); J is ∂(u, v)/∂ξ for the left update
ξ = (ω, v) about c + u, as :mod:`sadiff_core.lifting.solver` documents.

Why compiled rather than numpy: written with numpy, one evaluation builds the (B, N, 2, 6)
Jacobian and a dozen (B, N) temporaries, about 50 array operations. For the plan's batch
(B = 32 frames × K samples, N = 256 points) that takes about 1 ms, which is most of the
solver's time. With numba, each point is read once and its 27 products are accumulated in
registers. The numpy version (:func:`normal_equations_numpy`) stays as the reference the tests
check the kernel against.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["normal_equations", "normal_equations_numpy"]


@numba.njit(cache=True, nogil=True)
def _kernel(d, cu, w, uv, R, fx, fy, cx, cy, min_depth_m, huber_px, behind_cost):  # pragma: no cover - compiled
    B, N = w.shape
    cost = np.zeros(B)
    H = np.zeros((B, 6, 6))
    g = np.zeros((B, 6))
    sq = np.zeros(B)
    wsum = np.zeros(B)
    Ju = np.empty(6)
    Jv = np.empty(6)
    for b in range(B):
        r00, r01, r02 = R[b, 0, 0], R[b, 0, 1], R[b, 0, 2]
        r10, r11, r12 = R[b, 1, 0], R[b, 1, 1], R[b, 1, 2]
        r20, r21, r22 = R[b, 2, 0], R[b, 2, 1], R[b, 2, 2]
        for n in range(N):
            wn = w[b, n]
            if wn == 0.0:
                continue
            d0, d1, d2 = d[b, n, 0], d[b, n, 1], d[b, n, 2]
            dx = r00 * d0 + r01 * d1 + r02 * d2
            dy = r10 * d0 + r11 * d1 + r12 * d2
            dz = r20 * d0 + r21 * d1 + r22 * d2
            x, y, z = dx + cu[b, 0], dy + cu[b, 1], dz + cu[b, 2]
            if z <= min_depth_m:  # behind the camera: a fixed cost, no gradient
                cost[b] += wn * behind_cost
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
            cost[b] += wn * rho
            sq[b] += wn * e2
            wsum[b] += wn
            a, du = fx * zi, -fx * x * zi * zi
            bb, dv = fy * zi, -fy * y * zi * zi
            Ju[0], Ju[1], Ju[2], Ju[3], Ju[4], Ju[5] = du * dy, a * dz - du * dx, -a * dy, a, 0.0, du
            Jv[0], Jv[1], Jv[2], Jv[3], Jv[4], Jv[5] = dv * dy - bb * dz, -dv * dx, bb * dx, 0.0, bb, dv
            for i in range(6):
                g[b, i] += iw * (Ju[i] * ru + Jv[i] * rv)
                for j in range(i, 6):
                    H[b, i, j] += iw * (Ju[i] * Ju[j] + Jv[i] * Jv[j])
        for i in range(6):
            for j in range(i):
                H[b, i, j] = H[b, j, i]
    return cost, H, g, sq, wsum


def normal_equations(
    d: np.ndarray,
    centre_m: np.ndarray,
    w: np.ndarray,
    uv_px: np.ndarray,
    R: np.ndarray,
    K: np.ndarray,
    min_depth_m: float,
    huber_px: float | None,
    behind_cost: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The reprojection term at poses (R, u) of a batch (module docstring).

    Args:
        d: (B, N, 3) first-frame points minus their centroid, camera frame, m.
        centre_m: (B, 3) the moved centroid c + u. w: (B, N) weights ≥ 0. uv_px: (B, N, 2) target pixels.
        R: (B, 3, 3) rotations. K: (3, 3) intrinsics.
        min_depth_m: a moved point nearer than this counts as behind the camera and costs
            ``w · behind_cost``; it adds nothing else. huber_px: None = plain squares.
    Returns:
        cost (B,), JᵀWJ (B, 6, 6), JᵀWr (B, 6), Σ w e² (B,), Σ w over points in front (B,).
    """
    f = np.ascontiguousarray
    return _kernel(
        f(d, np.float64),
        f(centre_m, np.float64),
        f(w, np.float64),
        f(uv_px, np.float64),
        f(R, np.float64),
        float(K[0, 0]),
        float(K[1, 1]),
        float(K[0, 2]),
        float(K[1, 2]),
        float(min_depth_m),
        -1.0 if huber_px is None else float(huber_px),
        float(behind_cost),
    )


def normal_equations_numpy(d, centre_m, w, uv_px, R, K, min_depth_m, huber_px, behind_cost):
    """:func:`normal_equations` written with numpy array operations (the reference; same
    arguments and returns)."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    rd = d @ R.transpose(0, 2, 1)
    q = rd + centre_m[:, None]
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    front = z > min_depth_m
    zi = 1.0 / np.where(front, z, 1.0)
    ru = fx * x * zi + cx - uv_px[..., 0]
    rv = fy * y * zi + cy - uv_px[..., 1]
    wf = np.where(front, w, 0.0)
    e2 = ru * ru + rv * rv
    if huber_px is None:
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
    return cost, JwT @ J, (JwT @ r[..., None])[..., 0], (wf * e2).sum(1), wf.sum(1)
