"""The studio in process, without a browser: sessions, panels on a real viser server, mesh conversion."""

from __future__ import annotations

import socket

import mujoco
import numpy as np
import pytest

from app.config import StudioConfig
from app.gl_thread import GLThread
from app.image_view import colour_of, draw_boxes
from app.scene_view import body_meshes, geom_trimesh
from app.session import Session
from app.studio import StudioApp
from sadiff_core.perception.boxes import Box
from sadiff_core.perception.detect import DetectionError
from scenes.registry import make_episode
from scenes.task import TaskError

SMALL = dict(model_px=64, display_px=96)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def gl():
    thread = GLThread()
    yield thread
    thread.close()


def test_config_validation():
    assert StudioConfig().host == "127.0.0.1"  # loopback unless asked otherwise
    with pytest.raises(ValueError, match="port"):
        StudioConfig(port=70000)
    with pytest.raises(ValueError, match="display_px"):
        StudioConfig(display_px=4)
    with pytest.raises(ValueError, match="seed"):
        StudioConfig(seed=-1)


def test_session_load_and_detect(gl):
    s = Session(StudioConfig(**SMALL), gl)
    ep = s.load("pick_block_plate", 2, "train")
    assert s.observation.rgb.shape == (64, 64, 3) and s.display_rgb.shape == (96, 96, 3)
    assert s.instruction == ep.instruction

    dets = s.detect(ep.instruction)
    assert [d.box.name for d in dets] == ["obj", "dest"]
    assert s.error == ""
    for d in dets:
        body = ep.body_pose(ep.objects[d.box.name].body)[:3, 3]
        # The 3D box comes from observed depth points and must sit on the object.
        assert d.lo_m is not None and np.all(d.lo_m <= d.hi_m)
        assert np.linalg.norm(d.centre_m[:2] - body[:2]) < 0.05, (d.box.name, d.centre_m, body)
        assert len(d.points_base) > 3

    with pytest.raises(DetectionError) as e:
        s.detect("put the purple banana on the plate")
    assert "purple banana" in s.error and f"the {ep.objects['obj'].phrase}" in s.error
    assert s.detections == [] and str(e.value) == s.error
    assert s.describe()["error"] == s.error

    s.detect(f"move the {ep.objects['dest'].phrase}")  # keeps working after the error
    assert [d["name"] for d in s.describe()["detections"]] == ["dest"] and s.error == ""


def test_tabs_share_fresh_scenes_views_but_not_a_changed_state(gl):
    from app.render_cache import RenderCache, RenderCacheConfig

    cache = RenderCache(RenderCacheConfig(scenes=2))
    a, b = (Session(StudioConfig(**SMALL), gl, render_cache=cache) for _ in range(2))
    a.load("pick_block_plate", 2, "train")
    b.load("pick_block_plate", 2, "train")  # the second tab opens the same scene: no render
    assert (cache.misses, cache.hits) == (1, 1)
    assert b.observation is a.observation and not b.observation.rgb.flags.writeable
    alone = Session(StudioConfig(**SMALL), gl)  # no cache: its own render, the same pixels
    alone.load("pick_block_plate", 2, "train")
    assert np.array_equal(alone.observation.rgb, a.observation.rgb)
    assert np.array_equal(alone.display_rgb, b.display_rgb)
    ep = a.episode
    ep.data.qpos[ep.model.jnt_qposadr[0]] += 0.05  # a state a run changed is rendered, never looked up
    mujoco.mj_forward(ep.model, ep.data)
    moved, _ = a.source.observe(ep)
    assert (cache.misses, cache.hits) == (1, 1) and not np.array_equal(moved.rgb, a.observation.rgb)
    for seed in (3, 4):
        a.load("pick_block_plate", seed, "train")
    assert len(cache) == 2  # bounded: the least recently opened went


def test_panel_icons_lists_every_icon_the_app_uses():
    import re
    from pathlib import Path

    from app.studio import PANEL_ICONS

    used = set()
    for f in Path("app").glob("*.py"):
        used |= {m.lower().replace("_", "-") for m in re.findall(r"Icon\.([A-Z0-9_]+)", f.read_text())}
    assert used and used == set(PANEL_ICONS)


