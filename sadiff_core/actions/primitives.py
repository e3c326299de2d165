"""Skill primitives: how the hand holds or touches the object, and the motion that follows the lifted path.

For every skill the end-effector path is the object's lifted path composed with a fixed
offset — T_base_tcp(t) = T_base_rel(t) · T_base_tcp(grasp) — except pushing, where the
closed fingertips touch the object's back face and follow its translation only. How the
hand takes hold is decided from the target's observed depth points
(:class:`~sadiff_core.actions.geometry.ObjectGeometry`):

| skill | contact | from the points |
|---|---|---|
| pick_place | top-down grasp across the narrow side | centre, horizontal axes, top |
| pouring | near-level side grasp at 60 % of the height | centre, height, radius |
| pushing | closed fingertips behind the object, 3 mm over the table | centre, reach against the push |
| slide_opening, hinge_opening | the handle: the points that stand out most from the part, toward the robot | handle centre and bar axis |
| slide_opening, a lid with a knob | the knob, from above, along the runners | the knob's middle, the side the fixture reaches past |

The motion helpers are the oracles' own (approach paths, the IK wrist-branch choice, the
side-grasp search), run on a :class:`~sadiff_core.actions.recorder.MotionRecorder`, so the
plan is a joint trajectory before anything moves. Every IK tracking error above
``ActionConfig.max_track_error_m`` is recorded as a problem; a plan with problems is reported
and not executed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import numpy as np
from scipy.spatial.transform import Rotation

from robot.commander import CONTROL_DT_S
from robot.grasps import (
    FACE_HALF_M,
    TIP_BELOW_TCP_M,
    TIP_CLEARANCE_M,
    grasp_handle,
    joint_move,
    plan_grasp,
    pre_grasps,
    release_and_retreat,
    side_grasp_plan,
    tilted_approach,
)
from robot.motion import face_yaws, linear_path, min_jerk, pose, squared_to_table, top_down, wrap_grasp_yaw
from sadiff_core.actions.geometry import ObjectGeometry
from sadiff_core.actions.recorder import MotionRecorder
from sadiff_core.actions.retime import RetimeConfig, moving_span, retime
from sadiff_core.actions.smoothing import SmoothingConfig, smooth_to_limits
from sadiff_core.actions.sweep import Stroke, SweepConfig, plan_strokes

__all__ = ["ActionConfig", "MotionPlan", "plan_motion", "SKILL_PRIMITIVES", "turn_fits_part"]


@dataclass(frozen=True)
class ActionConfig:
    """Primitive settings.

    Attributes:
        retime: how followed object paths are timed. push_speed_m_s: pushing's speed.
        max_track_error_m: error at the end of a free-space move above which its goal counts as
            unreachable.
        max_follow_error_m: the same all along a followed object path (carrying, pouring,
            pushing, opening). Looser: the flow itself is good to a few centimetres, a held
            handle is guided by the part's joint, and a tilt that lags the wrist by a few
            centimetres still pours; beyond it the arm is at its limits.
        handle_depth_m: points within this of the most protruding one form the handle.
        handle_tilt_rad: a handle is approached from the robot's side pitched down by this
            (1.35 rad: nearly from above, the fingers straddling the bar or the part's edge).
        transit_dwell_s: a free-space move holds its last pose this long, for the IK to catch up.
        hand_turns_rad: while opening, how far the hand may turn with the part, tried in turn
            (None: all the way, as the oracle's hand does) until the IK's dry run of the
            grasp and the stroke tracks within ``max_track_error_m``. A hand that turns less
            lets the handle turn between its pads, which reaches further round a lid but lets
            a door's handle slip out at about the turn allowed (0.9 rad: 55 % of a door).
        ik_stride: the IK solves every this many ticks and interpolates the joints between
            (:meth:`~robot.ik.ArmIK.track`); 3 is about 2.7× faster than every tick and
            tracks a 10 ms path within about 1 mm of it.
        ik_substeps: IK steps per solved tick (with a stride, one reaches the same error as two).
        home_after_opening: after opening, the hand rises clear of the fixture and the arm
            returns to its ready pose (so a following step starts clear of the opened part).
        opening_min_reach_share: an opening's path whose end the arm cannot reach is followed
            as far as it reaches, if that is at least this share of the way (a part opened most
            of the way, not left shut: with the oracle's own flows, the IK fell 5.3–6.5 cm behind
            the last frames of 3 of 50 development chest lids); below it the plan is infeasible.
        home_after_push: after a push, the hand lifted off, the arm returns to its ready pose:
            left over the pushed object, it hides it from the camera that judges where it
            ended (one development book: 369 of its points seen before the push, 126 after).
        push_settle_frac: the share of a push's stroke over which the face gains what a box's
            back loses as it turns flush with the face (:func:`_push_backs`).
        push_wall_m, push_stop_m: a reference whose seen top stands at least ``push_wall_m``
            over the table (a plate's rim, a bowl, a box; not a marker lying flat) is met, not
            slid onto: the push ends where the object's front comes within ``push_stop_m`` of
            its seen points (:func:`_push_end`). A pushed cup driven on into a bowl's wall
            climbs it or tips.
        push_lean_rad: an object ``push_tall_m`` tall or more is pushed with the fingers leaning
            back this far from the push (:func:`_leaning`): upright, the whole finger meets a
            cup's wall up to 7 cm high, over its centre of mass, and 8 of 25 cups and mugs
            pushed to a bowl or pot tipped over (pouring scenes instructed to push, development seeds).
        push_tall_m: an object at least this tall is pushed higher than the table's
            clearance (:func:`_push_height`; every pushing task's object is under 4.5 cm).
        ball_fit_rms: points within this fraction of the radius (rms) of their least-squares
            sphere are a ball: picked at the sphere's centre
            (:meth:`~sadiff_core.actions.geometry.ObjectGeometry.sphere_fit`).
        box_min_fill: an object whose points' footprint fills at least this much of the
            bounding rectangle is a box (a disc fills π/4 ≈ 0.79, a box 1; the observed pucks of
            the development seeds 0.75–0.78, books and bricks 0.88–0.98).
        regular_openings: a hinged part's lifted motion is made a turn about one fixed line
            (:func:`_hinge_arc`). (Straightening a slide's too was tried: on the development
            seeds it lost sliding lids, 27 of 30 against 29 with the oracle's own flows.)
        hinge_turn: (point (3,), signed axis (3,), angle rad): a hinged part already turned part
            of the way is turned this much more about this line, in place of the lifted motion
            (a closed loop's re-plan: :func:`sadiff_core.outcome.continuation`).
        hinge_snap_rad: a hinge's lifted axis within this of the vertical or the
            horizontal is squared to it (:func:`~robot.motion.squared_to_table`).
        hinge_min_rad: a lifted turn smaller than this is left as it is.
        hinge_side_min_m: a handle at least this far off its part's middle tells the hinge's side.
        edge_pinch, edge_only_share, edge_band_m, edge_inset_m, edge_depth_m: a hinged part
            with ``edge_only_share`` of its points within ``edge_band_m`` of its top (its top
            edge only: no handle seen; 0.96–1 on the development seeds' doors) is pinched across
            its top edge, ``edge_inset_m`` in from its free end and ``edge_depth_m`` under its top
            (:func:`_edge_pinch`); False: grasped by what stands out, as a handle.
        door_strip_m, lid_min_m: a part seen by its top edge alone, thinner than
            ``door_strip_m``, is a door; seen whole from above, at least ``lid_min_m`` across, a
            lid (:func:`turn_fits_part`); a lid's lifted turn about an upright line is replaced
            by one about its far side (:func:`_lid_turn`), a door's about a level line by one
            about an upright line at one of its ends (:func:`_door_turn`).
        knob_grasp, knob_min_m, knob_max_m, knob_min_slide_m: a sliding part seen as a lid
            with a knob (points at least ``knob_min_m`` over its surface, at most ``knob_max_m``
            across) is taken by the knob from above, the fingers closing along a lifted slide
            of at least ``knob_min_slide_m`` (:func:`_knob`); False: by what stands out of it
            toward the robot, as any sliding part.
        square_lid_slides, lid_runner_min_m: a knobbed lid's lifted slide is turned onto the side of
            its footprint its fixture reaches at least ``lid_runner_min_m`` past (its runners),
            or else the side nearest it (:func:`_squared_slide`); False: followed as lifted.
        door_hinge_left: that end is the door's left as seen from the robot: neither the lifted
            turn about a level line nor the door's top edge (all the camera sees of it) tells
            the side, and most of the training demos' doors hinge there (every microwave's,
            about half the cabinets': 152 of 200 counted on every fourth training seed).
            False: its right.
        place_on_seen_floor: a placement whose lifted end misses the destination goes over it
            (:func:`_release_over`); False: the lifted end stands.
        place_margin_m, place_drop_m, place_floor_m: a placement whose lifted end is not this
            far inside the destination's floor (its points this close to the lowest) is released
            over the floor's middle, this high above the destination's top (:func:`_release_over`).
        place_wall_m, place_clear_m, place_lower_m: a destination whose seen top stands at least
            ``place_wall_m`` over its floor has walls: the object goes where it keeps
            ``place_clear_m`` from them (:func:`_walled_floor_xy`) and is lowered in, released with
            its bottom ``place_lower_m`` over the floor (the oracle's 2 cm).
        place_solid_share, place_solid_fill: a destination standing ``place_wall_m`` or more
            whose top covers these shares of its seen footprint's cells and of its rectangle is
            solid (a block to stack on): its top is its floor (:func:`_solid_top`).
        grasp_span_margin_m: a box seen wider at its narrowest than the open hand's span by more
            than this cannot be picked (the pushing scenes' books, 11–13 cm); the plan says so
            instead of closing on nothing. (A round object's seen width is its front half's:
            not judged.)
        vessel_min_height_m: a round object at least this tall whose middle the camera does
            not see filled at its top is an open vessel, picked from the side (:func:`_side_pick`).
        pour_hold_s: the pour holds its most tipped pose this long (the oracle's 1.2 s).
        pour_fallback_tilts_rad: where the arm cannot follow the lifted pour's tilt either way,
            the pour is tried again tipped at most this far, in turn (rad; beads leave a mouth
            turned past about 90°).
        pour_aim_short: at the most tipped pose the mouth is this fraction of the destination's
            radius short of its middle (the oracle's 0.4: the contents leave moving onward).
        pour_mouth_clearance_m: the mouth stays at least this far above the destination's top.
        smoothing: how the recorded joints are smoothed to the arm's acceleration limits
            (:mod:`~sadiff_core.actions.smoothing`); None: not at all.
    """

    retime: RetimeConfig = RetimeConfig()
    push_speed_m_s: float = 0.06
    max_track_error_m: float = 0.01
    max_follow_error_m: float = 0.05
    handle_depth_m: float = 0.012
    handle_tilt_rad: float = 1.35
    transit_dwell_s: float = 0.3
    hand_turns_rad: tuple[float | None, ...] = (None, 0.9)
    ik_stride: int = 3
    ik_substeps: int = 1
    home_after_opening: bool = True
    home_after_push: bool = True
    opening_min_reach_share: float = 0.75
    push_settle_frac: float = 0.5
    push_wall_m: float = 0.008
    push_stop_m: float = 0.005
    push_tall_m: float = 0.06
    push_lean_rad: float = 0.35
    ball_fit_rms: float = 0.08
    box_min_fill: float = 0.83
    regular_openings: bool = True
    hinge_turn: tuple | None = None
    hinge_snap_rad: float = 0.35
    hinge_min_rad: float = 0.1
    hinge_side_min_m: float = 0.03
    edge_pinch: bool = True
    door_strip_m: float = 0.03
    lid_min_m: float = 0.06
    door_hinge_left: bool = True
    knob_grasp: bool = True
    square_lid_slides: bool = True
    lid_runner_min_m: float = 0.03
    knob_min_m: float = 0.012
    knob_max_m: float = 0.05
    knob_min_slide_m: float = 0.02
    edge_only_share: float = 0.8
    edge_band_m: float = 0.03
    edge_inset_m: float = 0.03
    edge_depth_m: float = 0.015
    place_on_seen_floor: bool = True
    place_margin_m: float = 0.01
    place_floor_m: float = 0.015
    place_drop_m: float = 0.015
    place_wall_m: float = 0.03
    place_solid_share: float = 0.5
    place_solid_fill: float = 0.2
    place_clear_m: float = 0.01
    place_lower_m: float = 0.02
    vessel_min_height_m: float = 0.08
    grasp_span_margin_m: float = 0.005
    pour_hold_s: float = 1.2
    pour_fallback_tilts_rad: tuple[float, ...] = (np.deg2rad(120.0), np.deg2rad(105.0))
    pour_aim_short: float = 0.4
    pour_mouth_clearance_m: float = 0.03
    smoothing: SmoothingConfig | None = SmoothingConfig()

    def __post_init__(self) -> None:
        if not 1 <= self.ik_stride <= 10 or not 1 <= self.ik_substeps <= 10:
            raise ValueError(f"ik_stride and ik_substeps must lie in 1…10, got {self.ik_stride}, {self.ik_substeps}")


@dataclass
class MotionPlan:
    """A recorded motion.

    Attributes:
        q_rad: (K, n) commanded joints per tick. gripper_m: (K,) commanded finger opening.
        T_base_tcp: (K, 4, 4) forward kinematics of ``q_rad``. dt_s: the tick.
        marks: named tick indices ("grasp", "follow", "release"). problems: what is unreachable.
        notes: what the motion left out and still runs without (a sweep's strokes the arm
            cannot make, a pour shallower than the lifted one).
    """

    q_rad: np.ndarray
    gripper_m: np.ndarray
    T_base_tcp: np.ndarray
    dt_s: float
    marks: dict[str, int]
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        return not self.problems

    def gripper_events(self, open_m: float) -> list[dict]:
        """Ticks where the commanded opening changes: {tick, action, target_m}."""
        out, prev = [], None
        for k, g in enumerate(self.gripper_m):
            if prev is None or abs(g - prev) > 1e-9:
                out.append({"tick": k, "action": "open" if g >= open_m - 1e-6 else "close", "target_m": float(g)})
            prev = g
        return out


def _follow(
    rec: MotionRecorder, path: np.ndarray, what: str, problems: list[str], cfg: ActionConfig, transit: bool = False
) -> None:
    """Track ``path`` (K, 4, 4) with the IK and record it.

    A transit (free-space move) may lag behind its minimum-jerk schedule (the IK is velocity
    limited); it ends with a dwell of up to ``transit_dwell_s`` at its last pose and only its
    end must be reached. A followed object path must be tracked within the tolerance all along.
    """
    if len(path) == 0:
        return
    if transit:
        path = np.concatenate([path, np.repeat(path[-1:], int(round(cfg.transit_dwell_s / CONTROL_DT_S)), axis=0)])
    q_path, err = rec.ik.track(rec.q_cmd, path, stride=cfg.ik_stride, substeps=cfg.ik_substeps)
    rec.follow_joints(q_path)
    e = float(err[-1] if transit else err.max())
    if e > cfg.max_track_error_m:
        where = "does not reach its end" if transit else "cannot follow the path"
        problems.append(f"{what}: the IK {where} (off by {100 * e:.1f} cm > {100 * cfg.max_track_error_m:.1f} cm)")


def _carried(
    T_rel: np.ndarray, T_grasp: np.ndarray, cfg: ActionConfig, slow: float = 1.0, max_hand_turn_rad: float | None = None
) -> np.ndarray:
    """The TCP path that carries the grasped object along T_rel's moving span, per tick, at ``slow`` × the speeds.

    ``max_hand_turn_rad``: the hand follows the grasp point's position but turns at most this
    far (proportionally along the path) — a handle then turns between the pads, as a person's
    hand lets a door's handle turn rather than twisting the wrist through the whole swing.
    """
    a, b = moving_span(T_rel, cfg.retime)
    if b <= a:
        return np.zeros((0, 4, 4))
    frames = T_rel[a : b + 1] @ T_grasp
    if max_hand_turn_rad is not None:
        rel = Rotation.from_matrix(frames[:, :3, :3]) * Rotation.from_matrix(frames[0, :3, :3]).inv()
        total = float(rel.magnitude().max())
        if total > max_hand_turn_rad:
            rel = Rotation.from_rotvec(rel.as_rotvec() * (max_hand_turn_rad / total))
            frames = frames.copy()
            frames[:, :3, :3] = (rel * Rotation.from_matrix(frames[0, :3, :3])).as_matrix()
    return retime(frames, _slowed(cfg.retime, slow))


def _slowed(r: RetimeConfig, f: float) -> RetimeConfig:
    return RetimeConfig(
        r.speed_m_s * f, r.turn_rad_s * f, r.min_step_s / f, r.dt_s, r.still_m, r.still_rad, r.smooth_window
    )


SLOWDOWNS = (1.0, 0.6, 0.35)
"""Speed factors tried in turn for a followed path: a fast path the velocity-limited IK lags
behind is tracked again slower before it counts as unreachable."""


def _follow_path(
    rec: MotionRecorder,
    make_path,
    what: str,
    problems: list[str],
    cfg: ActionConfig,
    ik=None,
    tol_m: float | None = None,
    slowdowns: tuple[float, ...] = SLOWDOWNS,
    min_share: float = 1.0,
    notes: list[str] | None = None,
) -> None:
    """Follow ``make_path(slow)`` (K, 4, 4) at the first speed in :data:`SLOWDOWNS` the IK (``ik``,
    default the recorder's) tracks within tolerance.

    With ``min_share`` < 1, a path the arm cannot follow to its end is followed as far as it
    tracks within tolerance, if that is at least ``min_share`` of the path's length (of the
    hand's travel), and ``notes`` says so; otherwise it is a problem.
    """
    ik = ik or rec.ik
    tol = cfg.max_follow_error_m if tol_m is None else tol_m
    best = None
    for f in slowdowns:
        path = make_path(f)
        if len(path) == 0:
            return
        q_path, err = ik.track(rec.q_cmd, path, stride=cfg.ik_stride, substeps=cfg.ik_substeps)
        if best is None or err.max() < best[1].max():
            best = (q_path, err, path)
        if err.max() <= tol:
            break
    q_path, err, path = best
    if err.max() > tol and min_share < 1.0:
        k = int(np.argmax(err > tol))  # the first frame off the path
        travel = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path[:, :3, 3], axis=0), axis=1))]
        share = float(travel[max(k - 1, 0)] / travel[-1]) if travel[-1] > 0 else 0.0
        if k > 0 and share >= min_share:
            rec.follow_joints(q_path[:k])
            if notes is not None:
                notes.append(
                    f"{what}: followed {100 * share:.0f} % of the way, as far as the arm reaches "
                    f"(the end is {100 * err.max():.1f} cm out of reach)"
                )
            return
    rec.follow_joints(q_path)
    if err.max() > tol:
        problems.append(
            f"{what}: the IK cannot follow the path even at {slowdowns[-1]:.2f}× speed "
            f"(off by {100 * err.max():.1f} cm > {100 * tol:.1f} cm)"
        )


# ---------------------------------------------------------------------- skills
def _pick_place(rec, geom: ObjectGeometry, T_rel, ref, cfg, problems) -> None:
    centre = geom.centre_base_m
    ball_c, ball_r, ball_rms = geom.sphere_fit()
    ball = ball_rms <= cfg.ball_fit_rms * ball_r and ball_r <= 1.5 * geom.half_major_m
    round_ = ball or geom.half_major_m < 1.15 * geom.half_minor_m
    if round_ and not ball and _open_top(geom, cfg):
        trial, trial_problems = rec.fork(), []
        _side_pick(trial, geom, T_rel, ref, cfg, trial_problems)
        if not trial_problems:
            rec.absorb(trial)
            return
        # Where the arm cannot carry it held from the side, it is picked from above after all.
    span_m = 2 * rec.robot.finger_open_m
    if not round_ and 2 * geom.half_minor_m > span_m + cfg.grasp_span_margin_m:
        problems.append(
            f"the object is {100 * 2 * geom.half_minor_m:.1f} cm across at its narrowest and the open hand "
            f"spans {100 * span_m:.0f} cm: it cannot be picked up (push it instead)"
        )
        return
    yaw = (
        0.0 if round_ else float(np.arctan2(-geom.minor_axis[0], geom.minor_axis[1]))
    )  # fingers close along the minor axis
    yaw = wrap_grasp_yaw(yaw)
    top = geom.top_z_m
    z = centre[2]
    if ball:  # closed across its equator: above it the squeeze pops a ball up and out
        centre, z = ball_c, float(ball_c[2])
    elif not round_:
        z = max(z, top - 0.025)  # tall boxes near their top
    z = max(0.011, min(z, top - 0.014))  # pads clear the table; the fingers' slant clears the top
    T_grasp = pose(top_down(yaw), [centre[0], centre[1], z])
    above = T_grasp.copy()
    above[2, 3] += 0.12
    travel = float(np.linalg.norm(rec.commanded_tcp()[:3, 3] - above[:3, 3]))
    _follow(rec, _linear(rec, above, 0.6 + travel / 0.35), "approach above the object", problems, cfg, transit=True)
    _follow(rec, _linear(rec, T_grasp, 0.8), "descent to the grasp", problems, cfg)
    rec.mark("grasp")
    rec.grip(close=True, duration_s=0.6)
    rec.mark("follow")
    if ref is not None and cfg.place_on_seen_floor:
        T_rel = _release_over(T_rel, T_grasp, geom, ref, cfg)
    _follow_path(rec, lambda f: _carried(T_rel, T_grasp, cfg, f), "carrying along the lifted path", problems, cfg)
    rec.mark("release")
    rec.grip(close=False, duration_s=0.5)
    up = rec.commanded_tcp()
    up[2, 3] += 0.12
    _follow(rec, _linear(rec, up, 0.7), "retreat", problems, cfg, transit=True)


def _open_top(geom: ObjectGeometry, cfg: ActionConfig) -> bool:
    """Whether a round object is an open vessel (a cup, a glass): few of its points near its
    middle (within half its minor half extent, from above) lie at its top. A can's or a jar's
    lid fills its middle (all of them at the top on the development seeds); the camera sees a
    cup's rim and outer wall, and none of its middle."""
    if geom.height_m < cfg.vessel_min_height_m:
        return False
    pts = geom.points_base_m
    inner = np.linalg.norm(pts[:, :2] - geom.centre_base_m[:2], axis=1) <= 0.5 * geom.half_minor_m
    return not inner.any() or float(np.mean(pts[inner, 2] >= geom.top_z_m - 0.01)) < 0.5


def _side_pick(rec, geom: ObjectGeometry, T_rel, ref, cfg, problems) -> None:
    """Pick an open vessel from the side at mid-height, carry it upright and set it down.

    From above, the fingers would close across its middle with the palm's underside (3.7 cm
    over the fingertips' pads) below the rim of a glass 10–11 cm tall: the palm presses the
    rim as it comes down and the glass swings over in the hand (pouring scenes instructed to
    pick and place, development seeds); held 3 cm under the rim instead, it slipped out. The
    pour's side grasp holds it (:func:`~robot.grasps.side_grasp_plan`)."""
    T_grasp = _side_grasp(rec, geom, 0.5, "vessel", cfg, problems)
    if T_grasp is None:
        return
    if ref is not None and cfg.place_on_seen_floor:
        T_rel = _release_over(T_rel, T_grasp, geom, ref, cfg, turn_palm=False)
    if ref is not None:
        T_rel = _over_the_top(T_rel, geom, ref, cfg)
    _follow_path(rec, lambda f: _carried(T_rel, T_grasp, cfg, f), "carrying along the lifted path", problems, cfg)
    rec.mark("release")
    rec.grip(close=False, duration_s=0.5)
    T = rec.commanded_tcp()
    back = T.copy()
    back[:3, 3] -= 0.06 * T[:3, 2]  # out along the approach, clear of the rim
    _follow(rec, _linear(rec, back, 0.6), "backing off the vessel", problems, cfg, transit=True)
    up = back.copy()
    up[2, 3] += 0.1
    _follow(rec, _linear(rec, up, 0.6), "retreat", problems, cfg, transit=True)


def _over_the_top(T_rel: np.ndarray, geom: ObjectGeometry, ref: ObjectGeometry, cfg: ActionConfig) -> np.ndarray:
    """T_rel (T, 4, 4), raised so that the object's bottom ends ``place_drop_m`` over the
    destination's seen top, where it ends lower: a hand holding it from the side cannot follow
    it down into a bowl (the arm cannot reach a level hand that low over the bowl's middle: 6
    of 25 pouring scenes instructed to pick and place, development seeds). The rise grows over
    the first half of the path, as in :func:`_release_over`."""
    c0 = geom.centre_base_m
    c_path = np.einsum("tij,j->ti", T_rel[:, :3, :3], c0) + T_rel[:, :3, 3]
    rise = ref.top_z_m + cfg.place_drop_m - (c_path[-1, 2] - (c0[2] - geom.bottom_z_m))
    if rise <= 0:
        return T_rel
    travelled = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(c_path, axis=0), axis=1))]
    w = np.clip(2.0 * travelled / max(travelled[-1], 1e-9), 0.0, 1.0)
    out = T_rel.copy()
    out[:, 2, 3] += rise * w
    return out


def _release_over(
    T_rel: np.ndarray,
    T_grasp: np.ndarray,
    geom: ObjectGeometry,
    ref: ObjectGeometry,
    cfg: ActionConfig,
    turn_palm: bool = True,
) -> np.ndarray:
    """T_rel (T, 4, 4), its end moved where the destination is seen to take things, if the lifted end misses it.

    What takes a placed object is the destination's floor: its lowest seen points (within
    ``place_floor_m`` of the lowest), the whole of a plate, the bottom inside a basket's walls,
    the part of an open drawer's floor that stands out of the cabinet. The lifted end stands
    where the flow put it when the object's centre lies at least ``place_margin_m`` inside the
    floor's convex hull and its bottom no lower than the floor. Otherwise the end goes over the
    floor's middle (if the centre was outside it) with the object's bottom ``place_drop_m``
    above the destination's top, from where it drops in. The shift grows with the distance
    carried: its height within the first half (the object rises before it comes over a raised
    destination's walls), its sideways part all the way.

    A destination with walls (its seen top ``place_wall_m`` over its floor: a basket, an open
    drawer) takes the object where it keeps clear of them (:func:`_walled_floor_xy`); the
    object crosses over the walls and is then lowered straight in, to ``place_lower_m`` over
    the floor: dropped from over a drawer's front, an apple rolls onto the wall or out. On the
    way the hand (held at ``T_grasp`` (4, 4) in the object's first pose) turns its palm, which
    spans 20 cm along the fingers, along the destination's longer side: turned across a
    drawer, it strikes the front or the section beside. (``turn_palm`` False: a hand holding
    from the side, whose palm is beside the object, does not turn.)

    A destination the model never saw as one (an open drawer, up to 18 cm up in the cabinet)
    leaves the flow ending on the table in front of it.
    """
    from scipy.spatial import ConvexHull, QhullError

    c0 = geom.centre_base_m
    c_path = np.einsum("tij,j->ti", T_rel[:, :3, :3], c0) + T_rel[:, :3, 3]
    end = c_path[-1]
    below_m = c0[2] - geom.bottom_z_m
    solid = _solid_top(ref, cfg)  # a block to stack on: its top is the floor
    z = ref.points_base_m[:, 2]
    floor = ref.points_base_m[
        z >= ref.top_z_m - cfg.place_floor_m if solid else z <= ref.bottom_z_m + cfg.place_floor_m
    ]
    if len(floor) < 3:  # nothing to aim at
        return T_rel
    try:
        hull = ConvexHull(floor[:, :2])
        inside_m = float(-np.max(hull.equations[:, :2] @ end[:2] + hull.equations[:, 2]))  # > 0 inside
    except QhullError:  # the feet of one wall, in a line: nothing to be inside of
        inside_m = -np.inf
    low = end[2] - below_m < (ref.top_z_m if solid else ref.bottom_z_m) - 0.02
    if inside_m >= cfg.place_margin_m and not low:
        return T_rel
    walled = not solid and ref.top_z_m - ref.bottom_z_m >= cfg.place_wall_m
    goal = end.copy()
    if inside_m < cfg.place_margin_m:
        round_ = geom.footprint_fill < cfg.box_min_fill  # a disc or ball turns in no way that widens it
        half_m = geom.half_major_m if round_ else float(np.hypot(geom.half_major_m, geom.half_minor_m))
        radius_m = half_m + cfg.place_clear_m
        goal[:2] = _walled_floor_xy(ref, floor, radius_m, cfg) if walled else floor[:, :2].mean(0)
    goal[2] = max(end[2], ref.top_z_m + cfg.place_drop_m + below_m)
    travelled = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(c_path, axis=0), axis=1))]
    s_ = travelled / max(travelled[-1], 1e-9)
    w = np.c_[s_, s_, np.clip(2.0 * s_, 0.0, 1.0)]
    out = T_rel.copy()
    if walled and turn_palm:
        finger = (T_rel[-1] @ T_grasp)[:3, 1]
        turn = float(np.arctan2(ref.major_axis[1], ref.major_axis[0]) - np.arctan2(finger[1], finger[0]))
        turn = (turn + np.pi / 2) % np.pi - np.pi / 2  # the palm is the same turned half a turn
        Rz = Rotation.from_rotvec(np.outer(turn * s_, [0.0, 0.0, 1.0])).as_matrix()  # (T, 3, 3)
        out[:, :3, :3] = Rz @ T_rel[:, :3, :3]  # about the object's centre: it stays on its path
        out[:, :3, 3] = c_path + np.einsum("tij,tj->ti", Rz, T_rel[:, :3, 3] - c_path)
    out[:, :3, 3] += w * (goal - end)
    if walled:  # lowered in, straight down, a centimetre a frame
        depth_m = goal[2] - (ref.bottom_z_m + cfg.place_lower_m + below_m)
        n = int(np.ceil(max(depth_m, 0.0) / 0.01))
        down = np.repeat(out[-1:], n, axis=0)
        down[:, 2, 3] -= depth_m * np.arange(1, n + 1) / max(n, 1)
        out = np.concatenate([out, down])
    return out


def _solid_top(ref: ObjectGeometry, cfg: ActionConfig) -> bool:
    """Whether a destination standing up from the table (``place_wall_m``) is solid, with its top
    as the floor (a block to stack on, a closed box), rather than open with walls (a basket, an
    open drawer). Its points within ``place_floor_m`` of its top must cover at least
    ``place_solid_share`` of the 5 mm cells all its points cover seen from above, and at least
    ``place_solid_fill`` of its footprint's rectangle: a solid top fills its footprint (the
    sides seen add thin edges), walls' tops are thin rims round a floor or an inside seen lower
    down. On the development seeds: blocks 0.87–0.95 and 0.31–0.51; baskets, boxes and bowls
    0.25–0.35 and 0.08–0.13; open drawers 0.50–0.60 and 0.09–0.10."""
    pts = ref.points_base_m
    if ref.top_z_m - ref.bottom_z_m < cfg.place_wall_m or len(pts) < 8:
        return False

    def cells(p: np.ndarray) -> int:
        return len(set(map(tuple, np.floor(p[:, :2] / 0.005).astype(int))))

    top = cells(pts[pts[:, 2] >= ref.top_z_m - cfg.place_floor_m])
    fill = top * 0.005**2 / max(4.0 * ref.half_major_m * ref.half_minor_m, 1e-9)
    return top >= cfg.place_solid_share * cells(pts) and fill >= cfg.place_solid_fill


def _walled_floor_xy(ref: ObjectGeometry, floor: np.ndarray, radius_m: float, cfg: ActionConfig) -> np.ndarray:
    """Where inside a walled destination an object of ``radius_m`` (its half extent and the
    clearance) goes: (2,) base-frame xy.

    The camera rarely sees such a floor: over a drawer's front or a basket's near wall it sees
    the walls' faces down to their feet (the ``floor`` points (n, 3) are those feet). So the
    candidates (a 5 mm grid) lie inside the horizontal hull of the destination's body, its
    largest part seen from above (a drawer's handle stands off the front with nothing seen
    between: no place for things). Of those at least ``radius_m`` from every wall point (over
    ``place_floor_m`` above the floor), the nearest to the seen feet wins; if none is that
    clear, the clearest.

    (A grid over a few hundred points costs well under a millisecond; SciPy's cKDTree answers
    the clearance and the connected parts. No largest-empty-circle routine made for this was
    found in the project's libraries.)
    """
    from matplotlib.path import Path as Polygon
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import ConvexHull, QhullError, cKDTree

    pts = ref.points_base_m
    tree = cKDTree(pts[:, :2])
    links = tree.sparse_distance_matrix(tree, 0.02)
    _, part = connected_components(links, directed=False)
    body = pts[part == np.bincount(part).argmax()]
    walls = pts[pts[:, 2] > ref.bottom_z_m + cfg.place_floor_m]
    try:
        hull = ConvexHull(body[:, :2])
    except QhullError:
        return floor[:, :2].mean(0)
    lo, hi = body[:, :2].min(0), body[:, :2].max(0)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], 0.005), np.arange(lo[1], hi[1], 0.005))
    cand = np.c_[gx.ravel(), gy.ravel()]
    cand = cand[Polygon(body[hull.vertices, :2]).contains_points(cand)]
    if len(cand) == 0:
        return floor[:, :2].mean(0)
    clear = cKDTree(walls[:, :2]).query(cand)[0] if len(walls) else np.full(len(cand), np.inf)
    ok = clear >= radius_m
    if ok.any():
        return cand[ok][np.argmin(cKDTree(floor[:, :2]).query(cand[ok])[0])]
    return cand[np.argmax(clear)]


def _pouring(rec, geom: ObjectGeometry, T_rel, ref, cfg, problems, notes: list | None = None) -> None:
    """Grasp the container from the side, tip it along the lifted path over the destination,
    hold, turn it back. A shallower pour than the lifted one is a ``notes`` entry: the planner
    then takes another sample's whole pour where one can be followed."""
    notes = [] if notes is None else notes
    c = geom.centre_base_m
    T_grasp = _side_grasp(rec, geom, 0.6, "container", cfg, problems, ref)  # fingers clear of the beads' way out
    if T_grasp is None:
        return
    mouth_base_m = np.array([c[0], c[1], geom.top_z_m])
    preferred = _tilt_sign(T_rel, T_grasp, None if ref is None else ref.centre_base_m - c)
    # Either way of turning pours once the mouth is aimed (below); the way toward the
    # destination is tried first, the other where the wrist cannot follow it (its last joint's
    # travel decides, as for the oracle).

    def aimed(max_tilt_rad: float | None) -> tuple[np.ndarray, int]:
        """The pour (T, 4, 4) the arm follows best at full speed, either way, and its peak frame."""
        best = None
        for sign in (preferred, -preferred):
            T_pour = _about_approach_axis(T_rel, T_grasp, sign, max_tilt_rad)
            if ref is not None:
                T_pour = _mouth_over(T_pour, mouth_base_m, ref, cfg)
            peak = int(np.argmax(_tilt_rad(T_pour)))
            tilt, back = _carried(T_pour[: peak + 1], T_grasp, cfg), _carried(T_pour[peak:], T_grasp, cfg)
            path = np.concatenate([tilt, back])
            _, err = rec.ik.track(rec.q_cmd, path, stride=cfg.ik_stride, substeps=cfg.ik_substeps)
            if best is None or err.max() < best[0] - 1e-9:
                best = (float(err.max()), T_pour, peak)
            if err.max() <= cfg.max_follow_error_m:
                break
        return best[1], best[2]

    def poured(T_pour: np.ndarray, peak: int) -> tuple[MotionRecorder, list[str]]:
        """Tip, hold while the contents run out, then turn back, on a fork of ``rec``: the
        lifted path passes its peak in one flow frame, far too short for beads to leave."""
        trial, trial_problems = rec.fork(), []
        tip = partial(_carried, T_pour[: peak + 1], T_grasp, cfg)  # slowdown → path
        _follow_path(trial, tip, "pouring along the lifted path", trial_problems, cfg)
        trial.wait(cfg.pour_hold_s)
        _follow_path(trial, partial(_carried, T_pour[peak:], T_grasp, cfg), "turning back upright", trial_problems, cfg)
        return trial, trial_problems

    trial, trial_problems = poured(*aimed(None))
    # Where the arm cannot follow the lifted tilt even slowly, a shallower pour is tried: a tall
    # bottle held 60 % up and tipped the lifted 140° swung the hand out of reach (5 of 25
    # cross-category pours on the development seeds were not executed, the path 5–9 cm off).
    for max_tilt in cfg.pour_fallback_tilts_rad if trial_problems else ():
        shallower, shallower_problems = poured(*aimed(max_tilt))
        if not shallower_problems:
            trial, trial_problems = shallower, shallower_problems
            lifted_deg = float(np.degrees(_tilt_rad(T_rel).max()))
            notes.append(
                f"the pour tips {np.degrees(max_tilt):.0f}°, not the lifted {lifted_deg:.0f}°: "
                "the arm cannot follow the lifted tilt"
            )
            break
    rec.absorb(trial)
    problems.extend(trial_problems)
    rec.mark("release")
    rec.wait(0.5)


def _side_grasp(
    rec, geom: ObjectGeometry, height_share: float, what: str, cfg, problems, ref: ObjectGeometry | None = None
) -> np.ndarray | None:
    """Come down beside a vessel and close on it from the side, ``height_share`` of its height
    up (:func:`~robot.grasps.side_grasp_plan`), the hand clear of ``ref``'s observed points;
    returns the grasp's TCP pose (4, 4), or None where there is no side grasp (the problem is
    recorded)."""
    c = geom.centre_base_m
    grasp_z = geom.bottom_z_m + height_share * geom.height_m
    keep_clear = None if ref is None else ref.points_base_m
    try:
        R, d, q_pre = side_grasp_plan(rec, np.array([c[0], c[1], grasp_z]), keep_clear)
    except RuntimeError:
        problems.append(f"no reachable side grasp of the {what}")
        return None
    T_grasp = pose(R, [c[0], c[1], grasp_z])
    pre, pre2 = pre_grasps(T_grasp, d)
    if not rec.move_to_joint(pre, q_seed=q_pre):
        problems.append(f"the pre-grasp above the {what} is unreachable")
    _follow(rec, _linear(rec, pre2, 0.8), f"descent beside the {what}", problems, cfg, transit=True)
    _follow(rec, _linear(rec, T_grasp, 0.8), "approach to the side grasp", problems, cfg)
    rec.mark("grasp")
    rec.grip(close=True, duration_s=0.6, squeeze_to_m=max(0.0, _vessel_radius_m(geom) - 0.012))
    rec.mark("follow")
    return T_grasp


def _vessel_radius_m(geom: ObjectGeometry) -> float:
    """A container's body radius from its points: the larger half extent, unless one is well over
    the other (a mug's handle sticks out along the major axis; the minor then spans the body).

    Too large a radius squeezes too little: a mug measured across its handle (3.6 cm against
    its 2.8 cm body) slipped out of the hand while tipped.
    """
    lo, hi = sorted((geom.half_major_m, geom.half_minor_m))
    return lo if hi > 1.2 * lo else hi


def _tilt_rad(T_rel: np.ndarray) -> np.ndarray:
    """(T,) each frame's rotation angle."""
    return Rotation.from_matrix(T_rel[:, :3, :3]).magnitude()


def _tilt_sign(T_rel: np.ndarray, T_grasp: np.ndarray, toward_base: np.ndarray | None) -> float:
    """+1 or −1: the way about the grasp's approach axis (TCP z) that tips the container's mouth
    toward ``toward_base`` (3,), the direction to the destination seen in the depth points,
    where the approach axis leaves a choice; else the way the lifted rotation turns. A
    generated flow gets a small cup's tilt angle right far more often than its axis (whose
    sign decides where the beads go)."""
    z = T_grasp[:3, 2]
    rv = Rotation.from_matrix(T_rel[:, :3, :3]).as_rotvec()
    ang = np.linalg.norm(rv, axis=1)
    k = int(np.argmax(ang))
    sign = 1.0 if ang[k] < 1e-9 or rv[k] @ z >= 0 else -1.0
    if toward_base is not None:
        d = np.array([toward_base[0], toward_base[1], 0.0])
        tip = np.cross(z, [0.0, 0.0, 1.0])  # where the mouth (up) heads when turning by + about z
        if np.linalg.norm(d) > 1e-6 and abs(tip @ d) > 0.3 * np.linalg.norm(tip) * np.linalg.norm(d):
            sign = 1.0 if tip @ d > 0 else -1.0
    return sign


def _about_approach_axis(
    T_rel: np.ndarray, T_grasp: np.ndarray, sign: float, max_tilt_rad: float | None = None
) -> np.ndarray:
    """T_rel (T, 4, 4) with each frame's rotation replaced by the same angle (at most
    ``max_tilt_rad``) about the grasp's approach axis (TCP z), turning by ``sign``, and the
    grasp point moving along its lifted path.

    The hand pours by turning its last joint, which turns the TCP about its z axis; a lifted
    rotation about a slightly different axis (the flow of a small cup pins it down poorly)
    would ask the whole arm to swing the cup around instead.
    """
    z = T_grasp[:3, 2]
    ang = _tilt_rad(T_rel) if max_tilt_rad is None else np.minimum(_tilt_rad(T_rel), max_tilt_rad)
    p_grasp = T_rel[:, :3, :3] @ T_grasp[:3, 3] + T_rel[:, :3, 3]  # where the lifted motion takes the grasp point
    out = np.tile(np.eye(4), (len(T_rel), 1, 1))
    out[:, :3, :3] = Rotation.from_rotvec(sign * ang[:, None] * z).as_matrix()
    out[:, :3, 3] = p_grasp - out[:, :3, :3] @ T_grasp[:3, 3]
    return out


def _mouth_over(T_pour: np.ndarray, mouth_base_m: np.ndarray, ref: ObjectGeometry, cfg: ActionConfig) -> np.ndarray:
    """T_pour (T, 4, 4) shifted so that at its most tipped frame the container's mouth (centre of
    its rim, ``mouth_base_m`` (3,) before the motion) is over the destination seen in the depth
    points, short of its middle by ``pour_aim_short`` of its radius against the way the mouth
    points (the contents leave moving that way), and at least ``pour_mouth_clearance_m`` above
    its top. The shift grows with the distance travelled up to that frame and stays after it.

    The lifted path gets the pour's shape right but its end only to the flow's accuracy: a few
    centimetres of a bowl's radius decide whether beads land inside.
    """
    peak = int(np.argmax(_tilt_rad(T_pour)))
    R_k, t_k = T_pour[peak, :3, :3], T_pour[peak, :3, 3]
    mouth_k = R_k @ mouth_base_m + t_k
    points = R_k[:, 2].copy()  # the container's axis, out of its mouth
    points[2] = 0.0
    if np.linalg.norm(points) < 1e-6:
        return T_pour
    points /= np.linalg.norm(points)
    r_dest = min(ref.half_major_m, ref.half_minor_m)
    aim = ref.centre_base_m[:2] - cfg.pour_aim_short * r_dest * points[:2]
    shift = np.r_[aim - mouth_k[:2], max(0.0, ref.top_z_m + cfg.pour_mouth_clearance_m - mouth_k[2])]
    travelled = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(T_pour[:, :3, 3], axis=0), axis=1))]
    w = np.clip(travelled / max(travelled[peak], 1e-9), 0.0, 1.0)
    w[peak:] = 1.0
    out = T_pour.copy()
    out[:, :3, 3] += w[:, None] * shift
    return out


