"""The estimation API: input validation (clear ValueErrors naming the argument), then the native core."""
from __future__ import annotations

import dataclasses
import importlib
import os
from typing import Any, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from . import _core
from .options import DEFAULTS, RansacOptions, _check_model
from .result import EssentialResult, FundamentalResult, _essential_from_native, _fundamental_from_native
from .result import HomographyResult, _homography_from_native

__all__ = ["estimate_essential", "estimate_fundamental", "estimate_essential_batch", "estimate_fundamental_batch",
           "estimate_homography", "estimate_homography_batch"]


_MAX_POINTS = 2**31 - 1      # the native core indexes points with int
_MAX_IMAGE_SIDE = 2**31 - 1  # image sizes are C ints


def _pairs_list(pairs: Any) -> List[Sequence[Any]]:
    """The batch argument as a list of tuples, with ValueErrors (not TypeErrors) for what is not a sequence."""
    if pairs is None or isinstance(pairs, (str, bytes, np.ndarray)):
        raise ValueError(f"pairs must be an iterable of tuples, got {type(pairs).__name__}")
    try:
        items = list(pairs)
    except TypeError:
        raise ValueError(f"pairs must be an iterable of tuples, got {type(pairs).__name__}") from None
    out = []
    for i, p in enumerate(items):
        if isinstance(p, (str, bytes, np.ndarray, dict)) or not hasattr(p, "__len__") or not hasattr(p, "__getitem__"):
            raise ValueError(f"pairs[{i}] must be a tuple, got {type(p).__name__}")
        out.append(tuple(p))
    return out


