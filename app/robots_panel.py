"""The tab's "Robots (Zenoh)" folder: where plans are made (here or on Zenoh planning workers),
the executors seen live, Forward, and each forwarded plan's fate.

Shown only when the studio runs with ``--zenoh``. The executor list and the statuses come
from the app's :class:`~sadiff_core.remote.client.ExecutorClient`; :meth:`RobotsPanel.refresh`
redraws them (called by the app whenever the client sees a change, and after each plan).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import viser

from app.session import Session
from sadiff_core.remote.client import ExecutorClient

__all__ = ["RobotsPanel"]

NONE = "(no executor seen)"
HERE, WORKERS = "this machine", "Zenoh planning workers"
_STATE_COLOUR = {
    "succeeded": "rgb(30,150,60)",
    "failed": "rgb(210,40,40)",
    "rejected": "rgb(210,40,40)",
    "interrupted": "rgb(200,120,0)",
    "error": "rgb(210,40,40)",
}


class RobotsPanel:
    """Forwarding of the tab's plans to remote executors."""

    def __init__(self, gui: viser.GuiApi, session: Session, client: ExecutorClient, planners=None) -> None:
        self.session = session
        self.client = client
        self.planners = planners  # a PlannerClient, or None
        self._lock = threading.Lock()
        self.forwarded: list[tuple[str, str]] = []  # (plan id, executor), newest last
        self.on_state: Callable[[str, str], None] | None = None
        """on_state(plan id, state): called at each refresh for every forwarded plan listed."""
        self._last: str | None = None
        with gui.add_folder("Robots (Zenoh)"):
            self.plan_on = gui.add_dropdown(
                "Plan on",
                [HERE, WORKERS],
                initial_value=HERE,
                visible=planners is not None,
                hint="Plan here, or send the instruction to a planning worker (sadiff-planner)",
            )
            self.workers_md = gui.add_markdown("", visible=planners is not None)
            self.executors_md = gui.add_markdown("")
            self.executor = gui.add_dropdown(
                "Executor", [NONE], initial_value=NONE, hint="A robot executor on Zenoh (sadiff-executor)"
            )
            self.forward_button = gui.add_button(
                "Forward plan",
                icon=viser.Icon.SEND,
                disabled=True,
                hint="Send the shown plan to the executor; its safety gate checks it",
            )
            self.forwarded_md = gui.add_markdown("")
        self.forward_button.on_click(lambda _: self.forward())
        self.refresh()

    def forward(self) -> str:
        """Forward the tab's current plan to the chosen executor; returns what happened, in words."""
        plan = self.session.plan
        name = self.executor.value
        if plan is None:
            return self._say("*Plan an instruction first: there is no plan to forward.*")
        if name == NONE:
            return self._say("*No executor to forward to: start one with `sadiff-executor --robot panda`.*")
        self.forward_button.disabled = True
        try:
            r = self.client.forward(plan.to_json(), plan.id, name)
        finally:
            self.forward_button.disabled = False
        with self._lock:
            self.forwarded.append((plan.id, name))
        self.refresh()
        return self._say(r.describe() if not r.acknowledged else "")

    @property
    def plan_remotely(self) -> bool:
        return self.planners is not None and self.plan_on.value == WORKERS

    def _say(self, text: str) -> str:
        self._last = text or None
        self.refresh()
        return text

    def refresh(self) -> None:
        if self.planners is not None:
            workers = self.planners.workers()
            self.workers_md.content = (
                ("Planning workers: " + ", ".join(f"`{w}`" for w in workers))
                if workers
                else "*No planning worker seen. Start one: `sadiff-planner`.*"
            )
        names = self.client.executors()
        options = names or [NONE]
        if tuple(self.executor.options) != tuple(options):
            keep = self.executor.value if self.executor.value in options else options[0]
            self.executor.options = options
            self.executor.value = keep
        self.executors_md.content = (
            ("Executors seen: " + ", ".join(f"`{n}`" for n in names))
            if names
            else "*No executor seen. Start one: `sadiff-executor --robot panda`.*"
        )
        self.forward_button.disabled = self.session.plan is None or not names
        with self._lock:
            rows = list(self.forwarded[-8:])
        lines = [f"*{self._last}*"] if self._last else []
        if rows:
            lines += ["| plan | attempt | executor | state | detail |", "|---|---|---|---|---|"]
            for pid, name in reversed(rows):
                st = self.client.status(pid)
                state = st.state if st else "sent"
                if self.on_state is not None:
                    self.on_state(pid, state)
                colour = _STATE_COLOUR.get(state)
                shown = f"<span style='color:{colour}'>{state}</span>" if colour else state
                detail = ""
                if st is not None:
                    if st.state == "running":
                        detail = f"{100 * st.progress:.0f} %"
                    elif st.reason:
                        detail = st.reason.replace("|", "/")[:300]
                    elif st.result:
                        detail = (
                            "success by the task's predicate"
                            if st.result.get("success")
                            else "executed; the task's predicate says not done"
                        )
                a = st.attempt if st is not None else {}
                attempt = f"{a['index']} of ≤ {a['max']}" if a.get("index") else "—"
                lines.append(f"| `{pid[:8]}` | {attempt} | {name} | {shown} | {detail} |")
        self.forwarded_md.content = "\n".join(lines)
