"""The skill-specific auxiliary losses: skill classification (CE) and skill contrastive."""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["skill_contrastive_loss", "skill_ce_loss"]


def skill_ce_loss(logits: torch.Tensor, skill: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of the skill classifier: logits (B, Ns), skill (B,) long."""
    return F.cross_entropy(logits, skill)


def skill_contrastive_loss(h: torch.Tensor, prompt_bank: torch.Tensor, skill: torch.Tensor, tau: float) -> torch.Tensor:
    """The paper's skill contrastive loss.

    For sample b of skill i, ``h[b, j]`` is the projected mid-UNet feature when the denoiser is
    conditioned on skill token j. The positive pair is (h[b, i], v_C[i]); the negatives are
    (h[b, j], v_C[i]) for j ≠ i — the same sample under every other skill token, scored against
    its own skill's prompt:

        L = −log( exp(cos(h_i, v_Ci)/τ) / Σ_j exp(cos(h_j, v_Ci)/τ) )

    Args:
        h: (B, Ns, E) features under each skill token. prompt_bank: (Ns, E) skill-prompt text
        embeddings v_C. skill: (B,) long, the true skill. tau: temperature τ > 0.
    """
    if tau <= 0:
        raise ValueError(f"tau must be > 0, got {tau}")
    target = F.normalize(prompt_bank[skill], dim=-1)  # (B, E)
    sims = torch.einsum("bje,be->bj", F.normalize(h, dim=-1), target) / tau  # (B, Ns)
    return F.cross_entropy(sims, skill)
