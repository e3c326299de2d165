"""Language: mending, roles, placeholders, the detector's refusals, the scope model, the benchmark's sets."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from sadiff_core.language.normalize import normalise, tokens
from sadiff_core.language.placeholders import PlaceholderError, fields, fill
from sadiff_core.language.roles import Mention, assign_roles
from sadiff_core.perception.detect import DetectionError, ground
from scenes.registry import make_episode

SET_DIR = Path(__file__).resolve().parents[1] / "sadiff_core" / "eval" / "language_set"


def test_typos_and_spelling_are_mended_but_real_words_are_not():
    scene = ["green", "block", "grey", "plate", "bowl", "drawer", "cabinet"]
    assert (
        normalise("Pikc up the gren blcok and plce it on the gray plate", scene)
        == "pick up the green block and place it on the grey plate"
    )
    assert normalise("open the cabinet’s drawr", scene) == "open the cabinet's drawer"
    assert normalise("put the ball in the bowl", scene) == "put the ball in the bowl"  # "ball" is a word
    # Three letters: only a dropped letter is mended ("pul" is "pull"); "lid" and "box" are words.
    assert normalise("pul the drawer out", scene) == "pull the drawer out"
    assert normalise("the grey lid of the box", scene) == "the grey lid of the box"
    assert tokens("apple -> box w/ care") == ["apple", "to", "box", "with", "care"]
    assert tokens("wipe it w the sponge") == ["wipe", "it", "with", "the", "sponge"]
    assert normalise("clean the mark off the tabel", ["mark"]) == "clean the mark off the table"
    # Dictated: hesitations dropped, a word or two said twice read once.
    assert normalise("push the push the uh green block to the plate", scene) == "push the green block to the plate"
    assert normalise("wipe wipe the plate", scene) == "wipe the plate"
    assert normalise("open the drawer n put the block in", scene) == "open the drawer and put the block in"
    # Little words typed fast are mended to themselves, not to the scene's nearest noun.
    assert normalise("plase put teh green block on the plate", scene) == "please put the green block on the plate"
    assert normalise("wipe it wiht the block", scene) == "wipe it with the block"
    assert tokens("grey plate <- green block") == ["green", "block", "to", "grey", "plate"]
    assert tokens("use the grey block as the bottom block") == ["use", "the", "grey", "block", "as", "the", "base"]


def test_asides_that_ask_for_nothing_are_dropped_and_requests_kept():
    from sadiff_core.language.asides import drop_asides, drop_polite_frames

    scene = {"blue", "spill", "red", "can", "basket", "block", "plate", "door", "puck", "target"}
    assert drop_asides("guests are coming, so wipe the blue spill", scene) == "wipe the blue spill"
    assert drop_asides("to tidy up, put the red can in the basket", scene) == "put the red can in the basket"
    assert drop_asides("it's too heavy to carry, so push the block", scene) == "push the block"
    assert drop_asides("place the red can in the basket so it doesn't roll away", scene) == (
        "place the red can in the basket"
    )
    assert drop_asides("open the door so we can look inside", scene) == "open the door"
    # Kept: a piece naming an object, a question, a purpose that says where the object ends up.
    for text in (
        "before you put the block on the plate, open the door",
        "onto the plate, put the block",
        "which is heavier, the red can or the basket?",
        "push the puck so that it sits on the target",
    ):
        assert drop_asides(text, scene) == text
    assert drop_polite_frames("would you be so kind as to open the door") == "open the door"
    assert drop_polite_frames("if it's no bother, open the door") == "open the door"
    assert drop_polite_frames("it would probably be best to open the door, i reckon") == "open the door"
    assert drop_asides("ok robot. step 3: open the door", scene) == "open the door"


def test_a_self_correction_is_read_as_meant():
    from sadiff_core.language.asides import drop_self_corrections

    assert drop_self_corrections("put the can in the... no, the bottom drawer") == "put the can in the bottom drawer"
    assert drop_self_corrections("put the apple on the cabinet... no, sorry, inside its top drawer") == (
        "put the apple inside its top drawer"
    )
    assert drop_self_corrections("open the other... no wait, open the top drawer") == "open the top drawer"
    assert drop_self_corrections("put the block on the plate") == "put the block on the plate"
    assert drop_self_corrections("put the can on the table - no, sorry, in the basket") == "put the can in the basket"
    assert drop_self_corrections("put the can next to the basket. actually no, in the basket.") == (
        "put the can in the basket."
    )
    assert drop_self_corrections("its home is the box - the apple, i mean.") == "its home is the box - the apple."
    assert drop_self_corrections("place it beside the black block... actually no, on top of it") == (
        "place it on top of the black block"
    )
    assert (
        drop_self_corrections("put it on the block, wait, yes, that's right, on top") == "put it on the block, on top"
    )
    assert drop_self_corrections("slide the puck over - no lifting") == "slide the puck over - no lifting"  # a manner


def test_descriptions_that_ask_for_nothing_are_dropped():
    from sadiff_core.language.asides import drop_asides, drop_descriptions

    assert drop_descriptions("that lid of the red chest is still closed; swing it open.") == "swing it open."
    assert drop_descriptions("the blue basket is still empty. put the can in it.") == "put the can in it."
    assert drop_descriptions("the can, which you can see right in front of you, goes in the basket.") == (
        "the can goes in the basket."
    )
    assert drop_descriptions("you see the block? put it on the plate") == "see the block? put it on the plate"
    assert drop_descriptions("the lid is open") == "the lid is open"  # nothing else is left: kept
    assert drop_descriptions("slide it until it's no longer shut") == "slide it until it's open"
    assert drop_asides("put the can in the basket because i need the table clear", set()) == "put the can in the basket"


@pytest.mark.parametrize(
    "text, target, reference",
    [
        ("put the red block on the blue plate", "block", "plate"),
        ("onto the blue plate, put the red block", "block", "plate"),
        ("into the blue bowl pour the green cup", "cup", "bowl"),
        ("fill the blue bowl with the beads from the green cup", "cup", "bowl"),
        ("use the yellow sponge to wipe the black stain", "sponge", "stain"),
        ("wipe the black stain with the yellow sponge", "sponge", "stain"),
        ("stack the red block on top of the blue plate", "block", "plate"),
        # A pronoun's "on it" is not a goal state of the mention before it.
        ("push the red puck toward the blue marker until it sits on it", "puck", "marker"),
        ("so that it lines up with the blue marker, slide the red brick over", "brick", "marker"),
        # A destination said first, then taken up again ("in it") or by "where".
        ("blue basket: drop the red can in it", "can", "basket"),
        ("the blue marker, that's where the red puck has to go", "puck", "marker"),
        ("push the red puck to where the blue marker is", "puck", "marker"),
        # Where the beads should be, against where they are.
        ("i want the beads in the blue bowl; they're in the red cup now", "cup", "bowl"),
        ("goal: beads in the blue bowl. source: the red cup", "cup", "bowl"),
        # Stacking orders said as states (the mentions are "red block" and "blue block").
        ("the blue block is the base, so put the red block onto it", "red", "blue"),
        ("bottom: the blue block. top: the red block.", "red", "blue"),
        ("a tower please, blue block underneath and red block above", "red", "blue"),
        ("in the end the blue block should be under the red block", "red", "blue"),
        # Inverted and stated goals; a destination described first and taken up again.
        ("into the blue basket goes the red can", "can", "basket"),
        ("its home is in the blue box - the red apple, i mean", "apple", "box"),
        ("the blue basket is still empty. put the red can in it.", "can", "basket"),
        ("since the blue basket is right there, just set the red can down in it", "can", "basket"),
        ("goal: red puck at the blue marker (push)", "puck", "marker"),
        ("the blue basket is the spot for the red can; go deposit it in there", "can", "basket"),
        ("end state: no blue mark. tool: red sponge", "sponge", "mark"),
    ],
)
def test_roles_come_from_the_prepositions(text, target, reference):
    toks = tokens(text)
    if target in ("red", "blue"):  # a colour and its noun
        mentions = [Mention(n, toks.index(n), toks.index(n) + 2) for n in (target, reference)]
    else:  # a noun and its colour
        mentions = [Mention(n, toks.index(n) - 1, toks.index(n) + 1) for n in (target, reference)]
    assert assign_roles(toks, mentions) == {target: "target", reference: "reference"}


def test_placeholders_fill_each_episode_and_bad_ones_are_named():
    ep = make_episode("push_puck", 3)
    f = fill("nudge the {obj:noun} onto the {goal}", ep)
    assert f.text.startswith("nudge the puck onto the ") and f.objects == {"obj": "obj", "goal": "goal"}
    assert fill("{obj:colour} thing", ep).text == f"{ep.objects['obj'].colour} thing"
    with pytest.raises(PlaceholderError, match=r"unknown placeholder \{foo\}.*accepted: \{src\}"):
        fields("{foo} it")
    with pytest.raises(PlaceholderError, match=r"\{src\} names no object of this task"):
        fill("pour the {src}", ep)


def test_the_detector_refuses_only_object_references():
    ep = make_episode("pour_cup_bowl", 1)
    src, dest = ep.objects["src"].phrase, ep.objects["dest"].phrase
    objs = ep.layout.objects
    g = ground(f"tip the {src} over the {dest} so that its beads fall in, carefully", objs)
    assert [x.name for x in g] == ["src", "dest"] and g[0].role == "target" and g[1].role == "reference"
    with pytest.raises(DetectionError, match='names "banana", which is not in the scene'):
        ground(f"put the {src} on the banana", objs)
    ep = make_episode("pick_can_basket", 1)
    can, basket = ep.objects["obj"].phrase, ep.objects["dest"].phrase
    g = ground(f"can you put the {can} in the {basket} so that I can see it?", ep.layout.objects)
    assert [x.name for x in g] == ["obj", "dest"]  # the modal "can" is no can
    # The operator's own things in a closing reason are not the scene's.
    g = ground(f"put the {can} in the {basket} so I can put my keys on the table", ep.layout.objects)
    assert [x.name for x in g] == ["obj", "dest"]
    g = ground(f"put the {can} on the table - no, sorry, in the {basket}", ep.layout.objects)
    assert [(x.name, x.role) for x in g] == [("obj", "target"), ("dest", "reference")]


def test_one_stands_for_the_noun_before_it():
    ep = make_episode("stack_blocks", 2)
    a, b = ep.objects["obj"], ep.objects["dest"]
    g = ground(f"stack the {a.phrase} on the {b.colour} one", ep.layout.objects)
    assert [x.name for x in g] == ["obj", "dest"]


def test_the_benchmark_sets_are_big_and_split_by_family():
    rows = {
        s: [json.loads(line) for line in (SET_DIR / f"{s}.jsonl").read_text().splitlines() if line.strip()]
        for s in ("tune", "test")
    }
    fams = {s: {r["family"] for r in rs} for s, rs in rows.items()}
    assert not fams["tune"] & fams["test"]
    every = rows["tune"] + rows["test"]
    counts = Counter(r["skill"] for r in every)
    assert sum(v for k, v in counts.items() if k != "none") >= 600 and counts["none"] >= 200
    assert {
        "pouring",
        "pick_place",
        "pushing",
        "slide_opening",
        "hinge_opening",
        "stacking",
        "wiping",
        "compound",
    } <= set(counts)
    episodes = {}  # every template fills on the tasks it names
    for r in every:
        for task in r["tasks"] if r["tasks"] != ["*"] else ["pick_block_plate"]:
            if task not in episodes:
                episodes[task] = make_episode(task, 0)
            fill(r["text"], episodes[task])


@pytest.fixture(scope="module")
def planner():
    from sadiff_core.planner import Planner

    return Planner.from_checkpoint(Path(__file__).resolve().parents[1] / "checkpoints" / "sadiff_flow")


def test_the_scope_model_refuses_what_no_skill_does(planner):
    fit = planner.fit
    assert not fit.score("look at it", []).fits
    assert not fit.score("smash it", []).fits
    assert not fit.score("is it open?", []).fits and fit.score("is it open?", []).skill == ""
    good = fit.score("grab it and drop it onto it", [])
    assert good.fits and good.skill == "pick_place" and max(good.knn_probs, key=good.knn_probs.get) == "pick_place"
    assert fit.score("pull out it", []).fits  # "pull out the cabinet's drawer", masked
    # No skill closes, changes an object or defies physics; said as a manner or negated, a request.
    for undone in ("push it shut", "close it gently", "make it float over it", "tear it off it"):
        assert not fit.score(undone, []).fits, undone
    assert "no skill closes" in fit.score("push it shut", []).describe()
    from sadiff_core.language.scope import asks_to_close

    assert not asks_to_close("slide it until it is no longer shut") and not asks_to_close("it is shut; open it")
    assert asks_to_close("shut it so it doesn't slide open") and not asks_to_close("put it close to it")
    # How it is now is no request: "the lid is open - close it" closes; "make sure it is shut" too.
    assert asks_to_close("the lid is open - close it") and asks_to_close("make sure the door is shut")
    assert not asks_to_close("it is still closed; swing it open")
    assert fit.score("put it in it without breaking it", []).fits


@pytest.mark.parametrize(
    "polite",
    ["Is it possible to open the door?", "would you mind opening the door", "Are you able to open the door?"],
)
def test_a_request_worded_as_a_question_is_a_request(polite):
    from sadiff_core.language.scope import _QUESTION, action_text

    action = action_text(polite, ["door"])
    assert action.startswith(("open", "opening")) and not _QUESTION.match(action)
    assert _QUESTION.match(action_text("is the door open?", ["door"]))  # asks to be told
    assert _QUESTION.match(action_text("How far does the door open?", ["door"]))
    assert _QUESTION.match(action_text("has the door been opened?", ["door"]))
    # Non-native and causative requests are requests.
    for text in ("Is possible you open the door?", "Is need to open the door", "Have the door opened, please"):
        action = action_text(text, ["door"])
        assert not _QUESTION.match(action), action


def test_a_request_not_to_do_something_is_refused(planner):
    fit = planner.fit.score("don't stack it on it", [])
    assert not fit.fits and fit.skill == "" and "not to be done" in fit.describe()
    assert planner.fit.score("don't lift it, just slide it onto it", []).skill  # a request after all


def test_an_object_bigger_than_its_destination_is_not_put_inside_it(planner):
    from sadiff_core.planner import SkillMisfitError
    from scenes.render import RenderConfig

    ep = make_episode("pick_can_basket", 500003, "train")
    with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
        obs = r.observe(ep.data)
    assert planner.read(obs, "put the can inside the basket", ep.layout.objects).skill == "pick_place"
    with pytest.raises(SkillMisfitError, match="cannot go inside"):
        planner.read(obs, "put the basket inside the can", ep.layout.objects)


def test_read_understands_an_operator_wording_and_refuses_with_the_objects(planner):
    from sadiff_core.planner import InstructionFitError, PlanningError
    from scenes.render import RenderConfig

    ep = make_episode("pick_block_plate", 4)
    with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
        obs = r.observe(ep.data)
    o, d = ep.objects["obj"].phrase, ep.objects["dest"].phrase
    reading = planner.read(obs, f"onto the {d}, could you lfit the {o} and set it down? thx", ep.layout.objects)
    assert reading.skill == "pick_place" and reading.target.name == "obj" and reading.reference.name == "dest"
    assert abs(sum(reading.skill_probs.values()) - 1) < 1e-6
    with pytest.raises(InstructionFitError) as e:
        planner.read(obs, f"look at the {o}", ep.layout.objects)
    assert [b.name for b in e.value.boxes] == ["obj"] and e.value.fit.skill
    with pytest.raises(PlanningError, match="names none the scene has"):
        planner.read(obs, f"put the {o} down over there", ep.layout.objects)


def test_the_language_benchmark_reads_cases(planner):
    from sadiff_core.eval.language import instantiate, load_items, read_case, summarise

    items = [it for it in load_items("tune") if it.skill in ("pick_place", "none")][:6]
    recs = [read_case(planner, c) for c in instantiate(items, "tune")]
    s = summarise(recs)
    assert s["n_in_scope"] + s["n_out_of_scope"] == len(items)
    assert 0 <= s["accepted"] <= 1 and np.isfinite(s["grounding"])


def test_a_wipe_that_names_no_tool_is_done_with_the_scene_s_sponge(planner):
    from scenes.render import RenderConfig

    ep = make_episode("wipe_stain", 700001)
    with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
        obs = r.observe(ep.data)
    reading = planner.read(obs, f"um wipe wipe the {ep.objects['area'].phrase} thanks", ep.layout.objects)
    assert (reading.skill, reading.target.name, reading.reference.name) == ("pushing", "tool", "area")
    # The stain named first as what is wanted gone: the sponge still wipes it.
    said = f"the {ep.objects['area'].phrase} has to go, so take the {ep.objects['tool'].phrase} and rub"
    reading = planner.read(obs, said, ep.layout.objects)
    assert (reading.target.name, reading.reference.name) == ("tool", "area"), said


def test_sentence_embeddings_kept_on_disk_between_processes(tmp_path, monkeypatch):
    """The scope bank's embeddings: computed once, then read back exactly; another encoder,
    other texts or a damaged file compute them anew."""
    from sadiff_core.model.sentence_cache import cached_sentences

    cache = tmp_path / "cache"
    monkeypatch.setenv("SADIFF_CACHE_DIR", str(cache))
    calls = []

    def compute(texts):
        calls.append(list(texts))
        return np.random.default_rng(len(calls)).normal(size=(len(texts), 4))

    texts = ["pick it up", "open it"]
    first = cached_sentences(texts, compute, "enc 1")
    (stored,) = cache.iterdir()
    again = cached_sentences(texts, compute, "enc 1")
    assert len(calls) == 1 and np.array_equal(first, again) and again.dtype == np.float64
    cached_sentences(texts, compute, "enc 2")
    cached_sentences(texts[::-1], compute, "enc 1")
    assert len(calls) == 3 and len(list(cache.iterdir())) == 3
    stored.write_bytes(b"not an array")
    mended = cached_sentences(texts, compute, "enc 1")
    assert len(calls) == 4 and np.array_equal(mended, np.load(stored))
