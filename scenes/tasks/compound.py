"""Compound (long-horizon) scenes for the studio's decomposer: an instruction that takes two skills.

A compound instruction ("put the apple in the lower drawer") decomposes into subtasks of the
suite's skills ([open the lower drawer, put the apple in it]), each planned on the state the
previous one left. These tasks build the scenes such instructions need and keep the ground
truth beside them:

- ``layout.params["subtasks"]``: the decomposition in execution order, each a dict
  ``{"skill": <a skill of scenes.task.SKILLS>, "target": <object name>, "reference": <object
  name or "">}``;
- :meth:`CompoundTask.stage_success`: whether each subtask's own goal holds now;
- :meth:`Task.success`: the whole goal; :meth:`Task.progress`: one number or flag per stage;
- :meth:`Task.oracle`: the opening and pick-and-place oracles run one after the other.

They are not part of the skill suite: the module exports ``COMPOUND_TASKS`` (not ``TASKS``),
so :func:`scenes.registry.task_names` and ``tasks_for_skill`` (training data, benchmark)
never see them; :func:`scenes.registry.compound_task_names` lists them and
:func:`scenes.registry.get_task` resolves them. Their ``skill`` is ``"compound"``.

``put_away_drawer`` — a cabinet with an upper and a lower drawer, 1–2 items on the table;
"put the red apple in the lower drawer". The fixed camera stands behind the table's far side
at (1.2, 0, 0.78) and looks back at the robot, so it sees a cabinet's top and the back of its
front: a drawer stacked under another is hidden behind the carcass (and a set-back upper
drawer would stand between the camera and the lower one). The cabinet is therefore
*stepped*: two sections side by side (:func:`scenes.objects.add_stepped_drawer_cabinet`), a
low one (top 13–15 cm) and a tall one (top 26–28 cm, at least 11 cm higher), each with one
drawer at its top whose front and handle rise over the section's top where the camera sees
them. Both drawers face the robot, slide out toward it and, pulled out, leave their
interior open from above in front of the carcass, where the Panda drops the item. Which side
the cabinet stands on is drawn per episode, and the tall section is its outer one (the arm
reaching past the cabinet to the items passes over the low section's open drawer); the
drawers' names do not say which is upper: ``drawer_a`` is the section on the fixture's
local +y side, ``drawer_b`` the −y one (the robot's left and right when the cabinet faces
it), so either may be the upper one. Both are category "drawer" with the cabinet's colour and
role "fixture", listed a before b, so "the drawer" alone is ambiguous: "upper"/"lower" is
resolved from their 3D boxes (ground truth: ``layout.target``, ``params["drawer"]``,
``params["upper_drawer"]``, ``params["lower_drawer"]``).

``door_then_place`` — a cabinet with a hinged door beside a block and a plate; "open the
cabinet door, then put the red block on the white plate". The door hinges on the cabinet's
outer side (away from the middle of the table), so that it swings open clear of the block
and the plate on the other side.

In both scenes the fixture stands to one side of the table's middle and the free objects on
the other: a fixture hides from the camera whatever stands between it and the robot.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from robot.grasps import joint_move, tilted_approach
from robot.motion import pose, top_down, wrap_grasp_yaw
from robot.names import COMPOUND_SKILL
from robot.robots import home_q
from scenes import objects as O
from scenes.objects import SceneObject
from scenes.task import Episode, Layout, Placer, Task
from scenes.tasks.articulated import (
    SUCCESS_FRACTION,
    bar_pose,
    draw_options,
    hinge_arc_path,
    joint_fraction,
    joint_line,
    open_part,
    place_facing_robot,
    slide_path,
)
from scenes.tasks.common import (
    RoleChoices,
    checked_move,
    choice,
    draw_colour,
    draw_size,
    held,
    pick_template,
    place,
    resting,
    top_grasp_pose,
)
from scenes.tasks.common import build as build_object
from scenes.tasks.hinge_opening import CABINET_DOOR
from scenes.tasks.pick_place import APPLE, BLOCK, PLATE, RED_BLOCK, PickPlaceTask

__all__ = [
    "COMPOUND_SKILL",
    "COMPOUND_TASKS",
    "CABINET",
    "CompoundTask",
    "PutAwayDrawerTask",
    "DoorThenPlaceTask",
    "item_in_drawer",
    "drawer_interior",
]

CABINET = "cabinet"
"""Object name and root body of the cabinet in both scenes."""
DOOR = "door"
OPEN_FRAC = 0.9
"""Fraction of the joint range the oracles open a part to (success needs SUCCESS_FRACTION)."""

PICK_CLEARANCE_M = 0.09
"""Free radius about an object to be picked: the Panda's palm spans ±10 cm across the fingers."""

