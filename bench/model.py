"""The model benchmark (``sadiff-bench model``): skill accuracy, flow error, sampling latency.

On held-out demos (a store generated from seeds the training set never used):

- skill classification accuracy of each model with skill tokens, per skill and overall;
- instruction-guided adaptation (the paper's four pairs): the scene of a demo of skill A with
  an instruction of skill B, written from B's templates with the demo's own object phrases
  (the episode is rebuilt from its seed to get them); accuracy = the classifier picks B;
- flow error against the ground truth — ADE (mean over frames and points of the pixel
  distance) and FDE (the same on the last frame) — for every model and for the zero-motion
  baseline (every point stays where it starts). Every flow starts from the demo's keypoints
  (the grid on the target's first-frame mask, as the studio computes them);
- sampling latency of the full model for DDIM steps 5/10/20/50 at batch 1 and 8;
- the samplers (DDIM, DPM-Solver++) at several step counts, for the full model: ADE, FDE and
  the latency of one plan's sampling (one scene, K = 4 samples), in the same run.
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from sadiff_core.model.checkpoint import load_checkpoint
from sadiff_core.model.counterfactual import adaptation_instruction
from sadiff_core.model.dataset import FlowData
from sadiff_core.model.pipeline import FlowGenerator

__all__ = ["BenchConfig", "run_model_bench", "flow_errors", "ADAPTATION_PAIRS", "format_bench"]

#: The paper's instruction-guided adaptation tasks: (scene's skill, instructed skill).
ADAPTATION_PAIRS = (
    ("pick_place", "pushing"),
    ("pushing", "pick_place"),
    ("pouring", "pick_place"),
    ("pouring", "pushing"),
)


@dataclass(frozen=True)
class BenchConfig:
    """Attributes:
    data: the held-out store. checkpoints: name → checkpoint directory (the first is the full
    model, used for latency). steps: DDIM steps for the flow error. seed: sampling seed.
    batch: demos per sampling batch. latency_steps, latency_batches: the latency grid.
    latency_repeats: timed repeats per cell (after one warm-up). adaptation_per_pair: demos per
    adaptation pair. threads: torch threads (0 = default). sampler_grid: (sampler, steps)
    pairs compared on the full model. plan_samples: K of the sampler rows' plan latency.
    """

    data: str
    checkpoints: tuple[tuple[str, str], ...]
    steps: int = 20
    seed: int = 0
    batch: int = 16
    latency_steps: tuple[int, ...] = (5, 10, 20, 50)
    latency_batches: tuple[int, ...] = (1, 8)
    latency_repeats: int = 3
    adaptation_per_pair: int = 10
    threads: int = 0
    sampler_grid: tuple[tuple[str, int], ...] = (("ddim", 10), ("ddim", 20), ("dpm++", 4), ("dpm++", 5), ("dpm++", 6))
    plan_samples: int = 4


def flow_errors(pred_px: np.ndarray, gt_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-demo ADE and FDE in pixels: pred, gt (n, T, N, 2) → (n,), (n,)."""
    d = np.linalg.norm(pred_px - gt_px, axis=-1)  # (n, T, N)
    return d.mean(axis=(1, 2)), d[:, -1].mean(axis=1)


def _summary(values: np.ndarray, skills: list[str]) -> dict:
    by_skill = defaultdict(list)
    for v, s in zip(values, skills):
        by_skill[s].append(float(v))
    return {"mean": float(np.mean(values)), "per_skill": {s: float(np.mean(v)) for s, v in sorted(by_skill.items())}}


def _latency(gen: FlowGenerator, data: FlowData, cfg: BenchConfig) -> dict:
    out = {}
    for b in cfg.latency_batches:
        idx = np.arange(b) % len(data)
        batch = data.batch(idx, gen.text)
        for steps in cfg.latency_steps:
            args = (
                batch.rgb,
                [data.instructions[i] for i in idx],
                batch.boxes_xyxy_px,
                batch.box_mask,
                data.flow_px[idx, 0],
            )
            gen.sample_batch(*args, steps=steps, seed=0)
            ts = []
            for r in range(cfg.latency_repeats):
                t0 = time.perf_counter()
                gen.sample_batch(*args, steps=steps, seed=r)
                ts.append(time.perf_counter() - t0)
            out[f"steps{steps}_batch{b}_ms"] = round(1000 * float(np.median(ts)), 1)
    return out


