"""Was a plan's goal met? Judged from a new camera observation alone, as a robot would judge it.

After a plan runs, the camera observes the scene again. The detector boxes the plan's target
and reference in the new frame. The target's observed displacement is then compared with the
displacement the plan intended:

    d_obs = median(points_after) − median(points_before)        observed, base frame, metres
    d_int = c_T − c_1                                           the lifted centroid path's end − start

Both medians come from the same detector's depth points (``detection_points_base``), so the
bias of a median against the keypoints' centroid cancels. Per skill:

| skill | met when |
|---|---|
| pick_place, stacking | the target rests within ``place_tol_m`` (horizontally) of the intended end |
| pushing, wiping | the target is within ``push_tol_m`` (horizontally) of the intended end |
| slide_opening, hinge_opening | the part moved at least ``open_progress`` of the intended way |
| pouring | the source moved at all (``moved_m``): a pour that ran cannot be poured again |

Nothing here reads the simulator's state or the task's success predicate. The thresholds
were chosen on the development seeds 500000–500024 (``sadiff-eval --seeds 500000-500024``),
never on the evaluation seeds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from robot.camera import Observation
from sadiff_core.perception.detect import DescribedObject, DetectionError, Detector, detection_points_base
from sadiff_core.plan import Plan

__all__ = ["OutcomeConfig", "Outcome", "observe_outcome"]

PLACING = ("pick_place", "stacking")
PUSHING = ("pushing", "wiping")
OPENING = ("slide_opening", "hinge_opening")


@dataclass(frozen=True)
class OutcomeConfig:
    """Thresholds of the observed verdict (see the module docstring).

    Attributes:
        place_tol_m: a placed object's horizontal distance from the intended end, metres.
        push_tol_m: a pushed object's horizontal distance from the intended end, metres.
        open_progress: the fraction of the intended displacement a part must have moved.
        moved_m: below this displacement an object counts as not moved, metres.
        min_points: fewer observed depth points of the target than this: not seen.
    """

    place_tol_m: float = 0.03
    push_tol_m: float = 0.03
    open_progress: float = 0.6
    moved_m: float = 0.02
    min_points: int = 5

    def __post_init__(self) -> None:
        for name in ("place_tol_m", "push_tol_m", "moved_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.open_progress <= 1:
            raise ValueError(f"open_progress must lie in (0, 1], got {self.open_progress}")


@dataclass(frozen=True)
class Outcome:
    """The observed verdict of one executed plan.

    Attributes:
        met: whether the goal is seen met.
        reason: why, in words (for the studio and the failure report).
        observed_disp_m: (3,) the target's observed displacement, base frame (None: not seen).
        intended_disp_m: (3,) the displacement the plan intended.
        error_m: horizontal distance between them, metres (None: not seen).
        progress: observed displacement along the intended one, as a fraction of it.
    """

    met: bool
    reason: str
    observed_disp_m: np.ndarray | None
    intended_disp_m: np.ndarray
    error_m: float | None
    progress: float | None

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("observed_disp_m", "intended_disp_m"):
            d[k] = None if d[k] is None else [round(float(v), 4) for v in d[k]]
        return d


def _target_median(detector: Detector, obs: Observation, plan: Plan, objects, min_points: int) -> np.ndarray | None:
    try:
        boxes = detector.detect(obs, plan.instruction, objects)
    except DetectionError:
        return None
    box = next((b for b in boxes if b.name == plan.target), None)
    if box is None:
        return None
    pts = detection_points_base(obs, box)
    return np.median(pts, axis=0) if len(pts) >= min_points else None


def observe_outcome(
    detector: Detector,
    before: Observation,
    after: Observation,
    plan: Plan,
    objects: Sequence[DescribedObject],
    config: OutcomeConfig | None = None,
) -> Outcome:
    """Judge ``plan`` from the observations ``before`` and ``after`` it ran (module docstring).

    Args:
        detector: boxes the plan's target in both frames (by the plan's instruction).
        before, after: the camera's frames the plan was made from and after it ran.
        plan: the executed plan (its skill, target and lifted centroid path).
        objects: the scene's object descriptors.
    """
    cfg = config or OutcomeConfig()
    intended = np.asarray(plan.centroid_base_m[-1] - plan.centroid_base_m[0], float)
    c0 = _target_median(detector, before, plan, objects, cfg.min_points)
    c1 = _target_median(detector, after, plan, objects, cfg.min_points)
    if c0 is None or c1 is None:
        return Outcome(
            False,
            f"the {plan.target} is not seen {'before' if c0 is None else 'after'} the plan",
            None,
            intended,
            None,
            None,
        )
    observed = c1 - c0
    err = float(np.linalg.norm((observed - intended)[:2]))
    n2 = float(intended @ intended)
    progress = float(observed @ intended / n2) if n2 > 1e-8 else None
    moved = float(np.linalg.norm(observed))
    skill = plan.skill
    if skill in PLACING or skill in PUSHING:
        tol = cfg.place_tol_m if skill in PLACING else cfg.push_tol_m
        met = err <= tol
        reason = f"the {plan.target} ended {100 * err:.1f} cm from where the plan put it (accepted: {100 * tol:.0f} cm)"
    elif skill in OPENING:
        met = progress is not None and progress >= cfg.open_progress
        shown = "no" if progress is None else f"{100 * progress:.0f} %"
        reason = f"the {plan.target} moved {shown} of the intended way (needed: {100 * cfg.open_progress:.0f} %)"
    elif skill == "pouring":
        met = moved >= cfg.moved_m
        reason = (
            f"the {plan.target} was carried ({100 * moved:.1f} cm): the pour ran"
            if met
            else f"the {plan.target} did not move ({100 * moved:.1f} cm): nothing was poured"
        )
    else:
        met = err <= cfg.place_tol_m
        reason = f"the {plan.target} ended {100 * err:.1f} cm from where the plan put it"
    return Outcome(bool(met), reason, observed, intended, err, progress)