TRAIN_WOOD = ("white", "brown", "grey", "black")
INSTANCE_WOOD = ("navy", "teal", "beige", "orange")

SMALL_CAN = RoleChoices(
    train=choice("can", "cylinder", (0.02, 0.03, 0), (0.024, 0.035, 0), synonyms=("tin",), mass=0.12),
    instance=choice(
        "can",
        "cylinder",
        (0.02, 0.03, 0),
        (0.024, 0.035, 0),
        ("purple", "orange", "pink", "cyan"),
        synonyms=("tin",),
        mass=0.12,
    ),
    category=choice("jar", "cylinder", (0.026, 0.03, 0), (0.028, 0.034, 0), mass=0.12),
)
"""A can short enough (6–7 cm) to go into a drawer (the pick-and-place suite's instance can)."""
ITEMS: dict[str, RoleChoices] = {"apple": APPLE, "block": RED_BLOCK, "can": SMALL_CAN}
"""What may be put away, by object name: the pick-and-place suite's graspable objects."""

UPPER_WORDS = ("upper", "top")
LOWER_WORDS = ("lower", "bottom")
DRAWER_TEMPLATES = (
    "put the {item} in the {pos} drawer",
    "put the {item} into the {pos} drawer",
    "store the {item} in the {pos} drawer",
    "place the {item} in the {pos} drawer of the {cabinet}",
    "put the {item} away in the {pos} drawer",
)
DOOR_TEMPLATES = (
    "open the {part} of the {fixture}, then put the {obj} on the {dest}",
    "open the {fixture}'s {part} and then place the {obj} on the {dest}",
    "first open the {part} of the {fixture}, then put the {obj} on the {dest}",
    "open the {fixture}'s {part}, then move the {obj} onto the {dest}",
)


def subtask(skill: str, target: str, reference: str = "") -> dict:
    """One step of a decomposition: ``{"skill", "target", "reference"}``."""
    return {"skill": skill, "target": target, "reference": reference}


def drawer_interior(ep: Episode, drawer: SceneObject) -> tuple[np.ndarray, np.ndarray, float]:
    """The open box of ``drawer`` as it stands: (T_base_floor (4, 4), floor half extents (2,), wall height m).

    The frame sits on the middle of the drawer's floor (its bottom plate's top face) with
    the fixture's axes; the half extents are the floor inside the side, front and back walls.
    """
    g = ep.model.geom(f"{drawer.extra['section']}_dbottom").id
    R = ep.data.geom_xmat[g].reshape(3, 3)
    hx, hy, hz = ep.model.geom_size[g]
    t = 2 * float(hz)
    side = ep.model.geom(f"{drawer.extra['section']}_dsidea").id
    T = pose(R, ep.data.geom_xpos[g] + R[:, 2] * hz)
    wall_h = float(2 * ep.model.geom_size[side][2])
    return T, np.array([hx - t, hy - t]), wall_h


