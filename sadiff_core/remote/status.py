"""A forwarded plan's status, as published on ``sadiff/executors/<name>/status/<plan id>``.

States, in the order a plan passes them:

| state | meaning | final |
|---|---|---|
| received | the executor has the message (the sender's acknowledgement) | no |
| rejected | the safety gate (or parsing) refused it; ``reason`` says why; nothing moved | yes |
| accepted | it passed the gate and waits for the arm | no |
| running | the arm executes it; ``progress`` ∈ [0, 1] | no |
| succeeded / failed | executed; the task's verdict, in ``result`` | yes |
| interrupted | the executor stopped (or was restarted) during it | yes |
| error | the adapter raised; ``reason`` says what | yes |

A duplicate delivery of a plan id already seen is answered with that plan's latest status,
``duplicate`` true, and nothing runs again.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field

__all__ = ["PlanStatus", "STATES", "FINAL_STATES", "StatusError"]

STATES = ("received", "rejected", "accepted", "running", "succeeded", "failed", "interrupted", "error")
FINAL_STATES = frozenset({"rejected", "succeeded", "failed", "interrupted", "error"})


class StatusError(ValueError):
    """A malformed status message."""


@dataclass
class PlanStatus:
    """One status message (see the module docstring).

    Attributes:
        plan_id: the plan's id. executor: the executor's name. state: one of :data:`STATES`.
        reason: why (rejected, interrupted, error). progress: fraction of the ticks commanded.
        result: the verdict and final state (succeeded / failed): success, progress measures,
            final joints. duplicate: this answers a repeated delivery. time_s: Unix time sent.
        attempt: the plan's own ``attempt`` (a closed loop's re-plan: its index, the most
            allowed, the verdicts before it), echoed once the plan is read ({} otherwise).
    """

    plan_id: str
    executor: str
    state: str
    reason: str = ""
    progress: float = 0.0
    result: dict = field(default_factory=dict)
    duplicate: bool = False
    time_s: float = field(default_factory=time.time)
    attempt: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.state not in STATES:
            raise StatusError(f"state {self.state!r} is not one of {', '.join(STATES)}")

    @property
    def final(self) -> bool:
        return self.state in FINAL_STATES

    def to_json(self) -> str:
        return json.dumps(asdict(self), separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str | bytes) -> "PlanStatus":
        try:
            d = json.loads(text)
            return cls(**{k: d[k] for k in d if k in cls.__dataclass_fields__})
        except (json.JSONDecodeError, TypeError, KeyError) as e:
            raise StatusError(f"not a plan status: {e}") from None
