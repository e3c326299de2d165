"""The latent denoiser ε_θ: a UNet over (T, M) latents with a temporal motion module.

Each resolution level has a residual conv block conditioned on the timestep; levels listed in
``attention_levels`` and the middle block add (AnimateDiff-style)

- a spatial transformer per frame: self-attention over the M latent slots, then
  cross-attention to the condition tokens (the skill-aware token sequence);
- a motion module per slot: self-attention across the T frames with sinusoidal frame
  positions, its output projection zero-initialised so it starts as the identity.

Besides cross-attention, the condition's masked mean is projected and added to the timestep
embedding (as SDXL adds its pooled text embedding), so every residual block sees the
condition: with cross-attention alone a small denoiser learned to ignore the condition at
high noise levels for thousands of steps and sampled the mean flow.

Downsampling halves T and M together. The middle block's output is the feature the skill
contrastive loss projects to the text-embedding size.

Shapes: z (B, C_z, T, M), t (B,) long, cond (B, Lc, D), cond_mask (B, Lc) → ε̂ (B, C_z, T, M).
"""

from __future__ import annotations

import torch
from torch import nn

from sadiff_core.model.config import UNetConfig
from sadiff_core.model.layers import Attention, FeedForward, sinusoid, timestep_embedding

__all__ = ["FlowUNet"]


class _ResBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int, time_dim: int, groups: int) -> None:
        super().__init__()
        self.n1, self.c1 = nn.GroupNorm(groups if c_in % groups == 0 else 1, c_in), nn.Conv2d(c_in, c_out, 3, padding=1)
        self.t = nn.Linear(time_dim, c_out)
        self.n2, self.c2 = nn.GroupNorm(groups, c_out), nn.Conv2d(c_out, c_out, 3, padding=1)
        nn.init.zeros_(self.c2.weight)
        nn.init.zeros_(self.c2.bias)
        self.skip = nn.Conv2d(c_in, c_out, 1) if c_in != c_out else nn.Identity()
        self.act = nn.SiLU()

    def forward(self, x: torch.Tensor, temb: torch.Tensor) -> torch.Tensor:
        h = self.c1(self.act(self.n1(x))) + self.t(temb)[:, :, None, None]
        return self.skip(x) + self.c2(self.act(self.n2(h)))


class _SpatialTransformer(nn.Module):
    """Per frame: self-attention over the M slots, cross-attention to the condition, FFN."""

    def __init__(self, c: int, heads: int, cond_dim: int) -> None:
        super().__init__()
        self.n1, self.self_attn = nn.LayerNorm(c), Attention(c, heads)
        self.n2, self.cross = nn.LayerNorm(c), Attention(c, heads, context_dim=cond_dim)
        self.ffn = FeedForward(c)

    def forward(self, x: torch.Tensor, cond: torch.Tensor, cond_mask: torch.Tensor) -> torch.Tensor:
        B, C, T, M = x.shape
        h = x.permute(0, 2, 3, 1).reshape(B * T, M, C)
        h = h + self.self_attn(self.n1(h))
        # Every frame's slots attend to the same condition, and attention is per query: all
        # T·M queries of a sample attend at once, so the keys and values are projected once
        # per sample rather than once per frame (the same result, a T-th of the projections).
        h = h + self.cross(self.n2(h).view(B, T * M, C), cond, key_mask=cond_mask).view(B * T, M, C)
        h = h + self.ffn(h)
        return h.view(B, T, M, C).permute(0, 3, 1, 2)


