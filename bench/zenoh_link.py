"""``sadiff-bench zenoh``: planning throughput over Zenoh workers, and the load of many clients.

    sadiff-bench zenoh [--requests 16] [--clients 8] [--stream 60] [--no-browser] [--tabs-draw-3d] [--json FILE]

Everything runs as real processes on this machine, on a loopback Zenoh port:

1. **Throughput** — 1 worker process (torch on 2 threads), then 2 (1 thread each): the same
   ``--requests`` scene requests from 4 concurrent callers; plans per second, and the
   latency p50 / p95.
2. **Load** — 2 workers and one executor; ``--clients`` concurrent clients (each its own
   Zenoh session, like separate studios) plan 3 instructions each through the workers and
   forward each plan to the executor; then a stream of ``--stream`` plans (copies of those,
   new ids) forwarded back to back. Reported: planning and acknowledgement latency p50 / p95,
   and how many plans or statuses were lost (forwarded without a final status).
3. **Studio tabs** — one studio with ``--zenoh`` and ``--clients`` tab sessions planning 3
   instructions each at once in the studio's own process (its planner and GL thread shared,
   as real tabs share them; drawing left out), each plan forwarded to the executor.
4. **Browser tabs** — the same, as an operator does it: ``--clients`` real tabs of Debian's
   Chromium (Playwright) on a studio process, each picking 3 scenes in turn, pressing *Plan*
   and *Forward plan*, and waiting for the final states in its page
   (:mod:`bench.browser_tabs`); a separate Zenoh client counts every status. The tabs' 3D view
   is built but not rasterised unless ``--tabs-draw-3d``. Left out with
   ``--no-browser`` or where Chromium or Playwright is missing (it says so).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np

__all__ = ["run_zenoh_bench", "main"]

SCENES = [
    ("pick_block_plate", "train"),
    ("push_puck", "train"),
    ("open_drawer", "train"),
    ("open_cabinet_door", "train"),
    ("pick_block_plate", "train"),
    ("push_puck", "train"),
]
REPO = Path(__file__).resolve().parents[1]


def _pct(xs: list[float]) -> dict:
    a = np.asarray(xs, float) * 1000
    return (
        {"p50_ms": float(np.percentile(a, 50)), "p95_ms": float(np.percentile(a, 95)), "n": int(len(a))}
        if len(a)
        else {"p50_ms": None, "p95_ms": None, "n": 0}
    )


def spawn_module(module: str, *args: str) -> subprocess.Popen:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", module, *args], cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )


def stop_processes(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()


def wait_for(pred, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > end:
            raise RuntimeError(f"timed out waiting for {what}")
        time.sleep(0.1)


def _requests(n: int, seed0: int):
    from sadiff_core.remote.planner_worker import PlanRequest
    from scenes.registry import make_episode

    out = []
    for i in range(n):
        task, variant = SCENES[i % len(SCENES)]
        seed = seed0 + i
        out.append(
            PlanRequest(
                make_episode(task, seed, variant).instruction, scene={"task": task, "seed": seed, "variant": variant}
            )
        )
    return out


def _throughput(port: int, n_workers: int, requests: list, callers: int = 4) -> dict:
    from sadiff_core.remote.planner_worker import PlannerClient
    from sadiff_core.remote.zenoh_config import ZenohConfig

    threads = str(max(1, 2 // n_workers))
    procs = [
        spawn_module("sadiff_core.remote.planner_worker", "--name", f"w{k}", "--port", str(port), "--threads", threads)
        for k in range(n_workers)
    ]
    session = ZenohConfig.loopback(port, listen=True).open()
    client = PlannerClient(session)
    try:
        wait_for(lambda: len(client.workers()) == n_workers, 120, f"{n_workers} workers")
        client.plan(requests[0], timeout_s=120)  # warm-up: each worker's first plan loads lazily
        if n_workers > 1:
            client.plan(requests[1], timeout_s=120)
        lat, by = [], {}

        def one(req):
            t = time.perf_counter()
            _, name = client.plan(req, timeout_s=300)
            lat.append(time.perf_counter() - t)
            by[name] = by.get(name, 0) + 1

        t0 = time.perf_counter()
        with ThreadPoolExecutor(callers) as pool:
            list(pool.map(one, requests))
        wall = time.perf_counter() - t0
        return {
            "workers": n_workers,
            "torch_threads_each": int(threads),
            "requests": len(requests),
            "wall_s": wall,
            "plans_per_s": len(requests) / wall,
            "latency": _pct(lat),
            "per_worker": by,
        }
    finally:
        client.close()
        session.close()
        stop_processes(procs)


def _load(port: int, clients: int, stream: int, state_dir: str) -> dict:
    from sadiff_core.remote.client import ExecutorClient
    from sadiff_core.remote.planner_worker import PlannerClient
    from sadiff_core.remote.zenoh_config import ZenohConfig

    procs = [
        spawn_module("sadiff_core.remote.planner_worker", "--name", f"w{k}", "--port", str(port), "--threads", "1")
        for k in range(2)
    ]
    procs.append(
        spawn_module(
            "sadiff_core.remote.executor",
            "--robot",
            "panda",
            "--name",
            "bench-arm",
            "--port",
            str(port),
            "--state-dir",
            state_dir,
        )
    )
    hub = ZenohConfig.loopback(port, listen=True).open()
    watcher = ExecutorClient(hub)
    try:
        planners = PlannerClient(hub)
        wait_for(
            lambda: len(planners.workers()) == 2 and "bench-arm" in watcher.executors(), 120, "workers and executor"
        )
        plan_lat, ack_lat, forwarded, errors, plans = [], [], [], [], []
        lock = threading.Lock()

        def studio(k: int) -> None:
            s = ZenohConfig.loopback(port).open()
            pc, ec = PlannerClient(s), ExecutorClient(s)
            try:
                wait_for(lambda: len(pc.workers()) == 2 and "bench-arm" in ec.executors(), 60, "discovery")
                for req in _requests(3, 70_000 + 10 * k):
                    t = time.perf_counter()
                    try:
                        plan, _ = pc.plan(req, timeout_s=300)
                    except Exception as e:
                        with lock:
                            errors.append(str(e))
                        continue
                    t1 = time.perf_counter()
                    r = ec.forward(plan.to_json(), plan.id, "bench-arm", timeout_s=30)
                    with lock:
                        plan_lat.append(t1 - t)
                        plans.append(plan)
                        forwarded.append((plan.id, r.acknowledged))
                        if r.acknowledged:
                            ack_lat.append(r.waited_s)
            finally:
                pc.close()
                ec.close()
                s.close()

        t0 = time.perf_counter()
        with ThreadPoolExecutor(clients) as pool:
            list(pool.map(studio, range(clients)))
        load_wall = time.perf_counter() - t0
        finals = {pid: watcher.wait_final(pid, 300) for pid, _ in forwarded}
        states = {}
        for st in finals.values():
            states[st.state if st else "lost"] = states.get(st.state if st else "lost", 0) + 1

        stream_ack, stream_ids = [], []
        if plans:
            t1 = time.perf_counter()
            for i in range(stream):
                p = dataclasses.replace(plans[i % len(plans)], id=uuid.uuid4().hex)
                r = watcher.forward(p.to_json(), p.id, "bench-arm", timeout_s=30)
                stream_ids.append((p.id, r.acknowledged))
                if r.acknowledged:
                    stream_ack.append(r.waited_s)
            sent_s = time.perf_counter() - t1
        else:
            sent_s = 0.0
        stream_finals = {pid: watcher.wait_final(pid, 600) for pid, _ in stream_ids}
        stream_states = {}
        for st in stream_finals.values():
            stream_states[st.state if st else "lost"] = stream_states.get(st.state if st else "lost", 0) + 1
        return {
            "clients": clients,
            "plans": len(forwarded),
            "planning_errors": errors,
            "wall_s": load_wall,
            "planning_latency": _pct(plan_lat),
            "ack_latency": _pct(ack_lat),
            "unacknowledged": sum(not a for _, a in forwarded),
            "final_states": states,
            "lost": states.get("lost", 0),
            "stream": {
                "plans": stream,
                "sent_s": sent_s,
                "ack_latency": _pct(stream_ack),
                "unacknowledged": sum(not a for _, a in stream_ids),
                "final_states": stream_states,
                "lost": stream_states.get("lost", 0),
            },
        }
    finally:
        watcher.close()
        hub.close()
        stop_processes(procs)


def _studio_tabs(tabs: int, state_dir: str) -> dict:
    """``tabs`` tab sessions of one studio process planning at once (each its own
    :class:`~app.session.Session`, sharing the studio's planner and GL thread as tabs do; the
    drawing is left out: the panels of in-process tabs would share one viser scene), each plan
    forwarded to the executor through the studio's Zenoh client."""
    from app.config import StudioConfig
    from app.session import Session
    from app.studio import StudioApp
    from bench.ports import free_port

    zport = free_port()
    with StudioApp(StudioConfig(port=free_port(), task=SCENES[0][0], seed=0, zenoh=True, zenoh_port=zport)) as app:
        proc = spawn_module(
            "sadiff_core.remote.executor",
            "--robot",
            "panda",
            "--name",
            "bench-arm",
            "--port",
            str(zport),
            "--state-dir",
            state_dir,
        )
        try:
            sessions = [Session(app.config, app.gl, app.detector, app.planner) for _ in range(tabs)]
            wait_for(lambda: "bench-arm" in app.executors.executors(), 120, "the executor")
            lat, errors, ids, unacked = [], [], [], []
            lock = threading.Lock()

            def tab(k: int) -> None:
                s = sessions[k]
                for j in range(3):
                    task, variant = SCENES[(k + j) % len(SCENES)]
                    ep = s.load(task, 80_000 + 10 * k + j, variant)
                    t = time.perf_counter()
                    try:
                        plan = s.plan_instruction(ep.instruction)
                    except Exception as e:
                        with lock:
                            errors.append(str(e))
                        continue
                    dt = time.perf_counter() - t
                    r = app.executors.forward(plan.to_json(), plan.id, "bench-arm", timeout_s=30)
                    with lock:
                        lat.append(dt)
                        ids.append(plan.id)
                        if not r.acknowledged:
                            unacked.append(plan.id)

            _ = app.planner.planner  # load the model before the clock starts
            t0 = time.perf_counter()
            with ThreadPoolExecutor(tabs) as pool:
                list(pool.map(tab, range(tabs)))
            wall = time.perf_counter() - t0
            finals = {pid: app.executors.wait_final(pid, 300) for pid in ids}
            states = {}
            for st in finals.values():
                states[st.state if st else "lost"] = states.get(st.state if st else "lost", 0) + 1
            return {
                "tabs": tabs,
                "plans": len(ids),
                "errors": errors,
                "wall_s": wall,
                "plan_latency": _pct(lat),
                "unacknowledged": len(unacked),
                "final_states": states,
                "lost": states.get("lost", 0),
            }
        finally:
            stop_processes([proc])