def _pushing(
    rec, geom: ObjectGeometry, T_rel, ref, cfg, problems, sweep: SweepConfig | None = None, notes: list | None = None
) -> None:
    """Push the object along the lifted path; with ``sweep``, go on sweeping the flat reference
    area with it in straight strokes (:mod:`sadiff_core.actions.sweep`; ``notes`` says where the
    sweep stops short)."""
    notes = [] if notes is None else notes
    c0 = geom.centre_base_m
    c_path = np.einsum("tij,j->ti", T_rel[:, :3, :3], c0) + T_rel[:, :3, 3]
    a, b = moving_span(T_rel, cfg.retime)
    disp = c_path[b, :2] - c_path[a, :2]
    if b <= a or np.linalg.norm(disp) < 1e-3:
        problems.append("the lifted path does not move the object: nothing to push")
        return
    u = np.r_[disp / np.linalg.norm(disp), 0.0]
    if sweep is not None:
        # A push the strokes go on from is made straight (the lifted path's chord): the face
        # keeps its heading, so a lifted path's sideways drift moves the face, not the object,
        # and the strokes would start from where the object is not (2–4 cm off on the
        # development seeds).
        s = np.clip((c_path - c_path[a]) @ u / float(np.linalg.norm(disp)), 0.0, 1.0)
        c_path = c_path[a] + s[:, None] * (c_path[b] - c_path[a])
    b = _push_end(c_path, a, b, geom, ref, u, cfg)
    gap = 0.03
    back0, back1 = _push_backs(geom, u, cfg)
    start = c0[:2] - u[:2] * (back0 + FACE_HALF_M + gap)
    z_push = TIP_BELOW_TCP_M + _push_height(geom, cfg)
    z_above = max(geom.top_z_m + TIP_BELOW_TCP_M + 0.04, 0.08)
    heading = float(np.arctan2(u[1], u[0]))
    rec.grip_cmd = 0.0  # the fingertips, closed, are the pushing face
    # The push: the face (TCP yaw = heading, or the half turn) closes the gap to the object's
    # back, then translates with it, gaining on the centre what the box's back loses as it
    # turns flush with the face (over the first half of the stroke).
    travelled = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(c_path[a : b + 1, :2], axis=0), axis=1))]
    settle = np.clip(travelled / max(cfg.push_settle_frac * travelled[-1], 1e-9), 0.0, 1.0)
    behind = back0 + FACE_HALF_M + settle * (back1 - back0)
    face_path = c_path[a : b + 1, :2] - u[:2] * behind[:, None]
    follow_pts = np.r_[[[*start, z_push]], np.c_[face_path, np.full(b - a + 1, z_push)]]
    lean = cfg.push_lean_rad if geom.height_m >= cfg.push_tall_m else 0.0
    tried = []  # (error, leaning, above, down, path)
    for ln in (lean, 0.0) if lean else (0.0,):  # upright where the arm cannot lean
        for yaw in face_yaws(heading):
            Rf = _leaning(top_down(yaw), u, ln)
            # The fingertips stay where an upright hand's would be; the TCP moves with the lean.
            shift = TIP_BELOW_TCP_M * (np.array([0.0, 0.0, -1.0]) - Rf[:, 2])
            frames = np.tile(np.eye(4), (len(follow_pts), 1, 1))
            frames[:, :3, :3], frames[:, :3, 3] = Rf, follow_pts + shift
            cfg_push = RetimeConfig(
                speed_m_s=cfg.push_speed_m_s, turn_rad_s=cfg.retime.turn_rad_s, dt_s=cfg.retime.dt_s, smooth_window=0
            )
            path = retime(frames, cfg_push)
            above, down = pose(Rf, np.r_[start, z_above] + shift), pose(Rf, np.r_[start, z_push] + shift)
            q, ok = rec.ik.solve(rec.q_cmd, above)
            _, err = rec.ik.track(
                q,
                np.concatenate([_linear_from(above, down, 0.8), path]),
                stride=cfg.ik_stride,
                substeps=cfg.ik_substeps,
            )
            tried.append((float(err.max()), bool(ln), above, down, path))
    leaning = [t for t in tried if t[1] and t[0] <= cfg.max_track_error_m]
    _, _, above, down, path = min(leaning or tried, key=lambda t: t[0])
    if not rec.move_to_joint(above):
        problems.append("the pose above the push start is unreachable")
    _follow(rec, _linear(rec, down, 0.8), "descent behind the object", problems, cfg)
    rec.mark("grasp")
    rec.mark("follow")
    # Tracked once: the push path is timed at the push speed already (retries would repeat it).
    _follow_path(rec, lambda f: path, "pushing along the lifted path", problems, cfg, slowdowns=(1.0,))
    last = u
    if sweep is not None and ref is not None:
        along, across = _settled_extents(geom, u, cfg)
        strokes, _, _ = plan_strokes(ref, c_path[a : b + 1, :2], u[:2], along, across, sweep)
        last = _sweep_strokes(
            rec, strokes, u, (along, across), (z_push, z_above), gap, sweep.stroke_speed_m_s, cfg, notes
        )
    rec.mark("release")
    rec.wait(0.2)
    T = rec.commanded_tcp()
    T1 = T.copy()
    T1[:3, 3] -= 0.02 * last
    _follow(rec, _linear(rec, T1, 0.4), "backing off", problems, cfg, transit=True)
    T2 = T1.copy()
    T2[2, 3] += 0.07
    _follow(rec, _linear(rec, T2, 0.6), "lifting off", problems, cfg, transit=True)
    if cfg.home_after_push:
        joint_move(rec, rec.ik.q_rest)


