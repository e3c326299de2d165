"""Skill ``wiping`` (unseen in training): wipe a marked area of the table with a sponge.

The area is a flat visual marker patch (a rectangle, category ``"stain"``: it collides with
nothing, but renders and segments, so the detector boxes it). The sponge is a light box
(a darker bottom layer makes it look like a two-layer kitchen sponge); it is the
layout's target, so the flow describes the sponge's strokes.

Success: at least 70 % of the marked area is covered. The area is divided into a grid of
cells (12 along its long side × 8 along its short side, :class:`CoverageTracker`); a cell
counts once, at any control tick, the sponge's footprint (its rectangle in its own frame)
has covered the cell's centre while the sponge's lowest corner was within 1 cm of the table.

Oracle (privileged state: the sponge's and the area's poses): grasp the sponge from above
across its narrow side, lift it, turn it so its long side lies across the area's long axis,
lower it onto the table at one end of the area, and wipe in strokes along that axis (the
fingers push the sponge along the direction they close in, so it cannot slip in the grip),
lifting it a little between lanes; then lift it off.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from robot.grasps import TIP_BELOW_TCP_M
from robot.motion import pose, top_down, wrap_grasp_yaw
from scenes import objects as O
from scenes.objects import SceneObject
from scenes.task import Episode, Layout, Placer, Task, quat_to_mat
from scenes.tasks.common import (
    Choice,
    RoleChoices,
    build,
    checked_move,
    draw_colour,
    draw_size,
    pick_template,
)

__all__ = ["COVERAGE_FRACTION", "CONTACT_HEIGHT_M", "CoverageTracker", "WipingConfig", "WipingTask", "TASKS"]

COVERAGE_FRACTION = 0.7
"""Fraction of the area's cells the sponge must cover."""
CONTACT_HEIGHT_M = 0.01
"""The sponge's lowest corner must be this close to the table for its footprint to count."""
GRID = (12, 8)
"""Cells along the area's long side (local x) × along its short side (local y)."""
CARRY_HEIGHT_M = 0.1
"""How high the oracle carries the tool's bottom between the grasp and the wipe (over any distractor)."""

TEMPLATES = (
    "wipe the {area} with the {tool}",
    "use the {tool} to wipe the {area}",
    "clean the {area} off the table with the {tool}",
    "scrub the {area} with the {tool}",
    "wipe up the {area} using the {tool}",
)

_BOX_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)


@dataclass
class CoverageTracker:
    """Which cells of a rectangular table area a box-shaped tool has wiped.

    Args:
        T_base_area: (4, 4) pose of the area's centre (its local x along the long side).
        half_m: (2,) half extents of the area, metres.
        grid: (nx, ny) cells along local x and y.
        contact_height_m: the tool's lowest corner must be at most this high for a cell to count.

    Attributes:
        centres_m: (nx·ny, 2) cell centres in the base frame, metres (on the table, z = 0).
        covered: (nx·ny,) bool, whether each cell has been wiped.
    """

    T_base_area: np.ndarray
    half_m: tuple[float, float]
    grid: tuple[int, int] = GRID
    contact_height_m: float = CONTACT_HEIGHT_M
    centres_m: np.ndarray = field(init=False)
    covered: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        nx, ny = self.grid
        if nx < 1 or ny < 1:
            raise ValueError(f"grid must have at least one cell each way, got {self.grid}")
        if min(self.half_m) <= 0:
            raise ValueError(f"half_m must be positive, got {self.half_m}")
        hx, hy = self.half_m
        xs = (np.arange(nx) + 0.5) / nx * 2 * hx - hx
        ys = (np.arange(ny) + 0.5) / ny * 2 * hy - hy
        local = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
        T = np.asarray(self.T_base_area, float)
        self.centres_m = local @ T[:2, :2].T + T[:2, 3]
        self.covered = np.zeros(len(local), bool)

    def update(self, pos_m: np.ndarray, quat_wxyz: np.ndarray, tool_half_m) -> int:
        """Fold in one tool pose: centre ``pos_m`` (3,), orientation ``quat_wxyz`` (4,), box half
        extents ``tool_half_m`` (3,); returns how many cells it newly covered."""
        R = quat_to_mat(np.asarray(quat_wxyz, float))
        half = np.asarray(tool_half_m, float)
        corners_z = (_BOX_CORNERS * half) @ R[2] + float(pos_m[2])
        if corners_z.min() > self.contact_height_m:
            return 0
        # Cell centres in the tool's frame (they lie on the table, z = 0).
        rel = np.column_stack([self.centres_m - np.asarray(pos_m[:2], float), np.full(len(self.centres_m), -pos_m[2])])
        local = rel @ R
        inside = (np.abs(local[:, 0]) <= half[0]) & (np.abs(local[:, 1]) <= half[1])
        new = inside & ~self.covered
        self.covered |= inside
        return int(new.sum())

    @property
    def fraction(self) -> float:
        """Fraction of the cells covered so far."""
        return float(self.covered.mean())


