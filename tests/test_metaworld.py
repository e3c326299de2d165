"""Meta-World on AVDC's protocol (scenes/metaworld/): the protocol's constants and scoring, and
the environment adapter, a real Meta-World process in .venv-mw (`./run tests` creates it)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sadiff_core.perception.boxes import boxes_from_segmentation
from sadiff_core.perception.detect import detection_points_base
from scenes.metaworld.client import MetaWorldEnv, MetaWorldError
from scenes.metaworld.protocol import CAMERAS, TASKS, env_name, policy_name, wilson_interval


def test_the_protocol_names_every_task_and_its_expert():
    assert len(TASKS) == 11 and CAMERAS == ("corner", "corner2", "corner3")
    assert env_name("button-press-topdown") == "button-press-topdown-v3-goal-observable"
    assert policy_name("door-open") == "SawyerDoorOpenV3Policy"
    with pytest.raises(ValueError, match="unknown Meta-World task 'door-opne'.*door-open"):
        env_name("door-opne")


def test_wilson_intervals_are_the_textbook_ones():
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-3) and hi == pytest.approx(0.7634, abs=1e-3)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    lo, hi = wilson_interval(75, 75)
    assert hi == 1.0 and 0.95 < lo < 0.96


@pytest.fixture(scope="module")
def env():
    with MetaWorldEnv() as e:
        yield e


def test_each_protocol_camera_sees_the_same_world(env):
    """The frames are a rigid, calibrated camera's: the table's depth points lie on z = 0 and
    the hand's where the hand is, from each of the three cameras."""
    poses = []
    for cam in CAMERAS:
        f = env.reset("door-open", 0, cam)
        o = f.observation
        assert o.rgb.shape == (240, 320, 3) and o.depth_m.shape == (240, 320)
        assert {"hand", "door_link", "tablelink"} <= set(o.object_names)
        boxes = boxes_from_segmentation(o, ["tablelink", "hand"])
        table = detection_points_base(o, boxes["tablelink"])
        assert abs(float(np.median(table[:, 2]))) < 0.002
        hand = detection_points_base(o, boxes["hand"])
        assert np.linalg.norm(np.median(hand, 0) - f.hand_world_m) < 0.1  # the hand body sits over the TCP
        assert np.allclose(o.T_base_cam[:3, :3].T @ o.T_base_cam[:3, :3], np.eye(3), atol=1e-6)
        assert np.linalg.det(o.T_base_cam[:3, :3]) > 0  # a half turn, not a mirror flip
        # The image is upright: the table (below the camera) fills the lower half more than the upper.
        rows = np.nonzero(o.seg == o.object_names.index("tablelink"))[0]
        assert np.mean(rows > 120) > 0.5
        poses.append(o.T_base_cam)
    assert not np.allclose(poses[0], poses[1]) and not np.allclose(poses[1], poses[2])


def test_an_action_moves_the_hand_that_way_and_a_bad_one_is_refused(env):
    f0 = env.reset("button-press", 3, "corner")
    for _ in range(10):
        out = env.step([1.0, 0.0, 0.0, -1.0])
    moved = env.frame().hand_world_m - f0.hand_world_m
    assert out["steps"] == 10 and moved[0] > 0.03 and abs(moved[1]) < 0.01
    with pytest.raises(MetaWorldError, match="4 finite numbers"):
        env.step([1.0, 0.0, 0.0])
    with pytest.raises(MetaWorldError, match="unknown camera 'top'.*corner2"):
        env.reset("door-open", 0, "top")
    with pytest.raises(MetaWorldError, match="unknown Meta-World task"):
        env.reset("door-opne", 0, "corner")


def test_the_scripted_expert_opens_the_door_with_frames_and_tracks(env):
    env.reset("door-open", 1000, "corner")
    r = env.expert(max_steps=500, frame_every=25)
    assert r["success"] and r["steps"] < 500
    assert len(r["frames"]) >= 2 and r["frames"][-1].steps == r["steps"]
    door = r["tracks"]["door_link"]
    assert door.shape == (r["steps"] + 1, 4, 4)
    turned = np.arccos(np.clip((np.trace(door[0, :3, :3].T @ door[-1, :3, :3]) - 1) / 2, -1, 1))
    assert turned > 0.3  # the door swung open about its hinge, radians


def test_every_task_names_a_target_and_reference_the_first_frame_shows(env):
    from scenes.metaworld.tasks import MW_SKILLS, task_spec

    for i, task in enumerate(TASKS):
        spec = task_spec(task)
        assert spec.skill in MW_SKILLS and spec.instruction
        o = env.reset(task, 0, CAMERAS[i % 3]).observation  # each camera for some of the tasks
        for body in filter(None, (spec.target, spec.reference)):
            assert body in o.object_names, (task, body, o.object_names)
            assert int((o.seg == o.object_names.index(body)).sum()) >= 20, (task, body)
    with pytest.raises(ValueError, match="unknown Meta-World task"):
        task_spec("door-slam")


