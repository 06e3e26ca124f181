"""Labelled minimal-sample pools for training the NeFSAC filter.

Sources (each yields :class:`PairRecord`: pixel correspondences, intrinsics, image sizes, ground-truth pose):

* ``kitti``: real pairs of the shared KITTI 06 snippet (51 frames) matched with SIFT (cached). ``frames=(a, b)``
  keeps the pairs with both frames in [a, b] so that the rest can be held out (default: train on 0-30, test on
  31-50). Matches are computed once with ratio 0.9 and subset for stricter ratios (the ratio test is a threshold
  on the same nearest-neighbour ratio).
* ``strecha`` / ``tum``: real pairs of the shared Strecha scenes and TUM fr2/desk frames (SIFT, cached).
* ``synthetic``: synthetic scenes of the domain (:func:`nefsac.synthetic.make_pair`).
* ``poses``: real motion, synthetic structure (:mod:`nefsac.data.poses_only`): KITTI trajectories (driving; 02-10
  without 06, whose frames are our real test set), YFCC and MegaDepth (photo).

Synthetic pairs get a SIFT-like outlier structure (:func:`sift_like_outliers`): besides uniform random matches,
outliers are near-misses (the true match displaced by 3-40 px), repeated texture (displaced along the image rows by
a period of 10-90 px) and wrong matches to another keypoint of the image; inlier noise and inlier ratio are drawn
per pair.

:func:`build_pool` draws ``samples_per_pair`` minimal samples per pair (half uniformly at random, half among the
ground-truth inliers (Sampson < 2 px) to feed the pose branch, which is supervised on all-inlier samples only;
``inlier_fraction``; optionally ``near_fraction`` hard negatives: m - 1 ground-truth inliers and one outlier, the
samples a filter has to push down at the top of its ranking on hard pairs), labels them natively (:func:`nefsac.train.labels.label_samples`) and converts them to the
model's input convention: E: K^-1-normalized (x1, y1, x2, y2); F: each image scaled to [-1, 1] by its width and
height. A :class:`Pool` holds ``inputs`` (N, m, 4) float32, the raw errors, and the pair id of every sample.
"""
from __future__ import annotations

import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from .labels import SAMPLE_SIZE, label_samples

__all__ = ["PairRecord", "Pool", "kitti_pairs", "strecha_pairs", "tum_pairs", "synthetic_pairs", "pose_pairs",
           "sift_like_outliers", "build_pool", "label_pair", "pair_inputs", "default_sources", "shared_root"]

ERROR_KEYS = ("pose_error", "rot_error", "trans_error", "sampson", "driving_error", "photo_error")


@dataclass
class PairRecord:
    name: str
    x1: np.ndarray
    x2: np.ndarray
    K1: np.ndarray
    K2: np.ndarray
    size1: Tuple[int, int]
    size2: Tuple[int, int]
    R: np.ndarray
    t: np.ndarray
    source: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(len(self.x1))


