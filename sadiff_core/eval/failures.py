"""Why a rollout failed: each failure assigned the stage where it went wrong, with its evidence.

The report is for the engineers, not the robot: besides the plan it reads the recorded run in
the simulator (every body's pose every few ticks). The stages, checked in this order:

| stage | the evidence |
|---|---|
| detection | the planner boxed another object as the target than the task's, or refused to read the scene |
| skill | the plan's skill is not the one the instruction asks for |
| motion planning | no executable motion (IK, reach, limits): the plan was infeasible |
| flow | the plan's intended end misses the goal, and so does the generated flow in the image |
| lifting | the flow ends on the goal in the image, but its lifted 3D end misses it |
| grasp | the hand closed but the object (or the part) never moved with it |
| transport | the object moved with the hand, then slipped before the release; the part stalled; a push left the object off the plan's end |
| release | the object was at the plan's end when the hand opened, and opening the hand moved it |
| physics after release | it was placed where the plan meant, and moved (rolled, bounced, spilled) afterwards |

A goal is the task's: the destination's footprint for a placement, the goal marker's 3 cm for a
push, the destination's rim for a pour. Openings have no place goal; their end is judged by the
part's joint. Each failure also gets a strip of camera frames (start, grasp, release, end) when
the report is asked for with a folder for them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from robot.camera import project_points
from robot.commander import CONTROL_DT_S

__all__ = ["STAGES", "diagnose", "failure_table"]

STAGES = (
    "detection",
    "skill",
    "motion planning",
    "flow",
    "lifting",
    "grasp",
    "transport",
    "release",
    "physics after release",
)
RECORD_EVERY = 5
"""Ticks between the recorded frames the diagnosis reads (``execute(record_every=…)``)."""
HELD_SLIP_M = 0.02
"""The object's distance from the hand may grow by this while held, metres."""
MOVED_M = 0.02
"""An object that moved less than this did not move, metres."""
PUSH_GOAL_M = 0.03
"""A push's goal: the object within this of the goal marker's centre (the pushing tasks' own)."""
OPEN_STALLED = 0.1
"""An opening that reached less than this fraction of its range never moved the part."""
GRIP_CLOSE_S = 0.6
"""The primitives' grip closes this long after the command (``grip(close=True, duration_s=0.6)``)."""
GRIP_OPEN_S = 0.5
"""… and opens this long after it (``grip(close=False, duration_s=0.5)``)."""
EXPECTED_SKILL = {"stacking": "pick_place", "wiping": "pushing"}
"""The skill each unseen skill should be read as (the paper's explanation)."""


def _events(plan) -> tuple[int | None, int | None]:
    """(tick the hand closes, tick it opens after that) of the plan, or None."""
    close = next((e["tick"] for e in plan.gripper if e["action"] == "close"), None)
    if close is None:
        return None, None
    opened = next((e["tick"] for e in plan.gripper if e["action"] == "open" and e["tick"] > close), None)
    return close, opened


