"""The History folder of a tab: its plans listed (:mod:`app.history`), any one re-opened, two
shown side by side — their lifted object paths overlaid in the 3D view, their numbers in a table."""

from __future__ import annotations

from collections.abc import Callable

import viser

from app.history import PlanHistory, comparison_rows
from app.plan_view import PlanView

__all__ = ["HistoryPanel"]

NONE = "—"


class HistoryPanel:
    """The History folder on ``gui``.

    Args:
        history: the tab's plans. plan_view: where the side-by-side paths are drawn.
        open_plan: makes a history entry's plan the tab's plan again (and draws it).
    """

    def __init__(
        self, gui: viser.GuiApi, history: PlanHistory, plan_view: PlanView, open_plan: Callable[[int], None]
    ) -> None:
        self.history = history
        self.plan_view = plan_view
        self._open_plan = open_plan
        self.shown: int | None = None
        with gui.add_folder("History", expand_by_default=False):
            self.table_md = gui.add_markdown(history.markdown())
            self.pick = gui.add_dropdown("Plan", [NONE], initial_value=NONE, hint="A plan of this tab")
            self.open_button = gui.add_button(
                "Open this plan", icon=viser.Icon.FOLDER_OPEN, disabled=True, hint="Show it again, re-tunable"
            )
            self.other = gui.add_dropdown("Compare with", [NONE], initial_value=NONE, hint="A second plan")
            self.compare_button = gui.add_button(
                "Side by side",
                icon=viser.Icon.LAYOUT_COLUMNS,
                disabled=True,
                hint="Overlay both plans' object paths in 3D and list their numbers",
            )
            self.compare_md = gui.add_markdown("")
        self.open_button.on_click(lambda _: self.open(int(self.pick.value)))
        self.compare_button.on_click(lambda _: self.compare(int(self.pick.value), int(self.other.value)))

    def refresh(self, shown: int | None = None) -> None:
        """Redraw the list and the pickers (``shown``: the entry the tab now shows)."""
        if shown is not None:
            self.shown = shown
        self.table_md.content = self.history.markdown(self.shown)
        options = [str(n) for n in reversed(self.history.numbers())] or [NONE]
        for dropdown, default in ((self.pick, 0), (self.other, 1)):
            keep = dropdown.value if dropdown.value in options else options[min(default, len(options) - 1)]
            if tuple(dropdown.options) != tuple(options):
                dropdown.options = options
            dropdown.value = keep
        has = options != [NONE]
        self.open_button.disabled = not has
        self.compare_button.disabled = len(options) < 2

    def open(self, number: int) -> None:
        """Make entry ``number``'s plan the tab's again."""
        self._open_plan(number)
        self.refresh(number)

    def compare(self, a: int, b: int) -> None:
        """Entries ``a`` and ``b`` side by side: paths in 3D, numbers in the table."""
        ea, eb = self.history.get(a), self.history.get(b)
        self.plan_view.show_comparison(
            [(f"#{ea.number}", ea.plan.centroid_base_m), (f"#{eb.number}", eb.plan.centroid_base_m)]
        )
        self.compare_md.content = comparison_rows(ea, eb)

    def clear_comparison(self) -> None:
        self.plan_view.show_comparison([])
        self.compare_md.content = ""
