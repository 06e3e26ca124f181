"""NeFSAC minimal-sample filter: load a scoring network and score minimal samples natively (no torch).

The network (Cavalli, Pollefeys, Barath, ECCV 2022) maps a minimal sample of ``m`` correspondences
(channels ``x1, y1, x2, y2``; m = 5 for essential matrices "E", 7 for fundamental matrices "F") to three branch
logits ``z``; the score used to rank samples is ``prod_i sigmoid(z_i) ** w_i``. This module returns its logarithm,
``log_score = sum_i w_i * log_sigmoid(z_i)`` (float32, computed stably), and the branch probabilities
``sigmoid(z_i)``. Inference runs in the native float32 kernels of ``nefsac._core._NetworkScorer``.

Usage::

    from nefsac.filter import SampleFilter, normalize_correspondences
    filt = SampleFilter.load("reference_E_kitti")         # or a path, or a shipped model name
    pts = normalize_correspondences(x1, x2, K1=K1, K2=K2)  # (n, 4) in the model's input convention
    log_score = filt.score(pts[sample_indices])            # (B, m, 4) -> (B,)
    filt.set_points(pts); log_score = filt.score_indices(sample_indices)   # cached path, (B, m) int

Input conventions (``SampleFilter.input_normalization``)
-------------------------------------------------------
``"camera"`` (E models): calibrated coordinates, ``K^-1 [x, y, 1]^T`` dehomogenised.
``"image_unit"`` (F models): each image's pixel coordinates mapped to [-1, 1] by its own width and height,
``x' = 2 x / W - 1``, ``y' = 2 y / H - 1``. :func:`normalize_points` / :func:`normalize_correspondences` implement both.

Model names accepted by :meth:`SampleFilter.load`
-------------------------------------------------
``load(name_or_path, problem=None)`` resolves, in this order:

1. a path: an ``os.PathLike``, or a string with a path separator or ending in ``.npz`` / ``.pt`` / ``.pth``
   (either format below, or an authors' TorchScript ``.pt`` from their ``pretrained_models/`` when PyTorch is
   installed: its state dict is read by the reference key names; a TorchScript file is a program, loading it
   runs its code: load only files you trust). Any other string is a name (2. or 3.), looked up inside the
   package, never in the current directory (:mod:`nefsac._files`);
2. a shipped model: ``python/nefsac/models/<name>.npz``. Our models are named ``<problem>_<domain>``:
   ``E_driving``, ``E_photo``, ``F_driving``, ``F_photo`` (driving = KITTI-like forward motion, photo = internet
   photo collections; widths 32/64/32), and ``E_driving_fast``, ``E_photo_fast``, ``F_driving_fast`` and
   ``F_photo_fast`` (32/16/16), each distilled from the model of its name
   (:mod:`nefsac.train.distill`: about the same share of all-inlier samples at the top of the ranking for 12x /
   13x fewer multiply-adds per sample; ``F_driving_fast`` point-symmetric, 24x, see below); the model cards
   (docs/models.md) give the commands that retrain the earlier students, which are not shipped.
   ``load("driving", problem="E")`` is shorthand for ``E_driving_fast``
   (``<problem>_<domain>`` where no ``_fast`` file is installed); the estimators'
   ``filter="driving"`` resolves the same way. :func:`available_models` lists what is installed;
3. the authors' pretrained models, ``reference_E_kitti``, ``reference_E_phototourism``, ``reference_F_kitti``,
   ``reference_F_phototourism``: read (never copied) from the directory in ``$NEFSAC_REFERENCE_DIR``, else the
   user cache directory ``$XDG_CACHE_HOME/nefsac/reference`` (``~/.cache/nefsac/reference``); their BSD-3 LICENSE text is attached as ``meta["license"]``.

Weight file format (ours, ``format_version`` 1)
-----------------------------------------------
A NumPy ``.npz`` (written by :func:`save_weights`, read with ``allow_pickle=False``) holding

* the 13 float32 arrays, keyed exactly as in the original PyTorch model (a Linear computes ``x @ W.T + b``):
  ``aggr_weights`` (3,), ``mlp1.layers.0.weight`` (width1, 4), ``mlp1.layers.0.bias`` (width1,),
  ``mlp1.layers.1.weight`` (width1, width1), ``mlp1.layers.1.bias`` (width1,),
  ``mlp2.layers.0.weight`` (width2, 2*width1), ``mlp2.layers.0.bias`` (width2,),
  ``mlp2.layers.1.weight`` (width2, width2), ``mlp2.layers.1.bias`` (width2,),
  ``mlp_fin.layers.0.weight`` (width_head, width2), ``mlp_fin.layers.0.bias`` (width_head,),
  ``mlp_fin.layers.1.weight`` (3, width_head), ``mlp_fin.layers.1.bias`` (3,);
* ``__meta__``: a 0-d unicode array holding one JSON object::

      {"format_version": 1,
       "problem": "E" | "F",
       "sample_size": 5 | 7,                        # must match the problem
       "input_normalization": "camera" | "image_unit",
       "widths": {"width1": 32, "width2": 64, "width_head": 32},   # must match the array shapes
       "point_symmetric": false,                    # optional (default false): the variant below
       "training": {...},                           # free-form summary: data, epochs, losses, metrics, date, commit
       "license": "..."}                            # optional; required in spirit for weights derived from BSD-3 ones

  Unknown extra keys are preserved. Readers reject a larger ``format_version``.

``point_symmetric: true`` (beyond the paper; ``F_driving_fast``) marks the
point-symmetric variant of the same arrays: each correspondence's mlp1 feature is summed over both image orders,
``f_i = mlp1(x1, y1, x2, y2) + mlp1(x2, y2, x1, y1)``, and one pass of the rest follows (pool, mlp2, max, head),
instead of two passes maxed at the end: image-swap invariant by construction, at half the per-sample arithmetic
(``nefsac.train.model.NeFSACNet(point_symmetric=True)``; cpp/include/nefsac/filter/network.hpp).

The authors' files (``nefsac_{E,F}_{kitti,phototourism}.npz``) have the same 13 arrays and no ``__meta__``; the
problem is taken from the file name (``nefsac_E_*`` / ``nefsac_F_*``) or the ``problem=`` argument (the arrays
alone cannot tell E from F: the first layer is 4 -> 32 for both).

Errors: files that cannot be read (missing: ``FileNotFoundError``; a directory, truncated or not an npz, missing
keys, wrong shapes, non-finite weights, bad ``__meta__``: ``ValueError``) fail at load time. Scoring raises
``ValueError`` on input of the wrong shape (e.g. a wrong sample size) or non-finite values.
Thread safety: a SampleFilter may be shared between threads; native calls release the GIL and are serialised
per SampleFilter (create one per thread for parallel scoring).
"""
from __future__ import annotations

