"""A frame clock for the studio's animations (the flow's frames, the denoising steps, the
MuJoCo playback): it advances a frame index at a fixed rate on its own thread and calls back,
and the panel shows that frame by toggling what is visible.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

__all__ = ["Player"]


class Player:
    """Plays frames 0…n-1 at ``fps``, calling ``on_frame(k)`` for each.

    Args:
        on_frame: called with the new frame index (on the player's thread, or the caller's for
            :meth:`seek`); it should only toggle visibility or move handles.
        fps: frames per second. loop: start over at the end (else stop on the last frame).
    """

    def __init__(self, on_frame: Callable[[int], None], fps: float = 12.0, loop: bool = True) -> None:
        if not 0.5 <= fps <= 120:
            raise ValueError(f"fps must lie in 0.5…120, got {fps}")
        self.on_frame = on_frame
        self.fps = fps
        self.loop = loop
        self.n_frames = 0
        self.frame = 0
        self._playing = threading.Event()
        self._closed = False
        self._lock = threading.Lock()
        # Held while a frame is chosen and drawn, by the player's thread and by seek: a frame the
        # thread had chosen just before a pause and a seek would otherwise be drawn after the
        # seek's, leaving the view on a frame other than ``frame``.
        self._draw = threading.RLock()
        self._thread = threading.Thread(target=self._run, daemon=True, name="studio-player")
        self._thread.start()

    @property
    def playing(self) -> bool:
        return self._playing.is_set()

    def load(self, n_frames: int, frame: int = 0) -> None:
        """New frames to play (stops playing)."""
        with self._lock:
            self._playing.clear()
            self.n_frames = max(0, int(n_frames))
            self.frame = min(max(0, frame), max(0, self.n_frames - 1))

    def play(self) -> None:
        with self._lock:
            if self.n_frames > 1:
                if not self.loop and self.frame >= self.n_frames - 1:
                    self.frame = 0  # replay from the start
                self._playing.set()

    def pause(self) -> None:
        self._playing.clear()

    def toggle(self) -> None:
        self.pause() if self.playing else self.play()

    def seek(self, frame: int) -> None:
        """Show ``frame`` now (clamped); playing continues from there."""
        with self._draw:
            with self._lock:
                if self.n_frames == 0:
                    return
                self.frame = min(max(0, int(frame)), self.n_frames - 1)
                k = self.frame
            self.on_frame(k)

    def close(self) -> None:
        self._closed = True
        self._playing.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        next_t = time.perf_counter()
        while not self._closed:
            if not self._playing.wait(timeout=0.5):
                next_t = time.perf_counter()
                continue
            if self._closed:
                return
            next_t += 1.0 / self.fps
            time.sleep(max(0.0, next_t - time.perf_counter()))
            with self._draw:
                with self._lock:
                    if not self._playing.is_set() or self.n_frames == 0:
                        continue
                    k = self.frame + 1
                    if k >= self.n_frames:
                        if not self.loop:
                            self._playing.clear()
                            continue
                        k = 0
                    self.frame = k
                try:
                    self.on_frame(k)
                except Exception:  # a closed tab's handles: stop quietly
                    self._playing.clear()
