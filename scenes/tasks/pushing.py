"""Skill ``pushing``: push an object across the table onto a marked goal, never lifting it.

The goal is a flat visual marker (a coloured disc, category ``"target"``: it collides with
nothing, but renders and segments, so the detector boxes it). Per seed the object's pose,
the goal 12–25 cm away from it, and the push direction are drawn so that the contact point
behind the object is reachable with the hand pointing down; the push corridor (from there to
the goal) is occupied in the :class:`~scenes.task.Placer`, so the distractors added afterwards
keep clear of it.

Success: at the end the object's centre lies within 3 cm (xy) of the goal's centre, and
over the whole episode the object was never lifted by more than 1 cm above where it rested
after the reset, nor tipped by more than 30° (:class:`LiftTracker`, updated every control
tick).

Oracle (privileged state: the object's and the goal's poses): close the gripper, come down
3 cm behind the object on the far side from the goal, and push with the closed fingertips
(a 3 cm wide flat face, 3 mm above the table) in a closed loop. The fingertips are
symmetric under a half turn, so two hand yaws push alike; an IK dry run of the transit, the
descent and the straight push picks the one that tracks and leaves the wrist room to turn.
Every tick the face slides sideways to stay centred behind the object and turns toward the
object's bearing to the goal, corrected by the measured slip (a box touched at a corner
travels a few degrees off the face normal); it slows down near the goal, where the object
stops with the face. If the object slips off the face or the goal falls far to its side,
the hand backs off, lifts and comes down behind the object again (at most three pushes;
none once the object is within 2 cm, none whose dry run says the contact point is out of
reach). The hand ends high above the object, out of the camera's line of sight to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from robot.commander import CONTROL_DT_S
from robot.grasps import FACE_HALF_M, FACE_HALF_WIDTH_M, HAND_ABOVE_TCP_M, TIP_BELOW_TCP_M, TIP_CLEARANCE_M
from robot.motion import face_yaws, pose, top_down
from scenes import objects as O
from scenes.objects import SceneObject
from scenes.task import Episode, Layout, Placer, Task, quat_to_mat
from scenes.tasks.common import (
    INSTANCE_COLOURS,
    TRAIN_COLOURS,
    Choice,
    RoleChoices,
    build,
    checked_move,
    draw_colour,
    draw_size,
    pick_template,
)

__all__ = [
    "SUCCESS_RADIUS_M",
    "MAX_LIFT_M",
    "MAX_TILT_RAD",
    "LiftTracker",
    "PushingConfig",
    "PushingTask",
    "support_distance",
    "TASKS",
]

SUCCESS_RADIUS_M = 0.03
"""Largest xy distance of the object's centre from the goal's centre at the end."""
MAX_LIFT_M = 0.01
"""Largest rise of the object's centre above its rest height at any tick."""
MAX_TILT_RAD = np.deg2rad(30.0)
"""Largest tilt of the object's up axis from the vertical at any tick (a tip-over exceeds it)."""

WORKSPACE_X_M = (0.33, 0.72)
WORKSPACE_Y_M = (-0.32, 0.32)
"""Where the object and the goal lie (the Panda's ready TCP is at about (0.46, 0, 0.40))."""
REACH_M = (0.3, 0.76)
"""Distance from the base within which the downward-pointing hand reaches the table (both robots)."""
PUSH_DISTANCE_M = (0.12, 0.25)
"""Distance from the object to the goal."""

TURN_RATE_RAD_S = 1.0
"""How fast the oracle's face turns toward the goal's bearing, rad/s."""
WRIST_MARGIN_RAD = 1.0
"""A push plan whose wrist stays this far from its limits is taken without trying the other yaw."""
MAX_SLIP_RAD = 0.35
SLIP_FILTER = 0.05
"""Largest slip angle the oracle compensates, rad; its filter's weight per tick (τ ≈ 0.2 s)."""
SLOWDOWN_PER_S = 1.0
"""Near the goal the face advances at this gain × the distance left (at most the push speed), 1/s."""
LATERAL_GAIN_PER_S = 3.0
"""How fast the oracle's face slides sideways toward the point centred behind the object, 1/s."""
NEAR_GOAL_M = 0.015
"""Within this distance of the goal a push that would have to turn its face far stops instead."""
GOOD_ENOUGH_M = 0.02
"""The oracle pushes no more once the object's centre is this close to the goal's (2/3 of the tolerance)."""
MAX_PLAN_ERROR_M = 0.005
"""A re-push whose IK dry run misses by more than this is not tried (the contact point is out of reach)."""
CORRIDOR_RADIUS_M = 0.08
"""Half width of the corridor kept free of distractors (the hand is wider than the object)."""