import json
import os
import re
import zipfile
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Tuple, Union

import numpy as np

__all__ = [
    "SampleFilter",
    "save_weights",
    "load_weights",
    "normalize_points",
    "normalize_correspondences",
    "available_models",
    "ARRAY_KEYS",
    "FORMAT_VERSION",
    "REFERENCE_MODELS",
]

FORMAT_VERSION = 1
ARRAY_KEYS = (
    "aggr_weights",
    "mlp1.layers.0.weight", "mlp1.layers.0.bias", "mlp1.layers.1.weight", "mlp1.layers.1.bias",
    "mlp2.layers.0.weight", "mlp2.layers.0.bias", "mlp2.layers.1.weight", "mlp2.layers.1.bias",
    "mlp_fin.layers.0.weight", "mlp_fin.layers.0.bias", "mlp_fin.layers.1.weight", "mlp_fin.layers.1.bias",
)
SAMPLE_SIZE = {"E": 5, "F": 7}
DEFAULT_NORMALIZATION = {"E": "camera", "F": "image_unit"}
NORMALIZATIONS = ("camera", "image_unit")
MODELS_DIR = Path(__file__).resolve().parent / "models"
REFERENCE_MODELS = {
    "reference_E_kitti": "nefsac_E_kitti.npz",
    "reference_E_phototourism": "nefsac_E_phototourism.npz",
    "reference_F_kitti": "nefsac_F_kitti.npz",
    "reference_F_phototourism": "nefsac_F_phototourism.npz",
}
_REFERENCE_SOURCE = "github.com/cavalli1234/NeFSAC@f96595b3281e42fe41091e91719ac402e1cd5f1f pretrained_models/"
_REFERENCE_LICENSE_FALLBACK = "BSD 3-Clause License. Copyright (c) 2022, Luca Cavalli. All rights reserved."


def _reference_dirs():
    """Where the authors' reference models are looked up: ``$NEFSAC_REFERENCE_DIR``, else the user cache
    directory ``$XDG_CACHE_HOME/nefsac/reference`` (default ``~/.cache/nefsac/reference``)."""
    env = os.environ.get("NEFSAC_REFERENCE_DIR")
    if env:
        return [Path(env)]
    cache = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return [Path(cache) / "nefsac" / "reference"]


