"""The one way a tab shows a failure: a bold title and the reason in the panel where it
happened, and a red notification.

Every action of the panels ends in a message rather than a dead page; the message's text comes
from exceptions, which quote instructions, object phrases and file names, so it is escaped
before viser renders it as Markdown (an underscore in a file name must not start italics).
"""

from __future__ import annotations

import traceback
from collections.abc import Callable

import viser

from app.markdown import md_escape

__all__ = ["ErrorDisplay", "error_markdown"]


def error_markdown(title: str, text: str) -> str:
    """``**title.** text``, both escaped: how every error reads in a panel."""
    return f"**{md_escape(title)}.** {md_escape(text)}"


class ErrorDisplay:
    """Shows failures in a tab's markdown panels and as a notification.

    Args:
        notify: ``notify(title, body, colour)`` shows a notification in the tab
            (``client.add_notification``); None: the panels only.
    """

    def __init__(self, notify: Callable[[str, str, str], None] | None = None) -> None:
        self.notify = notify

    def show(self, title: str, error: Exception, *where: viser.GuiMarkdownHandle, expected: bool = False) -> str:
        """Show ``error`` under ``title`` in each panel of ``where`` (made visible) and notify.

        Args:
            expected: a refusal the operator can act on (a bad instruction, a malformed file):
                its message alone is shown. Otherwise the exception's type is named too and its
                traceback printed, for the bug report.
        Returns: the text shown after the title.
        """
        text = str(error) if expected else f"{type(error).__name__}: {error}"
        if not expected:
            traceback.print_exception(error)
        for md in where:
            md.content = error_markdown(title, text)
            md.visible = True
        if self.notify is not None:
            self.notify(title, text, "red")
        return text
