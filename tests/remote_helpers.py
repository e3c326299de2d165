"""Plans and processes for the Zenoh tests: a smooth synthetic plan of a real scene, an
executor subprocess, a free loopback port."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from robot.commander import CONTROL_DT_S
from robot.ik import arm_ik
from robot.robots import robot_config
from sadiff_core.plan import Plan
from scenes.registry import make_episode

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def smooth_plan(
    task: str = "pick_block_plate",
    seed: int = 0,
    variant: str = "train",
    duration_s: float = 2.0,
    reach_rad: float = 0.3,
) -> Plan:
    """A plan record whose arm moves smoothly (minimum-jerk) from the episode's start to a pose
    ``reach_rad`` away on joints 1 and 4 and back: inside every limit the gate checks."""
    ep = make_episode(task, seed, variant)
    cfg = robot_config(ep.robot.name)
    q0 = ep.q_cmd.copy()
    K = int(round(duration_s / CONTROL_DT_S))
    s = np.linspace(0.0, 1.0, K)
    bump = 10 * s**3 - 15 * s**4 + 6 * s**5  # minimum jerk 0 → 1
    shape = np.sin(np.pi * bump)  # out and back
    dq = np.zeros(len(q0))
    dq[0], dq[3 if len(q0) > 3 else -1] = reach_rad, -reach_rad * 0.5
    q = q0 + shape[:, None] * dq
    ik = arm_ik(ep.robot.name)
    T = np.stack([ik.fk(qk) for qk in q])
    S, Tn, N = 1, 32, 4
    return Plan(
        instruction="wave",
        scene={"task": task, "seed": seed, "variant": variant},
        checkpoint={"path": "", "weights_sha256": ""},
        boxes=[],
        target="",
        skill="pick_place",
        skill_probs={},
        keypoints_px=np.zeros((N, 2)),
        flows_px=np.zeros((S, Tn, N, 2)),
        best=0,
        lam=1.0,
        use_prior=True,
        T_base_obj_rel=np.tile(np.eye(4), (Tn, 1, 1)),
        centroid_base_m=np.zeros((Tn, 3)),
        residual_px=np.zeros(Tn),
        converged=np.ones(Tn, bool),
        sample_scores=np.zeros(S),
        robot=cfg.name,
        joint_names=list(cfg.arm_joints),
        T_base_tcp=T,
        q_rad=q,
        qd_rad_s=np.gradient(q, CONTROL_DT_S, axis=0),
        dt_s=CONTROL_DT_S,
    )


def start_executor(name: str, port: int, state_dir: Path, robot: str = "panda", *extra: str) -> subprocess.Popen:
    """``sadiff-executor`` as a real process connecting to 127.0.0.1:port."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sadiff_core.remote.executor",
            "--robot",
            robot,
            "--name",
            name,
            "--port",
            str(port),
            "--state-dir",
            str(state_dir),
            *extra,
        ],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def wait_for(pred, timeout_s: float, what: str, every_s: float = 0.05):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(every_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def stop(proc: subprocess.Popen) -> str:
    """Terminate ``proc`` (kill if it lingers) and return its output."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    return proc.stdout.read() if proc.stdout else ""


def start_planner(name: str, port: int, *extra: str) -> subprocess.Popen:
    """``sadiff-planner`` as a real process connecting to 127.0.0.1:port."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "sadiff_core.remote.planner_worker", "--name", name, "--port", str(port), *extra],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
