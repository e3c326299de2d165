"""The names alive under a key pattern, from Zenoh liveliness tokens (with history, so tokens
declared before we looked are seen too), kept current by a worker thread."""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable

import zenoh

from sadiff_core.remote.keys import name_from_key

__all__ = ["LiveNames"]


class LiveNames:
    """Names ``<name>`` of the live tokens ``sadiff/<kind>/<name>/alive`` matching ``pattern``.

    ``on_change``: called (on the worker thread) after a name appears or goes.
    """

    def __init__(self, session: zenoh.Session, pattern: str, on_change: Callable[[], None] | None = None) -> None:
        self._lock = threading.Lock()
        self._names: set[str] = set()
        self.on_change = on_change
        self._sub = session.liveliness().declare_subscriber(pattern, history=True)
        threading.Thread(target=self._loop, daemon=True, name=f"live-{pattern}").start()

    def names(self) -> list[str]:
        with self._lock:
            return sorted(self._names)

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:
            pass  # the session is already closed

    def _loop(self) -> None:
        while True:
            try:
                s = self._sub.recv()
            except Exception:
                return  # undeclared or the session closed
            try:
                name = name_from_key(s.key_expr)
            except ValueError:
                continue
            with self._lock:
                (self._names.add if s.kind == zenoh.SampleKind.PUT else self._names.discard)(name)
            if self.on_change is not None:
                try:
                    self.on_change()
                except Exception:
                    traceback.print_exc()  # a fault in the listener must not end the tracking
