"""The skill-aware encoder: learnable skill tokens that query image, text and box tokens.

    v_I = image encoder(I),  v_L = W·MiniLM(L),  v_B = 2D sinusoidal PE(B)
    ŷ = MLP([mean v_I, pooled MiniLM(L)])                (the skill classifier)
    v_Si = FC(S_i),  S ∈ R^{Ns×D} learnable, i = the selected skill
    v'_x = FFN(MHCA(v_Si, MHSA(v_x)))   for x ∈ {I, L, B}  (the paper's Eq. for v'_x)
    condition = [v_Si, v'_I, v'_L, v'_B]                    (B, 4, D)

Which token training selects: the ground-truth skill's (teacher forcing). Early in training
the classifier is near chance, and feeding the denoiser the token of a wrong skill would
teach it that tokens carry no skill information; the skill contrastive loss is defined with
the correct token as the positive anyway. At inference the classifier's argmax selects the
token, unless the caller forces a skill.

Instruction-guided adaptation (the paper's Sec. on a scene of one skill commanded with another)
needs the classifier to put the instruction before the scene. In the training data the two
always agree, and a classifier fitted on them leans on whichever is easier — the image — and
ignores a contradicting instruction (measured: 0 % on the four adaptation pairs). So the
classifier also sees counterfactual pairs, the image of one demo with the instruction of a
demo of another skill, labelled with the instruction's skill (:meth:`SADiffModel.loss`,
``instruction_swap``); these pairs train only the classifier, never the denoiser, whose
ground-truth flow would not match the instruction.

Ablation ``no-skill-tokens``: no tokens, no classifier (so no CE and no contrastive loss);
the condition is the self-attended modality tokens themselves, [MHSA(v_I), MHSA(v_L),
MHSA(v_B)] with their masks — each modality processed on its own, as Im2Flow2Act does.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from sadiff_core.model.box_encoding import BoxEncoder
from sadiff_core.model.config import EncoderConfig
from sadiff_core.model.image_encoder import ConvImageEncoder, OpenClipImageEncoder
from sadiff_core.model.layers import Attention, FeedForward
from sadiff_core.model.text import TextEmbedding

__all__ = ["SkillAwareEncoder", "ClassifierEnsemble", "EncodedInputs", "box_pool"]


def box_pool(tokens: torch.Tensor, box_xyxy_px: torch.Tensor, image_size: tuple[int, int]) -> torch.Tensor:
    """The mean of image tokens weighted by how much of each cell the box covers.

    tokens (B, h·w, D) in row-major cell order over an image of ``image_size`` (H, W) px;
    box_xyxy_px (B, 4). A box smaller than a cell still weighs the cells it touches; one outside
    the image (or empty) is moved to the nearest pixel inside it. Returns (B, D).
    """
    B, L, _ = tokens.shape
    H, W = image_size
    h = int(round((L * H / W) ** 0.5))
    w = L // h
    if h * w != L:
        raise ValueError(f"{L} image tokens do not form a grid of the image's aspect {H}x{W}")
    ch, cw = H / h, W / w
    edges_y = torch.arange(h + 1, device=tokens.device, dtype=tokens.dtype) * ch
    edges_x = torch.arange(w + 1, device=tokens.device, dtype=tokens.dtype) * cw
    b = box_xyxy_px.to(tokens.dtype)
    x0 = b[:, 0].clamp(0, W - 1)
    y0 = b[:, 1].clamp(0, H - 1)
    x1 = torch.maximum(b[:, 2].clamp(0, W), x0 + 1.0)  # at least a pixel wide
    y1 = torch.maximum(b[:, 3].clamp(0, H), y0 + 1.0)
    ov_x = (torch.minimum(edges_x[None, 1:], x1[:, None]) - torch.maximum(edges_x[None, :-1], x0[:, None])).clamp(min=0)
    ov_y = (torch.minimum(edges_y[None, 1:], y1[:, None]) - torch.maximum(edges_y[None, :-1], y0[:, None])).clamp(min=0)
    wgt = (ov_y[:, :, None] * ov_x[:, None, :]).reshape(B, L)  # (B, L) px² of each cell inside the box
    wgt = wgt / wgt.sum(1, keepdim=True).clamp(min=1e-6)
    return torch.einsum("bl,bld->bd", wgt, tokens)


@dataclass
class EncodedInputs:
    """Per-modality tokens after self-attention, and the classifier's output.

    Attributes:
        h: {"I", "L", "B"} → (B, L_x, D) self-attended tokens.
        masks: {"I", "L", "B"} → (B, L_x) bool, True on real tokens.
        skill_logits: (B, Ns) classifier logits (None without skill tokens).
        image_pooled: (B, D) the mean image token the classifier reads (before its dropout);
            (B, 2D) with the target box's pooled token after it (``classifier_reads_box``).
    """

    h: dict[str, torch.Tensor]
    masks: dict[str, torch.Tensor]
    skill_logits: torch.Tensor | None
    image_pooled: torch.Tensor | None = None


class _SelfBlock(nn.Module):
    """x + MHSA(LN x), masked."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.attn = Attention(dim, heads)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return x + self.attn(self.norm(x), key_mask=mask)


