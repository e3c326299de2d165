"""The paraphrase generator: many ways of asking for each skill, for training, never for scoring.

The suite's tasks have four or five templates each; a classifier fitted on them learns the
templates, not the language (an everyday "lift the block and drop it in the basket" read as
pushing). This generator writes requests as operators do: verb synonyms, clause structures
and word orders (destination first, goal first, "so that…", "without…"), requests and polite
questions, dropped articles, colour-less references, typos. Its grammar is written from
general usage; the language benchmark's TEST families (``sadiff_core/eval/language_set``,
written by other hands) were never read to write it.

Each frame yields ``(text, skill, explicit)``: ``explicit`` is False for a wording that does
not say which way a part opens ("open the cabinet's door"), whose skill the scene decides.
:func:`out_of_scope` writes requests no skill does (other verbs, questions, vague, impossible
and destructive requests, chit-chat), for the scope model.
"""

from __future__ import annotations

import string
from collections.abc import Iterator

import numpy as np

__all__ = ["FRAMES", "NEUTRAL_AMONG", "generate", "label_for", "out_of_scope", "surface"]

# Moves that say where an object goes but not how ("move the puck to the target", "put the block
# on the plate"): they may mean picking-and-placing or pushing, and the scene decides (a flat
# marker is pushed onto; a plate, a basket, a box is placed on or in). Both skills list them as
# not explicit, so the words alone stay even between the two.
_NEUTRAL_MOVES = [
    "[move|bring|relocate|shift|get|take] the {O} [over to|to|onto|over onto|on to] the {D}",
    "[put|place|set|get|leave] the {O} [on|onto|on top of] the {D}",
    "[i want|i need|i'd like] the {O} on the {D}",
    "the {O} [should go|goes|belongs|needs to go|has to go] [on|onto|to] the {D}",
    "[onto|on|to] the {D}, [put|place|set|move|get] the {O}",
    "{O} [to|onto|->] {D}",
    "[get|send|take] the {O} over to the {D}",
    "[reposition|relocate|move] the {O} so that it [is on|sits on|ends up on] the {D}",
]
NEUTRAL_AMONG = {
    "pick_place": ("pick_place", "pushing"),
    "pushing": ("pick_place", "pushing"),
    "slide_opening": ("slide_opening", "hinge_opening"),
    "hinge_opening": ("slide_opening", "hinge_opening"),
}
"""A frame that is not explicit may mean any skill of its group: the scene's, where the scene's
skill is one of them (see :func:`label_for`)."""

