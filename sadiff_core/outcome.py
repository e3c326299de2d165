"""Was a plan's goal met? Judged from camera frames alone, as a robot would judge it.

After a plan runs, the camera observes the scene again. The plan's objects (its target and the
reference it moves to) are boxed in the frame before and the frame after, from each frame's
object masks, the same source the detector boxes from. Their observed depth points then say
where they are:

    c_before, c_after = median(target points)             base frame, metres
    d_obs = c_after − c_before                            the target's observed displacement
    d_int = c_T − c_1                                     the plan's lifted centroid path: end − start

Medians of the same kind of points are compared, so a median's bias against the keypoints'
centroid cancels. Per skill:

| skill | met when |
|---|---|
| pick_place, stacking | the target is over the reference's footprint (the hull of its points from above) |
| pushing, wiping | the target's footprint centre is within ``push_tol_m`` (horizontally) of the reference's centre seen before |
| slide_opening, hinge_opening | moved ``open_progress`` of the intended way (median; slide: or trailing edge; hinge: or angle) |
| pouring | the source moved at all (``moved_m``): a pour that ran cannot be poured again |

After a sweep (``Plan.sweeps_area``: a wipe) the target need only be over the reference's footprint seen
before. Where the reference is not seen (hidden, or none is named), the target must instead end within
``place_tol_m`` / ``push_tol_m`` of the plan's intended end.

Nothing here reads the simulator's state or the task's success predicate. The thresholds were
chosen on the development seeds 500000–500024 (``sadiff-eval --setting within --seeds
500000-500024``), never on the evaluation seeds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from robot.camera import Observation
from robot.motion import squared_to_table
from sadiff_core.perception.boxes import boxes_from_segmentation
from sadiff_core.perception.detect import detection_points_base
from sadiff_core.plan import Plan

__all__ = [
    "OutcomeConfig",
    "Outcome",
    "observe_outcome",
    "judge_attempt",
    "undoes",
    "seen_turn",
    "footprint_centre",
    "continuation",
    "replan_actions",
    "replan_skill",
    "REPLAN_SEED_STRIDE",
]

REPLAN_SEED_STRIDE = 7919
"""A re-plan samples with the first plan's seed + this × its attempt number (0-based; a prime:
no collisions with neighbouring rollouts' seeds)."""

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
        edge_pct: a sliding part's progress is also read from this percentile of its points
            along the intended way, its trailing edge (the larger of the two counts).
        moved_m: below this displacement an object counts as not moved, metres.
        min_points: fewer observed depth points of the target than this: not seen.
        trusted_look: a part that looked its kind at least this surely (the plan's
            ``p_sliding``, or 1 − it for a hinged part) and did not give was not pulled the
            wrong way but missed: it is read again as the same kind (:func:`replan_skill`).
    """

    place_tol_m: float = 0.03
    push_tol_m: float = 0.03
    open_progress: float = 0.6
    edge_pct: float = 5.0
    moved_m: float = 0.02
    min_points: int = 5
    trusted_look: float = 0.9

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
        judged: False where the frames cannot say (no object masks): ``met`` is then False.
    """

    met: bool
    reason: str
    observed_disp_m: np.ndarray | None
    intended_disp_m: np.ndarray
    error_m: float | None
    progress: float | None
    judged: bool = True

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("observed_disp_m", "intended_disp_m"):
            d[k] = None if d[k] is None else [round(float(v), 4) for v in d[k]]
        return d


def _points(obs: Observation, name: str, min_points: int) -> np.ndarray | None:
    """(n, 3) observed depth points of object ``name``, base frame (None: not seen)."""
    if obs.seg is None or name not in obs.object_names:
        return None
    box = boxes_from_segmentation(obs, [name]).get(name)
    if box is None:
        return None
    pts = detection_points_base(obs, box)
    return pts if len(pts) >= min_points else None


def _over_footprint(xy: np.ndarray, ref_pts: np.ndarray) -> bool:
    """Whether the point ``xy`` (2,) lies over the convex hull of the points' xy (n, 3)."""
    from matplotlib.path import Path as Polygon
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(ref_pts[:, :2])
    except QhullError:  # degenerate (a line of points): no footprint to be over
        return False
    return bool(Polygon(ref_pts[hull.vertices, :2]).contains_point(xy))


