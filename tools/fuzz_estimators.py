#!/usr/bin/env python3
"""Structured fuzzing of nefsac's Python entry points with atheris (libFuzzer for Python).

Targets (chosen by the first bytes of each input):
  0 estimate_essential       1 estimate_fundamental
  2 estimate_essential_batch 3 estimate_fundamental_batch
  4 SampleFilter.load (weight files: valid, truncated, flipped bytes, wrong version / shapes / keys, NaN
    weights, bad __meta__, a directory, a missing path, a bare .npy) and SampleFilter(arrays, meta)
  5 SampleFilter.score (shapes, dtypes, NaN / inf / huge values, views)
  6 estimate_* with a SampleFilter in the options (the native ranked sampler: fixed mode, small N and k)
  7 estimate_*_batch on many threads (2-256, more than the pairs too), with or without a filter, under the
    process's address-space limit (--as-limit-mb, default 768 MB above the set-up): 256 threads' stacks do
    not fit, so thread creation fails and the pool goes on with fewer; a MemoryError is an accepted outcome
    of this target only (never an abort); a quarter of the runs compare the results with threads=1
    (bit-identical)

Input layout: the first HEADER bytes drive a FuzzedDataProvider (what to call, n, dtype, memory layout, shape
mutations, NaN / inf injection, K and quality mutations, option values); the rest is a payload of raw
float64 values used as correspondences (x1, x2, quality, K1, K2) when the header asks for it, otherwise the
input is taken from a pool of synthetic scenes made at start-up by nefsac.synthetic (generic / driving /
photo, planar, no motion, collinear, coincident). ``--make-corpus DIR`` writes seed inputs whose payloads are
synthetic correspondences (so the fuzzer mutates real geometry).

Contract checked on every execution: the call returns or raises ValueError (load: also FileNotFoundError;
target 7: also MemoryError);
any other exception is a crash. A result must be well formed (mask of length n, num_inliers = mask.sum(),
finite model when success). An execution using more than --max-cpu seconds of CPU time (default 1) is a
hang (CPU time, not wall time, so that a loaded machine does not fake hangs; libFuzzer's -timeout guards
wall time).

Usage (one core, e.g.):
  PYTHONPATH=python taskset -c 1 .venv/bin/python tools/fuzz_estimators.py --make-corpus build/fuzz/corpus
  PYTHONPATH=python taskset -c 1 .venv/bin/python tools/fuzz_estimators.py build/fuzz/corpus \\
      -runs=1000000 -timeout=10 -max_len=4096 -print_final_stats=1 [--as-limit-mb 768] [--max-cpu 1]
Any libFuzzer flag is passed through. At exit the harness prints executions, the slowest execution (CPU and
wall seconds) and the count of each outcome.
"""
from __future__ import annotations

import atexit
import io
import os
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import atheris

with atheris.instrument_imports(include=["nefsac"]):
    import nefsac
    from nefsac import synthetic
    from nefsac.filter import ARRAY_KEYS, SampleFilter

warnings.simplefilter("ignore")  # overflow in casts of hostile values is expected
np.seterr(all="ignore")

HEADER = 64
MAX_N = 96
REASONS = {"converged", "max_iterations", "too_few_points", "degenerate_input", "no_model", "no_motion"}

# ------------------------------------------------------------------------------------------------ fixtures
_POOL = []
_FILTERS = {}
_WEIGHT_BYTES = {}
_TMP = Path(tempfile.mkdtemp(prefix="nefsac_fuzz_", dir="/dev/shm" if os.path.isdir("/dev/shm") else None))
atexit.register(shutil.rmtree, _TMP, True)


