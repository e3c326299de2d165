"""Strokes that sweep a flat area with a pushed tool: a wipe, read as a push, that covers the stain.

The flow model reads "wipe the stain with the sponge" as pushing (the paper's explanation of
its unseen-skill result) and plans the sponge's push onto the stain. A push ends where the
stain's middle is, which covers a third to a half of it (29–56 % of its cells on the
development seeds, the suite's success wants 70 %). When the instruction asks for the area to
be wiped (:func:`sadiff_core.language.lexicon.asks_to_cover`), the push primitive goes on with
straight strokes planned here, each a push of the tool across the area:

- the tool after the flow's push lies flush with the pushing face: its sides along the push
  direction ``u`` and across it (:func:`sadiff_core.actions.primitives._push_backs`);
- strokes keep to those two axes (±u, ±u⊥), so the face always meets a whole side and the
  tool does not turn: what it covers is predictable from its observed extents;
- strokes are chosen greedily, each the one that covers the most cells not yet covered per
  metre of effort, where a stroke in a new direction also pays for the hand's approach around
  the tool (``approach_cost_m``); a stroke straight on from the last costs its length only;
- they stop once the predicted coverage reaches ``cover_goal``, after ``max_strokes``, or when
  no stroke covers anything new. The tool's centre never leaves the area's rectangle.

Written here rather than taken from a coverage-planning library: the strokes are pushes with a
fixed-orientation tool over a rectangle a few times its size, where a boustrophedon planner's
lanes would need the tool to be carried, and a greedy search over 4 directions × a few lengths
takes under a millisecond.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sadiff_core.actions.geometry import ObjectGeometry

__all__ = ["SweepConfig", "Stroke", "AreaCells", "plan_strokes"]


@dataclass(frozen=True)
class SweepConfig:
    """How a pushed tool sweeps an area.

    Attributes:
        cover_goal: the predicted share of the area's cells the strokes aim for (the suite's
            success is 0.7; the margin is for the push's own error).
        max_strokes: at most this many strokes after the flow's push (a stroke is straight; each
            one in a new direction costs the hand an approach, about 2.5 s).
        stroke_lengths_m: lengths a stroke may have.
        approach_cost_m: the effort of a stroke in a new direction (the hand backs off, goes
            round and comes down behind the tool), as metres of pushing.
        margin_m: the tool's footprint is predicted this much smaller each way than its observed
            extents (its seen points overstate a sponge by up to 2 cm at 128 × 128 px, and a
            push leaves it a centimetre or two off the plan).
        stroke_speed_m_s: the strokes' pushing speed (the oracle wipes at 0.1 m/s).
        cell_m: the side of the cells the coverage is predicted on.
        sample_m: the tool's footprint is laid down every this far along a stroke.
    """

    cover_goal: float = 0.9
    max_strokes: int = 3
    stroke_lengths_m: tuple[float, ...] = (0.03, 0.05, 0.07, 0.09, 0.12, 0.15)
    approach_cost_m: float = 0.12
    margin_m: float = 0.008
    stroke_speed_m_s: float = 0.1
    cell_m: float = 0.005
    sample_m: float = 0.004

    def __post_init__(self) -> None:
        if not 0.0 < self.cover_goal <= 1.0:
            raise ValueError(f"cover_goal must lie in (0, 1], got {self.cover_goal}")
        if not 0 <= self.max_strokes <= 8:
            raise ValueError(f"max_strokes must lie in 0…8, got {self.max_strokes}")
        if not self.stroke_lengths_m or min(self.stroke_lengths_m) <= 0:
            raise ValueError(f"stroke_lengths_m must be positive lengths, got {self.stroke_lengths_m}")
        if self.cell_m <= 0 or self.sample_m <= 0 or self.approach_cost_m < 0 or self.margin_m < 0:
            raise ValueError("cell_m and sample_m must be positive, approach_cost_m and margin_m not negative")
        if not 0.02 <= self.stroke_speed_m_s <= 0.3:
            raise ValueError(f"stroke_speed_m_s must lie in [0.02, 0.3], got {self.stroke_speed_m_s}")


@dataclass(frozen=True)
class Stroke:
    """One straight push of the tool: its centre from ``start_xy`` to ``end_xy`` (2,), base
    frame, metres, along ``direction`` (2,), a unit vector; ``approach``: the hand must come
    round to the tool's back first (the direction differs from the last stroke's)."""

    start_xy: np.ndarray
    end_xy: np.ndarray
    direction: np.ndarray
    approach: bool


@dataclass
class AreaCells:
    """An observed flat area cut into cells: its rectangle along its principal axes.

    Attributes:
        centres_xy: (M, 2) cell centres, base frame, metres.
        centre_xy: (2,) the area's middle. axes: (2, 2) rows major, minor axis. half_m: (2,)
            half extents along them.
    """

    centres_xy: np.ndarray
    centre_xy: np.ndarray
    axes: np.ndarray
    half_m: np.ndarray

    @classmethod
    def of(cls, area: ObjectGeometry, cell_m: float) -> "AreaCells":
        axes = np.stack([area.major_axis[:2], area.minor_axis[:2]])
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
        half = np.array([area.half_major_m, area.half_minor_m], float)
        n = np.maximum(1, np.round(2 * half / cell_m).astype(int))
        grids = [(np.arange(k) + 0.5) / k * 2 * h - h for k, h in zip(n, half)]
        local = np.stack(np.meshgrid(*grids, indexing="ij"), -1).reshape(-1, 2)
        centre = np.asarray(area.centre_base_m[:2], float)
        return cls(local @ axes + centre, centre, axes, half)

    def contains(self, xy: np.ndarray) -> bool:
        """Whether the point ``xy`` (2,) lies in the area's rectangle."""
        local = self.axes @ (np.asarray(xy, float) - self.centre_xy)
        return bool(np.all(np.abs(local) <= self.half_m + 1e-9))

    def swept(self, start_xy, end_xy, frame: np.ndarray, half_m: np.ndarray, sample_m: float) -> np.ndarray:
        """(M,) bool: the cells a rectangle covers as its centre moves straight from ``start_xy``
        to ``end_xy``. ``frame`` (2, 2) rows its axes; ``half_m`` (2,) its half extents along them."""
        a, b = np.asarray(start_xy, float), np.asarray(end_xy, float)
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / sample_m)) + 1)
        out = np.zeros(len(self.centres_xy), bool)
        for s in np.linspace(0.0, 1.0, n):
            local = (self.centres_xy - (a + s * (b - a))) @ frame.T
            out |= np.all(np.abs(local) <= half_m, axis=1)
        return out