def _points(name: str, x: Any) -> np.ndarray:
    if x is None:
        raise ValueError(f"{name} is required: an (n, 2) array of pixel coordinates")
    try:
        a = np.asarray(x)
    except Exception as e:  # ragged nested lists, objects numpy cannot convert
        raise ValueError(f"{name} must be an (n, 2) array of pixel coordinates: {e}") from None
    if a.dtype == object or a.dtype.kind not in "fiu" or a.dtype.kind == "c":
        raise ValueError(f"{name} must be a real float array (float64 or float32), got dtype {a.dtype}")
    if a.dtype.kind in "iu":
        raise ValueError(f"{name} must be float64 or float32 pixel coordinates, got integer dtype {a.dtype}")
    if a.dtype.itemsize not in (4, 8):  # float16 / longdouble; either byte order of float32/64 is fine
        raise ValueError(f"{name} must be float64 or float32, got {a.dtype}")
    if a.ndim == 3 and a.shape[1:] == (1, 2):  # OpenCV's point arrays, (n, 1, 2)
        a = a.reshape(a.shape[0], 2)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2), got {a.shape} (OpenCV's (n, 1, 2) is accepted too)")
    if a.shape[0] > _MAX_POINTS:
        raise ValueError(f"{name} has {a.shape[0]} points, more than the supported {_MAX_POINTS}")
    a = np.ascontiguousarray(a, dtype=np.float64)
    if not _all_finite(a):
        raise ValueError(f"{name} contains NaN or inf")
    return a


def _owned(a: np.ndarray, x: Any) -> np.ndarray:
    """The validated points ``a`` of the argument ``x``, as an array of the result's own: ``a`` itself when the
    validation made it (a conversion), else a copy (the caller's array, or a view of one, may change later)."""
    return a if (a is not x and a.base is None) else a.copy()


def _all_finite(a: np.ndarray) -> bool:
    # Up to a few thousand points the element-wise test is cheapest (600 points: 2.5 us, where the errstate
    # context of the sum below costs 2 us alone). Beyond, a finite sum proves every element finite (NaN and inf
    # propagate) at a third of its cost; only an overflowing or non-finite sum needs the element-wise test.
    if a.size <= 8192:
        return bool(np.isfinite(a).all())
    with np.errstate(over="ignore", invalid="ignore"):
        if np.isfinite(a.sum()):
            return True
    return bool(np.isfinite(a).all())


def _condition_3x3(a: np.ndarray) -> float:
    """The Frobenius condition number ||K|| ||K^-1|| (between cond_2 and 3 cond_2), inf when singular, from the
    adjugate in plain floats: np.linalg.cond's SVD cost 0.1 ms a call, a tenth of a whole estimate on easy pairs."""
    v = a.tolist()
    m = max(abs(x) for row in v for x in row)
    if not m > 0.0:
        return float("inf")
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = ([x / m for x in row] for row in v)  # scale-free
    c00, c01, c02 = a11 * a22 - a12 * a21, a12 * a20 - a10 * a22, a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    if det == 0.0 or det != det:
        return float("inf")
    adj = (c00, c01, c02,
           a02 * a21 - a01 * a22, a00 * a22 - a02 * a20, a01 * a20 - a00 * a21,
           a01 * a12 - a02 * a11, a02 * a10 - a00 * a12, a00 * a11 - a01 * a10)
    n = sum(v * v for v in (a00, a01, a02, a10, a11, a12, a20, a21, a22)) ** 0.5
    n_inv = sum(v * v for v in adj) ** 0.5 / abs(det)
    return n * n_inv


def _intrinsics(name: str, K: Any) -> np.ndarray:
    if K is None:
        raise ValueError(f"{name} is required: a (3, 3) camera matrix")
    try:
        a = np.asarray(K)
    except Exception as e:
        raise ValueError(f"{name} must be a real (3, 3) array: {e}") from None
    if a.dtype == object or a.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be a real (3, 3) array, got dtype {a.dtype}")
    if a.shape != (3, 3):
        raise ValueError(f"{name} must have shape (3, 3), got {a.shape}")
    a = np.ascontiguousarray(a, dtype=np.float64)
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or inf")
    # scale-free: a camera matrix is defined up to scale (K * 1e-13 is the same camera as K)
    if not abs(a[2, 2]) > 1e-12 * float(np.abs(a).max()) or not (_condition_3x3(a) <= 1e12):
        raise ValueError(f"{name} is singular (not an invertible camera matrix)")
    if a[2, 2] < 0:
        raise ValueError(f"{name}[2, 2] must be positive (a camera matrix has K[2, 2] = 1), got {a[2, 2]:g}")
    tol = 1e-6 * float(np.abs(a).max())
    if abs(a[2, 0]) > tol or abs(a[2, 1]) > tol:
        raise ValueError(f"{name} must have the last row (0, 0, 1), got {a[2].tolist()} (a transposed matrix?)")
    return a


def _quality(q: Any, n: int) -> Optional[np.ndarray]:
    if q is None:
        return None
    try:
        a = np.asarray(q)
    except Exception as e:
        raise ValueError(f"quality must be a real array of shape ({n},): {e}") from None
    if a.dtype == object or a.dtype.kind not in "fiub":
        raise ValueError(f"quality must be a real array of shape ({n},), got dtype {a.dtype}")
    if a.ndim != 1 or a.shape[0] != n:
        raise ValueError(f"quality must have shape ({n},) (one value per correspondence), got {a.shape}")
    a = np.ascontiguousarray(a, dtype=np.float64)
    if not np.isfinite(a).all():
        raise ValueError("quality contains NaN or inf")
    return a


def _side(v: Any) -> int:
    """An image side: an integer, or a float with an integer value (not a string, not a bool)."""
    if isinstance(v, (bool, np.bool_, str, bytes)):
        raise TypeError
    if isinstance(v, (int, np.integer)):
        return int(v)
    f = float(v)
    if not f.is_integer():
        raise TypeError
    return int(f)


def _image_size(name: str, s: Any) -> Tuple[int, int]:
    if s is None:
        return (0, 0)
    try:
        if isinstance(s, (str, bytes, dict)):  # "12" would unpack into (1, 2)
            raise TypeError
        w, h = s
        w, h = _side(w), _side(h)
    except Exception:
        raise ValueError(f"{name} must be (width, height) in pixels, got {s!r}") from None
    if w <= 0 or h <= 0:
        raise ValueError(f"{name} must be positive (width, height), got {s!r}")
    if w > _MAX_IMAGE_SIDE or h > _MAX_IMAGE_SIDE:
        raise ValueError(f"{name} must be at most {_MAX_IMAGE_SIDE} pixels a side, got {s!r}")
    return (w, h)


# Validated options of keyword-only calls, by (name, type, value), with their parsed native form: building and
# checking a RansacOptions cost 0.13 ms a call (10% of an easy pair), its native dict 6 us and the core's parsing
# of it 24 us more. The type is part of the key so that 1, 1.0 and True (equal, same hash) stay apart; only
# validated options are stored, and only plain scalars (an array value is not cached).
_OPTIONS_CACHE: dict = {}
_CACHEABLE = (bool, int, float, str, type(None))


def _resolve(options: Optional[RansacOptions], overrides: dict, problem: str, domain: str = "photo",
             flt: Any = "auto", pri: Any = True):
    """(native options: a parsed _core._NativeOptions or the options dict, native filter or None, native prior or
    None, (the RansacOptions, whether the filter is 'auto')) of a call; ``domain`` is the shipped filter that
    ``filter='auto'`` loads. ``flt``, ``pri``: the estimate's filter and prior arguments (the flat keyword
    ``filter_prior`` among the overrides stands for ``prior``; a model left in the options by their deprecated
    keywords is used where the argument has its default)."""
    if "filter_prior" in overrides:
        overrides = dict(overrides)
        pri = overrides.pop("filter_prior")
    if options is None:
        # The options of keyword overrides are parsed once per distinct set of values (the models are not part
        # of the key: they go to the core beside the options).
        if not all(type(v) in _CACHEABLE for v in overrides.values()):
            opts = RansacOptions(**overrides)
            return _with_filter(opts._native(), opts, flt, pri, problem, domain)
        key = tuple(sorted((k, type(v), v) for k, v in overrides.items()))
        hit = _OPTIONS_CACHE.get(key)
        if hit is None:
            o = RansacOptions(**overrides)
            hit = (o, _core._NativeOptions(o._native()))  # parsed once by the core
            if len(_OPTIONS_CACHE) >= 256:
                _OPTIONS_CACHE.clear()
            _OPTIONS_CACHE[key] = hit
        return _with_filter(hit[1], hit[0], flt, pri, problem, domain)
    opts = _explicit_options(options, overrides)
    m = opts._models
    if m:  # deprecated: RansacOptions(filter=..., filter_prior=...)
        if "filter" in m and isinstance(flt, str) and flt == "auto":
            flt = m["filter"]
        if "prior" in m and pri is True:
            pri = m["prior"]
    return _with_filter(opts._native(), opts, flt, pri, problem, domain)


def _with_filter(native, opts: RansacOptions, f: Any, p: Any, problem: str, domain: str):
    _check_model("prior", p)
    flt = _filter(f, problem, domain)
    auto = isinstance(f, str) and f == "auto"
    return native, flt, (_prior(p, problem) if flt is not None else None), (opts, auto)


def _domain_of_K(K: np.ndarray) -> str:
    """The shipped filter that ``filter='auto'`` loads for a camera: 'driving' for a wide image (width at least
    twice the height, read from the principal point: vehicle cameras such as KITTI's 1241 x 376), else 'photo'
    (handheld, indoor and photo-collection images; on driving data it ranks almost as well, but slower)."""
    return "driving" if K[0, 2] >= 2.0 * K[1, 2] > 0 else "photo"


def _domain_of_image(size: Tuple[int, int], x: np.ndarray) -> str:
    """As :func:`_domain_of_K` from an image size (width, height), or without one, from the points' extent."""
    w, h = size
    if w <= 0 or h <= 0:
        span = x.max(axis=0) - x.min(axis=0) if len(x) else np.zeros(2)
        w, h = float(span[0]), float(span[1])
    return "driving" if w >= 2.0 * h > 0 else "photo"


# The default pipeline (filter='auto', sampler='auto'): the plain estimator first; where its best model holds under
# this share of the correspondences, or the run did not converge, the filtered uniform run too, and the result of
# lower cost. Easy pairs pay for one plain run; on hard ones the filter's ranking finds what PROSAC's order misses,
# and where the quality order is the better guide (inlier ratios near 0.1 with an informative quality) the plain
# result's lower cost keeps it (docs/accuracy.md).
_HARD_INLIER_SHARE = 0.5


def _is_hard(plain, n: int) -> bool:
    return not (plain.success and plain.reason == "converged" and plain.num_inliers >= _HARD_INLIER_SHARE * n)


# Model selection between the two runs (``selection='spread'``): the lower cost, unless the other run's inliers
# spread over the image more, by this factor, in the sum over an 8 x 8 grid on image 1 of the square root of each
# cell's inlier count. A wrong motion that a compact cluster of matches agrees with (a repetitive facade, road
# markings) can cost less than the true one, whose inliers cover the scene; the square root counts a dense cell
# for less than the same inliers spread over several (tuning half: docs/accuracy.md).
_SPREAD_GRID = 8
_SPREAD_FACTOR = 1.2


def _spread(x1: np.ndarray, inliers: np.ndarray) -> float:
    """Sum over a grid on the points' bounding box in image 1 of sqrt(inliers in the cell)."""
    lo, hi = x1.min(axis=0), x1.max(axis=0)
    c = np.floor((x1[inliers] - lo) / np.maximum(hi - lo, 1e-12) * _SPREAD_GRID).clip(0, _SPREAD_GRID - 1)
    counts = np.bincount((c[:, 0] * _SPREAD_GRID + c[:, 1]).astype(np.int64), minlength=_SPREAD_GRID ** 2)
    return float(np.sqrt(counts).sum())


def _pick(plain, filtered, x1: Optional[np.ndarray] = None, selection: str = "spread"):
    """(result, which, criterion) of the two runs of the default pipeline: the successful one, else the lower cost,
    unless (``selection='spread'``) the other run's inliers spread over image 1 more by _SPREAD_FACTOR."""
    if filtered is None:
        return plain, "plain", None
    if not plain.success:
        return filtered, "filtered", None
    if not filtered.success:
        return plain, "plain-kept", None
    take = filtered.cost < plain.cost
    criterion = "cost"
    if selection == "spread" and x1 is not None:
        kept, other = (filtered, plain) if take else (plain, filtered)
        if _spread(x1, other.inliers) > _SPREAD_FACTOR * _spread(x1, kept.inliers):
            take, criterion = not take, "spread"
    return (filtered, "filtered", criterion) if take else (plain, "plain-kept", criterion)


def _two_stage(how, flt) -> bool:
    """Whether a call runs the default pipeline's two stages (filter='auto' with sampler='auto')."""
    return flt is not None and how[1] and how[0].sampler == "auto"


def _stages(run, flt, pri, how, x1: np.ndarray):
    """(result, pipeline stage or None, selection criterion or None) of one call: a single run, or the default
    pipeline's two stages."""
    if not _two_stage(how, flt):
        return run(flt, pri), None, None
    plain = run(None, None)
    return _pick(plain, run(flt, pri) if _is_hard(plain, x1.shape[0]) else None, x1, how[0].selection)


def _finish(r, how: Tuple[RansacOptions, bool], x2: np.ndarray, problem: str, domain: str,
            image_size: Optional[Tuple[int, int]] = None, which: Optional[str] = None,
            criterion: Optional[str] = None):
    """The Python side of a result: which stage of the default pipeline it comes from (``stats['pipeline']``:
    'plain', the easy exit; 'filtered' or 'plain-kept', which of the two runs was returned), which shipped filter
    ``filter='auto'`` chose (``stats['filter_model']``), and the significance test."""
    opts, auto = how
    if which is not None:
        r.stats["pipeline"] = which
    if criterion is not None:
        r.stats["pipeline_selection"] = criterion
    if auto:
        r.stats["filter_model"] = domain
    if r.success:
        r = _lazy("significance").apply(r, x2, opts.threshold, problem, opts.significance,
                                        image_size if image_size and image_size[0] > 0 else None)
    return r


# The filter and prior modules, imported on first use (``import nefsac`` does not load them); an import statement
# in the per-call helpers cost ~2 us a call each (the import machinery's checks).
_LAZY: dict = {}


def _lazy(name: str):
    m = _LAZY.get(name)
    if m is None:
        m = _LAZY[name] = importlib.import_module(f"{__package__}.{name}")
    return m


def _prior(p: Any, problem: str):
    if p is None or p is False:
        return None
    prior = _lazy("prior")
    if not isinstance(p, prior.CorrespondencePrior):
        if p is not True and not isinstance(p, (str, os.PathLike)):
            raise ValueError(f"prior (filter_prior) must be True, False, None, a path or a nefsac.CorrespondencePrior, "
                             f"got {type(p).__name__}")
        return prior.load_cached(p, problem)._native  # checks the problem
    if p.problem != problem:
        raise ValueError(f"prior (filter_prior) is a prior for {p.problem}, not for {problem}")
    return p._native


def _explicit_options(options: Any, overrides: dict) -> RansacOptions:
    """A call's options given as a RansacOptions or a dict, with the keyword overrides applied."""
    if not isinstance(options, RansacOptions):
        if isinstance(options, dict):
            bad = [k for k in options if not isinstance(k, str)]
            if bad:
                raise ValueError(f"options: keys must be option names (str), got {bad[0]!r}")
            return RansacOptions(**{**options, **overrides})
        raise ValueError(f"options must be a nefsac.RansacOptions, a dict or None, got {type(options).__name__}")
    return options.replace(**overrides) if overrides else options


def _pair(x1: Any, x2: Any, minimal: int) -> Tuple[np.ndarray, np.ndarray]:
    a = _points("x1", x1)
    b = _points("x2", x2)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"x1 and x2 must have the same length, got {a.shape[0]} and {b.shape[0]}")
    if a.shape[0] < minimal:
        raise ValueError(f"x1 has {a.shape[0]} correspondences, fewer than a minimal sample ({minimal})")
    if minimal == 7 and a.shape[0] < 8:  # 7 points always fit a 7-point model: nothing would verify it
        raise ValueError(f"x1 has {a.shape[0]} correspondences: F needs at least 8 (a minimal sample of 7 and "
                         f"one more to verify the model)")
    return a, b


