"""A tab's plan history: every plan it made, what it was tuned to and what became of it.

Planning again or re-tuning used to throw the last plan away. The history keeps each plan
record (:class:`~sadiff_core.plan.Plan`, flows included, so an entry re-opens re-tunable) with
what the operator reads in a list: instruction, skill, λ / prior / template, the executed
sample's lifting score and the verdict (planned; ran: success or failure; forwarded: the
executor's state). Dragging the λ slider re-solves many times: the re-tunings of one plan
fold into one entry after the plan's own, which keeps the latest tuning, so the original and
the last tuning both stay. The oldest entries go beyond :attr:`HistoryConfig.max_entries`.

No viser here: the panel (:mod:`app.history_panel`) draws it; tests read it directly.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from app.markdown import md_escape
from sadiff_core.plan import Plan

__all__ = ["HistoryConfig", "HistoryEntry", "PlanHistory", "comparison_rows"]


@dataclass(frozen=True)
class HistoryConfig:
    """max_entries: plans kept per tab (a plan with K = 4 flows is about 0.3 MB)."""

    max_entries: int = 40

    def __post_init__(self) -> None:
        if not 1 <= self.max_entries <= 1000:
            raise ValueError(f"max_entries must lie in 1…1000, got {self.max_entries}")


@dataclass
class HistoryEntry:
    """One plan of the tab.

    Attributes:
        number: 1, 2, … in the order the tab made them (never reused).
        plan: the record. template: the prior's template ("" = the predicted skill's).
        retuned_from: the number of the entry this one re-tunes (None: a plan of its own).
        verdict: "planned", "ran: success", "ran: failure" or "forwarded: <state>".
    """

    number: int
    plan: Plan
    template: str = ""
    retuned_from: int | None = None
    verdict: str = "planned"

    @property
    def score(self) -> float:
        """The executed sample's lifting score (lower is better)."""
        return float(np.asarray(self.plan.sample_scores)[self.plan.best])

    @property
    def tuning(self) -> str:
        """ "λ 1.0 · prior on · template predicted"."""
        p = self.plan
        return f"λ {p.lam:g} · prior {'on' if p.use_prior else 'off'} · template {self.template or 'predicted'}"


@dataclass
class PlanHistory:
    """The tab's entries, newest last (thread-safe: viser callbacks run on a pool)."""

    config: HistoryConfig = field(default_factory=HistoryConfig)
    entries: list[HistoryEntry] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._lock = threading.Lock()
        self._next = 1

    def add(self, plan: Plan, template: str = "", retuned: bool = False) -> HistoryEntry:
        """Record ``plan``; ``retuned``: it re-solves the newest entry's flows (λ, prior,
        template or sample changed), and a run of such re-tunings keeps one entry."""
        with self._lock:
            last = self.entries[-1] if self.entries else None
            if retuned and last is not None and last.retuned_from is not None:
                last.plan, last.template, last.verdict = plan, template, "planned"
                return last
            entry = HistoryEntry(self._next, plan, template, last.number if retuned and last else None)
            self._next += 1
            self.entries.append(entry)
            del self.entries[: max(0, len(self.entries) - self.config.max_entries)]
            return entry

    def get(self, number: int) -> HistoryEntry:
        """The entry ``number``.

        Raises:
            KeyError: no such entry (never made, or dropped as too old).
        """
        with self._lock:
            for e in self.entries:
                if e.number == number:
                    return e
        raise KeyError(f"no plan #{number} in this tab's history (it keeps the last {self.config.max_entries})")

    def mark(self, plan_id: str, verdict: str) -> HistoryEntry | None:
        """Set the verdict of the entry holding plan ``plan_id`` (None: no such entry)."""
        with self._lock:
            for e in reversed(self.entries):
                if e.plan.id == plan_id:
                    e.verdict = verdict
                    return e
        return None

    def numbers(self) -> list[int]:
        with self._lock:
            return [e.number for e in self.entries]

    def markdown(self, shown: int | None = None) -> str:
        """The entries as a table, newest first; ``shown``'s number in bold."""
        with self._lock:
            entries = list(reversed(self.entries))
        if not entries:
            return "*No plans yet: each plan of this tab is listed here.*"
        rows = ["| # | instruction | skill | tuning | score | verdict |", "|---|---|---|---|---|---|"]
        for e in entries:
            num = f"**{e.number}**" if e.number == shown else str(e.number)
            if e.retuned_from is not None:
                num += f" (re-tuned #{e.retuned_from})"
            rows.append(
                f"| {num} | {md_escape(e.plan.instruction)} | {e.plan.skill} | {e.tuning} | {e.score:.2f} | {e.verdict} |"
            )
        return "\n".join(rows)


def comparison_rows(a: HistoryEntry, b: HistoryEntry) -> str:
    """Two entries' numbers side by side, as a markdown table."""

    def path_cm(p: Plan) -> float:
        c = np.asarray(p.centroid_base_m)
        return 100 * float(np.linalg.norm(c[-1] - c[0]))

    def rms(p: Plan) -> float:
        return float(np.nanmean(np.asarray(p.residual_px)[p.best]))

    rows = [
        f"| | #{a.number} | #{b.number} |",
        "|---|---|---|",
        f"| instruction | {md_escape(a.plan.instruction)} | {md_escape(b.plan.instruction)} |",
        f"| skill | {a.plan.skill} | {b.plan.skill} |",
        f"| tuning | {a.tuning} | {b.tuning} |",
        f"| executed sample | #{a.plan.best} | #{b.plan.best} |",
        f"| score (lower is better) | {a.score:.2f} | {b.score:.2f} |",
        f"| reprojection RMS | {rms(a.plan):.2f} px | {rms(b.plan):.2f} px |",
        f"| object moved (start → end) | {path_cm(a.plan):.1f} cm | {path_cm(b.plan):.1f} cm |",
        f"| motion | {len(a.plan.q_rad) * a.plan.dt_s:.1f} s | {len(b.plan.q_rad) * b.plan.dt_s:.1f} s |",
        f"| verdict | {a.verdict} | {b.verdict} |",
    ]
    return "\n".join(rows)
