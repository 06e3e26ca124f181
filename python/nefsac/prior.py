"""Correspondence prior: a per-correspondence inlier classifier, run natively (beyond the paper; no torch).

A context-normalised PointNet (Yi et al., "Learning to Find Good Correspondences", CVPR 2018) maps all n
correspondences of a pair, (n, 4) in the NeFSAC filter's input convention, to one inlier logit each. Inside the
estimator (``RansacOptions.filter_prior``, default True) its probabilities, squared, weight the guided half of
the filter's batches from the first batch on, multiplied into the vote weights; the base half stays as the base
sampler draws it (README "Correspondence prior"). Training: :mod:`nefsac.train.prior`.

    from nefsac.prior import CorrespondencePrior
    prior = CorrespondencePrior.load("F")                    # the shipped prior_F, or a path
    p = prior.probabilities(x1, x2, image_size1=(w, h), image_size2=(w, h))   # (n,) in (0, 1)

Network (``width`` C channels, ``blocks`` residual blocks)::

    x = in.weight @ p + in.bias                                  (C, n), p: (4, n)
    per block b: h = x; twice (j = 0, 1): h = relu(scale * CN(W h) + shift); x = x + h
    logit = out.weight @ x + out.bias                            (n,)
    CN(z): each channel minus its mean over the n points, divided by (its population std + 1e-3)

Weight file: an ``.npz`` with float32 arrays ``in.weight`` (C, 4), ``in.bias`` (C,), ``block{b}.{j}.weight``
(C, C), ``block{b}.{j}.scale`` (C,), ``block{b}.{j}.shift`` (C,) (batch normalisation folded), ``out.weight``
(C,), ``out.bias`` (1,), and ``__meta__`` (0-d unicode JSON): ``{"format_version": 1, "kind": "prior",
"problem": "E" | "F", "input_normalization": "camera" | "image_unit", "width": C, "blocks": B, "training": {...}}``.
Loading rejects missing or misshapen arrays, non-finite weights and a larger ``format_version`` (ValueError).
"""
from __future__ import annotations

import json
import os
import threading
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Union

import numpy as np

__all__ = ["CorrespondencePrior", "save_prior", "load_prior_arrays", "load_cached", "reference_logits"]

FORMAT_VERSION = 1
_MODELS = Path(__file__).resolve().parent / "models"


def _shapes(width: int, blocks: int) -> Dict[str, tuple]:
    s = {"in.weight": (width, 4), "in.bias": (width,), "out.weight": (width,), "out.bias": (1,)}
    for b in range(blocks):
        for j in range(2):
            s[f"block{b}.{j}.weight"] = (width, width)
            s[f"block{b}.{j}.scale"] = (width,)
            s[f"block{b}.{j}.shift"] = (width,)
    return s


def _meta_sizes(meta: Mapping[str, Any], where: str):
    """(width, blocks) of a prior's metadata, with its format_version and problem checked (ValueErrors)."""
    if not isinstance(meta, Mapping):
        raise ValueError(f"{where}: __meta__ must be a JSON object")
    version = meta.get("format_version", FORMAT_VERSION)
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ValueError(f"{where}: format_version must be an integer >= 1, got {version!r}")
    if version > FORMAT_VERSION:
        raise ValueError(f"{where}: format_version {version} is newer than this reader ({FORMAT_VERSION})")
    if meta.get("problem") not in ("E", "F"):
        raise ValueError(f"{where}: __meta__ problem must be 'E' or 'F'")
    width, blocks = meta.get("width"), meta.get("blocks")
    if any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) for v in (width, blocks)):
        raise ValueError(f"{where}: __meta__ needs integer 'width' and 'blocks'")
    if not (1 <= width <= 1024 and 0 <= blocks <= 64):
        raise ValueError(f"{where}: width must be in [1, 1024] and blocks in [0, 64]")
    return int(width), int(blocks)


def _check(arrays: Mapping[str, Any], meta: Mapping[str, Any], where: str) -> Dict[str, np.ndarray]:
    width, blocks = _meta_sizes(meta, where)
    out = {}
    for k, shape in _shapes(width, blocks).items():
        if k not in arrays:
            raise ValueError(f"{where}: missing array {k!r}")
        a = np.asarray(arrays[k])
        if a.dtype.kind not in "fiu":
            raise ValueError(f"{where}: array {k!r} has non-real dtype {a.dtype} (expected float32)")
        a = np.ascontiguousarray(a, dtype=np.float32)
        if a.shape != shape:
            raise ValueError(f"{where}: array {k!r} has shape {a.shape}, expected {shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{where}: array {k!r} has non-finite values")
        out[k] = a
    return out


