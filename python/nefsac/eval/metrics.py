"""Relative-pose error metrics and AUC (the SuperGlue / LoFTR evaluation protocol).

* rotation error: angle of R_est^T R_gt, degrees;
* translation error: angle between t_est and t_gt, degrees, sign-agnostic (min(a, 180 - a)), because an
  essential matrix fixes t only up to scale and sign conventions differ between estimators;
* pose error: max of both; a failed estimate (None) counts as +inf;
* AUC@T: integral of the recall curve (fraction of pairs with error <= e) for e in [0, T], divided by T,
  with the curve a step function through the sorted errors (trapezoidal between them, as in SuperGlue).
"""
from __future__ import annotations

from typing import Dict, Iterable, Mapping, Optional, Sequence

import numpy as np

__all__ = ["rotation_error_deg", "translation_error_deg", "pose_error_deg", "pose_auc", "summarize",
           "DEFAULT_THRESHOLDS"]

DEFAULT_THRESHOLDS = (5.0, 10.0, 20.0)


def rotation_error_deg(R_est: Optional[np.ndarray], R_gt: np.ndarray) -> float:
    if R_est is None:
        return float("inf")
    R_est = np.asarray(R_est, dtype=np.float64)
    if not np.all(np.isfinite(R_est)):
        return float("inf")
    c = (np.trace(R_est.T @ np.asarray(R_gt, dtype=np.float64)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def translation_error_deg(t_est: Optional[np.ndarray], t_gt: np.ndarray, eps: float = 1e-12) -> float:
    """Sign-agnostic angle between translation directions (inf when t_est is missing or zero; nan when t_gt is
    zero, i.e. the direction is undefined)."""
    t_gt = np.asarray(t_gt, dtype=np.float64).reshape(3)
    ng = np.linalg.norm(t_gt)
    if ng < eps:
        return float("nan")
    if t_est is None:
        return float("inf")
    t_est = np.asarray(t_est, dtype=np.float64).reshape(3)
    ne = np.linalg.norm(t_est)
    if not np.isfinite(ne) or ne < eps:
        return float("inf")
    c = abs(float(t_est @ t_gt)) / (ne * ng)
    return float(np.degrees(np.arccos(np.clip(c, 0.0, 1.0))))


def pose_error_deg(R_est, t_est, R_gt, t_gt) -> float:
    """max(rotation error, translation error); a nan translation error (t_gt = 0) is ignored."""
    er = rotation_error_deg(R_est, R_gt)
    et = translation_error_deg(t_est, t_gt)
    return er if np.isnan(et) else max(er, et)


def pose_auc(errors: Iterable[float], thresholds: Sequence[float] = DEFAULT_THRESHOLDS) -> list:
    """AUC of the recall-vs-error curve up to each threshold, in [0, 1] (failures: pass inf)."""
    e = np.asarray(list(errors), dtype=np.float64)
    e = np.where(np.isnan(e), np.inf, e)
    n = len(e)
    if n == 0:
        return [0.0 for _ in thresholds]
    e = np.sort(e)
    recall = np.arange(1, n + 1, dtype=np.float64) / n
    e = np.concatenate([[0.0], e])
    recall = np.concatenate([[0.0], recall])
    out = []
    for T in thresholds:
        last = int(np.searchsorted(e, T, side="right"))     # points with error <= T (including the origin)
        x = np.concatenate([e[:last], [T]])
        y = np.concatenate([recall[:last], [recall[last - 1]]])
        out.append(float(np.sum((x[1:] - x[:-1]) * (y[1:] + y[:-1]) / 2.0) / T))
    return out


def _finite(a):
    a = np.asarray(a, dtype=np.float64)
    return a[np.isfinite(a)]


def summarize(records: Sequence[Mapping], thresholds: Sequence[float] = DEFAULT_THRESHOLDS) -> Dict[str, float]:
    """Aggregate per-pair records with keys R_err, t_err (degrees; inf = failure) and optionally seconds,
    models, iterations.

    Returns AUC@T (in percent, keys ``auc@5`` ...), median/mean errors (medians include failures as inf; means
    over finite values), median/mean milliseconds, mean models and the failure rate."""
    R_err = np.array([r.get("R_err", np.inf) for r in records], dtype=np.float64)
    t_err = np.array([r.get("t_err", np.inf) for r in records], dtype=np.float64)
    pose = np.where(np.isnan(t_err), R_err, np.fmax(R_err, np.nan_to_num(t_err, nan=-np.inf)))
    out: Dict[str, float] = {"n": float(len(records))}
    for T, a in zip(thresholds, pose_auc(pose, thresholds)):
        out[f"auc@{T:g}"] = 100.0 * a
    for name, arr in (("R", R_err), ("t", t_err), ("pose", pose)):
        valid = arr[~np.isnan(arr)]
        out[f"median_{name}_err"] = float(np.median(valid)) if len(valid) else float("nan")
        fin = _finite(arr)
        out[f"mean_{name}_err"] = float(np.mean(fin)) if len(fin) else float("nan")
    out["failure_rate"] = float(np.mean(~np.isfinite(pose))) if len(pose) else float("nan")
    for key, scale, label in (("seconds", 1000.0, "ms"), ("models", 1.0, "models"),
                              ("iterations", 1.0, "iterations")):
        vals = [r.get(key) for r in records if r.get(key) is not None]
        vals = _finite(vals) * scale if vals else np.zeros(0)
        out[f"median_{label}"] = float(np.median(vals)) if len(vals) else float("nan")
        out[f"mean_{label}"] = float(np.mean(vals)) if len(vals) else float("nan")
    return out
