"""The flow model and its templates, loaded once and shared by every tab of the studio.

Loading the checkpoint takes seconds and its weights tens of megabytes, so the tabs share one
:class:`~sadiff_core.planner.Planner`. Sampling flows runs torch on every core, so one tab
samples at a time: the others wait in :attr:`PlannerService.queue`, served in turn
(:mod:`app.plan_queue`); the lifting
(:meth:`PlannerService.lift`) and the motion (:meth:`PlannerService.solve`, primitive and IK)
are numpy and run in each tab's own callback thread, several tabs at once. The tabs call these
three methods, never the planner itself, so the service decides what is serialised.
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Callable
from pathlib import Path

from app.plan_queue import PlanQueue
from sadiff_core.lifting.lift import LiftedFlows, LiftSettings
from sadiff_core.plan import Plan
from sadiff_core.planner import Planner, Proposal

__all__ = ["PlannerService"]


class PlannerService:
    """Lazily loaded shared planner.

    Args:
        checkpoint: the flow model's directory (with ``templates.json`` beside its weights).
        threads: torch threads for sampling (None: leave torch's default).
        get_one: how to get a checkpoint, said when there is none.
    """

    def __init__(
        self,
        checkpoint: str | Path,
        threads: int | None = None,
        get_one: str = "the repository ships checkpoints/sadiff_flow, or train one with `sadiff-train`",
    ) -> None:
        self.checkpoint = Path(checkpoint)
        self.threads = threads
        self.get_one = get_one
        self._planner: Planner | None = None
        self._load_lock = threading.Lock()
        self.queue = PlanQueue()
        """Turns at the sampler (one tab at a time on a small CPU, first come first served)."""
        self._anonymous = itertools.count(-1, -1)  # keys of callers that name no tab

    @property
    def planner(self) -> Planner:
        """The planner, loaded on first use.

        Raises:
            FileNotFoundError: no checkpoint at :attr:`checkpoint` (the message says how to get one).
        """
        with self._load_lock:
            if self._planner is None:
                if not (self.checkpoint / "config.json").is_file():
                    raise FileNotFoundError(
                        f"no flow model at {self.checkpoint} (expected its config.json); {self.get_one}"
                    )
                if self.threads:
                    import torch

                    torch.set_num_threads(self.threads)
                self._planner = Planner.from_checkpoint(self.checkpoint)
            return self._planner

    def load(self) -> Planner:
        """Load the planner now rather than at the first plan (the studio's warm-up)."""
        return self.planner

    @property
    def skills(self) -> list[str]:
        """Skills the templates cover (what the prior picker offers)."""
        t = self.planner.templates
        return list(t.modes) if t is not None else []

    def propose(
        self, *args, tab: int | None = None, on_wait: Callable[[int], None] | None = None, **kwargs
    ) -> Proposal:
        """:meth:`Planner.propose` (detection, skill, flow samples) in ``tab``'s turn.

        ``tab``: the asking tab's key (None: a caller of its own, queued like a tab);
        ``on_wait(n)``: told the plans ahead while it waits. Raises what :meth:`PlanQueue.turn` raises.
        """
        planner = self.planner
        with self.queue.turn(next(self._anonymous) if tab is None else tab, on_wait):
            return planner.propose(*args, **kwargs)

    def lift(self, proposal: Proposal, settings: LiftSettings | None = None) -> LiftedFlows:
        """:meth:`Planner.lift`: every flow sample of ``proposal`` lifted to 3D with ``settings``.

        Not in the sampler's queue: a lifting is tens of ms of numpy, and a tab tuning λ must
        not wait for another tab's sampling.
        """
        return self.planner.lift(proposal, settings)

    def solve(self, proposal: Proposal, **kwargs) -> Plan:
        """:meth:`Planner.solve`: the motion (primitive and IK) of ``proposal``'s lifting
        (keyword arguments as there: robot, ik, q0, grip0, scene, config, lifted, sample).
        Not in the sampler's queue, like :meth:`lift`."""
        return self.planner.solve(proposal, **kwargs)
