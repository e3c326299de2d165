"""Training and evaluation data for the flow model, from a ``sadiff-data generate`` store.

Everything the model sees is loaded into memory once (the full 2,400-demo set is ~120 MB of
images and ~160 MB of flows): the first RGB frame, the ground-truth flow, the boxes (the
target's box first, then the task objects'), the instruction and the skill. Instructions are
encoded by the frozen text encoder once per distinct string.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch

from sadiff_core.data.store import DemoDataset
from sadiff_core.model.flow_ae import normalise_flow
from sadiff_core.model.sadiff import FlowBatch
from sadiff_core.model.text import TextEmbedding, TextEncoder

__all__ = ["FlowData", "boxes_tensor"]


def boxes_tensor(
    target_xyxy_px: np.ndarray, other_xyxy_px: np.ndarray, max_boxes: int
) -> tuple[np.ndarray, np.ndarray]:
    """The model's box slots: the target's box, then the other boxes (NaN rows skipped).

    Args:
        target_xyxy_px: (4,). other_xyxy_px: (k, 4), NaN rows are empty slots.

    Returns:
        boxes: (max_boxes, 4) float32 px (zeros in empty slots); mask: (max_boxes,) bool.
    """
    rows = [np.asarray(target_xyxy_px, np.float32)]
    rows += [np.asarray(b, np.float32) for b in np.asarray(other_xyxy_px).reshape(-1, 4) if np.all(np.isfinite(b))]
    rows = rows[:max_boxes]
    boxes = np.zeros((max_boxes, 4), np.float32)
    mask = np.zeros(max_boxes, bool)
    boxes[: len(rows)] = rows
    mask[: len(rows)] = True
    return boxes, mask


@dataclass
class FlowData:
    """In-memory demos.

    Attributes:
        rgb: (n, H, W, 3) uint8 first frames. flow_px: (n, T, N, 2) float32 pixels.
        boxes_xyxy_px: (n, K, 4) float32; box_mask: (n, K) bool.
        instructions, tasks: n strings each; skill: (n,) int64 indices into ``skills``; seeds: (n,).
        image_size: (H, W).
    """

    rgb: np.ndarray
    flow_px: np.ndarray
    boxes_xyxy_px: np.ndarray
    box_mask: np.ndarray
    instructions: list[str]
    tasks: list[str]
    skill: np.ndarray
    seeds: np.ndarray
    skills: tuple[str, ...]
    image_size: tuple[int, int]

    def __len__(self) -> int:
        return len(self.skill)

    @classmethod
    def load(
        cls, path: str | os.PathLike, skills: tuple[str, ...], max_boxes: int, tasks: list[str] | None = None
    ) -> "FlowData":
        """Load the finished demos of a store; demos of skills outside ``skills`` are an error."""
        ds = DemoDataset(path, tasks)
        if len(ds) == 0:
            raise ValueError(f"dataset {path} has no finished demos (run sadiff-data generate on it first)")
        skill_names = [str(s) for s in ds.array("skill")]
        unknown = sorted(set(skill_names) - set(skills))
        if unknown:
            raise ValueError(
                f"dataset {path} has demos of skills {unknown} the model does not know ({', '.join(skills)})"
            )
        target = ds.array("target_box_xyxy_px")
        others = ds.array("boxes_xyxy_px")
        bm = [boxes_tensor(t, o, max_boxes) for t, o in zip(target, others)]
        h, w = ds.array("rgb0").shape[1:3]
        return cls(
            rgb=ds.array("rgb0"),
            flow_px=ds.array("flow_px").astype(np.float32),
            boxes_xyxy_px=np.stack([b for b, _ in bm]),
            box_mask=np.stack([m for _, m in bm]),
            instructions=[str(s) for s in ds.array("instruction")],
            tasks=[str(s) for s in ds.array("task")],
            skill=np.array([skills.index(s) for s in skill_names], np.int64),
            seeds=ds.array("seed").astype(np.int64),
            skills=tuple(skills),
            image_size=(int(h), int(w)),
        )

    def subset(self, idx: np.ndarray) -> "FlowData":
        idx = np.asarray(idx)
        return FlowData(
            self.rgb[idx],
            self.flow_px[idx],
            self.boxes_xyxy_px[idx],
            self.box_mask[idx],
            [self.instructions[i] for i in idx],
            [self.tasks[i] for i in idx],
            self.skill[idx],
            self.seeds[idx],
            self.skills,
            self.image_size,
        )

    def batch(self, idx: np.ndarray, text: TextEncoder, device: str | torch.device = "cpu") -> FlowBatch:
        """The demos ``idx`` as a :class:`FlowBatch` on ``device``."""
        idx = np.asarray(idx)
        rgb = torch.from_numpy(self.rgb[idx]).permute(0, 3, 1, 2).float().div_(255.0)
        emb: TextEmbedding = text.encode([self.instructions[i] for i in idx])
        flow = normalise_flow(torch.from_numpy(self.flow_px[idx]), self.image_size)
        return FlowBatch(
            rgb.to(device),
            emb.to(device),
            torch.from_numpy(self.boxes_xyxy_px[idx]).to(device),
            torch.from_numpy(self.box_mask[idx]).to(device),
            flow.to(device),
            torch.from_numpy(self.skill[idx]).to(device),
        )
