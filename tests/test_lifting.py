"""Lifting: the batched LM against known motions and two reference solvers, the prior, templates, lift_flows."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robot.camera import Observation
from sadiff_core.lifting.lift import LiftSettings, lift_flows
from sadiff_core.lifting.reference import fit_scipy_lm, fit_solvepnp
from sadiff_core.lifting.solver import LiftConfig, LiftError, fit_rigid_motion
from sadiff_core.lifting.templates import (
    MIN_AXIS_COHERENCE,
    SkillFrame,
    SkillTemplates,
    TemplateError,
    TemplateMode,
    build_templates,
    mirror_axis,
)

K = np.array([[300.0, 0.0, 64.0], [0.0, 300.0, 64.0], [0.0, 0.0, 1.0]])  # a 6 cm object at 0.6 m spans ~30 px


def _object(rng, n=256):
    """Points on a 6 × 6 × 4 cm box's visible faces, ~0.6 m in front of the camera."""
    p = rng.uniform(-1, 1, (n, 3)) * [0.03, 0.03, 0.02]
    face = rng.integers(0, 3, n)
    p[np.arange(n), face] = np.sign(p[np.arange(n), face]) * [0.03, 0.03, 0.02][0]
    return p + [0.02, -0.01, 0.6]


def _motion(T=32, rot=(0.4, -0.6, 0.5), trans=(0.12, -0.06, 0.1), centre=(0.02, -0.01, 0.6)):
    """T_{1→t} (T, 4, 4), rotating about ``centre`` and translating, linearly in t."""
    s = np.linspace(0, 1, T)[:, None]
    out = np.tile(np.eye(4), (T, 1, 1))
    c = np.asarray(centre)
    for t in range(T):
        R = Rotation.from_rotvec(s[t] * rot).as_matrix()
        out[t, :3, :3], out[t, :3, 3] = R, c + s[t] * trans - R @ c
    return out


def _project(Tm, X):
    q = np.einsum("tij,nj->tni", Tm[:, :3, :3], X) + Tm[:, None, :3, 3]
    return q[..., :2] / q[..., 2:] * K[0, 0] + K[0, 2]


def _pose_error(A, B):
    """Max translation (m) and rotation (rad) difference of pose stacks."""
    dt = np.linalg.norm(A[..., :3, 3] - B[..., :3, 3], axis=-1).max()
    dR = np.einsum("...ji,...jk->...ik", A[..., :3, :3], B[..., :3, :3])
    ang = np.arccos(np.clip((np.trace(dR, axis1=-2, axis2=-1) - 1) / 2, -1, 1)).max()
    return dt, ang


def test_recovers_a_known_motion_through_noise_holes_and_outliers():
    rng = np.random.default_rng(0)
    X = _object(rng)
    Tgt = _motion()
    uv = _project(Tgt, X) + rng.normal(0, 0.5, (32, 256, 2))
    X_holes = X.copy()
    X_holes[rng.choice(256, 30, replace=False)] = np.nan  # depth holes
    w = (rng.random((32, 256)) > 0.1).astype(float)  # invisible points
    out = rng.random((32, 256)) < 0.05
    uv[out] += rng.uniform(-40, 40, (out.sum(), 2))  # outliers
    res = fit_rigid_motion(X_holes, uv, K, weights=w)
    dt, ang = _pose_error(res.T_cam, Tgt)
    assert res.converged.all()
    assert dt < 0.015 and ang < 0.025, (dt, ang)  # noise alone leaves ~5 mm, 0.6° here
    # Without the robust loss the outliers drag the solution several times further.
    plain = fit_rigid_motion(X_holes, uv, K, weights=w, config=LiftConfig(huber_px=None))
    assert _pose_error(plain.T_cam, Tgt)[0] > 4 * dt


@pytest.mark.parametrize("seed", [1, 2])
def test_lambda_zero_agrees_with_scipy_lm_and_solvepnp(seed):
    rng = np.random.default_rng(seed)
    X = _object(rng)
    Tgt = _motion(T=8, rot=rng.normal(0, 0.3, 3), trans=rng.normal(0, 0.05, 3))
    uv = _project(Tgt, X) + rng.normal(0, 0.5, (8, 256, 2))
    ours = fit_rigid_motion(X, uv, K, config=LiftConfig(huber_px=None, step_tol=1e-12, cost_rtol=1e-14)).T_cam
    scipy_T = np.stack([fit_scipy_lm(X, f, K) for f in uv])
    pnp_T = np.stack([fit_solvepnp(X, f, K) for f in uv])
    assert _pose_error(ours, scipy_T)[0] < 1e-5 and _pose_error(ours, scipy_T)[1] < 1e-5
    assert _pose_error(ours, pnp_T)[0] < 1e-4 and _pose_error(ours, pnp_T)[1] < 1e-4