def plan_strokes(
    area: ObjectGeometry,
    path_xy: np.ndarray,
    push_dir: np.ndarray,
    half_along_m: float,
    half_across_m: float,
    cfg: SweepConfig | None = None,
) -> tuple[list[Stroke], float, float]:
    """The strokes that go on sweeping ``area`` after the flow's push.

    Args:
        area: the flat area's observed geometry.
        path_xy: (T, 2) the tool's centre along the flow's push, base frame, metres (its last
            point is where the strokes start).
        push_dir: (2,) the push's direction (the face's normal).
        half_along_m, half_across_m: the tool's half extents along the push and across it.

    Returns:
        (strokes, predicted coverage after the push alone, predicted coverage after the strokes).
    """
    cfg = cfg or SweepConfig()
    cells = AreaCells.of(area, cfg.cell_m)
    u = np.asarray(push_dir, float)[:2]
    u = u / max(np.linalg.norm(u), 1e-12)
    frame = np.stack([u, [-u[1], u[0]]])  # rows: along the push, across it
    half = np.maximum(np.array([half_along_m, half_across_m], float) - cfg.margin_m, 0.005)
    path = np.asarray(path_xy, float)[:, :2]
    covered = np.zeros(len(cells.centres_xy), bool)
    for p, q in zip(path, path[1:] if len(path) > 1 else path):  # a path of one point: the footprint there
        covered |= cells.swept(p, q, frame, half, cfg.sample_m)
    after_push = float(covered.mean())
    here, last = path[-1].copy(), u
    strokes: list[Stroke] = []
    for _ in range(3 * cfg.max_strokes):  # straight-on steps merge into their stroke
        if covered.mean() >= cfg.cover_goal:
            break
        best = None
        for d in (frame[0], -frame[0], frame[1], -frame[1]):
            approach = not np.allclose(d, last)
            if (approach or not strokes) and len(strokes) >= cfg.max_strokes:
                continue
            for length in cfg.stroke_lengths_m:
                end = here + d * length
                if not cells.contains(end):
                    continue
                swept = cells.swept(here, end, frame, half, cfg.sample_m)
                gain = int((swept & ~covered).sum())
                score = gain / (length + (cfg.approach_cost_m if approach else 0.0))
                if gain and (best is None or score > best[0]):
                    best = (score, Stroke(here.copy(), end, d.copy(), approach), swept)
        if best is None:
            break
        _, stroke, swept = best
        covered |= swept
        if strokes and not stroke.approach:  # straight on from the last stroke: one longer stroke
            prev = strokes.pop()
            stroke = Stroke(prev.start_xy, stroke.end_xy, stroke.direction, prev.approach)
        strokes.append(stroke)
        here, last = stroke.end_xy.copy(), stroke.direction
    return strokes, after_push, float(covered.mean())
