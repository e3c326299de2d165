"""Zenoh session configuration: loopback and no scouting unless a file says otherwise.

By default a session is a peer that listens on and connects to explicit ``tcp/127.0.0.1``
endpoints with multicast and gossip scouting off, so nothing is reachable from, or discovered
on, the network. ``--zenoh-config FILE`` replaces it with a Zenoh JSON5 configuration (for
instance ``docs/zenoh-tls.json5``: TLS links with user/password authentication; see
``docs/zenoh.md``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import zenoh

__all__ = ["ZenohConfig", "DEFAULT_PORT"]

DEFAULT_PORT = 7447


@dataclass(frozen=True)
class ZenohConfig:
    """Where a session listens and connects.

    Attributes:
        listen: endpoints to listen on (e.g. ``tcp/127.0.0.1:7447``); a process that finds its
            listen endpoint taken (another process listens there) only connects.
        connect: endpoints to connect to.
        file: a Zenoh JSON5 configuration file; when given it is used as is and the
            endpoints above are ignored.
    """

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = (f"tcp/127.0.0.1:{DEFAULT_PORT}",)
    file: Path | None = None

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
        c.insert_json5("mode", '"peer"')
        c.insert_json5("scouting/multicast/enabled", "false")
        c.insert_json5("scouting/gossip/enabled", "false")
        c.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        c.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        # Wait up to 1 s for the endpoints at open, then keep retrying in the background (a
        # process may start before the one it connects to, or outlive its restart).
        c.insert_json5("connect/timeout_ms", "1000")
        c.insert_json5("connect/exit_on_failure", "false")
        c.insert_json5("connect/retry", "{period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 1.5}")
        return c

    def open(self) -> zenoh.Session:
        """A Zenoh session with this configuration."""
        return zenoh.open(self.to_zenoh())
