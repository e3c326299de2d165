"""An executor's journal: every plan state it reached, on disk, so a restart loses nothing.

One JSON line per state change (:class:`~sadiff_core.remote.status.PlanStatus`), appended,
flushed and fsynced before the status is published, so a plan the process was killed during
is found ``accepted`` or ``running`` at the next start and reported ``interrupted``; and a plan
id already in the journal is a duplicate, whenever it arrives. A torn last line (the process
killed mid-write) is skipped.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

from sadiff_core.remote.status import PlanStatus, StatusError

__all__ = ["Journal"]


class Journal:
    """The latest status of every plan this executor saw, backed by ``path`` (JSON lines)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self.latest: dict[str, PlanStatus] = {}
        if self.path.exists():
            for line in self.path.read_text(encoding="utf-8", errors="replace").splitlines():
                try:
                    st = PlanStatus.from_json(line)
                except StatusError:
                    continue  # a torn line from a killed process
                self.latest[st.plan_id] = st
        self._file = open(self.path, "a", encoding="utf-8")

    def record(self, status: PlanStatus) -> None:
        """Append ``status`` durably (flushed and fsynced) and make it the plan's latest."""
        with self._lock:
            self._file.write(status.to_json() + "\n")
            self._file.flush()
            os.fsync(self._file.fileno())
            self.latest[status.plan_id] = status

    def note(self, status: PlanStatus) -> None:
        """Make ``status`` the plan's latest in memory only (frequent progress, not worth an fsync)."""
        with self._lock:
            self.latest[status.plan_id] = status

    def get(self, plan_id: str) -> PlanStatus | None:
        with self._lock:
            return self.latest.get(plan_id)

    def unfinished(self) -> list[PlanStatus]:
        """Plans whose latest state is not final (the process stopped during them)."""
        with self._lock:
            return [s for s in self.latest.values() if not s.final]

    def close(self) -> None:
        with self._lock:
            self._file.close()
