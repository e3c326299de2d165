"""The plan record: everything one planned instruction produced, as one versioned JSON document.

The benchmark writes it, the studio draws it, the Zenoh bridge forwards it. Arrays are nested
lists in JSON and numpy arrays in Python; :meth:`Plan.from_dict` checks every field's type and
shape and says what is wrong and what it expected. Units and frames are in the field names
(``_px`` pixels of the model-resolution image, ``_m`` metres, ``_base`` the robot base frame,
``_rad`` radians, ``_s`` seconds).

Schema (``format`` = "sadiff-plan", ``version`` = 1):

| field | type / shape | meaning |
|---|---|---|
| id | str | unique id (32 hex digits) |
| created_utc | str | ISO time |
| instruction | str | what the operator typed |
| scene | {task, seed, variant} | the episode planned in (task may be "" for a real scene) |
| checkpoint | {path, weights_sha256} | the flow model used |
| boxes | [{name, xyxy_px, phrase}] | the detector's named boxes; target | str: the moved object's name |
| skill | str; skill_probs {skill: p} | the predicted (or forced) skill and the classifier's probabilities |
| p_sliding | float or null | how sliding the target part looked (`sadiff_core.perception.articulation`; null: not read) |
| keypoints_px | (N, 2) | first-frame keypoints on the target |
| flows_px | (S, T, N, 2) | every flow sample; best: int, the sample executed |
| intermediates_px | (steps, T, N, 2) or null | the best sample after each DDIM step |
| lam, use_prior | float, bool | the prior weight λ and whether the prior was used |
| prior_base_m | (T, 3) or null | the aligned prior φ of the best sample |
| sweeps_area | bool | the push goes on sweeping its flat destination (a wipe: `sadiff_core.planner.sweeps_reference`) |
| notes | [str] | what the motion left out and runs without (a sweep's strokes the arm cannot make) |
| T_base_obj_rel | (T, 4, 4) | lifted T_{1→t} of the target, base frame |
| centroid_base_m | (T, 3) | the target's lifted centroid per frame |
| residual_px | (T,) | RMS reprojection error per frame; converged (T,) bool |
| sample_scores | (S,) | lifting score per sample (lower is better) |
| robot | str; joint_names [str] | the arm |
| T_base_tcp | (K, 4, 4) | the end-effector path, one pose per control tick |
| q_rad, qd_rad_s | (K, n) | joint positions and velocities; dt_s: float, the tick |
| gripper | [{tick, action}] | "open" / "close" events |
| feasible | bool; problems [str] | what made the plan unexecutable, if anything |
| timings_s | {stage: s} | detection, skill, diffusion, lifting, ik, … |
| subtasks | [{instruction, skill, plan_id}] | the decomposition of a long-horizon instruction |
| attempt | {} or {index, max, previous} | a closed loop's attempt (1-based) of at most max; previous: [{plan_id, met, reason}] |
"""

from __future__ import annotations

import json
import os
import uuid
from dataclasses import MISSING, dataclass, field, fields
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Plan", "PlanError", "FORMAT", "VERSION"]

FORMAT = "sadiff-plan"
VERSION = 1


class PlanError(ValueError):
    """A malformed plan record."""


# name → (shape pattern, dtype kind); letters are sizes that must agree across fields.
_ARRAYS: dict[str, tuple[tuple, str]] = {
    "keypoints_px": (("N", 2), "f"),
    "flows_px": (("S", "T", "N", 2), "f"),
    "intermediates_px": (("D", "T", "N", 2), "f"),
    "prior_base_m": (("T", 3), "f"),
    "T_base_obj_rel": (("T", 4, 4), "f"),
    "centroid_base_m": (("T", 3), "f"),
    "residual_px": (("T",), "f"),
    "converged": (("T",), "b"),
    "sample_scores": (("S",), "f"),
    "T_base_tcp": (("K", 4, 4), "f"),
    "q_rad": (("K", "J"), "f"),
    "qd_rad_s": (("K", "J"), "f"),
}
_OPTIONAL_ARRAYS = {"intermediates_px", "prior_base_m"}


