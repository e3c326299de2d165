"""One thread for every MuJoCo rendering call of the studio.

An EGL context can be current on one thread at a time, and viser runs plain ``def``
callbacks on a thread pool; so every renderer is created, used and closed on this single
worker, which also keeps two tabs from rendering at once on a small CPU.
"""

from __future__ import annotations

import concurrent.futures
from collections.abc import Callable
from typing import TypeVar

__all__ = ["GLThread"]

T = TypeVar("T")


class GLThread:
    """A single-worker executor for OpenGL work; :meth:`run` blocks until the job is done."""

    def __init__(self) -> None:
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="studio-gl")

    def run(self, fn: Callable[..., T], *args, **kwargs) -> T:
        """Run ``fn(*args, **kwargs)`` on the GL thread and return its result (or raise its error)."""
        return self._pool.submit(fn, *args, **kwargs).result()

    def close(self) -> None:
        self._pool.shutdown(wait=True)
