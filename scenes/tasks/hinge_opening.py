"""Skill ``hinge_opening``: swing open a cabinet door, a microwave's door, a chest's lid.

Each fixture is static and faces the robot (its front normal within ±25° of the line to the
base); its moving part is a separate object on a hinge joint (see ``articulated``).

Success: the part's hinge stands at ≥ 60 % of its range at the end of the episode.

Oracle (privileged state: the handle geom's pose, the hinge's anchor and axis from
``data.xanchor``/``xaxis``, its range): approach the handle from in front and above
(pre-grasp 10 cm back along the approach), close on it, carry the TCP along the arc about
the hinge axis to 88–92 % of the range, open and back off.

- ``open_cabinet_door``: vertical hinge on either side, vertical bar near the free edge; the
  hand turns with the door.
- ``open_microwave``: a box with a control panel on the right, its door hinged on the left
  (as seen from the robot), vertical bar on the right; the hand turns with the door.
- ``open_chest_lid``: the lid hinges on the back top edge; the horizontal bar on its front is
  lifted along the arc past vertical (the lid then rests open under its weight). The hand
  turns less than the lid (the arm cannot follow a lid past vertical) and the round bar
  turns between the pads.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot.commander import CONTROL_DT_S
from robot.grasps import tilted_approach
from scenes import objects as O
from scenes.task import Episode, Placer
from scenes.tasks.articulated import (
    FIXTURE,
    PART,
    FixtureChoice,
    OpeningConfig,
    OpeningTask,
    bar_pose,
    draw_options,
    hinge_arc_path,
    joint_line,
    place_facing_robot,
)
from scenes.tasks.common import RoleChoices

KINDS = ("door", "microwave", "chest")

DOOR_TEMPLATES = (
    "open the {part} of the {fixture}",
    "swing open the {fixture}'s {part}",
    "pull the {fixture}'s {part} open",
    "open the {fixture}'s {part}",
)
MICROWAVE_TEMPLATES = (
    "open the {fixture}",
    "open the {part} of the {fixture}",
    "pull the {fixture}'s {part} open",
    "swing the {fixture}'s {part} open",
)
LID_TEMPLATES = (
    "open the {part} of the {fixture}",
    "lift the {fixture}'s {part}",
    "open the {fixture}",
    "lift open the {part} of the {fixture}",
)


@dataclass(frozen=True)
class HingeOpeningConfig(OpeningConfig):
    """A hinge-opening task (fields as :class:`OpeningConfig`; ``kind`` one of :data:`KINDS`).

    Attributes:
        tilt_rad: downward pitch of the approach to the handle.
        swing_speed_rad_s: mean angular speed of the opening stroke.
        hand_turn_max_rad: the most the hand turns with the part (the rest the bar turns
            between the pads); ``None``: the hand turns as far as the part.
    """

    tilt_rad: float = 1.3
    swing_speed_rad_s: float = 0.45
    hand_turn_max_rad: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.kind not in KINDS:
            raise ValueError(f"{self.name}: kind must be one of {KINDS}, got {self.kind!r}")
        if not 0.5 <= self.tilt_rad <= np.pi / 2:
            raise ValueError(f"{self.name}: tilt_rad must lie in [0.5, pi/2], got {self.tilt_rad}")
        if self.swing_speed_rad_s <= 0:
            raise ValueError(f"{self.name}: swing_speed_rad_s must be positive")


class HingeOpeningTask(OpeningTask):
    skill = "hinge_opening"

    def __init__(self, cfg: HingeOpeningConfig) -> None:
        super().__init__(cfg)
        self.cfg: HingeOpeningConfig = cfg

    # ------------------------------------------------------------ scene
    def build(self, spec, rng, choice: FixtureChoice, placer: Placer, colours: dict):
        half = rng.uniform(choice.half_lo, choice.half_hi)
        opts = draw_options(choice, rng)
        rgba, part_rgba, handle_rgba = (O.COLOURS[colours[k]] for k in ("fixture", "part", "handle"))
        hx, hy, hz = half
        if self.cfg.kind in ("door", "microwave"):
            side = 1 if self.cfg.kind == "microwave" else int(rng.choice([-1, 1]))
            w = 2 * hy * (1 - opts.get("panel_frac", 0.0))  # door width
            # Where the door swings and the gripper comes in: a disc over the swept quarter.
            sweep = ((-hx - 0.55 * w, side * (hy - 0.5 * w), 0.8 * w),)
            front_x, front_y = (0.52, 0.56), (-0.12, 0.12)
            centre, yaw = place_facing_robot(rng, placer, half, front_x, front_y, keep_out=sweep)
            window = O.COLOURS["black"] if self.cfg.kind == "microwave" else None
            panel_rgba = O.COLOURS["black"] if colours["fixture"] != "black" else O.COLOURS["grey"]
            O.add_hinged_door_cabinet(
                spec,
                FIXTURE,
                (centre[0], centre[1], hz),
                yaw,
                half,
                rgba,
                part_rgba,
                handle_rgba,
                hinge_side=side,
                panel_rgba=panel_rgba,
                window_rgba=window,
                **opts,
            )
            return half, {"handle_geom": f"{FIXTURE}_handle_bar", "part_half_m": (0.007, w / 2, hz), "hinge_side": side}
        centre, yaw = place_facing_robot(
            rng, placer, half, (0.42, 0.46), (-0.14, 0.14), keep_out=((-hx - 0.06, 0.0, 0.08),)
        )
        O.add_hinged_lid_chest(
            spec, FIXTURE, (centre[0], centre[1], hz), yaw, half, rgba, part_rgba, handle_rgba, **opts
        )
        return half, {"handle_geom": f"{FIXTURE}_handle_bar", "part_half_m": (hx, hy, 0.006)}

    # ------------------------------------------------------------ oracle
    def grasp_spec(self, ep: Episode):
        part = ep.objects[PART]
        centre, bar_axis = bar_pose(ep, part.extra["handle_geom"])
        R_part = ep.body_pose(part.body)[:3, :3]
        approach = tilted_approach(R_part[:, 0], self.cfg.tilt_rad)  # the part's local +x: into its face
        if self.cfg.kind == "chest":
            # Fingers close across the bar; narrowed so the far one clears the lid's edge.
            return centre, approach, np.cross(bar_axis, approach), 0.02
        return centre + np.array([0.0, 0.0, 0.02]), approach, R_part[:, 1], None  # the bar's upper half

    def opening_path(self, ep: Episode, T0: np.ndarray, target_q: float) -> np.ndarray:
        joint = ep.objects[PART].joint
        anchor, axis = joint_line(ep, joint)
        angle = target_q - ep.joint_pos(joint)
        hand = angle if self.cfg.hand_turn_max_rad is None else min(angle, self.cfg.hand_turn_max_rad)
        duration = 0.8 + abs(angle) / self.cfg.swing_speed_rad_s
        return hinge_arc_path(T0, anchor, axis, angle, hand, duration, CONTROL_DT_S)


def _f(category, part, lo, hi, colours, part_colours=(), synonyms=(), part_synonyms=(), **options) -> FixtureChoice:
    return FixtureChoice(
        category,
        part,
        lo,
        hi,
        colours,
        part_colours=part_colours,
        synonyms=synonyms,
        part_synonyms=part_synonyms,
        options=options,
    )


TRAIN_WOOD = ("white", "brown", "grey", "black")
INSTANCE_WOOD = ("navy", "teal", "beige", "orange")

CABINET_DOOR = RoleChoices(
    train=_f(
        "cabinet",
        "door",
        (0.08, 0.09, 0.1),
        (0.095, 0.12, 0.13),
        TRAIN_WOOD,
        part_colours=("white", "brown", "grey", "black"),
        synonyms=("cupboard",),
        range_rad=1.65,
    ),
    instance=_f(
        "cabinet",
        "door",
        (0.08, 0.075, 0.09),
        (0.09, 0.085, 0.1),
        INSTANCE_WOOD,
        part_colours=("teal", "beige", "orange"),
        synonyms=("cupboard",),
        range_rad=1.65,
        handle_len_m=0.07,
    ),
    category=_f(
        "wardrobe",
        "door",
        (0.09, 0.08, 0.14),
        (0.095, 0.09, 0.16),
        ("brown", "white", "beige"),
        part_colours=("brown", "white", "beige"),
        synonyms=("closet",),
        range_rad=1.65,
        handle_len_m=0.14,
    ),
)
MICROWAVE = RoleChoices(
    train=_f(
        "microwave",
        "door",
        (0.085, 0.14, 0.09),
        (0.095, 0.16, 0.105),
        ("black", "white", "silver", "grey"),
        synonyms=("microwave oven",),
        range_rad=1.7,
        panel_frac=(0.22, 0.28),
        handle_len_m=0.09,
        handle_z_frac=0.65,
    ),
    instance=_f(
        "microwave",
        "door",
        (0.08, 0.12, 0.08),
        (0.09, 0.13, 0.09),
        ("red", "navy", "beige", "teal"),
        synonyms=("microwave oven",),
        range_rad=1.7,
        panel_frac=(0.28, 0.32),
        handle_len_m=0.07,
        handle_z_frac=0.65,
    ),
    category=_f(
        "safe",
        "door",
        (0.09, 0.11, 0.11),
        (0.1, 0.12, 0.12),
        ("grey", "green", "black"),
        part_colours=("grey", "green", "black"),
        synonyms=("strongbox",),
        range_rad=1.65,
        panel_frac=0.0,
        handle_len_m=0.08,
    ),
)
CHEST = RoleChoices(
    train=_f(
        "chest",
        "lid",
        (0.08, 0.12, 0.05),
        (0.09, 0.15, 0.065),
        ("brown", "white", "black", "red"),
        part_colours=("brown", "white", "black", "red"),
        synonyms=("trunk",),
        range_rad=1.9,
        standoff_m=0.045,
    ),
    instance=_f(
        "chest",
        "lid",
        (0.075, 0.16, 0.07),
        (0.08, 0.18, 0.08),
        ("navy", "teal", "beige", "orange"),
        part_colours=("navy", "teal", "beige", "orange"),
        synonyms=("trunk",),
        range_rad=1.9,
        handle_len_m=0.14,
        standoff_m=0.045,
    ),
    category=_f(
        "toolbox",
        "lid",
        (0.06, 0.15, 0.055),
        (0.07, 0.18, 0.065),
        ("red", "blue", "yellow", "green"),
        part_colours=("red", "blue", "yellow", "green"),
        synonyms=("tool box",),
        range_rad=1.9,
        handle_len_m=0.08,
        standoff_m=0.045,
    ),
)

TASKS = [
    HingeOpeningTask(HingeOpeningConfig("open_cabinet_door", "door", CABINET_DOOR, DOOR_TEMPLATES, open_frac=0.88)),
    HingeOpeningTask(HingeOpeningConfig("open_microwave", "microwave", MICROWAVE, MICROWAVE_TEMPLATES, open_frac=0.88)),
    HingeOpeningTask(
        HingeOpeningConfig(
            "open_chest_lid", "chest", CHEST, LID_TEMPLATES, open_frac=0.92, tilt_rad=1.35, hand_turn_max_rad=0.55
        )
    ),
]
