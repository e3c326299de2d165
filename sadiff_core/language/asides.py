"""Asides that open an instruction and ask for nothing.

Operators often say why before they say what: "guests are coming, so wipe the spill", "to
tidy up, put the can away", "if it's no bother, open the door first", "when you have a
moment, …". Such an opening piece, up to its comma or dash, names no object of the scene and
no word of the skills; read with the request it would pull the reading toward "no skill does
this" (the scope model's nearest requests) or give a pronoun ("if it's …") nothing to refer to.
:func:`drop_asides` removes it before the instruction is read.

A piece that does name an object or a skill's word stays ("before you put the block on the
plate, open the door", "first, open the drawer"), except a reason that ends in "so" and names
no object ("it's too heavy to carry, so push it": the request is what follows "so"). A closing
purpose of people or a harm avoided ("… so we can look inside", "… so it doesn't roll away")
goes too; one that says where the object ends up ("… so that it sits on the target") stays.
"""

from __future__ import annotations

import re
from collections.abc import Collection

from sadiff_core.language.lexicon import ACTION_WORDS, is_object_noun

__all__ = ["drop_asides", "drop_polite_frames", "drop_self_corrections", "drop_descriptions"]

_PIECE = re.compile(r"^\s*(?P<piece>[^,;:]+?)\s*(?:,|\s-+\s)\s*(?P<so>so\s+(?:then\s+)?)?(?P<rest>\S.*)$")
_NOT_ACTS = frozenset(
    "then after first finally next before once up onto into inside over across towards toward until without "
    "aside beads contents".split()
)
"""Words of :data:`ACTION_WORDS` that an aside may hold ("before we eat", "to tidy up")."""
_ADDRESS = re.compile(
    r"^(?:(?:(?:can|could|would|will) (?:you|u)(?: please)?|please|robot|(?:hey|ok|okay) robot)\s*[,.!]\s*"
    r"|(?:step|stage) \d+\s*[:.)]\s*)"
)
"""A request's opening address set off by a comma ("can you, before you put …, open …")."""
_ASKS = re.compile(r"^(?:what|which|where|who|whose|why|how|is|are|was|were|do|does|did|has|have)\b")
"""A piece that asks something is a question, not an aside."""
# "… so it doesn't roll away", "… so we can check inside": a purpose of people, or a harm
# avoided, says nothing of the motion ("so that it sits on the target" does, and stays).
_TRAILING_PURPOSE = re.compile(
    r",?\s+(?:(?:so|so that|in order that)\s+(?:(?:we|i|you|they|nobody|no one|people|guests)\b"
    r"|(?:it|they|nothing|the \w+)\s+(?:(?:doesn|don|won|can|isn|aren|wouldn)\s*'\s*t|does not|do not|will not|"
    r"cannot|can not|never|wo n't)\b).*|(?:because|cause|cuz|coz)\b[^,;]*)$"
)


def drop_asides(text: str, scene_words: Collection[str], max_asides: int = 2) -> str:
    """``text`` (lower-case) without up to ``max_asides`` opening asides (module docstring).

    Args:
        scene_words: the words of the scene's object phrases.

    >>> drop_asides("guests are coming, so wipe the blue spill", {"blue", "spill"})
    'wipe the blue spill'
    >>> drop_asides("before you put the block on the plate, open the door", {"block", "plate", "door"})
    'before you put the block on the plate, open the door'
    """
    for _ in range(2):  # "ok robot. step 3: …"
        text = _ADDRESS.sub("", text)
    for _ in range(max_asides):
        m = _PIECE.match(text)
        if m is None:
            break
        words = re.findall(r"[a-z]+", m["piece"])
        names = any(w in scene_words or is_object_noun(w) for w in words)
        acts = any(w in ACTION_WORDS and w not in _NOT_ACTS for w in words)
        if not words or names or (acts and not m["so"]) or _ASKS.match(m["piece"]):
            break
        text = m["rest"]
    return _TRAILING_PURPOSE.sub("", text)


_POLITE_FRAMES = re.compile(
    r"\b(?:(?:would|could|will) you be |be )(?:so kind as|kind enough) to\b"
    r"|\bi(?:\s*'\s*d| would) (?:really )?appreciate (?:it )?if you(?: could)?\b"
    r"|\bif (?:it\s*'\s*s|it is) (?:no bother|not too much trouble|ok|okay)\b,?"
    r"|\bif you (?:don\s*'\s*t|do not) mind\b,?"
    r"|\bwhen(?:ever)? you (?:have|get) (?:a )?(?:moment|minute|second|sec|chance)\b,?"
    # hedges: "it would be best to", "maybe try to", "i think you should", "…, i reckon"
    r"|\bit(?:\s*'\s*d| would) (?:probably |really )?be (?:best|good|great|nice|better|ideal) (?:to|if you)\b"
    r"|\b(?:maybe|perhaps) (?:you could |try to |just )?|,?\s*\bi (?:think|reckon|guess)(?: (?:you|we) (?:should|could))?\b,?"
    r"|\bdo the needful and\b"
)


