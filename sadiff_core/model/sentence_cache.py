"""Sentence embeddings of a fixed set of texts, kept on disk between processes.

The scope model (:mod:`sadiff_core.language.scope`) compares every instruction against a bank of
about a thousand known requests; MiniLM takes seconds on a small CPU to embed them, which the
studio would otherwise pay at every start. The bank is made deterministically from the model's
templates, so its embeddings are stored once, keyed by the encoder and every text, under
``$SADIFF_CACHE_DIR`` (default ``~/.cache/sadiff``). A missing, unreadable or mismatched file is
simply recomputed; a write that fails (a read-only home) only costs the time next start.

Written here rather than with a library (joblib.Memory, diskcache): one array per key, a
content hash and an atomic rename are all it needs.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

__all__ = ["cache_dir", "cached_sentences"]


def cache_dir() -> Path:
    """Where the embeddings are kept: ``$SADIFF_CACHE_DIR``, else ``~/.cache/sadiff``."""
    return Path(os.environ.get("SADIFF_CACHE_DIR") or Path.home() / ".cache" / "sadiff")


def cached_sentences(texts: Sequence[str], compute: Callable[[list[str]], np.ndarray], encoder_id: str) -> np.ndarray:
    """``compute(texts)`` — (N, D) float64 — read from the disk cache when the same encoder
    embedded the same texts before, else computed and stored.

    Args:
        texts: the N texts, in order (the order is part of the key).
        compute: texts → (N, D) embeddings.
        encoder_id: names the encoder and its version; another encoder never reads these.
    """
    texts = list(texts)
    h = hashlib.sha256(encoder_id.encode())
    for t in texts:
        h.update(b"\0" + t.encode())
    path = cache_dir() / f"sentences-{h.hexdigest()[:32]}.npy"
    try:
        emb = np.load(path, allow_pickle=False)
        if emb.ndim == 2 and len(emb) == len(texts) and emb.dtype == np.float64:
            return emb
    except (OSError, ValueError):
        pass  # absent or unreadable: computed below
    emb = np.asarray(compute(texts), np.float64)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".npy.tmp", delete=False) as f:
            np.save(f, emb)
        os.replace(f.name, path)
    except OSError:
        pass  # a read-only cache: recomputed next time
    return emb