def available_models(problem: Optional[str] = None):
    """Names accepted by :meth:`SampleFilter.load`: shipped filters, then reference models whose file is present
    (the correspondence priors, ``prior_*``, are not filters: :class:`nefsac.CorrespondencePrior` loads them).
    With ``problem`` ("E"/"F"), only the filters of that problem, after the short names 'driving' and 'photo'."""
    names = sorted(p.stem for p in MODELS_DIR.glob("*.npz") if not p.stem.startswith("prior_")) \
        if MODELS_DIR.is_dir() else []
    for name, fname in REFERENCE_MODELS.items():
        if any((d / fname).is_file() for d in _reference_dirs()):
            names.append(name)
    if problem in SAMPLE_SIZE:
        own = [n for n in names if n.startswith(f"{problem}_") or n.startswith(f"reference_{problem}_")]
        short = [d for d in ("driving", "photo") if f"{problem}_{d}" in own or f"{problem}_{d}_fast" in own]
        return short + own
    return names


# ---------------------------------------------------------------------------------------------------------------
# Arrays and metadata
# ---------------------------------------------------------------------------------------------------------------
def _expected_shapes(w1: int, w2: int, wh: int) -> Dict[str, Tuple[int, ...]]:
    return {
        "aggr_weights": (3,),
        "mlp1.layers.0.weight": (w1, 4), "mlp1.layers.0.bias": (w1,),
        "mlp1.layers.1.weight": (w1, w1), "mlp1.layers.1.bias": (w1,),
        "mlp2.layers.0.weight": (w2, 2 * w1), "mlp2.layers.0.bias": (w2,),
        "mlp2.layers.1.weight": (w2, w2), "mlp2.layers.1.bias": (w2,),
        "mlp_fin.layers.0.weight": (wh, w2), "mlp_fin.layers.0.bias": (wh,),
        "mlp_fin.layers.1.weight": (3, wh), "mlp_fin.layers.1.bias": (3,),
    }


def _infer_widths(arrays: Mapping[str, np.ndarray], where: str) -> Dict[str, int]:
    try:
        w1 = int(np.shape(arrays["mlp1.layers.0.weight"])[0])
        w2 = int(np.shape(arrays["mlp2.layers.0.weight"])[0])
        wh = int(np.shape(arrays["mlp_fin.layers.0.weight"])[0])
    except (IndexError, TypeError) as e:
        raise ValueError(f"{where}: cannot infer the layer widths from the weight shapes ({e})") from None
    return {"width1": w1, "width2": w2, "width_head": wh}


def _check_arrays(arrays: Mapping[str, Any], where: str, widths: Optional[Mapping[str, int]] = None):
    """Validated float32 C-contiguous copies of the 13 arrays, and the widths."""
    missing = [k for k in ARRAY_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"{where}: missing weight arrays {missing}")
    inferred = _infer_widths(arrays, where)
    if widths is not None:
        if not isinstance(widths, Mapping):
            raise ValueError(f"{where}: __meta__ widths must be an object {{width1, width2, width_head}}, "
                             f"got {widths!r}")
        for k in ("width1", "width2", "width_head"):
            v = widths.get(k, -1)
            if isinstance(v, bool) or not isinstance(v, int) or v != inferred[k]:
                raise ValueError(f"{where}: __meta__ widths {dict(widths)} do not match the weight shapes {inferred}")
    shapes = _expected_shapes(inferred["width1"], inferred["width2"], inferred["width_head"])
    out = {}
    for k in ARRAY_KEYS:
        a = np.asarray(arrays[k])
        if a.dtype.kind not in "fiu":
            raise ValueError(f"{where}: weight array {k!r} has non-numeric dtype {a.dtype}")
        if a.shape != shapes[k]:
            raise ValueError(f"{where}: weight array {k!r} has shape {a.shape}, expected {shapes[k]}")
        a = np.ascontiguousarray(a, dtype=np.float32)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{where}: weight array {k!r} has non-finite values")
        out[k] = a
    return out, inferred


