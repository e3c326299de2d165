"""Pieces the opening skills share: fixture choices, a pose facing the robot, handle grasps.

An articulated fixture (cabinet, microwave, chest, …) is a static carcass plus one moving
part (drawer, door, lid) on a joint. The episode names them as two objects: the fixture
(role ``"fixture"``, rooted at the carcass body) and the part (role ``"source"``, rooted at
the part's body ``fixture_part`` with joint ``fixture_joint``); the part is the layout's
target, so segmentation, boxes and flow follow it.

Success of every opening task: the part's joint stands at ≥ 60 % of its range at the end
(fixtures are static bodies, so they cannot be knocked over).

Handle grasps follow the Panda hand's frame (``robot.motion``): TCP z is the approach
direction, TCP y the direction the fingers close along. The Panda cannot point its hand
horizontally at table-top heights (its wrist joint 6 would leave its range), so handles on
vertical faces are approached from the front and above, tilted down by ``tilt_rad``.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from robot.commander import CONTROL_DT_S
from robot.grasps import (
    grasp_handle,
    plan_grasp,
    release_and_retreat,
)
from robot.motion import arc_path, linear_path
from scenes.objects import SceneObject
from scenes.task import Episode, Layout, Placer, Task
from scenes.tasks.common import RoleChoices, pick_template

__all__ = [
    "FIXTURE",
    "PART",
    "SUCCESS_FRACTION",
    "FixtureChoice",
    "OpeningConfig",
    "OpeningTask",
    "place_facing_robot",
    "draw_options",
    "joint_fraction",
    "joint_line",
    "bar_pose",
    "slide_path",
    "hinge_arc_path",
    "open_part",
]

FIXTURE, PART = "fixture", "part"
"""Object keys (and the fixture's body name; the part's body is ``fixture_part``)."""
SUCCESS_FRACTION = 0.6
"""Fraction of the joint range the part must be opened to."""
YAW_MAX_RAD = np.deg2rad(25.0)
"""Largest yaw of a fixture's front normal away from the robot's x axis."""
TABLE_X_MAX_M = 0.74
TABLE_Y_MAX_M = 0.6
"""Where a carcass may reach: the workcell's table ends at x = 0.75 m and |y| = 0.7 m."""


@dataclass(frozen=True)
class FixtureChoice:
    """One way to make an articulated fixture (a ``RoleChoices`` entry).

    Attributes:
        category: noun of the fixture (``"cabinet"``).
        part: noun of its moving part (``"drawer"``, ``"door"``, ``"lid"``).
        half_lo, half_hi: (3,) bounds of the carcass half extents (depth x, width y,
            height z, in the fixture frame whose −x face is the front), metres.
        colours: colour words of the carcass.
        part_colours: colour words of the part; empty: the part has the carcass colour.
        handle_colours: colour words of the handle.
        synonyms, part_synonyms: other nouns for the fixture and the part.
        options: builder keywords: a number is passed as is, a (lo, hi) pair is drawn
            uniformly per episode.
    """

    category: str
    part: str
    half_lo: tuple[float, float, float]
    half_hi: tuple[float, float, float]
    colours: tuple[str, ...]
    part_colours: tuple[str, ...] = ()
    handle_colours: tuple[str, ...] = ("silver", "black")
    synonyms: tuple[str, ...] = ()
    part_synonyms: tuple[str, ...] = ()
    options: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if any(lo > hi for lo, hi in zip(self.half_lo, self.half_hi)):
            raise ValueError(f"{self.category}: half_lo must not exceed half_hi, got {self.half_lo} > {self.half_hi}")
        if not self.colours:
            raise ValueError(f"{self.category}: needs at least one colour")


@dataclass(frozen=True)
class OpeningConfig:
    """An opening task: which fixture, how the instruction reads, how far the oracle opens.

    Attributes:
        name: task id.
        kind: the fixture builder (per skill module).
        fixture: fixture choices per variant.
        templates: instruction templates with ``{fixture}`` (the fixture's phrase, e.g.
            ``"white cabinet"``) and ``{part}`` (the part's noun).
        open_frac: fraction of the joint range the oracle opens the part to.
    """

    name: str
    kind: str
    fixture: RoleChoices
    templates: tuple[str, ...]
    open_frac: float = 0.9

    def __post_init__(self) -> None:
        if not SUCCESS_FRACTION < self.open_frac <= 1.0:
            raise ValueError(f"open_frac must lie in ({SUCCESS_FRACTION}, 1], got {self.open_frac}")
        if not self.templates:
            raise ValueError(f"{self.name}: needs at least one instruction template")


def draw_options(choice: FixtureChoice, rng: np.random.Generator) -> dict:
    """The builder keywords of one episode (pairs drawn uniformly, in sorted key order)."""
    out = {}
    for key in sorted(choice.options):
        v = choice.options[key]
        out[key] = float(rng.uniform(*v)) if isinstance(v, tuple) else v
    return out


