"""Does an instruction ask for anything the skills do? A check before any flow is sampled.

The skill classifier always answers one of its skills, and out of distribution it does so
confidently ("look at the green block" → pick_place at 95 %): a probability cannot say that
no skill fits. This check compares what the instruction asks done with the instructions the
model was trained on, in the frozen text encoder's sentence space (MiniLM, the same encoder
the model reads): both sides have their object phrases replaced by "it" (:func:`action_text`),
so "look at the green block" is compared as "look at it" against "pick up it and place it
on it", "push it to it", "open it"… Its best cosine similarity is the fit; below
:attr:`FitConfig.min_similarity` the instruction fits no skill and is refused with the
closest known instruction named. Paraphrases ("grab the block and set it on the plate")
stay close to a template and pass.

Written here rather than taken from a library: it is a nearest-neighbour lookup over a few
dozen sentences in the encoder the model already loads.
"""

from __future__ import annotations

import re
import string
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["FitConfig", "InstructionFit", "Fit", "action_text", "template_actions", "suite_templates"]

# Stand-ins for a template's placeholders: object phrases are masked like grounded ones; a
# preposition or a drawer's position word is a word of the instruction and stays.
_WORDS = {"prep": "on", "pos": "top"}
_ARTICLE = r"(?:\b(?:the|a|an|this|that|these|those)\s+)?"
# Politeness around a request asks for nothing: "could you put it on it, please" is "put it on it".
_POLITE_START = re.compile(r"^(?:(?:please|kindly|robot|now|ok|okay)\s*,?\s+|(?:could|can|would|will) you\s+(?:please\s+)?)+")
# A question asks to be told, not for a motion ("is the drawer open?"); a polite request
# ("can you open it?") has lost its "can you" to _POLITE_START before this is tried.
_QUESTION = re.compile(r"^(?:is|are|was|were|am|does|did|has|what|where|which|who|whose|why|how|when)\b")
_POLITE_END = re.compile(r"[\s,]*(?:please|thanks|thank you)?[\s.!?]*$")


@dataclass(frozen=True)
class FitConfig:
    """Attributes:
        min_similarity: below this cosine similarity to the nearest known instruction (both
            with their objects masked) an instruction fits no skill. Chosen on the TUNE set of
            :mod:`sadiff_core.eval.instruction_fit`; its TEST set reports it
            (``sadiff-eval instruction-fit``).
    """

    min_similarity: float = 0.56

    def __post_init__(self) -> None:
        if not -1.0 <= self.min_similarity <= 1.0:
            raise ValueError(f"min_similarity is a cosine similarity in [-1, 1], got {self.min_similarity}")


@dataclass(frozen=True)
class Fit:
    """How well an instruction fits the known skills.

    Attributes:
        action: the instruction with its objects masked (what was compared).
        similarity: cosine similarity to the nearest known instruction, in [-1, 1].
        skill: the skill of that nearest instruction. nearest: that instruction (masked).
        threshold: the configured minimum. fits: ``similarity`` reaches it (never for a
            question, or an instruction of only objects and politeness: ``skill`` is "").
    """

    action: str
    similarity: float
    skill: str
    nearest: str
    threshold: float
    fits: bool

    def describe(self) -> str:
        if not self.skill:
            return f'"{self.action}" is a question, not a request for a motion' if _QUESTION.match(self.action) \
                else f'"{self.action}" asks for no action'
        return (f'"{self.action}" is closest to the {self.skill} instruction "{self.nearest}" '
                f"(similarity {self.similarity:.2f}, {'at least' if self.fits else 'below'} {self.threshold:.2f})")


def action_text(instruction: str, phrases: Sequence[str]) -> str:
    """``instruction`` lower-cased, without politeness ("please", "could you"), with each
    object phrase (and its article, and a possessive "'s") replaced by "it": what it asks
    done, whatever it is done to.

    >>> action_text("Could you look at the green block, please?", ["green block"])
    'look at it'
    """
    text = " ".join(instruction.lower().replace("\u2019", "'").split())
    text = _POLITE_END.sub("", _POLITE_START.sub("", text))
    for ph in sorted({" ".join(p.lower().split()) for p in phrases if p and p.strip()}, key=len, reverse=True):
        text = re.sub(_ARTICLE + r"\b" + re.escape(ph) + r"(?:'s)?\b", "it", text)
    return text


def template_actions(template: str) -> str:
    """A task template's :func:`action_text` (its object placeholders masked as grounded
    phrases would be; ``{prep}`` and ``{pos}`` filled with a word)."""
    fields = [f for _, f, _, _ in string.Formatter().parse(template) if f]
    stand_in = {f: _WORDS.get(f, f"object{i}") for i, f in enumerate(fields)}
    return action_text(template.format(**stand_in), [v for f, v in stand_in.items() if f not in _WORDS])


def suite_templates(skills: Sequence[str]) -> dict[str, list[str]]:
    """Every instruction template of the simulated suite's tasks of ``skills``, by skill
    (the instructions the flow model is trained on)."""
    from scenes.registry import tasks_for_skill

    out: dict[str, list[str]] = {}
    for skill in skills:
        seen: list[str] = []
        for task in tasks_for_skill(skill):
            seen += [t for t in task.templates if t not in seen]
        if seen:
            out[skill] = seen
    return out


class InstructionFit:
    """Nearest known instruction, in the text encoder's sentence space.

    Args:
        templates: skill → its instruction templates (:func:`suite_templates`).
        config: the threshold.
        encoder: a :class:`~sadiff_core.model.text.TextEncoder` (default: the shared one).
    """

    def __init__(self, templates: Mapping[str, Sequence[str]], config: FitConfig | None = None, encoder=None) -> None:
        if not templates or not any(templates.values()):
            raise ValueError("InstructionFit needs at least one skill with instruction templates")
        self.config = config or FitConfig()
        self._encoder = encoder
        self._bank: list[tuple[str, str]] = []  # (skill, masked template), unique
        for skill, ts in templates.items():
            for t in ts:
                a = template_actions(t)
                if (skill, a) not in self._bank:
                    self._bank.append((skill, a))
        self._emb: np.ndarray | None = None  # (N, 384) unit rows
        self._lock = threading.Lock()

    @property
    def skills(self) -> list[str]:
        """The skills with known instructions, in order."""
        return list(dict.fromkeys(s for s, _ in self._bank))

    @property
    def known(self) -> list[tuple[str, str]]:
        """(skill, masked instruction) pairs compared against."""
        return list(self._bank)

    def _sentences(self, texts: list[str]) -> np.ndarray:
        if self._encoder is None:
            from sadiff_core.model.text import get_text_encoder

            self._encoder = get_text_encoder()
        v = self._encoder.sentence(texts).detach().cpu().numpy().astype(np.float64)
        return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)

    def score(self, instruction: str, phrases: Sequence[str]) -> Fit:
        """The fit of ``instruction`` whose grounded object phrases are ``phrases``."""
        with self._lock:
            if self._emb is None:
                self._emb = self._sentences([a for _, a in self._bank])
        action = action_text(instruction, phrases)
        if not action.strip(" it") or _QUESTION.match(action):  # it asks for nothing, or asks to be told
            return Fit(action, -1.0, "", "", self.config.min_similarity, False)
        sims = self._emb @ self._sentences([action])[0]
        i = int(np.argmax(sims))
        sim = float(sims[i])
        t = self.config.min_similarity
        return Fit(action, sim, self._bank[i][0], self._bank[i][1], t, sim >= t)
