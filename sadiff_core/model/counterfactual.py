"""Counterfactual instructions: a scene of one skill, an instruction of another, on its own objects.

They serve the paper's instruction-guided adaptation twice:

- **training** (:class:`SwapBank`): the skill classifier also sees a demo's image with an
  instruction of another skill naming that demo's own objects, labelled with the instruction's
  skill, so that it learns to put the instruction before the scene;
- **evaluation** (:func:`adaptation_instruction`): the benchmark's adaptation pairs.

Why the objects must be the scene's own: with the instruction of some *other* demo (an
in-batch swap), the nouns give the skill away — "puck" and "target" only ever occur in pushing
instructions — and a classifier trained so still ignores the verb; measured on the shipped
checkpoint's features, in-batch swaps left adaptation at 0/40, as without any swap.

Only the skills that move one object relative to another take part (pick-and-place, pushing,
pouring): "pour the drawer into the cabinet" is no instruction. The benchmark phrases each
instructed skill with one fixed template (:data:`HELD_OUT_TEMPLATES`), which training swaps
never use, so the benchmark's counterfactual sentences are not ones the classifier was
trained on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.tasks import pick_place, pouring, pushing

__all__ = [
    "SWAP_SKILLS",
    "HELD_OUT_TEMPLATES",
    "TRAIN_TEMPLATES",
    "object_phrases",
    "adaptation_instruction",
    "SwapBank",
]

#: The benchmark's phrasing of each instructed skill ({obj}: the scene's target, {dest}: the other object).
HELD_OUT_TEMPLATES = {
    "pushing": "push the {obj} to the {dest}",
    "pick_place": "move the {obj} over to the {dest}",
    "pouring": "pour the {obj} into the {dest}",
}


def _unify(templates: tuple[str, ...], **names: str) -> tuple[str, ...]:
    """The suite's templates with their placeholders renamed to {obj} / {dest}."""
    return tuple(t.format(**names) for t in templates)


_ALL = {
    "pick_place": _unify(pick_place.TEMPLATES, obj="{obj}", dest="{dest}", prep="on"),
    "pushing": _unify(pushing.TEMPLATES, obj="{obj}", goal="{dest}"),
    "pouring": _unify(pouring.TEMPLATES, src="{obj}", dest="{dest}"),
}
#: Templates the training swaps draw from: each skill's own, less the benchmark's.
TRAIN_TEMPLATES = {s: tuple(t for t in ts if t != HELD_OUT_TEMPLATES[s]) for s, ts in _ALL.items()}
SWAP_SKILLS = tuple(_ALL)


def object_phrases(task: str, seed: int, variant: str = "train") -> tuple[str, str]:
    """(target phrase, other object's phrase) of the scene of (task, seed, variant), rebuilt from its seed."""
    from scenes.registry import make_episode

    ep = make_episode(task, seed, variant)
    objs = [o for o in ep.layout.objects if o.role != "distractor"]
    target = next((o for o in objs if o.name == ep.layout.target), objs[0])
    other = next((o for o in objs if o is not target), target)
    return target.phrase, other.phrase


def adaptation_instruction(task: str, seed: int, variant: str, new_skill: str) -> str:
    """The benchmark's instruction of ``new_skill`` for the scene of (task, seed), naming its own objects."""
    if new_skill not in HELD_OUT_TEMPLATES:
        raise ValueError(f"no adaptation template for skill {new_skill!r}; accepted: {', '.join(HELD_OUT_TEMPLATES)}")
    obj, dest = object_phrases(task, seed, variant)
    return HELD_OUT_TEMPLATES[new_skill].format(obj=obj, dest=dest)


@dataclass
class SwapBank:
    """Per demo, its object phrases, for drawing counterfactual instructions during training.

    Attributes:
        skills: the model's skill names. skill: (n,) long skill index of each demo.
        phrases: n (target, other) phrase pairs, None for demos of skills outside :data:`SWAP_SKILLS`.
    """

    skills: tuple[str, ...]
    skill: np.ndarray
    phrases: list[tuple[str, str] | None]

    @classmethod
    def build(cls, tasks: list[str], seeds: np.ndarray, skill: np.ndarray, skills: tuple[str, ...]) -> "SwapBank":
        """Rebuild the scenes of the demos (about 30 ms each) to read their objects' phrases."""
        phrases = [
            object_phrases(t, int(s)) if skills[k] in SWAP_SKILLS else None for t, s, k in zip(tasks, seeds, skill)
        ]
        return cls(tuple(skills), np.asarray(skill), phrases)

    def texts(self) -> list[str]:
        """Every counterfactual instruction :meth:`sample` can draw (distinct, sorted)."""
        out = set()
        for k, ph in zip(self.skill, self.phrases):
            if ph is None:
                continue
            for new in self.targets:
                if new != self.skills[k]:
                    out.update(t.format(obj=ph[0], dest=ph[1]) for t in TRAIN_TEMPLATES[new])
        return sorted(out)

    @property
    def targets(self) -> list[str]:
        """The skills a swap can instruct: those of :data:`SWAP_SKILLS` the model knows."""
        return [s for s in SWAP_SKILLS if s in self.skills]

    def sample(self, idx: np.ndarray, rng: np.random.Generator) -> tuple[list[str], np.ndarray, np.ndarray]:
        """Counterfactual instructions for demos ``idx``.

        Returns:
            texts: one instruction per demo ('' where none); skill: (len(idx),) long, the
            instructed skill; valid: (len(idx),) bool, True where the demo took part.
        """
        texts, out, valid = [], np.zeros(len(idx), np.int64), np.zeros(len(idx), bool)
        for j, i in enumerate(np.asarray(idx)):
            ph = self.phrases[i]
            others = [s for s in self.targets if s != self.skills[self.skill[i]]]
            if ph is None or not others:
                texts.append("")
                continue
            new = others[int(rng.integers(len(others)))]
            templates = TRAIN_TEMPLATES[new]
            texts.append(templates[int(rng.integers(len(templates)))].format(obj=ph[0], dest=ph[1]))
            out[j], valid[j] = self.skills.index(new), True
        return texts, out, valid
