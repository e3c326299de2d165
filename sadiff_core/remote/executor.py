"""``sadiff-executor``: a robot on Zenoh that takes plans, gates them, runs them, reports.

    sadiff-executor --robot panda|ur10 [--name N] [--zenoh-config FILE] [--port 7447] [--listen]
                    [--state-dir DIR]

The executor announces itself (a liveliness token, and an ``info`` queryable answering its
robot, version and state), subscribes to plans on its own key only
(``sadiff/executors/<name>/plans``; :mod:`sadiff_core.remote.keys`), and for each message:

1. reads the plan id from the message's attachment (or the JSON), and answers a repeated id
   with that plan's latest status, running nothing again;
2. records and publishes ``received`` — the sender's acknowledgement;
3. runs the safety gate (:mod:`sadiff_core.remote.safety`) and publishes ``rejected`` with the
   reasons, or ``accepted``;
4. a single runner thread executes accepted plans in order through the adapter (headless
   MuJoCo by default, :mod:`sadiff_core.remote.adapter`), publishing ``running`` with its
   progress and then ``succeeded`` / ``failed`` with the verdict and final joints.

Every state is journaled to disk before it is published (:mod:`sadiff_core.remote.journal`),
so a plan the executor was stopped or killed during is reported ``interrupted`` when it
starts again, and answered as such to any later query or duplicate. Zenoh callbacks never
block: the subscriber and queryables are channels drained by worker threads.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from sadiff_core.plan import VERSION as PLAN_VERSION
from sadiff_core.plan import Plan
from sadiff_core.remote.adapter import AdapterError, ExecutorAdapter, Interrupted, MujocoAdapter
from sadiff_core.remote.journal import Journal
from sadiff_core.remote.keys import check_name, executor_key
from sadiff_core.remote.queries import serve_queries
from sadiff_core.remote.safety import SafetyConfig, SafetyGate, Violation
from sadiff_core.remote.status import PlanStatus
from sadiff_core.remote.zenoh_config import DEFAULT_PORT, ZenohConfig

__all__ = ["ExecutorConfig", "Executor", "main"]

EXECUTOR_VERSION = "1"


@dataclass(frozen=True)
class ExecutorConfig:
    """One executor.

    Attributes:
        name: its key (``sadiff/executors/<name>/…``). robot: the arm.
        state_dir: where the journal lives (one file per executor name).
        zenoh: the session's endpoints or configuration file. safety: the gate's limits.
        progress_every_ticks: ticks between progress statuses.
    """

    name: str
    robot: str
    state_dir: Path = Path.home() / ".cache" / "sadiff" / "executors"
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    progress_every_ticks: int = 100

    def __post_init__(self) -> None:
        check_name(self.name)


class Executor:
    """The service (see the module docstring). Use as a context manager or call
    :meth:`start` and :meth:`stop`."""

    def __init__(self, cfg: ExecutorConfig, adapter: ExecutorAdapter | None = None) -> None:
        self.cfg = cfg
        self.adapter = adapter or MujocoAdapter(cfg.robot, progress_every=cfg.progress_every_ticks)
        if self.adapter.robot != cfg.robot:
            raise ValueError(f"the adapter drives {self.adapter.robot!r}, the executor is configured for {cfg.robot!r}")
        self.gate = SafetyGate(cfg.robot, cfg.safety)
        self.journal = Journal(Path(cfg.state_dir) / f"{cfg.name}.jsonl")
        self._runs: queue.Queue[Plan | None] = queue.Queue()
        self._stop = threading.Event()
        self._current: str | None = None
        self._runner: threading.Thread | None = None
        self.session: zenoh.Session | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "Executor":
        s = self.session = self.cfg.zenoh.open()
        key = lambda leaf: executor_key(self.cfg.name, leaf)  # noqa: E731
        for st in self.journal.unfinished():  # stopped or killed during these: say so, durably
            self._publish(
                PlanStatus(
                    st.plan_id,
                    self.cfg.name,
                    "interrupted",
                    reason=f"the executor stopped while the plan was {st.state}; it was not resumed",
                    progress=st.progress,
                )
            )
        self._token = s.liveliness().declare_token(key("alive"))
        self._plans = s.declare_subscriber(key("plans"))
        self._info_q = s.declare_queryable(key("info"))
        self._status_q = s.declare_queryable(key("status/*"))
        self._runner = threading.Thread(target=self._runner_loop, name="executor-runner", daemon=True)
        threads = [self._runner, threading.Thread(target=self._receive_loop, name="executor-receiver", daemon=True)]
        threads += [
            threading.Thread(
                target=serve_queries, args=(queryable, answer, self._stop), daemon=True, name=f"executor-{name}"
            )
            for name, queryable, answer in (
                ("info", self._info_q, self._answer_info),
                ("status", self._status_q, self._answer_status),
            )
        ]
        for t in threads:
            t.start()
        return self

    def stop(self) -> None:
        """Stop taking plans; a running plan is stopped and reported interrupted."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._runs.put(None)
        if self._runner is not None:
            self._runner.join(timeout=10)
        if self.session is not None:
            self.session.close()
        self.journal.close()

    def __enter__(self) -> "Executor":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def info(self) -> dict:
        return {
            "name": self.cfg.name,
            "robot": self.cfg.robot,
            "version": EXECUTOR_VERSION,
            "plan_version": PLAN_VERSION,
            "state": "running" if self._current else "idle",
            "current_plan": self._current,
            "queued": self._runs.qsize(),
            "max_payload_bytes": self.cfg.safety.max_payload_bytes,
            "pid": os.getpid(),
        }

    # ------------------------------------------------------------------ threads
    def _receive_loop(self) -> None:
        while not self._stop.is_set():
            try:
                sample = self._plans.recv()
            except Exception:
                return  # the session closed
            try:
                self._handle(sample)
            except Exception as e:  # never let one message end the service
                print(f"executor {self.cfg.name}: could not handle a message: {e}", file=sys.stderr)

    def _handle(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        plan_id = _attached_id(sample) or _id_in_json(payload)
        if plan_id is None:
            self._publish(
                PlanStatus(
                    "unidentified",
                    self.cfg.name,
                    "rejected",
                    reason="the message carries no plan id (attachment or JSON 'id'); it was ignored",
                ),
                record=False,
            )
            return
        seen = self.journal.get(plan_id)
        if seen is not None:
            self._publish(dataclasses.replace(seen, duplicate=True, time_s=time.time()), record=False)
            return
        self._publish(PlanStatus(plan_id, self.cfg.name, "received"))
        plan, violations = self.gate.parse(payload)
        if plan is not None and plan.id != plan_id:
            violations = [Violation("schema", f"the message's attached id {plan_id} is not the plan's id {plan.id}")]
        if plan is not None and not violations:
            try:
                violations = self.gate.check(plan, self.adapter.current_q(plan))
            except Exception as e:
                self._publish(PlanStatus(plan_id, self.cfg.name, "error", reason=f"the safety gate failed: {e}"))
                return
        if violations:
            self._publish(PlanStatus(plan_id, self.cfg.name, "rejected", reason="; ".join(map(str, violations))))
            return
        self._publish(PlanStatus(plan_id, self.cfg.name, "accepted", attempt=plan.attempt))
        self._runs.put(plan)

    def _runner_loop(self) -> None:
        while True:
            plan = self._runs.get()
            if plan is None or self._stop.is_set():
                if plan is not None:
                    self._publish(
                        PlanStatus(
                            plan.id, self.cfg.name, "interrupted", reason="the executor stopped before the plan ran"
                        )
                    )
                while not self._runs.empty():  # accepted but never started: say so
                    p = self._runs.get_nowait()
                    if p is not None:
                        self._publish(
                            PlanStatus(
                                p.id, self.cfg.name, "interrupted", reason="the executor stopped before the plan ran"
                            )
                        )
                return
            self._run(plan)

    def _run(self, plan: Plan) -> None:
        self._current = plan.id
        last = [0.0]

        def progress(f: float) -> None:
            last[0] = f
            self._publish(
                PlanStatus(plan.id, self.cfg.name, "running", progress=float(f), attempt=plan.attempt), record=f == 0.0
            )

        try:
            progress(0.0)
            result = self.adapter.execute(plan, progress, self._stop.is_set)
        except Interrupted as e:
            self._publish(
                PlanStatus(plan.id, self.cfg.name, "interrupted", reason=str(e), progress=last[0], attempt=plan.attempt)
            )
        except AdapterError as e:
            self._publish(
                PlanStatus(plan.id, self.cfg.name, "error", reason=str(e), progress=last[0], attempt=plan.attempt)
            )
        except Exception as e:
            self._publish(
                PlanStatus(
                    plan.id,
                    self.cfg.name,
                    "error",
                    reason=f"{type(e).__name__}: {e}",
                    progress=last[0],
                    attempt=plan.attempt,
                )
            )
        else:
            state = "succeeded" if result.get("success") else "failed"
            self._publish(PlanStatus(plan.id, self.cfg.name, state, progress=1.0, result=result, attempt=plan.attempt))
        finally:
            self._current = None

    def _answer_info(self, q: zenoh.Query) -> None:
        q.reply(q.key_expr, json.dumps(self.info()))

    def _answer_status(self, q: zenoh.Query) -> None:
        plan_id = str(q.key_expr).rsplit("/", 1)[-1]
        st = self.journal.get(plan_id)
        if st is not None:
            q.reply(executor_key(self.cfg.name, f"status/{plan_id}"), st.to_json())
        else:
            q.reply_err(json.dumps({"plan_id": plan_id, "reason": "this executor has not seen that plan"}))

    # ------------------------------------------------------------------ output
    def _publish(self, status: PlanStatus, record: bool = True) -> None:
        """Journal (unless ``record`` is false) and publish ``status`` on its plan's key."""
        if record:
            self.journal.record(status)
        elif not status.duplicate and status.state == "running":
            self.journal.note(status)  # progress: answered to queries, not fsynced
        if self.session is None:
            return
        key = executor_key(self.cfg.name, f"status/{status.plan_id}" if _key_safe(status.plan_id) else "status/invalid")
        try:
            self.session.put(key, status.to_json(), encoding=zenoh.Encoding.APPLICATION_JSON)
        except Exception as e:
            print(
                f"executor {self.cfg.name}: could not publish {status.state} of {status.plan_id}: {e}", file=sys.stderr
            )


def _attached_id(sample: zenoh.Sample) -> str | None:
    att = sample.attachment
    if att is None:
        return None
    try:
        text = att.to_bytes().decode("ascii")
    except UnicodeDecodeError:
        return None
    return text if _key_safe(text) else None


def _id_in_json(payload: bytes) -> str | None:
    try:
        d = json.loads(payload)
    except (ValueError, UnicodeDecodeError):
        return None
    pid = d.get("id") if isinstance(d, dict) else None
    return pid if isinstance(pid, str) and _key_safe(pid) else None


def _key_safe(plan_id: str) -> bool:
    return 0 < len(plan_id) <= 64 and all(c.isalnum() or c in "-_" for c in plan_id) and plan_id.isascii()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="sadiff-executor",
        description="Take plans over Zenoh, check them, run them in headless MuJoCo, report their status.",
    )
    ap.add_argument("--robot", required=True, choices=["panda", "ur10"], help="the arm this executor drives")
    ap.add_argument("--name", default=None, help="its key name (default: the robot's name)")
    ap.add_argument(
        "--zenoh-config",
        type=Path,
        default=None,
        help="a Zenoh JSON5 configuration (default: loopback, scouting off; see docs/zenoh.md)",
    )
    ap.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"loopback port (default {DEFAULT_PORT})")
    ap.add_argument("--listen", action="store_true", help="listen on the port instead of connecting to it")
    ap.add_argument("--state-dir", type=Path, default=ExecutorConfig.state_dir, help="where the journal lives")
    ap.add_argument("--max-age-s", type=float, default=SafetyConfig.max_age_s, help="oldest plan accepted, seconds")
    ap.add_argument(
        "--realtime", action="store_true", help="run the simulation no faster than wall time (the pace of a real arm)"
    )
    args = ap.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    zcfg = ZenohConfig(file=args.zenoh_config) if args.zenoh_config else ZenohConfig.loopback(args.port, args.listen)
    try:
        cfg = ExecutorConfig(
            name=args.name or args.robot,
            robot=args.robot,
            state_dir=args.state_dir,
            zenoh=zcfg,
            safety=SafetyConfig(max_age_s=args.max_age_s),
        )
        ex = Executor(cfg, MujocoAdapter(cfg.robot, cfg.progress_every_ticks, realtime=args.realtime)).start()
    except (ValueError, FileNotFoundError) as e:
        ap.error(str(e))
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    print(
        f"sadiff-executor {cfg.name} ({cfg.robot}) on {executor_key(cfg.name, 'plans')}; journal {ex.journal.path}",
        flush=True,
    )
    done.wait()
    ex.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
