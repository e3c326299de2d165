"""Registry of every task of the skill suite: task id → task instance.

Tasks live in the modules of ``scenes/tasks/``, one module per skill, each exporting a list
``TASKS``; the registry collects them in skill order. :func:`task_names` and
:func:`tasks_for_skill` list these alone: training-data generation and the benchmark iterate
them.

Compound (long-horizon) tasks, whose instruction takes several skills in turn (their
``skill`` is ``"compound"``, their ground-truth decomposition in
``layout.params["subtasks"]``), come from modules exporting ``COMPOUND_TASKS`` instead
(:mod:`scenes.tasks.compound`). They stay out of the suite: :func:`compound_task_names`
lists them, and :func:`get_task` (hence :func:`make_episode`) resolves them too.
"""

from __future__ import annotations

import functools

from robot.names import COMPOUND_SKILL, SKILLS, UNSEEN_SKILLS
from scenes.task import Episode, Task, TaskError

__all__ = [
    "all_tasks",
    "get_task",
    "tasks_for_skill",
    "instruction_templates",
    "make_episode",
    "task_names",
    "compound_task_names",
]


@functools.cache
def _modules() -> tuple:
    import importlib
    import pkgutil

    import scenes.tasks

    return tuple(
        importlib.import_module(f"scenes.tasks.{m.name}")
        for m in sorted(pkgutil.iter_modules(scenes.tasks.__path__), key=lambda m: m.name)
    )


@functools.cache
def all_tasks() -> dict[str, Task]:
    """Task name → task, in skill order: every module of ``scenes.tasks`` that defines ``TASKS``
    contributes its tasks (built once)."""
    out: dict[str, Task] = {}
    for module in (m for m in _modules() if hasattr(m, "TASKS")):
        for task in module.TASKS:
            if task.name in out:
                raise RuntimeError(f"task {task.name!r} registered twice")
            if task.skill not in SKILLS + UNSEEN_SKILLS:
                raise RuntimeError(f"task {task.name!r} has unknown skill {task.skill!r}")
            out[task.name] = task
    order = SKILLS + UNSEEN_SKILLS
    return dict(sorted(out.items(), key=lambda kv: order.index(kv[1].skill)))


@functools.cache
def _compound_registry() -> dict[str, Task]:
    # Every module of scenes.tasks that defines COMPOUND_TASKS contributes its compound tasks.
    out: dict[str, Task] = {}
    for module in (m for m in _modules() if hasattr(m, "COMPOUND_TASKS")):
        for task in module.COMPOUND_TASKS:
            if task.name in out or task.name in all_tasks():
                raise RuntimeError(f"task {task.name!r} registered twice")
            if task.skill != COMPOUND_SKILL:
                raise RuntimeError(f"compound task {task.name!r} has skill {task.skill!r}, not {COMPOUND_SKILL!r}")
            out[task.name] = task
    return out


def task_names(include_unseen: bool = True) -> list[str]:
    """The skill suite's task ids in skill order (never the compound tasks)."""
    return [n for n, t in all_tasks().items() if include_unseen or t.skill in SKILLS]


def compound_task_names() -> list[str]:
    """The compound (long-horizon) task ids, outside the skill suite."""
    return list(_compound_registry())


def get_task(name: str) -> Task:
    """The task ``name``: a task of the suite or a compound task."""
    task = all_tasks().get(name) or _compound_registry().get(name)
    if task is None:
        known = [*all_tasks(), *_compound_registry()]
        raise TaskError(f"unknown task {name!r}; known tasks: {', '.join(known)}")
    return task


def tasks_for_skill(skill: str) -> list[Task]:
    if skill not in SKILLS + UNSEEN_SKILLS:
        raise TaskError(f"unknown skill {skill!r}; known skills: {', '.join(SKILLS + UNSEEN_SKILLS)}")
    return [t for t in all_tasks().values() if t.skill == skill]


def instruction_templates(skills) -> dict[str, list[str]]:
    """skill → every instruction template of the suite's tasks of that skill, in task order,
    each once (what the flow model is trained on); skills without tasks are left out."""
    out: dict[str, list[str]] = {}
    for skill in skills:
        seen: list[str] = []
        for task in tasks_for_skill(skill):
            seen += [t for t in task.templates if t not in seen]
        if seen:
            out[skill] = seen
    return out


def make_episode(task: str, seed: int, variant: str = "train") -> Episode:
    """Build and reset one episode of task ``task``."""
    return Episode(get_task(task), seed, variant)
