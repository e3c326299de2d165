"""Compound instructions: the grammar, grounding in the scene's 3D boxes, the open-first rule,
the OpenAI-compatible decomposer's protocol, and the studio's sequence of steps."""

from __future__ import annotations

import json
import socket
import threading
from http.server import BaseHTTPRequestHandler, HTTPServer
from types import SimpleNamespace as Obj

import numpy as np
import pytest

from sadiff_core.language.decompose import DecompositionError, RuleDecomposer, SceneFacts, split_clauses
from sadiff_core.language.decompose_llm import LLMDecomposer, LLMDecomposerConfig
from sadiff_core.perception.detect import DetectionError


def _obj(name, descriptors, body=None, part="", joint="", part_of=""):
    return Obj(
        name=name,
        descriptors=tuple(descriptors),
        body=body or name,
        part=part or body or name,
        joint=joint,
        part_of=part_of,
    )


# A cabinet with a door, a side table with two drawers, and things to put away.
OBJECTS = [
    _obj("cabinet", ("white cabinet", "cabinet"), part="cabinet_part"),
    _obj("door", ("door",), body="cabinet_part", joint="cabinet_joint"),
    _obj("apple", ("red apple", "apple")),
    _obj("b1", ("red block", "block")),
    _obj("b2", ("blue block", "block")),
    _obj("plate", ("green plate", "plate")),
    _obj("puck", ("black puck", "puck")),
]


def _box(lo, hi):
    return np.asarray(lo, float), np.asarray(hi, float)


FACTS = SceneFacts(
    {
        "cabinet": _box([0.5, -0.1, 0], [0.6, 0.1, 0.2]),
        "door": _box([0.48, -0.1, 0.0], [0.5, 0.1, 0.2]),
        "b1": _box([0.40, 0.10, 0], [0.44, 0.14, 0.04]),
        "b2": _box([0.40, -0.14, 0], [0.44, -0.10, 0.04]),
        "apple": _box([0.3, 0, 0], [0.34, 0.04, 0.04]),
        "plate": _box([0.35, 0.2, 0], [0.45, 0.3, 0.01]),
    },
    {"door": "hinge"},
)


@pytest.mark.parametrize("text, clauses", [
    ("put the apple in the box", ["put the apple in the box"]),
    ("open the cabinet door, then put the red block on the plate", ["open the cabinet door", "put the red block on the plate"]),
    ("first open the drawer and then put the apple in it", ["first open the drawer", "put the apple in it"]),
    ("open the drawer; put the apple in it. push the puck to the goal",
     ["open the drawer", "put the apple in it", "push the puck to the goal"]),
    ("open the drawer, put the apple in it and push the puck", ["open the drawer", "put the apple in it", "push the puck"]),
    ("put the block between the cup and the plate", ["put the block between the cup and the plate"]),  # "and" + noun
    ("pick up the apple and place it in the box", ["pick up the apple", "place it in the box"]),
    ("open the door. after that, push the puck", ["open the door", "push the puck"]),
])  # fmt: skip
def test_clauses_split_at_the_grammar_s_separators(text, clauses):
    assert split_clauses(text) == clauses


def _steps(text, objects=OBJECTS, facts=FACTS):
    return [(s.skill, s.target, s.reference) for s in RuleDecomposer().decompose(text, objects, facts)]


def test_a_compound_instruction_becomes_ordered_subtasks_with_their_skills():
    assert _steps("open the cabinet door, then put the red block on the green plate") == [
        ("hinge_opening", "door", "cabinet"),
        ("pick_place", "b1", "plate"),
    ]
    assert _steps("put the apple on the plate and then push the black puck to the plate") == [
        ("pick_place", "apple", "plate"),
        ("pushing", "puck", "plate"),
    ]
    assert _steps("pick up the apple and place it on the plate") == [("pick_place", "apple", "plate")]  # one skill
    assert _steps("open the cabinet and then put the apple in it") == [
        ("hinge_opening", "door", "cabinet"),
        ("pick_place", "apple", "door"),
    ]  # "it" = what was opened