def _normalize_meta(meta: Mapping[str, Any], widths: Mapping[str, int], where: str) -> Dict[str, Any]:
    if not isinstance(meta, Mapping):
        raise ValueError(f"{where}: __meta__ must be a JSON object")
    meta = dict(meta)
    version = meta.setdefault("format_version", FORMAT_VERSION)
    if not isinstance(version, int) or version < 1 or version > FORMAT_VERSION:
        raise ValueError(f"{where}: unsupported format_version {version!r} (this reader knows <= {FORMAT_VERSION})")
    problem = meta.get("problem")
    if not isinstance(problem, str) or problem not in SAMPLE_SIZE:
        raise ValueError(f"{where}: __meta__ 'problem' must be 'E' or 'F', got {problem!r}")
    m = meta.setdefault("sample_size", SAMPLE_SIZE[problem])
    if m != SAMPLE_SIZE[problem]:
        raise ValueError(f"{where}: sample_size {m!r} does not match problem {problem!r} "
                         f"(expected {SAMPLE_SIZE[problem]})")
    norm = meta.setdefault("input_normalization", DEFAULT_NORMALIZATION[problem])
    if norm not in NORMALIZATIONS:
        raise ValueError(f"{where}: input_normalization must be one of {NORMALIZATIONS}, got {norm!r}")
    meta.setdefault("widths", dict(widths))
    if not isinstance(meta["widths"], Mapping) or any(
            isinstance(v, bool) or not isinstance(v, (int, np.integer)) for v in meta["widths"].values()):
        raise ValueError(f"{where}: __meta__ widths must map width1, width2, width_head to integers, "
                         f"got {meta['widths']!r}")
    meta["widths"] = {k: int(v) for k, v in dict(meta["widths"]).items()}
    if not isinstance(meta.setdefault("point_symmetric", False), bool):
        raise ValueError(f"{where}: __meta__ point_symmetric must be true or false, got {meta['point_symmetric']!r}")
    c = meta.get("cascade")  # optional: the recommended share of the estimators' prior cascade (filter_cascade)
    if c is not None and (isinstance(c, bool) or not isinstance(c, (int, float)) or not 0.0 < c <= 1.0):
        raise ValueError(f"{where}: __meta__ cascade must be a number in (0, 1], got {c!r}")
    meta.setdefault("training", {})
    return meta


def save_weights(path: Union[str, os.PathLike], arrays: Mapping[str, Any], meta: Mapping[str, Any]) -> Path:
    """Write a model in our format (see the module docstring). ``arrays``: the 13 arrays keyed as ARRAY_KEYS
    (numpy or anything ``np.asarray`` accepts, e.g. ``NeFSACNet.to_arrays()``); ``meta``: at least ``problem``;
    ``format_version``, ``sample_size``, ``input_normalization`` and ``widths`` are filled in when absent and
    checked when present. Returns the path written (``.npz`` appended by NumPy if missing)."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    checked, widths = _check_arrays(arrays, f"save_weights({path})")
    full_meta = _normalize_meta(meta, widths, f"save_weights({path})")
    _check_arrays(checked, f"save_weights({path})", full_meta["widths"])
    payload = dict(checked)
    payload["__meta__"] = np.array(json.dumps(full_meta, sort_keys=True))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **payload)
    os.replace(tmp, path)
    return path


def _is_torchscript(path: Path) -> bool:
    """A TorchScript archive: a zip holding ``<name>/data.pkl`` and ``<name>/code/`` (an .npz holds .npy files)."""
    try:
        if not zipfile.is_zipfile(path):
            return False
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
    except (OSError, zipfile.BadZipFile):
        return False
    return any(n.endswith("/data.pkl") for n in names) and any("/code/" in n for n in names)


def _torchscript_arrays(path: Path, where: str) -> Dict[str, np.ndarray]:
    """The 13 arrays of an authors' TorchScript model (their ``pretrained_models/*.pt``), by state-dict name."""
    try:
        import torch  # noqa: PLC0415
    except ImportError:
        raise ValueError(f"{where}: reading a TorchScript model needs PyTorch (pip install 'nefsac[train]'); "
                         "or convert it once to .npz") from None
    try:
        state = torch.jit.load(str(path), map_location="cpu").state_dict()
    except Exception as e:  # noqa: BLE001 - torch raises RuntimeError and others for damaged archives
        raise ValueError(f"{where}: cannot read the TorchScript model: {e}") from None
    raw = {}
    for key in ARRAY_KEYS:
        hits = [k for k in state if k == key or k.endswith("." + key)]
        if len(hits) != 1:
            raise ValueError(f"{where}: the TorchScript model has {'no' if not hits else 'several'} tensor(s) "
                             f"named {key!r} (has: {sorted(state)[:16]})")
        raw[key] = state[hits[0]].detach().to(torch.float32).cpu().numpy()
    return raw


_MAX_WIDTH = 4096  # a model file's layer widths (the shipped ones: 16-64); bounds what a header may ask for


