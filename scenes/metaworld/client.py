"""The project's side of Meta-World: a worker process in ``.venv-mw`` (:mod:`scenes.metaworld.worker`)
driven over a pipe, its frames as the pipeline's :class:`~robot.camera.Observation`.

Meta-World's world frame is the observation's base frame (``T_base_cam`` = the camera in it).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import subprocess
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robot.camera import Observation
from scenes.metaworld.protocol import FRAME_HEIGHT_PX, FRAME_WIDTH_PX, MAX_STEPS

__all__ = ["MetaWorldEnv", "MetaWorldError", "MetaWorldUnavailable", "Frame", "metaworld_python", "map_in_workers"]

ROOT = Path(__file__).resolve().parents[2]
PYTHON_ENV = "SADIFF_METAWORLD_PYTHON"
"""Environment variable naming the Meta-World environment's python (default ``.venv-mw/bin/python``)."""


class MetaWorldError(RuntimeError):
    """A request the Meta-World worker could not serve (its message says why)."""


class MetaWorldUnavailable(MetaWorldError):
    """No Meta-World environment to run the worker in."""


def metaworld_python() -> Path:
    """The Meta-World environment's python: ``$SADIFF_METAWORLD_PYTHON``, else ``.venv-mw/bin/python``.

    Raises:
        MetaWorldUnavailable: it does not exist (with how to create it).
    """
    p = Path(os.environ.get(PYTHON_ENV) or ROOT / ".venv-mw" / "bin" / "python")
    if not p.exists():
        raise MetaWorldUnavailable(
            f"no Meta-World environment at {p}: `./run tests` or `./run studio` creates .venv-mw from "
            f"requirements-metaworld.txt (or: python3 -m venv .venv-mw && .venv-mw/bin/pip install -r "
            f"requirements-metaworld.txt), or set {PYTHON_ENV} to a python that has metaworld==3.1.1"
        )
    return p


@dataclass
class Frame:
    """One camera frame of a Meta-World episode (the worker's ``frame``; shapes there).

    Attributes:
        observation: RGB-D, intrinsics, the camera in the world frame and the segmentation by body.
        hand_world_m: (3,) the end effector. body_world_m: {body: (3,)} every body's position.
        steps: environment steps taken so far. success: ``info["success"]`` at any step so far.
    """

    observation: Observation
    hand_world_m: np.ndarray
    body_world_m: dict[str, np.ndarray] = field(default_factory=dict)
    steps: int = 0
    success: bool = False

    @classmethod
    def from_reply(cls, f: dict) -> "Frame":
        obs = Observation(f["rgb"], f["depth_m"], f["K"], f["T_world_cam"], f["seg"], list(f["object_names"]))
        return cls(obs, np.asarray(f["hand_world_m"]), dict(f["body_world_m"]), int(f["steps"]), bool(f["success"]))


class MetaWorldEnv:
    """One Meta-World worker process; one episode at a time. Use as a context manager.

    Raises (every method):
        MetaWorldError: the worker refused the request (bad task, camera or action) or died.
    """

    def __init__(self, python: str | Path | None = None) -> None:
        exe = Path(python) if python is not None else metaworld_python()
        env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        self._proc = subprocess.Popen(
            [str(exe), "-m", "scenes.metaworld.worker"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env
        )

    def _ask(self, op: str, **kwargs) -> dict:
        if self._proc.poll() is not None:
            raise MetaWorldError(f"the Meta-World worker has exited (code {self._proc.returncode})")
        try:
            pickle.dump({"op": op, **kwargs}, self._proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self._proc.stdin.flush()
            reply = pickle.load(self._proc.stdout)
        except (BrokenPipeError, EOFError) as e:
            raise MetaWorldError(f"the Meta-World worker died during {op!r} (see its stderr above)") from e
        if "error" in reply:
            raise MetaWorldError(reply["error"])
        return reply

    def reset(
        self, task: str, seed: int, camera: str, width_px: int = FRAME_WIDTH_PX, height_px: int = FRAME_HEIGHT_PX
    ) -> Frame:
        """Start ``task`` (a :data:`~scenes.metaworld.protocol.TASKS` name) on ``seed``, seen from
        ``camera`` in frames of ``width_px`` × ``height_px`` (default the protocol's 320 × 240)."""
        reply = self._ask("reset", task=task, seed=int(seed), camera=camera, width_px=width_px, height_px=height_px)
        return Frame.from_reply(reply["frame"])

    def step(self, action, want_frame: bool = False) -> dict:
        """One environment step with ``action`` (4,): hand displacement (x, y, z) and grip, each
        in [−1, 1] (clipped). Returns {success, steps, reward, truncated, hand_world_m (3,)[, frame: Frame]}."""
        out = self._ask("step", action=np.asarray(action, float).tolist(), want_frame=want_frame)
        if "frame" in out:
            out["frame"] = Frame.from_reply(out["frame"])
        return out

    def frame(self) -> Frame:
        return Frame.from_reply(self._ask("frame"))

    def rgb(self, width_px: int, height_px: int) -> np.ndarray:
        """(height_px, width_px, 3) uint8: the camera's colour image alone (a playback's frame;
        cheaper than :meth:`frame`, which renders depth and segmentation too)."""
        return self._ask("rgb", width_px=int(width_px), height_px=int(height_px))["rgb"]

    def expert(self, max_steps: int = MAX_STEPS, frame_every: int = 0, frame_steps=None) -> dict:
        """The scripted expert run on from here: {success, steps, frames: [Frame], tracks: {body:
        (n, 4, 4) T_world_body at each step}}; frames every ``frame_every`` steps, or at the step
        counts ``frame_steps`` (0 = now); tracks with either."""
        steps = None if frame_steps is None else [int(k) for k in frame_steps]
        out = self._ask("expert", max_steps=int(max_steps), frame_every=int(frame_every), frame_steps=steps)
        out["frames"] = [Frame.from_reply(f) for f in out["frames"]]
        return out

    def close(self) -> None:
        if self._proc.poll() is None:
            with contextlib.suppress(MetaWorldError):  # it died on the way out: nothing left to close
                self._ask("close")
            self._proc.wait(timeout=30)

    def __enter__(self) -> "MetaWorldEnv":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def map_in_workers(work, jobs: list, workers: int) -> list:
    """``work(env, job)`` for every job, spread over ``workers`` threads, each with a Meta-World
    process of its own (:class:`MetaWorldEnv`; the work runs there, so threads suffice); the
    results in the jobs' order."""
    if not jobs:
        return []
    n = max(1, min(workers, len(jobs)))

    def run_share(k: int) -> list:
        with MetaWorldEnv() as env:
            return [(i, work(env, jobs[i])) for i in range(k, len(jobs), n)]

    with ThreadPoolExecutor(n) as pool:
        pairs = [p for part in pool.map(run_share, range(n)) for p in part]
    return [r for _, r in sorted(pairs, key=lambda p: p[0])]