def test_what_must_open_first_is_inserted_once():
    steps = RuleDecomposer().decompose(
        "put the apple in the cabinet, then put the red block in the cabinet", OBJECTS, FACTS
    )
    assert [(s.skill, s.target, s.reference) for s in steps] == [
        ("hinge_opening", "door", "cabinet"),
        ("pick_place", "apple", "cabinet"),
        ("pick_place", "b1", "cabinet"),
    ]
    assert steps[0].clause == "" and "must be open" in steps[0].why
    assert steps[0].instruction == "open the door of the white cabinet"
    assert _steps("open the door, then put the apple in the cabinet")[0] == ("hinge_opening", "door", "cabinet")
    assert len(_steps("open the door, then put the apple in the cabinet")) == 2  # already opened: not twice


def test_selectors_are_read_from_the_observed_3d_boxes():
    # b1 lies at +y (the robot's left), b2 at −y.
    steps = RuleDecomposer().decompose(
        "put the left block on the plate then push the right block to the plate", OBJECTS, FACTS
    )
    assert [(s.target, s.reference) for s in steps] == [("b1", "plate"), ("b2", "plate")]
    assert steps[0].instruction == "put the red block on the green plate"  # unique names are used as such
    swapped = SceneFacts(
        {**FACTS.extents_m, "b1": FACTS.extents_m["b2"], "b2": FACTS.extents_m["b1"]}, FACTS.joint_kinds
    )
    assert _steps("put the left block on the plate", facts=swapped) == [("pick_place", "b2", "plate")]
    level = SceneFacts({**FACTS.extents_m, "b2": FACTS.extents_m["b1"]}, FACTS.joint_kinds)
    with pytest.raises(DecompositionError, match="level within 1 cm"):
        _steps("put the left block on the plate", facts=level)
    with pytest.raises(DecompositionError, match="observed in 3D"):
        _steps("put the left block on the plate", facts=SceneFacts({}, {}))


def test_two_drawers_told_apart_by_height():
    objs = [
        _obj("chest", ("brown cabinet", "cabinet")),
        _obj("top", ("drawer",), body="chest_top", joint="j1", part_of="chest"),
        _obj("low", ("drawer",), body="chest_low", joint="j2", part_of="chest"),
        _obj("apple", ("red apple", "apple")),
    ]
    facts = SceneFacts(
        {
            "chest": _box([0.5, -0.2, 0], [0.7, 0.2, 0.3]),
            "top": _box([0.45, 0, 0.2], [0.5, 0.2, 0.3]),
            "low": _box([0.45, -0.2, 0.05], [0.5, 0, 0.15]),
            "apple": _box([0.3, 0, 0], [0.34, 0.04, 0.04]),
        },
        {"top": "slide", "low": "slide"},
    )
    steps = RuleDecomposer().decompose("put the apple in the lower drawer", objs, facts)
    assert [(s.skill, s.target, s.reference) for s in steps] == [
        ("slide_opening", "low", "chest"),
        ("pick_place", "apple", "low"),
    ]
    assert steps[0].instruction == "open the lower drawer of the brown cabinet"
    assert steps[1].instruction == "put the red apple in the lower drawer"
    assert [s.target for s in RuleDecomposer().decompose("open the top drawer", objs, facts)] == ["top"]
    with pytest.raises(DecompositionError, match="2 moving parts"):
        RuleDecomposer().decompose("put the apple in the cabinet", objs, facts)
    with pytest.raises(DetectionError, match="could mean any of"):
        RuleDecomposer().decompose("open the drawer", objs, facts)
    # As operators say it: a drawer called a compartment, a section or "one"; the fixture named
    # before its part; an aside before the request; a step said after the one it must precede.
    for text in (
        "put the apple in the bottom compartment of the cabinet",
        "um put the apple away in the brown cabinet, the lower section",
        "to tidy up, stow the apple in the lower one",
        "if it's no bother, put the apple in the lower drawer - you'll need to open it first",
    ):
        steps = RuleDecomposer().decompose(text, objs, facts)
        assert [(s.skill, s.target, s.reference) for s in steps] == [
            ("slide_opening", "low", "chest"),
            ("pick_place", "apple", "low"),
        ], text