def _filter(f: Any, problem: str, domain: str = "photo"):
    if f is None:
        return None
    if isinstance(f, str) and f == "auto":
        f = domain
    filt = _lazy("filter")  # the native NeFSAC network
    if not isinstance(f, filt.SampleFilter):
        if not isinstance(f, (str, os.PathLike)):  # e.g. a CorrespondencePrior (it has a _native too)
            raise ValueError(f"filter must be None, 'auto', a model name, a path or a nefsac.SampleFilter, got "
                             f"{type(f).__name__}")
        f = filt.load_cached(f, problem=problem)
    if f.problem != problem:
        raise ValueError(f"filter is a model for {f.problem}, not for {problem}")
    return f._native


def _misplaced(fn: str, extra: tuple, hint: str) -> None:
    """A TypeError for positional arguments past the points (and intrinsics): options and quality are keywords."""
    if extra:
        raise TypeError(f"{fn}() got {len(extra)} positional argument(s) too many: {hint}")


def _threshold_of(options: Any, overrides: dict) -> float:
    if "threshold" in overrides:
        return overrides["threshold"]
    if isinstance(options, RansacOptions):
        return options.threshold
    return options.get("threshold", DEFAULTS["threshold"]) if isinstance(options, dict) else DEFAULTS["threshold"]


