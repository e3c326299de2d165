"""The lifting benchmark (``sadiff-bench lifting``): speed against the scipy loop, agreement, accuracy.

1. **Speed** on the same inputs: our batched solver (one call for all T frames) against loops
   of one call per frame of ``cv2.solvePnP(SOLVEPNP_ITERATIVE)`` and of
   ``scipy.optimize.least_squares(method="lm")`` (tight tolerances, scipy's defaults, and the
   defaults with an analytic Jacobian: :data:`REFERENCES`), all solving the plain problem
   (λ = 0, no robust loss, from identity): the synthetic T = 32, N = 256 near-planar patch of
   DESIGN.md, and the ground-truth flows of held-out demos. Median ms of each and the ratios,
   all measured in the same run.
   Our default settings (Huber loss, prior at λ = 1) are timed too.
2. **Agreement** on the demos: the largest translation (mm) and rotation (deg) difference of
   any frame from ``cv2.solvePnP(SOLVEPNP_ITERATIVE)`` and from the scipy solution.
3. **Accuracy**: the lifted centroid path against the simulator's object pose, per skill, for
   the ground-truth flows (λ = 0: what the lifting itself loses) and — with a checkpoint — for
   generated flows at several λ, for the first sample and for the best of K by lifting score.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from sadiff_core.lifting.reference import fit_scipy_lm, fit_solvepnp
from sadiff_core.lifting.solver import LiftConfig, fit_rigid_motion

__all__ = ["LiftBenchConfig", "run_lifting_bench", "format_lifting_bench"]

#: The references' problem: plain least squares, every frame from identity, no restarts.
PLAIN = LiftConfig(huber_px=None, neighbour_passes=0)
#: The same with our neighbour restarts (which can leave the references' local minima).
RESTARTS = LiftConfig(huber_px=None)
#: The per-frame references timed against ours, each one call per frame from identity.
REFERENCES = {
    "cv2.solvePnP(ITERATIVE)": fit_solvepnp,
    "scipy LM, tight tolerances": fit_scipy_lm,
    "scipy LM, default tolerances": lambda X, f, K: fit_scipy_lm(X, f, K, tight=False),
    "scipy LM, defaults, analytic Jacobian": lambda X, f, K: fit_scipy_lm(X, f, K, tight=False, analytic=True),
}


@dataclass(frozen=True)
class LiftBenchConfig:
    """Settings.

    Attributes:
        data: held-out store. templates: skill-template JSON (for λ > 0). checkpoint: flow model
        for the generated-flow rows (None = skip). demos: demos timed and compared.
        model_demos: demos lifted from generated flows. samples: K. lams: λ values of those rows.
        repeats: timed repeats per problem (median taken).
    """

    data: str
    templates: str | None = None
    checkpoint: str | None = None
    demos: int = 30
    model_demos: int = 60
    samples: int = 4
    steps: int = 10
    lams: tuple[float, ...] = (0.0, 0.1, 0.3, 1.0, 3.0)
    repeats: int = 5
    threads: int = 1
    extra: dict = field(default_factory=dict)


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def _pose_diff(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    dt = float(np.linalg.norm(A[..., :3, 3] - B[..., :3, 3], axis=-1).max())
    rel = Rotation.from_matrix(np.einsum("...ji,...jk->...ik", A[..., :3, :3], B[..., :3, :3]).reshape(-1, 3, 3))
    return dt, float(np.degrees(rel.magnitude().max()))


def synthetic_problem(seed: int = 0, T: int = 32, N: int = 256):
    """DESIGN.md's reference problem: a near-planar 8 cm patch at 0.9 m, 0.5 px noise."""
    rng = np.random.default_rng(seed)
    K = np.array([[110.0, 0, 64], [0, 110.0, 64], [0, 0, 1]])
    X = np.c_[rng.uniform(-0.04, 0.04, (N, 2)), 0.9 + rng.normal(0, 0.003, N)]
    s = np.linspace(0, 1, T)[:, None]
    rv, tv = s * [0.3, -0.5, 0.4], s * [0.1, -0.05, 0.08]
    c = X.mean(0)
    Tm = np.tile(np.eye(4), (T, 1, 1))
    for t in range(T):
        R = Rotation.from_rotvec(rv[t]).as_matrix()
        Tm[t, :3, :3], Tm[t, :3, 3] = R, c + tv[t] - R @ c
    q = np.einsum("tij,nj->tni", Tm[:, :3, :3], X) + Tm[:, None, :3, 3]
    uv = q[..., :2] / q[..., 2:] * 110.0 + 64.0 + rng.normal(0, 0.5, (T, N, 2))
    return X, uv, K


