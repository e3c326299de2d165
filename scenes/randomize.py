"""Domain randomisation: light and table per episode, distractor objects, evaluation variants.

Training episodes draw light position and intensity from a mild range and keep the plain
table. The ``background`` variant (never in training data) changes the table's colour and
texture and the light's colour and intensity beyond those ranges.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from scenes.objects import COLOURS, SceneObject, add_box, add_cylinder, add_sphere
from scenes.task import Placer
from scenes.workcell import WorkcellConfig

__all__ = ["randomize_workcell", "add_distractors", "DISTRACTOR_KINDS"]

TRAIN_TABLE_RGBA = (0.62, 0.55, 0.47, 1.0)
BACKGROUND_TABLES = [
    ((0.25, 0.32, 0.45, 1.0), "checker", (0.15, 0.18, 0.25)),
    ((0.55, 0.2, 0.18, 1.0), "noise", (0.3, 0.1, 0.08)),
    ((0.3, 0.45, 0.3, 1.0), "grain", (0.12, 0.2, 0.12)),
    ((0.85, 0.85, 0.85, 1.0), "checker", (0.6, 0.6, 0.62)),
    ((0.2, 0.2, 0.2, 1.0), "noise", (0.4, 0.4, 0.4)),
]


def randomize_workcell(base: WorkcellConfig, rng: np.random.Generator, variant: str) -> WorkcellConfig:
    """The episode's workcell: light jittered always; table and light colour changed for ``background``."""
    light_pos = (
        float(rng.uniform(0.2, 1.0)),
        float(rng.uniform(-0.6, 0.6)),
        float(rng.uniform(1.6, 2.4)),
    )
    if variant != "background":
        level = float(rng.uniform(0.65, 0.85))
        return dataclasses.replace(base, light_pos_m=light_pos, light_diffuse=(level, level, level))
    rgba, texture, rgb2 = BACKGROUND_TABLES[int(rng.integers(len(BACKGROUND_TABLES)))]
    tint = rng.uniform(0.6, 1.0, size=3)
    level = float(rng.uniform(0.45, 1.1))
    return dataclasses.replace(
        base,
        table_rgba=rgba,
        table_texture=texture,
        texture_rgb2=rgb2,
        light_pos_m=light_pos,
        light_diffuse=tuple(float(v) for v in tint * level),
        ambient=tuple(float(v) for v in rng.uniform(0.15, 0.4, size=3)),
    )


# kind → (category, synonyms, footprint radius)
DISTRACTOR_KINDS: dict[str, tuple[str, tuple[str, ...], float]] = {
    "ball": ("ball", (), 0.03),
    "block": ("block", ("cube",), 0.03),
    "can": ("can", ("tin",), 0.035),
    "eraser": ("eraser", (), 0.04),
    "marker": ("marker", ("pen",), 0.06),
}


def add_distractors(
    spec: mujoco.MjSpec,
    rng: np.random.Generator,
    placer: Placer,
    task_objects: list[SceneObject],
    variant: str,
    max_count: int = 3,
) -> list[SceneObject]:
    """Add 0–``max_count`` distractors of random kinds, colours and free places.

    A distractor never shares both colour and category with a task object, so every
    instruction stays unambiguous.
    """
    taken = {(o.colour, c) for o in task_objects for c in (o.category, *o.synonyms)}
    out: list[SceneObject] = []
    n = int(rng.integers(0, max_count + 1))
    for i in range(n):
        kind = list(DISTRACTOR_KINDS)[int(rng.integers(len(DISTRACTOR_KINDS)))]
        category, synonyms, radius = DISTRACTOR_KINDS[kind]
        colours = [c for c in COLOURS if (c, category) not in taken]
        colour = colours[int(rng.integers(len(colours)))]
        xy = placer.sample(radius + 0.01)
        if xy is None:
            continue
        taken.add((colour, category))
        name = f"distractor_{i}"
        yaw = float(rng.uniform(-np.pi, np.pi))
        rgba = COLOURS[colour]
        if kind == "ball":
            add_sphere(spec, name, (xy[0], xy[1], 0.025), 0.025, rgba, mass=0.05)
            half = (0.025, 0.025, 0.025)
        elif kind == "block":
            add_box(spec, name, (xy[0], xy[1], 0.02), yaw, (0.02, 0.02, 0.02), rgba, mass=0.05)
            half = (0.02, 0.02, 0.02)
        elif kind == "can":
            add_cylinder(spec, name, (xy[0], xy[1], 0.04), yaw, 0.028, 0.04, rgba, mass=0.08)
            half = (0.028, 0.028, 0.04)
        elif kind == "eraser":
            add_box(spec, name, (xy[0], xy[1], 0.01), yaw, (0.035, 0.015, 0.01), rgba, mass=0.03)
            half = (0.035, 0.015, 0.01)
        else:
            body = add_cylinder(spec, name, (xy[0], xy[1], 0.008), 0.0, 0.008, 0.055, rgba, mass=0.02)
            x, y, z, w = Rotation.from_euler("zx", [yaw, np.pi / 2]).as_quat()  # lying on its side
            body.quat = [float(w), float(x), float(y), float(z)]
            half = (0.055, 0.008, 0.008)
        out.append(
            SceneObject(
                name=name,
                category=category,
                colour=colour,
                body=name,
                role="distractor",
                synonyms=synonyms,
                size_m=half,
            )
        )
    return out