def save_prior(path: Union[str, os.PathLike], arrays: Mapping[str, Any], meta: Mapping[str, Any]) -> Path:
    """Writes a prior weight file (the format above); returns its path."""
    meta = {"format_version": FORMAT_VERSION, "kind": "prior", **dict(meta)}
    arr = _check(arrays, meta, str(path))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        np.savez(f, __meta__=np.array(json.dumps(meta)), **arr)
    return path


def load_prior_arrays(path: Union[str, os.PathLike]):
    """(arrays, meta) of a prior weight file, checked. Read with :class:`nefsac._files.NpzReader`: ``__meta__``
    first, then only the arrays it implies, each checked from its header (shape, dtype) before its data."""
    from ._files import ModelNotFoundError, NpzReader, _exists  # noqa: PLC0415
    path = Path(path)
    where = f"prior: {str(path)!r}"
    if not _exists(path):
        raise ModelNotFoundError(f"prior: no such file {str(path)!r}")
    if path.is_dir():
        raise ValueError(f"{where} is a directory, expected a prior .npz file")
    with NpzReader(path, where) as z:
        if "__meta__" not in z:
            raise ValueError(f"{where} has no __meta__")
        try:
            meta = json.loads(z.read_str("__meta__"))
        except (TypeError, json.JSONDecodeError):
            raise ValueError(f"{where} has a __meta__ that is not JSON") from None
        width, blocks = _meta_sizes(meta, str(path))
        raw = {}
        for k, shape in _shapes(width, blocks).items():
            if k not in z:
                raise ValueError(f"{path}: missing array {k!r}")
            raw[k] = z.read(k, shape=shape, kinds="fiu")
    return _check(raw, meta, str(path)), meta


def reference_logits(arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any], pts: np.ndarray) -> np.ndarray:
    """The network in float64 numpy (the parity oracle of the native path): (n, 4) -> (n,) logits."""
    p = np.asarray(pts, dtype=np.float64).T
    x = arrays["in.weight"].astype(np.float64) @ p + arrays["in.bias"].astype(np.float64)[:, None]
    for b in range(int(meta["blocks"])):
        h = x
        for j in range(2):
            z = arrays[f"block{b}.{j}.weight"].astype(np.float64) @ h
            mu = z.mean(1, keepdims=True)
            sd = np.sqrt(((z - mu) ** 2).mean(1, keepdims=True))
            z = (z - mu) / (sd + 1e-3)
            z = arrays[f"block{b}.{j}.scale"][:, None] * z + arrays[f"block{b}.{j}.shift"][:, None]
            h = np.maximum(z, 0.0)
        x = x + h
    return arrays["out.weight"].astype(np.float64) @ x + float(arrays["out.bias"][0])


def _resolve(name_or_path: Union[str, os.PathLike]) -> Path:
    """A prior argument's file (:func:`nefsac._files.resolve_model`): a path as given; else a shipped prior's
    name ('E', 'F', 'prior_E', ...), looked up inside the package only."""
    from ._files import resolve_model  # noqa: PLC0415
    if isinstance(name_or_path, bool) or not isinstance(name_or_path, (str, os.PathLike)):
        raise ValueError(f"filter_prior must be True, False, None, a shipped prior's name, a path or a "
                         f"nefsac.CorrespondencePrior, got {type(name_or_path).__name__}")
    s = os.fspath(name_or_path)
    return resolve_model(name_or_path, [_MODELS / f"{c}.npz" for c in (s, f"prior_{s}")], "prior",
                         hint=f" ('E', 'F', or a name in {str(_MODELS)!r}; a file is read when given as a path)")


