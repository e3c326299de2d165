"""Flow tracks drawn on an image with OpenCV: the studio's flow frames and the benchmark's
qualitative figures draw the same way."""

from __future__ import annotations

import functools

import cv2
import numpy as np

__all__ = ["draw_tracks", "draw_track_frames", "track_colours", "flow_grid"]


def track_colours(n: int) -> np.ndarray:
    """(n, 3) uint8 RGB, one hue per track around the colour wheel (neighbouring keypoints differ)."""
    hsv = np.zeros((1, n, 3), np.uint8)
    hsv[0, :, 0] = (np.arange(n) * 37) % 180  # OpenCV hue is 0…179
    hsv[0, :, 1] = 220
    hsv[0, :, 2] = 255
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0]


@functools.lru_cache(maxsize=8)
def _colour_groups(n: int) -> tuple[tuple[tuple[int, int, int], np.ndarray], ...]:
    """Tracks grouped by colour, so OpenCV draws each colour's lines in one call (hues repeat
    every 180 / gcd(37, 180) tracks)."""
    groups: dict[tuple[int, int, int], list[int]] = {}
    for k, c in enumerate(track_colours(n).tolist()):
        groups.setdefault(tuple(c), []).append(k)
    return tuple((c, np.asarray(ix)) for c, ix in groups.items())


def _layout(rgb: np.ndarray, flow_px: np.ndarray, flow_image_px: int):
    """(image copy, (T, N, 2) float pixel points, (T, N, 2) int32 fixed-point points, colour groups, line thickness)."""
    flow = np.asarray(flow_px, np.float64)
    if flow.ndim != 3 or flow.shape[-1] != 2:
        raise ValueError(f"flow_px must be (T, N, 2), got {flow.shape}")
    out = np.ascontiguousarray(rgb).copy()
    h, w = out.shape[:2]
    px = flow * np.array([w / flow_image_px, h / flow_image_px])
    fixed = np.round(px * (1 << _SHIFT)).astype(np.int32)
    thick = max(1, round(min(h, w) / 300))
    return out, px, fixed, _colour_groups(flow.shape[1]), thick


_SHIFT = 4  # sub-pixel line drawing: coordinates × 16


def _dots(img: np.ndarray, pts_px: np.ndarray, thick: int) -> None:
    """Each point as a filled disc of radius ``thick`` + 1 in its track's colour, stamped with
    numpy in one assignment (hundreds of ``cv2.circle`` calls cost more than the lines)."""
    r = thick + 1
    dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
    disc = dx**2 + dy**2 <= r * r + r  # a round stamp at small radii
    dx, dy = dx[disc], dy[disc]
    h, w = img.shape[:2]
    c = np.floor(pts_px).astype(np.int64)
    xs, ys = c[:, :1] + dx[None], c[:, 1:] + dy[None]
    ok = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
    colours = np.broadcast_to(track_colours(len(pts_px))[:, None, :], (*xs.shape, 3))
    img[ys[ok], xs[ok]] = colours[ok]


def draw_tracks(
    rgb: np.ndarray, flow_px: np.ndarray, frame: int, flow_image_px: int, tail: int | None = None
) -> np.ndarray:
    """The image with every keypoint's track up to ``frame`` and its point at ``frame``.

    Args:
        rgb: (H, W, 3) uint8 image (left untouched).
        flow_px: (T, N, 2) tracks in pixels of a ``flow_image_px`` square image (the model's).
        frame: the frame drawn, 0…T-1. tail: frames of track behind it (None: from frame 0).
    Returns:
        (H, W, 3) uint8 copy with the overlay.
    """
    out, px, pts, groups, thick = _layout(rgb, flow_px, flow_image_px)
    if not 0 <= frame < len(pts):
        raise ValueError(f"frame must lie in 0…{len(pts) - 1}, got {frame}")
    lo = 0 if tail is None else max(0, frame - tail)
    if frame > lo:
        for c, ix in groups:
            cv2.polylines(out, list(pts[lo : frame + 1, ix].transpose(1, 0, 2)), False, c, thick, cv2.LINE_AA, _SHIFT)
    _dots(out, px[frame], thick)
    return out


def draw_track_frames(rgb: np.ndarray, flow_px: np.ndarray, flow_image_px: int) -> list[np.ndarray]:
    """``[draw_tracks(rgb, flow_px, t, flow_image_px) for t in range(T)]``, drawn incrementally
    (each frame adds its segments to the last frame's lines): T images for the cost of about one
    set of lines plus T sets of points."""
    lines, px, pts, groups, thick = _layout(rgb, flow_px, flow_image_px)
    frames = []
    for t in range(len(pts)):
        if t:
            for c, ix in groups:
                cv2.polylines(
                    lines, list(pts[t - 1 : t + 1, ix].transpose(1, 0, 2)), False, c, thick, cv2.LINE_AA, _SHIFT
                )
        img = lines.copy()
        _dots(img, px[t], thick)
        frames.append(img)
    return frames


def flow_grid(tiles: list[np.ndarray], titles: list[str], columns: int = 4) -> np.ndarray:
    """(H', W', 3) uint8: equal-sized RGB tiles in a grid, each with its title above it."""
    if not tiles:
        raise ValueError("flow_grid needs at least one tile")
    h, w = tiles[0].shape[:2]
    band = 18
    rows = (len(tiles) + columns - 1) // columns
    out = np.full((rows * (h + band), min(columns, len(tiles)) * w, 3), 255, np.uint8)
    for i, (tile, title) in enumerate(zip(tiles, titles)):
        r, c = divmod(i, columns)
        y, x = r * (h + band), c * w
        out[y + band : y + band + h, x : x + w] = tile
        cv2.putText(
            out, title[: max(8, w // 6)], (x + 3, y + 13), cv2.FONT_HERSHEY_SIMPLEX, 0.36, (0, 0, 0), 1, cv2.LINE_AA
        )
    return out
