"""Qualitative figures of a benchmark run: the flows the model generated, drawn on the camera
image, for the first rollouts of every row (the paper's qualitative flows of unseen skills)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["flow_figure"]


def flow_figure(specs, path: Path, per_row: int = 4, display_px: int = 192) -> Path:
    """Re-plan the first ``per_row`` rollouts of each row of ``specs`` (their episodes,
    instructions and sampling settings) up to the flows, and draw each one's best-lifting sample
    over the whole flow on its camera image; a grid, one row per benchmark row, saved as PNG.

    Returns the path written.
    """
    import cv2

    from sadiff_core.eval.rollout import cached_planner
    from sadiff_core.lifting.lift import LiftSettings
    from sadiff_core.perception.drawing import draw_tracks, flow_grid
    from sadiff_core.planner import PlannerConfig
    from scenes.registry import make_episode
    from scenes.render import RenderConfig

    rows: dict[str, list] = {}
    for s in specs:
        if len(rows.setdefault(s.label, [])) < per_row:
            rows[s.label].append(s)
    tiles, titles = [], []
    for chosen in rows.values():
        for s in chosen:
            ep = make_episode(s.task, s.seed, s.variant)
            with ep.renderer(RenderConfig(width_px=128, height_px=128)) as r:
                obs = r.observe(ep.data)
            with ep.renderer(RenderConfig(width_px=display_px, height_px=display_px)) as r:
                rgb = r.rgb(ep.data)
            planner = cached_planner(s.checkpoint)
            cfg = PlannerConfig(
                n_samples=s.n_samples,
                steps=s.steps,
                seed=s.seed,
                check_skill=False,
                check_fit=False,
                lift=LiftSettings(lam=s.lam, use_prior=s.use_prior),
            )
            try:
                prop = planner.propose(obs, s.instruction or ep.instruction, ep.layout.objects, config=cfg)
                lifted = planner.lift(prop, cfg.lift)
                flow = prop.flows_px[lifted.best]
                tiles.append(draw_tracks(rgb, flow, len(flow) - 1, 128))
                titles.append(f"{s.task}/{s.seed}: {prop.skill}")
            except Exception as e:  # a row's failure is drawn as a blank tile with the reason
                tiles.append(np.full_like(rgb, 240))
                titles.append(f"{s.task}/{s.seed}: {type(e).__name__}")
        while len(tiles) % per_row:
            tiles.append(np.full((display_px, display_px, 3), 255, np.uint8))
            titles.append("")
    grid = flow_grid(tiles, titles, columns=per_row)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.png")
    cv2.imwrite(str(tmp), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))
    tmp.replace(path)
    return path
