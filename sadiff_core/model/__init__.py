"""The SADiff flow model: skill-aware encoder, flow autoencoder, latent diffusion, training, inference."""

from sadiff_core.model.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from sadiff_core.model.config import (
    ABLATIONS,
    ConfigError,
    DiffusionConfig,
    EncoderConfig,
    FlowAEConfig,
    ModelConfig,
    UNetConfig,
)
from sadiff_core.model.pipeline import DEFAULT_CHECKPOINT, FlowGenerator, GenerationError, GenerationResult
from sadiff_core.model.sadiff import FlowBatch, LossWeights, SADiffModel

__all__ = [
    "ABLATIONS",
    "CheckpointError",
    "ConfigError",
    "DEFAULT_CHECKPOINT",
    "DiffusionConfig",
    "EncoderConfig",
    "FlowAEConfig",
    "FlowBatch",
    "FlowGenerator",
    "GenerationError",
    "GenerationResult",
    "LossWeights",
    "ModelConfig",
    "SADiffModel",
    "UNetConfig",
    "load_checkpoint",
    "save_checkpoint",
]
