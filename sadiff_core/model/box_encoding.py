"""Boxes → tokens by 2D sinusoidal positional encoding (the paper follows Wang et al. 2021).

Each box's corners (x_min, y_min) and (x_max, y_max), normalised by the image size, are
encoded with sinusoids at geometric frequencies from one cycle per image to one per pixel,
then a linear layer maps them to D. A role embedding says which box is the target (slot 0)
and which are the other task objects; absent boxes are masked.
"""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["BoxEncoder", "box_sinusoids"]


def box_sinusoids(boxes_01: torch.Tensor, n_freqs: int, finest_period: float = 1.0 / 128) -> torch.Tensor:
    """(B, K, 4) boxes in [0, 1] image units → (B, K, 8·n_freqs) sinusoids.

    Frequencies run geometrically from 1 cycle per image to 1 per ``finest_period``.
    """
    k = torch.arange(n_freqs, device=boxes_01.device, dtype=torch.float32)
    top = math.log(1.0 / finest_period)
    omega = 2 * math.pi * torch.exp(k * top / max(n_freqs - 1, 1))  # (F,)
    a = boxes_01.float()[..., None] * omega  # (B, K, 4, F)
    return torch.cat([torch.sin(a), torch.cos(a)], dim=-1).flatten(-2)


class BoxEncoder(nn.Module):
    """Named boxes → box tokens v_B.

    Args:
        dim: D. n_freqs: sinusoid frequencies per coordinate. image_size: (H, W) in pixels.
    """

    def __init__(self, dim: int, n_freqs: int, image_size: tuple[int, int]) -> None:
        super().__init__()
        self.n_freqs = n_freqs
        self.register_buffer(
            "scale", torch.tensor([image_size[1], image_size[0]] * 2, dtype=torch.float32), persistent=False
        )
        self.proj = nn.Sequential(nn.Linear(8 * n_freqs, dim), nn.GELU(), nn.Linear(dim, dim))
        self.role = nn.Embedding(2, dim)  # 0: the target, 1: another task object

    def forward(self, boxes_xyxy_px: torch.Tensor, box_mask: torch.Tensor) -> torch.Tensor:
        """boxes_xyxy_px: (B, K, 4) pixels, slot 0 = the target; box_mask: (B, K) bool → (B, K, D)."""
        b = torch.where(box_mask[..., None], boxes_xyxy_px, torch.zeros_like(boxes_xyxy_px)) / self.scale
        roles = torch.ones(b.shape[:2], dtype=torch.long, device=b.device)
        roles[:, 0] = 0
        return self.proj(box_sinusoids(b, self.n_freqs, 1.0 / float(self.scale.max()))) + self.role(roles)