def run_model_bench(cfg: BenchConfig, progress: bool = True) -> dict:
    """Run the benchmark; returns the JSON-able result table."""

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    gens = {name: FlowGenerator(load_checkpoint(path)[0]) for name, path in cfg.checkpoints}
    first = next(iter(gens.values()))
    data = FlowData.load(cfg.data, first.skills, first.model.cfg.encoder.max_boxes)
    skill_names = [data.skills[i] for i in data.skill]
    result: dict = {
        "data": {
            "path": cfg.data,
            "demos": len(data),
            "tasks": sorted(set(data.tasks)),
            "seeds": [int(data.seeds.min()), int(data.seeds.max())],
        },
        "sampling": {"ddim_steps": cfg.steps, "seed": cfg.seed, "n_samples": 1},
        "models": {},
    }

    zero = np.repeat(data.flow_px[:, :1], data.flow_px.shape[1], axis=1)
    ade0, fde0 = flow_errors(zero, data.flow_px)
    result["zero_motion"] = {"ade_px": _summary(ade0, skill_names), "fde_px": _summary(fde0, skill_names)}

    for name, gen in gens.items():
        ade, fde, correct = _flow_errors_of(gen, data, skill_names, cfg, "ddim", cfg.steps, progress, name)
        entry = {
            "ablation": gen.model.cfg.ablation,
            "ade_px": _summary(ade, skill_names),
            "fde_px": _summary(fde, skill_names),
        }
        if correct:
            entry["skill_accuracy"] = _summary(np.array(correct, float), skill_names)
            entry["adaptation"] = _adaptation(gen, data, skill_names, cfg)
        result["models"][name] = entry
    result["latency_ms"] = _latency(first, data, cfg)
    result["latency_ms"]["threads"] = torch.get_num_threads()
    result["samplers"] = _samplers(first, data, skill_names, cfg, progress)
    return result


def _flow_errors_of(gen, data, skill_names, cfg, sampler: str, steps: int, progress: bool, label: str):
    """Per-demo ADE, FDE (one sample each, the benchmark's seeds) and the skill read right."""
    from tqdm import tqdm

    preds, correct = [], []
    for lo in tqdm(range(0, len(data), cfg.batch), desc=f"flows {label}", disable=not progress):
        idx = np.arange(lo, min(lo + cfg.batch, len(data)))
        b = data.batch(idx, gen.text)
        out = gen.sample_batch(
            b.rgb,
            [data.instructions[i] for i in idx],
            b.boxes_xyxy_px,
            b.box_mask,
            data.flow_px[idx, 0],
            steps=steps,
            seed=cfg.seed + lo,
            sampler=sampler,
        )
        preds.append(out["flows_px"][:, 0])
        if out["skill_probs"] is not None:
            correct += [gen.skills[int(np.argmax(p))] == skill_names[i] for p, i in zip(out["skill_probs"], idx)]
    ade, fde = flow_errors(np.concatenate(preds), data.flow_px)
    return ade, fde, correct


