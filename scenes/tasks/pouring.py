"""Skill ``pouring``: pour the beads from one container into another.

The source container (cup, mug, glass) holds a few beads — small free spheres. The oracle
grasps it from the side, carries it beside the destination (bowl, pot, tray) and tips it
about its lip, which stays above the destination while the beads roll out.

Success: at least 50 % of the beads end inside the destination (within its inner footprint,
above its bottom and below its rim + 1 cm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot.grasps import pre_grasps, side_grasp_plan
from robot.motion import arc_path, linear_path, pose
from scenes import objects as O
from scenes.task import Episode, Layout, Placer, Task
from scenes.tasks.common import (
    INSTANCE_COLOURS,
    RoleChoices,
    build,
    choice,
    draw_colour,
    draw_size,
    pick_template,
)

TEMPLATES = (
    "pour the beads from the {src} into the {dest}",
    "pour the {src} into the {dest}",
    "empty the {src} into the {dest}",
    "pour the beads in the {src} into the {dest}",
)
BEAD_RGBA = (0.95, 0.75, 0.1, 1.0)
# Corners of the Panda hand's bounding box in the TCP frame, metres (x across the palm,
# y along the finger travel, z toward the fingertips; the TCP sits between the pads).
HAND_CORNERS_TCP = np.array(
    [[sx * 0.03, sy * 0.105, z] for sx in (-1, 1) for sy in (-1, 1) for z in (-0.11, -0.06)]
    + [[sx * 0.011, sy * 0.05, z] for sx in (-1, 1) for sy in (-1, 1) for z in (-0.05, 0.012)]
)


@dataclass(frozen=True)
class PouringConfig:
    """A pouring task.

    Attributes:
        name: task id.
        src: the container poured from (shape ``cup`` or ``mug``: size = (radius, height, 0)).
        dest: the container poured into (``bowl``: (radius, height, 0); ``bin``: (half x, height, half y)).
        n_beads: beads in the source.
        bead_radius_m: bead radius.
        tilt_rad: how far the oracle tips the source.
    """

    name: str
    src: RoleChoices
    dest: RoleChoices
    n_beads: int = 6
    bead_radius_m: float = 0.0065
    tilt_rad: float = np.deg2rad(150)

    def __post_init__(self) -> None:
        if not 1 <= self.n_beads <= 16:
            raise ValueError(f"n_beads must lie in 1…16, got {self.n_beads}")


class PouringTask(Task):
    skill = "pouring"
    horizon_s = 16.0

    def __init__(self, cfg: PouringConfig) -> None:
        self.cfg = cfg
        self.name = cfg.name

    def populate(self, spec, rng, variant, placer: Placer) -> Layout:
        sc, dc = self.cfg.src.pick(variant), self.cfg.dest.pick(variant)
        s_size, d_size = draw_size(sc, rng), draw_size(dc, rng)
        d_colour = draw_colour(dc, rng)
        s_colour = draw_colour(sc, rng, exclude={d_colour, "yellow"})
        d_rad = float(np.hypot(d_size[0], d_size[2])) if dc.shape == "bin" else float(d_size[0])
        d_xy = placer.sample(d_rad + 0.02, x_range=(0.45, 0.62), y_range=(-0.2, 0.2))
        s_xy = None
        for _ in range(100):
            cand = placer.sample(s_size[0] + 0.05, x_range=(0.4, 0.66), y_range=(-0.3, 0.3))
            if cand is None:
                break
            if (
                0.16 <= np.linalg.norm(cand - d_xy) <= 0.32
                and 0.42 <= np.linalg.norm(cand) <= 0.66
                and _corridor_clear(cand, d_xy, d_rad + s_size[0] + 0.05)
            ):
                s_xy = cand
                break
            placer.discs.pop()
        if d_xy is None or s_xy is None:
            raise RuntimeError(f"{self.name}: could not place the containers")
        # A mug's handle points away from the robot, out of the gripper's way.
        s_yaw = float(np.pi / 2 + rng.uniform(-0.4, 0.4)) if sc.shape == "mug" else float(rng.uniform(-np.pi, np.pi))
        dest = build(spec, "dest", "target", dc, d_size, d_colour, d_xy, float(rng.uniform(-0.5, 0.5)))
        src = build(spec, "src", "source", sc, s_size, s_colour, s_xy, s_yaw)
        inner_r = s_size[0] - 0.007
        spacing = min(2.3 * self.cfg.bead_radius_m, np.sqrt(2) * (inner_r - self.cfg.bead_radius_m) - 0.001)
        if spacing < 2.05 * self.cfg.bead_radius_m:
            raise ValueError(
                f"{self.name}: beads of radius {self.cfg.bead_radius_m} m do not fit a "
                f"{sc.category} of inner radius {inner_r:.3f} m"
            )
        beads = O.add_beads(
            spec, "bead", (s_xy[0], s_xy[1], 0.008), self.cfg.n_beads, self.cfg.bead_radius_m, BEAD_RGBA, spacing
        )
        return Layout(objects=[src, dest], target="src", params={"beads": beads, "tracked_bodies": beads})

    @property
    def templates(self) -> tuple[str, ...]:
        return TEMPLATES

    def instruction(self, layout: Layout, rng) -> str:
        src, dest = layout.objects[0], layout.objects[1]
        return pick_template(rng, self.templates).format(src=src.phrase, dest=dest.phrase)

    # ------------------------------------------------------------ verdict
    @staticmethod
    def inside(ep: Episode, dest, xyz: np.ndarray) -> bool:
        T = ep.body_pose(dest.body)
        p = T[:3, :3].T @ (xyz - T[:3, 3])
        height = 2 * dest.size_m[2]
        if not 0.0 <= p[2] <= height + 0.01:
            return False
        if dest.extra["shape"] == "bin":
            return abs(p[0]) <= dest.size_m[0] - 0.004 and abs(p[1]) <= dest.size_m[1] - 0.004
        return float(np.hypot(p[0], p[1])) <= dest.size_m[0] - 0.004

    def progress(self, ep: Episode) -> dict:
        dest = ep.objects["dest"]
        beads = ep.layout.params["beads"]
        n_in = sum(self.inside(ep, dest, ep.body_pose(b)[:3, 3]) for b in beads)
        return {"beads_in_dest": int(n_in), "beads": len(beads), "fraction": n_in / len(beads)}

    def success(self, ep: Episode) -> bool:
        return self.progress(ep)["fraction"] >= 0.5

    # ------------------------------------------------------------ oracle
    def oracle(self, ep: Episode) -> None:
        src, dest = ep.objects["src"], ep.objects["dest"]
        radius, height = src.size_m[0], 2 * src.size_m[2]
        T_src = ep.body_pose(src.body)
        c = T_src[:3, 3]
        grasp_z = 0.6 * height  # the fingers stay clear of the beads' way out over the rim
        R, d, q_pre = side_grasp_plan(ep, c + np.array([0.0, 0.0, grasp_z]))
        T_grasp = pose(R, [c[0], c[1], c[2] + grasp_z])
        # Turn the hand level high above the cup (fingers straddling its axis), then come
        # straight down around it: there is no room to approach from behind near the base.
        pre, pre2 = pre_grasps(T_grasp, d)
        ep.move_to_joint(pre, q_seed=q_pre)
        ep.move_to(pre2, 0.8)
        ep.move_to(T_grasp, 0.8)
        ep.grip(close=True, duration_s=0.6, squeeze_to_m=max(0.0, radius - 0.012))
        lifted = T_grasp.copy()
        lifted[2, 3] += 0.14
        ep.move_to(lifted, 0.9)

        # Pour by turning the wrist's last joint alone: the TCP stays put above the
        # destination and the cup tips about the TCP's z axis (≈ the approach direction).
        # Which way to turn is decided by that joint's remaining travel.
        dest_c = ep.body_pose(dest.body)[:3, 3]
        dest_top = dest_c[2] + 2 * dest.size_m[2]
        dest_r = min(dest.size_m[0], dest.size_m[1])
        axis = R[:, 2]
        mouth_m = height - grasp_z  # TCP → rim along the cup axis
        # The hand (±10.5 cm across) sweeps a circle about the TCP: keep it 2 cm over the rim;
        # the upright cup's bottom must clear the rim too.
        tcp_z = dest_top + max(0.125, grasp_z + 0.02)
        # Minimum-jerk peaks at 1.875 × the mean speed; the IK may use half the joint's limit.
        tilt_s = 1.1 * 1.875 * self.cfg.tilt_rad / (0.5 * ep.robot.max_vel_rad_s[-1])
        best = None
        for sign in (1.0, -1.0):
            tip_dir = np.cross(sign * axis, [0.0, 0.0, 1.0])  # horizontal way the mouth swings
            tip_dir[2] = 0.0
            tip_dir /= np.linalg.norm(tip_dir)
            s_end = np.sin(self.cfg.tilt_rad) * mouth_m
            # Beads leave the tipped mouth moving along tip_dir: aim the mouth short of the centre.
            aim = np.array([dest_c[0], dest_c[1], tcp_z]) - 0.4 * dest_r * tip_dir
            tcp = aim - s_end * tip_dir
            T0 = pose(R, tcp)
            carry_s = 1.2 + np.linalg.norm(tcp - lifted[:3, 3]) / 0.3
            q_carry, err_carry = ep.ik.track(ep.q_cmd, linear_path(ep.commanded_tcp(), T0, carry_s, 0.01))
            tilt = arc_path(T0, tcp, sign * axis, self.cfg.tilt_rad, tilt_s, 0.01)
            _, err = ep.ik.track(q_carry[-1], tilt)
            score = max(float(err.max()), float(err_carry.max()))
            if best is None or score < best[0]:
                best = (score, T0, sign, carry_s, tilt)
        _, T_pour0, sign, carry_s, tilt = best
        ep.move_to(T_pour0, carry_s)
        ep.follow(tilt)
        ep.wait(1.2)
        ep.follow(arc_path(ep.commanded_tcp(), T_pour0[:3, 3], sign * axis, -self.cfg.tilt_rad, tilt_s, 0.01))
        ep.wait(0.5)


def _corridor_clear(src_xy: np.ndarray, obstacle_xy: np.ndarray, clearance_m: float, length_m: float = 0.22) -> bool:
    """Whether the side-grasp approach (the hand behind the source, toward the base) misses an obstacle."""
    d = src_xy / np.linalg.norm(src_xy)
    for s in np.linspace(0.0, length_m, 12):
        if np.linalg.norm(src_xy - s * d - obstacle_xy) < clearance_m:
            return False
    return True


CUP = RoleChoices(
    train=choice("cup", "cup", (0.026, 0.095, 0), (0.029, 0.105, 0), mass=0.08),
    instance=choice("cup", "cup", (0.025, 0.108, 0), (0.026, 0.112, 0), INSTANCE_COLOURS, mass=0.08),
    category=choice("bottle", "cup", (0.025, 0.12, 0), (0.026, 0.13, 0), mass=0.09),
)
MUG = RoleChoices(
    train=choice("mug", "mug", (0.027, 0.09, 0), (0.029, 0.1, 0), mass=0.1),
    instance=choice("mug", "mug", (0.025, 0.105, 0), (0.026, 0.11, 0), INSTANCE_COLOURS, mass=0.1),
    category=choice("jug", "mug", (0.029, 0.115, 0), (0.03, 0.12, 0), mass=0.12),
)
GLASS = RoleChoices(
    train=choice("glass", "cup", (0.027, 0.1, 0), (0.028, 0.11, 0), ("white", "grey", "cyan", "green"), mass=0.08),
    instance=choice("glass", "cup", (0.029, 0.092, 0), (0.03, 0.096, 0), ("purple", "pink", "teal"), mass=0.08),
    category=choice("vase", "cup", (0.027, 0.125, 0), (0.028, 0.13, 0), ("blue", "orange", "navy"), mass=0.1),
)
BOWL = RoleChoices(
    train=choice("bowl", "bowl", (0.078, 0.055, 0), (0.09, 0.065, 0), mass=0.4),
    instance=choice("bowl", "bowl", (0.09, 0.035, 0), (0.095, 0.04, 0), INSTANCE_COLOURS, mass=0.4),
    category=choice("basin", "bin", (0.085, 0.045, 0.085), (0.09, 0.05, 0.09), mass=0.5),
)
POT = RoleChoices(
    train=choice("pot", "bowl", (0.075, 0.07, 0), (0.085, 0.08, 0), ("black", "grey", "red", "blue"), mass=0.6),
    instance=choice("pot", "bowl", (0.065, 0.06, 0), (0.07, 0.065, 0), ("silver", "orange", "teal"), mass=0.6),
    category=choice("bucket", "bowl", (0.08, 0.085, 0), (0.085, 0.09, 0), ("green", "yellow", "navy"), mass=0.6),
)
TRAY = RoleChoices(
    train=choice("tray", "bin", (0.085, 0.03, 0.07), (0.1, 0.035, 0.08), mass=0.5),
    instance=choice("tray", "bin", (0.075, 0.04, 0.075), (0.08, 0.045, 0.08), INSTANCE_COLOURS, mass=0.5),
    category=choice("dish", "bowl", (0.085, 0.03, 0), (0.095, 0.035, 0), mass=0.5),
)

TASKS = [
    PouringTask(PouringConfig("pour_cup_bowl", CUP, BOWL)),
    PouringTask(PouringConfig("pour_mug_pot", MUG, POT)),
    PouringTask(PouringConfig("pour_glass_tray", GLASS, TRAY)),
]
