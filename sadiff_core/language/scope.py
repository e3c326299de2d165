""" "None of these": does an instruction ask for anything the skills do, and which skill do its words suggest?

The skill classifier always answers one of its skills, and out of distribution it does so
confidently ("look at the green block" → pick_place at 95 %): a probability over skills cannot
say that none fits. This model reads what the instruction asks done — its grounded objects
replaced by "it" and its politeness stripped (:func:`action_text`): "could you look at the
green block, please" is "look at it" — in the frozen text encoder's sentence space (MiniLM,
the encoder the flow model reads) against a bank of known requests, masked the same way:

- the suite's templates and the paraphrase generator's requests of every skill
  (:mod:`sadiff_core.language.paraphrase`), labelled with their skill;
- the generator's requests that no skill does (other verbs, questions, vague, impossible and
  destructive requests, chit-chat), labelled "none".

Two numbers come of it: the best similarity to an in-scope request, ``s_in``, and to an
out-of-scope one, ``s_out``. Their logistic combination, fitted on the language benchmark's
TUNE split (:attr:`FitConfig.weights`), is the probability that the instruction is in scope;
below :attr:`FitConfig.min_in_scope` it is refused, with the nearest in-scope reading named.
The neighbours' skills also give a skill distribution from the words alone
(:attr:`Fit.knn_probs`), which the planner joins with the learned classifier.

Written here rather than taken from a library: a nearest-neighbour lookup over a few thousand
sentences in the encoder the model already loads.
"""

from __future__ import annotations

import json
import re
import string
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "FitConfig",
    "InstructionFit",
    "Fit",
    "NONE",
    "action_text",
    "template_actions",
    "INSTRUCTIONS_FILE",
    "InstructionBankError",
    "save_instruction_bank",
    "load_instruction_bank",
]

NONE = "none"
"""The label of requests no skill does."""
# Stand-ins for a template's placeholders: object phrases are masked like grounded ones; a
# preposition or a drawer's position word is a word of the instruction and stays.
_WORDS = {"prep": "on", "pos": "top"}
_ARTICLE = r"(?:\b(?:the|a|an|this|that|these|those)\s+)?"
# Politeness around a request asks for nothing: "could you put it on it, please" is "put it on it".
_POLITE_START = re.compile(
    r"^(?:(?:please|pls|kindly|robot|now|ok|okay|hey|hi|so|right|alright)\s*,?\s+"
    r"|(?:would|do) you mind\s+|(?:could|can|would|will) (?:you|u)\s+(?:please\s+)?(?:just\s+)?"
    r"|(?:i'?d like|i would like|i want|i need) you to\s+|go ahead and\s+|are you able to\s+"
    r"|(?:is it|is|would it be|will it be) possible (?:for you )?to\s+|(?:can|could|may) i (?:ask|get) you to\s+"
    # non-native phrasings of the same: "is possible you open it", "is need to pour it", "i need that you …"
    r"|(?:it'?s|it is|is) possible (?:for )?(?:you|u)\s+(?:to\s+)?|(?:it )?is need(?:ed)? (?:to|that you)\s+"
    r"|i need that you\s+)+"
)
# A question asks to be told, not for a motion ("is the drawer open?"); a polite request
# ("can you open it?") has lost its "can you" to _POLITE_START before this is tried.
_QUESTION = re.compile(
    # "have the door opened" is a request (a causative), "has the door been opened" a question
    r"^(?:(?:is|are|was|were|am)\b|(?:has|have)\b(?!\s+(?:the|a|an|this|that|it)\b(?!.*\bbeen\b))"
    r"|(?:do|does|did)\s+(?:you|u|i|we|it|they|the|this|that)\b"
    r"|how (?:far|long|big|heavy|wide|high|tall|much|many|full|deep|would|could|do|does|can|should)\b"
    r"|(?:explain|describe) (?:how|why|what)\b|tell me (?:how|why|what|where|which|if|whether)\b"
    r"|(?:what|where|which|who|whose|why|how|when)\b(?=.*\?\s*$|\s+(?:is|are|was|were|does|did|do|has|'s|colour|color|many|much)\b))"
)
# "don't stack it on it" asks for nothing to be done ("don't lift it, just slide it" does).
_NEGATED = re.compile(r"^(?:don\s*'\s*t|do not|never|no need to)\b(?!.*\b(?:but|just|instead|only|rather)\b)")
# Verbs no skill does, said as the request's own verb: destroying or changing an object, or
# defying physics ("tear it off", "make it float above it"); "without breaking it" is a manner.
_UNDOABLE = re.compile(
    r"^(?:\w+ly\s+)?(?:(?:make|have|let|get)\s+it\s+(?:to\s+)?)?"
    r"(?:smash|break|crush|destroy|wreck|shatter|dent|tear|rip|cut|slice|shrink|enlarge|stretch|inflate|flatten"
    r"|melt|burn|paint|cook|heat|float|levitate|hover|explode)\b"
)
_CLOSE_WORDS = frozenset("close closes closing closed shut shuts shutting".split())
_OPEN_WORDS = frozenset("open opens opening opened ajar".split())
_NEGATION = frozenset("not no never dont don't doesnt doesn't without t n't longer".split())
_NEAR = frozenset("to by enough together".split())  # "close to the plate" says where
_IS = frozenset("is are was were it's its that's".split())  # "it's still closed"
_STILL = frozenset("still already currently now fully all wide".split())
_WISH = frozenset("should must want need needs make get have sure ensure".split())  # "it should be open" is a goal


