"""``sadiff-bench all``: the studio, lifting and model benchmarks in one run, and one table.

    sadiff-bench all [--plans 20] [--data DIR] [--checkpoint DIR] [--json FILE]

runs :mod:`bench.studio` (instruction → plan drawn, the λ re-solve), the speed half of
:mod:`bench.lifting` (ours against the solvePnP and scipy loops, on the synthetic patch and the
held-out demos' ground-truth flows) and :mod:`bench.model` for the full model (flow error, the
samplers' ADE and one plan's sampling time), one after the other in one process, and prints
every speed figure beside its goal or its reference, with the ratio. Each benchmark's own
command gives its whole report.
"""

from __future__ import annotations

import time

__all__ = ["run_all", "format_all", "GOALS"]

GOALS = {
    "plan_median_ms": 500.0,
    "plan_p95_ms": 1200.0,
    "resolve_median_ms": 50.0,
    "vs_solvepnp": 5.0,
    "vs_scipy_default": 50.0,
    "first_plan_ms": 3000.0,
}
"""Issues 19 and 20's goals: ms ceilings for the studio, ratio floors for the lifting."""
RATIO_GOALS = {
    "cv2.solvePnP(ITERATIVE)": GOALS["vs_solvepnp"],
    "scipy LM, default tolerances": GOALS["vs_scipy_default"],
}
"""The lifting's ratio floor against each reference loop that has one."""


def run_all(
    plans: int, data: str, checkpoint: str, templates: str | None, lifting_demos: int = 20, progress: bool = True
) -> dict:
    """Run the three benchmarks (module docstring); their results and the wall time of each."""
    from bench.lifting import LiftBenchConfig, run_lifting_bench
    from bench.model import BenchConfig, run_model_bench
    from bench.studio import run_studio_bench

    out, wall = {}, {}
    t = time.perf_counter()
    out["studio"] = run_studio_bench(plans, checkpoint, progress=progress)
    wall["studio"] = time.perf_counter() - t
    t = time.perf_counter()
    out["lifting"] = run_lifting_bench(
        LiftBenchConfig(data=data, templates=templates, checkpoint=None, demos=lifting_demos, model_demos=0, repeats=3),
        progress=progress,
    )
    wall["lifting"] = time.perf_counter() - t
    t = time.perf_counter()
    out["model"] = run_model_bench(
        BenchConfig(data=data, checkpoints=(("full", checkpoint),), latency_batches=(1,)), progress=progress
    )
    wall["model"] = time.perf_counter() - t
    out["wall_s"] = wall
    out["table"] = _rows(out)
    return out


def _rows(r: dict) -> list[dict]:
    """Every figure as {figure, value, against, ratio, goal, met}."""
    s, li, m = r["studio"], r["lifting"], r["model"]
    a, b = s["instruction_to_plan_drawn"], s["relift_redrawn"]
    rows = [
        _ceiling("studio: instruction → plan drawn, median", a["median_ms"], GOALS["plan_median_ms"]),
        _ceiling("studio: instruction → plan drawn, p95", a["p95_ms"], GOALS["plan_p95_ms"]),
        _ceiling("studio: λ change → lifting re-solved and drawn, median", b["median_ms"], GOALS["resolve_median_ms"]),
        {
            "figure": "studio: … p95",
            "value": f"{b['p95_ms']:.0f} ms",
            "against": "",
            "ratio": "",
            "goal": "",
            "met": "",
        },
        _ceiling(
            "studio: warm studio, new tab → first plan drawn",
            1000 * s["cold_start"]["first_plan_drawn_s"],
            GOALS["first_plan_ms"],
        ),
        {
            "figure": "studio: start → serving (model loaded, first scene planned once)",
            "value": f"{s['cold_start']['serving_s']:.1f} s",
            "against": "",
            "ratio": "",
            "goal": "",
            "met": "",
        },
    ]
    for inputs, key, refs_key, ratios_key in (
        ("synthetic patch", "synthetic", "references_ms", "ratios"),
        ("held-out demos (median)", "demos", "references_ms_median", "ratios_median"),
    ):
        part = li[key]
        ours = part["ours_ms"] if key == "synthetic" else part["ours_ms_median"]
        for name, ms in part[refs_key].items():
            ratio = part[ratios_key][name]
            g = RATIO_GOALS.get(name)
            rows.append(
                {
                    "figure": f"lifting, {inputs}: ours {ours:.1f} ms against the {name} loop",
                    "value": f"{ours:.1f} ms",
                    "against": f"{ms:.1f} ms",
                    "ratio": f"{ratio:.1f}×",
                    "goal": "" if g is None else f"≥ {g:.0f}×",
                    "met": "" if g is None else ("met" if ratio >= g else "not met"),
                }
            )
    samplers = m.get("samplers", {})
    ref = samplers.get("ddim 10")
    for name, e in samplers.items():
        ratio = "" if ref is None else f"{ref['plan_sampling_ms'] / e['plan_sampling_ms']:.1f}×"
        rows.append(
            {
                "figure": f"model: {name} steps, one plan's sampling (K = {e['plan_samples']}); ADE {e['ade_px']['mean']:.2f} px",
                "value": f"{e['plan_sampling_ms']:.0f} ms",
                "against": "" if ref is None else f"DDIM 10: {ref['plan_sampling_ms']:.0f} ms",
                "ratio": ratio,
                "goal": "",
                "met": "",
            }
        )
    return rows


def _ceiling(figure: str, ms: float, goal_ms: float) -> dict:
    return {
        "figure": figure,
        "value": f"{ms:.0f} ms",
        "against": "",
        "ratio": "",
        "goal": f"≤ {goal_ms:.0f} ms",
        "met": "met" if ms <= goal_ms else "not met",
    }


def format_all(r: dict) -> str:
    lines = ["| figure | value | against | ratio | goal | |", "|---|---|---|---|---|---|"]
    for row in r["table"]:
        lines.append(
            f"| {row['figure']} | {row['value']} | {row['against']} | {row['ratio']} | {row['goal']} | {row['met']} |"
        )
    w = r["wall_s"]
    lines.append("")
    lines.append("Wall time: " + ", ".join(f"{k} {v:.0f} s" for k, v in w.items()) + ".")
    return "\n".join(lines)
