"""The lock on the studio's door: no token, no page and no session; the right one opens it.

A real studio in process behind its door (app/door.py), a real websocket client for the
handshakes and Debian's Chromium for the sign-in page. Loopback without a token is what every
other browser test runs.
"""

from __future__ import annotations

import asyncio
import socket
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from app.config import StudioConfig
from app.door import COOKIE, LOGIN_PATH, TOKEN_HEADER, DoorError, is_loopback, read_token
from app.studio import StudioApp
from bench.browser_tabs import CHROMIUM, SKIP_DRAWS_JS

TOKEN = "correct-horse-battery-staple-42"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_studio_open_to_the_network_needs_a_token(tmp_path, monkeypatch):
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4") and not is_loopback("studio.lab")
    with pytest.raises(DoorError, match=r"--host 0.0.0.0 opens the studio to the network.*--token-file"):
        StudioApp(StudioConfig(host="0.0.0.0", port=_free_port(), warm_up=False))
    monkeypatch.delenv("SADIFF_STUDIO_TOKEN", raising=False)
    assert read_token() == ""
    (tmp_path / "short").write_text("abc\n")
    with pytest.raises(DoorError, match="has 3 characters; use at least 16"):
        read_token(str(tmp_path / "short"))
    with pytest.raises(DoorError, match="cannot read a token from"):
        read_token(str(tmp_path / "missing"))
    (tmp_path / "good").write_text(f"  {TOKEN}  \nsecond line\n")
    assert read_token(str(tmp_path / "good")) == TOKEN
    monkeypatch.setenv("SADIFF_STUDIO_TOKEN", TOKEN)
    assert read_token() == TOKEN
    assert TOKEN not in repr(StudioConfig(token=TOKEN))  # never printed with the settings


def _handshake(port: int, cookie: str | None) -> int | None:
    """The websocket handshake's refusal status (None: it was accepted)."""
    import viser
    from websockets.asyncio.client import connect
    from websockets.exceptions import InvalidStatus

    async def go():
        headers = {"Cookie": f"{COOKIE}={cookie}"} if cookie else None
        try:
            async with connect(
                f"ws://127.0.0.1:{port}/", subprotocols=[f"viser-v{viser.__version__}"], additional_headers=headers
            ):
                return None
        except InvalidStatus as e:
            return e.response.status_code

    # In a thread of its own: Playwright's sync API keeps an event loop running in this one.
    with ThreadPoolExecutor(1) as pool:
        return pool.submit(asyncio.run, go()).result()


def _get(url: str, headers: dict | None = None):
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}), timeout=10) as r:
            return r.status, r.headers, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.headers, e.read()


@pytest.mark.browser
@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} is missing")
def test_no_token_opens_no_session_and_the_right_one_opens_the_studio(launch_browser):
    from playwright.sync_api import expect

    port = _free_port()
    cfg = StudioConfig(port=port, task="push_puck", seed=1, display_px=96, warm_up=False, token=TOKEN, max_tabs=1)
    with StudioApp(cfg) as app:
        url = f"http://127.0.0.1:{port}"
        assert app.url == url and app.door is not None and app.server.get_port() != port
        # Without the cookie: the sign-in page instead of the studio, and no websocket.
        status, _, body = _get(url + "/")
        assert status == 200 and b"Access token" in body and b"viser" not in body.lower()
        assert _handshake(port, None) == 401
        assert _handshake(port, "0" * 64) == 401  # a made-up cookie
        status, headers, _ = _get(url + LOGIN_PATH, {TOKEN_HEADER: TOKEN[:-1] + "x"})
        assert status == 401 and headers.get("Set-Cookie") is None
        assert app.door.refused == 2 and app.door.logins_failed == 1
        assert app.tabs == {} and app.planner.queue.served == 0  # no session: nothing planned, nothing forwarded
        # The right token: a cookie (not the token), and the handshake goes through.
        status, headers, _ = _get(url + LOGIN_PATH, {TOKEN_HEADER: TOKEN})
        cookie = headers.get("Set-Cookie")
        assert status == 204 and "HttpOnly" in cookie and "SameSite=Strict" in cookie and TOKEN not in cookie
        value = cookie.split(";")[0].split("=", 1)[1]
        status, _, body = _get(url + "/", {"Cookie": f"{COOKIE}={value}"})
        assert status == 200 and b"Access token" not in body  # viser's page, through the door

        # In a browser, as an operator: a wrong token is said so; the right one opens the studio.
        browser = launch_browser()
        try:
            context = browser.new_context(viewport={"width": 1200, "height": 800})
            context.add_init_script(SKIP_DRAWS_JS)
            page = context.new_page()
            page.set_default_timeout(60_000)
            page.goto(url)
            page.get_by_label("Access token").fill("not the token at all")
            page.get_by_role("button", name="Open the studio").click()
            expect(page.get_by_text("That is not this studio's token.")).to_be_visible()
            assert app.tabs == {}
            page.get_by_label("Access token").fill(TOKEN)
            page.get_by_role("button", name="Open the studio").click()
            expect(page.get_by_text("detected", exact=False).first).to_be_visible(timeout=60_000)
            for _ in range(100):  # the tab is listed once its panels are built, just after they show
                if app.tabs:
                    break
                page.wait_for_timeout(100)
            assert len(app.tabs) == 1
            # The cookie is the browser's now: a second page needs no token, but meets the tab cap.
            page2 = context.new_page()
            page2.goto(url)
            expect(page2.get_by_text("The studio has 1 tabs open, its limit.", exact=False)).to_be_visible()
            assert len(app.tabs) == 1
            page2.close()
            page.close()
        finally:
            browser.close()
