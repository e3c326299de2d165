"""The optional decomposer: an OpenAI-compatible chat endpoint with JSON-schema output.

Off by default (the studio uses :class:`~sadiff_core.language.decompose.RuleDecomposer`). Point it at
any server that speaks ``POST {base_url}/chat/completions`` with ``response_format`` of type
``json_schema`` (a local model server such as vLLM, llama.cpp's server or Ollama's OpenAI
endpoint): the schema lists the suite's skills and the scene's object names, so the answer
can only name things that exist; it is validated again here. The scene goes in the prompt as
the objects' phrases, their observed 3D centres and their moving parts.

Nothing is contacted unless a base URL is configured; the API key, if any, is read from the
environment variable named in the config, never stored.
"""

from __future__ import annotations

import json
import os
import urllib.error
import urllib.request
from collections.abc import Sequence
from dataclasses import dataclass

from sadiff_core.language.decompose import DecompositionError, SceneFacts, Subtask, subtask_sentence
from sadiff_core.perception.detect import DescribedObject, is_part_of

__all__ = ["LLMDecomposerConfig", "LLMDecomposer", "decomposition_schema"]

SKILLS = ("pick_place", "pouring", "pushing", "slide_opening", "hinge_opening")


@dataclass(frozen=True)
class LLMDecomposerConfig:
    """Attributes:
    base_url: the endpoint's base, e.g. ``http://127.0.0.1:8000/v1`` (required).
    model: the model name the server expects.
    api_key_env: environment variable holding a bearer token ("" or unset: none sent).
    timeout_s: seconds to wait for the answer. max_subtasks: longest answer accepted.
    """

    base_url: str
    model: str = "default"
    api_key_env: str = "SADIFF_DECOMPOSER_API_KEY"
    timeout_s: float = 30.0
    max_subtasks: int = 8

    def __post_init__(self) -> None:
        if not self.base_url.startswith(("http://", "https://")):
            raise ValueError(f"base_url must be an http(s) URL such as http://127.0.0.1:8000/v1, got {self.base_url!r}")
        if not 0 < self.timeout_s <= 600:
            raise ValueError(f"timeout_s must lie in (0, 600], got {self.timeout_s}")


def decomposition_schema(names: Sequence[str], max_subtasks: int = 8) -> dict:
    """The JSON schema of an answer: ``{"subtasks": [{"skill", "target", "reference"}]}``."""
    return {
        "type": "object",
        "properties": {"subtasks": {
            "type": "array", "minItems": 1, "maxItems": max_subtasks,
            "items": {"type": "object", "additionalProperties": False,
                      "required": ["skill", "target", "reference"],
                      "properties": {"skill": {"type": "string", "enum": list(SKILLS)},
                                     "target": {"type": "string", "enum": list(names)},
                                     "reference": {"type": "string", "enum": [*names, ""]}}}}},
        "required": ["subtasks"], "additionalProperties": False,
    }  # fmt: skip


def _scene_text(objects: Sequence[DescribedObject], facts: SceneFacts) -> str:
    lines = []
    for o in objects:
        c = facts.centre(o.name)
        where = "not observed" if c is None else f"centre x {c[0]:.2f} y {c[1]:.2f} z {c[2]:.2f} m"
        owner = next((f.name for f in objects if is_part_of(o, f)), "")
        kind = facts.joint_kinds.get(o.name, "")
        part = f"; moving part of {owner} on a {kind} joint" if owner and kind else ""
        lines.append(f"- {o.name}: {', '.join(o.descriptors)} ({where}{part})")
    return "\n".join(lines)


SYSTEM_PROMPT = """You decompose a robot instruction into an ordered list of single-skill subtasks.
Skills: pick_place (grasp target, put it in or on reference), pouring (pour from target into
reference), pushing (push target to reference), slide_opening (pull a drawer or slide a door or
lid open: target is the moving part, reference its fixture), hinge_opening (swing a door or lid open).
Rules: a drawer, or a fixture with a door or lid, must be opened before anything is put into it;
positions are in the robot's base frame (x forward, y left, z up), so "lower" means smaller z.
Use only the object names listed. Answer with JSON only."""


