"""Results of the estimators."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Dict, Optional

import numpy as np

if TYPE_CHECKING:
    from .pose import RelativePose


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
        message: a sentence for a user where the reason needs one (e.g. 'degenerate_input' on points that look
            like normalized coordinates: what was expected instead), else empty.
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
    message: str = field(default="", compare=False)

    def __repr__(self) -> str:
        return _repr(self)


@dataclass(frozen=True)
class FundamentalResult:
    """Result of :func:`nefsac.estimate_fundamental`.

    Attributes:
        F: (3, 3) fundamental matrix in pixels, rank 2, unit Frobenius norm (x2^T F x1 = 0).
        inliers: (n,) bool, Sampson error under the threshold and the oriented epipolar constraint
            ((e' x x2) . (F x1) of the sign most inliers share; Chum, Werner, Matas 2004), scored so too.
        num_inliers, success, reason, stats, message: as in :class:`EssentialResult`.

    The result keeps the correspondences it was estimated from (the validated float64 arrays, not shown in its
    repr nor compared), so that :meth:`relative_pose` needs only the intrinsics.
    """

    F: np.ndarray
    inliers: np.ndarray
    num_inliers: int
    success: bool
    reason: str
    cost: float
    stats: Dict[str, Any]
    _x1: Optional[np.ndarray] = field(default=None, repr=False, compare=False)
    _x2: Optional[np.ndarray] = field(default=None, repr=False, compare=False)
    message: str = field(default="", compare=False)

    def __repr__(self) -> str:
        return _repr(self)

    def relative_pose(self, K1: Any, K2: Any, x1: Any = None, x2: Any = None) -> "RelativePose":
        """The relative pose of the cameras from F and their intrinsics, by nefsac's native cheirality test.

        E = K2^T F K1; its four decompositions are tested on the inliers, normalized by K1 and K2, and the pose
        with the most inliers triangulated in front of both cameras is kept (no OpenCV). The conventions are
        :class:`EssentialResult`'s: x2 = R x1 + t, ``t`` of unit norm.

        Args:
            K1, K2: (3, 3) intrinsics of the two cameras, in pixels (last row [0, 0, 1]; a transposed K is refused).
            x1, x2: the (n, 2) pixel correspondences; by default those the result was estimated from (give them
                when the result was built by hand, or to use other coordinates of the same n points).

        Returns:
            :class:`nefsac.pose.RelativePose`, a named tuple ``(R, t, num_in_front, in_front)``: R (3, 3), t (3,),
            the number of inliers in front of both cameras and the (n,) bool mask of them (a subset of
            ``inliers``). ``R, t, *_ = result.relative_pose(K1, K2)`` unpacks the pose.

        Raises:
            ValueError: the estimate failed (``success`` False: no model to decompose), no inlier is in front of
                both cameras under any decomposition (wrong intrinsics?), or bad K or points (naming them).
        """
        from .pose import pose_from_fundamental  # noqa: PLC0415
        if not self.success:
            raise ValueError(f"relative_pose: the estimate failed (reason={self.reason!r}), there is no F to "
                             f"decompose; check result.success first")
        if (x1 is None) != (x2 is None):
            raise ValueError("relative_pose: give both x1 and x2, or neither (the estimate's own points)")
        if x1 is None:
            if self._x1 is None or self._x2 is None:
                raise ValueError("relative_pose: this result does not hold its correspondences; pass x1 and x2 "
                                 "(the pixel points it was estimated from)")
            x1, x2 = self._x1, self._x2
        n = self.inliers.shape[0]
        for name, x in (("x1", x1), ("x2", x2)):
            if np.shape(x)[:1] != (n,):
                raise ValueError(f"relative_pose: {name} must hold the estimate's {n} correspondences (one per "
                                 f"entry of inliers), got shape {np.shape(x)}")
        pose = pose_from_fundamental(self.F, x1, x2, K1, K2, mask=self.inliers)
        if pose.num_in_front == 0:
            raise ValueError("relative_pose: no decomposition of E = K2^T F K1 puts any inlier in front of both "
                             "cameras (are K1 and K2 the cameras of x1 and x2?)")
        return pose


@dataclass(frozen=True)
class HomographyResult:
    """Result of :func:`nefsac.estimate_homography`.

    Attributes:
        H: (3, 3) homography in pixels, x2 ~ H x1, scaled to H[2, 2] = 1 (unit Frobenius norm where H[2, 2] ~ 0).
        inliers: (n,) bool: transfer error |x2 - H x1| in pixels under the threshold, against the returned H.
        num_inliers, success, reason, cost, stats: as in :class:`EssentialResult` (stats: iterations,
            models_evaluated, samples_rejected, models_rejected, sprt_rejections, lo_runs, points_verified,
            inlier_ratio, sampler, refine_threshold and the seconds_* of the loop's stages).
    """

    H: np.ndarray
    inliers: np.ndarray
    num_inliers: int
    success: bool
    reason: str
    cost: float
    stats: Dict[str, Any]

    def __repr__(self) -> str:
        return _repr(self)


def _homography_from_native(d: Dict[str, Any]) -> HomographyResult:
    ok = bool(d["success"])
    inl = np.asarray(d["inliers"], bool)
    return HomographyResult(H=np.asarray(d["model"]), inliers=inl if ok else np.zeros_like(inl),
                            num_inliers=int(d["num_inliers"]) if ok else 0, success=ok, reason=str(d["reason"]),
                            cost=float(d["cost"]), stats=dict(d["stats"]))


def _repr(r) -> str:
    """One line: success, reason, inliers, iterations and milliseconds (the arrays are left out)."""
    return (f"{type(r).__name__}(success={r.success}, reason={r.reason!r}, num_inliers={r.num_inliers}/"
            f"{r.inliers.size}, iterations={r.stats.get('iterations')}, "
            f"ms={1e3 * r.stats.get('seconds_total', 0.0):.2f}"
            + (f", message={r.message!r})" if getattr(r, "message", "") else ")"))


def _essential_from_native(d: Dict[str, Any]) -> EssentialResult:
    return EssentialResult(E=d["model"], R=d["R"], t=d["t"], F=d["F"], inliers=d["inliers"],
                           num_inliers=int(d["num_inliers"]), success=bool(d["success"]), reason=str(d["reason"]),
                           cost=float(d["cost"]), stats=dict(d["stats"]))


def _fundamental_from_native(d: Dict[str, Any], x1: Optional[np.ndarray] = None,
                             x2: Optional[np.ndarray] = None) -> FundamentalResult:
    """The result of the core's dict; x1, x2 the validated points it was estimated from (kept for relative_pose)."""
    return FundamentalResult(F=d["model"], inliers=d["inliers"], num_inliers=int(d["num_inliers"]),
                             success=bool(d["success"]), reason=str(d["reason"]), cost=float(d["cost"]),
                             stats=dict(d["stats"]), _x1=x1, _x2=x2)