def asks_to_close(action: str) -> bool:
    """Whether ``action`` asks for something to be closed, which no skill does: a word of
    closing ("shut", "close") that no negation precedes ("no longer shut"), and no word of
    opening unless that one is negated ("keep it shut, don't open it"; "shut it so it
    doesn't slide open"). "close to" and "close by" say where, not what is done; "it is open"
    and "it's still shut" say how it is now ("the lid is open - close it")."""
    toks = re.findall(r"[a-z']+", action.lower())

    def plain(i: int) -> bool:
        return not _NEGATION.intersection(toks[max(0, i - 4) : i])

    def state(i: int) -> bool:  # "the lid is open - close it": how it is now, not what is asked
        j = i - 1
        while j >= 0 and toks[j] in _STILL:
            j -= 1
        return j >= 0 and toks[j] in _IS and not _WISH.intersection(toks[max(0, j - 3) : j])

    closes = any(
        t in _CLOSE_WORDS and plain(i) and not state(i) and not (i + 1 < len(toks) and toks[i + 1] in _NEAR)
        for i, t in enumerate(toks)
    )
    return closes and not any(t in _OPEN_WORDS and plain(i) and not state(i) for i, t in enumerate(toks))


_POLITE_END = re.compile(r"(?:[\s,]*(?:please|pls|thanks|thank you|cheers|for me|if you can|now))*[\s.!?]*$")


@dataclass(frozen=True)
class FitConfig:
    """Attributes:
    weights: (w_in, w_out, bias) of the in-scope probability
        ``σ(w_in · s_in + w_out · s_out + bias)``; fitted by logistic regression on the
        language benchmark's TUNE split (``sadiff-eval language --fit-scope``).
    min_in_scope: below this probability an instruction is refused.
    k: neighbours of the skill evidence. temperature: of the neighbours' softmax.
    paraphrases_per_skill, out_of_scope: requests the generator adds to the bank.
    seed: the generator's seed (the bank is the same in every process).
    """

    weights: tuple[float, float, float] = (26.3, -23.76, -1.06)
    min_in_scope: float = 0.5
    k: int = 12
    temperature: float = 0.05
    paraphrases_per_skill: int = 400
    out_of_scope: int = 900
    seed: int = 0

    def __post_init__(self) -> None:
        if len(self.weights) != 3 or not all(np.isfinite(self.weights)):
            raise ValueError(f"weights must be three finite numbers (w_in, w_out, bias), got {self.weights}")
        if not 0.0 < self.min_in_scope < 1.0:
            raise ValueError(f"min_in_scope is a probability in (0, 1), got {self.min_in_scope}")
        if self.k < 1 or self.temperature <= 0:
            raise ValueError(f"k must be ≥ 1 and temperature > 0, got {self.k}, {self.temperature}")


