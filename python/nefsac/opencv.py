"""OpenCV-compatible drop-ins: ``from nefsac import opencv as cv2`` in two-view pose code.

:func:`findEssentialMat`, :func:`recoverPose` and :func:`findFundamentalMat` take OpenCV's arguments (names,
order, defaults and overloads) and return OpenCV's types: ``(E, mask)`` with E a (3, 3) float64 array and mask an
(n, 1) uint8 array of 0/1; ``(retval, R, t, mask)`` with t of shape (3, 1) and unit norm. The robust estimation is
nefsac's (:func:`nefsac.estimate_essential` / :func:`nefsac.estimate_fundamental`); OpenCV is not imported.
:func:`estimate_relative_pose` is a PoseLib-style entry point taking camera dicts.

OpenCV's method constants are re-exported with OpenCV's values (``RANSAC`` = 8, ``USAC_MAGSAC`` = 38, ...) and
mapped to nefsac options (docs/opencv.md has the table):

* RANSAC, FM_RANSAC, USAC_DEFAULT, USAC_PARALLEL, USAC_ACCURATE, USAC_FM_8PTS, RHO: the defaults (MSAC score,
  SPRT, LO-RANSAC, the final polish and LM refinement);
* USAC_FAST: ``local_optimization='lo'``, ``final_lo_rounds=0`` (no polish, no LM refinement);
* USAC_MAGSAC: ``score='magsac++'`` (the threshold is the largest residual an inlier may have);
* LMEDS, FM_LMEDS: ``score='magsac++'`` (nefsac has no least-median score; MAGSAC++ is as insensitive to the
  threshold, which is used);
* USAC_PROSAC: ``sampler='prosac'`` with the points' order as their quality (OpenCV's contract: sorted best first);
* FM_8POINT (F): Hartley's normalized 8-point on all points, in numpy, mask all ones (no RANSAC);
* FM_7POINT (F) on exactly 7 points: the 7-point solver, its 1-3 solutions stacked (3k, 3); on more points the
  robust estimator (DEGENSAC with the 7-point minimal solver).

``prob`` / ``confidence`` is nefsac's ``confidence``, ``maxIters`` its ``max_iterations`` (OpenCV's default 1000 is
kept), ``threshold`` / ``ransacReprojThreshold`` its ``threshold`` in pixels. Any further nefsac option can be
passed by keyword (``findEssentialMat(p1, p2, K, filter='driving', seed=3)``).
"""
from __future__ import annotations

import math
from typing import Any, Dict, Optional, Tuple

import numpy as np

from ._api import _intrinsics, estimate_essential, estimate_fundamental

__all__ = [
    "findEssentialMat", "recoverPose", "findFundamentalMat", "decomposeEssentialMat", "estimate_relative_pose",
    "CameraPose",
    "RANSAC", "LMEDS", "RHO", "USAC_DEFAULT", "USAC_PARALLEL", "USAC_FM_8PTS", "USAC_FAST", "USAC_ACCURATE",
    "USAC_PROSAC", "USAC_MAGSAC", "FM_7POINT", "FM_8POINT", "FM_LMEDS", "FM_RANSAC",
]

# OpenCV's values (calib3d.hpp)
LMEDS = 4
RANSAC = 8
RHO = 16
USAC_DEFAULT = 32
USAC_PARALLEL = 33
USAC_FM_8PTS = 34
USAC_FAST = 35
USAC_ACCURATE = 36
USAC_PROSAC = 37
USAC_MAGSAC = 38
FM_7POINT = 1
FM_8POINT = 2
FM_LMEDS = 4
FM_RANSAC = 8

_ROBUST = {RANSAC, LMEDS, RHO, USAC_DEFAULT, USAC_PARALLEL, USAC_FM_8PTS, USAC_FAST, USAC_ACCURATE, USAC_PROSAC,
           USAC_MAGSAC}
_NAMES = {1: "FM_7POINT", 2: "FM_8POINT", 4: "LMEDS", 8: "RANSAC", 16: "RHO", 32: "USAC_DEFAULT",
          33: "USAC_PARALLEL", 34: "USAC_FM_8PTS", 35: "USAC_FAST", 36: "USAC_ACCURATE", 37: "USAC_PROSAC",
          38: "USAC_MAGSAC"}


# --------------------------------------------------------------------------- argument checks
def _pts(name: str, x: Any) -> np.ndarray:
    """(n, 2) float64 from cv2's point layouts: (n, 2), (n, 1, 2) or (1, n, 2); float or integer."""
    if x is None:
        raise ValueError(f"{name} is required: an (n, 2) or (n, 1, 2) array of pixel coordinates")
    try:
        a = np.asarray(x)
    except Exception as e:  # ragged lists
        raise ValueError(f"{name} must be an (n, 2) or (n, 1, 2) array of pixel coordinates: {e}") from None
    if a.dtype == object or a.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be a real array (float32, float64 or integer), got dtype {a.dtype}")
    if a.ndim == 3 and a.shape[2] == 2 and (a.shape[1] == 1 or a.shape[0] == 1):
        a = a.reshape(-1, 2)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2), (n, 1, 2) or (1, n, 2), got {a.shape}")
    a = np.ascontiguousarray(a, dtype=np.float64)
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or inf")
    return a