def test_session_rejects_bad_episode_choices(gl):
    s = Session(StudioConfig(**SMALL), gl)
    with pytest.raises(DetectionError, match="No scene is loaded"):
        s.detect("pick up the block")
    with pytest.raises(TaskError, match="known tasks"):
        s.load("juggling", 0, "train")
    with pytest.raises(TaskError, match="accepted"):
        s.load("pick_block_plate", 0, "sideways")
    with pytest.raises(TaskError, match="seed"):
        s.load("pick_block_plate", -3, "train")
    assert s.episode is None


def test_panels_on_a_real_viser_server():
    """The panels' callbacks driven through viser's own handles (assigning a value fires them)."""
    notes: list[tuple[str, str, str]] = []
    with StudioApp(StudioConfig(port=_free_port(), task="pick_block_plate", seed=1, warm_up=False, **SMALL)) as app:
        p = app.new_tab(app.server.gui, app.server.scene, lambda *a: notes.append(a))
        ep = p.session.episode
        assert p.instruction.value == ep.instruction
        assert "**2 detected**" in p.result_md.content
        assert p.view.mesh_count > 10 and not p.error_md.visible
        shown = p.image.image
        assert shown.shape == (96, 96, 3) and not np.array_equal(shown, p.session.display_rgb)  # boxes drawn

        p.instruction.value = "put the purple banana in the box"
        p.detect_button.value = True  # a click
        assert p.error_md.visible and "purple banana" in p.error_md.content
        assert notes and notes[-1][0] == "Detection failed" and notes[-1][2] == "red"
        assert p.result_md.content == ""
        assert np.array_equal(p.image.image, p.session.display_rgb)  # no stale boxes

        p.instruction.value = f"pick up the {ep.objects['obj'].phrase}"
        p.detect_button.value = True
        assert not p.error_md.visible and "**1 detected**" in p.result_md.content

        p.seed.value = 4  # the picker rebuilds the episode and prefills its instruction
        assert p.session.episode.seed == 4
        assert p.instruction.value == make_episode("pick_block_plate", 4).instruction
        p.variant.value = "embodiment"
        assert p.session.episode.robot.name == "ur10" and "robot `ur10`" in p.episode_md.content
        p.task.value = "stack_blocks"
        assert p.session.describe()["episode"]["task"] == "stack_blocks"
        assert not p.error_md.visible and "**2 detected**" in p.result_md.content


def test_body_meshes_cover_every_visible_geom():
    ep = make_episode("pick_can_basket", 0)
    m = ep.model
    meshes = body_meshes(m)
    bodies = {bm.body_id for bm in meshes}
    visible = {int(m.geom_bodyid[g]) for g in range(m.ngeom) if m.geom_rgba[g][3] > 0 and m.geom_group[g] < 3}
    assert bodies == visible
    robot_link = m.body("panda_link3").id
    assert any(bm.body_id == robot_link and len(bm.faces) > 50 for bm in meshes)  # a collision STL
    # A box geom's mesh spans twice its half sizes around the geom's position in its body.
    table = m.geom("table").id
    tm = geom_trimesh(m, table)
    np.testing.assert_allclose(tm.vertices.max(0) - tm.vertices.min(0), 2 * m.geom_size[table], atol=1e-9)
    np.testing.assert_allclose(tm.vertices.mean(0), m.geom_pos[table], atol=1e-9)
    # A cylinder: radius and half height as MuJoCo sizes them.
    can = m.geom("obj_g").id
    assert m.geom_type[can] == mujoco.mjtGeom.mjGEOM_CYLINDER
    ext = np.ptp(np.asarray(geom_trimesh(m, can).vertices), axis=0)
    np.testing.assert_allclose(ext[[0, 2]], [2 * m.geom_size[can][0], 2 * m.geom_size[can][1]], rtol=1e-6)
    for bm in meshes:
        assert bm.vertices.dtype == np.float32 and bm.faces.max() < len(bm.vertices)


def test_draw_boxes_marks_scaled_rectangles():
    rgb = np.zeros((100, 100, 3), np.uint8)
    out = draw_boxes(rgb, [Box("a", (10, 20, 30, 40))], ["a"], box_px=50)
    assert rgb.sum() == 0  # input untouched
    colour = np.array(colour_of(0))
    # The box (10..30, 20..40 at 50 px) lands at 20..60, 40..80 at 100 px: its left edge is coloured.
    assert np.abs(out[60, 20].astype(int) - colour).sum() < 60
    assert out[60, 40].sum() == 0  # inside stays untouched
    with pytest.raises(ValueError, match="one label per box"):
        draw_boxes(rgb, [Box("a", (0, 0, 1, 1))], [], 50)


