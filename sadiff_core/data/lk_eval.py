"""How far OpenCV's pyramidal Lucas–Kanade drifts from the simulator's ground-truth tracks.

For each (task, seed) a demo is recorded as for the dataset; then a denser RGB video is
rendered (``substeps`` frames per interval between two of the T downsampled frames, so LK
sees small motions), the first-frame keypoints are tracked through it with
:func:`sadiff_core.perception.tracking.track_lk`, subsampled back to the T frames and compared with the
ground-truth flow over the points visible in the ground truth (frames 1…T−1; frame 0 is the
input). The "no motion" baseline — predicting every point stays put — says how much there
was to track.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np
from tqdm import tqdm

from robot.names import VARIANTS
from sadiff_core.data.demo import DemoConfig, DemoError, DemoRecorder
from sadiff_core.data.generate import check_seeds_and_tasks, default_workers, spawn_pool
from sadiff_core.perception.tracking import LKConfig, track_lk
from scenes.registry import get_task

__all__ = ["LKEvalConfig", "dense_ticks", "lk_errors", "run_lk_eval", "summarize", "to_markdown"]


@dataclass(frozen=True)
class LKEvalConfig:
    """Attributes:
    substeps: rendered video frames per interval between consecutive downsampled frames.
    variant: episode variant.
    demo: image size, T and keypoint grid (as the dataset).
    lk: the LK tracker's settings.
    require_success: skip seeds whose oracle fails; by default they are kept, since the
        tracker's accuracy does not depend on the task being solved.
    """

    substeps: int = 4
    variant: str = "train"
    demo: DemoConfig = field(default_factory=DemoConfig)
    lk: LKConfig = field(default_factory=LKConfig)
    require_success: bool = False

    def __post_init__(self) -> None:
        if not 1 <= self.substeps <= 32:
            raise ValueError(f"substeps must lie in 1…32, got {self.substeps}")
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r}; accepted: {', '.join(VARIANTS)}")


def dense_ticks(ticks: np.ndarray, substeps: int) -> np.ndarray:
    """((T−1)·substeps + 1,) int64 ticks with ``ticks[t]`` at index ``t·substeps``."""
    ticks = np.asarray(ticks, dtype=np.int64)
    parts = [np.round(np.linspace(a, b, substeps + 1)[:-1]) for a, b in zip(ticks[:-1], ticks[1:])]
    return np.concatenate([*parts, ticks[-1:]]).astype(np.int64)


def lk_errors(job: tuple[str, int, LKEvalConfig]) -> dict:
    """Worker: errors of LK against ground truth on one (task, seed).

    Returns a dict with ``task``, ``seed``, ``error`` ("" when it ran), ``oracle_success``, ``err_px`` (M,) float32
    LK errors at the GT-visible (frame, point) pairs of frames 1…T−1, ``disp_px`` (M,) their GT
    displacement from frame 0, ``final_err_px`` errors at the last frame, ``lk_ok`` (M,) bool
    LK's own status there, and ``wall_time_s``.
    """
    task, seed, cfg = job
    t0 = time.perf_counter()
    try:
        with DemoRecorder(task, seed, cfg.variant, cfg.demo) as rec:
            demo = rec.record(require_success=cfg.require_success)
            dense = dense_ticks(demo.ticks, cfg.substeps)
            frames = rec.render_rgb(dense)
    except DemoError as e:
        return {"task": task, "seed": seed, "error": str(e)}
    except Exception as e:  # an episode that cannot be built or run is reported, not fatal
        return {"task": task, "seed": seed, "error": f"{task} seed {seed}: {type(e).__name__}: {e}"}
    tracks, status = track_lk(frames, demo.keypoints_px, cfg.lk)
    lk = tracks[:: cfg.substeps]
    ok = status[:: cfg.substeps]
    err = np.linalg.norm(lk - demo.flow_px, axis=-1)  # (T, N)
    disp = np.linalg.norm(demo.flow_px - demo.flow_px[:1], axis=-1)
    vis = demo.visible.copy()
    vis[0] = False
    return {
        "task": task,
        "seed": seed,
        "error": "",
        "oracle_success": demo.success,
        "err_px": err[vis].astype(np.float32),
        "disp_px": disp[vis].astype(np.float32),
        "final_err_px": err[-1][vis[-1]].astype(np.float32),
        "lk_ok": ok[vis],
        "wall_time_s": time.perf_counter() - t0,
    }


def _stats(rows: list[dict]) -> dict:
    err = np.concatenate([r["err_px"] for r in rows]) if rows else np.zeros(0)
    if len(err) == 0:
        return {"n_point_frames": 0, "mean_px": None}
    disp = np.concatenate([r["disp_px"] for r in rows])
    final = np.concatenate([r["final_err_px"] for r in rows])
    ok = np.concatenate([r["lk_ok"] for r in rows])
    return {
        "n_point_frames": int(len(err)),
        "mean_px": float(err.mean()),
        "median_px": float(np.median(err)),
        "frac_within_1px": float((err <= 1.0).mean()),
        "frac_within_3px": float((err <= 3.0).mean()),
        "final_frame_mean_px": float(final.mean()) if len(final) else None,
        "lk_status_ok_frac": float(ok.mean()),
        "no_motion_baseline_mean_px": float(disp.mean()),
    }


def summarize(results: list[dict], cfg: LKEvalConfig, tasks: list[str], seeds: list[int]) -> dict:
    """JSON-able summary: per task, per skill and overall error statistics (pixels at the image size)."""
    ran = [r for r in results if not r["error"]]
    per_task = {}
    for t in tasks:
        rows = [r for r in ran if r["task"] == t]
        per_task[t] = {
            "skill": get_task(t).skill,
            "seeds": sorted(r["seed"] for r in rows),
            "failed_seeds": {str(r["seed"]): r["error"] for r in results if r["task"] == t and r["error"]},
            "oracle_failed_seeds": sorted(r["seed"] for r in rows if not r["oracle_success"]),
            **_stats(rows),
        }
    task_means = [v["mean_px"] for v in per_task.values() if v["mean_px"] is not None]
    skills = list(dict.fromkeys(get_task(t).skill for t in tasks))
    return {
        "seeds": list(seeds),
        "tasks": list(tasks),
        "image_size_px": [cfg.demo.width_px, cfg.demo.height_px],
        "n_frames": cfg.demo.n_frames,
        "substeps": cfg.substeps,
        "lk": asdict(cfg.lk),
        "per_task": per_task,
        "per_skill": {s: _stats([r for r in ran if get_task(r["task"]).skill == s]) for s in skills},
        "overall": {**_stats(ran), "mean_of_task_means_px": float(np.mean(task_means)) if task_means else None},
    }


def to_markdown(summary: dict) -> str:
    def f(v, pct=False):
        if v is None:
            return "—"
        return f"{100 * v:.0f} %" if pct else f"{v:.2f}"

    w, h = summary["image_size_px"]
    lines = [
        f"LK vs ground truth at {w}×{h} px, T = {summary['n_frames']}, {summary['substeps']} rendered frames per step, "
        f"seeds {','.join(map(str, summary['seeds']))}",
        "",
        "| task | skill | mean px | median px | ≤1 px | last frame px | LK ok | no-motion px |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rows = list(summary["per_task"].items()) + [("**all**", {"skill": "", **summary["overall"]})]
    for t, v in rows:
        lines.append(
            f"| {t} | {v['skill']} | {f(v.get('mean_px'))} | {f(v.get('median_px'))} | {f(v.get('frac_within_1px'), True)} "
            f"| {f(v.get('final_frame_mean_px'))} | {f(v.get('lk_status_ok_frac'), True)} | {f(v.get('no_motion_baseline_mean_px'))} |"
        )
    o = summary["overall"]
    lines.append("")
    lines.append(
        f"mean pixel error over the suite: {f(o.get('mean_px'))} px (mean of task means {f(o.get('mean_of_task_means_px'))} px)"
    )
    for t, v in summary["per_task"].items():
        if v["failed_seeds"]:
            lines.append(f"{t}: seeds without a demo: {'; '.join(v['failed_seeds'].values())}")
        if v["oracle_failed_seeds"]:
            lines.append(
                f"{t}: oracle failed on seeds {', '.join(map(str, v['oracle_failed_seeds']))} (tracked anyway)"
            )
    return "\n".join(lines)


def run_lk_eval(
    seeds: list[int],
    tasks: list[str] | None = None,
    cfg: LKEvalConfig | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> dict:
    """LK against ground truth for every (task, seed); returns :func:`summarize`'s dict (+ wall time).

    Args:
        tasks: task ids; None = every registered task.
    """
    cfg = cfg or LKEvalConfig()
    tasks = check_seeds_and_tasks(seeds, tasks)
    workers = workers or default_workers()
    t0 = time.perf_counter()
    jobs = [(t, s, cfg) for t in tasks for s in seeds]
    results = []
    with tqdm(total=len(jobs), desc="lk-error", unit="episode", disable=not progress) as bar:
        if workers == 1 or len(jobs) == 1:
            for job in jobs:
                results.append(lk_errors(job))
                bar.update(1)
        else:
            with spawn_pool(min(workers, len(jobs))) as pool:
                for r in pool.imap_unordered(lk_errors, jobs, chunksize=1):
                    results.append(r)
                    bar.update(1)
    out = summarize(results, cfg, tasks, seeds)
    out["wall_time_s"] = round(time.perf_counter() - t0, 2)
    return out