def load_weights(path: Union[str, os.PathLike], problem: Optional[str] = None):
    """Read and validate a weight file (ours or the authors' .npz, or the authors' TorchScript ``.pt`` when torch
    is installed); returns ``(arrays, meta)``. An ``.npz`` is read with :class:`nefsac._files.NpzReader`: only
    ``__meta__`` and the 13 weight arrays, each checked from its header (dtype, and the shape that the widths
    imply) before its data is read. A TorchScript ``.pt`` is a program: loading one runs its code, so load only
    files you trust (the authors' release, or your own)."""
    from ._files import ModelNotFoundError, NpzReader, _exists  # noqa: PLC0415
    path = Path(path)
    where = str(path)
    if not _exists(path):
        raise ModelNotFoundError(f"no such model file: {where}")
    if path.is_dir():
        raise ValueError(f"{where} is a directory, expected a model .npz file")
    if problem is not None and problem not in SAMPLE_SIZE:
        raise ValueError(f"problem must be 'E' or 'F', got {problem!r}")
    if _is_torchscript(path):
        return _reference_meta(_torchscript_arrays(path, where), path, problem, where, "TorchScript")
    with NpzReader(path, where) as z:
        meta = None
        if "__meta__" in z:
            text = z.read_str("__meta__")
            try:
                meta = json.loads(text)
            except (json.JSONDecodeError, TypeError, ValueError) as e:
                raise ValueError(f"{where}: __meta__ is not valid JSON: {e}") from None
            if not isinstance(meta, dict):
                raise ValueError(f"{where}: __meta__ must be a JSON object")
            if problem is not None and meta.get("problem") != problem:
                raise ValueError(f"{where}: the file is a {meta.get('problem')!r} model, problem={problem!r} "
                                 f"requested")
        missing = [k for k in ARRAY_KEYS if k not in z]
        if missing:
            raise ValueError(f"{where}: missing weight arrays {missing}")
        headers = {k: z.header(k) for k in ARRAY_KEYS}
        widths = {}
        for name, key in (("width1", "mlp1.layers.0.weight"), ("width2", "mlp2.layers.0.weight"),
                          ("width_head", "mlp_fin.layers.0.weight")):
            shape = headers[key][0]
            if len(shape) < 1:
                raise ValueError(f"{where}: cannot infer the layer widths from the weight shapes ({key!r} has "
                                 f"shape {shape})")
            if not 1 <= shape[0] <= _MAX_WIDTH:
                raise ValueError(f"{where}: weight array {key!r} has shape {shape}: a width in [1, {_MAX_WIDTH}] "
                                 f"expected")
            widths[name] = shape[0]
        expected = _expected_shapes(widths["width1"], widths["width2"], widths["width_head"])
        raw = {}
        for k in ARRAY_KEYS:
            shape, dtype = headers[k]
            if dtype.kind not in "fiu":
                raise ValueError(f"{where}: weight array {k!r} has non-numeric dtype {dtype}")
            if shape != expected[k]:
                raise ValueError(f"{where}: weight array {k!r} has shape {shape}, expected {expected[k]}")
            raw[k] = z.read(k, shape=expected[k], kinds="fiu")
    if meta is None:
        return _reference_meta(raw, path, problem, where, "npz")
    arrays, widths = _check_arrays(raw, where, meta.get("widths"))
    return arrays, _normalize_meta(meta, widths, where)


def _reference_meta(raw, path: Path, problem: Optional[str], where: str, kind: str):
    """The authors' files carry no metadata: the problem comes from the name nefsac_E_* / nefsac_F_* or from the
    argument; the BSD-3 notice is attached."""
    name = path.name
    match = re.match(r"nefsac_([EF])_", name)
    from_name = match.group(1) if match else None
    if problem is None:
        problem = from_name
    elif from_name is not None and from_name != problem:
        raise ValueError(f"{where}: the file name says problem {from_name!r}, problem={problem!r} requested")
    if problem is None:
        raise ValueError(f"{where}: no __meta__ and the problem cannot be told from the file name "
                         f"(expected nefsac_E_* or nefsac_F_*): pass problem='E' or problem='F'")
    arrays, widths = _check_arrays(raw, where)
    meta = {"problem": problem, "source": f"reference model (Cavalli et al., ECCV 2022, {kind}): {name}"}
    lic = path.parent / "LICENSE"
    meta["license"] = lic.read_text() if lic.is_file() else _REFERENCE_LICENSE_FALLBACK
    return arrays, _normalize_meta(meta, widths, where)