def test_planning_panels_plan_tune_play_and_download():
    """Plan → skill chart, flow frames, lifting; λ re-solves from the same flows; MuJoCo
    playback with a verdict; the plan downloads as a record that loads back; a vague
    instruction is refused with a warning and the next good one still plans. The studio warmed
    up before it listened; the page names objects by their phrases, never by internal names; a
    refusal leaves no folder saying "Planning…"."""
    from sadiff_core.plan import Plan

    notes, files = [], []
    cfg = StudioConfig(port=_free_port(), task="pick_block_plate", seed=3, display_px=96)
    with StudioApp(cfg) as app:
        assert set(app.warm_up_s) == {"load", "plan"} and app.planner._planner is not None
        p = app.new_tab(
            app.server.gui,
            app.server.scene,
            lambda *a: notes.append(a),
            send_file=lambda name, content: files.append((name, content)),
        )
        pp = p.planning
        p.steps.value = 4
        p.samples.value = 2
        p.plan_button.value = True  # a click
        s = p.session
        assert s.plan is not None and not p.error_md.visible, p.error_md.content
        obj = s.episode.objects["obj"]
        assert f"for the *{obj.phrase}*" in p.status_md.content and "obj" not in p.status_md.content.split()
        assert "**pick_place**" in pp.skill_md.content and "%" in pp.skill_md.content
        assert s.proposal.fit.fits and "the closest known instructions" in pp.skill_md.content  # the fit check
        assert len(pp._flow_images) == 32 and len(pp._step_images) == 3  # 4 steps: 3 intermediate + the final flow
        assert sum(h.visible for h in pp._flow_images + pp._step_images) == 1
        assert p.plan_view.n_frames == 32 and not pp.lam.disabled and pp.samples_image.visible
        flows = s.proposal.flows_px.copy()

        assert pp.sample_grid_image.visible and pp.sample_grid_image.image.shape == (96, 192, 3)  # a tile a sample
        assert pp._flow_images[30].image.shape == (1, 1, 3)  # a frame is sent when first shown
        pp.frame_slider.value = 20  # scrubbing shows that frame's image and 3D points
        assert pp._shown_image is pp._flow_images[20] and p.plan_view._frame == 20
        assert pp._flow_images[20].image.shape == (96, 96, 3) and pp._flow_images[20].label == "flow · frame 21 of 32"
        pp.step_slider.value = 1  # the first denoising step
        assert pp._shown_image is pp._step_images[0]

        before = s.lifted.centroid_base_m[s.plan.best].copy()
        grid = pp.sample_grid_image.image.copy()
        pp.lam.value = 8.0  # fires the re-solve
        assert s.plan_config.lift.lam == 8.0 and np.array_equal(s.proposal.flows_px, flows)  # not re-sampled
        assert np.abs(s.lifted.centroid_base_m[s.plan.best] - before).max() > 1e-4
        assert pp.last_resolve_ms["lifting"] > 0 and "reprojection RMS" in pp.tuning_md.content
        assert not np.array_equal(grid, pp.sample_grid_image.image)  # the scores re-captioned
        pp.use_prior.value = False
        assert not np.all(np.isfinite(s.lifted.prior_base_m)) and "prior off" in pp.tuning_md.content
        pp.use_prior.value = True
        pp.lam.value = 1.0

        assert s.plan.feasible, s.plan.problems
        pp.execute_button.value = True
        assert s.playback is not None and len(s.playback.body_poses) > 20
        assert ("Success" in pp.verdict_md.content) or ("Failure" in pp.verdict_md.content)
        assert not pp.timeline.disabled and pp.timeline.max > 1.0
        assert len(pp._camera_images) == len(s.playback.camera_rgb) > 5 and pp._shown_camera is not None
        pp.playback_player.pause()
        pp.timeline.value = pp.timeline.max / 2  # scrub the playback
        hand = s.episode.model.body("panda_hand").id
        assert np.allclose(p.view._frames[hand].position, s.playback.body_poses[pp.playback_player.frame, hand, :3])

        pp.download.value = True
        assert len(files) == 1 and files[0][0].endswith(".json")
        back = Plan.from_json(files[0][1].decode())
        assert back.id == s.plan.id and back.skill == "pick_place" and back.lam == 1.0

        p.seed.value = 5  # elsewhere; opening the file brings its scene, boxes and flows back
        assert pp.open_plan_file(*files[0])
        assert s.episode.seed == 3 and p.seed.value == 3 and s.plan.id == back.id
        assert (
            np.array_equal(s.proposal.flows_px, back.flows_px)
            and not pp.lam.disabled
            and "Opened" in pp.plan_md.content
        )
        pp.lam.value = 4.0  # a re-solve of the opened plan's flows
        assert s.plan.id != back.id and s.plan_config.lift.lam == 4.0
        pp.lam.value = 1.0
        assert (
            not pp.open_plan_file("broken.json", b'{"instruction": 3}')
            and "Could not open broken.json" in pp.plan_md.content
        )
        assert s.plan is not None  # the open plan survives a bad file

        p.instruction.value = "do something with the black block"  # asks for nothing a skill does
        p.form.submit()
        assert p.error_md.visible and "asks for nothing the skills do" in p.error_md.content
        assert '"do something with it" is closer to what no skill does' in p.error_md.content and s.plan is None
        assert pp.execute_button.disabled
        # Past that check (off here) it is still refused: whatever it reads as, it names nowhere to move to.
        from sadiff_core.planner import PlannerConfig, PlanningError

        with pytest.raises(PlanningError, match="names none the scene has"):
            s.plan_instruction("do something with the black block", PlannerConfig(check_fit=False))
        assert s.plan is None

        p.instruction.value = "put the purple banana in the box"
        p.form.submit()
        assert p.error_md.visible and "purple banana" in p.error_md.content
        assert "Planning" not in pp.skill_md.content + p.status_md.content and "No plan" in pp.skill_md.content

        p.instruction.value = "open the black block"  # reads as an opening skill: no moving part to open
        p.form.submit()
        assert p.error_md.visible and "has no moving part" in p.error_md.content and s.plan is None

        p.instruction.value = s.episode.instruction
        p.form.submit()
        assert not p.error_md.visible and s.plan is not None and s.plan.skill == "pick_place"
        pp.close()


