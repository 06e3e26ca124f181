"""Typed options of the robust estimator, nested by concern.

``RansacOptions`` holds the loop's top-level options (threshold, confidence, iteration bounds, seed, sampler,
score, DEGENSAC, significance) and four groups: ``sprt`` (:class:`SprtOptions`), ``lo``
(:class:`LocalOptimizationOptions`), ``refine`` (:class:`RefineOptions`) and ``filter`` (:class:`FilterOptions`)::

    opts = nefsac.RansacOptions(threshold=1.5, sprt=nefsac.SprtOptions(epsilon=0.02), lo={"iterations": 20})
    opts.refine.iterations = 50          # validated on assignment
    nefsac.estimate_essential(x1, x2, K1, K2, options=opts, filter="driving")

Every field also has a flat keyword (``sprt_epsilon``, ``lo_iterations``, ``refine_iterations``, ``filter_batch``,
...; the group classes name each one), accepted wherever options are: ``RansacOptions(lo_iterations=20)``, as
attributes (``opts.lo_iterations``), as keyword overrides of the estimators, in ``to_dict()``, and in the CLI's
``-o KEY=VALUE`` and ``nefsac eval``'s method specs. ``sprt=False`` and ``final_refinement=False`` switch a group off.

The filter and prior *models* are arguments of the estimate (``estimate_essential(..., filter=, prior=)``), not
options; ``RansacOptions(filter=<model>)`` and ``filter_prior=`` still work, with a DeprecationWarning.

One list of the options: the native field tables (``nefsac::RansacOptions`` and ``nefsac::FilterOptions``;
``_core._option_fields()``: names, kinds, defaults, ranges, choices). The defaults, the ranges, the choices and the
flat keywords come from it; :data:`GROUPS` only nests the names, and tests/test_options_table.py checks that it
covers every native field once. Construction takes keywords only, rejects unknown keys (with the nearest names),
validates every value (``ValueError`` naming the option) and converts to the dict the native core reads.
"""
from __future__ import annotations

import difflib
import inspect
import math
import os
import warnings
from typing import Any, Dict, List, Optional, Tuple

from . import _core

__all__ = ["RansacOptions", "SprtOptions", "LocalOptimizationOptions", "RefineOptions", "FilterOptions", "GROUPS"]

# The native field tables (cpp/include/nefsac/robust/options.hpp, estimators/filter_options.hpp), in order.
_NATIVE_FIELDS: List[Dict[str, Any]] = list(_core._option_fields())
_NATIVE = {f["name"]: f for f in _NATIVE_FIELDS}
# Options of the Python layer only (the significance test runs after the core), with their defaults.
_PYTHON_FIELDS: Dict[str, Any] = {"significance": 0.0, "selection": "spread"}
_SELECTIONS = ("spread", "cost")
# Deprecated option names of the models, now arguments of the estimate: option name -> the estimate's argument.
_MODEL_ALIASES = {"filter": "filter", "filter_prior": "prior"}
_PYTHON_ONLY = ("significance", "selection")
MAX_FILTER_BATCH = int(_NATIVE["filter_batch"]["hi"])  # kMaxFilterBatch
_INT_MAX = {"int": 2**31 - 1, "int64": 2**63 - 1, "uint64": 2**64 - 1}

# The nesting: group -> {field: flat keyword}. Every other option is top level.
GROUPS: Dict[str, Dict[str, str]] = {
    "sprt": {"enabled": "sprt", "delta": "sprt_delta", "epsilon": "sprt_epsilon", "time_model": "sprt_time_model"},
    "lo": {"mode": "local_optimization", "iterations": "lo_iterations", "sample_size": "lo_sample_size",
           "irls_iterations": "lo_irls_iterations", "rounds": "lo_rounds",
           "threshold_multiplier": "lo_threshold_multiplier", "final_rounds": "final_lo_rounds",
           "final_iterations": "final_lo_iterations"},
    "refine": {"enabled": "final_refinement", "iterations": "refine_iterations",
               "threshold_multiplier": "refine_threshold_multiplier", "noise_sigmas": "refine_noise_sigmas"},
    "filter": {"mode": "filter_mode", "batch": "filter_batch", "keep": "filter_keep", "guided": "filter_guided",
               "costs": "filter_costs", "precision": "filter_precision", "cascade": "filter_cascade"},
}
_GROUP_OF: Dict[str, Tuple[str, str]] = {flat: (g, f) for g, fs in GROUPS.items() for f, flat in fs.items()}