# Frames: {O} the moving object, {D} its destination, {P} a part, {F} its fixture; [a|b] picks one.
FRAMES: dict[str, list[tuple[str, bool]]] = {
    "pick_place": [
        (f, True)
        for f in [
            "[put|place|set|lay|drop|deposit|leave|stick|plonk] the {O} [in|into|inside] the {D}",
            "[drop|deposit|stick|plonk|lay|lower] the {O} [on|onto|on top of] the {D}",
            "[pick up|grab|grasp|take|lift|get|seize] the {O} and [put|place|set|drop|lay|leave] it [on|onto|in|into] the {D}",
            "[lift|raise|pick up] the {O} and [carry|move|bring|take] it [over to|to|across to] the {D}",
            "[transfer|carry] the {O} [over to|to|into|onto] the {D}",
            "[move|bring|take] the {O} into the {D}",
            "[grab|take|pick up] the {O}, then [drop|put|place|set] it [in|on|into|onto] the {D}",
            "[i want|i need|i'd like] the {O} [in|inside] the {D}",
            "the {O} [should go|goes|belongs|needs to go] [in|into|inside] the {D}",
            "[in|into] the {D}, [put|place|drop|set] the {O}",
            "[onto|on] the {D}, [drop|lower|lift] the {O}",
            "[load|pack|stow|stash|tuck|store|put away] the {O} [into|in|inside] the {D}",
            "pick the {O} up and [set|put] it down [on|in] the {D}",
            "get the {O} [into|in|inside] the {D}",
            "[hand|deliver|give] the {O} to the {D}",
            "lift the {O} off the table and [place|drop|put] it [in|on] the {D}",
            "{O} into {D}",
            "[stack|pile|perch|balance] the {O} [on|onto|on top of] the {D}",
            "[pop|stick|chuck|plop] the {O} [in|into|on|onto] the {D}",
            "[lift|raise] the {O} and [lower|set] it [into|onto|on|in] the {D}",
            "[carry|lift] the {O} over [to|onto] the {D} and [set|put] it down",
        ]
    ]
    + [(f, False) for f in _NEUTRAL_MOVES],
    "pouring": [
        (f, True)
        for f in [
            "pour the [beads|contents|balls|little balls|stuff] [from|in|out of] the {O} into the {D}",
            "[pour|tip|empty|dump|decant] the {O} [into|in|over|onto] the {D}",
            "[tip|tilt|turn|upend] the {O} over the {D} [so that|so|until] the beads [fall|drop|go] in",
            "[empty|pour out|tip out|dump out] the {O}'s [beads|contents] into the {D}",
            "[fill|load] the {D} with the [beads|contents] [of|from] the {O}",
            "[transfer|move|get] the beads [from|in] the {O} [into|to] the {D}",
            "[transfer|move|empty|tip|get] the contents of the {O} [into|to|over to|onto] the {D}",
            "[transfer|move|tip] [what is|what's|everything] in the {O} [into|to|over to] the {D}",
            "pour [what is|what's|everything] in the {O} into the {D}",
            "[pour|empty] the {O} out [into|over] the {D}",
            "[i want|i need] the beads [from|in] the {O} [in|inside] the {D}",
            "into the {D}, [pour|empty|tip] the {O}",
            "[pour|tip] the {O}'s beads [into|in] the {D}",
            "{O} pour into {D}",
        ]
    ],
    "pushing": [
        (f, True)
        for f in [
            "[push|shove|nudge|slide|scoot|drag] the {O} [to|onto|over to|towards|toward|across to|on to] the {D}",
            "[push|slide|nudge|shove] the {O} along the table [to|onto|until it reaches] the {D}",
            "[push|slide|shove] the {O} until it [is on|covers|sits on|reaches|rests on] the {D}",
            "[slide|push|move|shift] the {O} [onto|to] the {D} without [lifting|picking up|raising] it",
            "[move|get|bring|shift|put] the {O} [onto|to] the {D} without [lifting it|picking it up|raising it|taking it off the table]",
            "[move|get|shift] the {O} [onto|to] the {D} by [pushing|nudging|shoving] it",
            "[give|use] the {O} a [push|shove|nudge] [onto|towards|to] the {D}",
            "[push|slide] the {O} [so that|so] it [ends up|lands|sits|stops] on the {D}",
            "keep the {O} on the table and [push|slide] it to the {D}",
            "the {O} needs to be [pushed|slid|shoved] [onto|to] the {D}",
            "[i want|i need] the {O} [pushed|slid|shoved] onto the {D}",
            "[onto|to] the {D}, [push|slide|nudge] the {O}",
            "[sweep|scoot|skid] the {O} [over|across] to the {D}",
            "[translate|glide|skate|scoot] the {O} along the [table|tabletop|surface] [to|onto|until it is on] the {D}",
            "{O} push [to|onto] {D}",
            # Sliding a thing along the surface in contact: also how a sponge is rubbed over a mark.
            "[rub|scrub|wipe|sweep|mop|scour] the {D} with the {O}",
            "use the {O} to [rub|scrub|wipe|sweep|mop] [over|across|up] the {D}",
            "[rub|drag|sweep|scrub] the {O} [over|across|along] the {D}",
            "[clean|wipe|scrub|rub] the {D} [off the table|off|up|away] [with|using] the {O}",
            "[clean up|wipe up|mop up|scrub off|wipe off|clean off] the {D} [with|using] the {O}",
            "[take|grab] the {O} and [wipe|rub|scrub|clean] [up|off|away|over] the {D}",
        ]
    ]
    + [(f, False) for f in _NEUTRAL_MOVES],
    "slide_opening": [
        (f, True)
        for f in [
            "[pull out|draw out|slide out|yank out|slide open] the {P} of the {F}",
            "[pull|slide|draw|yank] the {F}'s {P} [out|aside|sideways]",
            "slide the {F}'s {P} open",
            "[slide|push] the {P} of the {F} [aside|sideways|open|to the side|along]",
            "open the {F}'s sliding {P}",
            "[pull|slide] the {P} out of the {F}",
            "slide open the {F}'s {P}",
            "[i want|i need] the {P} of the {F} [pulled out|slid open|slid aside]",
            "the {F}'s {P} [needs to be|should be] [pulled out|slid open]",
            "slide the {P} [open|aside] [along its rail|on its track|on its runners]",
            "[glide|roll|run|ease|draw] the {P} [open|out|back|aside]",
            "[extend|pull out|draw out] the {F}'s {P}",
            "[slide|shift|push|move] the {F}'s {P} [across|over|to one side|sideways|along]",
        ]
    ]
    + [
        (f, False)
        for f in [
            "open the {P} of the {F}",
            "open the {F}'s {P}",
            "[open up|get open|open] the {F}'s {P}",
            "[can you|please] open the {P} of the {F}",
            "[i need|i want|make|get|have] the {P} of the {F} [open|opened|to be open]",
            "the {F}'s {P} [should be|needs to be|must be] open",
        ]
    ],
    "hinge_opening": [
        (f, True)
        for f in [
            "[swing|flip|lift|raise|pop] open the {P} of the {F}",
            "[swing|flip|lift|raise|tilt] the {F}'s {P} [open|up|back]",
            "[lift|raise|flip up|prop up] the {P} of the {F}",
            "[swing|pull] the {P} of the {F} open on its [hinge|hinges]",
            "[swing|rotate|turn] the {F}'s {P} [open|outwards|out] on its hinge",
            "open the hinged {P} of the {F}",
            "[pivot|tip|fold|hinge|crack|prise] the {P} [open|back|up]",
            "[pivot|swivel|swing] the {F}'s {P} [open|round|around|outwards]",
            "[i want|i need] the {F}'s {P} [swung open|lifted|flipped open]",
            "the {P} of the {F} should [swing|be swung|be lifted] open",
        ]
    ]
    + [
        (f, False)
        for f in [
            "open the {F}",
            "open the {P} of the {F}",
            "open the {F}'s {P}",
            "[open up|get open] the {F}",
            "pull the {F}'s {P} open",
            "[i need|i want|make|get|have] the {P} of the {F} [open|opened|to be open]",
            "the {F}'s {P} [should be|needs to be|must be] open",
            "open the {F}",
        ]
    ],
}