def _rot2(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def place_facing_robot(
    rng: np.random.Generator,
    placer: Placer,
    half: np.ndarray,
    front_x: tuple[float, float],
    front_y: tuple[float, float],
    *,
    yaw_jitter_rad: float = 0.2,
    keep_out: tuple[tuple[float, float, float], ...] = (),
    tries: int = 200,
) -> tuple[np.ndarray, float]:
    """Draw a fixture pose whose front (the local −x face) faces the robot base.

    The front's centre is drawn in ``front_x`` × ``front_y``; the yaw points the front
    normal at the base, jittered by ±``yaw_jitter_rad`` and clipped to ±25°. The carcass
    must stand on the table. Its footprint and the ``keep_out`` discs (x, y, radius in the
    fixture frame: where the part swings and the gripper comes in) are occupied in
    ``placer`` so that distractors keep clear.

    Returns:
        centre_xy: (2,) carcass centre, metres; yaw: radians.
    """
    hx, hy = float(half[0]), float(half[1])
    for _ in range(tries):
        front = rng.uniform([front_x[0], front_y[0]], [front_x[1], front_y[1]])
        yaw = float(np.arctan2(front[1], front[0]) + rng.uniform(-yaw_jitter_rad, yaw_jitter_rad))
        yaw = float(np.clip(yaw, -YAW_MAX_RAD, YAW_MAX_RAD))
        R = _rot2(yaw)
        centre = front + R @ np.array([hx, 0.0])
        corners = centre + (R @ np.array([[hx, hx, -hx, -hx], [hy, -hy, hy, -hy]])).T
        if corners[:, 0].max() > TABLE_X_MAX_M or np.abs(corners[:, 1]).max() > TABLE_Y_MAX_M:
            continue
        discs = [(centre, float(np.hypot(hx, hy)))]
        discs += [(centre + R @ np.array([kx, ky]), kr) for kx, ky, kr in keep_out]
        if all(placer.free(p, r) for p, r in discs):
            for p, r in discs:
                placer.occupy(p, r)
            return centre, yaw
    raise RuntimeError(f"could not place a fixture of half extents {half} with its front in x {front_x}, y {front_y}")


def joint_fraction(ep: Episode, joint: str) -> float:
    """How far ``joint`` is opened: 0 at its closed limit, 1 at its open limit."""
    lo, hi = ep.joint_range(joint)
    return float((ep.joint_pos(joint) - lo) / (hi - lo))


def joint_line(ep: Episode, joint: str) -> tuple[np.ndarray, np.ndarray]:
    """(point (3,), unit direction (3,)) of ``joint``'s axis in the base frame."""
    j = ep.model.joint(joint).id
    return ep.data.xanchor[j].copy(), ep.data.xaxis[j] / np.linalg.norm(ep.data.xaxis[j])


def bar_pose(ep: Episode, geom: str) -> tuple[np.ndarray, np.ndarray]:
    """(centre (3,), unit axis (3,)) of a handle geom in the base frame (its local z)."""
    g = ep.model.geom(geom).id
    return ep.data.geom_xpos[g].copy(), ep.data.geom_xmat[g].reshape(3, 3)[:, 2].copy()


def slide_path(T0: np.ndarray, direction: np.ndarray, distance_m: float, speed_m_s: float = 0.08) -> np.ndarray:
    """(K, 4, 4) TCP targets carrying T0 ``distance_m`` along ``direction``."""
    T1 = T0.copy()
    T1[:3, 3] += distance_m * np.asarray(direction, float) / np.linalg.norm(direction)
    return linear_path(T0, T1, 0.6 + abs(distance_m) / speed_m_s, CONTROL_DT_S)


def hinge_arc_path(
    T0: np.ndarray,
    axis_point: np.ndarray,
    axis_dir: np.ndarray,
    angle_rad: float,
    hand_angle_rad: float,
    duration_s: float,
    dt_s: float = CONTROL_DT_S,
) -> np.ndarray:
    """(K, 4, 4) TCP targets following a hinge: :func:`robot.motion.arc_path` with the hand turning less."""
    return arc_path(T0, axis_point, axis_dir, angle_rad, duration_s, dt_s, hand_angle_rad=hand_angle_rad)


class OpeningTask(Task):
    """Base of the slide and hinge opening tasks: objects, instruction, success, the oracle.

    Subclasses implement :meth:`build` (the fixture of one episode), :meth:`grasp_spec` (how
    the handle is grasped) and :meth:`opening_path` (the stroke that opens the part). The
    oracle plans the grasp's wrist branch by an IK dry run (:func:`plan_grasp`), grasps,
    strokes to ``open_frac`` of the range, lets go and backs off.
    """

    horizon_s = 16.0

    def __init__(self, cfg: OpeningConfig) -> None:
        self.cfg = cfg
        self.name = cfg.name

    # ------------------------------------------------------------ scene
    @abc.abstractmethod
    def build(self, spec, rng, choice: FixtureChoice, placer: Placer, colours: dict) -> tuple[np.ndarray, dict]:
        """Add the fixture ``FIXTURE`` to ``spec``; returns (half extents (3,), extra info)."""
        raise NotImplementedError

    def populate(self, spec, rng, variant, placer: Placer) -> Layout:
        choice: FixtureChoice = self.cfg.fixture.pick(variant)
        colour = choice.colours[int(rng.integers(len(choice.colours)))]
        part_pool = [c for c in choice.part_colours if c != colour] or list(choice.part_colours or [colour])
        part_colour = part_pool[int(rng.integers(len(part_pool)))]
        handle_pool = [c for c in choice.handle_colours if c not in (colour, part_colour)] or list(
            choice.handle_colours
        )
        handle_colour = handle_pool[int(rng.integers(len(handle_pool)))]
        colours = {"fixture": colour, "part": part_colour, "handle": handle_colour}
        half, extra = self.build(spec, rng, choice, placer, colours)
        fixture = SceneObject(
            name=FIXTURE,
            category=choice.category,
            colour=colour,
            body=FIXTURE,
            role="fixture",
            synonyms=choice.synonyms,
            size_m=tuple(float(v) for v in half),
            extra={"kind": self.cfg.kind},
        )
        part = SceneObject(
            name=PART,
            category=choice.part,
            colour=part_colour,
            body=f"{FIXTURE}_part",
            role="source",
            joint=f"{FIXTURE}_joint",
            synonyms=choice.part_synonyms,
            size_m=tuple(float(v) for v in extra.pop("part_half_m")),
            extra={"kind": self.cfg.kind, **extra},
        )
        return Layout(objects=[part, fixture], target=PART, params={"open_frac": self.cfg.open_frac})

    @property
    def templates(self) -> tuple[str, ...]:
        return self.cfg.templates

    def instruction(self, layout: Layout, rng) -> str:
        objs = {o.name: o for o in layout.objects}
        return pick_template(rng, self.cfg.templates).format(fixture=objs[FIXTURE].phrase, part=objs[PART].category)

    # ------------------------------------------------------------ verdict
    def progress(self, ep: Episode) -> dict:
        part = ep.objects[PART]
        near = np.linalg.norm(ep.tcp_pose()[:3, 3] - bar_pose(ep, part.extra["handle_geom"])[0]) < 0.05
        return {
            "open_fraction": joint_fraction(ep, part.joint),
            "joint_pos": ep.joint_pos(part.joint),
            "held": bool(near and ep.grip_cmd < ep.robot.finger_open_m - 1e-3),
        }

    def success(self, ep: Episode) -> bool:
        return joint_fraction(ep, ep.objects[PART].joint) >= SUCCESS_FRACTION

    # ------------------------------------------------------------ oracle
    @abc.abstractmethod
    def grasp_spec(self, ep: Episode) -> tuple[np.ndarray, np.ndarray, np.ndarray, float | None]:
        """(TCP position (3,), approach (3,), finger closing direction (3,), per-finger
        pre-grasp opening or None) of the handle grasp."""
        raise NotImplementedError

    @abc.abstractmethod
    def opening_path(self, ep: Episode, T0: np.ndarray, target_q: float) -> np.ndarray:
        """(K, 4, 4) TCP targets that move the part, grasped at T0, to joint position ``target_q``."""
        raise NotImplementedError

    def oracle(self, ep: Episode) -> None:
        open_part(
            ep,
            ep.objects[PART].joint,
            self.cfg.open_frac,
            self.grasp_spec(ep),
            lambda T, q: self.opening_path(ep, T, q),
        )


def open_part(ep: Episode, joint: str, open_frac: float, grasp: tuple, opening_path) -> None:
    """Oracle: open the part on ``joint`` to ``open_frac`` of its range by its handle.

    Args:
        grasp: (TCP position (3,), approach (3,), finger closing direction (3,), per-finger
            pre-grasp opening or None), as :meth:`OpeningTask.grasp_spec` returns.
        opening_path: ``(T0 (4, 4), target_q) -> (K, 4, 4)`` TCP targets that move the part,
            grasped at T0, to joint position ``target_q``.

    Plans the wrist branch by an IK dry run (:func:`plan_grasp`), grasps, strokes, lets go
    and backs off; the gripper ends open.
    """
    lo, hi = ep.joint_range(joint)
    target_q = lo + open_frac * (hi - lo)
    p, approach, close_dir, opening = grasp
    plan = plan_grasp(ep, p, approach, close_dir, lambda T: opening_path(T, target_q))
    grasp_handle(ep, plan, opening_m=opening)
    plan.follow(ep, opening_path(ep.commanded_tcp(), target_q))
    ep.wait(0.2)
    release_and_retreat(ep, plan, opening_m=opening)
    ep.grip(close=False, duration_s=0.3)
    ep.wait(0.5)
