"""``sadiff-planner``: planning as a Zenoh service, so planning scales past one machine.

    sadiff-planner [--name N] [--zenoh-config FILE] [--port 7447] [--listen] [--checkpoint DIR]
                   [--threads N]

A worker announces itself (``sadiff/planners/<name>/alive``) and answers queries on
``sadiff/planners/<name>/plan``: a :class:`PlanRequest` (JSON) in, a plan record
(:mod:`sadiff_core.plan`) out, or an error reply ``{"error": …, "kind": …}`` saying what was
wrong. A request names the observation either as a simulated scene (task, seed, variant: the
worker renders it) or as an RGB-D observation of one's own (the zip of
:mod:`sadiff_core.perception.observation_files`, base64). Requests are served one at a time per worker
(planning is CPU-bound); several workers share the requests of a :class:`PlannerClient`,
which sends each to the live worker with the fewest of its requests in flight.
"""

from __future__ import annotations

import argparse
import base64
import itertools
import json
import os
import signal
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path

import zenoh

from sadiff_core.model.config import PLAN_SAMPLER, PLAN_STEPS, SAMPLERS
from sadiff_core.plan import Plan, PlanError
from sadiff_core.planner import MAX_INSTRUCTION_CHARS
from sadiff_core.remote.keys import ROOT, check_name, planner_key
from sadiff_core.remote.liveliness import LiveNames
from sadiff_core.remote.queries import serve_queries
from sadiff_core.remote.zenoh_config import DEFAULT_PORT, ZenohConfig

__all__ = ["PlanRequest", "PlannerWorker", "PlannerClient", "RemotePlanningError", "main"]

MAX_REQUEST_BYTES = 16 * 2**20


class RemotePlanningError(RuntimeError):
    """A worker refused or failed a request (its reason), or none answered."""


@dataclass(frozen=True)
class PlanRequest:
    """What to plan.

    Attributes:
        instruction: what the robot should do.
        scene: {task, seed, variant} of a simulated scene, or None.
        observation_zip: an observation of one's own (zip bytes), or None; exactly one of the two.
        n_samples, steps, sampler, seed: the diffusion's. lam, use_prior: the lifting's. skill: forced, or "".
    """

    instruction: str
    scene: dict | None = None
    observation_zip: bytes | None = None
    n_samples: int = 4
    steps: int = PLAN_STEPS
    sampler: str = PLAN_SAMPLER
    seed: int = 0
    lam: float = 1.0
    use_prior: bool = True
    skill: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.instruction, str) or not self.instruction.strip():
            raise ValueError("the instruction is empty; type what the robot should do")
        if len(self.instruction) > MAX_INSTRUCTION_CHARS:
            raise ValueError(f"the instruction has {len(self.instruction)} characters; at most {MAX_INSTRUCTION_CHARS}")
        if (self.scene is None) == (self.observation_zip is None):
            raise ValueError(
                "a request names exactly one observation: a scene {task, seed, variant} or an observation zip"
            )
        if self.observation_zip is not None and 4 * (len(self.observation_zip) + 2) // 3 + 4096 > MAX_REQUEST_BYTES:
            raise ValueError(
                f"the observation zip is {len(self.observation_zip):,} bytes; a request holds at most "
                f"{3 * (MAX_REQUEST_BYTES - 4096) // 4:,} (base64 in JSON): plan it on this machine, "
                "or send a smaller image"
            )
        if self.scene is not None and not (isinstance(self.scene, dict) and {"task", "seed"} <= set(self.scene)):
            raise ValueError(f"scene must hold task and seed (and variant), got {self.scene!r}")
        if not (1 <= int(self.n_samples) <= 16 and 1 <= int(self.steps) <= 100):
            raise ValueError(f"n_samples must lie in 1…16 and steps in 1…100, got {self.n_samples}, {self.steps}")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {self.sampler!r}; accepted: {', '.join(SAMPLERS)}")

    def to_json(self) -> str:
        d = asdict(self)
        d["observation_zip"] = None if self.observation_zip is None else base64.b64encode(self.observation_zip).decode()
        return json.dumps(d)

    @classmethod
    def from_json(cls, data: bytes | str) -> "PlanRequest":
        if len(data) > MAX_REQUEST_BYTES:
            raise ValueError(f"the request is {len(data):,} bytes; at most {MAX_REQUEST_BYTES:,}")
        try:
            d = json.loads(data)
        except (ValueError, UnicodeDecodeError) as e:
            raise ValueError(f"the request is not JSON: {e}") from None
        if not isinstance(d, dict):
            raise ValueError("the request must be a JSON object")
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(
                f"unknown request fields {sorted(unknown)}; accepted: {', '.join(cls.__dataclass_fields__)}"
            )
        if d.get("observation_zip") is not None:
            try:
                d["observation_zip"] = base64.b64decode(d["observation_zip"], validate=True)
            except (ValueError, TypeError) as e:
                raise ValueError(f"observation_zip is not base64: {e}") from None
        try:
            return cls(**d)
        except TypeError as e:
            raise ValueError(f"malformed request: {e}") from None


@dataclass(frozen=True)
class WorkerConfig:
    """One planning worker: its ``name``, the flow model ``checkpoint``, its Zenoh session, and
    torch's CPU ``threads`` (None: torch's default)."""

    name: str = "planner"
    checkpoint: str = str(Path(__file__).resolve().parents[2] / "checkpoints" / "sadiff_flow")
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    threads: int | None = None

    def __post_init__(self) -> None:
        check_name(self.name)


