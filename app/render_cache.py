"""The camera views of freshly built episodes, shared by every tab.

Every tab opens on the studio's default scene, and operators reload, reopen and go back to
scenes they saw; each opening rendered the same frozen initial state again on the one GL
thread (two MuJoCo renderers, about 0.3–0.4 s). An episode's state right after it is built
depends only on (task, seed, variant), so its views are kept here, bounded, and reused. Only
fresh episodes: a view of a state a run changed is always rendered.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from robot.camera import Observation

__all__ = ["RenderCache", "RenderCacheConfig"]


@dataclass(frozen=True)
class RenderCacheConfig:
    """Args:
    scenes: views kept (each about 0.5 MiB: the model's RGB-D and segmentation at 128 px and
        the display RGB at 384 px); the least recently opened goes first.
    """

    scenes: int = 16


class RenderCache:
    """(task, seed, variant) → (observation, display RGB) of the freshly built episode.

    The arrays are made read-only when stored, so that no tab can change another's view.
    Thread-safe; the lock is held only to read or write the table, never while rendering.
    """

    def __init__(self, config: RenderCacheConfig | None = None) -> None:
        self.config = config or RenderCacheConfig()
        self._lock = threading.Lock()
        self._views: OrderedDict[tuple, tuple[Observation, np.ndarray]] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def get(self, key: tuple) -> tuple[Observation, np.ndarray] | None:
        with self._lock:
            view = self._views.get(key)
            if view is None:
                self.misses += 1
                return None
            self._views.move_to_end(key)
            self.hits += 1
            return view

    def put(self, key: tuple, obs: Observation, rgb: np.ndarray) -> None:
        for a in (*vars(obs).values(), rgb):
            if isinstance(a, np.ndarray):
                a.flags.writeable = False
        with self._lock:
            self._views[key] = (obs, rgb)
            self._views.move_to_end(key)
            while len(self._views) > self.config.scenes:
                self._views.popitem(last=False)

    def __len__(self) -> int:
        with self._lock:
            return len(self._views)