def test_flow_drawings_mark_the_tracks():
    from app.image_view import draw_samples, draw_tracks

    rgb = np.zeros((64, 64, 3), np.uint8)
    flow = np.zeros((4, 2, 2))
    flow[:, 0] = [[4, 4], [8, 4], [12, 4], [16, 4]]  # a track moving right (in a 32 px image: ×2 here)
    flow[:, 1] = [20, 20]
    out = draw_tracks(rgb, flow, 3, 32)
    assert rgb.sum() == 0 and out[8, 20].sum() > 0 and out[8, 40].sum() == 0  # drawn up to frame 3 only
    assert draw_tracks(rgb, flow, 0, 32)[8, 24].sum() == 0  # frame 0: no track yet
    with pytest.raises(ValueError, match="frame must lie in 0…3"):
        draw_tracks(rgb, flow, 4, 32)
    two = draw_samples(rgb, np.stack([flow, flow + [0, 10]]), 32, chosen=1)
    assert two[8, 20].sum() > 0 and two[28, 20].sum() > 0
    with pytest.raises(ValueError, match=r"\(S, T, N, 2\)"):
        draw_samples(rgb, flow, 32, 0)


def test_a_suite_scene_perceived_as_a_real_robot_would(gl):
    """``perception="observed"``: the detector's noisy boxes and masks from depth, not the
    simulator's segmentation, and a plan made on them."""
    with pytest.raises(ValueError, match="perception must be one of privileged, observed"):
        StudioConfig(perception="oracle")
    truth = Session(StudioConfig(display_px=96), gl)
    seen = Session(StudioConfig(display_px=96, perception="observed"), gl)
    ep = truth.load("push_puck", 2, "train")
    seen.load("push_puck", 2, "train")
    a, b = truth.observation, seen.observation
    assert np.array_equal(a.depth_m, b.depth_m) and set(b.object_names) <= set(a.object_names)
    assert any(not np.array_equal(a.mask(n), b.mask(n)) for n in b.object_names)  # masks from depth, not the render
    plan = seen.plan_instruction(ep.instruction)
    assert plan.skill == "pushing" and plan.target == "obj"


