"""Typed options of the robust estimator.

`RansacOptions` mirrors the native options: ``nefsac::RansacOptions`` (the loop) and ``nefsac::FilterOptions``
(the filter's rankers), whose field tables (``_core._option_fields()``: names, kinds, defaults, ranges, choices)
are the one list of the options. The dataclass declares the same fields with the same defaults (the flat keywords;
tests/test_options_table.py fails where they disagree) plus the Python-only ``filter`` and ``filter_prior``, and its
check() takes every range and choice from the native tables. It takes keywords only, rejects unknown keys (with the
nearest names), validates every value (``ValueError`` naming the option) and converts to the dict the native core
reads.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import os
from dataclasses import dataclass
from typing import Any, Dict, List, Optional

from . import _core

# The native field tables (cpp/include/nefsac/robust/options.hpp, estimators/filter_options.hpp), in order.
_NATIVE_FIELDS: List[Dict[str, Any]] = list(_core._option_fields())
# Options of the Python layer only: the filter and prior models (given to the core beside the options).
_PYTHON_ONLY = ("filter", "filter_prior", "significance")
MAX_FILTER_BATCH = int(next(f["hi"] for f in _NATIVE_FIELDS if f["name"] == "filter_batch"))  # kMaxFilterBatch
_INT_MAX = {"int": 2**31 - 1, "int64": 2**63 - 1, "uint64": 2**64 - 1}


def _unknown(keys, names) -> str:
    """The unknown-option message, with the nearest valid names."""
    hints = []
    for k in keys:
        near = difflib.get_close_matches(str(k), sorted(names), n=3, cutoff=0.6)
        if near:
            hints.append(f"{k!r}: did you mean {', '.join(repr(n) for n in near)}?")
    hint = f" ({'; '.join(hints)})" if hints else ""
    return f"unknown option(s) {sorted(keys)}{hint}; valid options: {sorted(names)}"


@dataclass(repr=True, eq=True)
class RansacOptions:
    """Options of :func:`nefsac.estimate_essential` and :func:`nefsac.estimate_fundamental`.

    Attributes (units in brackets; defaults are the configuration the benchmarks use):
        threshold: inlier threshold on the Sampson error [pixels]. Default 1.0.
        confidence: probability of having drawn an all-inlier sample when the run stops, in (0, 1). Default 0.999.
        min_iterations: minimal samples examined before termination may stop [samples]. Default 50.
        max_iterations: hard cap on minimal samples examined [samples]. Default 10000.
        seed: seed of the call's random number generator; same inputs and seed give bit-identical results.
        sampler: 'auto' (the default: 'uniform' where a filter is in use, 'prosac' without one), 'prosac' (draws
            in decreasing ``quality``; without a quality the uniform sampler is used and ``stats['sampler']`` says
            so) or 'uniform'. On hard pairs the filter ranks better samples than the match quality orders: under
            PROSAC the adaptive rule keeps the filter off, and a filtered uniform base scored up to 20 AUC@10
            points higher on the hard validation sets (docs/accuracy.md). Default 'auto'.
        score: 'msac' (truncated quadratic) or 'magsac++' (marginalized over the noise scale, threshold =
            the largest residual an inlier may have). Default 'msac'.
        sprt: SPRT verification of hypotheses (early rejection of bad models). Default True.
        local_optimization: 'none', 'lo' (LO-RANSAC: inner non-minimal sampling + iteratively reweighted least
            squares) or 'lo+refine' (LO followed by a few Levenberg-Marquardt steps). Default 'lo+refine'.
        lo_iterations: inner RANSAC iterations per LO run. Default 10.
        lo_sample_size: inner sample size (0: 7 x the minimal sample, capped at half the inliers). Default 0.
        lo_irls_iterations: reweighted least-squares steps with a shrinking threshold. Default 3.
        lo_rounds: an LO run is repeated from its own result while that lowers the cost, at most this many
            rounds. With the final polish (``final_lo_rounds``) on, more rounds add about 1 ms for a mixed result
            (bench/results/estimators_E_polish.md). Default 1.
        lo_threshold_multiplier: the IRLS threshold starts at this multiple of ``threshold``. Default 3.0.
        final_lo_rounds: final polish, after the sampling loop and before the final refinement: rounds of
            ``final_lo_iterations`` inner-LO fits (random ``lo_sample_size`` subsets of the best model's inliers,
            each kept when it lowers the cost), repeated while a round lowers the cost, at most this many; 0: off.
            Needs ``local_optimization`` other than 'none'. Forward motion and F gain most (README, "Benchmarks";
            bench/results/estimators_{E,F}_polish.md). Default 4.
        final_lo_iterations: inner-LO fits per polish round. Default 20.
        final_refinement: nonlinear refinement on the final inliers (E on (R, t), F keeping rank 2). Default True.
        refine_iterations: Levenberg-Marquardt iterations of the final refinement. Default 20.
        refine_threshold_multiplier: the final refinement fits the points within this multiple of
            ``threshold`` with a robust (Cauchy) loss, which avoids the bias of truncating at the threshold.
            Default 2.0.
        refine_noise_sigmas: with score 'msac', the final polish and the final refinement run at
            min(threshold, refine_noise_sigmas x the inliers' noise scale) [pixels], the scale read from the loop's
            best model (median inlier Sampson error / 0.6745), at least threshold / 4; 0 runs them at ``threshold``.
            ``threshold`` bounds an inlier's residual and is usually a few times the actual noise: at the noise's
            own scale the polish and the refinement see the inliers' core, not the band's edge (F on Strecha:
            AUC@10 95.0 -> 98.2; README, "Benchmarks"). Where the noise fills the band it changes nothing. The
            returned inliers and cost are at ``threshold`` either way; ``stats['refine_threshold']`` gives the
            threshold used. Default 2.5.
        degensac: fundamental matrix only: DEGENSAC dominant-plane test and plane-and-parallax. Default True.
        prosac_growth_max_samples: PROSAC's T_N [samples]. Default 200000.
        sprt_delta, sprt_epsilon: initial SPRT estimates of the bad-model support rate and of the inlier ratio
            (both adapted during the run; epsilon only grows, to the best model's inlier ratio, so it must not
            start above the inlier ratio of the models to keep). Defaults 0.05 and 0.05.
        sprt_time_model: cost of a hypothesis in point verifications (SPRT's t_M). Default 200.
        filter: NeFSAC sample filter: 'auto' (the default: the shipped model of the camera's domain, 'driving'
            for a wide image, width at least twice the height, as vehicle cameras have, else 'photo';
            ``stats['filter_model']`` says which; with ``sampler='auto'`` it runs as the two-stage default pipeline:
            the plain estimator first, and where its model holds under half the correspondences or it did not
            converge, the filtered uniform run too, the result of lower cost returned, ``stats['pipeline']`` saying
            which: 'plain', 'plain-kept' or 'filtered'), None (the plain estimator, PROSAC by default), a shipped
            model name ('driving', 'photo': the distilled ``<problem>_<domain>_fast`` model where one ships, else
            ``<problem>_<domain>``; or a full name such as 'E_driving'), a path, or a :class:`nefsac.SampleFilter`.
            A string is a path when it contains a '/' or ends with .npz / .pt / .pth; any other string is a
            shipped name, looked up inside the package only (docs/hardening.md). In the default adaptive mode the
            filter runs only where it pays. Default 'auto'.
        significance: a-contrario test of the returned model (:mod:`nefsac.significance`): the log10 of its
            number of false alarms, the expected count of models that random matches would support as well, must
            be below this bound, else ``success=False, reason='not_significant'`` (the model and mask are kept).
            ``stats['log10_nfa']`` gives the value on every successful result. None: no test. Default 0.0
            (NFA < 1).
        filter_batch: N, samples drawn and scored per batch [samples], at most 1,048,576 (2**20); the batch
            buffers are sized by the batches actually drawn (the adaptive mode's are often far smaller). Default
            10000.
        filter_keep: k, best-scored samples of a batch examined in order [samples]. Default 500.
        filter_mode: 'fixed' (always N, k) or 'adaptive' (N, k chosen from the run; skips the filter where it
            cannot pay). Default 'adaptive'.
        filter_guided: adaptive mode with uniform sampling: draw half of each batch after the first from
            per-correspondence weights that the filter's earlier rankings voted for (beyond the paper; see the
            README). False draws every batch from the base sampler. Default True.
        filter_costs: what the adaptive rule and its budget weigh: 'counted' (the run's work, counted, at fixed
            unit costs per sample drawn, solved, point verified and sample scored, calibrated on an AVX2 core:
            the same seed gives the same result on any load) or 'measured' (the clock: follows the machine, so a
            loaded or a differently fast machine may take another path). Default 'counted'.
        filter_precision: arithmetic of the network's bulk layer inside the estimator: 'fp32' (the default:
            the same scores, ranking and result on every CPU and kernel level), 'bf16' (bfloat16 inputs, float32
            sums, on the AMX tile unit or with AVX512-BF16's dot products; 1.3-3x faster scoring, log-scores within
            ~1e-3 relative, so the ranking and the adaptive rule's decisions may differ from fp32's; ValueError
            where the kernel level in use has neither) or 'auto' (bf16 where available, else fp32). A
            point-symmetric model always runs in fp32. Default 'fp32'.
        filter_cascade: the prior cascade (beyond the paper; on the guided batches, which ``filter_prior``
            weights: adaptive mode, the uniform base sampler, ``filter_guided``; F guides once a model is known, E
            while all-inlier samples are scarce): the share, in (0, 1], of each batch half that the network scores,
            after the correspondence prior has ranked the half's samples by the product of their points'
            probabilities; the rest rank below every scored sample. The network then costs about a tenth, and the
            prior's ranking adds to its own (README, "Benchmarks": F at inlier ratio 0.3 0.7-0.9x the time at the
            same AUC@10, far higher AUC@10 at 0.1). 1 scores every sample with the network. None: the filter model's recommendation (its
            metadata's ``cascade``; the shipped models give none), else 0.1 for F and 1 (off) for E, whose
            guided batches gained time but not accuracy reliably (a share of 0.25: 0.5-0.9x the time, AUC@10 at
            inlier ratio 0.1 +6 / 0 / -6 on photo / generic / driving scenes). PROSAC runs,
            the fixed mode (the paper's scheme) and runs without a prior are unaffected. Default None.
        filter_prior: correspondence prior of the guided batches (beyond the paper; :mod:`nefsac.prior`): a
            per-correspondence inlier classifier run once per call, when the first guided batch is drawn
            (~0.45-0.65 ms per 1,000 correspondences on an AVX2 core); its squared probabilities weight the guided
            half of every batch, the first included, on top of the votes, and the prior cascade ranks those
            batches by them (``filter_cascade``). True: the shipped prior of the problem (``prior_E`` / ``prior_F``);
            False or None: the votes alone; a path or a :class:`nefsac.CorrespondencePrior`.
            Only used with a filter, ``filter_guided``, adaptive mode and the uniform base sampler. Default True.
    """

    threshold: float = 1.0
    confidence: float = 0.999
    min_iterations: int = 50
    max_iterations: int = 10000
    seed: int = 0
    sampler: str = "auto"
    score: str = "msac"
    sprt: bool = True
    local_optimization: str = "lo+refine"
    lo_iterations: int = 10
    lo_sample_size: int = 0
    lo_irls_iterations: int = 3
    lo_rounds: int = 1
    lo_threshold_multiplier: float = 3.0
    final_lo_rounds: int = 4
    final_lo_iterations: int = 20
    final_refinement: bool = True
    refine_iterations: int = 20
    refine_threshold_multiplier: float = 2.0
    refine_noise_sigmas: float = 2.5
    degensac: bool = True
    prosac_growth_max_samples: int = 200000
    sprt_delta: float = 0.05
    sprt_epsilon: float = 0.05
    sprt_time_model: float = 200.0
    filter: Any = "auto"
    filter_batch: int = 10000
    filter_keep: int = 500
    filter_mode: str = "adaptive"
    filter_guided: bool = True
    filter_costs: str = "counted"
    filter_precision: str = "fp32"
    filter_cascade: Optional[float] = None
    filter_prior: Any = True
    significance: Optional[float] = 0.0

    def __init__(self, **kwargs: Any) -> None:  # keyword-only, strict keys
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(kwargs) - names, key=str)
        if unknown:
            raise ValueError(_unknown(unknown, names))
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, kwargs.get(f.name, f.default))
        self.check()

    def __setattr__(self, name: str, value: Any) -> None:
        """Assignment is validated as construction is: an invalid value raises ValueError naming the option and
        leaves the options unchanged."""
        names = {f.name for f in dataclasses.fields(self)}
        if name not in names:
            raise ValueError(_unknown([name], names).replace("unknown option(s)", "unknown option", 1))
        old = getattr(self, name)
        object.__setattr__(self, name, value)
        try:
            self.check()
        except ValueError:
            object.__setattr__(self, name, old)
            raise

    def replace(self, **overrides: Any) -> "RansacOptions":
        """A copy with some options changed (strict keys)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - set(d), key=str)
        if unknown:
            raise ValueError(_unknown(unknown, d))
        d.update(overrides)
        return RansacOptions(**d)

    def to_dict(self) -> Dict[str, Any]:
        """All options as a plain dict (``filter`` as given)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def check(self) -> None:
        """Raises ValueError naming the first invalid option."""
        def num(name: str, lo: Optional[float] = None, hi: Optional[float] = None, lo_open=True, hi_open=True):
            v = getattr(self, name)
            if type(v).__module__ == "numpy" and hasattr(v, "dtype") and getattr(v, "ndim", 1) == 0 \
                    and v.dtype.kind in "iuf":  # numpy scalars (np.float32(1.5), np.int64(2)) are numbers too
                v = float(v)
                object.__setattr__(self, name, v)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"{name} must be a number, got {type(v).__name__}")
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v}")
            if lo is not None and (v <= lo if lo_open else v < lo):
                raise ValueError(f"{name} must be {'>' if lo_open else '>='} {lo}, got {v}")
            if hi is not None and (v >= hi if hi_open else v > hi):
                raise ValueError(f"{name} must be {'<' if hi_open else '<='} {hi}, got {v}")

        def integer(name: str, lo: int, hi: int = 2**31 - 1):  # hi: the native field is a C int (int64: 2**63 - 1)
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                try:
                    import numpy as np
                    if isinstance(v, np.integer):
                        object.__setattr__(self, name, int(v))
                        v = int(v)
                    else:
                        raise TypeError
                except TypeError:
                    raise ValueError(f"{name} must be an integer, got {type(v).__name__}") from None
            if v < lo:
                raise ValueError(f"{name} must be >= {lo}, got {v}")
            if hi is not None and v > hi:
                raise ValueError(f"{name} must be <= {hi}, got {v}")

        def choice(name: str, values):
            v = getattr(self, name)
            if not isinstance(v, str) or v not in values:
                raise ValueError(f"{name} must be one of {list(values)}, got {v!r}")

        def boolean(name: str):
            v = getattr(self, name)
            if type(v).__name__ == "bool" and type(v).__module__ == "numpy":  # np.bool_ (np.True_)
                v = bool(v)
                object.__setattr__(self, name, v)
            if not isinstance(v, bool):
                raise ValueError(f"{name} must be a bool, got {type(v).__name__}")

        # Every native field by its table's kind and range (the cascade apart: None is its default here).
        for nf in _NATIVE_FIELDS:
            name, kind = nf["name"], nf["kind"]
            if name == "filter_cascade":
                if self.filter_cascade is not None:
                    num("filter_cascade", 0.0, nf["hi"], hi_open=nf["hi_open"])
            elif kind == "float":
                num(name, nf["lo"], nf["hi"] if math.isfinite(nf["hi"]) else None, nf["lo_open"], nf["hi_open"])
            elif kind in _INT_MAX:
                hi = _INT_MAX[kind] if not math.isfinite(nf["hi"]) else int(nf["hi"])
                integer(name, int(nf["lo"]), None if kind == "uint64" else hi)
                if kind == "uint64" and getattr(self, name) > hi:
                    raise ValueError(f"{name} must be < 2**64")
            elif kind == "bool":
                boolean(name)
            else:
                choice(name, nf["choices"])
            if name == "max_iterations" and self.min_iterations > self.max_iterations:
                raise ValueError("min_iterations must be <= max_iterations")
            if name == "filter_keep" and self.filter_keep > self.filter_batch:
                raise ValueError("filter_keep must be <= filter_batch")
        f = self.filter
        if f is not None and (not isinstance(f, (str, os.PathLike)) and not hasattr(f, "_native")
                              or type(f).__name__ == "CorrespondencePrior"):
            raise ValueError("filter must be None, 'auto', a model name, a path or a nefsac.SampleFilter, got "
                             f"{type(f).__name__}")
        if self.significance is not None:
            num("significance", -1e300, 1e300)
        pr = self.filter_prior
        if not (pr is None or isinstance(pr, (bool, str, os.PathLike)) or hasattr(pr, "_native")):
            raise ValueError("filter_prior must be True, False, None, a path or a nefsac.CorrespondencePrior")

    def _native(self) -> Dict[str, Any]:
        d = self.to_dict()
        for k in _PYTHON_ONLY:
            d.pop(k)
        if d["filter_cascade"] is None:
            d["filter_cascade"] = 0.0  # native: the model's recommendation
        return d
