"""Configuration of the SADiff flow model: one dataclass per component, one that holds them all.

The JSON written beside a checkpoint is :meth:`ModelConfig.to_dict`; :meth:`ModelConfig.from_dict`
rebuilds the same model from it, so a checkpoint needs no code-side settings.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

from robot.names import SKILLS

SAMPLERS = ("ddim", "dpm++")
"""The diffusion samplers generation runs (:func:`sadiff_core.model.pipeline.make_sampler`):
DDIM (η = 0), or DPM-Solver++ (second order)."""
PLAN_SAMPLER, PLAN_STEPS = "dpm++", 4
"""How a plan samples its flows (:class:`~sadiff_core.planner.PlannerConfig`, the benchmarks,
the studio, the planning workers): DPM-Solver++ at 4 steps. On the development seeds
500000–500024 (within, 125 rollouts) DDIM 10 gave 92.8 %, DPM-Solver++ 4 92.8 % and DDIM 5
93.6 %; on the development demos (seeds 500000+) their ADE was 3.78, 3.75 and 3.68 px, and one
plan's sampling (K = 4, two threads) took 241, 105 and 115 ms. The faster of the two that
matched DDIM 10 was taken."""

__all__ = [
    "SAMPLERS",
    "PLAN_SAMPLER",
    "PLAN_STEPS",
    "ConfigError",
    "EncoderConfig",
    "FlowAEConfig",
    "UNetConfig",
    "DiffusionConfig",
    "ModelConfig",
    "ABLATIONS",
    "SKILL_PROMPTS",
]

#: Ablation switches of the paper's Table (w/o learnable skill tokens, w/o skill contrastive loss).
ABLATIONS = ("none", "no-skill-tokens", "no-contrastive")

#: The skill prompt bank's texts (the paper encodes high-level skill names with CLIP's text encoder).
SKILL_PROMPTS = {
    "pouring": "pouring",
    "pick_place": "picking and placing",
    "pushing": "pushing",
    "slide_opening": "sliding open",
    "hinge_opening": "opening on a hinge",
    # Meta-World's skill families (scenes/metaworld/tasks.py), for a model trained on its demos.
    "hinge_closing": "closing on a hinge",
    "pressing": "pressing",
    "hammering": "hammering",
}


class ConfigError(ValueError):
    """A model or training setting outside what is accepted."""


def _check(cond: bool, message: str) -> None:
    if not cond:
        raise ConfigError(message)


@dataclass(frozen=True)
class EncoderConfig:
    """The skill-aware encoder.

    Attributes:
        dim: D, the common token width of every modality.
        heads: attention heads of the MHSA / MHCA layers.
        image_size: (H, W) the image encoder takes (the dataset's 128 × 128).
        image_channels: widths of the conv image encoder's 4 × 4 patchify stem and of its
            stride-2 stages after it; the last feature map (H / s × W / s, s = 4 · 2^(len − 1))
            becomes the image tokens.
        text_dim: width of the frozen text encoder's token embeddings (MiniLM: 384).
        max_text_tokens: instruction tokens kept (longer instructions are cut).
        max_boxes: box tokens (the target's box first, then the task objects' boxes).
        box_freqs: sinusoid frequencies per box coordinate of the 2D positional encoding.
        classifier_hidden: hidden width of the MLP skill classifier.
        classifier_image_dropout: probability of hiding the image features from the skill
            classifier during training, so it learns to follow the instruction where scene and
            instruction disagree (instruction-guided adaptation).
        classifier_reads_box: the classifier also reads the image tokens under the target's
            box (slot 0), pooled by overlap, beside the mean token: the object's own look
            rather than the whole scene's, so a new table or light moves it less.
        classifier_members: the classifier is an ensemble of this many MLPs, each fitted from
            its own initialisation and batches, whose probabilities are averaged (1: one MLP).
        image_encoder: ``conv`` (trained from scratch, the default) or ``open_clip`` (CLIP's
            frozen image tower from a local file: ``clip_arch`` such as ``ViT-B-32`` and
            ``clip_weights`` the checkpoint path; needs the open_clip_torch package).
    """

    dim: int = 128
    heads: int = 4
    image_size: tuple[int, int] = (128, 128)
    image_channels: tuple[int, ...] = (32, 64, 128)
    text_dim: int = 384
    max_text_tokens: int = 24
    max_boxes: int = 5
    box_freqs: int = 16
    classifier_hidden: int = 128
    classifier_image_dropout: float = 0.3
    classifier_reads_box: bool = False
    classifier_members: int = 1
    image_encoder: str = "conv"
    clip_arch: str = ""
    clip_weights: str = ""

    def __post_init__(self) -> None:
        _check(
            self.image_encoder in ("conv", "open_clip"),
            f"image_encoder {self.image_encoder!r}; accepted: conv, open_clip",
        )
        _check(
            self.image_encoder != "open_clip" or (self.clip_arch and self.clip_weights),
            "image_encoder open_clip needs clip_arch (e.g. ViT-B-32) and clip_weights (a local checkpoint file)",
        )
        _check(
            self.dim > 0 and self.dim % self.heads == 0,
            f"dim ({self.dim}) must be a positive multiple of heads ({self.heads})",
        )
        _check(
            len(self.image_size) == 2 and all(s >= 16 for s in self.image_size),
            f"image_size must be (H, W) ≥ 16, got {self.image_size}",
        )
        _check(
            len(self.image_channels) >= 1 and all(c > 0 for c in self.image_channels),
            "image_channels must be positive widths",
        )
        stride = 4 * 2 ** (len(self.image_channels) - 1)
        _check(
            all(s % stride == 0 for s in self.image_size),
            f"image_size {self.image_size} must divide by the encoder's stride {stride}",
        )
        _check(
            self.max_text_tokens >= 2 and self.max_boxes >= 1 and self.box_freqs >= 1,
            "max_text_tokens ≥ 2, max_boxes ≥ 1, box_freqs ≥ 1",
        )
        _check(0.0 <= self.classifier_image_dropout < 1.0, "classifier_image_dropout must lie in [0, 1)")
        _check(1 <= self.classifier_members <= 16, "classifier_members must lie in 1…16")


@dataclass(frozen=True)
class FlowAEConfig:
    """The flow autoencoder (the role of Stable Diffusion's VAE).

    Each frame's N points become C_z × M latent numbers (a per-frame MLP with temporal
    convolutions, see :mod:`sadiff_core.model.flow_ae`); latent z is (C_z, T, M).

    Attributes:
        frames: T. points: N.
        hidden: width of the per-frame MLP. blocks: residual temporal blocks in each half.
        latent_channels: C_z. latent_slots: M.
        kl_weight: weight of the KL term (a small one, as in SD's VAE).
    """

    frames: int = 32
    points: int = 256
    hidden: int = 256
    blocks: int = 2
    latent_channels: int = 8
    latent_slots: int = 8
    kl_weight: float = 1e-6

    def __post_init__(self) -> None:
        _check(self.frames >= 2 and self.points >= 1, f"frames ≥ 2 and points ≥ 1, got {self.frames}, {self.points}")
        _check(self.hidden >= 8 and self.blocks >= 0, f"hidden ≥ 8 and blocks ≥ 0, got {self.hidden}, {self.blocks}")
        _check(
            self.latent_channels >= 1 and self.latent_slots >= 1 and self.kl_weight >= 0,
            "latent_channels, latent_slots ≥ 1 and kl_weight ≥ 0",
        )

    @property
    def latent_shape(self) -> tuple[int, int, int]:
        """(C_z, T, M) of one latent."""
        return (self.latent_channels, self.frames, self.latent_slots)


@dataclass(frozen=True)
class UNetConfig:
    """The latent denoiser ε_θ.

    Attributes:
        channels: widths per resolution level; each level after the first halves T and M.
        attention_levels: levels (indices into ``channels``) with spatial self-attention,
            cross-attention to the condition and the temporal motion module; the middle block
            always has them.
        heads: attention heads.
        time_dim: width of the timestep embedding.
        cond_dropout: probability of replacing the condition by the learned null condition
            during training (classifier-free guidance).
        groups: GroupNorm groups.
    """

    channels: tuple[int, ...] = (32, 64, 96)
    attention_levels: tuple[int, ...] = (1, 2)
    heads: int = 4
    time_dim: int = 128
    cond_dropout: float = 0.1
    groups: int = 8

    def __post_init__(self) -> None:
        _check(
            len(self.channels) >= 1 and all(c > 0 and c % self.groups == 0 for c in self.channels),
            f"channels {self.channels} must be positive multiples of groups ({self.groups})",
        )
        _check(
            all(c % self.heads == 0 for c in self.channels),
            f"channels {self.channels} must divide by heads ({self.heads})",
        )
        _check(
            all(0 <= lv < len(self.channels) for lv in self.attention_levels),
            f"attention_levels {self.attention_levels} outside 0…{len(self.channels) - 1}",
        )
        _check(0.0 <= self.cond_dropout < 1.0, "cond_dropout must lie in [0, 1)")


@dataclass(frozen=True)
class DiffusionConfig:
    """The noise schedule (diffusers' DDPMScheduler for training, DDIMScheduler for sampling).

    Attributes:
        train_steps: diffusion steps of the forward process.
        beta_schedule: a diffusers beta schedule name (default Stable Diffusion's).
        default_sample_steps: DDIM steps when the caller gives none.
        clip_latent: the sampler clips its estimate of the clean latent to ±this (latents have
            unit variance); without it the ε-prediction's estimate at the noisiest steps can be
            far off and more DDIM steps gave worse flows.
        prediction_type: what the denoiser predicts and the MSE is taken on: ``epsilon`` (the
            noise, the paper's loss) or ``v_prediction`` (v = √ᾱ·ε − √(1−ᾱ)·z0, Salimans & Ho
            2022, as Stable Diffusion 2 uses). The default is v: the ε-loss carries almost no
            signal about the flow at the noisiest steps, where a flow's shape is decided; on the
            same 6-demo overfitting run (tiny model, 800 steps) ε gave 4.4 px ADE against the
            zero-motion baseline's 6.0 px, v gave 1.4 px.
    """

    train_steps: int = 1000
    beta_schedule: str = "scaled_linear"
    default_sample_steps: int = 20
    clip_latent: float = 4.0
    prediction_type: str = "v_prediction"

    def __post_init__(self) -> None:
        _check(self.train_steps >= 10, "train_steps must be ≥ 10")
        _check(
            self.beta_schedule in ("linear", "scaled_linear", "squaredcos_cap_v2"),
            f"beta_schedule {self.beta_schedule!r}; accepted: linear, scaled_linear, squaredcos_cap_v2",
        )
        _check(1 <= self.default_sample_steps <= self.train_steps, "default_sample_steps must lie in 1…train_steps")
        _check(self.clip_latent > 0, "clip_latent must be > 0")
        _check(
            self.prediction_type in ("epsilon", "v_prediction"),
            f"prediction_type {self.prediction_type!r}; accepted: epsilon, v_prediction",
        )


@dataclass(frozen=True)
class ModelConfig:
    """Everything that rebuilds a SADiff model.

    Attributes:
        skills: the skill names, in skill-token order (N_s = len).
        ablation: ``none`` (the full model), ``no-skill-tokens`` (no tokens, no classifier, no
            CE or contrastive loss) or ``no-contrastive``.
        latent_scale: multiplies the autoencoder's latents so they have unit variance
            (measured on the training set after the autoencoder is trained, as SD's 0.18215).
        image_size: (H, W) of the images and of the pixel frame flows and boxes are given in.
    """

    skills: tuple[str, ...] = SKILLS
    ablation: str = "none"
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    flow_ae: FlowAEConfig = field(default_factory=FlowAEConfig)
    unet: UNetConfig = field(default_factory=UNetConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    latent_scale: float = 1.0

    def __post_init__(self) -> None:
        _check(
            len(self.skills) >= 2 and len(set(self.skills)) == len(self.skills),
            f"skills must be ≥ 2 distinct names, got {self.skills}",
        )
        unknown = [s for s in self.skills if s not in SKILL_PROMPTS]
        _check(not unknown, f"no skill prompt for {unknown}; known: {', '.join(SKILL_PROMPTS)}")
        _check(self.ablation in ABLATIONS, f"ablation {self.ablation!r}; accepted: {', '.join(ABLATIONS)}")
        _check(self.latent_scale > 0, "latent_scale must be > 0")

    @property
    def image_size(self) -> tuple[int, int]:
        return self.encoder.image_size

    @property
    def uses_skill_tokens(self) -> bool:
        return self.ablation != "no-skill-tokens"

    @property
    def uses_contrastive(self) -> bool:
        return self.ablation == "none"

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        """Rebuild from :meth:`to_dict`'s output; unknown keys are an error naming the accepted ones."""
        parts = {"encoder": EncoderConfig, "flow_ae": FlowAEConfig, "unet": UNetConfig, "diffusion": DiffusionConfig}
        kwargs = {}
        names = {f.name for f in fields(cls)}
        for k, v in d.items():
            if k not in names:
                raise ConfigError(f"unknown model config key {k!r}; accepted: {', '.join(sorted(names))}")
            if k in parts:
                kwargs[k] = _sub(parts[k], v)
            elif k == "skills":
                kwargs[k] = tuple(v)
            else:
                kwargs[k] = v
        return cls(**kwargs)


def _sub(kind, d: dict):
    names = {f.name for f in fields(kind)}
    bad = set(d) - names
    if bad:
        raise ConfigError(f"unknown {kind.__name__} keys {sorted(bad)}; accepted: {', '.join(sorted(names))}")
    return kind(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})
