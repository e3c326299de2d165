"""Observations of one's own: the file format, masks from depth, and planning on a loaded frame."""

from __future__ import annotations

import json
import socket

import cv2
import numpy as np
import pytest

from robot.camera import ObservationError
from sadiff_core.perception.boxes import boxes_from_segmentation
from sadiff_core.perception.depth_mask import support_plane
from sadiff_core.perception.observation_files import (
    encode_observation,
    load_observation,
    observation_zip,
    save_observation,
    unzip_observation,
)
from scenes.registry import make_episode
from scenes.render import RenderConfig


@pytest.fixture(scope="module")
def frame():
    """A 320 × 240 render of a pick-and-place episode, its 128 × 128 render, and its objects' entries."""
    ep = make_episode("pick_block_plate", 3)
    with ep.renderer(RenderConfig(width_px=320, height_px=240)) as r:
        obs = r.observe(ep.data)
    with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
        small = r.observe(ep.data)
    boxes = boxes_from_segmentation(obs)
    entries = [
        {"name": o.name, "phrases": list(o.descriptors), "box_xyxy_px": list(boxes[o.name].xyxy_px)}
        for o in ep.layout.objects
        if o.name in boxes
    ]
    return ep, obs, small, entries


def test_a_saved_observation_loads_back_at_the_model_size_with_masks_from_depth(frame, tmp_path):
    ep, obs, small, entries = frame
    paths = save_observation(tmp_path, encode_observation(obs.rgb, obs.depth_m, obs.K, obs.T_base_cam, entries))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["camera.json", "depth.png", "rgb.png"]
    lo = load_observation(paths["rgb"], paths["depth"], paths["camera"])
    o = lo.observation
    # The central 240 × 240 square resampled to 128: the same camera as the 128 × 128 render.
    assert o.rgb.shape == (128, 128, 3) and np.allclose(o.K, small.K, atol=1e-9)
    assert np.allclose(o.T_base_cam, small.T_base_cam)
    both = (o.depth_m > 0) & (small.depth_m > 0)
    assert both.mean() > 0.9 and np.median(np.abs(o.depth_m - small.depth_m)[both]) < 0.002
    assert lo.display_rgb.shape == (256, 256, 3) and lo.source == {"size": [320, 240], "crop": [40, 0, 240]}
    for obj in lo.objects:  # the depth masks cover the rendered segmentation
        m, g = o.mask(obj.name), small.mask(obj.name)
        assert (m & g).sum() / (m | g).sum() > 0.6, obj.name
    assert [x.name for x in lo.objects] == [e["name"] for e in entries]
    assert lo.objects[0].descriptors[0] == entries[0]["phrases"][0]
    plane = support_plane(o)
    assert plane is not None and plane.normal[2] > 0.99 and abs(plane.offset_m) < 0.005  # the table, z = 0


def test_the_zip_round_trips_and_names_what_it_lacks(frame):
    _, obs, _, entries = frame
    files = encode_observation(obs.rgb, obs.depth_m, obs.K, obs.T_base_cam, entries)
    rgb, depth, camera = unzip_observation(observation_zip(files))
    assert (rgb, depth, camera) == (files["rgb.png"], files["depth.png"], files["camera.json"])
    with pytest.raises(ObservationError, match="no depth image"):
        unzip_observation(observation_zip({"rgb.png": rgb, "camera.json": camera}))
    with pytest.raises(ObservationError, match="not a zip"):
        unzip_observation(b"hello")


def _variant(files: dict, change) -> tuple[bytes, bytes, bytes]:
    meta = json.loads(files["camera.json"])
    rgb, depth = files["rgb.png"], files["depth.png"]
    out = change(meta)
    if isinstance(out, tuple):
        rgb, depth = out
    return rgb, depth, json.dumps(meta).encode()


def _png(img) -> bytes:
    return cv2.imencode(".png", img)[1].tobytes()