def _degenerate_hint(result, a: np.ndarray, b: np.ndarray, threshold: Any, K: Optional[np.ndarray] = None):
    """``result`` with a ``message`` where 'degenerate_input' comes from points that look like normalized
    coordinates (a spread of a few units where pixels, focal lengths and thresholds are hundreds)."""
    if result.reason != "degenerate_input":
        return result
    span = float(max(np.ptp(a, axis=0).max(), np.ptp(b, axis=0).max()))
    mag = float(max(np.abs(a).max(), np.abs(b).max()))  # normalized points lie near 0, pixels far from it
    if not span > 0.0:
        return result
    try:
        thr = float(threshold)
    except (TypeError, ValueError):
        return result
    if K is not None:
        f = float(min(abs(K[0, 0]), abs(K[1, 1])) / abs(K[2, 2]))
        if not mag < 0.05 * f:
            return result
        msg = (f"the points span only {span:.3g} units against focal lengths of {f:.0f} px: they look like "
               f"normalized coordinates (K^-1 x). Pass pixel coordinates with K1, K2, or K1 = K2 = I with a "
               f"threshold of about 1 / f (here {1.0 / f:.2g})")
    else:
        if not mag < 20.0 * thr:
            return result
        msg = (f"the points span only {span:.3g} units against a threshold of {thr:g}: F is estimated in pixels. "
               f"Pass pixel coordinates, or a threshold in the points' own units")
    return dataclasses.replace(result, message=msg)


