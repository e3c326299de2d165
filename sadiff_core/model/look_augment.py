"""A scene's look randomised for the skill classifier's training: the table and the light.

The classifier reads the image, and the training scenes all stand on one plain table under
one range of white light. On a table of another colour or texture, or under a tinted light,
its image features move and it reads the wrong skill with certainty (measured on the
development seeds: 12 of 25 hinged doors in the background variant read as sliding, each at
p ≈ 1). Domain randomisation (Tobin et al. 2017) is the standard remedy: the same scene
shown on random tables under random light, with the same label.

What changes, per copy: the table's pixels (seen as nothing in the segmentation and at the
table's height) get a random colour and one of a few generic patterns (plain, stripes, a
grid, smooth blobs, fine noise) keeping the render's shading; then the whole image gets a
random per-channel light gain and a brightness offset. Nothing here reads the evaluation
variants' tables or lights.

Written here rather than taken from an augmentation library: the table's pixels come from
the simulator's depth and segmentation, which torchvision's or albumentations' colour
transforms do not know about, and the rest is three lines of numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from robot.camera import Observation

__all__ = ["LookAugmentConfig", "table_mask", "randomise_look"]

PATTERNS = ("plain", "stripes", "grid", "blobs", "noise")


@dataclass(frozen=True)
class LookAugmentConfig:
    """Attributes:
    table_z_m: a pixel whose base-frame point lies within this of the table top (z = 0) and
        that shows no object is the table's.
    gain_range: per-channel light gain, uniform. offset_range: brightness offset in [0, 1] units.
    period_px_range: stripe / grid / blob period in pixels (of a 128-pixel image).
    """

    table_z_m: float = 0.006
    gain_range: tuple[float, float] = (0.6, 1.15)
    offset_range: tuple[float, float] = (-0.08, 0.08)
    period_px_range: tuple[float, float] = (6.0, 40.0)


def table_mask(obs: Observation, cfg: LookAugmentConfig | None = None) -> np.ndarray:
    """(H, W) bool: the table's pixels (needs the observation's segmentation)."""
    cfg = cfg or LookAugmentConfig()
    if obs.seg is None:
        raise ValueError("the table's pixels need a simulated observation's segmentation")
    xyz, valid = obs.pixel_points_base()
    h, w = obs.depth_m.shape
    near = (np.abs(xyz[:, 2]) < cfg.table_z_m) & valid
    return near.reshape(h, w) & (obs.seg < 0)


def _pattern(kind: str, shape: tuple[int, int], period_px: float, rng: np.random.Generator) -> np.ndarray:
    """(H, W) float in [0, 1]: where the second colour shows."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    angle = rng.uniform(0, np.pi)
    u = xx * np.cos(angle) + yy * np.sin(angle)
    v = -xx * np.sin(angle) + yy * np.cos(angle)
    if kind == "plain":
        return np.zeros(shape, np.float32)
    if kind == "stripes":
        return (np.sin(2 * np.pi * u / period_px) > 0).astype(np.float32)
    if kind == "grid":
        return ((np.floor(u / period_px) + np.floor(v / period_px)) % 2).astype(np.float32)
    if kind == "blobs":
        small = rng.random((max(2, int(h / period_px) + 2), max(2, int(w / period_px) + 2))).astype(np.float32)
        return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC).clip(0, 1)
    return rng.random(shape).astype(np.float32)  # noise


def randomise_look(
    obs: Observation, rng: np.random.Generator, cfg: LookAugmentConfig | None = None, table: np.ndarray | None = None
) -> np.ndarray:
    """One copy of ``obs.rgb`` (H, W, 3) uint8 on a random table under a random light.

    ``table``: :func:`table_mask` when already computed. Returns (H, W, 3) uint8.
    """
    cfg = cfg or LookAugmentConfig()
    table = table_mask(obs, cfg) if table is None else table
    img = obs.rgb.astype(np.float32) / 255.0
    if table.any():
        seen = img[table]  # (n, 3)
        shade = seen.mean(1) / max(float(seen.mean()), 1e-3)  # the render's light and shadows on the table
        c1, c2 = rng.uniform(0.05, 0.95, size=3), rng.uniform(0.05, 0.95, size=3)
        kind = PATTERNS[int(rng.integers(len(PATTERNS)))]
        mix = _pattern(kind, table.shape, float(rng.uniform(*cfg.period_px_range)), rng)[table][:, None]
        img[table] = ((1 - mix) * c1 + mix * c2) * shade[:, None]
    img = img * rng.uniform(*cfg.gain_range, size=3) + rng.uniform(*cfg.offset_range)
    return (img.clip(0, 1) * 255 + 0.5).astype(np.uint8)