def test_the_prior_pulls_the_centroid_toward_phi_as_lambda_grows():
    rng = np.random.default_rng(3)
    X = _object(rng)
    Tgt = _motion(T=16)
    uv = _project(Tgt, X) + rng.normal(0, 0.5, (16, 256, 2))
    c = X.mean(0)
    phi = (np.einsum("tij,j->ti", Tgt[:, :3, :3], c) + Tgt[:, :3, 3]) + [0.0, 0.0, 0.05]  # 5 cm deeper than the truth
    dists = []
    for lam in (0.0, 0.1, 1.0, 10.0, 1000.0):
        r = fit_rigid_motion(X, uv, K, prior_cam_m=phi, lam=lam)
        dists.append(np.nanmean(r.prior_dist_m))
    assert all(a > b for a, b in zip(dists, dists[1:])), dists
    assert dists[0] > 0.04 and dists[-1] < 0.005


def test_the_rotation_prior_pulls_the_angle_toward_its_target():
    rng = np.random.default_rng(6)
    X = _object(rng)
    Tgt = _motion(T=8, rot=(0.0, 0.0, 0.6), trans=(0.02, 0.0, 0.0))
    uv = _project(Tgt, X) + rng.normal(0, 0.5, (8, 256, 2))
    R_bar = np.stack(
        [Rotation.from_rotvec([0.0, 0.0, 1.2 * s]).as_matrix() for s in np.linspace(0, 1, 8)]
    )  # twice the truth
    angles = []
    for lam in (0.0, 1.0, 100.0):
        r = fit_rigid_motion(X, uv, K, prior_R_cam=R_bar, lam=lam)
        angles.append(Rotation.from_matrix(r.T_cam[-1, :3, :3]).magnitude())
    assert abs(angles[0] - 0.6) < 0.05 and angles[0] < angles[1] < angles[2] and abs(angles[2] - 1.2) < 0.1, angles


def test_too_few_points_hold_the_nearest_solved_frame_and_bad_inputs_raise():
    rng = np.random.default_rng(4)
    X = _object(rng)
    Tgt = _motion(T=6)
    uv = _project(Tgt, X)
    w = np.ones((6, 256))
    w[4:] = 0.0  # occluded at the end
    r = fit_rigid_motion(X, uv, K, weights=w)
    assert not r.converged[4:].any() and r.converged[:4].all()
    assert np.allclose(r.T_cam[4], r.T_cam[3]) and np.allclose(r.T_cam[5], r.T_cam[3])
    with pytest.raises(LiftError, match="flow_px"):
        fit_rigid_motion(X, uv[0], K)
    with pytest.raises(LiftError, match="points_cam_m"):
        fit_rigid_motion(X[:10], uv, K)
    with pytest.raises(LiftError, match="lam"):
        fit_rigid_motion(X, uv, K, lam=-1.0)
    with pytest.raises(LiftError, match="prior_cam_m"):
        fit_rigid_motion(X, uv, K, prior_cam_m=np.zeros((3, 3)), lam=1.0)
    with pytest.raises(LiftError, match="K"):
        fit_rigid_motion(X, uv, np.eye(2))


def test_a_large_rotation_is_followed_by_neighbour_restarts():
    """A 170° turn about the optical axis: from identity alone the late frames fall into wrong minima."""
    rng = np.random.default_rng(5)
    X = _object(rng)
    Tgt = _motion(T=32, rot=(0.0, 0.0, 3.0), trans=(0.0, -0.1, 0.0))
    uv = _project(Tgt, X)
    alone = fit_rigid_motion(X, uv, K, config=LiftConfig(huber_px=None, neighbour_passes=0))
    assert _pose_error(alone.T_cam, Tgt)[0] > 0.01
    r = fit_rigid_motion(X, uv, K, config=LiftConfig(huber_px=None))
    assert _pose_error(r.T_cam, Tgt)[0] < 1e-4 and r.converged.all()


