"""The words the language readers know, beyond the scene's own descriptors.

Hand-written lists, because no language model can be downloaded here and these are small:
what counts as a physical object (so "put it on the banana" in a scene without one is an
error, while "so that its beads fall" is not), spelling variants, and the politeness and
filler words that ask for nothing.
"""

from __future__ import annotations

import re

__all__ = [
    "OBJECT_NOUNS",
    "SPELLING",
    "FILLER_WORDS",
    "POSSESSIVE_DETERMINERS",
    "COVER_VERBS",
    "is_object_noun",
    "asks_to_cover",
]

OBJECT_NOUNS = frozenset(
    """
apple apples ball balls banana bananas basin basket baskets beaker bin block blocks board book books bottle
bottles bowl bowls box boxes brick bricks bucket buckets buffet can cans canister carton cartons case chest
closet cloth coaster coasters crate crates cube cubes cup cups cupboard dice die dish dishes drawer drawers
eraser erasers glass glasses goal jar jars jug jugs kettle lid lids marker markers microwave mug mugs
nightstand oven pan panel pen pencil pens plate plates pot pots puck pucks rag safe sideboard soap spill
sponge sponges spot stain strongbox tablet target targets tin tins toolbox towel tray trays trunk vase
wardrobe door doors bar
banana fork forks spoon spoons knife knives scissors phone laptop keyboard mouse remote hammer screwdriver
wrench bolt nut screw cable wire battery lamp candle clock watch wallet key keys coin coins card cards
pear peach orange lemon lime carrot tomato potato onion egg eggs bread cheese sandwich cookie cake pizza
teapot saucer tumbler flask thermos can-opener ladle spatula whisk sieve colander tupperware container
lunchbox bag backpack purse shoe shoes sock socks shirt hat cap glove gloves umbrella toy teddy doll
figurine duck robot-arm bucket pail tub jar lid cork stopper straw napkin tissue paper notebook folder
envelope stapler tape ruler calculator glue brush comb mirror vase flower flowers plant leaf rock stone
shelf sink fridge refrigerator dishwasher stove toaster blender kettle trash rubbish garbage dustbin
""".split()
)
"""Nouns of physical things an instruction may name (a phrase headed by one must be in the scene)."""

SPELLING = {
    "gray": "grey",
    "color": "colour",
    "colors": "colours",
    "colored": "coloured",
    "center": "centre",
    "centered": "centred",
    "aluminum": "aluminium",
    "favorite": "favourite",
    "neighbor": "neighbour",
    "mold": "mould",
    "toward": "towards",
    "cupbord": "cupboard",
    "micro-wave": "microwave",
    "tool-box": "toolbox",
}
"""Variant → the spelling the suite's descriptors use (American → British, a few common slips)."""

FILLER_WORDS = frozenset(
    """
please pls plz kindly thanks thank thx ty cheers now quickly slowly carefully gently gentle careful just
hey hi hello ok okay robot robo buddy mate sir for me you could can would will go ahead try to real
""".split()
)
"""Words that ask for nothing (politeness, manner, address)."""

POSSESSIVE_DETERMINERS = ("its", "his", "her", "their", "my", "your", "our")

COVER_VERBS = frozenset(
    """
wipe wipes wiped wiping clean cleans cleaned cleaning scrub scrubs scrubbed scrubbing rub rubs rubbed rubbing
mop mops mopped mopping scour scours scoured scouring polish polishes polished polishing swab swabs swabbed
swabbing buff buffs buffed buffing dab dabs dabbed dabbing
""".split()
)
"""Verbs that ask for a surface to be gone over, not an object to be moved somewhere: "wipe the
stain with the sponge" wants the stain covered. ("Sweep" is left out: "sweep the puck onto the
marker" is a push.)"""


def asks_to_cover(text: str) -> bool:
    """Whether ``text`` (an instruction) asks for a surface to be gone over (:data:`COVER_VERBS`)."""
    return any(w in COVER_VERBS for w in re.findall(r"[a-z]+", text.lower()))


def is_object_noun(word: str) -> bool:
    """Whether ``word`` (lower-case) names a physical thing, in its singular or plural form."""
    if word in OBJECT_NOUNS:
        return True
    for suffix, repl in (("ies", "y"), ("ves", "f"), ("es", ""), ("s", "")):
        if word.endswith(suffix) and word[: -len(suffix)] + repl in OBJECT_NOUNS:
            return True
    return False


ACTION_WORDS = frozenset(
    """
pick picks picking up place places placing put puts putting set sets setting lay drop drops dropping move moves
moving carry carries carrying transfer bring take grab grasp lift lifts lifting raise stack stacking pile deposit
insert store stow pour pours pouring empty emptying tip tipping dump dumping tilt decant fill push pushes pushing
shove shoving nudge nudging slide slides sliding scoot drag glide roll open opens opening pull pulls pulling
swing swings swinging flip draw yank wipe wipes wiping clean cleaning scrub scrubbing rub mop dab polish sweep
onto into inside over across towards toward until without beads contents lid door drawer hinge aside
then after first finally next before once stash tuck plop compartment section
""".split()
)
"""Words of the skills' instructions that typos are mended towards (besides the scene's own words)."""

WORKSPACE_WORDS = frozenset("table surface counter desk bench worktop tabletop".split())
"""Nouns of where everything stands, mended towards too ("tabel" is "table"); no skill's word."""
