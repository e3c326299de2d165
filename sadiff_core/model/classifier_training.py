"""Stage 4: the skill classifier retrained on language, not templates.

    sadiff-train-classifier --checkpoint checkpoints/sadiff_flow [--scenes-per-task 40] [--steps 3000]

The classifier reads [mean image token, MiniLM's pooled instruction]. Trained with the
diffusion model on the suite's four or five templates per task, it learned the templates:
"lift the block and lower it into the basket" read as pushing. This stage keeps everything
else of the checkpoint frozen (the image encoder the denoiser also reads, the denoiser, the
autoencoder) and fits the classifier's MLP again on:

- the first camera frame of training scenes (seeds below the evaluation ranges), encoded once
  by the frozen image encoder;
- per scene, requests of its own skill written by the paraphrase generator
  (:mod:`sadiff_core.language.paraphrase`) with the scene's own object phrases (sometimes
  colour-less), and its task's templates, with the typos mended as at inference;
- counterfactual pairs, so that an explicit verb beats the scene's image: the scene's objects
  with a request of another skill, labelled with that skill (pick-and-place, pushing and
  pouring among themselves; the two opening skills with each other's explicit verbs — a
  neutral "open the cabinet's door" keeps the scene's skill);
- the image hidden with the model's ``classifier_image_dropout``.

Only the classifier's weights change; the checkpoint is rewritten with them and its
config.json records this stage under ``record.classifier``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

__all__ = ["ClassifierTrainConfig", "build_examples", "train_classifier", "main"]

MOVING = ("pick_place", "pushing", "pouring")
OPENING = ("slide_opening", "hinge_opening")


@dataclass(frozen=True)
class ClassifierTrainConfig:
    """Attributes:
    scenes_per_task: training scenes per task (seeds 0…n−1 of the train variant).
    own, counterfactual: generated requests per scene of its own skill / of other skills.
    steps, batch_size, lr, weight_decay: the optimiser's. seed: everything random.
    colourless_p: how often a phrase drops its colour.
    """

    scenes_per_task: int = 40
    own: int = 24
    counterfactual: int = 10
    steps: int = 3000
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0
    colourless_p: float = 0.25

    def __post_init__(self) -> None:
        if (
            min(self.scenes_per_task, self.own, self.steps, self.batch_size) < 1
            or self.counterfactual < 0
            or self.lr <= 0
        ):
            raise ValueError("scenes_per_task, own, steps, batch_size must be ≥ 1, counterfactual ≥ 0, lr > 0")


def _phrases(ep, skill: str, rng: np.random.Generator, colourless_p: float) -> dict[str, str]:
    objs = {o.name: o for o in ep.layout.objects}
    names = ep.task.placeholders(ep.layout)

    def say(o):
        return o.category if rng.random() < colourless_p else o.phrase

    if skill in OPENING:
        return {"P": objs[names["part"]].category, "F": say(objs[names["fixture"]])}
    keys = [k for k in ("src", "obj", "tool") if k in names]
    others = [k for k in ("dest", "goal", "area") if k in names]
    return {"O": say(objs[names[keys[0]]]), "D": say(objs[names[others[0]]])}


def build_examples(cfg: ClassifierTrainConfig, skills: tuple[str, ...], progress: bool = True):
    """(rgb images (n, 128, 128, 3) uint8, per example: scene index, text, label index)."""
    from sadiff_core.language.normalize import normalise, scene_vocabulary
    from sadiff_core.language.paraphrase import FRAMES, generate
    from scenes.registry import make_episode, tasks_for_skill
    from scenes.render import RenderConfig

    rng = np.random.default_rng(cfg.seed)
    images, scene_of, texts, labels = [], [], [], []
    jobs = [(t.name, s, seed) for s in skills for t in tasks_for_skill(s) for seed in range(cfg.scenes_per_task)]
    for task, skill, seed in tqdm(jobs, desc="scenes", disable=not progress):
        ep = make_episode(task, seed, "train")
        with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
            images.append(r.observe(ep.data).rgb)
        k = len(images) - 1
        vocab = scene_vocabulary(ep.layout.objects)
        ph = _phrases(ep, skill, rng, cfg.colourless_p)

        def add(text: str, label: str) -> None:
            scene_of.append(k)
            texts.append(normalise(text, vocab))
            labels.append(skills.index(label))

        add(ep.instruction, skill)
        for text, _ in generate(skill, ph, rng, cfg.own):
            add(text, skill)
        pool = [s for s in (MOVING if skill in MOVING else OPENING) if s != skill and s in skills and s in FRAMES]
        for j in range(cfg.counterfactual if pool else 0):
            other = pool[j % len(pool)]
            for text, explicit in generate(other, ph, rng, 1):
                add(text, other if explicit else skill)
    return np.stack(images), np.array(scene_of), texts, np.array(labels)


def train_classifier(checkpoint: Path, cfg: ClassifierTrainConfig, progress: bool = True) -> dict:
    """Retrain the classifier of ``checkpoint`` in place; returns the record written."""
    from sadiff_core.model.checkpoint import load_checkpoint, read_checkpoint_config, save_checkpoint
    from sadiff_core.model.text import get_text_encoder

    torch.manual_seed(cfg.seed)
    model, _ = load_checkpoint(checkpoint)
    meta = read_checkpoint_config(checkpoint)
    skills = tuple(model.cfg.skills)
    enc = model.encoder
    if not model.cfg.uses_skill_tokens:
        raise ValueError(f"{checkpoint} has no skill classifier (the no-skill-tokens ablation)")
    t0 = time.perf_counter()
    images, scene_of, texts, labels = build_examples(cfg, skills, progress)
    with torch.no_grad():
        rgb = torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255.0
        img = torch.cat([enc.image(rgb[i : i + 64]).mean(1) for i in range(0, len(rgb), 64)])
        text = get_text_encoder(model.cfg.encoder.max_text_tokens)
        uniq = sorted(set(texts))
        pooled = torch.cat([text.encode(uniq[i : i + 1024]).pooled for i in range(0, len(uniq), 1024)])
        idx = {t: i for i, t in enumerate(uniq)}
        txt = pooled[[idx[t] for t in texts]]
    t_data = time.perf_counter() - t0
    y = torch.from_numpy(labels)
    si = torch.from_numpy(scene_of)
    head = enc.classifier
    for p in model.parameters():
        p.requires_grad_(False)
    for p in head.parameters():
        p.requires_grad_(True)
    opt = torch.optim.AdamW(head.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(cfg.seed)
    drop = enc.cfg.classifier_image_dropout
    head.train()
    losses = []
    for step in tqdm(range(cfg.steps), desc="classifier", disable=not progress):
        b = torch.randint(len(y), (cfg.batch_size,), generator=gen)
        im = img[si[b]] * (torch.rand(cfg.batch_size, 1, generator=gen) >= drop).float()
        loss = torch.nn.functional.cross_entropy(enc.classify(im, txt[b]), y[b])
        opt.zero_grad()
        loss.backward()
        opt.step()
        for g in opt.param_groups:
            g["lr"] = cfg.lr * 0.5 * (1 + np.cos(np.pi * (step + 1) / cfg.steps))
        losses.append(float(loss))
    head.eval()
    with torch.no_grad():
        acc = float((enc.classify(img[si], txt).argmax(-1) == y).float().mean())
    rec = {
        **meta.get("record", {}),
        "classifier": {
            "config": asdict(cfg),
            "examples": int(len(y)),
            "distinct_texts": len(uniq),
            "scenes": int(len(images)),
            "final_loss": float(np.mean(losses[-100:])),
            "train_accuracy": acc,
            "data_s": round(t_data, 1),
            "train_s": round(time.perf_counter() - t0 - t_data, 1),
            "command": "sadiff-train-classifier " + " ".join(sys.argv[1:]),
        },
    }
    save_checkpoint(checkpoint, model, rec)
    return rec["classifier"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="sadiff-train-classifier", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--checkpoint", type=Path, required=True, help="the checkpoint whose classifier is retrained (in place)"
    )
    for name, default in asdict(ClassifierTrainConfig()).items():
        p.add_argument("--" + name.replace("_", "-"), type=type(default), default=default, dest=name)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    if not (args.checkpoint / "config.json").is_file():
        p.error(f"--checkpoint {args.checkpoint}: no checkpoint there (config.json missing)")
    torch.set_num_threads(args.threads)
    cfg = ClassifierTrainConfig(**{k: getattr(args, k) for k in asdict(ClassifierTrainConfig())})
    rec = train_classifier(args.checkpoint, cfg, progress=not args.no_progress)
    print(json.dumps(rec, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