def _demo_problems(data: str, n: int):
    from robot.camera import Observation
    from sadiff_core.data.store import DemoDataset

    ds = DemoDataset(data)
    keys = (
        "flow_px",
        "visible",
        "keypoints_px",
        "depth0_m",
        "K",
        "T_base_cam",
        "T_base_obj",
        "rgb0",
        "seg0",
        "boxes_xyxy_px",
        "target_box_xyxy_px",
    )
    a = {k: ds.array(k) for k in keys}
    names = {k: ds.array(k) for k in ("skill", "target", "box_names", "distractor_names", "instruction")}
    # Spread the n demos over the store (its demos are grouped by task): evenly spaced indices.
    idx = np.linspace(0, len(ds) - 1, min(n, len(ds))).round().astype(int)
    out = []
    for i in idx:
        on = [str(s) for s in names["box_names"][i]] + [str(s) for s in names["distractor_names"][i]]
        obs = Observation(a["rgb0"][i], a["depth0_m"][i], a["K"][i], a["T_base_cam"][i], a["seg0"][i], on)
        X, valid = obs.points_cam(a["keypoints_px"][i])
        X[~valid] = np.nan
        out.append(
            {
                "i": int(i),
                "skill": str(names["skill"][i]),
                "obs": obs,
                "X": X,
                "valid": valid,
                "flow": a["flow_px"][i].astype(np.float64),
                "vis": a["visible"][i].astype(np.float64),
                "T_base_obj": a["T_base_obj"][i],
                "boxes": a["boxes_xyxy_px"][i],
                "names": on,
                "target": str(names["target"][i]),
                "target_box": a["target_box_xyxy_px"][i],
                "instruction": str(names["instruction"][i]),
                "keypoints": a["keypoints_px"][i],
            }
        )
    return out


def _truth_centroid(p: dict, c0_base: np.ndarray) -> np.ndarray:
    To = p["T_base_obj"]
    rel = To @ np.linalg.inv(To[0])
    return np.einsum("tij,j->ti", rel[:, :3, :3], c0_base) + rel[:, :3, 3]


def _reference_base(p: dict) -> np.ndarray | None:
    from sadiff_core.lifting.templates import object_centroid_base
    from sadiff_core.perception.boxes import Box

    for n, b in zip(p["names"][:4], p["boxes"]):
        if n and n != p["target"] and np.all(np.isfinite(b)):
            return object_centroid_base(p["obs"], Box(n, tuple(float(v) for v in b)))
    return None