def _pts_pair(points1: Any, points2: Any) -> Tuple[np.ndarray, np.ndarray]:
    a, b = _pts("points1", points1), _pts("points2", points2)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"points1 and points2 must have the same length, got {a.shape[0]} and {b.shape[0]}")
    return a, b


def _K(name: str, K: Any) -> np.ndarray:
    """A camera matrix: (3, 3), finite, invertible, last row (0, 0, k > 0) (a transposed K is refused)."""
    k = _intrinsics(name, K)  # the estimators' own check, which refuses a transposed K
    return k / k[2, 2]


def _focal_K(focal: Any, pp: Any) -> np.ndarray:
    try:
        f = float(focal)
    except Exception:
        raise ValueError(f"focal must be a number, got {focal!r}") from None
    if not math.isfinite(f) or f <= 0:
        raise ValueError(f"focal must be positive and finite, got {focal!r}")
    try:
        cx, cy = (float(v) for v in np.asarray(pp, dtype=np.float64).reshape(2))
    except Exception:
        raise ValueError(f"pp must be the principal point (x, y), got {pp!r}") from None
    if not (math.isfinite(cx) and math.isfinite(cy)):
        raise ValueError(f"pp must be finite, got {pp!r}")
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def _method(method: Any, allowed) -> int:
    if isinstance(method, bool) or not isinstance(method, (int, np.integer)):
        raise ValueError(f"method must be one of OpenCV's method constants, got {method!r}")
    m = int(method)
    if m not in allowed:
        names = ", ".join(_NAMES[v] for v in sorted(allowed))
        raise ValueError(f"method {m} is not supported here; expected one of {names}")
    return m


def _prob(name: str, p: Any) -> float:
    try:
        v = float(p)
    except Exception:
        raise ValueError(f"{name} must be a probability in (0, 1], got {p!r}") from None
    if not (0.0 < v <= 1.0):
        raise ValueError(f"{name} must be a probability in (0, 1], got {p!r}")
    return min(v, 1.0 - 1e-12)  # nefsac's confidence is open at 1


def _positive(name: str, v: Any) -> float:
    try:
        f = float(v)
    except Exception:
        raise ValueError(f"{name} must be a positive number of pixels, got {v!r}") from None
    if not math.isfinite(f) or f <= 0:
        raise ValueError(f"{name} must be a positive number of pixels, got {v!r}")
    return f