def item_in_drawer(ep: Episode, item: SceneObject, drawer: SceneObject, inset_m: float = 0.005) -> bool:
    """Whether ``item``'s centre lies over ``drawer``'s floor (inset) and its bottom on that floor."""
    T, half, _ = drawer_interior(ep, drawer)
    p = T[:3, :3].T @ (ep.body_pose(item.body)[:3, 3] - T[:3, 3])
    bottom = p[2] - item.size_m[2]
    return bool(abs(p[0]) <= half[0] - inset_m and abs(p[1]) <= half[1] - inset_m and -0.015 <= bottom <= 0.03)


def _at_rest_released(ep: Episode, obj: SceneObject) -> bool:
    return resting(ep, obj.body) and not held(ep, obj.body)


def pick_checked(ep: Episode, obj: SceneObject, lift_m: float = 0.15, via_z_m: float | None = None) -> np.ndarray:
    """Oracle: :func:`scenes.tasks.common.pick` with IK-checked moves; returns the grasp pose used.

    The suite's ``pick`` moves over the object at a fixed pace; a grasp that turns the hand by
    ~90° far out to the side can outrun the velocity-capped IK, which then stops short.
    :func:`scenes.tasks.common.checked_move` slows such a move down until the IK keeps up.
    With ``via_z_m`` the hand crosses to the object at that height and comes straight down
    (it leaves an open drawer without touching it).
    """
    T_grasp = top_grasp_pose(ep, obj)
    above = T_grasp.copy()
    above[2, 3] += 0.12
    if via_z_m is not None and via_z_m > above[2, 3]:
        via = above.copy()
        via[2, 3] = via_z_m
        travel = np.linalg.norm(ep.commanded_tcp()[:3, 3] - via[:3, 3])
        checked_move(ep, via, 0.6 + travel / 0.35)
    travel = np.linalg.norm(ep.commanded_tcp()[:3, 3] - above[:3, 3])
    checked_move(ep, above, 0.6 + travel / 0.35)
    checked_move(ep, T_grasp, 0.8)
    ep.grip(close=True, duration_s=0.6)
    lifted = T_grasp.copy()
    lifted[2, 3] += lift_m
    checked_move(ep, lifted, 0.9)
    return T_grasp


def _clear_up(ep: Episode, z_m: float) -> None:
    """Oracle: raise the TCP straight up to at least ``z_m`` (leaving a fixture behind)."""
    T = ep.commanded_tcp()
    if T[2, 3] < z_m:
        T1 = T.copy()
        T1[2, 3] = z_m
        checked_move(ep, T1, 0.4 + (z_m - T[2, 3]) / 0.25)


class CompoundTask(Task):
    """A task whose instruction takes several skills, with its decomposition as ground truth.

    Subclasses put ``layout.params["subtasks"]`` in :meth:`populate` and implement
    :meth:`stage_success` in the same order.
    """

    skill = COMPOUND_SKILL
    horizon_s = 40.0

    @staticmethod
    def subtasks(layout: Layout) -> list[dict]:
        """The ground-truth decomposition (see the module docstring)."""
        return list(layout.params["subtasks"])

    @abc.abstractmethod
    def stage_success(self, ep: Episode) -> list[bool]:
        """Whether each subtask's own goal holds in ``ep``'s current state, in subtask order."""

    def success(self, ep: Episode) -> bool:
        return all(self.stage_success(ep))


# ---------------------------------------------------------------------------- put_away_drawer
@dataclass(frozen=True)
class StepCabinetSizes:
    """Ranges (lo, hi) the stepped cabinet is drawn from, metres.

    Attributes:
        half_depth: half depth of both sections.
        half_width: half width of each section.
        low_half_height, tall_half_height: half heights of the low and the tall section.
        drawer_h: drawer front height (the drawer sits at its section's top).
        travel_frac: slide travel as a fraction of the depth.
        handle_len: handle bar length.
    """

    half_depth: tuple[float, float] = (0.09, 0.095)
    half_width: tuple[float, float] = (0.085, 0.095)
    low_half_height: tuple[float, float] = (0.065, 0.075)
    tall_half_height: tuple[float, float] = (0.13, 0.14)
    drawer_h: tuple[float, float] = (0.09, 0.1)
    travel_frac: tuple[float, float] = (0.64, 0.68)
    handle_len: tuple[float, float] = (0.08, 0.1)

    def __post_init__(self) -> None:
        # Each drawer's body sits at its section's centre: a 5 cm step of the centres is a
        # 10 cm step of the drawers.
        if self.tall_half_height[0] - self.low_half_height[1] < 0.05:
            raise ValueError("the tall section's centre must stand at least 5 cm above the low one's")


