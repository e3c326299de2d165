"""``sadiff-eval language``: does the pipeline understand instructions worded as operators write them?

    sadiff-eval language [--split tune|test|both] [--checkpoint DIR] [--json FILE] [--knn-weight W]

The benchmark (``sadiff_core/eval/language_set/``, JSON Lines) holds instructions for the five
skills, the two unseen ones and the compound scenes, and requests no skill does, each a
template over the episode's object phrases (:mod:`sadiff_core.language.placeholders`) with its
intended skill. It was written outside the code, as families (one way of phrasing each, with
surface variants: politeness, typos, dropped articles, …), and split TUNE / TEST by family.
TUNE chooses (the scope model's calibration, the weight of the words' skill evidence); TEST
only reports.

Each item is instantiated on one episode (its tasks in turn; the first seed from the split's
base where a colour-less reference is unambiguous), rendered as the rollouts render, and read
by the planner up to the flow sampling (:meth:`sadiff_core.planner.Planner.read`):

- **accepted**: an in-scope instruction that was not refused;
- **grounding**: the objects it names boxed, and the moving one chosen as the target;
- **skill**: the skill read (unseen skills as the paper explains them: stacking as
  pick_place, wiping as pushing; a compound instruction decomposed into its scene's subtasks);
- **refused**: a request no skill does that was refused (by the detector, the scope model or
  the skill–object check);
- **ECE**: the expected calibration error of the skill probabilities (10 bins, the trained
  skills' items), and of the scope model's in-scope probability.
"""

from __future__ import annotations

import argparse
import functools
import json
import re
import sys
import time
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sadiff_core.language.lexicon import is_object_noun

__all__ = [
    "Item",
    "Case",
    "load_items",
    "instantiate",
    "read_case",
    "summarise",
    "main",
    "EXPECTED_READING",
    "SPLIT_SEEDS",
]

SET_DIR = Path(__file__).resolve().parent / "language_set"
EXPECTED_READING = {"stacking": "pick_place", "wiping": "pushing"}
"""The trained skill an unseen skill should read as (the paper's explanation)."""
SPLIT_SEEDS = {"tune": 700000, "test": 900000}


@dataclass(frozen=True)
class Item:
    """One benchmark instruction: ``text`` (a template), its ``skill`` ("none" when no skill
    does it), the ``tasks`` it fits ("*": any), its ``family`` and ``styles``."""

    id: str
    family: str
    skill: str
    tasks: tuple[str, ...]
    text: str
    styles: tuple[str, ...] = ()


@dataclass
class Case:
    """An item instantiated on an episode: ``instruction`` and the objects it names
    (placeholder → object name)."""

    item: Item
    task: str
    seed: int
    instruction: str
    objects: dict


@functools.cache
def load_items(split: str) -> tuple[Item, ...]:
    """The items of ``split`` ("tune" or "test"), read once per process."""
    if split not in SPLIT_SEEDS:
        raise ValueError(f"unknown split {split!r}; accepted: {', '.join(SPLIT_SEEDS)}")
    items = []
    for line in (SET_DIR / f"{split}.jsonl").read_text().splitlines():
        if line.strip():
            d = json.loads(line)
            items.append(
                Item(d["id"], d["family"], d["skill"], tuple(d["tasks"]), d["text"], tuple(d.get("styles", ())))
            )
    return tuple(items)


def unambiguous_in(template: str, ep) -> bool:
    """Whether ``template``'s objects are unambiguous in ``ep``: a colour-less reference
    (``{x:noun}``, or a noun written out) only where no other object shares the noun."""
    from sadiff_core.language.placeholders import fields

    if not any(form == "noun" for _, form in fields(template)) and "{" in template and not _writes_nouns(template):
        return True
    return _unambiguous(ep)


def _writes_nouns(template: str) -> bool:
    bare = re.sub(r"\{[^}]*\}", " ", template).lower()
    return any(is_object_noun(w) for w in re.findall(r"[a-z]+", bare))


def _unambiguous(ep) -> bool:
    """Whether every task object's noun names it alone in the scene (so that a colour-less
    reference, by placeholder or written out, is unambiguous)."""
    objs = list(ep.layout.objects)
    for name in ep.task.placeholders(ep.layout).values():
        o = next(x for x in objs if x.name == name)
        nouns = {o.category, *o.synonyms}
        if sum(1 for x in objs if x is not o and nouns & {x.category, *x.synonyms}) > 0:
            return False
    return True