def _leaning(R_down: np.ndarray, u: np.ndarray, lean_rad: float) -> np.ndarray:
    """(3, 3) a downward TCP orientation ``R_down`` pitched about its y axis so that the fingers
    lean back from the push ``u`` (3,) by ``lean_rad``: their tips lead, and only the tips meet a
    tall object's wall."""
    if not lean_rad:
        return R_down
    sign = 1.0 if float(R_down[:, 0] @ u) >= 0.0 else -1.0
    c, s_ = np.cos(sign * lean_rad), np.sin(sign * lean_rad)
    return R_down @ np.array([[c, 0.0, s_], [0.0, 1.0, 0.0], [-s_, 0.0, c]])


def _settled_extents(geom: ObjectGeometry, u: np.ndarray, cfg: ActionConfig) -> tuple[float, float]:
    """(along, across): a pushed object's half extents along the push ``u`` (3,) and across it
    once it lies flush with the face (:func:`_push_backs`); a round one keeps its reaches."""
    side = np.array([-u[1], u[0], 0.0])
    if geom.footprint_fill < cfg.box_min_fill:
        return geom.reach_m(-u), geom.reach_m(side)
    if abs(float(geom.major_axis @ u)) >= abs(float(geom.minor_axis @ u)):
        return geom.half_major_m, geom.half_minor_m
    return geom.half_minor_m, geom.half_major_m


