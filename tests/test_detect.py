"""The grounding detector: phrases against descriptors, boxes from the segmentation render."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from robot.camera import Observation
from robot.names import VARIANTS
from sadiff_core.perception.boxes import Box
from sadiff_core.perception.detect import (
    DetectionError,
    Detector,
    DetectorConfig,
    GroundingDetector,
    detect,
    detection_points_base,
    ground,
    is_part_of,
)
from scenes.registry import make_episode, task_names
from scenes.render import RenderConfig


@dataclass
class Obj:
    """A described object as a user's own scene would provide it."""

    name: str
    descriptors: tuple[str, ...]
    body: str = ""
    part: str = ""
    part_of: str = ""


KITCHEN = [
    Obj("cup", ("black cup", "black mug", "cup", "mug")),
    Obj("bowl", ("white bowl", "bowl")),
    Obj("b1", ("red block", "red cube", "block", "cube")),
    Obj("b2", ("blue block", "blue cube", "block", "cube")),
    Obj("soap", ("green soap bar", "green soap", "soap bar", "soap")),
]
CABINETS = [
    Obj("cab1", ("white cabinet", "cabinet"), body="cab1", part="cab1_part"),
    Obj("drawer1", ("white drawer", "drawer"), body="cab1_part"),
    Obj("cab2", ("black cabinet", "cabinet"), body="cab2", part="cab2_part"),
    Obj("drawer2", ("black drawer", "drawer"), body="cab2_part"),
]


def names(instruction: str, objects=KITCHEN) -> list[str]:
    return [g.name for g in ground(instruction, objects)]


@pytest.mark.parametrize(
    "instruction, expected",
    [
        ("pour the beads from the black cup into the white bowl", ["cup", "bowl"]),
        ("Put the CUP in the Bowl.", ["cup", "bowl"]),
        ("put the mug to the left of the bowl", ["cup", "bowl"]),
        ("pick up the red cube and place it on top of the blue block", ["b1", "b2"]),
        ("stack the block on the blue block", ["b1", "b2"]),  # the other block
        ("move the blocks into the bowl", ["b1", "b2", "bowl"]),  # plural: all of them
        ("put the green soap bar next to the cup", ["soap", "cup"]),
        ("put the soap in the bowl", ["soap", "bowl"]),
        ("put the bowl on the red block, then the cup on the bowl", ["bowl", "b1", "cup"]),  # each once
    ],
)
def test_grounds_phrases_in_mention_order(instruction, expected):
    assert names(instruction) == expected


def test_longest_phrase_wins_and_phrase_is_kept():
    g = ground("place the soap bar into the white bowl", KITCHEN)
    assert [(x.name, x.phrase) for x in g] == [("soap", "soap bar"), ("bowl", "white bowl")]
    assert g[0].token_start < g[1].token_start


def test_word_boundaries():
    # "cupboard" must not ground "cup", "bowling" not "bowl"
    with pytest.raises(DetectionError):
        ground("open the cupboard", KITCHEN)
    with pytest.raises(DetectionError):
        ground("go bowling", KITCHEN)


@pytest.mark.parametrize(
    "instruction, expected",
    [
        ("open the drawer of the white cabinet", ["drawer1", "cab1"]),
        ("open the black cabinet's drawer", ["cab2", "drawer2"]),
        ("pull the drawer of the black cabinet", ["drawer2", "cab2"]),
        ("open the white drawer", ["drawer1"]),
    ],
)
def test_parts_of_fixtures(instruction, expected):
    assert names(instruction, CABINETS) == expected


def test_named_fixture_brings_its_part():
    assert names("open the black cabinet", CABINETS) == ["cab2", "drawer2"]
    g = ground("open the black cabinet", CABINETS)
    assert [x.implicit for x in g] == [False, True] and g[1].phrase == "black cabinet"
    assert [x.name for x in ground("open the black cabinet", CABINETS, DetectorConfig(include_parts=False))] == ["cab2"]
    # The builders' convention links a part by its body name alone: "{fixture body}_part".
    microwave = [
        Obj("part", ("silver door", "door"), body="fixture_part", part="fixture_part"),
        Obj("fixture", ("silver microwave", "microwave"), body="fixture", part="fixture"),
    ]
    assert names("open the silver microwave", microwave) == ["fixture", "part"]
    assert names("open the door of the microwave", microwave) == ["part", "fixture"]