TEMPLATES = (
    "push the {obj} to the {goal}",
    "slide the {obj} onto the {goal}",
    "push the {obj} onto the {goal}",
    "shove the {obj} over to the {goal}",
    "push the {obj} until it is on the {goal}",
)


@dataclass
class LiftTracker:
    """How far an object has risen and tilted since the reset (updated once per control tick).

    Attributes:
        z0_m: the object centre's rest height after the reset, metres.
        max_lift_m: largest ``z − z0_m`` seen so far, metres.
        max_tilt_rad: largest angle between the object's local z axis and the world z axis.
        ticks: number of updates.
    """

    z0_m: float
    max_lift_m: float = 0.0
    max_tilt_rad: float = 0.0
    ticks: int = 0

    def update(self, pos_m: np.ndarray, quat_wxyz: np.ndarray) -> None:
        """Fold in one pose: ``pos_m`` (3,) world position, ``quat_wxyz`` (4,) orientation."""
        up = quat_to_mat(np.asarray(quat_wxyz, float))[:, 2]
        tilt = float(np.arccos(np.clip(up[2], -1.0, 1.0)))
        self.max_lift_m = max(self.max_lift_m, float(pos_m[2]) - self.z0_m)
        self.max_tilt_rad = max(self.max_tilt_rad, tilt)
        self.ticks += 1

    @property
    def ok(self) -> bool:
        """Whether the object was never lifted above :data:`MAX_LIFT_M` nor tipped past :data:`MAX_TILT_RAD`."""
        return self.max_lift_m <= MAX_LIFT_M and self.max_tilt_rad <= MAX_TILT_RAD


@dataclass(frozen=True)
class PushingConfig:
    """A pushing task: what is pushed, onto which goal marker.

    Attributes:
        name: task id.
        obj: the pushed object per variant (shape ``"box"``: half extents; ``"cylinder"``:
            (radius, half height, 0)); it must be lower than the pushing palm.
        goal: the goal marker per variant (shape ``"cylinder"``: (radius, half thickness, 0));
            the instruction calls it by its category or one of its synonyms.
        templates: instruction templates with ``{obj}`` and ``{goal}`` phrases.
        push_speed_m_s: the oracle's pushing speed far from the goal.
    """

    name: str
    obj: RoleChoices
    goal: RoleChoices
    templates: tuple[str, ...] = TEMPLATES
    push_speed_m_s: float = 0.07

    def __post_init__(self) -> None:
        for c in (self.obj.train, self.obj.instance, self.obj.category):
            if c.shape not in ("box", "cylinder"):
                raise ValueError(f"{self.name}: pushed objects are boxes or cylinders, got {c.shape!r}")
            top = 2 * (c.size_hi[2] if c.shape == "box" else c.size_hi[1])
            if top > TIP_CLEARANCE_M + TIP_BELOW_TCP_M + HAND_ABOVE_TCP_M - 0.005:
                raise ValueError(f"{self.name}: a {c.category} up to {top:.3f} m tall would meet the pushing palm")
        for c in (self.goal.train, self.goal.instance, self.goal.category):
            if c.shape != "cylinder":
                raise ValueError(f"{self.name}: the goal marker is a disc (shape 'cylinder'), got {c.shape!r}")
        if not self.templates:
            raise ValueError(f"{self.name}: needs at least one instruction template")
        if not 0.01 <= self.push_speed_m_s <= 0.2:
            raise ValueError(f"{self.name}: push_speed_m_s must lie in [0.01, 0.2], got {self.push_speed_m_s}")


def support_distance(obj: SceneObject, yaw_rad: float, direction: np.ndarray) -> float:
    """How far ``obj``'s footprint reaches from its centre along the unit xy ``direction``, metres.

    A box of half extents (hx, hy) at yaw ψ reaches hx·|d·e_x| + hy·|d·e_y|; a disc its radius.
    """
    if obj.extra.get("shape") == "cylinder":
        return float(obj.size_m[0])
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    d = np.asarray(direction, float)
    return float(obj.size_m[0] * abs(d[0] * c + d[1] * s) + obj.size_m[1] * abs(-d[0] * s + d[1] * c))


def _yaw_of(ep: Episode, body: str) -> float:
    R = ep.body_pose(body)[:3, :3]
    return float(np.arctan2(R[1, 0], R[0, 0]))


