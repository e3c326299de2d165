"""Skill ``slide_opening``: pull a drawer out, slide a cabinet door aside, slide a box's lid open.

Each fixture is static and faces the robot (its front normal within ±25° of the line to the
base); its moving part is a separate object on a slide joint (see ``articulated``).

Success: the part's slide joint stands at ≥ 60 % of its range at the end of the episode.

Oracle (privileged state: the handle geom's pose, the joint's axis and range): approach the
handle from in front (pre-grasp 10 cm back along the approach), close on it, carry the TCP
along the joint axis to 90 % of the range, open and back off.

- ``open_drawer``: the horizontal bar is grasped from the front and steeply above (the
  fingers close across the bar in the vertical plane, the far finger behind the bar pulls).
- ``open_sliding_door``: the vertical bar is grasped from the front, tilted down; the fingers
  close along the slide axis, so the pull is a push of a pad, not friction.
- ``open_sliding_lid``: the knob is grasped from above, fingers closing along the slide axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    joint_line,
    place_facing_robot,
    slide_path,
)
from scenes.tasks.common import RoleChoices

KINDS = ("drawer", "sliding_door", "sliding_lid")

DRAWER_TEMPLATES = (
    "open the {part} of the {fixture}",
    "pull open the {fixture}'s {part}",
    "pull the {part} of the {fixture} out",
    "slide the {fixture}'s {part} open",
)
SLIDING_DOOR_TEMPLATES = (
    "slide open the {part} of the {fixture}",
    "open the {fixture}'s sliding {part}",
    "slide the {fixture}'s {part} aside",
    "open the {part} of the {fixture}",
)
SLIDING_LID_TEMPLATES = (
    "slide the {part} of the {fixture} open",
    "open the {fixture}'s sliding {part}",
    "slide open the {fixture}'s {part}",
    "open the {part} of the {fixture}",
)


@dataclass(frozen=True)
class SlideOpeningConfig(OpeningConfig):
    """A slide-opening task (fields as :class:`OpeningConfig`; ``kind`` one of :data:`KINDS`).

    Attributes:
        tilt_rad: downward pitch of the approach to a handle on a vertical face.
        pull_speed_m_s: mean speed of the opening stroke, m/s.
    """

    tilt_rad: float = 1.3
    pull_speed_m_s: float = 0.08

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.kind not in KINDS:
            raise ValueError(f"{self.name}: kind must be one of {KINDS}, got {self.kind!r}")
        if not 0.5 <= self.tilt_rad <= np.pi / 2:
            raise ValueError(f"{self.name}: tilt_rad must lie in [0.5, pi/2], got {self.tilt_rad}")


class SlideOpeningTask(OpeningTask):
    skill = "slide_opening"

    def __init__(self, cfg: SlideOpeningConfig) -> None:
        super().__init__(cfg)
        self.cfg: SlideOpeningConfig = cfg

    # ------------------------------------------------------------ scene
    def build(self, spec, rng, choice: FixtureChoice, placer: Placer, colours: dict):
        half = rng.uniform(choice.half_lo, choice.half_hi)
        opts = draw_options(choice, rng)
        rgba, part_rgba, handle_rgba = (O.COLOURS[colours[k]] for k in ("fixture", "part", "handle"))
        hx, hy, hz = half
        if self.cfg.kind == "drawer":
            travel = opts.pop("travel_frac") * 2 * hx
            reach = travel + 0.08  # the drawer out plus the gripper in front of it
            centre, yaw = place_facing_robot(
                rng,
                placer,
                half,
                (0.49, 0.54),
                (-0.15, 0.15),
                keep_out=((-hx - reach / 2, 0.0, float(np.hypot(reach / 2, hy))),),
            )
            O.add_drawer_cabinet(
                spec, FIXTURE, (centre[0], centre[1], hz), yaw, half, rgba, handle_rgba, travel_m=travel, **opts
            )
            part_half = (hx, hy, opts["drawer_h_m"] / 2)
            handle = f"{FIXTURE}_handle_bar"
        elif self.cfg.kind == "sliding_door":
            sign = int(rng.choice([-1, 1]))
            centre, yaw = place_facing_robot(
                rng, placer, half, (0.48, 0.54), (-0.12, 0.12), keep_out=((-hx - 0.09, 0.0, float(np.hypot(0.09, hy))),)
            )
            O.add_sliding_door_cabinet(
                spec,
                FIXTURE,
                (centre[0], centre[1], hz),
                yaw,
                half,
                rgba,
                part_rgba,
                handle_rgba,
                slide_sign=sign,
                **opts,
            )
            part_half = (0.006, (hy + 0.01) / 2, hz)
            handle = f"{FIXTURE}_handle_bar"
        else:
            sign = int(rng.choice([-1, 1]))
            travel = 2 * hy * opts.get("travel_frac", 0.6)
            centre, yaw = place_facing_robot(
                rng,
                placer,
                half,
                (0.36, 0.46),
                (-0.14, 0.14),
                keep_out=((0.0, sign * travel, float(np.hypot(hx, hy))),),
            )
            O.add_sliding_lid_box(
                spec,
                FIXTURE,
                (centre[0], centre[1], hz),
                yaw,
                half,
                rgba,
                part_rgba,
                handle_rgba,
                slide_sign=sign,
                **opts,
            )
            part_half = (hx, hy, 0.006)
            handle = f"{FIXTURE}_knob"
        return half, {"handle_geom": handle, "part_half_m": part_half}

    # ------------------------------------------------------------ oracle
    def grasp_spec(self, ep: Episode):
        part = ep.objects[PART]
        centre, bar_axis = bar_pose(ep, part.extra["handle_geom"])
        _, slide_axis = joint_line(ep, part.joint)
        inward = ep.body_pose(FIXTURE)[:3, 0]  # the fixture's local +x: into its front
        if self.cfg.kind == "drawer":
            approach = tilted_approach(inward, self.cfg.tilt_rad)
            # Fingers close across the bar; narrowed so the far one fits behind it.
            return centre, approach, np.cross(bar_axis, approach), 0.02
        if self.cfg.kind == "sliding_door":
            approach = tilted_approach(inward, self.cfg.tilt_rad)
            return centre + np.array([0.0, 0.0, 0.02]), approach, slide_axis, None  # the bar's upper half
        return centre, np.array([0.0, 0.0, -1.0]), slide_axis, 0.03

    def opening_path(self, ep: Episode, T0: np.ndarray, target_q: float) -> np.ndarray:
        joint = ep.objects[PART].joint
        _, axis = joint_line(ep, joint)
        return slide_path(T0, axis, target_q - ep.joint_pos(joint), self.cfg.pull_speed_m_s)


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

DRAWER = RoleChoices(
    train=_f(
        "cabinet",
        "drawer",
        (0.09, 0.12, 0.075),
        (0.1, 0.15, 0.1),
        TRAIN_WOOD,
        synonyms=("cupboard",),
        drawer_h_m=(0.08, 0.1),
        travel_frac=(0.6, 0.66),
        handle_len_m=(0.08, 0.11),
    ),
    instance=_f(
        "cabinet",
        "drawer",
        (0.085, 0.16, 0.065),
        (0.095, 0.18, 0.075),
        INSTANCE_WOOD,
        synonyms=("cupboard",),
        drawer_h_m=(0.07, 0.08),
        travel_frac=(0.6, 0.66),
        handle_len_m=(0.12, 0.14),
    ),
    category=_f(
        "nightstand",
        "drawer",
        (0.09, 0.1, 0.11),
        (0.1, 0.11, 0.13),
        ("beige", "brown", "white"),
        synonyms=("bedside table",),
        drawer_h_m=(0.07, 0.08),
        travel_frac=(0.6, 0.66),
        handle_len_m=(0.07, 0.08),
    ),
)
SLIDING_DOOR = RoleChoices(
    train=_f(
        "cabinet",
        "door",
        (0.08, 0.14, 0.1),
        (0.095, 0.17, 0.12),
        TRAIN_WOOD,
        part_colours=("white", "grey", "brown", "black"),
        synonyms=("cupboard",),
        part_synonyms=("panel",),
    ),
    instance=_f(
        "cabinet",
        "door",
        (0.08, 0.12, 0.09),
        (0.09, 0.13, 0.1),
        INSTANCE_WOOD,
        part_colours=("teal", "beige", "orange"),
        synonyms=("cupboard",),
        part_synonyms=("panel",),
        handle_len_m=0.08,
    ),
    category=_f(
        "sideboard",
        "door",
        (0.08, 0.18, 0.085),
        (0.09, 0.2, 0.095),
        ("brown", "white", "beige"),
        part_colours=("grey", "black", "beige"),
        synonyms=("buffet",),
        part_synonyms=("panel",),
        handle_len_m=0.08,
        lip_m=0.025,
    ),
)
SLIDING_LID = RoleChoices(
    train=_f(
        "box",
        "lid",
        (0.07, 0.08, 0.04),
        (0.09, 0.11, 0.06),
        ("brown", "white", "red", "blue", "green"),
        part_colours=("white", "brown", "black", "yellow"),
        synonyms=("crate",),
        travel_frac=0.6,
    ),
    instance=_f(
        "box",
        "lid",
        (0.1, 0.1, 0.03),
        (0.11, 0.12, 0.035),
        ("purple", "orange", "pink", "cyan"),
        part_colours=("teal", "navy", "beige"),
        synonyms=("crate",),
        travel_frac=0.55,
    ),
    category=_f(
        "pencil case",
        "lid",
        (0.04, 0.11, 0.022),
        (0.045, 0.13, 0.026),
        ("blue", "red", "green", "yellow"),
        part_colours=("black", "white", "silver"),
        synonyms=("pencil box",),
        travel_frac=0.6,
    ),
)

TASKS = [
    SlideOpeningTask(SlideOpeningConfig("open_drawer", "drawer", DRAWER, DRAWER_TEMPLATES, tilt_rad=1.35)),
    SlideOpeningTask(
        SlideOpeningConfig("open_sliding_door", "sliding_door", SLIDING_DOOR, SLIDING_DOOR_TEMPLATES, tilt_rad=1.3)
    ),
    SlideOpeningTask(SlideOpeningConfig("open_sliding_lid", "sliding_lid", SLIDING_LID, SLIDING_LID_TEMPLATES)),
]
