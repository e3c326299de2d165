"""Axis-aligned 2D boxes of objects, from a segmentation render."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot.camera import Observation

__all__ = ["Box", "box_from_mask", "boxes_from_segmentation"]


@dataclass(frozen=True)
class Box:
    """A named box in pixel coordinates.

    Attributes:
        name: the object's key in the scene (``"cup"``, ``"dest"``).
        xyxy_px: (x_min, y_min, x_max, y_max), pixel edges (a one-pixel object at column 3
            spans x 3 … 4).
        phrase: the instruction words that picked it (empty when not grounded).
        role: what the instruction does with it: "target" (the object the skill moves),
            "reference" (what it moves to), or "" (not said, or another object).
    """

    name: str
    xyxy_px: tuple[float, float, float, float]
    phrase: str = ""
    role: str = ""

    @property
    def area_px(self) -> float:
        x0, y0, x1, y1 = self.xyxy_px
        return max(0.0, x1 - x0) * max(0.0, y1 - y0)

    def to_dict(self) -> dict:
        d = {"name": self.name, "xyxy_px": list(self.xyxy_px), "phrase": self.phrase}
        if self.role:
            d["role"] = self.role
        return d


def box_from_mask(mask: np.ndarray) -> tuple[float, float, float, float] | None:
    """Tight box around the True pixels of a (H, W) mask, or None when it is empty."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    return float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)


def boxes_from_segmentation(obs: Observation, names: list[str] | None = None) -> dict[str, Box]:
    """Boxes of every (or the named) visible object of a simulated observation."""
    if obs.seg is None:
        raise ValueError("observation has no segmentation to box objects from")
    out: dict[str, Box] = {}
    for name in names if names is not None else obs.object_names:
        xyxy = box_from_mask(obs.mask(name))
        if xyxy is not None:
            out[name] = Box(name, xyxy)
    return out