def _reachable(xy: np.ndarray) -> bool:
    r = float(np.hypot(xy[0], xy[1]))
    return REACH_M[0] <= r <= REACH_M[1] and xy[0] >= 0.2


def _inside(xy: np.ndarray, margin_m: float = 0.0) -> bool:
    return (
        WORKSPACE_X_M[0] + margin_m <= xy[0] <= WORKSPACE_X_M[1] - margin_m
        and WORKSPACE_Y_M[0] + margin_m <= xy[1] <= WORKSPACE_Y_M[1] - margin_m
    )


@dataclass
class _PushState:
    """What one push stroke ended with (for the oracle's retry decision)."""

    reached: bool
    reason: str
    heading_rad: float
    extra: dict = field(default_factory=dict)


class PushingTask(Task):
    skill = "pushing"
    horizon_s = 20.0

    def __init__(self, cfg: PushingConfig) -> None:
        self.cfg = cfg
        self.name = cfg.name

    # ------------------------------------------------------------ scene
    def populate(self, spec, rng, variant, placer: Placer) -> Layout:
        oc, gc = self.cfg.obj.pick(variant), self.cfg.goal.pick(variant)
        o_size, g_size = draw_size(oc, rng), draw_size(gc, rng)
        g_colour = draw_colour(gc, rng)
        o_colour = draw_colour(oc, rng, exclude={g_colour})
        o_yaw = float(rng.uniform(-np.pi, np.pi))
        half = (o_size[0], o_size[0]) if oc.shape == "cylinder" else (o_size[0], o_size[1])
        r_obj = float(half[0]) if oc.shape == "cylinder" else float(np.hypot(*half))
        for _ in range(500):
            o_xy = rng.uniform([WORKSPACE_X_M[0], WORKSPACE_Y_M[0]], [WORKSPACE_X_M[1], WORKSPACE_Y_M[1]])
            heading = float(rng.uniform(-np.pi, np.pi))
            u = np.array([np.cos(heading), np.sin(heading)])
            g_xy = o_xy + float(rng.uniform(*PUSH_DISTANCE_M)) * u
            start = o_xy - u * (r_obj + FACE_HALF_M + 0.03)
            # The object must stay clear of the table edge of the workspace, the goal inside it,
            # and the whole stroke within the hand's reach.
            stroke = [start + t * (g_xy - start) for t in np.linspace(0.0, 1.0, 6)]
            if not (_inside(o_xy, 0.0) and _inside(g_xy) and all(_reachable(p) for p in stroke)):
                continue
            if not _inside(o_xy, min(r_obj, 0.05) * 0.5):
                continue
            break
        else:
            raise RuntimeError(f"{self.name}: could not draw an object pose and a goal")
        # The corridor the object and the hand sweep: from behind the object to past the goal.
        length = float(np.linalg.norm(g_xy - start))
        for s in np.linspace(0.0, length, max(2, int(np.ceil(length / 0.03)) + 1)):
            placer.occupy(start + s / length * (g_xy - start), max(CORRIDOR_RADIUS_M, r_obj + 0.01))
        goal = SceneObject(
            name="goal",
            category=gc.category,
            colour=g_colour,
            body="goal",
            role="goal",
            synonyms=gc.synonyms,
            size_m=(float(g_size[0]), float(g_size[0]), float(g_size[1])),
            extra={"shape": "marker"},
        )
        O.add_marker(spec, "goal", (g_xy[0], g_xy[1], g_size[1]), 0.0, goal.size_m, O.COLOURS[g_colour])
        obj = build(spec, "obj", "source", oc, o_size, o_colour, o_xy, o_yaw)
        # Wood on wood: the table's friction (0.6) governs the sliding; the fingers keep their own.
        spec.geom("obj_g").friction = [0.6, 0.005, 0.0001]
        params = {
            "goal_xy_m": [float(v) for v in g_xy],
            "obj_xy_m": [float(v) for v in o_xy],
            "push_start_xy_m": [float(v) for v in start],
            "corridor_radius_m": max(CORRIDOR_RADIUS_M, r_obj + 0.01),
        }
        return Layout(objects=[obj, goal], target="obj", params=params)

    @property
    def templates(self) -> tuple[str, ...]:
        return self.cfg.templates

    def instruction(self, layout: Layout, rng) -> str:
        obj, goal = layout.objects[0], layout.objects[1]
        nouns = (goal.category, *goal.synonyms)
        goal_phrase = f"{goal.colour} {nouns[int(rng.integers(len(nouns)))]}"
        return pick_template(rng, self.cfg.templates).format(obj=obj.phrase, goal=goal_phrase)

    # ------------------------------------------------------------ verdict
    def on_reset(self, ep: Episode) -> None:
        ep.lift_tracker = LiftTracker(z0_m=float(ep.body_pose(ep.objects["obj"].body)[2, 3]))

    def on_tick(self, ep: Episode) -> None:
        b = ep.model.body(ep.objects["obj"].body).id
        ep.lift_tracker.update(ep.data.xpos[b], ep.data.xquat[b])

    @staticmethod
    def goal_distance(ep: Episode) -> float:
        """xy distance of the object's centre from the goal's centre, metres."""
        return float(np.linalg.norm(ep.body_pose("obj")[:2, 3] - ep.body_pose("goal")[:2, 3]))

    def progress(self, ep: Episode) -> dict:
        tr: LiftTracker = ep.lift_tracker
        return {
            "goal_distance_m": self.goal_distance(ep),
            "max_lift_m": tr.max_lift_m,
            "max_tilt_deg": float(np.rad2deg(tr.max_tilt_rad)),
        }

    def success(self, ep: Episode) -> bool:
        return bool(self.goal_distance(ep) <= SUCCESS_RADIUS_M and ep.lift_tracker.ok)

    # ------------------------------------------------------------ oracle
    def push_height_m(self) -> float:
        """TCP height while pushing: the fingertips :data:`TIP_CLEARANCE_M` above the table."""
        return TIP_BELOW_TCP_M + TIP_CLEARANCE_M

    def approach(
        self, ep: Episode, obj: SceneObject, goal_xy: np.ndarray, gap_m: float = 0.03, max_error_m: float | None = None
    ) -> tuple[float, float] | None:
        """Come down ``gap_m`` behind ``obj`` (seen from the goal), the face toward the goal.

        The fingertips are symmetric under a half turn, so two hand yaws push alike; an IK dry
        run (no physics) of the transit, the descent and the straight push to the goal picks
        the one whose wrist stays inside its range all the way.

        Returns (heading, flip): the push direction's angle, and the half turn (0 or ±π) the
        hand's yaw differs from it by; or None, without moving, if ``max_error_m`` is given and
        neither yaw's dry run tracks within it.
        """
        T_obj = ep.body_pose(obj.body)
        o = T_obj[:2, 3]
        dist = max(float(np.linalg.norm(goal_xy - o)), 1e-9)
        u = (goal_xy - o) / dist
        c = support_distance(obj, _yaw_of(ep, obj.body), -u) + FACE_HALF_M
        start = o - u * (c + gap_m)
        heading = float(np.arctan2(u[1], u[0]))
        top = T_obj[2, 3] + obj.size_m[2]
        z_above = max(top + TIP_BELOW_TCP_M + 0.04, 0.08)
        z_push = self.push_height_m()
        T_now = ep.commanded_tcp()
        travel = float(np.linalg.norm(T_now[:2, 3] - start)) + abs(T_now[2, 3] - z_above)
        plans = []
        for yaw in face_yaws(heading):
            R = top_down(yaw)
            T_above, T_down = pose(R, [*start, z_above]), pose(R, [*start, z_push])
            # The dry run: converged IK (cheaper than tracking every tick) at the pre-push pose,
            # the contact pose and along the straight push, each solved from the one before,
            # so the solutions stay on one branch as the tracking IK would.
            q, ok = ep.ik.solve(ep.q_cmd, T_above)
            e, wrist = 0.0, []
            for s_m in [None, *np.linspace(0.0, dist + gap_m, 5)[1:]]:
                T = T_down if s_m is None else pose(R, [*(start + u * s_m), z_push])
                q, _ = ep.ik.solve(q, T)
                e = max(e, ep.ik.pose_error(ep.ik.fk(q), T)[0])
                wrist.append(q[-1])
            # The face turns toward the goal while pushing: keep the wrist (the last joint,
            # which turns the hand about the TCP z axis) far from its limits.
            wrist = np.asarray(wrist)
            margin = float(min((wrist - ep.ik.q_lower[-1]).min(), (ep.ik.q_upper[-1] - wrist).min()))
            plans.append((e, margin, yaw, T_above, T_down))
            if e < 0.002 and margin > WRIST_MARGIN_RAD:
                break
        tracked = [p for p in plans if p[0] < 0.002]
        best = max(tracked, key=lambda p: p[1]) if tracked else min(plans, key=lambda p: p[0])
        e, _, yaw, T_above, T_down = best
        if max_error_m is not None and e > max_error_m:
            return None
        checked_move(ep, T_above, 0.6 + travel / 0.3)
        checked_move(ep, T_down, 0.7)
        return heading, yaw - heading

    def push(
        self,
        ep: Episode,
        obj: SceneObject,
        goal_xy: np.ndarray,
        heading: float,
        flip: float,
        max_s: float = 8.0,
        tol_m: float = 0.006,
    ) -> _PushState:
        """Closed-loop push from the current pose until the object's centre is within ``tol_m`` of the goal.

        Each tick the face (normal n, angle ``heading``) advances along n at the push speed,
        slowing near the goal, and slides across n toward the point centred behind the object.
        It steers toward the object's bearing to the goal plus the slip angle: a box touched at
        a corner travels a few degrees off the face normal, so the face aims that much to the
        other side. The slip is the angle from the object's direction of travel over the last
        0.1 s to the face normal, low-pass filtered and clipped to :data:`MAX_SLIP_RAD`; the
        face turns at up to :data:`TURN_RATE_RAD_S`. Gives up when the object has slipped off
        the face or the goal has fallen far to the side of the face.
        """
        z = self.push_height_m()
        p = ep.commanded_tcp()[:2, 3].copy()
        v_max = self.cfg.push_speed_m_s
        history = [ep.body_pose(obj.body)[:2, 3].copy()]
        lag = int(round(0.1 / CONTROL_DT_S))
        slip = 0.0  # filtered angle from the object's direction of travel to the face normal
        for _ in range(int(round(max_s / CONTROL_DT_S))):
            o = ep.body_pose(obj.body)[:2, 3].copy()
            history.append(o)
            e = goal_xy - o
            dist = float(np.linalg.norm(e))
            if dist < tol_m:
                return _PushState(True, "reached", heading)
            to_goal = float(np.arctan2(e[1], e[0]))
            off = float(np.angle(np.exp(1j * (to_goal - heading))))
            if abs(off) > 0.8:
                # Within a couple of centimetres the bearing to the goal swings with any
                # sideways offset: stop there rather than turn the face around.
                if dist < NEAR_GOAL_M:
                    return _PushState(True, "near the goal", heading, {"turn_rad": off})
                return _PushState(False, "goal behind the face", heading, {"turn_rad": off})
            moved = o - history[max(0, len(history) - 1 - lag)]
            if float(np.linalg.norm(moved)) > 0.002:
                slip_now = float(np.angle(np.exp(1j * (heading - np.arctan2(moved[1], moved[0])))))
                slip += SLIP_FILTER * (float(np.clip(slip_now, -MAX_SLIP_RAD, MAX_SLIP_RAD)) - slip)
            # Close to the goal the bearing is noise: hold the face.
            turn = float(np.angle(np.exp(1j * (to_goal + slip - heading)))) if dist > NEAR_GOAL_M else 0.0
            heading += float(np.clip(turn, -TURN_RATE_RAD_S * CONTROL_DT_S, TURN_RATE_RAD_S * CONTROL_DT_S))
            n = np.array([np.cos(heading), np.sin(heading)])
            c = support_distance(obj, _yaw_of(ep, obj.body), -n) + FACE_HALF_M
            d = (o - n * c) - p
            along = float(d @ n)
            lateral = d - along * n
            # The face keeps the object while it touches the object's near side: a disc's
            # nearest point lies on the face, a box's near edge stretches across it.
            perp = np.array([-n[1], n[0]])
            keep = FACE_HALF_WIDTH_M + 0.012
            if obj.extra.get("shape") == "box":
                keep = max(keep, support_distance(obj, _yaw_of(ep, obj.body), perp) - 0.02)
            if float(np.linalg.norm(lateral)) > keep and along < 0.01:
                return _PushState(
                    False, "object slipped off the face", heading, {"lateral_m": float(np.linalg.norm(lateral))}
                )
            # Slow down near the goal: the object stops with the face (quasi-static sliding).
            v = float(np.clip(SLOWDOWN_PER_S * (e @ n), 0.01, v_max))
            step = n * v * CONTROL_DT_S
            step += LATERAL_GAIN_PER_S * CONTROL_DT_S * lateral
            p = p + step
            if ep.follow(pose(top_down(heading + flip), [p[0], p[1], z])[None]) > 0.01:
                return _PushState(False, "the arm cannot follow the face", heading)
        return _PushState(False, "timed out", heading)

    def retreat(self, ep: Episode, heading: float, back_m: float = 0.02, up_m: float = 0.07) -> None:
        """Back the face off the object (against the push ``heading``), then lift."""
        T = ep.commanded_tcp()
        T1 = T.copy()
        T1[:2, 3] -= back_m * np.array([np.cos(heading), np.sin(heading)])
        checked_move(ep, T1, 0.4)
        T2 = T1.copy()
        T2[2, 3] += up_m
        checked_move(ep, T2, 0.6)

    def oracle(self, ep: Episode) -> None:
        obj = ep.objects["obj"]
        goal_xy = ep.body_pose("goal")[:2, 3].copy()
        ep.grip_cmd = 0.0  # the gripper closes on the way: the fingertips form the pushing face
        for k in range(3):
            if self.goal_distance(ep) < GOOD_ENOUGH_M:
                break
            plan = self.approach(ep, obj, goal_xy, max_error_m=None if k == 0 else MAX_PLAN_ERROR_M)
            if plan is None:
                break
            heading, flip = plan
            state = self.push(ep, obj, goal_xy, heading, flip)
            ep.wait(0.2)
            self.retreat(ep, state.heading_rad)
        # Up and out of the camera's line of sight to the object (the camera looks from the front).
        T = ep.commanded_tcp()
        T[2, 3] = 0.25
        ep.move_to(T, 1.0)
        ep.wait(0.3)