def _iters(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or int(v) < 1:
        raise ValueError(f"maxIters must be a positive integer, got {v!r}")
    return int(v)


def _options(method: int, prob: float, threshold: float, max_iters: int, n: int, extra: Dict[str, Any]):
    """nefsac options (and quality) of an OpenCV method constant."""
    o: Dict[str, Any] = {"confidence": prob, "threshold": threshold, "max_iterations": max_iters,
                         "min_iterations": min(50, max_iters)}
    quality = None
    if method in (LMEDS, USAC_MAGSAC):
        o["score"] = "magsac++"
    elif method == USAC_FAST:
        o.update(local_optimization="lo", final_lo_rounds=0)
    elif method == USAC_PROSAC:
        o["sampler"] = "prosac"
        quality = np.arange(n, 0, -1, dtype=np.float64)  # OpenCV's PROSAC: points sorted best first
    o.update(extra)
    return o, quality


def _mask_in(mask: Any, n: int) -> Optional[np.ndarray]:
    """An input mask as (n,) bool, None when absent or empty (as OpenCV treats an empty mask)."""
    if mask is None:
        return None
    try:
        m = np.asarray(mask)
    except Exception as e:
        raise ValueError(f"mask must be an array of n = {n} elements: {e}") from None
    if m.size == 0:
        return None
    if m.dtype == object or m.dtype.kind not in "biuf" or m.size != n:
        raise ValueError(f"mask must have n = {n} elements (shape (n, 1) uint8), got shape {m.shape} and "
                         f"dtype {m.dtype}")
    return m.reshape(n)


def _mask_out(values: np.ndarray, mask_arg: Any) -> np.ndarray:
    """The (n, 1) uint8 result mask; like OpenCV's output arrays, a writable C-contiguous (n, 1) uint8 array
    passed as ``mask`` receives the result in place and is returned."""
    out = np.ascontiguousarray(values, dtype=np.uint8).reshape(-1, 1)
    if isinstance(mask_arg, np.ndarray) and mask_arg.dtype == np.uint8 and mask_arg.shape == out.shape \
            and mask_arg.flags.writeable and mask_arg.flags.c_contiguous:
        mask_arg[...] = out
        return mask_arg
    return out


def _to_out(value: np.ndarray, arg: Any) -> np.ndarray:
    """Output arrays (R, t) given by the caller are filled in place when of the right shape and float64."""
    if isinstance(arg, np.ndarray) and arg.shape == value.shape and arg.dtype == np.float64 \
            and arg.flags.writeable:
        arg[...] = value
        return arg
    return value


# --------------------------------------------------------------------------- distortion
def _undistort(x: np.ndarray, K: np.ndarray, dist: Any, name: str) -> np.ndarray:
    """Pixels of the ideal pinhole camera K from distorted pixels (OpenCV's model: k1, k2, p1, p2[, k3[, k4, k5,
    k6]]; 12 or 14 coefficients only with zero thin-prism and tilt terms), by fixed-point iteration."""
    if dist is None:
        return x
    try:
        d = np.asarray(dist, dtype=np.float64).reshape(-1)
    except Exception:
        raise ValueError(f"{name} must be None or 4, 5, 8, 12 or 14 distortion coefficients") from None
    if d.size == 0 or not d.any():
        if not np.isfinite(d).all():
            raise ValueError(f"{name} contains NaN or inf")
        return x
    if d.size not in (4, 5, 8, 12, 14):
        raise ValueError(f"{name} must have 4, 5, 8, 12 or 14 coefficients, got {d.size}")
    if not np.isfinite(d).all():
        raise ValueError(f"{name} contains NaN or inf")
    if d.size > 8 and d[8:].any():
        raise ValueError(f"{name}: thin-prism and tilt coefficients (elements 8 and up) are not supported; "
                         f"undistort the points with cv2.undistortPoints(P=K) first")
    d = np.concatenate([d[:8], np.zeros(8 - min(d.size, 8))])
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    h = np.column_stack([x, np.ones(len(x))]) @ np.linalg.inv(K).T
    xd, yd = h[:, 0] / h[:, 2], h[:, 1] / h[:, 2]
    u, v = xd.copy(), yd.copy()
    for _ in range(20):
        r2 = u * u + v * v
        icdist = (1 + ((k6 * r2 + k5) * r2 + k4) * r2) / (1 + ((k3 * r2 + k2) * r2 + k1) * r2)
        du = 2 * p1 * u * v + p2 * (r2 + 2 * u * u)
        dv = p1 * (r2 + 2 * v * v) + 2 * p2 * u * v
        u, v = (xd - du) * icdist, (yd - dv) * icdist
    out = np.column_stack([u, v, np.ones(len(x))]) @ K.T
    return np.ascontiguousarray(out[:, :2])


# --------------------------------------------------------------------------- findEssentialMat
def _essential(a, b, K1, K2, method, prob, threshold, maxIters, extra):
    n = a.shape[0]
    if n < 5:
        return None, None  # as OpenCV
    m = _method(method, _ROBUST)
    opts, q = _options(m, _prob("prob", prob), _positive("threshold", threshold), _iters(maxIters), n, extra)
    r = estimate_essential(a, b, K1, K2, quality=q, **opts)
    if not r.success:
        return None, np.zeros((n, 1), np.uint8)
    return np.array(r.E, dtype=np.float64), r.inliers.astype(np.uint8).reshape(n, 1)


def findEssentialMat(points1: Any, points2: Any, *args: Any, **kwargs: Any):
    """Essential matrix from pixel correspondences, OpenCV's ``cv2.findEssentialMat``, estimated by nefsac.

    Overloads (as OpenCV's, chosen by the arguments given)::

        findEssentialMat(points1, points2, cameraMatrix, method=RANSAC, prob=0.999, threshold=1.0,
                         maxIters=1000, mask=None) -> (E, mask)
        findEssentialMat(points1, points2, focal=1.0, pp=(0, 0), method=RANSAC, prob=0.999, threshold=1.0,
                         maxIters=1000, mask=None) -> (E, mask)
        findEssentialMat(points1, points2, cameraMatrix1, distCoeffs1, cameraMatrix2, distCoeffs2,
                         method=RANSAC, prob=0.999, threshold=1.0, mask=None) -> (E, mask)

    Points are (n, 2), (n, 1, 2) or (1, n, 2), float32, float64 or integer; ``threshold`` is in pixels.
    Further keywords are nefsac options (:class:`nefsac.RansacOptions`: ``seed``, ``filter``, ...).

    Returns:
        ``(E, mask)``: E (3, 3) float64, unit Frobenius norm (as OpenCV's); mask (n, 1) uint8 of 0/1 (inliers
        of E, which in nefsac also pass cheirality). A writable (n, 1) uint8 ``mask`` argument is filled in place.

    Differences from OpenCV:
        * one E always, never OpenCV's stacked (3k, 3) solutions of a 5-point minimal set;
        * fewer than 5 points: ``(None, None)`` as OpenCV; where nefsac refuses a model (degenerate input:
          coincident points, no motion, no consistent model) it returns ``(None, all-zero mask)``, where OpenCV
          returns an arbitrary E or raises ``cv2.error``;
        * the two-camera overload uses K1 and K2 as given (OpenCV undistorts to normalized coordinates and
          scales the threshold); distortion: OpenCV's radial-tangential/rational model, no thin-prism or tilt;
        * the ``params`` (UsacParams) overload is not provided; method constants map as the module says;
        * bad input is a ValueError naming the argument (OpenCV raises ``cv2.error``).
    """
    ov, kw = _overload_E(args, kwargs)
    a, b = _pts_pair(points1, points2)
    if ov == "two":
        K1, K2 = _K("cameraMatrix1", kw.pop("cameraMatrix1")), _K("cameraMatrix2", kw.pop("cameraMatrix2"))
        a = _undistort(a, K1, kw.pop("distCoeffs1", None), "distCoeffs1")
        b = _undistort(b, K2, kw.pop("distCoeffs2", None), "distCoeffs2")
    elif ov == "focal":
        K1 = K2 = _focal_K(kw.pop("focal", 1.0), kw.pop("pp", (0.0, 0.0)))
    else:
        K1 = K2 = _K("cameraMatrix", kw.pop("cameraMatrix"))
    mask_arg = kw.pop("mask", None)
    E, mask = _essential(a, b, K1, K2, kw.pop("method", RANSAC), kw.pop("prob", 0.999), kw.pop("threshold", 1.0),
                         kw.pop("maxIters", 1000), kw)
    return E, (None if mask is None else _mask_out(mask, mask_arg))


_E_K = ("cameraMatrix", "method", "prob", "threshold", "maxIters", "mask")
_E_FOCAL = ("focal", "pp", "method", "prob", "threshold", "maxIters", "mask")
_E_TWO = ("cameraMatrix1", "distCoeffs1", "cameraMatrix2", "distCoeffs2", "method", "prob", "threshold", "mask")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _bind(names, args, kwargs, fname):
    if len(args) > len(names):
        raise TypeError(f"{fname}(): too many positional arguments for the overload ({', '.join(names)})")
    kw = dict(zip(names, args))
    for k in kwargs:
        if k in kw:
            raise TypeError(f"{fname}() got multiple values for argument {k!r}")
    kw.update(kwargs)
    return kw


def _overload_E(args, kwargs):
    if "focal" in kwargs or "pp" in kwargs or (args and _is_number(args[0])) or \
            (not args and not {"cameraMatrix", "cameraMatrix1"} & set(kwargs)):
        return "focal", _bind(_E_FOCAL, args, kwargs, "findEssentialMat")
    if "cameraMatrix1" in kwargs or "cameraMatrix2" in kwargs or (len(args) >= 2 and not _is_number(args[1])):
        return "two", _bind(_E_TWO, args, kwargs, "findEssentialMat")
    return "K", _bind(_E_K, args, kwargs, "findEssentialMat")


# --------------------------------------------------------------------------- recoverPose
def decomposeEssentialMat(E: Any):
    """``(R1, R2, t)`` of an essential matrix, as OpenCV's ``cv2.decomposeEssentialMat`` (E = U diag V^T,
    det-corrected; R1 = U W V^T, R2 = U W^T V^T, t = U[:, 2] of shape (3, 1)). The signs of the SVD's vectors
    are numpy's (LAPACK's), so R1/R2 may come in OpenCV's other order and t with the other sign; the four poses
    (R1, t), (R2, t), (R1, -t), (R2, -t) are the same set."""
    e = _E(E)
    U, _, Vt = np.linalg.svd(e)
    if np.linalg.det(U) < 0:
        U = -U
    if np.linalg.det(Vt) < 0:
        Vt = -Vt
    W = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return U @ W @ Vt, U @ W.T @ Vt, U[:, 2:3].copy()


def _E(E: Any) -> np.ndarray:
    if E is None:
        raise ValueError("E is required: a (3, 3) essential matrix (findEssentialMat returned None: no model)")
    try:
        e = np.asarray(E, dtype=np.float64)
    except Exception:
        raise ValueError(f"E must be a real (3, 3) array, got {type(E).__name__}") from None
    if e.shape != (3, 3):
        raise ValueError(f"E must have shape (3, 3), got {e.shape} (pick one of stacked solutions)")
    if not np.isfinite(e).all():
        raise ValueError("E contains NaN or inf")
    if not np.abs(e).max() > 0:
        raise ValueError("E is the zero matrix")
    return e


def _normalized(x: np.ndarray, K: np.ndarray) -> np.ndarray:
    return np.column_stack([x, np.ones(len(x))]) @ np.linalg.inv(K).T


def _triangulate(P: np.ndarray, y1: np.ndarray, y2: np.ndarray) -> np.ndarray:
    """(4, n) homogeneous DLT triangulation with P1 = [I | 0] and P2 = P (OpenCV's triangulatePoints), scaled to
    unit norm with the sign of the last coordinate made non-negative."""
    P0 = np.eye(3, 4)
    A = np.empty((len(y1), 4, 4))
    A[:, 0] = y1[:, :1] * P0[2] - P0[0]
    A[:, 1] = y1[:, 1:2] * P0[2] - P0[1]
    A[:, 2] = y2[:, :1] * P[2] - P[0]
    A[:, 3] = y2[:, 1:2] * P[2] - P[1]
    Q = np.linalg.svd(A)[2][:, 3, :]  # (n, 4)
    return Q.T


def _cheirality(R: np.ndarray, t: np.ndarray, y1: np.ndarray, y2: np.ndarray, dist: float):
    """OpenCV's test: in front of both cameras and closer than ``dist`` (|t| = 1 units). (pass (n,), Q (4, n))."""
    P = np.hstack([R, t.reshape(3, 1)])
    Q = _triangulate(P, y1, y2)
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = Q[2] * Q[3] > 0
        X = Q[:3] / Q[3]
        ok &= X[2] < dist
        z2 = P[2, :3] @ X + P[2, 3]
        ok &= (z2 > 0) & (z2 < dist)
    return ok, Q * np.where(Q[3] < 0, -1.0, 1.0)


def _pose(E, a, b, K1, K2, mask, dist):
    e = _E(E)
    y1, y2 = _normalized(a, K1), _normalized(b, K2)
    y1, y2 = y1[:, :2] / y1[:, 2:], y2[:, :2] / y2[:, 2:]
    R1, R2, t = decomposeEssentialMat(e)
    best = None
    for R, tt in ((R1, t), (R2, t), (R1, -t), (R2, -t)):  # OpenCV's order; ties go to the first
        ok, Q = _cheirality(R, tt, y1, y2, dist)
        if mask is not None:
            ok &= mask != 0
        c = int(ok.sum())
        if best is None or c > best[0]:
            best = (c, R, tt, ok, Q)
    return best


def recoverPose(*args: Any, **kwargs: Any):
    """Relative pose from an essential matrix by the cheirality test, OpenCV's ``cv2.recoverPose``.

    Overloads (as OpenCV's)::

        recoverPose(E, points1, points2, cameraMatrix, R=None, t=None, mask=None) -> (retval, R, t, mask)
        recoverPose(E, points1, points2, R=None, t=None, focal=1.0, pp=(0, 0), mask=None)
            -> (retval, R, t, mask)
        recoverPose(E, points1, points2, cameraMatrix, distanceThresh=..., R=None, t=None, mask=None)
            -> (retval, R, t, mask, triangulatedPoints)          (distanceThresh by keyword)
        recoverPose(points1, points2, cameraMatrix1, distCoeffs1, cameraMatrix2, distCoeffs2, E=None, R=None,
                    t=None, method=RANSAC, prob=0.999, threshold=1.0, mask=None) -> (retval, E, R, t, mask)

    The first three decompose E into its four poses and keep the one with the most points triangulated in front
    of both cameras and closer than ``distanceThresh`` (50 baselines by default), OpenCV's rule, in numpy: retval
    is their number, R (3, 3), t (3, 1) unit norm. A non-empty input ``mask`` restricts the points; the output
    mask marks the points passing the test among them, with the input mask's values (0/1 in, 0/1 out), or 255
    where no mask was given (as OpenCV). A writable uint8 ``mask`` and float64 R, t are filled in place.

    The last overload estimates E with nefsac (:func:`findEssentialMat`'s options and method mapping) and returns
    nefsac's own pose (its native cheirality) and, as mask, the inliers that pass OpenCV's cheirality test.

    Differences from OpenCV:
        * the full K is inverted (OpenCV uses fx, fy, cx, cy and ignores a skew);
        * ``triangulatedPoints`` are (4, n) homogeneous with unit norm and a non-negative last coordinate
          (OpenCV's are unscaled DLT vectors of either sign);
        * ``distanceThresh`` is keyword-only;
        * bad input (a None or stacked E, shapes, lengths, NaN) is a ValueError naming the argument; in the last
          overload a refused model gives ``(0, None, None, None, all-zero mask)``.
    """
    if "cameraMatrix1" in kwargs or (len(args) >= 5 and np.shape(args[2]) == (3, 3)):
        return _recover_two(*args, **kwargs)
    names_K = ("E", "points1", "points2", "cameraMatrix", "R", "t", "mask")
    names_f = ("E", "points1", "points2", "R", "t", "focal", "pp", "mask")
    focal = "focal" in kwargs or "pp" in kwargs or (len(args) < 4 and "cameraMatrix" not in kwargs)
    names = names_f if focal else names_K
    kw = _bind(names, args, kwargs, "recoverPose")
    dist = kw.pop("distanceThresh", None)
    kw.pop("triangulatedPoints", None)
    unknown = sorted(set(kw) - set(names))
    if unknown:
        raise TypeError(f"recoverPose() got unexpected keyword argument(s) {unknown}")
    for k in ("E", "points1", "points2"):
        if k not in kw:
            raise TypeError(f"recoverPose() missing required argument {k!r}")
    E = kw["E"]
    a, b = _pts_pair(kw["points1"], kw["points2"])
    K = _focal_K(kw.get("focal", 1.0), kw.get("pp", (0.0, 0.0))) if focal else _K("cameraMatrix",
                                                                                   kw.get("cameraMatrix"))
    n = a.shape[0]
    mask_arg = kw.get("mask")
    m = _mask_in(mask_arg, n)
    d = 50.0 if dist is None else _positive("distanceThresh", dist)
    c, R, t, ok, Q = _pose(E, a, b, K, K, m, d)
    vals = np.where(ok, m.astype(np.uint8) if m is not None and m.dtype == np.uint8
                    else np.uint8(1) if m is not None else np.uint8(255), 0)
    out = (c, _to_out(R, kw.get("R")), _to_out(t, kw.get("t")), _mask_out(vals, mask_arg))
    return out + (Q,) if dist is not None else out


def _recover_two(*args: Any, **kwargs: Any):
    names = ("points1", "points2", "cameraMatrix1", "distCoeffs1", "cameraMatrix2", "distCoeffs2", "E", "R", "t",
             "method", "prob", "threshold", "mask")
    kw = _bind(names, args, kwargs, "recoverPose")
    for k in ("points1", "points2", "cameraMatrix1", "cameraMatrix2"):
        if k not in kw:
            raise TypeError(f"recoverPose() missing required argument {k!r}")
    a, b = _pts_pair(kw.pop("points1"), kw.pop("points2"))
    K1, K2 = _K("cameraMatrix1", kw.pop("cameraMatrix1")), _K("cameraMatrix2", kw.pop("cameraMatrix2"))
    a = _undistort(a, K1, kw.pop("distCoeffs1", None), "distCoeffs1")
    b = _undistort(b, K2, kw.pop("distCoeffs2", None), "distCoeffs2")
    E_arg, R_arg, t_arg, mask_arg = (kw.pop(k, None) for k in ("E", "R", "t", "mask"))
    n = a.shape[0]
    if n < 5:
        return 0, None, None, None, None
    m = _method(kw.pop("method", RANSAC), _ROBUST)
    opts, q = _options(m, _prob("prob", kw.pop("prob", 0.999)), _positive("threshold", kw.pop("threshold", 1.0)),
                       _iters(kw.pop("maxIters", 1000)), n, kw)
    r = estimate_essential(a, b, K1, K2, quality=q, **opts)
    if not r.success:
        return 0, None, None, None, _mask_out(np.zeros(n, np.uint8), mask_arg)
    y1, y2 = _normalized(a, K1), _normalized(b, K2)
    ok, _ = _cheirality(r.R, r.t, y1[:, :2] / y1[:, 2:], y2[:, :2] / y2[:, 2:], 50.0)
    ok &= r.inliers
    return (int(ok.sum()), _to_out(np.array(r.E, np.float64), E_arg), _to_out(np.array(r.R, np.float64), R_arg),
            _to_out(np.array(r.t, np.float64).reshape(3, 1), t_arg), _mask_out(ok.astype(np.uint8), mask_arg))


# --------------------------------------------------------------------------- findFundamentalMat
def _hartley(x: np.ndarray):
    c = x.mean(axis=0)
    s = math.sqrt(2.0) / max(float(np.sqrt(((x - c) ** 2).sum(axis=1)).mean()), 1e-300)
    T = np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])
    return np.column_stack([(x - c) * s, np.ones(len(x))]), T


