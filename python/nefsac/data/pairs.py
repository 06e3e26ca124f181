"""Correspondence sets with ground truth from a dataset: the image pairs of a loader (KITTI, Malaga, Strecha, TUM,
ScanNet, PhotoTourism), SIFT-matched (ratio test, optional RootSIFT / mutual check / down-scaling; cached on disk by
image content and settings) or read from the matches a dataset ships, into :class:`nefsac.eval.sets.PairRecord`
lists. ``nefsac pairs`` is the command line of :func:`build_pair_set`; :func:`nefsac.eval.sets.save_pair_set` writes
the result."""
from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional

import numpy as np

__all__ = ["DATASETS", "PairSetError", "PairSetSpec", "PairSet", "build_pair_set", "load_dataset_pairs",
           "matcher_settings", "match_task", "scaled_K"]

DATASETS = ("kitti", "strecha", "tum", "scannet", "phototourism", "malaga")


class PairSetError(ValueError):
    """Bad input to a pair set (a missing root or image, no pairs): the message names it; ``code`` is the command
    line's exit status (2: bad input, 1: nothing could be kept)."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code


@dataclasses.dataclass
class PairSetSpec:
    """What to build: the dataset and its pairs, and the matcher's settings (the fields of ``nefsac pairs``)."""
    dataset: str
    root: str
    sequence: Optional[str] = None     # kitti / malaga sequence; strecha / phototourism: comma-separated scenes
    gaps: Optional[List[int]] = None   # frame gaps (default [1])
    stride: int = 1
    max_pairs: Optional[int] = None
    ratio: float = 0.8                 # Lowe ratio-test threshold
    max_features: int = 8000
    rootsift: bool = True
    mutual: bool = False
    scale: float = 1.0                 # images resized by this factor before matching (K and sizes follow)
    min_matches: int = 8               # pairs with fewer correspondences are dropped
    jobs: int = 2                      # matching processes
    cache: Optional[str] = None        # match cache folder (default: nefsac.data.cache.default_cache_dir())
    no_cache: bool = False
    pairs_file: Optional[str] = None   # scannet: the SuperGlue pair list
    image_root: Optional[str] = None   # scannet: the folder its image names are relative to


@dataclasses.dataclass
class PairSet:
    """The records of :func:`build_pair_set` and how they were obtained."""
    records: list
    dropped: List[Dict[str, Any]]      # pairs with fewer than min_matches correspondences: name, matches
    pairs: int                         # pairs the dataset gave
    shipped: int                       # of those, with correspondences shipped by the dataset
    matched: int                       # SIFT-matched here
    cache_hits: int
    settings: Dict[str, Any]
    cache_dir: Optional[str]
    seconds: float


class _NoBar:
    def update(self, n=1):
        pass

    def close(self):
        pass


def _exists(p: Path) -> bool:
    """Path.exists that says False for a name the file system cannot take (too long, a NUL byte)."""
    try:
        return p.exists()
    except (OSError, ValueError):
        return False


def _existing_file(path: str, what: str) -> Path:
    p = Path(path)
    if not _exists(p):
        raise PairSetError(f"{what} not found: {path}")
    if p.is_dir():
        raise PairSetError(f"{what} is a folder, expected a file: {path}")
    return p


def matcher_settings(spec: "PairSetSpec") -> Dict[str, Any]:
    """The SIFT matcher's settings of a spec (what the match cache is keyed by)."""
    return dict(max_features=int(spec.max_features), ratio=float(spec.ratio), rootsift=bool(spec.rootsift),
                mutual=bool(spec.mutual), scale=float(spec.scale))


def match_task(task: Dict[str, Any]) -> Dict[str, Any]:
    """SIFT-match one pair (in a worker process): reads the cache or computes and stores."""
    import cv2  # noqa: PLC0415
    cv2.setNumThreads(1)
    from .cache import MatchCache, file_hash  # noqa: PLC0415
    from .matching import SIFT_VERSION, load_gray, match_sift  # noqa: PLC0415
    s = task["settings"]
    t0 = time.perf_counter()
    mc = MatchCache(task["cache"]) if task["cache"] else None
    im1, im2 = task["image1"], task["image2"]
    for im in (im1, im2):
        if not im or not os.path.exists(im):
            raise FileNotFoundError(f"image file not found: {im}")
    kw = dict(max_features=s["max_features"], ratio=s["ratio"], rootsift=s["rootsift"], mutual=s["mutual"])
    if s["scale"] == 1.0:
        hits = mc.hits if mc is not None else 0
        m = match_sift(im1, im2, cache=mc, **kw)
        hit = mc is not None and mc.hits > hits
        out = dict(x1=m.x1, x2=m.x2, ratio=m.ratio)
    else:
        def compute():
            sc = s["scale"]
            a = cv2.resize(load_gray(im1), None, fx=sc, fy=sc, interpolation=cv2.INTER_AREA)
            b = cv2.resize(load_gray(im2), None, fx=sc, fy=sc, interpolation=cv2.INTER_AREA)
            m = match_sift(a, b, cache=None, **kw)
            return dict(x1=m.x1, x2=m.x2, ratio=m.ratio, nk=np.array([m.n_keypoints1, m.n_keypoints2]))
        if mc is None:
            out, hit = compute(), False
        else:
            key = mc.make_key(h1=file_hash(im1), h2=file_hash(im2), scale=s["scale"], resize="INTER_AREA",
                              version=SIFT_VERSION, opencv=cv2.__version__, **kw)
            hits = mc.hits
            out = mc.get_or_compute(key, compute, required=("x1", "x2", "ratio"))
            hit = mc.hits > hits
    return dict(index=task["index"], x1=np.asarray(out["x1"], np.float64).reshape(-1, 2),
                x2=np.asarray(out["x2"], np.float64).reshape(-1, 2),
                ratio=np.asarray(out["ratio"], np.float64).reshape(-1), hit=bool(hit),
                seconds=time.perf_counter() - t0)