def drop_polite_frames(text: str) -> str:
    """``text`` (lower-case) without the politeness that frames a request anywhere in it
    ("would you be so kind as to", "i'd appreciate it if you", "if it's no bother", "when you
    have a moment"): words that ask for nothing, and whose "it" refers to nothing."""
    return " ".join(_POLITE_FRAMES.sub(" ", text).split())


_PREPOSITION = r"(?:next to|on top of|in front of|in|into|on|onto|to|inside|beside|under|below|beneath|behind|over)"
_CORRECTION = re.compile(
    r"(?:\.{2,}|\s-+|[.,;]\s*(?=(?:actually|sorry|wait|i mean|i meant)\b))"
    # a bare "no" corrects only as "no," or "no wait": "- no lifting" is a manner
    r"\s*(?:(?:no(?=\s*[,!.]|\s+(?:sorry|wait|i mean|actually|rather))|sorry|wait|i mean|i meant|rather|actually"
    r"|scratch that)\b[,!]?\s*)+"
)
_CONFIRMED = re.compile(
    r"^(?:yes|yeah|yep|right|correct)\b[,!.]?\s*(?:(?:that\s*'?s|that is) (?:right|correct)\b[,!.]?\s*)?"
)


def drop_self_corrections(text: str) -> str:
    """``text`` (lower-case) with a self-correction read as meant: "put the can in the... no, the
    bottom drawer" is "put the can in the bottom drawer"; "open the other... no wait, open the
    top drawer" is "open the top drawer" (what is said again from its verb replaces all before)."""
    for _ in range(3):
        m = _CORRECTION.search(text)
        if m is None:
            return text
        before, after = text[: m.start()], text[m.end() :]
        prep = list(re.finditer(rf"\b{_PREPOSITION}\b", before))
        confirmed = _CONFIRMED.match(after)
        if not re.match(r"\s*[a-z]", after):
            text = before + after  # "… the green apple, i mean.": a clarification, nothing replaced
        elif confirmed:
            text = before + ", " + after[confirmed.end() :]  # "…, wait, yes, that's right, …"
        elif re.match(rf"{_PREPOSITION}\b", after) and prep:
            said = before[prep[-1].end() :].strip()  # "beside the black block… actually no, on top of it"
            if said:
                after = re.sub(rf"^({_PREPOSITION})\s+(?:it|that one|that)\b", rf"\1 {said}", after)
            text = before[: prep[-1].start()] + after  # "… on the cabinet… no, inside its drawer"
        elif prep and not re.match(r"(?:open|put|place|pick|take|push|pour|slide|move|stow|set)\b", after):
            text = before[: prep[-1].end()] + " " + after  # "… in the… no, the bottom drawer"
        else:
            text = after  # "open the other… no wait, open the top drawer"
    return text


# A clause that only says how things are ("the lid is still closed", "right now it's shut", "the
# basket is right there") asks for nothing; read with the request it pulls the reading toward
# "close it" or "look at it". It goes where another clause remains.
_STATE_CLAUSE = re.compile(
    r"(?:^|(?<=[.;,!?-]))\s*(?:since |as |because )?(?:(?:right )?now,? |currently |at the moment,? )?"
    r"(?:(?:the|that|this) [a-z' ]{1,30}?|it|they)\s*(?:is|are|'s|s)\s+(?:still |already |currently |now |fully |all )*"
    r"(?:closed|shut|open|empty|full|ajar|right there|over there|there|in the way)\s*(?:[.;,!?]|\s-+\s|$)"
)
# A comma-set relative clause of what one can see or where it stands ("the can, which you can
# see right in front of you, goes …") describes, and asks nothing.
_RELATIVE_ASIDE = re.compile(r",\s*(?:which|that|who)\s+(?:you|i|is|are|was|we)\b[^,;.]*,\s*")
_YOU_SEE = re.compile(r"^(?:do |can |d'?)?(?:you|u) see\b")
_NO_LONGER_SHUT = re.compile(r"\b(?:no longer|not) (?:shut|closed)(?: any ?more)?\b")


def drop_descriptions(text: str) -> str:
    """``text`` (lower-case) without clauses that only describe: a state ("the lid is still
    closed; swing it open" → "swing it open"), a comma-set relative clause of what one sees ("the
    can, which you can see right in front of you, goes in the basket"), and "you see the block?"
    as "see the block?"; "no longer shut" is "open". A clause is dropped only where something
    else is left.

    >>> drop_descriptions("that lid of the red chest is still closed; swing it open.")
    'swing it open.'
    """
    text = _YOU_SEE.sub("see", text)
    text = _NO_LONGER_SHUT.sub("open", text)  # "slide it until it's no longer shut"
    text = _RELATIVE_ASIDE.sub(" ", text)
    kept = _STATE_CLAUSE.sub(" ", text).strip(" ,;-")
    return " ".join(kept.split()) if re.search(r"[a-z]", kept) else text