def estimate_essential(x1: Any, x2: Any, K1: Any, K2: Any, *_positional: Any, options: Optional[RansacOptions] = None,
                       quality: Any = None, filter: Any = "auto", prior: Any = True,
                       **overrides: Any) -> EssentialResult:
    """Robust essential matrix (5-point) from pixel correspondences.

    Args:
        x1, x2: (n, 2) pixel coordinates in image 1 and 2 (float64 or float32, any memory order), n >= 5.
        K1, K2: (3, 3) intrinsics of the two cameras.
        options: a :class:`RansacOptions` (defaults when None); keyword ``overrides`` replace single options.
            Keyword only, as ``quality``.
        quality: optional (n,) match quality, higher is better (e.g. 1 - ratio of the ratio test); the PROSAC
            sampler draws in decreasing quality.
        filter: the NeFSAC sample filter: 'auto' (the default: the shipped model of the camera's domain,
            'driving' for a wide image, width at least twice the height, as vehicle cameras have, else 'photo';
            ``stats['filter_model']`` says which; with ``sampler='auto'`` it runs as the two-stage default
            pipeline: the plain estimator first, and where its model holds under half the correspondences or it
            did not converge, the filtered uniform run too, the result of lower cost returned,
            ``stats['pipeline']`` saying which: 'plain', 'plain-kept' or 'filtered'), None (the plain estimator,
            PROSAC by default), a shipped model name ('driving', 'photo': the distilled ``<problem>_<domain>_fast``
            model where one ships, else ``<problem>_<domain>``; or a full name such as 'E_driving'), a path, or a
            :class:`nefsac.SampleFilter`. A string is a path when it contains a '/' or ends with .npz / .pt /
            .pth; any other string is a shipped name, looked up inside the package only (docs/hardening.md). How
            it runs: ``options.filter`` (:class:`nefsac.FilterOptions`); in the default adaptive mode the filter
            runs only where it pays.
        prior: the correspondence prior of the filter's guided batches (:mod:`nefsac.prior`): a
            per-correspondence inlier classifier run once per call, when the first guided batch is drawn
            (~0.45-0.65 ms per 1,000 correspondences on an AVX2 core); its squared probabilities weight the guided
            half of every batch on top of the filter's votes, and the prior cascade ranks those batches by them
            (``options.filter.cascade``). True (the default): the shipped prior of the problem (``prior_E`` /
            ``prior_F``); False or None: the votes alone; a path or a :class:`nefsac.CorrespondencePrior`. Used
            only with a filter, ``options.filter.guided``, adaptive mode and the uniform base sampler. The flat
            keyword ``filter_prior=`` is an alias.

    OpenCV's (n, 1, 2) point arrays are accepted too. Points that look like normalized coordinates (given with
    a K in pixels) give ``success=False, reason='degenerate_input'`` with a ``message`` saying what to pass.

    Returns:
        :class:`EssentialResult` with E, R, t (x2 = R x1 + t, unit t), the inlier mask and statistics.

    Raises:
        ValueError: bad shapes or dtypes, NaN or inf, too few points, singular K, invalid options.
    """
    _misplaced("estimate_essential", _positional, "pass options and quality by keyword: "
               "estimate_essential(x1, x2, K1, K2, quality=q, options=opts)")
    a, b = _pair(x1, x2, 5)
    k1 = _intrinsics("K1", K1)
    k2 = _intrinsics("K2", K2)
    q = _quality(quality, a.shape[0])
    domain = _domain_of_K(k1)
    native, flt, pri, how = _resolve(options, overrides, "E", domain, filter, prior)
    run = lambda f, p: _essential_from_native(_core.estimate_essential(a, b, k1, k2, q, native, f, p))  # noqa: E731
    r, which, criterion = _stages(run, flt, pri, how, a)
    r = _finish(r, how, b, "E", domain, which=which, criterion=criterion)
    return _degenerate_hint(r, a, b, _threshold_of(options, overrides), k1) if not r.success else r