def instantiate(items: list[Item], split: str, tries: int = 40) -> list[Case]:
    """Each item on one episode: its family's k-th item on the family's (k mod n)-th task."""
    from sadiff_core.language.placeholders import fill
    from scenes.registry import make_episode, task_names

    base = SPLIT_SEEDS[split]
    trained_tasks = tuple(task_names(include_unseen=False))  # where a "*" request is put
    k_in_family: Counter = Counter()
    cases = []
    for it in items:
        k = k_in_family[it.family]
        k_in_family[it.family] += 1
        tasks = trained_tasks if it.tasks == ("*",) else it.tasks
        task = tasks[(k + hash_family(it.family)) % len(tasks)]
        for j in range(tries):
            seed = base + (k * 7 + j) % 1000
            ep = make_episode(task, seed, "train")
            filled = fill(it.text, ep)
            if _unambiguous(ep):
                break
        cases.append(Case(it, task, seed, filled.text, filled.objects))
    return cases


def hash_family(family: str) -> int:
    """A stable small number per family (spreads families over their tasks)."""
    return sum(ord(c) for c in family)


_OBS_CACHE: dict = {}


def _scene(task: str, seed: int):
    from scenes.registry import make_episode
    from scenes.render import RenderConfig

    key = (task, seed)
    if key not in _OBS_CACHE:
        ep = make_episode(task, seed, "train")
        with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
            obs = r.observe(ep.data)
        if len(_OBS_CACHE) > 256:
            _OBS_CACHE.clear()
        _OBS_CACHE[key] = (ep, obs)
    return _OBS_CACHE[key]


def read_case(planner, case: Case, config=None) -> dict:
    """Read ``case`` with ``planner`` up to the flow sampling; a JSON-ready record."""
    from sadiff_core.language.decompose import DecompositionError, RuleDecomposer, SceneFacts
    from sadiff_core.perception.detect import DetectionError
    from sadiff_core.planner import PlannerConfig, PlanningError

    ep, obs = _scene(case.task, case.seed)
    it = case.item
    rec = {
        "id": it.id,
        "family": it.family,
        "skill": it.skill,
        "styles": list(it.styles),
        "task": case.task,
        "seed": case.seed,
        "instruction": case.instruction,
        "refused": False,
        "reason": "",
        "read_skill": "",
        "probs": {},
        "in_scope": None,
        "grounded": None,
        "target_ok": None,
    }
    expected_names = set(case.objects.values())
    try:
        if it.skill == "compound":
            facts = SceneFacts.from_observation(obs, ep.joint_kinds())
            steps = RuleDecomposer().decompose(case.instruction, ep.layout.objects, facts)
            truth = ep.layout.params["subtasks"]
            got = [(st.skill, st.target) for st in steps]
            rec["read_skill"] = " → ".join(f"{s}({t})" for s, t in got)
            rec["skill_ok"] = got == [(g["skill"], g["target"]) for g in truth] and all(
                st.reference == g["reference"] for st, g in zip(steps, truth) if g["skill"] == "pick_place"
            )
            named = {st.target for st in steps} | {st.reference for st in steps if st.reference}
            rec["grounded"] = bool(expected_names <= named | {"cabinet"})
            rec["target_ok"] = rec["grounded"]
            return rec
        cfg = config or PlannerConfig()
        reading = planner.read(obs, case.instruction, ep.layout.objects, config=cfg)
        names = {b.name for b in reading.boxes}
        rec.update(
            read_skill=reading.skill,
            probs=reading.skill_probs,
            target=reading.target.name,
            reference=reading.reference.name if reading.reference is not None else "",
            in_scope=reading.fit.in_scope if reading.fit is not None else None,
            s_in=reading.fit.similarity if reading.fit is not None else None,
            s_out=reading.fit.out_similarity if reading.fit is not None else None,
            action=reading.fit.action if reading.fit is not None else "",
        )
        if it.skill != "none":
            expected_target = _expected_target(case.objects)
            rec["grounded"] = bool(expected_names <= names)
            rec["target_ok"] = expected_target is None or reading.target.name == expected_target
            rec["skill_ok"] = reading.skill == EXPECTED_READING.get(it.skill, it.skill)
    except (DetectionError, DecompositionError, PlanningError) as e:
        rec.update(refused=True, reason=f"{type(e).__name__}: {e}")
        fit = getattr(e, "fit", None)
        if fit is not None:
            rec.update(in_scope=fit.in_scope, action=fit.action, s_in=fit.similarity, s_out=fit.out_similarity)
        if it.skill not in ("none",):
            rec.update(grounded=False, target_ok=False, skill_ok=False)
    return rec