class PutAwayDrawerTask(CompoundTask):
    """Open the named drawer of a stepped two-drawer cabinet, then put the named item in it.

    Subtasks: ``slide_opening`` of the drawer, then ``pick_place`` of the item with the drawer
    as reference. Success: the item rests, released, on the named drawer's floor.
    """

    name = "put_away_drawer"
    horizon_s = 40.0

    def __init__(
        self, sizes: StepCabinetSizes = StepCabinetSizes(), tilt_rad: float = 1.35, pull_speed_m_s: float = 0.08
    ) -> None:
        self.sizes = sizes
        self.tilt_rad = tilt_rad
        self.pull_speed_m_s = pull_speed_m_s

    # ------------------------------------------------------------ scene
    def populate(self, spec, rng, variant, placer: Placer) -> Layout:
        sz = self.sizes
        woods = INSTANCE_WOOD if variant == "instance" else TRAIN_WOOD
        colour = woods[int(rng.integers(len(woods)))]
        handle_pool = [c for c in ("silver", "black") if c != colour]
        handle_colour = handle_pool[int(rng.integers(len(handle_pool)))]
        hx = float(rng.uniform(*sz.half_depth))
        hy = [float(rng.uniform(*sz.half_width)) for _ in range(2)]
        side = float(rng.choice([-1.0, 1.0]))  # the cabinet's side of the table; the items take the other
        # The tall section on the outer side: the arm reaching past the cabinet to the items
        # (its forearm at ~30 cm) clears the low section's open drawer, not the tall one's.
        tall = 0 if side > 0 else 1  # section 0 ("a") stands on the fixture's local +y side
        hz = [0.0, 0.0]
        hz[tall] = float(rng.uniform(*sz.tall_half_height))
        hz[1 - tall] = float(rng.uniform(*sz.low_half_height))
        opts = {
            "drawer_h_m": float(rng.uniform(*sz.drawer_h)),
            "travel_m": float(rng.uniform(*sz.travel_frac)) * 2 * hx,
            "handle_len_m": float(rng.uniform(*sz.handle_len)),
        }
        half = np.array([hx, hy[0] + hy[1], max(hz)])
        reach = opts["travel_m"] + 0.1  # the drawers out plus the gripper in front of them
        front_y = tuple(sorted((0.12 * side, 0.16 * side)))
        centre, yaw = place_facing_robot(
            rng,
            placer,
            half,
            (0.47, 0.51),
            front_y,
            yaw_jitter_rad=0.1,
            keep_out=((-hx - reach / 2, 0.0, float(np.hypot(reach / 2, half[1]))),),
        )
        O.add_stepped_drawer_cabinet(
            spec,
            CABINET,
            (centre[0], centre[1], 0.0),
            yaw,
            hx,
            [("a", hy[0], hz[0]), ("b", hy[1], hz[1])],
            O.COLOURS[colour],
            O.COLOURS[handle_colour],
            **opts,
        )
        cabinet = SceneObject(
            name=CABINET,
            category="cabinet",
            colour=colour,
            body=CABINET,
            role="fixture",
            synonyms=("cupboard",),
            size_m=tuple(float(v) for v in half),
            extra={"kind": "stepped_drawer_cabinet"},
        )
        drawers = []
        for k, key in enumerate("ab"):
            section = f"{CABINET}_{key}"
            drawers.append(
                SceneObject(
                    name=f"drawer_{key}",
                    category="drawer",
                    colour=colour,
                    body=f"{section}_part",
                    role="fixture",
                    joint=f"{section}_joint",
                    part_of=CABINET,
                    size_m=(hx, hy[k], opts["drawer_h_m"] / 2),
                    extra={
                        "kind": "drawer",
                        "section": section,
                        "handle_geom": f"{section}_handle_bar",
                        "section_half_m": (hx, hy[k], hz[k]),
                    },
                )
            )
        upper, lower = drawers[tall], drawers[1 - tall]

        # Items on the other side of the table, clear of the cabinet and the drawers' sweep.
        n_items = int(rng.integers(1, 3))
        keys = [str(k) for k in rng.permutation(list(ITEMS))[:n_items]]
        items, taken = [], set()
        for key in keys:
            c = ITEMS[key].pick(variant)
            size = draw_size(c, rng)
            col = draw_colour(c, rng, exclude=taken | {colour})
            taken.add(col)
            ys = sorted((-0.07 * side, -0.3 * side))
            xy = placer.sample(PICK_CLEARANCE_M, x_range=(0.36, 0.6), y_range=tuple(ys))
            if xy is None and items:
                break  # no room for a second item
            if xy is None:
                raise RuntimeError(f"{self.name}: could not place the {key}")
            items.append(build_object(spec, key, "source", c, size, col, xy, float(rng.uniform(-np.pi / 2, np.pi / 2))))
        item = items[0]
        for other in items[1:]:
            other.role = "distractor"
        goal = upper if rng.random() < 0.5 else lower
        position = "upper" if goal is upper else "lower"
        params = {
            "subtasks": [subtask("slide_opening", goal.name), subtask("pick_place", item.name, goal.name)],
            "item": item.name,
            "drawer": goal.name,
            "position": position,
            "upper_drawer": upper.name,
            "lower_drawer": lower.name,
            "open_frac": OPEN_FRAC,
        }
        # Neither the order nor the roles of the drawers tell which one the instruction names.
        return Layout(objects=[*drawers, item, cabinet, *items[1:]], target=goal.name, params=params)

    @property
    def templates(self) -> tuple[str, ...]:
        return DRAWER_TEMPLATES

    def placeholders(self, layout: Layout) -> dict[str, str]:
        return {"item": layout.params["item"], "cabinet": CABINET}

    def instruction(self, layout: Layout, rng) -> str:
        objs = {o.name: o for o in layout.objects}
        words = UPPER_WORDS if layout.params["position"] == "upper" else LOWER_WORDS
        pos = words[int(rng.integers(len(words)))]
        return pick_template(rng, self.templates).format(
            item=objs[layout.params["item"]].phrase, pos=pos, cabinet=objs[CABINET].phrase
        )

    # ------------------------------------------------------------ verdict
    def progress(self, ep: Episode) -> dict:
        p = ep.layout.params
        drawer, item = ep.objects[p["drawer"]], ep.objects[p["item"]]
        return {
            f"{p['position']}_drawer_open_frac": joint_fraction(ep, drawer.joint),
            f"{item.name}_in_{p['position']}_drawer": item_in_drawer(ep, item, drawer) and _at_rest_released(ep, item),
        }

    def stage_success(self, ep: Episode) -> list[bool]:
        opened, placed = self.progress(ep).values()
        return [bool(opened >= SUCCESS_FRACTION), bool(placed)]

    def success(self, ep: Episode) -> bool:
        return self.stage_success(ep)[1]

    # ------------------------------------------------------------ oracle
    def open_drawer(self, ep: Episode, drawer: SceneObject, open_frac: float = OPEN_FRAC) -> None:
        """Oracle stage 1: the ``open_drawer`` grasp (front, steeply above) and a pull along the slide."""
        centre, bar_axis = bar_pose(ep, drawer.extra["handle_geom"])
        inward = ep.body_pose(drawer.extra["section"])[:3, 0]
        approach = tilted_approach(inward, self.tilt_rad)
        grasp = (centre, approach, np.cross(bar_axis, approach), 0.02)

        def stroke(T0, target_q):
            _, axis = joint_line(ep, drawer.joint)
            return slide_path(T0, axis, target_q - ep.joint_pos(drawer.joint), self.pull_speed_m_s)

        open_part(ep, drawer.joint, open_frac, grasp, stroke)

    def put_in_drawer(self, ep: Episode, item: SceneObject, drawer: SceneObject) -> None:
        """Oracle stage 2: pick the item, carry it over the cabinet's top, lower it into the open drawer.

        The drop point is the middle of the drawer's floor that stands out of the carcass;
        the fingers close across the drawer's width (its long side when open).
        """
        cab_top = 2 * ep.objects[CABINET].size_m[2]
        _clear_up(ep, cab_top + 0.12)
        T_grasp = pick_checked(ep, item, via_z_m=cab_top + 0.12)
        grasp_above_bottom = T_grasp[2, 3] - (ep.recording.body_pos_m[item.body][0][2] - item.size_m[2])
        T_floor, half, _ = drawer_interior(ep, drawer)
        out_m = ep.joint_pos(drawer.joint)  # how far the floor stands out of the carcass
        drop = T_floor[:3, 3] + T_floor[:3, 0] * (-half[0] + 0.5 * min(out_m, 2 * half[0]))
        release_z = drop[2] + grasp_above_bottom + 0.02
        carry_z = max(cab_top + 0.03 + grasp_above_bottom + 0.05, release_z + 0.08)
        _clear_up(ep, carry_z)
        yaw_cab = float(np.arctan2(T_floor[1, 0], T_floor[0, 0]))
        T = ep.commanded_tcp()
        yaw_now = float(np.arctan2(T[1, 0], T[0, 0]))
        # top_down(yaw) closes the fingers along (−sin yaw, cos yaw): the fixture's y for yaw_cab.
        yaw = yaw_now + wrap_grasp_yaw(yaw_cab - yaw_now)
        T_carry = pose(top_down(yaw), [drop[0], drop[1], carry_z])
        checked_move(ep, T_carry, 0.8 + float(np.linalg.norm(T_carry[:3, 3] - T[:3, 3])) / 0.3)
        place(ep, drop[:2], release_z, carry_z=carry_z)
        ep.wait(0.5)

    def oracle(self, ep: Episode) -> None:
        p = ep.layout.params
        drawer, item = ep.objects[p["drawer"]], ep.objects[p["item"]]
        self.open_drawer(ep, drawer, p["open_frac"])
        self.put_in_drawer(ep, item, drawer)