def test_the_experts_command_scores_episodes_with_wilson_intervals(tmp_path, capsys):
    import json

    from sadiff_core.eval.metaworld import main

    out = tmp_path / "experts.json"
    assert main(["experts", "--tasks", "handle-press", "--seeds", "0-1", "--workers", "1", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    cell = result["tasks"]["handle-press"]
    assert cell["n"] == 2 and cell["successes"] == 2 and cell["wilson95"][0] == pytest.approx(0.342, abs=1e-3)
    assert [e["seed"] for e in result["episodes"]] == [0, 1]
    assert "| handle-press | 2/2 (100.0 %)" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["experts", "--tasks", "door-opne"])


def test_a_demo_is_the_experts_episode_with_its_targets_flow(env):
    from sadiff_core.data.demo import DemoConfig
    from sadiff_core.data.metaworld_demo import record_metaworld_demo

    d = record_metaworld_demo(env, "handle-press", 1000, "corner", DemoConfig(n_frames=8))
    assert d.robot == "sawyer" and d.skill == "pressing" and d.variant == "corner" and d.target == "handle_link"
    assert d.flow_px.shape == (8, d.n_points, 2) and np.allclose(d.flow_px[0], d.keypoints_px, atol=0.5)
    assert d.visible[0].all()
    drop_m = d.T_base_obj[0, 2, 3] - d.T_base_obj[-1, 2, 3]
    assert 0.05 < drop_m < 0.12  # the handle was pressed down
    moved = np.linalg.norm(d.flow_px[-1] - d.flow_px[0], axis=1)
    assert np.median(moved[d.visible[-1]]) > 2.0  # and the camera saw it move
    assert d.ticks[0] == 0 and d.ticks[-1] == d.n_ticks - 1


def test_generate_writes_a_resumable_store_the_training_data_reader_loads(tmp_path):
    from sadiff_core.data.store import DemoDataset
    from sadiff_core.eval.metaworld import main

    out = tmp_path / "mw"
    argv = ["generate", "--out", str(out), "--tasks", "handle-press", "--cameras", "corner2"]
    argv += ["--demos-per-cell", "2", "--frames", "8", "--workers", "1", "--no-progress"]
    assert main(argv) == 0
    data = DemoDataset(out)
    assert len(data) == 2
    demo = data[0]
    assert demo["flow_px"].shape[:1] == (8,) and demo["seed"] >= 1000  # a training seed, never an evaluation one
    assert main(argv) == 0  # resumed: nothing left to make


def test_hand_subgoals_become_actions_that_reach_them_and_stop_when_blocked(env):
    from sadiff_core.actions.hand_subgoals import Subgoal
    from scenes.metaworld.control import follow_subgoals

    f = env.reset("button-press", 0, "corner", 64, 64)
    goal = f.hand_world_m + [0.05, 0.05, -0.05]
    out = follow_subgoals(env, [Subgoal(goal, -1.0, 0.01, "there")], f.hand_world_m)
    assert out["reached"] == [True] and np.linalg.norm(out["hand_world_m"][-1] - goal) <= 0.01
    assert 5 <= out["steps"] <= 60 and len(out["grip"]) == out["steps"]
    # under the table: the hand stops against it and the subgoal is left unreached, well before its budget
    low = Subgoal(out["hand_world_m"][-1] * [1, 1, 0] - [0, 0, 0.2], 1.0, 0.01, "into the table")
    more = follow_subgoals(env, [low], out["hand_world_m"][-1])
    assert more["reached"] == [False] and more["steps"] - out["steps"] < 60


def test_the_flow_model_trains_on_metaworld_demonstrations_with_their_skills(tmp_path):
    """…and plans and executes a protocol episode end to end, through ``sadiff-metaworld eval``."""
    import json

    from sadiff_core.data.demo import DemoConfig
    from sadiff_core.data.metaworld_generate import MetaWorldGenerateConfig, generate_metaworld
    from sadiff_core.model.train import TrainConfig, train
    from scenes.metaworld.tasks import MW_SKILLS

    data = tmp_path / "mw"
    cfg = MetaWorldGenerateConfig(tasks=("button-press",), cameras=("corner",), demos_per_cell=2, workers=1)
    generate_metaworld(data, dataclasses.replace(cfg, demo=DemoConfig(n_frames=8)), progress=False)
    out = tmp_path / "ckpt"
    train(
        TrainConfig.from_dict(
            dict(data=str(data), out=str(out), preset="tiny", ae_steps=3, decoder_steps=2, steps=3, batch_size=2)
        ),
        progress=False,
    )
    model = json.loads((out / "config.json").read_text())["model"]
    assert tuple(model["skills"]) == MW_SKILLS  # the store's skills, not the suite's
    assert (out / "model.safetensors").stat().st_size > 0

    from sadiff_core.eval.metaworld import main
    from sadiff_core.lifting.templates import build_templates

    build_templates(data, progress=False).save(out / "templates.json")
    result = tmp_path / "eval.json"
    argv = ["eval", "--checkpoint", str(out), "--tasks", "button-press", "--cameras", "corner2", "--seeds", "0"]
    assert main(argv + ["--replans", "1", "--no-experts", "--no-progress", "--json", str(result)]) == 0
    r = json.loads(result.read_text())
    (episode,) = r["episodes"]
    assert episode["error"] == "" and 1 <= len(episode["attempts"]) <= 2 and 0 < episode["steps"] <= 500
    assert episode["attempts"][0]["skill"] in MW_SKILLS and episode["attempts"][0]["plan_s"] > 0
    assert r["overall"] == float(episode["success"]) and r["tasks"]["button-press"]["n"] == 1
    with pytest.raises(SystemExit):  # no model there: refused before any episode runs
        main(["eval", "--checkpoint", str(tmp_path), "--no-progress"])


def test_the_studio_opens_plans_and_runs_a_metaworld_episode_as_the_benchmark_does(monkeypatch):
    """A tab's Meta-World folder on a real viser server: the episode's camera and point cloud,
    the shipped model's boxes, skill, flow and lifted path, and the Sawyer's run played back,
    the same episode ``sadiff-metaworld eval`` counts; then the suite's scene comes back."""
    import socket

    from app.config import StudioConfig
    from app.studio import StudioApp
    from sadiff_core.eval.metaworld_rollout import MetaWorldRolloutConfig, run_episode
    from sadiff_core.planner import Planner
    from scenes.metaworld.tasks import task_spec

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    notes = []
    cfg = StudioConfig(port=port, task="pick_block_plate", seed=1, model_px=64, display_px=96, warm_up=False)
    with StudioApp(cfg) as app:
        p = app.new_tab(app.server.gui, app.server.scene, lambda *a: notes.append(a))
        mw = p.metaworld
        assert mw.plan_button.disabled and mw.run_button.disabled  # nothing to plan before an episode
        mw.task.value, mw.camera.value, mw.seed.value = "button-press", "corner", 0
        assert mw.open()
        scene = mw.session.scene
        assert scene.display_rgb.shape == (96, 96, 3) and scene.frame.observation.rgb.shape == (128, 128, 3)
        assert mw.showing and "Meta-World" in p.episode_md.content and "press the button" in mw.episode_md.content

        assert mw.plan()
        plan = mw.session.plan
        assert plan.proposal.skill == "pressing" and "**pressing**" in mw.skill_md.content
        assert (plan.boxes[0].name, plan.boxes[0].role) == (task_spec("button-press").target, "target")
        T = plan.proposal.flows_px.shape[1]
        assert len(mw._images) == T and p.plan_view.n_frames == T  # the flow's frames, and its lifting in 3D

        mw.replans.value = 0
        assert mw.execute()
        run = mw.session.run
        assert run.success and "Success" in mw.verdict_md.content
        assert run.frames_rgb.shape[1:] == (96, 96, 3) and len(run.frames_rgb) == len(run.frame_steps) > 3
        assert run.frame_steps[0] == 0 and run.frame_steps[-1] == run.steps and run.plan_steps == [0]
        assert len(run.hand_world_m) == run.steps + 1
        assert len(mw._images) == len(run.frames_rgb)
        # What was shown is what was run: the first plan's subgoals, and the benchmark's own record.
        assert [g.label for g in run.plans[0].subgoals] == [g.label for g in plan.subgoals]
        assert np.allclose([g.position_m for g in run.plans[0].subgoals], [g.position_m for g in plan.subgoals])
        with MetaWorldEnv() as env:
            rec = run_episode(
                env, Planner.from_checkpoint(cfg.metaworld_checkpoint), "button-press", 0, "corner",
                MetaWorldRolloutConfig(replans=0),
            )  # fmt: skip
        assert (rec["success"], rec["steps"]) == (run.success, run.steps)

        # A bad choice is refused with what is accepted, and the episode stays.
        mw.camera.value = "topview"
        assert not mw.open()
        assert "corner2" in mw.error_md.content and mw.session.scene is scene
        # The suite's scene takes the 3D view back before its detections are drawn.
        assert p.detect(p.session.instruction)
        assert not mw.showing and p.view.mesh_count > 0

        # Without Meta-World's environment the folder says how to create it.
        mw.session.close()
        monkeypatch.setenv("SADIFF_METAWORLD_PYTHON", "/nonexistent/python")
        mw.camera.value = "corner"
        assert not mw.open()
        assert ".venv-mw" in mw.error_md.content


def test_avdcs_per_task_rows_average_to_its_published_overall_figures():
    from scenes.metaworld.protocol import AVDC_OVERALL, AVDC_TASKS

    for name, row in AVDC_TASKS.items():
        assert list(row) == list(TASKS)
        assert round(float(np.mean(list(row.values()))), 1) == AVDC_OVERALL[name], name
