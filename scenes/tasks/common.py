"""Pieces the skill modules share: object choices per variant, graspable primitives, oracle moves.

Each task names, per role, the object *choices* it draws from: what it trains on, what the
``instance`` variant swaps in (same category; other shapes, sizes, colours) and what the
``category`` variant swaps in (a functionally similar object of a category absent from
training). A choice is plain data, so the tables of every task read at a glance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot.commander import CONTROL_DT_S
from robot.motion import linear_path, pose, top_down, wrap_grasp_yaw
from scenes import objects as O
from scenes.objects import SceneObject
from scenes.task import Episode

TRAIN_COLOURS = ("red", "green", "blue", "yellow", "white", "black")
INSTANCE_COLOURS = ("purple", "orange", "pink", "cyan", "teal", "navy")


@dataclass(frozen=True)
class Choice:
    """One way to make an object of a role.

    Attributes:
        category: noun the instruction uses.
        shape: ``"box"``, ``"cylinder"``, ``"sphere"``, ``"cup"``, ``"mug"``, ``"bowl"``,
            ``"plate"``, ``"bin"`` (open box) — what the builder makes.
        size_lo, size_hi: (3,) bounds of the size parameters drawn uniformly (meaning per shape:
            box half extents; cylinder (radius, half height, 0); sphere (radius, 0, 0);
            containers (radius or half x, height, half y)).
        colours: colour words to draw from.
        synonyms: other nouns for the category.
        mass_kg: mass.
    """

    category: str
    shape: str
    size_lo: tuple[float, float, float]
    size_hi: tuple[float, float, float]
    colours: tuple[str, ...] = TRAIN_COLOURS
    synonyms: tuple[str, ...] = ()
    mass_kg: float = 0.1


def choice(
    category: str,
    shape: str,
    size_lo,
    size_hi,
    colours: tuple[str, ...] | None = None,
    synonyms: tuple[str, ...] = (),
    mass: float = 0.1,
) -> Choice:
    """A :class:`Choice` in one line (training colours unless ``colours`` is given)."""
    return Choice(
        category,
        shape,
        tuple(size_lo),
        tuple(size_hi),
        colours=colours or TRAIN_COLOURS,
        synonyms=synonyms,
        mass_kg=mass,
    )


@dataclass(frozen=True)
class RoleChoices:
    train: Choice
    instance: Choice
    category: Choice

    def pick(self, variant: str) -> Choice:
        return {"instance": self.instance, "category": self.category}.get(variant, self.train)


def draw_size(choice: Choice, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(choice.size_lo, choice.size_hi)


def draw_colour(choice: Choice, rng: np.random.Generator, exclude: set[str] = frozenset()) -> str:
    pool = [c for c in choice.colours if c not in exclude] or list(choice.colours)
    return pool[int(rng.integers(len(pool)))]


def build(
    spec, name: str, role: str, choice: Choice, size: np.ndarray, colour: str, xy, yaw: float, free: bool = True
) -> SceneObject:
    """Add object ``name`` resting on the table at ``xy``; returns its record (size_m = half extents)."""
    rgba = O.COLOURS[colour]
    s = choice.shape
    if s == "box":
        O.add_box(spec, name, (xy[0], xy[1], size[2]), yaw, size, rgba, mass=choice.mass_kg, free=free)
        half = tuple(size)
    elif s == "cylinder":
        O.add_cylinder(spec, name, (xy[0], xy[1], size[1]), yaw, size[0], size[1], rgba, mass=choice.mass_kg, free=free)
        half = (size[0], size[0], size[1])
    elif s == "sphere":
        O.add_sphere(spec, name, (xy[0], xy[1], size[0]), size[0], rgba, mass=choice.mass_kg, free=free)
        half = (size[0],) * 3
    elif s in ("cup", "mug", "bowl"):
        O.add_round_container(
            spec,
            name,
            (xy[0], xy[1], 0.0),
            yaw,
            size[0],
            size[1],
            rgba,
            mass=choice.mass_kg,
            free=free,
            handle=(s == "mug"),
            n_walls=14 if s != "bowl" else 18,
            wall_m=0.007 if s != "bowl" else 0.005,
            stiff=s != "bowl",
        )
        half = (size[0], size[0], size[1] / 2)
    elif s == "plate":
        O.add_cylinder(spec, name, (xy[0], xy[1], size[1]), yaw, size[0], size[1], rgba, mass=choice.mass_kg, free=free)
        half = (size[0], size[0], size[1])
    elif s == "bin":
        O.add_box_container(
            spec, name, (xy[0], xy[1], 0.0), yaw, (size[0], size[2]), size[1], rgba, mass=choice.mass_kg, free=free
        )
        half = (size[0], size[2], size[1] / 2)
    else:
        raise ValueError(f"unknown shape {s!r}")
    return SceneObject(
        name=name,
        category=choice.category,
        colour=colour,
        body=name,
        role=role,
        synonyms=choice.synonyms,
        size_m=tuple(float(v) for v in half),
        extra={"shape": s},
    )


def footprint_radius(obj_half: tuple[float, float, float]) -> float:
    return float(np.hypot(obj_half[0], obj_half[1]))


def object_yaw(ep: Episode, body: str) -> float:
    R = ep.body_pose(body)[:3, :3]
    return float(np.arctan2(R[1, 0], R[0, 0]))


def top_grasp_pose(ep: Episode, obj: SceneObject) -> np.ndarray:
    """TCP pose for a top-down grasp of ``obj`` across its narrower horizontal side."""
    T = ep.body_pose(obj.body)
    yaw = object_yaw(ep, obj.body)
    shape = obj.extra.get("shape", "box")
    if shape == "box" and obj.size_m[0] < obj.size_m[1]:
        yaw += np.pi / 2  # close along the object's local x, its narrow side
    if shape in ("cylinder", "sphere"):
        yaw = 0.0
    yaw = wrap_grasp_yaw(yaw)
    z = T[2, 3]
    if shape == "box":
        z = T[2, 3] + max(0.0, obj.size_m[2] - 0.025)  # grasp tall boxes near their top
    # The pads span ±9 mm about the TCP and must clear the table; the fingers' slanted part
    # starts ~1.4 cm above it and must clear the object's top, or it squeezes flat things out.
    top = T[2, 3] + obj.size_m[2]
    z = max(0.011, min(z, top - 0.014))
    return pose(top_down(yaw), [T[0, 3], T[1, 3], z])


def pick(ep: Episode, obj: SceneObject, lift_m: float = 0.15) -> np.ndarray:
    """Oracle: approach from above, grasp, lift; returns the grasp pose used."""
    T_grasp = top_grasp_pose(ep, obj)
    above = T_grasp.copy()
    above[2, 3] += 0.12
    travel = np.linalg.norm(ep.commanded_tcp()[:3, 3] - above[:3, 3])
    ep.move_to(above, 0.6 + travel / 0.35)
    ep.move_to(T_grasp, 0.8)
    ep.grip(close=True, duration_s=0.6)
    lifted = T_grasp.copy()
    lifted[2, 3] += lift_m
    ep.move_to(lifted, 0.9)
    return T_grasp


def place(ep: Episode, xy, z_release: float, carry_z: float | None = None) -> None:
    """Oracle: carry the held object above ``xy``, lower it to ``z_release`` (TCP), open, retreat."""
    T = ep.commanded_tcp()
    carry = T.copy()
    carry[:2, 3] = xy
    if carry_z is not None:
        carry[2, 3] = carry_z
    travel = np.linalg.norm(T[:3, 3] - carry[:3, 3])
    ep.move_to(carry, 0.6 + travel / 0.3)
    down = carry.copy()
    down[2, 3] = z_release
    ep.move_to(down, 0.9)
    ep.grip(close=False, duration_s=0.5)
    up = down.copy()
    up[2, 3] += 0.12
    ep.move_to(up, 0.7)


def checked_move(ep: Episode, T_target: np.ndarray, duration_s: float, tol_m: float = 0.003) -> float:
    """A straight-line TCP move, slowed down until an IK dry run tracks it within ``tol_m``.

    The IK's joint velocity cap makes a fast move that also turns the wrist lag behind, and a
    lagging differential IK can settle in a local minimum centimetres off the target. The dry
    run (IK only, no physics) tries 1×, 1.6×, 2.5× and 4× the duration; if none tracks, the
    arm makes a joint-space move (multi-start IK) instead. Returns the executed path's
    largest dry-run error, metres (0 for the joint-space fallback).
    """
    T0 = ep.commanded_tcp()
    for scale in (1.0, 1.6, 2.5, 4.0):
        q_path, err = ep.ik.track(ep.q_cmd, linear_path(T0, T_target, duration_s * scale, CONTROL_DT_S))
        if float(err.max()) < tol_m:
            ep.follow_joints(q_path)
            return float(err.max())
    ep.move_to_joint(T_target, duration_s)
    return 0.0


def resting(ep: Episode, body: str, max_speed_m_s: float = 0.05) -> bool:
    """Whether ``body`` moves slower than ``max_speed_m_s``."""
    b = ep.model.body(body).id
    vel = np.zeros(6)
    import mujoco

    mujoco.mj_objectVelocity(ep.model, ep.data, mujoco.mjtObj.mjOBJ_BODY, b, vel, 0)
    return float(np.linalg.norm(vel[3:])) < max_speed_m_s


def held(ep: Episode, body: str, radius_m: float = 0.06) -> bool:
    """Whether the gripper is closed near ``body`` (still holding it)."""
    near = np.linalg.norm(ep.tcp_pose()[:3, 3] - ep.body_pose(body)[:3, 3]) < radius_m
    return bool(near and ep.grip_cmd < ep.robot.finger_open_m - 1e-3)


def pick_template(rng: np.random.Generator, templates: tuple[str, ...]) -> str:
    return templates[int(rng.integers(len(templates)))]
