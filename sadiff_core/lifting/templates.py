"""Skill templates ψ (the paper's trajectory priors) and their alignment to a scene, φ.

A template is the mean normalised 3D trajectory of the target's centroid over a skill's
training demos, built offline (:func:`build_templates`) the way the paper builds them: each
demo's ground-truth flow is lifted with its first depth frame (:func:`fit_rigid_motion` at
λ = 0; the paper uses pseudo-depth from DepthAnythingV2 where we have the simulator's depth),
and the lifted centroid path is normalised.

Normalisation, the skill frame. The paper aligns ψ "through translation and scaling based on
the initial configuration of the task-related object". Its IsaacSkill scenes keep each task's
layout; ours randomise where the objects stand, so a mean over base-frame paths would average
a push to the left with a push to the right. The frame therefore also turns about the
vertical: origin at the target's first-frame centroid o, x̂ the horizontal direction from the
target to the task's other object (the destination, the goal region, the fixture a part opens
out of), ẑ up, ŷ = ẑ × x̂; horizontal coordinates are divided by the horizontal distance D
from target to that object, heights stay in metres (the oracles lift to fixed clearances, not
to heights that grow with D):

    ψ_t = ( (c_t − o)·x̂ / D,  (c_t − o)·ŷ / D,  (c_t − o)·ẑ )          (T, 3)
    φ_t = o + D (ψ_t,x x̂ + ψ_t,y ŷ) + ψ_t,z ẑ                             (base frame, m)

Mirroring. Some skills move either way across x̂ (a sliding door opens to the left or to the
right), which a plain mean would cancel out. Each demo's path is mirrored across x̂ so that it
ends on the +ŷ side before averaging; at deployment the prior is mirrored to the side the
flow itself goes (the sign of ŷ at the end of the path lifted without prior).

Whether dividing by D makes a skill's demos more alike is measured, not assumed: a drawer
pulls out ~10 cm however far its handle is from the cabinet's centre. :func:`build_templates`
normalises each skill both ways and keeps the one whose demos spread least relative to the
motion (``scale`` "reference" = divide by D, "metric" = metres); the choice is stored with ψ.

Every object position here comes from depth points, as a robot would measure it: the target's
from its back-projected keypoints, the other object's as the median of the depth points on its
detection (:func:`~sadiff_core.detect.detection_points_base`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sadiff_core.lifting.solver import LiftConfig, fit_rigid_motion

__all__ = ["SkillFrame", "SkillTemplates", "TemplateError", "build_templates", "centroid_path_cam", "relative_spread", "FORMAT", "SCALES"]

FORMAT = "sadiff-skill-templates"
_MIN_DISTANCE_M = 0.02
SCALES = ("reference", "metric")


class TemplateError(ValueError):
    """A template file or request that cannot be used."""


@dataclass(frozen=True)
class SkillFrame:
    """The skill frame of one scene (see the module docstring).

    Attributes:
        origin_base_m: (3,) the target's first-frame centroid o. x_axis, y_axis: (3,) unit
            horizontal axes in the base frame. scale_m: D, horizontal target → reference
            distance (at least 2 cm).
    """

    origin_base_m: np.ndarray
    x_axis: np.ndarray
    y_axis: np.ndarray
    scale_m: float

    @classmethod
    def from_objects(cls, target_base_m: np.ndarray, reference_base_m: np.ndarray | None) -> "SkillFrame":
        """The frame from the target's and the reference object's centroids (base frame, m).

        Without a reference (or one straight above the target) x̂ is the base x axis and D = 1.
        """
        o = np.asarray(target_base_m, np.float64)
        d = np.zeros(3) if reference_base_m is None else np.asarray(reference_base_m, np.float64) - o
        d[2] = 0.0
        dist = float(np.linalg.norm(d))
        if reference_base_m is None or dist < 1e-6:
            x, dist = np.array([1.0, 0.0, 0.0]), 1.0
        else:
            x = d / dist
        y = np.cross([0.0, 0.0, 1.0], x)
        return cls(o, x, y, max(dist, _MIN_DISTANCE_M))

    def normalise(self, path_base_m: np.ndarray, scale: str = "reference") -> np.ndarray:
        """Base-frame path (T, 3) → template coordinates (T, 3); ``scale`` "reference" divides by D, "metric" does not."""
        rel = np.asarray(path_base_m, np.float64) - self.origin_base_m
        d = self._divisor(scale)
        return np.stack([rel @ self.x_axis / d, rel @ self.y_axis / d, rel[:, 2]], -1)

    def denormalise(self, psi: np.ndarray, scale: str = "reference") -> np.ndarray:
        """Template (T, 3) → base-frame prior path φ (T, 3), metres."""
        psi = np.asarray(psi, np.float64)
        d = self._divisor(scale)
        return (self.origin_base_m + d * (psi[:, :1] * self.x_axis + psi[:, 1:2] * self.y_axis)
                + psi[:, 2:3] * np.array([0.0, 0.0, 1.0]))

    def _divisor(self, scale: str) -> float:
        if scale not in SCALES:
            raise TemplateError(f"template scale {scale!r}; accepted: {', '.join(SCALES)}")
        return self.scale_m if scale == "reference" else 1.0


@dataclass
class SkillTemplates:
    """ψ ∈ R^{Ns×T×3} with how it was made.

    Attributes:
        psi: skill → (T, 3) mean normalised path. std: skill → (T, 3) its per-frame spread.
        n_demos: skill → demos averaged. scale: skill → "reference" or "metric" (module docstring).
        source: the store and settings used.
    """

    psi: dict[str, np.ndarray]
    std: dict[str, np.ndarray]
    n_demos: dict[str, int]
    scale: dict[str, str]
    source: dict = field(default_factory=dict)

    @property
    def skills(self) -> list[str]:
        return list(self.psi)

    def prior_base(self, skill: str, frame: SkillFrame, rough_path_base_m: np.ndarray | None = None) -> np.ndarray:
        """φ (T, 3) in the base frame for ``skill`` in the scene of ``frame``.

        ``rough_path_base_m`` (T, 3): the target's path lifted without prior; the prior is
        mirrored to the side of x̂ it ends on (not mirrored without it).
        """
        if skill not in self.psi:
            raise TemplateError(f"no template for skill {skill!r}; templates exist for: {', '.join(self.psi)}")
        psi = self.psi[skill].copy()
        if rough_path_base_m is not None and frame.normalise(rough_path_base_m, self.scale[skill])[-1, 1] < 0:
            psi[:, 1] *= -1.0
        return frame.denormalise(psi, self.scale[skill])

    def to_dict(self) -> dict:
        return {"format": FORMAT, "version": 1,
                "frame": "skill frame: (along target→reference / D, across / D, height m), see sadiff_core/lifting/templates.py",
                "skills": {s: {"psi": self.psi[s].round(6).tolist(), "std": self.std[s].round(6).tolist(), "n_demos": self.n_demos[s],
                               "scale": self.scale[s]}
                           for s in self.psi},
                "source": self.source}

    def save(self, path: str | os.PathLike) -> Path:
        """Write JSON atomically (temp file, then rename)."""
        path = Path(path)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1))
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "SkillTemplates":
        try:
            d = json.loads(Path(path).read_text())
        except FileNotFoundError:
            raise TemplateError(f"no template file at {path} (make one with `sadiff-data templates`)") from None
        except json.JSONDecodeError as e:
            raise TemplateError(f"{path} is not JSON: {e}") from None
        return cls.from_dict(d, str(path))

    @classmethod
    def from_dict(cls, d: dict, where: str = "templates") -> "SkillTemplates":
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise TemplateError(f"{where}: not a {FORMAT} file (its 'format' is {d.get('format') if isinstance(d, dict) else d!r})")
        psi, std, n, scale = {}, {}, {}, {}
        for s, e in d.get("skills", {}).items():
            p = np.asarray(e.get("psi"), np.float64)
            if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
                raise TemplateError(f"{where}: skill {s!r} needs a finite (T, 3) 'psi', got shape {p.shape}")
            psi[s], std[s], n[s] = p, np.asarray(e.get("std", np.zeros_like(p)), np.float64), int(e.get("n_demos", 0))
            scale[s] = e.get("scale", "reference")
            if scale[s] not in SCALES:
                raise TemplateError(f"{where}: skill {s!r} has scale {scale[s]!r}; accepted: {', '.join(SCALES)}")
        if not psi:
            raise TemplateError(f"{where}: holds no skills")
        lens = {v.shape[0] for v in psi.values()}
        if len(lens) != 1:
            raise TemplateError(f"{where}: templates of different lengths {sorted(lens)}")
        return cls(psi, std, n, scale, d.get("source", {}))


def centroid_path_cam(points_cam_m: np.ndarray, weights0: np.ndarray, T_cam: np.ndarray) -> np.ndarray:
    """The moved centroid of the first-frame points: points (N, 3), weights (N,), T (..., T, 4, 4) → (..., T, 3)."""
    ok = (weights0 > 0) & np.all(np.isfinite(points_cam_m), -1)
    c = points_cam_m[ok].mean(0)
    return np.einsum("...ij,j->...i", T_cam[..., :3, :3], c) + T_cam[..., :3, 3]


def _reference_centroid(obs, boxes: dict, target: str) -> np.ndarray | None:
    from sadiff_core.detect import detection_points_base

    for name, box in boxes.items():
        if name == target:
            continue
        pts = detection_points_base(obs, box)
        if len(pts):
            return np.median(pts, axis=0)
    return None


def build_templates(store: str | os.PathLike, *, skills: list[str] | None = None, lift: LiftConfig | None = None,
                    max_residual_px: float = 1.0, progress: bool = True) -> SkillTemplates:
    """Templates from the demos of a ``sadiff-data generate`` store (lifting each ground-truth flow).

    A demo whose lifting fails — a frame with enough points that did not converge, or an RMS
    reprojection error above ``max_residual_px`` (the flows are exact and so is the depth, so a
    correct lift fits to a small fraction of a pixel) — is left out and counted in ``source``.
    """
    from tqdm import tqdm

    from sadiff_core.boxes import Box
    from sadiff_core.data.store import DemoDataset
    from sadiff_core.observation import Observation

    ds = DemoDataset(store)
    if len(ds) == 0:
        raise TemplateError(f"{store} has no finished demos")
    a = {k: ds.array(k) for k in ("flow_px", "visible", "keypoints_px", "depth0_m", "K", "T_base_cam", "rgb0", "seg0",
                                  "boxes_xyxy_px", "distractor_boxes_xyxy_px")}
    names = {k: ds.array(k) for k in ("skill", "target", "box_names", "distractor_names")}
    want = set(skills) if skills else None
    paths: dict[str, dict[str, list[np.ndarray]]] = {}
    excluded: dict[str, int] = {}
    for i in tqdm(range(len(ds)), desc="templates", disable=not progress):
        skill = str(names["skill"][i])
        if want is not None and skill not in want:
            continue
        object_names = [str(s) for s in names["box_names"][i]] + [str(s) for s in names["distractor_names"][i]]
        obs = Observation(a["rgb0"][i], a["depth0_m"][i], a["K"][i], a["T_base_cam"][i], a["seg0"][i], object_names)
        X, valid = obs.points_cam(a["keypoints_px"][i])
        X[~valid] = np.nan
        w = a["visible"][i].astype(np.float64)
        res = fit_rigid_motion(X, a["flow_px"][i], a["K"][i], weights=w, config=lift)
        cfg = lift or LiftConfig()
        solvable = res.n_points >= cfg.min_points
        if np.any(solvable & ~res.converged) or np.nanmax(res.residual_px, initial=0.0) > max_residual_px:
            excluded[skill] = excluded.get(skill, 0) + 1
            continue
        c_cam = centroid_path_cam(X, valid.astype(float), res.T_cam)
        Tb = a["T_base_cam"][i]
        c_base = c_cam @ Tb[:3, :3].T + Tb[:3, 3]
        boxes = {n: Box(n, tuple(float(v) for v in b)) for n, b in zip(object_names[:4], a["boxes_xyxy_px"][i])
                 if n and np.all(np.isfinite(b))}
        ref = _reference_centroid(obs, boxes, str(names["target"][i]))
        frame = SkillFrame.from_objects(c_base[0], ref)
        for scale in SCALES:
            path = frame.normalise(c_base, scale)
            if path[-1, 1] < 0:
                path[:, 1] *= -1.0  # mirrored to end on the +ŷ side
            paths.setdefault(skill, {}).setdefault(scale, []).append(path)
    if not paths:
        raise TemplateError(f"{store} has no demos of the skills {sorted(want or [])}")
    psi, std, n, chosen = {}, {}, {}, {}
    for s, by_scale in paths.items():
        chosen[s] = min(SCALES, key=lambda k: relative_spread(np.array(by_scale[k])))
        v = np.array(by_scale[chosen[s]])
        psi[s], std[s], n[s] = v.mean(0), v.std(0), len(v)
    return SkillTemplates(psi, std, n, chosen, {"store": str(store), "demos": int(sum(n.values())), "excluded_demos": excluded,
                                                 "max_residual_px": max_residual_px})


def relative_spread(paths: np.ndarray) -> float:
    """How far a skill's normalised paths (n, T, 3) stray from their mean, relative to the
    mean's own extent: RMS over demos and frames of the deviation / RMS over frames of the mean."""
    mean = paths.mean(0)
    dev = np.sqrt(np.mean(np.sum((paths - mean) ** 2, -1)))
    return float(dev / max(np.sqrt(np.mean(np.sum(mean**2, -1))), 1e-9))