_OUT_OF_SCOPE = [
    "[look at|point at|point to|stare at|watch|inspect|examine|observe] the {O}",
    "[touch|tap|poke|pat|stroke] the {O}",
    "[shake|spin|rotate|twist|wiggle|wave] the {O}",
    "[throw|toss|fling|hurl] the {O} [at|across|against] the {D}",
    "[smash|break|crush|destroy|wreck|shatter|dent] the {O}",
    "[smash|bash|slam] the {O} [into|against] the {D}",
    "[hide|conceal|bury] the {O}",
    "[smell|sniff|lick|taste|eat|bite] the {O}",
    "[count|weigh|measure] the {O}",
    "[paint|colour|draw on|decorate] the {O}",
    "[close|shut|lock|latch|seal] the {P} of the {F}",
    "[close|shut|lock] the {F}",
    "[squeeze|squash|fold|bend] the {O}",
    "[turn on|switch on|heat|warm up|cool|microwave] the {O}",
    "[hand|give|pass|bring] me the {O}",
    "[describe|name|photograph|take a picture of|film] the {O}",
    "[kick|punch|hit|knock over|tip over] the {O}",
    "[knock|sweep|throw] everything off the table",
    "[remove|rip|tear|break] the {P} off the {F}",
    "[wash|rinse] the {O}",
    "[is|are] the {O} [open|empty|full|clean|red|heavy]",
    "[what|which|where] [is|colour is|is the] the {O}",
    "how many [things|objects|items] are on the table",
    "[what is|what's] in the {D}",
    "[do something|play|mess around] with the {O}",
    "[tidy up|clean up|sort out|organise] the table",
    "[help me|help|assist me]",
    "make [it|the table|the {O}] [look nice|pretty|better]",
    "[hello|hi there|good morning|hey]",
    "[thanks|thank you|good job|well done|nice work]",
    "[stop|wait|pause|hold on|cancel]",
    "[fly|dance|sing|jump|sleep]",
    "put the table [in|into|on] the {O}",
    "[balance|juggle] the {O} on the {D}",
    "[cut|slice|burn|melt] the {O}",
    "[fill|drown] the {D} with water",
    "[reverse|undo] what you just did",
    "[move|go] to the [left|right|corner|home position]",
    "[wrench|yank|snap|break|pull] the {P} off [its hinges|its track|the {F}]",
    "[push|pull|slide|swing|bang] the {P} [closed|shut]",
    "make sure the {P} [is|stays] [shut|closed]",
    "[keep|leave] the {P} [shut|closed]",
    "[shrink|enlarge|stretch|inflate|flatten] the {O}",
    "[take care of|deal with|see to|fix|have a go at|sort out] the {O}",
    "sort out the {O} and the {D}",
    "which is [heavier|bigger|older|nicer], the {O} or the {D}",
]