def estimate_fundamental(x1: Any, x2: Any, *_positional: Any, options: Optional[RansacOptions] = None,
                         quality: Any = None, image_size1: Optional[Sequence[int]] = None, image_size2: Optional[Sequence[int]] = None,
                         filter: Any = "auto", prior: Any = True, **overrides: Any) -> FundamentalResult:
    """Robust fundamental matrix (7-point, DEGENSAC) from pixel correspondences.

    Args:
        x1, x2: (n, 2) pixel coordinates, n >= 8 (7 points always fit a 7-point model, so nothing would
            verify it: fewer than 8 is a ValueError).
        options, quality, filter, prior, overrides: as in :func:`estimate_essential` (keyword only). F needs
            no intrinsics:
            for a pose, give them to :meth:`FundamentalResult.relative_pose`.
        image_size1, image_size2: optional (width, height) of the images in pixels (used by the NeFSAC filter's
            input normalization; without them the filter uses the points' bounding box).

    Returns:
        :class:`FundamentalResult` (F in pixels, rank 2, unit norm).
    """
    if _positional:
        k_given = any(np.shape(v) == (3, 3) for v in _positional[:2] if not isinstance(v, (RansacOptions, dict)))
        _misplaced("estimate_fundamental", _positional,
                   ("F takes no intrinsics (it is estimated in pixels): call estimate_fundamental(x1, x2, ...) "
                    "and then result.relative_pose(K1, K2), or estimate_essential(x1, x2, K1, K2)" if k_given else
                    "pass options and quality by keyword: estimate_fundamental(x1, x2, quality=q, options=opts)"))
    a, b = _pair(x1, x2, 7)
    q = _quality(quality, a.shape[0])
    s1 = _image_size("image_size1", image_size1)
    s2 = _image_size("image_size2", image_size2)
    domain = _domain_of_image(s1, a)
    native, flt, pri, how = _resolve(options, overrides, "F", domain, filter, prior)
    run = lambda f, p: _fundamental_from_native(  # noqa: E731
        _core.estimate_fundamental(a, b, q, native, s1[0], s1[1], s2[0], s2[1], f, p), _owned(a, x1), _owned(b, x2))
    r, which, criterion = _stages(run, flt, pri, how, a)
    r = _finish(r, how, b, "F", domain, s2, which=which, criterion=criterion)
    return _degenerate_hint(r, a, b, _threshold_of(options, overrides)) if not r.success else r


def _threads(threads: Optional[int]) -> int:
    if threads is None:
        return 0
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 0:
        raise ValueError(f"threads must be a non-negative integer (0 or None: all cores), got {threads!r}")
    return int(min(threads, 4096))  # the core never uses more threads than pairs; keep it a C int


