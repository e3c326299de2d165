"""Skill ``pick_place`` (and the unseen ``stacking``): grasp an object, put it in or on another.

Success: the object rests (speed < 5 cm/s, released) with its centre inside the
destination's footprint (inset by 1 cm) and its bottom no more than 3 cm above the
destination's support surface — in a container, on a plate, or on the lower block.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.task import Episode, Layout, Placer, Task
from scenes.tasks.common import (
    INSTANCE_COLOURS,
    RoleChoices,
    build,
    choice,
    draw_colour,
    draw_size,
    held,
    pick,
    pick_template,
    place,
    resting,
)

TEMPLATES = (
    "pick up the {obj} and place it {prep} the {dest}",
    "put the {obj} {prep} the {dest}",
    "place the {obj} {prep} the {dest}",
    "move the {obj} over to the {dest}",
)
STACK_TEMPLATES = (
    "stack the {obj} on the {dest}",
    "put the {obj} on top of the {dest}",
    "place the {obj} onto the {dest}",
)


@dataclass(frozen=True)
class PickPlaceConfig:
    """A pick-and-place task: what is moved (``obj``) and where it goes (``dest``).

    Attributes:
        name: task id.
        obj, dest: object choices per variant.
        prep: preposition in the instruction (``"in"`` or ``"on"``).
        skill: ``pick_place`` or ``stacking``.
    """

    name: str
    obj: RoleChoices
    dest: RoleChoices
    prep: str
    skill: str = "pick_place"


class PickPlaceTask(Task):
    horizon_s = 14.0

    def __init__(self, cfg: PickPlaceConfig) -> None:
        self.cfg = cfg
        self.name = cfg.name
        self.skill = cfg.skill

    def populate(self, spec, rng, variant, placer: Placer) -> Layout:
        oc, dc = self.cfg.obj.pick(variant), self.cfg.dest.pick(variant)
        d_size = draw_size(dc, rng)
        o_size = draw_size(oc, rng)
        d_colour = draw_colour(dc, rng)
        o_colour = draw_colour(oc, rng, exclude={d_colour})
        # Destination first (the bigger footprint), then the object 15–35 cm away from it.
        d_rad = float(np.hypot(d_size[0], d_size[2] if dc.shape == "bin" else d_size[0])) + 0.02
        d_xy = placer.sample(d_rad, x_range=(0.4, 0.66), y_range=(-0.26, 0.26))
        o_xy = None
        for _ in range(100):
            cand = placer.sample(0.06, x_range=(0.36, 0.66), y_range=(-0.28, 0.28))
            if cand is None:
                break
            if 0.15 <= np.linalg.norm(cand - d_xy) <= 0.38:
                o_xy = cand
                break
            placer.discs.pop()
        if d_xy is None or o_xy is None:
            raise RuntimeError(f"{self.name}: could not place objects")
        d_yaw = float(rng.uniform(-0.6, 0.6))
        o_yaw = float(rng.uniform(-np.pi / 2, np.pi / 2))
        dest = build(spec, "dest", "target", dc, d_size, d_colour, d_xy, d_yaw, free=True)
        obj = build(spec, "obj", "source", oc, o_size, o_colour, o_xy, o_yaw)
        return Layout(objects=[obj, dest], target="obj")

    @property
    def templates(self) -> tuple[str, ...]:
        return STACK_TEMPLATES if self.skill == "stacking" else TEMPLATES

    def instruction(self, layout: Layout, rng) -> str:
        obj, dest = layout.objects[0], layout.objects[1]
        return pick_template(rng, self.templates).format(obj=obj.phrase, dest=dest.phrase, prep=self.cfg.prep)

    # ------------------------------------------------------------ geometry
    @staticmethod
    def support_z(ep: Episode, dest) -> float:
        """Height of the surface the object ends up on, metres."""
        T = ep.body_pose(dest.body)
        shape = dest.extra["shape"]
        if shape in ("bowl", "bin", "cup"):
            return T[2, 3] + 0.008
        if shape == "plate":
            return T[2, 3] + dest.size_m[2]
        return T[2, 3] + dest.size_m[2]  # a block: its top face

    @staticmethod
    def inside_footprint(ep: Episode, obj, dest, inset_m: float = 0.01) -> bool:
        T = ep.body_pose(dest.body)
        p = T[:3, :3].T @ (ep.body_pose(obj.body)[:3, 3] - T[:3, 3])
        if dest.extra["shape"] in ("bin", "box"):
            return abs(p[0]) <= dest.size_m[0] - inset_m and abs(p[1]) <= dest.size_m[1] - inset_m
        return float(np.hypot(p[0], p[1])) <= dest.size_m[0] - inset_m

    def progress(self, ep: Episode) -> dict:
        obj, dest = ep.objects["obj"], ep.objects["dest"]
        bottom = ep.body_pose(obj.body)[2, 3] - obj.size_m[2]
        return {
            "inside": self.inside_footprint(ep, obj, dest),
            "height_above_support_m": float(bottom - self.support_z(ep, dest)),
            "resting": resting(ep, obj.body),
            "held": held(ep, obj.body),
        }

    def success(self, ep: Episode) -> bool:
        p = self.progress(ep)
        return bool(p["inside"] and -0.02 <= p["height_above_support_m"] <= 0.03 and p["resting"] and not p["held"])

    def oracle(self, ep: Episode) -> None:
        obj, dest = ep.objects["obj"], ep.objects["dest"]
        T_grasp = pick(ep, obj)
        grasp_above_bottom = T_grasp[2, 3] - (ep.recording.body_pos_m[obj.body][0][2] - obj.size_m[2])
        T_dest = ep.body_pose(dest.body)
        release_z = self.support_z(ep, dest) + grasp_above_bottom + 0.015
        carry_z = max(ep.commanded_tcp()[2, 3], release_z + 0.08)
        place(ep, T_dest[:2, 3], release_z, carry_z=carry_z)
        ep.wait(0.5)


PLATE = RoleChoices(
    train=choice("plate", "plate", (0.075, 0.006, 0), (0.09, 0.008, 0), mass=0.4),
    instance=choice("plate", "plate", (0.095, 0.005, 0), (0.105, 0.007, 0), INSTANCE_COLOURS, mass=0.4),
    category=choice("plate", "plate", (0.075, 0.006, 0), (0.09, 0.008, 0), mass=0.4),
)
BASKET = RoleChoices(
    train=choice("basket", "bin", (0.075, 0.05, 0.075), (0.09, 0.06, 0.09), mass=0.5),
    instance=choice("basket", "bin", (0.07, 0.07, 0.095), (0.08, 0.08, 0.1), INSTANCE_COLOURS, mass=0.5),
    category=choice("basket", "bin", (0.075, 0.05, 0.075), (0.09, 0.06, 0.09), mass=0.5),
)
BOX = RoleChoices(
    train=choice("box", "bin", (0.08, 0.035, 0.065), (0.1, 0.045, 0.08), synonyms=("crate",), mass=0.5),
    instance=choice(
        "box", "bin", (0.1, 0.03, 0.06), (0.11, 0.04, 0.065), INSTANCE_COLOURS, synonyms=("crate",), mass=0.5
    ),
    category=choice("box", "bin", (0.08, 0.035, 0.065), (0.1, 0.045, 0.08), synonyms=("crate",), mass=0.5),
)
BLOCK = RoleChoices(
    train=choice("block", "box", (0.018, 0.025, 0.018), (0.024, 0.035, 0.025), synonyms=("cube",)),
    instance=choice("block", "box", (0.015, 0.035, 0.015), (0.018, 0.045, 0.03), INSTANCE_COLOURS, synonyms=("cube",)),
    category=choice("soap bar", "box", (0.022, 0.04, 0.012), (0.026, 0.045, 0.015), synonyms=("soap",)),
)
CAN = RoleChoices(
    train=choice("can", "cylinder", (0.025, 0.045, 0), (0.03, 0.055, 0), synonyms=("tin",), mass=0.15),
    instance=choice(
        "can", "cylinder", (0.02, 0.03, 0), (0.024, 0.035, 0), INSTANCE_COLOURS, synonyms=("tin",), mass=0.12
    ),
    category=choice("jar", "cylinder", (0.031, 0.035, 0), (0.033, 0.04, 0), mass=0.15),
)
APPLE = RoleChoices(
    train=choice("apple", "sphere", (0.027, 0, 0), (0.032, 0, 0), ("red", "green", "yellow"), mass=0.12),
    instance=choice("apple", "sphere", (0.022, 0, 0), (0.026, 0, 0), ("pink", "orange", "brown"), mass=0.1),
    category=choice("peach", "sphere", (0.028, 0, 0), (0.032, 0, 0), ("orange", "pink", "yellow"), mass=0.12),
)
RED_BLOCK = RoleChoices(
    train=choice("block", "box", (0.02, 0.02, 0.02), (0.024, 0.024, 0.022), synonyms=("cube",)),
    instance=choice("block", "box", (0.017, 0.02, 0.017), (0.019, 0.03, 0.02), INSTANCE_COLOURS, synonyms=("cube",)),
    category=choice("dice", "box", (0.018, 0.018, 0.018), (0.019, 0.019, 0.019), ("white", "red")),
)
BASE_BLOCK = RoleChoices(
    train=choice("block", "box", (0.03, 0.03, 0.025), (0.035, 0.035, 0.03), synonyms=("cube",), mass=0.3),
    instance=choice(
        "block", "box", (0.035, 0.04, 0.02), (0.04, 0.045, 0.025), INSTANCE_COLOURS, synonyms=("cube",), mass=0.3
    ),
    category=choice("book", "box", (0.05, 0.07, 0.015), (0.055, 0.08, 0.02), mass=0.3),
)

TASKS = [
    PickPlaceTask(PickPlaceConfig("pick_block_plate", BLOCK, PLATE, "on")),
    PickPlaceTask(PickPlaceConfig("pick_can_basket", CAN, BASKET, "in")),
    PickPlaceTask(PickPlaceConfig("pick_apple_box", APPLE, BOX, "in")),
    PickPlaceTask(PickPlaceConfig("stack_blocks", RED_BLOCK, BASE_BLOCK, "on", skill="stacking")),
]
