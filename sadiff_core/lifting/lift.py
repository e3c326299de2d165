"""The skill-retrieval transformation: generated 2D flows → the target's 3D motion (the paper's Alg. 1).

    𝒫_1 = back-project(P_1, depth_1, K)                           first-frame points, camera frame
    rough = fit(F, λ = 0)                                         AVDC-style lifting, no prior
    φ = align(ψ_skill, target, reference object, rough)          the skill prior (the mode nearest in the image), base frame
    T_{1→t} = fit(F, λ, φ), started from ``rough``                every frame and sample at once

With several flow samples, each is scored by how well it lifts — the mean per-frame RMS
reprojection error (a flow no rigid motion explains scores badly: the rigidity test) plus the
mean distance from the prior converted to pixels at the object's depth (λ > 0 only) — and the
best is executed. The paper executes its single sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot.camera import Observation
from sadiff_core.lifting.solver import LiftConfig, LiftError, LiftResult, fit_rigid_motion
from sadiff_core.lifting.templates import MIN_AXIS_ANGLE_RAD, SkillFrame, SkillTemplates, centroid_path_cam

__all__ = ["LiftSettings", "LiftedFlows", "lift_flows"]


@dataclass(frozen=True)
class LiftSettings:
    """How flows are lifted.

    Attributes:
        lam: prior weight λ (dimensionless, see :mod:`sadiff_core.lifting.solver`).
        use_prior: False = lift from the flow alone (the paper's w/o-STP ablation, AVDC's lifting).
        prior_sigma_m: σ0. The prior counts at frame t with weight σ0² / (σ0² + σ_t²), σ_t the
            template's spread there (0 = full weight everywhere, the paper's constant λ). A skill
            whose demos disagree (a sliding door opens left or right by its own width, a drawer
            as far as it goes) then bends the lifted path less than one whose demos agree.
        rotation_prior: also pull the rotation's angle toward the template's (the axis stays
            the flow's own, taken from the lifting without prior): a generated flow of a small
            cup shows its tilt only faintly, and a pour that tilts half as far spills nothing.
        prior_sigma_rad: σ0 of the rotation prior, weighted like ``prior_sigma_m``.
        prior_skill: the skill whose template is the prior (None: the predicted skill's) — any
            skill's template can be tried on a flow.
        prior_scale: the prior's displacement from the target's start, times this (1 = as
            aligned; 0.5 = half as far).
        solver: :class:`LiftConfig`.
    """

    lam: float = 1.0
    use_prior: bool = True
    prior_sigma_m: float = 0.02
    rotation_prior: bool = True
    prior_sigma_rad: float = 0.3
    prior_skill: str | None = None
    prior_scale: float = 1.0
    solver: LiftConfig = LiftConfig()

    def __post_init__(self) -> None:
        if not np.isfinite(self.lam) or self.lam < 0:
            raise LiftError(f"lam must be a finite number ≥ 0, got {self.lam}")
        if not np.isfinite(self.prior_scale) or not 0.0 <= self.prior_scale <= 3.0:
            raise LiftError(f"prior_scale must lie in [0, 3], got {self.prior_scale}")


@dataclass
class LiftedFlows:
    """The lifted motion of every flow sample.

    Attributes:
        T_base_rel: (S, T, 4, 4) T_{1→t} in the base frame (maps first-frame base points to frame t).
        T_cam_rel: (S, T, 4, 4) the same in the camera frame.
        centroid_base_m: (S, T, 3) the target's centroid per frame, base frame.
        prior_base_m: (S, T, 3) the aligned prior φ per sample (NaN without prior).
        rough_centroid_base_m: (S, T, 3) the centroid lifted without prior.
        residual_px: (S, T) RMS reprojection error. prior_dist_m: (S, T) centroid's distance from φ.
        converged: (S, T). score: (S,) lower is better. best: index of the best sample.
        points_base_m: (N, 3) first-frame points in the base frame (NaN at depth holes).
        frame: the skill frame the prior was aligned in (None without prior).
        rough: the lifting without prior (λ = 0) it started from; pass it back to
            :func:`lift_flows` to re-solve the same flows with other settings at half the cost.
        wall_s: seconds the lifting took (set by :meth:`sadiff_core.planner.Planner.lift`).
    """

    T_base_rel: np.ndarray
    T_cam_rel: np.ndarray
    centroid_base_m: np.ndarray
    prior_base_m: np.ndarray
    rough_centroid_base_m: np.ndarray
    residual_px: np.ndarray
    prior_dist_m: np.ndarray
    converged: np.ndarray
    score: np.ndarray
    best: int
    points_base_m: np.ndarray
    frame: SkillFrame | None
    rough: LiftResult | None = None
    wall_s: float = 0.0


def _rotation_prior(
    rough_T_cam: np.ndarray, aligned, sigma0_rad: float, T_base_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Prior orientations (S, T, 3, 3), camera frame, and their weights (S, T), turning by the
    template's angle about the template mode's own axis where its demos share one (a door about
    its vertical hinge), else about the axis of each sample's rough rotation at its largest.

    The rough axis is the flow's weakest estimate — a few pixels of a generated flow tilt it by
    tens of degrees — so an axis the demos agree on is the better prior.
    """
    from scipy.spatial.transform import Rotation

    S, T = rough_T_cam.shape[:2]
    R_out = np.tile(np.eye(3), (S, T, 1, 1))
    w_out = np.zeros((S, T))
    R_cam_base = np.linalg.inv(T_base_cam)[:3, :3]
    for s in range(S):
        a = aligned[s]
        if a.axis_base is not None:
            axis = R_cam_base @ a.axis_base
        else:
            rv = Rotation.from_matrix(rough_T_cam[s, :, :3, :3]).as_rotvec()
            mag = np.linalg.norm(rv, axis=1)
            k = int(np.argmax(mag))
            if mag[k] < MIN_AXIS_ANGLE_RAD:
                continue  # the flow shows no rotation to take an axis from
            axis = rv[k] / mag[k]
        R_out[s] = Rotation.from_rotvec(a.angle_rad[:, None] * axis).as_matrix()
        w_out[s] = sigma0_rad**2 / (sigma0_rad**2 + a.angle_sigma_rad**2)
    return R_out, w_out


def _image_distance_px(a_base_m: np.ndarray, b_base_m: np.ndarray, K: np.ndarray, T_base_cam: np.ndarray) -> float:
    """RMS distance (px) between the projections of two (T, 3) base-frame paths."""
    Tc = np.linalg.inv(T_base_cam)
    uv = []
    for p in (a_base_m, b_base_m):
        c = p @ Tc[:3, :3].T + Tc[:3, 3]
        z = np.maximum(c[:, 2:3], 1e-3)
        uv.append((c[:, :2] / z) * np.diag(K)[:2] + K[:2, 2])
    return float(np.sqrt(np.mean(np.sum((uv[0] - uv[1]) ** 2, -1))))


def _to_base(T_base_cam: np.ndarray, T_cam: np.ndarray) -> np.ndarray:
    return T_base_cam @ T_cam @ np.linalg.inv(T_base_cam)


def lift_flows(
    observation: Observation,
    flows_px: np.ndarray,
    *,
    skill: str | None,
    templates: SkillTemplates | None,
    reference_base_m: np.ndarray | None,
    settings: LiftSettings | None = None,
    rough: LiftResult | None = None,
) -> LiftedFlows:
    """Lift flow samples of the target into 3D rigid motions.

    Args:
        observation: the first RGB-D frame with calibration.
        flows_px: (S, T, N, 2) or (T, N, 2) flows; frame 0 holds the keypoints on the target.
        skill: the predicted skill (selects ψ unless ``settings.prior_skill`` names another);
            templates: the template bank.
        reference_base_m: (3,) centroid of the task's other object (destination, goal, fixture)
            from its depth points, or None.
        settings: :class:`LiftSettings`; the prior is used when ``settings.use_prior`` and
            ``lam > 0`` and a template exists for ``skill``.
        rough: a previous call's ``LiftedFlows.rough`` for the same flows and solver settings
            (skips the lifting without prior; it does not depend on λ or the prior).
    """
    st = settings or LiftSettings()
    flows = np.asarray(flows_px, np.float64)
    if flows.ndim == 3:
        flows = flows[None]
    if flows.ndim != 4 or flows.shape[-1] != 2:
        raise LiftError(f"flows_px must be (S, T, N, 2) or (T, N, 2), got {np.shape(flows_px)}")
    S, T, N, _ = flows.shape
    X, valid = observation.points_cam(flows[0, 0])
    if np.count_nonzero(valid) < st.solver.min_points:
        raise LiftError(
            f"only {np.count_nonzero(valid)} of the {N} keypoints have depth; need ≥ {st.solver.min_points}"
        )
    X[~valid] = np.nan
    X_s = np.broadcast_to(X, (S, N, 3)).copy()
    for s in range(1, S):  # every sample starts where the keypoints are; use its own frame 0
        Xs, vs = observation.points_cam(flows[s, 0])
        Xs[~vs] = np.nan
        X_s[s] = Xs
    K, Tb = observation.K, observation.T_base_cam
    w = np.isfinite(X_s[:, None, :, 0]).astype(np.float64).repeat(T, 1)  # (S, T, N)
    if rough is None or rough.T_cam.shape[:2] != (S, T):
        rough = fit_rigid_motion(X_s, flows, K, weights=w, config=st.solver)
    c_cam = np.stack([centroid_path_cam(X_s[s], w[s, 0], rough.T_cam[s]) for s in range(S)])
    to_base = lambda p: p @ Tb[:3, :3].T + Tb[:3, 3]  # noqa: E731 — (…, 3) camera → base
    rough_c = to_base(c_cam)

    skill = st.prior_skill or skill
    if st.prior_skill and templates is not None and st.prior_skill not in templates.modes:
        raise LiftError(f"no template for skill {st.prior_skill!r}; templates exist for: {', '.join(templates.modes)}")
    use_prior = (
        st.use_prior and st.lam > 0 and templates is not None and skill in (templates.modes if templates else {})
    )
    frame, prior_base, result = None, np.full((S, T, 3), np.nan), rough
    if use_prior:
        frame = SkillFrame.from_objects(rough_c[0, 0], reference_base_m)
        aligned = [
            templates.align(skill, frame, rough_c[s], distance=lambda a, b: _image_distance_px(a, b, K, Tb))
            for s in range(S)
        ]
        prior_base = np.stack([a.phi_base_m for a in aligned])
        if st.prior_scale != 1.0:
            prior_base = prior_base[:, :1] + st.prior_scale * (prior_base - prior_base[:, :1])
        sig = np.stack([a.sigma_m for a in aligned])  # (S, T)
        Tc = np.linalg.inv(Tb)
        prior_cam = prior_base @ Tc[:3, :3].T + Tc[:3, 3]
        pw = None
        if st.prior_sigma_m > 0:
            pw = st.prior_sigma_m**2 / (st.prior_sigma_m**2 + sig**2)
        R_prior, R_w = None, None
        if st.rotation_prior and all(a.angle_rad is not None for a in aligned):
            R_prior, R_w = _rotation_prior(rough.T_cam, aligned, st.prior_sigma_rad, Tb)
        result = fit_rigid_motion(
            X_s,
            flows,
            K,
            weights=w,
            prior_cam_m=prior_cam,
            lam=st.lam,
            prior_weights=pw,
            prior_R_cam=R_prior,
            prior_R_weights=R_w,
            init_T_cam=rough.T_cam,
            config=st.solver,
        )
    c_final = to_base(np.stack([centroid_path_cam(X_s[s], w[s, 0], result.T_cam[s]) for s in range(S)]))
    z = np.nanmean(X_s[..., 2], axis=1)  # (S,) mean first-frame depth
    px_per_m = 0.5 * (K[0, 0] + K[1, 1]) / z
    score = np.nanmean(result.residual_px, axis=1)
    if use_prior:
        score = score + st.lam**0.5 * px_per_m * np.nanmean(result.prior_dist_m, axis=1)
    score = np.where(np.isfinite(score), score, np.inf)
    T_base = _to_base(Tb, result.T_cam)
    return LiftedFlows(
        T_base,
        result.T_cam,
        c_final,
        prior_base,
        rough_c,
        result.residual_px,
        result.prior_dist_m,
        result.converged,
        score,
        int(np.argmin(score)),
        to_base(X),
        frame,
        rough,
    )