def _small_arrays(seed: int, w1=4, w2=8, wh=4):
    rng = np.random.default_rng(seed)
    shapes = {
        "aggr_weights": (3,),
        "mlp1.layers.0.weight": (w1, 4), "mlp1.layers.0.bias": (w1,),
        "mlp1.layers.1.weight": (w1, w1), "mlp1.layers.1.bias": (w1,),
        "mlp2.layers.0.weight": (w2, 2 * w1), "mlp2.layers.0.bias": (w2,),
        "mlp2.layers.1.weight": (w2, w2), "mlp2.layers.1.bias": (w2,),
        "mlp_fin.layers.0.weight": (wh, w2), "mlp_fin.layers.0.bias": (wh,),
        "mlp_fin.layers.1.weight": (3, wh), "mlp_fin.layers.1.bias": (3,),
    }
    return {k: (rng.standard_normal(s) * 0.5).astype(np.float32) for k, s in shapes.items()}


def _setup():
    specs = [("generic", None, 0.6), ("driving", None, 0.5), ("photo", None, 0.7), ("generic", "planar", 0.8),
             ("generic", "no_motion", 0.8), ("generic", "collinear", 0.9), ("generic", "coincident", 0.9),
             ("driving", None, 0.2), ("generic", None, 1.0), ("photo", None, 0.3)]
    for i, (kind, deg, ratio) in enumerate(specs):
        _POOL.append(synthetic.make_pair(kind=kind, n=MAX_N, inlier_ratio=ratio, noise_px=0.5, seed=i, degenerate=deg))
    for problem in ("E", "F"):
        arrays = _small_arrays(1 if problem == "E" else 2)
        _FILTERS[problem] = SampleFilter(arrays, {"problem": problem})
        buf = io.BytesIO()
        payload = dict(arrays)
        payload["__meta__"] = np.array('{"format_version": 1, "problem": "%s"}' % problem)
        np.savez(buf, **payload)
        _WEIGHT_BYTES[problem] = buf.getvalue()


# ------------------------------------------------------------------------------------------------ mutations
HOSTILE_FLOATS = [float("nan"), float("inf"), -float("inf"), 1e308, -1e308, 0.0, 1e-310, 1e12, -7.0, 3e38]
DTYPES = [np.float64, np.float32, ">f8", np.float16, np.int32, np.int64, np.complex128, object, bool, np.uint8]

FLOAT_VALUES = [-1.0, 0.0, 1e-300, 1e-3, 0.5, 1.0, 3.0, 1e6, 1e299, 1e300, float("inf"), float("nan"), "1", None,
                True, np.float32(2.0), np.float64(0.9), [1.0]]
INT_VALUES = [-1, 0, 1, 2, 3, 7, 17, 2**31, 2**63, 2**64, 1.5, float("nan"), "3", None, True, np.int64(2),
              np.uint8(5)]
# Work-sized options only get small or invalid values (a valid 2**31 would be a legitimate long run).
WORK_INT_VALUES = [-1, 0, 1, 2, 5, 30, 2**63, 2**64, 1.5, float("nan"), "3", None, True, np.int64(20)]
OPTIONS = {
    "threshold": FLOAT_VALUES, "confidence": [0.0, 1.0, 0.5, 0.999, 1 - 1e-16, -0.1, 1.1, float("nan"), "x", None],
    "min_iterations": WORK_INT_VALUES, "max_iterations": WORK_INT_VALUES, "seed": INT_VALUES + [2**64 - 1, -2**63],
    "sampler": ["uniform", "prosac", "PROSAC", "", None, 3, ["uniform"]],
    "score": ["msac", "magsac++", "ransac", None, 1.0],
    "sprt": [True, False, 0, 1, "yes", None, np.bool_(True)],
    "local_optimization": ["none", "lo", "lo+refine", "gc", None],
    "lo_iterations": WORK_INT_VALUES, "lo_sample_size": INT_VALUES, "lo_irls_iterations": WORK_INT_VALUES, "lo_rounds": WORK_INT_VALUES,
    "final_lo_rounds": WORK_INT_VALUES, "final_lo_iterations": WORK_INT_VALUES,
    "lo_threshold_multiplier": FLOAT_VALUES, "final_refinement": [True, False, None, "no"],
    "refine_iterations": WORK_INT_VALUES, "degensac": [True, False, 1, None],
    "prosac_growth_max_samples": INT_VALUES, "sprt_delta": FLOAT_VALUES, "sprt_epsilon": FLOAT_VALUES,
    "sprt_time_model": FLOAT_VALUES, "filter_batch": WORK_INT_VALUES + [64, 200], "filter_keep": WORK_INT_VALUES,
    "filter_mode": ["fixed", "adaptive", "off", None], "filter": [None, 3, "no_such_model", "/nonexistent/x.npz"],
    "bogus_option": [1], "thresh": [1.0],
}
OPTION_NAMES = sorted(OPTIONS)