def _design(a, b):
    h1, T1 = _hartley(a)
    h2, T2 = _hartley(b)
    A = np.einsum("ni,nj->nij", h2, h1).reshape(-1, 9)
    return A, T1, T2


def _f_scaled(F: np.ndarray) -> np.ndarray:
    """OpenCV's scale: F[2, 2] = 1 where it is not ~0, else unit Frobenius norm."""
    n = np.linalg.norm(F)
    if n == 0:
        return F
    return F / F[2, 2] if abs(F[2, 2]) > 1e-12 * n else F / n


def _eight_point(a, b):
    A, T1, T2 = _design(a, b)
    F = np.linalg.svd(A)[2][-1].reshape(3, 3)
    U, s, Vt = np.linalg.svd(F)
    F = U @ np.diag([s[0], s[1], 0.0]) @ Vt
    return _f_scaled(T2.T @ F @ T1)


def _seven_point(a, b):
    A, T1, T2 = _design(a, b)
    Vt = np.linalg.svd(A, full_matrices=True)[2]
    F1, F2 = Vt[-1].reshape(3, 3), Vt[-2].reshape(3, 3)
    xs = np.array([-1.0, 0.0, 1.0, 2.0])
    coeffs = np.polyfit(xs, [np.linalg.det(x * F1 + (1 - x) * F2) for x in xs], 3)
    out = []
    for r in np.roots(coeffs):
        if abs(r.imag) <= 1e-10 * max(1.0, abs(r.real)):
            F = r.real * F1 + (1 - r.real) * F2
            out.append(_f_scaled(T2.T @ F @ T1))
    return np.vstack(out) if out else None