def _default(name: str) -> Any:
    if name in _PYTHON_FIELDS:
        return _PYTHON_FIELDS[name]
    if name == "filter_cascade":
        return None  # the filter model's recommendation (native 0)
    return _NATIVE[name]["default"]


# Every option's flat keyword, in the native tables' order, then the Python-only ones.
FLAT_NAMES: Tuple[str, ...] = tuple([f["name"] for f in _NATIVE_FIELDS] + list(_PYTHON_FIELDS))
DEFAULTS: Dict[str, Any] = {n: _default(n) for n in FLAT_NAMES}
_TOP = tuple(n for n in FLAT_NAMES if n not in _GROUP_OF)


def _unknown(keys, names) -> str:
    """The unknown-option message, with the nearest valid names."""
    hints = []
    for k in keys:
        near = difflib.get_close_matches(str(k), sorted(names), n=3, cutoff=0.6)
        if near:
            hints.append(f"{k!r}: did you mean {', '.join(repr(n) for n in near)}?")
    hint = f" ({'; '.join(hints)})" if hints else ""
    return f"unknown option(s) {sorted(map(str, keys))}{hint}; valid options: {sorted(names)}"


def _valid_names() -> List[str]:
    return list(dict.fromkeys([*FLAT_NAMES, *GROUPS, *_MODEL_ALIASES]))


class _Group:
    """A group of options: free (its own values, given to a :class:`RansacOptions`) or a view of the fields of one
    (``opts.sprt``: reads and writes go to ``opts``, validated as ``opts``' own)."""

    _GROUP = ""

    def __init__(self, **fields: Any) -> None:
        spec = GROUPS[self._GROUP]
        unknown = [k for k in fields if k not in spec]
        if unknown:
            raise ValueError(_unknown(unknown, spec).replace("; valid options", f" in {self._GROUP}; valid fields", 1))
        values = {flat: fields.get(f, DEFAULTS[flat]) for f, flat in spec.items()}
        RansacOptions._check_values({**DEFAULTS, **values}, self._GROUP)
        object.__setattr__(self, "_parent", None)
        object.__setattr__(self, "_own", values)

    @classmethod
    def _view(cls, parent: "RansacOptions") -> "_Group":
        g = cls.__new__(cls)
        object.__setattr__(g, "_parent", parent)
        object.__setattr__(g, "_own", None)
        return g

    def _values(self) -> Dict[str, Any]:
        return self._own if self._parent is None else self._parent._v

    def __getattr__(self, name: str) -> Any:
        flat = GROUPS[self._GROUP].get(name)
        if flat is None or name.startswith("_"):
            raise AttributeError(f"{type(self).__name__} has no option {name!r}; options: "
                                 f"{', '.join(GROUPS[self._GROUP])}")
        return self._values()[flat]

    def __setattr__(self, name: str, value: Any) -> None:
        spec = GROUPS[self._GROUP]
        if name not in spec:
            raise ValueError(_unknown([name], spec).replace("option(s)", "option", 1)
                             .replace("; valid options", f" in {self._GROUP}; valid fields", 1))
        if self._parent is not None:
            setattr(self._parent, spec[name], value)
            return
        own = {**self._own, spec[name]: value}
        RansacOptions._check_values({**DEFAULTS, **own}, self._GROUP)
        object.__setattr__(self, "_own", {k: own[k] for k in self._own})

    def to_dict(self) -> Dict[str, Any]:
        """The group's fields by their names in the group."""
        v = self._values()
        return {f: v[flat] for f, flat in GROUPS[self._GROUP].items()}

    def replace(self, **fields: Any) -> "_Group":
        """A free copy with some fields changed (strict keys)."""
        return type(self)(**{**self.to_dict(), **fields})

    def __eq__(self, other: Any) -> bool:
        if isinstance(other, _Group):
            return type(other) is type(self) and other.to_dict() == self.to_dict()
        return NotImplemented

    def __hash__(self) -> int:  # mutable
        raise TypeError(f"unhashable type: {type(self).__name__!r}")

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in self.to_dict().items())})"


