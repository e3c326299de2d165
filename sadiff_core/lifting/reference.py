"""Reference solvers the batched lifting is checked against: one frame per call, no prior.

- :func:`fit_scipy_lm`: ``scipy.optimize.least_squares(method="lm")`` (MINPACK's
  Levenberg–Marquardt) on the same reprojection residuals, a rotation vector and translation
  as parameters, from identity (or a guess); tight or default tolerances, finite-difference
  or analytic Jacobian.
- :func:`fit_solvepnp`: OpenCV's ``solvePnP`` with ``SOLVEPNP_ITERATIVE`` from identity as
  the extrinsic guess (without a guess it can fall into the mirror pose of a near-planar
  patch).

Both return T_{1→t} (4, 4) in the camera frame.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

__all__ = ["fit_scipy_lm", "fit_solvepnp", "fit_scipy_loop"]


def _to_T(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.ravel(rvec)).as_matrix()
    T[:3, 3] = np.ravel(tvec)
    return T


def _so3_left_jacobian(r: np.ndarray) -> np.ndarray:
    """J_l(r) (3, 3) of SO(3): Exp(r + δ) ≈ Exp(J_l(r) δ) Exp(r)."""
    th = float(np.linalg.norm(r))
    P = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    if th < 1e-6:
        return np.eye(3) + 0.5 * P
    return np.eye(3) + (1.0 - np.cos(th)) / th**2 * P + (th - np.sin(th)) / th**3 * (P @ P)


def fit_scipy_lm(
    points_cam_m: np.ndarray,
    uv_px: np.ndarray,
    K: np.ndarray,
    init_T: np.ndarray | None = None,
    *,
    tight: bool = True,
    analytic: bool = False,
) -> np.ndarray:
    """One frame: points (N, 3) camera frame, their pixels (N, 2) → T (4, 4).

    Args:
        tight: ``xtol = ftol = 1e-12`` (the agreement checks' setting); False: scipy's
            defaults (1e-8), as a scipy user would call it.
        analytic: give ``least_squares`` the residuals' Jacobian (``jac=``) instead of its
            finite differences: the fastest loop a scipy user would write.
    """
    X = np.asarray(points_cam_m, np.float64)
    uv = np.asarray(uv_px, np.float64)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]

    def residuals(x: np.ndarray) -> np.ndarray:
        q = X @ Rotation.from_rotvec(x[:3]).as_matrix().T + x[3:]
        return np.concatenate([fx * q[:, 0] / q[:, 2] + cx - uv[:, 0], fy * q[:, 1] / q[:, 2] + cy - uv[:, 1]])

    def jacobian(x: np.ndarray) -> np.ndarray:
        rx = X @ Rotation.from_rotvec(x[:3]).as_matrix().T  # R X, (N, 3)
        q = rx + x[3:]
        zi = 1.0 / q[:, 2]
        du = np.stack([fx * zi, np.zeros_like(zi), -fx * q[:, 0] * zi * zi], 1)  # ∂u/∂q, (N, 3)
        dv = np.stack([np.zeros_like(zi), fy * zi, -fy * q[:, 1] * zi * zi], 1)
        # ∂q/∂r = −[R X]× J_l(r); ∂q/∂t = I.
        Jl = _so3_left_jacobian(x[:3])
        cross = np.zeros((len(X), 3, 3))
        cross[:, 0, 1], cross[:, 0, 2], cross[:, 1, 2] = -rx[:, 2], rx[:, 1], -rx[:, 0]
        cross[:, 1, 0], cross[:, 2, 0], cross[:, 2, 1] = rx[:, 2], -rx[:, 1], rx[:, 0]
        dq_dr = -cross @ Jl  # (N, 3, 3)
        Ju = np.concatenate([np.einsum("ni,nij->nj", du, dq_dr), du], 1)
        Jv = np.concatenate([np.einsum("ni,nij->nj", dv, dq_dr), dv], 1)
        return np.concatenate([Ju, Jv], 0)

    x0 = np.zeros(6)
    if init_T is not None:
        x0 = np.concatenate([Rotation.from_matrix(init_T[:3, :3]).as_rotvec(), init_T[:3, 3]])
    tol = {"xtol": 1e-12, "ftol": 1e-12} if tight else {}
    sol = least_squares(residuals, x0, jac=jacobian if analytic else "2-point", method="lm", **tol)
    return _to_T(sol.x[:3], sol.x[3:])


def fit_scipy_loop(points_cam_m: np.ndarray, flow_px: np.ndarray, K: np.ndarray) -> np.ndarray:
    """A flow (T, N, 2), one :func:`fit_scipy_lm` call per frame from identity → (T, 4, 4)."""
    return np.stack([fit_scipy_lm(points_cam_m, f, K) for f in flow_px])


def fit_solvepnp(points_cam_m: np.ndarray, uv_px: np.ndarray, K: np.ndarray) -> np.ndarray:
    """One frame with ``cv2.solvePnP(SOLVEPNP_ITERATIVE)`` from the identity guess → T (4, 4)."""
    rvec, tvec = np.zeros((3, 1)), np.zeros((3, 1))
    ok, rvec, tvec = cv2.solvePnP(
        np.asarray(points_cam_m, np.float64),
        np.asarray(uv_px, np.float64),
        np.asarray(K, np.float64),
        None,
        rvec,
        tvec,
        useExtrinsicGuess=True,
        flags=cv2.SOLVEPNP_ITERATIVE,
    )
    if not ok:
        raise RuntimeError("solvePnP failed")
    return _to_T(rvec, tvec)