def _resolve(name_or_path: Union[str, os.PathLike], problem: Optional[str]) -> Path:
    """The file of a model argument (:func:`nefsac._files.resolve_model`): a path as given, else a shipped or a
    reference model name, looked up inside the package (or the reference folder), never in the current
    directory."""
    from ._files import ModelNotFoundError, is_path, resolve_model  # noqa: PLC0415
    if isinstance(name_or_path, bool) or not isinstance(name_or_path, (str, os.PathLike)):
        raise ValueError(f"filter must be a model name, a path or a nefsac.SampleFilter, got "
                         f"{type(name_or_path).__name__}")
    if is_path(name_or_path):
        return resolve_model(name_or_path, (), "model")
    name = str(name_or_path)
    if problem in SAMPLE_SIZE and name in ("driving", "photo"):
        # the short names take the distilled 32-wide model where it is installed (same ranking, ~2x cheaper)
        fast = MODELS_DIR / f"{problem}_{name}_fast.npz"
        name = f"{problem}_{name}_fast" if fast.is_file() else f"{problem}_{name}"
    if name in REFERENCE_MODELS:
        dirs = _reference_dirs()
        for d in dirs:
            if (d / REFERENCE_MODELS[name]).is_file():
                return d / REFERENCE_MODELS[name]
        raise ModelNotFoundError(f"reference model {name!r}: {REFERENCE_MODELS[name]} not found in "
                                 f"{[str(d) for d in dirs]} (set NEFSAC_REFERENCE_DIR)")
    return resolve_model(name, [MODELS_DIR / f"{name}.npz"], "model",
                         hint=f" in {MODELS_DIR} (a file is read when given as a path: it contains a "
                              f"'/' or ends with .npz); available{' for ' + problem if problem in SAMPLE_SIZE else ''}: "
                              f"{', '.join(available_models(problem))}")


_LOADED: Dict[Tuple[str, Optional[str]], Tuple[str, int, int, "SampleFilter"]] = {}


def load_cached(name_or_path: Union[str, os.PathLike], problem: Optional[str] = None) -> "SampleFilter":
    """:meth:`SampleFilter.load` behind a cache keyed by the name or path as given and the problem, checked
    against the file's modification time and size (one ``stat`` per call; a shipped model, a file of the package,
    is not re-checked: 5-40 us a call on an easy pair's 1.5 ms): the estimators use it for ``filter="driving"``
    and the like, so that a call does not re-read and re-check the model (~1.5 ms, as much as a whole easy
    estimate). The estimators only read the cached model's weights."""
    if isinstance(name_or_path, bool) or not isinstance(name_or_path, (str, os.PathLike)):
        raise ValueError(f"filter must be None, a model name, a path or a nefsac.SampleFilter, got "
                         f"{type(name_or_path).__name__}")
    key = (os.fspath(name_or_path), problem, isinstance(name_or_path, os.PathLike))  # Path("x") is a path, "x" a name
    hit = _LOADED.get(key)
    if hit is not None:
        path, mtime, size, flt = hit
        if mtime is None:  # shipped
            return flt
        try:
            st = os.stat(path)
            if st.st_mtime_ns == mtime and st.st_size == size:
                return flt
        except OSError:
            pass
    path = _resolve(name_or_path, problem)
    st = os.stat(path)
    flt = SampleFilter.load(path, problem=problem)
    if len(_LOADED) >= 32:
        _LOADED.clear()
    shipped = Path(path).resolve().parent == MODELS_DIR.resolve()
    _LOADED[key] = (str(path), None if shipped else st.st_mtime_ns, st.st_size, flt)
    return flt


