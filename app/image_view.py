"""Overlays on the camera image: labelled detection boxes and flow samples, drawn with OpenCV
(single-flow tracks come from :mod:`sadiff_core.perception.drawing`, shared with the benchmark's figures)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from sadiff_core.perception.boxes import Box
from sadiff_core.perception.drawing import draw_track_frames, draw_tracks, track_colours

__all__ = [
    "PALETTE",
    "colour_of",
    "draw_boxes",
    "draw_samples",
    "draw_track_frames",
    "draw_tracks",
    "sample_grid",
    "sample_tiles",
    "track_colours",
]

PALETTE: tuple[tuple[int, int, int], ...] = (
    (255, 64, 64),
    (40, 200, 255),
    (255, 200, 0),
    (80, 220, 80),
    (220, 80, 255),
    (255, 140, 40),
)
"""RGB colours of the 1st, 2nd, … detection, shared by the image and the 3D view."""


def colour_of(index: int) -> tuple[int, int, int]:
    return PALETTE[index % len(PALETTE)]


def draw_boxes(rgb: np.ndarray, boxes: Sequence[Box], labels: Sequence[str], box_px: int) -> np.ndarray:
    """The image with each box drawn as a labelled rectangle.

    Args:
        rgb: (H, W, 3) uint8 image (left untouched).
        boxes: boxes in pixels of a ``box_px`` × ``box_px`` image (the model resolution).
        labels: one text per box.
        box_px: side of the image the boxes were detected on; they are scaled to ``rgb``.
    Returns:
        (H, W, 3) uint8 copy with the overlay.
    """
    if len(labels) != len(boxes):
        raise ValueError(f"need one label per box, got {len(labels)} labels for {len(boxes)} boxes")
    out = np.ascontiguousarray(rgb).copy()
    h, w = out.shape[:2]
    sx, sy = w / box_px, h / box_px
    thick = max(1, round(min(h, w) / 200))
    font_scale = max(0.35, min(h, w) / 640)
    corners = []
    for i, box in enumerate(boxes):
        x0, y0, x1, y1 = box.xyxy_px
        p0 = (int(round(x0 * sx)), int(round(y0 * sy)))
        p1 = (int(round(x1 * sx)) - 1, int(round(y1 * sy)) - 1)
        corners.append((p0, p1))
        cv2.rectangle(out, p0, p1, colour_of(i), thick, cv2.LINE_AA)
    placed: list[tuple[int, int, int, int]] = []  # label rectangles drawn so far
    for i, ((p0, _), label) in enumerate(zip(corners, labels)):
        colour = colour_of(i)
        (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, font_scale, 1)
        lh = th + base + 3
        # Label above the box, or inside its top edge when the box touches the image top;
        # moved down past labels already drawn there, so none hides another.
        ty = p0[1] - 3 if p0[1] - lh >= 0 else p0[1] + th + 3
        tx = min(max(0, p0[0]), max(0, w - tw - 2))
        for _ in range(len(placed) + 1):
            rect = (tx, ty - th - 2, tx + tw + 2, ty + base - 1)
            hit = next(
                (r for r in placed if rect[0] < r[2] and r[0] < rect[2] and rect[1] < r[3] and r[1] < rect[3]), None
            )
            if hit is None:
                break
            ty = hit[3] + th + 3
        placed.append((tx, ty - th - 2, tx + tw + 2, ty + base - 1))
        cv2.rectangle(out, (tx, ty - th - 2), (tx + tw + 2, ty + base - 1), colour, -1)
        text_colour = (0, 0, 0) if sum(colour) > 450 else (255, 255, 255)
        cv2.putText(out, label, (tx + 1, ty - 1), cv2.FONT_HERSHEY_SIMPLEX, font_scale, text_colour, 1, cv2.LINE_AA)
    return out


def draw_samples(rgb: np.ndarray, flows_px: np.ndarray, flow_image_px: int, chosen: int) -> np.ndarray:
    """Every sample's tracks over the whole flow, one colour per sample (the palette's), the
    chosen sample drawn last and thicker; labelled #k at each sample's mean end point.

    Args:
        flows_px: (S, T, N, 2) samples in pixels of a ``flow_image_px`` square image.
    """
    flows = np.asarray(flows_px, np.float64)
    if flows.ndim != 4 or flows.shape[-1] != 2:
        raise ValueError(f"flows_px must be (S, T, N, 2), got {flows.shape}")
    out = np.ascontiguousarray(rgb).copy()
    h, w = out.shape[:2]
    scale = np.array([w / flow_image_px, h / flow_image_px])
    shift = 4
    order = [k for k in range(len(flows)) if k != chosen] + [chosen]
    for k in order:
        c = colour_of(k)
        thick = max(1, round(min(h, w) / 300)) * (2 if k == chosen else 1)
        pts = np.round(flows[k] * scale * (1 << shift)).astype(np.int32)  # (T, N, 2)
        step = max(1, flows.shape[2] // 48)  # a readable subset of the tracks
        cv2.polylines(
            out,
            [np.ascontiguousarray(pts[:, n]) for n in range(0, flows.shape[2], step)],
            False,
            c,
            thick,
            cv2.LINE_AA,
            shift,
        )
        end = flows[k, -1].mean(0) * scale
        cv2.putText(
            out,
            f"#{k}",
            (int(end[0]) + 3, int(end[1]) - 3),
            cv2.FONT_HERSHEY_SIMPLEX,
            max(0.35, min(h, w) / 640),
            c,
            1,
            cv2.LINE_AA,
        )
    return out


def sample_tiles(rgb: np.ndarray, flows_px: np.ndarray, flow_image_px: int, tile_px: int = 384) -> list[np.ndarray]:
    """One (tile_px, tile_px, 3) uint8 image per flow sample: its tracks over the whole flow on
    the camera image (resized to ``tile_px`` when it is another size).

    Args:
        flows_px: (S, T, N, 2) samples in pixels of a ``flow_image_px`` square image.
    """
    flows = np.asarray(flows_px, np.float64)
    if flows.ndim != 4 or flows.shape[-1] != 2:
        raise ValueError(f"flows_px must be (S, T, N, 2), got {flows.shape}")
    base = rgb if rgb.shape[:2] == (tile_px, tile_px) else cv2.resize(rgb, (tile_px, tile_px), cv2.INTER_AREA)
    return [draw_tracks(base, f, flows.shape[1] - 1, flow_image_px) for f in flows]


def sample_grid(tiles: Sequence[np.ndarray], scores: Sequence[float], chosen: int, cols: int = 2) -> np.ndarray:
    """The tiles of :func:`sample_tiles` in a grid, each captioned "#k  score s" (lower is
    better), the chosen sample's framed in its colour. Captions change with λ, the tracks do
    not: the tiles are drawn once per plan and only this runs on a re-solve.

    Returns:
        (rows·tile, min(S, cols)·tile, 3) uint8.
    """
    S = len(tiles)
    if len(scores) != S or S == 0:
        raise ValueError(f"need one score per tile and at least one tile, got {len(scores)} for {S}")
    t = tiles[0].shape[0]
    cols = min(S, cols)
    out = np.full((-(-S // cols) * t, cols * t, 3), 235, np.uint8)
    font = max(0.45, t / 640)
    for k, tile in enumerate(tiles):
        r, c = divmod(k, cols)
        cell = out[r * t : (r + 1) * t, c * t : (c + 1) * t]
        cell[:] = tile
        # OpenCV's Hershey fonts are ASCII only.
        caption = f"#{k}  score {scores[k]:.2f}" + ("  (executed)" if k == chosen else "")
        (tw, th), _ = cv2.getTextSize(caption, cv2.FONT_HERSHEY_SIMPLEX, font, 1)
        cv2.rectangle(cell, (0, 0), (tw + 10, th + 12), (255, 255, 255), -1)
        cv2.putText(cell, caption, (5, th + 6), cv2.FONT_HERSHEY_SIMPLEX, font, (20, 20, 20), 1, cv2.LINE_AA)
        if k == chosen:
            cv2.rectangle(cell, (2, 2), (t - 3, t - 3), colour_of(k), 5)
    return out
