"""Building blocks shared by the encoder and the denoiser: attention, feed-forward, embeddings.

Attention is ``torch.nn.functional.scaled_dot_product_attention`` behind thin modules; the
paper's MHSA(X) and MHCA(X, Y) are :class:`Attention` called with ``context=None`` and
``context=Y``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["Attention", "FeedForward", "timestep_embedding", "sinusoid"]


class Attention(nn.Module):
    """Multi-head attention of ``x`` (B, Lq, dim) over ``context`` (B, Lk, context_dim), or over itself.

    Args:
        dim: query width. heads: heads. context_dim: key/value input width (default ``dim``).
    """

    def __init__(self, dim: int, heads: int, context_dim: int | None = None) -> None:
        super().__init__()
        self.heads = heads
        ctx = context_dim or dim
        self.to_q = nn.Linear(dim, dim, bias=False)
        self.to_k = nn.Linear(ctx, dim, bias=False)
        self.to_v = nn.Linear(ctx, dim, bias=False)
        self.to_out = nn.Linear(dim, dim)

    def forward(
        self, x: torch.Tensor, context: torch.Tensor | None = None, key_mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``key_mask``: (B, Lk) bool, True where a key may be attended to."""
        ctx = x if context is None else context
        B, Lq, D = x.shape
        h = self.heads
        q = self.to_q(x).view(B, Lq, h, D // h).transpose(1, 2)
        k = self.to_k(ctx).view(B, ctx.shape[1], h, D // h).transpose(1, 2)
        v = self.to_v(ctx).view(B, ctx.shape[1], h, D // h).transpose(1, 2)
        mask = None if key_mask is None else key_mask[:, None, None, :]
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
        return self.to_out(out.transpose(1, 2).reshape(B, Lq, D))


class FeedForward(nn.Module):
    """LayerNorm → Linear(dim, mult·dim) → GELU → Linear(mult·dim, dim)."""

    def __init__(self, dim: int, mult: int = 4) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.LayerNorm(dim), nn.Linear(dim, mult * dim), nn.GELU(), nn.Linear(mult * dim, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def sinusoid(x: torch.Tensor, n_freqs: int, max_period: float = 10_000.0) -> torch.Tensor:
    """Sinusoidal features of ``x`` (...,) → (..., 2·n_freqs): [sin(x·ω_k), cos(x·ω_k)], ω_k geometric."""
    k = torch.arange(n_freqs, device=x.device, dtype=torch.float32)
    omega = torch.exp(-math.log(max_period) * k / n_freqs)
    a = x.float()[..., None] * omega
    return torch.cat([torch.sin(a), torch.cos(a)], dim=-1)


def timestep_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """DDPM timestep embedding: (B,) integer steps → (B, dim)."""
    return sinusoid(t.float(), dim // 2)
