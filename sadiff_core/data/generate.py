"""Generate the demonstration dataset: K oracle demos per task into one zarr store.

Slot ``j`` of a task (``0 ≤ j < K``) tries the seeds ``seed_offset + j + a·K`` for attempts
``a = 0, 1, …``: when the oracle fails on a seed the slot moves on to its next seed, so the
dataset keeps exactly K demos per task, every slot's seeds are disjoint from the others'
and the plan needs no coordination between workers. The seed used and the seeds skipped
are recorded per demo.

Demos are made by worker processes started with the ``spawn`` method (MuJoCo's EGL contexts
must not be forked; each worker builds its own renderers) and written by the parent only,
one demo per chunk, the done flag last. A rerun skips the done slots.
"""

from __future__ import annotations

import multiprocessing as mp
import multiprocessing.pool
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from tqdm import tqdm

from robot.commander import CONTROL_DT_S
from robot.names import SKILLS, VARIANTS
from sadiff_core.data.demo import Demo, DemoConfig, DemoError, record_demo
from sadiff_core.data.store import DemoStore, StoreShape, dir_size_bytes
from scenes.registry import get_task, instruction_templates, task_names

__all__ = [
    "GenerateConfig",
    "GenerateReport",
    "generate",
    "slot_seeds",
    "default_tasks",
    "default_workers",
    "check_seeds_and_tasks",
    "format_report",
    "spawn_pool",
]


def default_tasks() -> list[str]:
    """Every registered task of the five trained skills (stacking and wiping excluded)."""
    return task_names(include_unseen=False)


def check_seeds_and_tasks(seeds, tasks) -> list[str]:
    """Validate a seed list and task ids (None = every registered task); returns the task ids."""
    if not seeds or any(s < 0 for s in seeds):
        raise ValueError(f"seeds must be a non-empty list of non-negative integers, got {seeds}")
    tasks = list(tasks) if tasks is not None else task_names()
    for t in tasks:
        get_task(t)
    return tasks


def default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))


@dataclass(frozen=True)
class GenerateConfig:
    """Attributes:
    demos_per_task: K demos per task (the paper's 160 gives 2,400 over 15 tasks).
    tasks: task ids; None = :func:`default_tasks`.
    variant: episode variant (``train`` for training data).
    seed_offset: first seed of the plan.
    max_attempts: seeds a slot tries before it is reported as failed.
    workers: processes making demos (1 = in this process).
    demo: image size, T and keypoint grid.
    """

    demos_per_task: int = 160
    tasks: tuple[str, ...] | None = None
    variant: str = "train"
    seed_offset: int = 0
    max_attempts: int = 20
    workers: int = field(default_factory=default_workers)
    demo: DemoConfig = field(default_factory=DemoConfig)

    def __post_init__(self) -> None:
        if self.demos_per_task < 1:
            raise ValueError(f"demos_per_task must be ≥ 1, got {self.demos_per_task}")
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r}; accepted: {', '.join(VARIANTS)}")
        if self.seed_offset < 0 or self.max_attempts < 1 or self.workers < 1:
            raise ValueError("seed_offset must be ≥ 0, max_attempts and workers ≥ 1")
        if self.tasks is not None:
            if len(self.tasks) == 0:
                raise ValueError("tasks must name at least one task (or be None for all)")
            if len(set(self.tasks)) != len(self.tasks):
                raise ValueError(f"tasks repeat: {list(self.tasks)}")
            for t in self.tasks:
                get_task(t)  # raises TaskError naming the known tasks

    def task_list(self) -> list[str]:
        return list(self.tasks) if self.tasks is not None else default_tasks()


@dataclass
class GenerateReport:
    """What a :func:`generate` run did.

    Attributes:
        path: the store. n_demos: slots; n_done: slots done after the run; n_new: made now.
        failed_slots: (slot, task, errors) of slots whose every seed failed.
        wall_time_s: this run's wall time; size_bytes: the store on disk.
        demo_time_s: mean per-demo generation time of the demos made now (one worker's time).
    """

    path: str
    n_demos: int
    n_done: int
    n_new: int
    failed_slots: list[tuple[int, str, list[str]]]
    wall_time_s: float
    size_bytes: int
    demo_time_s: float


def slot_seeds(slot: int, demos_per_task: int, seed_offset: int = 0, max_attempts: int = 20) -> list[int]:
    """Seeds slot ``slot`` tries, in order: ``seed_offset + slot + a·demos_per_task``."""
    return [seed_offset + slot + a * demos_per_task for a in range(max_attempts)]


def _make_slot(job: tuple) -> tuple[int, Demo | None, list[int], list[str]]:
    """Worker: the first successful demo over a slot's seeds. Returns (slot, demo, skipped, errors)."""
    i, task, seeds, variant, demo_cfg = job
    skipped, errors = [], []
    for seed in seeds:
        try:
            return i, record_demo(task, seed, variant, demo_cfg), skipped, errors
        except DemoError as e:
            errors.append(str(e))
        except Exception as e:  # a seed whose episode cannot be built (placement, …) is skipped too
            errors.append(f"{task} seed {seed}: {type(e).__name__}: {e}")
        skipped.append(seed)
    return i, None, skipped, errors