class CorrespondencePrior:
    """A loaded correspondence prior (native float32 inference)."""

    def __init__(self, arrays: Mapping[str, Any], meta: Mapping[str, Any], path: Optional[Path] = None):
        meta = {"format_version": FORMAT_VERSION, **dict(meta)}
        self._arrays = _check(arrays, meta, str(path) if path else "prior")
        self._meta = meta
        self.path = path
        from . import _core  # noqa: PLC0415
        a = self._arrays
        C, B = int(meta["width"]), int(meta["blocks"])

        def layers(name, shape):  # the 2 B layers' arrays stacked, layer l = 2 b + j
            return np.ascontiguousarray(np.stack([a[f"block{b}.{j}.{name}"] for b in range(B) for j in range(2)])
                                        if B else np.zeros((0, *shape), np.float32))
        self._native = _core._PriorNetwork(C, B, a["in.weight"], a["in.bias"], layers("weight", (C, C)),
                                           layers("scale", (C,)), layers("shift", (C,)), a["out.weight"],
                                           float(a["out.bias"][0]))

    @classmethod
    def load(cls, name_or_path: Union[str, os.PathLike]) -> "CorrespondencePrior":
        """A shipped prior by problem or name ('E', 'F', 'prior_E', ...) or a weight file's path."""
        path = _resolve(name_or_path)
        arrays, meta = load_prior_arrays(path)
        return cls(arrays, meta, path)

    @property
    def problem(self) -> str:
        return str(self._meta["problem"])

    @property
    def meta(self) -> Dict[str, Any]:
        return json.loads(json.dumps(self._meta))

    @property
    def arrays(self) -> Dict[str, np.ndarray]:
        return {k: v.copy() for k, v in self._arrays.items()}

    def __repr__(self) -> str:
        return (f"CorrespondencePrior(problem={self.problem!r}, width={self._meta['width']}, "
                f"blocks={self._meta['blocks']}, path={str(self.path) if self.path else None!r})")

    def logits(self, pts: Any) -> np.ndarray:
        """(n, 4) correspondences in the model's input convention -> (n,) float32 inlier logits (native)."""
        try:
            a = np.asarray(pts)
        except Exception as e:  # noqa: BLE001 - ragged lists, objects numpy cannot convert
            raise ValueError(f"pts must be a real (n, 4) array: {e}") from None
        if a.dtype.kind not in "fiu":
            raise ValueError(f"pts must be a real (n, 4) array, got dtype {a.dtype}")
        if a.ndim != 2 or a.shape[1] != 4:
            raise ValueError(f"pts must have shape (n, 4), got {a.shape}")
        if a.shape[0] < 1:
            raise ValueError("pts must hold at least one correspondence")
        a = np.ascontiguousarray(a, dtype=np.float32)
        if not np.all(np.isfinite(a)):
            raise ValueError("pts has NaN or infinite values")
        return self._native.logits(a)

    def probabilities(self, x1, x2, K1=None, K2=None, image_size1=None, image_size2=None) -> np.ndarray:
        """Inlier probabilities of pixel correspondences: K1 and K2 for an E prior, the image sizes (W, H) for an
        F prior (the filter's input conventions, :func:`nefsac.filter.normalize_correspondences`)."""
        from .filter import normalize_correspondences  # noqa: PLC0415
        if self.problem == "E":
            if K1 is None or K2 is None:
                raise ValueError("an E prior needs K1 and K2")
            pts = normalize_correspondences(x1, x2, K1=K1, K2=K2)
        else:
            pts = normalize_correspondences(x1, x2, image_size1=image_size1, image_size2=image_size2)
        z = self.logits(pts).astype(np.float64)
        return 1.0 / (1.0 + np.exp(-np.clip(z, -60.0, 60.0)))


_CACHE: Dict[tuple, tuple] = {}
_LOCK = threading.Lock()


def load_cached(name_or_path: Union[str, os.PathLike, bool], problem: str) -> CorrespondencePrior:
    """A prior loaded once per process and re-read when its file's time or size changes; True means the shipped
    prior of ``problem``. A repeated call costs one stat of the file (the estimators call this on every filtered
    call: resolving the path each time cost 0.2 ms, 15% of an easy F pair); a shipped prior, a file of the
    package, is not re-checked (the stat cost 3-4 us a call)."""
    if not isinstance(name_or_path, (bool, str, os.PathLike)):
        raise ValueError(f"filter_prior must be True, False, None, a shipped prior's name, a path or a "
                         f"nefsac.CorrespondencePrior, got {type(name_or_path).__name__}")
    # Path("E") is a path, "E" a name: the key tells them apart
    key = (name_or_path if isinstance(name_or_path, (bool, str)) else ("path", os.fspath(name_or_path)), problem)
    hit = _CACHE.get(key)
    if hit is not None:
        path, stamp, prior = hit
        if stamp is None:  # shipped
            return prior
        try:
            st = os.stat(path)
            if (st.st_mtime_ns, st.st_size) == stamp:
                return prior
        except OSError:
            pass
    path = _resolve(f"prior_{problem}" if name_or_path is True else name_or_path)
    st = path.stat()
    prior = CorrespondencePrior.load(path)
    if prior.problem != problem:
        raise ValueError(f"filter_prior is a prior for {prior.problem}, not for {problem}")
    with _LOCK:
        if len(_CACHE) > 16:
            _CACHE.clear()
        shipped = path.resolve().parent == _MODELS
        _CACHE[key] = (str(path), None if shipped else (st.st_mtime_ns, st.st_size), prior)
    return prior