def _expected_target(objects: dict) -> str | None:
    for key in ("src", "obj", "part", "tool", "item"):
        if key in objects:
            return objects[key]
    return None


def _ece(conf: np.ndarray, correct: np.ndarray, bins: int = 10) -> float:
    if len(conf) == 0:
        return float("nan")
    edges = np.linspace(0, 1, bins + 1)
    idx = np.clip(np.digitize(conf, edges[1:-1]), 0, bins - 1)
    return float(
        sum(
            abs(conf[idx == b].mean() - correct[idx == b].mean()) * (idx == b).mean()
            for b in range(bins)
            if (idx == b).any()
        )
    )


def summarise(records: list[dict]) -> dict:
    """The benchmark's figures over ``records`` (one split)."""
    ins = [r for r in records if r["skill"] != "none"]
    oos = [r for r in records if r["skill"] == "none"]
    accepted = [r for r in ins if not r["refused"]]
    grounded = [r for r in ins if r["grounded"] and r["target_ok"]]
    skill_ok = [r for r in ins if r.get("skill_ok")]
    trained = [r for r in accepted if r["skill"] not in EXPECTED_READING and r["skill"] != "compound" and r["probs"]]
    conf = np.array([max(r["probs"].values()) for r in trained])
    corr = np.array([r["probs"] and max(r["probs"], key=r["probs"].get) == r["skill"] for r in trained], float)
    scoped = [r for r in records if r["in_scope"] is not None]
    s_conf = np.array([r["in_scope"] for r in scoped])
    s_true = np.array([r["skill"] != "none" for r in scoped], float)
    per_skill = defaultdict(dict)
    for s in sorted({r["skill"] for r in records}):
        rs = [r for r in records if r["skill"] == s]
        if s == "none":
            per_skill[s] = {"n": len(rs), "refused": sum(r["refused"] for r in rs)}
        else:
            per_skill[s] = {
                "n": len(rs),
                "accepted": sum(not r["refused"] for r in rs),
                "grounded": sum(bool(r["grounded"] and r["target_ok"]) for r in rs),
                "skill": sum(bool(r.get("skill_ok")) for r in rs),
                "read_as": dict(Counter(r["read_skill"] or "(refused)" for r in rs if not r.get("skill_ok"))),
            }
    return {
        "n_in_scope": len(ins),
        "n_out_of_scope": len(oos),
        "accepted": len(accepted) / max(1, len(ins)),
        "grounding": len(grounded) / max(1, len(ins)),
        "skill_accuracy": len(skill_ok) / max(1, len(ins)),
        "skill_accuracy_accepted": sum(bool(r.get("skill_ok")) for r in accepted) / max(1, len(accepted)),
        "refused_out_of_scope": sum(r["refused"] for r in oos) / max(1, len(oos)),
        "ece_skill": _ece(conf, corr),
        "ece_scope": _ece(s_conf, s_true),
        "per_skill": dict(per_skill),
    }


def run(planner, split: str, config=None, progress: bool = True) -> tuple[list[dict], dict]:
    """Every case of ``split`` read by ``planner``: (records, summary)."""
    from tqdm import tqdm

    cases = instantiate(load_items(split), split)
    records = [read_case(planner, c, config) for c in tqdm(cases, desc=f"language {split}", disable=not progress)]
    return records, summarise(records)