def _sweep_strokes(
    rec,
    strokes: list[Stroke],
    u: np.ndarray,
    halves: tuple[float, float],
    heights,
    gap: float,
    speed_m_s: float,
    cfg,
    notes: list[str],
) -> np.ndarray:
    """Push the tool along ``strokes`` (after the flow's push along ``u`` (3,)); ``halves`` its
    half extents (along u, across u), ``heights`` (pushing, above) the TCP's. A stroke in a new
    direction backs off, rises, comes down behind the tool and pushes; one straight on goes on
    pushing. A stroke the arm cannot make ends the sweep there (the push and the strokes before
    it stand: each later stroke starts where it would have left the tool). Returns the last
    made stroke's direction (3,); where the sweep stops short, ``notes`` says why."""
    z_push, z_above = heights
    last, done = u, 0
    for s in strokes:
        trial, trial_problems = rec.fork(), []
        d = np.r_[s.direction, 0.0]
        behind = (halves[0] if abs(float(d @ u)) > 0.5 else halves[1]) + FACE_HALF_M
        face_end = s.end_xy - s.direction * behind
        if s.approach:
            T = trial.commanded_tcp()
            T[:3, 3] -= 0.02 * last
            T[2, 3] = z_above
            _follow(trial, _linear(trial, T, 0.5), "backing off", trial_problems, cfg, transit=True)
            face_start = s.start_xy - s.direction * (behind + gap)
            best = None
            for yaw in face_yaws(float(np.arctan2(d[1], d[0]))):
                Rf = top_down(yaw)
                above, down = pose(Rf, [*face_start, z_above]), pose(Rf, [*face_start, z_push])
                end = pose(Rf, [*face_end, z_push])
                q, _ = trial.ik.solve(trial.q_cmd, above)
                _, err = trial.ik.track(q, np.stack([down, end]), stride=1, substeps=cfg.ik_substeps)
                if best is None or err.max() < best[0]:
                    best = (float(err.max()), above, down)
            _, above, down = best
            if not trial.move_to_joint(above):
                trial_problems.append("the pose above the stroke is unreachable")
            _follow(trial, _linear(trial, down, 0.6), "descent", trial_problems, cfg)
        T = trial.commanded_tcp()
        T[:2, 3] = face_end
        T[2, 3] = z_push
        dist = float(np.linalg.norm(T[:3, 3] - trial.commanded_tcp()[:3, 3]))
        _follow(trial, _linear(trial, T, max(dist / speed_m_s, 0.3)), "stroke", trial_problems, cfg)
        if trial_problems:
            notes.append(
                f"the sweep stops after {done} of its {len(strokes)} strokes: the next one's {trial_problems[0]}"
            )
            break
        rec.absorb(trial)
        done += 1
        last = d
    return last