def findFundamentalMat(points1: Any, points2: Any, method: Any = FM_RANSAC, ransacReprojThreshold: Any = 3.0,
                       confidence: Any = 0.99, maxIters: Any = 1000, mask: Any = None, **options: Any):
    """Fundamental matrix from pixel correspondences, OpenCV's ``cv2.findFundamentalMat``.

    ``findFundamentalMat(points1, points2, method=FM_RANSAC, ransacReprojThreshold=3.0, confidence=0.99,
    maxIters=1000, mask=None) -> (F, mask)``; OpenCV's shorter overload ``(points1, points2, method, threshold,
    confidence, mask)`` is accepted too (an array in the ``maxIters`` place is the mask). The robust methods
    (FM_RANSAC, FM_LMEDS, the USAC constants) run :func:`nefsac.estimate_fundamental` (7-point DEGENSAC); further
    keywords are nefsac options.

    Returns:
        ``(F, mask)``: F (3, 3) float64 scaled to F[2, 2] = 1 (as OpenCV), mask (n, 1) uint8 of 0/1.

    Differences from OpenCV:
        * FM_8POINT: Hartley's normalized 8-point on all points in numpy, mask all ones (as OpenCV);
        * exactly 7 points: the 7-point solver's 1-3 solutions stacked (3k, 3), mask all ones (as OpenCV);
          FM_7POINT on more than 7 points runs the robust estimator;
        * fewer than 7 points: ``(None, None)`` (as OpenCV); a model nefsac refuses (degenerate input):
          ``(None, all-zero mask)`` (OpenCV returns None with an uninitialized mask, or a model);
        * 8-14 points with FM_RANSAC stay robust (OpenCV switches to LMedS there);
        * bad input is a ValueError naming the argument.
    """
    if isinstance(maxIters, np.ndarray) and mask is None:  # the (method, threshold, confidence, mask) overload
        maxIters, mask = 1000, maxIters
    a, b = _pts_pair(points1, points2)
    n = a.shape[0]
    m = _method(method, _ROBUST | {FM_7POINT, FM_8POINT})
    thr = float(ransacReprojThreshold) if _is_number(ransacReprojThreshold) else ransacReprojThreshold
    if _is_number(thr) and thr <= 0:
        thr = 3.0  # OpenCV's rule for a non-positive threshold
    thr = _positive("ransacReprojThreshold", thr)
    conf = _prob("confidence", confidence)
    iters = _iters(maxIters)
    if n < 7:
        return None, None
    if n == 7:
        F = _seven_point(a, b)
        return F, (None if F is None else _mask_out(np.ones(n, np.uint8), mask))
    if m == FM_8POINT:
        return _eight_point(a, b), _mask_out(np.ones(n, np.uint8), mask)
    opts, q = _options(RANSAC if m == FM_7POINT else m, conf, thr, iters, n, options)
    r = estimate_fundamental(a, b, quality=q, **opts)
    if not r.success:
        return None, _mask_out(np.zeros(n, np.uint8), mask)
    return _f_scaled(np.array(r.F, dtype=np.float64)), _mask_out(r.inliers.astype(np.uint8), mask)