def _pick(fdp, seq):
    return seq[fdp.ConsumeIntInRange(0, len(seq) - 1)]


def _as_dtype(a: np.ndarray, dt):
    if dt is object:
        return a.astype(object)
    return a.astype(dt)


def _layout(a: np.ndarray, mode: int):
    """Same values, another memory layout: 0 contiguous, 1 Fortran, 2 column-strided view, 3 reversed rows
    (negative stride, reversed back so the values are unchanged: a view over a reversed copy)."""
    if a.ndim != 2 or mode == 0:
        return a
    if mode == 1:
        return np.asfortranarray(a)
    if mode == 2:
        w = np.zeros((a.shape[0], 2 * a.shape[1]), dtype=a.dtype)
        w[:, ::2] = a
        return w[:, ::2]
    r = a[::-1].copy()
    return r[::-1]


def _reshape(a: np.ndarray, mode: int):
    if mode == 0:
        return a
    if mode == 1:
        return a.reshape(-1)
    if mode == 2:
        return a[None]
    if mode == 3:
        return a.T
    if mode == 4:
        return np.concatenate([a, a[:, :1]], axis=1)
    return a[:, :1]


def _inject(fdp, a: np.ndarray):
    k = fdp.ConsumeIntInRange(0, 3)
    if a.size == 0 or a.dtype.kind not in "fc":
        return a
    a = a.copy()
    flat = a.reshape(-1)
    for _ in range(k):
        flat[fdp.ConsumeIntInRange(0, flat.size - 1)] = _pick(fdp, HOSTILE_FLOATS)
    return a