def _push_end(
    c_path: np.ndarray, a: int, b: int, geom: ObjectGeometry, ref: ObjectGeometry | None, u: np.ndarray, cfg
) -> int:
    """The frame the push ends at: ``b``, or earlier where the object's front meets a reference
    that stands up from the table (``cfg.push_wall_m``). c_path (T, 3) the object's centre; u (3,)
    the push's direction. The front is the object's reach along u from its centre; the
    reference's points above the table's first centimetre are what it meets."""
    if ref is None or ref.top_z_m < cfg.push_wall_m:
        return b
    wall = ref.points_base_m[ref.points_base_m[:, 2] > min(0.01, 0.5 * ref.top_z_m), :2]
    if not len(wall):
        return b
    reach = geom.reach_m(u)
    d = np.linalg.norm(c_path[a + 1 : b + 1, None, :2] - wall[None], axis=2).min(1) - reach  # (b − a,)
    hit = np.flatnonzero(d <= cfg.push_stop_m)
    return b if not len(hit) else max(a + 1, a + 1 + int(hit[0]))


def _push_height(geom: ObjectGeometry, cfg) -> float:
    """How high over the table the fingertips push: just over it (``TIP_CLEARANCE_M``), but a
    tall object (``cfg.push_tall_m``) a fifth of its height up, at most 2.5 cm, so that the tips
    meet its wall rather than wedge under its base."""
    if geom.height_m < cfg.push_tall_m:
        return TIP_CLEARANCE_M
    return float(min(0.2 * geom.height_m, 0.025))