# --------------------------------------------------------------------------- PoseLib-style
class CameraPose:
    """A relative pose x2 = R x1 + t, as PoseLib's ``CameraPose``: ``R`` (3, 3), ``t`` (3,) unit norm, ``q``
    (w, x, y, z) unit quaternion of R, ``Rt`` (3, 4), ``center()`` = -R^T t."""

    def __init__(self, R: np.ndarray, t: np.ndarray):
        self.R = np.array(R, dtype=np.float64).reshape(3, 3)
        self.t = np.array(t, dtype=np.float64).reshape(3)

    @property
    def Rt(self) -> np.ndarray:
        return np.hstack([self.R, self.t[:, None]])

    @property
    def q(self) -> np.ndarray:
        R = self.R
        w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
        x = math.copysign(math.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2, R[2, 1] - R[1, 2])
        y = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2, R[0, 2] - R[2, 0])
        z = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2, R[1, 0] - R[0, 1])
        q = np.array([w, x, y, z])
        return q / np.linalg.norm(q)

    def center(self) -> np.ndarray:
        return -self.R.T @ self.t

    def __repr__(self) -> str:
        return f"CameraPose(q={self.q.round(6).tolist()}, t={self.t.round(6).tolist()})"


_CAMERA_MODELS = {"SIMPLE_PINHOLE": 3, "PINHOLE": 4, "SIMPLE_RADIAL": 4, "RADIAL": 5, "OPENCV": 8}
_RANSAC_KEYS = {"max_epipolar_error": "threshold", "success_prob": "confidence", "max_iterations": "max_iterations",
                "min_iterations": "min_iterations", "seed": "seed"}