class PlannerWorker:
    """The service (see the module docstring)."""

    def __init__(self, cfg: WorkerConfig) -> None:
        from sadiff_core.planner import Planner

        self.cfg = cfg
        if cfg.threads:
            import torch

            torch.set_num_threads(cfg.threads)
        self.planner = Planner.from_checkpoint(cfg.checkpoint)
        self._stop = threading.Event()
        self.session: zenoh.Session | None = None

    def start(self) -> "PlannerWorker":
        self.session = self.cfg.zenoh.open()
        self._queryable = self.session.declare_queryable(planner_key(self.cfg.name, "plan"))
        self._token = self.session.liveliness().declare_token(planner_key(self.cfg.name, "alive"))
        self._thread = threading.Thread(
            target=serve_queries, args=(self._queryable, self._answer, self._stop), daemon=True, name="planner-worker"
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self.session is not None:
            self.session.close()

    def plan(self, req: PlanRequest) -> Plan:
        """Plan one request here (what a query runs)."""
        from sadiff_core.lifting.lift import LiftSettings
        from sadiff_core.planner import PlannerConfig

        cfg = PlannerConfig(
            n_samples=int(req.n_samples),
            steps=int(req.steps),
            sampler=str(req.sampler),
            seed=int(req.seed),
            lift=LiftSettings(lam=float(req.lam), use_prior=bool(req.use_prior)),
            return_intermediates=False,
        )
        obs, objects, robot, ik, q0, grip0, scene = self._observation(req)
        return self.planner.plan(
            obs,
            req.instruction,
            objects,
            robot=robot,
            ik=ik,
            q0=q0,
            grip0=grip0,
            scene=scene,
            config=cfg,
            skill=req.skill or None,
        )

    def _observation(self, req: PlanRequest):
        from scenes.registry import make_episode
        from scenes.render import RenderConfig

        if req.scene is not None:
            sc = req.scene
            ep = make_episode(str(sc["task"]), int(sc["seed"]), str(sc.get("variant", "train")))
            with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
                obs = r.observe(ep.data)
            return (
                obs,
                ep.layout.objects,
                ep.robot,
                ep.ik,
                ep.q_cmd.copy(),
                ep.grip_cmd,
                {"task": ep.task.name, "seed": ep.seed, "variant": ep.variant},
            )
        from sadiff_core.perception.observation_files import load_observation, unzip_observation

        loaded = load_observation(*unzip_observation(req.observation_zip))
        return (loaded.observation, loaded.objects, *loaded.arm_start())

    def _answer(self, q: zenoh.Query) -> None:
        """Reply to one query with its plan, or with an error saying what was wrong."""
        try:
            req = PlanRequest.from_json(q.payload.to_bytes() if q.payload is not None else b"")
            plan = self.plan(req)
        except Exception as e:
            kind = "request" if isinstance(e, ValueError) else type(e).__name__
            q.reply_err(json.dumps({"error": str(e), "kind": kind, "worker": self.cfg.name}))
            return
        q.reply(q.key_expr, plan.to_json(), encoding=zenoh.Encoding.APPLICATION_JSON)


class PlannerClient:
    """Plans through the live workers of ``session``, least-loaded first (see the module docstring)."""

    def __init__(self, session: zenoh.Session, on_change=None) -> None:
        self.session = session
        self._lock = threading.Lock()
        self._inflight: dict[str, int] = {}
        self._rr = itertools.count()
        self._live = LiveNames(session, f"{ROOT}/planners/*/alive", on_change=on_change)

    def workers(self) -> list[str]:
        return self._live.names()

    def plan(self, req: PlanRequest, timeout_s: float = 120.0) -> tuple[Plan, str]:
        """(the plan, the worker that made it); raises :class:`RemotePlanningError`."""
        alive = self.workers()
        with self._lock:
            if not alive:
                raise RemotePlanningError("no planning worker is alive (start one: sadiff-planner)")
            k = next(self._rr) % len(alive)  # ties go round-robin
            name = min(alive[k:] + alive[:k], key=lambda n: self._inflight.get(n, 0))
            self._inflight[name] = self._inflight.get(name, 0) + 1
        try:
            for reply in self.session.get(planner_key(name, "plan"), payload=req.to_json(), timeout=timeout_s):
                if reply.ok is not None:
                    try:
                        return Plan.from_json(reply.ok.payload.to_bytes().decode()), name
                    except PlanError as e:
                        raise RemotePlanningError(f"worker {name} answered a malformed plan: {e}") from None
                err = reply.err.payload.to_bytes().decode(errors="replace")
                try:
                    msg = json.loads(err).get("error", err)
                except ValueError:
                    msg = err
                raise RemotePlanningError(f"worker {name}: {msg}")
            raise RemotePlanningError(f"worker {name} did not answer within {timeout_s:.0f} s")
        finally:
            with self._lock:
                self._inflight[name] -= 1

    def close(self) -> None:
        self._live.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="sadiff-planner", description="Serve planning requests over Zenoh.")
    ap.add_argument("--name", default=f"planner-{os.getpid()}", help="its key name (default planner-<pid>)")
    ap.add_argument("--zenoh-config", type=Path, default=None, help="a Zenoh JSON5 configuration (docs/zenoh.md)")
    ap.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"loopback port (default {DEFAULT_PORT})")
    ap.add_argument("--listen", action="store_true", help="listen on the port instead of connecting to it")
    ap.add_argument("--checkpoint", default=WorkerConfig.checkpoint, help="the flow model")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    args = ap.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    zcfg = ZenohConfig(file=args.zenoh_config) if args.zenoh_config else ZenohConfig.loopback(args.port, args.listen)
    try:
        worker = PlannerWorker(WorkerConfig(args.name, args.checkpoint, zcfg, args.threads)).start()
    except (ValueError, FileNotFoundError) as e:
        ap.error(str(e))
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    print(f"sadiff-planner {args.name} on {planner_key(args.name, 'plan')}", flush=True)
    done.wait()
    worker.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