# ---------------------------------------------------------------------------------------------------------------
# SampleFilter
# ---------------------------------------------------------------------------------------------------------------
class SampleFilter:
    """A NeFSAC scoring network with native float32 inference.

    Build with :meth:`load`, or directly from validated ``arrays`` (the 13 arrays) and ``meta`` (at least
    ``problem``). Attributes: ``problem`` ("E"/"F"), ``sample_size`` (5/7), ``input_normalization``, ``meta``
    (a copy of the metadata), ``widths``, ``path`` (the file it came from, or None).
    """

    def __init__(self, arrays: Mapping[str, Any], meta: Mapping[str, Any], path: Optional[Path] = None,
                 precision: str = "fp32"):
        checked, widths = _check_arrays(arrays, "SampleFilter")
        self._meta = _normalize_meta(meta, widths, "SampleFilter")
        checked, _ = _check_arrays(checked, "SampleFilter", self._meta["widths"])
        self._arrays = checked
        self.path = path
        from nefsac import _core  # the native extension; imported lazily so that the docs import without it

        if precision not in ("fp32", "bf16", "auto"):
            raise ValueError(f"precision must be 'fp32', 'bf16' or 'auto', got {precision!r}")
        if precision == "bf16" and not _core.bfloat16_supported():
            raise ValueError("precision='bf16' needs AMX-BF16 or AVX512-BF16, which this build or machine lacks; "
                             "use 'auto' or 'fp32'")
        self._native = _core._NetworkScorer(
            *(checked[k] for k in ARRAY_KEYS),
            width1=widths["width1"], width2=widths["width2"], width_head=widths["width_head"],
            sample_size=self.sample_size, precision="fp32" if precision == "fp32" else "bf16",
            point_symmetric=self.point_symmetric,
        )
        if self.cascade is not None:
            self._native.cascade = self.cascade
        self._native.input_normalization = self.input_normalization  # the convention the estimators feed it

    @classmethod
    def load(cls, name_or_path: Union[str, os.PathLike], problem: Optional[str] = None,
             precision: str = "fp32") -> "SampleFilter":
        """Load a shipped model by name, a file of ours, or an authors' ``nefsac_{E,F}_*.npz`` (see the module
        docstring). ``problem`` ("E"/"F") is required only for authors' files whose name does not tell it, and is
        checked against the file otherwise. ``precision`` of :meth:`score` / :meth:`branches`: 'fp32' (default;
        parity with PyTorch to 1e-5), 'bf16' (the per-sample matrix products in bfloat16 on the AMX tile unit or
        with AVX512-BF16, 1.3-2x faster, log-scores within ~1e-3 relative; ValueError where unsupported) or 'auto'
        (bf16 where supported). The estimator's own scorers follow its ``filter_precision`` option instead."""
        path = _resolve(name_or_path, problem)
        arrays, meta = load_weights(path, problem)
        return cls(arrays, meta, path, precision=precision)

    # --- properties -------------------------------------------------------------------------------------------
    @property
    def problem(self) -> str:
        return self._meta["problem"]

    @property
    def sample_size(self) -> int:
        return int(self._meta["sample_size"])

    @property
    def precision(self) -> str:
        """The arithmetic :meth:`score` runs in: 'fp32' or 'bf16'."""
        return self._native.precision

    @property
    def point_symmetric(self) -> bool:
        """True for the point-symmetric variant (mlp1 features summed over both image orders, one pass)."""
        return bool(self._meta.get("point_symmetric", False))

    @property
    def cascade(self) -> Optional[float]:
        """The share of the estimators' prior cascade this model recommends (its metadata; the estimators use it
        where ``filter_cascade`` is None), or None."""
        c = self._meta.get("cascade")
        return None if c is None else float(c)

    @property
    def input_normalization(self) -> str:
        return self._meta["input_normalization"]

    @property
    def widths(self) -> Dict[str, int]:
        return dict(self._meta["widths"])

    @property
    def meta(self) -> Dict[str, Any]:
        return json.loads(json.dumps(self._meta))

    @property
    def arrays(self) -> Dict[str, np.ndarray]:
        """Copies of the 13 float32 weight arrays (reference key names)."""
        return {k: v.copy() for k, v in self._arrays.items()}

    @property
    def aggr_weights(self) -> np.ndarray:
        return self._arrays["aggr_weights"].copy()

    def native_args(self):
        """``(arrays_tuple, kwargs)`` to construct ``nefsac._core._NetworkScorer(*arrays_tuple, **kwargs)``:
        the same argument order other native bindings can accept to build per-thread scorers."""
        w = self._meta["widths"]
        return tuple(self._arrays[k] for k in ARRAY_KEYS), dict(
            width1=w["width1"], width2=w["width2"], width_head=w["width_head"], sample_size=self.sample_size,
            point_symmetric=self.point_symmetric)

    def __repr__(self) -> str:
        src = f", path={str(self.path)!r}" if self.path else ""
        sym = ", point_symmetric=True" if self.point_symmetric else ""
        return f"SampleFilter(problem={self.problem!r}, sample_size={self.sample_size}{sym}{src})"

    # --- scoring ----------------------------------------------------------------------------------------------
    def _samples(self, samples) -> np.ndarray:
        x = np.asarray(samples)
        if x.dtype.kind not in "fiu":
            raise ValueError(f"samples: expected a numeric array, got dtype {x.dtype}")
        m = self.sample_size
        if x.ndim != 3 or x.shape[1:] != (m, 4):
            raise ValueError(f"samples: expected shape (B, {m}, 4) for a {self.problem} model "
                             f"(sample size {m}), got {x.shape}")
        x = np.ascontiguousarray(x, dtype=np.float32)
        if not np.all(np.isfinite(x)):
            raise ValueError("samples: non-finite coordinates")
        return x

    def score_and_branches(self, samples, threads: int = 1) -> Tuple[np.ndarray, np.ndarray]:
        """samples (B, m, 4) in the input convention -> (log_score (B,) float32, branches (B, 3) float32).

        ``threads``: native threads that share the batch (0: all cores; a thread takes at least 256 samples), with
        the same results as one thread.
        """
        return self._native.score_samples(self._samples(samples), _score_threads(threads))

    def score(self, samples, threads: int = 1) -> np.ndarray:
        """samples (B, m, 4) -> log-score (B,) float32: ``sum_i w_i log_sigmoid(z_i)`` (higher = better)."""
        return self.score_and_branches(samples, threads)[0]

    def branches(self, samples, threads: int = 1) -> np.ndarray:
        """samples (B, m, 4) -> branch probabilities (B, 3) float32: no outliers / accurate pose / motion prior."""
        return self.score_and_branches(samples, threads)[1]

    def set_points(self, points) -> None:
        """Cache n correspondences (n, 4) in the input convention for :meth:`score_indices`."""
        x = np.asarray(points)
        if x.dtype.kind not in "fiu" or x.ndim != 2 or x.shape[1] != 4:
            raise ValueError(f"points: expected a numeric (n, 4) array, got shape {x.shape} dtype {x.dtype}")
        x = np.ascontiguousarray(x, dtype=np.float32)
        if not np.all(np.isfinite(x)):
            raise ValueError("points: non-finite coordinates")
        self._native.set_points(x)

    def score_indices(self, indices, return_branches: bool = False, threads: int = 1):
        """indices (B, m) into the points of :meth:`set_points` -> log-score (B,) (and branches (B, 3));
        ``threads`` as in :meth:`score_and_branches`."""
        ix = np.asarray(indices)
        m = self.sample_size
        if ix.dtype.kind not in "iu" or ix.ndim != 2 or ix.shape[1] != m:
            raise ValueError(f"indices: expected an integer (B, {m}) array, got shape {ix.shape} dtype {ix.dtype}")
        n = self._native.num_points
        if ix.size and (ix.min() < 0 or ix.max() >= n):
            raise ValueError(f"indices: values must lie in [0, {n}) (the points given to set_points)")
        ls, br = self._native.score_indices(np.ascontiguousarray(ix, dtype=np.int32), _score_threads(threads))
        return (ls, br) if return_branches else ls


