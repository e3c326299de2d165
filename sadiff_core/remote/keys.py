"""The Zenoh key space (every key the studio, planners and executors use).

| key | kind | payload |
|---|---|---|
| ``sadiff/executors/<name>/alive`` | liveliness token | — (present while the executor runs) |
| ``sadiff/executors/<name>/info`` | queryable | JSON: name, robot, version, state, current plan, limits |
| ``sadiff/executors/<name>/plans`` | subscriber | a plan record's JSON (:mod:`sadiff_core.plan`); attachment: the plan id |
| ``sadiff/executors/<name>/status/<plan id>`` | publication and queryable | JSON status (:mod:`sadiff_core.remote.status`) |
| ``sadiff/planners/<name>/alive`` | liveliness token | — |
| ``sadiff/planners/<name>/plan`` | queryable | request JSON → plan record JSON (:mod:`sadiff_core.remote.planner_worker`) |

Names are ``[A-Za-z0-9_-]{1,64}``: no ``/``, ``*``, ``$`` or ``?``, so an executor's key can
never match another's and a name cannot widen a subscription.
"""

from __future__ import annotations

import re

__all__ = ["ROOT", "check_name", "executor_key", "planner_key", "name_from_key"]

ROOT = "sadiff"
_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")


def check_name(name: str) -> str:
    """``name`` if it is a valid executor or planner name, else ``ValueError`` saying why."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(f"name {name!r} is not accepted: use 1–64 letters, digits, '_' or '-'")
    return name


def executor_key(name: str, leaf: str) -> str:
    """``sadiff/executors/<name>/<leaf>`` (leaf: alive, info, plans, status/<id>, status/*)."""
    return f"{ROOT}/executors/{check_name(name)}/{leaf}"


def planner_key(name: str, leaf: str) -> str:
    """``sadiff/planners/<name>/<leaf>`` (leaf: alive, plan)."""
    return f"{ROOT}/planners/{check_name(name)}/{leaf}"


def name_from_key(key: str) -> str:
    """The executor or planner name in ``sadiff/<kind>/<name>/…``."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise ValueError(f"{key!r} is not a sadiff key")
    return parts[2]