def estimate_essential_batch(pairs: Iterable[Sequence[Any]], *_positional: Any, options: Optional[RansacOptions] = None,
                             threads: Optional[int] = None, filter: Any = "auto", prior: Any = True,
                             **overrides: Any) -> List[EssentialResult]:
    """Many essential-matrix problems on several threads; results do not depend on ``threads``.

    Args:
        pairs: iterable of ``(x1, x2, K1, K2)`` or ``(x1, x2, K1, K2, quality)``.
        threads: worker threads (None or 0: all cores).
        options, filter, prior, overrides: as in :func:`estimate_essential` (keyword only); with
            ``filter='auto'`` each pair gets its camera's model.
    """
    _misplaced("estimate_essential_batch", _positional, "pass options and threads by keyword: "
               "estimate_essential_batch(pairs, options=opts, threads=0)")
    prepared = []
    for i, p in enumerate(_pairs_list(pairs)):
        if len(p) not in (4, 5):
            raise ValueError(f"pairs[{i}] must be (x1, x2, K1, K2[, quality])")
        try:
            a, b = _pair(p[0], p[1], 5)
            k1, k2 = _intrinsics("K1", p[2]), _intrinsics("K2", p[3])
            q = _quality(p[4] if len(p) == 5 else None, a.shape[0])
        except ValueError as e:
            raise ValueError(f"pairs[{i}]: {e}") from None
        prepared.append((a, b, k1, k2, q))
    run = lambda native, ids, f, p: [_essential_from_native(d) for d in  # noqa: E731
                                     _core.estimate_essential_batch([prepared[i] for i in ids], native,
                                                                    _threads(threads), f, p)]
    finish = lambda i, r, how, domain, which, crit: _finish(r, how, prepared[i][1], "E", domain,  # noqa: E731
                                                            which=which, criterion=crit)
    return _grouped_batch("E", [_domain_of_K(p[2]) for p in prepared], [p[0] for p in prepared],
                          options, overrides, run, finish, filter, prior)


def _grouped_batch(problem: str, domains: List[str], x1s: List[np.ndarray], options, overrides: dict, run, finish,
                   flt: Any = "auto", pri: Any = True):
    """A batch under its options: with filter='auto' each pair gets its camera's model, the pairs of one domain
    running as one native batch (``run(native, indices, filter, prior)``), each through the default pipeline's
    stages where it applies; ``finish(index, result, how, domain, stage, criterion)`` makes the caller's result."""
    results: List[Any] = [None] * len(domains)
    for domain in _groups(domains):
        idx = [i for i, d in enumerate(domains) if d == domain]
        native, nflt, npri, how = _resolve(options, overrides, problem, domain, flt, pri)
        if not how[1] and len(idx) < len(domains):  # not 'auto': one filter for all, one batch
            idx = list(range(len(domains)))
        stages = _batch_stages(idx, lambda ids, f, p: run(native, ids, f, p), nflt, npri, how,
                               [x1s[i] for i in idx])
        for i, r, which, crit in stages:
            results[i] = finish(i, r, how, domain, which, crit)
        if len(idx) == len(domains):
            break
    return results


def _batch_stages(idx: List[int], run, flt, pri, how, x1s: List[np.ndarray]):
    """(index, result, pipeline stage or None, criterion or None) of a batch's pairs: one native batch, or under
    the default pipeline the plain batch and then one filtered batch of the pairs that turned out hard."""
    if not _two_stage(how, flt):
        return [(i, r, None, None) for i, r in zip(idx, run(idx, flt, pri))]
    plain = run(idx, None, None)
    hard = [k for k, r in enumerate(plain) if _is_hard(r, x1s[k].shape[0])]
    filtered = dict(zip(hard, run([idx[k] for k in hard], flt, pri))) if hard else {}
    return [(i, *_pick(r, filtered.get(k), x1s[k], how[0].selection)) for k, (i, r) in enumerate(zip(idx, plain))]


def _groups(domains: List[str]) -> List[str]:
    """The distinct domains in order of first appearance (at least one, for an empty batch)."""
    return list(dict.fromkeys(domains)) or ["photo"]


def estimate_fundamental_batch(pairs: Iterable[Sequence[Any]], *_positional: Any,
                               options: Optional[RansacOptions] = None, threads: Optional[int] = None,
                               filter: Any = "auto", prior: Any = True, **overrides: Any) -> List[FundamentalResult]:
    """Many fundamental-matrix problems on several threads.

    Args:
        pairs: iterable of ``(x1, x2)``, ``(x1, x2, quality)`` or ``(x1, x2, quality, image_size1, image_size2)``.
        options, threads, filter, prior, overrides: as in :func:`estimate_essential_batch` (keyword only).
    """
    _misplaced("estimate_fundamental_batch", _positional, "pass options and threads by keyword: "
               "estimate_fundamental_batch(pairs, options=opts, threads=0)")
    prepared, points = [], []
    for i, p in enumerate(_pairs_list(pairs)):
        if len(p) not in (2, 3, 5):
            raise ValueError(f"pairs[{i}] must be (x1, x2[, quality[, image_size1, image_size2]])")
        try:
            a, b = _pair(p[0], p[1], 7)
            q = _quality(p[2] if len(p) >= 3 else None, a.shape[0])
            s1 = _image_size("image_size1", p[3] if len(p) == 5 else None)
            s2 = _image_size("image_size2", p[4] if len(p) == 5 else None)
        except ValueError as e:
            raise ValueError(f"pairs[{i}]: {e}") from None
        prepared.append((a, b, q, s1[0], s1[1], s2[0], s2[1]))
        points.append((_owned(a, p[0]), _owned(b, p[1])))
    run = lambda native, ids, f, p: [_fundamental_from_native(d, *points[i]) for i, d in  # noqa: E731
                                     zip(ids, _core.estimate_fundamental_batch([prepared[i] for i in ids], native,
                                                                               _threads(threads), f, p))]
    finish = lambda i, r, how, domain, which, crit: _finish(r, how, prepared[i][1], "F", domain,  # noqa: E731
                                                            (prepared[i][5], prepared[i][6]), which=which,
                                                            criterion=crit)
    return _grouped_batch("F", [_domain_of_image((p[3], p[4]), p[0]) for p in prepared],
                          [p[0] for p in prepared], options, overrides, run, finish, filter, prior)