class _MotionModule(nn.Module):
    """Per latent slot: self-attention across the T frames (the temporal motion module)."""

    def __init__(self, c: int, heads: int) -> None:
        super().__init__()
        self.c = c
        self.norm, self.attn = nn.LayerNorm(c), Attention(c, heads)
        self.ffn = FeedForward(c)
        nn.init.zeros_(self.attn.to_out.weight)
        nn.init.zeros_(self.attn.to_out.bias)
        nn.init.zeros_(self.ffn.net[-1].weight)
        nn.init.zeros_(self.ffn.net[-1].bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, C, T, M = x.shape
        h = x.permute(0, 3, 2, 1).reshape(B * M, T, C)
        pos = sinusoid(torch.arange(T, device=x.device), C // 2, max_period=100.0)
        h = h + self.attn(self.norm(h + pos))
        h = h + self.ffn(h)
        return h.view(B, M, T, C).permute(0, 3, 2, 1)


class _Stage(nn.Module):
    """A residual block, then (optionally) the spatial transformer and the motion module."""

    def __init__(self, c_in: int, c_out: int, cfg: UNetConfig, cond_dim: int, attention: bool) -> None:
        super().__init__()
        self.res = _ResBlock(c_in, c_out, cfg.time_dim, cfg.groups)
        self.spatial = _SpatialTransformer(c_out, cfg.heads, cond_dim) if attention else None
        self.motion = _MotionModule(c_out, cfg.heads) if attention else None

    def forward(self, x, temb, cond, cond_mask):
        x = self.res(x, temb)
        if self.spatial is not None:
            x = self.motion(self.spatial(x, cond, cond_mask))
        return x


class FlowUNet(nn.Module):
    """ε_θ over flow latents. Args: cfg, latent_channels C_z, cond_dim D."""

    def __init__(self, cfg: UNetConfig, latent_channels: int, cond_dim: int) -> None:
        super().__init__()
        self.cfg = cfg
        ch = cfg.channels
        self.time = nn.Sequential(
            nn.Linear(cfg.time_dim, cfg.time_dim), nn.SiLU(), nn.Linear(cfg.time_dim, cfg.time_dim)
        )
        self.pooled_cond = nn.Sequential(
            nn.Linear(cond_dim, cfg.time_dim), nn.SiLU(), nn.Linear(cfg.time_dim, cfg.time_dim)
        )
        self.conv_in = nn.Conv2d(latent_channels, ch[0], 3, padding=1)
        self.down = nn.ModuleList()
        self.downsample = nn.ModuleList()
        c_prev = ch[0]
        for lv, c in enumerate(ch):
            self.down.append(_Stage(c_prev, c, cfg, cond_dim, lv in cfg.attention_levels))
            self.downsample.append(nn.Conv2d(c, c, 3, stride=2, padding=1) if lv < len(ch) - 1 else nn.Identity())
            c_prev = c
        self.mid1 = _Stage(c_prev, c_prev, cfg, cond_dim, True)
        self.mid2 = _ResBlock(c_prev, c_prev, cfg.time_dim, cfg.groups)
        self.up = nn.ModuleList()
        self.upsample = nn.ModuleList()
        for lv in reversed(range(len(ch))):
            c = ch[lv]
            self.up.append(_Stage(c_prev + c, c, cfg, cond_dim, lv in cfg.attention_levels))
            self.upsample.append(
                nn.Sequential(nn.Upsample(scale_factor=2, mode="nearest"), nn.Conv2d(c, ch[lv - 1], 3, padding=1))
                if lv > 0
                else nn.Identity()
            )
            c_prev = ch[lv - 1] if lv > 0 else c
        self.out = nn.Sequential(
            nn.GroupNorm(cfg.groups, ch[0]), nn.SiLU(), nn.Conv2d(ch[0], latent_channels, 3, padding=1)
        )
        nn.init.zeros_(self.out[-1].weight)
        nn.init.zeros_(self.out[-1].bias)

    @property
    def mid_channels(self) -> int:
        return self.cfg.channels[-1]

    def _down_mid(self, z, t, cond, cond_mask):
        w = cond_mask.float()[..., None]
        pooled = (cond * w).sum(1) / w.sum(1).clamp(min=1.0)
        temb = self.time(timestep_embedding(t, self.cfg.time_dim)) + self.pooled_cond(pooled)
        x = self.conv_in(z)
        skips = []
        for stage, ds in zip(self.down, self.downsample):
            x = stage(x, temb, cond, cond_mask)
            skips.append(x)
            x = ds(x)
        x = self.mid1(x, temb, cond, cond_mask)
        x = self.mid2(x, temb)
        return x, skips, temb

    def forward(
        self, z: torch.Tensor, t: torch.Tensor, cond: torch.Tensor, cond_mask: torch.Tensor, return_mid: bool = False
    ):
        """ε̂ (B, C_z, T, M); with ``return_mid`` also the middle feature (B, C_mid, T', M')."""
        x, skips, temb = self._down_mid(z, t, cond, cond_mask)
        mid = x
        for stage, us in zip(self.up, self.upsample):
            x = stage(torch.cat([x, skips.pop()], dim=1), temb, cond, cond_mask)
            x = us(x)
        eps = self.out(x)
        return (eps, mid) if return_mid else eps

    def mid_feature(
        self, z: torch.Tensor, t: torch.Tensor, cond: torch.Tensor, cond_mask: torch.Tensor
    ) -> torch.Tensor:
        """Only the down path and the middle block: (B, C_mid, T', M')."""
        return self._down_mid(z, t, cond, cond_mask)[0]
