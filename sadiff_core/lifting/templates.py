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

Mirroring and modes. Some skills move either way across x̂ (a sliding door opens to the left
or to the right), which a plain mean would cancel out: each demo's path is mirrored across x̂
so that it ends on the +ŷ side before averaging. Some skills hold distinct motions (a drawer
pulls out, a sliding door moves sideways): their demos are clustered into a few modes. At
deployment the mode (and mirror) nearest the path lifted without prior is retrieved — the
"retrieval" of skill-retrieval, made literal.

Whether dividing by D makes a skill's demos more alike is measured, not assumed: a drawer
pulls out ~10 cm however far its handle is from the cabinet's centre. :func:`build_templates`
builds each skill's template both ways (``scale`` "reference" = divide by D, "metric" =
metres) and keeps the one that, aligned back into every demo's own scene, predicts the demos'
paths with the smaller RMS error in metres; the choice and both errors are stored with ψ.

Every object position here comes from depth points, as a robot would measure it: the target's
from its back-projected keypoints, the other object's as the median of the depth points on its
detection (:func:`~sadiff_core.perception.detect.detection_points_base`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from sadiff_core.lifting.solver import LiftConfig, fit_rigid_motion

__all__ = [
    "SkillFrame",
    "SkillTemplates",
    "TemplateMode",
    "AlignedPrior",
    "TemplateError",
    "build_templates",
    "centroid_path_cam",
    "object_centroid_base",
    "prediction_error_m",
    "FORMAT",
    "SCALES",
]

FORMAT = "sadiff-skill-templates"
_MIN_DISTANCE_M = 0.02
SCALES = ("reference", "metric")


MIN_AXIS_COHERENCE = 0.9
"""A mode's rotation axis is used as a prior only where its demos agree this well (the length
of the mean of their unit axes)."""

MIN_AXIS_ANGLE_RAD = float(np.radians(5.0))
"""A demo turning less than this has no rotation axis worth averaging."""


def mirror_axis(axis: np.ndarray) -> np.ndarray:
    """A rotation axis (skill-frame coordinates) under the mirror ŷ → −ŷ: an axial vector, it
    flips the other two components (det(M)·M·a with M = diag(1, −1, 1))."""
    return np.array([-axis[0], axis[1], -axis[2]])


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
        return (
            self.origin_base_m
            + d * (psi[:, :1] * self.x_axis + psi[:, 1:2] * self.y_axis)
            + psi[:, 2:3] * np.array([0.0, 0.0, 1.0])
        )

    def _divisor(self, scale: str) -> float:
        if scale not in SCALES:
            raise TemplateError(f"template scale {scale!r}; accepted: {', '.join(SCALES)}")
        return self.scale_m if scale == "reference" else 1.0


@dataclass(frozen=True)
class TemplateMode:
    """One mode of a skill's demos: ψ (T, 3), its per-frame spread std (T, 3), how many demos, and
    the mean (and spread) of the object's rotation angle from its first pose, angle_rad (T,).

    axis: (3,) unit mean rotation axis in skill-frame coordinates (x̂, ŷ, ẑ; the demo's largest
    rotation, turning by +angle), of the demos that rotate at all; axis_coherence: the length of
    the mean of their unit axes (1 = all demos turn about the same axis, ~0 = no common axis).
    """

    psi: np.ndarray
    std: np.ndarray
    n_demos: int
    angle_rad: np.ndarray | None = None
    angle_std_rad: np.ndarray | None = None
    axis: np.ndarray | None = None
    axis_coherence: float = 0.0


@dataclass(frozen=True)
class AlignedPrior:
    """A template aligned into one scene.

    Attributes:
        phi_base_m: (T, 3) φ, base frame. sigma_m: (T,) its spread in metres.
        angle_rad, angle_sigma_rad: (T,) the mode's rotation angle and its spread (None if not stored).
        axis_base: (3,) the mode's rotation axis in the base frame, or None where its demos share
            no axis (coherence below :data:`MIN_AXIS_COHERENCE`) or none was stored.
    """

    phi_base_m: np.ndarray
    sigma_m: np.ndarray
    angle_rad: np.ndarray | None
    angle_sigma_rad: np.ndarray | None
    axis_base: np.ndarray | None = None


@dataclass
class SkillTemplates:
    """ψ ∈ R^{Ns×T×3} with how it was made.

    Attributes:
        modes: skill → its modes (one, or a few where the demos move in distinct ways — a
            drawer pulled out, a door slid sideways — see :func:`build_templates`).
        scale: skill → "reference" or "metric" (module docstring). source: the store and settings used.
    """

    modes: dict[str, list[TemplateMode]]
    scale: dict[str, str]
    source: dict = field(default_factory=dict)

    @property
    def skills(self) -> list[str]:
        return list(self.modes)

    @property
    def psi(self) -> dict[str, np.ndarray]:
        """skill → the mean over all its demos (the paper's ψ_s)."""
        return {s: sum(m.psi * m.n_demos for m in ms) / sum(m.n_demos for m in ms) for s, ms in self.modes.items()}

    @property
    def n_demos(self) -> dict[str, int]:
        return {s: sum(m.n_demos for m in ms) for s, ms in self.modes.items()}

    def align(
        self,
        skill: str,
        frame: SkillFrame,
        rough_path_base_m: np.ndarray | None = None,
        distance: Callable[[np.ndarray, np.ndarray], float] | None = None,
    ) -> AlignedPrior:
        """The prior of ``skill`` in the scene of ``frame``.

        Retrieval: among the skill's modes, each also mirrored across x̂, the one whose aligned
        path lies nearest to ``rough_path_base_m`` (T, 3), the target's path lifted without
        prior; without it, the most common mode unmirrored. ``distance(phi, rough)`` measures
        "nearest" (default: RMS in metres). :func:`~sadiff_core.lifting.lift.lift_flows` passes
        the RMS distance of their projections in pixels: a flow pins the path across the image
        but only weakly along the camera's rays, so a door swinging toward the camera and a lid
        lifting away can lift alike in 3D yet never project alike.
        """
        if distance is None:
            distance = lambda a, b: float(np.sqrt(np.mean(np.sum((a - b) ** 2, -1))))  # noqa: E731
        if skill not in self.modes:
            raise TemplateError(f"no template for skill {skill!r}; templates exist for: {', '.join(self.modes)}")
        sc = self.scale[skill]
        cands = []
        for m in self.modes[skill]:
            for mirror in (False, True):
                psi = m.psi.copy()
                if mirror:
                    psi[:, 1] *= -1.0
                phi = frame.denormalise(psi, sc)
                d = 0.0 if rough_path_base_m is None else distance(phi, rough_path_base_m)
                cands.append((d, -m.n_demos, mirror, phi, m))
        d, _, mirror, phi, m = min(cands, key=lambda c: (c[0], c[1], c[2]))
        sd = m.std.copy()
        if sc == "reference":
            sd[:, :2] *= frame.scale_m
        axis = None
        if m.axis is not None and m.axis_coherence >= MIN_AXIS_COHERENCE:
            a = mirror_axis(m.axis) if mirror else m.axis
            axis = a[0] * frame.x_axis + a[1] * frame.y_axis + a[2] * np.array([0.0, 0.0, 1.0])
        return AlignedPrior(phi, np.sqrt(np.mean(sd**2, axis=1)), m.angle_rad, m.angle_std_rad, axis)

    def prior_base(self, skill: str, frame: SkillFrame, rough_path_base_m: np.ndarray | None = None) -> np.ndarray:
        """φ (T, 3) of :meth:`align`."""
        return self.align(skill, frame, rough_path_base_m).phi_base_m

    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "version": 2,
            "frame": "skill frame: (along target→reference / D, across / D, height m), see sadiff_core/lifting/templates.py",
            "skills": {
                s: {
                    "scale": self.scale[s],
                    "modes": [
                        {
                            "psi": m.psi.round(6).tolist(),
                            "std": m.std.round(6).tolist(),
                            "n_demos": m.n_demos,
                            **(
                                {}
                                if m.angle_rad is None
                                else {
                                    "angle_rad": m.angle_rad.round(5).tolist(),
                                    "angle_std_rad": m.angle_std_rad.round(5).tolist(),
                                }
                            ),
                            **(
                                {}
                                if m.axis is None
                                else {"axis": m.axis.round(5).tolist(), "axis_coherence": round(m.axis_coherence, 4)}
                            ),
                        }
                        for m in ms
                    ],
                }
                for s, ms in self.modes.items()
            },
            "source": self.source,
        }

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
            raise TemplateError(
                f"{where}: not a {FORMAT} file (its 'format' is {d.get('format') if isinstance(d, dict) else d!r})"
            )
        if d.get("version") != 2:
            raise TemplateError(
                f"{where}: template version {d.get('version')!r}; this build reads version 2 "
                "(rebuild with `sadiff-data templates`)"
            )
        modes, scale, lens = {}, {}, set()
        for s, e in d.get("skills", {}).items():
            ms = []
            for k, md in enumerate(e.get("modes", [])):
                p = np.asarray(md.get("psi"), np.float64)
                sd = np.asarray(md.get("std", np.zeros_like(p)), np.float64)
                if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)) or sd.shape != p.shape:
                    raise TemplateError(
                        f"{where}: skill {s!r} mode {k} needs finite (T, 3) 'psi' and 'std', got {p.shape}, {sd.shape}"
                    )
                ang = md.get("angle_rad")
                ang = None if ang is None else np.asarray(ang, np.float64)
                ang_sd = None if ang is None else np.asarray(md.get("angle_std_rad", np.zeros_like(ang)), np.float64)
                if ang is not None and (ang.shape != (p.shape[0],) or ang_sd.shape != ang.shape):
                    raise TemplateError(
                        f"{where}: skill {s!r} mode {k}: 'angle_rad' must be ({p.shape[0]},), got {ang.shape}"
                    )
                axis = md.get("axis")
                axis = None if axis is None else np.asarray(axis, np.float64)
                if axis is not None and (axis.shape != (3,) or not np.isclose(np.linalg.norm(axis), 1.0, atol=1e-3)):
                    raise TemplateError(
                        f"{where}: skill {s!r} mode {k}: 'axis' must be a unit 3-vector, got {axis.tolist()}"
                    )
                ms.append(
                    TemplateMode(
                        p, sd, int(md.get("n_demos", 0)), ang, ang_sd, axis, float(md.get("axis_coherence", 0.0))
                    )
                )
                lens.add(p.shape[0])
            if not ms:
                raise TemplateError(f"{where}: skill {s!r} has no modes")
            scale[s] = e.get("scale", "reference")
            if scale[s] not in SCALES:
                raise TemplateError(f"{where}: skill {s!r} has scale {scale[s]!r}; accepted: {', '.join(SCALES)}")
            modes[s] = ms
        if not modes:
            raise TemplateError(f"{where}: holds no skills")
        if len(lens) != 1:
            raise TemplateError(f"{where}: templates of different lengths {sorted(lens)}")
        return cls(modes, scale, d.get("source", {}))


