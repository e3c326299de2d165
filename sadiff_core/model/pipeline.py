"""Inference: ``generate(image, instruction, boxes, …)`` → sampled flows and skill probabilities.

Sampling runs diffusers' DDIMScheduler (η = 0, so a seed fixes the result) over the trained
DDPM schedule, or its DPMSolverMultistepScheduler (DPM-Solver++, second order: as good in
fewer steps; :data:`SAMPLERS`), with optional classifier-free guidance, and decodes the final latents through
the flow autoencoder. With ``return_intermediates`` every step's current latent is decoded
too, so a viewer can play the denoising from noise to flow.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from diffusers import DDIMScheduler, DPMSolverMultistepScheduler

from sadiff_core.model.checkpoint import load_checkpoint
from sadiff_core.model.config import SAMPLERS
from sadiff_core.model.dataset import boxes_tensor
from sadiff_core.model.flow_ae import denormalise_flow, normalise_flow
from sadiff_core.model.sadiff import SADiffModel
from sadiff_core.model.text import TextEncoder, get_text_encoder
from sadiff_core.perception.boxes import Box
from sadiff_core.perception.keypoints import KeypointConfig, KeypointError, grid_keypoints

__all__ = ["GenerationError", "GenerationResult", "FlowGenerator", "DEFAULT_CHECKPOINT", "SAMPLERS", "make_sampler"]


def make_sampler(name: str, ddpm_config):
    """A fresh diffusers scheduler ``name`` (one of :data:`SAMPLERS`) over the trained DDPM
    schedule, with "trailing" timesteps (the first step at pure noise, Lin et al. 2024;
    diffusers' default "leading" skips the noisiest steps).

    Raises:
        GenerationError: an unknown sampler.
    """
    if name == "ddim":
        return DDIMScheduler.from_config(ddpm_config, timestep_spacing="trailing")
    if name == "dpm++":
        return DPMSolverMultistepScheduler.from_config(
            ddpm_config, algorithm_type="dpmsolver++", solver_order=2, timestep_spacing="trailing"
        )
    raise GenerationError(f"unknown sampler {name!r}; accepted: {', '.join(SAMPLERS)}")


DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[2] / "checkpoints" / "sadiff_flow"


class GenerationError(ValueError):
    """Inputs :meth:`FlowGenerator.generate` cannot take; the message says what is accepted."""


@dataclass
class GenerationResult:
    """What :meth:`FlowGenerator.generate` returns.

    Attributes:
        flows_px: (n_samples, T, N, 2) float32 pixels of the input image (x right, y down).
        skill: the skill whose token conditioned the flows ("" for a model without skill tokens).
        skill_probs: skill → classifier probability (empty without skill tokens).
        intermediates_px: (steps, n_samples, T, N, 2) the decoded sample after each DDIM step,
            from near-noise to the final flow; None unless asked for.
        timesteps: (steps,) the DDPM timesteps the sampler visited.
        timings_s: seconds spent encoding, sampling and decoding.
    """

    flows_px: np.ndarray
    skill: str
    skill_probs: dict[str, float]
    intermediates_px: np.ndarray | None
    timesteps: np.ndarray
    timings_s: dict[str, float] = field(default_factory=dict)


def _box_xyxy(b) -> np.ndarray:
    if isinstance(b, Box):
        return np.asarray(b.xyxy_px, np.float64)
    if isinstance(b, dict) and "xyxy_px" in b:
        return np.asarray(b["xyxy_px"], np.float64)
    return np.asarray(b, np.float64)


class FlowGenerator:
    """A trained model with its text encoder, ready to sample.

    Args:
        model: a trained :class:`SADiffModel`. text: the text encoder (default: the shared one).
        device: where to run.
    """

    def __init__(self, model: SADiffModel, text: TextEncoder | None = None, device: str | torch.device = "cpu") -> None:
        self.model = model.to(device).eval()
        self.text = text or get_text_encoder(model.cfg.encoder.max_text_tokens)
        self.device = torch.device(device)

    @classmethod
    def from_checkpoint(cls, path: str | Path = DEFAULT_CHECKPOINT, device: str = "cpu") -> "FlowGenerator":
        model, _ = load_checkpoint(path, device)
        return cls(model, device=device)

    @property
    def skills(self) -> tuple[str, ...]:
        return self.model.cfg.skills

    @property
    def classifies(self) -> bool:
        """Whether the model has skill tokens (a classifier); the no-skill-tokens ablation has none."""
        return bool(self.model.cfg.uses_skill_tokens)

    @torch.no_grad()
    def classify(self, image, instruction: str, target_box=None) -> dict[str, float]:
        """The skill classifier alone: skill → probability for ``image`` (as :meth:`generate`
        takes it), ``instruction`` and the target's box (a :class:`Box`, a dict with
        ``xyxy_px`` or 4 numbers in the image's pixels; needed by a classifier that reads it);
        {} for a model without skill tokens."""
        if not self.classifies:
            return {}
        if not isinstance(instruction, str) or not instruction.strip():
            raise GenerationError("instruction must be a non-empty string")
        enc = self.model.encoder
        if enc.cfg.classifier_reads_box and target_box is None:
            raise GenerationError("this checkpoint's skill classifier reads the target's box: give target_box")
        boxes = None
        if target_box is not None:
            xyxy = _box_xyxy(target_box)
            if xyxy.shape != (4,) or not np.all(np.isfinite(xyxy)):
                raise GenerationError(f"target_box must be 4 finite numbers (x0, y0, x1, y1) px, got {target_box!r}")
            boxes = torch.as_tensor(xyxy, dtype=torch.float32).view(1, 1, 4).to(self.device)
        v_i = enc.image(self._check_image(image).to(self.device))
        image_feature = enc.classifier_image(v_i, boxes)
        logits = enc.classify(image_feature, self.text.encode([instruction]).pooled.to(self.device))
        return {s: float(p) for s, p in zip(self.skills, torch.softmax(logits, -1)[0].cpu().numpy())}

    # ----------------------------------------------------------------- checks
    def _check_image(self, image) -> torch.Tensor:
        H, W = self.model.cfg.image_size
        arr = np.asarray(image)
        if arr.shape != (H, W, 3):
            raise GenerationError(
                f"image must be an RGB array of shape ({H}, {W}, 3) (the model's input size), got shape {arr.shape}"
            )
        if arr.dtype == np.uint8:
            x = arr.astype(np.float32) / 255.0
        elif arr.dtype in (np.float32, np.float64):
            if not np.all(np.isfinite(arr)):
                raise GenerationError("image has NaN or infinite values")
            if arr.min() < 0.0 or arr.max() > 1.0:
                raise GenerationError(
                    f"a float image must lie in [0, 1], got values in [{arr.min():.3g}, {arr.max():.3g}]"
                )
            x = arr.astype(np.float32)
        else:
            raise GenerationError(f"image dtype must be uint8 (0…255) or float32/float64 (0…1), got {arr.dtype}")
        return torch.from_numpy(x).permute(2, 0, 1)[None]

    def _check_boxes(self, boxes, target: int) -> tuple[torch.Tensor, torch.Tensor]:
        H, W = self.model.cfg.image_size
        if boxes is None or len(boxes) == 0:
            raise GenerationError("give at least one box: the target object's (x_min, y_min, x_max, y_max) in pixels")
        rows = [_box_xyxy(b) for b in boxes]
        for i, r in enumerate(rows):
            if r.shape != (4,):
                raise GenerationError(f"box {i} must be (x_min, y_min, x_max, y_max), got shape {r.shape}")
            if not np.all(np.isfinite(r)):
                raise GenerationError(f"box {i} has NaN or infinite coordinates: {r.tolist()}")
            x0, y0, x1, y1 = r
            if not (-0.5 <= x0 < x1 <= W + 0.5 and -0.5 <= y0 < y1 <= H + 0.5):
                raise GenerationError(
                    f"box {i} {np.round(r, 2).tolist()} lies outside the {W}×{H} image or is empty: "
                    f"need 0 ≤ x_min < x_max ≤ {W} and 0 ≤ y_min < y_max ≤ {H}"
                )
        if not 0 <= target < len(rows):
            raise GenerationError(f"target must index the boxes (0…{len(rows) - 1}), got {target}")
        others = np.stack([r for i, r in enumerate(rows) if i != target]) if len(rows) > 1 else np.zeros((0, 4))
        b, m = boxes_tensor(rows[target], others, self.model.cfg.encoder.max_boxes)
        return torch.from_numpy(b)[None], torch.from_numpy(m)[None]

    def _keypoints(self, keypoints_px, target_mask, box_xyxy: np.ndarray) -> np.ndarray:
        H, W = self.model.cfg.image_size
        N = self.model.cfg.flow_ae.points
        if keypoints_px is not None:
            kp = np.asarray(keypoints_px, np.float32)
            if kp.shape != (N, 2):
                raise GenerationError(f"keypoints_px must be ({N}, 2) pixels, got shape {kp.shape}")
            if not np.all(np.isfinite(kp)):
                raise GenerationError("keypoints_px has NaN or infinite values")
            return kp
        if target_mask is None:
            mask = np.zeros((H, W), bool)
            x0, y0, x1, y1 = box_xyxy
            mask[max(0, int(np.floor(y0))) : int(np.ceil(y1)), max(0, int(np.floor(x0))) : int(np.ceil(x1))] = True
        else:
            mask = np.asarray(target_mask, bool)
            if mask.shape != (H, W):
                raise GenerationError(f"target_mask must be ({H}, {W}) bool, got shape {mask.shape}")
        side = int(round(np.sqrt(N)))
        try:
            return grid_keypoints(mask, box_xyxy, KeypointConfig(nx=side, ny=side, n_points=N))
        except KeypointError as e:
            raise GenerationError(f"no keypoints in the target box: {e}") from None

    # ----------------------------------------------------------------- sampling
    @torch.no_grad()
    def generate(
        self,
        image,
        instruction: str,
        boxes: Sequence,
        *,
        n_samples: int = 1,
        steps: int | None = None,
        seed: int = 0,
        return_intermediates: bool = False,
        guidance_scale: float = 1.0,
        skill: str | None = None,
        sampler: str = "ddim",
        target: int = 0,
        keypoints_px=None,
        target_mask=None,
    ) -> GenerationResult:
        """Sample flows of the target object.

        Args:
            image: (H, W, 3) RGB, uint8 or float in [0, 1], at the model's size.
            instruction: the operator's instruction (non-empty).
            boxes: boxes (``Box``, ``{"xyxy_px": …}`` or 4 numbers, pixels of ``image``);
                ``boxes[target]`` is the object whose flow is generated.
            n_samples: flows to draw (1…64). steps: DDIM steps (default: the config's).
            seed: fixes the noise; same inputs and seed give the same flows.
            return_intermediates: also return every step's decoded sample.
            guidance_scale: classifier-free guidance weight (1 = none).
            skill: force this skill's token instead of the classifier's choice.
            sampler: one of :data:`SAMPLERS` ("ddim", "dpm++").
            target: index of the target box.
            keypoints_px: (N, 2) first-frame points to track (the flows start exactly there);
                default: the keypoint grid inside the target box, kept on ``target_mask``
                when given (an (H, W) bool mask of the target), else on the whole box.

        Raises:
            GenerationError: bad inputs (empty instruction, wrong image shape or dtype, boxes
                outside the image, NaNs, unknown skill, bad counts).
        """
        if not isinstance(instruction, str) or not instruction.strip():
            raise GenerationError(
                "instruction must be a non-empty string, e.g. 'pour the beads from the black cup into the white bowl'"
            )
        if not isinstance(n_samples, (int, np.integer)) or not 1 <= n_samples <= 64:
            raise GenerationError(f"n_samples must be an integer in 1…64, got {n_samples!r}")
        steps = int(steps or self.model.cfg.diffusion.default_sample_steps)
        if not 1 <= steps <= self.model.cfg.diffusion.train_steps:
            raise GenerationError(f"steps must lie in 1…{self.model.cfg.diffusion.train_steps}, got {steps}")
        if not np.isfinite(guidance_scale) or guidance_scale < 0:
            raise GenerationError(f"guidance_scale must be a finite number ≥ 0, got {guidance_scale}")
        if skill is not None and skill not in self.skills:
            raise GenerationError(f"unknown skill {skill!r}; accepted: {', '.join(self.skills)}")
        if sampler not in SAMPLERS:
            raise GenerationError(f"unknown sampler {sampler!r}; accepted: {', '.join(SAMPLERS)}")
        if skill is not None and not self.model.cfg.uses_skill_tokens:
            raise GenerationError("this model has no skill tokens (ablation no-skill-tokens): it cannot force a skill")
        rgb = self._check_image(image)
        box_t, box_m = self._check_boxes(boxes, target)
        kp = self._keypoints(keypoints_px, target_mask, box_t[0, 0].numpy())

        t0 = time.perf_counter()
        out = self.sample_batch(
            rgb,
            [instruction],
            box_t,
            box_m,
            kp[None],
            n_samples=n_samples,
            steps=steps,
            seed=seed,
            return_intermediates=return_intermediates,
            guidance_scale=guidance_scale,
            skill=None if skill is None else [skill],
            sampler=sampler,
        )
        probs = (
            {s: float(v) for s, v in zip(self.skills, out["skill_probs"][0])} if out["skill_probs"] is not None else {}
        )
        skill_name = out["skills"][0]
        flows = out["flows_px"][0]
        inter_px = None if out["intermediates_px"] is None else out["intermediates_px"][:, 0]
        timings = {k: v for k, v in out["timings_s"].items()}
        timings["total_s"] = time.perf_counter() - t0
        return GenerationResult(flows, skill_name, probs, inter_px, out["timesteps"], timings)

    @torch.no_grad()
    def sample_batch(
        self,
        rgb: torch.Tensor,
        instructions: list[str],
        boxes_xyxy_px: torch.Tensor,
        box_mask: torch.Tensor,
        keypoints_px,
        *,
        n_samples: int = 1,
        steps: int = 20,
        seed: int = 0,
        return_intermediates: bool = False,
        guidance_scale: float = 1.0,
        skill: list[str] | None = None,
        sampler: str = "ddim",
    ) -> dict:
        """Unchecked batched sampling (the benchmark's; :meth:`generate` checks its inputs first).

        Args:
            rgb: (B, 3, H, W) in [0, 1]. instructions: B strings. boxes_xyxy_px: (B, K, 4);
            box_mask: (B, K). keypoints_px: (B, N, 2) first-frame points. skill: B skill names
            to force, or None (the classifier's choice).

        Returns:
            dict with ``flows_px`` (B, S, T, N, 2), ``skills`` (B names), ``skill_probs``
            (B, Ns) or None, ``intermediates_px`` (steps, B, S, T, N, 2) or None, ``timesteps``,
            ``timings_s``.
        """
        m, dev = self.model, self.device
        B = rgb.shape[0]
        size = m.cfg.image_size
        p1 = normalise_flow(torch.as_tensor(np.asarray(keypoints_px), dtype=torch.float32), size).to(dev)
        p1 = p1.repeat_interleave(n_samples, 0)
        t0 = time.perf_counter()
        enc = m.encoder.encode(
            rgb.to(dev), self.text.encode(instructions).to(dev), boxes_xyxy_px.to(dev), box_mask.to(dev)
        )
        probs, names, skill_idx = None, [""] * B, None
        if enc.skill_logits is not None:
            probs = torch.softmax(enc.skill_logits, -1).cpu().numpy()
            names = list(skill) if skill is not None else [self.skills[int(i)] for i in probs.argmax(-1)]
            skill_idx = torch.tensor([self.skills.index(n) for n in names], device=dev)
        cond, mask = m.condition(enc, skill_idx)
        cond, mask = cond.repeat_interleave(n_samples, 0), mask.repeat_interleave(n_samples, 0)
        guided = guidance_scale != 1.0
        if guided:
            ncond, nmask = m.null_condition(cond, mask)
            cond, mask = torch.cat([ncond, cond]), torch.cat([nmask, mask])
        t1 = time.perf_counter()

        gen = torch.Generator(device="cpu").manual_seed(int(seed))
        z = torch.randn((B * n_samples, *m.cfg.flow_ae.latent_shape), generator=gen).to(dev)
        sched = make_sampler(sampler, self.model.ddpm.config)
        sched.set_timesteps(steps)
        inter = []
        for t in sched.timesteps:
            zin = torch.cat([z, z]) if guided else z
            tt = torch.full((zin.shape[0],), int(t), device=dev, dtype=torch.long)
            eps = m.unet(zin, tt, cond, mask)
            if guided:
                e_u, e_c = eps.chunk(2)
                eps = e_u + guidance_scale * (e_c - e_u)
            z = sched.step(eps, t, z).prev_sample  # DDIM's η defaults to 0
            if return_intermediates:
                inter.append(m.decode(z, p1))
        t2 = time.perf_counter()
        flows = denormalise_flow(m.decode(z, p1), size).cpu().numpy().astype(np.float32)
        flows = flows.reshape(B, n_samples, *flows.shape[1:])
        inter_px = None
        if return_intermediates:
            inter_px = denormalise_flow(torch.stack(inter), size).cpu().numpy().astype(np.float32)
            inter_px = inter_px.reshape(len(inter), B, n_samples, *inter_px.shape[2:])
        t3 = time.perf_counter()
        return {
            "flows_px": flows,
            "skills": names,
            "skill_probs": probs,
            "intermediates_px": inter_px,
            "timesteps": sched.timesteps.cpu().numpy().copy(),
            "timings_s": {"encode_s": t1 - t0, "sample_s": t2 - t1, "decode_s": t3 - t2},
        }