@dataclass
class Pool:
    problem: str
    inputs: np.ndarray                    # (N, m, 4) float32, model input convention
    errors: Dict[str, np.ndarray]         # ERROR_KEYS -> (N,) float64
    pair_id: np.ndarray                   # (N,) int32 index into names
    names: List[str]
    summary: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(len(self.inputs))

    def subset(self, mask) -> "Pool":
        return Pool(self.problem, self.inputs[mask], {k: v[mask] for k, v in self.errors.items()},
                    self.pair_id[mask], self.names, dict(self.summary))

    def real_mask(self) -> np.ndarray:
        """Samples of real image pairs (SIFT matches: KITTI, Strecha, TUM)."""
        real = np.array([n.startswith(("kitti/", "strecha/", "tum/")) for n in self.names])
        return real[self.pair_id] if len(real) else np.zeros(len(self), bool)

    def oversample_real(self, times: int) -> "Pool":
        """The pool with the samples of real pairs repeated ``times`` times in all (1: unchanged)."""
        if times <= 1:
            return self
        idx = np.concatenate([np.arange(len(self))] + [np.flatnonzero(self.real_mask())] * (times - 1))
        return self.subset(idx)

    @classmethod
    def concat(cls, pools: Sequence["Pool"]) -> "Pool":
        """One pool of several (same problem); pair ids are renumbered."""
        if not pools or len({p.problem for p in pools}) != 1:
            raise ValueError("concat needs at least one pool, all of the same problem")
        offs = np.cumsum([0] + [len(p.names) for p in pools[:-1]])
        return cls(pools[0].problem, np.concatenate([p.inputs for p in pools]),
                   {k: np.concatenate([p.errors[k] for p in pools]) for k in pools[0].errors},
                   np.concatenate([p.pair_id + o for p, o in zip(pools, offs)]).astype(np.int32),
                   [n for p in pools for n in p.names],
                   {"pairs": sum(len(p.names) for p in pools), "samples": sum(len(p) for p in pools),
                    "parts": [p.summary for p in pools]})

    def save(self, path) -> None:
        np.savez(path, inputs=self.inputs, pair_id=self.pair_id, names=np.array(self.names),
                 problem=np.array(self.problem), **{f"err_{k}": v for k, v in self.errors.items()})

    @classmethod
    def load(cls, path) -> "Pool":
        with np.load(path, allow_pickle=False) as z:
            errs = {k[4:]: z[k] for k in z.files if k.startswith("err_")}
            names = [str(s) for s in z["names"]]
            return cls(str(z["problem"]), z["inputs"], errs, z["pair_id"], names,
                       {"pairs": len(names), "samples": int(len(z["inputs"])), "pool_file": str(path),
                        "real_pairs": int(sum(n.startswith(("kitti/", "strecha/", "tum/")) for n in names))})


