"""Two-view verification of the matched pairs of a COLMAP database with nefsac's estimators.

:func:`verify_database` reads cameras, keypoints and raw matches from a COLMAP database (plain ``sqlite3``, so a
corrupt or foreign file is a clear :class:`DatabaseError`, never a crash of the SQLite layer of another library),
verifies every matched pair (or the pairs given), and writes the ``two_view_geometries`` rows COLMAP's and
pycolmap's mappers read. Per pair it decides as COLMAP's ``EstimateTwoViewGeometry`` does (docs/colmap.md):

- both cameras with a prior focal length: E (5-point) on the keypoints undistorted through the camera model
  (``pycolmap.Camera.cam_from_img``, then the camera's pinhole matrix: pixels of the undistorted image, in which
  the threshold is read), F beside it for COLMAP's E/F inlier-ratio test; else F alone;
- H fitted to the epipolar inliers and counted on every match: more than ``max_H_inlier_ratio`` of the epipolar
  inliers gives PLANAR or PANORAMIC (PANORAMIC when the calibrated homography is a rotation);
- COLMAP's watermark test, ``min_num_inliers``; the inlier matches of the model with most inliers;
  cam2_from_cam1 (x2 = R x1 + t, COLMAP's convention too) where calibrated.

The unit of work, :func:`verify_pair`, is a pure function of the pair's data and options, seeded from
(``seed``, pair id): results do not depend on the engine, the number of workers or the chunking. Pairs stream
from the database in chunks; each chunk's rows are written in one transaction, so a killed run leaves every row
that was there intact and a rerun goes on from the pairs without a row (``overwrite=False``).
"""
from __future__ import annotations

import dataclasses
import os
import sqlite3
import sys
import time
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple

import numpy as np

__all__ = ["VerifyOptions", "PairTask", "PairGeometry", "DatabaseError", "ColmapDatabase", "verify_pair",
           "verify_tasks", "verify_database", "pair_id_from_images", "images_from_pair_id", "pair_seed",
           "undistort_points", "CONFIGURATIONS", "KEEP_FIELDS", "strip_geometry"]

# The per-pair report fields a caller may keep (:func:`verify_database`'s ``keep``): the inlier matches, the
# models (F, E, H), the pose (qvec, tvec), the stats (E/F/H inlier counts). The pair id, configuration, reason
# and the match and inlier counts are always kept.
KEEP_FIELDS = ("inlier_matches", "models", "pose", "stats")

# COLMAP's TwoViewGeometry::ConfigurationType codes.
CONFIGURATIONS = {"UNDEFINED": 0, "DEGENERATE": 1, "CALIBRATED": 2, "UNCALIBRATED": 3, "PLANAR": 4, "PANORAMIC": 5,
                  "PLANAR_OR_PANORAMIC": 6, "WATERMARK": 7, "MULTIPLE": 8, "CALIBRATED_RIG": 9}
_CONFIG_NAMES = {v: k for k, v in CONFIGURATIONS.items()}
_PINHOLE_MODELS = (0, 1)      # SIMPLE_PINHOLE, PINHOLE: no distortion
_SPHERICAL_MODELS = (17,)     # EQUIRECTANGULAR: no image plane
_MAX_IMAGE_ID = 2147483647    # COLMAP's kMaxNumImages: pair_id = id1 * kMax + id2 (id1 < id2)
_REQUIRED = {"cameras": ("camera_id", "model", "width", "height", "params", "prior_focal_length"),
             "images": ("image_id", "name", "camera_id"),
             "keypoints": ("image_id", "rows", "cols", "data"),
             "matches": ("pair_id", "rows", "cols", "data"),
             "two_view_geometries": ("pair_id", "rows", "cols", "data", "config")}


# A matches row without a geometry: a primary-key lookup per row (a NOT IN subquery was materialized again for
# every chunk, a cost growing with the rows written: 0.45 s a chunk at 100,000).
_UNVERIFIED = (" AND NOT EXISTS (SELECT 1 FROM two_view_geometries AS g WHERE g.pair_id = matches.pair_id)")


class DatabaseError(ValueError):
    """The file is not a COLMAP database nefsac can verify (missing, corrupt, foreign, locked, read-only)."""


def pair_id_from_images(image_id1: int, image_id2: int) -> int:
    """COLMAP's pair id (the smaller image id first)."""
    a, b = (image_id1, image_id2) if image_id1 < image_id2 else (image_id2, image_id1)
    return int(a) * _MAX_IMAGE_ID + int(b)