def _samplers(gen, data, skill_names, cfg, progress: bool) -> dict:
    """Each (sampler, steps) of ``cfg.sampler_grid``: ADE, FDE and one plan's sampling latency."""
    out = {}
    b = data.batch(np.arange(1), gen.text)
    args = (b.rgb, [data.instructions[0]], b.boxes_xyxy_px, b.box_mask, data.flow_px[:1, 0])
    for sampler, steps in cfg.sampler_grid:
        ade, fde, _ = _flow_errors_of(gen, data, skill_names, cfg, sampler, steps, progress, f"{sampler} {steps}")
        gen.sample_batch(*args, n_samples=cfg.plan_samples, steps=steps, sampler=sampler)
        ts = []
        for r in range(cfg.latency_repeats):
            t0 = time.perf_counter()
            gen.sample_batch(*args, n_samples=cfg.plan_samples, steps=steps, seed=r, sampler=sampler)
            ts.append(time.perf_counter() - t0)
        out[f"{sampler} {steps}"] = {
            "sampler": sampler,
            "steps": steps,
            "ade_px": _summary(ade, skill_names),
            "fde_px": _summary(fde, skill_names),
            "plan_sampling_ms": round(1000 * float(np.median(ts)), 1),
            "plan_samples": cfg.plan_samples,
        }
    return out


def _adaptation(gen: FlowGenerator, data: FlowData, skill_names: list[str], cfg: BenchConfig) -> dict:
    pairs = {}
    for src, dst in ADAPTATION_PAIRS:
        idx = [i for i, s in enumerate(skill_names) if s == src][: cfg.adaptation_per_pair]
        if not idx:
            continue
        texts = [adaptation_instruction(data.tasks[i], int(data.seeds[i]), "train", dst) for i in idx]
        b = data.batch(np.array(idx), gen.text)
        enc = gen.model.encoder.encode(b.rgb, gen.text.encode(texts), b.boxes_xyxy_px, b.box_mask)
        pred = enc.skill_logits.argmax(-1).numpy()
        acc = float(np.mean([gen.skills[p] == dst for p in pred]))
        pairs[f"{src}->{dst}"] = {"accuracy": acc, "demos": len(idx), "example": texts[0]}
    pairs["mean"] = float(np.mean([v["accuracy"] for v in pairs.values()])) if pairs else float("nan")
    return pairs


def format_bench(r: dict) -> str:
    """The result as Markdown tables."""
    lines = [
        f"held-out demos: {r['data']['demos']} ({len(r['data']['tasks'])} tasks, seeds {r['data']['seeds'][0]}–{r['data']['seeds'][1]}); "
        f"DDIM {r['sampling']['ddim_steps']} steps, 1 sample",
        "",
        "| model | skill acc. | adaptation acc. | ADE px | FDE px |",
        "|---|---|---|---|---|",
    ]
    for name, e in r["models"].items():
        acc = f"{e['skill_accuracy']['mean']:.3f}" if "skill_accuracy" in e else "—"
        ada = f"{e['adaptation']['mean']:.3f}" if "adaptation" in e else "—"
        lines.append(f"| {name} | {acc} | {ada} | {e['ade_px']['mean']:.2f} | {e['fde_px']['mean']:.2f} |")
    z = r["zero_motion"]
    lines.append(f"| zero motion | — | — | {z['ade_px']['mean']:.2f} | {z['fde_px']['mean']:.2f} |")
    lat = r["latency_ms"]
    batches = sorted({int(k.split("batch")[1].split("_")[0]) for k in lat if "batch" in k})
    steps = sorted({int(k.split("steps")[1].split("_")[0]) for k in lat if "steps" in k})
    lines += ["", "| DDIM steps | " + " | ".join(f"batch {b}" for b in batches) + " |", "|---|" + "---|" * len(batches)]
    for s in steps:
        lines.append(f"| {s} | " + " | ".join(f"{lat[f'steps{s}_batch{b}_ms']:.0f} ms" for b in batches) + " |")
    if r.get("samplers"):
        k = next(iter(r["samplers"].values()))["plan_samples"]
        lines += [
            "",
            f"| sampler, steps (full model) | ADE px | FDE px | one plan's sampling (K = {k}) |",
            "|---|---|---|---|",
        ]
        for name, e in r["samplers"].items():
            lines.append(
                f"| {name} | {e['ade_px']['mean']:.2f} | {e['fde_px']['mean']:.2f} | {e['plan_sampling_ms']:.0f} ms |"
            )
    return "\n".join(lines)


def write_json(result: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(path)