def run_lifting_bench(cfg: LiftBenchConfig, progress: bool = True) -> dict:
    from tqdm import tqdm

    from sadiff_core.lifting.lift import LiftSettings, lift_flows
    from sadiff_core.lifting.templates import SkillTemplates

    result: dict = {"config": {k: v for k, v in cfg.__dict__.items() if k != "extra"}}
    # 1. speed, synthetic: ours and every reference on the same problem, in this one run
    X, uv, K = synthetic_problem()
    ours = _median_ms(lambda: fit_rigid_motion(X, uv, K, config=PLAIN), cfg.repeats)
    refs = {
        name: _median_ms(lambda fit=fit: [fit(X, f, K) for f in uv], cfg.repeats) for name, fit in REFERENCES.items()
    }
    agree = _pose_diff(fit_rigid_motion(X, uv, K, config=PLAIN).T_cam, np.stack([fit_scipy_lm(X, f, K) for f in uv]))
    result["synthetic"] = {
        "T": 32,
        "N": 256,
        "ours_ms": ours,
        "references_ms": refs,
        "ratios": {name: ms / ours for name, ms in refs.items()},
        "scipy_loop_ms": refs["scipy LM, tight tolerances"],
        "ratio": refs["scipy LM, tight tolerances"] / ours,
        "vs_scipy_mm": 1e3 * agree[0],
        "vs_scipy_deg": agree[1],
    }
    # 1–3. demos
    probs = _demo_problems(cfg.data, cfg.demos)
    templates = SkillTemplates.load(cfg.templates) if cfg.templates else None
    rows = []
    for p in tqdm(probs, desc="lifting: demos", disable=not progress):
        Xp, f, K = p["X"], p["flow"], p["obs"].K
        ok = p["valid"]
        w = np.broadcast_to(ok.astype(float), f.shape[:2]).copy()
        t_ours = _median_ms(lambda: fit_rigid_motion(Xp, f, K, weights=w, config=PLAIN), cfg.repeats)
        t_restarts = _median_ms(lambda: fit_rigid_motion(Xp, f, K, weights=w, config=RESTARTS), cfg.repeats)
        t_refs = {
            name: _median_ms(lambda fit=fit: [fit(Xp[ok], ft[ok], K) for ft in f], 1)
            for name, fit in REFERENCES.items()
        }
        t_ref = t_refs["scipy LM, tight tolerances"]
        t_default = _median_ms(
            lambda: lift_flows(
                p["obs"],
                f,
                skill=p["skill"],
                templates=templates,
                reference_base_m=_reference_base(p),
                settings=LiftSettings(lam=1.0),
            ),
            cfg.repeats,
        )
        mine = fit_rigid_motion(Xp, f, K, weights=w, config=PLAIN).T_cam
        restarted = fit_rigid_motion(Xp, f, K, weights=w, config=RESTARTS).T_cam
        sc = np.stack([fit_scipy_lm(Xp[ok], ft[ok], K) for ft in f])
        pnp = np.stack([fit_solvepnp(Xp[ok], ft[ok], K) for ft in f])
        lifted = lift_flows(
            p["obs"], f, skill=p["skill"], templates=None, reference_base_m=None, settings=LiftSettings(lam=0.0)
        )
        truth = _truth_centroid(p, lifted.centroid_base_m[0, 0])
        err = np.linalg.norm(lifted.centroid_base_m[0] - truth, axis=-1)
        pnp_close = int((np.linalg.norm(pnp[:, :3, 3] - mine[:, :3, 3], axis=-1) < 1e-3).sum())
        moved = np.linalg.norm(restarted[:, :3, 3] - mine[:, :3, 3], axis=-1) > 1e-3
        rows.append(
            {
                "demo": p["i"],
                "skill": p["skill"],
                "ours_ms": t_ours,
                "scipy_loop_ms": t_ref,
                "references_ms": t_refs,
                "default_ms": t_default,
                "restarts_ms": t_restarts,
                "frames_moved_by_restarts": int(moved.sum()),
                "frames_within_1mm_of_solvepnp": pnp_close,
                "vs_scipy": _pose_diff(mine, sc),
                "vs_solvepnp": _pose_diff(mine, pnp),
                "gt_flow_err_m": float(err.mean()),
                "gt_flow_final_err_m": float(err[-1]),
            }
        )
    o, r = np.array([x["ours_ms"] for x in rows]), np.array([x["scipy_loop_ms"] for x in rows])
    result["demos"] = {
        "n": len(rows),
        "ours_ms_median": float(np.median(o)),
        "scipy_loop_ms_median": float(np.median(r)),
        "ratio_median": float(np.median(r / o)),
        "references_ms_median": {n: float(np.median([x["references_ms"][n] for x in rows])) for n in REFERENCES},
        "ratios_median": {
            n: float(np.median([x["references_ms"][n] / x["ours_ms"] for x in rows])) for n in REFERENCES
        },
        "default_ms_median": float(np.median([x["default_ms"] for x in rows])),
        "restarts_ms_median": float(np.median([x["restarts_ms"] for x in rows])),
        "frames_moved_by_restarts": int(sum(x["frames_moved_by_restarts"] for x in rows)),
        "frames": int(32 * len(rows)),
        "vs_scipy_max_mm": 1e3 * max(x["vs_scipy"][0] for x in rows),
        "vs_scipy_max_deg": max(x["vs_scipy"][1] for x in rows),
        "vs_solvepnp_max_mm": 1e3 * max(x["vs_solvepnp"][0] for x in rows),
        "vs_solvepnp_max_deg": max(x["vs_solvepnp"][1] for x in rows),
        "vs_solvepnp_median_mm": 1e3 * float(np.median([x["vs_solvepnp"][0] for x in rows])),
        "frames_within_1mm_of_solvepnp": int(sum(x["frames_within_1mm_of_solvepnp"] for x in rows)),
        "gt_flow_err_cm": _per_skill(rows, "gt_flow_err_m", 100.0),
    }
    # 3. generated flows
    if cfg.checkpoint and templates is not None and cfg.model_demos > 0:
        result["generated"] = _generated_rows(cfg, templates, progress)
    return result


def _per_skill(rows: list[dict], key: str, scale: float) -> dict:
    by: dict[str, list[float]] = {}
    for x in rows:
        by.setdefault(x["skill"], []).append(x[key] * scale)
    out = {s: float(np.mean(v)) for s, v in sorted(by.items())}
    out["mean"] = float(np.mean([v for vs in by.values() for v in vs]))
    return out