@pytest.mark.parametrize(
    "text",
    [
        # a step said after the one it must precede comes first
        "put the red block on the green plate, but open the door before that",
        "before doing anything else open the door, then the red block goes on the green plate",
        "when you have a moment, i'd appreciate it if you opened the door and then put the red block on the plate",
        # steps numbered as operators number them; interjections are no steps
        "step 1) open the door, step 2) put the red block on the green plate",
        "first job, open the door; second job, put the red block on the green plate. off you go!",
        "good. now open the door and after that put the red block on the green plate",
    ],
)
def test_steps_as_operators_order_and_number_them(text):
    assert [(s, t) for s, t, _ in _steps(text)] == [("hinge_opening", "door"), ("pick_place", "b1")]


def test_one_move_said_in_two_parts_is_one_step():
    # The destination first, then "… and set it down": the studio plans it as one pick-and-place.
    assert len(_steps("onto the green plate, could you lift the red block and set it down? thanks")) == 1


def test_bad_compound_instructions_say_what_is_wrong():
    with pytest.raises(DecompositionError, match="empty"):
        RuleDecomposer().decompose("  ", OBJECTS, FACTS)
    with pytest.raises(DetectionError, match="banana"):
        RuleDecomposer().decompose("open the door, then put the banana on the plate", OBJECTS, FACTS)
    with pytest.raises(DecompositionError, match="nothing to refer to"):
        RuleDecomposer().decompose("put it on the plate", OBJECTS, FACTS)
    with pytest.raises(DecompositionError, match="nothing it names opens"):
        RuleDecomposer().decompose("open the red block", OBJECTS, FACTS)


class _Endpoint(BaseHTTPRequestHandler):
    """A local OpenAI-compatible chat endpoint answering a fixed decomposition (no model runs here)."""

    answer: dict = {}
    requests: list = []

    def do_POST(self):  # noqa: N802 (http.server's name)
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        type(self).requests.append((self.path, dict(self.headers), body))
        out = json.dumps({"choices": [{"message": {"role": "assistant", "content": json.dumps(self.answer)}}]})
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.end_headers()
        self.wfile.write(out.encode())

    def log_message(self, *args):
        pass


@pytest.fixture
def endpoint():
    server = HTTPServer(("127.0.0.1", 0), _Endpoint)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    _Endpoint.requests = []
    yield f"http://127.0.0.1:{server.server_address[1]}/v1"
    server.shutdown()
    server.server_close()


def test_the_llm_decomposer_sends_the_scene_and_a_schema_and_validates_the_answer(endpoint, monkeypatch):
    monkeypatch.setenv("SADIFF_DECOMPOSER_API_KEY", "sk-test")
    _Endpoint.answer = {
        "subtasks": [
            {"skill": "hinge_opening", "target": "door", "reference": "cabinet"},
            {"skill": "pick_place", "target": "apple", "reference": "cabinet"},
        ]
    }
    dec = LLMDecomposer(LLMDecomposerConfig(endpoint, model="local-7b"))
    steps = dec.decompose("put the apple away in the cabinet", OBJECTS, FACTS)
    assert [(s.skill, s.target, s.reference) for s in steps] == [
        ("hinge_opening", "door", "cabinet"),
        ("pick_place", "apple", "cabinet"),
    ]
    assert steps[1].instruction == "put the red apple in the white cabinet"
    path, headers, body = _Endpoint.requests[0]
    assert path == "/v1/chat/completions" and headers["Authorization"] == "Bearer sk-test"
    schema = body["response_format"]["json_schema"]["schema"]
    assert schema["properties"]["subtasks"]["items"]["properties"]["target"]["enum"] == [o.name for o in OBJECTS]
    assert body["model"] == "local-7b" and "hinge joint" in body["messages"][1]["content"]

    _Endpoint.answer = {"subtasks": [{"skill": "pick_place", "target": "banana", "reference": ""}]}
    with pytest.raises(DecompositionError, match="not objects of the scene"):
        dec.decompose("put the banana away", OBJECTS, FACTS)
    _Endpoint.answer = {"steps": []}
    with pytest.raises(DecompositionError, match="not a chat completion"):
        dec.decompose("put the apple away", OBJECTS, FACTS)


