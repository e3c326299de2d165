"""The executor's safety gate: every check a plan must pass before anything moves.

:meth:`SafetyGate.check` runs the rules in order and returns the violations (an empty list:
the plan may run). Each rule is one method, named in :data:`RULES`, and each violation says
which rule, what was found and what is allowed, with the tick and joint where it applies:

| rule | checks |
|---|---|
| schema | a JSON object of format "sadiff-plan" at this build's version, every field well formed, values finite |
| robot | the plan is for this executor's robot and names its joints in order |
| timing | the plan's tick equals the executor's control tick; the plan was marked feasible |
| age | the plan is at most ``max_age_s`` old (and not from the future) |
| start | the first commanded joints are within ``start_tolerance_rad`` of the arm's current joints |
| position | every joint within its URDF limits |
| velocity | finite-difference joint speed within the robot's limits |
| acceleration | finite-difference joint acceleration (at rest before and after) within the robot's limits |
| workspace | the TCP inside the workspace box, base frame |
| collision | the arm, replayed in the executor's own MuJoCo model (robot, table, floor), touches
nothing but the table with its fingers, and no two non-adjacent links come within ``self_clearance_m`` |
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime, timezone

import mujoco
import numpy as np

from sadiff_core.actions.smoothing import acceleration_rad_s2
from sadiff_core.plan import Plan, PlanError

__all__ = ["SafetyConfig", "SafetyGate", "Violation", "RULES"]

RULES = ("schema", "robot", "timing", "age", "start", "position", "velocity", "acceleration", "workspace", "collision")


@dataclass(frozen=True)
class Violation:
    """One broken rule: ``rule`` (one of :data:`RULES`) and a sentence saying what and where."""

    rule: str
    reason: str

    def __str__(self) -> str:
        return f"{self.rule}: {self.reason}"


@dataclass(frozen=True)
class SafetyConfig:
    """Limits of the gate.

    Attributes:
        max_payload_bytes: larger plan messages are refused unread.
        max_age_s: oldest plan accepted (by its ``created_utc``); clock skew up to
            ``max_future_s`` into the future is tolerated.
        start_tolerance_rad: the plan's first joints vs. the arm's current ones.
        velocity_margin, acceleration_margin: fraction of the robot's limits allowed.
        workspace_min_m, workspace_max_m: (3,) the box the TCP must stay in, base frame.
        collision_every: replay every this many ticks for the collision check (and the last).
        finger_penetration_m: the fingers or hand may press into the table this deep (grasping
            a flat object); any contact of another link, or deeper, is a collision.
        self_clearance_m: minimum distance between links that are not neighbours in the chain.
    """

    max_payload_bytes: int = 8 * 2**20
    max_age_s: float = 600.0
    max_future_s: float = 5.0
    start_tolerance_rad: float = 0.05
    velocity_margin: float = 1.0
    acceleration_margin: float = 1.0
    workspace_min_m: tuple[float, float, float] = (-0.2, -0.8, -0.005)
    workspace_max_m: tuple[float, float, float] = (1.0, 0.8, 1.0)
    collision_every: int = 5
    finger_penetration_m: float = 0.005
    self_clearance_m: float = 0.0

    def __post_init__(self) -> None:
        if self.max_payload_bytes <= 0 or self.max_age_s <= 0 or self.collision_every < 1:
            raise ValueError("max_payload_bytes, max_age_s and collision_every must be positive")
        if not all(a < b for a, b in zip(self.workspace_min_m, self.workspace_max_m)):
            raise ValueError(
                f"workspace_min_m {self.workspace_min_m} must lie below workspace_max_m {self.workspace_max_m}"
            )


_HAND_BODIES = ("panda_hand", "panda_leftfinger", "panda_rightfinger")


class SafetyGate:
    """The checks for one robot.

    Args:
        robot: the executor's robot name (``robot.robots.ROBOTS``).
        cfg: limits.
        dt_s: the executor's control tick, seconds.
    """

    def __init__(self, robot: str, cfg: SafetyConfig | None = None, dt_s: float | None = None) -> None:
        from robot.commander import CONTROL_DT_S
        from robot.ik import arm_ik
        from robot.robots import robot_config
        from scenes.workcell import WorkcellConfig, build_workcell

        self.robot = robot_config(robot)
        self.cfg = cfg or SafetyConfig()
        self.dt_s = CONTROL_DT_S if dt_s is None else dt_s
        self.ik = arm_ik(robot)
        self.model = build_workcell(WorkcellConfig(robot=robot)).compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._qadr = np.array([m.joint(n).qposadr[0] for n in self.robot.arm_joints])
        base = m.body_parentid[m.joint(self.robot.arm_joints[0]).bodyid[0]]  # the arm's base link
        if base == 0:
            raise ValueError(f"the {robot} model's first arm joint hangs from the world, not a base link")
        self._robot_bodies = {b for b in range(1, m.nbody) if _descends_from(m, b, base)}
        self._hand_bodies = {
            m.body(n).id for n in _HAND_BODIES if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) >= 0
        }
        self._table = m.geom("table").id
        self._self_pairs = self._non_adjacent_pairs()

    # ------------------------------------------------------------------ entry
    def parse(self, payload: bytes) -> tuple[Plan | None, list[Violation]]:
        """The ``schema`` rule: a plan message → (the plan, []) or (None, [why not])."""
        if len(payload) > self.cfg.max_payload_bytes:
            return None, [
                Violation(
                    "schema",
                    f"the message is {len(payload):,} bytes; at most {self.cfg.max_payload_bytes:,} are accepted",
                )
            ]
        try:
            d = json.loads(payload.decode("utf-8"), parse_constant=_refuse_constant)
        except (UnicodeDecodeError, json.JSONDecodeError, ValueError) as e:
            return None, [Violation("schema", f"the message is not JSON text (UTF-8): {e}")]
        try:
            plan = Plan.from_dict(d)
        except PlanError as e:
            return None, [Violation("schema", str(e))]
        return plan, []

    def check(self, plan: Plan, current_q: np.ndarray | None = None, now: datetime | None = None) -> list[Violation]:
        """Every rule after ``schema``; the first failing rule of each kind is reported.

        ``current_q``: (n,) the arm's joints now (None: the start rule is skipped). ``now``: the
        time to judge the age by (default: the clock).
        """
        robot = self._robot(plan)
        found = [("robot", robot), ("timing", self._timing(plan)), ("age", self._age(plan, now))]
        if not robot:  # joints of another arm would make the kinematic rules meaningless
            q = plan.q_rad
            found += [
                ("start", self._start(q, current_q)),
                ("position", self._position(q)),
                ("velocity", self._velocity(q, plan.dt_s)),
                ("acceleration", self._acceleration(q, plan.dt_s)),
                ("workspace", self._workspace(q)),
                ("collision", self._collision(q)),
            ]
        return [Violation(rule, v) for rule, v in found if v]

    # ------------------------------------------------------------------ rules
    def _robot(self, plan: Plan) -> str | None:
        if plan.robot != self.robot.name:
            return f"the plan is for robot {plan.robot!r}; this executor drives {self.robot.name!r}"
        if list(plan.joint_names) != list(self.robot.arm_joints):
            return f"the plan's joints {plan.joint_names} are not this arm's {list(self.robot.arm_joints)}"
        return None

    def _timing(self, plan: Plan) -> str | None:
        if abs(plan.dt_s - self.dt_s) > 1e-9:
            return f"the plan's tick is {plan.dt_s} s; this executor commands every {self.dt_s} s"
        if not plan.feasible:
            return "the planner marked the plan unexecutable: " + "; ".join(plan.problems or ["no reason given"])
        return None

    def _age(self, plan: Plan, now: datetime | None) -> str | None:
        try:
            created = datetime.fromisoformat(plan.created_utc)
        except (TypeError, ValueError):
            return f"created_utc {plan.created_utc!r} is not an ISO time"
        if created.tzinfo is None:
            created = created.replace(tzinfo=timezone.utc)
        age = ((now or datetime.now(timezone.utc)) - created).total_seconds()
        if age > self.cfg.max_age_s:
            return f"the plan is {age:.0f} s old; at most {self.cfg.max_age_s:.0f} s are accepted"
        if age < -self.cfg.max_future_s:
            return f"the plan was created {-age:.0f} s in the future (clock skew over {self.cfg.max_future_s:.0f} s)"
        return None

    def _start(self, q: np.ndarray, current_q: np.ndarray | None) -> str | None:
        if current_q is None or not len(q):
            return None
        d = np.abs(q[0] - np.asarray(current_q, float))
        j = int(np.argmax(d))
        if d[j] > self.cfg.start_tolerance_rad:
            return (
                f"the plan starts {d[j]:.3f} rad from the arm's current position at {self.robot.arm_joints[j]} "
                f"(at most {self.cfg.start_tolerance_rad} rad)"
            )
        return None

    def _position(self, q: np.ndarray) -> str | None:
        lo, hi = self.ik.q_lower, self.ik.q_upper
        bad = (q < lo - 1e-9) | (q > hi + 1e-9)
        if bad.any():
            k, j = map(int, np.argwhere(bad)[0])
            return (
                f"{self.robot.arm_joints[j]} at {q[k, j]:.3f} rad at tick {k}, outside its limits "
                f"[{lo[j]:.3f}, {hi[j]:.3f}]"
            )
        return None

    def _velocity(self, q: np.ndarray, dt_s: float) -> str | None:
        if len(q) < 2:
            return None
        v = np.abs(np.diff(q, axis=0)) / dt_s
        lim = self.cfg.velocity_margin * np.asarray(self.robot.max_vel_rad_s)
        return _worst(v / lim, v, lim, self.robot.arm_joints, "rad/s", "speed")

    def _acceleration(self, q: np.ndarray, dt_s: float) -> str | None:
        a = np.abs(acceleration_rad_s2(q, dt_s))
        lim = self.cfg.acceleration_margin * np.asarray(self.robot.max_acc_rad_s2)
        return _worst(a / lim, a, lim, self.robot.arm_joints, "rad/s²", "acceleration")

    def _workspace(self, q: np.ndarray) -> str | None:
        lo, hi = np.asarray(self.cfg.workspace_min_m), np.asarray(self.cfg.workspace_max_m)
        for k in range(len(q)):
            p = self.ik.fk(q[k])[:3, 3]
            if np.any(p < lo) or np.any(p > hi):
                return (
                    f"the TCP reaches ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m at tick {k}, outside the workspace "
                    f"{_xyz(lo)} … {_xyz(hi)} m"
                )
        return None

    def _collision(self, q: np.ndarray) -> str | None:
        m, d = self.model, self.data
        ticks = list(range(0, len(q), self.cfg.collision_every))
        if len(q) and ticks[-1] != len(q) - 1:
            ticks.append(len(q) - 1)
        for k in ticks:
            d.qpos[self._qadr] = q[k]
            mujoco.mj_forward(m, d)
            for c in d.contact[: d.ncon]:
                b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
                robot_side = [b for b in (b1, b2) if b in self._robot_bodies]
                if len(robot_side) != 1:
                    continue
                other = c.geom2 if b1 in self._robot_bodies else c.geom1
                if (
                    robot_side[0] in self._hand_bodies
                    and other == self._table
                    and c.dist > -self.cfg.finger_penetration_m
                ):
                    continue
                return (
                    f"{m.body(robot_side[0]).name} touches {m.geom(other).name or 'the world'} at tick {k} "
                    f"({-c.dist * 1000:.1f} mm deep)"
                )
            for g1, g2 in self._self_pairs:
                dist = mujoco.mj_geomDistance(m, d, g1, g2, 0.05, None)
                if dist < self.cfg.self_clearance_m:
                    return (
                        f"{m.body(m.geom_bodyid[g1]).name} and {m.body(m.geom_bodyid[g2]).name} collide at tick {k} "
                        f"({dist * 1000:.1f} mm apart)"
                    )
        return None

    # ------------------------------------------------------------------ model
    def _non_adjacent_pairs(self) -> list[tuple[int, int]]:
        """Geom pairs of robot links two or more joints apart that are clear at the ready pose
        (pairs in contact there, like a link and its grandparent's shell, are allowed: the
        usual allowed-collision matrix)."""
        m, d = self.model, self.data
        d.qpos[self._qadr] = self.robot.home_q_rad
        mujoco.mj_forward(m, d)
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in self._robot_bodies]
        depth = {b: _chain_depth(m, b) for b in self._robot_bodies}
        pairs = []
        for i, g1 in enumerate(geoms):
            for g2 in geoms[i + 1 :]:
                b1, b2 = m.geom_bodyid[g1], m.geom_bodyid[g2]
                if b1 == b2 or abs(depth[b1] - depth[b2]) < 2 or {b1, b2} <= self._hand_bodies:
                    continue
                if mujoco.mj_geomDistance(m, d, g1, g2, 0.05, None) > 0.01:
                    pairs.append((g1, g2))
        return pairs


def _descends_from(m: mujoco.MjModel, b: int, ancestor: int) -> bool:
    while b > 0:
        if b == ancestor:
            return True
        b = m.body_parentid[b]
    return False


def _chain_depth(m: mujoco.MjModel, b: int) -> int:
    n = 0
    while b > 0:
        b, n = m.body_parentid[b], n + 1
    return n


def _worst(ratio: np.ndarray, value: np.ndarray, limit: np.ndarray, joints, unit: str, what: str) -> str | None:
    if not ratio.size or ratio.max() <= 1.0:
        return None
    k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    return (
        f"{joints[j]} {what} {value[k, j]:.2f} {unit} at tick {k}, over its limit {limit[j]:.2f} {unit} "
        f"({int((ratio > 1).sum())} tick-joint values over)"
    )


def _xyz(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in p) + ")"


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a number JSON allows")
