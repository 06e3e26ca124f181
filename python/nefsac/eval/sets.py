"""Correspondence sets on disk: what ``nefsac pairs`` writes and ``nefsac eval`` reads.

A set is a list of :class:`PairRecord` (correspondences, match quality, intrinsics, image sizes and the
ground-truth relative pose x2 = R x1 + t of one image pair).  Two layouts, both plain numpy (no pickle):

* one ``.npz`` file (the default): all pairs packed; ``x1``, ``x2`` (total, 2) and ``quality`` (total,)
  concatenated with ``offsets`` (pairs + 1,) marking each pair's slice, then per pair ``K1``, ``K2``
  (pairs, 3, 3), ``size1``, ``size2`` (pairs, 2; width, height), ``R`` (pairs, 3, 3), ``t`` (pairs, 3),
  ``gap`` (pairs,; 0 when the dataset has no frame gap), ``name``, ``dataset``, ``image1``, ``image2``
  (strings), ``has_quality`` (pairs,) and ``__meta__`` (a JSON string: how the set was built);
* a folder: ``set.json`` (the meta and the list of pair files) and one ``NNNNN.npz`` per pair holding the
  same fields unpacked.

:func:`save_pair_set` writes either (a path ending in ``.npz`` gives the file), :func:`load_pair_set` reads
either and :func:`load_pair_set_meta` only the meta.
"""
from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np

__all__ = ["PairRecord", "save_pair_set", "load_pair_set", "load_pair_set_meta", "SET_FORMAT_VERSION"]

SET_FORMAT_VERSION = 1
PathLike = Union[str, os.PathLike]


@dataclass
class PairRecord:
    """One image pair of a correspondence set (pixel coordinates; ``quality`` higher is better, 1 - ratio)."""
    name: str
    x1: np.ndarray
    x2: np.ndarray
    quality: Optional[np.ndarray]
    K1: np.ndarray
    K2: np.ndarray
    image_size1: Tuple[int, int]
    image_size2: Tuple[int, int]
    R: np.ndarray
    t: np.ndarray
    gap: int = 0
    dataset: str = ""
    image1: str = ""
    image2: str = ""
    meta: Dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.x1.shape[0])

    def __getitem__(self, key: str) -> Any:          # dict-style access: rec["x1"]
        try:
            return getattr(self, key)
        except AttributeError:
            raise KeyError(key) from None

    def keys(self) -> List[str]:
        return [f.name for f in fields(self)]

    def as_dict(self) -> Dict[str, Any]:
        return {k: getattr(self, k) for k in self.keys()}


def _check_record(i: int, r: PairRecord) -> None:
    x1 = np.asarray(r.x1)
    x2 = np.asarray(r.x2)
    if x1.ndim != 2 or x1.shape[1] != 2 or x1.shape != x2.shape:
        raise ValueError(f"pair {i} ({r.name}): x1 and x2 must both be (n, 2), got {x1.shape} and {x2.shape}")
    if r.quality is not None and np.asarray(r.quality).reshape(-1).shape[0] != x1.shape[0]:
        raise ValueError(f"pair {i} ({r.name}): quality must have {x1.shape[0]} values")
    for k in ("K1", "K2", "R"):
        if np.asarray(getattr(r, k)).shape != (3, 3):
            raise ValueError(f"pair {i} ({r.name}): {k} must be 3x3")
    if np.asarray(r.t).reshape(-1).shape != (3,):
        raise ValueError(f"pair {i} ({r.name}): t must have 3 values")


