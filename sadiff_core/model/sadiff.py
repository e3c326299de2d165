"""The SADiff flow model: skill-aware encoder + flow autoencoder + latent denoiser, and its losses.

Training objective (the paper's Eq. for L_total):

    L = MSE(ε̂, ε) + ω1 · CE(ŷ, y) + ω2 · L_contrastive  (+ ω1 · α · CE on instruction-swapped pairs)

with the ε-prediction DDPM objective over the autoencoder's (scaled) latents. The noise
schedule is diffusers' DDPMScheduler; :mod:`sadiff_core.model.pipeline` samples with its
DDIMScheduler.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from diffusers import DDPMScheduler
from torch import nn

from sadiff_core.model.config import ModelConfig
from sadiff_core.model.flow_ae import FlowAutoencoder
from sadiff_core.model.losses import skill_ce_loss, skill_contrastive_loss
from sadiff_core.model.skill_encoder import EncodedInputs, SkillAwareEncoder
from sadiff_core.model.text import TextEmbedding
from sadiff_core.model.unet import FlowUNet

__all__ = ["SADiffModel", "FlowBatch", "LossWeights", "make_ddpm"]


def make_ddpm(cfg: ModelConfig) -> DDPMScheduler:
    d = cfg.diffusion
    kw = {"beta_start": 0.00085, "beta_end": 0.012} if d.beta_schedule == "scaled_linear" else {}
    return DDPMScheduler(
        num_train_timesteps=d.train_steps,
        beta_schedule=d.beta_schedule,
        prediction_type=d.prediction_type,
        clip_sample=True,
        clip_sample_range=d.clip_latent,
        **kw,
    )


@dataclass
class FlowBatch:
    """A training batch.

    Attributes:
        rgb: (B, 3, H, W) float in [0, 1]. text: B encoded instructions.
        boxes_xyxy_px: (B, K, 4), slot 0 the target's box; box_mask: (B, K) bool.
        flow_01: (B, T, N, 2) ground-truth flow in [-1, 1] image units. skill: (B,) long.
        swap_text, swap_skill, swap_valid: optional counterfactual instructions for the
            classifier (:class:`~sadiff_core.model.counterfactual.SwapBank`): the encoded
            instructions of the B' valid rows, their instructed skills (B',) long, and which
            rows (B,) bool they belong to.
    """

    rgb: torch.Tensor
    text: TextEmbedding
    boxes_xyxy_px: torch.Tensor
    box_mask: torch.Tensor
    flow_01: torch.Tensor
    skill: torch.Tensor
    swap_text: TextEmbedding | None = None
    swap_skill: torch.Tensor | None = None
    swap_valid: torch.Tensor | None = None


@dataclass(frozen=True)
class LossWeights:
    """ω1 (CE), ω2 (contrastive), τ, how many samples of a batch the contrastive term uses
    (each costs N_s extra passes through the UNet's down path), and the weight of the
    instruction-swap CE relative to the CE (0 = off; see :mod:`skill_encoder`)."""

    omega_ce: float = 0.01
    omega_contrastive: float = 0.02
    tau: float = 0.1
    contrastive_samples: int = 4
    instruction_swap: float = 1.0


def _take(enc: EncodedInputs, idx: torch.Tensor) -> EncodedInputs:
    return EncodedInputs(
        {k: v[idx] for k, v in enc.h.items()},
        {k: v[idx] for k, v in enc.masks.items()},
        None if enc.skill_logits is None else enc.skill_logits[idx],
    )


class SADiffModel(nn.Module):
    """The whole flow model.

    Args:
        cfg: :class:`ModelConfig`.
        prompt_bank: (Ns, 384) text embeddings of the skill prompts (stored with the weights).
    """

    def __init__(self, cfg: ModelConfig, prompt_bank: torch.Tensor | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        D = cfg.encoder.dim
        ns = len(cfg.skills)
        self.encoder = SkillAwareEncoder(cfg.encoder, ns, cfg.uses_skill_tokens)
        self.flow_ae = FlowAutoencoder(cfg.flow_ae)
        self.unet = FlowUNet(cfg.unet, cfg.flow_ae.latent_channels, D)
        self.null_cond = nn.Parameter(torch.zeros(1, 1, D))
        self.contrastive_head = nn.Sequential(
            nn.Linear(self.unet.mid_channels, D), nn.GELU(), nn.Linear(D, cfg.encoder.text_dim)
        )
        bank = prompt_bank if prompt_bank is not None else torch.zeros(ns, cfg.encoder.text_dim)
        if bank.shape != (ns, cfg.encoder.text_dim):
            raise ValueError(f"prompt_bank must be ({ns}, {cfg.encoder.text_dim}), got {tuple(bank.shape)}")
        self.register_buffer("prompt_bank", bank.float().clone())
        self.ddpm = make_ddpm(cfg)

    # ----------------------------------------------------------------- pieces
    def latents(self, flow_01: torch.Tensor) -> torch.Tensor:
        """Scaled latent means of flows: (B, T, N, 2) → (B, C_z, T, M)."""
        return self.flow_ae.encode(flow_01)[0] * self.cfg.latent_scale

    def decode(self, z: torch.Tensor, points_01: torch.Tensor) -> torch.Tensor:
        """Scaled latents (B, C_z, T, M) and first-frame points (B, N, 2) → flows (B, T, N, 2) in [-1, 1]."""
        return self.flow_ae.decode(z / self.cfg.latent_scale, points_01)

    def condition(self, enc: EncodedInputs, skill: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        return self.encoder.condition(enc, skill)

    def null_condition(self, cond: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The classifier-free-guidance null condition, shaped like ``cond``."""
        return self.null_cond.expand_as(cond), torch.ones_like(mask)

    def features(self, mid: torch.Tensor) -> torch.Tensor:
        """Mid-UNet feature (B, C, T', M') → (B, 384) projected for the contrastive loss."""
        return self.contrastive_head(mid.mean(dim=(2, 3)))

    # ----------------------------------------------------------------- training
    def loss(
        self, batch: FlowBatch, weights: LossWeights, z0: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """The total loss and its terms (floats) for one batch.

        ``z0``: the batch's scaled latents when precomputed (the autoencoder is frozen), else
        they are encoded here.
        """
        B = batch.flow_01.shape[0]
        dev = batch.flow_01.device
        if z0 is None:
            with torch.no_grad():
                z0 = self.latents(batch.flow_01)
        noise = torch.randn_like(z0)
        t = torch.randint(0, self.cfg.diffusion.train_steps, (B,), device=dev)
        zt = self.ddpm.add_noise(z0, noise, t)

        enc = self.encoder.encode(batch.rgb, batch.text, batch.boxes_xyxy_px, batch.box_mask)
        cond, mask = self.condition(enc, batch.skill if self.cfg.uses_skill_tokens else None)
        p = self.cfg.unet.cond_dropout
        if p > 0:
            drop = torch.rand(B, device=dev) < p
            ncond, nmask = self.null_condition(cond, mask)
            cond = torch.where(drop[:, None, None], ncond, cond)
            mask = torch.where(drop[:, None], nmask, mask)
        pred = self.unet(zt, t, cond, mask)
        target = noise if self.cfg.diffusion.prediction_type == "epsilon" else self.ddpm.get_velocity(z0, noise, t)
        mse = torch.mean((pred - target) ** 2)
        total = mse
        logs = {"mse": mse.item()}

        if self.cfg.uses_skill_tokens:
            ce = skill_ce_loss(enc.skill_logits, batch.skill)
            total = total + weights.omega_ce * ce
            logs["ce"] = ce.item()
            logs["skill_acc"] = (enc.skill_logits.argmax(-1) == batch.skill).float().mean().item()
            if weights.instruction_swap > 0 and batch.swap_text is not None and batch.swap_valid.any():
                # This scene, another skill's instruction: the label is the instruction's skill.
                logits = self.encoder.classify(enc.image_pooled[batch.swap_valid], batch.swap_text.pooled)
                ce_swap = skill_ce_loss(logits, batch.swap_skill)
                total = total + weights.omega_ce * weights.instruction_swap * ce_swap
                logs["ce_swap"] = ce_swap.item()
                logs["swap_acc"] = (logits.argmax(-1) == batch.swap_skill).float().mean().item()
        if self.cfg.uses_contrastive and weights.omega_contrastive > 0:
            con = self.contrastive(enc, zt, t, batch.skill, weights)
            total = total + weights.omega_contrastive * con
            logs["contrastive"] = con.item()
        logs["loss"] = total.item()
        return total, logs

    def contrastive(
        self, enc: EncodedInputs, zt: torch.Tensor, t: torch.Tensor, skill: torch.Tensor, weights: LossWeights
    ) -> torch.Tensor:
        """Skill contrastive loss on the first ``contrastive_samples`` samples: each is passed
        through the down path and middle block once per skill token."""
        ns = len(self.cfg.skills)
        n = min(weights.contrastive_samples, zt.shape[0])
        rep = torch.arange(n, device=zt.device).repeat_interleave(ns)  # sample of each row
        tok = torch.arange(ns, device=zt.device).repeat(n)  # skill token of each row
        cond, mask = self.condition(_take(enc, rep), tok)
        mid = self.unet.mid_feature(zt[rep], t[rep], cond, mask)
        h = self.features(mid).view(n, ns, -1)
        return skill_contrastive_loss(h, self.prompt_bank, skill[:n], weights.tau)
