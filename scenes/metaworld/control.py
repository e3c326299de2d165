"""Hand subgoals (:mod:`sadiff_core.actions.hand_subgoals`) as Meta-World actions.

Meta-World's action is the hand's displacement (x, y, z), each in [−1, 1] for ±1 cm a step, and
the grip (−1 open, 1 closed). Each subgoal is approached by a proportional step, clipped, as
Meta-World's own scripted policies move (``metaworld.policies.action.move``, gain 10 there);
a subgoal is left when reached, when the hand has stopped moving toward it (blocked: a button
at its stop, a door at its hinge limit), or at its step budget.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from scenes.metaworld.client import MetaWorldEnv
from scenes.metaworld.protocol import MAX_STEPS

__all__ = ["SawyerControlConfig", "follow_subgoals"]


@dataclass(frozen=True)
class SawyerControlConfig:
    """Attributes:
    gain: action per metre of error (25: a full 1 cm step from 4 cm away). Chosen on the
        development seeds 2000–2002 (99 episodes, the shipped model): 10, Meta-World's
        experts' gain, gave 74.7 % with no replanning and 86.9 % with 5; 25 gave 80.8 % and
        88.9 %, in 30 % fewer steps.
    max_steps_per_subgoal: a subgoal's step budget.
    stall_steps, stall_m: a subgoal is left when the hand has come less than ``stall_m``
        closer in the last ``stall_steps`` steps.
    """

    gain: float = 25.0
    max_steps_per_subgoal: int = 60
    stall_steps: int = 8
    stall_m: float = 0.002

    def __post_init__(self) -> None:
        if self.gain <= 0 or self.max_steps_per_subgoal < 1 or self.stall_steps < 1:
            raise ValueError("gain must be > 0, max_steps_per_subgoal and stall_steps ≥ 1")


def follow_subgoals(
    env: MetaWorldEnv,
    subgoals: list,
    hand_world_m: np.ndarray,
    *,
    max_steps: int = MAX_STEPS,
    cfg: SawyerControlConfig | None = None,
    on_step: Callable[[dict], None] | None = None,
) -> dict:
    """Drive the hand through ``subgoals`` from ``hand_world_m`` (3,), stopping at success or
    when the episode has taken ``max_steps`` steps in all. A subgoal is anything with
    ``position_m`` (3,), ``grip``, ``tolerance_m`` and ``hold_steps``
    (:class:`sadiff_core.actions.hand_subgoals.Subgoal`; the simulator does not import the method).
    ``on_step`` is called with every step's reply (:meth:`MetaWorldEnv.step`).

    Returns:
        {success, steps (the episode's), reached: [bool per subgoal tried], hand_world_m (K, 3)
        the hand after every step taken here, grip (K,)}.
    """
    cfg = cfg or SawyerControlConfig()
    hand = np.asarray(hand_world_m, float)
    out = {"success": False, "steps": 0, "reached": [], "hand_world_m": [], "grip": []}

    def act(goal) -> bool:
        nonlocal hand
        a = np.r_[np.clip(cfg.gain * (goal.position_m - hand), -1.0, 1.0), goal.grip]
        r = env.step(a)
        if on_step is not None:
            on_step(r)
        hand = np.asarray(r["hand_world_m"], float)
        out["hand_world_m"].append(hand)
        out["grip"].append(goal.grip)
        out["success"], out["steps"] = r["success"], r["steps"]
        return r["success"] or r["steps"] >= max_steps

    for goal in subgoals:
        errors = [float(np.linalg.norm(goal.position_m - hand))]
        reached = errors[0] <= goal.tolerance_m
        for _ in range(cfg.max_steps_per_subgoal):
            if reached:
                break
            if act(goal):
                out["reached"].append(False)
                return _arrays(out)
            errors.append(float(np.linalg.norm(goal.position_m - hand)))
            reached = errors[-1] <= goal.tolerance_m
            if len(errors) > cfg.stall_steps and errors[-cfg.stall_steps - 1] - errors[-1] < cfg.stall_m:
                break
        out["reached"].append(reached)
        for _ in range(goal.hold_steps):
            if act(goal):
                return _arrays(out)
    return _arrays(out)


def _arrays(out: dict) -> dict:
    out["hand_world_m"] = np.asarray(out["hand_world_m"], float).reshape(-1, 3)
    out["grip"] = np.asarray(out["grip"], float)
    return out