class _SkillQuery(nn.Module):
    """v'_x = FFN(MHCA(v_S, h_x)), with pre-norms and residuals."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.norm_q, self.norm_kv = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attn = Attention(dim, heads)
        self.ffn = FeedForward(dim)

    def forward(self, v_s: torch.Tensor, h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        a = v_s + self.attn(self.norm_q(v_s), self.norm_kv(h), key_mask=mask)
        return a + self.ffn(a)


class ClassifierEnsemble(nn.Module):
    """MLPs whose skill probabilities are averaged: logits = log(mean_m softmax(MLP_m(x))).

    Each member is fitted on its own (:mod:`sadiff_core.model.classifier_training`); where one
    member is certain of a skill no other sees, the mean is not (a deep ensemble).
    """

    def __init__(self, members: list[nn.Module]) -> None:
        super().__init__()
        self.members = nn.ModuleList(members)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, F) → (B, Ns) log of the members' mean probabilities (logits up to a constant)."""
        p = torch.stack([torch.softmax(m(x), dim=-1) for m in self.members]).mean(0)
        return torch.log(p.clamp_min(1e-12))


class SkillAwareEncoder(nn.Module):
    """Image, instruction and boxes → condition tokens for the denoiser.

    Args:
        cfg: :class:`EncoderConfig`. n_skills: N_s. use_skill_tokens: False for the ablation.
        image_encoder: an image encoder module (default :class:`ConvImageEncoder`).
    """

    MODALITIES = ("I", "L", "B")

    def __init__(
        self, cfg: EncoderConfig, n_skills: int, use_skill_tokens: bool = True, image_encoder: nn.Module | None = None
    ) -> None:
        super().__init__()
        D = cfg.dim
        self.cfg, self.n_skills, self.use_skill_tokens = cfg, n_skills, use_skill_tokens
        if image_encoder is None:
            if cfg.image_encoder == "open_clip":
                image_encoder = OpenClipImageEncoder(D, cfg.clip_arch, cfg.clip_weights)
            else:
                image_encoder = ConvImageEncoder(D, cfg.image_channels, cfg.image_size)
        self.image = image_encoder
        self.text_proj = nn.Linear(cfg.text_dim, D)
        self.text_pos = nn.Parameter(torch.randn(1, cfg.max_text_tokens, D) * 0.02)
        self.boxes = BoxEncoder(D, cfg.box_freqs, cfg.image_size)
        self.self_attn = nn.ModuleDict({m: _SelfBlock(D, cfg.heads) for m in self.MODALITIES})
        if use_skill_tokens:
            self.skill_tokens = nn.Parameter(torch.randn(n_skills, D) * 0.02)  # S ∈ R^{Ns×D}
            self.skill_fc = nn.Linear(D, D)
            self.classifier = self.make_classifier(cfg, n_skills)
            self.query = nn.ModuleDict({m: _SkillQuery(D, cfg.heads) for m in self.MODALITIES})
        self.out_norm = nn.LayerNorm(D)

    @staticmethod
    def make_classifier(cfg: EncoderConfig, n_skills: int) -> nn.Module:
        """The skill classifier: [:meth:`classifier_image` (D, or 2D reading the box), pooled text] →
        N_s logits; an MLP, or ``cfg.classifier_members`` of them (:class:`ClassifierEnsemble`)."""
        image_in = 2 * cfg.dim if cfg.classifier_reads_box else cfg.dim

        def mlp() -> nn.Sequential:
            return nn.Sequential(
                nn.Linear(image_in + cfg.text_dim, cfg.classifier_hidden),
                nn.GELU(),
                nn.Linear(cfg.classifier_hidden, cfg.classifier_hidden),
                nn.GELU(),
                nn.Linear(cfg.classifier_hidden, n_skills),
            )

        if cfg.classifier_members == 1:
            return mlp()
        return ClassifierEnsemble([mlp() for _ in range(cfg.classifier_members)])

    def encode(
        self, rgb: torch.Tensor, text: TextEmbedding, boxes_xyxy_px: torch.Tensor, box_mask: torch.Tensor
    ) -> EncodedInputs:
        """rgb (B, 3, H, W) in [0, 1]; text of B instructions; boxes (B, K, 4) px, slot 0 the target; box_mask (B, K)."""
        v_i = self.image(rgb)
        L = min(text.tokens.shape[1], self.cfg.max_text_tokens)
        v_l = self.text_proj(text.tokens[:, :L]) + self.text_pos[:, :L]
        v_b = self.boxes(boxes_xyxy_px, box_mask)
        masks = {
            "I": torch.ones(v_i.shape[:2], dtype=torch.bool, device=v_i.device),
            "L": text.mask[:, :L],
            "B": box_mask,
        }
        h = {m: self.self_attn[m](v, masks[m]) for m, v in zip(self.MODALITIES, (v_i, v_l, v_b))}
        logits = None
        img_pooled = self.classifier_image(v_i, boxes_xyxy_px)
        if self.use_skill_tokens:
            img_feat = img_pooled
            if self.training and self.cfg.classifier_image_dropout > 0:
                keep = (
                    torch.rand(img_feat.shape[0], 1, device=img_feat.device) >= self.cfg.classifier_image_dropout
                ).float()
                img_feat = img_feat * keep
            logits = self.classify(img_feat, text.pooled)
        return EncodedInputs(h, masks, logits, img_pooled)

    def classifier_image(self, v_i: torch.Tensor, boxes_xyxy_px: torch.Tensor | None) -> torch.Tensor:
        """What the classifier reads of the image tokens v_i (B, L, D): their mean (B, D), and with
        ``classifier_reads_box`` the target box's (boxes (B, K, 4) px, slot 0) pooled token after it (B, 2D)."""
        mean = v_i.mean(1)
        if not self.cfg.classifier_reads_box:
            return mean
        if boxes_xyxy_px is None:
            raise ValueError("this classifier reads the target's box: give boxes_xyxy_px (B, K, 4), slot 0 the target")
        return torch.cat([mean, box_pool(v_i, boxes_xyxy_px[:, 0], self.cfg.image_size)], dim=-1)

    def classify(self, image_pooled: torch.Tensor, text_pooled: torch.Tensor) -> torch.Tensor:
        """The skill classifier: :meth:`classifier_image`'s (B, D or 2D) and pooled MiniLM embedding (B, 384) → logits (B, Ns)."""
        return self.classifier(torch.cat([image_pooled, text_pooled], dim=-1))

    def condition(self, enc: EncodedInputs, skill: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The condition tokens for skill tokens ``skill`` (B,) long (None = the classifier's argmax).

        Returns:
            cond: (B, Lc, D); cond_mask: (B, Lc) bool. Lc = 4 with skill tokens.
        """
        if not self.use_skill_tokens:
            cond = torch.cat([enc.h[m] for m in self.MODALITIES], dim=1)
            mask = torch.cat([enc.masks[m] for m in self.MODALITIES], dim=1)
            return self.out_norm(cond), mask
        if skill is None:
            skill = enc.skill_logits.argmax(-1)
        v_s = self.skill_fc(self.skill_tokens[skill])[:, None]  # (B, 1, D)
        parts = [v_s] + [self.query[m](v_s, enc.h[m], enc.masks[m]) for m in self.MODALITIES]
        cond = self.out_norm(torch.cat(parts, dim=1))
        return cond, torch.ones(cond.shape[:2], dtype=torch.bool, device=cond.device)