_RANSAC_IGNORED = {"dyn_num_trials_mult", "max_reproj_error", "progressive_sampling", "max_prosac_iterations",
                   "real_focal_check"}
_BUNDLE_IGNORED = {"loss_type", "loss_scale", "gradient_tol", "step_tol", "initial_lambda", "min_lambda",
                   "max_lambda", "verbose"}


def _camera(name: str, cam: Any) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """(K, distortion or None) of a PoseLib/COLMAP camera dict (or an object with ``todict()``)."""
    if hasattr(cam, "todict"):
        cam = cam.todict()
    if not isinstance(cam, dict):
        raise ValueError(f"{name} must be a camera dict {{'model', 'width', 'height', 'params'}}, got "
                         f"{type(cam).__name__}")
    model = cam.get("model", cam.get("model_name"))
    if model not in _CAMERA_MODELS:
        raise ValueError(f"{name}['model'] must be one of {sorted(_CAMERA_MODELS)}, got {model!r}")
    try:
        p = np.asarray(cam.get("params"), dtype=np.float64).reshape(-1)
    except Exception:
        raise ValueError(f"{name}['params'] must be a list of numbers") from None
    if p.size != _CAMERA_MODELS[model] or not np.isfinite(p).all():
        raise ValueError(f"{name}['params'] must be {_CAMERA_MODELS[model]} finite numbers for {model}, "
                         f"got {p.tolist()}")
    if model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
        f, cx, cy = p[:3]
        K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
        dist = None if model == "SIMPLE_PINHOLE" else np.array(
            [p[3], p[4] if model == "RADIAL" else 0.0, 0.0, 0.0])
    else:
        K = np.array([[p[0], 0, p[2]], [0, p[1], p[3]], [0, 0, 1.0]])
        dist = p[4:8] if model == "OPENCV" else None
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise ValueError(f"{name}['params']: the focal lengths must be positive, got {p.tolist()}")
    return K, dist