@dataclass
class Plan:
    """One plan (see the module docstring for every field)."""

    instruction: str
    scene: dict
    checkpoint: dict
    boxes: list[dict]
    target: str
    skill: str
    skill_probs: dict[str, float]
    keypoints_px: np.ndarray
    flows_px: np.ndarray
    best: int
    lam: float
    use_prior: bool
    T_base_obj_rel: np.ndarray
    centroid_base_m: np.ndarray
    residual_px: np.ndarray
    converged: np.ndarray
    sample_scores: np.ndarray
    robot: str
    joint_names: list[str]
    T_base_tcp: np.ndarray
    q_rad: np.ndarray
    qd_rad_s: np.ndarray
    dt_s: float
    gripper: list[dict] = field(default_factory=list)
    feasible: bool = True
    problems: list[str] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)
    subtasks: list[dict] = field(default_factory=list)
    attempt: dict = field(default_factory=dict)
    intermediates_px: np.ndarray | None = None
    prior_base_m: np.ndarray | None = None
    sweeps_area: bool = False
    notes: list[str] = field(default_factory=list)
    p_sliding: float | None = None
    id: str = field(default_factory=lambda: uuid.uuid4().hex)
    created_utc: str = field(default_factory=lambda: datetime.now(timezone.utc).isoformat(timespec="seconds"))

    def __post_init__(self) -> None:
        self.validate()

    # ------------------------------------------------------------------ checks
    def validate(self) -> None:
        """Raise :class:`PlanError` naming the first field that is wrong."""
        sizes: dict[str, int] = {}
        for name, (pattern, kind) in _ARRAYS.items():
            v = getattr(self, name)
            if v is None:
                if name in _OPTIONAL_ARRAYS:
                    continue
                raise PlanError(f"plan field {name!r} is missing; expected an array of shape {_pattern(pattern)}")
            a = np.asarray(v)
            if kind == "f":
                if not np.issubdtype(a.dtype, np.number):
                    raise PlanError(f"plan field {name!r} must be numeric, got dtype {a.dtype}")
                a = a.astype(np.float32 if name in ("flows_px", "intermediates_px") else np.float64)
                if name not in ("residual_px", "sample_scores", "prior_base_m") and not np.all(np.isfinite(a)):
                    raise PlanError(f"plan field {name!r} holds NaN or infinite values")
            else:
                if a.dtype != bool:
                    raise PlanError(f"plan field {name!r} must be booleans, got dtype {a.dtype}")
            if a.ndim != len(pattern):
                raise PlanError(f"plan field {name!r} must have shape {_pattern(pattern)}, got {a.shape}")
            for dim, want in zip(a.shape, pattern):
                if isinstance(want, int):
                    if dim != want:
                        raise PlanError(f"plan field {name!r} must have shape {_pattern(pattern)}, got {a.shape}")
                elif sizes.setdefault(want, dim) != dim:
                    raise PlanError(
                        f"plan field {name!r} has {want} = {dim} where other fields have {want} = {sizes[want]} "
                        f"(shape {_pattern(pattern)}, got {a.shape})"
                    )
            setattr(self, name, a)
        if self.p_sliding is not None and not (
            isinstance(self.p_sliding, (int, float)) and 0.0 <= float(self.p_sliding) <= 1.0
        ):
            raise PlanError(f"plan field 'p_sliding' must be a probability in [0, 1] or null, got {self.p_sliding!r}")
        if not isinstance(self.instruction, str) or not self.instruction.strip():
            raise PlanError("plan field 'instruction' must be a non-empty string")
        if not 0 <= int(self.best) < sizes["S"]:
            raise PlanError(f"plan field 'best' must index one of the {sizes['S']} flow samples, got {self.best}")
        if len(self.joint_names) != sizes["J"]:
            raise PlanError(f"plan field 'joint_names' names {len(self.joint_names)} joints but q_rad has {sizes['J']}")
        if not (isinstance(self.dt_s, (int, float)) and self.dt_s > 0):
            raise PlanError(f"plan field 'dt_s' must be a positive number of seconds, got {self.dt_s!r}")
        if not (isinstance(self.lam, (int, float)) and np.isfinite(self.lam) and self.lam >= 0):
            raise PlanError(f"plan field 'lam' must be a number ≥ 0, got {self.lam!r}")
        if not isinstance(self.scene, dict) or not {"task", "seed", "variant"} <= set(self.scene):
            raise PlanError(f"plan field 'scene' must hold task, seed and variant, got {self.scene!r}")
        for b in self.boxes:
            if not (isinstance(b, dict) and isinstance(b.get("name"), str) and len(b.get("xyxy_px", ())) == 4):
                raise PlanError(f"every box must be {{name: str, xyxy_px: [x0, y0, x1, y1], phrase: str}}, got {b!r}")
        for e in self.gripper:
            if not (
                isinstance(e, dict)
                and e.get("action") in ("open", "close")
                and isinstance(e.get("tick"), int)
                and 0 <= e["tick"] <= sizes["K"]
            ):
                raise PlanError(
                    f"every gripper event must be {{tick: int in 0..{sizes['K']}, action: 'open'|'close'}}, got {e!r}"
                )

        if self.attempt:
            a = self.attempt
            if not (
                isinstance(a, dict)
                and isinstance(a.get("index"), int)
                and isinstance(a.get("max"), int)
                and 1 <= a["index"] <= a["max"]
                and isinstance(a.get("previous", []), list)
            ):
                raise PlanError(
                    "plan field 'attempt' must be {} or {index: int ≥ 1, max: int ≥ index, previous: "
                    f"[{{plan_id, met, reason}}]}}, got {a!r}"
                )

    @property
    def attempt_label(self) -> str:
        """ "attempt 2 of up to 4" for a closed loop's re-plan, "" for a plan made once."""
        return f"attempt {self.attempt['index']} of up to {self.attempt['max']}" if self.attempt else ""

    @property
    def target_phrase(self) -> str:
        """How people name the moved object: its box's phrase ("the white cup" reads better
        than the scene's internal name "src"); the name where no box has a phrase."""
        box = next((b for b in self.boxes if b["name"] == self.target), None)
        return (box or {}).get("phrase") or self.target

    def gripper_per_tick(self, open_m: float) -> np.ndarray:
        """(K,) commanded finger opening per tick from the events (open before the first event)."""
        g = np.full(len(self.q_rad), float(open_m))
        for e in sorted(self.gripper, key=lambda e: e["tick"]):
            g[e["tick"] :] = e.get("target_m", open_m if e["action"] == "open" else 0.0)
        return g

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        out: dict[str, Any] = {"format": FORMAT, "version": VERSION}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), separators=(",", ":"), default=_json_default)

    @classmethod
    def from_dict(cls, d: Any) -> "Plan":
        if not isinstance(d, dict):
            raise PlanError(f"a plan must be a JSON object, got {type(d).__name__}")
        if d.get("format") != FORMAT:
            raise PlanError(f"not a plan record: 'format' is {d.get('format')!r}, expected {FORMAT!r}")
        if d.get("version") != VERSION:
            raise PlanError(f"plan version {d.get('version')!r} is not supported; this build reads version {VERSION}")
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names - {"format", "version"})
        if unknown:
            raise PlanError(f"unknown plan fields {unknown}; accepted: {', '.join(sorted(names))}")
        missing = sorted(
            f.name for f in fields(cls) if f.name not in d and f.default is MISSING and f.default_factory is MISSING
        )
        if missing:
            raise PlanError(f"plan record lacks fields {missing}")
        kw = {k: v for k, v in d.items() if k in names}
        try:
            for name, (_, kind) in _ARRAYS.items():
                if kw.get(name) is not None:
                    kw[name] = np.asarray(kw[name], dtype=bool if kind == "b" else np.float64)
        except (TypeError, ValueError) as e:
            raise PlanError(f"plan field {name!r} is not a rectangular numeric array: {e}") from None
        return cls(**kw)

    @classmethod
    def from_json(cls, text: str) -> "Plan":
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise PlanError(f"plan is not valid JSON: {e}") from None
        return cls.from_dict(d)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the JSON atomically (temp file, then rename), so a reader never sees half a plan."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(self.to_json())
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Plan":
        return cls.from_json(Path(path).read_text())


def _pattern(p: tuple) -> str:
    return "(" + ", ".join(str(x) for x in p) + ")"


def _json_default(o: Any):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")
