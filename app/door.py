"""A lock on the studio's door: a shared secret in front of the page and its websocket.

viser serves the page and the websocket from one ``websockets`` server with no hook for
authentication. So when a token is set, viser listens on a loopback port of its own and the
door listens where the studio was asked to (``--host``/``--port``), in front of it:

- A browser without the door's cookie gets a small page that asks for the token once. It sends
  it in a header to ``/__sadiff/login``; the door compares it in constant time
  (:func:`hmac.compare_digest`) and answers with an ``HttpOnly``, ``SameSite=Strict`` cookie.
  The cookie holds an HMAC of the token, never the token itself.
- Every other request needs the cookie: the page's files are fetched from viser and passed on,
  and the websocket handshake is refused (HTTP 401) without it, so no session is opened and
  nothing can be planned or forwarded. With it, the door opens its own websocket to viser on the
  same path and passes the messages both ways, unchanged.

TLS is for a reverse proxy in front of the door (``docs/studio.md``): the cookie then travels
encrypted, and the proxy's ``X-Forwarded-Proto: https`` makes the door mark it ``Secure``.
"""

from __future__ import annotations

import asyncio
import hashlib
import hmac
import http
import os
import threading
import urllib.error
import urllib.request
from dataclasses import dataclass
from ipaddress import ip_address
from pathlib import Path

__all__ = ["Door", "DoorConfig", "DoorError", "is_loopback", "read_token"]

COOKIE = "sadiff_studio"
LOGIN_PATH = "/__sadiff/login"
TOKEN_HEADER = "X-Sadiff-Token"
MIN_TOKEN_CHARS = 16

