"""AVDC's Meta-World protocol (``experiment/benchmark_mw.py``, ``benchmark_mw.sh``,
``org_results_mw.py`` of ``flow-diffusion/AVDC``), as constants and its scoring.

Plain Python: imported by both the project's process and the Meta-World worker.

- Tasks: the 11 below, goal-observable (``ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[f"{task}-v3-goal-observable"](seed=s)``).
- Episodes: cameras ``corner``, ``corner2``, ``corner3`` × seeds 0–24: 825.
- Success: ``info["success"]`` at any step within 500 environment steps; a crash is a failure.
- Score: a task's is the mean over its 3 cameras; the overall one the mean of the 33 task ×
  camera cells, with 95 % Wilson intervals.
- Training demonstrations come from seeds ≥ :data:`TRAIN_SEED_BASE`, never the evaluation's.
"""

from __future__ import annotations

import math

__all__ = [
    "TASKS",
    "CAMERAS",
    "EVAL_SEEDS",
    "TRAIN_SEED_BASE",
    "MAX_STEPS",
    "FRAME_WIDTH_PX",
    "FRAME_HEIGHT_PX",
    "AVDC_OVERALL",
    "AVDC_TASKS",
    "env_name",
    "policy_name",
    "wilson_interval",
]

TASKS = (
    "door-open",
    "door-close",
    "basketball",
    "shelf-place",
    "button-press",
    "button-press-topdown",
    "faucet-close",
    "faucet-open",
    "handle-press",
    "hammer",
    "assembly",
)
CAMERAS = ("corner", "corner2", "corner3")
EVAL_SEEDS = tuple(range(25))
TRAIN_SEED_BASE = 1000
MAX_STEPS = 500
FRAME_WIDTH_PX, FRAME_HEIGHT_PX = 320, 240

AVDC_OVERALL = {
    "BC-Scratch": 16.2,
    "BC-R3M": 15.4,
    "UniPi": 6.1,
    "AVDC (flow only)": 13.7,
    "AVDC, no replanning": 19.6,
    "AVDC (full, up to 5 replans)": 43.1,
    "AVDC, Language-SAM masks": 34.5,
    "AVDC, 10-step DDIM": 37.5,
}
"""Overall success (%) as AVDC reports it (Meta-World v2 on mujoco-py; its table and appendix)."""

AVDC_TASKS = {
    "AVDC, no replanning": dict(zip(TASKS, (30.7, 28.0, 21.3, 8.0, 34.7, 17.3, 12.0, 17.3, 41.3, 0.0, 5.3))),
    "AVDC (full, up to 5 replans)": dict(zip(TASKS, (72.0, 89.3, 37.3, 18.7, 60.0, 24.0, 53.3, 24.0, 81.3, 8.0, 6.7))),
}
"""Per-task success (%) of AVDC's two rows, from its Table 1 (Ko et al., "Learning to Act from
Actionless Videos through Dense Correspondences", arXiv:2310.08576), in :data:`TASKS`' order.
Quoted, not re-read here (the paper cannot be downloaded on these machines); each row's mean
is its published overall figure in :data:`AVDC_OVERALL` (``test_metaworld`` checks that)."""


def env_name(task: str) -> str:
    """``"door-open"`` → ``"door-open-v3-goal-observable"``.

    Raises:
        ValueError: ``task`` is not one of :data:`TASKS`.
    """
    if task not in TASKS:
        raise ValueError(f"unknown Meta-World task {task!r}; the protocol's: {', '.join(TASKS)}")
    return f"{task}-v3-goal-observable"


def policy_name(task: str) -> str:
    """The scripted expert's class in ``metaworld.policies``: ``"door-open"`` → ``"SawyerDoorOpenV3Policy"``."""
    env_name(task)
    return "Sawyer" + "".join(p.capitalize() for p in task.split("-")) + "V3Policy"


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The 95 % Wilson score interval of a success rate, as fractions (0, 1) for ``n`` = 0."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)