def footprint_centre(pts: np.ndarray) -> np.ndarray:
    """(2,) the centre of the smallest rectangle around the points' xy (n, 3), base frame, metres.

    An object's seen points, its top and the sides the camera faces, all lie over its
    footprint from above; the rectangle around them is that footprint (OpenCV's
    ``minAreaRect``) and its centre is the object's, where the points' median is pulled
    towards the faces in view.
    """
    import cv2

    (cx, cy), _, _ = cv2.minAreaRect(np.ascontiguousarray(pts[:, :2], dtype=np.float32))
    return np.array([cx, cy], float)


def _trailing_edge_progress(p0: np.ndarray, p1: np.ndarray, intended: np.ndarray, pct: float) -> float:
    """How far a sliding part's trailing edge (the ``pct`` percentile of its points along the
    intended way) moved, as a fraction of the intended displacement.

    A sliding door or lid runs behind its fixed panel or off the fixture's edge as it opens, so
    its visible points' median moves by less than the part does (39–57 % of the way on doors the
    simulator counts open); the edge it leaves behind stays in view and moves with it.
    """
    n = float(np.linalg.norm(intended))
    if n < 1e-8:
        return 0.0
    u = intended / n
    return float((np.percentile(p1 @ u, pct) - np.percentile(p0 @ u, pct)) / n)


def _lifted_turn(plan: Plan) -> np.ndarray:
    """(3,) the rotation vector of the plan's most turned lifted frame (its axis times its angle, rad)."""
    from scipy.spatial.transform import Rotation

    rv = Rotation.from_matrix(plan.T_base_obj_rel[:, :3, :3]).as_rotvec()
    return rv[int(np.argmax(np.linalg.norm(rv, axis=1)))]


def _turn_progress(before: Observation, after: Observation, plan: Plan, min_points: int) -> float:
    """The angle a hinged part was seen to turn (:func:`seen_turn`) over the plan's intended one.

    A flow that swings a door from the wrong edge intends a centroid path the door cannot
    take; pulled by its handle it still opens, about its real hinge, and its centroid's
    progress along the intended path says less than the angle does.
    """
    seen = seen_turn(before, after, plan, min_points)
    intended = float(np.linalg.norm(_lifted_turn(plan)))
    return seen[2] / intended if seen is not None and intended > 0.1 else 0.0


def observe_outcome(
    before: Observation,
    after: Observation,
    plan: Plan,
    config: OutcomeConfig | None = None,
    earlier: Observation | None = None,
) -> Outcome:
    """Judge ``plan`` from the frames ``before`` and ``after`` it ran (module docstring).

    Args:
        before, after: the camera's frames the plan was made from and after it ran (with object
            masks; a frame without them cannot be judged: ``judged`` is False).
        plan: the executed plan (its skill, target, boxes and lifted centroid path).
        earlier: a frame before ``before`` (a closed loop's first): a push's goal is where
            it was seen there (before anything was pushed partly or wholly over it), else where
            ``before`` shows it.
    """
    cfg = config or OutcomeConfig()
    intended = np.asarray(plan.centroid_base_m[-1] - plan.centroid_base_m[0], float)
    if before.seg is None or after.seg is None:
        return Outcome(
            False,
            "no object masks in the frames: the outcome cannot be judged",
            None,
            intended,
            None,
            None,
            judged=False,
        )
    p0 = _points(before, plan.target, cfg.min_points)
    p1 = _points(after, plan.target, cfg.min_points)
    if p0 is None or p1 is None:
        return Outcome(
            False,
            f"the {plan.target} is not seen {'before' if p0 is None else 'after'} the plan",
            None,
            intended,
            None,
            None,
        )
    c0, c1 = np.median(p0, axis=0), np.median(p1, axis=0)
    observed = c1 - c0
    err = float(np.linalg.norm((observed - intended)[:2]))
    n2 = float(intended @ intended)
    progress = float(observed @ intended / n2) if n2 > 1e-8 else None
    moved = float(np.linalg.norm(observed))
    refs = [b["name"] for b in plan.boxes if b["name"] != plan.target]
    skill = plan.skill
    if skill in PLACING:
        ref_after = _points(after, refs[0], cfg.min_points) if refs else None
        if ref_after is not None:
            met = _over_footprint(c1[:2], ref_after)
            reason = f"the {plan.target} is {'' if met else 'not '}over the {refs[0]}"
        else:
            met = err <= cfg.place_tol_m
            reason = (
                f"the {plan.target} ended {100 * err:.1f} cm from where the plan put it (accepted: "
                f"{100 * cfg.place_tol_m:.0f} cm)"
            )
    elif (
        skill in PUSHING
        and plan.sweeps_area
        and refs
        and (area := _points(before, refs[0], cfg.min_points)) is not None
    ):
        # A sweep leaves the tool wherever its last stroke ended on the area, not at its middle;
        # the camera cannot see what was wiped off, only that the tool is still on it.
        met = _over_footprint(c1[:2], area)
        reason = f"the {plan.target} swept the {refs[0]} and is {'' if met else 'not '}on it"
    elif skill in PUSHING:
        # Where the pushed object is, by its footprint's centre: a median leans towards the
        # faces the camera sees (the goal distance read from it was 0.8 cm off on the
        # development seeds, 2 cm at the 90th percentile; from the footprint, 0.2 and 0.7 cm).
        # The goal does not move: it is seen whole in the loop's first frame, before anything
        # was pushed partly over it (a marker half under the object has its median pulled away).
        frames = [f for f in (earlier, before) if f is not None] if refs else []
        ref_before = next((pts for f in frames if (pts := _points(f, refs[0], cfg.min_points)) is not None), None)
        if ref_before is not None:
            dist = float(np.linalg.norm(footprint_centre(p1) - np.median(ref_before, axis=0)[:2]))
            what = f"the {refs[0]}"
        else:
            dist, what = err, "where the plan put it"
        met = dist <= cfg.push_tol_m
        reason = f"the {plan.target} ended {100 * dist:.1f} cm from {what} (accepted: {100 * cfg.push_tol_m:.0f} cm)"
    elif skill in OPENING:
        if skill == "slide_opening" and progress is not None:
            progress = max(progress, _trailing_edge_progress(p0, p1, intended, cfg.edge_pct))
        elif skill == "hinge_opening" and progress is not None:
            progress = max(progress, _turn_progress(before, after, plan, cfg.min_points))
        met = progress is not None and progress >= cfg.open_progress
        shown = "none" if progress is None else f"{100 * progress:.0f} %"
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