def images_from_pair_id(pair_id: int) -> Tuple[int, int]:
    """(image_id1, image_id2) of a COLMAP pair id."""
    return int(pair_id // _MAX_IMAGE_ID), int(pair_id % _MAX_IMAGE_ID)


_M64 = (1 << 64) - 1


def _splitmix64(x: int) -> int:
    x = (x + 0x9E3779B97F4A7C15) & _M64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _M64
    return x ^ (x >> 31)


def pair_seed(seed: int, pair_id: int) -> int:
    """The seed of one pair's estimates: a hash of (``seed``, ``pair_id``), in [0, 2**63)."""
    return _splitmix64(_splitmix64(int(seed) & _M64) ^ (int(pair_id) & _M64)) >> 1


@dataclass
class VerifyOptions:
    """Options of the verification (COLMAP's ``TwoViewGeometryOptions`` defaults where COLMAP has the option).

    Attributes:
        threshold: inlier threshold [pixels]: Sampson error for E (in the undistorted image) and F, transfer
            error in image 2 for H. COLMAP's ``max_error``. Default 4.0.
        min_num_inliers: fewer inliers than this make a pair DEGENERATE. Default 15.
        min_E_F_inlier_ratio: a calibrated pair is CALIBRATED when E keeps more than this share of F's inliers,
            else it is verified as uncalibrated (wrong intrinsics). Default 0.95.
        max_H_inlier_ratio: more H inliers than this share of the epipolar model's make the pair PLANAR or
            PANORAMIC. Default 0.8.
        check_fundamental: estimate F beside E for calibrated pairs (COLMAP's E/F test), unless E holds more
            than ``min_E_F_inlier_ratio`` of all the matches (then the test passes whatever F finds; the
            inliers are E's, where COLMAP would take F's if F had more); False trusts the intrinsics. Default
            True.
        detect_watermark: COLMAP's watermark test (inliers in the image border moving by one translation).
            Default True.
        watermark_border_size, watermark_min_inlier_ratio, watermark_max_error: its parameters (share of the
            image diagonal, share of the inliers, pixels). Defaults 0.1, 0.7, 4.0.
        panoramic_tolerance: a calibrated homography K2^-1 H K1 whose singular values spread by less than this
            share of the middle one is a rotation: PANORAMIC, else PLANAR. Default 1e-2.
        compute_pose: write cam2_from_cam1 (qvec, tvec) for calibrated pairs. Default True.
        seed: the run's seed; pair p's estimates use :func:`pair_seed` (seed, p). Default 0.
        filter: NeFSAC sample filter of the estimators ('photo', 'driving', a path, None), in its adaptive mode:
            used on a pair only where it pays. Default 'photo'.
        ransac: further :class:`nefsac.RansacOptions` keywords of the estimators (not threshold, seed, filter).
        chunk_size: pairs read, verified and written per transaction. Default 256.
    """

    threshold: float = 4.0
    min_num_inliers: int = 15
    min_E_F_inlier_ratio: float = 0.95
    max_H_inlier_ratio: float = 0.8
    check_fundamental: bool = True
    detect_watermark: bool = True
    watermark_border_size: float = 0.1
    watermark_min_inlier_ratio: float = 0.7
    watermark_max_error: float = 4.0
    panoramic_tolerance: float = 1e-2
    compute_pose: bool = True
    seed: int = 0
    filter: Any = "photo"
    ransac: Dict[str, Any] = field(default_factory=dict)
    chunk_size: int = 256

    def __post_init__(self) -> None:
        def pos(name, v, lo=0.0, hi=None, strict=True):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
            if (v <= lo if strict else v < lo) or (hi is not None and v > hi):
                raise ValueError(f"{name} must be in {'(' if strict else '['}{lo}, {hi if hi is not None else 'inf'}"
                                 f"], got {v!r}")
        pos("threshold", self.threshold)
        pos("min_E_F_inlier_ratio", self.min_E_F_inlier_ratio, hi=1.0, strict=False)
        pos("max_H_inlier_ratio", self.max_H_inlier_ratio, hi=1.0, strict=False)
        pos("watermark_border_size", self.watermark_border_size, hi=0.5, strict=False)
        pos("watermark_min_inlier_ratio", self.watermark_min_inlier_ratio, hi=1.0, strict=False)
        pos("watermark_max_error", self.watermark_max_error)
        pos("panoramic_tolerance", self.panoramic_tolerance, strict=False)
        for name in ("min_num_inliers", "chunk_size", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < (1 if name == "chunk_size" else 0):
                raise ValueError(f"{name} must be a {'positive' if name == 'chunk_size' else 'non-negative'} "
                                 f"integer, got {v!r}")
        for name in ("check_fundamental", "detect_watermark", "compute_pose"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if not isinstance(self.ransac, dict):
            raise ValueError(f"ransac must be a dict of nefsac.RansacOptions keywords, got {type(self.ransac).__name__}")
        from .options import FilterOptions
        bad = [k for k in self.ransac if k in ("threshold", "seed")
               or k == "filter" and not isinstance(self.ransac[k], (dict, FilterOptions))]  # the group is welcome
        if bad:
            raise ValueError(f"ransac: {bad[0]!r} is a VerifyOptions field, set it there")
        from .options import RansacOptions
        RansacOptions(**self.ransac)  # unknown keys and bad values fail here, naming the option

    def replace(self, **changes: Any) -> "VerifyOptions":
        return dataclasses.replace(self, **changes)


@dataclass
class PairTask:
    """One pair's input to :func:`verify_pair` (picklable: the unit a worker gets).

    ``x1``/``x2``: (m, 2) float64 matched keypoints in pixels of the undistorted images (the raw keypoints where
    the camera has no distortion), ``raw1``/``raw2`` the raw ones (watermark test), ``matches`` (m, 2) uint32
    keypoint indices. ``K1``/``K2``: pinhole matrices, ``calibrated`` whether both cameras have a prior focal
    length. ``threshold``/``seed``: None takes the options' (the seed then from :func:`pair_seed`).
    ``error``: a reason the pair cannot be verified (bad camera, corrupt blob), set when the task was built."""

    pair_id: int
    matches: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    raw1: np.ndarray
    raw2: np.ndarray
    K1: np.ndarray
    K2: np.ndarray
    size1: Tuple[int, int]
    size2: Tuple[int, int]
    calibrated: bool
    threshold: Optional[float] = None
    seed: Optional[int] = None
    error: Optional[str] = None


@dataclass
class PairGeometry:
    """One pair's verified geometry, as written to ``two_view_geometries``.

    ``config``: COLMAP's configuration code (:data:`CONFIGURATIONS`), ``inlier_matches`` (k, 2) uint32,
    F/E/H (3, 3) or None, ``qvec`` (w, x, y, z) and ``tvec`` of cam2_from_cam1 or None, ``reason``: why a
    DEGENERATE pair is one ('verified' otherwise), ``num_matches``: the raw matches, ``num_inliers``: the inlier
    matches (kept when :func:`strip_geometry` drops them), ``stats``: ``E_inliers``, ``F_inliers``, ``H_inliers``
    of the estimators run (None where none ran)."""

    pair_id: int
    config: int
    inlier_matches: np.ndarray
    F: Optional[np.ndarray] = None
    E: Optional[np.ndarray] = None
    H: Optional[np.ndarray] = None
    qvec: Optional[np.ndarray] = None
    tvec: Optional[np.ndarray] = None
    reason: str = "verified"
    num_matches: int = 0
    stats: Optional[Dict[str, int]] = None
    num_inliers: int = -1

    def __post_init__(self) -> None:
        if self.num_inliers < 0 and self.inlier_matches is not None:
            self.num_inliers = int(self.inlier_matches.shape[0])

    @property
    def config_name(self) -> str:
        return _CONFIG_NAMES.get(self.config, str(self.config))

    def same_as(self, other: "PairGeometry") -> bool:
        """Bit-identical rows (what the engines' agreement means)."""
        def eq(a, b):
            return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))
        return (self.pair_id == other.pair_id and self.config == other.config and self.reason == other.reason
                and all(eq(getattr(self, k), getattr(other, k)) for k in ("inlier_matches", "F", "E", "H", "qvec",
                                                                           "tvec")))


def _degenerate(task_or_id: Any, reason: str, num_matches: int = 0,
                stats: Optional[Dict[str, int]] = None) -> PairGeometry:
    pid = task_or_id.pair_id if isinstance(task_or_id, PairTask) else int(task_or_id)
    return PairGeometry(pid, CONFIGURATIONS["DEGENERATE"], np.zeros((0, 2), np.uint32), reason=reason,
                        num_matches=num_matches, stats=stats)


def _check_keep(keep: Any) -> Tuple[str, ...]:
    if isinstance(keep, str):
        keep = (keep,)
    try:
        keep = tuple(keep)
    except TypeError:
        raise ValueError(f"keep must be a sequence of {', '.join(KEEP_FIELDS)}, got {keep!r}") from None
    bad = [k for k in keep if k not in KEEP_FIELDS]
    if bad:
        raise ValueError(f"keep: unknown field {bad[0]!r}; valid: {', '.join(KEEP_FIELDS)}")
    return keep


def strip_geometry(g: PairGeometry, keep: Sequence[str] = KEEP_FIELDS) -> PairGeometry:
    """``g`` without the fields not in ``keep`` (:data:`KEEP_FIELDS`; the dropped ones are None): the
    per-pair report a caller keeps in memory. ``g`` itself when everything is kept."""
    keep = _check_keep(keep)
    if len(set(keep)) == len(KEEP_FIELDS):
        return g
    models, pose = "models" in keep, "pose" in keep
    return PairGeometry(g.pair_id, g.config, g.inlier_matches if "inlier_matches" in keep else None,
                        F=g.F if models else None, E=g.E if models else None, H=g.H if models else None,
                        qvec=g.qvec if pose else None, tvec=g.tvec if pose else None, reason=g.reason,
                        num_matches=g.num_matches, stats=g.stats if "stats" in keep else None,
                        num_inliers=g.num_inliers)


# ---------------------------------------------------------------------------------------------------------------
# The per-pair function


class _Estimators:
    """The native options and filters of a run, made once per process (a worker keeps them: the filter's weights
    stay loaded), with the per-pair threshold and seed applied to a copy of the parsed options' dict."""

    def __init__(self, options: VerifyOptions):
        from . import _api, _core
        from .options import RansacOptions
        self._core = _core
        self.base: Dict[str, Dict[str, Any]] = {}
        self.filters: Dict[str, Tuple[Any, Any]] = {}
        for problem in ("E", "F"):
            o = RansacOptions(**options.ransac, threshold=options.threshold, seed=0)
            self.base[problem] = o._native()
            self.filters[problem] = _api._with_filter(None, o, options.filter, o._models.get("prior", True), problem,
                                                      "photo")[1:3]

    def native(self, problem: str, threshold: float, seed: int):
        d = dict(self.base[problem])
        d["threshold"] = float(threshold)
        d["seed"] = int(seed)
        return self._core._NativeOptions(d)

    def essential(self, x1, x2, K1, K2, threshold, seed):
        flt, pri = self.filters["E"]
        return self._core.estimate_essential(x1, x2, K1, K2, None, self.native("E", threshold, seed), flt, pri)

    def fundamental(self, x1, x2, size1, size2, threshold, seed):
        flt, pri = self.filters["F"]
        return self._core.estimate_fundamental(x1, x2, None, self.native("F", threshold, seed), size1[0], size1[1],
                                               size2[0], size2[1], flt, pri)


_ESTIMATORS: Dict[Tuple, _Estimators] = {}


def _options_key(o: VerifyOptions) -> Tuple:
    flt = o.filter if isinstance(o.filter, (str, type(None), os.PathLike)) else id(o.filter)
    return (o.threshold, flt, tuple(sorted((k, repr(v)) for k, v in o.ransac.items())))


def _estimators(options: VerifyOptions) -> _Estimators:
    key = _options_key(options)
    e = _ESTIMATORS.get(key)
    if e is None:
        if len(_ESTIMATORS) > 8:
            _ESTIMATORS.clear()
        e = _ESTIMATORS[key] = _Estimators(options)
    return e


def _quat_from_R(R: np.ndarray) -> np.ndarray:
    """(w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    t = np.trace(R)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q, np.float64)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def _transfer_inliers(H: np.ndarray, x1: np.ndarray, x2: np.ndarray, threshold: float) -> np.ndarray:
    p = x1 @ H[:, :2].T + H[:, 2]
    w = p[:, 2]
    ok = np.abs(w) > 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        d = (p[:, :2] / w[:, None]) - x2
        e2 = np.einsum("ij,ij->i", d, d)
    return ok & (e2 <= threshold * threshold)


def _homography_iterations(ratio: float, confidence: float = 0.9999) -> int:
    """Samples that find, with ``confidence``, an all-inlier 4-point sample where ``ratio`` of the points fit
    one homography; three times that, at least 20."""
    p = max(min(ratio, 0.999), 0.05) ** 4
    return max(20, int(3 * np.ceil(np.log(1 - confidence) / np.log(1 - p))))


def _fit_homography(x1: np.ndarray, x2: np.ndarray, mask: np.ndarray, threshold: float, ratio: float = 0.8,
                    seed: int = 0):
    """H fitted to the epipolar inliers (the robust loop of :func:`nefsac.estimate_homography`,
    the GIL released) and counted (transfer error in image 2 under the threshold) on every match: (H in pixels,
    inlier mask) or (None, None).

    The test asks only whether more than ``ratio`` of the epipolar inliers fit one H, so the run draws at most
    the samples that find such an H with probability 0.9999 (:func:`_homography_iterations`: 51 at 0.8), and
    fewer where its own termination (confidence 0.9999 at the best H's inlier ratio) comes first. Its local
    optimization is the IRLS weighted-DLT refits alone (no inner sampling, polish or Levenberg-Marquardt step):
    the count needs no more, and the test takes about a third of the full default's time per pair."""
    from . import _core  # noqa: PLC0415
    idx = np.flatnonzero(mask)
    if idx.size < 5:
        return None, None
    r = _core.estimate_homography(np.ascontiguousarray(x1[idx]), np.ascontiguousarray(x2[idx]), None,
                                  {"threshold": float(threshold), "confidence": 0.9999, "min_iterations": 0,
                                   "max_iterations": _homography_iterations(ratio),
                                   "seed": int(seed) & (2**64 - 1), "local_optimization": "lo",
                                   "lo_iterations": 0, "final_lo_rounds": 0, "final_refinement": False})
    if not r["success"]:
        return None, None
    H = np.asarray(r["model"], np.float64)
    return H, _transfer_inliers(H, x1, x2, threshold)


def _is_watermark(task: PairTask, mask: np.ndarray, o: VerifyOptions) -> bool:
    n = int(mask.sum())
    if n == 0:
        return False
    p1, p2 = task.raw1[mask], task.raw2[mask]

    def outside(p, size):
        b = o.watermark_border_size * float(np.hypot(*size))
        return ((p[:, 0] < b) | (p[:, 1] < b) | (p[:, 0] > size[0] - b) | (p[:, 1] > size[1] - b))
    border = outside(p1, task.size1) & outside(p2, task.size2)
    if border.sum() / n < o.watermark_min_inlier_ratio:
        return False
    d = p2 - p1  # a translation model: the best of (deterministically) spread candidate displacements
    cands = d[np.linspace(0, n - 1, min(n, 64)).astype(int)]
    best = 0
    e2 = o.watermark_max_error ** 2
    for c in cands:
        best = max(best, int((np.sum((d - c) ** 2, axis=1) <= e2).sum()))
    return best / n >= o.watermark_min_inlier_ratio


def verify_pair(task: PairTask, options: Optional[VerifyOptions] = None) -> PairGeometry:
    """Verifies one pair (a pure function of the task and the options; never raises on data: a pair that
    cannot be verified is DEGENERATE with a ``reason``)."""
    o = options or VerifyOptions()
    m = int(task.matches.shape[0])
    if task.error is not None:
        return _degenerate(task, task.error, m)
    if m < max(o.min_num_inliers, 8):
        return _degenerate(task, "too_few_matches", m)
    thr = o.threshold if task.threshold is None else float(task.threshold)
    if not (np.isfinite(thr) and thr > 0):
        return _degenerate(task, "bad_threshold", m)
    seed = pair_seed(o.seed, task.pair_id) if task.seed is None else int(task.seed)
    est = _estimators(o)
    x1, x2 = task.x1, task.x2
    try:
        e = est.essential(x1, x2, task.K1, task.K2, thr, seed) if task.calibrated else None
        # F for the E/F test, unless E's inliers alone pass it: F cannot hold more than the m matches, so
        # nE / m > min_E_F_inlier_ratio decides the test without F
        need_f = not task.calibrated or (o.check_fundamental and not (
            e["success"] and e["num_inliers"] > o.min_E_F_inlier_ratio * m))
        f = est.fundamental(x1, x2, task.size1, task.size2, thr, seed) if need_f else None
    except (ValueError, RuntimeError) as ex:  # e.g. a camera matrix the core refuses
        return _degenerate(task, f"estimator_error: {ex}", m)
    nE = int(e["num_inliers"]) if (e is not None and e["success"]) else 0
    nF = int(f["num_inliers"]) if (f is not None and f["success"]) else 0
    min_in = o.min_num_inliers
    cfg = CONFIGURATIONS
    E_ok = e is not None and e["success"] and nE >= min_in and (f is None or nF == 0 or nE / nF > o.min_E_F_inlier_ratio)
    if E_ok:
        use_F = f is not None and nF > nE
        mask, n_best = (f["inliers"], nF) if use_F else (e["inliers"], nE)
        config = cfg["CALIBRATED"]
    elif f is not None and f["success"] and nF >= min_in:
        mask, n_best, config = f["inliers"], nF, cfg["UNCALIBRATED"]
    else:  # COLMAP's last resort: a homography on every match (a pure rotation defeats E and F)
        mask, n_best, config = np.ones(m, bool), 0, cfg["DEGENERATE"]
    H, h_mask = _fit_homography(x1, x2, mask, thr, o.max_H_inlier_ratio if n_best else 0.25, seed)
    nH = int(h_mask.sum()) if h_mask is not None else 0
    stats = {"E_inliers": nE, "F_inliers": nF, "H_inliers": nH}
    if config == cfg["DEGENERATE"]:
        if nH < min_in:
            reasons = [r["reason"] for r in (e, f) if r is not None and not r["success"]]
            return _degenerate(task, reasons[0] if reasons else "too_few_inliers", m, stats)
        n_best = 0
    R = t = None
    if config == cfg["CALIBRATED"] and o.compute_pose:
        R, t = np.asarray(e["R"]), np.asarray(e["t"])
    if n_best == 0 or nH / n_best > o.max_H_inlier_ratio:
        if nH > n_best:
            mask, n_best = h_mask, nH
        config = cfg["PLANAR_OR_PANORAMIC"]
        if task.calibrated:
            Hn = np.linalg.inv(task.K2) @ H @ task.K1
            s = np.linalg.svd(Hn, compute_uv=False)
            if (s[0] - s[2]) / s[1] < o.panoramic_tolerance:
                config = cfg["PANORAMIC"]
                if o.compute_pose:
                    U, _, Vt = np.linalg.svd(Hn * np.sign(np.linalg.det(Hn)))
                    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
                    t = np.zeros(3)
            else:
                config = cfg["PLANAR"]
                if not E_ok:
                    R = t = None
    mask = np.asarray(mask, bool)
    if o.detect_watermark and _is_watermark(task, mask, o):
        config = cfg["WATERMARK"]
        R = t = None
    g = PairGeometry(task.pair_id, config, np.ascontiguousarray(task.matches[mask], np.uint32), num_matches=m,
                     stats=stats)
    if f is not None and f["success"]:
        g.F = np.asarray(f["model"], np.float64)
    if e is not None and e["success"]:
        g.E = np.asarray(e["model"], np.float64)
    g.H = None if H is None else np.asarray(H, np.float64)
    if R is not None:
        g.qvec, g.tvec = _quat_from_R(R), np.asarray(t, np.float64).reshape(3)
    return g


def verify_tasks(tasks: Sequence[PairTask], options: Optional[VerifyOptions] = None, threads: int = 1,
                 pool: Optional[ThreadPoolExecutor] = None, keep: Sequence[str] = KEEP_FIELDS) -> List[PairGeometry]:
    """:func:`verify_pair` over many tasks on ``threads`` threads (the native estimators release the GIL);
    ``keep``: the fields of each result to keep (:func:`strip_geometry`; the default keeps all)."""
    o = options or VerifyOptions()
    keep = _check_keep(keep)
    _estimators(o)  # load the filters before the threads start

    def one(t):
        return strip_geometry(verify_pair(t, o), keep)
    if pool is not None:
        return list(pool.map(one, tasks))
    if threads <= 1 or len(tasks) <= 1:
        return [one(t) for t in tasks]
    with ThreadPoolExecutor(threads) as p:
        return list(p.map(one, tasks))


# ---------------------------------------------------------------------------------------------------------------
# Cameras


def undistort_points(camera: Any, points: Any) -> Tuple[np.ndarray, np.ndarray]:
    """Pixels of the undistorted image and the pinhole matrix K of a camera.

    ``camera``: a ``pycolmap.Camera`` or a dict ``{"model": name or COLMAP model id, "width", "height",
    "params": [...]}`` (COLMAP's parameter order, e.g. SIMPLE_RADIAL f, cx, cy, k). The points go through the
    camera model to normalized coordinates (``cam_from_img``) and back through K (the model's focal lengths and
    principal point), so an estimate on them reads its threshold in pixels of the undistorted image.
    """
    import pycolmap  # noqa: PLC0415
    cam = _pycolmap_camera(camera) if not isinstance(camera, pycolmap.Camera) else camera
    x = np.ascontiguousarray(np.asarray(points, np.float64).reshape(-1, 2))
    K = np.asarray(cam.calibration_matrix(), np.float64)
    if int(cam.model.value) in _PINHOLE_MODELS:
        return x.copy(), K
    n = np.asarray(cam.cam_from_img(x), np.float64).reshape(-1, 2)
    return np.ascontiguousarray(n @ K[:2, :2].T + K[:2, 2]), K


def _pycolmap_camera(d: Dict[str, Any]):
    import pycolmap  # noqa: PLC0415
    if not isinstance(d, dict):
        raise ValueError(f"camera must be a pycolmap.Camera or a dict (model, width, height, params), got "
                         f"{type(d).__name__}")
    try:
        model = d["model"]
        model = pycolmap.CameraModelId(int(model)) if isinstance(model, (int, np.integer)) else \
            pycolmap.CameraModelId.__members__[str(model)]
        cam = pycolmap.Camera(model=model, width=int(d["width"]), height=int(d["height"]),
                              params=np.asarray(d["params"], np.float64))
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"camera: {e!r} (a dict with model, width, height, params)") from None
    if not cam.verify_params():
        raise ValueError(f"camera: {len(d['params'])} params do not fit the model {model.name}")
    return cam


@dataclass
class _Camera:
    K: np.ndarray
    size: Tuple[int, int]
    calibrated: bool
    distorted: bool
    cam: Any = None
    error: Optional[str] = None


# ---------------------------------------------------------------------------------------------------------------
# The database


class ColmapDatabase:
    """A COLMAP database opened for verification: cameras and images read at once, keypoints per image on
    demand (a bounded cache), matches streamed in chunks, geometries written in transactions."""

    def __init__(self, path: Any, timeout: float = 10.0, keypoint_cache: int = 4096):
        self.path = os.fspath(path)
        if not os.path.isfile(self.path):
            raise DatabaseError(f"{self.path}: no such file")
        with open(self.path, "rb") as fh:
            head = fh.read(16)
        if head != b"SQLite format 3\x00":
            raise DatabaseError(f"{self.path}: not an SQLite database (a COLMAP database is one)")
        try:
            self.con = sqlite3.connect(self.path, timeout=timeout, isolation_level=None, check_same_thread=False)
            cols = {}
            for (name,) in self.con.execute("SELECT name FROM sqlite_master WHERE type='table'"):
                cols[name] = [r[1] for r in self.con.execute(f"PRAGMA table_info({name})")]
        except sqlite3.DatabaseError as e:
            raise DatabaseError(f"{self.path}: unreadable database ({e})") from None
        for table, need in _REQUIRED.items():
            if table not in cols:
                raise DatabaseError(f"{self.path}: not a COLMAP database (no table {table!r})")
            miss = [c for c in need if c not in cols[table]]
            if miss:
                raise DatabaseError(f"{self.path}: table {table!r} lacks the column(s) {miss} (a foreign schema)")
        self.tvg_columns = cols["two_view_geometries"]
        self._kp_cache: "OrderedDict[int, Tuple[np.ndarray, np.ndarray, int]]" = OrderedDict()
        self._kp_cache_size = int(keypoint_cache)
        try:
            self.cameras = self._read_cameras()
            self.images = {int(i): (int(c), str(n)) for i, n, c in
                           self.con.execute("SELECT image_id, name, camera_id FROM images")}
        except sqlite3.DatabaseError as e:
            raise DatabaseError(f"{self.path}: unreadable database ({e})") from None
        self.image_by_name = {n: i for i, (_, n) in self.images.items()}

    def close(self) -> None:
        self.con.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _read_cameras(self) -> Dict[int, _Camera]:
        import pycolmap  # noqa: PLC0415
        out = {}
        for cid, model, w, h, params, prior in self.con.execute(
                "SELECT camera_id, model, width, height, params, prior_focal_length FROM cameras"):
            size = (int(w), int(h))
            try:
                p = np.frombuffer(params, np.float64).copy() if params is not None else np.zeros(0)
                cam = pycolmap.Camera(model=pycolmap.CameraModelId(int(model)), width=size[0], height=size[1],
                                      params=p)
                if not cam.verify_params():
                    raise ValueError(f"{p.size} parameters do not fit the model")
                if int(model) in _SPHERICAL_MODELS:
                    out[int(cid)] = _Camera(np.eye(3), size, False, False, error="spherical_camera")
                    continue
                K = np.asarray(cam.calibration_matrix(), np.float64)
                if not (np.isfinite(K).all() and K[0, 0] > 0 and K[1, 1] > 0 and size[0] > 0 and size[1] > 0):
                    raise ValueError("invalid focal length or size")
                out[int(cid)] = _Camera(K, size, bool(prior), int(model) not in _PINHOLE_MODELS, cam)
            except (ValueError, TypeError) as e:
                out[int(cid)] = _Camera(np.eye(3), (max(size[0], 1), max(size[1], 1)), False, False,
                                        error=f"bad_camera: {e}")
        return out

    # -- pairs -------------------------------------------------------------------------------------------------

    def count_pairs(self, skip_verified: bool = False) -> int:
        q = "SELECT COUNT(*) FROM matches WHERE rows > 0"
        if skip_verified:
            q += _UNVERIFIED
        return int(self.con.execute(q).fetchone()[0])

    def iter_pair_ids(self, chunk: int, skip_verified: bool = False) -> Iterator[List[int]]:
        """Pair ids with matches, ascending, ``chunk`` at a time (keyset pagination: nothing stays open)."""
        last = -1
        extra = _UNVERIFIED if skip_verified else ""
        while True:
            ids = [int(r[0]) for r in self.con.execute(
                f"SELECT pair_id FROM matches WHERE pair_id > ? AND rows > 0{extra} ORDER BY pair_id LIMIT ?",
                (last, chunk))]
            if not ids:
                return
            yield ids
            last = ids[-1]

    def read_pairs_file(self, path: Any) -> List[Tuple[int, Optional[float]]]:
        """(pair id, threshold or None) of a pairs file: lines ``NAME1 NAME2 [THRESHOLD]`` (COLMAP's match list
        format; # comments and blank lines skipped). An unknown image name is a ValueError naming the line."""
        out, seen = [], set()
        try:
            fh = open(path, encoding="utf-8")
        except OSError as e:
            raise ValueError(f"pairs file {path}: {e.strerror}") from None
        with fh:
            for ln, line in enumerate(fh, 1):
                s = line.strip()
                if not s or s.startswith("#"):
                    continue
                parts = s.split()
                if len(parts) not in (2, 3):
                    raise ValueError(f"pairs file {path}:{ln}: expected 'NAME1 NAME2 [THRESHOLD]', got {s!r}")
                ids = []
                for name in parts[:2]:
                    if name not in self.image_by_name:
                        raise ValueError(f"pairs file {path}:{ln}: no image named {name!r} in the database")
                    ids.append(self.image_by_name[name])
                if ids[0] == ids[1]:
                    raise ValueError(f"pairs file {path}:{ln}: an image paired with itself")
                thr = None
                if len(parts) == 3:
                    try:
                        thr = float(parts[2])
                    except ValueError:
                        thr = float("nan")
                    if not (np.isfinite(thr) and thr > 0):
                        raise ValueError(f"pairs file {path}:{ln}: the threshold must be a positive number, got "
                                         f"{parts[2]!r}")
                pid = pair_id_from_images(*ids)
                if pid not in seen:
                    seen.add(pid)
                    out.append((pid, thr))
        return out

    # -- keypoints and tasks -----------------------------------------------------------------------------------

    def _keypoints(self, image_id: int) -> Tuple[np.ndarray, np.ndarray, Optional[str]]:
        hit = self._kp_cache.get(image_id)
        if hit is not None:
            self._kp_cache.move_to_end(image_id)
            return hit
        raw = und = np.zeros((0, 2))
        err = None
        row = self.con.execute("SELECT rows, cols, data FROM keypoints WHERE image_id = ?", (image_id,)).fetchone()
        if image_id not in self.images:
            err = "unknown_image"
        elif row is None:
            err = "no_keypoints"
        else:
            r, c, data = row
            if c < 2 or data is None or len(data) != r * c * 4:
                err = "corrupt_keypoints"
            else:
                raw = np.frombuffer(data, np.float32).reshape(r, c)[:, :2].astype(np.float64)
                if not np.isfinite(raw).all():
                    err = "corrupt_keypoints"
                cam = self.cameras.get(self.images[image_id][0])
                if cam is None:
                    err = "unknown_camera"
                elif err is None and cam.error is None:
                    und = undistort_points(cam.cam, raw)[0] if cam.distorted else raw
                    if not np.isfinite(und).all():  # a point the model cannot undistort
                        bad = ~np.isfinite(und).all(axis=1)
                        und = und.copy()
                        und[bad] = raw[bad]
        hit = (raw, und if err is None else raw, err)
        self._kp_cache[image_id] = hit
        if len(self._kp_cache) > self._kp_cache_size:
            self._kp_cache.popitem(last=False)
        return hit

    def tasks(self, pairs: Sequence[Tuple[int, Optional[float]]]) -> List[PairTask]:
        """The tasks of a chunk of (pair id, threshold or None)."""
        ids = [p for p, _ in pairs]
        rows = {}
        for i in range(0, len(ids), 900):  # SQLite's bound-parameter limit
            part = ids[i:i + 900]
            q = f"SELECT pair_id, rows, cols, data FROM matches WHERE pair_id IN ({','.join('?' * len(part))})"
            for pid, r, c, data in self.con.execute(q, part):
                rows[int(pid)] = (r, c, data)
        out = []
        for pid, thr in pairs:
            out.append(self._task(pid, rows.get(pid), thr))
        return out

    def _task(self, pid: int, row: Any, thr: Optional[float]) -> PairTask:
        i1, i2 = images_from_pair_id(pid)
        z = np.zeros((0, 2))
        empty = PairTask(pid, np.zeros((0, 2), np.uint32), z, z, z, z, np.eye(3), np.eye(3), (1, 1), (1, 1), False,
                         thr)
        if row is None:
            empty.error = "no_matches"
            return empty
        r, c, data = row
        if c != 2 or data is None or len(data) != r * c * 4:
            empty.error = "corrupt_matches"
            return empty
        matches = np.frombuffer(data, np.uint32).reshape(r, 2)
        empty.matches = matches
        if i1 not in self.images or i2 not in self.images:
            empty.error = "unknown_image"
            return empty
        c1, c2 = self.cameras.get(self.images[i1][0]), self.cameras.get(self.images[i2][0])
        if c1 is None or c2 is None:
            empty.error = "unknown_camera"
            return empty
        if c1.error or c2.error:
            empty.error = c1.error or c2.error
            return empty
        raw1, und1, e1 = self._keypoints(i1)
        raw2, und2, e2 = self._keypoints(i2)
        if e1 or e2:
            empty.error = e1 or e2
            return empty
        if r and (int(matches[:, 0].max()) >= raw1.shape[0] or int(matches[:, 1].max()) >= raw2.shape[0]):
            empty.error = "match_index_out_of_range"
            return empty
        a, b = matches[:, 0], matches[:, 1]
        return PairTask(pid, matches, np.ascontiguousarray(und1[a]), np.ascontiguousarray(und2[b]), raw1[a], raw2[b],
                        c1.K, c2.K, c1.size, c2.size, c1.calibrated and c2.calibrated, thr)

    # -- writing -----------------------------------------------------------------------------------------------

    def _row(self, g: PairGeometry) -> Dict[str, Any]:
        def blob(a):
            return None if a is None else np.ascontiguousarray(a, np.float64).tobytes()
        im = np.ascontiguousarray(g.inlier_matches, np.uint32)
        return {"pair_id": int(g.pair_id), "rows": int(im.shape[0]), "cols": 2, "data": im.tobytes(),
                "config": int(g.config), "F": blob(g.F), "E": blob(g.E), "H": blob(g.H), "qvec": blob(g.qvec),
                "tvec": blob(g.tvec)}

    def write(self, geometries: Sequence[PairGeometry]) -> None:
        """Writes (replaces) the rows of ``geometries`` in one transaction: all or none of them."""
        if not geometries:
            return
        rows = [self._row(g) for g in geometries]
        cols = [c for c in rows[0] if c in self.tvg_columns]
        sql = (f"INSERT OR REPLACE INTO two_view_geometries ({','.join(cols)}) "
               f"VALUES ({','.join('?' * len(cols))})")
        try:
            self.con.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as e:
            raise DatabaseError(f"{self.path}: cannot write ({e}; another process holds the database?)") from None
        try:
            self.con.executemany(sql, [tuple(r[c] for c in cols) for r in rows])
            self.con.execute("COMMIT")
        except BaseException as e:
            try:
                self.con.execute("ROLLBACK")
            except sqlite3.Error:
                pass
            if isinstance(e, sqlite3.Error):
                raise DatabaseError(f"{self.path}: write failed, nothing of this chunk written ({e})") from None
            raise

    def check_writable(self) -> None:
        """A clear DatabaseError now, not after the first chunk's work, when the database cannot be written."""
        try:
            self.con.execute("BEGIN IMMEDIATE")
            self.con.execute("ROLLBACK")
        except sqlite3.OperationalError as e:
            raise DatabaseError(f"{self.path}: cannot write ({e}; another process holds the database, or the "
                                f"file is read-only)") from None


# ---------------------------------------------------------------------------------------------------------------
# The run


@dataclass
class Summary:
    pairs: int = 0
    verified: int = 0
    seconds: float = 0.0
    configs: Dict[str, int] = field(default_factory=dict)
    reasons: Dict[str, int] = field(default_factory=dict)
    reports: Optional[List[PairGeometry]] = None  # per-pair reports (verify_database's return_reports)
    keep: Tuple[str, ...] = ()

    def add(self, g: PairGeometry) -> None:
        if self.reports is not None:
            self.reports.append(strip_geometry(g, self.keep))
        self.pairs += 1
        name = g.config_name
        self.configs[name] = self.configs.get(name, 0) + 1
        if g.config != CONFIGURATIONS["DEGENERATE"]:
            self.verified += 1
        else:
            key = g.reason.split(":")[0]
            self.reasons[key] = self.reasons.get(key, 0) + 1

    def line(self) -> str:
        cfg = ", ".join(f"{k.lower()} {v}" for k, v in sorted(self.configs.items()))
        why = ", ".join(f"{k} {v}" for k, v in sorted(self.reasons.items()))
        rate = self.pairs / self.seconds if self.seconds > 0 else 0.0
        return (f"pairs {self.pairs}, verified {self.verified} ({cfg or 'none'})"
                + (f", degenerate: {why}" if why else "") + f", {self.seconds:.2f} s ({rate:.1f} pairs/s)")


class Progress:
    """A one-line progress bar on a stream (stderr), redrawn at most every ``interval`` seconds."""

    def __init__(self, total: int, stream: Any = None, interval: float = 0.25, enabled: bool = True):
        self.total, self.done, self.t0 = total, 0, time.perf_counter()
        self.stream = stream if stream is not None else sys.stderr
        self.interval, self.enabled, self._last = interval, enabled, 0.0

    def update(self, n: int) -> None:
        self.done += n
        now = time.perf_counter()
        if self.enabled and (now - self._last >= self.interval or self.done >= self.total):
            self._last = now
            frac = self.done / self.total if self.total else 1.0
            bar = "#" * int(30 * frac)
            rate = self.done / max(now - self.t0, 1e-9)
            self.stream.write(f"\rverify [{bar:<30}] {self.done}/{self.total} pairs {rate:.0f}/s")
            self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _chunks(db: ColmapDatabase, pairs: Optional[Sequence[Tuple[int, Optional[float]]]], chunk: int,
            skip_verified: bool) -> Iterator[List[Tuple[int, Optional[float]]]]:
    if pairs is None:
        for ids in db.iter_pair_ids(chunk, skip_verified):
            yield [(p, None) for p in ids]
        return
    todo = list(pairs)
    if skip_verified:
        done = set()
        ids = [p for p, _ in todo]
        for i in range(0, len(ids), 900):
            part = ids[i:i + 900]
            done.update(int(r[0]) for r in db.con.execute(
                f"SELECT pair_id FROM two_view_geometries WHERE pair_id IN ({','.join('?' * len(part))})", part))
        todo = [p for p in todo if p[0] not in done]
    for i in range(0, len(todo), chunk):
        yield todo[i:i + chunk]


def verify_database(path: Any, pairs_file: Any = None, options: Optional[VerifyOptions] = None, threads: int = 0,
                    engine: str = "threads", address: Optional[str] = None, overwrite: bool = False,
                    progress: Any = None, shard_dir: Any = None, tasks_per_chunk: Optional[int] = None,
                    on_chunk: Optional[Callable[[int], None]] = None, return_reports: bool = False,
                    keep: Sequence[str] = ("stats",)) -> Summary:
    """Verifies the matched pairs of a COLMAP database and writes their ``two_view_geometries``.

    Args:
        path: the database.
        pairs_file: verify only these pairs (lines ``NAME1 NAME2 [THRESHOLD]``); None: every pair with matches.
        options: :class:`VerifyOptions`.
        threads: worker threads (0: all cores) of the 'threads' engine, or Ray workers of the 'ray' engine
            (0: the cluster's CPUs).
        engine: 'threads' (this process) or 'ray' (:mod:`nefsac.distributed`; ``address`` as ``ray.init``'s).
        overwrite: re-verify pairs that already have a row (default: skip them, so a rerun resumes).
        progress: a stream for the progress bar (None: stderr; False: none).
        shard_dir: the Ray engine's shard folder (default: ``<database>.nefsac-shards``).
        on_chunk: called with the number of pairs after each chunk is written (tests, progress).
        return_reports: also return the per-pair reports (``Summary.reports``, :class:`PairGeometry` in the
            order written); False (the default) keeps only the counts, so memory does not grow with the pairs.
        keep: the fields of each report to keep, among :data:`KEEP_FIELDS` (default: the stats alone; the
            others are in the database). The writer gets every field whatever ``keep`` says; the Ray workers ship
            the stats only when kept.

    Returns:
        :class:`Summary` (pairs, verified, per-configuration counts, reasons, seconds, and the reports).

    Raises:
        DatabaseError: missing, corrupt, foreign, locked or read-only database. ValueError: bad options or pairs
        file.
    """
    o = options or VerifyOptions()
    if engine not in ("threads", "ray"):
        raise ValueError(f"engine must be 'threads' or 'ray', got {engine!r}")
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 0:
        raise ValueError(f"threads must be a non-negative integer (0: all cores), got {threads!r}")
    keep = _check_keep(keep)
    if engine == "ray":
        from .distributed import verify_database_ray  # noqa: PLC0415
        return verify_database_ray(path, pairs_file=pairs_file, options=o, workers=threads, address=address,
                                   overwrite=overwrite, progress=progress, shard_dir=shard_dir,
                                   tasks_per_chunk=tasks_per_chunk, on_chunk=on_chunk,
                                   return_reports=return_reports, keep=keep)
    threads = threads or (os.cpu_count() or 1)
    t0 = time.perf_counter()
    summary = Summary(reports=[] if return_reports else None, keep=keep)
    with ColmapDatabase(path) as db:
        db.check_writable()
        pairs = db.read_pairs_file(pairs_file) if pairs_file is not None else None
        total = (len(pairs) if pairs is not None else db.count_pairs(not overwrite))
        if pairs is not None and not overwrite:
            total = sum(len(c) for c in _chunks(db, pairs, 1 << 30, True))
        bar = Progress(total, stream=progress or None, enabled=progress is not False)
        _estimators(o)
        with ThreadPoolExecutor(threads) as pool:
            pending = None  # (future results) of the previous chunk: read the next chunk while it runs
            for chunk in _chunks(db, pairs, o.chunk_size, not overwrite):
                tasks = db.tasks(chunk)
                fut = [pool.submit(verify_pair, t, o) for t in tasks]
                if pending is not None:
                    _finish(db, pending, summary, bar, on_chunk)
                pending = fut
            if pending is not None:
                _finish(db, pending, summary, bar, on_chunk)
        bar.close()
    summary.seconds = time.perf_counter() - t0
    return summary


def _finish(db: ColmapDatabase, futures: List[Any], summary: Summary, bar: Progress,
            on_chunk: Optional[Callable[[int], None]]) -> None:
    geoms = [f.result() for f in futures]
    db.write(geoms)
    for g in geoms:
        summary.add(g)
    bar.update(len(geoms))
    if on_chunk is not None:
        on_chunk(len(geoms))


def read_geometries(path: Any) -> Dict[int, Tuple]:
    """Every ``two_view_geometries`` row as ``{pair_id: (rows, cols, data, config, F, E, H, qvec, tvec)}``
    (bytes as stored: what "the same rows" compares)."""
    with ColmapDatabase(path) as db:
        cols = [c for c in ("rows", "cols", "data", "config", "F", "E", "H", "qvec", "tvec") if c in db.tvg_columns]
        return {int(r[0]): tuple(r[1:]) for r in
                db.con.execute(f"SELECT pair_id, {','.join(cols)} FROM two_view_geometries ORDER BY pair_id")}