@dataclass(frozen=True)
class Fit:
    """How an instruction fits the known skills.

    Attributes:
        action: the instruction with its objects masked (what was compared).
        similarity: s_in, cosine similarity to the nearest in-scope request, in [-1, 1].
        out_similarity: s_out, to the nearest request no skill does.
        skill: the skill of the nearest in-scope request. nearest: that request (masked).
        nearest_out: the nearest out-of-scope request (masked).
        in_scope: the calibrated probability that a skill does what the instruction asks.
        threshold: the configured minimum of ``in_scope``. fits: ``in_scope`` reaches it
            (never for a question, or an instruction of only objects and politeness:
            ``skill`` is "").
        knn_probs: skill → share of the k nearest in-scope requests (softmax-weighted).
        neighbours: the nearest requests, (label, masked text, similarity), best first.
    """

    action: str
    similarity: float
    skill: str
    nearest: str
    threshold: float
    fits: bool
    out_similarity: float = -1.0
    nearest_out: str = ""
    in_scope: float = 0.0
    knn_probs: dict = field(default_factory=dict)
    neighbours: tuple = ()

    def describe(self) -> str:
        if not self.skill:
            if _QUESTION.match(self.action):
                return f'"{self.action}" is a question, not a request for a motion'
            if _NEGATED.match(self.action):
                return f'"{self.action}" asks for something not to be done'
            if _UNDOABLE.match(self.action):
                return f'"{self.action}" asks to change or break an object, or to defy physics'
            if asks_to_close(self.action):
                return f'"{self.action}" asks to close something, and no skill closes (they open)'
            return f'"{self.action}" asks for no action'
        verdict = (
            f'"{self.action}" reads as {self.skill} ("{self.nearest}", similarity {self.similarity:.2f})'
            if self.fits
            else f'"{self.action}" is closer to what no skill does ("{self.nearest_out}", {self.out_similarity:.2f}) '
            f'than to a skill; nearest {self.skill} request "{self.nearest}" ({self.similarity:.2f})'
        )
        return f"{verdict}; in scope {100 * self.in_scope:.0f} % (needs {100 * self.threshold:.0f} %)"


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
        text = re.sub(_ARTICLE + r"\b" + re.escape(ph) + r"\b", "it", text)
    # An owner and its part are one thing done to: "the cabinet's drawer", "the drawer of the cabinet".
    previous = None
    while previous != text:
        previous, text = text, re.sub(r"\bit(?:'s| of) it\b", "it", text)
    return text


def template_actions(template: str) -> str:
    """A task template's :func:`action_text` (its object placeholders masked as grounded
    phrases would be; ``{prep}`` and ``{pos}`` filled with a word)."""
    fields = [f for _, f, _, _ in string.Formatter().parse(template) if f]
    stand_in = {f: _WORDS.get(f, f"object{i}") for i, f in enumerate(fields)}
    return action_text(template.format(**stand_in), [v for f, v in stand_in.items() if f not in _WORDS])


INSTRUCTIONS_FILE = "instructions.json"
"""The instruction bank's file name beside a checkpoint (``sadiff-data instructions``)."""
_BANK_FORMAT = "sadiff-instructions"


class InstructionBankError(ValueError):
    """An instruction bank file that is missing or malformed."""


