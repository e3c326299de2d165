"""The plan record, IK reachability, the motion primitives, and one short rollout per skill on the tiny model."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sadiff_core.plan import Plan, PlanError

T, N, S, K, J = 6, 8, 2, 5, 7


def _plan(**over) -> Plan:
    rng = np.random.default_rng(0)
    kw = dict(
        instruction="put the red block on the plate",
        scene={"task": "pick_block_plate", "seed": 3, "variant": "train"},
        checkpoint={"path": "checkpoints/sadiff_flow", "weights_sha256": "ab"},
        boxes=[{"name": "obj", "xyxy_px": [1, 2, 3, 4], "phrase": "red block"}],
        target="obj",
        skill="pick_place",
        skill_probs={"pick_place": 0.9, "pushing": 0.1},
        keypoints_px=rng.random((N, 2)),
        flows_px=rng.random((S, T, N, 2)),
        best=1,
        lam=1.0,
        use_prior=True,
        T_base_obj_rel=np.tile(np.eye(4), (T, 1, 1)),
        centroid_base_m=rng.random((T, 3)),
        residual_px=rng.random(T),
        converged=np.ones(T, bool),
        sample_scores=rng.random(S),
        robot="panda",
        joint_names=[f"j{i}" for i in range(J)],
        T_base_tcp=np.tile(np.eye(4), (K, 1, 1)),
        q_rad=rng.random((K, J)),
        qd_rad_s=rng.random((K, J)),
        dt_s=0.01,
        gripper=[{"tick": 2, "action": "close", "target_m": 0.0}],
        timings_s={"lifting": 0.1},
        prior_base_m=rng.random((T, 3)),
    )
    kw.update(over)
    return Plan(**kw)


def test_plan_round_trips_through_json(tmp_path):
    p = _plan()
    back = Plan.from_json(p.to_json())
    for name in ("flows_px", "T_base_obj_rel", "q_rad", "converged", "prior_base_m"):
        assert np.allclose(getattr(back, name), getattr(p, name))
    assert back.id == p.id and back.skill_probs == p.skill_probs and back.gripper == p.gripper
    p.save(tmp_path / "plan.json")
    assert Plan.load(tmp_path / "plan.json").instruction == p.instruction
    assert not (tmp_path / "plan.json.tmp").exists()
    assert np.allclose(p.gripper_per_tick(0.04), [0.04, 0.04, 0.0, 0.0, 0.0])


@pytest.mark.parametrize(
    "change, message",
    [
        ({"flows_px": np.zeros((S, T, N + 1, 2))}, "N = 9 where other fields have N = 8"),
        ({"q_rad": np.zeros((K, J - 1))}, "'qd_rad_s' has J = 7 where other fields have J = 6"),
        ({"best": 5}, "'best' must index one of the 2 flow samples"),
        ({"instruction": "  "}, "'instruction' must be a non-empty string"),
        ({"T_base_tcp": np.full((K, 4, 4), np.nan)}, "'T_base_tcp' holds NaN"),
        ({"gripper": [{"tick": 99, "action": "close"}]}, "every gripper event"),
        ({"converged": np.ones(T)}, "'converged' must be booleans"),
    ],
)
def test_a_malformed_plan_is_rejected_with_what_was_wrong(change, message):
    with pytest.raises(PlanError, match=message.replace("(", r"\(").replace(")", r"\)")):
        _plan(**change)


def test_plan_json_errors_name_the_problem():
    d = json.loads(_plan().to_json())
    with pytest.raises(PlanError, match="not a plan record"):
        Plan.from_dict({**d, "format": "x"})
    with pytest.raises(PlanError, match="version 7 is not supported"):
        Plan.from_dict({**d, "version": 7})
    with pytest.raises(PlanError, match="unknown plan fields \\['colour'\\]"):
        Plan.from_dict({**d, "colour": 1})
    with pytest.raises(PlanError, match="lacks fields \\['q_rad'\\]"):
        Plan.from_dict({k: v for k, v in d.items() if k != "q_rad"})
    with pytest.raises(PlanError, match="not valid JSON"):
        Plan.from_json("{")


# ------------------------------------------------------------------ IK and primitives
def test_ik_reaches_reachable_poses_and_refuses_unreachable_ones():
    from scenes.registry import make_episode

    ep = make_episode("pick_block_plate", 0)
    T = ep.ik.fk(ep.q_cmd)
    target = T.copy()
    target[:3, 3] += [0.05, -0.1, -0.1]
    q, ok = ep.ik.solve_multi(ep.q_cmd, target)
    assert ok and ep.ik.pose_error(ep.ik.fk(q), target)[0] < 1e-3
    far = T.copy()
    far[:3, 3] = [2.5, 0.0, 0.3]  # beyond the Panda's ~0.85 m reach
    _, ok = ep.ik.solve_multi(ep.q_cmd, far, n_random=2)
    assert not ok


def test_an_unreachable_object_path_is_reported_not_hidden():
    from sadiff_core.actions import MotionRecorder, ObjectGeometry, plan_motion
    from scenes.registry import make_episode

    ep = make_episode("pick_block_plate", 0)
    rng = np.random.default_rng(0)
    pts = np.array([0.5, 0.0, 0.02]) + rng.uniform(-0.02, 0.02, (200, 3))
    geom = ObjectGeometry.from_points(pts)
    rel = np.tile(np.eye(4), (8, 1, 1))
    rel[4:, :3, 3] = [1.5, 0.0, 0.2]  # carried 1.5 m away: out of reach
    motion = plan_motion(MotionRecorder.of(ep), "pick_place", geom, rel)
    assert not motion.feasible and any("carrying" in p for p in motion.problems)
    ok = rel.copy()
    ok[4:, :3, 3] = [0.0, 0.15, 0.1]
    motion = plan_motion(MotionRecorder.of(ep), "pick_place", geom, ok)
    assert motion.feasible, motion.problems
    assert motion.q_rad.shape[1] == 7 and np.all(np.isfinite(motion.q_rad))
    # The recorded joints respect the limits the IK enforces.
    assert np.all(motion.q_rad >= ep.ik.q_lower - 1e-9) and np.all(motion.q_rad <= ep.ik.q_upper + 1e-9)


def test_geometry_needs_points():
    from sadiff_core.actions import GeometryError, ObjectGeometry

    with pytest.raises(GeometryError, match="only 2 observed points"):
        ObjectGeometry.from_points(np.zeros((2, 3)))


# ------------------------------------------------------------------ rollouts on the tiny model
@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """A tiny model trained for seconds on one demo per skill, with templates built from them."""
    from sadiff_core.data.generate import GenerateConfig, generate
    from sadiff_core.lifting.templates import build_templates
    from sadiff_core.model.train import TrainConfig, train

    root = tmp_path_factory.mktemp("e2e")
    tasks = ("pick_block_plate", "push_puck", "open_drawer", "open_cabinet_door", "pour_cup_bowl")
    generate(root / "demos", GenerateConfig(demos_per_task=1, tasks=tasks, workers=1), progress=False)
    out = root / "tiny"
    train(
        TrainConfig(
            data=str(root / "demos"),
            out=str(out),
            preset="tiny",
            ae_steps=30,
            decoder_steps=5,
            steps=30,
            batch_size=5,
            warmup=5,
            log_every=10,
            checkpoint_every=1000,
            threads=1,
        ),
        progress=False,
    )
    build_templates(root / "demos", progress=False).save(out / "templates.json")
    return out


@pytest.mark.parametrize("task", ["pick_block_plate", "push_puck", "open_drawer", "open_cabinet_door", "pour_cup_bowl"])
def test_one_short_rollout_per_skill_runs_end_to_end(tiny_checkpoint, task):
    from sadiff_core.eval.rollout import RolloutSpec, run_rollout

    r = run_rollout(
        RolloutSpec(task=task, seed=300000, variant="train", checkpoint=str(tiny_checkpoint), n_samples=2, steps=2)
    )
    assert r["error"] == "", r.get("traceback")
    assert r["skill"] in ("pouring", "pick_place", "pushing", "slide_opening", "hinge_opening")
    # The tiny model may read the scene as a skill that cannot move its object: refused, not executed.
    refused = any("does not fit its object" in p for p in r["problems"])
    assert refused or set(r["timings_s"]) >= {"detection", "lifting", "ik"}
    assert not (refused and r["executed"])
    assert r["executed"] == r["feasible"]  # an infeasible plan is reported, not executed
    assert isinstance(r["success"], bool)


def test_eval_cli_rejects_bad_requests_with_what_is_accepted(tmp_path, capsys):
    from sadiff_core.eval.benchmark import EvalConfig, build_specs
    from sadiff_core.eval.cli import main

    with pytest.raises(SystemExit):
        main(["--setting", "bogus"])
    assert "invalid choice: 'bogus'" in capsys.readouterr().err
    bad = tmp_path / "ins.json"
    bad.write_text('{"no_such_task": "do it"}')
    with pytest.raises(SystemExit):
        main(["--setting", "within", "--instructions", str(bad)])
    assert "unknown task ids ['no_such_task']" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--setting", "within", "--rollouts", "5", "--seeds", "1-3"])
    assert "3 seeds given for 5 rollouts" in capsys.readouterr().err
    # The settings' episodes: skills cycle through their tasks; adaptation instructs the other skill.
    specs = build_specs(EvalConfig(setting="adaptation", checkpoint="x", rollouts=2))
    assert {s.label for s in specs} == {
        "pick_place→pushing",
        "pushing→pick_place",
        "pouring→pick_place",
        "pouring→pushing",
    }
    assert all(s.judge_skill and s.instruction and not s.template for s in specs)
    explicit = {"push_book": "pick up the {obj} and put it on the {goal}"}
    specs = build_specs(EvalConfig(setting="adaptation", checkpoint="x", rollouts=3, instructions=explicit))
    worded = [s for s in specs if s.template]
    assert [(s.task, s.label) for s in worded] == [("push_book", "pushing→pick_place")]  # only that task's scenes
    within = build_specs(EvalConfig(setting="embodiment", checkpoint="x", rollouts=3, skills=("pushing",)))
    assert [s.task for s in within] == ["push_puck", "push_book", "push_brick"] and {s.variant for s in within} == {
        "embodiment"
    }


def test_the_planner_falls_back_to_the_next_sample_when_the_best_cannot_be_followed(tiny_checkpoint):
    """Two flows of the block: the better-lifting one (exact) carries it 1 m sideways, out of
    reach; the other (1 px of noise) lifts it 10 cm. With fallback the reachable one runs."""
    from sadiff_core.actions import ActionConfig
    from sadiff_core.lifting.lift import LiftSettings
    from sadiff_core.perception.keypoints import grid_keypoints
    from sadiff_core.planner import Planner, PlannerConfig
    from scenes.registry import make_episode
    from scenes.render import RenderConfig

    ep = make_episode("pick_block_plate", 300000)
    with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
        obs = r.observe(ep.data)
    target = ep.layout.target
    ys, xs = np.nonzero(obs.mask(target))
    uv0 = grid_keypoints(obs.mask(target), (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1))
    X, valid = obs.points_cam(uv0)
    uv0, X = uv0[valid], X[valid]
    Tc = np.linalg.inv(obs.T_base_cam)

    def flow(shift_base_m):
        s = np.clip(np.linspace(-0.3, 1.3, 32), 0, 1)[:, None, None]
        Xt = X[None] + s * (Tc[:3, :3] @ np.asarray(shift_base_m))  # the same translation, camera frame
        return Xt[..., :2] / Xt[..., 2:] * np.diag(obs.K)[:2] + obs.K[:2, 2]

    far = flow([0.0, -1.0, 0.15])
    near = (
        flow([0.0, 0.1, 0.1])
        + np.random.default_rng(0).normal(0, 1.0, (32, len(X), 2)) * (np.arange(32) > 0)[:, None, None]
    )
    flows = np.stack([far, near])
    flows[:, 0] = uv0
    planner = Planner.from_checkpoint(tiny_checkpoint)
    kw = dict(robot=ep.robot, ik=ep.ik, q0=ep.q_cmd, grip0=ep.grip_cmd, flows_px=flows, skill="pick_place")
    lift = LiftSettings(use_prior=False)
    acts = ActionConfig(place_on_seen_floor=False)  # the far flow's end stays off the plate, out of reach
    only_best = planner.plan(
        obs, ep.instruction, ep.layout.objects, config=PlannerConfig(fallback=False, lift=lift, actions=acts), **kw
    )
    assert only_best.best == 0 and not only_best.feasible and only_best.problems
    assert only_best.sample_scores[0] < only_best.sample_scores[1]
    plan = planner.plan(obs, ep.instruction, ep.layout.objects, config=PlannerConfig(lift=lift, actions=acts), **kw)
    assert plan.best == 1 and plan.feasible, plan.problems


def test_a_proposal_is_re_solved_without_re_sampling(tiny_checkpoint):
    """λ, the prior's skill and its scale change the lifted path from the same flow samples."""
    from sadiff_core.lifting.lift import LiftSettings
    from sadiff_core.lifting.solver import LiftError
    from sadiff_core.planner import Planner, PlannerConfig, PlanningError
    from scenes.registry import make_episode
    from scenes.render import RenderConfig

    ep = make_episode("push_puck", 300001)
    with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
        obs = r.observe(ep.data)
    planner = Planner.from_checkpoint(tiny_checkpoint)
    cfg = PlannerConfig(n_samples=2, steps=2)
    prop = planner.propose(obs, ep.instruction, ep.layout.objects, config=cfg)
    assert prop.flows_px.shape[:2] == (2, 32) and set(prop.skill_probs) and prop.target.name == ep.layout.target
    paths = {}
    for name, st in {
        "free": LiftSettings(use_prior=False),
        "lam1": LiftSettings(lam=1.0),
        "lam10": LiftSettings(lam=10.0),
        "half": LiftSettings(lam=10.0, prior_scale=0.5),
        "other": LiftSettings(lam=10.0, prior_skill="hinge_opening"),
    }.items():
        lifted = planner.lift(prop, st)
        paths[name] = lifted.centroid_base_m[lifted.best]
        if name != "free":
            assert np.all(np.isfinite(lifted.prior_base_m))
    moved = lambda a, b: float(np.abs(paths[a] - paths[b]).max())  # noqa: E731
    assert moved("free", "lam10") > 1e-3 and moved("lam1", "lam10") > 1e-4
    assert moved("lam10", "half") > 1e-3 and moved("lam10", "other") > 1e-3
    with pytest.raises(LiftError, match="no template for skill 'juggling'"):
        planner.lift(prop, LiftSettings(prior_skill="juggling"))
    with pytest.raises(LiftError, match="prior_scale must lie in"):
        LiftSettings(prior_scale=-1.0)
    plan = planner.solve(prop, robot=ep.robot, ik=ep.ik, q0=ep.q_cmd, grip0=ep.grip_cmd, config=cfg, sample=1)
    assert plan.best == 1 and np.array_equal(plan.flows_px, prop.flows_px)
    with pytest.raises(PlanningError, match="sample 5 does not exist"):
        planner.solve(prop, robot=ep.robot, ik=ep.ik, q0=ep.q_cmd, grip0=ep.grip_cmd, sample=5)


def test_a_skill_that_cannot_move_its_object_is_named():
    from sadiff_core.perception.boxes import Box
    from sadiff_core.planner import skill_misfit
    from scenes.registry import make_episode

    drawer = make_episode("open_drawer", 0)
    part = next(o for o in drawer.layout.objects if o.joint)
    assert skill_misfit("slide_opening", Box(part.name, (0, 0, 1, 1)), drawer.layout.objects) == ""
    assert "part of a fixture" in skill_misfit("pick_place", Box(part.name, (0, 0, 1, 1)), drawer.layout.objects)
    fixture = next(o for o in drawer.layout.objects if o.role == "fixture")  # "open the cabinet" names only it
    assert skill_misfit("slide_opening", Box(fixture.name, (0, 0, 1, 1)), drawer.layout.objects) == ""
    block = make_episode("pick_block_plate", 0)
    assert "no moving part" in skill_misfit("hinge_opening", Box("obj", (0, 0, 1, 1)), block.layout.objects)
    assert skill_misfit("pushing", Box("obj", (0, 0, 1, 1)), block.layout.objects) == ""