class LLMDecomposer:
    """Decomposes through an OpenAI-compatible endpoint (see the module docstring)."""

    def __init__(self, config: LLMDecomposerConfig) -> None:
        self.config = config

    def decompose(
        self, instruction: str, objects: Sequence[DescribedObject], facts: SceneFacts | None = None
    ) -> list[Subtask]:
        """Raises:
        DecompositionError: the endpoint is unreachable, answers an error, or answers
            something outside the schema (the message says which).
        """
        facts = facts or SceneFacts()
        if not isinstance(instruction, str) or not instruction.strip():
            raise DecompositionError("the instruction is empty: say what the robot should do")
        names = [o.name for o in objects]
        body = {
            "model": self.config.model,
            "temperature": 0,
            "messages": [
                {"role": "system", "content": SYSTEM_PROMPT},
                {
                    "role": "user",
                    "content": f"Objects:\n{_scene_text(objects, facts)}\n\nInstruction: {instruction.strip()}",
                },
            ],
            "response_format": {
                "type": "json_schema",
                "json_schema": {
                    "name": "decomposition",
                    "strict": True,
                    "schema": decomposition_schema(names, self.config.max_subtasks),
                },
            },
        }
        answer = self._post(body)
        try:
            content = answer["choices"][0]["message"]["content"]
            steps = json.loads(content)["subtasks"]
        except (KeyError, IndexError, TypeError, json.JSONDecodeError) as e:
            raise DecompositionError(
                f"the decomposer's answer is not a chat completion holding the JSON "
                f'{{"subtasks": [...]}} ({type(e).__name__}: {e})'
            ) from None
        if not isinstance(steps, list) or not 1 <= len(steps) <= self.config.max_subtasks:
            raise DecompositionError(
                f"the decomposer answered {len(steps) if isinstance(steps, list) else steps!r} "
                f"subtasks; 1…{self.config.max_subtasks} are accepted"
            )
        out = []
        for k, st in enumerate(steps):
            if not isinstance(st, dict):
                raise DecompositionError(f"subtask {k} of the decomposer's answer is not an object")
            skill, target, ref = st.get("skill"), st.get("target"), st.get("reference", "")
            if skill not in SKILLS:
                raise DecompositionError(f"subtask {k}: unknown skill {skill!r}; accepted: {', '.join(SKILLS)}")
            if target not in names or (ref and ref not in names):
                raise DecompositionError(
                    f"subtask {k} names {target!r} / {ref!r}, not objects of the scene ({', '.join(names)})"
                )
            out.append(
                Subtask(
                    skill,
                    target,
                    ref or "",
                    subtask_sentence(skill, target, ref or "", objects),
                    instruction.strip() if len(steps) == 1 else "",
                    f"by {self.config.model}",
                )
            )
        return out

    def _post(self, body: dict) -> dict:
        url = self.config.base_url.rstrip("/") + "/chat/completions"
        headers = {"Content-Type": "application/json"}
        key = os.environ.get(self.config.api_key_env, "") if self.config.api_key_env else ""
        if key:
            headers["Authorization"] = f"Bearer {key}"
        req = urllib.request.Request(url, json.dumps(body).encode(), headers, method="POST")
        try:
            with urllib.request.urlopen(req, timeout=self.config.timeout_s) as r:
                return json.loads(r.read().decode("utf-8"))
        except urllib.error.HTTPError as e:
            detail = e.read().decode("utf-8", "replace")[:300]
            raise DecompositionError(f"the decomposer at {url} answered HTTP {e.code}: {detail}") from None
        except (urllib.error.URLError, TimeoutError, OSError) as e:
            raise DecompositionError(f"the decomposer at {url} could not be reached: {e}") from None
        except json.JSONDecodeError:
            raise DecompositionError(f"the decomposer at {url} answered something that is not JSON") from None