def _homography_options(options: Optional[RansacOptions], overrides: dict, flt: Any) -> dict:
    """The native options of a homography: those of the robust loop, without a sample filter ('auto' or None
    means none; a named filter is a ValueError)."""
    o = _explicit_options(options or {}, overrides)
    if not (flt is None or (isinstance(flt, str) and flt == "auto")) or \
            not (o._models.get("filter") is None or o._models.get("filter") == "auto"):
        raise ValueError("filter: the homography estimator has no NeFSAC filter (a model for H is not shipped)")
    return o._native()


def estimate_homography(x1: Any, x2: Any, options: Optional[RansacOptions] = None, quality: Any = None,
                        filter: Any = None, **overrides: Any) -> HomographyResult:
    """Robust homography x2 ~ H x1 (4-point solver) from pixel correspondences, in the robust loop of E and F.

    The loop draws 4-point samples (``sampler``: PROSAC in the order of ``quality`` where one is given, else
    uniform; conditioned coordinates), refuses samples with three collinear points and hypotheses whose points lie
    on both sides of the plane's horizon, scores each H (``score``: MSAC or MAGSAC++) on the one-sided transfer
    error |x2 - H x1| in pixels with SPRT's early exit (``sprt``), runs LO-RANSAC on each new best
    (``local_optimization``, ``lo_*``: weighted DLT fits, and for ``'lo+refine'`` a Levenberg-Marquardt step on
    the transfer error), stops at ``confidence`` (within ``min_iterations``, ``max_iterations``), then polishes
    and refines as E and F do. ``threshold`` is in pixels; ``seed`` seeds the call's RNG. The sample filter does
    not apply: ``filter='auto'`` (or None) runs unfiltered, a named filter is a ValueError.

    Args:
        x1, x2: (n, 2) pixel coordinates, n >= 5 (four points always fit a homography).
        options, overrides: as in :func:`estimate_essential`.
        quality: optional (n,) match quality (higher is better): PROSAC's order.

    Returns:
        :class:`HomographyResult`.
    """
    a, b = _pair(x1, x2, 4)
    if a.shape[0] < 5:
        raise ValueError(f"x1 has {a.shape[0]} correspondences: a homography needs at least 5 (a minimal sample "
                         f"of 4 and one more to verify it)")
    q = _quality(quality, a.shape[0])
    return _homography_from_native(_core.estimate_homography(a, b, q, _homography_options(options, overrides, filter)))


def estimate_homography_batch(pairs: Iterable[Sequence[Any]], options: Optional[RansacOptions] = None,
                              threads: Optional[int] = None, filter: Any = None,
                              **overrides: Any) -> List[HomographyResult]:
    """Many homographies on several threads (the GIL released); results do not depend on ``threads``.

    Args:
        pairs: iterable of ``(x1, x2)`` or ``(x1, x2, quality)``.
    """
    prepared = []
    for i, p in enumerate(_pairs_list(pairs)):
        if len(p) not in (2, 3):
            raise ValueError(f"pairs[{i}] must be (x1, x2[, quality])")
        try:
            a, b = _pair(p[0], p[1], 4)
            if a.shape[0] < 5:
                raise ValueError(f"x1 has {a.shape[0]} correspondences: a homography needs at least 5")
            q = _quality(p[2] if len(p) == 3 else None, a.shape[0])
        except ValueError as e:
            raise ValueError(f"pairs[{i}]: {e}") from None
        prepared.append((a, b, q))
    out = _core.estimate_homography_batch(prepared, _homography_options(options, overrides, filter),
                                         _threads(threads))
    return [_homography_from_native(d) for d in out]