def save_instruction_bank(path: str | Path, templates: Mapping[str, Sequence[str]]) -> Path:
    """Write skill → instruction templates (the instructions a model was trained on) as JSON,
    atomically (temp file, then rename)."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(
        json.dumps(
            {"format": _BANK_FORMAT, "version": 1, "skills": {s: list(ts) for s, ts in templates.items()}}, indent=1
        )
        + "\n"
    )
    tmp.replace(path)
    return path


def load_instruction_bank(path: str | Path) -> dict[str, list[str]]:
    """skill → instruction templates, from a file of :func:`save_instruction_bank`."""
    try:
        d = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InstructionBankError(
            f"no instruction bank at {path} (make one with `sadiff-data instructions --checkpoint DIR`)"
        ) from None
    except json.JSONDecodeError as e:
        raise InstructionBankError(f"{path} is not JSON: {e}") from None
    if not isinstance(d, dict) or d.get("format") != _BANK_FORMAT or d.get("version") != 1:
        raise InstructionBankError(f"{path}: not a {_BANK_FORMAT} file of version 1")
    skills = d.get("skills")
    if not isinstance(skills, dict) or not all(
        isinstance(ts, list) and all(isinstance(t, str) for t in ts) for ts in skills.values()
    ):
        raise InstructionBankError(f"{path}: 'skills' must map each skill to a list of template strings")
    return {s: list(ts) for s, ts in skills.items()}


class InstructionFit:
    """The scope model: nearest known requests, in the text encoder's sentence space.

    Args:
        templates: skill → its instruction templates (:func:`load_instruction_bank`).
        config: the calibration and the bank's size.
        encoder: a :class:`~sadiff_core.model.text.TextEncoder` (default: the shared one).
    """

    def __init__(self, templates: Mapping[str, Sequence[str]], config: FitConfig | None = None, encoder=None) -> None:
        if not templates or not any(templates.values()):
            raise ValueError("InstructionFit needs at least one skill with instruction templates")
        self.config = config or FitConfig()
        self._encoder = encoder
        self._bank: list[tuple[str, str]] = []  # (skill or "none", masked request), unique
        self._seen: set[tuple[str, str]] = set()
        for skill, ts in templates.items():
            for t in ts:
                self._add(skill, template_actions(t))
        self._skills = [s for s in templates if templates[s]]
        self._add_generated()
        self._emb: np.ndarray | None = None  # (N, 384) unit rows
        self._labels = np.array([lab for lab, _ in self._bank])
        self._inside = self._labels != NONE  # (N,) the in-scope requests
        self._lock = threading.Lock()

    def _add(self, label: str, action: str) -> None:
        if action.strip(" it") and (label, action) not in self._seen:
            self._seen.add((label, action))
            self._bank.append((label, action))

    def _add_generated(self) -> None:
        from sadiff_core.language.paraphrase import FRAMES, NEUTRAL_AMONG, generate, out_of_scope

        rng = np.random.default_rng(self.config.seed)
        stand_in = {"O": "red block", "D": "blue plate", "P": "door", "F": "black cabinet"}
        mask = list(stand_in.values())
        for skill in self._skills:
            if skill not in FRAMES:
                continue
            phrases = {k: v for k, v in stand_in.items() if ("P" in k or "F" in k) == skill.endswith("opening")}
            for text, explicit in generate(skill, phrases, rng, self.config.paraphrases_per_skill):
                # A request that says where but not how is known as each skill it may mean, so
                # that the words alone stay even between them and the scene decides.
                for label in (skill,) if explicit else NEUTRAL_AMONG.get(skill, (skill,)):
                    self._add(label, action_text(text, mask))
        for text in out_of_scope(stand_in, rng, self.config.out_of_scope):
            self._add(NONE, action_text(text, mask))

    @property
    def skills(self) -> list[str]:
        """The skills with known instructions, in order."""
        return list(self._skills)

    @property
    def known(self) -> list[tuple[str, str]]:
        """(skill or "none", masked request) pairs compared against."""
        return list(self._bank)

    def _sentences(self, texts: list[str]) -> np.ndarray:
        if self._encoder is None:
            from sadiff_core.model.text import get_text_encoder

            self._encoder = get_text_encoder()
        v = self._encoder.sentence(texts).detach().cpu().numpy().astype(np.float64)
        return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)

    def _bank_embeddings(self) -> np.ndarray:
        """(N, 384) unit rows of the bank; with the default encoder, kept on disk between
        processes (:mod:`sadiff_core.model.sentence_cache`): embedding it takes seconds."""
        from sadiff_core.model.sentence_cache import cached_sentences
        from sadiff_core.model.text import TextEncoder, get_text_encoder

        texts = [a for _, a in self._bank]
        if self._encoder is None:
            self._encoder = get_text_encoder()
        if not isinstance(self._encoder, TextEncoder):  # one's own encoder: nothing to key it by
            return self._sentences(texts)
        return cached_sentences(texts, self._sentences, self._encoder.identity)

    def in_scope_probability(self, s_in: float, s_out: float) -> float:
        """σ(w_in · s_in + w_out · s_out + bias) (:attr:`FitConfig.weights`)."""
        w_in, w_out, b = self.config.weights
        return float(1.0 / (1.0 + np.exp(-(w_in * s_in + w_out * s_out + b))))

    def score(self, instruction: str, phrases: Sequence[str]) -> Fit:
        """The fit of ``instruction`` whose grounded object phrases are ``phrases``."""
        with self._lock:
            if self._emb is None:
                self._emb = self._bank_embeddings()
        cfg = self.config
        action = action_text(instruction, phrases)
        if (
            not action.strip(" it")
            or _QUESTION.match(action)
            or _NEGATED.match(action)
            or _UNDOABLE.match(action)
            or asks_to_close(action)
        ):  # nothing a skill does
            return Fit(action, -1.0, "", "", cfg.min_in_scope, False)
        sims = self._emb @ self._sentences([action])[0]
        inside = self._inside
        i_in = int(np.flatnonzero(inside)[np.argmax(sims[inside])])
        s_in = float(sims[i_in])
        s_out = float(sims[~inside].max()) if (~inside).any() else -1.0
        i_out = int(np.flatnonzero(~inside)[np.argmax(sims[~inside])]) if (~inside).any() else i_in
        top = np.flatnonzero(inside)[np.argsort(-sims[inside], kind="stable")[: cfg.k]]
        w = np.exp((sims[top] - sims[top].max()) / cfg.temperature)
        knn = {s: float(w[self._labels[top] == s].sum() / w.sum()) for s in self._skills}
        near = np.argsort(-sims, kind="stable")[:5]
        p = self.in_scope_probability(s_in, s_out)
        return Fit(
            action,
            s_in,
            self._bank[i_in][0],
            self._bank[i_in][1],
            cfg.min_in_scope,
            p >= cfg.min_in_scope,
            s_out,
            self._bank[i_out][1],
            p,
            knn,
            tuple((self._bank[j][0], self._bank[j][1], float(sims[j])) for j in near),
        )