@dataclass(frozen=True)
class WipingConfig:
    """A wiping task.

    Attributes:
        name: task id.
        tool: the wiping tool per variant (shape ``"box"``, half extents with x the long side;
            its narrow side 2·y must fit the open gripper's 8 cm).
        area: the marked area per variant (shape ``"box"``: (half long side, half short side, 0)).
        templates: instruction templates with ``{tool}`` and ``{area}`` phrases.
        stroke_speed_m_s: the oracle's mean wiping speed.
        press_m: how far the oracle commands the tool's bottom below the table top.
    """

    name: str
    tool: RoleChoices
    area: RoleChoices
    templates: tuple[str, ...] = TEMPLATES
    stroke_speed_m_s: float = 0.1
    press_m: float = 0.003

    def __post_init__(self) -> None:
        for c in (self.tool.train, self.tool.instance, self.tool.category):
            if c.shape != "box":
                raise ValueError(f"{self.name}: the wiping tool is a box, got {c.shape!r}")
            if c.size_lo[0] < c.size_hi[1] or 2 * c.size_hi[1] > 0.072:
                raise ValueError(
                    f"{self.name}: a {c.category} needs x as its long side and a narrow side "
                    f"under 7.2 cm (the open gripper spans 8 cm), got {c.size_lo}..{c.size_hi}"
                )
        for c in (self.area.train, self.area.instance, self.area.category):
            if c.shape != "box" or c.size_lo[0] < c.size_hi[1]:
                raise ValueError(f"{self.name}: the area is a rectangle with x its long side, got {c}")
        if not self.templates:
            raise ValueError(f"{self.name}: needs at least one instruction template")
        if not 0.02 <= self.stroke_speed_m_s <= 0.3:
            raise ValueError(f"{self.name}: stroke_speed_m_s must lie in [0.02, 0.3], got {self.stroke_speed_m_s}")
        if not 0.0 <= self.press_m <= 0.01:
            raise ValueError(f"{self.name}: press_m must lie in [0, 0.01], got {self.press_m}")