def test_part_of_links_several_parts_to_one_fixture():
    cabinet = [
        Obj("cab", ("white cabinet", "cabinet"), body="cab"),
        Obj("d_a", ("white drawer", "drawer"), body="cab_a_part", part_of="cab"),
        Obj("d_b", ("white drawer", "drawer"), body="cab_b_part", part_of="cab"),
        Obj("apple", ("red apple", "apple"), body="apple"),
    ]
    assert is_part_of(cabinet[1], cabinet[0]) and is_part_of(cabinet[2], cabinet[0])
    assert not is_part_of(cabinet[0], cabinet[1]) and not is_part_of(cabinet[3], cabinet[0])
    assert not is_part_of(cabinet[1], cabinet[2])
    assert names("open the white cabinet", cabinet) == ["cab", "d_a", "d_b"]
    assert names("open the drawers of the cabinet", cabinet) == ["d_a", "d_b", "cab"]
    with pytest.raises(DetectionError, match="could mean any of"):
        ground("put the apple in the lower drawer", cabinet)  # the decomposer resolves "lower"


def test_hidden_implicit_part_is_skipped_named_one_is_not():
    seg = np.full((8, 8), -1, dtype=np.int16)
    seg[2:5, 2:6] = 0  # only the cabinet is visible
    obs = Observation(
        np.zeros((8, 8, 3), np.uint8), np.ones((8, 8), np.float32), np.eye(3), np.eye(4), seg, ["cab1", "drawer1"]
    )
    boxes = detect(obs, "open the white cabinet", CABINETS[:2])
    assert [(b.name, b.xyxy_px) for b in boxes] == [("cab1", (2.0, 2.0, 6.0, 5.0))]
    with pytest.raises(DetectionError, match="not visible"):
        detect(obs, "open the drawer of the white cabinet", CABINETS[:2])


def test_owner_by_shared_modifier_without_body_links():
    objs = [Obj(o.name, o.descriptors) for o in CABINETS]  # no body/part attributes to link them
    assert names("open the drawer of the black cabinet", objs) == ["drawer2", "cab2"]


@pytest.mark.parametrize(
    "instruction, needle",
    [
        ("put the block on the bowl", '"block" could mean any of the red block, the blue block'),
        ("open the drawer", '"drawer" could mean any of the white drawer, the black drawer'),
    ],
)
def test_ambiguous_noun_names_candidates(instruction, needle):
    objs = CABINETS if "drawer" in instruction else KITCHEN
    with pytest.raises(DetectionError) as e:
        ground(instruction, objs)
    assert needle in str(e.value)


@pytest.mark.parametrize(
    "instruction, needle",
    [
        ("put the purple cup in the bowl", '"purple cup"'),
        ("put the banana in the bowl", '"banana"'),
        ("put the yellow block on the plate", '"yellow block"'),
        ("wave at the camera", "names no object"),
        ("   ", "empty"),
        ("", "empty"),
    ],
)
def test_errors_name_what_the_scene_has(instruction, needle):
    with pytest.raises(DetectionError) as e:
        ground(instruction, KITCHEN)
    msg = str(e.value)
    assert needle in msg
    assert "The scene has: the black cup, the white bowl, the red block, the blue block, the green soap bar." in msg
    assert e.value.scene_phrases[0] == "black cup"
    assert isinstance(e.value, ValueError)


def test_scene_words_are_not_objects():
    assert names("move the cup to the far left corner of the table") == ["cup"]