def centroid_path_cam(points_cam_m: np.ndarray, weights0: np.ndarray, T_cam: np.ndarray) -> np.ndarray:
    """The moved centroid of the first-frame points: points (N, 3), weights (N,), T (..., T, 4, 4) → (..., T, 3)."""
    ok = (weights0 > 0) & np.all(np.isfinite(points_cam_m), -1)
    c = points_cam_m[ok].mean(0)
    return np.einsum("...ij,j->...i", T_cam[..., :3, :3], c) + T_cam[..., :3, 3]


def object_centroid_base(obs, box) -> np.ndarray | None:
    """(3,) median of a detection's observed depth points, base frame (None when none is seen)."""
    from sadiff_core.perception.detect import detection_points_base

    pts = detection_points_base(obs, box)
    return np.median(pts, axis=0) if len(pts) else None


def _reference_centroid(obs, boxes: dict, target: str) -> np.ndarray | None:
    for name, box in boxes.items():
        if name != target:
            c = object_centroid_base(obs, box)
            if c is not None:
                return c
    return None


def build_templates(
    store: str | os.PathLike,
    *,
    skills: list[str] | None = None,
    lift: LiftConfig | None = None,
    max_residual_px: float = 1.0,
    max_modes: int = 3,
    mode_gain: float = 0.2,
    min_mode_frac: float = 0.05,
    progress: bool = True,
) -> SkillTemplates:
    """Templates from the demos of a ``sadiff-data generate`` store (lifting each ground-truth flow).

    A demo whose lifting fails — a frame with enough points that did not converge, or an RMS
    reprojection error above ``max_residual_px`` (the flows are exact and so is the depth, so a
    correct lift fits to a small fraction of a pixel) — is left out and counted in ``source``.

    Modes: a skill gets up to ``max_modes`` k-means modes of its normalised paths, each added
    mode cutting the RMS error of predicting every demo by its nearest mode by at least
    ``mode_gain``; modes of fewer than ``min_mode_frac`` of the demos are dropped. Deployment
    retrieves the mode nearest the flow's own rough lift (:meth:`SkillTemplates.align`).
    """
    from tqdm import tqdm

    from robot.camera import Observation
    from sadiff_core.data.store import DemoDataset
    from sadiff_core.perception.boxes import Box

    ds = DemoDataset(store)
    if len(ds) == 0:
        raise TemplateError(f"{store} has no finished demos")
    a = {
        k: ds.array(k)
        for k in (
            "flow_px",
            "visible",
            "keypoints_px",
            "depth0_m",
            "K",
            "T_base_cam",
            "rgb0",
            "seg0",
            "boxes_xyxy_px",
            "distractor_boxes_xyxy_px",
        )
    }
    names = {k: ds.array(k) for k in ("skill", "target", "box_names", "distractor_names")}
    want = set(skills) if skills else None
    paths: dict[str, dict[str, list[np.ndarray]]] = {}
    truth: dict[str, list[tuple[SkillFrame, np.ndarray, bool]]] = {}
    angles: dict[str, list[np.ndarray]] = {}
    axes: dict[str, list[np.ndarray]] = {}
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
        boxes = {
            n: Box(n, tuple(float(v) for v in b))
            for n, b in zip(object_names[:4], a["boxes_xyxy_px"][i])
            if n and np.all(np.isfinite(b))
        }
        ref = _reference_centroid(obs, boxes, str(names["target"][i]))
        frame = SkillFrame.from_objects(c_base[0], ref)
        mirrored = bool(frame.normalise(c_base)[-1, 1] < 0)
        for scale in SCALES:
            path = frame.normalise(c_base, scale)
            if mirrored:
                path[:, 1] *= -1.0  # mirrored to end on the +ŷ side
            paths.setdefault(skill, {}).setdefault(scale, []).append(path)
        truth.setdefault(skill, []).append((frame, c_base, mirrored))
        R_rel = Tb[:3, :3] @ res.T_cam[:, :3, :3] @ Tb[:3, :3].T
        rv = Rotation.from_matrix(R_rel).as_rotvec()
        angles.setdefault(skill, []).append(np.linalg.norm(rv, axis=1))
        k = int(np.argmax(np.linalg.norm(rv, axis=1)))
        ax = np.full(3, np.nan)
        if np.linalg.norm(rv[k]) > MIN_AXIS_ANGLE_RAD:
            u = rv[k] / np.linalg.norm(rv[k])
            ax = np.array([u @ frame.x_axis, u @ frame.y_axis, u[2]])
            ax = mirror_axis(ax) if mirrored else ax
        axes.setdefault(skill, []).append(ax)
    if not paths:
        raise TemplateError(f"{store} has no demos of the skills {sorted(want or [])}")
    modes, chosen, errs = {}, {}, {}
    for s, by_scale in paths.items():
        errs[s] = {k: prediction_error_m([np.array(by_scale[k]).mean(0)], truth[s], k) for k in SCALES}
        chosen[s] = min(SCALES, key=lambda k: errs[s][k])
        modes[s], errs[s]["modes"] = _modes(
            np.array(by_scale[chosen[s]]),
            truth[s],
            chosen[s],
            max_modes,
            mode_gain,
            min_mode_frac,
            np.array(angles[s]),
            np.array(axes[s]),
        )
    return SkillTemplates(
        modes,
        chosen,
        {
            "store": str(store),
            "demos": int(sum(len(v) for v in truth.values())),
            "excluded_demos": excluded,
            "max_residual_px": max_residual_px,
            "prediction_rms_m": errs,
            "max_modes": max_modes,
            "mode_gain": mode_gain,
        },
    )