def test_every_symbol_the_page_shows_has_a_glyph_in_the_installed_font():
    """Every non-ASCII character in the studio's strings (docstrings aside) is in DejaVu Sans,
    the font the set-up installs (fonts-dejavu-core): none renders as an empty box."""
    import ast
    import pathlib

    from fontTools.ttLib import TTFont

    font = pathlib.Path("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf")
    if not font.is_file():
        pytest.skip("fonts-dejavu-core is not installed (./run installs it)")
    cmap = TTFont(font).getBestCmap()
    missing = {}
    for src in sorted(pathlib.Path(__file__).resolve().parents[1].joinpath("app").glob("*.py")):
        tree = ast.parse(src.read_text())
        docstrings = {
            id(n.body[0].value)
            for n in ast.walk(tree)
            if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
            and n.body
            and isinstance(n.body[0], ast.Expr)
            and isinstance(n.body[0].value, ast.Constant)
        }
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
                for ch in node.value:
                    if ord(ch) > 127 and ord(ch) not in cmap:
                        missing.setdefault(ch, src.name)
    assert not missing, f"characters without a glyph in DejaVu Sans: {missing}"


def test_a_link_reopens_the_scene_and_the_same_plan():
    """A tab's link carries its scene, instruction, sampling and tuning: a tab opened from it
    rebuilds that scene, fills the instruction and, on Plan, makes the same plan. A link the
    studio cannot open says why and leaves the default scene."""
    import urllib.parse

    from app.share_link import LinkError, TabState, parse_link_query

    cfg = StudioConfig(port=_free_port(), task="pick_block_plate", seed=1, display_px=96, warm_up=False)
    with StudioApp(cfg) as app:
        a = app.new_tab(app.server.gui, app.server.scene, link_host="127.0.0.1:9")
        a.seed.value = 4
        a.steps.value, a.samples.value, a.sample_seed.value = 4, 2, 7
        instruction = (
            f"put the {a.session.episode.objects['obj'].phrase} on the {a.session.episode.objects['dest'].phrase}"
        )
        a.instruction.value = instruction
        assert a.plan(instruction)
        a.planning.lam.value = 3.5  # re-tuned: the link follows
        link = a.link_md.content.split("(", 1)[1].split(")", 1)[0]
        ws = urllib.parse.parse_qs(urllib.parse.urlsplit(link).query)["websocket"][0]
        assert ws.startswith("ws://127.0.0.1:9/open?")
        state = parse_link_query(urllib.parse.urlsplit(ws).query)
        assert (state.task, state.seed, state.instruction, state.lam, state.sample_seed) == (
            "pick_block_plate",
            4,
            instruction,
            3.5,
            7,
        )
        plan_a = a.session.plan

        # The tab's history: the plan and its re-tuning; dragging λ further folds into that entry.
        a.planning.lam.value = 3.0
        a.planning.lam.value = 3.5
        h = a.history
        assert h.numbers() == [1, 2] and h.get(2).retuned_from == 1 and h.get(2).plan.id == a.session.plan.id
        assert (
            "| **2** (re-tuned #1) |" in a.history_panel.table_md.content
            and "λ 3.5" in a.history_panel.table_md.content
        )
        a.history_panel.compare(1, 2)
        assert (
            "| tuning | λ 1 · prior on" in a.history_panel.compare_md.content and a.plan_view._compare_root is not None
        )
        a.history_panel.open(1)  # back to the plan as first made
        assert a.session.plan.id == h.get(1).plan.id and a.session.plan.lam == 1.0 and a.planning.lam.value == 1.0

        b = app.new_tab(app.server.gui, app.server.scene, link_query=state.query())
        assert b.seed.value == 4 and b.instruction.value == instruction and b.session.plan is None
        assert b.plan(b.instruction.value)
        plan_b = b.session.plan
        assert np.array_equal(plan_a.flows_px, plan_b.flows_px) and plan_b.lam == 3.5 and plan_b.best == plan_a.best
        assert np.allclose(plan_a.centroid_base_m, plan_b.centroid_base_m) and np.allclose(plan_a.q_rad, plan_b.q_rad)

        c = app.new_tab(app.server.gui, app.server.scene, link_query="task=pick_block_plate&seed=many")
        assert c.error_md.visible and "seed must be a whole number" in c.error_md.content and c.seed.value == 1
        d = app.new_tab(app.server.gui, app.server.scene, link_query=TabState("no_such_task", 0, "train").query())
        assert d.error_md.visible and "unknown task" in d.error_md.content and d.task.value == "pick_block_plate"
        with pytest.raises(LinkError, match="unknown field"):
            parse_link_query("task=push_puck&colour=red")
        for t in (a, b, c, d):
            t.planning.close()