def test_an_unreachable_llm_endpoint_is_a_clear_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there
    dec = LLMDecomposer(LLMDecomposerConfig(f"http://127.0.0.1:{port}/v1", timeout_s=2))
    with pytest.raises(DecompositionError, match="could not be reached"):
        dec.decompose("open the door", OBJECTS, FACTS)
    with pytest.raises(ValueError, match="http"):
        LLMDecomposerConfig("ftp://example")


def test_the_studio_plans_and_runs_a_compound_instruction_step_by_step():
    """Two placements in one instruction: each step is planned on the state the first left
    (the second observation shows the block on the plate), both run in one playback, the
    step picker shows either, and Run replays both from the seed."""
    from app.config import StudioConfig
    from app.studio import StudioApp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with StudioApp(StudioConfig(port=port, task="pick_block_plate", seed=3, display_px=96, warm_up=False)) as app:
        p = app.new_tab(app.server.gui, app.server.scene)
        p.steps.value, p.samples.value = 4, 2
        s = p.session
        p.instruction.value = "put the black block on the green plate, then put the pink block on the green plate"
        p.form.submit()
        assert not p.error_md.visible, p.error_md.content
        assert [(st.subtask.target, st.subtask.reference) for st in s.stages] == [
            ("obj", "dest"),
            ("distractor_0", "dest"),
        ]
        assert all(st.executed and st.plan.feasible for st in s.stages)
        first, second = s.stages
        # The second step saw the first step's outcome: the black block moved in its observation.
        moved = first.proposal.observation.mask("obj") ^ second.proposal.observation.mask("obj")
        assert moved.sum() > 5
        assert first.frames[1] == second.frames[0] and second.frames[1] == len(s.playback.body_poses)
        assert p.steps_md.visible and "black block → green plate" in p.steps_md.content and "ran" in p.steps_md.content
        assert p.step_pick.visible and p.step_pick.options == ("1", "2") and s.shown_stage == 1
        assert p.planning.lam.disabled and "plan again" in p.planning.tuning_md.content
        p.step_pick.value = "1"
        assert s.shown_stage == 0 and s.plan is first.plan and len(p.planning._flow_images) == 32
        assert not p.planning.timeline.disabled  # the run's playback stays while another step is shown
        frames = len(s.playback.body_poses)
        p.planning.execute_button.value = True  # replays both steps from the seed
        assert len(s.playback.body_poses) == frames and "physical predicate" in p.planning.verdict_md.content

        p.instruction.value = s.episode.instruction  # a single instruction afterwards: no steps table
        p.form.submit()
        assert s.stages == [] and not p.steps_md.visible and s.plan is not None and not p.planning.lam.disabled
        p.planning.close()


def test_a_long_horizon_scene_decomposes_as_its_ground_truth():
    """The studio's decomposition of each compound scene's own instruction matches the scene's
    subtasks; "upper"/"lower" are told apart from the observed 3D boxes alone."""
    from app.config import StudioConfig
    from app.gl_thread import GLThread
    from app.session import Session

    gl = GLThread()
    try:
        s = Session(StudioConfig(model_px=128, display_px=96), gl)
        for task, seed in [
            ("put_away_drawer", 0),
            ("put_away_drawer", 1),
            ("put_away_drawer", 5),
            ("door_then_place", 0),
        ]:
            ep = s.load(task, seed, "train")
            steps = s.decompose(ep.instruction)
            truth = ep.layout.params["subtasks"]
            assert [(st.skill, st.target) for st in steps] == [(g["skill"], g["target"]) for g in truth], ep.instruction
            assert steps[-1].reference == truth[-1]["reference"]
            if task == "put_away_drawer":
                word = next(w for w in ("upper", "top", "lower", "bottom") if w in ep.instruction.split())
                assert f"open the {word} drawer of the" in steps[0].instruction
    finally:
        gl.close()