def _c(category, shape, lo, hi, colours=TRAIN_COLOURS, synonyms=(), mass=0.2) -> Choice:
    return Choice(category, shape, lo, hi, colours=colours, synonyms=synonyms, mass_kg=mass)


GOAL_COLOURS = ("green", "blue", "red", "yellow", "white", "black")
GOAL = RoleChoices(
    train=_c("target", "cylinder", (0.035, 0.001, 0), (0.045, 0.001, 0), GOAL_COLOURS, ("goal", "spot", "marker")),
    instance=_c(
        "target",
        "cylinder",
        (0.03, 0.001, 0),
        (0.05, 0.001, 0),
        ("purple", "orange", "cyan", "pink"),
        ("goal", "spot", "marker"),
    ),
    category=_c("target", "cylinder", (0.035, 0.001, 0), (0.045, 0.001, 0), GOAL_COLOURS, ("goal", "spot", "marker")),
)
PUCK = RoleChoices(
    train=_c("puck", "cylinder", (0.03, 0.01, 0), (0.04, 0.014, 0), mass=0.15),
    instance=_c("puck", "cylinder", (0.042, 0.008, 0), (0.048, 0.01, 0), INSTANCE_COLOURS, mass=0.15),
    category=_c(
        "coaster", "cylinder", (0.045, 0.006, 0), (0.05, 0.007, 0), ("brown", "beige", "white", "black"), mass=0.08
    ),
)
BOOK = RoleChoices(
    train=_c("book", "box", (0.055, 0.075, 0.012), (0.065, 0.09, 0.016), mass=0.3),
    instance=_c("book", "box", (0.045, 0.06, 0.018), (0.05, 0.065, 0.021), INSTANCE_COLOURS, mass=0.3),
    category=_c(
        "tablet", "box", (0.065, 0.09, 0.006), (0.07, 0.1, 0.007), ("black", "white", "silver", "grey"), mass=0.3
    ),
)
BRICK = RoleChoices(
    train=_c(
        "brick",
        "box",
        (0.025, 0.055, 0.018),
        (0.03, 0.065, 0.022),
        ("red", "orange", "brown", "grey", "yellow"),
        mass=0.4,
    ),
    instance=_c(
        "brick", "box", (0.02, 0.07, 0.015), (0.023, 0.08, 0.018), ("purple", "cyan", "navy", "pink"), mass=0.35
    ),
    category=_c(
        "carton",
        "box",
        (0.032, 0.06, 0.02),
        (0.036, 0.07, 0.022),
        ("white", "beige", "blue", "green"),
        synonyms=("box",),
        mass=0.2,
    ),
)

TASKS = [
    PushingTask(PushingConfig("push_puck", PUCK, GOAL)),
    PushingTask(PushingConfig("push_book", BOOK, GOAL)),
    PushingTask(PushingConfig("push_brick", BRICK, GOAL)),
]