def shared_root() -> Path:
    env = os.environ.get("NEFSAC_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[4] / "shared"


# ---------------------------------------------------------------------------------------------------------------
# Real pairs (SIFT, cached)
# ---------------------------------------------------------------------------------------------------------------
def _cached_only_cache():
    """A MatchCache that never computes: a missing entry raises LookupError (the pair is skipped)."""
    from ..data.cache import MatchCache  # noqa: PLC0415

    class _CachedOnly(MatchCache):
        def get_or_compute(self, key, compute, required=()):
            got = self.load(key, required)
            if got is None:
                raise LookupError(key)
            return got

    return _CachedOnly()


def _matched(pair, ratio: float, cache, max_features: int = 8000, match_ratio: float = 0.9):
    """SIFT matches of a pair (ratio-test subset of the ratio-0.9 matches). cache="only": cached pairs only."""
    from ..data.matching import match_sift, undistort_points  # noqa: PLC0415
    if cache == "only":
        cache = _cached_only_cache()
    mt = match_sift(pair.image1, pair.image2, max_features=max_features, ratio=max(match_ratio, ratio),
                    cache=cache)
    keep = mt.ratio < ratio
    x1, x2 = mt.x1[keep], mt.x2[keep]
    x1 = undistort_points(x1, pair.K1, pair.dist1)
    x2 = undistort_points(x2, pair.K2, pair.dist2)
    return x1, x2


def _record(pair, x1, x2, source, **meta):
    return PairRecord(name=pair.name, x1=np.ascontiguousarray(x1), x2=np.ascontiguousarray(x2),
                      K1=np.asarray(pair.K1, float), K2=np.asarray(pair.K2, float),
                      size1=tuple(int(v) for v in pair.image_size1), size2=tuple(int(v) for v in pair.image_size2),
                      R=np.asarray(pair.R, float), t=np.asarray(pair.t, float), source=source,
                      meta={**pair.meta, **meta})


def kitti_pairs(frames: Tuple[int, int] = (0, 30), gaps: Iterable[int] = range(1, 13), ratio: float = 0.8,
                root: Optional[Path] = None, cache=True, min_matches: int = 20, progress: bool = False
                ) -> List[PairRecord]:
    """Real pairs (i, i + gap) of the shared KITTI 06 snippet with both frames in [frames[0], frames[1]].
    ``cache``: True (default folder), a folder / MatchCache, None (no cache) or "only" (skip uncached pairs)."""
    from ..data.kitti import load_kitti_pairs  # noqa: PLC0415
    root = Path(root) if root is not None else shared_root() / "data" / "kitti"
    lo, hi = frames
    pairs = [p for p in load_kitti_pairs(root, "06", gaps=list(gaps), stride=1)
             if p.meta["frame1"] >= lo and p.meta["frame2"] <= hi]
    out = []
    for p in _progress(pairs, progress, "kitti SIFT"):
        try:
            x1, x2 = _matched(p, ratio, cache)
        except LookupError:
            continue
        if len(x1) >= min_matches:
            out.append(_record(p, x1, x2, "kitti", ratio=ratio))
    return out


def strecha_pairs(gaps: Iterable[int] = (1, 2), ratio: float = 0.8, root: Optional[Path] = None, cache=True,
                  max_features: int = 8000, progress: bool = False) -> List[PairRecord]:
    from ..data.strecha import list_scenes, load_strecha_pairs  # noqa: PLC0415
    root = Path(root) if root is not None else shared_root() / "data" / "strecha"
    out = []
    if not root.is_dir():
        return out
    pairs = [p for s in list_scenes(root) for p in load_strecha_pairs(s, gaps=list(gaps)) if p.image1]
    for p in _progress(pairs, progress, "strecha SIFT"):
        x1, x2 = _matched(p, ratio, cache, max_features)
        if len(x1) >= 20:
            out.append(_record(p, x1, x2, "strecha", ratio=ratio))
    return out


def tum_pairs(gaps: Iterable[int] = (2, 4, 6), ratio: float = 0.8, root: Optional[Path] = None, cache=True,
              progress: bool = False) -> List[PairRecord]:
    from ..data.tum import load_tum_pairs  # noqa: PLC0415
    root = Path(root) if root is not None else shared_root() / "data" / "tum-fr2-desk"
    out = []
    try:
        pairs = [p for p in load_tum_pairs(root, gaps=list(gaps), camera="fr2") if p.image1]
    except (FileNotFoundError, OSError, ValueError):
        return out
    for p in _progress(pairs, progress, "tum SIFT"):
        x1, x2 = _matched(p, ratio, cache)
        if len(x1) >= 20:
            out.append(_record(p, x1, x2, "tum", ratio=ratio))
    return out


# ---------------------------------------------------------------------------------------------------------------
# Synthetic pairs with SIFT-like outliers
# ---------------------------------------------------------------------------------------------------------------
def sift_like_outliers(rng, x1, x2, n_out, size2, mix=(0.3, 0.2, 0.3, 0.2)):
    """Replaces the last ``n_out`` matches' x2 by SIFT-like outliers: near-miss (3-40 px off), repeated texture
    (+-10-90 px along the row), another keypoint's match, uniform. ``mix``: the four fractions."""
    x2 = x2.copy()
    n = len(x1)
    if n_out <= 0:
        return x2
    idx = np.arange(n - n_out, n)
    kind = rng.choice(4, size=n_out, p=np.asarray(mix) / np.sum(mix))
    w, h = size2
    for k in range(4):
        sel = idx[kind == k]
        if not len(sel):
            continue
        if k == 0:
            r = np.exp(rng.uniform(np.log(3.0), np.log(40.0), len(sel)))
            a = rng.uniform(0, 2 * np.pi, len(sel))
            x2[sel] += np.column_stack([r * np.cos(a), r * np.sin(a)])
        elif k == 1:
            per = rng.uniform(10.0, 90.0, len(sel)) * rng.choice([-1.0, 1.0], len(sel))
            x2[sel] += np.column_stack([per, rng.normal(0, 1.5, len(sel))])
        elif k == 2:
            x2[sel] = x2[rng.integers(0, n, len(sel))] + rng.normal(0, 1.0, (len(sel), 2))
        else:
            x2[sel] = np.column_stack([rng.uniform(0, w, len(sel)), rng.uniform(0, h, len(sel))])
    x2[:, 0] = np.clip(x2[:, 0], 0, w - 1e-6)
    x2[:, 1] = np.clip(x2[:, 1], 0, h - 1e-6)
    return x2


def _from_synthetic(sp, rng, inlier_ratio, name, source):
    """All-inlier SyntheticPair -> record whose last (1 - inlier_ratio) matches become SIFT-like outliers."""
    n = sp.n
    n_out = int(round(n * (1.0 - inlier_ratio)))
    perm = rng.permutation(n)
    x1, x2 = sp.x1[perm], sp.x2[perm]
    x2 = sift_like_outliers(rng, x1, x2, n_out, sp.image_size2)
    return PairRecord(name=name, x1=np.ascontiguousarray(x1), x2=np.ascontiguousarray(x2), K1=sp.K1, K2=sp.K2,
                      size1=tuple(sp.image_size1), size2=tuple(sp.image_size2), R=sp.R, t=sp.t, source=source,
                      meta={"inlier_ratio": inlier_ratio})


def _pair_settings(rng, domain, inlier_ratio=None, points=None):
    """Random scene settings of the domain; ``inlier_ratio`` / ``points`` ((lo, hi) ranges) override the domain's
    (drawn after the defaults, so that the default stream is unchanged)."""
    if domain == "driving":
        st = dict(n=int(rng.integers(300, 2500)), inlier_ratio=float(rng.uniform(0.25, 0.9)),
                  noise_px=float(rng.uniform(0.3, 1.2)), planar_fraction=float(rng.uniform(0.0, 0.3)))
    else:
        st = dict(n=int(rng.integers(200, 2000)), inlier_ratio=float(rng.uniform(0.15, 0.8)),
                  noise_px=float(rng.uniform(0.4, 1.5)), planar_fraction=float(rng.uniform(0.0, 0.4)))
    if inlier_ratio is not None:
        st["inlier_ratio"] = float(rng.uniform(*inlier_ratio))
    if points is not None:
        st["n"] = int(rng.integers(*points))
    return st


def synthetic_record(rng, kind: str, domain: str, name: str, inlier_ratio=None) -> Optional[PairRecord]:
    """One synthetic scene of ``kind`` with the ``domain``'s random settings (``inlier_ratio``: a (lo, hi) range
    instead of the domain's) and SIFT-like outliers; None where the generator cannot place the scene."""
    from ..synthetic import make_pair  # noqa: PLC0415
    st = _pair_settings(rng, domain, inlier_ratio)
    ir = st.pop("inlier_ratio")
    try:
        sp = make_pair(kind, inlier_ratio=1.0, seed=int(rng.integers(1 << 31)), **st)
    except RuntimeError:
        return None
    return _from_synthetic(sp, rng, ir, name, "synthetic")


def synthetic_pairs(domain: str, count: int, seed: int = 0) -> List[PairRecord]:
    kind = {"driving": "driving", "photo": "photo"}.get(domain, "generic")
    rng = np.random.default_rng([seed, 11])
    recs = (synthetic_record(rng, kind, domain, f"synthetic/{kind}/{seed}/{i}") for i in range(count))
    return [r for r in recs if r is not None]


PHOTO_TEST_MODULUS = 10


def photo_pose_split(name: str) -> str:
    """'test' for the YFCC / MegaDepth relative poses held out of every training pool (a stable hash of the pose's
    name: crc32 % 10 == 0, 424 of the 4,500), else 'train'."""
    return "test" if zlib.crc32(name.encode()) % PHOTO_TEST_MODULUS == 0 else "train"


def pose_pairs(domain: str, count: int, seed: int = 0, gaps: Iterable[int] = range(1, 13),
               inlier_ratio: Optional[Tuple[float, float]] = None,
               points: Optional[Tuple[int, int]] = None, split: str = "train") -> List[PairRecord]:
    """Real motion + synthetic structure: KITTI 02-10 except 06 (driving), YFCC + MegaDepth (photo).
    ``inlier_ratio`` / ``points``: (lo, hi) ranges instead of the domain's (e.g. hard, low-inlier pairs).
    ``split`` ('train' | 'test' | 'all'): photo poses only (:func:`photo_pose_split`; driving's test data is
    KITTI 06, never among these trajectories)."""
    from ..data.poses_only import load_poses_only, synthetic_from_pose  # noqa: PLC0415
    if split not in ("train", "test", "all"):
        raise ValueError(f"split must be 'train', 'test' or 'all', got {split!r}")
    rng = np.random.default_rng([seed, 23])
    if domain == "driving":
        seqs = [2, 3, 4, 5, 7, 8, 9, 10]
        poses = list(load_poses_only("kitti", sequences=seqs, gaps=list(gaps), stride=7))
    else:
        poses = list(load_poses_only("yfcc")) + list(load_poses_only("megadepth"))
        if split != "all":
            poses = [p for p in poses if photo_pose_split(p.name) == split]
    if not poses:
        return []
    pick = rng.choice(len(poses), size=min(count, len(poses)), replace=False)
    out = []
    for i in pick:
        st = _pair_settings(rng, domain, inlier_ratio, points)
        ir = st.pop("inlier_ratio")
        try:
            sp = synthetic_from_pose(poses[i], inlier_ratio=1.0, seed=int(rng.integers(1 << 31)), **st)
        except (RuntimeError, ValueError):
            continue
        if sp.n < 50:
            continue
        out.append(_from_synthetic(sp, rng, ir, "poses/" + poses[i].name, "poses"))
    return out


def default_sources(domain: str, scale: float = 1.0, seed: int = 0, kitti_frames=(0, 30), progress=False,
                    cache=True) -> List[PairRecord]:
    """The training pairs of a domain. ``scale`` multiplies the number of synthetic pairs."""
    recs: List[PairRecord] = []
    if domain == "driving":
        for ratio in (0.8, 0.9):
            recs += kitti_pairs(kitti_frames, ratio=ratio, cache=cache, progress=progress)
        recs += pose_pairs("driving", int(900 * scale), seed)
        recs += synthetic_pairs("driving", int(300 * scale), seed)
    else:
        recs += strecha_pairs(cache=cache, progress=progress)
        recs += tum_pairs(cache=cache, progress=progress)
        recs += pose_pairs("photo", int(900 * scale), seed)
        recs += synthetic_pairs("photo" if domain == "photo" else "generic", int(300 * scale), seed)
    return recs


# ---------------------------------------------------------------------------------------------------------------
# Pools
# ---------------------------------------------------------------------------------------------------------------
def pair_inputs(rec: PairRecord, problem: str) -> np.ndarray:
    """(n, 4) float32 correspondences of a pair in the model's input convention."""
    from ..filter import normalize_correspondences  # noqa: PLC0415
    if problem == "E":
        return normalize_correspondences(rec.x1, rec.x2, K1=rec.K1, K2=rec.K2)
    return normalize_correspondences(rec.x1, rec.x2, image_size1=rec.size1, image_size2=rec.size2)


def ground_truth_inliers(rec: PairRecord, max_sampson: float = 2.0) -> np.ndarray:
    """(n,) bool: Sampson error against the ground-truth F below ``max_sampson`` pixels."""
    from ..synthetic import fundamental_from_pose, sampson_error  # noqa: PLC0415
    return sampson_error(fundamental_from_pose(rec.R, rec.t, rec.K1, rec.K2), rec.x1, rec.x2) < max_sampson


def draw_pool_samples(rec: PairRecord, m: int, count: int, rng, inlier_fraction: float = 0.5,
                      near_fraction: float = 0.0) -> np.ndarray:
    """(<= count, m) int32 distinct-index minimal samples of a pair, in three groups: ``inlier_fraction`` among the
    ground-truth inliers, ``near_fraction`` hard negatives (m - 1 of them and one ground-truth outlier), the rest
    uniform (pairs with fewer than m + 2 inliers: all uniform)."""
    n_rand = count
    samples = []
    if inlier_fraction > 0 or near_fraction > 0:
        is_in = ground_truth_inliers(rec)
        inl, out = np.flatnonzero(is_in), np.flatnonzero(~is_in)
        if len(inl) >= m + 2:
            k = int(count * inlier_fraction)
            n_rand -= k
            if k:
                samples.append(np.stack([rng.choice(inl, m, replace=False) for _ in range(k)]).astype(np.int32))
            kn = int(count * near_fraction) if len(out) else 0
            if kn:
                n_rand -= kn
                near = np.stack([rng.choice(inl, m, replace=False) for _ in range(kn)])
                near[np.arange(kn), rng.integers(0, m, kn)] = rng.choice(out, kn)
                samples.append(near.astype(np.int32))
    samples.append(rng.integers(0, rec.n, (n_rand * 2, m)).astype(np.int32))
    s = np.concatenate(samples)
    distinct = np.all(np.diff(np.sort(s, axis=1), axis=1) != 0, axis=1)  # no index twice in a row
    return s[distinct][:count]


def label_pair(rec: PairRecord, index: int, problem: str, samples_per_pair: int = 2048, seed: int = 0,
               inlier_fraction: float = 0.5, near_fraction: float = 0.0, threads: int = 0
               ) -> Optional[Tuple[np.ndarray, Dict[str, np.ndarray]]]:
    """The labelled samples of one pair of :func:`build_pool`: ``(inputs (k, m, 4), {error key: (k,)})``, or None
    for a pair with fewer than m correspondences. A pure function of the pair, its ``index`` among the records and
    ``seed`` (the samples are drawn from ``np.random.default_rng([seed, index])``; the labels do not depend on
    ``threads``), so every engine labels a pair the same."""
    m = SAMPLE_SIZE[problem]
    if rec.n < m:
        return None
    rng = np.random.default_rng([seed, index])
    s = draw_pool_samples(rec, m, samples_per_pair, rng, inlier_fraction, near_fraction)
    lab = label_samples(rec.x1, rec.x2, rec.K1, rec.K2, rec.R, rec.t, problem, samples=s, threads=threads)
    return pair_inputs(rec, problem)[lab["indices"]], {k: lab[k] for k in ERROR_KEYS}


def build_pool(records: Sequence[PairRecord], problem: str, samples_per_pair: int = 2048, seed: int = 0,
               inlier_fraction: float = 0.5, threads: int = 0, progress: bool = False,
               near_fraction: float = 0.0, engine: Optional[str] = None, workers: int = 0,
               address: Optional[str] = None, chunk_size: Optional[int] = None) -> Pool:
    """Labelled minimal samples of ``records``: per pair ``samples_per_pair`` of them, ``inlier_fraction`` drawn
    among the ground-truth inliers (Sampson < 2 px against the true F), ``near_fraction`` hard negatives (m - 1
    ground-truth inliers and one other match: the samples a filter must tell apart at the top of its ranking on
    low-inlier pairs), the rest uniformly at random. Pairs with fewer than m + 2 inliers get uniform samples only.

    ``engine`` None: the pairs one after the other in this process, each labelled on ``threads`` native threads
    (0: all cores). 'threads' or 'ray': the pairs through :func:`nefsac.distributed.map_chunks` in tasks of
    ``chunk_size`` pairs (default 16), on ``workers`` threads of this process or Ray actors (0: all cores, or the cluster's
    CPUs; ``address`` as ``ray.init``'s), each labelling on one core (:class:`nefsac.distributed.LabelWorker`).
    The pool is the same, array for array, whatever the engine, the workers or the chunking: each pair's samples
    are seeded from (``seed``, its index in ``records``)."""
    if not (0.0 <= inlier_fraction and 0.0 <= near_fraction and inlier_fraction + near_fraction <= 1.0):
        raise ValueError("inlier_fraction and near_fraction must be >= 0 and sum to at most 1")
    if problem not in SAMPLE_SIZE:
        raise ValueError(f"problem must be 'E' or 'F', got {problem!r}")
    if engine is None:
        for name, val in (("address", address), ("workers", workers or None), ("chunk_size", chunk_size)):
            if val is not None:
                raise ValueError(f"{name} is the engines' (engine='threads' or 'ray')")
        labelled = [label_pair(rec, pi, problem, samples_per_pair, seed, inlier_fraction, near_fraction, threads)
                    for pi, rec in enumerate(_progress(records, progress, f"labels {problem}"))]
    else:
        from .. import distributed  # noqa: PLC0415
        labelled = distributed.label_pool(records, problem, samples_per_pair, seed, inlier_fraction, near_fraction,
                                          engine=engine, workers=workers, address=address,
                                          chunk_size=16 if chunk_size is None else chunk_size, progress=progress)
    inputs, errs, pids, names = [], {k: [] for k in ERROR_KEYS}, [], []
    for rec, got in zip(records, labelled):
        if got is None:
            continue
        x, e = got
        inputs.append(x)
        for k_ in ERROR_KEYS:
            errs[k_].append(e[k_])
        pids.append(np.full(len(x), len(names), np.int32))
        names.append(rec.name)
    summary = {"pairs": len(names), "samples": int(sum(len(p) for p in pids)),
               "sources": {s: int(sum(1 for r in records if r.source == s)) for s in sorted({r.source for r in records})}}
    return Pool(problem, np.concatenate(inputs).astype(np.float32), {k: np.concatenate(v) for k, v in errs.items()},
                np.concatenate(pids), names, summary)


def _progress(it, enabled, desc):
    if not enabled:
        return it
    try:
        from tqdm import tqdm  # noqa: PLC0415
        return tqdm(it, desc=desc, leave=False)
    except ImportError:
        return it
