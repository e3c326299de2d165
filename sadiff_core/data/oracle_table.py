"""The oracle benchmark: how often each task's scripted oracle succeeds over a range of seeds.

Every (task, seed) pair is a fresh ``make_episode(task, seed, variant).run_oracle()``; the
pairs run in parallel over worker processes (``spawn``: MuJoCo contexts are not forked).
The result renders as a markdown table (per task and per skill) and as JSON with the success
rate as a fraction per task and per skill, the seeds, and the failing seeds per task.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from tqdm import tqdm

from robot.names import COMPOUND_SKILL, SKILLS, UNSEEN_SKILLS, VARIANTS
from sadiff_core.data.generate import check_seeds_and_tasks, default_workers, spawn_pool
from scenes.registry import get_task, make_episode

__all__ = ["OracleResult", "OracleTable", "run_oracle_table", "oracle_episode"]


@dataclass(frozen=True)
class OracleResult:
    """One oracle run. error: why the episode could not even be built or run ("" if it ran)."""

    task: str
    skill: str
    seed: int
    success: bool
    wall_time_s: float
    sim_time_s: float
    error: str = ""


def oracle_episode(job: tuple[str, int, str]) -> OracleResult:
    """Run the oracle of one (task, seed, variant); exceptions count as failures with their message."""
    task, seed, variant = job
    skill = get_task(task).skill
    t0 = time.perf_counter()
    try:
        ep = make_episode(task, seed, variant)
        ok = ep.run_oracle()
        return OracleResult(task, skill, seed, bool(ok), time.perf_counter() - t0, ep.time_s)
    except Exception as e:  # a crash is a failed seed in the table, with its reason
        return OracleResult(task, skill, seed, False, time.perf_counter() - t0, 0.0, f"{type(e).__name__}: {e}")


@dataclass
class OracleTable:
    """Results of :func:`run_oracle_table`.

    Attributes:
        variant: the episode variant. seeds: seeds run for every task. tasks: task ids in order.
        results: one per (task, seed). wall_time_s: the whole run.
    """

    variant: str
    seeds: list[int]
    tasks: list[str]
    results: list[OracleResult] = field(default_factory=list)
    wall_time_s: float = 0.0

    def _of(self, task: str) -> list[OracleResult]:
        return sorted((r for r in self.results if r.task == task), key=lambda r: r.seed)

    def skills(self) -> list[str]:
        present = {get_task(t).skill for t in self.tasks}
        return [s for s in (*SKILLS, *UNSEEN_SKILLS, COMPOUND_SKILL) if s in present]

    def to_json(self) -> dict:
        """``per_task[task]`` and ``per_skill[skill]`` with ``successes``, ``n`` and ``success_rate``
        (a fraction in [0, 1]); per task also ``failing_seeds`` and ``errors`` (seed → message)."""
        per_task = {}
        for t in self.tasks:
            rs = self._of(t)
            ok = sum(r.success for r in rs)
            per_task[t] = {
                "skill": get_task(t).skill,
                "successes": ok,
                "n": len(rs),
                "success_rate": ok / len(rs) if rs else 0.0,
                "failing_seeds": [r.seed for r in rs if not r.success],
                "errors": {str(r.seed): r.error for r in rs if r.error},
                "mean_wall_time_s": sum(r.wall_time_s for r in rs) / len(rs) if rs else 0.0,
                "mean_sim_time_s": sum(r.sim_time_s for r in rs) / len(rs) if rs else 0.0,
            }
        per_skill = {}
        for s in self.skills():
            rows = [v for v in per_task.values() if v["skill"] == s]
            ok, n = sum(v["successes"] for v in rows), sum(v["n"] for v in rows)
            per_skill[s] = {
                "tasks": [t for t, v in per_task.items() if v["skill"] == s],
                "successes": ok,
                "n": n,
                "success_rate": ok / n if n else 0.0,
            }
        ok, n = sum(v["successes"] for v in per_task.values()), sum(v["n"] for v in per_task.values())
        return {
            "variant": self.variant,
            "seeds": list(self.seeds),
            "tasks": list(self.tasks),
            "per_task": per_task,
            "per_skill": per_skill,
            "overall": {"successes": ok, "n": n, "success_rate": ok / n if n else 0.0},
            "wall_time_s": round(self.wall_time_s, 2),
        }

    def to_markdown(self) -> str:
        j = self.to_json()
        lines = [
            f"Oracle success, variant `{self.variant}`, seeds {_seed_text(self.seeds)} ({len(self.seeds)} per task)",
            "",
            "| task | skill | successes | rate | failing seeds |",
            "|---|---|---|---|---|",
        ]
        for t, v in j["per_task"].items():
            fails = ", ".join(map(str, v["failing_seeds"])) or "—"
            lines.append(
                f"| {t} | {v['skill']} | {v['successes']}/{v['n']} | {100 * v['success_rate']:.1f} % | {fails} |"
            )
        lines += ["", "| skill | tasks | successes | rate |", "|---|---|---|---|"]
        for s, v in j["per_skill"].items():
            lines.append(f"| {s} | {len(v['tasks'])} | {v['successes']}/{v['n']} | {100 * v['success_rate']:.1f} % |")
        o = j["overall"]
        lines.append(f"| **all** | {len(self.tasks)} | {o['successes']}/{o['n']} | {100 * o['success_rate']:.1f} % |")
        return "\n".join(lines)


def _seed_text(seeds: list[int]) -> str:
    s = sorted(seeds)
    if s and s == list(range(s[0], s[-1] + 1)):
        return f"{s[0]}–{s[-1]}" if len(s) > 1 else str(s[0])
    return ",".join(map(str, s))


def run_oracle_table(
    seeds: list[int],
    tasks: list[str] | None = None,
    variant: str = "train",
    workers: int | None = None,
    progress: bool = True,
) -> OracleTable:
    """Run every task's oracle over ``seeds``.

    Args:
        seeds: episode seeds (each ≥ 0).
        tasks: task ids; None = every registered task (unseen skills included).
        variant: one of :data:`scenes.task.VARIANTS`.
        workers: processes (1 = in this process); default: both cores.
        progress: tqdm bar.
    """
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; accepted: {', '.join(VARIANTS)}")
    tasks = check_seeds_and_tasks(seeds, tasks)
    workers = workers or default_workers()
    t0 = time.perf_counter()
    table = OracleTable(variant=variant, seeds=list(seeds), tasks=tasks)
    jobs = [(t, s, variant) for t in tasks for s in seeds]
    with tqdm(total=len(jobs), desc="oracle", unit="episode", disable=not progress) as bar:
        if workers == 1 or len(jobs) == 1:
            for job in jobs:
                table.results.append(oracle_episode(job))
                bar.update(1)
        else:
            with spawn_pool(min(workers, len(jobs))) as pool:
                for r in pool.imap_unordered(oracle_episode, jobs, chunksize=1):
                    table.results.append(r)
                    bar.update(1)
    table.wall_time_s = time.perf_counter() - t0
    return table
