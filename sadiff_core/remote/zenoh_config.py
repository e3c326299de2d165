"""Zenoh session configuration: loopback and no scouting unless a file says otherwise.

By default one process — the studio with ``--zenoh``, or any process started with
``--listen`` — is a Zenoh *router* listening on ``tcp/127.0.0.1:7447``, and the others
(executors, planning workers) are *clients* connecting to it: the router relays between them
(peers without scouting would only reach the process they connect to). Multicast and gossip
scouting are off, so nothing is reachable from, or discovered on, the network. A client
started before its router waits for it; one whose router restarts reconnects by itself.
``--zenoh-config FILE`` replaces it with a Zenoh JSON5 configuration (for instance
``docs/zenoh-tls.json5``: TLS links with user/password authentication; see ``docs/zenoh.md``).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

__all__ = ["ZenohConfig", "DEFAULT_PORT"]

DEFAULT_PORT = 7447


@dataclass(frozen=True)
class ZenohConfig:
    """Where a session listens and connects.

    Attributes:
        listen: endpoints to listen on (e.g. ``tcp/127.0.0.1:7447``): the session is a router.
        connect: endpoints to connect to (without ``listen``: the session is a client).
        file: a Zenoh JSON5 configuration file; when given it is used as is and the
            endpoints above are ignored.
        wait_s: how long :meth:`open` waits for a router to connect to (None: for ever).
    """

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = (f"tcp/127.0.0.1:{DEFAULT_PORT}",)
    file: Path | None = None
    wait_s: float | None = None

    @property
    def mode(self) -> str:
        """ "router" when it listens, else "client"."""
        return "router" if self.listen else "client"

    @classmethod
    def loopback(cls, port: int = DEFAULT_PORT, listen: bool = False) -> "ZenohConfig":
        """Connect to (and with ``listen``, also listen on) ``tcp/127.0.0.1:<port>``."""
        ep = f"tcp/127.0.0.1:{int(port)}"
        return cls(listen=(ep,) if listen else (), connect=() if listen else (ep,))

    def to_zenoh(self) -> zenoh.Config:
        if self.file is not None:
            path = Path(self.file)
            if not path.is_file():
                raise FileNotFoundError(f"Zenoh configuration {path} does not exist")
            try:
                return zenoh.Config.from_file(str(path))
            except Exception as e:  # zenoh raises its own ZError with the parser's message
                raise ValueError(f"Zenoh configuration {path} is not valid: {e}") from None
        c = zenoh.Config()
        c.insert_json5("mode", json.dumps(self.mode))
        c.insert_json5("scouting/multicast/enabled", "false")
        c.insert_json5("scouting/gossip/enabled", "false")
        c.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        c.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        # A client reconnects by itself when its router restarts; these set how quickly.
        c.insert_json5("connect/timeout_ms", "1000")
        c.insert_json5("connect/exit_on_failure", "false")
        c.insert_json5("connect/retry", "{period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 1.5}")
        return c

    def open(self) -> zenoh.Session:
        """A Zenoh session with this configuration; a client waits (up to ``wait_s``) for its
        router, saying once on stderr that it waits."""
        if self.file is not None or self.listen:
            return zenoh.open(self.to_zenoh())
        t0, said = time.monotonic(), False
        while True:
            try:
                return zenoh.open(self.to_zenoh())
            except zenoh.ZError as e:
                if self.wait_s is not None and time.monotonic() - t0 > self.wait_s:
                    raise ConnectionError(
                        f"no Zenoh router at {', '.join(self.connect)} after {self.wait_s:.0f} s "
                        f"(start the studio with --zenoh, or a process with --listen): {e}"
                    ) from None
                if not said:
                    print(
                        f"waiting for a Zenoh router at {', '.join(self.connect)} (the studio with --zenoh, or a "
                        f"process with --listen)…",
                        file=sys.stderr,
                        flush=True,
                    )
                    said = True
                time.sleep(0.5)
