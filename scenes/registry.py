"""Registry of every task of the skill suite: task id → task instance.

Tasks live in the modules of ``scenes/tasks/``, one module per skill, each exporting a list
``TASKS``; the registry collects them in skill order.
"""

from __future__ import annotations

import functools

from scenes.task import SKILLS, UNSEEN_SKILLS, Episode, Task, TaskError

__all__ = ["TASKS", "get_task", "tasks_for_skill", "make_episode", "task_names"]


@functools.cache
def _registry() -> dict[str, Task]:
    import importlib
    import pkgutil

    import scenes.tasks

    # Every module of scenes.tasks that defines TASKS contributes its tasks.
    modules = [
        importlib.import_module(f"scenes.tasks.{m.name}")
        for m in sorted(pkgutil.iter_modules(scenes.tasks.__path__), key=lambda m: m.name)
    ]
    out: dict[str, Task] = {}
    for module in (m for m in modules if hasattr(m, "TASKS")):
        for task in module.TASKS:
            if task.name in out:
                raise RuntimeError(f"task {task.name!r} registered twice")
            if task.skill not in SKILLS + UNSEEN_SKILLS:
                raise RuntimeError(f"task {task.name!r} has unknown skill {task.skill!r}")
            out[task.name] = task
    order = SKILLS + UNSEEN_SKILLS
    return dict(sorted(out.items(), key=lambda kv: order.index(kv[1].skill)))


def task_names(include_unseen: bool = True) -> list[str]:
    return [n for n, t in _registry().items() if include_unseen or t.skill in SKILLS]


def get_task(name: str) -> Task:
    try:
        return _registry()[name]
    except KeyError:
        raise TaskError(f"unknown task {name!r}; known tasks: {', '.join(_registry())}") from None


def tasks_for_skill(skill: str) -> list[Task]:
    if skill not in SKILLS + UNSEEN_SKILLS:
        raise TaskError(f"unknown skill {skill!r}; known skills: {', '.join(SKILLS + UNSEEN_SKILLS)}")
    return [t for t in _registry().values() if t.skill == skill]


def make_episode(task: str, seed: int, variant: str = "train") -> Episode:
    """Build and reset one episode of task ``task``."""
    return Episode(get_task(task), seed, variant)


TASKS = _registry
