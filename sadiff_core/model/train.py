"""Training: the flow autoencoder first, then its decoder alone, then the skill-aware denoiser.

Stages (the paper's recipe with SD's VAE, scaled to a 2-core CPU):

1. ``ae``: the flow autoencoder on the dataset's flows (reconstruction + small KL).
2. ``decoder``: encoder frozen, decoder fine-tuned on latents perturbed by Gaussian noise
   (``latent_noise`` × the latent std), so it decodes the slightly-off latents a sampler gives.
   The latent scale (1 / std of the latent means) is fixed here.
3. ``diffusion``: the skill-aware encoder, denoiser and heads on the frozen autoencoder's
   latents (precomputed once), loss MSE + ω1·CE + ω2·contrastive; an EMA of the weights is the
   exported model.

Everything is seeded; a run writes ``<out>/log.jsonl`` (one JSON object per logged step),
``<out>/loss.png``, periodic resumable state in ``<out>/resume/`` (safetensors + JSON, no
pickles), and the final checkpoint in ``<out>/`` (see :mod:`sadiff_core.model.checkpoint`).
Rerunning the same command resumes from the last saved state.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from sadiff_core.model.checkpoint import load_checkpoint, save_checkpoint
from sadiff_core.model.config import (
    ABLATIONS,
    SKILL_PROMPTS,
    ConfigError,
    EncoderConfig,
    FlowAEConfig,
    ModelConfig,
    UNetConfig,
)
from sadiff_core.model.counterfactual import SwapBank
from sadiff_core.model.dataset import FlowData
from sadiff_core.model.flow_ae import normalise_flow
from sadiff_core.model.sadiff import FlowBatch, LossWeights, SADiffModel
from sadiff_core.model.text import get_text_encoder

__all__ = ["TrainConfig", "train", "model_preset", "PRESETS", "plot_log"]

PRESETS = ("default", "tiny")


def model_preset(name: str, ablation: str = "none") -> ModelConfig:
    """``default``: the shipped model (4.8 M parameters; trained in 41 min on 2 CPU cores);
    ``tiny``: a few thousand parameters per part, for tests."""
    if name == "default":
        return ModelConfig(ablation=ablation)
    if name == "tiny":
        return ModelConfig(
            ablation=ablation,
            encoder=EncoderConfig(dim=32, heads=2, image_channels=(8, 16, 32), classifier_hidden=32),
            flow_ae=FlowAEConfig(hidden=128, blocks=1, latent_channels=4, latent_slots=4),
            unet=UNetConfig(channels=(16, 32), attention_levels=(1,), heads=2, time_dim=32, groups=4),
        )
    raise ConfigError(f"unknown model preset {name!r}; accepted: {', '.join(PRESETS)}")


@dataclass(frozen=True)
class TrainConfig:
    """One training run.

    Attributes:
        data: the ``sadiff-data generate`` store to train on.
        out: the run directory (checkpoint, logs, resume state).
        ablation: ``none``, ``no-skill-tokens`` or ``no-contrastive``.
        preset: model size (``default`` or ``tiny``).
        ae_from: a checkpoint whose trained flow autoencoder (and latent scale) to reuse,
            skipping stages 1–2 (the ablations reuse the full model's, so they differ from it
            only where the ablation says).
        ae_steps, decoder_steps, steps: optimiser steps of the three stages.
        batch_size: demos per step. lr: peak learning rate of stage 3 (cosine decay after
            ``warmup`` steps); ae_lr: of stages 1–2. weight_decay: AdamW's. grad_clip: max norm.
        latent_noise: decoder fine-tuning noise, in latent standard deviations.
        ema_decay: EMA of stage-3 weights (the exported model).
        omega_ce, omega_contrastive, tau, contrastive_samples: the loss weights ω1, ω2, the
            contrastive temperature τ and how many samples per batch the contrastive term uses.
        instruction_swap: weight (relative to the CE) of the classifier's CE on
            instruction-swapped pairs, which teaches it to follow the instruction over the
            scene (0 = off; see :mod:`sadiff_core.model.skill_encoder`).
        seed: seeds torch and the batch order.
        log_every, checkpoint_every: steps between log lines and between resume states.
        threads: torch CPU threads (0 = torch's default). device: ``cpu`` or ``cuda``.
        tasks: train on these tasks only (None = all in the store). max_demos: cap (None = all).
        prediction_type: the denoiser's target, ``epsilon`` or ``v_prediction`` (see
            :class:`~sadiff_core.model.config.DiffusionConfig`).
    """

    data: str
    out: str
    ablation: str = "none"
    preset: str = "default"
    ae_from: str | None = None
    ae_steps: int = 1500
    decoder_steps: int = 300
    steps: int = 3000
    batch_size: int = 32
    lr: float = 4e-4
    ae_lr: float = 1e-3
    weight_decay: float = 0.01
    warmup: int = 200
    grad_clip: float = 1.0
    latent_noise: float = 0.05
    ema_decay: float = 0.999
    omega_ce: float = 0.01
    omega_contrastive: float = 0.02
    tau: float = 0.1
    contrastive_samples: int = 4
    instruction_swap: float = 1.0
    seed: int = 0
    log_every: int = 25
    checkpoint_every: int = 500
    threads: int = 0
    device: str = "cpu"
    tasks: tuple[str, ...] | None = None
    max_demos: int | None = None
    prediction_type: str = "v_prediction"

    def __post_init__(self) -> None:
        if self.ablation not in ABLATIONS:
            raise ConfigError(f"ablation {self.ablation!r}; accepted: {', '.join(ABLATIONS)}")
        if self.preset not in PRESETS:
            raise ConfigError(f"preset {self.preset!r}; accepted: {', '.join(PRESETS)}")
        for name in ("ae_steps", "decoder_steps", "steps", "warmup", "threads"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be ≥ 0, got {getattr(self, name)}")
        for name in ("batch_size", "log_every", "checkpoint_every", "contrastive_samples"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be ≥ 1, got {getattr(self, name)}")
        for name in ("lr", "ae_lr", "tau"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ConfigError(f"ema_decay must lie in [0, 1), got {self.ema_decay}")
        if (
            min(self.omega_ce, self.omega_contrastive, self.instruction_swap, self.latent_noise, self.weight_decay) < 0
            or self.grad_clip <= 0
        ):
            raise ConfigError(
                "omega_ce, omega_contrastive, instruction_swap, latent_noise and weight_decay must be ≥ 0, grad_clip > 0"
            )
        if self.device not in ("cpu", "cuda"):
            raise ConfigError(f"device must be cpu or cuda, got {self.device!r}")
        if self.max_demos is not None and self.max_demos < 1:
            raise ConfigError(f"max_demos must be ≥ 1 or None, got {self.max_demos}")
        if not Path(self.data).is_dir():
            raise ConfigError(f"data {self.data!r} is not a directory: give a store written by `sadiff-data generate`")

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        names = {f.name for f in fields(cls)}
        bad = sorted(set(d) - names)
        if bad:
            raise ConfigError(f"unknown training config keys {bad}; accepted: {', '.join(sorted(names))}")
        d = dict(d)
        if d.get("tasks") is not None:
            d["tasks"] = tuple(d["tasks"])
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)


# --------------------------------------------------------------------- helpers
def _machine() -> dict:
    info = {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
    }
    if torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name(0)
    return info


def _git_commit() -> str | None:
    try:
        return (
            subprocess.run(
                ["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=5
            ).stdout.strip()
            or None
        )
    except (OSError, subprocess.SubprocessError):
        return None


def _lr_at(step: int, total: int, peak: float, warmup: int) -> float:
    if step < warmup:
        return peak * (step + 1) / warmup
    p = (step - warmup) / max(1, total - warmup)
    return peak * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, p))))


class _Batches:
    """Seeded epoch permutations; state = (epoch, position) so a resumed run continues the order."""

    def __init__(self, n: int, batch: int, seed: int) -> None:
        self.n, self.batch, self.seed = n, batch, seed
        self.epoch, self.pos = 0, 0
        self._perm = self._make()

    def _make(self) -> np.ndarray:
        return np.random.default_rng([self.seed, self.epoch]).permutation(self.n)

    def next(self) -> np.ndarray:
        if self.n <= self.batch:
            idx = np.random.default_rng([self.seed, self.epoch]).choice(self.n, self.batch, replace=True)
            self.epoch += 1
            return idx
        if self.pos + self.batch > self.n:
            self.epoch, self.pos = self.epoch + 1, 0
            self._perm = self._make()
        idx = self._perm[self.pos : self.pos + self.batch]
        self.pos += self.batch
        return idx

    def state(self) -> dict:
        return {"epoch": self.epoch, "pos": self.pos}

    def load(self, s: dict) -> None:
        self.epoch, self.pos = int(s["epoch"]), int(s["pos"])
        self._perm = self._make()


def _optim_tensors(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"opt.{pid}.{k}"] = v.detach().cpu().contiguous()
            else:
                scalars[f"{pid}.{k}"] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def _load_optim(opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict) -> None:
    state: dict = {}
    for key, v in tensors.items():
        if key.startswith("opt."):
            _, pid, k = key.split(".", 2)
            state.setdefault(int(pid), {})[k] = v
    for key, v in meta["scalars"].items():
        pid, k = key.split(".", 1)
        state.setdefault(int(pid), {})[k] = v
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


def plot_log(log_path: Path, png_path: Path) -> None:
    """Loss curves of every logged term, one panel per stage."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in log_path.read_text().splitlines() if line.strip()]
    stages = [s for s in ("ae", "decoder", "diffusion") if any(r["stage"] == s for r in rows)]
    if not stages:
        return
    fig, axes = plt.subplots(1, len(stages), figsize=(5 * len(stages), 3.6), squeeze=False)
    for ax, stage in zip(axes[0], stages):
        rs = [r for r in rows if r["stage"] == stage]
        keys = [k for k in rs[-1] if k not in ("stage", "step", "lr", "time_s", "skill_acc")]
        for k in keys:
            ax.plot([r["step"] for r in rs if k in r], [r[k] for r in rs if k in r], label=k)
        ax.set_yscale("log")
        ax.set_title(f"stage {stage}")
        ax.set_xlabel("step")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = png_path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(png_path)