def _atomic_savez(path: Path, arrays: Dict[str, np.ndarray], compressed: bool) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp.npz")
    os.close(fd)
    try:
        (np.savez_compressed if compressed else np.savez)(tmp, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _per_pair_arrays(r: PairRecord) -> Dict[str, np.ndarray]:
    q = r.quality
    return dict(
        name=np.array(str(r.name)), dataset=np.array(str(r.dataset)), image1=np.array(str(r.image1 or "")),
        image2=np.array(str(r.image2 or "")),
        x1=np.asarray(r.x1, np.float64).reshape(-1, 2), x2=np.asarray(r.x2, np.float64).reshape(-1, 2),
        quality=np.asarray(q, np.float64).reshape(-1) if q is not None else np.zeros(0),
        has_quality=np.array(q is not None),
        K1=np.asarray(r.K1, np.float64), K2=np.asarray(r.K2, np.float64),
        size1=np.asarray(r.image_size1, np.int64).reshape(2), size2=np.asarray(r.image_size2, np.int64).reshape(2),
        R=np.asarray(r.R, np.float64), t=np.asarray(r.t, np.float64).reshape(3), gap=np.array(int(r.gap)),
        pair_meta=np.array(json.dumps(r.meta or {}, default=str)))


def save_pair_set(path: PathLike, records: Sequence[PairRecord], meta: Optional[Dict[str, Any]] = None,
                  compressed: bool = False) -> Path:
    """Write ``records`` to ``path``: one packed ``.npz`` when the name ends in ``.npz``, else a folder.

    The write is atomic for the ``.npz`` layout (a reader never sees a half-written file)."""
    path = Path(path)
    records = list(records)
    for i, r in enumerate(records):
        _check_record(i, r)
    meta = dict(meta or {})
    meta.setdefault("format_version", SET_FORMAT_VERSION)
    meta["pairs"] = len(records)
    if path.suffix.lower() == ".npz":
        counts = [int(np.asarray(r.x1).shape[0]) for r in records]
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

        def cat(key, width):
            parts = [np.asarray(getattr(r, key), np.float64).reshape(-1, width) for r in records]
            return np.concatenate(parts) if parts else np.zeros((0, width))

        quality = np.concatenate([np.asarray(r.quality, np.float64).reshape(-1) if r.quality is not None
                                  else np.full(c, np.nan) for r, c in zip(records, counts)]) \
            if records else np.zeros(0)
        arrays = dict(
            x1=cat("x1", 2), x2=cat("x2", 2), quality=quality, offsets=offsets,
            has_quality=np.array([r.quality is not None for r in records], bool),
            K1=np.array([np.asarray(r.K1, np.float64) for r in records]).reshape(-1, 3, 3),
            K2=np.array([np.asarray(r.K2, np.float64) for r in records]).reshape(-1, 3, 3),
            size1=np.array([tuple(r.image_size1) for r in records], np.int64).reshape(-1, 2),
            size2=np.array([tuple(r.image_size2) for r in records], np.int64).reshape(-1, 2),
            R=np.array([np.asarray(r.R, np.float64) for r in records]).reshape(-1, 3, 3),
            t=np.array([np.asarray(r.t, np.float64).reshape(3) for r in records]).reshape(-1, 3),
            gap=np.array([int(r.gap) for r in records], np.int64),
            name=np.array([str(r.name) for r in records], dtype=str),
            dataset=np.array([str(r.dataset) for r in records], dtype=str),
            image1=np.array([str(r.image1 or "") for r in records], dtype=str),
            image2=np.array([str(r.image2 or "") for r in records], dtype=str),
            pair_meta=np.array([json.dumps(r.meta or {}, default=str) for r in records], dtype=str),
            __meta__=np.array(json.dumps(meta, default=str)))
        _atomic_savez(path, arrays, compressed)
        return path
    if path.exists() and not path.is_dir():
        raise ValueError(f"{path} exists and is not a folder (name the output *.npz for the one-file layout)")
    path.mkdir(parents=True, exist_ok=True)
    files = []
    for i, r in enumerate(records):
        fname = f"{i:05d}.npz"
        _atomic_savez(path / fname, _per_pair_arrays(r), compressed)
        files.append(fname)
    for stale in path.glob("*.npz"):           # pairs of an earlier, bigger set written into the same folder
        if stale.name not in set(files):
            stale.unlink()
    meta["files"] = files
    tmp = path / ".set.json.tmp"
    tmp.write_text(json.dumps(meta, indent=1, default=str))
    os.replace(tmp, path / "set.json")
    return path


def _str(a) -> str:
    return str(np.asarray(a).reshape(()).item()) if np.asarray(a).size == 1 else ""


# What a set file may hold: (shape, dtype kinds) per known member, None for a size read from the file (n: the
# correspondences, P: the pairs); any other member is never read. The headers are checked, against these and
# against each other (the same n and P everywhere), before any data is read (nefsac._files.NpzReader).
_PACKED_SPEC = {
    "x1": (("n", 2), "fiu"), "x2": (("n", 2), "fiu"), "quality": (("n",), "fiu"), "offsets": (("P1",), "iu"),
    "has_quality": (("P",), "biu"), "K1": (("P", 3, 3), "fiu"), "K2": (("P", 3, 3), "fiu"),
    "size1": (("P", 2), "iuf"), "size2": (("P", 2), "iuf"), "R": (("P", 3, 3), "fiu"), "t": (("P", 3), "fiu"),
    "gap": (("P",), "iu"), "name": (("P",), "U"), "dataset": (("P",), "U"), "image1": (("P",), "U"),
    "image2": (("P",), "U"), "pair_meta": (("P",), "U"),
}
_SINGLE_SPEC = {
    "x1": (("n", 2), "fiu"), "x2": (("n", 2), "fiu"), "quality": (("q",), "fiu"), "has_quality": ((), "biu"),
    "K1": ((3, 3), "fiu"), "K2": ((3, 3), "fiu"), "size1": ((2,), "iuf"), "size2": ((2,), "iuf"),
    "R": ((3, 3), "fiu"), "t": ((3,), "fiu"), "gap": ((), "iu"), "name": ((), "U"), "dataset": ((), "U"),
    "image1": ((), "U"), "image2": ((), "U"), "pair_meta": ((), "U"),
}


def _open(path: Path, spec: Dict[str, Tuple[tuple, str]]) -> Dict[str, np.ndarray]:
    """The known members of a set file, each checked from its header first (shapes consistent with each other,
    dtypes of the expected kinds); ValueError naming the file and the member."""
    from .._files import NpzReader  # noqa: PLC0415
    where = f"correspondence set {path}"
    with NpzReader(path, where) as z:
        sizes: Dict[str, int] = {}
        headers = {}
        for key, (shape, kinds) in spec.items():
            if key not in z:
                continue
            hshape, dtype = z.header(key)
            if dtype.kind not in kinds or dtype.hasobject:
                raise ValueError(f"{where}: member {key!r} has dtype {dtype}, expected kind {'/'.join(kinds)}")
            if len(hshape) != len(shape):
                raise ValueError(f"{where}: member {key!r} has shape {hshape}, expected {len(shape)} dimensions")
            for want, got in zip(shape, hshape):
                if isinstance(want, str):
                    if sizes.setdefault(want, got) != got:
                        raise ValueError(f"{where}: member {key!r} has shape {hshape}, inconsistent with the other "
                                         f"members ({want} = {sizes[want]})")
                elif want != got:
                    raise ValueError(f"{where}: member {key!r} has shape {hshape}, expected {shape}")
            headers[key] = (hshape, dtype)
        if "P" in sizes and "P1" in sizes and sizes["P1"] != sizes["P"] + 1:
            raise ValueError(f"{where}: member 'offsets' has {sizes['P1']} entries for {sizes['P']} pairs "
                             f"(expected {sizes['P'] + 1})")
        return {key: z.read(key, kinds=spec[key][1], max_bytes=1 << 34) for key in headers}


def _resolve(path: PathLike) -> Path:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"correspondence set not found: {path}")
    return path


