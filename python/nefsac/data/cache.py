"""On-disk cache of correspondences keyed by image content and matcher settings (npz files)."""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Callable, Dict, Optional, Union

import numpy as np

__all__ = ["file_hash", "MatchCache", "default_cache_dir"]

_HASHES: Dict[tuple, str] = {}


def default_cache_dir() -> Path:
    return Path(os.environ.get("NEFSAC_CACHE", Path.home() / ".cache" / "nefsac" / "matches"))


def file_hash(path: Union[str, os.PathLike]) -> str:
    """SHA-1 of the file's bytes (memoised on path, size and mtime)."""
    path = os.fspath(path)
    try:
        st = os.stat(path)
    except OSError as e:
        raise OSError(f"cannot read image {path}: {e}") from e
    key = (os.path.abspath(path), st.st_size, st.st_mtime_ns)
    h = _HASHES.get(key)
    if h is None:
        d = hashlib.sha1()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                d.update(chunk)
        h = d.hexdigest()
        _HASHES[key] = h
    return h


class MatchCache:
    """``get_or_compute(key_parts, compute)``: arrays dict loaded from ``dir/<sha1>.npz`` or computed and stored.

    A file that cannot be read back (truncated, corrupt, wrong content) is deleted and rebuilt."""

    def __init__(self, directory: Optional[Union[str, os.PathLike]] = None):
        self.dir = Path(directory) if directory is not None else default_cache_dir()
        self.hits = 0
        self.misses = 0
        self.rebuilt = 0

    @staticmethod
    def make_key(**parts) -> str:
        blob = json.dumps(parts, sort_keys=True, default=str).encode()
        return hashlib.sha1(blob).hexdigest()

    def path(self, key: str) -> Path:
        return self.dir / key[:2] / f"{key}.npz"

    def load(self, key: str, required=()) -> Optional[Dict[str, np.ndarray]]:
        p = self.path(key)
        if not p.exists():
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                out = {k: z[k] for k in z.files}
            if any(r not in out for r in required):
                raise ValueError("missing arrays")
            return out
        except Exception:  # noqa: BLE001 - any unreadable file is rebuilt
            try:
                p.unlink()
            except OSError:
                pass
            self.rebuilt += 1
            return None

    def save(self, key: str, arrays: Dict[str, np.ndarray]) -> Path:
        p = self.path(key)
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=p.parent, suffix=".tmp.npz")
        os.close(fd)
        try:
            np.savez(tmp, **arrays)
            os.replace(tmp, p)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return p

    def get_or_compute(self, key: str, compute: Callable[[], Dict[str, np.ndarray]], required=()):
        got = self.load(key, required)
        if got is not None:
            self.hits += 1
            return got
        self.misses += 1
        arrays = compute()
        self.save(key, arrays)
        return arrays