@pytest.mark.parametrize("change, message", [
    (lambda m: m.update(format="other"), "format"),
    (lambda m: m.update(version=7), "version 7 is not supported"),
    (lambda m: m.pop("K"), "lacks 'K'"),
    (lambda m: m.update(K=[[1, 0, 0], [0, -1, 0], [0, 0, 1]]), "fx, fy > 0"),
    (lambda m: m.update(T_base_cam=[[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), "rigid transform"),
    (lambda m: m.update(K=[[float("nan")] * 3] * 3), "finite"),
    (lambda m: m.update(robot="r2d2"), "unknown robot 'r2d2'; accepted: panda"),
    (lambda m: m.update(objects=[]), "needs 'objects'"),
    (lambda m: m["objects"].append(dict(m["objects"][0])), "appears twice"),
    (lambda m: m["objects"][0].update(box_xyxy_px=[10, 10, 5, 20]), "must satisfy 0 ≤ x0 < x1"),
    (lambda m: m["objects"][0].update(box_xyxy_px=[0, 0, 30, 30]), "lies outside the image's central square"),
    (lambda m: m["objects"][0].update(part_of="nothing", joint="slide"), "not among the objects"),
    (lambda m: m["objects"][0].update(joint="screw"), "joint must be one of slide, hinge"),
    (lambda m: m["objects"][0].update(flat="yes"), "flat must be true or false"),
    (lambda m: (b"not an image", None), "not an image"),
    (lambda m: (None, b"garbage"), "is neither"),
    (lambda m: (None, _png(np.full((240, 320), 80, np.uint8))), "must be 16-bit"),
    (lambda m: (None, _png(np.full((100, 100), 800, np.uint16))), "must be registered at one resolution"),
    (lambda m: (None, _png(np.zeros((240, 320), np.uint16))), "no valid pixel"),
])  # fmt: skip
def test_a_bad_observation_is_refused_with_what_is_wrong(frame, change, message):
    _, obs, _, entries = frame
    files = encode_observation(obs.rgb, obs.depth_m, obs.K, obs.T_base_cam, entries)

    def apply(meta):
        out = change(meta)
        if isinstance(out, tuple):
            rgb, depth = out
            return (rgb if rgb is not None else files["rgb.png"], depth if depth is not None else files["depth.png"])
        return None

    rgb, depth, camera = _variant(files, apply)
    with pytest.raises(ObservationError, match=message.replace("(", r"\(")):
        load_observation(rgb, depth, camera)


def test_a_flat_goal_is_masked_by_its_box_and_the_loaded_files_zip_back():
    """A push scene's goal marker lies flat on the table: without "flat" it is refused (nothing
    of it stands above the table), with it its pixels are its box's. The files it was read from
    zip back to the same observation."""
    ep = make_episode("push_puck", 2)
    with ep.renderer(RenderConfig(width_px=320, height_px=240)) as r:
        obs = r.observe(ep.data)
    boxes = boxes_from_segmentation(obs)
    entries = [
        {"name": o.name, "phrases": list(o.descriptors), "box_xyxy_px": list(boxes[o.name].xyxy_px)}
        for o in ep.layout.objects
        if o.name in boxes
    ]
    files = encode_observation(obs.rgb, obs.depth_m, obs.K, obs.T_base_cam, entries)
    with pytest.raises(ObservationError, match='"flat": true'):
        load_observation(files["rgb.png"], files["depth.png"], files["camera.json"])
    for e in entries:
        e["flat"] = e["name"] == "goal"
    files = encode_observation(obs.rgb, obs.depth_m, obs.K, obs.T_base_cam, entries)
    lo = load_observation(files["rgb.png"], files["depth.png"], files["camera.json"])
    goal = lo.observation.mask("goal")
    x0, y0, x1, y1 = (int(round(v)) for v in next(o.box_xyxy_px for o in lo.objects if o.name == "goal"))
    assert goal.sum() > 0.9 * (x1 - x0) * (y1 - y0)
    again = load_observation(*unzip_observation(lo.to_zip()))
    assert again.source == lo.source and np.array_equal(again.observation.seg, lo.observation.seg)


def test_depth_as_npy_in_metres_loads_too(frame, tmp_path):
    import io

    _, obs, _, entries = frame
    files = encode_observation(obs.rgb, obs.depth_m, obs.K, obs.T_base_cam, entries)
    buf = io.BytesIO()
    d = obs.depth_m.copy()
    d[:5] = np.nan  # unknown depth
    np.save(buf, d)
    lo = load_observation(files["rgb.png"], buf.getvalue(), files["camera.json"])
    assert np.all(lo.observation.depth_m[:2] == 0) and lo.observation.depth_m.max() > 0.5


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_studio_plans_on_an_opened_observation_but_does_not_run_it():
    """Save an episode as an observation zip, open it as one's own, plan on it: boxes, skill
    and flows appear, the plan downloads, and the MuJoCo run is refused with the reason."""
    from app.config import StudioConfig
    from app.studio import StudioApp

    notes, files = [], []
    cfg = StudioConfig(port=_free_port(), task="pick_block_plate", seed=3, display_px=96, warm_up=False)
    with StudioApp(cfg) as app:
        p = app.new_tab(
            app.server.gui,
            app.server.scene,
            lambda *a: notes.append(a),
            send_file=lambda name, content: files.append((name, content)),
        )
        s = p.session
        instruction = s.episode.instruction
        p.obs_save.value = True  # a click: the episode as a zip
        assert files and files[-1][0].endswith(".zip")
        zipped = files[-1][1]
        assert not p.open_observation_zip(b"junk") and "not a zip" in p.error_md.content
        assert s.episode is not None  # a refused file keeps the scene
        assert p.open_observation_zip(zipped), p.error_md.content
        assert s.episode is None and s.loaded is not None and "Your observation" in p.episode_md.content
        assert s.observation.seg is not None and s.describe()["observation"]["robot"] == "panda"

        p.steps.value, p.samples.value = 4, 2
        p.instruction.value = instruction
        p.form.submit()
        assert s.plan is not None and not p.error_md.visible, p.error_md.content
        assert s.plan.skill == "pick_place" and s.plan.scene["task"] == ""
        assert [d.box.name for d in s.detections][:2] == ["obj", "dest"]
        assert len(p.planning._flow_images) == 32 and p.planning.execute_button.disabled
        assert "your own observation" in p.planning.verdict_md.content
        with pytest.raises(Exception, match="no simulated scene"):
            s.execute()
        p.planning.lam.value = 4.0  # live tuning works on it as on an episode
        assert s.plan_config.lift.lam == 4.0 and s.plan is not None

        p.instruction.value = "put the purple banana in the box"
        p.form.submit()
        assert p.error_md.visible and "purple banana" in p.error_md.content
        p.seed.value = 4  # back to the simulated suite
        assert s.episode is not None and s.loaded is None and s.episode.seed == 4
        p.planning.close()
