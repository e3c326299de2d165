"""Inverse kinematics on pinocchio: pin-pink's differential IK, one velocity QP per tick.

Each control tick solves pink's QP: the TCP frame task, a light posture task that keeps the
arm near its ready pose (resolving the Panda's redundancy), and the joint position and
velocity limits as constraints, so every produced trajectory respects the limits MuJoCo
does not enforce.

Two backends build that QP (``IKConfig.backend``):

- ``"direct"`` (default) writes pink's objective and bounds out in closed form and hands them
  to DAQP as simple bounds. Why our own: a plan runs tens of thousands of ticks, and pink
  rebuilds a ``Configuration`` (a copy of pinocchio's data), task objects' weight matrices
  and stacked inequality matrices in Python every tick, about 0.4 ms, of which the QP
  solve is 0.08 ms. Both limits are boxes on Δq, so the QP needs no inequality matrix.
- ``"pink"`` calls ``pink.solve_ik`` itself: the reference the direct step is tested
  against (``tests/test_ik_robots.py``: the same Δq to 1e-9).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import daqp
import numpy as np
import pink
import pinocchio as pin
from pink.limits import ConfigurationLimit, VelocityLimit
from pink.tasks import FrameTask, PostureTask

from robot.robots import home_q, robot_config, robot_urdf

__all__ = ["IKConfig", "ArmIK", "IKError", "arm_ik"]


class IKError(RuntimeError):
    """A target the arm cannot reach within tolerance."""


@dataclass(frozen=True)
class IKConfig:
    """Differential-IK settings.

    Attributes:
        dt_s: control period of one IK step, seconds.
        position_cost: frame-task weight on position error (per metre).
        orientation_cost: frame-task weight on orientation error (per radian).
        posture_cost: weight pulling toward the ready pose (redundancy resolution).
        damping: Levenberg–Marquardt damping of the QP.
        velocity_scale: fraction of the URDF joint velocity limits the IK may use.
        solver: qpsolvers backend of the ``"pink"`` backend (the direct one uses DAQP).
        backend: ``"direct"`` (pink's QP in closed form, fast) or ``"pink"`` (pink.solve_ik);
            see the module docstring.
    """

    dt_s: float = 0.01
    position_cost: float = 1.0
    orientation_cost: float = 0.5
    posture_cost: float = 1e-3
    damping: float = 1e-6
    velocity_scale: float = 0.5
    solver: str = "daqp"
    backend: str = "direct"

    def __post_init__(self) -> None:
        if self.backend not in ("direct", "pink"):
            raise ValueError(f"backend must be 'direct' or 'pink', got {self.backend!r}")
        if self.dt_s <= 0:
            raise ValueError(f"dt_s must be positive, got {self.dt_s}")
        if not 0 < self.velocity_scale <= 1:
            raise ValueError(f"velocity_scale must lie in (0, 1], got {self.velocity_scale}")


class ArmIK:
    """IK of one arm's TCP frame over its arm joints (fingers locked).

    Args:
        urdf: URDF text (see :func:`robot.robots.robot_urdf`).
        arm_joints: names of the joints IK moves, base to flange.
        tcp_frame: frame to place.
        q_rest: (n,) ready pose for the posture task, radians.
        max_vel_rad_s: (n,) joint velocity limits, rad/s.
    """

    def __init__(
        self,
        urdf: str,
        arm_joints: tuple[str, ...],
        tcp_frame: str,
        q_rest: np.ndarray,
        max_vel_rad_s: np.ndarray,
        cfg: IKConfig | None = None,
    ) -> None:
        self.cfg = cfg or IKConfig()
        full = pin.buildModelFromXML(urdf)
        lock = [full.getJointId(n) for n in full.names[1:] if n not in arm_joints]
        self.model = pin.buildReducedModel(full, lock, pin.neutral(full))
        if self.model.nq != len(arm_joints):
            raise ValueError(f"reduced model has {self.model.nq} joints, expected {len(arm_joints)}")
        self.model.velocityLimit = np.asarray(max_vel_rad_s, float) * self.cfg.velocity_scale
        self.data = self.model.createData()
        if not self.model.existFrame(tcp_frame):
            raise ValueError(f"frame {tcp_frame!r} not in the URDF")
        self.tcp_frame = tcp_frame
        self.tcp_id = self.model.getFrameId(tcp_frame)
        self.q_rest = np.asarray(q_rest, float)
        self.q_lower = self.model.lowerPositionLimit.copy()
        self.q_upper = self.model.upperPositionLimit.copy()
        self._frame_task = FrameTask(
            tcp_frame, position_cost=self.cfg.position_cost, orientation_cost=self.cfg.orientation_cost
        )
        self._posture = PostureTask(cost=self.cfg.posture_cost)
        self._posture.set_target(self.q_rest)
        self._limits = [ConfigurationLimit(self.model), VelocityLimit(self.model)]
        # The direct backend's constants: pink's limit gain, the velocity bound, the task weights².
        cfg_limit, vel_limit = self._limits
        self._gain_q = cfg_limit.config_limit_gain
        self._v_max = np.full(self.model.nv, np.inf)
        self._v_max[vel_limit.indices] = vel_limit.velocity_limit[vel_limit.indices]
        self._W2_frame = np.array([self.cfg.position_cost] * 3 + [self.cfg.orientation_cost] * 3) ** 2
        self._H_fixed = (self.cfg.damping + self.cfg.posture_cost**2) * np.eye(self.model.nv)
        if self.cfg.backend == "direct" and not (
            self.model.nq == self.model.nv and len(cfg_limit.indices) == self.model.nv
        ):
            raise ValueError(
                "the direct IK backend needs position-limited revolute or prismatic joints "
                "(q ⊖ q' = q − q'); use IKConfig(backend='pink') for this arm"
            )

    @property
    def nq(self) -> int:
        return self.model.nq

    def fk(self, q: np.ndarray) -> np.ndarray:
        """T_base_tcp: (4, 4) pose of the TCP for joint positions q (n,)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        return self.data.oMf[self.tcp_id].homogeneous.copy()

    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """(n, 3) base-frame origins of every moving joint (for clearance checks), metres."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        return np.array([self.data.oMi[i].translation for i in range(1, self.model.njoints)])

    def step(self, q: np.ndarray, T_base_target: np.ndarray, dt_s: float | None = None) -> np.ndarray:
        """One differential-IK step of dt from q (n,) toward the target; returns the next q (n,)."""
        dt = self.cfg.dt_s if dt_s is None else dt_s
        q = np.asarray(q, float)
        target = pin.SE3(T_base_target[:3, :3], T_base_target[:3, 3])
        dq = self._delta_q_pink(q, target, dt) if self.cfg.backend == "pink" else self._delta_q(q, target, dt)
        return np.clip(pin.integrate(self.model, q, dq), self.q_lower, self.q_upper)

    def _delta_q(self, q: np.ndarray, target: pin.SE3, dt: float) -> np.ndarray:
        """pink's QP for one tick, in closed form (joints where q ⊖ q' = q − q'); returns Δq (n,).

        minimise ½‖W(J Δq + e)‖² + ½ c_p²‖Δq + (q − q_rest)‖² + ½ d‖Δq‖² subject to
        max(g(q_min − q), −dt v_max) ≤ Δq ≤ min(g(q_max − q), dt v_max), where e = log6(T_tcp⁻¹ T_target)
        is the TCP's body-frame error twist, J = −Jlog6(T_target⁻¹ T_tcp) J_local its Jacobian,
        W = diag(position cost ×3, orientation cost ×3) and g pink's limit gain.
        """
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        T_tcp = data.oMf[self.tcp_id]
        e = pin.log6(T_tcp.actInv(target)).vector
        J = -pin.Jlog6(target.actInv(T_tcp)) @ pin.getFrameJacobian(model, data, self.tcp_id, pin.ReferenceFrame.LOCAL)
        WJ = self._W2_frame[:, None] * J
        H = J.T @ WJ + self._H_fixed
        c = WJ.T @ e + self.cfg.posture_cost**2 * (q - self.q_rest)
        hi = np.minimum(self._gain_q * (self.q_upper - q), dt * self._v_max)
        lo = np.maximum(self._gain_q * (self.q_lower - q), -dt * self._v_max)
        x, _, exitflag, _ = daqp.solve(H, c, np.zeros((0, model.nv)), hi, lo, np.zeros(model.nv, dtype=np.intc))
        if exitflag <= 0:
            raise IKError(f"the IK QP found no solution (DAQP exit flag {exitflag})")
        return x

    def _delta_q_pink(self, q: np.ndarray, target: pin.SE3, dt: float) -> np.ndarray:
        """pink.solve_ik for one tick (the reference backend); returns Δq (n,)."""
        conf = pink.Configuration(self.model, self.data, q)
        self._frame_task.set_target(target)
        v = pink.solve_ik(
            conf,
            [self._frame_task, self._posture],
            dt,
            solver=self.cfg.solver,
            damping=self.cfg.damping,
            limits=self._limits,
            safety_break=False,
        )
        return v * dt

    @staticmethod
    def pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
        """(position error in metres, rotation error in radians) between two poses."""
        dp = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
        R = T_a[:3, :3].T @ T_b[:3, :3]
        dr = float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
        return dp, dr

    def solve(
        self,
        q0: np.ndarray,
        T_base_target: np.ndarray,
        *,
        tol_m: float = 1e-3,
        tol_rad: float = 1e-2,
        max_iters: int = 400,
    ) -> tuple[np.ndarray, bool]:
        """Iterate :meth:`step` until the TCP reaches the target; returns (q (n,), converged)."""
        q = np.asarray(q0, float)
        for _ in range(max_iters):
            dp, dr = self.pose_error(self.fk(q), T_base_target)
            if dp < tol_m and dr < tol_rad:
                return q, True
            q = self.step(q, T_base_target, dt_s=0.05)
        dp, dr = self.pose_error(self.fk(q), T_base_target)
        return q, bool(dp < tol_m and dr < tol_rad)

    def solve_multi(
        self,
        q0: np.ndarray,
        T_base_target: np.ndarray,
        *,
        n_random: int = 8,
        seed: int = 0,
        tol_m: float = 1e-3,
        tol_rad: float = 1e-2,
    ) -> tuple[np.ndarray, bool]:
        """:meth:`solve` from q0, then from the rest pose, then from random seeds inside the limits.

        Differential IK can stall in a local minimum at a joint limit; restarting elsewhere
        escapes it. Returns the converged solution closest to q0 (or the best failure).
        """
        rng = np.random.default_rng(seed)
        starts = [np.asarray(q0, float), self.q_rest]
        lo = np.where(np.isfinite(self.q_lower), self.q_lower, -np.pi)
        hi = np.where(np.isfinite(self.q_upper), self.q_upper, np.pi)
        starts += [rng.uniform(lo, hi) for _ in range(n_random)]
        best: tuple[float, np.ndarray] | None = None
        for k, start in enumerate(starts):
            q, ok = self.solve(start, T_base_target, tol_m=tol_m, tol_rad=tol_rad)
            if ok:
                cost = float(np.abs(q - q0).max())
                if best is None or cost < best[0]:
                    best = (cost, q)
                if k == 0:
                    break  # the local solution from q0 is the smoothest possible
        if best is None:
            q, _ = self.solve(q0, T_base_target, tol_m=tol_m, tol_rad=tol_rad)
            return q, False
        return best[1], True

    def track(
        self, q0: np.ndarray, T_base_targets: np.ndarray, substeps: int = 2, stride: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Follow a TCP path sampled at the control rate.

        Args:
            q0: (n,) start joint positions.
            T_base_targets: (K, 4, 4) TCP targets, one per control tick.
            substeps: IK steps per solved target (each limited by the joint velocity limits
                over its share of the time).
            stride: solve every ``stride``-th target (and the last), over ``stride`` ticks of
                time, and interpolate the joints linearly between; the error is still measured
                at every tick. 1: every tick.
        Returns:
            q: (K, n) joint positions; err_m: (K,) position error at each tick, metres.
        """
        if stride < 1 or substeps < 1:
            raise ValueError(f"stride and substeps must be ≥ 1, got {stride}, {substeps}")
        T_all = np.asarray(T_base_targets, float)
        K = len(T_all)
        q = np.asarray(q0, float)
        out = np.empty((K, self.nq))
        err = np.empty(K)
        knots = list(range(stride - 1, K, stride))
        if K and (not knots or knots[-1] != K - 1):
            knots.append(K - 1)
        prev = -1
        for k in knots:
            span = k - prev
            q_from = q
            for _ in range(substeps):
                q = self.step(q, T_all[k], dt_s=self.cfg.dt_s * span / substeps)
            w = (np.arange(1, span + 1) / span)[:, None]
            out[prev + 1 : k + 1] = q_from + w * (q - q_from)
            prev = k
        for k in range(K):
            pin.framesForwardKinematics(self.model, self.data, out[k])
            err[k] = np.linalg.norm(self.data.oMf[self.tcp_id].translation - T_all[k, :3, 3])
        return out, err


@functools.cache
def arm_ik(robot: str) -> ArmIK:
    """The IK of ``robot``'s arm (one per robot, shared)."""
    cfg = robot_config(robot)
    return ArmIK(robot_urdf(robot), cfg.arm_joints, cfg.tcp_frame, home_q(robot), np.asarray(cfg.max_vel_rad_s))