def estimate_relative_pose(x1: Any, x2: Any, camera1: Any, camera2: Any, ransac_opt: Optional[dict] = None,
                           bundle_opt: Optional[dict] = None, **options: Any):
    """Calibrated relative pose, PoseLib's ``poselib.estimate_relative_pose``, estimated by nefsac.

    Args:
        x1, x2: (n, 2) pixel coordinates (also (n, 1, 2)).
        camera1, camera2: PoseLib/COLMAP camera dicts ``{"model", "width", "height", "params"}`` with model
            SIMPLE_PINHOLE (f, cx, cy), PINHOLE (fx, fy, cx, cy), SIMPLE_RADIAL (f, cx, cy, k), RADIAL
            (f, cx, cy, k1, k2) or OPENCV (fx, fy, cx, cy, k1, k2, p1, p2); a ``poselib.Camera`` works too.
        ransac_opt: PoseLib's keys ``max_epipolar_error`` (pixels, nefsac's threshold; default 1.0 as PoseLib),
            ``success_prob``, ``max_iterations``, ``min_iterations``, ``seed``; its other keys are accepted and
            ignored. bundle_opt: ``max_iterations`` (nefsac's refine_iterations); the others are ignored.
        options: nefsac options by keyword (override the above).

    Returns:
        ``(pose, info)``: a :class:`CameraPose` (R, t unit norm, q, Rt, center()) and a dict with PoseLib's keys
        ``num_inliers``, ``inlier_ratio``, ``iterations``, ``refinements`` (LO runs), ``model_score`` (nefsac's
        cost) and ``inliers`` (a list of bool, as PoseLib), plus ``success``, ``reason``, ``E`` and ``stats``.

    Differences from PoseLib: PoseLib's defaults run at least 1000 iterations, nefsac's stop when confident; a
    failed estimate has ``success=False`` with an identity pose and no inliers; unknown option keys are a
    ValueError.
    """
    a, b = _pts("x1", x1), _pts("x2", x2)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"x1 and x2 must have the same length, got {a.shape[0]} and {b.shape[0]}")
    K1, d1 = _camera("camera1", camera1)
    K2, d2 = _camera("camera2", camera2)
    a, b = _undistort(a, K1, d1, "camera1"), _undistort(b, K2, d2, "camera2")
    opts: Dict[str, Any] = {}
    for name, given, keys, ignored in (("ransac_opt", ransac_opt, _RANSAC_KEYS, _RANSAC_IGNORED),
                                       ("bundle_opt", bundle_opt, {"max_iterations": "refine_iterations"},
                                        _BUNDLE_IGNORED)):
        if given is None:
            continue
        if not isinstance(given, dict):
            raise ValueError(f"{name} must be a dict or None, got {type(given).__name__}")
        unknown = sorted(set(given) - set(keys) - ignored)
        if unknown:
            raise ValueError(f"{name}: unknown key(s) {unknown}; known: {sorted(set(keys) | ignored)}")
        opts.update({keys[k]: v for k, v in given.items() if k in keys})
    if "max_iterations" in opts and "min_iterations" not in opts:
        opts["min_iterations"] = min(50, int(opts["max_iterations"]))
    opts.update(options)
    r = estimate_essential(a, b, K1, K2, **opts)
    n = a.shape[0]
    ok = r.success
    pose = CameraPose(r.R, r.t) if ok else CameraPose(np.eye(3), np.zeros(3))
    inl = r.inliers if ok else np.zeros(n, bool)
    info = {"num_inliers": int(inl.sum()), "inlier_ratio": float(inl.sum()) / n if n else 0.0,
            "iterations": int(r.stats.get("iterations", 0)), "refinements": int(r.stats.get("lo_runs", 0)),
            "model_score": float(r.cost), "inliers": [bool(v) for v in inl], "success": bool(ok),
            "reason": r.reason, "E": np.array(r.E, np.float64) if ok else None, "stats": r.stats}
    return pose, info
