"""``sadiff-eval instruction-fit``: how well the instruction-fit check tells instructions a
skill can do from ones no skill does, on instructions written for this and never trained on.

    sadiff-eval instruction-fit [--checkpoint DIR] [--json FILE]

Two sets, each of paraphrases of the five trained skills (verbs and wordings the suite's
templates do not use) and of requests no skill does ("look at", "paint", "count"…): TUNE
chose :attr:`~sadiff_core.language.scope.FitConfig.min_similarity`; TEST reports it. Printed:
the accepted paraphrases and refused requests per set at the configured threshold, the
similarity of each instruction, and the best threshold on TUNE.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

__all__ = ["TUNE", "TEST", "evaluate", "main"]

# (instruction, its object phrases, the skill it asks for or None when no skill does it)
TUNE: list[tuple[str, list[str], str | None]] = [
    ("grab the red block and set it on the blue plate", ["red block", "blue plate"], "pick_place"),
    ("carry the red block over to the blue plate", ["red block", "blue plate"], "pick_place"),
    ("could you put the red block in the bowl", ["red block", "bowl"], "pick_place"),
    ("set the red block down on the blue plate", ["red block", "blue plate"], "pick_place"),
    ("tip the green cup into the bowl", ["green cup", "bowl"], "pouring"),
    ("pour the contents of the green cup into the bowl", ["green cup", "bowl"], "pouring"),
    ("dump the green cup out into the blue bowl", ["green cup", "blue bowl"], "pouring"),
    ("nudge the red puck onto the yellow target", ["red puck", "yellow target"], "pushing"),
    ("push the red puck toward the yellow circle", ["red puck", "yellow circle"], "pushing"),
    ("shove the red puck across to the yellow target", ["red puck", "yellow target"], "pushing"),
    ("pull out the drawer of the cabinet", ["drawer", "cabinet"], "slide_opening"),
    ("slide the lid of the box open", ["lid", "box"], "slide_opening"),
    ("draw the drawer out of the cabinet", ["drawer", "cabinet"], "slide_opening"),
    ("swing the door of the cabinet open", ["door", "cabinet"], "hinge_opening"),
    ("flip open the lid of the toolbox", ["lid", "toolbox"], "hinge_opening"),
    ("pull the microwave door open", ["microwave", "door"], "hinge_opening"),
    ("look at the green block", ["green block"], None),
    ("sing to the green block", ["green block"], None),
    ("paint the red block blue", ["red block"], None),
    ("count the blocks", ["blocks"], None),
    ("point at the blue plate", ["blue plate"], None),
    ("describe the drawer", ["drawer"], None),
    ("what colour is the red block", ["red block"], None),
    ("smell the green cup", ["green cup"], None),
    ("eat the red block", ["red block"], None),
    ("hello there", [], None),
    ("remember where the red block is", ["red block"], None),
    ("take a picture of the microwave", ["microwave"], None),
]

TEST: list[tuple[str, list[str], str | None]] = [
    ("take the blue block and drop it onto the red plate", ["blue block", "red plate"], "pick_place"),
    ("transfer the green block to the white plate", ["green block", "white plate"], "pick_place"),
    ("lift the blue block and place it in the box", ["blue block", "box"], "pick_place"),
    ("please move the green block onto the red plate", ["green block", "red plate"], "pick_place"),
    ("empty out the red mug into the green bowl", ["red mug", "green bowl"], "pouring"),
    ("pour the beads of the red mug into the bowl", ["red mug", "bowl"], "pouring"),
    ("tilt the red mug so it pours into the bowl", ["red mug", "bowl"], "pouring"),
    ("push the blue puck over onto the green target", ["blue puck", "green target"], "pushing"),
    ("nudge the blue puck to the green square", ["blue puck", "green square"], "pushing"),
    ("slide the blue puck along the table to the green target", ["blue puck", "green target"], "pushing"),
    ("pull the top drawer out", ["top drawer"], "slide_opening"),
    ("open the drawer of the desk", ["drawer", "desk"], "slide_opening"),
    ("slide open the door of the cupboard", ["door", "cupboard"], "slide_opening"),
    ("open up the door of the wardrobe", ["door", "wardrobe"], "hinge_opening"),
    ("lift up the lid of the chest", ["lid", "chest"], "hinge_opening"),
    ("swing the safe's door open", ["safe", "door"], "hinge_opening"),
    ("stare at the blue block", ["blue block"], None),
    ("wave at the red mug", ["red mug"], None),
    ("name the colour of the plate", ["plate"], None),
    ("listen to the microwave", ["microwave"], None),
    ("draw a picture of the red mug", ["red mug"], None),
    ("ignore the blue block", ["blue block"], None),
    ("tell me a joke about the drawer", ["drawer"], None),
    ("break the green block", ["green block"], None),
    ("thank you", [], None),
    ("photograph the wardrobe", ["wardrobe"], None),
    ("is the drawer open", ["drawer"], None),
    ("guess the weight of the red mug", ["red mug"], None),
]


def evaluate(fit, items: list[tuple[str, list[str], str | None]], threshold: float | None = None) -> dict:
    """Accepted paraphrases and refused requests of ``items`` at ``threshold`` (default: the
    check's own), with every instruction's similarity."""
    t = fit.config.min_similarity if threshold is None else threshold
    rows = []
    for text, phrases, skill in items:
        f = fit.score(text, phrases)
        rows.append({"instruction": text, "skill": skill, "similarity": f.similarity, "nearest": f.nearest,
                     "nearest_skill": f.skill, "accepted": f.similarity >= t})
    doable = [r for r in rows if r["skill"]]
    other = [r for r in rows if not r["skill"]]
    return {"threshold": t, "paraphrases_accepted": sum(r["accepted"] for r in doable), "paraphrases": len(doable),
            "requests_refused": sum(not r["accepted"] for r in other), "requests": len(other),
            "nearest_skill_right": sum(r["nearest_skill"] == r["skill"] for r in doable), "rows": rows}


def best_threshold(fit, items) -> tuple[float, float]:
    """The threshold with the highest balanced accuracy on ``items`` (the midpoint of the best
    interval), and that accuracy."""
    r = evaluate(fit, items, threshold=2.0)
    sims = sorted({row["similarity"] for row in r["rows"]})
    cuts = [sims[0] - 1e-3] + [(a + b) / 2 for a, b in zip(sims, sims[1:])] + [sims[-1] + 1e-3]
    best = max(cuts, key=lambda c: _balanced(r["rows"], c))
    return float(best), _balanced(r["rows"], best)


def _balanced(rows, t: float) -> float:
    doable = [r["similarity"] >= t for r in rows if r["skill"]]
    other = [r["similarity"] < t for r in rows if not r["skill"]]
    return 0.5 * (float(np.mean(doable)) + float(np.mean(other)))


def main(argv: list[str] | None = None) -> int:
    from sadiff_core.language.scope import InstructionFit, suite_templates
    from sadiff_core.model.checkpoint import read_checkpoint_config

    ap = argparse.ArgumentParser(prog="sadiff-eval instruction-fit", description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default=str(Path(__file__).resolve().parents[2] / "checkpoints" / "sadiff_flow"),
                    help="the flow model whose skills count as known (default checkpoints/sadiff_flow)")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args(argv)
    fit = InstructionFit(suite_templates(read_checkpoint_config(args.checkpoint)["model"]["skills"]))
    out = {"known": len(fit.known), "tune": evaluate(fit, TUNE), "test": evaluate(fit, TEST)}
    out["tune_best_threshold"], out["tune_best_balanced_accuracy"] = best_threshold(fit, TUNE)
    for name in ("tune", "test"):
        r = out[name]
        print(f"{name.upper()}: at similarity ≥ {r['threshold']:.2f}, {r['paraphrases_accepted']} of {r['paraphrases']} "
              f"paraphrases accepted (nearest instruction of the right skill: {r['nearest_skill_right']}), "
              f"{r['requests_refused']} of {r['requests']} requests no skill does refused")
        for row in sorted(r["rows"], key=lambda row: -row["similarity"]):
            mark = "ok " if row["accepted"] == bool(row["skill"]) else "BAD"
            print(f"  {mark} {row['similarity']:.2f} {row['skill'] or '—':14s} {row['instruction']!r} ~ "
                  f"{row['nearest']!r} ({row['nearest_skill']})")
    print(f"best threshold on TUNE: {out['tune_best_threshold']:.2f} "
          f"(balanced accuracy {out['tune_best_balanced_accuracy']:.2f}); {out['known']} known instructions")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