def _yaw(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


class WipingTask(Task):
    skill = "wiping"
    horizon_s = 25.0

    def __init__(self, cfg: WipingConfig) -> None:
        self.cfg = cfg
        self.name = cfg.name

    # ------------------------------------------------------------ scene
    def populate(self, spec, rng, variant, placer: Placer) -> Layout:
        tc, ac = self.cfg.tool.pick(variant), self.cfg.area.pick(variant)
        a_size, t_size = draw_size(ac, rng), draw_size(tc, rng)
        a_colour = draw_colour(ac, rng)
        t_colour = draw_colour(tc, rng, exclude={a_colour})
        a_yaw = float(rng.uniform(-np.pi / 2, np.pi / 2))
        sx, sy = float(a_size[0]), float(a_size[1])
        # The area and where the strokes and the hand (10 cm to either side of the TCP along
        # the stroke) sweep.
        c, s = np.cos(a_yaw), np.sin(a_yaw)
        ex = np.array([c, s])
        for _ in range(300):
            a_xy = rng.uniform([0.4, -0.2], [0.62, 0.2])
            discs = [(a_xy, float(np.hypot(sx, sy)) + 0.04)] + [(a_xy + k * (sx + 0.03) * ex, 0.08) for k in (-1, 1)]
            if all(placer.free(p, r) for p, r in discs):
                break
        else:
            raise RuntimeError(f"{self.name}: could not place the area")
        for p, r in discs:
            placer.occupy(p, r)
        t_rad = float(np.hypot(t_size[0], t_size[1])) + 0.03
        t_xy = None
        for _ in range(200):
            cand = placer.sample(t_rad, x_range=(0.36, 0.66), y_range=(-0.28, 0.28))
            if cand is None:
                break
            if 0.15 <= np.linalg.norm(cand - a_xy) <= 0.32:
                t_xy = cand
                break
            placer.discs.pop()
        if t_xy is None:
            raise RuntimeError(f"{self.name}: could not place the {tc.category}")
        t_yaw = float(rng.uniform(-np.pi / 2, np.pi / 2))
        area = SceneObject(
            name="area",
            category=ac.category,
            colour=a_colour,
            body="area",
            role="goal",
            synonyms=ac.synonyms,
            size_m=(sx, sy, 0.0008),
            extra={"shape": "marker"},
        )
        O.add_marker(spec, "area", (a_xy[0], a_xy[1], 0.0008), a_yaw, area.size_m, O.COLOURS[a_colour], shape="box")
        tool = build(spec, "tool", "source", tc, t_size, t_colour, t_xy, t_yaw)
        # A darker bottom layer, visual only: the look of a two-layer sponge from the side,
        # while the top face the camera sees keeps the colour the instruction names.
        rgba = np.array(O.COLOURS[t_colour]) * [0.6, 0.6, 0.6, 1.0]
        layer = spec.body("tool").add_geom(
            name="tool_layer",
            type=O.BOX,
            rgba=list(rgba),
            size=[t_size[0] + 0.0005, t_size[1] + 0.0005, 0.0035],
            pos=[0, 0, -t_size[2] + 0.003],
        )
        layer.contype = 0
        layer.conaffinity = 0
        return Layout(objects=[tool, area], target="tool")

    @property
    def templates(self) -> tuple[str, ...]:
        return self.cfg.templates

    def instruction(self, layout: Layout, rng) -> str:
        tool, area = layout.objects[0], layout.objects[1]
        nouns = (area.category, *area.synonyms)
        area_phrase = f"{area.colour} {nouns[int(rng.integers(len(nouns)))]}"
        return pick_template(rng, self.cfg.templates).format(tool=tool.phrase, area=area_phrase)

    # ------------------------------------------------------------ verdict
    def on_reset(self, ep: Episode) -> None:
        area = ep.objects["area"]
        ep.coverage_tracker = CoverageTracker(ep.body_pose(area.body), area.size_m[:2])

    def on_tick(self, ep: Episode) -> None:
        tool = ep.objects["tool"]
        b = ep.model.body(tool.body).id
        ep.coverage_tracker.update(ep.data.xpos[b], ep.data.xquat[b], tool.size_m)

    def progress(self, ep: Episode) -> dict:
        tool = ep.objects["tool"]
        T = ep.body_pose(tool.body)
        bottom = float(((_BOX_CORNERS * np.asarray(tool.size_m)) @ T[2, :3] + T[2, 3]).min())
        return {"coverage": ep.coverage_tracker.fraction, "tool_bottom_m": bottom}

    def success(self, ep: Episode) -> bool:
        return ep.coverage_tracker.fraction >= COVERAGE_FRACTION

    # ------------------------------------------------------------ oracle
    @staticmethod
    def grasp_pose(ep: Episode, tool: SceneObject) -> np.ndarray:
        """Top-down TCP pose closing across the tool's narrow side (local y), high on its sides.

        The fingertips stay 6.5 mm or more above the table while the tool's bottom touches it.
        """
        T = ep.body_pose(tool.body)
        hz = tool.size_m[2]
        bottom, top = T[2, 3] - hz, T[2, 3] + hz
        z = max(bottom + TIP_BELOW_TCP_M + 0.0065, top - 0.012)
        return pose(top_down(wrap_grasp_yaw(_yaw(T[:3, :3]))), [T[0, 3], T[1, 3], z])

    def strokes(self, ep: Episode, tool: SceneObject) -> list[tuple[np.ndarray, np.ndarray]]:
        """Lanes of the wipe: (start, end) (2,) points of the tool's centre in the base frame.

        Strokes run along the area's long axis past both ends by a fraction of the tool; the
        lanes (at least two) step across the area's short side so that the tool's long side
        sweeps it with overlap. Consecutive lanes run in opposite directions.
        """
        area = ep.objects["area"]
        T = ep.body_pose(area.body)
        sx, sy = area.size_m[:2]
        along, across = tool.size_m[1], tool.size_m[0]  # the tool's narrow side leads
        n = max(2, int(np.ceil(2 * sy / (1.4 * across))))
        y_lim = max(sy - 0.6 * across, 0.0)
        ys = np.linspace(-y_lim, y_lim, n)
        x_end = sx - 0.3 * along
        out = []
        for k, y in enumerate(ys):
            a, b = np.array([-x_end, y]), np.array([x_end, y])
            if k % 2:
                a, b = b, a
            out.append((T[:2, :2] @ a + T[:2, 3], T[:2, :2] @ b + T[:2, 3]))
        return out

    def oracle(self, ep: Episode) -> None:
        tool, area = ep.objects["tool"], ep.objects["area"]
        # Grasp and lift.
        T_grasp = self.grasp_pose(ep, tool)
        above = T_grasp.copy()
        above[2, 3] += 0.12
        travel = float(np.linalg.norm(ep.commanded_tcp()[:3, 3] - above[:3, 3]))
        checked_move(ep, above, 0.6 + travel / 0.35)
        checked_move(ep, T_grasp, 0.8)
        ep.grip(close=True, duration_s=0.6, squeeze_to_m=max(tool.size_m[1] - 0.012, 0.0))
        lifted = T_grasp.copy()
        lifted[2, 3] += CARRY_HEIGHT_M
        checked_move(ep, lifted, 1.0)
        # Where the tool sits in the hand (grasps are never exact): its centre in the TCP frame.
        T_tcp, T_tool = ep.tcp_pose(), ep.body_pose(tool.body)
        p_tool_tcp = T_tcp[:3, :3].T @ (T_tool[:3, 3] - T_tcp[:3, 3])
        bottom = float(((_BOX_CORNERS * np.asarray(tool.size_m)) @ T_tool[2, :3] + T_tool[2, 3]).min())
        tcp_above_bottom = float(T_tcp[2, 3] - bottom)
        # Strokes run along the area's long axis; the fingers close along it (TCP y ∥ area x).
        R = top_down(wrap_grasp_yaw(_yaw(ep.body_pose(area.body)[:3, :3]) + np.pi / 2))
        z_wipe = tcp_above_bottom - self.cfg.press_m
        z_hover = tcp_above_bottom + 0.02

        def tcp_at(xy, z):
            return pose(R, np.array([xy[0], xy[1], z]) - R @ np.array([p_tool_tcp[0], p_tool_tcp[1], 0.0]))

        lanes = self.strokes(ep, tool)
        start = tcp_at(lanes[0][0], tcp_above_bottom + CARRY_HEIGHT_M)
        travel = float(np.linalg.norm(ep.commanded_tcp()[:3, 3] - start[:3, 3]))
        checked_move(ep, start, 0.8 + travel / 0.3)
        for k, (a, b) in enumerate(lanes):
            if k:
                ep.move_to(tcp_at(a, z_hover), 0.5)
            checked_move(ep, tcp_at(a, z_wipe), 0.5 if k else 0.9)
            checked_move(ep, tcp_at(b, z_wipe), 0.4 + float(np.linalg.norm(b - a)) / self.cfg.stroke_speed_m_s)
            ep.move_to(tcp_at(b, z_hover), 0.4)
        T = ep.commanded_tcp()
        T[2, 3] += 0.15
        ep.move_to(T, 1.0)
        ep.wait(0.3)


def _c(category, lo, hi, colours, synonyms=(), mass=0.05) -> Choice:
    return Choice(category, "box", lo, hi, colours=colours, synonyms=synonyms, mass_kg=mass)


SPONGE = RoleChoices(
    train=_c("sponge", (0.045, 0.028, 0.018), (0.05, 0.032, 0.022), ("yellow", "green", "blue", "red", "white")),
    instance=_c("sponge", (0.055, 0.024, 0.014), (0.06, 0.027, 0.016), ("purple", "orange", "pink", "cyan", "teal")),
    category=_c(
        "towel",
        (0.05, 0.03, 0.011),
        (0.055, 0.033, 0.013),
        ("white", "blue", "beige", "pink"),
        synonyms=("cloth", "rag"),
        mass=0.06,
    ),
)
STAIN = RoleChoices(
    train=_c(
        "stain",
        (0.06, 0.04, 0.0),
        (0.075, 0.05, 0.0),
        ("brown", "black", "red", "green", "blue"),
        synonyms=("spill", "mark"),
    ),
    instance=_c(
        "stain",
        (0.07, 0.035, 0.0),
        (0.085, 0.042, 0.0),
        ("purple", "orange", "navy", "teal"),
        synonyms=("spill", "mark"),
    ),
    category=_c(
        "stain",
        (0.06, 0.04, 0.0),
        (0.075, 0.05, 0.0),
        ("brown", "black", "red", "green", "blue"),
        synonyms=("spill", "mark"),
    ),
)

TASKS = [WipingTask(WipingConfig("wipe_stain", SPONGE, STAIN))]