def undoes(previous: Outcome, plan: Plan) -> bool:
    """Whether ``plan``, a re-plan after ``previous``, would move an opened part back.

    A part opened part of the way looks, to a flow model trained on closed parts, like one
    still to open, and a sample may slide or swing it the other way; a re-plan whose intended
    displacement points against what the last attempt was seen to achieve is not run.
    """
    if plan.skill not in OPENING or previous.observed_disp_m is None or not (previous.progress or 0.0) > 0.0:
        return False
    intended = np.asarray(plan.centroid_base_m[-1] - plan.centroid_base_m[0], float)
    return float(intended[:2] @ np.asarray(previous.observed_disp_m)[:2]) < 0.0


def replan_skill(
    plans: list[Plan], outcome: Outcome, *, skill_given: bool, config: OutcomeConfig | None = None
) -> str | None:
    """The skill a closed loop's re-plan uses after ``plans`` (the executed ones, in order) left
    ``outcome``: the other opening skill where the last one opened its part by a skill read
    from the instruction and the image (not ``skill_given``), and the part was seen not to
    move at all (less than ``moved_m``); None (as before) otherwise.

    Whether a cabinet's door slides or swings often cannot be seen: the camera faces the
    fixture's back, and a neutral wording ("open the cabinet's door") leaves it to the image.
    A part pulled the wrong way does not give (on the development seeds 500000–500004, doors
    and lids pulled the wrong way moved 0–5 mm, a drawer swung by its handle still came out),
    so a part that did not move is the other kind, unless it looked the kind it was opened as
    (the plan's ``p_sliding`` at least ``trusted_look`` that way: the grasp missed, read again).
    Each opening skill is tried at most once this way; a skill the operator gave is kept.
    """
    cfg = config or OutcomeConfig()
    last = plans[-1]
    if skill_given or last.skill not in OPENING or not outcome.judged:
        return None
    if outcome.observed_disp_m is None or float(np.linalg.norm(outcome.observed_disp_m)) >= cfg.moved_m:
        return None  # not seen, or it gave: the same kind, read again
    if last.p_sliding is not None:
        looked = last.p_sliding if last.skill == "slide_opening" else 1.0 - last.p_sliding
        if looked >= cfg.trusted_look:
            return None  # it looked that kind: missed, not the wrong way
    other = next(s for s in OPENING if s != last.skill)
    return None if any(p.skill == other for p in plans) else other