def _modes(
    paths: np.ndarray,
    demos,
    scale: str,
    max_modes: int,
    gain: float,
    min_frac: float,
    angles: np.ndarray,
    axes: np.ndarray,
) -> tuple[list[TemplateMode], dict]:
    """k-means modes of a skill's normalised paths (n, T, 3): more modes only while each one
    cuts the retrieval error (every demo predicted by its nearest mode) by ``gain``."""
    from scipy.cluster.vq import kmeans2

    def build(labels: np.ndarray) -> list[TemplateMode]:
        out = []
        single = len(np.unique(labels)) == 1
        for k in np.unique(labels):
            v = paths[labels == k]
            if single or len(v) >= max(2, min_frac * len(paths)):
                a = angles[labels == k]
                ax = axes[labels == k]
                ax = ax[np.all(np.isfinite(ax), axis=1)]
                mean_axis, coherence = None, 0.0
                if len(ax) and np.linalg.norm(ax.mean(0)) > 1e-6:
                    coherence = float(np.linalg.norm(ax.mean(0)))
                    mean_axis = ax.mean(0) / coherence
                out.append(TemplateMode(v.mean(0), v.std(0), len(v), a.mean(0), a.std(0), mean_axis, coherence))
        return sorted(out, key=lambda m: -m.n_demos)

    best = build(np.zeros(len(paths), int))
    err = {1: prediction_error_m([m.psi for m in best], demos, scale)}
    for k in range(2, max_modes + 1):
        if len(paths) < 2 * k:
            break
        _, labels = kmeans2(paths.reshape(len(paths), -1), k, seed=0, minit="++")
        cand = build(labels)
        e = prediction_error_m([m.psi for m in cand], demos, scale)
        err[k] = e
        if len(cand) < 2 or e > (1.0 - gain) * min(err[j] for j in err if j < k):
            break
        best = cand
    return best, {"retrieval_rms_m_by_k": err, "modes": len(best)}


def prediction_error_m(psis: list[np.ndarray], demos: list[tuple[SkillFrame, np.ndarray, bool]], scale: str) -> float:
    """RMS distance (m, over demos and frames) between each demo's path and the nearest of the
    templates ``psis`` aligned into that demo's scene (mirrored as the demo was)."""
    sq = []
    for frame, path, mirrored in demos:
        best = np.inf
        for psi in psis:
            p = psi.copy()
            if mirrored:
                p[:, 1] *= -1.0
            best = min(best, float(np.mean(np.sum((frame.denormalise(p, scale) - path) ** 2, -1))))
        sq.append(best)
    return float(np.sqrt(np.mean(sq)))