def _scene(fdp, payload: bytes):
    """(x1, x2, K1, K2, quality, image_size1, image_size2) from the payload or the synthetic pool."""
    P = np.frombuffer(payload[: len(payload) // 8 * 8], dtype="<f8")
    if fdp.ConsumeBool() or P.size < 5 * 5:
        p = _POOL[fdp.ConsumeIntInRange(0, len(_POOL) - 1)]
        n = fdp.ConsumeIntInRange(0, MAX_N)
        return (p.x1[:n].copy(), p.x2[:n].copy(), p.K1.copy(), p.K2.copy(), p.quality[:n].copy(), p.image_size1,
                p.image_size2)
    n = min(MAX_N, max(0, (P.size - 18) // 5)) if P.size >= 18 + 25 else P.size // 5
    x1 = P[: 2 * n].reshape(n, 2).copy()
    x2 = P[2 * n: 4 * n].reshape(n, 2).copy()
    q = P[4 * n: 5 * n].copy()
    rest = P[5 * n:]
    K1 = rest[:9].reshape(3, 3).copy() if rest.size >= 9 else synthetic.KITTI_K.copy()
    K2 = rest[9:18].reshape(3, 3).copy() if rest.size >= 18 else K1.copy()
    return x1, x2, K1, K2, q, synthetic.KITTI_IMAGE_SIZE, synthetic.KITTI_IMAGE_SIZE


def _mutate_points(fdp, a):
    if fdp.ConsumeIntInRange(0, 7) == 0:
        a = _as_dtype(a, _pick(fdp, DTYPES))
    if fdp.ConsumeIntInRange(0, 7) == 0:
        a = _inject(fdp, a)
    if fdp.ConsumeIntInRange(0, 7) == 0:
        a = _reshape(a, fdp.ConsumeIntInRange(1, 5))
    if fdp.ConsumeIntInRange(0, 7) == 0 and a.ndim == 2 and a.shape[0] > 1:  # duplicates / coincident points
        i = fdp.ConsumeIntInRange(0, a.shape[0] - 1)
        a = a.copy()
        a[: fdp.ConsumeIntInRange(1, a.shape[0])] = a[i]
    if fdp.ConsumeIntInRange(0, 7) == 0 and a.dtype.kind == "f":  # extreme scales
        a = a * _pick(fdp, [1e-300, 1e-12, 1e6, 1e150, 1e300, -1.0, 0.0])
    return _layout(a, fdp.ConsumeIntInRange(0, 3))


def _mutate_K(fdp, K):
    m = fdp.ConsumeIntInRange(0, 31)
    if m == 1:
        return np.zeros((3, 3))
    if m == 2:
        K = K.copy(); K[2, 2] = 0.0; return K
    if m == 3:
        return _inject(fdp, K.astype(np.float64))
    if m == 4:
        return K[:2, :2]
    if m == 5:
        return K.astype(_pick(fdp, DTYPES))
    if m == 6:
        return np.ones((3, 3))
    if m == 7:
        return K * _pick(fdp, [1e-300, 1e300, -1.0, 1e-9])
    if m == 8:
        return None
    if m == 9:
        return np.asfortranarray(K)
    return K


def _mutate_quality(fdp, q, n):
    m = fdp.ConsumeIntInRange(0, 11)
    if m == 1:
        return None
    if m == 2:
        return q[: max(0, n - 1)]
    if m == 3:
        return _inject(fdp, q.astype(np.float64))
    if m == 4:
        return q.reshape(-1, 1)
    if m == 5:
        return q.astype(_pick(fdp, DTYPES))
    if m == 6:
        return np.zeros(n)  # all ties
    if m == 7:
        return np.repeat(q, 2)[::2]  # strided view
    return q


def _options(fdp):
    out = {"max_iterations": fdp.ConsumeIntInRange(1, 40), "min_iterations": 0, "filter_batch": 64,
           "filter_keep": 8}
    for _ in range(max(0, fdp.ConsumeIntInRange(-3, 3))):  # half the runs keep valid options
        name = _pick(fdp, OPTION_NAMES)
        out[name] = _pick(fdp, OPTIONS[name])
    return out


def _check_result(r, n):
    assert isinstance(r.success, bool), r
    assert r.reason in REASONS, r.reason
    assert r.inliers.shape == (n,) and r.inliers.dtype == bool, (r.inliers.shape, n)
    assert r.num_inliers == int(r.inliers.sum()), r
    if not r.success:  # a failed result reports no inliers
        assert r.num_inliers == 0 and not r.inliers.any(), r
    if r.success:
        assert np.all(np.isfinite(r.F)), r.F
        assert np.isfinite(r.cost), r.cost


def _n_of(x):
    return int(np.asarray(x).shape[0])


# ------------------------------------------------------------------------------------------------ targets
def _estimate(fdp, payload, target, with_filter=False):
    x1, x2, K1, K2, q, s1, s2 = _scene(fdp, payload)
    n = x1.shape[0]
    x1 = _mutate_points(fdp, x1)
    x2 = _mutate_points(fdp, x2)
    if fdp.ConsumeIntInRange(0, 11) == 0:
        x2 = x2[: max(0, len(x2) - fdp.ConsumeIntInRange(1, 3))]  # mismatched lengths
    q = _mutate_quality(fdp, q, n) if fdp.ConsumeBool() else None
    opts = _options(fdp)
    _LAST_FILTER_IS_NAME[0] = isinstance(opts.get("filter"), str)
    if with_filter:
        problem = "E" if target in (0, 2) else "F"
        opts["filter"] = _FILTERS[problem if fdp.ConsumeIntInRange(0, 7) else ("F" if problem == "E" else "E")]
        opts["filter_mode"] = _pick(fdp, ["fixed", "fixed", "adaptive"])
        opts["filter_batch"] = fdp.ConsumeIntInRange(1, 64)
        opts["filter_keep"] = fdp.ConsumeIntInRange(1, opts["filter_batch"])
    as_object = fdp.ConsumeIntInRange(0, 3) == 0
    if as_object:
        try:
            options = nefsac.RansacOptions(**opts)
        except ValueError:
            return "ValueError"
        over = {}
    else:
        options, over = None, opts
    if target in (0, 1):
        if target == 0:
            K1 = _mutate_K(fdp, K1)
            K2 = _mutate_K(fdp, K2)
            r = nefsac.estimate_essential(x1, x2, K1, K2, options=options, quality=q, **over)
        else:
            sizes = [s1, None, (0, 10), (2**40, 5), (float("nan"), 3), "big", (640.5, 480), (1, 2, 3)]
            r = nefsac.estimate_fundamental(x1, x2, options=options, quality=q,
                                            image_size1=s1 if fdp.ConsumeIntInRange(0, 3) else _pick(fdp, sizes),
                                            image_size2=s2, **over)
        _check_result(r, _n_of(x1))
        return "ok"
    # batches: 1-4 pairs, some of them bad, 1-3 threads
    count = fdp.ConsumeIntInRange(0, 4)
    pairs = []
    for j in range(count):
        if target == 2:
            pairs.append((x1, x2, _mutate_K(fdp, K1), K2) + ((q,) if q is not None else ()))
        else:
            shape = fdp.ConsumeIntInRange(0, 3)
            pairs.append((x1, x2) if shape == 0 else (x1, x2, q) if shape == 1 else
                         (x1, x2, q, s1, s2) if shape == 2 else (x1,))
    if fdp.ConsumeIntInRange(0, 15) == 0:
        pairs = _pick(fdp, [None, 3, "pairs", [3], [None], [np.zeros(3)]])
    threads = _pick(fdp, [1, 2, 3, 0, -1, 1.5, True, None, 2**40])
    fn = nefsac.estimate_essential_batch if target == 2 else nefsac.estimate_fundamental_batch
    rs = fn(pairs, options=options, threads=threads, **over)
    assert len(rs) == count
    for r in rs:
        _check_result(r, _n_of(x1))
    return "ok"


def _threaded_batch(fdp):
    """Target 7: a batch of pool pairs on many threads (see the module docstring)."""
    problem = _pick(fdp, ["E", "F"])
    count = fdp.ConsumeIntInRange(1, 24)
    threads = _pick(fdp, [2, 3, 8, 64, 256, 0])
    pairs = []
    for _ in range(count):
        p = _POOL[fdp.ConsumeIntInRange(0, len(_POOL) - 1)]
        n = fdp.ConsumeIntInRange(8, MAX_N)
        pairs.append((p.x1[:n], p.x2[:n], p.K1, p.K2) if problem == "E" else (p.x1[:n], p.x2[:n]))
    opts = {"max_iterations": fdp.ConsumeIntInRange(1, 40), "min_iterations": 0, "seed": fdp.ConsumeIntInRange(0, 9)}
    if fdp.ConsumeBool():
        opts.update(filter=_FILTERS[problem], filter_mode=_pick(fdp, ["fixed", "adaptive"]), sampler="uniform",
                    filter_batch=fdp.ConsumeIntInRange(8, 256), filter_keep=8, filter_prior=False)
    fn = nefsac.estimate_essential_batch if problem == "E" else nefsac.estimate_fundamental_batch
    try:
        rs = fn(pairs, threads=threads, **opts)
    except MemoryError:
        return "MemoryError"
    assert len(rs) == count
    for r, p in zip(rs, pairs):
        _check_result(r, len(p[0]))
    if fdp.ConsumeIntInRange(0, 3) == 0:
        try:
            ref = fn(pairs, threads=1, **opts)
        except MemoryError:
            return "MemoryError"
        for a, b in zip(rs, ref):
            assert a.success == b.success and a.reason == b.reason and np.array_equal(a.F, b.F) \
                and np.array_equal(a.inliers, b.inliers), "results depend on the thread count"
    return "ok"


def _load(fdp, payload):
    problem = _pick(fdp, ["E", "F"])
    data = _WEIGHT_BYTES[problem]
    path = _TMP / f"w{fdp.ConsumeIntInRange(0, 3)}.npz"
    mode = fdp.ConsumeIntInRange(0, 12)
    want = _pick(fdp, [None, None, "E", "F", "X"])
    if mode == 0:  # valid
        path.write_bytes(data)
    elif mode == 1:  # truncated
        path.write_bytes(data[: fdp.ConsumeIntInRange(0, len(data))])
    elif mode == 2:  # flipped bytes
        b = bytearray(data)
        for _ in range(fdp.ConsumeIntInRange(1, 8)):
            b[fdp.ConsumeIntInRange(0, len(b) - 1)] ^= fdp.ConsumeIntInRange(1, 255)
        path.write_bytes(bytes(b))
    elif mode == 3:  # the payload as the file
        path.write_bytes(payload)
    elif mode == 4:
        return _expect_load(lambda: SampleFilter.load(_TMP, problem=want))  # a directory
    elif mode == 5:
        return _expect_load(lambda: SampleFilter.load(_TMP / "missing" / "none.npz", problem=want))
    elif mode == 6:  # a bare .npy
        np.save(path.with_suffix(".npy"), np.zeros(3))
        os.replace(path.with_suffix(".npy"), path)
    else:  # structural: meta, keys, shapes, dtypes, NaN weights
        arrays = _small_arrays(fdp.ConsumeIntInRange(0, 3))
        meta = {"format_version": 1, "problem": problem}
        k = _pick(fdp, list(ARRAY_KEYS))
        sub = fdp.ConsumeIntInRange(0, 9)
        if sub == 0:
            meta["format_version"] = _pick(fdp, [0, 2, 99, "1", None, 1.0, True])
        elif sub == 1:
            meta["problem"] = _pick(fdp, ["H", None, 5, ["E"], {"p": 1}, ""])
        elif sub == 2:
            meta["widths"] = _pick(fdp, [5, "x", None, [4, 8, 4], {"width1": 4}, {"width1": "4", "width2": 8,
                                                                                   "width_head": 4},
                                         {"width1": 4, "width2": 8, "width_head": 4}, {"width1": True}])
        elif sub == 3:
            meta["sample_size"] = _pick(fdp, [5, 7, 0, None, "5", [5]])
        elif sub == 4:
            meta["input_normalization"] = _pick(fdp, ["camera", "image_unit", "pixels", None, ["camera"]])
        elif sub == 5:
            del arrays[k]
        elif sub == 6:
            shp = arrays[k].shape
            arrays[k] = np.zeros(_pick(fdp, [(), (0,), shp + (1,), tuple(s + 1 for s in shp), (3, 4)]), np.float32)
        elif sub == 7:
            arrays[k] = arrays[k].astype(_pick(fdp, [np.float64, np.float16, np.int8, np.complex64, bool]))
        elif sub == 8:
            a = arrays[k].copy().reshape(-1)
            a[fdp.ConsumeIntInRange(0, a.size - 1)] = _pick(fdp, [np.nan, np.inf, -np.inf, 3e38])
            arrays[k] = a.reshape(arrays[k].shape)
        else:
            arrays["extra"] = np.zeros(2)
        meta_str = _pick(fdp, [None, "json", "json", "json", "{not json", "[1, 2]", "5"])
        if fdp.ConsumeBool():  # in memory, no file: SampleFilter(arrays, meta)
            m = meta if meta_str in (None, "json") else meta_str
            return _expect_load(lambda: SampleFilter(arrays, m))
        payload_arrays = dict(arrays)
        if meta_str == "json":
            import json
            payload_arrays["__meta__"] = np.array(json.dumps(meta))
        elif meta_str is not None:
            payload_arrays["__meta__"] = np.array(meta_str)
        name = _pick(fdp, ["model.npz", f"nefsac_{problem}_x.npz", "nefsac_Q_x.npz"])
        path = _TMP / name
        with open(path, "wb") as f:
            np.savez(f, **payload_arrays)
    return _expect_load(lambda: SampleFilter.load(path, problem=want), finite=mode == 0)


def _expect_load(fn, finite=False):
    try:
        f = fn()
    except (ValueError, FileNotFoundError):
        return "ValueError"
    # A filter that loaded must score (finite scores unless its weights were mutated: a finite weight of 3e38
    # legitimately overflows float32 inference).
    ls = f.score(np.zeros((2, f.sample_size, 4), np.float32))
    assert ls.shape == (2,) and ls.dtype == np.float32
    if finite:
        assert np.all(np.isfinite(ls)), ls
    return "ok"


def _score(fdp, payload):
    f = _FILTERS[_pick(fdp, ["E", "F"])]
    m = f.sample_size
    B = fdp.ConsumeIntInRange(0, 64)
    P = np.frombuffer(payload[: len(payload) // 8 * 8], dtype="<f8")
    need = B * m * 4
    if P.size >= need and fdp.ConsumeBool():
        x = P[:need].reshape(B, m, 4).copy()
    else:
        x = np.random.default_rng(fdp.ConsumeIntInRange(0, 1 << 16)).uniform(-1, 1, (B, m, 4))
    shape = fdp.ConsumeIntInRange(0, 7)
    if shape == 1:
        x = x.reshape(B, m * 4)
    elif shape == 2:
        x = np.zeros((B, 12 - m, 4))
    elif shape == 3:
        x = x[..., :3]
    if fdp.ConsumeIntInRange(0, 3) == 0:
        x = _as_dtype(x, _pick(fdp, DTYPES))
    if fdp.ConsumeIntInRange(0, 2) == 0:
        x = _inject(fdp, x)
    if fdp.ConsumeIntInRange(0, 3) == 0 and x.ndim == 3:
        x = x[::-1]
    if fdp.ConsumeIntInRange(0, 7) == 0:
        x = _pick(fdp, [None, "samples", [[1, 2], [3]], 3.0])
    if fdp.ConsumeIntInRange(0, 5) == 0:  # the cached path
        pts = np.random.default_rng(1).uniform(-1, 1, (max(1, B), 4))
        f.set_points(pts)
        idx = np.random.default_rng(2).integers(-1 if fdp.ConsumeBool() else 0, len(pts) + fdp.ConsumeIntInRange(0, 1),
                                                 size=(B, m))
        ls = f.score_indices(idx)
        assert ls.shape == (B,)
        return "ok"
    ls = f.score(x)
    assert ls.shape == (np.asarray(x).shape[0],) and ls.dtype == np.float32
    return "ok"


# ------------------------------------------------------------------------------------------------ driver
_LAST_FILTER_IS_NAME = [False]
_RUNS = [-1]
_STATS = {"execs": 0, "max_cpu": 0.0, "max_wall": 0.0, "outcomes": {}}
MAX_CPU = 1.0
_T0 = time.time()


def _as_limit(headroom_mb: int) -> None:
    """A soft RLIMIT_AS: the current address space plus headroom_mb (the hard limit is kept)."""
    import resource  # noqa: PLC0415
    vm = int(open("/proc/self/statm").read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    resource.setrlimit(resource.RLIMIT_AS, (vm + (headroom_mb << 20), resource.getrlimit(resource.RLIMIT_AS)[1]))


def TestOneInput(data: bytes) -> None:
    t0, c0 = time.perf_counter(), time.process_time()
    fdp = atheris.FuzzedDataProvider(data[:HEADER])
    payload = data[HEADER:]
    target = fdp.ConsumeIntInRange(0, 7)
    try:
        if target <= 3:
            out = _estimate(fdp, payload, target)
        elif target == 4:
            out = _load(fdp, payload)
        elif target == 5:
            out = _score(fdp, payload)
        elif target == 6:
            out = _estimate(fdp, payload, fdp.ConsumeIntInRange(0, 1), with_filter=True)
        else:
            out = _threaded_batch(fdp)
    except ValueError:
        out = "ValueError"
    except FileNotFoundError:
        if not _LAST_FILTER_IS_NAME[0]:  # only a filter given by name or path may be missing
            raise
        out = "FileNotFoundError"
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    st = _STATS
    st["execs"] += 1
    key = f"t{target}:{out}"
    st["outcomes"][key] = st["outcomes"].get(key, 0) + 1
    st["max_cpu"] = max(st["max_cpu"], cpu)
    st["max_wall"] = max(st["max_wall"], wall)
    if st["execs"] % 50000 == 0 or st["execs"] == _RUNS[0] or time.time() - st.setdefault("last", _T0) > 10:
        st["last"] = time.time()  # libFuzzer exits from C: no atexit at the end
        _report()
    if cpu > MAX_CPU:
        raise RuntimeError(f"hang: one execution took {cpu:.2f} s of CPU time (target {target})")


def _report():
    st = _STATS
    print(f"[fuzz_estimators] executions={st['execs']} seconds={time.time() - _T0:.0f} max_cpu_s={st['max_cpu']:.4f} max_wall_s={st['max_wall']:.4f}",
          flush=True)
    print("[fuzz_estimators] outcomes " + " ".join(f"{k}={v}" for k, v in sorted(st["outcomes"].items())), flush=True)


def make_corpus(directory: Path, count: int = 64) -> int:
    """Seeds: random headers + payloads holding synthetic correspondences (x1, x2, quality, K1, K2)."""
    directory.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    kinds = ["generic", "driving", "photo"]
    degs = [None, None, None, "planar", "no_motion", "collinear", "coincident"]
    for i in range(count):
        n = int(rng.integers(5, MAX_N + 1))
        p = synthetic.make_pair(kind=kinds[i % 3], n=n, inlier_ratio=float(rng.uniform(0.2, 1.0)), seed=100 + i,
                                degenerate=degs[i % len(degs)])
        header = bytes(HEADER) if i < 7 else rng.integers(0, 256, HEADER, dtype=np.uint8).tobytes()
        payload = np.concatenate([p.x1.ravel(), p.x2.ravel(), p.quality, p.K1.ravel(), p.K2.ravel()]).astype("<f8")
        (directory / f"seed_{i:03d}").write_bytes(header + payload.tobytes())
    return count


def main():
    global MAX_CPU
    args = list(sys.argv)
    if "--make-corpus" in args:
        i = args.index("--make-corpus")
        n = make_corpus(Path(args[i + 1]))
        print(f"wrote {n} seeds to {args[i + 1]}")
        return
    if "--max-cpu" in args:
        i = args.index("--max-cpu")
        MAX_CPU = float(args[i + 1])
        del args[i: i + 2]
    headroom = 768
    if "--as-limit-mb" in args:
        i = args.index("--as-limit-mb")
        headroom = int(args[i + 1])
        del args[i: i + 2]
    for a in args:
        if a.startswith("-runs="):
            _RUNS[0] = int(a.split("=", 1)[1])
    _setup()
    if headroom > 0:
        _as_limit(headroom)
    atexit.register(_report)
    atheris.Setup(args, TestOneInput)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
