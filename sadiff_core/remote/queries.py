"""Answering a Zenoh queryable on a worker thread (never inside a Zenoh callback)."""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable

import zenoh

__all__ = ["serve_queries"]


def serve_queries(queryable: zenoh.Queryable, answer: Callable[[zenoh.Query], None], stop: threading.Event) -> None:
    """Answer each query of ``queryable`` with ``answer(query)`` until ``stop`` is set or the
        session closes. A reply that cannot be sent (the querier went away) is not an error; any
    other fault of ``answer`` is printed and the next query served. Each
        query is ended right after its answer: until it is dropped, the querier's ``get`` waits for
        its whole timeout."""
    while not stop.is_set():
        try:
            q = queryable.recv()
        except Exception:
            return  # the session closed
        try:
            answer(q)
        except zenoh.ZError:
            pass  # the querier went away before the reply
        except Exception:
            traceback.print_exc()  # a fault in ``answer``: reported, and the service keeps serving
        finally:
            q.drop()
