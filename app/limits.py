"""The studio's stated caps, each refused with a message that says so.

- open tabs (:attr:`StudioConfig.max_tabs`): a tab beyond the cap gets no session, only a
  message to close another;
- plans a minute per tab (:attr:`StudioConfig.max_plans_per_minute`): a plan over the rate is
  refused with when the next may start;
- upload sizes (:attr:`StudioConfig.max_upload_mib`): a bigger file is refused before it is
  decoded.
"""

from __future__ import annotations

import threading
import time
from collections import deque

from sadiff_core.planner import PlanningError

__all__ = ["LimitError", "PlanRate", "check_upload"]


class LimitError(PlanningError):
    """A cap of the studio's was reached; the message says which and what is accepted."""


class PlanRate:
    """At most ``per_minute`` plans in any 60 s window (a sliding window; 0: no cap).

    Args:
        per_minute: the cap.
        clock: seconds, monotonic (tests pass their own).
    """

    def __init__(self, per_minute: int, clock=time.monotonic) -> None:
        self.per_minute = per_minute
        self._clock = clock
        self._starts: deque[float] = deque()
        self._lock = threading.Lock()

    def take(self) -> None:
        """Count one plan now.

        Raises:
            LimitError: ``per_minute`` plans started in the last 60 s (the message says when
                the next may start).
        """
        if self.per_minute <= 0:
            return
        with self._lock:
            now = self._clock()
            while self._starts and now - self._starts[0] >= 60.0:
                self._starts.popleft()
            if len(self._starts) >= self.per_minute:
                wait_s = 60.0 - (now - self._starts[0])
                raise LimitError(
                    f"this tab has planned {len(self._starts)} times in the last minute, the studio's limit "
                    f"({self.per_minute} a minute, so that every tab gets its turn); the next plan can start "
                    f"in {max(wait_s, 0.1):.0f} s"
                )
            self._starts.append(now)


def check_upload(name: str, content: bytes, max_mib: float) -> None:
    """Refuse an upload over ``max_mib`` MiB.

    Raises:
        LimitError: the file is larger (its size and the cap in the message).
    """
    size_mib = len(content) / 2**20
    if size_mib > max_mib:
        raise LimitError(
            f"{name} is {size_mib:.1f} MiB; the studio accepts uploads of at most {max_mib:g} MiB "
            "(server.py --max-upload-mib)"
        )