def scaled_K(K: np.ndarray, s: float) -> np.ndarray:
    """Intrinsics of the image resized by ``s`` (cv2.resize pixel-centre convention: x' = s (x + 0.5) - 0.5)."""
    A = np.array([[s, 0.0, 0.5 * s - 0.5], [0.0, s, 0.5 * s - 0.5], [0.0, 0.0, 1.0]])
    return A @ np.asarray(K, np.float64)


def load_dataset_pairs(spec: "PairSetSpec") -> list:
    """The dataset loader's Pair records of a spec (errors as PairSetError naming the path)."""
    from .. import data  # noqa: PLC0415
    root = Path(spec.root)
    if not _exists(root):
        raise PairSetError(f"--root not found: {root}")
    ds = spec.dataset
    gaps = spec.gaps if spec.gaps is not None else [1]
    try:
        if ds in ("kitti", "malaga"):
            seq = spec.sequence
            if seq is None and (root / "sequences").is_dir():
                seqs = sorted(p.name for p in (root / "sequences").iterdir() if p.is_dir())
                if len(seqs) != 1:
                    raise PairSetError(f"{root}/sequences holds {len(seqs)} sequences ({', '.join(seqs[:8])}); "
                                   f"choose one with --sequence")
                seq = seqs[0]
            if ds == "kitti":
                pairs = list(data.kitti.load_kitti_pairs(root, seq, gaps=gaps, stride=spec.stride))
            else:
                pairs = list(data.malaga.load_malaga_pairs(root, seq, gaps=gaps, stride=spec.stride))
        elif ds == "strecha":
            scenes = [root] if (root / "gt_dense_cameras").is_dir() else data.strecha.list_scenes(root)
            if spec.sequence:
                want = set(spec.sequence.split(","))
                scenes = [s for s in scenes if s.name in want]
            if not scenes:
                raise PairSetError(f"--root {root}: no Strecha scene (a folder with gt_dense_cameras/)"
                               + (f" named {spec.sequence}" if spec.sequence else ""))
            pairs = [p for s in scenes for p in data.strecha.load_strecha_pairs(s, gaps=gaps)][::spec.stride]
        elif ds == "tum":
            pairs = list(data.tum.load_tum_pairs(root, gaps=gaps))[::spec.stride]
        elif ds == "scannet":
            if root.is_file():
                pairs_file, image_root = root, Path(spec.image_root) if spec.image_root else root.parent
            else:
                if not spec.pairs_file:
                    raise PairSetError("--dataset scannet: give the SuperGlue pair list as --root FILE or --pairs-file")
                pairs_file = _existing_file(spec.pairs_file, "--pairs-file")
                image_root = Path(spec.image_root) if spec.image_root else root
            pairs = list(data.scannet.load_superglue_pairs(pairs_file, image_root))[::spec.stride]
        elif ds == "phototourism":
            scenes = data.phototourism.list_scenes(root)
            if spec.sequence:
                want = set(spec.sequence.split(","))
                scenes = [s for s in scenes if s.name in want]
            if not scenes:
                raise PairSetError(f"--root {root}: no PhotoTourism scene (a folder with "
                               f"{', '.join(data.phototourism.REQUIRED_FILES)})")
            pairs = [p for s in scenes for p in data.phototourism.load_phototourism_pairs(s)][::spec.stride]
        else:  # pragma: no cover - argparse choices
            raise PairSetError(f"unknown dataset {ds!r}")
    except PairSetError:
        raise
    except (FileNotFoundError, OSError, KeyError, ValueError) as e:
        msg = str(e).strip("'\"")
        raise PairSetError(f"--dataset {ds} --root {root}: {msg}") from None
    if spec.max_pairs is not None:
        pairs = pairs[: spec.max_pairs]
    if not pairs:
        raise PairSetError(f"--dataset {ds} --root {root}: no pairs (check --sequence / --gaps / --stride)")
    return pairs