class SprtOptions(_Group):
    """SPRT verification of hypotheses (``RansacOptions.sprt``): a hypothesis is rejected after a few points where
    its support falls behind a good model's (Matas and Chum, ICCV 2005; Chum and Matas, PAMI 2008).

    Attributes (flat keyword in brackets):
        enabled [``sprt``]: SPRT on. ``bool(opts.sprt)`` reads it too. Default True.
        delta [``sprt_delta``]: starting estimate of a bad model's support rate, adapted during the run. Default
            0.05.
        epsilon [``sprt_epsilon``]: starting estimate of a good model's inlier ratio; it only grows, to the best
            model's inlier ratio, so it must not start above the inlier ratio of the models to keep. Default 0.05.
        time_model [``sprt_time_model``]: cost of a hypothesis in point verifications (SPRT's t_M). Default 200.
    """

    _GROUP = "sprt"

    def __bool__(self) -> bool:
        return bool(self.enabled)


class LocalOptimizationOptions(_Group):
    """Local optimization (``RansacOptions.lo``): LO-RANSAC on each new best model, and the final polish.

    Attributes (flat keyword in brackets):
        mode [``local_optimization``]: 'none', 'lo' (LO-RANSAC: inner non-minimal sampling + iteratively
            reweighted least squares; Chum, Matas, Kittler 2003; Lebeda, Matas, Chum 2012) or 'lo+refine' (LO
            followed by a few Levenberg-Marquardt steps). Default 'lo+refine'.
        iterations [``lo_iterations``]: inner RANSAC iterations per LO run. Default 10.
        sample_size [``lo_sample_size``]: inner sample size (0: 7 x the minimal sample, capped at half the
            inliers). Default 0.
        irls_iterations [``lo_irls_iterations``]: reweighted least-squares steps with a shrinking threshold.
            Default 3.
        rounds [``lo_rounds``]: an LO run is repeated from its own result while that lowers the cost, at most this
            many rounds. With the final polish on, more rounds add about 1 ms for a mixed result
            (bench/results/estimators_E_polish.md). Default 1.
        threshold_multiplier [``lo_threshold_multiplier``]: the IRLS threshold starts at this multiple of
            ``threshold``. Default 3.0.
        final_rounds [``final_lo_rounds``]: final polish, after the sampling loop and before the final refinement:
            rounds of ``final_iterations`` inner-LO fits (random ``sample_size`` subsets of the best model's
            inliers, each kept when it lowers the cost), repeated while a round lowers the cost, at most this
            many; 0: off. Needs ``mode`` other than 'none'. Forward motion and F gain most
            (bench/results/estimators_{E,F}_polish.md). Default 4.
        final_iterations [``final_lo_iterations``]: inner-LO fits per polish round. Default 20.
    """

    _GROUP = "lo"


class RefineOptions(_Group):
    """The final nonlinear refinement on the final inliers (``RansacOptions.refine``): E on (R, t), F keeping
    rank 2, with a robust (Cauchy) loss.

    Attributes (flat keyword in brackets):
        enabled [``final_refinement``]: refinement on. ``bool(opts.refine)`` reads it too. Default True.
        iterations [``refine_iterations``]: Levenberg-Marquardt iterations. Default 20.
        threshold_multiplier [``refine_threshold_multiplier``]: the refinement fits the points within this
            multiple of ``threshold``, which avoids the bias of truncating at the threshold. Default 2.0.
        noise_sigmas [``refine_noise_sigmas``]: with score 'msac', the final polish and the refinement run at
            min(threshold, noise_sigmas x the inliers' noise scale) [pixels], the scale read from the loop's best
            model (median inlier Sampson error / 0.6745), at least threshold / 4; 0 runs them at ``threshold``.
            ``threshold`` bounds an inlier's residual and is usually a few times the actual noise: at the noise's
            own scale the polish and the refinement see the inliers' core, not the band's edge (F on Strecha:
            AUC@10 95.0 -> 98.2). Where the noise fills the band it changes nothing. The returned inliers and cost
            are at ``threshold`` either way; ``stats['refine_threshold']`` gives the threshold used. Default 2.5.
    """

    _GROUP = "refine"

    def __bool__(self) -> bool:
        return bool(self.enabled)


