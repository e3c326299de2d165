"""Long-horizon instructions → ordered single-skill subtasks, grounded in the scene.

The paper plans one skill per instruction; a compound instruction ("put the apple in the
lower drawer") is first decomposed into subtasks, each a skill with its objects, planned in
turn on the state the previous one left. The default :class:`RuleDecomposer` is offline and
grounded in what the robot observes; :class:`~sadiff_core.language.decompose_llm.LLMDecomposer` asks an
OpenAI-compatible endpoint instead (off by default).

Grammar of compound instructions (lower-case words; ``|`` = or, ``[ ]`` = optional)::

    instruction := clause (separator clause)*
    separator   := "then" | "and then" | ", then" | "after that" | "afterwards" | "next" | ";" | "." | " - "
                 | "," | "and"        -- these two only where a verb (below) follows
    clause      := ["first" | "finally" | "next"] verb noun-phrase [preposition noun-phrase]
    verb        := open | pull | slide | swing | lift            -- opening
                 | put | place | store | drop | set | lay | stack | insert | move | transfer | bring
                 | pick | take | grab | carry | stow | return | tuck | file | stick  -- pick and place
                 | pour | push | shove | nudge                   -- pouring, pushing
    noun-phrase := [the] [selector] [colour] noun | it | them   -- "top compartment|section|one": a drawer
    selector    := upper | top | higher | lower | bottom | left | right | front | near | back | far | rear

Asides that ask for nothing and self-corrections are dropped first
(:mod:`~sadiff_core.language.asides`); a step said after the one it must precede ("…, but open
the door before that") and "before doing anything else" are read in execution order; steps
may be numbered ("step 1) …", "first job, …"); a clause with no verb of the grammar and no
object ("good.", "off you go!") is no step; "," and "and" split only after a step ("onto the
plate, could you lift the block" is one), and a pick said again without a destination ("… and
set it down") completes the one before.

Rules:

1. **Selectors are read from the 3D boxes** of the candidates (base frame): "lower drawer" is
   the drawer whose observed points lie lowest; "left" is +y (the robot's left), "front"/"near"
   the smallest x (nearest the robot).
2. **Pronouns** "it"/"them" name the previous clause's object: "open the drawer and put the
   apple in it". "pick up the X and put it in the Y" is one pick-and-place.
3. **What must open first**: a pick-and-place whose destination is a drawer, or a fixture with
   a door or lid, gets an opening subtask before it unless an earlier subtask opens it
   (articulated receptacles are taken to start closed).
4. **Skill**: opening verbs on a part with a slide joint → ``slide_opening``, a hinge →
   ``hinge_opening``; placing verbs → ``pick_place``; "pour" → ``pouring``; "push" → ``pushing``.
   A verb outside the grammar leaves the skill to the flow model's classifier (``skill=None``).

Each subtask carries a single-skill sentence in the suite's phrasing for the flow model and
the names of its objects, which the planner boxes directly (two drawers that share their
descriptors would be ambiguous to the grounding detector).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from sadiff_core.language.asides import drop_asides, drop_polite_frames, drop_self_corrections
from sadiff_core.language.lexicon import is_object_noun
from sadiff_core.language.normalize import normalise, scene_vocabulary
from sadiff_core.perception.detect import ARTICLES, DescribedObject, DetectorConfig, ground, is_part_of

__all__ = [
    "Subtask",
    "DecompositionError",
    "Decomposer",
    "RuleDecomposer",
    "SceneFacts",
    "SELECTORS",
    "split_clauses",
    "subtask_sentence",
    "OPENING_VERBS",
    "PLACING_VERBS",
]

OPENING_VERBS = ("open", "pull", "slide", "swing", "lift", "unlatch")
PLACING_VERBS = (
    "put",
    "place",
    "store",
    "drop",
    "set",
    "lay",
    "stack",
    "insert",
    "move",
    "transfer",
    "bring",
    "pick",
    "take",
    "grab",
    "carry",
    "stow",
    "return",
    "tuck",
    "file",
    "stick",
)
POURING_VERBS = ("pour", "empty", "tip")
PUSHING_VERBS = ("push", "shove", "nudge")
VERBS = OPENING_VERBS + PLACING_VERBS + POURING_VERBS + PUSHING_VERBS
ORDER_WORDS = ("first", "finally", "next", "then", "lastly", "also", "now")
PRONOUNS = ("it", "them")
DEST_PREPOSITIONS = ("in", "into", "inside", "on", "onto", "to", "toward", "towards", "over", "at")

OPENING_SKILL_OF_JOINT = {"slide": "slide_opening", "hinge": "hinge_opening"}
"""Joint kind of a moving part → the skill that opens it."""

SELECTORS: dict[str, tuple[int, float]] = {
    "upper": (2, +1), "top": (2, +1), "higher": (2, +1), "topmost": (2, +1),
    "lower": (2, -1), "bottom": (2, -1), "lowest": (2, -1), "bottommost": (2, -1),
    "left": (1, +1), "leftmost": (1, +1), "right": (1, -1), "rightmost": (1, -1),
    "front": (0, -1), "near": (0, -1), "nearer": (0, -1), "nearest": (0, -1), "closer": (0, -1),
    "back": (0, +1), "far": (0, +1), "farther": (0, +1), "rear": (0, +1), "farthest": (0, +1),
}  # fmt: skip
"""Selector word → (base-frame axis, sign): the candidate with the largest sign·centre wins."""

_SPLIT_ALWAYS = re.compile(
    r"\s*(?:;|[.?!](?:\s|$)|,?\s*\band then\b|,?\s*\bthen\b|,?\s*\bafter that\b,?|"
    r",?\s*\bafterwards\b,?"
    # "…, and once it's open, place …": a condition that only orders the steps
    r"|,?\s*(?:and\s+)?(?:once|when|after)\s+(?:it|that|the \w+)\s*(?:'\s*s|is|has been)"
    r"(?:\s+(?:open|opened|done)\b\s*,?|\s*,)"
    r"|\s-+\s|:\s)\s*"  # "stow the can in the top drawer - you'll need to open it first"
)
_TOKEN = re.compile(r"[a-z0-9]+(?:-[a-z0-9]+)*|'s\b|[^\sa-z0-9]")


class DecompositionError(ValueError):
    """A compound instruction the decomposer cannot turn into subtasks; the message says why."""


@dataclass(frozen=True)
class Subtask:
    """One skill of a decomposed instruction.

    Attributes:
        skill: the suite's skill, or None to leave it to the flow model's classifier.
        target: name of the object the skill moves (a drawer, a door, an item).
        reference: name of its other object ("" for none): the fixture of a part, the destination.
        instruction: a single-skill sentence in the suite's phrasing, for the flow model.
        clause: the words of the compound instruction it came from ("" for an inserted step).
        why: how it arose ("as written", "the lower drawer must be open first").
    """

    skill: str | None
    target: str
    reference: str
    instruction: str
    clause: str = ""
    why: str = "as written"

    def to_dict(self) -> dict:
        return {
            "skill": self.skill,
            "target": self.target,
            "reference": self.reference,
            "instruction": self.instruction,
            "clause": self.clause,
            "why": self.why,
        }


@dataclass(frozen=True)
class SceneFacts:
    """What a decomposer knows of the scene beyond the objects' names.

    Attributes:
        extents_m: name → (lo (3,), hi (3,)) corners of each visible object's observed 3D box,
            base frame, metres (from the RGB-D frame).
        joint_kinds: name → "slide" | "hinge" for every moving part.
    """

    extents_m: Mapping[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    joint_kinds: Mapping[str, str] = field(default_factory=dict)

    @classmethod
    def from_observation(
        cls, observation, joint_kinds: Mapping[str, str] | None = None, trim_frac: float = 0.02
    ) -> "SceneFacts":
        """The observed 3D box of every object of a segmented observation (depth points on its
        mask, ``trim_frac`` trimmed at each end per axis)."""
        from sadiff_core.perception.boxes import boxes_from_segmentation
        from sadiff_core.perception.detect import detection_points_base

        extents = {}
        for name, box in boxes_from_segmentation(observation).items():
            pts = detection_points_base(observation, box)
            if len(pts) >= 10:
                lo, hi = np.quantile(pts, [trim_frac, 1.0 - trim_frac], axis=0)
                extents[name] = (lo, hi)
            elif len(pts):
                extents[name] = (pts.min(0), pts.max(0))
        return cls(extents, dict(joint_kinds or {}))

    def centre(self, name: str) -> np.ndarray | None:
        e = self.extents_m.get(name)
        return None if e is None else (np.asarray(e[0]) + np.asarray(e[1])) / 2.0


class Decomposer(Protocol):
    """Anything that turns an instruction into subtasks (:class:`RuleDecomposer`, an LLM)."""

    def decompose(self, instruction: str, objects: Sequence[DescribedObject], facts: SceneFacts) -> list[Subtask]: ...


def _tokens(text: str) -> list[str]:
    return _TOKEN.findall(text.lower().replace("\u2019", "'"))


_POLITE = frozenset(
    "please can could would you u kindly also now ' ll will have need needs to must should thank thanks cheers".split()
)
_PURPOSE = re.compile(r"\s+(?:so that|so|because|since|as|in order to|otherwise)\s+(?!far\b).*$")
_ARROW_STEP = re.compile(r"\s*(?:->|=>|→)\s*(?=(?:" + "|".join(VERBS) + r")\b)")  # "open the door -> place the block …"
_NUMBERED = re.compile(
    r"(?<=\s)(?:(?:step|stage|task|job)\s*)?\(?\d+\s*[).:]\s*"  # "1) open the drawer 2) …", "step 1: …"
    r"|(?<=\s)(?:first|second|third|next|last|final) (?:job|step|task|thing)\s*[,:]\s*"  # "first job, …"
)
_BEFORE = re.compile(r"^(?:before|prior to)\s+(?:you\s+)?")
_FIRST = re.compile(r"\b(?:before|prior to) (?:doing |you do )?anything(?: else)?\b,?")  # "first"
_BEFORE_THAT = re.compile(r"^(?:but\s+)?(?P<step>.+?),?\s+(?:before that|beforehand|before doing (?:that|so|it))$")
# "the top compartment", "the lower one": the word for a drawer where the scene has several
_DRAWER_WORDS = re.compile(r"\b(?P<sel>" + "|".join(SELECTORS) + r")\s+(?:compartment|section|shelf|one)s?\b")


def _lemma(word: str) -> str:
    """A verb's base form for the grammar's verbs ("putting" → "put", "placing" → "place",
    "opened" → "open", "placed" → "place")."""
    if word in VERBS or len(word) < 5 or not word.endswith(("ing", "ed")):
        return word
    stem = word[:-3] if word.endswith("ing") else word[:-2]
    for cand in (stem, stem + "e", stem[:-1]):
        if cand in VERBS:
            return cand
    return word


def _before_last(clauses: list[str]) -> list[str]:
    """ "before you put X on Y, open the door": the "before" clause comes after the next one
    (a "before" clause without its comma is split where an opening verb follows a placing
    one, or the other way round)."""
    out = []
    for c in clauses:
        toks = c.split()
        verbs = [i for i, t in enumerate(toks) if _lemma(t) in VERBS]
        opening = [_lemma(toks[i]) in OPENING_VERBS for i in verbs]
        cut = next((verbs[k] for k in range(1, len(verbs)) if opening[k] != opening[0]), None)
        if _BEFORE.match(c) and cut is not None:
            out += [" ".join(toks[:cut]), " ".join(toks[cut:])]
        else:
            out.append(c)
    i = 0
    while i < len(out) - 1:
        if _BEFORE.match(out[i]):
            out[i], out[i + 1] = out[i + 1], _BEFORE.sub("", out[i])
            i += 2
        else:
            i += 1
    # "put the block on the plate, but open the door before that": the step goes first
    for i in range(1, len(out)):
        m = _BEFORE_THAT.match(out[i])
        if m:
            out[i - 1], out[i] = m["step"], out[i - 1]
    return out


def split_clauses(instruction: str, scene_words: frozenset[str] = frozenset()) -> list[str]:
    """The clauses of ``instruction`` by the grammar's separators: "and" and "," only before a
    verb, or before a verbless placement that starts with a scene word and names where it goes
    ("open the top drawer, the green apple in"; ``scene_words``: the objects' words)."""
    parts = [p for p in _SPLIT_ALWAYS.split(instruction.strip().lower()) if p and p.strip(" ,")]
    out: list[str] = []
    for part in parts:
        toks = part.replace(",", " , ").split()
        start = 0
        for i, tok in enumerate(toks):
            if tok in ("and", ",") and i + 1 < len(toks):
                nxt = next((t for t in toks[i + 1 :] if t not in ORDER_WORDS and t not in _POLITE and t != "but"), "")
                rest = toks[i + 1 :]
                rest = rest[: rest.index(",")] if "," in rest else rest
                placement = (
                    next((t for t in rest if t not in ARTICLES), "") in scene_words
                    and not any(_lemma(t) in VERBS for t in rest)
                    and any(t in DEST_PREPOSITIONS for t in rest)
                )
                # not after a destination said first: "onto the plate, could you lift the block" is one step
                fronted = toks[start] in DEST_PREPOSITIONS and not any(_lemma(t) in VERBS for t in toks[start:i])
                if (_lemma(nxt) in VERBS or placement) and i > start and not fronted:
                    out.append(" ".join(toks[start:i]))
                    start = i + 1
        out.append(" ".join(toks[start:]))
    return [" ".join(t for t in c.replace(" , ", ", ").split() if t != ",").strip(" ,") for c in out if c.strip(" ,")]


class _Alias:
    """An object seen through extra descriptors ("lower drawer"); everything else forwarded."""

    def __init__(self, obj: DescribedObject, extra: tuple[str, ...]) -> None:
        self._obj = obj
        self.descriptors = tuple(extra) + tuple(obj.descriptors)

    def __getattr__(self, item):
        return getattr(self._obj, item)


@dataclass(frozen=True)
class RuleDecomposer:
    """The offline decomposer of the grammar above (see the module docstring).

    Attributes:
        detector: the grounding rules clauses are read with.
        max_subtasks: longest decomposition accepted.
    """

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    max_subtasks: int = 8

    def decompose(
        self, instruction: str, objects: Sequence[DescribedObject], facts: SceneFacts | None = None
    ) -> list[Subtask]:
        """Subtasks of ``instruction`` in execution order.

        Raises:
            DecompositionError: a clause without a verb the grammar knows and without objects,
                an ambiguous selector, or too many subtasks.
            DetectionError: a clause names something the scene lacks (its message lists the scene).
        """
        facts = facts or SceneFacts()
        if not isinstance(instruction, str) or not instruction.strip():
            raise DecompositionError("the instruction is empty: say what the robot should do")
        objects = list(objects)
        by_name = {o.name: o for o in objects}
        vocab = scene_vocabulary(objects)
        text = normalise(_ARROW_STEP.sub(" then ", instruction.lower()), vocab)
        text = _FIRST.sub("first", drop_asides(drop_polite_frames(drop_self_corrections(text)), vocab))
        drawers = [
            n for n in facts.joint_kinds if n in by_name and "drawer" in _tokens(" ".join(by_name[n].descriptors))
        ]
        if len(drawers) > 1:
            text = _DRAWER_WORDS.sub(r"\g<sel> drawer", text)
        text = _NUMBERED.sub(" then ", " " + text + " ")
        clauses = [
            c
            for c in _before_last(split_clauses(text, vocab))
            if any(t not in ORDER_WORDS and t not in _POLITE and t.isalpha() for t in _tokens(c))
        ]
        clauses = [_PURPOSE.sub("", c) for c in clauses]  # "…, so it is out of the way": no step
        # "good.", "off you go!", "let's do it in order:": no verb of the grammar and no object
        clauses = [c for c in clauses if any(_lemma(t) in VERBS or t in vocab or is_object_noun(t) for t in _tokens(c))]
        if not clauses:
            raise DecompositionError(
                f'"{instruction.strip()}" names no step: no verb the grammar knows and no object of the scene'
            )
        subtasks: list[Subtask] = []
        opened: set[str] = set()
        previous: str = ""
        said: dict[str, str] = {}  # name → the selector phrase that picked it ("lower drawer")
        pending_pick: str | None = None  # the clause "pick up the X", awaiting "… it …"
        last_opened = ""  # the part the last opening step opened ("…, the apple in")
        last_openable = ""  # the last part named or opened (what "open it" means)
        for clause in clauses:
            toks = _tokens(clause)
            if pending_pick is not None and any(t in PRONOUNS for t in toks):
                clause = f"{pending_pick} and {clause}"
                toks = _tokens(clause)
                subtasks.pop()  # the pick-up is merged into this pick-and-place
            pending_pick = None
            verb = next((_lemma(t) for t in toks if _lemma(t) in VERBS), "")
            # "…, you'll need to open it first": "it" is what opens, not the item carried
            referent = last_openable if verb in OPENING_VERBS and last_openable else previous
            text = self._resolve_pronouns(clause, toks, referent, by_name, said)
            selected = self._selectors(text, objects, facts)
            said.update(selected)
            aliases = [_Alias(o, (selected[o.name],)) if o.name in selected else o for o in objects]
            groundings = ground(text, aliases, self.detector)
            named = [g for g in groundings if not g.implicit]
            step = self._clause_subtask(clause, text, verb, groundings, named, by_name, facts, said, last_opened)
            if step.skill == "pick_place" and not step.reference and verb in ("pick", "take", "grab"):
                pending_pick = clause
            if (
                subtasks
                and step.target == subtasks[-1].target
                and step.skill == "pick_place"
                and not step.reference
                and subtasks[-1].skill in ("pick_place", None)
                and subtasks[-1].target not in facts.joint_kinds
            ):
                continue  # "lift the block onto the plate and set it down": one move said in two parts
            for pre in self._prerequisites(step, objects, by_name, facts, opened, said):
                subtasks.append(pre)
                opened.add(pre.target)
                last_openable = pre.target
            if step.skill in OPENING_SKILL_OF_JOINT.values():
                if step.target in opened:  # said again ("… open it first"): opened already
                    continue
                opened.add(step.target)
                last_opened = last_openable = step.target
            elif step.reference and step.reference in facts.joint_kinds:
                last_openable = step.reference
            subtasks.append(step)
            previous = step.target
            if len(subtasks) > self.max_subtasks:
                raise DecompositionError(f"the instruction makes more than {self.max_subtasks} subtasks; split it up")
        return subtasks

    # ------------------------------------------------------------ pieces
    @staticmethod
    def _resolve_pronouns(clause: str, toks: list[str], previous: str, by_name: dict, said: dict) -> str:
        if not any(t in PRONOUNS for t in toks):
            return clause
        if not previous:
            raise DecompositionError(f'"{clause}": "it" has nothing to refer to; name the object')
        phrase = _phrase(by_name, said, previous)
        return " ".join(f"the {phrase}" if t in PRONOUNS else t for t in clause.split())

    @staticmethod
    def _selectors(text: str, objects: list, facts: SceneFacts) -> dict[str, str]:
        """name → "<selector> <noun>" for each object a selector of ``text`` picks among
        candidates sharing the noun, by their observed 3D boxes."""
        toks = _tokens(text)
        extra: dict[str, str] = {}
        for i, sel in enumerate(toks):
            if sel not in SELECTORS or i + 1 >= len(toks):
                continue
            for j in (i + 1, i + 2):  # "lower drawer", "lower white drawer"
                if j >= len(toks):
                    break
                words = toks[i + 1 : j + 1]
                cands = [o for o in objects if any(_tokens(d) == words for d in o.descriptors)]
                if len(cands) < 2:
                    continue
                seen = [o for o in cands if facts.centre(o.name) is not None]
                if not seen:
                    raise DecompositionError(
                        f'"{sel} {" ".join(words)}": none of the {len(cands)} candidates is '
                        "observed in 3D, so which one is meant cannot be read from the scene"
                    )
                axis, sign = SELECTORS[sel]
                score = [sign * facts.centre(o.name)[axis] for o in seen]
                order = np.argsort(score)[::-1]
                if len(seen) > 1 and score[order[0]] - score[order[1]] < 0.01:
                    raise DecompositionError(
                        f'"{sel} {" ".join(words)}": {seen[order[0]].name} and '
                        f"{seen[order[1]].name} are level within 1 cm; name it otherwise"
                    )
                extra[seen[order[0]].name] = f"{sel} {' '.join(words)}"
                break
        return extra

    def _clause_subtask(self, clause, text, verb, groundings, named, by_name, facts, said, last_opened="") -> Subtask:
        # the part named first: "the cabinet's top drawer" implies both drawers, names the top one
        ranked = sorted(groundings, key=lambda g: (g.implicit, g.role != "target"))
        moving = [g.name for g in ranked if g.name in facts.joint_kinds]
        toks = _tokens(text)
        if verb in OPENING_VERBS and (moving or "open" in toks or "out" in toks):
            if not moving:
                raise DecompositionError(f'"{clause}": nothing it names opens (no drawer, door or lid)')
            part = moving[0]
            fixture = _fixture_of(by_name[part], by_name.values())
            return Subtask(
                OPENING_SKILL_OF_JOINT.get(facts.joint_kinds[part]),
                part,
                fixture,
                _open_sentence(by_name, said, part, fixture),
                clause,
            )
        if not named:
            raise DecompositionError(f'"{clause}" names no object')
        role = {g.name: g.role for g in named}
        target = next((g.name for g in named if role[g.name] == "target"), named[0].name)
        dest = next((g.name for g in named if role[g.name] == "reference"), "")
        if not dest:
            for g in named:
                k = g.token_start
                if g.name != target and any(w in DEST_PREPOSITIONS for w in toks[max(0, k - 3) : k]):
                    dest = g.name
                    break
        if not dest and len(named) > 1:
            dest = next(g.name for g in named if g.name != target)
        if (
            not dest
            and toks
            and (toks[-1] in ("in", "inside", "into", "on", "onto") or "there" in toks)
            and last_opened
        ):
            dest = last_opened  # "open the top drawer, the apple in", "… and stick the apple in there"
        # "in the black cabinet, top drawer": the part named of the fixture named is where it goes
        dest = next((g.name for g in named if dest and is_part_of(by_name[g.name], by_name[dest])), dest)
        prep = next((w for w in toks if w in ("in", "into", "inside", "on", "onto")), "in")
        prep = {"into": "in", "inside": "in", "onto": "on"}.get(prep, prep)
        skill = (
            "pouring"
            if verb in POURING_VERBS
            else "pushing"
            if verb in PUSHING_VERBS
            else "pick_place"
            if verb in PLACING_VERBS or (not verb and dest)
            else None
        )
        if skill == "pushing" and dest in facts.joint_kinds:
            skill = "pick_place"  # "shove the apple in the top drawer": nothing slides into a drawer
        if skill is not None:
            return Subtask(
                skill, target, dest, subtask_sentence(skill, target, dest, by_name.values(), said, prep), clause
            )
        # A verb outside the grammar: the classifier reads the clause as written.
        return Subtask(None, target, dest, text, clause)

    @staticmethod
    def _prerequisites(
        step: Subtask, objects: list, by_name: dict, facts: SceneFacts, opened: set[str], said: dict
    ) -> list[Subtask]:
        """An opening step before placing into a closed drawer or a fixture with a door or lid."""
        if step.skill != "pick_place" or not step.reference:
            return []
        ref = by_name[step.reference]
        if step.reference in facts.joint_kinds:  # the destination is itself a drawer
            part, fixture = step.reference, _fixture_of(ref, objects)
        else:
            parts = [o.name for o in objects if is_part_of(o, ref) and o.name in facts.joint_kinds]
            if not parts:
                return []
            if len(parts) > 1:
                raise DecompositionError(
                    f"the {ref.descriptors[0]} has {len(parts)} moving parts; say which to "
                    "put it in (e.g. the upper drawer)"
                )
            part, fixture = parts[0], step.reference
        if part in opened:
            return []
        kind = OPENING_SKILL_OF_JOINT.get(facts.joint_kinds[part])
        why = f"the {_phrase(by_name, said, part)} must be open before anything goes in"
        return [Subtask(kind, part, fixture, _open_sentence(by_name, said, part, fixture), "", why)]


def subtask_sentence(
    skill: str | None,
    target: str,
    reference: str,
    objects: Sequence[DescribedObject],
    said: Mapping[str, str] | None = None,
    prep: str | None = None,
) -> str:
    """The suite's single-skill phrasing of a subtask ("open the drawer of the white cabinet",
    "put the red apple in the lower drawer"), naming objects as :func:`_phrase` does.

    Args:
        prep: "in" / "on" for a placement (None: "on" for flat destinations, else "in").
    """
    by_name = {o.name: o for o in objects}
    said = dict(said or {})
    if skill in OPENING_SKILL_OF_JOINT.values():
        return _open_sentence(by_name, said, target, reference)
    t = _phrase(by_name, said, target)
    r = _phrase(by_name, said, reference) if reference else ""
    if skill == "pouring":
        return f"pour the beads from the {t} into the {r}" if r else f"pour out the {t}"
    if skill == "pushing":
        return f"push the {t} to the {r}" if r else f"push the {t}"
    if skill == "pick_place" or skill is None:
        if not r:
            return f"pick up the {t}"
        if prep is None:
            flat = any(w in ("plate", "tray", "table", "block", "cube", "book", "board") for w in _tokens(r))
            prep = "on" if flat else "in"
        return f"put the {t} {prep} the {r}"
    raise DecompositionError(f"unknown skill {skill!r}")


def _open_sentence(by_name: dict, said: Mapping[str, str], part: str, fixture: str) -> str:
    p = _phrase(by_name, said, part)
    return f"open the {p} of the {_phrase(by_name, said, fixture)}" if fixture else f"open the {p}"


def _fixture_of(part: DescribedObject, objects) -> str:
    """Name of the fixture ``part`` belongs to ("" for none)."""
    return next((o.name for o in objects if is_part_of(part, o)), "")


def _phrase(by_name: dict, said: dict, name: str) -> str:
    """How a subtask sentence names ``name``: its most specific descriptor when no other object
    shares it ("red block"), else the selector phrase that picked it ("lower drawer")."""
    o = by_name[name]
    own = o.descriptors[0] if o.descriptors else name
    shared = any(own in x.descriptors for x in by_name.values() if x is not o)
    return said.get(name, own) if shared else own
