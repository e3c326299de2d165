"""Instruction templates that name each episode's own objects.

A wording written once ("grab the {obj} and set it down on the {dest}") is filled per episode
with that episode's object phrases, so it names the right coloured objects whatever the seed
drew, and a distractor of the same kind does not make it ambiguous. Placeholders:

| placeholder | tasks | filled with |
|---|---|---|
| ``{src}``, ``{dest}`` | pouring | the source and destination containers ("green cup", "blue bowl") |
| ``{obj}``, ``{dest}`` | pick_place, stacking, door_then_place | the object moved and where it goes |
| ``{obj}``, ``{goal}`` | pushing | the object and the goal marker ("red target", "red spot", …) |
| ``{part}``, ``{fixture}`` | slide_opening, hinge_opening, door_then_place | the part ("drawer", "lid"), the fixture ("black cabinet") |
| ``{tool}``, ``{area}`` | wiping | the sponge and the stain ("black stain", "black spill", …) |
| ``{item}``, ``{cabinet}``, ``{pos}`` | put_away_drawer | the item, the drawer cabinet, the drawer's position ("upper", "bottom") |
| ``{prep}`` | pick_place | "on" or "in", as the destination takes |

``{x:noun}`` is the noun alone ("cup": a colour-less reference), ``{x:colour}`` the colour alone.
``{part}`` is always its noun, as the suite's own templates say it. The marker's and the
stain's noun and the position word are drawn from the episode's seed.
"""

from __future__ import annotations

import string
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = ["PLACEHOLDERS", "PlaceholderError", "Filled", "fill", "fields", "check_template"]

PLACEHOLDERS = ("src", "dest", "obj", "goal", "part", "fixture", "tool", "area", "item", "cabinet", "pos", "prep")
_FORMS = ("", "noun", "colour")
_DRAWN_NOUN = ("goal", "area")  # the suite's instructions name these by a seeded synonym


class PlaceholderError(ValueError):
    """A template that cannot be filled for an episode; the message says which placeholder and what is accepted."""


@dataclass(frozen=True)
class Filled:
    """A template filled for one episode.

    Attributes:
        text: the instruction. objects: placeholder → the object's name in the episode, for
        the placeholders the template used (``{pos}`` and ``{prep}`` name none).
    """

    text: str
    objects: dict[str, str]


def fields(template: str) -> list[tuple[str, str]]:
    """(placeholder, form) pairs of ``template`` in order; raises :class:`PlaceholderError` for
    an unknown placeholder or form, or a malformed template."""
    try:
        parsed = list(string.Formatter().parse(template))
    except ValueError as e:
        raise PlaceholderError(
            f"template {template!r} is malformed ({e}); write placeholders as {{obj}} or {{obj:noun}}"
        ) from e
    out = []
    for _, name, form, conv in parsed:
        if name is None:
            continue
        if name not in PLACEHOLDERS or conv:
            raise PlaceholderError(
                f"unknown placeholder {{{name}}} in {template!r}; accepted: "
                + ", ".join(f"{{{p}}}" for p in PLACEHOLDERS)
            )
        if form not in _FORMS:
            raise PlaceholderError(
                f"unknown form {{{name}:{form}}} in {template!r}; accepted: {{{name}}}, "
                f"{{{name}:noun}}, {{{name}:colour}}"
            )
        out.append((name, form))
    return out


def check_template(template: str, placeholders: Mapping[str, str]) -> None:
    """Raise :class:`PlaceholderError` unless every placeholder of ``template`` is one a task
    offers (``placeholders``: placeholder → object name, as :meth:`scenes.task.Task.placeholders`)."""
    for name, _ in fields(template):
        if name not in placeholders and name not in ("pos", "prep"):
            raise PlaceholderError(
                f"{{{name}}} names no object of this task; it offers " + ", ".join(f"{{{p}}}" for p in placeholders)
            )


def fill(template: str, episode, rng: np.random.Generator | None = None) -> Filled:
    """``template`` filled with ``episode``'s objects (:class:`scenes.task.Episode`).

    Args:
        rng: draws the marker's or stain's noun and the position word (default: from the
            episode's seed, so a template fills the same way for a seed every time).
    """
    layout = episode.layout
    names = episode.task.placeholders(layout)
    check_template(template, names)
    rng = rng or np.random.default_rng(int(getattr(episode, "seed", 0)))
    objs = {o.name: o for o in layout.objects}
    values: dict[str, str] = {}
    used: dict[str, str] = {}
    for name, form in fields(template):
        key = f"{name}:{form}" if form else name
        if key in values:
            continue
        if name == "pos":
            pos = layout.params.get("position", "")
            if not pos:
                raise PlaceholderError("{pos} is a drawer's position word; this task has none")
            values[key] = (
                ("upper", "top")[int(rng.integers(2))] if pos == "upper" else ("lower", "bottom")[int(rng.integers(2))]
            )
            continue
        if name == "prep":
            values[key] = getattr(getattr(episode.task, "cfg", None), "prep", "on")
            continue
        obj = objs[names[name]]
        used[name] = obj.name
        nouns = (obj.category, *obj.synonyms) if name in _DRAWN_NOUN else (obj.category,)
        noun = nouns[int(rng.integers(len(nouns)))]
        if form == "colour":
            values[key] = obj.colour
        elif form == "noun" or name == "part":
            values[key] = noun
        else:
            values[key] = f"{obj.colour} {noun}".strip()
    parts = []
    for literal, name, form, _ in string.Formatter().parse(template):
        parts.append(literal)
        if name is not None:
            parts.append(values[f"{name}:{form}" if form else name])
    return Filled(" ".join("".join(parts).split()), used)