# Purpose and manner clauses that say nothing about the skill (so the words do not decide it).
_CLAUSES = [
    ", so that i can see inside",
    " so i can reach in",
    " all the way",
    " a little",
    " slowly and carefully",
    " without knocking anything over",
    ", when you are ready",
    " for me please",
    " so it is out of the way",
    ", which is on the table",
    " right now",
    " as far as it goes",
    " gently, it is fragile",
    ", if possible",
    " so that i can use it",
    ", the one in front of you",
    " using your gripper",
    " with the robot arm",
    " so the table looks [tidy|neat|organised|organized]",
    ", it is in the way",
]
_POLITE_PRE = [
    "",
    "",
    "",
    "please ",
    "could you ",
    "can you ",
    "would you ",
    "robot, ",
    "ok ",
    "now ",
    "hey, ",
    "i'd like you to ",
    "go ahead and ",
    "kindly ",
    "could you please ",
    "please can you ",
    "is it possible to ",
    "are you able to ",
]
_POLITE_POST = [
    "",
    "",
    "",
    " please",
    ", thanks",
    " for me",
    " now",
    " carefully",
    "?",
    ".",
    "!",
    ", thank you",
    " gently",
    " if you can",
]


def _expand(frame: str, rng: np.random.Generator) -> str:
    out, i = [], 0
    while i < len(frame):
        if frame[i] == "[":
            j = frame.index("]", i)
            opts = frame[i + 1 : j].split("|")
            out.append(opts[int(rng.integers(len(opts)))])
            i = j + 1
        else:
            out.append(frame[i])
            i += 1
    return "".join(out)


def _typo(word: str, rng: np.random.Generator) -> str:
    if len(word) < 4 or not word.isalpha():
        return word
    i = int(rng.integers(1, len(word) - 1))
    op = int(rng.integers(3))
    if op == 0:  # swap two letters
        return word[:i] + word[i + 1] + word[i] + word[i + 2 :]
    if op == 1:  # drop one
        return word[:i] + word[i + 1 :]
    return word[:i] + word[i] + word[i:]  # double one


def surface(text: str, rng: np.random.Generator, *, typo_p: float = 0.15, article_p: float = 0.1) -> str:
    """Operator surface on a request: politeness, a question form, a dropped article, a typo."""
    pre = _POLITE_PRE[int(rng.integers(len(_POLITE_PRE)))]
    post = _POLITE_POST[int(rng.integers(len(_POLITE_POST)))]
    if pre.startswith(("can", "could", "would", "is it", "are you")) and rng.random() < 0.6:
        post = "?"
    if rng.random() < 0.25:
        text += _expand(_CLAUSES[int(rng.integers(len(_CLAUSES)))], rng)
    words = text.split()
    if rng.random() < article_p:
        words = [w for w in words if w != "the" or rng.random() < 0.5]
    if rng.random() < typo_p:
        k = int(rng.integers(len(words)))
        if "{" not in words[k]:
            words[k] = _typo(words[k], rng)
    out = pre + " ".join(words) + post
    return out[0].upper() + out[1:] if rng.random() < 0.4 else out


def _placeholders(frame: str) -> set[str]:
    return {f for _, f, _, _ in string.Formatter().parse(frame) if f}


def generate(skill: str, phrases: dict[str, str], rng: np.random.Generator, n: int) -> Iterator[tuple[str, bool]]:
    """``n`` requests for ``skill`` naming ``phrases`` ({"O": "green cup", "D": "blue bowl"} or
    {"P": "door", "F": "black cabinet"}): (text, explicit) pairs."""
    frames = [(f, e) for f, e in FRAMES[skill] if _placeholders(f) <= set(phrases)]
    if not frames:
        raise ValueError(f"no frame of {skill!r} takes the phrases {sorted(phrases)}")
    for _ in range(n):
        frame, explicit = frames[int(rng.integers(len(frames)))]
        yield surface(_expand(frame, rng).format(**phrases), rng), explicit


def label_for(frame_skill: str, explicit: bool, scene_skill: str) -> str:
    """The skill a request of ``frame_skill``'s frames asks for on a scene of ``scene_skill``:
    its own where the frame is explicit; else the scene's where that is one the frame may mean
    (:data:`NEUTRAL_AMONG`), and otherwise the first of those ("move the cup to the bowl" on a
    pouring scene is a pick-and-place, whichever skill's frames wrote it)."""
    if explicit or frame_skill not in NEUTRAL_AMONG:
        return frame_skill
    among = NEUTRAL_AMONG[frame_skill]
    return scene_skill if scene_skill in among else among[0]


def out_of_scope(phrases: dict[str, str], rng: np.random.Generator, n: int) -> Iterator[str]:
    """``n`` requests no skill does, naming ``phrases`` (any of O, D, P, F)."""
    frames = [f for f in _OUT_OF_SCOPE if _placeholders(f) <= set(phrases)]
    for _ in range(n):
        frame = frames[int(rng.integers(len(frames)))]
        yield surface(_expand(frame, rng).format(**phrases), rng)
