"""Meta-World's training demonstrations: K expert demos per task and camera into one zarr store
(AVDC's budget: 5 per task per camera, 165 in all).

Cell (task, camera) ``c`` and its slot ``j`` (``0 ≤ j < K``) try the seeds
``TRAIN_SEED_BASE + c·K + j + a·K·C`` for attempts ``a = 0, 1, …`` (C cells): every slot's
seeds are its own and all ≥ 1000, never an evaluation seed (0–24). A seed whose expert fails is
skipped and recorded. Each thread drives its own Meta-World worker process
(:class:`~scenes.metaworld.client.MetaWorldEnv`); the parent writes each demo, the done flag
last, and a rerun skips the done slots (the store format is :mod:`sadiff_core.data.store`'s).
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from tqdm import tqdm

from sadiff_core.data.demo import DemoConfig, DemoError
from sadiff_core.data.metaworld_demo import record_metaworld_demo
from sadiff_core.data.store import DemoStore, StoreShape, dir_size_bytes
from scenes.metaworld.client import MetaWorldEnv, MetaWorldError, map_in_workers
from scenes.metaworld.protocol import CAMERAS, TASKS, TRAIN_SEED_BASE
from scenes.metaworld.tasks import MW_SKILLS, task_spec

__all__ = ["MetaWorldGenerateConfig", "generate_metaworld", "cell_seeds"]


@dataclass(frozen=True)
class MetaWorldGenerateConfig:
    """What to generate.

    Attributes:
        tasks, cameras: the cells (default the protocol's 11 × 3).
        demos_per_cell: K per task and camera (AVDC's: 5).
        workers: threads, each with its own Meta-World process.
        max_attempts: seeds a slot tries before it is given up.
        demo: frames, size and keypoints of each demo.
    """

    tasks: tuple[str, ...] = TASKS
    cameras: tuple[str, ...] = CAMERAS
    demos_per_cell: int = 5
    workers: int = 2
    max_attempts: int = 10
    demo: DemoConfig = field(default_factory=DemoConfig)

    def __post_init__(self) -> None:
        for t in self.tasks:
            task_spec(t)
        bad = [c for c in self.cameras if c not in CAMERAS]
        if bad:
            raise ValueError(f"unknown camera {bad[0]!r}; the protocol's: {', '.join(CAMERAS)}")
        if self.demos_per_cell < 1 or self.workers < 1 or self.max_attempts < 1:
            raise ValueError("demos_per_cell, workers and max_attempts must each be ≥ 1")


def cell_seeds(cell: int, slot: int, demos_per_cell: int, n_cells: int, max_attempts: int) -> list[int]:
    """The seeds slot ``slot`` of cell ``cell`` tries, in order (module docstring)."""
    K = demos_per_cell
    return [TRAIN_SEED_BASE + cell * K + slot + a * K * n_cells for a in range(max_attempts)]


def generate_metaworld(out_dir: str | os.PathLike, cfg: MetaWorldGenerateConfig, *, progress: bool = True) -> dict:
    """Make (or finish) the Meta-World store at ``out_dir``.

    Returns:
        {"path", "n_demos", "n_done", "n_new", "failed_slots": [(slot, task, camera, errors)],
        "wall_time_s", "size_bytes"}.
    """
    t0 = time.perf_counter()
    cells = [(t, c) for t in cfg.tasks for c in cfg.cameras]
    K, dc = cfg.demos_per_cell, cfg.demo
    shape = StoreShape(
        n_demos=K * len(cells),
        n_frames=dc.n_frames,
        n_points=dc.keypoints.n_points,
        width_px=dc.width_px,
        height_px=dc.height_px,
    )
    info = {
        "suite": "metaworld",
        "tasks": list(cfg.tasks),
        "cameras": list(cfg.cameras),
        "skills": {t: task_spec(t).skill for t in cfg.tasks},
        "skill_names": list(MW_SKILLS),
        "instruction_templates": {s: [task_spec(t).instruction for t in cfg.tasks if task_spec(t).skill == s] for s in MW_SKILLS},
        "demos_per_cell": K,
        "slot_of_demo": "slot i holds demo j = i % demos_per_cell of cell i // demos_per_cell, "
        "cells = [(task, camera) for task in tasks for camera in cameras]; meta/variant is the camera",
        "seed_plan": {
            "rule": f"slot j of cell c tries seeds {TRAIN_SEED_BASE} + c·K + j + a·K·C, a = 0, 1, …",
            "max_attempts": cfg.max_attempts,
        },
        "demo_config": asdict(dc),
        "units": {"length": "m", "angle": "rad", "time": "s", "image": "px, x right, y down, pixel centres at +0.5"},
        "frames": {"base": "Meta-World's world frame, z up, table top at z = 0", "camera": "OpenCV"},
    }
    store = DemoStore.create(out_dir, shape, info)
    done = store.done()
    jobs = [i for i in range(shape.n_demos) if not done[i]]
    failed, new = [], 0
    lock = threading.Lock()
    bar = tqdm(total=shape.n_demos, initial=int(done.sum()), desc="demos", unit="demo", disable=not progress)

    def make(env: MetaWorldEnv, i: int) -> None:
        nonlocal new
        cell = i // K
        task, camera = cells[cell]
        skipped, errors, demo = [], [], None
        for seed in cell_seeds(cell, i % K, K, len(cells), cfg.max_attempts):
            try:
                demo = record_metaworld_demo(env, task, seed, camera, dc)
                break
            except (DemoError, MetaWorldError) as e:
                errors.append(str(e))
                skipped.append(seed)
        with lock:
            if demo is None:
                failed.append((i, task, camera, errors))
            else:
                store.write(i, demo, skipped)
                new += 1
            bar.update(1)

    try:
        map_in_workers(make, jobs, cfg.workers)
    finally:
        bar.close()
    return {
        "path": str(Path(out_dir)),
        "n_demos": shape.n_demos,
        "n_done": int(store.done().sum()),
        "n_new": new,
        "failed_slots": failed,
        "wall_time_s": time.perf_counter() - t0,
        "size_bytes": dir_size_bytes(out_dir),
    }