class FilterOptions(_Group):
    """How the NeFSAC sample filter runs (``RansacOptions.filter``), when the estimate is given one (its
    ``filter=`` argument; the default 'auto' picks the shipped model of the camera's domain).

    Attributes (flat keyword in brackets):
        mode [``filter_mode``]: 'fixed' (always ``batch``, ``keep``: the paper's scheme) or 'adaptive' (N, k
            chosen from the run; skips the filter where it cannot pay; docs/adaptive-filter.md). Default
            'adaptive'.
        batch [``filter_batch``]: N, samples drawn and scored per batch [samples], at most 1,048,576 (2**20); the
            batch buffers are sized by the batches actually drawn (the adaptive mode's are often far smaller).
            Default 10000.
        keep [``filter_keep``]: k, best-scored samples of a batch examined in order [samples], at most ``batch``.
            Default 500.
        guided [``filter_guided``]: adaptive mode with uniform sampling: draw half of each batch after the first
            from per-correspondence weights that the filter's earlier rankings voted for, and the correspondence
            prior (the estimate's ``prior=``) weighted. False draws every batch from the base sampler. Default
            True.
        costs [``filter_costs``]: what the adaptive rule and its budget weigh: 'counted' (the run's work, counted,
            at fixed unit costs per sample drawn, solved, point verified and sample scored, calibrated on an AVX2
            core: the same seed gives the same result on any load or CPU) or 'measured' (the clock: a loaded or a
            differently fast machine may take another path). Default 'counted'.
        precision [``filter_precision``]: arithmetic of the network's bulk layer inside the estimator: 'fp32' (the
            same scores, ranking and result on every CPU and kernel level), 'bf16' (bfloat16 inputs, float32 sums,
            on the AMX tile unit or with AVX512-BF16's dot products; 1.3-3x faster scoring, log-scores within ~1e-3
            relative, so the ranking and the adaptive rule's decisions may differ from fp32's; ValueError where the
            kernel level in use has neither) or 'auto' (bf16 where available, else fp32). A point-symmetric model
            always runs in fp32. Default 'fp32'.
        cascade [``filter_cascade``]: the prior cascade, on the guided batches (adaptive mode, the uniform base
            sampler, ``guided``, a prior; F guides once a model is known, E while all-inlier samples are scarce):
            the share, in (0, 1], of each batch half that the network scores, after the correspondence prior has
            ranked the half's samples by the product of their points' probabilities; the rest rank below every
            scored sample. The network then costs about a tenth (F at inlier ratio 0.3: 0.7-0.9x the time at the
            same AUC@10, far higher AUC@10 at 0.1). 1 scores every sample with the network. None: the filter
            model's recommendation (its metadata's ``cascade``; the shipped models give none), else 0.1 for F and
            1 (off) for E. Default None.
    """

    _GROUP = "filter"


_GROUP_CLASSES = {"sprt": SprtOptions, "lo": LocalOptimizationOptions, "refine": RefineOptions,
                  "filter": FilterOptions}


def _is_group_value(group: str, v: Any) -> bool:
    return isinstance(v, (_GROUP_CLASSES[group], dict))