# ------------------------------------------------------------------ templates
def test_skill_frame_round_trips_and_templates_validate(tmp_path):
    f = SkillFrame.from_objects(np.array([0.5, 0.1, 0.02]), np.array([0.5, 0.4, 0.05]))
    assert np.allclose(f.x_axis, [0, 1, 0]) and np.isclose(f.scale_m, 0.3)
    path = np.array([[0.5, 0.1, 0.02], [0.5, 0.25, 0.12], [0.5, 0.4, 0.05]])
    psi = f.normalise(path)
    assert np.allclose(psi[-1], [1.0, 0.0, 0.03])
    assert np.allclose(f.denormalise(psi), path)
    assert np.allclose(f.denormalise(f.normalise(path, "metric"), "metric"), path)
    t = SkillTemplates({"pushing": [TemplateMode(psi, np.zeros_like(psi), 1)]}, {"pushing": "reference"})
    t.save(tmp_path / "t.json")
    back = SkillTemplates.load(tmp_path / "t.json")
    assert np.allclose(back.prior_base("pushing", f), path, atol=1e-6)
    with pytest.raises(TemplateError, match="no template for skill 'pouring'"):
        back.prior_base("pouring", f)
    (tmp_path / "bad.json").write_text('{"format": "something-else"}')
    with pytest.raises(TemplateError, match="not a sadiff-skill-templates file"):
        SkillTemplates.load(tmp_path / "bad.json")
    with pytest.raises(TemplateError, match="no template file"):
        SkillTemplates.load(tmp_path / "missing.json")


def test_a_modes_axis_is_mirrored_as_an_axial_vector_and_used_only_where_its_demos_agree(tmp_path):
    # A door swinging toward −ŷ about +ẑ, mirrored to swing toward +ŷ: it must turn about −ẑ.
    f = SkillFrame.from_objects(np.array([0.5, 0.0, 0.2]), None)  # x̂ = base x, ŷ = base y
    T = 5
    psi = np.zeros((T, 3))
    psi[:, 1] = np.linspace(0, -0.1, T)
    ang = np.linspace(0, 1.2, T)
    door = TemplateMode(psi, np.zeros_like(psi), 10, ang, np.zeros(T), np.array([0.0, 0.0, 1.0]), 0.99)
    t = SkillTemplates({"hinge_opening": [door]}, {"hinge_opening": "metric"})
    t = SkillTemplates.load(t.save(tmp_path / "t.json"))
    straight = t.align("hinge_opening", f, f.denormalise(psi, "metric"))
    assert np.allclose(straight.axis_base, [0, 0, 1])
    mirrored_path = f.denormalise(psi * [1, -1, 1], "metric")
    m = t.align("hinge_opening", f, mirrored_path)
    assert np.allclose(m.phi_base_m, mirrored_path) and np.allclose(m.axis_base, [0, 0, -1])
    assert np.allclose(mirror_axis(mirror_axis(np.array([0.3, 0.4, 0.5]))), [0.3, 0.4, 0.5])
    # A custom distance decides the retrieval: here one that prefers the mirrored candidate.
    far = t.align("hinge_opening", f, f.denormalise(psi, "metric"), distance=lambda a, b: -float(np.abs(a - b).sum()))
    assert np.allclose(far.phi_base_m, mirrored_path)
    loose = TemplateMode(
        psi, np.zeros_like(psi), 10, ang, np.zeros(T), np.array([0.0, 0.0, 1.0]), MIN_AXIS_COHERENCE - 0.1
    )
    assert (
        SkillTemplates({"hinge_opening": [loose]}, {"hinge_opening": "metric"}).align("hinge_opening", f).axis_base
        is None
    )
    bad = t.to_dict()
    bad["skills"]["hinge_opening"]["modes"][0]["axis"] = [0.0, 2.0, 0.0]
    with pytest.raises(TemplateError, match="'axis' must be a unit 3-vector"):
        SkillTemplates.from_dict(bad)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    from sadiff_core.data.generate import GenerateConfig, generate

    out = tmp_path_factory.mktemp("lift") / "demos"
    generate(out, GenerateConfig(demos_per_task=2, tasks=("pick_block_plate", "push_puck"), workers=1), progress=False)
    return out


