"""Reference solvers the batched lifting is checked against: one frame per call, no prior.

- :func:`fit_scipy_lm`: ``scipy.optimize.least_squares(method="lm")`` (MINPACK's
  Levenberg–Marquardt) on the same reprojection residuals, a rotation vector and translation
  as parameters, from identity (or a guess).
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


def fit_scipy_lm(
    points_cam_m: np.ndarray, uv_px: np.ndarray, K: np.ndarray, init_T: np.ndarray | None = None
) -> np.ndarray:
    """One frame: points (N, 3) camera frame, their pixels (N, 2) → T (4, 4)."""
    X = np.asarray(points_cam_m, np.float64)
    uv = np.asarray(uv_px, np.float64)

    def residuals(x: np.ndarray) -> np.ndarray:
        q = X @ Rotation.from_rotvec(x[:3]).as_matrix().T + x[3:]
        return np.concatenate(
            [K[0, 0] * q[:, 0] / q[:, 2] + K[0, 2] - uv[:, 0], K[1, 1] * q[:, 1] / q[:, 2] + K[1, 2] - uv[:, 1]]
        )

    x0 = np.zeros(6)
    if init_T is not None:
        x0 = np.concatenate([Rotation.from_matrix(init_T[:3, :3]).as_rotvec(), init_T[:3, 3]])
    sol = least_squares(residuals, x0, method="lm", xtol=1e-12, ftol=1e-12)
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
