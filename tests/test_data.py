"""Demonstrations, the zarr dataset (opened with plain zarr), resuming, and the sadiff-data CLI."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import zarr

from sadiff_core.data.cli import build_parser, main, parse_seeds
from sadiff_core.data.demo import DemoConfig, frame_ticks
from sadiff_core.data.generate import GenerateConfig, generate, slot_seeds
from sadiff_core.data.lk_eval import LKEvalConfig, dense_ticks, run_lk_eval
from sadiff_core.data.store import DemoDataset, StoreError
from sadiff_core.perception.keypoints import KeypointConfig

TASKS = ("pick_block_plate", "pick_can_basket")
SMALL = DemoConfig(width_px=64, height_px=64, n_frames=8, keypoints=KeypointConfig(nx=8, ny=8, n_points=32))
DOC = Path(__file__).resolve().parents[1] / "docs" / "dataset.md"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "demos"
    report = generate(out, GenerateConfig(demos_per_task=1, tasks=TASKS, workers=1, demo=SMALL), progress=False)
    return out, report


def test_generate_writes_a_store_plain_zarr_opens(dataset):
    out, report = dataset
    assert report.n_demos == 2 and report.n_done == 2 and report.n_new == 2 and not report.failed_slots
    assert report.size_bytes > 0 and report.wall_time_s > 0
    root = zarr.open_group(str(out), mode="r")
    info = root.attrs["info"]
    assert info["format"] == "sadiff-demos" and info["schema_version"] == 1
    assert info["tasks"] == list(TASKS) and info["demos_per_task"] == 1
    assert info["shape"]["n_frames"] == 8 and info["shape"]["n_points"] == 32
    expect = {
        "data/flow_px": ((2, 8, 32, 2), np.float32),
        "data/visible": ((2, 8, 32), np.bool_),
        "data/keypoints_px": ((2, 32, 2), np.float32),
        "data/rgb0": ((2, 64, 64, 3), np.uint8),
        "data/depth0_m": ((2, 64, 64), np.float32),
        "data/seg0": ((2, 64, 64), np.int16),
        "data/K": ((2, 3, 3), np.float64),
        "data/T_base_cam": ((2, 4, 4), np.float64),
        "data/T_base_obj": ((2, 8, 4, 4), np.float64),
        "data/T_base_tcp": ((2, 8, 4, 4), np.float64),
        "data/q_rad": ((2, 8, 7), np.float32),
        "data/gripper_m": ((2, 8), np.float32),
        "data/boxes_xyxy_px": ((2, 4, 4), np.float32),
        "meta/done": ((2,), np.bool_),
        "meta/seed": ((2,), np.int64),
    }
    for key, (shape, dtype) in expect.items():
        arr = root[key]
        assert arr.shape == shape and arr.dtype == dtype, key
        assert arr.chunks[0] == 1, key  # one demo per chunk
    assert root["meta/done"][:].all()
    assert root["meta/seed"][:].tolist() == [0, 0]  # slot 0 of each task starts at seed 0
    assert [str(t) for t in root["meta/task"][:]] == list(TASKS)
    assert {str(s) for s in root["meta/skill"][:]} == {"pick_place"}
    names = [str(n) for n in root["meta/box_names"][0]]
    assert names[:2] == ["obj", "dest"] and names[2:] == ["", ""]
    boxes = root["data/boxes_xyxy_px"][0]
    assert np.isfinite(boxes[:2]).all() and np.isnan(boxes[2:]).all()
    flow, kp = root["data/flow_px"][:], root["data/keypoints_px"][:]
    np.testing.assert_array_equal(flow[:, 0], kp)
    # Keypoints lie on the target (seg0 slot of meta/target) and inside its box.
    for i in range(2):
        seg = root["data/seg0"][i]
        k = names.index(str(root["meta/target"][i]))
        u, v = np.floor(kp[i, :, 0]).astype(int), np.floor(kp[i, :, 1]).astype(int)
        assert (seg[v, u] == k).all()
    # Frames span the whole episode; depth is metric (the camera is about a metre away).
    ticks = root["data/tick"][:]
    assert (ticks[:, 0] == 0).all() and (ticks[:, -1] == root["meta/n_ticks"][:] - 1).all()
    d = root["data/depth0_m"][0]
    assert 0.5 < float(np.median(d)) < 3.0
    assert str(root["meta/instruction"][0]).strip()


def test_second_run_resumes_without_redoing_work(dataset):
    out, _ = dataset
    root = zarr.open_group(str(out), mode="r+")
    times_before = root["meta/gen_time_s"][:].copy()
    again = generate(out, GenerateConfig(demos_per_task=1, tasks=TASKS, workers=1, demo=SMALL), progress=False)
    assert again.n_new == 0 and again.n_done == 2
    np.testing.assert_array_equal(root["meta/gen_time_s"][:], times_before)
    # A demo whose done flag is unset (an interrupted write) is redone, and only that one.
    root["meta/done"][1] = False
    third = generate(out, GenerateConfig(demos_per_task=1, tasks=TASKS, workers=1, demo=SMALL), progress=False)
    assert third.n_new == 1 and third.n_done == 2
    assert zarr.open_group(str(out), mode="r")["meta/done"][:].all()


def test_other_settings_on_an_existing_store_are_refused(dataset):
    out, _ = dataset
    with pytest.raises(StoreError, match="other settings"):
        generate(out, GenerateConfig(demos_per_task=2, tasks=TASKS, workers=1, demo=SMALL), progress=False)


def test_dataset_reader_and_the_documented_snippet(dataset):
    out, _ = dataset
    ds = DemoDataset(out)
    assert len(ds) == 2
    d = ds[1]
    assert d["task"] == TASKS[1] and d["flow_px"].shape == (8, 32, 2) and d["skipped_seeds"] == []
    assert ds.array("flow_px").shape == (2, 8, 32, 2)
    assert DemoDataset(out, tasks=[TASKS[0]]).array("task").tolist() == [TASKS[0]]
    # The snippet in docs/dataset.md runs as written against a real store.
    code = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    env: dict = {}
    exec(code.replace('"data/demos"', repr(str(out))), env)
    assert env["flow"].shape == (8, 32, 2) and set(env["boxes"]) >= {"obj", "dest"}


def test_seed_plan_is_disjoint_across_slots():
    seen = set()
    for slot in range(5):
        s = slot_seeds(slot, 5, seed_offset=3, max_attempts=4)
        assert s[0] == 3 + slot and not (seen & set(s))
        seen |= set(s)


def test_frame_and_dense_ticks():
    t = frame_ticks(100, 5)
    assert t.tolist() == [0, 25, 50, 74, 99]
    d = dense_ticks(t, 4)
    assert len(d) == 17 and d[::4].tolist() == t.tolist() and np.all(np.diff(d) >= 0)


def test_parse_seeds_and_cli_errors(capsys):
    assert parse_seeds("0-3,7") == [0, 1, 2, 3, 7]
    assert parse_seeds("5") == [5]
    parser = build_parser()
    for bad in (
        ["oracle", "--seeds", "4-2"],
        ["oracle", "--seeds", "a"],
        ["generate"],
        ["oracle", "--tasks", "no_such"],
    ):
        with pytest.raises(SystemExit) as e:
            main(bad)
        assert e.value.code == 2
    err = capsys.readouterr().err
    assert "bad seed list '4-2'" in err and "known tasks:" in err and "--out" in err
    assert parser.parse_args(["generate", "--out", "x", "--size", "160x120"]).size == (160, 120)


def test_oracle_cli_writes_json(tmp_path):
    out = tmp_path / "oracle.json"
    rc = main(
        ["oracle", "--seeds", "0", "--tasks", "pick_block_plate", "--json", str(out), "--workers", "1", "--no-progress"]
    )
    assert rc == 0
    j = json.loads(out.read_text())
    assert j["seeds"] == [0] and j["variant"] == "train" and j["tasks"] == ["pick_block_plate"]
    t = j["per_task"]["pick_block_plate"]
    assert t["skill"] == "pick_place" and t["n"] == 1 and 0.0 <= t["success_rate"] <= 1.0
    assert t["success_rate"] == t["successes"] / t["n"] and "failing_seeds" in t
    s = j["per_skill"]["pick_place"]
    assert s["n"] == 1 and s["success_rate"] == t["success_rate"]
    assert j["overall"]["n"] == 1


def test_lk_eval_reports_errors_below_the_no_motion_baseline():
    cfg = LKEvalConfig(substeps=2, demo=DemoConfig(n_frames=8, keypoints=KeypointConfig(nx=8, ny=8, n_points=64)))
    s = run_lk_eval([0], ["pick_block_plate"], cfg, workers=1, progress=False)
    t = s["per_task"]["pick_block_plate"]
    assert t["seeds"] == [0] and t["n_point_frames"] > 0
    assert 0.0 < t["mean_px"] < t["no_motion_baseline_mean_px"]
    assert s["overall"]["mean_px"] == pytest.approx(t["mean_px"])


def test_generate_cli_with_two_spawned_workers_matches_the_in_process_run(dataset, tmp_path, capsys):
    out, _ = dataset
    other = tmp_path / "par"
    args = [
        "generate",
        "--out",
        str(other),
        "--demos-per-task",
        "1",
        "--tasks",
        *TASKS,
        "--workers",
        "2",
        "--size",
        "64",
        "--frames",
        "8",
        "--grid",
        "8",
        "--points",
        "32",
        "--no-progress",
    ]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "2/2 demos done" in printed and "wall time" in printed and "on disk" in printed
    a, b = zarr.open_group(str(out), mode="r"), zarr.open_group(str(other), mode="r")
    assert b["meta/done"][:].all()
    # Same seeds give the same demos whichever process made them.
    np.testing.assert_array_equal(a["data/flow_px"][:], b["data/flow_px"][:])
    np.testing.assert_array_equal(a["data/rgb0"][:], b["data/rgb0"][:])
