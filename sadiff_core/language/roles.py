"""Which named object moves, and which one it moves to: roles from the words around each mention.

Operators do not always name the moving object first: "into the bowl, pour the cup", "fill
the bowl with what is in the cup", "use the sponge to wipe the stain", "I want the bowl to
get the cup's beads". Each object mention is classed by the preposition that governs it
(looking back over articles, colours and an owner's "'s"):

| class | words before the mention | role it suggests |
|---|---|---|
| tool | with, using, "use … to", by means of | the object that moves (a sponge wipes, a cup fills) |
| source | from, out of, off; "in"/"of" after the contents ("what's in", "the beads of") | the object that moves (poured from, taken off) |
| destination | into, onto, on, in, inside, to, towards, over, atop, at, "on top of", "next to", against, beside | where it goes |
| none | (the direct object) | the object that moves, when no tool or source is named |

The target is the first tool mention, else the first source mention, else the first mention
with no preposition, else the first mention; the reference is the first destination mention
that is not the target, else the next mention. Written by hand: the clause structures of
manipulation requests are few, and no parser model can be downloaded here.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["Mention", "preposition_class", "assign_roles", "DESTINATION", "SOURCE", "TOOL"]

DESTINATION = "destination"
SOURCE = "source"
TOOL = "tool"

_MULTI = {
    ("on", "top", "of"): DESTINATION,
    ("next", "to"): DESTINATION,
    ("out", "of"): SOURCE,
    ("off", "of"): SOURCE,
    ("in", "to"): DESTINATION,
    ("on", "to"): DESTINATION,
    ("by", "means", "of"): TOOL,
    ("in", "front", "of"): DESTINATION,
    ("inside", "of"): DESTINATION,
    ("over", "to"): DESTINATION,
    ("up", "to"): DESTINATION,
    ("down", "on"): DESTINATION,
    ("down", "onto"): DESTINATION,
    ("down", "in"): DESTINATION,
    ("down", "into"): DESTINATION,
    ("lines", "up", "with"): DESTINATION,  # "so it lines up with the goal"
    ("line", "up", "with"): DESTINATION,
    ("lined", "up", "with"): DESTINATION,
    ("line", "with"): DESTINATION,
    ("level", "with"): DESTINATION,
    ("aligned", "with"): DESTINATION,
    ("flush", "with"): DESTINATION,
    ("source", ":"): SOURCE,  # "Goal: beads in the pot. Source: the mug."
    ("destination", ":"): DESTINATION,
    ("tool", ":"): TOOL,  # "end state: no green mark. tool: red sponge"
}
_SINGLE = {
    "into": DESTINATION,
    "onto": DESTINATION,
    "on": DESTINATION,
    "in": DESTINATION,
    "inside": DESTINATION,
    "to": DESTINATION,
    "towards": DESTINATION,
    "toward": DESTINATION,
    "over": DESTINATION,
    "atop": DESTINATION,
    "at": DESTINATION,
    "against": DESTINATION,
    "beside": DESTINATION,
    "within": DESTINATION,
    "upon": DESTINATION,
    "from": SOURCE,
    "off": SOURCE,
    "with": TOOL,
    "using": TOOL,
    "via": TOOL,
}
# Words that may stand between a preposition and its object's noun.
_SKIP = frozenset("the a an this that these those its his her their my your our some".split())


@dataclass(frozen=True)
class Mention:
    """One object mention: ``name`` (the object's key) over tokens [start, end)."""

    name: str
    start: int
    end: int


def preposition_class(toks: Sequence[str], start: int, spans: Sequence[tuple[int, int]] = ()) -> str:
    """The class (:data:`DESTINATION`, :data:`SOURCE`, :data:`TOOL` or "") of the preposition
    that governs the mention starting at token ``start``. ``spans`` are all mentions' token
    spans: an owner's mention and its "'s" are skipped ("into the cabinet's drawer")."""
    j = start - 1
    owner_ends = {e for _, e in spans}
    while j >= 0:
        t = toks[j]
        if t in _SKIP or t in _ADJECTIVES:
            j -= 1
            continue
        if t == "'s" and j in owner_ends:  # "the cabinet's drawer": skip the owner
            owner = next(s for s, e in spans if e == j)
            j = owner - 1
            continue
        break
    if j < 0:
        return ""
    for words, cls in _MULTI.items():
        n = len(words)
        if j - n + 1 >= 0 and tuple(toks[j - n + 1 : j + 1]) == words:
            return cls
    if toks[j] == "use":
        return TOOL  # "use the sponge to wipe…"
    before = toks[j - 1] if j >= 1 else ""
    if before == "'s" and j >= 2:
        before = toks[j - 2] + "'s"  # "what's" is two tokens
    if before == "is" and (j < 2 or toks[j - 2] not in _WHAT):
        before = ""  # "its home is in the box" says where it goes; "what is in the cup" what is poured
    if toks[j] in ("in", "inside", "of") and before in _STATE:
        if _HELD.intersection(toks[max(0, j - 5) : j - 1]):
            return SOURCE  # where they are now: "they're currently sitting in the cup", "the beads that are in it"
    elif toks[j] in ("in", "inside", "of") and before in _CONTENTS:
        if before in _HELD and _WANTED.intersection(toks[max(0, j - 5) : j - 1]):
            return DESTINATION  # a goal state: "I want the beads in the tray", "goal: beads in the pot"
        return SOURCE  # "pour what's in the cup", "the beads in the cup", "the contents of the mug"
    return _SINGLE.get(toks[j], "")


# Words for what a container holds: "in"/"of" after them names the container poured from.
_CONTENTS = frozenset(
    "what's whats is everything beads bead contents content stuff all marbles balls pellets grains".split()
)
# What is held (a contents noun, or a word standing for one) …
_HELD = frozenset("beads bead contents content stuff marbles balls pellets grains they them that which".split())
# … and where it is now: "in" after these names the container poured from only when a held
# word comes shortly before ("they're currently in the cup"; "the can is sitting in the
# basket" is a goal). "re" is the token "they're" leaves.
_STATE = frozenset("are re sit sits sitting currently now".split())
# "is" before "in" names what a container holds only after these ("what is in the cup").
_WHAT = frozenset("what whatever that everything all".split())
# Words of a wish or a goal before "the beads in …": what follows is where they should end up.
_WANTED = frozenset("want wants need needs like goal get should".split())

# Adjectives that may stand before a noun besides its colour ("the small cup", "the left plate").
_ADJECTIVES = frozenset(
    """
small big large little tiny empty full left right upper lower top bottom front back near far other same
""".split()
)


_GOES = frozenset("goes go belongs belong".split())
_BOUNDARIES = frozenset(": , - ? . ;".split())
_PLACE_FOR = re.compile(r"^(?:is|'s) (?:the|its|a) (?:right |proper |usual )?(?:spot|place|home|destination) for\b")
_PRONOUNS = frozenset("it they them that this".split())
# After a fronted mention, a destination said again as a pronoun ("the yellow box: put the apple
# in it") or a place word ("the black spot, that's where I want the book") names it as the goal.
_RESUMED = frozenset({("in", "it"), ("into", "it"), ("on", "it"), ("onto", "it"), ("in", "there"), ("on", "there")})
_TOP = (("on", "top"), ("on", "the", "top"), ("at", "the", "top"), ("on", "it"), ("on", "top", "of", "it"), ("above",))
_BOTTOM = (
    ("is", "the", "base"),
    ("as", "the", "base"),
    ("at", "the", "base"),
    ("at", "the", "bottom"),
    ("on", "the", "bottom"),
    ("underneath",),
    ("under",),  # "the green block should be under the white block"
    ("below",),
    ("beneath",),
    ("at", "bottom"),
)


def _placed(toks: Sequence[str], order: Sequence[Mention]) -> dict[str, str]:
    """Goal-state wordings of a stack: "the red block goes at the bottom, the blue block on
    top" — name → "top" / "bottom" for a mention followed (before the next mention) by one.
    "on top of the blue block" is a destination, not a goal state: it names the next mention."""
    out = {}
    for k, m in enumerate(order):
        label = tuple(toks[max(0, m.start - 3) : m.start])
        for where in ("top", "bottom"):  # "Bottom: green block. Top: white block."
            if (where, ":") in {label[i : i + 2] for i in range(len(label) - 1)}:
                out.setdefault(m.name, where)
        nxt = order[k + 1].start if k + 1 < len(order) else len(toks)
        window = tuple(toks[m.end : min(nxt, m.end + 8)])
        for words, where in [(w, "top") for w in _TOP] + [(w, "bottom") for w in _BOTTOM]:
            n = len(words)
            at = next((i for i in range(len(window) - n + 1) if window[i : i + n] == words), None)
            if at is None:
                continue
            if where == "top" and window[at + n : at + n + 1] == ("of",) and k + 1 < len(order):
                continue  # "on top of the blue block": the next mention is the destination
            if _PRONOUNS.intersection(window[:at]):
                continue  # "push the brick to the marker until it's on it": its subject is another
            out.setdefault(m.name, where)
    return out


def _fronted_destination(toks: Sequence[str], first: Mention, second: Mention) -> bool:
    """Whether ``first``, said before the clause that moves ``second``, is where it goes: set
    off by ":", ",", "-", "?" or "." and taken up again later as a pronoun after a destination
    preposition ("yellow box: deposit the red apple in it"), or followed by "where" ("the black
    spot, that's where I want the yellow book"; "the marker marks where it goes"). "See the
    black marker? Push the puck until it's on it" ends the first sentence there; so does "the
    blue basket is still empty. Put the red can in it"."""
    if first.start > 2 or first.end >= len(toks):
        return False  # not said first: "push the puck to where the marker is"
    if toks[first.end] in (",", ":", "-", "marks", "shows", "is") and "where" in toks[first.end : first.end + 4]:
        return True
    if _PLACE_FOR.search(" ".join(toks[first.end : second.start])):
        return True  # "the basket is the spot for the can"
    if not _BOUNDARIES.intersection(toks[first.end : second.start]):
        return False  # one clause: "put the can in it" needs what "it" is said before
    later = toks[second.end :]
    return any(tuple(later[i : i + 2]) in _RESUMED for i in range(len(later) - 1))


def assign_roles(toks: Sequence[str], mentions: Sequence[Mention]) -> dict[str, str]:
    """name → "target" / "reference" for the mentions that get one (see the module docstring).

    Args:
        toks: the instruction's tokens. mentions: the grounded objects' mentions.
    """
    if not mentions:
        return {}
    spans = [(m.start, m.end) for m in mentions]
    # An owner before its part ("the cabinet's drawer") is not what is moved to: the part is.
    starts = {m.start for m in mentions}
    owners = {
        m.name
        for m in mentions
        if m.end < len(toks) and toks[m.end] == "'s" and any(s in starts for s in range(m.end + 1, m.end + 4))
    }
    order = sorted((m for m in mentions if m.name not in owners), key=lambda m: m.start) or sorted(
        mentions, key=lambda m: m.start
    )
    cls = {m.name: preposition_class(toks, m.start, spans) for m in order}
    first = order[0]
    if len(order) > 1 and cls[first.name] == "" and _fronted_destination(toks, first, order[1]):
        cls[first.name] = DESTINATION
    placed = _placed(toks, order)
    # "the basket: that's where the can goes": the subject of "goes" is what moves.
    # "into the basket goes the can": a mention with its own preposition is not the subject.
    goes = [m for m in order if m.end < len(toks) and toks[m.end] in _GOES and cls[m.name] != DESTINATION]
    movable = [m for m in order if placed.get(m.name) != "bottom"] or order  # "the black block is the base"
    target = (
        next((m for m in order if placed.get(m.name) == "top"), None)
        or (goes[0] if goes and len(order) > 1 else None)
        or next((m for m in movable if cls[m.name] == TOOL), None)
        or next((m for m in movable if cls[m.name] == SOURCE), None)
        or next((m for m in movable if cls[m.name] == ""), None)
        or movable[0]
    )
    rest = [m for m in order if m.name != target.name]
    reference = (
        next((m for m in rest if placed.get(m.name) == "bottom"), None)
        or next((m for m in rest if cls[m.name] == DESTINATION), None)
        or (rest[0] if rest else None)
    )
    out = {target.name: "target"}
    if reference is not None:
        out[reference.name] = "reference"
    return out
