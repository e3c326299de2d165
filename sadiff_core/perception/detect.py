"""The detector: named boxes of the objects an instruction refers to (Qwen-VL's role in the paper).

The default :class:`GroundingDetector` runs offline. It grounds the instruction's object
phrases against the scene's object descriptors ("black cup", "cup", "black mug", …) and boxes
each grounded object from the segmentation render. A user with a vision-language model
plugs in another :class:`Detector`; the rest of the pipeline only sees ``list[Box]``.

Grounding rules (all on lower-cased word tokens, so matches respect word boundaries):

1. Longest phrase first: every descriptor is matched at every position (its last word may be
   plural: "blocks", "boxes", "cherries"); spans with more words win, so "red block" beats
   "block" and a bare noun only grounds what no longer phrase took.
2. A bare noun that fits several objects is resolved by, in turn: a plural noun selects them
   all; an owner named next to it ("the drawer of the white cabinet", "the cabinet's
   drawer") keeps the owner's parts or the candidates that share the owner's modifier;
   objects already named by a more specific phrase drop out ("stack the block on the blue
   block"). Anything still ambiguous is an error naming the candidates.
3. An articulated fixture named on its own ("open the microwave") brings its moving part
   (the door, which is what the skill moves) right after it, unless the part is named too.
4. A modifier (colour) word right before a grounded noun that forms no descriptor ("purple
   cup" when the scene has a black cup) is an error naming what the scene has; so is a noun
   phrase (opened by an article or a possessive) headed by the name of a physical thing the
   scene lacks ("the banana", :data:`~sadiff_core.language.lexicon.OBJECT_NOUNS`). Other words
   are no object references and never fail it: "so that its beads fall", "the way you did",
   "carefully".
5. Words are mended first (:mod:`sadiff_core.language.normalize`: typos, spelling variants,
   shorthand); the modal "can" ("can you…") is no can, and "the yellow one" after "the green
   block" is "the yellow block".
6. Each grounded object gets its role, "target" or "reference", from the preposition before it
   (:mod:`sadiff_core.language.roles`): "into the bowl, pour the cup" moves the cup.

Why hand-written rather than a parser library: the grammar of the suite's templates is tiny,
the vocabulary comes from the scene itself, and no NLP model can be downloaded here.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from robot.camera import Observation
from sadiff_core.language.asides import drop_self_corrections
from sadiff_core.language.lexicon import POSSESSIVE_DETERMINERS, is_object_noun
from sadiff_core.language.normalize import normalise_tokens, tokens
from sadiff_core.language.roles import Mention, assign_roles
from sadiff_core.perception.boxes import Box, box_from_mask

__all__ = [
    "DetectionError",
    "DetectorConfig",
    "Detector",
    "DescribedObject",
    "Grounding",
    "GroundingDetector",
    "ground",
    "detect",
    "detection_points_base",
    "is_part_of",
    "scene_listing",
]

COLOUR_WORDS = (
    "red", "green", "blue", "yellow", "orange", "purple", "violet", "black", "white", "grey", "gray",
    "brown", "pink", "cyan", "magenta", "silver", "gold", "golden", "teal", "beige", "navy", "maroon",
    "olive", "lime", "turquoise", "tan", "cream",
)  # fmt: skip
"""Modifier words an instruction uses to tell objects apart (colours here)."""

NON_OBJECT_WORDS = (
    # where things are, not what they are
    "left", "right", "top", "bottom", "side", "sides", "middle", "centre", "center", "front", "back",
    "rear", "edge", "corner", "end", "far", "near", "other", "same", "first", "second", "third",
    "last", "upper", "lower", "inner", "outer", "way", "position", "place", "location", "rest",
    "whole", "entire", "rim", "opening",
    # the workcell itself
    "table", "tabletop", "surface", "robot", "gripper", "camera", "scene", "floor", "ground",
    # what a skill moves without it being a boxed object: pouring's beads
    "beads", "bead", "contents", "content",
    # amounts and manner
    "fully", "halfway", "completely", "all", "both", "each", "one", "two", "three", "little", "bit",
)  # fmt: skip
"""Words a noun phrase may consist of without naming a scene object."""

ARTICLES = ("the", "a", "an", "this", "that", "these", "those", "another")
# Words that end a noun phrase opened by an article (prepositions, conjunctions, particles).
PHRASE_BOUNDARIES = frozenset(
    "in into on onto to toward towards from of with at by over under underneath inside off out near "
    "next beside behind above below across along through until so and or then but while using up down "
    "away around between against it them".split()
)


class DetectionError(ValueError):
    """An instruction the detector cannot turn into boxes; the message says why and what the scene has.

    Attributes:
        scene_phrases: the most specific phrase of every object of the scene.
    """

    def __init__(self, message: str, scene_phrases: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.scene_phrases = list(scene_phrases)


@dataclass(frozen=True)
class DetectorConfig:
    """Settings of the grounding detector.

    Attributes:
        modifier_words: words that tell objects of one category apart (colours by default); a
            modifier before a grounded noun must be part of one of its descriptors. The
            scene's own descriptors add theirs ("green" from "green block" beside "block").
        non_object_words: words a noun phrase may consist of without naming an object.
        min_visible_px: fewest segmentation pixels for a grounded object to count as visible.
        plural_selects_all: a plural bare noun ("the blocks") selects every object it fits
            instead of being ambiguous.
        include_parts: a named articulated fixture also yields its moving part (linked by
            ``body``/``part`` attributes, see :class:`DescribedObject`).
    """

    modifier_words: tuple[str, ...] = COLOUR_WORDS
    non_object_words: tuple[str, ...] = NON_OBJECT_WORDS
    min_visible_px: int = 3
    plural_selects_all: bool = True
    include_parts: bool = True

    def __post_init__(self) -> None:
        for label, words in (("modifier_words", self.modifier_words), ("non_object_words", self.non_object_words)):
            bad = [w for w in words if _tokens(w) != [w]]
            if bad:
                raise ValueError(f"{label} must be single lower-case words, got {bad}")
        if self.min_visible_px < 1:
            raise ValueError(f"min_visible_px must be ≥ 1, got {self.min_visible_px}")


class DescribedObject(Protocol):
    """What the detector needs of a scene object (:class:`scenes.objects.SceneObject` fits).

    ``name`` is the object's key in ``Observation.object_names``; ``descriptors`` are the
    phrases that refer to it. Optional ``body`` / ``part`` / ``part_of`` attributes link an
    articulated fixture to its part objects (the fixture's ``part`` is the part object's
    ``body``, the part's body is ``{fixture body}_part``, or the part's ``part_of`` is the
    fixture's ``body``), so "the drawer of the cabinet" picks the right drawer.
    """

    @property
    def name(self) -> str: ...

    @property
    def descriptors(self) -> Sequence[str]: ...


@runtime_checkable
class Detector(Protocol):
    """Anything that boxes the objects an instruction refers to.

    ``detect`` returns boxes in the order the instruction mentions the objects, each with its
    ``name`` (an object's key) and ``phrase`` (the words that picked it), and raises
    :class:`DetectionError` when the instruction names nothing or something absent.
    """

    def detect(self, observation: Observation, instruction: str, objects: Sequence[DescribedObject]) -> list[Box]: ...


@dataclass(frozen=True)
class Grounding:
    """One object an instruction refers to.

    Attributes:
        name: the object's key.
        phrase: the instruction words that picked it ("red block", "blocks").
        token_start: index of the phrase's first word among the instruction's tokens (mention order).
        implicit: the object was not named but came with its fixture (see ``include_parts``).
        role: "target" (the object the skill moves), "reference" (what it moves to or with
            respect to) or "" (:func:`sadiff_core.language.roles.assign_roles`).
        token_end: index after the phrase's last word.
    """

    name: str
    phrase: str
    token_start: int
    implicit: bool = False
    role: str = ""
    token_end: int = -1


@dataclass
class _Span:
    start: int
    end: int  # exclusive
    candidates: list[int]  # object indices whose descriptor covers exactly these tokens
    plural: bool
    chosen: list[int] = field(default_factory=list)

    @property
    def length(self) -> int:
        return self.end - self.start


_tokens = tokens


def _plural_forms(word: str) -> set[str]:
    forms = {word + "s", word + "es"}
    if len(word) > 1 and word.endswith("y") and word[-2] not in "aeiou":
        forms.add(word[:-1] + "ies")
    if word.endswith("f"):
        forms.add(word[:-1] + "ves")
    if word.endswith("fe"):
        forms.add(word[:-2] + "ves")
    return forms


def _scene_phrase(obj: DescribedObject) -> str:
    return obj.descriptors[0] if len(obj.descriptors) else obj.name


def _listing(objects: Sequence[DescribedObject]) -> str:
    return ", ".join(f"the {_scene_phrase(o)}" for o in objects) or "nothing"


def scene_listing(objects: Sequence[DescribedObject]) -> str:
    """ "The scene has: the red block, the blue plate." — how refusals name what is there."""
    return f"The scene has: {_listing(objects)}."


def is_part_of(part: DescribedObject, owner: DescribedObject) -> bool:
    """Whether ``part`` is the moving part of fixture ``owner``.

    Either the fixture's ``part`` names the part object's ``body``, or the part's body follows
    the builders' naming convention ``{fixture body}_part`` (:mod:`scenes.objects`), or the
    part's ``part_of`` names the fixture's ``body`` (a fixture with several parts: a cabinet
    with two drawers).
    """
    part_body, owner_body = getattr(part, "body", None), getattr(owner, "body", None)
    if not part_body or not owner_body or part is owner:
        return False
    if getattr(part, "part_of", "") == owner_body:
        return True
    owner_part = getattr(owner, "part", None)
    return (
        bool(owner_part) and owner_part != owner_body and part_body == owner_part
    ) or part_body == f"{owner_body}_part"


_PEOPLE = frozenset("i we you u they nobody people guests someone".split())


def _reason_start(toks: Sequence[str]) -> int:
    """Where a closing reason or purpose of people begins ("… so I can put my keys away", "…
    because I need the table clear"), else ``len(toks)``: the things it names are the operator's,
    not the scene's, and need not be in it."""
    for k in range(2, len(toks)):
        after = toks[k + 1 : k + 3]
        if toks[k] in ("because", "cause", "cuz", "coz") and not {",", ";"}.intersection(toks[k:]):
            return k  # a closing reason; "because …, please open it" opens the request
        if (
            toks[k] == "so"
            and after
            and (after[0] in _PEOPLE or (after[0] == "that" and after[1:] and after[1] in _PEOPLE))
        ):
            return k
    return len(toks)


def ground(
    instruction: str, objects: Sequence[DescribedObject], config: DetectorConfig | None = None
) -> list[Grounding]:
    """Ground the object phrases of ``instruction`` against the objects' descriptors.

    Args:
        instruction: free text ("put the red block on the white plate").
        objects: the scene's objects (``.name``, ``.descriptors``).
    Returns:
        The referred objects in mention order, each once.
    Raises:
        DetectionError: blank instruction, an object the scene lacks, an ambiguous noun, or
            nothing grounded; the message lists what the scene has.
    """
    cfg = config or DetectorConfig()
    objects = list(objects)
    names = [o.name for o in objects]
    if len(set(names)) != len(names):
        raise ValueError(f"object names must be unique, got {names}")
    phrases = [_scene_phrase(o) for o in objects]
    has = scene_listing(objects)

    def fail(message: str) -> DetectionError:
        return DetectionError(f"{message} {has}", phrases)

    if not isinstance(instruction, str) or not instruction.strip():
        raise fail("The instruction is empty: type what the robot should do, naming the objects.")
    descs = [[_tokens(d) for d in o.descriptors if _tokens(d)] for o in objects]
    scene_words = {w for ds in descs for d in ds for w in d}
    # "put it on the table - no, sorry, in the basket": the correction is what is meant
    toks = normalise_tokens(_tokens(drop_self_corrections(instruction.lower())), scene_words)
    toks = _read_anaphora(toks, descs)

    # Every descriptor at every position: (start, end) → objects, plural flag.
    found: dict[tuple[int, int], _Span] = {}
    for i, obj_descs in enumerate(descs):
        for d in obj_descs:
            n = len(d)
            for s in range(len(toks) - n + 1):
                if toks[s : s + n - 1] != d[:-1]:
                    continue
                last = toks[s + n - 1]
                if last == d[-1]:
                    plural = False
                elif last in _plural_forms(d[-1]):
                    plural = True
                else:
                    continue
                span = found.setdefault((s, s + n), _Span(s, s + n, [], plural))
                if i not in span.candidates:
                    span.candidates.append(i)
                span.plural = span.plural and plural
    # Longest first; a span overlapping an accepted one is dropped.
    accepted: list[_Span] = []
    taken = np.zeros(len(toks), dtype=bool)
    for span in sorted(found.values(), key=lambda sp: (-sp.length, sp.start)):
        if not taken[span.start : span.end].any():
            taken[span.start : span.end] = True
            accepted.append(span)
    accepted.sort(key=lambda sp: sp.start)

    # Modifiers the scene itself uses: first words of descriptors whose rest is a descriptor too.
    modifiers = set(cfg.modifier_words)
    for obj_descs in descs:
        for d in obj_descs:
            if len(d) > 1 and d[1:] in obj_descs:
                modifiers.add(d[0])
    # A colour standing alone for the one object of that colour ("white on green, stack").
    for k, tok in enumerate(toks):
        if (
            taken[k]
            or tok not in modifiers
            or (k + 1 < len(toks) and (toks[k + 1] in scene_words or is_object_noun(toks[k + 1])))
        ):
            continue
        owners = [i for i, ds in enumerate(descs) if any(len(d) > 1 and d[0] == tok for d in ds)]
        if len(owners) == 1:
            taken[k] = True
            accepted.append(_Span(k, k + 1, owners, False))
    accepted.sort(key=lambda sp: sp.start)
    for span in accepted:
        before = toks[span.start - 1] if span.start > 0 else ""
        if before in modifiers and not taken[span.start - 1]:
            words = " ".join([before, *toks[span.start : span.end]])
            raise fail(f'The instruction names "{words}", but no object in the scene is the {words}.')

    # Resolve spans: unique first, then the ambiguous ones with what the others fixed.
    for span in accepted:
        if len(span.candidates) == 1:
            span.chosen = list(span.candidates)
    fixed = {i for sp in accepted for i in sp.chosen}
    by_start = {sp.start: sp for sp in accepted}
    by_end = {sp.end: sp for sp in accepted}
    for span in accepted:
        if span.chosen:
            continue
        cands = list(span.candidates)
        if span.plural and cfg.plural_selects_all:
            span.chosen = cands
            continue
        owner = _owner_span(span, toks, by_start, by_end)
        if owner is not None and len(owner.candidates) == 1:
            o = objects[owner.candidates[0]]
            parts = [c for c in cands if is_part_of(objects[c], o)]
            owner_mods = set(toks[owner.start : owner.end - 1])
            shared = [c for c in cands if any(set(d[:-1]) & owner_mods for d in descs[c])]
            cands = parts or shared or cands
        if len(cands) > 1:
            rest = [c for c in cands if c not in fixed]
            cands = rest or cands
        if len(cands) > 1:
            words = " ".join(toks[span.start : span.end])
            raise fail(f'"{words}" could mean any of {_listing([objects[c] for c in cands])}: name it more precisely.')
        span.chosen = cands
        fixed.update(cands)

    # A noun phrase headed by the name of a physical thing must ground something; other words
    # ("so that its beads fall", "the way you did", "carefully") are no object references.
    non_object = set(cfg.non_object_words)
    for k, tok in enumerate(toks[: _reason_start(toks)]):
        if tok not in ARTICLES and tok not in POSSESSIVE_DETERMINERS:
            continue
        j = k + 1
        while j < len(toks) and j - k <= 4 and toks[j] not in PHRASE_BOUNDARIES and re.match(r"[a-z0-9]", toks[j]):
            j += 1
        words = toks[k + 1 : j]
        if not words or taken[k + 1 : j].any():
            continue
        nouns = [w for w in words if w not in non_object and is_object_noun(w)]
        if nouns:
            raise fail(f'The instruction names "{" ".join(words)}", which is not in the scene.')

    mentions = [Mention(objects[c].name, sp.start, sp.end) for sp in accepted for c in sp.chosen]
    roles = assign_roles(toks, mentions)
    out: list[Grounding] = []
    seen: set[int] = set()
    named = {c for sp in accepted for c in sp.chosen}
    for span in accepted:
        words = " ".join(toks[span.start : span.end])
        for c in span.chosen:
            if c in seen:
                continue
            seen.add(c)
            out.append(
                Grounding(objects[c].name, words, span.start, role=roles.get(objects[c].name, ""), token_end=span.end)
            )
            if not cfg.include_parts:
                continue
            for p, part in enumerate(objects):
                if p not in named and p not in seen and is_part_of(part, objects[c]):
                    seen.add(p)
                    out.append(Grounding(part.name, words, span.start, implicit=True, token_end=span.end))
    if not out:
        raise fail(f'The instruction "{instruction.strip()}" names no object of the scene.')
    return out


_PRONOUNS = frozenset("you u i we they he she it be".split())


def _read_anaphora(toks: list[str], descs: list[list[list[str]]]) -> list[str]:
    """Words that look like object nouns but are not, and "one" standing for a noun:

    - the modal "can" ("can you…", "so that I can see", "as hard as you can") is no can;
    - "the yellow one" after "the green block" is "the yellow block".
    """
    nouns = {d[-1] for ds in descs for d in ds}
    out = list(toks)
    for i, t in enumerate(out):
        nxt, prev = (out[i + 1] if i + 1 < len(out) else ""), (out[i - 1] if i else "")
        if t == "can" and (nxt in _PRONOUNS or prev in _PRONOUNS):
            out[i] = "could"
        elif t in ("one", "ones") and i:
            last = next((w for w in reversed(out[: i - 1]) if w in nouns), None)
            if last is not None and prev not in ("the", "a", "this", "that"):
                out[i] = last
    return out


def _owner_span(span: _Span, toks: list[str], by_start: dict, by_end: dict) -> _Span | None:
    """The span naming the owner of ``span``: "X of (the) OWNER" or "OWNER's X"."""
    j = span.end
    if j < len(toks) and toks[j] == "of":
        j += 1
        if j < len(toks) and toks[j] in ARTICLES:
            j += 1
        if j in by_start:
            return by_start[j]
    if span.start >= 2 and toks[span.start - 1] == "'s":
        return by_end.get(span.start - 1)
    return None


class GroundingDetector:
    """The offline detector: descriptor grounding plus boxes from the segmentation render.

    Args:
        config: grounding and visibility settings.
    """

    def __init__(self, config: DetectorConfig | None = None) -> None:
        self.config = config or DetectorConfig()

    def detect(self, observation: Observation, instruction: str, objects: Sequence[DescribedObject]) -> list[Box]:
        """Boxes (pixels of ``observation``) of the objects ``instruction`` refers to, in mention order.

        Raises:
            DetectionError: the instruction does not ground (see :func:`ground`), the observation
                has no segmentation, or a grounded object is not visible.
        """
        groundings = ground(instruction, objects, self.config)
        phrases = [_scene_phrase(o) for o in objects]
        if observation.seg is None:
            raise DetectionError(
                "This observation has no segmentation render, which the grounding detector boxes objects "
                "from; use a detector that works on RGB alone (a vision-language model) for real images.",
                phrases,
            )
        by_name = {o.name: o for o in objects}
        boxes: list[Box] = []
        for g in groundings:
            if g.name not in observation.object_names:
                raise DetectionError(
                    f"Object {g.name!r} is not among the observation's segmentation labels "
                    f"({', '.join(observation.object_names)}).",
                    phrases,
                )
            mask = observation.mask(g.name)
            xyxy = box_from_mask(mask) if int(mask.sum()) >= self.config.min_visible_px else None
            if xyxy is None and g.implicit:
                continue  # a fixture's part that was not named may be hidden (a drawer pushed in)
            if xyxy is None:
                raise DetectionError(
                    f'The {_scene_phrase(by_name[g.name])} ("{g.phrase}") is not visible in the camera image: '
                    "it is occluded or out of view.",
                    phrases,
                )
            boxes.append(Box(g.name, xyxy, g.phrase, g.role))
        return boxes


def detect(
    observation: Observation,
    instruction: str,
    objects: Sequence[DescribedObject],
    config: DetectorConfig | None = None,
) -> list[Box]:
    """Boxes of the objects ``instruction`` refers to, with the default :class:`GroundingDetector`."""
    return GroundingDetector(config).detect(observation, instruction, objects)


def detection_points_base(observation: Observation, box: Box, *, use_mask: bool = True) -> np.ndarray:
    """The observed 3D points of a detection, as a robot would get them from its RGB-D camera.

    Pixels inside the box (and, when the observation has segmentation and ``use_mask``, on the
    object's mask) with valid depth are back-projected and moved into the base frame.

    Returns:
        xyz_base: (N, 3) float64 points in the base frame, metres (N may be 0).
    """
    h, w = observation.depth_m.shape
    x0, y0, x1, y1 = (int(round(v)) for v in box.xyxy_px)
    x0, y0, x1, y1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
    sel = np.zeros((h, w), dtype=bool)
    sel[y0:y1, x0:x1] = True
    if use_mask and observation.seg is not None and box.name in observation.object_names:
        sel &= observation.mask(box.name)
    rows, cols = np.nonzero(sel)
    uv = np.stack([cols + 0.5, rows + 0.5], axis=1)
    xyz_cam, valid = observation.points_cam(uv)
    xyz_cam = xyz_cam[valid]
    T = observation.T_base_cam
    return xyz_cam @ T[:3, :3].T + T[:3, 3]