class RansacOptions:
    """Options of :func:`nefsac.estimate_essential`, :func:`nefsac.estimate_fundamental` and
    :func:`nefsac.estimate_homography` (keywords only, strict keys; validated on construction and on assignment).

    Top-level attributes (units in brackets; defaults are the configuration the benchmarks use):
        threshold: inlier threshold on the Sampson error (H: the transfer error) [pixels]. Default 1.0.
        confidence: probability of having drawn an all-inlier sample when the run stops, in (0, 1); the stopping
            rule counts it exactly (the hypergeometric all-inlier probability). Default 0.999.
        min_iterations: minimal samples examined before termination may stop [samples]. Default 50.
        max_iterations: hard cap on minimal samples examined [samples]. Default 10000.
        seed: seed of the call's random number generator; same inputs and seed give bit-identical results on any
            thread count and CPU.
        sampler: 'auto' (the default: 'uniform' where a filter is in use, 'prosac' without one), 'prosac' (draws
            in decreasing ``quality``; without a quality the uniform sampler is used and ``stats['sampler']`` says
            so) or 'uniform'. On hard pairs the filter ranks better samples than the match quality orders: under
            PROSAC the adaptive rule keeps the filter off, and a filtered uniform base scored up to 20 AUC@10
            points higher on the hard validation sets (docs/accuracy.md). Default 'auto'.
        score: 'msac' (truncated quadratic) or 'magsac++' (marginalized over the noise scale, threshold = the
            largest residual an inlier may have). Default 'msac'.
        degensac: fundamental matrix only: DEGENSAC dominant-plane test and plane-and-parallax. Default True.
        prosac_growth_max_samples: PROSAC's T_N [samples]. Default 200000.
        significance: a-contrario test of the returned model (:mod:`nefsac.significance`): the log10 of its
            number of false alarms, the expected count of models that random matches would support as well, must
            be below this bound, else ``success=False, reason='not_significant'`` (the model and mask are kept).
            ``stats['log10_nfa']`` gives the value on every successful result. None: no test. Default 0.0
            (NFA < 1).
        selection: how the default pipeline (``filter='auto'``, ``sampler='auto'``) chooses between its two runs
            where both succeed: 'spread' (the default: the lower cost, unless the other run's inliers spread over
            image 1 more, by a factor 1.2 in the sum over an 8 x 8 grid of the square root of each cell's inlier
            count: a wrong motion that one compact cluster of matches agrees with, as repetitive structure makes,
            can cost less than the true motion, whose inliers cover the scene) or 'cost' (the lower cost).
            ``stats['pipeline_selection']`` says which criterion decided. Default 'spread'.

    Groups (each a class with its fields' documentation; assign a group object, a dict of its fields, or set
    fields through the attribute):
        sprt: :class:`SprtOptions` (enabled, delta, epsilon, time_model).
        lo: :class:`LocalOptimizationOptions` (mode, iterations, sample_size, irls_iterations, rounds,
            threshold_multiplier, final_rounds, final_iterations).
        refine: :class:`RefineOptions` (enabled, iterations, threshold_multiplier, noise_sigmas).
        filter: :class:`FilterOptions` (mode, batch, keep, guided, costs, precision, cascade).

    Flat keywords: every group field has one (:data:`GROUPS`; e.g. ``sprt_delta``, ``local_optimization``,
    ``lo_iterations``, ``final_lo_rounds``, ``final_refinement``, ``filter_batch``), accepted as a keyword and
    readable and writable as an attribute. A keyword ``sprt`` or ``final_refinement`` given a bool sets the group's
    ``enabled``. Where a group and one of its flat keywords are both given, the flat keyword wins.
    """

    __slots__ = ("_v", "_models")

    def __init__(self, **kwargs: Any) -> None:
        object.__setattr__(self, "_v", dict(DEFAULTS))
        object.__setattr__(self, "_models", {})
        self._apply(kwargs)

    def _apply(self, kwargs: Dict[str, Any]) -> None:
        """Sets the given keywords (strict keys): groups first, flat keywords over them; validated as a whole."""
        valid = _valid_names()
        unknown = [k for k in kwargs if k not in valid]
        if unknown:
            raise ValueError(_unknown(unknown, valid))
        flat: Dict[str, Any] = {}
        for k, v in kwargs.items():
            if k in GROUPS and _is_group_value(k, v):
                flat = {**self._group_values(k, v), **flat}
            elif k in _MODEL_ALIASES:
                self._set_model(k, v, stacklevel=4)
            else:
                flat[k] = v
        new = {**self._v, **flat}
        self._check_values(new)
        object.__setattr__(self, "_v", new)

    # -- the models (deprecated as options) --------------------------------------------------------------------
    def _set_model(self, name: str, value: Any, stacklevel: int = 3) -> None:
        arg = _MODEL_ALIASES[name]
        warnings.warn(f"RansacOptions({name}=...) is deprecated: the {arg} model is an argument of the estimate, "
                      f"e.g. nefsac.estimate_essential(x1, x2, K1, K2, {arg}=...)", DeprecationWarning, stacklevel=stacklevel)
        _check_model(arg, value)
        self._models[arg] = value

    @staticmethod
    def _group_values(group: str, v: Any) -> Dict[str, Any]:
        if isinstance(v, dict):
            v = _GROUP_CLASSES[group](**v)
        return {GROUPS[group][f]: x for f, x in v.to_dict().items()}

    # -- attributes --------------------------------------------------------------------------------------------
    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        if name in GROUPS:
            return _GROUP_CLASSES[name]._view(self)
        try:
            return self._v[name]
        except KeyError:
            raise AttributeError(_unknown([name], _valid_names()).replace("unknown option(s)", "unknown option",
                                                                            1)) from None

    def __setattr__(self, name: str, value: Any) -> None:
        """Assignment is validated as construction is: an invalid value raises ValueError naming the option and
        leaves the options unchanged."""
        if name in _MODEL_ALIASES and not (name in GROUPS and _is_group_value(name, value)):
            self._set_model(name, value)
            return
        if name in GROUPS and _is_group_value(name, value):
            new = {**self._v, **self._group_values(name, value)}
        elif name in self._v:
            new = {**self._v, name: value}
        else:
            valid = _valid_names()
            raise ValueError(_unknown([name], valid).replace("unknown option(s)", "unknown option", 1))
        self._check_values(new)
        object.__setattr__(self, "_v", new)

    def __eq__(self, other: Any) -> bool:
        if not isinstance(other, RansacOptions):
            return NotImplemented
        return self._v == other._v and self._models == other._models

    __hash__ = None  # mutable

    def __repr__(self) -> str:
        parts = [f"{n}={self._v[n]!r}" for n in _TOP]
        parts += [f"{g}={getattr(self, g)!r}" for g in GROUPS]
        parts += [f"{k}={v!r}" for k, v in self._models.items()]
        return f"RansacOptions({', '.join(parts)})"

    def __copy__(self) -> "RansacOptions":
        return self.replace()

    def __reduce__(self):  # pickling (Ray, multiprocessing): the values, through the checked constructor
        return (_rebuild, (dict(self._v), dict(self._models)))

    # -- conversions -------------------------------------------------------------------------------------------
    def replace(self, **overrides: Any) -> "RansacOptions":
        """A copy with some options changed (strict keys; flat keywords or groups)."""
        o = RansacOptions.__new__(RansacOptions)
        object.__setattr__(o, "_v", dict(self._v))
        object.__setattr__(o, "_models", dict(self._models))
        o._apply(overrides)
        return o

    def to_dict(self, nested: bool = False) -> Dict[str, Any]:
        """All options as a plain dict: by their flat keywords (the default; what ``RansacOptions(**d)`` takes
        back), or ``nested=True``: the top-level options and one dict per group."""
        if not nested:
            return dict(self._v)
        d = {n: self._v[n] for n in _TOP}
        d.update({g: getattr(self, g).to_dict() for g in GROUPS})
        return d

    def check(self) -> None:
        """Raises ValueError naming the first invalid option."""
        self._check_values(self._v)

    def _native(self) -> Dict[str, Any]:
        d = {k: v for k, v in self._v.items() if k not in _PYTHON_FIELDS}
        if d["filter_cascade"] is None:
            d["filter_cascade"] = 0.0  # native: the model's recommendation
        return d

    # -- validation --------------------------------------------------------------------------------------------
    @staticmethod
    def _check_values(v: Dict[str, Any], group: str = "") -> None:
        """Validates (and normalizes numpy scalars in) the flat values ``v``; ValueError naming the option, by
        its flat keyword (and its group path)."""
        def fail(name: str, what: str):  # "<flat keyword> <what>", and the field's place in its group
            g = _GROUP_OF.get(name)
            raise ValueError(f"{name} {what}" + (f" ({g[0]}.{g[1]})" if g else ""))

        def num(name: str, lo: Optional[float] = None, hi: Optional[float] = None, lo_open=True, hi_open=True):
            x = v[name]
            if type(x).__module__ == "numpy" and hasattr(x, "dtype") and getattr(x, "ndim", 1) == 0 \
                    and x.dtype.kind in "iuf":  # numpy scalars (np.float32(1.5), np.int64(2)) are numbers too
                x = v[name] = float(x)
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                fail(name, f"must be a number, got {type(x).__name__}")
            if not math.isfinite(x):
                fail(name, f"must be finite, got {x}")
            if lo is not None and (x <= lo if lo_open else x < lo):
                fail(name, f"must be {'>' if lo_open else '>='} {lo}, got {x}")
            if hi is not None and (x >= hi if hi_open else x > hi):
                fail(name, f"must be {'<' if hi_open else '<='} {hi}, got {x}")

        def integer(name: str, lo: int, hi: Optional[int]):
            x = v[name]
            if isinstance(x, bool) or not isinstance(x, int):
                if type(x).__module__ == "numpy" and hasattr(x, "dtype") and x.dtype.kind in "iu" \
                        and getattr(x, "ndim", 1) == 0:
                    x = v[name] = int(x)
                else:
                    fail(name, f"must be an integer, got {type(x).__name__}")
            if x < lo:
                fail(name, f"must be >= {lo}, got {x}")
            if hi is not None and x > hi:
                fail(name, f"must be <= {hi}, got {x}")

        def boolean(name: str):
            x = v[name]
            if type(x).__name__ == "bool_" or (type(x).__name__ == "bool" and type(x).__module__ == "numpy"):
                x = v[name] = bool(x)
            if not isinstance(x, bool):
                fail(name, f"must be a bool, got {type(x).__name__}")

        for nf in _NATIVE_FIELDS:  # every native field by its table's kind and range
            name, kind = nf["name"], nf["kind"]
            if name == "filter_cascade":
                if v[name] is not None:  # None (the default): the model's recommendation
                    num(name, 0.0, nf["hi"], hi_open=nf["hi_open"])
            elif kind == "float":
                num(name, nf["lo"], nf["hi"] if math.isfinite(nf["hi"]) else None, nf["lo_open"], nf["hi_open"])
            elif kind in _INT_MAX:
                hi = _INT_MAX[kind] if not math.isfinite(nf["hi"]) else int(nf["hi"])
                integer(name, int(nf["lo"]), None if kind == "uint64" else hi)
                if kind == "uint64" and v[name] > hi:
                    fail(name, "must be < 2**64")
            elif kind == "bool":
                boolean(name)
            elif not isinstance(v[name], str) or v[name] not in nf["choices"]:
                fail(name, f"must be one of {list(nf['choices'])}, got {v[name]!r}")
            if name == "max_iterations" and v["min_iterations"] > v["max_iterations"]:
                raise ValueError("min_iterations must be <= max_iterations")
            if name == "filter_keep" and v["filter_keep"] > v["filter_batch"]:
                raise ValueError("filter_keep must be <= filter_batch (filter.keep, filter.batch)")
        if v["significance"] is not None:
            num("significance", -1e300, 1e300)
        if not isinstance(v["selection"], str) or v["selection"] not in _SELECTIONS:
            raise ValueError(f"selection must be one of {list(_SELECTIONS)}, got {v['selection']!r}")