def _push_backs(geom: ObjectGeometry, u: np.ndarray, cfg: ActionConfig) -> tuple[float, float]:
    """How far behind the centre the pushing face touches, at the start and once the push has settled.

    A flat face pushing a box along ``u`` (3,) turns it until one of its sides lies flush
    with the face, then drives it straight: the box's back comes from its reach at the start
    (a corner, for a box turned toward the push) to that side's half extent, the side that
    needs the smaller turn. The face must gain the difference on the box's centre, or it ends
    that much short (a brick pushed corner first: 3 cm). Read from the observed axes; a round
    object (its footprint fills less than ``box_min_fill`` of its rectangle) keeps its reach.

    Returns (start, settled), metres from the centre to the face's contact, both ≥ 0.
    """
    start = geom.reach_m(-u)
    return start, min(start, _settled_extents(geom, u, cfg)[0])


def _robot_side(geom: ObjectGeometry) -> np.ndarray:
    """(3,) horizontal unit direction from the part toward the robot's base: the side a
    fixture's front (its handle) faces in these workcells."""
    n = -geom.centre_base_m.copy()
    n[2] = 0.0
    return n / max(np.linalg.norm(n), 1e-9)


def _front(geom: ObjectGeometry) -> np.ndarray:
    """(3,) horizontal unit normal of the part's footprint side that faces the robot: of the
    sides of the points' minimum-area rectangle (OpenCV's), the one nearest :func:`_robot_side`.

    A fixture stands turned to the robot by up to 45°; a handle along its front then lies
    askew to the direction of the robot, and only its end stands out most that way.
    """
    robot = _robot_side(geom)
    best = max(_footprint_sides(geom)[:2], key=lambda v: abs(float(v @ robot)))
    return best if float(best @ robot) >= 0.0 else -best


def _footprint_sides(geom: ObjectGeometry) -> tuple[np.ndarray, ...]:
    """The four horizontal unit normals (3,) of the sides of the points' minimum-area rectangle
    (OpenCV's): u, its perpendicular, −u, and the perpendicular's opposite."""
    import cv2

    (_, _), (_, _), angle_deg = cv2.minAreaRect(geom.points_base_m[:, :2].astype(np.float32))
    a = np.deg2rad(angle_deg)
    u, v = np.array([np.cos(a), np.sin(a), 0.0]), np.array([-np.sin(a), np.cos(a), 0.0])
    return u, v, -u, -v