def _frame(tick: int | None, n: int) -> int:
    return n - 1 if tick is None else min(n - 1, max(0, tick // RECORD_EVERY))


def _goal_xy(ep, plan) -> tuple[np.ndarray | None, float]:
    """The goal's centre (2,) and radius (m) for a placement or a push, from the simulator."""
    ref = next((o for o in ep.layout.objects if o.name != plan.target and o.role != "distractor"), None)
    if ref is None:
        return None, 0.0
    c = ep.body_pose(ref.body)[:2, 3]
    if plan.skill == "pushing":
        return c, PUSH_GOAL_M
    return c, float(min(ref.size_m[0], ref.size_m[1]))


def diagnose(
    ep,
    plan,
    res,
    *,
    expected_skill: str,
    expected_target: str,
    K: np.ndarray | None = None,
    T_base_cam: np.ndarray | None = None,
) -> dict:
    """The stage of one failed, executed (or infeasible) plan, and the evidence.

    Args:
        ep: the episode, after the run. plan: the plan (None: the planner refused).
        res: :class:`scenes.execute.ExecutionResult` recorded every :data:`RECORD_EVERY` ticks
            (None: not executed).
        expected_skill, expected_target: what the instruction asks for.
        K, T_base_cam: the camera the plan was made from (to check the flow in the image).
    """
    if plan is None:
        return {"stage": "detection", "why": "the planner refused to read the scene"}
    want = EXPECTED_SKILL.get(expected_skill, expected_skill)
    if plan.target != expected_target:
        return {"stage": "detection", "why": f"the target boxed is {plan.target}, not {expected_target}"}
    if plan.skill != want:
        return {"stage": "skill", "why": f"read as {plan.skill}, asked for {want}"}
    if not plan.feasible or res is None or res.body_poses is None:
        return {"stage": "motion planning", "why": "; ".join(plan.problems) or "no executable motion"}
    poses = res.body_poses
    n = len(poses)
    b = ep.model.body(ep.objects[plan.target].body).id
    tcp = ep.model.body(ep.robot.tcp_frame).id
    obj, hand = poses[:, b, :3], poses[:, tcp, :3]
    evidence = {"object_moved_m": round(float(np.linalg.norm(obj[-1] - obj[0])), 4)}
    if plan.skill in ("slide_opening", "hinge_opening"):
        frac = float(res.progress.get("open_fraction", 0.0))
        evidence["open_fraction"] = round(frac, 3)
        if frac < OPEN_STALLED:
            return {"stage": "grasp", "why": "the part never moved with the hand", "evidence": evidence}
        return {
            "stage": "transport",
            "why": f"the part stalled at {100 * frac:.0f} % of its range",
            "evidence": evidence,
        }
    end = plan.centroid_base_m[-1]
    goal, radius = _goal_xy(ep, plan)
    if goal is not None and plan.skill in ("pick_place", "pushing"):
        plan_miss = float(np.linalg.norm(end[:2] - goal))
        evidence["plan_end_from_goal_m"] = round(plan_miss, 4)
        if plan_miss > radius:
            stage, why = "flow", "the plan's end misses the goal"
            if K is not None and T_base_cam is not None:
                flow_end = plan.flows_px[plan.best, -1].mean(axis=0)
                goal_uv, _ = project_points(K, T_base_cam, np.array([goal[0], goal[1], end[2]]))
                r_px = radius * K[0, 0] / float(np.linalg.norm((np.linalg.inv(T_base_cam) @ [*end, 1.0])[:3]))
                evidence["flow_end_from_goal_px"] = round(float(np.linalg.norm(flow_end - goal_uv)), 1)
                if evidence["flow_end_from_goal_px"] <= max(r_px, 2.0):
                    stage, why = "lifting", "the flow ends on the goal in the image, its 3D lift misses it"
            return {"stage": stage, "why": why, "evidence": evidence}
    if plan.skill == "pushing":  # closed fingertips push: no grasp, the object follows them or not
        off = float(np.linalg.norm(obj[-1, :2] - end[:2]))
        evidence["object_end_from_plan_end_m"] = round(off, 4)
        if evidence["object_moved_m"] < MOVED_M:
            return {"stage": "transport", "why": "the fingertips never moved the object", "evidence": evidence}
        return {
            "stage": "transport",
            "why": f"the push left the object {100 * off:.1f} cm from the plan's end",
            "evidence": evidence,
        }
    close, opened = _events(plan)
    if close is None:
        return {"stage": "transport", "why": "the object did not reach the plan's end", "evidence": evidence}
    f_close = _frame(close + round(GRIP_CLOSE_S / CONTROL_DT_S), n)  # the grip has closed 0.6 s after the command
    f_open = _frame(opened, n)
    gap = np.linalg.norm(obj - hand, axis=1)
    carried = float(np.linalg.norm(obj[f_open] - obj[f_close]))
    hand_moved = float(np.linalg.norm(hand[f_open] - hand[f_close]))
    evidence.update(carried_m=round(carried, 4), hand_moved_m=round(hand_moved, 4))
    if hand_moved > MOVED_M and carried < 0.5 * hand_moved:
        return {"stage": "grasp", "why": "the hand closed but the object did not move with it", "evidence": evidence}
    slip = float(np.max(gap[f_close : f_open + 1]) - gap[f_close]) if f_open > f_close else 0.0
    evidence["slip_m"] = round(slip, 4)
    if slip > HELD_SLIP_M:
        return {
            "stage": "transport",
            "why": "the object slipped from the hand before the release",
            "evidence": evidence,
        }
    if plan.skill == "pouring":
        return {
            "stage": "physics after release",
            "why": "carried and tilted as planned; the contents missed",
            "evidence": evidence,
        }
    f_after = _frame((opened or 0) + round(GRIP_OPEN_S / CONTROL_DT_S), n)
    during = float(np.linalg.norm(obj[f_after] - obj[f_open]))
    evidence["moved_while_opening_m"] = round(during, 4)
    if during > MOVED_M:
        return {"stage": "release", "why": "opening the hand moved the object", "evidence": evidence}
    return {
        "stage": "physics after release",
        "why": "placed as planned, moved afterwards or missed the goal",
        "evidence": evidence,
    }


def camera_strip(ep, res, plan, path: Path) -> Path | None:
    """A PNG of the camera's frames at the start, the grasp, the release and the end of the run."""
    import mujoco
    from PIL import Image

    from scenes.render import RenderConfig

    if res is None or res.qpos is None:
        return None
    n = len(res.qpos)
    close, opened = _events(plan) if plan is not None else (None, None)
    picks = [0, _frame(close, n) if close is not None else n // 3, _frame(opened, n) if opened else 2 * n // 3, n - 1]
    tiles = []
    with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
        for f in picks:
            ep.data.qpos[:] = res.qpos[f]
            mujoco.mj_forward(ep.model, ep.data)
            tiles.append(r.observe(ep.data).rgb)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate(tiles, axis=1)).save(path)
    return path


def failure_table(records: list[dict]) -> dict:
    """skill → stage → count, over the records' failures (``record["failure"]``)."""
    out: dict[str, dict[str, int]] = {}
    for r in records:
        f = r.get("failure")
        if not f:
            continue
        row = out.setdefault(r.get("expected_skill") or r["skill"] or "—", {})
        row[f["stage"]] = row.get(f["stage"], 0) + 1
    return out