# ---------------------------------------------------------------------------- door_then_place
class DoorThenPlaceTask(CompoundTask):
    """Open a cabinet's hinged door, then put a block on a plate.

    Subtasks: ``hinge_opening`` of the door, then ``pick_place`` of the block onto the plate.
    Success: the door stands open ≥ 60 % of its range and the block rests on the plate (the
    pick-and-place suite's check).
    """

    name = "door_then_place"
    horizon_s = 40.0

    def __init__(self, tilt_rad: float = 1.3, swing_speed_rad_s: float = 0.45) -> None:
        self.tilt_rad = tilt_rad
        self.swing_speed_rad_s = swing_speed_rad_s

    # ------------------------------------------------------------ scene
    def populate(self, spec, rng, variant, placer: Placer) -> Layout:
        fc = CABINET_DOOR.pick(variant)
        colour = fc.colours[int(rng.integers(len(fc.colours)))]
        door_pool = [c for c in fc.part_colours if c != colour] or [colour]
        door_colour = door_pool[int(rng.integers(len(door_pool)))]
        handle_pool = [c for c in fc.handle_colours if c not in (colour, door_colour)] or list(fc.handle_colours)
        handle_colour = handle_pool[int(rng.integers(len(handle_pool)))]
        half = rng.uniform(fc.half_lo, fc.half_hi)
        opts = draw_options(fc, rng)
        hx, hy, hz = (float(v) for v in half)
        side = int(rng.choice([-1, 1]))  # the cabinet's side of the table; block and plate take the other
        w = 2 * hy
        # The hinge on the outer side: the door swings open away from the middle of the table.
        sweep = ((-hx - 0.55 * w, side * (hy - 0.5 * w), 0.8 * w),)
        front_y = (0.1, 0.15) if side > 0 else (-0.15, -0.1)
        centre, yaw = place_facing_robot(rng, placer, half, (0.5, 0.55), front_y, yaw_jitter_rad=0.1, keep_out=sweep)
        O.add_hinged_door_cabinet(
            spec,
            CABINET,
            (centre[0], centre[1], hz),
            yaw,
            half,
            O.COLOURS[colour],
            O.COLOURS[door_colour],
            O.COLOURS[handle_colour],
            hinge_side=side,
            **opts,
        )
        cabinet = SceneObject(
            name=CABINET,
            category=fc.category,
            colour=colour,
            body=CABINET,
            role="fixture",
            synonyms=fc.synonyms,
            size_m=(hx, hy, hz),
            extra={"kind": "door"},
        )
        door = SceneObject(
            name=DOOR,
            category=fc.part,
            colour=door_colour,
            body=f"{CABINET}_part",
            role="source",
            joint=f"{CABINET}_joint",
            part_of=CABINET,
            synonyms=fc.part_synonyms,
            size_m=(0.007, hy, hz),
            extra={"kind": "door", "handle_geom": f"{CABINET}_handle_bar", "hinge_side": side},
        )

        # Block and plate as in pick_block_plate, on the other side of the table.
        oc, dc = BLOCK.pick(variant), PLATE.pick(variant)
        d_size, o_size = draw_size(dc, rng), draw_size(oc, rng)
        d_colour = draw_colour(dc, rng)
        o_colour = draw_colour(oc, rng, exclude={d_colour})
        d_ys = tuple(sorted((-0.12 * side, -0.3 * side)))
        o_ys = tuple(sorted((-0.04 * side, -0.28 * side)))
        d_xy = o_xy = None
        for _ in range(20):
            d_xy = placer.sample(float(d_size[0]) + 0.02, x_range=(0.4, 0.6), y_range=d_ys)
            if d_xy is None:
                continue
            for _ in range(100):
                # A wide disc: a tall distractor beside the block would stop the hand's palm.
                cand = placer.sample(PICK_CLEARANCE_M, x_range=(0.34, 0.62), y_range=o_ys)
                if cand is None:
                    break
                if 0.15 <= np.linalg.norm(cand - d_xy) <= 0.35:
                    o_xy = cand
                    break
                placer.discs.pop()
            if o_xy is not None:
                break
            placer.discs.pop()  # the plate: try it elsewhere
        if d_xy is None or o_xy is None:
            raise RuntimeError(f"{self.name}: could not place the block and the plate")
        plate = build_object(spec, "plate", "target", dc, d_size, d_colour, d_xy, float(rng.uniform(-0.6, 0.6)))
        o_yaw = float(rng.uniform(-np.pi / 2, np.pi / 2))
        block = build_object(spec, "block", "source", oc, o_size, o_colour, o_xy, o_yaw)
        params = {
            "subtasks": [subtask("hinge_opening", DOOR), subtask("pick_place", block.name, plate.name)],
            "open_frac": 0.88,
        }
        return Layout(objects=[door, block, plate, cabinet], target=DOOR, params=params)

    @property
    def templates(self) -> tuple[str, ...]:
        return DOOR_TEMPLATES

    def placeholders(self, layout: Layout) -> dict[str, str]:
        return {"part": DOOR, "fixture": CABINET, "obj": "block", "dest": "plate"}

    def instruction(self, layout: Layout, rng) -> str:
        objs = {o.name: o for o in layout.objects}
        return pick_template(rng, self.templates).format(
            part=objs[DOOR].category, fixture=objs[CABINET].phrase, obj=objs["block"].phrase, dest=objs["plate"].phrase
        )

    # ------------------------------------------------------------ verdict
    @staticmethod
    def _on_plate(ep: Episode) -> bool:
        obj, dest = ep.objects["block"], ep.objects["plate"]
        bottom = ep.body_pose(obj.body)[2, 3] - obj.size_m[2]
        height = bottom - PickPlaceTask.support_z(ep, dest)
        return bool(
            PickPlaceTask.inside_footprint(ep, obj, dest) and -0.02 <= height <= 0.03 and _at_rest_released(ep, obj)
        )

    def progress(self, ep: Episode) -> dict:
        return {"door_open_frac": joint_fraction(ep, ep.objects[DOOR].joint), "block_on_plate": self._on_plate(ep)}

    def stage_success(self, ep: Episode) -> list[bool]:
        opened, placed = self.progress(ep).values()
        return [bool(opened >= SUCCESS_FRACTION), bool(placed)]

    # ------------------------------------------------------------ oracle
    def open_door(self, ep: Episode, open_frac: float) -> None:
        """Oracle stage 1: the ``open_cabinet_door`` grasp, then an arc about the hinge (the hand turns with the door)."""
        door = ep.objects[DOOR]
        centre, _ = bar_pose(ep, door.extra["handle_geom"])
        R_part = ep.body_pose(door.body)[:3, :3]
        approach = tilted_approach(R_part[:, 0], self.tilt_rad)
        grasp = (centre + np.array([0.0, 0.0, 0.02]), approach, R_part[:, 1], None)

        def stroke(T0, target_q):
            anchor, axis = joint_line(ep, door.joint)
            angle = target_q - ep.joint_pos(door.joint)
            return hinge_arc_path(T0, anchor, axis, angle, angle, 0.8 + abs(angle) / self.swing_speed_rad_s)

        open_part(ep, door.joint, open_frac, grasp, stroke)

    def leave_door(self, ep: Episode) -> None:
        """Oracle, between the stages: up, away from the open door's face, back to the ready pose.

        The hand ends the swing beside the door's free edge, its wrist turned with the door; a
        straight move from there to the block would sweep the hand through the door (and
        push it shut) and leave the wrist too turned to reach down.
        """
        _clear_up(ep, 2 * ep.objects[CABINET].size_m[2] + 0.1)
        T = ep.commanded_tcp()
        out = -ep.body_pose(ep.objects[DOOR].body)[:3, 0]  # out of the door's face
        out[2] = 0.0
        T1 = T.copy()
        T1[:3, 3] += 0.1 * out / np.linalg.norm(out)
        checked_move(ep, T1, 0.8)
        joint_move(ep, home_q(ep.robot.name))

    def place_block(self, ep: Episode) -> None:
        """Oracle stage 2: the ``pick_block_plate`` oracle."""
        obj, dest = ep.objects["block"], ep.objects["plate"]
        T_grasp = pick_checked(ep, obj)
        grasp_above_bottom = T_grasp[2, 3] - (ep.recording.body_pos_m[obj.body][0][2] - obj.size_m[2])
        release_z = PickPlaceTask.support_z(ep, dest) + grasp_above_bottom + 0.015
        carry_z = max(ep.commanded_tcp()[2, 3], release_z + 0.08)
        place(ep, ep.body_pose(dest.body)[:2, 3], release_z, carry_z=carry_z)
        ep.wait(0.5)

    def oracle(self, ep: Episode) -> None:
        self.open_door(ep, ep.layout.params["open_frac"])
        self.leave_door(ep)
        self.place_block(ep)


COMPOUND_TASKS = [PutAwayDrawerTask(), DoorThenPlaceTask()]
