"""Estimator configurations of ``nefsac eval`` and the benchmarks: method specs (``nefsac:key=value``,
peer names), parsed into :class:`Method` objects, and one run of a method on one pair with its pose errors."""
from __future__ import annotations

import dataclasses
import functools
import inspect
import os
import platform
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

__all__ = ["Method", "MethodError", "parse_methods", "run_method", "default_methods", "environment", "filter_usage"]


class MethodError(ValueError):
    """A bad method spec or option: the message names it; ``code`` is the command line's exit status."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code

def auto_value(text: str) -> Any:
    low = text.strip().lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if low in ("none", "null"):
        return None
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text



@dataclasses.dataclass
class Method:
    """An estimator configuration of ``nefsac eval``."""
    label: str
    kind: str                     # "nefsac" or "peer"
    base: str                     # "nefsac" or the peer's name
    params: Dict[str, Any]
    options: Any = None           # RansacOptions for nefsac
    filter: Any = "auto"          # nefsac: the estimate's filter (a loaded SampleFilter, 'auto' or None)
    prior: Any = True             # nefsac: the estimate's correspondence prior
    fn: Optional[Callable] = None  # the peer function

    def run(self, rec, problem: str, threshold: float, clock: Optional[Callable[[], float]] = None,
            keep: Sequence[str] = ()) -> Dict[str, Any]:
        return run_method(self, rec, problem, threshold, clock=clock, keep=keep)



def split_method_tokens(texts: Sequence[str]) -> List[str]:
    """Comma-separated method specs; a ``key=value`` token without a method name continues the previous spec
    (so ``nefsac:score=magsac++,sampler=uniform`` is one configuration)."""
    specs: List[str] = []
    for text in texts:
        for tok in str(text).split(","):
            tok = tok.strip()
            if not tok:
                continue
            head = tok.split("=", 1)[0]
            if "=" in tok and ":" not in head and "@" not in head and specs and ":" in specs[-1]:
                specs[-1] += "," + tok
            else:
                specs.append(tok)
    return specs



# options that take None besides a value of this type (filter_cascade's default is None; significance=None turns the
# test off)
_OPTIONAL_TYPES = {"filter_cascade": float, "significance": float}



def option_types() -> Dict[str, type]:
    from ..options import DEFAULTS  # noqa: PLC0415
    types = {name: _OPTIONAL_TYPES.get(name, type(d)) for name, d in DEFAULTS.items()}
    types.update(filter=str, filter_prior=bool)  # the estimate's filter and prior arguments, by their keys
    return types



def convert_option(spec: str, key: str, text: str, types: Dict[str, type]) -> Any:
    if key not in types:
        raise MethodError(f"method {spec!r}: unknown nefsac option {key!r}; valid options: {', '.join(sorted(types))}")
    ty = types[key]
    low = text.strip().lower()
    if key == "filter":
        return None if low in ("", "none", "null", "off") else text
    if key in _OPTIONAL_TYPES and low in ("", "none", "null"):
        return None
    if key == "filter_prior" and low not in ("1", "true", "yes", "on", "0", "false", "no", "off"):
        return None if low in ("", "none", "null") else text  # a prior's name or path
    if ty is bool:
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise MethodError(f"method {spec!r}: option {key} expects true/false, got {text!r}")
    if ty is int:
        try:
            v = int(text)  # exact for any size (float() would round 2**63 + 1)
        except ValueError:
            try:
                f = float(text)
                if not f.is_integer():
                    raise ValueError
                v = int(f)  # '1e4'; inf and nan raise OverflowError / ValueError
            except (ValueError, OverflowError):
                raise MethodError(f"method {spec!r}: option {key} expects an integer, got {text!r}") from None
        return v
    if ty is float:
        try:
            return float(text)
        except ValueError:
            raise MethodError(f"method {spec!r}: option {key} expects a number, got {text!r}") from None
    return text



def parse_kv(spec: str, text: str) -> List[Tuple[str, str]]:
    out = []
    for kv in text.split(","):
        kv = kv.strip()
        if not kv:
            continue
        if "=" not in kv:
            raise MethodError(f"method {spec!r}: expected key=value, got {kv!r}")
        k, v = kv.split("=", 1)
        out.append((k.strip(), v.strip()))
    return out



_F_ALIASES = {"poselib": "poselib-F", "pycolmap": "pycolmap-F", "pymagsac": "pymagsac-F",
              "opencv-RANSAC": "opencv-FM_RANSAC"}



_MODULES = {"opencv": ("cv2", "opencv-python-headless"), "poselib": ("poselib", "poselib"),
            "pycolmap": ("pycolmap", "pycolmap"), "pymagsac": ("pymagsac", "pymagsac")}



def _peer_function(name: str, problem: str) -> Tuple[Callable, Callable]:
    """(callable, function whose signature lists the accepted keywords) of a peer name."""
    from . import peers  # noqa: PLC0415
    table = peers.ESSENTIAL_PEERS if problem == "E" else peers.FUNDAMENTAL_PEERS
    if problem == "F" and name not in table and name in _F_ALIASES:
        name = _F_ALIASES[name]
    if name.startswith("opencv-"):
        meth = name[len("opencv-"):]
        cv = peers._CV_E if problem == "E" else peers._CV_F
        if meth in cv:
            base = peers.opencv_essential if problem == "E" else peers.opencv_fundamental
            return functools.partial(base, method=meth), base
    if name in table:
        return table[name], table[name]
    known = sorted(set(table) | {f"opencv-{m}" for m in (peers._CV_E if problem == "E" else peers._CV_F)})
    raise MethodError(f"unknown method {name!r} for --problem {problem}; known: nefsac[@NAME][:key=value,...], "
                   f"{', '.join(known)}")



def parse_methods(texts: Sequence[str], problem: str = "E", load_filters: bool = True) -> List[Method]:
    """Method specs -> :class:`Method` list (MethodError with the bad spec named)."""
    from ..options import RansacOptions, _check_model  # noqa: PLC0415
    import importlib  # noqa: PLC0415
    types = option_types()
    out: List[Method] = []
    for spec in split_method_tokens(texts):
        head, _, opts = spec.partition(":")
        base, _, label = head.partition("@")
        base = base.strip()
        if "@" in head and not label.strip():
            raise MethodError(f"method {spec!r}: empty name after '@'")
        pairs_kv = parse_kv(spec, opts)
        if base == "nefsac":
            params = {k: convert_option(spec, k, v, types) for k, v in pairs_kv}
            opt_params = {k: v for k, v in params.items() if k not in ("filter", "filter_prior")}
            flt, pri = params.get("filter", "auto"), params.get("filter_prior", True)
            try:
                ro = RansacOptions(**opt_params)
                _check_model("filter", flt)
                _check_model("prior", pri)
            except ValueError as e:
                raise MethodError(f"method {spec!r}: {e}") from None
            # filter='auto' (the default) picks its model per pair, from the camera: nothing to preload
            if load_filters and flt is not None and not (isinstance(flt, str) and flt == "auto"):
                from ..filter import SampleFilter  # noqa: PLC0415
                try:
                    flt = SampleFilter.load(flt, problem=problem)
                except (OSError, ValueError) as e:
                    raise MethodError(f"method {spec!r}: filter={flt}: {e}") from None
            out.append(Method(label=label.strip() or spec, kind="nefsac", base="nefsac", params=params, options=ro,
                              filter=flt, prior=pri))
        else:
            fn, sig_fn = _peer_function(base, problem)
            mod, pkg = _MODULES.get(base.split("-")[0], (None, None))
            if mod is not None:
                try:
                    importlib.import_module(mod)
                except ImportError:
                    raise MethodError(f"method {base!r} needs the Python package {pkg} (pip install {pkg})") from None
            accepted = [p for p in inspect.signature(sig_fn).parameters.values()
                        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
                        and p.name not in ("x1", "x2", "K1", "K2", "method", "image_size1", "image_size2")]
            names = {p.name for p in accepted}
            params = {}
            for k, v in pairs_kv:
                if k not in names:
                    raise MethodError(f"method {spec!r}: unknown option {k!r} of {base}; valid: "
                                   f"{', '.join(sorted(names))}")
                params[k] = auto_value(v)
            out.append(Method(label=label.strip() or spec, kind="peer", base=base, params=params, fn=fn))
    if not out:
        raise MethodError("--methods: no method given")
    seen = set()
    for m in out:
        if m.label in seen:
            raise MethodError(f"--methods: {m.label!r} appears twice (name one with nefsac@NAME:...)")
        seen.add(m.label)
    return out



def filter_usage(flt, options, stats: Dict[str, Any]) -> Optional[Dict[str, Any]]:
    """Whether a run given a filter used it: None without a filter, else ``used`` (the network ranked at least
    one batch) and, when unused, ``reason``: the stats' own reason where the estimator gives one
    (``filter_unused_reason``), else what the stats show (the run ended before the adaptive rule switched the
    filter on: with PROSAC, converged first; with the uniform sampler, unfiltered sampling predicted cheaper)."""
    if flt is None:
        return None
    used = int(stats.get("filter_batches", 0) or 0) > 0
    out: Dict[str, Any] = {"used": used, "batches": int(stats.get("filter_batches", 0) or 0)}
    if not used:
        reason = stats.get("filter_unused_reason")
        if not reason:
            its = stats.get("iterations")
            if stats.get("sampler") == "prosac":
                reason = f"PROSAC converged first ({its} samples), before the adaptive rule switched the filter on"
            elif options is None or options.filter_mode == "adaptive":
                reason = (f"the adaptive rule predicted unfiltered sampling cheaper for this pair ({its} samples; "
                          "filter_mode='fixed' always filters)")
            else:
                reason = f"the run ended after {its} samples, before a ranked batch"
        out["reason"] = reason
    return out


KEEP_FIELDS = ("mask", "stats")


def run_method(m: Method, rec, problem: str, threshold: float, clock: Optional[Callable[[], float]] = None,
               keep: Sequence[str] = ()) -> Dict[str, Any]:
    """Run one method on one pair -> per-pair record (errors in degrees, inf on failure).

    ``clock``: the CPU clock of ``cpu_seconds`` (default ``time.process_time``; the engines running several
    pairs at once in one process pass ``time.thread_time``). ``keep``: the memory-heavy fields to add to the
    record, among :data:`KEEP_FIELDS`: 'mask' (``inlier_mask``, the (n,) bool inlier mask, None on failure),
    'stats' (``stats``, the estimator's stats dict; nefsac methods only, None for peers)."""
    from .metrics import rotation_error_deg, translation_error_deg  # noqa: PLC0415
    bad = [k for k in keep if k not in KEEP_FIELDS]
    if bad:
        raise ValueError(f"keep: unknown field {bad[0]!r}; valid: {', '.join(KEEP_FIELDS)}")
    cpu_clock = clock or time.process_time
    mask = stats = None
    R = t = None
    models = iterations = None
    inliers = 0
    error = None
    filter_used = None
    if m.kind == "nefsac":
        import nefsac  # noqa: PLC0415
        opts = m.options if "threshold" in m.params else m.options.replace(threshold=threshold)
        c0, t0 = cpu_clock(), time.perf_counter()
        try:
            if problem == "E":
                r = nefsac.estimate_essential(rec.x1, rec.x2, rec.K1, rec.K2, options=opts, quality=rec.quality,
                                              filter=m.filter, prior=m.prior)
                if r.success:
                    R, t = r.R, r.t
            else:
                r = nefsac.estimate_fundamental(rec.x1, rec.x2, options=opts, quality=rec.quality,
                                                image_size1=rec.image_size1, image_size2=rec.image_size2,
                                                filter=m.filter, prior=m.prior)
                if r.success:  # nefsac's own pose from F (native cheirality, no OpenCV)
                    R, t, *_ = r.relative_pose(rec.K1, rec.K2)
            seconds, cpu = time.perf_counter() - t0, cpu_clock() - c0
            models = int(r.stats.get("models_evaluated", 0))
            iterations = int(r.stats.get("iterations", 0))
            inliers = int(r.num_inliers)
            usage = filter_usage(m.filter, opts, r.stats)
            filter_used = None if usage is None else usage["used"]
            if not r.success:
                error = r.reason
            elif "mask" in keep:
                mask = np.asarray(r.inliers, bool).copy()
            if "stats" in keep:
                stats = dict(r.stats)
        except ValueError as e:
            seconds, cpu = time.perf_counter() - t0, cpu_clock() - c0
            error = str(e)
    else:
        kw = dict(m.params)
        kw.setdefault("threshold", threshold)
        c0, t0 = cpu_clock(), time.perf_counter()
        try:
            res = m.fn(rec.x1, rec.x2, rec.K1, rec.K2, image_size1=rec.image_size1, image_size2=rec.image_size2,
                       **kw)
            seconds, cpu = time.perf_counter() - t0, cpu_clock() - c0
            R, t = res.R, res.t
            models, iterations = res.models, res.iterations
            inliers = int(np.count_nonzero(res.inliers))
            error = res.error
            if not res.ok:
                R = t = None
            elif "mask" in keep and res.inliers is not None:
                mask = np.asarray(res.inliers, bool).reshape(-1).copy()
        except Exception as e:  # noqa: BLE001 - a peer crashing on one pair is a failure of that pair
            seconds, cpu = time.perf_counter() - t0, cpu_clock() - c0
            error = f"{type(e).__name__}: {e}"
    if R is None or t is None:
        R_err = t_err = float("inf")
    else:
        R_err, t_err = rotation_error_deg(R, rec.R), translation_error_deg(t, rec.t)
    out = dict(name=rec.name, gap=int(rec.gap), n=int(rec.n), R_err=R_err, t_err=t_err, seconds=float(seconds),
               wall_seconds=float(seconds), cpu_seconds=float(cpu), models=models, iterations=iterations,
               inliers=inliers, error=error, filter_used=filter_used)
    if "mask" in keep:
        out["inlier_mask"] = mask
    if "stats" in keep:
        out["stats"] = stats
    return out



def default_methods(problem: str) -> List[str]:
    from .peers import available_peers  # noqa: PLC0415
    return ["nefsac"] + available_peers(problem)



def environment() -> Dict[str, Any]:
    env = dict(python=platform.python_version(), machine=platform.machine(), cpus=os.cpu_count())
    try:
        with open("/proc/cpuinfo") as f:
            for ln in f:
                if ln.startswith("model name"):
                    env["cpu"] = ln.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import importlib  # noqa: PLC0415
    for mod, key in (("nefsac", "nefsac"), ("cv2", "opencv"), ("poselib", "poselib"), ("pycolmap", "pycolmap"),
                     ("pymagsac", "pymagsac")):
        try:
            v = getattr(importlib.import_module(mod), "__version__", None)
            if v:
                env[key] = str(v)
        except ImportError:
            pass
    return env