def seen_turn(before: Observation, after: Observation, plan: Plan, min_points: int = 5) -> tuple | None:
    """The turn a hinged part was seen to make between two frames: (a point on its hinge line
    (3,), the signed axis (3,), the angle turned, rad), or None where the frames cannot tell.

    The axis is the plan's lifted one squared to the table (fixtures stand upright). Seen
    along it, the part's points form a bar from the hinge to the free edge: of the bar's two
    ends before, the hinge end is the one that still has points of the part next to it after;
    the angle is that of the points' middle about it.
    """
    from scipy.spatial import cKDTree

    p0 = _points(before, plan.target, min_points)
    p1 = _points(after, plan.target, min_points)
    turn = _lifted_turn(plan)
    if p0 is None or p1 is None or np.linalg.norm(turn) < 0.1:
        return None
    axis = squared_to_table(turn)
    basis = np.linalg.svd(np.eye(3) - np.outer(axis, axis))[0][:, :2]  # the plane across the axis
    q0, q1 = p0 @ basis, p1 @ basis
    c0 = q0.mean(0)
    a = np.linalg.svd(q0 - c0, full_matrices=False)[2][0]
    s0 = (q0 - c0) @ a
    ends = [q0[s0 <= np.percentile(s0, 5)].mean(0), q0[s0 >= np.percentile(s0, 95)].mean(0)]
    gap = cKDTree(q1).query(np.array(ends))[0]
    hinge = ends[int(np.argmin(gap))]
    u, v = c0 - hinge, q1.mean(0) - hinge
    if np.linalg.norm(u) < 0.02 or np.linalg.norm(v) < 0.02:
        return None
    cross = u[0] * v[1] - u[1] * v[0]
    turned = float(np.arctan2(cross, u @ v))
    n = np.cross(basis[:, 0], basis[:, 1])  # the plane's own normal: positive turns are about it
    signed = n if turned >= 0 else -n
    along = float(p0.mean(0) @ axis)
    return basis @ hinge + along * axis, signed, abs(turned)


def continuation(start: Observation, after: Observation, first: Plan, outcome: Outcome) -> tuple | None:
    """For a re-plan of a hinged part opened only part of the way: (the hinge's point (3,), its
    signed axis (3,), the angle still to turn, rad), as the frames show; None otherwise.

    ``start`` is the frame the loop's first executed plan ``first`` was made from, ``after`` the
    latest, ``outcome`` the loop's verdict over both (:func:`judge_attempt`). The flow model
    learned parts opening from closed: on a part already turned a way it predicts little
    more, so the re-plan turns the rest of the first plan's intended angle about the hinge
    the frames showed (:attr:`~sadiff_core.actions.ActionConfig.hinge_turn`).
    """
    if first.skill != "hinge_opening" or outcome.met or not outcome.progress or outcome.progress <= 0.05:
        return None
    seen = seen_turn(start, after, first)
    if seen is None:
        return None
    p, axis, turned = seen
    rest = float(np.linalg.norm(_lifted_turn(first))) - turned
    if rest <= 0.1:
        return None
    return tuple(map(float, p)), tuple(map(float, axis)), rest


def judge_attempt(start: Observation, before: Observation, after: Observation, first: Plan, plan: Plan) -> Outcome:
    """A closed loop's verdict after ``plan`` ran (between the frames ``before`` and ``after``).

    An opening is judged over the whole loop: from ``start``, the frame the first executed plan
    ``first`` was made from, against that plan's intended way; a re-plan of a part already
    partly open intends only the rest, and one that slides it back loses what was gained.
    Anything else is judged from the frames around ``plan``.
    """
    if plan.skill in OPENING and first.skill == plan.skill:
        return observe_outcome(start, after, first)
    return observe_outcome(before, after, plan, earlier=start)


def replan_actions(start: Observation, after: Observation, first: Plan, outcome: Outcome, base):
    """The motion settings for the next re-plan: ``base`` (an
    :class:`~sadiff_core.actions.ActionConfig`), continuing a partly opened hinged part's turn
    where the frames show one (:func:`continuation`)."""
    import dataclasses

    turn = continuation(start, after, first, outcome)
    return dataclasses.replace(base, hinge_turn=turn) if turn is not None else base