def _score_threads(threads) -> int:
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 0:
        raise ValueError(f"threads must be a non-negative integer (0: all cores), got {threads!r}")
    return int(min(threads, 256)) if threads > 0 else max(1, os.cpu_count() or 1)


# ---------------------------------------------------------------------------------------------------------------
# Input conventions
# ---------------------------------------------------------------------------------------------------------------
def normalize_points(x, K=None, image_size=None) -> np.ndarray:
    """Pixel coordinates (n, 2) of one image -> the network's input convention, float64 (n, 2), by the same
    native function the estimators feed their filter with (``nefsac::normalize_image_points``).

    ``K`` (3, 3): camera coordinates ``K^-1 [x, y, 1]^T`` dehomogenised (E models, "camera").
    ``image_size`` (W, H): ``x' = 2 x / W - 1``, ``y' = 2 y / H - 1`` (F models, "image_unit").
    Exactly one of the two must be given.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 2:
        raise ValueError(f"x: expected shape (n, 2), got {x.shape}")
    if (K is None) == (image_size is None):
        raise ValueError("give exactly one of K (camera coordinates, E) and image_size=(W, H) (F)")
    if K is not None:
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise ValueError(f"K: expected a finite (3, 3) matrix, got shape {K.shape}")
        try:
            Kinv = np.linalg.inv(K)
        except np.linalg.LinAlgError:
            raise ValueError("K is singular") from None
        if not np.all(np.isfinite(Kinv)):
            raise ValueError("K is singular")
        from nefsac import _core  # noqa: PLC0415 (lazily, as SampleFilter)
        return _core._normalize_points(np.ascontiguousarray(x), "camera", np.ascontiguousarray(K), 0, 0)
    size = np.asarray(image_size, dtype=np.float64).reshape(-1)
    if size.shape != (2,) or not np.all(size > 0):
        raise ValueError(f"image_size: expected (W, H) > 0, got {image_size!r}")
    w, h = float(size[0]), float(size[1])
    if w != int(w) or h != int(h) or w > 2**31 - 1 or h > 2**31 - 1:
        return 2.0 * x / size - 1.0  # a non-integer size: not an image's (the native convention takes pixels)
    from nefsac import _core  # noqa: PLC0415
    return _core._normalize_points(np.ascontiguousarray(x), "image_unit", np.eye(3), int(w), int(h))


def normalize_correspondences(x1, x2, K1=None, K2=None, image_size1=None, image_size2=None) -> np.ndarray:
    """Pixel correspondences x1, x2 (n, 2) -> (n, 4) float32 ``(x1', y1', x2', y2')`` in the input convention:
    give ``K1`` and ``K2`` (E) or ``image_size1`` and ``image_size2`` as (W, H) (F)."""
    a = normalize_points(x1, K=K1, image_size=image_size1)
    b = normalize_points(x2, K=K2, image_size=image_size2)
    if a.shape != b.shape:
        raise ValueError(f"x1 and x2 must have the same shape, got {a.shape} and {b.shape}")
    return np.ascontiguousarray(np.concatenate([a, b], axis=1), dtype=np.float32)
