"""The sending side: executors seen live, plans forwarded until acknowledged, their statuses.

:class:`ExecutorClient` keeps, from a Zenoh session:

- the executors alive now (their liveliness tokens, with history, so ones that started
  earlier are seen too);
- the latest status of every plan it forwarded (a subscriber on every executor's status keys).

:meth:`ExecutorClient.forward` puts a plan on ``sadiff/executors/<name>/plans`` with its id
attached and re-puts it every ``retry_s`` until the executor acknowledges it (any status for
that id: ``received`` and on) or ``timeout_s`` passes, and says which. A re-put after a lost
acknowledgement is harmless: the executor answers a repeated id with its latest status and
runs nothing twice. Zenoh callbacks only hand samples to channels; worker threads drain them.
"""

from __future__ import annotations

import json
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from sadiff_core.remote.keys import ROOT, check_name, executor_key
from sadiff_core.remote.liveliness import LiveNames
from sadiff_core.remote.status import PlanStatus, StatusError

__all__ = ["ExecutorClient", "ForwardResult"]


@dataclass
class ForwardResult:
    """What became of one forward.

    Attributes:
        plan_id, executor: what went where. acknowledged: a status came back in time.
        attempts: puts made. status: the first status received (None when not acknowledged).
        waited_s: from the first put to the acknowledgement (or the timeout).
    """

    plan_id: str
    executor: str
    acknowledged: bool
    attempts: int
    status: PlanStatus | None
    waited_s: float

    def describe(self) -> str:
        if not self.acknowledged:
            return (
                f"{self.executor} did not acknowledge plan {self.plan_id} in {self.waited_s:.1f} s "
                f"({self.attempts} deliveries); it may be down or unreachable"
            )
        return f"{self.executor} acknowledged plan {self.plan_id} ({self.status.state}) after {self.attempts} delivery(ies)"


class ExecutorClient:
    """Executors and plan statuses over ``session`` (see the module docstring).

    ``on_change``: called (on a worker thread) after the executor list or a status changes.
    """

    def __init__(self, session: zenoh.Session, on_change: Callable[[], None] | None = None) -> None:
        self.session = session
        self.on_change = on_change
        self._lock = threading.Condition()
        self._statuses: dict[str, PlanStatus] = {}
        self._history: dict[str, list[PlanStatus]] = {}
        self._closed = False
        self._live = LiveNames(session, f"{ROOT}/executors/*/alive", on_change=self._changed)
        self._status_sub = session.declare_subscriber(f"{ROOT}/executors/*/status/*")
        threading.Thread(target=self._status_loop, daemon=True, name="client-statuses").start()

    # ------------------------------------------------------------------ views
    def executors(self) -> list[str]:
        """Names of the executors alive now, sorted."""
        return self._live.names()

    def status(self, plan_id: str) -> PlanStatus | None:
        """The latest status seen for ``plan_id`` (None: none yet)."""
        with self._lock:
            return self._statuses.get(plan_id)

    def statuses(self) -> dict[str, PlanStatus]:
        """The latest status of every plan seen on any executor's status keys (forwarded by
        anyone), by plan id."""
        with self._lock:
            return dict(self._statuses)

    def history(self, plan_id: str) -> list[PlanStatus]:
        """Every status seen for ``plan_id``, in arrival order."""
        with self._lock:
            return list(self._history.get(plan_id, ()))

    def info(self, name: str, timeout_s: float = 2.0) -> dict | None:
        """The executor's own description (robot, version, state), or None if it does not answer."""
        for reply in self.session.get(executor_key(name, "info"), timeout=timeout_s):
            if reply.ok is not None:
                try:
                    return json.loads(reply.ok.payload.to_bytes())
                except ValueError:
                    return None
        return None

    def query_status(self, name: str, plan_id: str, timeout_s: float = 2.0) -> PlanStatus | None:
        """Ask the executor for the plan's status from its journal (after a reconnect, say)."""
        for reply in self.session.get(executor_key(name, f"status/{plan_id}"), timeout=timeout_s):
            if reply.ok is not None:
                try:
                    st = PlanStatus.from_json(reply.ok.payload.to_bytes())
                except StatusError:
                    continue
                self._note(st)
                return st
        return None

    # ------------------------------------------------------------------ forwarding
    def forward(
        self, payload: bytes | str, plan_id: str, executor: str, retry_s: float = 0.5, timeout_s: float = 5.0
    ) -> ForwardResult:
        """Deliver a plan's JSON to ``executor`` until acknowledged or ``timeout_s`` (see the module docstring)."""
        check_name(executor)
        data = payload.encode() if isinstance(payload, str) else bytes(payload)
        key = executor_key(executor, "plans")
        t0 = time.monotonic()
        attempts = 0
        with self._lock:
            known = len(self._history.get(plan_id, ()))
        while True:
            self.session.put(key, data, encoding=zenoh.Encoding.APPLICATION_JSON, attachment=plan_id.encode())
            attempts += 1
            deadline = min(time.monotonic() + retry_s, t0 + timeout_s)
            with self._lock:
                while len(self._history.get(plan_id, ())) <= known and time.monotonic() < deadline:
                    self._lock.wait(max(0.0, deadline - time.monotonic()))
                got = self._history.get(plan_id, ())
                if len(got) > known:
                    return ForwardResult(plan_id, executor, True, attempts, got[known], time.monotonic() - t0)
            if time.monotonic() >= t0 + timeout_s:
                return ForwardResult(plan_id, executor, False, attempts, None, time.monotonic() - t0)

    def wait_final(self, plan_id: str, timeout_s: float = 60.0) -> PlanStatus | None:
        """Block until the plan reaches a final state (or the timeout); returns its latest status."""
        end = time.monotonic() + timeout_s
        with self._lock:
            while time.monotonic() < end:
                st = self._statuses.get(plan_id)
                if st is not None and st.final:
                    return st
                self._lock.wait(max(0.0, end - time.monotonic()))
            return self._statuses.get(plan_id)

    def close(self) -> None:
        self._closed = True
        self._live.close()
        try:
            self._status_sub.undeclare()
        except Exception:
            pass  # the session is already closed

    # ------------------------------------------------------------------ threads
    def _status_loop(self) -> None:
        while not self._closed:
            try:
                s = self._status_sub.recv()
            except Exception:
                return
            try:
                st = PlanStatus.from_json(s.payload.to_bytes())
            except StatusError:
                continue
            self._note(st)

    def _note(self, st: PlanStatus) -> None:
        with self._lock:
            prev = self._statuses.get(st.plan_id)
            # statuses can cross on the wire: keep the newest, never let a late one undo a final state
            if prev is None or not prev.final or st.final:
                self._statuses[st.plan_id] = st
            self._history.setdefault(st.plan_id, []).append(st)
            self._lock.notify_all()
        self._changed()

    def _changed(self) -> None:
        if self.on_change is not None:
            try:
                self.on_change()
            except Exception:
                traceback.print_exc()  # a fault in the listener must not end the status tracking