def _browser_tabs(tabs: int, state_dir: str, plans_per_tab: int = 3, draw_3d: bool = False) -> dict:
    """``tabs`` real browser tabs (one headless Chromium) on a studio process started with
    ``--zenoh``, all planning at once and forwarding each plan with the page's button to one
    executor process; a separate Zenoh client watches every status on the executor's keys.
    ``draw_3d``: let the pages rasterise their 3D view too. Off by default: that is the
    operator's machine's work, and here Chromium's software WebGL would take the studio's
    own 2 cores (with it on, the figure measures SwiftShader as much as the studio)."""
    from bench.browser_tabs import TabJob, run_tabs, start_studio, stop_process
    from bench.ports import free_port
    from sadiff_core.remote.client import ExecutorClient
    from sadiff_core.remote.zenoh_config import ZenohConfig
    from scenes.registry import make_episode

    zport, hport = free_port(), free_port()
    first = SCENES[0][0]
    studio = start_studio(hport, "--zenoh", "--zenoh-port", str(zport), "--task", first)
    procs = [
        spawn_module(
            "sadiff_core.remote.executor",
            "--robot",
            "panda",
            "--name",
            "bench-arm",
            "--port",
            str(zport),
            "--state-dir",
            state_dir,
        )
    ]
    watch = ZenohConfig.loopback(zport).open()
    watcher = ExecutorClient(watch)
    try:
        wait_for(lambda: "bench-arm" in watcher.executors(), 120, "the executor")

        def job(task: str, seed: int) -> TabJob:
            return TabJob(task, seed, make_episode(task, seed).instruction)

        jobs = [
            [job(SCENES[(k + j) % len(SCENES)][0], 90_000 + 10 * k + j) for j in range(plans_per_tab)]
            for k in range(tabs)
        ]
        t0 = time.perf_counter()
        results = run_tabs(
            f"http://127.0.0.1:{hport}",
            jobs,
            first,
            forward=True,
            timeout_s=600,
            warmup=job(first, 89_999),
            draw_3d=draw_3d,
        )
        wall = time.perf_counter() - t0
        forwarded = sum(r.forwarded for r in results)  # rows in the pages' Robots tables
        try:  # every plan the executor acknowledged, whoever sent it (none but the tabs here)
            wait_for(lambda: len(watcher.statuses()) >= forwarded, 60, "a status for every forwarded plan")
        except RuntimeError:
            pass  # counted below as unacknowledged
        finals = {pid: watcher.wait_final(pid, 300) for pid in watcher.statuses()}
        states: dict[str, int] = {}
        for st in finals.values():
            states[st.state if st else "lost"] = states.get(st.state if st else "lost", 0) + 1
        return {
            "tabs": tabs,
            "plans_per_tab": plans_per_tab,
            "draw_3d": draw_3d,
            "wall_s": wall,
            "plan_latency": _pct([x for r in results for x in r.plan_s]),
            "errors": [e for r in results for e in r.errors],
            "forwarded": forwarded,
            "final_in_pages": sum(r.final_in_page for r in results),
            "acknowledged": len(finals),
            "unacknowledged": max(0, forwarded - len(finals)),
            "final_states": states,
            "lost": states.get("lost", 0) + max(0, forwarded - len(finals)),
        }
    finally:
        watcher.close()
        watch.close()
        stop_processes(procs)
        stop_process(studio)


