"""Links that open a tab on a given scene, instruction and plan settings.

A link carries the tab's state: the episode (task, seed, variant), the instruction, the
sampling settings (samples, sampler, steps, sampling seed) and, once planned, the tuning (λ,
prior on or off, template, prior scale). Opening it builds that scene and fills the
instruction; Plan then makes the same plan, since every seed is in the link.

viser's page never tells the server its own address, but it honours a ``websocket`` search
parameter: the URL it connects its websocket to. A link is therefore the studio's page with
``?websocket=ws://HOST/open?<state>``; the server reads the state from the path of that
tab's websocket request (:func:`tab_request`). The address bar keeps the link as opened;
the tab's "Link to this tab" line always holds the current state's.
"""

from __future__ import annotations

import dataclasses
import math
import urllib.parse
from dataclasses import dataclass

__all__ = ["LinkError", "TabState", "link_for", "parse_link_query", "tab_request", "OPEN_PATH"]

OPEN_PATH = "/open"
"""The websocket path a link's tab connects to."""


class LinkError(ValueError):
    """A link's state that cannot be restored (the message says which field and what is accepted)."""


@dataclass(frozen=True)
class TabState:
    """What a link restores (None: the tab's default).

    Attributes:
        task, seed, variant: the episode. instruction: the instruction box's text.
        samples, sampler, steps, sample_seed: flow sampling.
        lam, use_prior, template, prior_scale: the lifting's tuning; template "" = the
            predicted skill's.
    """

    task: str
    seed: int
    variant: str
    instruction: str = ""
    samples: int | None = None
    sampler: str | None = None
    steps: int | None = None
    sample_seed: int | None = None
    lam: float | None = None
    use_prior: bool | None = None
    template: str | None = None
    prior_scale: float | None = None

    def query(self) -> str:
        """The state as a URL query string (fields at their default left out)."""
        pairs = []
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None or (f.name == "instruction" and not v):
                continue
            pairs.append((f.name, ("1" if v else "0") if isinstance(v, bool) else str(v)))
        return urllib.parse.urlencode(pairs, quote_via=urllib.parse.quote)


_INTS = ("seed", "samples", "steps", "sample_seed")
_FLOATS = ("lam", "prior_scale")


def parse_link_query(query: str) -> TabState:
    """A link's query string → its :class:`TabState`.

    Raises:
        LinkError: no task, a number that is not one, an unknown field.
    """
    fields = {f.name for f in dataclasses.fields(TabState)}
    raw: dict[str, str] = {}
    for key, value in urllib.parse.parse_qsl(query, keep_blank_values=True):
        if key not in fields:
            raise LinkError(f"the link has an unknown field {key!r}; accepted: {', '.join(sorted(fields))}")
        raw[key] = value
    if not raw.get("task"):
        raise LinkError("the link names no task (task=…)")
    out: dict = {"task": raw["task"], "variant": raw.get("variant", "train"), "seed": 0}
    for key, value in raw.items():
        if key in _INTS:
            try:
                out[key] = int(value)
            except ValueError:
                raise LinkError(f"the link's {key} must be a whole number, got {value!r}") from None
            if out[key] < 0:
                raise LinkError(f"the link's {key} must be ≥ 0, got {value!r}")
        elif key in _FLOATS:
            try:
                out[key] = float(value)
            except ValueError:
                raise LinkError(f"the link's {key} must be a number, got {value!r}") from None
            if not math.isfinite(out[key]):
                raise LinkError(f"the link's {key} must be finite, got {value!r}")
        elif key == "use_prior":
            if value not in ("0", "1"):
                raise LinkError(f"the link's use_prior must be 0 or 1, got {value!r}")
            out[key] = value == "1"
        elif key not in ("task",):
            out[key] = value
    return TabState(**out)


def link_for(host: str, state: TabState) -> str:
    """The link that opens ``state`` on the studio reached at ``host`` ("127.0.0.1:8080")."""
    ws = f"ws://{host}{OPEN_PATH}?{state.query()}"
    return f"http://{host}/?websocket={urllib.parse.quote(ws, safe='')}"


def tab_request(server, client_id: int) -> tuple[str, str]:
    """(host, query) of the tab ``client_id``'s websocket request: the address the browser used
    ("127.0.0.1:8080") and, when a link opened the tab, the link's query ("" otherwise, and
    ("", "") when the request cannot be read).

    viser keeps the connection in a private table (``_websock_server._live_connections``, viser
    1.1); if a later viser moves it, a link opens the default scene rather than fail.
    """
    conn = getattr(getattr(server, "_websock_server", None), "_live_connections", {}).get(client_id)
    request = getattr(conn, "request", None)
    if request is None:
        return "", ""
    path, _, query = str(request.path).partition("?")
    # Behind the door (app/door.py) viser sees the door's request: the browser's address is in
    # X-Forwarded-Host.
    host = request.headers.get("x-forwarded-host") or request.headers.get("host", "")
    return host, query if path == OPEN_PATH else ""