# --------------------------------------------------------------------- training
class _Run:
    def __init__(self, cfg: TrainConfig, progress: bool) -> None:
        self.cfg, self.progress = cfg, progress
        self.out = Path(cfg.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.dev = torch.device(cfg.device)
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.text = get_text_encoder()
        mcfg = model_preset(cfg.preset, cfg.ablation)
        mcfg = dataclasses.replace(
            mcfg, diffusion=dataclasses.replace(mcfg.diffusion, prediction_type=cfg.prediction_type)
        )
        from sadiff_core.data.store import DemoStore

        self.store_info = DemoStore.open(cfg.data).info
        store_skills = self.store_info.get("skill_names")  # None: an older store that does not say
        if store_skills and tuple(store_skills) != mcfg.skills:  # another suite's skills (Meta-World's)
            mcfg = dataclasses.replace(mcfg, skills=tuple(store_skills))
        self.data = FlowData.load(cfg.data, mcfg.skills, mcfg.encoder.max_boxes, list(cfg.tasks) if cfg.tasks else None)
        if cfg.max_demos is not None and cfg.max_demos < len(self.data):
            self.data = self.data.subset(
                np.sort(np.random.default_rng(cfg.seed).choice(len(self.data), cfg.max_demos, replace=False))
            )
        if tuple(self.data.image_size) != tuple(mcfg.image_size):
            mcfg = dataclasses.replace(
                mcfg, encoder=dataclasses.replace(mcfg.encoder, image_size=tuple(self.data.image_size))
            )
        T, N = self.data.flow_px.shape[1:3]
        if (T, N) != (mcfg.flow_ae.frames, mcfg.flow_ae.points):
            mcfg = dataclasses.replace(mcfg, flow_ae=dataclasses.replace(mcfg.flow_ae, frames=int(T), points=int(N)))
        bank = self.text.sentence([SKILL_PROMPTS[s] for s in mcfg.skills])
        self.model = SADiffModel(mcfg, bank).to(self.dev)
        self.log_path = self.out / "log.jsonl"
        self.state = {"stage": "ae", "step": 0, "stage_time_s": {}, "batches": None}
        self.resume_dir = self.out / "resume"
        self.ema: SADiffModel | None = None
        self.flows01 = normalise_flow(torch.from_numpy(self.data.flow_px), self.data.image_size)
        self.z0: torch.Tensor | None = None

    # ---------------------------------------------------------------- state
    def _save_resume(self, opt: torch.optim.Optimizer | None, batches: _Batches) -> None:
        tmp = self.out / ".resume.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        tensors = {f"model.{k}": v.detach().cpu().contiguous() for k, v in self.model.state_dict().items()}
        if self.ema is not None:
            tensors.update({f"ema.{k}": v.detach().cpu().contiguous() for k, v in self.ema.state_dict().items()})
        meta = {
            "state": {**self.state, "batches": batches.state()},
            "model": self.model.cfg.to_dict(),
            "rng_torch": torch.get_rng_state().tolist(),
        }
        if opt is not None:
            ot, om = _optim_tensors(opt)
            tensors.update(ot)
            meta["optim"] = om
        save_file(tensors, str(tmp / "state.safetensors"))
        (tmp / "state.json").write_text(json.dumps(meta))
        shutil.rmtree(self.resume_dir, ignore_errors=True)
        tmp.rename(self.resume_dir)

    def _load_resume(self) -> tuple[dict[str, torch.Tensor], dict] | None:
        if not (self.resume_dir / "state.json").is_file():
            return None
        meta = json.loads((self.resume_dir / "state.json").read_text())
        saved = meta["model"]
        fresh = json.loads(json.dumps(self.model.cfg.to_dict()))
        if {k: v for k, v in saved.items() if k != "latent_scale"} != {
            k: v for k, v in fresh.items() if k != "latent_scale"
        }:
            raise ConfigError(
                f"{self.out} holds a run of another model config; pick another --out or delete {self.resume_dir}"
            )
        tensors = load_file(str(self.resume_dir / "state.safetensors"))
        self.model.cfg = ModelConfig.from_dict(saved)
        self.model.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
        if any(k.startswith("ema.") for k in tensors):
            self.ema = copy.deepcopy(self.model)
            self.ema.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("ema.")})
        torch.set_rng_state(torch.tensor(meta["rng_torch"], dtype=torch.uint8))
        self.state = meta["state"]
        return tensors, meta

    def _log(self, row: dict) -> None:
        with self.log_path.open("a") as f:
            f.write(json.dumps(row) + "\n")

    # ---------------------------------------------------------------- stages
    def _loop(self, stage: str, steps: int, params, lr: float, warmup: int, step_fn, resume) -> None:
        """Generic optimiser loop with logging, resume states and a progress bar."""
        cfg = self.cfg
        # fused: one kernel for all parameters (≈ 10× faster a step than the per-tensor loop on CPU).
        opt = torch.optim.AdamW(params, lr=lr, weight_decay=cfg.weight_decay, fused=True)
        batches = _Batches(len(self.data), cfg.batch_size, cfg.seed + {"ae": 0, "decoder": 1, "diffusion": 2}[stage])
        start = 0
        if resume is not None and self.state["stage"] == stage:
            tensors, meta = resume
            if "optim" in meta:
                _load_optim(opt, tensors, meta["optim"])
            batches.load(self.state["batches"])
            start = int(self.state["step"])
        self.state.update(stage=stage)
        t_start = time.perf_counter() - float(self.state["stage_time_s"].get(stage, 0.0))
        bar = tqdm(
            range(start, steps), desc=stage, disable=not self.progress, initial=start, total=steps, dynamic_ncols=True
        )
        for step in bar:
            for g in opt.param_groups:
                g["lr"] = _lr_at(step, steps, lr, warmup)
            idx = batches.next()
            loss, logs = step_fn(idx)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_([p for g in opt.param_groups for p in g["params"]], cfg.grad_clip)
            opt.step()
            if stage == "diffusion":
                self._ema_update(step)
            if (step + 1) % cfg.log_every == 0 or step + 1 == steps:
                row = {
                    "stage": stage,
                    "step": step + 1,
                    "lr": opt.param_groups[0]["lr"],
                    "time_s": round(time.perf_counter() - t_start, 2),
                    **{k: round(v, 6) for k, v in logs.items()},
                }
                self._log(row)
                bar.set_postfix({k: f"{v:.4g}" for k, v in logs.items() if k in ("loss", "ae_mse", "mse", "skill_acc")})
            if (step + 1) % cfg.checkpoint_every == 0 and step + 1 < steps:
                self.state.update(step=step + 1)
                self.state["stage_time_s"][stage] = time.perf_counter() - t_start
                self._save_resume(opt, batches)
                plot_log(self.log_path, self.out / "loss.png")
        bar.close()
        self.state["stage_time_s"][stage] = time.perf_counter() - t_start
        self.state.update(step=0)

    def _ema_update(self, step: int) -> None:
        decay = min(self.cfg.ema_decay, (1 + step) / (10 + step))
        pairs = getattr(self, "_ema_pairs", None)
        if pairs is None or pairs[0] is not self.ema:
            # The tensors listed once: walking the modules for them each step took a tenth of a
            # tiny model's step, and one foreach kernel replaces a lerp per tensor.
            pairs = (self.ema, list(self.ema.parameters()), list(self.model.parameters()),
                     list(self.ema.buffers()), list(self.model.buffers()))  # fmt: skip
            self._ema_pairs = pairs
        _, pe, pm, be, bm = pairs
        with torch.no_grad():
            torch._foreach_lerp_(pe, pm, 1.0 - decay)
            for b_ema, b_model in zip(be, bm):
                b_ema.copy_(b_model)

    def _ae_step(self, idx):
        return self.model.flow_ae.loss(self.flows01[idx].to(self.dev))

    def _decoder_step(self, idx):
        ae = self.model.flow_ae
        with torch.no_grad():
            mean, _ = ae.encode(self.flows01[idx].to(self.dev))
            z = mean + self.cfg.latent_noise * self._latent_std * torch.randn_like(mean)
        rec = ae.decode(z, self.flows01[idx, 0].to(self.dev))
        mse = torch.mean((rec - self.flows01[idx].to(self.dev)) ** 2)
        return mse, {"dec_mse": mse.item()}

    @torch.no_grad()
    def _encode_all(self) -> torch.Tensor:
        ae = self.model.flow_ae.eval()
        zs = [ae.encode(self.flows01[i : i + 256].to(self.dev))[0] for i in range(0, len(self.data), 256)]
        return torch.cat(zs)

    def _diffusion_step(self, idx):
        batch: FlowBatch = self.data.batch(idx, self.text, self.dev)
        if self.swaps is not None:
            # Drawn from torch's generator, whose state the resume files keep.
            rng = np.random.default_rng(int(torch.randint(0, 2**31 - 1, (1,))))
            texts, skill, valid = self.swaps.sample(idx, rng)
            if valid.any():
                batch.swap_text = self.text.encode([t for t, ok in zip(texts, valid) if ok]).to(self.dev)
                batch.swap_skill = torch.from_numpy(skill[valid]).to(self.dev)
                batch.swap_valid = torch.from_numpy(valid).to(self.dev)
        return self.model.loss(batch, self._weights, z0=self.z0[idx].to(self.dev))

    def _write_instruction_bank(self) -> None:
        """The scope model's bank beside the checkpoint: the instruction templates the store
        recorded for the model's skills (:mod:`sadiff_core.language.scope`)."""
        from sadiff_core.language.scope import INSTRUCTIONS_FILE, save_instruction_bank

        skills = self.ema.cfg.skills
        templates = self.store_info.get("instruction_templates")  # None: an older store
        if not skills:
            return
        if templates is None:
            print(
                f"sadiff-train: {self.cfg.data} records no instruction templates (an older store); write the "
                f"scope model's bank with `sadiff-data instructions --checkpoint {self.out}`",
                file=sys.stderr,
            )
            return
        save_instruction_bank(Path(self.out) / INSTRUCTIONS_FILE, {s: templates[s] for s in skills if s in templates})

    def run(self) -> Path:
        cfg = self.cfg
        resume = self._load_resume()
        t_all = time.perf_counter()
        m = self.model
        if cfg.ae_from and (resume is None or self.state["stage"] == "ae"):
            src, _ = load_checkpoint(cfg.ae_from, self.dev)
            if src.cfg.flow_ae != m.cfg.flow_ae:
                raise ConfigError(f"ae_from {cfg.ae_from}: its flow autoencoder config differs from this run's")
            m.flow_ae.load_state_dict(src.flow_ae.state_dict())
            m.cfg = dataclasses.replace(m.cfg, latent_scale=src.cfg.latent_scale)
            self.state.update(stage="diffusion", step=0)
        if self.state["stage"] == "ae":
            m.flow_ae.train()
            self._loop(
                "ae",
                cfg.ae_steps,
                m.flow_ae.parameters(),
                cfg.ae_lr,
                min(cfg.warmup, cfg.ae_steps),
                self._ae_step,
                resume,
            )
            self.state.update(stage="decoder", step=0)
            resume = None
        if self.state["stage"] == "decoder":
            z = self._encode_all()
            self._latent_std = float(z.std())
            m.flow_ae.train()
            for mod in m.flow_ae.encoder_modules():
                mod.requires_grad_(False)
            dec_params = [p for mod in m.flow_ae.decoder_modules() for p in mod.parameters()]
            self._loop("decoder", cfg.decoder_steps, dec_params, cfg.ae_lr * 0.3, 0, self._decoder_step, resume)
            m.cfg = dataclasses.replace(m.cfg, latent_scale=1.0 / max(self._latent_std, 1e-6))
            self.state.update(stage="diffusion", step=0)
            resume = None
        # Stage 3: the autoencoder is frozen from here on.
        m.flow_ae.eval().requires_grad_(False)
        self.z0 = self._encode_all() * m.cfg.latent_scale
        self._weights = LossWeights(
            cfg.omega_ce, cfg.omega_contrastive, cfg.tau, cfg.contrastive_samples, cfg.instruction_swap
        )
        self.swaps = None
        # The instruction swap rebuilds the suite's scenes to name their objects; another suite's
        # store (Meta-World's) trains without it.
        if cfg.instruction_swap > 0 and m.cfg.uses_skill_tokens and self.store_info.get("suite") is None:
            self.swaps = SwapBank.build(self.data.tasks, self.data.seeds, self.data.skill, m.cfg.skills)
        # The text encoder is frozen: every instruction the stage can draw, encoded once up front.
        self.text.warm(list(self.data.instructions) + (self.swaps.texts() if self.swaps is not None else []))
        if self.ema is None:
            self.ema = copy.deepcopy(m)
        self.ema.cfg = m.cfg
        m.train()
        m.flow_ae.eval()
        params = [p for n, p in m.named_parameters() if not n.startswith("flow_ae.")]
        self._loop("diffusion", cfg.steps, params, cfg.lr, cfg.warmup, self._diffusion_step, resume)
        self.ema.cfg = m.cfg
        self.ema.eval()
        plot_log(self.log_path, self.out / "loss.png")
        rows = [json.loads(line) for line in self.log_path.read_text().splitlines() if line.strip()]
        last = {s: next((r for r in reversed(rows) if r["stage"] == s), None) for s in ("ae", "decoder", "diffusion")}
        record = {
            "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
            "train_config": cfg.to_dict(),
            "data": {"path": str(cfg.data), "demos": len(self.data), "tasks": sorted(set(self.data.tasks))},
            "stage_time_s": {k: round(v, 1) for k, v in self.state["stage_time_s"].items()},
            "wall_time_s_this_process": round(time.perf_counter() - t_all, 1),
            "final_logs": last,
            "machine": _machine(),
            "git_commit": _git_commit(),
            "parameters": sum(p.numel() for p in self.ema.parameters()),
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        save_checkpoint(self.out, self.ema, record)
        self._write_instruction_bank()
        shutil.rmtree(self.resume_dir, ignore_errors=True)
        return self.out


def train(cfg: TrainConfig, progress: bool = True) -> Path:
    """Run (or resume) a training run; returns the checkpoint directory (``cfg.out``)."""
    return _Run(cfg, progress).run()
