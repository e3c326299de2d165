"""Stage 4: the skill classifier retrained on language, not templates.

    sadiff-train-classifier --checkpoint checkpoints/sadiff_flow [--scenes-per-task 40] [--steps 3000]

The classifier reads [mean image token, MiniLM's pooled instruction] (and with ``--box``, the
default, the image tokens under the target's box too). Trained with the
diffusion model on the suite's four or five templates per task, it learned the templates:
"lift the block and lower it into the basket" read as pushing. This stage keeps everything
else of the checkpoint frozen (the image encoder the denoiser also reads, the denoiser, the
autoencoder) and fits the classifier's MLP again on:

- the first camera frame of training scenes (seeds below the evaluation ranges), and
  ``looks`` copies of it on random tables under random light
  (:mod:`sadiff_core.model.look_augment`), each encoded once by the frozen image encoder;
  each example reads one of its scene's copies at random;
- per scene, requests of its own skill written by the paraphrase generator
  (:mod:`sadiff_core.language.paraphrase`) with the scene's own object phrases (sometimes
  colour-less), and its task's templates, with the typos mended as at inference;
- counterfactual pairs, so that an explicit verb beats the scene's image: the scene's objects
  with a request of another skill, labelled with that skill (pick-and-place, pushing and
  pouring among themselves; the two opening skills with each other's verbs). A request that
  says where but not how ("open the cabinet's door", "move the puck to the target") keeps the
  scene's skill (:func:`~sadiff_core.language.paraphrase.label_for`);
- the image hidden with the model's ``classifier_image_dropout``.

Only the classifier's weights change (with ``--box`` on a checkpoint whose classifier did not
read the box, its first layer is made anew, wider by the box's token); the checkpoint is
rewritten with them and its config.json records this stage under ``record.classifier``.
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
    looks: randomised copies of each scene's image (0: the render alone).
    box: the classifier reads the target box's image tokens (``EncoderConfig.classifier_reads_box``).
    members: MLPs in the classifier's ensemble (``EncoderConfig.classifier_members``), each
        fitted from its own initialisation and batches (seed + its index).
    workers: processes rendering the scenes (1: in this process); the examples do not depend on it.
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
    looks: int = 4
    box: bool = True
    members: int = 4
    workers: int = 2

    def __post_init__(self) -> None:
        if (
            min(self.scenes_per_task, self.own, self.steps, self.batch_size) < 1
            or min(self.counterfactual, self.looks) < 0
            or self.lr <= 0
            or not 1 <= self.members <= 16
            or self.workers < 1
        ):
            raise ValueError(
                "scenes_per_task, own, steps, batch_size, workers must be ≥ 1, counterfactual and looks ≥ 0, "
                "lr > 0, members in 1…16"
            )


def _target_name(ep, skill: str) -> str:
    """The scene object the skill moves: the part to open, or the source, object or tool."""
    names = ep.task.placeholders(ep.layout)
    return names["part" if skill in OPENING else next(k for k in ("src", "obj", "tool") if k in names)]


def _phrases(ep, skill: str, rng: np.random.Generator, colourless_p: float) -> dict[str, str]:
    """The scene's object phrases for the generator's frames: a goal marker or a stain by any of
    its nouns (as the suite's own instructions name them), anything else by its category or,
    now and then, a synonym ("cupboard", "trunk"); sometimes without the colour."""
    objs = {o.name: o for o in ep.layout.objects}
    names = ep.task.placeholders(ep.layout)
    target = objs[_target_name(ep, skill)]

    def noun(o, drawn: bool) -> str:
        nouns = (o.category, *o.synonyms)
        if drawn or rng.random() < 0.3:
            return nouns[int(rng.integers(len(nouns)))]
        return o.category

    def say(o, drawn: bool = False) -> str:
        n = noun(o, drawn)
        return n if rng.random() < colourless_p or not o.colour else f"{o.colour} {n}"

    if skill in OPENING:
        return {"P": noun(target, False), "F": say(objs[names["fixture"]])}
    other = next(k for k in ("dest", "goal", "area") if k in names)
    return {"O": say(target), "D": say(objs[names[other]], drawn=other in ("goal", "area"))}


def scene_requests(
    ep, skill: str, skills: tuple[str, ...], cfg: ClassifierTrainConfig, rng: np.random.Generator
) -> list[tuple[str, str]]:
    """A training scene's requests, (text, skill it asks for), typos mended as at inference:
    its task's template, ``cfg.own`` of its own skill, ``cfg.counterfactual`` of the others
    (:func:`~sadiff_core.language.paraphrase.label_for` labels those that say where, not how)."""
    from sadiff_core.language.normalize import normalise, scene_vocabulary
    from sadiff_core.language.paraphrase import FRAMES, generate, label_for

    vocab = scene_vocabulary(ep.layout.objects)
    ph = _phrases(ep, skill, rng, cfg.colourless_p)
    out = [(ep.instruction, skill)] + [(text, skill) for text, _ in generate(skill, ph, rng, cfg.own)]
    pool = [s for s in (MOVING if skill in MOVING else OPENING) if s != skill and s in skills and s in FRAMES]
    for j in range(cfg.counterfactual if pool else 0):
        other = pool[j % len(pool)]
        out += [(text, label_for(other, explicit, skill)) for text, explicit in generate(other, ph, rng, 1)]
    return [(normalise(text, vocab), label) for text, label in out]


def build_examples(
    cfg: ClassifierTrainConfig,
    skills: tuple[str, ...],
    progress: bool = True,
    image_size: tuple[int, int] = (128, 128),
):
    """Per scene: images (n, 1 + looks, H, W, 3) uint8 at ``image_size`` (H, W) (the render, then its randomised
    copies) and the target's box (n, 4) px; per example: scene index, text, label index."""
    from sadiff_core.data.generate import spawn_pool
    from sadiff_core.model.look_augment import randomise_look, table_mask
    from sadiff_core.perception.boxes import boxes_from_segmentation
    from scenes.registry import make_episode, tasks_for_skill

    rng = np.random.default_rng(cfg.seed)
    look_rng = np.random.default_rng([cfg.seed, 1])
    images, target_boxes, scene_of, texts, labels = [], [], [], [], []
    jobs = [(t.name, s, seed) for s in skills for t in tasks_for_skill(s) for seed in range(cfg.scenes_per_task)]
    renders = [(task, seed, image_size) for task, _, seed in jobs]
    # The renders (most of the time) come from worker processes, in order; every random draw
    # stays here, in the same order, so the examples do not depend on the number of workers.
    pool = spawn_pool(cfg.workers) if cfg.workers > 1 else None
    observed = pool.imap(_render_scene, renders, chunksize=4) if pool else map(_render_scene, renders)
    try:
        for (task, skill, seed), obs in tqdm(zip(jobs, observed), total=len(jobs), desc="scenes", disable=not progress):
            ep = make_episode(task, seed, "train")  # rebuilt here: a MuJoCo episode does not cross processes
            table = table_mask(obs) if cfg.looks else None
            images.append(np.stack([obs.rgb] + [randomise_look(obs, look_rng, table=table) for _ in range(cfg.looks)]))
            target = _target_name(ep, skill)
            target_boxes.append(boxes_from_segmentation(obs, [target])[target].xyxy_px)
            k = len(images) - 1
            for text, label in scene_requests(ep, skill, skills, cfg, rng):
                scene_of.append(k)
                texts.append(text)
                labels.append(skills.index(label))
    finally:
        if pool is not None:
            pool.terminate()
    return np.stack(images), np.array(target_boxes, np.float32), np.array(scene_of), texts, np.array(labels)


def _render_scene(job: tuple[str, int, tuple[int, int]]):
    """The first camera frame of a training scene: (task, seed, (H, W)) → its observation."""
    from scenes.registry import make_episode
    from scenes.render import RenderConfig

    task, seed, (h, w) = job
    ep = make_episode(task, seed, "train")
    with ep.renderer(RenderConfig(width_px=w, height_px=h)) as r:
        return r.observe(ep.data)


def train_classifier(checkpoint: Path, cfg: ClassifierTrainConfig, progress: bool = True) -> dict:
    """Retrain the classifier of ``checkpoint`` in place; returns the record written."""
    from sadiff_core.model.checkpoint import load_checkpoint, read_checkpoint_config, save_checkpoint
    from sadiff_core.model.skill_encoder import ClassifierEnsemble
    from sadiff_core.model.text import get_text_encoder

    torch.manual_seed(cfg.seed)
    model, _ = load_checkpoint(checkpoint)
    meta = read_checkpoint_config(checkpoint)
    skills = tuple(model.cfg.skills)
    enc = model.encoder
    if not model.cfg.uses_skill_tokens:
        raise ValueError(f"{checkpoint} has no skill classifier (the no-skill-tokens ablation)")
    if cfg.box != enc.cfg.classifier_reads_box or cfg.members != enc.cfg.classifier_members:
        _rebuild_head(model, cfg.box, cfg.members)
    t0 = time.perf_counter()
    images, target_boxes, scene_of, texts, labels = build_examples(cfg, skills, progress, tuple(model.cfg.image_size))
    n_scenes, n_looks = images.shape[:2]
    with torch.no_grad():
        rgb = torch.from_numpy(images.reshape(-1, *images.shape[2:])).permute(0, 3, 1, 2).float() / 255.0
        boxes = torch.from_numpy(np.repeat(target_boxes, n_looks, axis=0))[:, None]  # (n·looks, 1, 4)
        img = torch.cat(
            [enc.classifier_image(enc.image(rgb[i : i + 64]), boxes[i : i + 64]) for i in range(0, len(rgb), 64)]
        ).view(n_scenes, n_looks, -1)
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
    members = list(head.members) if isinstance(head, ClassifierEnsemble) else [head]
    losses = []
    for m, member in enumerate(members):
        losses = _fit(member, img, si, txt, y, cfg, cfg.seed + m, enc.cfg.classifier_image_dropout, progress)
    head.eval()
    with torch.no_grad():
        acc = float((enc.classify(img[si, 0], txt).argmax(-1) == y).float().mean())
    rec = {
        **meta.get("record", {}),
        "classifier": {
            "config": asdict(cfg),
            "examples": int(len(y)),
            "distinct_texts": len(uniq),
            "scenes": int(n_scenes),
            "images": int(n_scenes * n_looks),
            "final_loss": float(np.mean(losses[-100:])),
            "train_accuracy": acc,
            "data_s": round(t_data, 1),
            "train_s": round(time.perf_counter() - t0 - t_data, 1),
            "command": "sadiff-train-classifier " + " ".join(sys.argv[1:]),
        },
    }
    save_checkpoint(checkpoint, model, rec)
    return rec["classifier"]


def _fit(member, img, si, txt, y, cfg: ClassifierTrainConfig, seed: int, drop: float, progress: bool) -> list:
    """Fit one MLP of the classifier (in place) on the examples; returns its losses.

    img (n_scenes, looks, F) the scenes' image features; si (E,) each example's scene; txt (E, 384)
    its pooled text; y (E,) its label. Each batch reads one random look of each example's scene,
    the image hidden with probability ``drop``; the learning rate follows a cosine to zero."""
    torch.manual_seed(seed)
    for p in member.parameters():
        p.requires_grad_(True)
    opt = torch.optim.AdamW(member.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)
    gen = torch.Generator().manual_seed(seed)
    n_looks = img.shape[1]
    member.train()
    losses = []
    for step in tqdm(range(cfg.steps), desc="classifier", disable=not progress):
        b = torch.randint(len(y), (cfg.batch_size,), generator=gen)
        look = torch.randint(n_looks, (cfg.batch_size,), generator=gen)
        im = img[si[b], look] * (torch.rand(cfg.batch_size, 1, generator=gen) >= drop).float()
        loss = torch.nn.functional.cross_entropy(member(torch.cat([im, txt[b]], dim=-1)), y[b])
        opt.zero_grad()
        loss.backward()
        opt.step()
        for g in opt.param_groups:
            g["lr"] = cfg.lr * 0.5 * (1 + np.cos(np.pi * (step + 1) / cfg.steps))
        losses.append(loss.item())
    member.eval()
    return losses


def _rebuild_head(model, reads_box: bool, members: int = 1) -> None:
    """Switch the classifier to read (or not) the target's box, or to another ensemble size: the
    config changes and the classifier is made anew for it (the rest of the model is kept)."""
    import dataclasses

    from sadiff_core.model.skill_encoder import SkillAwareEncoder

    enc_cfg = dataclasses.replace(model.cfg.encoder, classifier_reads_box=reads_box, classifier_members=members)
    model.cfg = dataclasses.replace(model.cfg, encoder=enc_cfg)
    model.encoder.cfg = enc_cfg
    model.encoder.classifier = SkillAwareEncoder.make_classifier(enc_cfg, len(model.cfg.skills))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="sadiff-train-classifier", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--checkpoint", type=Path, required=True, help="the checkpoint whose classifier is retrained (in place)"
    )
    for name, default in asdict(ClassifierTrainConfig()).items():
        if isinstance(default, bool):
            p.add_argument("--" + name.replace("_", "-"), action=argparse.BooleanOptionalAction, default=default)
        else:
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