def _generated_rows(cfg: LiftBenchConfig, templates, progress: bool) -> dict:
    import torch
    from tqdm import tqdm

    from sadiff_core.lifting.lift import LiftSettings, lift_flows
    from sadiff_core.model.pipeline import FlowGenerator

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    gen = FlowGenerator.from_checkpoint(cfg.checkpoint)
    probs = _demo_problems(cfg.data, cfg.model_demos)
    rows = {lam: [] for lam in cfg.lams}
    for p in tqdm(probs, desc="lifting: generated flows", disable=not progress):
        others = [b for n, b in zip(p["names"][:4], p["boxes"]) if n and n != p["target"] and np.all(np.isfinite(b))]
        boxes = np.stack([p["target_box"], *others])
        flows = gen.generate(
            p["obs"].rgb,
            p["instruction"],
            boxes,
            n_samples=cfg.samples,
            steps=cfg.steps,
            seed=0,
            keypoints_px=p["keypoints"],
        ).flows_px
        ref = _reference_base(p)
        for lam in cfg.lams:
            L = lift_flows(
                p["obs"],
                flows,
                skill=p["skill"],
                templates=templates,
                reference_base_m=ref,
                settings=LiftSettings(lam=lam),
            )
            truth = _truth_centroid(p, L.centroid_base_m[0, 0])
            e = np.linalg.norm(L.centroid_base_m - truth[None], axis=-1).mean(1)  # (S,) mean over frames
            rows[lam].append(
                {"skill": p["skill"], "first": float(e[0]), "best": float(e[L.best]), "oracle": float(e.min())}
            )
    return {
        "n": len(probs),
        "samples": cfg.samples,
        "steps": cfg.steps,
        "checkpoint": cfg.checkpoint,
        "path_err_cm": {
            str(lam): {
                "first": _per_skill(v, "first", 100.0),
                "best_of_k": _per_skill(v, "best", 100.0),
                "oracle_of_k": _per_skill(v, "oracle", 100.0),
            }
            for lam, v in rows.items()
        },
    }


def format_lifting_bench(r: dict) -> str:
    s, d = r["synthetic"], r["demos"]
    lines = [
        "### Speed (λ = 0, plain least squares, from identity; median ms per T = 32-frame flow)",
        "",
        "| solver (one call per frame unless ours) | synthetic near-planar patch, N = 256 | ratio | "
        f"ground-truth flows of {d['n']} held-out demos | ratio (median) |",
        "|---|---|---|---|---|",
        f"| ours (batched LM, all frames in one call) | {s['ours_ms']:.1f} | 1× | {d['ours_ms_median']:.1f} | 1× |",
        *(
            f"| {n} loop | {s['references_ms'][n]:.1f} | {s['ratios'][n]:.1f}× | {d['references_ms_median'][n]:.1f} | "
            f"{d['ratios_median'][n]:.1f}× |"
            for n in REFERENCES
        ),
        "",
        f"With neighbour restarts: {d['restarts_ms_median']:.1f} ms median; they moved {d['frames_moved_by_restarts']} of "
        f"{d['frames']} frames out of the from-identity minimum (by > 1 mm). Default settings (Huber, restarts, prior at "
        f"λ = 1: two solves): {d['default_ms_median']:.1f} ms median.",
        "",
        "### Agreement (λ = 0, from identity, no restarts: the references' problem; on the demos)",
        "",
        f"- vs scipy LM: ≤ {d['vs_scipy_max_mm']:.3f} mm, ≤ {d['vs_scipy_max_deg']:.4f}° (synthetic: {s['vs_scipy_mm']:.3f} mm)",
        f"- vs cv2.solvePnP(ITERATIVE): ≤ {d['vs_solvepnp_max_mm']:.3f} mm, ≤ {d['vs_solvepnp_max_deg']:.4f}° "
        f"(median over demos of the largest difference {d['vs_solvepnp_median_mm']:.4f} mm); "
        f"{d['frames_within_1mm_of_solvepnp']} of {d['frames']} frames within 1 mm",
        "",
        "### Centroid path error against the simulator, ground-truth flows, λ = 0, with restarts (cm)",
        "",
        " | ".join(f"{k} {v:.2f}" for k, v in d["gt_flow_err_cm"].items()),
    ]
    if "generated" in r:
        g = r["generated"]
        skills = [k for k in next(iter(g["path_err_cm"].values()))["first"] if k != "mean"]
        lines += [
            "",
            f"### Centroid path error, generated flows ({g['n']} demos, K = {g['samples']}, {g['steps']} DDIM steps; cm, "
            "first sample / best of K by lifting score)",
            "",
            "| λ | " + " | ".join(skills) + " | mean |",
            "|---" * (len(skills) + 2) + "|",
        ]
        for lam, e in g["path_err_cm"].items():
            lines.append(
                f"| {lam} | "
                + " | ".join(f"{e['first'][k]:.1f} / {e['best_of_k'][k]:.1f}" for k in skills + ["mean"])
                + " |"
            )
    return "\n".join(lines)