def init_worker() -> None:
    """Pool initializer: one OpenCV thread per worker (the workers already fill the cores)."""
    import cv2

    cv2.setNumThreads(1)


def spawn_pool(n_workers: int) -> mp.pool.Pool:
    """A pool of ``spawn``-started workers, each limited to one math thread.

    MuJoCo's EGL contexts must not be forked, so workers start fresh interpreters; the
    thread limits go through the environment they inherit at start-up.
    """
    limits = {v: "1" for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    saved = {v: os.environ.get(v) for v in limits}
    os.environ.update(limits)
    try:
        return mp.get_context("spawn").Pool(n_workers, initializer=init_worker)
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


def generate(out_dir: str | os.PathLike, cfg: GenerateConfig | None = None, *, progress: bool = True) -> GenerateReport:
    """Make (or finish) the dataset at ``out_dir``.

    Args:
        out_dir: store directory (created; an existing store of the same settings is resumed).
        cfg: what to generate.
        progress: show a tqdm bar.
    Returns:
        :class:`GenerateReport`; slots that failed every seed stay not done (rerun with a
        larger ``max_attempts`` to fill them).
    """
    cfg = cfg or GenerateConfig()
    t0 = time.perf_counter()
    tasks = cfg.task_list()
    if not tasks:
        raise ValueError("no tasks registered for the trained skills")
    K, dc = cfg.demos_per_task, cfg.demo
    shape = StoreShape(
        n_demos=K * len(tasks),
        n_frames=dc.n_frames,
        n_points=dc.keypoints.n_points,
        width_px=dc.width_px,
        height_px=dc.height_px,
    )
    info = {
        "tasks": tasks,
        "skills": {t: get_task(t).skill for t in tasks},
        "skill_names": list(SKILLS),
        "instruction_templates": instruction_templates(SKILLS),
        "demos_per_task": K,
        "slot_of_demo": "slot i holds demo j = i % demos_per_task of task tasks[i // demos_per_task]",
        "variant": cfg.variant,
        "seed_plan": {
            "seed_offset": cfg.seed_offset,
            "max_attempts": cfg.max_attempts,
            "rule": "demo j of a task tries seeds seed_offset + j + a * demos_per_task, a = 0, 1, ...; "
            "meta/seed is the one used, meta/skipped_seeds the ones whose oracle failed",
        },
        "demo_config": asdict(dc),
        "control_dt_s": CONTROL_DT_S,
        "units": {"length": "m", "angle": "rad", "time": "s", "image": "px, x right, y down, pixel centres at +0.5"},
        "frames": {
            "base": "robot base = MuJoCo world, z up, table top at z = 0",
            "camera": "OpenCV (x right, y down, z forward)",
        },
    }
    store = DemoStore.create(out_dir, shape, info)
    if "created_utc" not in store.info:
        store.set_info(created_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    done = store.done()
    jobs = [
        (i, tasks[i // K], slot_seeds(i % K, K, cfg.seed_offset, cfg.max_attempts), cfg.variant, dc)
        for i in range(shape.n_demos)
        if not done[i]
    ]
    failed: list[tuple[int, str, list[str]]] = []
    times: list[float] = []
    bar = tqdm(total=shape.n_demos, initial=int(done.sum()), desc="demos", unit="demo", disable=not progress)

    def take(result) -> None:
        i, demo, skipped, errors = result
        if demo is None:
            failed.append((i, tasks[i // K], errors))
            bar.write(f"slot {i} ({tasks[i // K]}): every seed failed; last: {errors[-1] if errors else '?'}")
        else:
            store.write(i, demo, skipped)
            times.append(demo.gen_time_s)
        bar.update(1)

    try:
        if cfg.workers == 1 or len(jobs) <= 1:
            for job in jobs:
                take(_make_slot(job))
        else:
            with spawn_pool(min(cfg.workers, len(jobs))) as pool:
                for result in pool.imap_unordered(_make_slot, jobs, chunksize=1):
                    take(result)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    n_done = int(store.done().sum())
    size = dir_size_bytes(out_dir)
    report = GenerateReport(
        path=str(Path(out_dir)),
        n_demos=shape.n_demos,
        n_done=n_done,
        n_new=len(times),
        failed_slots=failed,
        wall_time_s=wall,
        size_bytes=size,
        demo_time_s=float(sum(times) / len(times)) if times else 0.0,
    )
    store.set_info(
        last_run={
            "wall_time_s": round(wall, 2),
            "n_new": report.n_new,
            "n_done": n_done,
            "workers": cfg.workers,
            "failed_slots": [i for i, _, _ in failed],
        }
    )
    return report


def format_report(r: GenerateReport) -> str:
    """One paragraph for the command line."""
    lines = [
        f"dataset {r.path}: {r.n_done}/{r.n_demos} demos done ({r.n_new} made in this run)",
        f"wall time {r.wall_time_s:.1f} s; {r.demo_time_s:.2f} s per demo per worker; "
        f"on disk {r.size_bytes / 1e6:.1f} MB ({r.size_bytes / max(1, r.n_done) / 1e3:.0f} kB per demo)",
    ]
    if r.failed_slots:
        lines.append(
            f"{len(r.failed_slots)} slots failed every seed: " + ", ".join(f"{i} ({t})" for i, t, _ in r.failed_slots)
        )
    return "\n".join(lines)