def test_config_validation():
    with pytest.raises(ValueError, match="single lower-case words"):
        DetectorConfig(modifier_words=("Dark red",))
    with pytest.raises(ValueError, match="min_visible_px"):
        DetectorConfig(min_visible_px=0)
    # a custom modifier word turns "big" into an object-telling word
    with pytest.raises(DetectionError, match='"big cup"'):
        ground("put the big cup in the bowl", KITCHEN, DetectorConfig(modifier_words=("big",)))
    assert names("put the big cup in the bowl") == ["cup", "bowl"]


def test_duplicate_object_names_rejected():
    with pytest.raises(ValueError, match="unique"):
        ground("the cup", [KITCHEN[0], KITCHEN[0]])


@pytest.mark.parametrize("task", task_names())
def test_every_task_instruction_grounds_its_target(task):
    """The suite's own instructions (all variants, a few seeds) ground, the target among them."""
    for variant in VARIANTS:
        for seed in range(3):
            ep = make_episode(task, seed, variant)
            got = [g.name for g in ground(ep.instruction, ep.layout.objects)]
            assert ep.layout.target in got, (variant, seed, ep.instruction, got)
            assert all(ep.objects[n].role != "distractor" for n in got), (ep.instruction, got)


@pytest.fixture(scope="module")
def pick_episode():
    ep = make_episode("pick_block_plate", 0)
    with ep.renderer(RenderConfig(96, 96)) as r:
        obs = r.observe(ep.data)
    return ep, obs


def test_detect_boxes_on_a_real_episode(pick_episode):
    ep, obs = pick_episode
    boxes = detect(obs, ep.instruction, ep.layout.objects)
    assert [b.name for b in boxes] == ["obj", "dest"]
    for b in boxes:
        assert isinstance(b, Box)
        x0, y0, x1, y1 = b.xyxy_px
        assert 0 <= x0 < x1 <= 96 and 0 <= y0 < y1 <= 96
        mask = obs.mask(b.name)
        ys, xs = np.nonzero(mask)
        assert (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1) == b.xyxy_px
        assert b.phrase == ep.objects[b.name].phrase  # the template names objects by their phrase
    assert isinstance(GroundingDetector(), Detector)


def test_detect_error_on_absent_object_of_real_episode(pick_episode):
    ep, obs = pick_episode
    obj = ep.objects["obj"]
    wrong = next(c for c in ("purple", "orange", "cyan") if c != obj.colour)
    with pytest.raises(DetectionError) as e:
        detect(obs, f"put the {wrong} {obj.category} on the {ep.objects['dest'].phrase}", ep.layout.objects)
    assert f"the {obj.phrase}" in str(e.value) and f'"{wrong} {obj.category}"' in str(e.value)


def test_detect_error_on_invisible_object():
    ep = make_episode("pick_block_plate", 0)
    # Drop the block below the table, out of the camera's view; then render for real.
    adr = ep.model.joint("obj_free").qposadr[0]
    ep.data.qpos[adr : adr + 3] = [0.4, 0.0, -0.5]
    mujoco.mj_forward(ep.model, ep.data)
    with ep.renderer(RenderConfig(64, 64)) as r:
        obs = r.observe(ep.data)
    with pytest.raises(DetectionError, match="not visible"):
        detect(obs, ep.instruction, ep.layout.objects)
    no_seg = type(obs)(obs.rgb, obs.depth_m, obs.K, obs.T_base_cam)
    with pytest.raises(DetectionError, match="no segmentation"):
        detect(no_seg, ep.instruction, ep.layout.objects)


def test_detection_points_lie_on_the_object(pick_episode):
    ep, obs = pick_episode
    box = detect(obs, ep.instruction, ep.layout.objects)[0]
    pts = detection_points_base(obs, box)
    assert pts.shape[1] == 3 and len(pts) >= 5
    centre = ep.body_pose("obj")[:3, 3]
    half = np.asarray(ep.objects["obj"].size_m)
    # Observed surface points of the block lie within its extent (plus a pixel's worth of slack).
    assert np.all(np.linalg.norm(pts - centre, axis=1) <= np.linalg.norm(half) + 0.01)
    assert pts[:, 2].min() >= -0.005