def _signature() -> inspect.Signature:
    """RansacOptions' keywords for help() and editors: the top-level options and the groups, then every flat
    keyword of a group field (None: the group's value)."""
    kw = inspect.Parameter.KEYWORD_ONLY
    params = [inspect.Parameter(n, kw, default=DEFAULTS[n]) for n in _TOP]
    params += [inspect.Parameter(g, kw, default=None, annotation=_GROUP_CLASSES[g].__name__) for g in GROUPS]
    params += [inspect.Parameter(flat, kw, default=DEFAULTS[flat]) for fs in GROUPS.values() for flat in fs.values()
               if flat not in GROUPS]
    return inspect.Signature(params)


RansacOptions.__signature__ = _signature()
RansacOptions.__dir__ = lambda self: sorted({*object.__dir__(self), *FLAT_NAMES, *GROUPS} - {"_v", "_models"})


def _rebuild(values: Dict[str, Any], models: Dict[str, Any]) -> RansacOptions:
    o = RansacOptions(**values)
    object.__setattr__(o, "_models", models)
    return o


def _check_model(arg: str, value: Any) -> None:
    """The type check of a filter or prior model given to an estimate (the models load on use)."""
    if arg == "filter":
        if value is not None and (not isinstance(value, (str, os.PathLike)) and not hasattr(value, "_native")
                                  or type(value).__name__ == "CorrespondencePrior"):
            raise ValueError("filter must be None, 'auto', a model name, a path or a nefsac.SampleFilter, got "
                             f"{type(value).__name__}")
    elif not (value is None or isinstance(value, (bool, str, os.PathLike)) or hasattr(value, "_native")):
        raise ValueError("prior (filter_prior) must be True, False, None, a path or a nefsac.CorrespondencePrior, "
                         f"got {type(value).__name__}")