def load_pair_set_meta(path: PathLike) -> Dict[str, Any]:
    """The meta (JSON) of a set: dataset, settings it was built with, number of pairs, ..."""
    from .._files import NpzReader  # noqa: PLC0415
    path = _resolve(path)
    if path.is_dir():
        j = path / "set.json"
        if not j.exists():
            raise ValueError(f"{path} is a folder without set.json (not a correspondence set)")
        try:
            meta = json.loads(j.read_text())
        except (OSError, UnicodeDecodeError, ValueError) as e:
            raise ValueError(f"cannot read correspondence set {j}: {type(e).__name__}: {e}") from None
    else:
        with NpzReader(path, f"correspondence set {path}") as z:
            if "__meta__" not in z:
                raise ValueError(f"{path} is not a correspondence set (no __meta__)")
            try:
                meta = json.loads(z.read_str("__meta__"))
            except ValueError as e:
                raise ValueError(f"cannot read correspondence set {path}: __meta__ is not JSON: {e}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"correspondence set {path}: its meta is not a JSON object")
    return meta


def _required(d: Dict[str, np.ndarray], keys: Iterable[str], where: Path) -> None:
    missing = [k for k in keys if k not in d]
    if missing:
        raise ValueError(f"{where} is not a correspondence set (missing {', '.join(missing)})")


_PACKED = ("x1", "x2", "quality", "offsets", "has_quality", "K1", "K2", "size1", "size2", "R", "t", "gap", "name")
_SINGLE = ("x1", "x2", "K1", "K2", "size1", "size2", "R", "t", "name")


def _pair_meta(text: str, where: Path) -> Dict[str, Any]:
    try:
        m = json.loads(text or "{}")
    except ValueError as e:
        raise ValueError(f"{where}: a pair's pair_meta is not JSON: {e}") from None
    if not isinstance(m, dict):
        raise ValueError(f"{where}: a pair's pair_meta is not a JSON object")
    return m


def _record_from_single(d: Dict[str, np.ndarray], where: Path) -> PairRecord:
    _required(d, _SINGLE, where)
    hq = bool(np.asarray(d.get("has_quality", np.array(d.get("quality", np.zeros(0)).size > 0))).reshape(()))
    if hq and d.get("quality", np.zeros(0)).shape[0] != d["x1"].shape[0]:
        raise ValueError(f"{where}: quality has {d.get('quality', np.zeros(0)).shape[0]} values for "
                         f"{d['x1'].shape[0]} correspondences")
    pm = _str(d["pair_meta"]) if "pair_meta" in d else "{}"
    return PairRecord(
        name=_str(d["name"]), x1=np.ascontiguousarray(d["x1"], np.float64).reshape(-1, 2),
        x2=np.ascontiguousarray(d["x2"], np.float64).reshape(-1, 2),
        quality=np.ascontiguousarray(d["quality"], np.float64).reshape(-1) if hq else None,
        K1=np.asarray(d["K1"], np.float64).reshape(3, 3), K2=np.asarray(d["K2"], np.float64).reshape(3, 3),
        image_size1=tuple(int(v) for v in np.asarray(d["size1"]).reshape(2)),
        image_size2=tuple(int(v) for v in np.asarray(d["size2"]).reshape(2)),
        R=np.asarray(d["R"], np.float64).reshape(3, 3), t=np.asarray(d["t"], np.float64).reshape(3),
        gap=int(np.asarray(d.get("gap", 0)).reshape(())), dataset=_str(d.get("dataset", np.array(""))),
        image1=_str(d.get("image1", np.array(""))), image2=_str(d.get("image2", np.array(""))),
        meta=_pair_meta(pm, where))


# What a damaged set can raise while its records are built (beyond ValueError): reported as a ValueError
# naming the file, never as the bare error.
_DAMAGE = (IndexError, TypeError, AttributeError, KeyError, OverflowError, UnicodeError)


def load_pair_set(path: PathLike) -> List[PairRecord]:
    """All pairs of a set written by :func:`save_pair_set` (a ``.npz`` file or a folder), in order.

    Raises FileNotFoundError (no such path) or ValueError (not a set / unreadable / damaged), naming the path.
    Only the known members are read, each checked from its header before its data (no decompression bomb)."""
    path = _resolve(path)
    if path.is_dir():
        meta = load_pair_set_meta(path)
        files = meta.get("files") or sorted(p.name for p in path.glob("*.npz"))
        if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
            raise ValueError(f"{path}/set.json: 'files' must be a list of file names")
        out = []
        for f in files:
            p = path / f
            if not p.is_file() or p.resolve().parent != path.resolve():
                raise ValueError(f"{path}: pair file {f} listed in set.json is missing (or not in the set's folder)")
            try:
                out.append(_record_from_single(_open(p, _SINGLE_SPEC), p))
            except _DAMAGE as e:
                raise ValueError(f"{p}: damaged pair file: {type(e).__name__}: {e}") from None
        return out
    try:
        return _load_packed(path)
    except _DAMAGE as e:
        raise ValueError(f"{path}: damaged correspondence set: {type(e).__name__}: {e}") from None


def _load_packed(path: Path) -> List[PairRecord]:
    d = _open(path, _PACKED_SPEC)
    _required(d, _PACKED, path)
    off = np.asarray(d["offsets"], np.int64)
    P = len(off) - 1
    if P < 0 or off[0] != 0 or np.any(np.diff(off) < 0) or off[-1] != len(d["x1"]) or len(d["name"]) != P:
        raise ValueError(f"{path}: inconsistent correspondence set (offsets do not match the arrays)")
    ds, im1, im2 = (d.get(k, np.array([""] * P)) for k in ("dataset", "image1", "image2"))
    pm = d.get("pair_meta", np.array(["{}"] * P))
    x1, x2, q = d["x1"], d["x2"], d["quality"]
    out = []
    for i in range(P):
        a, b = int(off[i]), int(off[i + 1])
        out.append(PairRecord(
            name=str(d["name"][i]), x1=np.ascontiguousarray(x1[a:b], np.float64),
            x2=np.ascontiguousarray(x2[a:b], np.float64),
            quality=np.ascontiguousarray(q[a:b], np.float64) if bool(d["has_quality"][i]) else None,
            K1=np.array(d["K1"][i], np.float64), K2=np.array(d["K2"][i], np.float64),
            image_size1=(int(d["size1"][i][0]), int(d["size1"][i][1])),
            image_size2=(int(d["size2"][i][0]), int(d["size2"][i][1])),
            R=np.array(d["R"][i], np.float64), t=np.array(d["t"][i], np.float64), gap=int(d["gap"][i]),
            dataset=str(ds[i]), image1=str(im1[i]), image2=str(im2[i]), meta=_pair_meta(str(pm[i]), path)))
    return out
