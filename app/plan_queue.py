"""Fair turns at the flow sampler: the tabs are served in the order they asked, one plan each.

Sampling runs torch on every core, so one tab samples at a time. A plain lock is no queue:
the tab that has just released it can take it again before a waiting tab's thread wakes, so a
tab planning in a loop could starve the others. Here each tab has at most one plan waiting, and
the waiting plans are served first come, first served; since a tab asks again only after its
turn, that is round robin between the tabs that keep planning. A waiting tab is told how many
plans are ahead of it each time that changes, and a tab closed while waiting leaves the queue
(its planning thread gets :class:`TabClosedError`).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Hashable, Iterator
from contextlib import contextmanager

from sadiff_core.planner import PlanningError

__all__ = ["PlanQueue", "TabClosedError", "AlreadyWaitingError"]


class TabClosedError(PlanningError):
    """The tab closed while its plan waited for its turn."""


class AlreadyWaitingError(PlanningError):
    """The tab asked for a second turn while its first still waits."""


class PlanQueue:
    """First come, first served turns, at most one waiting per tab; thread-safe.

    Tabs are named by any hashable key (the studio uses small integers). The queue keeps
    nothing of a tab once its plan is served or has left: a tab that is closed asks no more
    (its panels refuse to plan), so no mark of it has to be kept.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._waiting: list[Hashable] = []
        self._serving: Hashable | None = None
        self._left: set[Hashable] = set()  # tabs that left while waiting: their threads raise
        self.served = 0
        self.waits: deque[tuple[Hashable, float]] = deque(maxlen=4096)
        """(tab, seconds from asking to being served) of the latest turns."""

    def _ahead(self, tab: Hashable) -> int:
        """Plans that will be served before ``tab``'s (the one being served counted); 0 when it
        is not waiting. Called under the lock."""
        if tab not in self._waiting:
            return 0
        return self._waiting.index(tab) + (self._serving is not None)

    @contextmanager
    def turn(self, tab: Hashable, on_wait: Callable[[int], None] | None = None) -> Iterator[None]:
        """Wait for ``tab``'s turn, then hold it for the ``with`` block.

        ``on_wait(n)`` is called (outside the queue's lock) whenever the number of plans ahead
        of this one changes while it waits, and with 0 when it is then served; never when it
        is served at once.

        Raises:
            AlreadyWaitingError: ``tab`` already has a plan waiting or being served.
            TabClosedError: ``tab`` left (:meth:`leave`) while it waited.
        """
        with self._cond:
            if tab in self._waiting or self._serving == tab:
                raise AlreadyWaitingError("a plan of this tab is already waiting for its turn; wait for it")
            self._waiting.append(tab)
            asked = time.monotonic()
            try:
                told = 0
                while not (self._serving is None and self._waiting[0] == tab):
                    ahead = self._ahead(tab)
                    if on_wait is not None and ahead != told:
                        told = ahead
                        self._cond.release()  # the callback may draw in the page: never under the lock
                        try:
                            on_wait(ahead)
                        finally:
                            self._cond.acquire()
                    else:
                        self._cond.wait()
                    if tab in self._left:
                        raise TabClosedError("the tab closed while its plan waited for its turn")
            except BaseException:
                self._left.discard(tab)
                if tab in self._waiting:
                    self._waiting.remove(tab)
                self._cond.notify_all()
                raise
            self._waiting.pop(0)
            self._serving = tab
            self.waits.append((tab, time.monotonic() - asked))
        if on_wait is not None and told:
            on_wait(0)  # served: whoever was told a place hears that the wait is over
        try:
            yield
        finally:
            with self._cond:
                self._serving = None
                self.served += 1
                self._cond.notify_all()

    def leave(self, tab: Hashable) -> None:
        """``tab`` closed: its waiting plan (if any) leaves the queue, its thread raises
        :class:`TabClosedError`; a plan being served finishes."""
        with self._cond:
            if tab in self._waiting:
                self._waiting.remove(tab)
                self._left.add(tab)
                self._cond.notify_all()

    def __len__(self) -> int:
        """Plans waiting (not the one being served)."""
        with self._cond:
            return len(self._waiting)