_LOGIN_PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>SADiff Studio: sign in</title>
<style>body{font-family:sans-serif;margin:12vh auto;max-width:28em;color:#222}
input{width:100%;padding:.5em;font-size:1em;box-sizing:border-box}
button{margin-top:.8em;padding:.5em 1.2em;font-size:1em}#why{color:#b00;min-height:1.2em}</style></head>
<body><h2>SADiff Studio</h2>
<p>This studio is open to the network, so it asks for its access token (the one in its
<code>--token-file</code> or <code>$SADIFF_STUDIO_TOKEN</code>). This browser remembers it in a cookie.</p>
<form id="f"><label for="t">Access token</label><input id="t" type="password" autocomplete="current-password" autofocus>
<button type="submit">Open the studio</button><p id="why"></p></form>
<script>
document.getElementById("f").addEventListener("submit", async (e) => {
  e.preventDefault();
  const r = await fetch("__LOGIN__", {headers: {"__HEADER__": document.getElementById("t").value}});
  if (r.ok) { location.reload(); return; }
  document.getElementById("why").textContent = r.status === 401
    ? "That is not this studio's token." : "The studio answered " + r.status + ".";
});
</script></body></html>
""".replace("__LOGIN__", LOGIN_PATH).replace("__HEADER__", TOKEN_HEADER)


class DoorError(ValueError):
    """The token or the address cannot be used; the message says why and what is accepted."""


def is_loopback(host: str) -> bool:
    """Whether ``host`` binds this machine only ("127.0.0.1", "::1", "localhost")."""
    if host == "localhost":
        return True
    try:
        return ip_address(host).is_loopback
    except ValueError:
        return False  # a name: it may resolve to anything


def read_token(token_file: str = "", env: str = "SADIFF_STUDIO_TOKEN") -> str:
    """The studio's token: the file's first line (surrounding white space dropped), else ``$env``;
    "" when neither is given.

    Raises:
        DoorError: the file cannot be read, or the token is shorter than 16 characters.
    """
    if token_file:
        try:
            token = Path(token_file).read_text(encoding="utf-8").strip().splitlines()[0].strip()
        except (OSError, UnicodeDecodeError, IndexError) as e:
            raise DoorError(f"cannot read a token from {token_file}: {e or 'the file is empty'}") from None
    else:
        token = os.environ.get(env, "").strip()
        if not token:
            return ""
    if len(token) < MIN_TOKEN_CHARS:
        where = token_file or f"${env}"
        raise DoorError(
            f"the token in {where} has {len(token)} characters; use at least {MIN_TOKEN_CHARS} "
            "(for example: python -c 'import secrets; print(secrets.token_urlsafe(24))')"
        )
    return token


@dataclass(frozen=True)
class DoorConfig:
    """Args:
    host, port: where the door listens (the studio's public address).
    upstream_port: viser's own loopback port behind it.
    token: the shared secret (at least 16 characters).
    """

    host: str
    port: int
    upstream_port: int
    token: str

    def __post_init__(self) -> None:
        if len(self.token) < MIN_TOKEN_CHARS:
            raise DoorError(f"the door's token must have at least {MIN_TOKEN_CHARS} characters")


class Door:
    """The authenticating front of one studio (see the module docstring); runs its own thread.

    Attributes:
        refused: websocket handshakes refused for want of the cookie.
        logins: token checks that failed.
    """

    def __init__(self, config: DoorConfig) -> None:
        self.config = config
        self._cookie = hmac.new(config.token.encode(), b"sadiff-studio-cookie", hashlib.sha256).hexdigest()
        self.refused = 0
        self.logins_failed = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="sadiff-door", daemon=True)
        self._thread.start()
        self._ready.wait(30.0)
        if self._error is not None:
            raise DoorError(f"the door could not listen on {config.host}:{config.port}: {self._error}")

    # ------------------------------------------------------------ checks
    def _has_cookie(self, headers) -> bool:
        for header in headers.get_all("Cookie"):
            for part in header.split(";"):
                name, _, value = part.strip().partition("=")
                if name == COOKIE and hmac.compare_digest(value.encode(), self._cookie.encode()):
                    return True
        return False

    def _token_ok(self, given: str) -> bool:
        return hmac.compare_digest(given.encode(), self.config.token.encode())

    # ------------------------------------------------------------ serving
    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._serve())
        except BaseException as e:  # a port taken, say: said by the constructor
            self._error = e
            self._ready.set()
        finally:
            loop.close()

    async def _serve(self) -> None:
        from websockets.asyncio.server import serve

        self._stop = asyncio.Event()
        async with serve(
            self._proxy,
            self.config.host,
            self.config.port,
            process_request=self._process_request,
            select_subprotocol=lambda _conn, offered: offered[0] if offered else None,
            max_size=None,  # viser's own cap applies behind the door
            compression=None,
        ):
            self._ready.set()
            await self._stop.wait()

    def _response(self, status: http.HTTPStatus, body: bytes, content_type: str, extra: dict | None = None):
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        headers = Headers(
            {
                "Content-Type": content_type,
                "Content-Length": str(len(body)),
                "Cache-Control": "no-store",
                **(extra or {}),
            }
        )
        return Response(status.value, status.phrase, headers, body)

    async def _process_request(self, connection, request):
        path = request.path
        if path.partition("?")[0] == LOGIN_PATH:
            if self._token_ok(request.headers.get(TOKEN_HEADER, "")):
                secure = "; Secure" if request.headers.get("X-Forwarded-Proto", "") == "https" else ""
                cookie = f"{COOKIE}={self._cookie}; Path=/; HttpOnly; SameSite=Strict{secure}"
                return self._response(http.HTTPStatus.NO_CONTENT, b"", "text/plain", {"Set-Cookie": cookie})
            self.logins_failed += 1
            return self._response(http.HTTPStatus.UNAUTHORIZED, b"not this studio's token\n", "text/plain")
        upgrade = request.headers.get("Upgrade", "").lower() == "websocket"
        if not self._has_cookie(request.headers):
            if upgrade:
                self.refused += 1
                return self._response(http.HTTPStatus.UNAUTHORIZED, b"sign in first\n", "text/plain")
            return self._response(http.HTTPStatus.OK, _LOGIN_PAGE.encode(), "text/html; charset=utf-8")
        if upgrade:
            return None  # the handshake goes on; _proxy carries the session
        return await asyncio.to_thread(self._fetch, path, request.headers.get("Accept-Encoding", ""))

    def _fetch(self, path: str, accept_encoding: str):
        """The page's file ``path`` from viser, passed on as viser sent it."""
        req = urllib.request.Request(
            f"http://127.0.0.1:{self.config.upstream_port}{path}", headers={"Accept-Encoding": accept_encoding}
        )
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                body, status, headers = r.read(), r.status, r.headers
        except urllib.error.HTTPError as e:
            body, status, headers = e.read(), e.code, e.headers
        extra = {"Content-Encoding": headers.get("Content-Encoding", "identity")}
        return self._response(
            http.HTTPStatus(status), body, headers.get("Content-Type", "application/octet-stream"), extra
        )

    async def _proxy(self, client) -> None:
        """Carry one signed-in websocket to viser on the same path, messages unchanged."""
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed

        request = client.request
        host = request.headers.get("Host", "")
        protocols = [client.subprotocol] if client.subprotocol else None
        try:
            async with connect(
                f"ws://127.0.0.1:{self.config.upstream_port}{request.path}",
                subprotocols=protocols,
                additional_headers={"X-Forwarded-Host": host},
                max_size=None,
                compression=None,
                open_timeout=30,
            ) as upstream:

                async def pump(src, dst) -> None:
                    try:
                        async for message in src:
                            await dst.send(message)
                    except ConnectionClosed:
                        pass  # one side closed: close the other (below) and end this direction
                    finally:
                        await dst.close()

                await asyncio.gather(pump(client, upstream), pump(upstream, client))
        except (OSError, ConnectionClosed):
            await client.close(1011, "the studio behind the door is not answering")

    def close(self) -> None:
        """Stop listening (open sessions are closed)."""
        if self._loop is not None and self._stop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(10.0)
