"""The paper's tables as rollouts: which episodes each setting runs, in parallel, and their summary.

| setting | episodes | rows |
|---|---|---|
| within | training variant, unseen seeds | per skill |
| background, instance, category, embodiment | that variant (embodiment: the UR10) | per skill |
| adaptation | a scene of skill A, an instruction of skill B on its own objects (4 pairs) | per pair |
| unseen | stacking, wiping (skills the model never saw) | per skill |
| ablation | background/instance/category in turn; full, w/o skill tokens, w/o contrastive, w/o prior | per model |

A skill's rollouts cycle through its tasks (rollout j: task j mod n, seed ``seed_base + j``, or
``seeds[j]`` when given). Every setting also reports planning time per stage and execution
time per skill (the paper's timing table).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sadiff_core.eval.rollout import RolloutSpec, run_rollout
from sadiff_core.model.config import PLAN_SAMPLER, PLAN_STEPS

__all__ = ["EvalConfig", "SETTINGS", "build_specs", "run_benchmark", "summarise", "to_markdown", "EvalError"]

SETTINGS = ("within", "background", "instance", "category", "embodiment", "adaptation", "unseen", "ablation")
ADAPTATION_PAIRS = (
    ("pick_place", "pushing"),
    ("pushing", "pick_place"),
    ("pouring", "pick_place"),
    ("pouring", "pushing"),
)
GENERALIZATION = ("background", "instance", "category")
WORDINGS = ("template", "paraphrase", "paraphrase-tune")
"""The episodes' own wordings, the language benchmark's TEST wordings, or its TUNE wordings (for development)."""


class EvalError(ValueError):
    """A benchmark request that cannot run (unknown setting, missing checkpoint, bad instruction file)."""


@dataclass(frozen=True)
class EvalConfig:
    """One benchmark run.

    Attributes:
        setting: one of :data:`SETTINGS`. rollouts: per skill (per pair, per model).
        seeds: explicit seeds (rollout j uses seeds[j]); None = ``seed_base + j``.
        checkpoint: the full model; ablation_checkpoints: {"w/o skill tokens": path, …}.
        instructions: task id → an instruction template, or a list of them cycled over the
            task's rollouts, replacing the episode's own (placeholders:
            :mod:`sadiff_core.language.placeholders`); for ``adaptation``, replacing the
            instructed skill's wording on that task's scenes.
        wordings: "template" (the episode's own), "paraphrase" (the language benchmark's TEST
            wordings of each task, cycled) or "paraphrase-tune" (its TUNE wordings: for development).
        flows: "model" or "ground_truth". lam, use_prior: the prior. n_samples, steps, sampler: sampling.
        workers: processes. skills: restrict to these skills.
        replans: closed loop: re-plan from a new observation up to this many times where the
            goal is not seen met (0 = single shot, the paper's protocol; see
            :func:`~sadiff_core.eval.rollout.run_rollout`).
        diagnose: assign each failed rollout its stage (:mod:`sadiff_core.eval.failures`);
            strips_dir: save each failure's camera strip there ("" = none).
        perception: "privileged" or "observed" (:mod:`sadiff_core.eval.observed_perception`).
        looks: frames the robot takes before its first plan where a named object is not
            detected in one (1: plan from the first frame or fail; see
            :class:`~sadiff_core.eval.rollout.RolloutSpec`).
    """

    setting: str
    checkpoint: str
    rollouts: int = 25
    seeds: tuple[int, ...] | None = None
    seed_base: int = 300000
    ablation_checkpoints: dict = field(default_factory=dict)
    instructions: dict = field(default_factory=dict)
    flows: str = "model"
    lam: float = 1.0
    use_prior: bool = True
    n_samples: int = 4
    steps: int = PLAN_STEPS
    sampler: str = PLAN_SAMPLER
    workers: int = 2
    skills: tuple[str, ...] | None = None
    wordings: str = "template"
    replans: int = 0
    diagnose: bool = False
    strips_dir: str = ""
    perception: str = "privileged"
    looks: int = 3

    def __post_init__(self) -> None:
        if self.setting not in SETTINGS:
            raise EvalError(f"unknown setting {self.setting!r}; accepted: {', '.join(SETTINGS)}")
        if self.rollouts < 1:
            raise EvalError(f"rollouts must be ≥ 1, got {self.rollouts}")
        if self.seeds is not None and len(self.seeds) < self.rollouts:
            raise EvalError(
                f"{len(self.seeds)} seeds given for {self.rollouts} rollouts per skill; give at least as many"
            )
        if self.wordings not in WORDINGS:
            raise EvalError(f"wordings must be one of {', '.join(WORDINGS)}, got {self.wordings!r}")
        if self.flows not in ("model", "ground_truth"):
            raise EvalError(f"flows must be 'model' or 'ground_truth', got {self.flows!r}")
        if not 0 <= self.replans <= 10:
            raise EvalError(f"replans must lie in 0…10, got {self.replans}")
        if self.perception not in ("privileged", "observed"):
            raise EvalError(f"perception must be 'privileged' or 'observed', got {self.perception!r}")
        if not 1 <= self.looks <= 10:
            raise EvalError(f"looks must lie in 1…10, got {self.looks}")
        if self.replans and self.flows == "ground_truth":
            raise EvalError("--replans needs the model's flows: the ground-truth flow exists for the first frame only")


def _seed(cfg: EvalConfig, j: int) -> int:
    return int(cfg.seeds[j]) if cfg.seeds is not None else cfg.seed_base + j


def _template(cfg: EvalConfig, task: str, j: int, k: int) -> str:
    """Rollout j's instruction template for ``task`` (the task's k-th rollout): the
    instruction file's (cycled over the task's rollouts), else
    the language benchmark TEST split's wordings for the task (``wordings="paraphrase"``,
    cycled), else "" (the episode's own)."""
    given = cfg.instructions.get(task)
    if given:
        given = [given] if isinstance(given, str) else list(given)
        return given[k % len(given)]
    if cfg.wordings in ("paraphrase", "paraphrase-tune"):
        from sadiff_core.eval.language import load_items, unambiguous_in
        from scenes.registry import make_episode

        split = "test" if cfg.wordings == "paraphrase" else "tune"
        items = [it.text for it in load_items(split) if task in it.tasks and it.skill not in ("none", "compound")]
        if not items:
            return ""
        ep = make_episode(task, _seed(cfg, j), "train")
        # The j-th wording; one that names an object by its noun alone where another object
        # shares the noun (ambiguous in this episode) gives way to the next.
        for k in range(len(items)):
            text = items[(j * 7 + k) % len(items)]
            if unambiguous_in(text, ep):
                return text
        return items[(j * 7) % len(items)]
    return ""


def build_specs(cfg: EvalConfig) -> list[RolloutSpec]:
    """Every rollout of ``cfg``, each labelled with the table row it counts in."""
    from robot.names import SKILLS, UNSEEN_SKILLS
    from sadiff_core.model.counterfactual import adaptation_instruction
    from scenes.registry import tasks_for_skill

    base = dict(
        checkpoint=cfg.checkpoint,
        flows=cfg.flows,
        lam=cfg.lam,
        use_prior=cfg.use_prior,
        n_samples=cfg.n_samples,
        steps=cfg.steps,
        sampler=cfg.sampler,
        replans=cfg.replans,
        diagnose=cfg.diagnose,
        strips_dir=cfg.strips_dir,
        perception=cfg.perception,
        looks=cfg.looks,
    )
    specs: list[RolloutSpec] = []

    def per_skill(skills, variant_of, label_of, **extra):
        for s in skills:
            tasks = [t.name for t in tasks_for_skill(s)]
            for j in range(cfg.rollouts):
                task = tasks[j % len(tasks)]
                specs.append(
                    RolloutSpec(
                        task=task,
                        seed=_seed(cfg, j),
                        variant=variant_of(j),
                        label=label_of(s),
                        template=_template(cfg, task, j, j // len(tasks)),
                        **{**base, **extra},
                    )
                )

    skills = [s for s in SKILLS if cfg.skills is None or s in cfg.skills]
    if cfg.setting in ("within", "background", "instance", "category", "embodiment"):
        variant = "train" if cfg.setting == "within" else cfg.setting
        per_skill(skills, lambda j: variant, lambda s: s)
    elif cfg.setting == "unseen":
        per_skill([s for s in UNSEEN_SKILLS if cfg.skills is None or s in cfg.skills], lambda j: "train", lambda s: s)
    elif cfg.setting == "adaptation":
        for src, dst in ADAPTATION_PAIRS:
            tasks = [t.name for t in tasks_for_skill(src)]
            for j in range(cfg.rollouts):
                task, seed = tasks[j % len(tasks)], _seed(cfg, j)
                specs.append(
                    RolloutSpec(
                        task=task,
                        seed=seed,
                        variant="train",
                        label=f"{src}→{dst}",
                        judge_skill=dst,
                        instruction=adaptation_instruction(task, seed, "train", dst),
                        # An instruction file's wording of the instructed skill on this task's scenes.
                        template=_template(cfg, task, j, j // len(tasks)) if task in cfg.instructions else "",
                        **base,
                    )
                )
    elif cfg.setting == "ablation":
        models = {"full": cfg.checkpoint, **cfg.ablation_checkpoints}
        for name, ckpt in models.items():
            if _classifies(ckpt):
                per_skill(skills, lambda j: GENERALIZATION[j % 3], lambda s, n=name: f"{n}|{s}", checkpoint=ckpt)
            else:  # no classifier: the task's own skill for its prior and motion (the only skill info it lacks)
                for s in skills:
                    per_skill(
                        [s], lambda j: GENERALIZATION[j % 3], lambda s_, n=name: f"{n}|{s_}", checkpoint=ckpt, skill=s
                    )
        per_skill(skills, lambda j: GENERALIZATION[j % 3], lambda s: f"w/o trajectory prior|{s}", use_prior=False)
    return specs


def _classifies(checkpoint: str) -> bool:
    """Whether the checkpoint's model has skill tokens (a classifier)."""
    from sadiff_core.model.checkpoint import read_checkpoint_config

    return read_checkpoint_config(checkpoint).get("model", {}).get("ablation", "none") != "no-skill-tokens"


def _init_worker() -> None:
    import torch

    os.environ.setdefault("MUJOCO_GL", "egl")
    torch.set_num_threads(1)


def run_benchmark(cfg: EvalConfig, progress: bool = True) -> dict:
    """Run every rollout of ``cfg`` over ``cfg.workers`` processes; returns :func:`summarise`'s dict."""
    from tqdm import tqdm

    specs = build_specs(cfg)
    t0 = time.perf_counter()
    records: list[dict] = []
    if cfg.workers <= 1:
        _init_worker()
        for s in tqdm(specs, desc=f"sadiff-eval {cfg.setting}", disable=not progress):
            records.append(run_rollout(s))
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(cfg.workers, initializer=_init_worker, maxtasksperchild=40) as pool:
            for r in tqdm(
                pool.imap_unordered(run_rollout, specs),
                total=len(specs),
                desc=f"sadiff-eval {cfg.setting}",
                disable=not progress,
            ):
                records.append(r)
    records.sort(key=lambda r: (r["label"], r["task"], r["seed"]))
    return summarise(cfg, records, time.perf_counter() - t0)


def _checkpoint_id(path: str) -> dict:
    from sadiff_core.model.checkpoint import read_checkpoint_config

    try:
        return {"path": path, "weights_sha256": read_checkpoint_config(path).get("weights_sha256", "")}
    except Exception:  # noqa: BLE001 — reported as unknown, the rollouts say what failed
        return {"path": path, "weights_sha256": ""}


def summarise(cfg: EvalConfig, records: list[dict], wall_s: float) -> dict:
    """Success per row (fraction), the average, failure reasons, stage timings per skill."""
    from scenes.registry import get_task

    rows: dict[str, list[dict]] = {}
    for r in records:
        rows.setdefault(r["label"], []).append(r)
    table = {}
    for label, rs in rows.items():
        table[label] = {
            "success": float(np.mean([r["success"] for r in rs])),
            "rollouts": len(rs),
            "infeasible": int(sum(not r["feasible"] for r in rs if not r["error"])),
            "errors": int(sum(bool(r["error"]) for r in rs)),
            "skill_predicted": _counts([r["skill"] for r in rs]),
            "success_single_shot": float(np.mean([r.get("success_single_shot", r["success"]) for r in rs])),
            "attempts_mean": float(np.mean([max(1, len(r.get("attempts", []))) for r in rs])),
        }
    groups: dict[str, list[float]] = {}
    for label, v in table.items():
        groups.setdefault(label.split("|")[0] if "|" in label else "", []).append(v["success"])
    average = {g or "all": float(np.mean(v)) for g, v in groups.items()}
    single = float(np.mean([v["success_single_shot"] for v in table.values()])) if table else 0.0
    timing: dict[str, dict] = {}
    for r in records:
        if r["error"]:
            continue
        sk = get_task(r["task"]).skill
        t = timing.setdefault(sk, {"n": 0, "stages_s": {}, "exec_wall_s": [], "exec_sim_s": []})
        t["n"] += 1
        for k, v in r["timings_s"].items():
            t["stages_s"].setdefault(k, []).append(v)
        if r["executed"]:
            t["exec_wall_s"].append(r["exec_wall_s"])
            t["exec_sim_s"].append(r["exec_sim_s"])
    for t in timing.values():
        t["stages_s"] = {k: float(np.mean(v)) for k, v in t["stages_s"].items()}
        t["planning_s"] = float(sum(t["stages_s"].values()))
        t["exec_wall_s"] = float(np.median(t["exec_wall_s"])) if t["exec_wall_s"] else None  # medians: one slow
        t["exec_sim_s"] = float(np.median(t["exec_sim_s"])) if t["exec_sim_s"] else None  # rollout skews a mean
    ckpts = {
        "full": _checkpoint_id(cfg.checkpoint),
        **{k: _checkpoint_id(v) for k, v in cfg.ablation_checkpoints.items()},
    }
    seeds = sorted({r["seed"] for r in records})
    return {
        "setting": cfg.setting,
        "rows": table,
        "average": average,
        "average_single_shot": single,
        "replans": cfg.replans,
        "perception": cfg.perception,
        "looks": cfg.looks,
        **({"failures": _failures(records)} if cfg.diagnose else {}),
        "rollouts_per_row": cfg.rollouts,
        "seeds": seeds,
        "flows": cfg.flows,
        "lam": cfg.lam,
        "use_prior": cfg.use_prior,
        "n_samples": cfg.n_samples,
        "steps": cfg.steps,
        "sampler": cfg.sampler,
        "checkpoints": ckpts,
        "timing": timing,
        "wall_s": wall_s,
        "workers": cfg.workers,
        "records": records,
    }


def _failures(records: list[dict]) -> dict:
    """skill → stage → count, and each failure with its evidence."""
    from sadiff_core.eval.failures import failure_table

    return {
        "table": failure_table(records),
        "rollouts": [
            {"task": r["task"], "seed": r["seed"], "label": r["label"], **r["failure"]}
            for r in records
            if r.get("failure")
        ],
    }


def failures_markdown(result: dict) -> str:
    """The failure report as a table: failed rollouts per skill and stage."""
    from sadiff_core.eval.failures import STAGES

    table = result["failures"]["table"]
    lines = [
        f"### failures of {result['setting']} by stage (first plan of each rollout)",
        "",
        "| skill | " + " | ".join(STAGES) + " | failed |",
        "|---" * (len(STAGES) + 2) + "|",
    ]
    for skill, row in sorted(table.items()):
        lines.append(
            f"| {skill} | " + " | ".join(str(row.get(st, 0) or "") for st in STAGES) + f" | {sum(row.values())} |"
        )
    return "\n".join(lines)


def _counts(xs: list[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for x in xs:
        out[x or "—"] = out.get(x or "—", 0) + 1
    return out


def to_markdown(result: dict) -> str:
    """The setting's table (success %), then the timing table."""
    rows = result["rows"]
    lines = [
        f"### {result['setting']} ({result['rollouts_per_row']} rollouts per row, flows: {result['flows']}, "
        f"λ = {result['lam']}{'' if result['use_prior'] else ', no prior'})",
        "",
    ]
    if any("|" in k for k in rows):
        models = list(dict.fromkeys(k.split("|")[0] for k in rows))
        skills = list(dict.fromkeys(k.split("|")[1] for k in rows))
        lines += ["| model | " + " | ".join(skills) + " | average |", "|---" * (len(skills) + 2) + "|"]
        for m in models:
            vals = [rows.get(f"{m}|{s}", {}).get("success") for s in skills]
            lines.append(
                f"| {m} | "
                + " | ".join("—" if v is None else f"{100 * v:.0f}" for v in vals)
                + f" | {100 * result['average'][m]:.1f} |"
            )
    elif result.get("replans"):
        lines += [
            f"Closed loop: up to {result['replans']} re-plans where the goal is not seen met.",
            "",
            "| row | single shot % | closed loop % | attempts (mean) | rollouts | errors | predicted skill |",
            "|---|---|---|---|---|---|---|",
        ]
        for k, v in rows.items():
            pred = ", ".join(f"{s} {n}" for s, n in sorted(v["skill_predicted"].items(), key=lambda kv: -kv[1]))
            lines.append(
                f"| {k} | {100 * v['success_single_shot']:.0f} | {100 * v['success']:.0f} | {v['attempts_mean']:.2f} "
                f"| {v['rollouts']} | {v['errors']} | {pred} |"
            )
        lines.append(
            f"| **average** | **{100 * result['average_single_shot']:.1f}** | **{100 * result['average']['all']:.1f}** "
            "| | | | |"
        )
    else:
        lines += [
            "| row | success % | rollouts | not executed (infeasible) | errors | predicted skill |",
            "|---|---|---|---|---|---|",
        ]
        for k, v in rows.items():
            pred = ", ".join(f"{s} {n}" for s, n in sorted(v["skill_predicted"].items(), key=lambda kv: -kv[1]))
            lines.append(
                f"| {k} | {100 * v['success']:.0f} | {v['rollouts']} | {v['infeasible']} | {v['errors']} | {pred} |"
            )
        lines.append(f"| **average** | **{100 * result['average']['all']:.1f}** | | | | |")
    lines += [
        "",
        "Planning time per stage (s, mean) and execution time per skill (median):",
        "",
        "| skill | detection | flow (encode+sample+decode) | lifting | IK | planning total | execution (wall) | execution (simulated) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for sk, t in result["timing"].items():
        st = t["stages_s"]
        flow = sum(v for k, v in st.items() if k.startswith("flow_"))
        ew = "—" if t["exec_wall_s"] is None else f"{t['exec_wall_s']:.2f}"
        es = "—" if t["exec_sim_s"] is None else f"{t['exec_sim_s']:.1f}"
        lines.append(
            f"| {sk} | {st.get('detection', 0):.3f} | {flow:.2f} | {st.get('lifting', 0):.2f} | {st.get('ik', 0):.2f} | "
            f"{t['planning_s']:.2f} | {ew} | {es} |"
        )
    lines.append(f"\nwall time {result['wall_s']:.0f} s on {result['workers']} worker(s)")
    return "\n".join(lines)


def write_json(obj: dict, path: Path) -> None:
    """``obj`` as JSON at ``path``, atomically (temp file, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=_default))
    tmp.replace(path)


def write_outputs(result: dict, json_path: Path | None, plot_path: Path | None) -> None:
    """JSON (atomically) and a bar chart of the rows."""
    if json_path is not None:
        write_json(result, json_path)
    if plot_path is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        labels = list(result["rows"])
        vals = [100 * result["rows"][k]["success"] for k in labels]
        fig, ax = plt.subplots(figsize=(max(5, 0.6 * len(labels) + 2), 3.5))
        ax.bar(range(len(labels)), vals, color="#4c72b0")
        ax.set_xticks(range(len(labels)), labels, rotation=40, ha="right", fontsize=8)
        ax.set_ylabel("success %")
        ax.set_ylim(0, 100)
        ax.set_title(f"{result['setting']} — {result['rollouts_per_row']} rollouts per row")
        fig.tight_layout()
        plot_path.parent.mkdir(parents=True, exist_ok=True)
        tmp = plot_path.with_name(plot_path.name + ".tmp.png")
        fig.savefig(tmp, dpi=120)
        plt.close(fig)
        tmp.replace(plot_path)


def _default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