def fit_scope(records: list[dict]) -> tuple[float, float, float]:
    """The scope model's calibration, (w_in, w_out, bias), by logistic regression of "in scope"
    on (s_in, s_out) over ``records`` (TUNE's: TEST never chooses), with a small L2 penalty."""
    from scipy.optimize import minimize

    rs = [r for r in records if r.get("s_in") is not None and r["skill"] != "compound"]
    X = np.array([[r["s_in"], r["s_out"], 1.0] for r in rs])
    y = np.array([r["skill"] != "none" for r in rs], float)

    def nll(w):
        z = X @ w
        return float(np.sum(np.logaddexp(0, z) - y * z) + 1e-2 * np.sum(w[:2] ** 2))

    return tuple(round(float(v), 2) for v in minimize(nll, np.zeros(3), method="BFGS").x)


def to_markdown(summaries: dict[str, dict]) -> str:
    lines = [
        "| split | in-scope | out-of-scope | accepted | grounding | skill | refused (out of scope) | ECE skill | ECE scope |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for split, s in summaries.items():
        lines.append(
            f"| {split.upper()} | {s['n_in_scope']} | {s['n_out_of_scope']} | {100 * s['accepted']:.1f} % | "
            f"{100 * s['grounding']:.1f} % | {100 * s['skill_accuracy']:.1f} % | {100 * s['refused_out_of_scope']:.1f} % | "
            f"{s['ece_skill']:.3f} | {s['ece_scope']:.3f} |"
        )
    for split, s in summaries.items():
        lines += [
            "",
            f"{split.upper()} per group:",
            "",
            "| group | n | accepted | grounded | skill | refused | read otherwise as |",
            "|---|---|---|---|---|---|---|",
        ]
        for g, d in s["per_skill"].items():
            if g == "none":
                lines.append(f"| none | {d['n']} | | | | {d['refused']} | |")
            else:
                other = ", ".join(f"{k} {v}" for k, v in sorted(d["read_as"].items(), key=lambda kv: -kv[1])[:3])
                lines.append(f"| {g} | {d['n']} | {d['accepted']} | {d['grounded']} | {d['skill']} | | {other} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from sadiff_core.eval.cli import CKPT
    from sadiff_core.planner import Planner, PlannerConfig

    p = argparse.ArgumentParser(prog="sadiff-eval language", description=__doc__.split("\n\n")[0])
    p.add_argument("--split", choices=("tune", "test", "both"), default="both")
    p.add_argument("--checkpoint", default=str(CKPT / "sadiff_flow"))
    p.add_argument(
        "--knn-weight", type=float, default=None, help="weight of the words' skill evidence (default: the planner's)"
    )
    p.add_argument(
        "--classifier-floor",
        type=float,
        default=None,
        help="the floor under the classifier's probabilities when joined with the words' (default: the planner's)",
    )
    p.add_argument(
        "--destination-odds",
        type=float,
        default=None,
        help="the odds a flat or a standing destination gives pushing or picking (default: the planner's; 1: none)",
    )
    p.add_argument("--json", type=Path, default=None, help="write every record and the summaries here")
    p.add_argument("--markdown", type=Path, default=None)
    p.add_argument(
        "--fit-scope",
        action="store_true",
        help="also fit the scope model's calibration on TUNE and print it (FitConfig.weights)",
    )
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    if args.fit_scope and "tune" not in (("tune", "test") if args.split == "both" else (args.split,)):
        p.error("--fit-scope fits on TUNE: use --split tune or both")
    if not (Path(args.checkpoint) / "config.json").is_file():
        p.error(f"--checkpoint {args.checkpoint}: no checkpoint there (config.json missing)")
    planner = Planner.from_checkpoint(args.checkpoint)
    overrides = {
        "knn_weight": args.knn_weight,
        "classifier_floor": args.classifier_floor,
        "destination_odds": args.destination_odds,
    }
    cfg = PlannerConfig(**{k: v for k, v in overrides.items() if v is not None})
    splits = ("tune", "test") if args.split == "both" else (args.split,)
    out, summaries = {}, {}
    t = time.perf_counter()
    for split in splits:
        records, summary = run(planner, split, cfg, progress=not args.no_progress)
        out[split] = {"summary": summary, "records": records}
        summaries[split] = summary
    md = to_markdown(summaries)
    print(md)
    if args.fit_scope:
        print(f"\nscope calibration fitted on TUNE: FitConfig.weights = {fit_scope(out['tune']['records'])}")
    print(f"\n{time.perf_counter() - t:.0f} s")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))
    if args.markdown:
        args.markdown.write_text(md + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