def build_pair_set(spec: PairSetSpec, progress: Optional[Callable[..., Any]] = None) -> PairSet:
    """Load the dataset's pairs, match them (in ``spec.jobs`` processes, through the match cache) and return their
    records. ``progress(total=, desc=)``, when given, makes a progress bar (``update()``, ``close()``)."""
    from .cache import default_cache_dir  # noqa: PLC0415
    from .matching import undistort_points  # noqa: PLC0415
    from ..eval.sets import PairRecord  # noqa: PLC0415

    t_start = time.perf_counter()
    pairs = load_dataset_pairs(spec)
    settings = matcher_settings(spec)
    cache_dir = None if spec.no_cache else str(Path(spec.cache) if spec.cache else default_cache_dir())
    shipped = [p for p in pairs if p.x1 is not None]
    tasks = []
    for k, p in enumerate(pairs):
        if p.x1 is not None:
            continue
        for im in (p.image1, p.image2):
            if not im or not os.path.exists(im):
                raise PairSetError(f"pair {p.name}: image file not found: {im or '(no image in the dataset)'}")
        tasks.append(dict(index=k, image1=p.image1, image2=p.image2, settings=settings, cache=cache_dir))

    results: Dict[int, Dict[str, Any]] = {}
    hits = 0
    if tasks:
        bar = progress(total=len(tasks), desc=f"matching {spec.dataset}") if progress else _NoBar()
        try:
            if spec.jobs <= 1 or len(tasks) == 1:
                for t in tasks:
                    r = match_task(t)
                    results[r["index"]] = r
                    hits += r["hit"]
                    bar.update()
            else:
                from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: PLC0415
                import multiprocessing as mp  # noqa: PLC0415
                ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
                with ProcessPoolExecutor(max_workers=min(spec.jobs, len(tasks)), mp_context=ctx) as ex:
                    futs = [ex.submit(match_task, t) for t in tasks]
                    try:
                        for f in as_completed(futs):
                            r = f.result()
                            results[r["index"]] = r
                            hits += r["hit"]
                            bar.update()
                    except BaseException:
                        for f in futs:
                            f.cancel()
                        raise
        except (FileNotFoundError, OSError) as e:
            raise PairSetError(str(e)) from None
        finally:
            bar.close()

    records, dropped = [], []
    ratio_thr = float(spec.ratio)
    for k, p in enumerate(pairs):
        K1, K2 = np.asarray(p.K1, np.float64), np.asarray(p.K2, np.float64)
        s1, s2 = tuple(int(v) for v in p.image_size1), tuple(int(v) for v in p.image_size2)
        if p.x1 is not None:        # correspondences shipped with the dataset (PhotoTourism h5)
            x1, x2 = np.asarray(p.x1, np.float64), np.asarray(p.x2, np.float64)
            q = None if p.quality is None else np.asarray(p.quality, np.float64)
            if q is not None:        # the ratio test on the shipped ratios
                keep = (1.0 - q) < ratio_thr
                x1, x2, q = x1[keep], x2[keep], q[keep]
                order = np.argsort(-q, kind="stable")
                x1, x2, q = x1[order], x2[order], q[order]
        else:
            r = results[k]
            x1, x2, q = r["x1"], r["x2"], 1.0 - r["ratio"]
            sc = settings["scale"]
            if sc != 1.0:
                K1, K2 = scaled_K(K1, sc), scaled_K(K2, sc)
                s1 = (int(round(s1[0] * sc)), int(round(s1[1] * sc)))
                s2 = (int(round(s2[0] * sc)), int(round(s2[1] * sc)))
            if p.dist1 is not None:
                x1 = undistort_points(x1, K1, p.dist1)
            if p.dist2 is not None:
                x2 = undistort_points(x2, K2, p.dist2)
        if len(x1) < spec.min_matches:
            dropped.append(dict(name=p.name, matches=int(len(x1))))
            continue
        records.append(PairRecord(
            name=p.name, x1=np.ascontiguousarray(x1), x2=np.ascontiguousarray(x2), quality=q, K1=K1, K2=K2,
            image_size1=s1, image_size2=s2, R=np.asarray(p.R, np.float64), t=np.asarray(p.t, np.float64),
            gap=int(p.meta.get("gap", 0) or 0), dataset=p.dataset or spec.dataset, image1=p.image1 or "",
            image2=p.image2 or "",
            meta={k2: v for k2, v in p.meta.items() if isinstance(v, (int, float, str, bool))}))
    if not records:
        raise PairSetError(f"no pair kept: all {len(pairs)} pairs have fewer than --min-matches {spec.min_matches} "
                       f"correspondences", code=1)
    return PairSet(records=records, dropped=dropped, pairs=len(pairs), shipped=len(shipped), matched=len(tasks),
                   cache_hits=int(hits), settings=settings, cache_dir=cache_dir,
                   seconds=time.perf_counter() - t_start)