def _handle(geom: ObjectGeometry, cfg: ActionConfig, hinged: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The handle seen in a part's points: (its bar's centre (3,), the bar's axis (3,)), base frame.

    The handle is what stands out most toward the robot (the points within ``handle_depth_m``
    of the most protruding one); its bar's axis their principal direction. A ``hinged`` part's
    handle is a bar along its front, and stands out most from the front (:func:`_front`):
    measured toward the robot, a chest's handle askew to that direction gave its nearer end
    alone, 1.4 cm from a post (development seed 500023, with the oracle's flow). A sliding
    lid's knob is no bar along its front, and its footprint takes in the runners: measured
    from that front, 1 of 25 development lids (category variant) was sought 8 cm off its knob.
    """
    centre = geom.centre_base_m
    outward = _front(geom) if hinged else _robot_side(geom)
    s = (geom.points_base_m - centre) @ outward
    handle = geom.points_base_m[s >= s.max() - cfg.handle_depth_m]
    if len(handle) < 3:
        handle = geom.points_base_m[s >= np.percentile(s, 90)]
    h_centre = handle.mean(0) - 0.005 * outward  # the bar's axis lies behind its visible face
    evals, evecs = np.linalg.eigh(np.cov((handle - handle.mean(0)).T) + 1e-12 * np.eye(3))
    return h_centre, evecs[:, -1]


def _opening(
    rec,
    geom: ObjectGeometry,
    T_rel,
    ref,
    cfg,
    problems,
    pinch: tuple | None = None,
    hinged: bool = False,
    notes: list | None = None,
) -> None:
    """Grasp the part's handle (or ``pinch`` = (point (3,), approach (3,), closing direction (3,))
    where no handle is seen: :func:`_edge_pinch`), carry it along T_rel, let go and clear up
    (``hinged``: the part swings, :func:`_handle`)."""
    outward = _robot_side(geom)
    if pinch is None:
        h_centre, bar = _handle(geom, cfg, hinged)
        approach = tilted_approach(-outward, cfg.handle_tilt_rad)
        close = np.cross(bar, approach)
        if np.linalg.norm(close) < 1e-6:
            close = np.cross([0.0, 0.0, 1.0], approach)
        turns = cfg.hand_turns_rad
    else:  # a pinched panel cannot turn between the pads: the hand turns all the way with it
        h_centre, approach, close = pinch
        turns = (None,)
    opening_m = 0.02

    def opening_path(T_grasp: np.ndarray, slow: float = 1.0, turn: float | None = None) -> np.ndarray:
        return _carried(T_rel, T_grasp, cfg, slow, max_hand_turn_rad=turn)

    best = None
    for turn in turns:
        plan = plan_grasp(
            rec,
            h_centre,
            approach,
            close / np.linalg.norm(close),
            lambda T, turn=turn: opening_path(T, turn=turn),
            stride=cfg.ik_stride,
            substeps=cfg.ik_substeps,
        )
        if best is None or plan.err_m < best[0].err_m:
            best = (plan, turn)
        if plan.err_m <= cfg.max_track_error_m:
            break
    plan, turn = best
    grasp_handle(rec, plan, opening_m=opening_m)
    e = rec.ik.pose_error(rec.ik.fk(rec.q_cmd), plan.T_grasp)[0]
    if e > cfg.max_track_error_m:
        problems.append(f"the handle grasp is unreachable (off by {100 * e:.1f} cm)")
    rec.mark("grasp")
    rec.mark("follow")
    T_held = rec.commanded_tcp()
    _follow_path(
        rec,
        lambda f: opening_path(T_held, f, turn),
        "opening along the lifted path",
        problems,
        cfg,
        ik=plan.ik,
        min_share=cfg.opening_min_reach_share,
        notes=notes,
    )
    rec.wait(0.2)
    rec.mark("release")
    release_and_retreat(rec, plan, opening_m=opening_m)
    rec.grip(close=False, duration_s=0.3)
    if cfg.home_after_opening:
        # Leave the part: straight up clear of the fixture, then back to the ready pose in joint
        # space. The hand ends the stroke beside the opened door or drawer with its wrist
        # turned; the next step's move from there would sweep through the door and shut it.
        top = max(geom.top_z_m, ref.top_z_m if ref is not None else geom.top_z_m)
        up = rec.commanded_tcp()
        up[2, 3] = max(up[2, 3], top + 0.08)
        missed: list[str] = []  # the opening is done either way: a missed clearance is not a problem of the plan
        _follow(rec, _linear(rec, up, 0.8), "clearing up from the opened part", missed, cfg, transit=True)
        if not missed:
            joint_move(rec, rec.ik.q_rest)
    rec.wait(0.5)


def _slide_opening(rec, geom: ObjectGeometry, T_rel, ref, cfg, problems, notes: list | None = None) -> None:
    """Slide a part open along T_rel: where it is a lid with a knob (:func:`_knob`), along its
    runners (:func:`_squared_slide`) and by the knob, from above; otherwise as lifted, by what
    stands out of it toward the robot (:func:`_opening`)."""
    knob = _knob(geom, cfg)
    if cfg.square_lid_slides and knob is not None:  # a lid with a knob on top (a drawer's lip is no knob)
        T_rel = _squared_slide(T_rel, geom, ref, cfg)
    slide = T_rel[-1, :3, 3].copy()
    slide[2] = 0.0
    if not cfg.knob_grasp or knob is None or np.linalg.norm(slide) < cfg.knob_min_slide_m:
        _opening(rec, geom, T_rel, ref, cfg, problems, notes=notes)
        return
    # The fingers close along the slide, as the oracle's: the pull then presses a pad on the knob.
    pinch = (knob, np.array([0.0, 0.0, -1.0]), slide / np.linalg.norm(slide))
    _opening(rec, geom, T_rel, ref, cfg, problems, pinch=pinch, notes=notes)


def _squared_slide(
    T_rel: np.ndarray, geom: ObjectGeometry, ref: ObjectGeometry | None, cfg: ActionConfig
) -> np.ndarray:
    """(T, 4, 4) a lid's lifted slide T_rel turned onto one side of its footprint (of the sides
    of its points' minimum-area rectangle, OpenCV's), each frame as far along it as the lifted
    path has gone, without turning or rising. A lid can neither rise nor sink, so what the
    lifting put into height (the camera's depth, its least certain direction) is slide too:
    with the oracle's own flow one lid's lifted path sank 6.2 cm and slid 4.3 (development
    seed 500023).

    A lid slides along its runners, which run along its sides and on past it on the side it
    slides to. So where its fixture (``ref``) reaches at least ``lid_runner_min_m`` farther than
    the lid along a side, that side is the slide's; otherwise the one nearest the lifted
    direction.

    On the development seeds the flow slid the lids of an unseen category (cross-category
    variant) off their runners, toward the robot (50–59° off in the three measured): the hand
    dragged them askew and 5 of 8 lids seen through masks from depth jammed at 36–57 % of the
    intended way. Of six failing lids measured (three of them instance lids, 8–48° off), the
    side nearest the lifted direction was another side in four.
    """
    t = T_rel[:, :3, 3].copy()
    length = np.maximum.accumulate(np.linalg.norm(t, axis=1))  # what the lifting put into height is slide too
    t[:, 2] = 0.0
    k = int(np.argmax(np.linalg.norm(t, axis=1)))
    if np.linalg.norm(t[k]) < 1e-6:
        return T_rel
    sides = _footprint_sides(geom)
    side = max(sides, key=lambda v: float(v @ t[k]))
    if ref is not None:
        c = geom.centre_base_m

        def reach(pts: np.ndarray, v: np.ndarray) -> float:
            return float(np.percentile((pts - c) @ v, 98))

        overhang = {i: reach(ref.points_base_m, v) - reach(geom.points_base_m, v) for i, v in enumerate(sides)}
        best = max(overhang, key=overhang.get)
        if overhang[best] >= cfg.lid_runner_min_m:
            side = sides[best]
    out = np.tile(np.eye(4), (len(T_rel), 1, 1))
    out[:, :3, 3] = length[:, None] * side
    return out


def _knob(geom: ObjectGeometry, cfg: ActionConfig) -> np.ndarray | None:
    """(3,) the middle of a knob on a part seen whole from above as a lid (:func:`_seen_as_lid`),
    or None where none is seen: the points standing ``knob_min_m`` or more over the lid's
    surface (their median height), at most ``knob_max_m`` across.

    What stands out of a lid toward the robot is its near edge, which a box's error moves or
    cuts: on the development seeds (instance variant) the edge found in masks from depth
    (``--perception observed``) lay over 2 cm from the one in the segmentation's masks in 12
    of 25 lids, up to 8.6 cm, while the knob, 2.6 cm over the lid, keeps its pixels.
    """
    if not _seen_as_lid(geom, cfg):
        return None
    pts = geom.points_base_m
    surface = float(np.median(pts[:, 2]))
    knob = pts[pts[:, 2] >= surface + cfg.knob_min_m]
    if len(knob) < 3 or float(np.ptp(knob[:, :2], axis=0).max()) > cfg.knob_max_m:
        return None
    centre = knob.mean(0)
    centre[2] = 0.5 * (float(knob[:, 2].max()) + surface)  # halfway up the knob
    return centre


def _hinge_arc(T_rel: np.ndarray, cfg: ActionConfig, geom: ObjectGeometry | None = None) -> np.ndarray:
    """T_rel (T, 4, 4) of a hinged part made a turn about one fixed line, the hinge.

    The axis is the lifted end rotation's (squared to the table within ``hinge_snap_rad``);
    the line's point the least-squares solution of (I − R_t) p = t_t over the frames; the
    angle the lifted one, made monotone. A generated flow bends the path off the circle a
    handle must follow, and a held handle pulled off its circle slips out of the fingers.

    With the part's points (``geom``), the hinge's side is also read from them: a hinge lies at
    the part's edge away from its handle, and the handle swings out toward the robot (or up).
    Where the lifted line lies on the handle's side of the part instead (the flow swung the
    door from the wrong edge: 4 of 25 cabinet doors on the development seeds, each stalling
    at 13–51 %), the seen line and its way of turning replace it.
    """
    rv = Rotation.from_matrix(T_rel[:, :3, :3]).as_rotvec()
    end = rv[int(np.argmax(np.linalg.norm(rv, axis=1)))]
    if np.linalg.norm(end) < cfg.hinge_min_rad:
        return T_rel
    axis = squared_to_table(end / np.linalg.norm(end), cfg.hinge_snap_rad)
    ang = np.maximum.accumulate(np.clip(rv @ axis, 0.0, None))
    R = Rotation.from_rotvec(ang[:, None] * axis).as_matrix()
    use = ang > cfg.hinge_min_rad
    A = (np.eye(3)[None] - R[use]).reshape(-1, 3)
    p, *_ = np.linalg.lstsq(A, T_rel[use, :3, 3].reshape(-1), rcond=None)
    seen = _seen_hinge(geom, axis, cfg) if geom is not None and not _edge_only(geom, cfg) else None
    if seen is not None:
        p_seen, axis_seen, lever = seen
        if float(_across(geom.centre_base_m - p, axis) @ lever) <= 0.0 or float(axis @ axis_seen) < 0.0:
            p, axis = p_seen, axis_seen
            R = Rotation.from_rotvec(ang[:, None] * axis).as_matrix()
    return _turn_about(R, p)


def _turn_about(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(T, 4, 4) the rotations ``R`` (T, 3, 3) about the line through ``p`` (3,): p stays put."""
    out = np.tile(np.eye(4), (len(R), 1, 1))
    out[:, :3, :3] = R
    out[:, :3, 3] = p - R @ p
    return out