def run_zenoh_bench(
    requests: int = 16, clients: int = 8, stream: int = 60, browser: bool = True, draw_3d: bool = False
) -> dict:
    from bench.ports import free_port

    reqs = _requests(requests, 60_000)
    out = {"throughput": [_throughput(free_port(), n, reqs) for n in (1, 2)]}
    with TemporaryDirectory() as d:
        out["load"] = _load(free_port(), clients, stream, d)
    with TemporaryDirectory() as d:
        out["studio_tabs"] = _studio_tabs(clients, d)
    from bench.browser_tabs import browser_unavailable

    why = "--no-browser" if not browser else browser_unavailable()
    if why:
        out["browser_tabs"] = {"skipped": why}
    else:
        with TemporaryDirectory() as d:
            out["browser_tabs"] = _browser_tabs(clients, d, draw_3d=draw_3d)
    return out


def format_zenoh_bench(r: dict) -> str:
    lines = [
        "### planning workers",
        "",
        "| worker processes | torch threads each | plans/s | latency p50 ms | p95 ms | per worker |",
        "|---|---|---|---|---|---|",
    ]
    for t in r["throughput"]:
        lines.append(
            f"| {t['workers']} | {t['torch_threads_each']} | {t['plans_per_s']:.2f} | "
            f"{t['latency']['p50_ms']:.0f} | {t['latency']['p95_ms']:.0f} | {t['per_worker']} |"
        )
    a, b = r["throughput"]
    lines += ["", f"2 workers / 1 worker: {b['plans_per_s'] / a['plans_per_s']:.2f}× the throughput.", ""]
    ld = r["load"]
    s = ld["stream"]
    lines += [
        "### load",
        "",
        f"{ld['clients']} concurrent clients, {ld['plans']} plans through 2 workers, each forwarded to one executor "
        f"({len(ld['planning_errors'])} planning errors):",
        "",
        "| path | p50 ms | p95 ms |",
        "|---|---|---|",
        f"| planning request → plan | {ld['planning_latency']['p50_ms']:.0f} | {ld['planning_latency']['p95_ms']:.0f} |",
        f"| forward → acknowledged | {ld['ack_latency']['p50_ms']:.1f} | {ld['ack_latency']['p95_ms']:.1f} |",
        f"| stream of {s['plans']}: forward → acknowledged | {s['ack_latency']['p50_ms']:.1f} | "
        f"{s['ack_latency']['p95_ms']:.1f} |",
        "",
        f"Final states, clients' plans: {ld['final_states']} (unacknowledged {ld['unacknowledged']}, lost {ld['lost']}); "
        f"stream: {s['final_states']} (unacknowledged {s['unacknowledged']}, lost {s['lost']}).",
    ]
    st = r.get("studio_tabs")
    if st:
        lines += [
            "",
            "### studio tabs",
            "",
            f"{st['tabs']} tab sessions of one studio planning at once in its process, {st['plans']} plans "
            f"({len(st['errors'])} refused): instruction → plan p50 {st['plan_latency']['p50_ms']:.0f} ms, "
            f"p95 {st['plan_latency']['p95_ms']:.0f} ms; forwarded plans' final states {st['final_states']} "
            f"(unacknowledged {st['unacknowledged']}, lost {st['lost']}).",
        ]
    bt = r.get("browser_tabs")
    if bt and "skipped" in bt:
        lines += ["", f"### browser tabs: skipped ({bt['skipped']})"]
    elif bt:
        lines += [
            "",
            "### browser tabs",
            "",
            f"{bt['tabs']} Chromium tabs on one studio process (the browser on the same 2 cores; its 3D "
            f"view {'drawn' if bt['draw_3d'] else 'built, not rasterised'}), {bt['plans_per_tab']} plans each "
            f'at once ({len(bt["errors"])} errors): click on Plan → "Plan ready" in the page p50 '
            f"{bt['plan_latency']['p50_ms']:.0f} ms, p95 {bt['plan_latency']['p95_ms']:.0f} ms "
            f"({bt['plan_latency']['n']} plans, {bt['wall_s']:.0f} s in all); {bt['forwarded']} forwarded by "
            f"the pages' button, {bt['acknowledged']} acknowledged, {bt['final_in_pages']} shown final in the "
            f"pages; final states seen on Zenoh {bt['final_states']} (lost {bt['lost']}).",
        ]
        lines += [f"- {e}" for e in bt["errors"]]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="sadiff-bench zenoh", description=__doc__.split("\n\n")[0])
    ap.add_argument("--requests", type=int, default=16, help="planning requests per throughput run (default 16)")
    ap.add_argument("--clients", type=int, default=8, help="concurrent clients in the load run (default 8)")
    ap.add_argument("--stream", type=int, default=60, help="plans streamed to the executor (default 60)")
    ap.add_argument(
        "--no-browser",
        action="store_true",
        help="leave out the real browser tabs (they need Chromium and Playwright: pip install -e '.[test]')",
    )
    ap.add_argument(
        "--tabs-draw-3d",
        action="store_true",
        help="let the browser tabs rasterise their 3D view too (software WebGL on these cores)",
    )
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    args = ap.parse_args(argv)
    if args.requests < 2 or args.clients < 1 or args.stream < 0:
        ap.error("--requests must be ≥ 2, --clients ≥ 1 and --stream ≥ 0")
    os.environ.setdefault("MUJOCO_GL", "egl")
    r = run_zenoh_bench(
        args.requests, args.clients, args.stream, browser=not args.no_browser, draw_3d=args.tabs_draw_3d
    )
    print(format_zenoh_bench(r))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(r, indent=1, default=str))
        print(f"wrote {args.json}")
    return 0
