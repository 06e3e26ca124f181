"""Thin, uniform wrappers around peer robust estimators (OpenCV, PoseLib, pycolmap, pymagsac).

Every wrapper takes pixel correspondences x1, x2 (n, 2), intrinsics K1, K2 (for E; for F they are only
used to derive a pose), a threshold in pixels, and returns a :class:`PeerResult`::

    R, t        relative pose x2 = R x1 + t (t unit norm), or None on failure
    model       the estimated E (calibrated) or F (pixels), or None
    inliers     (n,) bool mask reported by the peer
    seconds     wall time of the peer call (plus pose recovery for F methods)
    iterations  RANSAC iterations when the peer reports them (PoseLib), else None
    models      minimal-solver models evaluated when known, else None

Threshold semantics are the peers' own (OpenCV: point-to-epipolar-line distance; PoseLib and pycolmap:
Sampson-type error; MAGSAC++: maximum noise sigma); the same pixel value is passed to all.  For E, OpenCV gets
pixels and K (its own normalisation); PoseLib, pycolmap and pymagsac get cameras from K.  Pose from the peers' F:
E = K2^T F K1, then cv2.recoverPose on normalised points (:func:`pose_from_fundamental`). nefsac's own F results
get theirs from nefsac's native cheirality test instead (:meth:`nefsac.FundamentalResult.relative_pose`), with no
peer library involved.
Everything runs single-threaded where the peer allows it (cv2.setNumThreads(1); pycolmap num_threads=1).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Dict, Optional

import numpy as np

#: the clock of the wrappers' ``seconds`` (benchmarks on a loaded machine may set time.process_time)
_clock = time.perf_counter

__all__ = ["PeerResult", "ESSENTIAL_PEERS", "FUNDAMENTAL_PEERS", "run_peer", "available_peers",
           "opencv_essential", "opencv_fundamental", "poselib_essential", "poselib_fundamental",
           "pycolmap_essential", "pycolmap_fundamental", "pymagsac_essential", "pymagsac_fundamental",
           "pose_from_essential", "pose_from_fundamental"]


@dataclass
class PeerResult:
    name: str
    R: Optional[np.ndarray]
    t: Optional[np.ndarray]
    model: Optional[np.ndarray]
    inliers: np.ndarray
    seconds: float
    iterations: Optional[int] = None
    models: Optional[int] = None
    error: Optional[str] = None
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.model is not None and self.error is None

    def as_tuple(self):
        """(R, t, model, inlier mask, seconds, models or iterations)."""
        return self.R, self.t, self.model, self.inliers, self.seconds, \
            self.models if self.models is not None else self.iterations


def _as_pts(x) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(-1, 2))


def _normalize(x, K) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    h = np.column_stack([x, np.ones(len(x))]) @ np.linalg.inv(K).T
    return np.ascontiguousarray(h[:, :2] / h[:, 2:3])


def _mean_focal(K1, K2) -> float:
    return float((K1[0, 0] + K1[1, 1] + K2[0, 0] + K2[1, 1]) / 4.0)


def _unit(t):
    t = np.asarray(t, dtype=np.float64).reshape(3)
    n = np.linalg.norm(t)
    return t / n if n > 0 else t


def _cv2():
    import cv2  # noqa: PLC0415
    cv2.setNumThreads(1)
    return cv2


def _failed(name, n, seconds, err) -> PeerResult:
    return PeerResult(name=name, R=None, t=None, model=None, inliers=np.zeros(n, bool), seconds=seconds,
                      error=err)


def pose_from_essential(E, x1n, x2n, mask=None):
    """(R, t, cheirality mask) from E (3x3) and normalised points via cv2.recoverPose; None on failure."""
    cv2 = _cv2()
    E = np.asarray(E, dtype=np.float64)
    if E.shape != (3, 3) or not np.all(np.isfinite(E)):
        return None, None, None
    m = None if mask is None else (np.asarray(mask).reshape(-1, 1).astype(np.uint8) * 255)
    try:
        if m is None:
            _, R, t, m2 = cv2.recoverPose(E, x1n, x2n, np.eye(3))
        else:
            _, R, t, m2 = cv2.recoverPose(E, x1n, x2n, np.eye(3), mask=m)
    except cv2.error:
        return None, None, None
    return R, _unit(t), (m2.reshape(-1) > 0)


def pose_from_fundamental(F, x1, x2, K1, K2, mask=None):
    """(R, t, cheirality mask) of a peer's F via OpenCV (:func:`pose_from_essential`); for nefsac's own results use
    ``FundamentalResult.relative_pose(K1, K2)`` (native, no OpenCV)."""
    E = np.asarray(K2, float).T @ np.asarray(F, float) @ np.asarray(K1, float)
    return pose_from_essential(E, _normalize(x1, K1), _normalize(x2, K2), mask)


# ------------------------------------------------------------------------------------------- OpenCV
_CV_E = {"RANSAC": "RANSAC", "USAC_DEFAULT": "USAC_DEFAULT", "USAC_MAGSAC": "USAC_MAGSAC", "LMEDS": "LMEDS",
         "USAC_ACCURATE": "USAC_ACCURATE", "USAC_PROSAC": "USAC_PROSAC"}
_CV_F = {"FM_RANSAC": "FM_RANSAC", "RANSAC": "FM_RANSAC", "USAC_FM_8PTS": "USAC_FM_8PTS",
         "USAC_MAGSAC": "USAC_MAGSAC", "USAC_DEFAULT": "USAC_DEFAULT", "USAC_ACCURATE": "USAC_ACCURATE",
         "FM_LMEDS": "FM_LMEDS"}


def opencv_essential(x1, x2, K1, K2, threshold: float = 1.0, method: str = "RANSAC", confidence: float = 0.999,
                     max_iters: int = 1000, **_) -> PeerResult:
    """cv2.findEssentialMat on pixel points with K (the two-camera overload when K1 != K2), threshold in
    pixels as OpenCV expects, then cv2.recoverPose."""
    cv2 = _cv2()
    name = f"opencv-{method}"
    x1, x2 = _as_pts(x1), _as_pts(x2)
    n = len(x1)
    K1, K2 = np.asarray(K1, float), np.asarray(K2, float)
    x1n, x2n = _normalize(x1, K1), _normalize(x2, K2)
    flag = getattr(cv2, _CV_E[method])
    t0 = _clock()
    try:
        if n < 5:
            raise ValueError("fewer than 5 correspondences")
        if np.allclose(K1, K2):
            E, mask = cv2.findEssentialMat(x1, x2, K1, method=flag, prob=confidence, threshold=float(threshold),
                                           maxIters=int(max_iters))
        else:
            E, mask = cv2.findEssentialMat(x1, x2, K1, None, K2, None, method=flag, prob=confidence,
                                           threshold=float(threshold))
    except (cv2.error, ValueError) as e:
        return _failed(name, n, _clock() - t0, str(e).strip().splitlines()[-1])
    if E is None or E.shape[0] < 3:
        return _failed(name, n, _clock() - t0, "no model")
    E = E[:3]
    inl = mask.reshape(-1) > 0 if mask is not None else np.ones(n, bool)
    R, t, _ = pose_from_essential(E, x1n, x2n, inl)
    sec = _clock() - t0
    return PeerResult(name=name, R=R, t=t, model=E, inliers=inl, seconds=sec)


def opencv_fundamental(x1, x2, K1=None, K2=None, threshold: float = 1.0, method: str = "FM_RANSAC",
                       confidence: float = 0.999, max_iters: int = 1000, **_) -> PeerResult:
    cv2 = _cv2()
    name = f"opencv-{method}"
    x1, x2 = _as_pts(x1), _as_pts(x2)
    n = len(x1)
    flag = getattr(cv2, _CV_F[method])
    t0 = _clock()
    try:
        if n < 8:
            raise ValueError("fewer than 8 correspondences")
        F, mask = cv2.findFundamentalMat(x1, x2, method=flag, ransacReprojThreshold=threshold,
                                         confidence=confidence, maxIters=int(max_iters))
    except (cv2.error, ValueError) as e:
        return _failed(name, n, _clock() - t0, str(e).strip().splitlines()[-1])
    if F is None or F.shape[0] < 3:
        return _failed(name, n, _clock() - t0, "no model")
    F = F[:3]
    inl = mask.reshape(-1) > 0 if mask is not None else np.ones(n, bool)
    R = t = None
    t_estimate = _clock() - t0  # F estimation alone, before pose recovery
    if K1 is not None and K2 is not None:
        R, t, _ = pose_from_fundamental(F, x1, x2, K1, K2, inl)
    return PeerResult(name=name, R=R, t=t, model=F, inliers=inl, seconds=_clock() - t0,
                      extra={"seconds_estimate": t_estimate})


# ------------------------------------------------------------------------------------------- PoseLib
def _poselib_camera(K, size):
    K = np.asarray(K, float)
    w, h = (int(size[0]), int(size[1])) if size is not None else (int(round(2 * K[0, 2])), int(round(2 * K[1, 2])))
    return {"model": "PINHOLE", "width": w, "height": h, "params": [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]}


def poselib_essential(x1, x2, K1, K2, threshold: float = 1.0, image_size1=None, image_size2=None,
                      max_iters: int = 100000, min_iters: int = 1000, confidence: float = 0.9999, seed: int = 0,
                      **_) -> PeerResult:
    """poselib.estimate_relative_pose (5-point LO-RANSAC + non-linear refinement)."""
    import poselib  # noqa: PLC0415
    x1, x2 = _as_pts(x1), _as_pts(x2)
    n = len(x1)
    opt = {"max_epipolar_error": float(threshold), "max_iterations": int(max_iters),
           "min_iterations": int(min_iters), "success_prob": float(confidence), "seed": int(seed)}
    t0 = _clock()
    try:
        if n < 5:
            raise ValueError("fewer than 5 correspondences")
        pose, info = poselib.estimate_relative_pose(x1, x2, _poselib_camera(K1, image_size1),
                                                    _poselib_camera(K2, image_size2), opt, {})
    except (RuntimeError, ValueError) as e:
        return _failed("poselib", n, _clock() - t0, str(e))
    sec = _clock() - t0
    inl = np.asarray(info.get("inliers", []), bool).reshape(-1)
    if inl.size != n:
        inl = np.zeros(n, bool)
    if info.get("num_inliers", 0) == 0:
        return PeerResult(name="poselib", R=None, t=None, model=None, inliers=inl, seconds=sec,
                          iterations=int(info.get("iterations", 0)), error="no model")
    R = np.asarray(pose.R, float)
    t = _unit(pose.t)
    E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ R
    return PeerResult(name="poselib", R=R, t=t, model=E, inliers=inl, seconds=sec,
                      iterations=int(info.get("iterations", 0)),
                      extra={"refinements": info.get("refinements"), "model_score": info.get("model_score")})


def poselib_fundamental(x1, x2, K1=None, K2=None, threshold: float = 1.0, max_iters: int = 100000,
                        min_iters: int = 1000, confidence: float = 0.9999, seed: int = 0, **_) -> PeerResult:
    import poselib  # noqa: PLC0415
    x1, x2 = _as_pts(x1), _as_pts(x2)
    n = len(x1)
    opt = {"max_epipolar_error": float(threshold), "max_iterations": int(max_iters),
           "min_iterations": int(min_iters), "success_prob": float(confidence), "seed": int(seed)}
    t0 = _clock()
    try:
        if n < 7:
            raise ValueError("fewer than 7 correspondences")
        F, info = poselib.estimate_fundamental(x1, x2, opt, {})
    except (RuntimeError, ValueError) as e:
        return _failed("poselib-F", n, _clock() - t0, str(e))
    F = np.asarray(F, float)
    inl = np.asarray(info.get("inliers", []), bool).reshape(-1)
    if inl.size != n:
        inl = np.zeros(n, bool)
    if info.get("num_inliers", 0) == 0:
        return PeerResult(name="poselib-F", R=None, t=None, model=None, inliers=inl,
                          seconds=_clock() - t0, iterations=int(info.get("iterations", 0)),
                          error="no model")
    R = t = None
    t_estimate = _clock() - t0  # F estimation alone, before pose recovery
    if K1 is not None and K2 is not None:
        R, t, _ = pose_from_fundamental(F, x1, x2, K1, K2, inl)
    return PeerResult(name="poselib-F", R=R, t=t, model=F, inliers=inl, seconds=_clock() - t0,
                      iterations=int(info.get("iterations", 0)), extra={"seconds_estimate": t_estimate})


# ------------------------------------------------------------------------------------------- pycolmap
def _colmap_camera(K, size):
    import pycolmap  # noqa: PLC0415
    K = np.asarray(K, float)
    w, h = (int(size[0]), int(size[1])) if size is not None else (int(round(2 * K[0, 2])), int(round(2 * K[1, 2])))
    return pycolmap.Camera(model="PINHOLE", width=w, height=h, params=[K[0, 0], K[1, 1], K[0, 2], K[1, 2]])


def _colmap_options(threshold, confidence, max_iters, min_iters, seed):
    import pycolmap  # noqa: PLC0415
    o = pycolmap.RANSACOptions()
    o.max_error = float(threshold)
    o.confidence = float(confidence)
    o.max_num_trials = int(max_iters)
    o.min_num_trials = int(min_iters)
    o.random_seed = int(seed)
    if hasattr(o, "num_threads"):
        o.num_threads = 1
    return o


def pycolmap_essential(x1, x2, K1, K2, threshold: float = 1.0, image_size1=None, image_size2=None,
                       confidence: float = 0.9999, max_iters: int = 100000, min_iters: int = 1000, seed: int = 0,
                       **_) -> PeerResult:
    """pycolmap.estimate_essential_matrix (LO-RANSAC, 5-point; max_error in pixels)."""
    import pycolmap  # noqa: PLC0415
    x1, x2 = _as_pts(x1), _as_pts(x2)
    n = len(x1)
    t0 = _clock()
    try:
        if n < 5:
            raise ValueError("fewer than 5 correspondences")
        r = pycolmap.estimate_essential_matrix(x1, x2, _colmap_camera(K1, image_size1),
                                               _colmap_camera(K2, image_size2),
                                               _colmap_options(threshold, confidence, max_iters, min_iters, seed))
    except (RuntimeError, ValueError) as e:
        return _failed("pycolmap", n, _clock() - t0, str(e))
    sec = _clock() - t0
    if r is None:
        return _failed("pycolmap", n, sec, "no model")
    rig = r["cam2_from_cam1"]
    R = np.asarray(rig.rotation.matrix(), float)
    t = _unit(np.asarray(rig.translation, float))
    return PeerResult(name="pycolmap", R=R, t=t, model=np.asarray(r["E"], float),
                      inliers=np.asarray(r["inlier_mask"], bool).reshape(-1), seconds=sec)


def pycolmap_fundamental(x1, x2, K1=None, K2=None, threshold: float = 1.0, confidence: float = 0.9999,
                         max_iters: int = 100000, min_iters: int = 1000, seed: int = 0, **_) -> PeerResult:
    import pycolmap  # noqa: PLC0415
    x1, x2 = _as_pts(x1), _as_pts(x2)
    n = len(x1)
    t0 = _clock()
    try:
        if n < 7:
            raise ValueError("fewer than 7 correspondences")
        r = pycolmap.estimate_fundamental_matrix(x1, x2,
                                                 _colmap_options(threshold, confidence, max_iters, min_iters, seed))
    except (RuntimeError, ValueError) as e:
        return _failed("pycolmap-F", n, _clock() - t0, str(e))
    if r is None:
        return _failed("pycolmap-F", n, _clock() - t0, "no model")
    F = np.asarray(r["F"], float)
    inl = np.asarray(r["inlier_mask"], bool).reshape(-1)
    R = t = None
    t_estimate = _clock() - t0  # F estimation alone, before pose recovery
    if K1 is not None and K2 is not None:
        R, t, _ = pose_from_fundamental(F, x1, x2, K1, K2, inl)
    return PeerResult(name="pycolmap-F", R=R, t=t, model=F, inliers=inl, seconds=_clock() - t0,
                      extra={"seconds_estimate": t_estimate})


# ------------------------------------------------------------------------------------------- pymagsac
def _sizes(K1, K2, s1, s2):
    def g(K, s):
        return (float(s[0]), float(s[1])) if s is not None else (2 * float(K[0, 2]), 2 * float(K[1, 2]))
    return g(K1, s1), g(K2, s2)


def pymagsac_essential(x1, x2, K1, K2, threshold: float = 1.0, image_size1=None, image_size2=None,
                       confidence: float = 0.999, max_iters: int = 1000, min_iters: int = 50,
                       probabilities=None, **_) -> PeerResult:
    """pymagsac.findEssentialMatrix (MAGSAC++, sigma_th = threshold; uniform sampler unless probabilities)."""
    import pymagsac  # noqa: PLC0415
    x1, x2 = _as_pts(x1), _as_pts(x2)
    n = len(x1)
    K1, K2 = np.asarray(K1, float), np.asarray(K2, float)
    (w1, h1), (w2, h2) = _sizes(K1, K2, image_size1, image_size2)
    corr = np.ascontiguousarray(np.hstack([x1, x2]))
    probs = np.zeros(0) if probabilities is None else np.ascontiguousarray(probabilities, dtype=np.float64)
    sampler = 0 if probabilities is None else 4
    t0 = _clock()
    try:
        if n < 5:
            raise ValueError("fewer than 5 correspondences")
        E, mask = pymagsac.findEssentialMatrix(corr, K1, K2, w1, h1, w2, h2, probs, sampler=sampler,
                                               use_magsac_plus_plus=True, sigma_th=float(threshold),
                                               conf=float(confidence), min_iters=int(min_iters),
                                               max_iters=int(max_iters))
    except (RuntimeError, ValueError) as e:
        return _failed("pymagsac", n, _clock() - t0, str(e))
    inl = np.asarray(mask, bool).reshape(-1)
    if E is None or np.asarray(E).shape != (3, 3) or inl.sum() < 5:
        return _failed("pymagsac", n, _clock() - t0, "no model")
    E = np.asarray(E, float)
    R, t, _ = pose_from_essential(E, _normalize(x1, K1), _normalize(x2, K2), inl)
    return PeerResult(name="pymagsac", R=R, t=t, model=E, inliers=inl, seconds=_clock() - t0)


def pymagsac_fundamental(x1, x2, K1=None, K2=None, threshold: float = 1.0, image_size1=None, image_size2=None,
                         confidence: float = 0.999, max_iters: int = 1000, min_iters: int = 50,
                         probabilities=None, **_) -> PeerResult:
    import pymagsac  # noqa: PLC0415
    x1, x2 = _as_pts(x1), _as_pts(x2)
    n = len(x1)
    if image_size1 is None and K1 is None:
        image_size1 = tuple(np.ceil(x1.max(0) + 1)) if n else (1.0, 1.0)
    if image_size2 is None and K2 is None:
        image_size2 = tuple(np.ceil(x2.max(0) + 1)) if n else (1.0, 1.0)
    (w1, h1), (w2, h2) = _sizes(K1, K2, image_size1, image_size2)
    corr = np.ascontiguousarray(np.hstack([x1, x2]))
    probs = np.zeros(0) if probabilities is None else np.ascontiguousarray(probabilities, dtype=np.float64)
    sampler = 0 if probabilities is None else 4
    t0 = _clock()
    try:
        if n < 7:
            raise ValueError("fewer than 7 correspondences")
        F, mask = pymagsac.findFundamentalMatrix(corr, w1, h1, w2, h2, probs, sampler=sampler,
                                                 use_magsac_plus_plus=True, sigma_th=float(threshold),
                                                 conf=float(confidence), min_iters=int(min_iters),
                                                 max_iters=int(max_iters))
    except (RuntimeError, ValueError) as e:
        return _failed("pymagsac-F", n, _clock() - t0, str(e))
    inl = np.asarray(mask, bool).reshape(-1)
    if F is None or np.asarray(F).shape != (3, 3) or inl.sum() < 7:
        return _failed("pymagsac-F", n, _clock() - t0, "no model")
    F = np.asarray(F, float)
    R = t = None
    t_estimate = _clock() - t0  # F estimation alone, before pose recovery
    if K1 is not None and K2 is not None:
        R, t, _ = pose_from_fundamental(F, x1, x2, K1, K2, inl)
    return PeerResult(name="pymagsac-F", R=R, t=t, model=F, inliers=inl, seconds=_clock() - t0,
                      extra={"seconds_estimate": t_estimate})


# ------------------------------------------------------------------------------------------- registry
def _cv_e(method):
    def f(*a, **k):
        return opencv_essential(*a, method=method, **k)
    f.__name__ = f"opencv_essential_{method}"
    return f


def _cv_f(method):
    def f(*a, **k):
        return opencv_fundamental(*a, method=method, **k)
    f.__name__ = f"opencv_fundamental_{method}"
    return f


ESSENTIAL_PEERS: Dict[str, Callable[..., PeerResult]] = {
    "opencv-RANSAC": _cv_e("RANSAC"),
    "opencv-USAC_DEFAULT": _cv_e("USAC_DEFAULT"),
    "opencv-USAC_MAGSAC": _cv_e("USAC_MAGSAC"),
    "poselib": poselib_essential,
    "pycolmap": pycolmap_essential,
    "pymagsac": pymagsac_essential,
}

FUNDAMENTAL_PEERS: Dict[str, Callable[..., PeerResult]] = {
    "opencv-FM_RANSAC": _cv_f("FM_RANSAC"),
    "opencv-USAC_DEFAULT": _cv_f("USAC_DEFAULT"),
    "opencv-USAC_FM_8PTS": _cv_f("USAC_FM_8PTS"),
    "opencv-USAC_MAGSAC": _cv_f("USAC_MAGSAC"),
    "poselib-F": poselib_fundamental,
    "pycolmap-F": pycolmap_fundamental,
    "pymagsac-F": pymagsac_fundamental,
}

_MODULE_OF = {"opencv": "cv2", "poselib": "poselib", "pycolmap": "pycolmap", "pymagsac": "pymagsac"}


def available_peers(problem: str = "E") -> list:
    """Names of the peers whose Python package imports here."""
    import importlib  # noqa: PLC0415
    table = ESSENTIAL_PEERS if problem.upper() == "E" else FUNDAMENTAL_PEERS
    out = []
    for name in table:
        mod = _MODULE_OF[name.split("-")[0]]
        try:
            importlib.import_module(mod)
        except ImportError:
            continue
        out.append(name)
    return out


def run_peer(name: str, x1, x2, K1=None, K2=None, threshold: float = 1.0, problem: str = "E", **kw) -> PeerResult:
    """Run a peer by registry name; ``problem`` "E" (needs K) or "F"."""
    table = ESSENTIAL_PEERS if problem.upper() == "E" else FUNDAMENTAL_PEERS
    if name not in table:
        raise KeyError(f"unknown {problem} peer {name!r}; known: {sorted(table)}")
    return table[name](x1, x2, K1, K2, threshold=threshold, **kw)
