"""Results of the estimators."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Optional

import numpy as np


@dataclass(frozen=True)
class EssentialResult:
    """Result of :func:`nefsac.estimate_essential`.

    Attributes:
        E: (3, 3) essential matrix in normalized coordinates, unit Frobenius norm (x2n^T E x1n = 0).
        R, t: the relative pose x2 = R x1 + t chosen by cheirality on the inliers; ``t`` has unit norm.
        F: the model as a fundamental matrix in pixels (K2^-T E K1^-1, unit norm).
        inliers: (n,) bool, against the returned model: Sampson error under the threshold and the point in
            front of both cameras of (R, t) where its rays part by more than 4x the threshold as an angle (as
            PoseLib scores; the scoring counts a point behind a camera as an outlier).
        num_inliers: ``inliers.sum()``.
        success: whether a model was found; when False, ``reason`` says why, the mask is all False and
            ``num_inliers`` 0 (no point is reported as an inlier of a refused model; E, R, t, F and ``cost``
            are those of the best model the run found, if any, for diagnosis only).
        reason: 'converged', 'max_iterations', 'too_few_points', 'degenerate_input', 'no_model' or 'no_motion'.
        stats: iterations, models_evaluated, samples_rejected, models_rejected, sprt_rejections,
            points_verified (point residuals computed verifying the loop's hypotheses), lo_runs, samples_scored
            (drawn into the filter's batches and ranked), samples_network (of those, scored by the network itself:
            about ``filter_cascade`` of them with the prior cascade), filter_batches, filter_guided_batches (of
            those, drawn from the correspondences' votes), samples_filtered (examined samples that came from the filter's batches), filter_hits (of those, the
            all-inlier ones for the loop's best model, which termination counts; a guided one weighted 0.5 for E),
            filter_precision (NeFSAC), sampler, inlier_ratio, refine_threshold (pixels: the threshold of the final
            polish and refinement, see ``refine_noise_sigmas``) and seconds per stage (seconds_total, _sampling,
            _solver, _scoring, _lo, _refine, _filter).
    """

    E: np.ndarray
    R: np.ndarray
    t: np.ndarray
    F: np.ndarray
    inliers: np.ndarray
    num_inliers: int
    success: bool
    reason: str
    cost: float
    stats: Dict[str, Any]

    def __repr__(self) -> str:
        return _repr(self)


@dataclass(frozen=True)
class FundamentalResult:
    """Result of :func:`nefsac.estimate_fundamental`.

    Attributes:
        F: (3, 3) fundamental matrix in pixels, rank 2, unit Frobenius norm (x2^T F x1 = 0).
        inliers: (n,) bool, Sampson error under the threshold and the oriented epipolar constraint
            ((e' x x2) . (F x1) of the sign most inliers share; Chum, Werner, Matas 2004), scored so too.
        num_inliers, success, reason, stats: as in :class:`EssentialResult`.
    """

    F: np.ndarray
    inliers: np.ndarray
    num_inliers: int
    success: bool
    reason: str
    cost: float
    stats: Dict[str, Any]

    def __repr__(self) -> str:
        return _repr(self)


def _repr(r) -> str:
    """One line: success, reason, inliers, iterations and milliseconds (the arrays are left out)."""
    return (f"{type(r).__name__}(success={r.success}, reason={r.reason!r}, num_inliers={r.num_inliers}/"
            f"{r.inliers.size}, iterations={r.stats.get('iterations')}, "
            f"ms={1e3 * r.stats.get('seconds_total', 0.0):.2f})")


def _essential_from_native(d: Dict[str, Any]) -> EssentialResult:
    return EssentialResult(E=d["model"], R=d["R"], t=d["t"], F=d["F"], inliers=d["inliers"],
                           num_inliers=int(d["num_inliers"]), success=bool(d["success"]), reason=str(d["reason"]),
                           cost=float(d["cost"]), stats=dict(d["stats"]))


def _fundamental_from_native(d: Dict[str, Any]) -> FundamentalResult:
    return FundamentalResult(F=d["model"], inliers=d["inliers"], num_inliers=int(d["num_inliers"]),
                             success=bool(d["success"]), reason=str(d["reason"]), cost=float(d["cost"]),
                             stats=dict(d["stats"]))
