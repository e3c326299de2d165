"""The flow autoencoder: flows ↔ latents, in the role Stable Diffusion's VAE plays for SADiff.

Each frame t of a flow (N points, normalised image coordinates in [-1, 1]) is read as its
positions x_t and its displacement from the first frame x_t − x_1 (4N numbers); an MLP maps
it to C_z · M latent numbers, with residual temporal convolutions (kernel 3 over the T frames)
between the layers, so neighbouring frames inform each other. Time keeps its T frames, so
the denoiser's motion module attends over the same frames as the flow.

The decoder is given the first-frame points P_1 (the keypoints, which are known before any
motion: the grid inside the target's box) and returns the displacements from them, so
x_1 = P_1 exactly and the latent only has to carry the motion. Generating P_1 too made a
small model spend its capacity on where the keypoints lie inside the box.

Why an MLP per frame rather than SD's conv stack: the points of a flow are a set on an
object, not pixels of a grid, and a frame of a (nearly rigid) object's motion is a smooth,
low-dimensional function of all its points together; a per-frame MLP captures that at a
fraction of the cost of convolutions over T × N, which matters on a 2-core CPU.

It is a KL-regularised autoencoder like SD's: the encoder gives a mean and log-variance,
training samples from it with a small KL weight, and the diffusion model works on the mean
(times ``latent_scale``). Training (see :mod:`sadiff_core.model.train`) fits it first, then
freezes the encoder and fine-tunes the decoder on noise-perturbed latents.

Shapes: flow (B, T, N, 2) ↔ z (B, C_z, T, M).
"""

from __future__ import annotations

import torch
from torch import nn

from sadiff_core.model.config import FlowAEConfig

__all__ = ["FlowAutoencoder", "normalise_flow", "denormalise_flow"]


def normalise_flow(flow_px: torch.Tensor, image_size: tuple[int, int]) -> torch.Tensor:
    """(..., 2) pixels (x right, y down) → [-1, 1] image units."""
    wh = flow_px.new_tensor([image_size[1], image_size[0]])
    return flow_px / wh * 2.0 - 1.0


def denormalise_flow(flow_01: torch.Tensor, image_size: tuple[int, int]) -> torch.Tensor:
    """Inverse of :func:`normalise_flow`."""
    wh = flow_01.new_tensor([image_size[1], image_size[0]])
    return (flow_01 + 1.0) * 0.5 * wh


class _TemporalRes(nn.Module):
    """x + Conv1d_k3(SiLU(LN x)) over the frame axis; x (B, T, H)."""

    def __init__(self, h: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(h)
        self.conv = nn.Conv1d(h, h, 3, padding=1)
        self.act = nn.SiLU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv(self.act(self.norm(x)).transpose(1, 2)).transpose(1, 2)


class FlowAutoencoder(nn.Module):
    """Encoder/decoder over flows. See the module docstring for the layout."""

    def __init__(self, cfg: FlowAEConfig) -> None:
        super().__init__()
        self.cfg = cfg
        H, N = cfg.hidden, cfg.points
        c, m = cfg.latent_channels, cfg.latent_slots
        self.enc_in = nn.Linear(4 * N, H)
        self.enc_blocks = nn.Sequential(*[_TemporalRes(H) for _ in range(cfg.blocks)])
        self.enc_out = nn.Sequential(nn.LayerNorm(H), nn.SiLU(), nn.Linear(H, 2 * c * m))
        self.dec_in = nn.Linear(c * m, H)
        self.dec_points = nn.Linear(2 * N, H)
        self.dec_blocks = nn.Sequential(*[_TemporalRes(H) for _ in range(cfg.blocks)])
        self.dec_out = nn.Sequential(nn.LayerNorm(H), nn.SiLU(), nn.Linear(H, 2 * N))

    def encoder_modules(self) -> list[nn.Module]:
        return [self.enc_in, self.enc_blocks, self.enc_out]

    def decoder_modules(self) -> list[nn.Module]:
        return [self.dec_in, self.dec_points, self.dec_blocks, self.dec_out]

    def encode(self, flow_01: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """flow (B, T, N, 2) in [-1, 1] → (mean, logvar), each (B, C_z, T, M)."""
        B, T, N, _ = flow_01.shape
        x = torch.cat([flow_01, flow_01 - flow_01[:, :1]], dim=-1).reshape(B, T, 4 * N)
        h = self.enc_out(self.enc_blocks(self.enc_in(x)))  # (B, T, 2·C·M)
        c, m = self.cfg.latent_channels, self.cfg.latent_slots
        h = h.view(B, T, 2 * c, m).permute(0, 2, 1, 3)
        mean, logvar = h.chunk(2, dim=1)
        return mean, logvar.clamp(-30.0, 20.0)

    def decode(self, z: torch.Tensor, points_01: torch.Tensor) -> torch.Tensor:
        """z (B, C_z, T, M) and the first-frame points (B, N, 2) → flow (B, T, N, 2) in [-1, 1] units."""
        B, C, T, M = z.shape
        h = self.dec_in(z.permute(0, 2, 1, 3).reshape(B, T, C * M)) + self.dec_points(points_01.reshape(B, 1, -1))
        disp = self.dec_out(self.dec_blocks(h)).view(B, T, self.cfg.points, 2)
        disp = torch.cat([torch.zeros_like(disp[:, :1]), disp[:, 1:]], dim=1)
        return points_01[:, None] + disp

    def loss(self, flow_01: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """Reconstruction MSE + kl_weight · KL(q(z|flow) ‖ N(0, I)), for a batch of flows."""
        mean, logvar = self.encode(flow_01)
        z = mean + torch.randn_like(mean) * torch.exp(0.5 * logvar)
        rec = self.decode(z, flow_01[:, 0])
        mse = torch.mean((rec - flow_01) ** 2)
        kl = 0.5 * torch.mean(mean**2 + logvar.exp() - 1.0 - logvar)
        return mse + self.cfg.kl_weight * kl, {"ae_mse": mse.item(), "ae_kl": kl.item()}
