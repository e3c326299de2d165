"""``sadiff-train-articulation``: train the part-kind reader (:mod:`sadiff_core.perception.articulation`).

    sadiff-train-articulation [--out checkpoints/articulation] [--scenes-per-task 400] [--epochs 25]
                              [--report-seeds 500000-500024] [--workers 2]

It renders the first frame of the suite's opening tasks (three sliding, three hinged) on the
training variant, seeds ``seed_start …``, boxes each part as the detector does for the task's
own instruction, and labels it with the simulator's joint type. Each epoch shows every scene
once, most of them on a random table under a random light (the classifier's
:mod:`~sadiff_core.model.look_augment`), with the crop jittered, and a quarter of them boxed by
the whole fixture instead of its part ("open the cabinet"). ``--report-seeds`` then counts
the parts read right on other seeds in every variant; those seeds choose nothing.

Each scene is rendered closed and once more with its part opened part of the way
(``--open-copies``), labelled the same. One training run (4,800 renders, 25 epochs) took
23 minutes on 2 CPU cores shared with other jobs, 18 of them rendering.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
import types
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from sadiff_core.perception.articulation import (
    DEFAULT_DIR,
    ArticulationConfig,
    ArticulationNet,
    ArticulationReader,
    part_crop,
    save_articulation,
)

__all__ = ["ArticulationTrainConfig", "render_scene", "render_scenes", "train_articulation", "accuracy", "main"]

OPENING_SKILLS = ("slide_opening", "hinge_opening")


@dataclass(frozen=True)
class ArticulationTrainConfig:
    """Attributes:
    seed_start, scenes_per_task: the training scenes are seeds seed_start … + scenes_per_task - 1
        of every opening task (training variant).
    epochs, batch, lr_max, weight_decay: AdamW under a one-cycle schedule peaking at lr_max.
    look_p: the share of crops shown on a random table under a random light.
    fixture_box_p: the share of crops boxed by the part's whole fixture.
    open_copies: each scene is also rendered this many times with its part opened part of the
        way (uniform in ``open_range`` of the joint's range): a closed loop looks again at a
        door it has half opened, and a hinged door ajar must not look like a sliding one.
    seed: the initialisation's and the batches' seed.
    workers: processes rendering the scenes.
    """

    seed_start: int = 0
    scenes_per_task: int = 400
    epochs: int = 25
    batch: int = 64
    lr_max: float = 3e-3
    weight_decay: float = 1e-4
    look_p: float = 0.8
    fixture_box_p: float = 0.25
    open_copies: int = 1
    open_range: tuple[float, float] = (0.05, 0.85)
    seed: int = 0
    workers: int = 2


def opening_tasks() -> list[str]:
    """The suite's (non-compound, seen) opening tasks, sliding first."""
    from scenes.registry import tasks_for_skill

    return [t.name for s in OPENING_SKILLS for t in tasks_for_skill(s)]


def render_scene(job: tuple) -> dict:
    """One opening scene ``(task, seed, variant[, open_frac])`` at the model's 128 × 128, its
    part opened ``open_frac`` of the way (default 0: the first frame): rgb, depth_m, the part's
    box and its fixture's (the part's when it has none), whether it slides, and the table's
    pixels."""
    import mujoco

    from sadiff_core.model.look_augment import table_mask
    from sadiff_core.perception.boxes import box_from_mask
    from sadiff_core.perception.detect import detect, is_part_of
    from sadiff_core.planner import choose_target
    from scenes.registry import make_episode
    from scenes.render import RenderConfig

    task, seed, variant = job[:3]
    open_frac = float(job[3]) if len(job) > 3 else 0.0
    ep = make_episode(task, seed, variant)
    if open_frac > 0:
        for o in ep.layout.objects:
            if o.joint:
                lo, hi = ep.joint_range(o.joint)  # closed, open
                ep.data.qpos[ep.model.joint(o.joint).qposadr[0]] = lo + open_frac * (hi - lo)
        mujoco.mj_forward(ep.model, ep.data)
    with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
        obs = r.observe(ep.data)
    part, _ = choose_target(detect(obs, ep.instruction, ep.layout.objects), ep.layout.objects)
    by_name = {o.name: o for o in ep.layout.objects}
    fixture = next(
        (o for o in ep.layout.objects if o.name != part.name and is_part_of(by_name[part.name], o)),
        None,
    )
    fixture_box = None
    if fixture is not None and fixture.name in obs.object_names:
        fixture_box = box_from_mask(obs.mask(fixture.name) | obs.mask(part.name))
    return {
        "rgb": obs.rgb,
        "depth_m": obs.depth_m.astype(np.float32),
        "part_box": np.asarray(part.xyxy_px, np.float32),
        "fixture_box": np.asarray(fixture_box if fixture_box is not None else part.xyxy_px, np.float32),
        "slides": ep.joint_kinds()[part.name] == "slide",
        "table": table_mask(obs),
        "task": task,
        "open_frac": open_frac,
    }


def opened_jobs(jobs: list[tuple[str, int, str]], copies: int, cfg: ArticulationTrainConfig) -> list[tuple]:
    """``jobs`` closed, each followed by ``copies`` copies opened a random fraction of the way
    (drawn from the job's seed, so the same in every run)."""
    out = []
    for task, seed, variant in jobs:
        out.append((task, seed, variant, 0.0))
        rng = np.random.default_rng(seed)
        out += [(task, seed, variant, float(rng.uniform(*cfg.open_range))) for _ in range(copies)]
    return out


def render_scenes(jobs: list[tuple[str, int, str]], workers: int, progress: bool = True) -> list[dict]:
    """:func:`render_scene` for every job, in order, on ``workers`` spawned processes."""
    from sadiff_core.data.generate import spawn_pool

    bar = tqdm(total=len(jobs), desc="scenes", unit="scene", disable=not progress)
    out = []
    if workers <= 1:
        for job in jobs:
            out.append(render_scene(job))
            bar.update()
    else:
        with spawn_pool(workers) as pool:
            for scene in pool.imap(render_scene, jobs, chunksize=8):
                out.append(scene)
                bar.update()
    bar.close()
    return out


def _batch(scenes: list[dict], idx, cfg: ArticulationTrainConfig, acfg: ArticulationConfig, rng=None):
    from sadiff_core.model.look_augment import randomise_look

    xs = []
    for i in idx:
        s = scenes[i]
        rgb, box = s["rgb"], s["part_box"]
        if rng is not None:
            if rng.random() < cfg.look_p:
                rgb = randomise_look(types.SimpleNamespace(rgb=rgb), rng, table=s["table"])
            if rng.random() < cfg.fixture_box_p:
                box = s["fixture_box"]
        xs.append(part_crop(rgb, s["depth_m"], box, acfg, rng))
    y = torch.tensor([float(scenes[i]["slides"]) for i in idx])
    return torch.from_numpy(np.stack(xs)), y


def train_articulation(
    cfg: ArticulationTrainConfig, acfg: ArticulationConfig | None = None, progress: bool = True
) -> tuple[ArticulationNet, dict]:
    """Render the training scenes and fit an :class:`ArticulationNet`; (net in eval mode, record)."""
    acfg = acfg or ArticulationConfig()
    t0 = time.time()
    tasks = opening_tasks()
    jobs = opened_jobs(
        [(t, cfg.seed_start + j, "train") for t in tasks for j in range(cfg.scenes_per_task)], cfg.open_copies, cfg
    )
    scenes = render_scenes(jobs, cfg.workers, progress)
    t_render = time.time() - t0
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    net = ArticulationNet(acfg)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr_max / 3, weight_decay=cfg.weight_decay, fused=True)
    steps = cfg.epochs * -(-len(scenes) // cfg.batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, cfg.lr_max, total_steps=steps)
    losses = []
    for _ in tqdm(range(cfg.epochs), desc="epochs", disable=not progress):
        net.train()
        order, total = rng.permutation(len(scenes)), 0.0
        for j in range(0, len(order), cfg.batch):
            x, y = _batch(scenes, order[j : j + cfg.batch], cfg, acfg, rng)
            loss = nn.functional.binary_cross_entropy_with_logits(net(x), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += loss.item() * len(y)
        losses.append(round(total / len(scenes), 5))
    net.eval()
    record = {
        "command": "sadiff-train-articulation " + " ".join(sys.argv[1:]),
        "train": asdict(cfg),
        "tasks": tasks,
        "scenes": len(scenes),
        "sliding": int(sum(s["slides"] for s in scenes)),
        "epoch_losses": losses,
        "seconds": {"render": round(t_render, 1), "total": round(time.time() - t0, 1)},
        "machine": f"{platform.machine()}, {torch.get_num_threads()} torch threads",
        "date": time.strftime("%Y-%m-%d"),
    }
    return net, record


def accuracy(reader: ArticulationReader, scenes: list[dict]) -> dict[str, list[int]]:
    """Task → [parts read right, parts] of ``scenes`` (:func:`render_scene`), by their own box."""
    out: dict[str, list[int]] = {}
    for s in scenes:
        right = (reader.p_sliding(s["rgb"], s["depth_m"], s["part_box"]) > 0.5) == s["slides"]
        tally = out.setdefault(s["task"], [0, 0])
        tally[0] += int(right)
        tally[1] += 1
    return out


def _seed_range(text: str) -> list[int]:
    a, _, b = text.partition("-")
    try:
        lo, hi = int(a), int(b or a)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be A-B or A, got {text!r}") from None
    if hi < lo:
        raise argparse.ArgumentTypeError(f"seeds {text!r}: the end is before the start")
    return list(range(lo, hi + 1))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="sadiff-train-articulation", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(DEFAULT_DIR), help="checkpoint directory (written in place)")
    for name, default in asdict(ArticulationTrainConfig()).items():
        if isinstance(default, tuple):
            p.add_argument("--" + name.replace("_", "-"), type=float, nargs=2, default=default, dest=name)
        else:
            p.add_argument("--" + name.replace("_", "-"), type=type(default), default=default, dest=name)
    p.add_argument(
        "--report-seeds", type=_seed_range, default=None, help="count parts read right on these seeds, every variant"
    )
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    cfg = ArticulationTrainConfig(
        **{
            k: tuple(v) if isinstance(v, list) else v
            for k, v in ((k, getattr(args, k)) for k in asdict(ArticulationTrainConfig()))
        }
    )
    if cfg.scenes_per_task < 1 or cfg.epochs < 1 or cfg.batch < 2 or cfg.workers < 1 or cfg.open_copies < 0:
        p.error("--scenes-per-task and --epochs must be ≥ 1, --batch ≥ 2, --workers ≥ 1, --open-copies ≥ 0")
    if not 0.0 < cfg.open_range[0] <= cfg.open_range[1] <= 1.0:
        p.error(f"--open-range must be two fractions 0 < a ≤ b ≤ 1, got {cfg.open_range}")
    torch.set_num_threads(args.threads)
    net, record = train_articulation(cfg, progress=not args.no_progress)
    if args.report_seeds:
        from robot.names import VARIANTS

        reader = ArticulationReader(net)
        variants = [v for v in VARIANTS if v != "embodiment"]
        jobs = opened_jobs([(t, s, v) for v in variants for t in opening_tasks() for s in args.report_seeds], 1, cfg)
        scenes = render_scenes(jobs, cfg.workers, not args.no_progress)
        report: dict = {"seeds": f"{args.report_seeds[0]}-{args.report_seeds[-1]}", "closed": {}, "opened": {}}
        for v in variants:
            report["closed"][v] = accuracy(reader, [s for s, j in zip(scenes, jobs) if j[2] == v and j[3] == 0])
            report["opened"][v] = accuracy(reader, [s for s, j in zip(scenes, jobs) if j[2] == v and j[3] > 0])
        record["report"] = report
    save_articulation(args.out, net, record)
    print(json.dumps(record, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
