"""Text typed by the operator (or read from a file) shown in a markdown panel as typed.

viser renders every panel's text as Markdown, so an instruction such as ``move the *red* block``
or an error naming ``plan_v2.json`` would be reformatted (or break a table) unless its special
characters are escaped.
"""

from __future__ import annotations

__all__ = ["md_escape"]


def md_escape(text: str) -> str:
    """``text`` with markdown's special characters escaped (shown as typed)."""
    return "".join("\\" + c if c in "\\`*_[]<>#|" else c for c in text)