def _across(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """``v`` without its component along the unit ``axis``."""
    return v - (v @ axis) * axis


def _seen_hinge(geom: ObjectGeometry, axis: np.ndarray, cfg: ActionConfig) -> tuple | None:
    """The hinge line a part's points show for a turn about ``axis`` (3,), or None where they
    cannot tell (a handle in the middle of the part).

    Returns (a point on the line (3,), the signed axis (3,) that swings the handle out toward
    the robot and up, the unit lever (3,) from the hinge toward the part's middle).
    """
    h_centre, _ = _handle(geom, cfg, hinged=True)
    lever = _across(h_centre - geom.centre_base_m, axis)
    if np.linalg.norm(lever) < cfg.hinge_side_min_m:
        return None
    e = lever / np.linalg.norm(lever)
    back = float(np.percentile((geom.points_base_m - geom.centre_base_m) @ e, 2))  # the edge away from the handle
    p = geom.centre_base_m + back * e
    swing = np.cross(axis, h_centre - p)
    signed = axis if float(swing @ (_robot_side(geom) + np.array([0.0, 0.0, 1.0]))) >= 0.0 else -axis
    return p, signed, e


def _continued_turn(n_frames: int, turn: tuple) -> np.ndarray:
    """(n_frames, 4, 4) a turn by ``turn`` = (point on the hinge (3,), signed axis (3,), angle rad)
    about that line, minimum-jerk timed."""
    p, axis, angle = np.asarray(turn[0], float), np.asarray(turn[1], float), float(turn[2])
    R = Rotation.from_rotvec((angle * np.r_[0.0, min_jerk(n_frames)][:n_frames])[:, None] * axis).as_matrix()
    return _turn_about(R, p)


def _hinge_opening(rec, geom: ObjectGeometry, T_rel, ref, cfg, problems, notes: list | None = None) -> None:
    if cfg.hinge_turn is not None:  # a closed loop's continuation: the rest of the turn, about the hinge seen
        T_rel = _continued_turn(len(T_rel), cfg.hinge_turn)
    elif cfg.regular_openings:
        T_rel = _hinge_arc(T_rel, cfg, geom)
        if not turn_fits_part(T_rel, geom, cfg):
            T_rel = _lid_turn(T_rel, geom, cfg) if _seen_as_lid(geom, cfg) else _door_turn(T_rel, geom, cfg)
    pinch = _edge_pinch(geom, T_rel, cfg) if cfg.edge_pinch else None
    _opening(rec, geom, T_rel, ref, cfg, problems, pinch=pinch, hinged=True, notes=notes)


def _edge_only(geom: ObjectGeometry, cfg: ActionConfig) -> bool:
    """Whether a part is seen by its top edge alone (at least ``edge_only_share`` of its points
    within ``edge_band_m`` of its top): what stands out of it toward the robot is then the
    edge, not a handle. (Its height alone misleads: a few points of a door's side seen past its
    cabinet made one door of 17 look 18 cm high.)"""
    pts = geom.points_base_m
    return bool(np.mean(pts[:, 2] >= geom.top_z_m - cfg.edge_band_m) >= cfg.edge_only_share)


def turn_fits_part(T_rel: np.ndarray, geom: ObjectGeometry, cfg: ActionConfig | None = None) -> bool:
    """Whether a lifted hinged turn T_rel (T, 4, 4) can be the part's.

    A part seen by its top edge alone as a thin strip (:func:`_edge_only`, under
    ``door_strip_m`` thick) is a door standing at its fixture's front, and turns about an
    upright line; a turn about a level one is a lid's. On the development seeds the flow turned
    a safe's door (an unseen category) like a chest's lid in 6 of 8 scenes, about a line 9 cm
    behind the door at its top: the hand then sought a handle on the edge and the door did not
    move. The other way round, a part seen whole from above as a flat plate at least
    ``lid_min_m`` across (:func:`_seen_as_lid`) is a lid, and turns about a level line: the
    flow turned 2 of 8 toolbox lids (another unseen category) like doors, in every sample.
    """
    cfg = cfg or ActionConfig()
    line = _turn_line(T_rel, cfg.hinge_min_rad)
    width_m = 2 * geom.half_minor_m
    if line is None or cfg.door_strip_m < width_m < cfg.lid_min_m or not _edge_only(geom, cfg):
        return True
    upright = abs(float(line[1][2])) >= np.cos(cfg.hinge_snap_rad)
    return upright if width_m <= cfg.door_strip_m else not upright


def _seen_as_lid(geom: ObjectGeometry, cfg: ActionConfig) -> bool:
    """Whether a part is seen whole from above as a flat plate at least ``lid_min_m`` across."""
    return 2 * geom.half_minor_m >= cfg.lid_min_m and _edge_only(geom, cfg)


def _lid_turn(T_rel: np.ndarray, geom: ObjectGeometry, cfg: ActionConfig) -> np.ndarray:
    """(T, 4, 4) a lid's turn in place of a lifted turn it cannot make (:func:`turn_fits_part`):
    about its long side away from the robot, at its top, by the lifted angle, its front rising.
    The fixtures face the robot with their handles (:func:`_robot_side`), and a lid's hinge lies
    at its edge away from the handle."""
    toward = geom.minor_axis if float(geom.minor_axis @ _robot_side(geom)) >= 0.0 else -geom.minor_axis
    axis = geom.major_axis / np.linalg.norm(geom.major_axis)
    point = geom.centre_base_m - toward * geom.half_minor_m
    point[2] = geom.top_z_m
    front = 2 * geom.half_minor_m * toward
    if float(np.cross(axis, front)[2]) < 0.0:  # turning by + about the axis must raise the front
        axis = -axis
    angle = float(np.max(Rotation.from_matrix(T_rel[:, :3, :3]).magnitude()))
    return _continued_turn(len(T_rel), (point, axis, angle))


def _door_turn(T_rel: np.ndarray, geom: ObjectGeometry, cfg: ActionConfig) -> np.ndarray:
    """(T, 4, 4) a door's turn in place of a lifted turn it cannot make (:func:`turn_fits_part`):
    about an upright line at its front, at the end ``cfg.door_hinge_left`` names, by the lifted
    angle, its free end swinging out toward the robot.

    On the development seeds the flow turned a safe's door (an unseen category) like a lid in
    every one of 12 samples of 3 of its 8 scenes, so no sample's turn could be the door's.
    """
    robot = _robot_side(geom)
    left = np.cross([0.0, 0.0, 1.0], -robot)  # the robot's left, facing the part
    along = geom.major_axis / np.linalg.norm(geom.major_axis)
    if float(along @ left) < 0.0:
        along = -along
    toward = geom.minor_axis if float(geom.minor_axis @ robot) >= 0.0 else -geom.minor_axis
    hinge_end = along if cfg.door_hinge_left else -along
    point = geom.centre_base_m + hinge_end * geom.half_major_m + toward * geom.half_minor_m
    axis = np.array([0.0, 0.0, 1.0])
    if float(np.cross(axis, -hinge_end) @ robot) < 0.0:  # turning by + about the axis must swing the free end out
        axis = -axis
    angle = float(np.max(Rotation.from_matrix(T_rel[:, :3, :3]).magnitude()))
    return _continued_turn(len(T_rel), (point, axis, angle))


def _turn_line(T_rel: np.ndarray, min_rad: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(a point (3,), the unit axis (3,)) of the line T_rel (T, 4, 4) turns about, from its most
    turned frame (None where it turns less than ``min_rad``): (I − R) p = t, least squares."""
    rv = Rotation.from_matrix(T_rel[:, :3, :3]).as_rotvec()
    k = int(np.argmax(np.linalg.norm(rv, axis=1)))
    if np.linalg.norm(rv[k]) < min_rad:
        return None
    p, *_ = np.linalg.lstsq(np.eye(3) - T_rel[k, :3, :3], T_rel[k, :3, 3], rcond=None)
    return p, rv[k] / np.linalg.norm(rv[k])


def _edge_pinch(geom: ObjectGeometry, T_rel: np.ndarray, cfg: ActionConfig) -> tuple | None:
    """Where a door's handle is not seen, the pinch of its top edge at its free end: (point (3,),
    approach (3,), closing direction (3,)), or None where a handle may be seen.

    The camera behind the table sees a cabinet's or a microwave's door only by its top edge
    (a strip under 3 cm high, 18–23 cm wide, on the development seeds): what stands out most
    toward the robot there is the edge itself, and its middle is no handle. Grasped there, a
    door turns about a lever of half its width, the fingers slip, and it stalls at 30–50 %
    (7 of 17 cabinet doors with the oracle's own flows, development seeds 500000–500049). So
    where the part is seen by its top edge (:func:`_edge_only`) and turns about an upright
    line, the hand comes down on the top edge ``edge_inset_m`` in from the end
    farthest from that line and closes across the panel.
    """
    line = _turn_line(T_rel, cfg.hinge_min_rad)
    if line is None or abs(line[1][2]) < np.cos(cfg.hinge_snap_rad):
        return None  # no turn, or a lid's: about a level line
    if not _edge_only(geom, cfg):
        return None
    p, axis = line
    pts = geom.points_base_m
    edge = pts[pts[:, 2] >= geom.top_z_m - 0.015]
    rel = edge - p
    lever = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)
    along = (
        geom.major_axis if float(geom.major_axis @ _across(geom.centre_base_m - p, axis)) >= 0.0 else -geom.major_axis
    )
    end = np.percentile(edge @ along, 98)  # the free end: the major axis points away from the hinge
    at = edge[np.abs(edge @ along - (end - cfg.edge_inset_m)) <= 0.01]
    if len(at) < 3 or lever.max() < 2 * cfg.edge_inset_m:
        return None
    point = at.mean(0)
    point[2] = geom.top_z_m - cfg.edge_depth_m
    close = np.cross([0.0, 0.0, 1.0], along)
    return point, np.array([0.0, 0.0, -1.0]), close / np.linalg.norm(close)


SKILL_PRIMITIVES = {
    "pick_place": _pick_place,
    "stacking": _pick_place,
    "pouring": _pouring,
    "pushing": _pushing,
    "wiping": _pushing,
    "slide_opening": _slide_opening,
    "hinge_opening": _hinge_opening,
}


def _linear_from(T0: np.ndarray, T1: np.ndarray, duration_s: float) -> np.ndarray:
    return linear_path(T0, T1, duration_s, CONTROL_DT_S)


def _linear(rec: MotionRecorder, T1: np.ndarray, duration_s: float) -> np.ndarray:
    return _linear_from(rec.commanded_tcp(), T1, duration_s)


def plan_motion(
    rec: MotionRecorder,
    skill: str,
    target: ObjectGeometry,
    T_base_rel: np.ndarray,
    reference: ObjectGeometry | None = None,
    cfg: ActionConfig | None = None,
    sweep: SweepConfig | None = None,
) -> MotionPlan:
    """Record the whole motion of ``skill`` for a target lifted along ``T_base_rel`` (T, 4, 4).

    Args:
        rec: a recorder at the robot's current commanded state.
        target, reference: the target's and the task's other object's measured geometry.
        sweep: a push goes on sweeping the (flat) reference with the target (a wipe); None: not.
    """
    if skill not in SKILL_PRIMITIVES:
        raise ValueError(f"no motion primitive for skill {skill!r}; known: {', '.join(SKILL_PRIMITIVES)}")
    primitive = SKILL_PRIMITIVES[skill]
    notes: list[str] = []
    if sweep is not None:
        if primitive is not _pushing:
            raise ValueError(f"only a push sweeps an area; {skill!r} does not")
        primitive = partial(_pushing, sweep=sweep, notes=notes)
    elif primitive in (_pouring, _slide_opening, _hinge_opening):
        primitive = partial(primitive, notes=notes)
    cfg = cfg or ActionConfig()
    problems: list[str] = []
    start = rec.n_ticks
    q_before, grip_before = rec.q_cmd.copy(), rec.grip_cmd
    primitive(rec, target, np.asarray(T_base_rel, np.float64), reference, cfg, problems)
    q, g = rec.trajectory()
    q, g = q[start:], g[start:]
    marks = {k: v - start for k, v in rec.marks.items() if v >= start}
    if cfg.smoothing is not None and len(q):
        sm = smooth_to_limits(q, q_before, CONTROL_DT_S, np.asarray(rec.robot.max_acc_rad_s2), cfg.smoothing)
        if not sm.within_limits:
            problems.append(
                f"the motion needs {sm.acc_ratio:.1f}× the arm's acceleration limits even smoothed "
                f"over {sm.sigma_ticks:.0f} ticks"
            )
        P = sm.pad_ticks
        q, g = sm.q_rad, np.concatenate([np.full(P, grip_before), g, np.full(P, g[-1])])
        marks = {k: v + P for k, v in marks.items()}
    T = np.stack([rec.ik.fk(qk) for qk in q]) if len(q) else np.zeros((0, 4, 4))
    return MotionPlan(q, g, T, CONTROL_DT_S, marks, problems, notes)