def test_templates_from_demos_and_lifting_ground_truth_flows_recovers_the_object(store):
    from sadiff_core.data.store import DemoDataset

    t = build_templates(store, progress=False)
    assert set(t.skills) == {"pick_place", "pushing"} and t.n_demos["pushing"] == 2
    # Both skills end near the reference object (ψ_x ≈ 1 in units of the target→reference distance).
    assert 0.6 < t.psi["pick_place"][-1, 0] < 1.4 and 0.6 < t.psi["pushing"][-1, 0] < 1.4
    assert t.psi["pick_place"][:, 2].max() > 0.05  # lifted over the table
    ds = DemoDataset(store)
    d = ds[0]
    obs = Observation(d["rgb0"], d["depth0_m"], d["K"], d["T_base_cam"])
    lifted = lift_flows(
        obs, d["flow_px"], skill=str(d["skill"]), templates=t, reference_base_m=None, settings=LiftSettings(lam=0.0)
    )
    rel = d["T_base_obj"] @ np.linalg.inv(d["T_base_obj"][0])
    c0 = lifted.centroid_base_m[0, 0]
    truth = np.einsum("tij,j->ti", rel[:, :3, :3], c0) + rel[:, :3, 3]
    assert np.abs(lifted.centroid_base_m[0] - truth).max() < 0.005


@pytest.mark.parametrize("huber_px", [None, 2.0])
@pytest.mark.parametrize("priors", [False, True])
def test_the_compiled_normal_equations_match_numpys(huber_px, priors):
    """The compiled kernel's cost, JᵀWJ, JᵀWr and sums are numpy's, with points behind the
    camera, points of weight 0, residuals on both sides of the Huber corner, and with the
    translation and rotation priors (one of them half a turn off)."""
    from scipy.spatial.transform import Rotation

    from sadiff_core.lifting.lm_kernel import LMSettings, normal_equations, normal_equations_numpy

    rng = np.random.default_rng(3)
    B, N = 5, 40
    d = rng.normal(0, 0.05, (B, N, 3))
    c = np.c_[rng.normal(0, 0.1, (B, 2)), rng.uniform(0.5, 1.0, B)]
    u = rng.normal(0, 0.02, (B, 3))
    c[0, 2] = 0.02  # this problem's points straddle the camera plane
    w = rng.uniform(0, 1, (B, N)) * (rng.random((B, N)) > 0.2)
    uv = rng.uniform(0, 128, (B, N, 2))
    R = Rotation.from_rotvec(rng.normal(0, 0.4, (B, 3))).as_matrix()
    K = np.array([[110.0, 0, 64], [0, 115.0, 60], [0, 0, 1]])
    prior = prior_R = scale = rot_scale = None
    if priors:
        prior, scale = c + rng.normal(0, 0.05, (B, 3)), rng.uniform(1, 50, B)
        prior_R, rot_scale = Rotation.from_rotvec(rng.normal(0, 0.5, (B, 3))).as_matrix(), rng.uniform(1, 30, B)
        prior_R[1] = Rotation.from_rotvec([0.0, 0.0, np.pi - 1e-4]).as_matrix().T @ R[1]  # log near π
    s = LMSettings(
        d, c, w, uv, K, prior, scale, prior_R, rot_scale, min_depth_m=1e-3, huber_px=huber_px, behind_cost=1e6,
        max_iterations=30, damping0=1e-3, step_tol=1e-7, cost_rtol=1e-8,
    )  # fmt: skip
    assert np.any((d[0] @ R[0].T)[:, 2] + c[0, 2] + u[0, 2] <= 1e-3)  # some points are behind the camera
    fast, ref = normal_equations(s, R, u), normal_equations_numpy(s, R, u)
    for a, b in zip(fast, ref):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-7)


def test_the_scipy_reference_with_an_analytic_jacobian_finds_the_same_pose():
    """The analytic-Jacobian loop stops where scipy's finite differences do at the default
    tolerances, and both within 0.1 mm of the tight-tolerance solution."""
    from bench.lifting import synthetic_problem
    from sadiff_core.lifting.reference import fit_scipy_lm

    X, uv, K = synthetic_problem(T=4)
    for f in uv:
        tight = fit_scipy_lm(X, f, K)
        fd = fit_scipy_lm(X, f, K, tight=False)
        jac = fit_scipy_lm(X, f, K, tight=False, analytic=True)
        assert np.abs(fd - jac).max() < 1e-6
        assert np.linalg.norm(tight[:3, 3] - jac[:3, 3]) < 1e-4 and np.abs(tight[:3, :3] - jac[:3, :3]).max() < 1e-4
