"""Fair turns at the sampler and the studio's caps: real threads, a real studio in process."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from app.limits import LimitError, PlanRate, check_upload
from app.plan_queue import AlreadyWaitingError, PlanQueue, TabClosedError


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_until(cond, timeout_s: float = 10.0) -> None:
    t = time.monotonic()
    while not cond():
        assert time.monotonic() - t < timeout_s, "timed out"
        time.sleep(0.005)


def test_tabs_planning_in_loops_are_served_in_turn():
    """Three tabs ask again the moment their turn ends; a plain lock let one of them win
    again and again. Here the turns go round: every window of three turns has all three tabs."""
    q = PlanQueue()
    order: list[int] = []
    stop = threading.Event()

    def loop(tab: int) -> None:
        while not stop.is_set():
            with q.turn(tab):
                order.append(tab)
                time.sleep(0.002)

    threads = [threading.Thread(target=loop, args=(k,)) for k in range(3)]
    with q.turn(99):  # hold the sampler until all three wait
        for t in threads:
            t.start()
        _wait_until(lambda: len(q) == 3)
    _wait_until(lambda: len(order) >= 60)
    stop.set()
    for t in threads:
        t.join()
    for i in range(0, 57, 3):
        assert sorted(order[i : i + 3]) == [0, 1, 2], order[i : i + 3]


def test_a_waiting_tab_is_told_its_place_and_leaves_when_closed():
    q = PlanQueue()
    told: dict[int, list[int]] = {1: [], 2: []}
    errors: list[BaseException] = []
    served: list[int] = []

    def ask(tab: int) -> None:
        try:
            with q.turn(tab, on_wait=told[tab].append):
                served.append(tab)
        except TabClosedError as e:
            errors.append(e)

    with q.turn(0):
        a = threading.Thread(target=ask, args=(1,))
        a.start()
        _wait_until(lambda: len(q) == 1)
        b = threading.Thread(target=ask, args=(2,))
        b.start()
        _wait_until(lambda: told[2] == [2])  # tab 0 served, tab 1 before it
        with pytest.raises(AlreadyWaitingError, match="already waiting"):
            with q.turn(2):
                pass
        q.leave(1)  # tab 1 closes while it waits
        a.join(5)
        assert len(errors) == 1 and "closed while its plan waited" in str(errors[0])
        _wait_until(lambda: told[2] == [2, 1])  # one plan ahead now: the one being served
    b.join(5)
    assert served == [2] and told[1] == [1] and told[2] == [2, 1, 0] and len(q) == 0
    with q.turn(1):  # nothing of the closed tab was kept: its key may be used again
        pass


def test_plan_rate_refuses_over_the_cap_and_says_when_the_next_may_start():
    now = [0.0]
    rate = PlanRate(2, clock=lambda: now[0])
    rate.take()
    now[0] = 20.0
    rate.take()
    now[0] = 30.0
    with pytest.raises(LimitError, match=r"planned 2 times in the last minute.*2 a minute.*in 30 s"):
        rate.take()
    now[0] = 60.5  # the first plan left the window
    rate.take()
    PlanRate(0).take()  # 0: no cap
    check_upload("a.zip", b"x" * 1000, 0.001)
    with pytest.raises(LimitError, match=r"big.zip is 0.0 MiB; the studio accepts uploads of at most 0.001 MiB"):
        check_upload("big.zip", b"x" * 2000, 0.001)


def test_the_page_says_when_a_tab_reaches_the_plan_rate_or_an_upload_is_too_big():
    """In a real studio's panels: the third plan of a minute at a cap of 2 is refused in the
    error panel with the reason; an upload over the cap likewise, before it is decoded."""
    from viser import UploadedFile

    from app.config import StudioConfig
    from app.studio import StudioApp

    cfg = StudioConfig(
        port=_free_port(), task="push_puck", seed=1, display_px=96, warm_up=False, max_plans_per_minute=2,
        max_upload_mib=0.01,
    )  # fmt: skip
    with StudioApp(cfg) as app:
        p = app.new_tab(app.server.gui, app.server.scene)
        p.samples.value = 1
        p.steps.value = 4
        instruction = p.session.episode.instruction
        assert p.plan(instruction) and p.plan(instruction)
        assert not p.plan(instruction)
        assert "planned 2 times in the last minute, the studio's limit" in p.error_md.content
        assert p.error_md.visible
        assert not p._within_cap(UploadedFile("scene.zip", b"\0" * 20_000))
        assert "scene.zip is 0.0 MiB; the studio accepts uploads of at most 0.01 MiB" in p.error_md.content
        assert not p.planning.open_plan_file("plan.json", b"{" * 20_000)
        assert "at most 0.01 MiB" in p.planning.plan_md.content

    # A plan that waits for the sampler says how many are ahead, then plans; closed, it leaves.
    cfg = StudioConfig(port=_free_port(), task="push_puck", seed=1, display_px=96, warm_up=False)
    with StudioApp(cfg) as app:
        p = app.new_tab(app.server.gui, app.server.scene)
        p.samples.value = 1
        p.steps.value = 4
        instruction = p.session.episode.instruction
        assert p.plan(instruction)  # the model loads outside the wait below
        result: list[bool] = []
        with app.planner.queue.turn("another tab"):
            t = threading.Thread(target=lambda: result.append(p.plan(instruction)))
            t.start()
            _wait_until(lambda: "Waiting: 1 plan ahead of this tab's" in p.status_md.content)
        t.join(60)
        assert result == [True] and "Waiting" not in p.status_md.content
        with app.planner.queue.turn("another tab"):
            t = threading.Thread(target=lambda: result.append(p.plan(instruction)))
            t.start()
            _wait_until(lambda: len(app.planner.queue) == 1)
            p.close()  # the page closed while its plan waited
            t.join(10)
        assert result == [True, False] and len(app.planner.queue) == 0
