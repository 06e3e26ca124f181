"""Shared set-up of the benchmarks: the correspondence sets (synthetic, KITTI 06 easy/hard, Strecha, TUM) and
the per-method runner. Real data is read from ../shared/data (never copied); SIFT matches are cached."""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, List, Optional

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("NEFSAC_SHARED", ROOT.parent / "shared")) / "data"
CACHE = ROOT / ".cache" / "matches"
RESULTS = ROOT / "bench" / "results"


def today() -> str:
    """The date that names a result file (UTC, YYYY-MM-DD): result files are named by content and date."""
    return time.strftime("%Y-%m-%d", time.gmtime())


def machine_line() -> str:
    """One line naming the CPU the figures were measured on, for the head of a result file (bench/make_docs.py
    reads it back)."""
    import platform  # noqa: PLC0415
    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"Machine: {model or platform.processor() or platform.machine()}, {os.cpu_count()} logical CPUs."


@dataclass
class Problem:
    name: str
    x1: np.ndarray
    x2: np.ndarray
    K1: np.ndarray
    K2: np.ndarray
    quality: Optional[np.ndarray]
    R: np.ndarray
    t: np.ndarray
    size1: tuple
    size2: tuple
    gap: int = 0


def synthetic_set(kind: str, ratio: float, count: int, n: int = 1000, noise: float = 0.7, seed0: int = 0) -> List[Problem]:
    from nefsac import synthetic
    out = []
    for s in range(count):
        p = synthetic.make_pair(kind=kind, n=n, inlier_ratio=ratio, noise_px=noise, seed=seed0 + s)
        out.append(Problem(f"{kind}-{ratio}-{s}", p.x1, p.x2, p.K1, p.K2, p.quality, p.R, p.t,
                           p.image_size1, p.image_size2))
    return out


def _matched(pairs, ratio: float, scale: float = 1.0, max_features: int = 8000) -> List[Problem]:
    from nefsac.data.matching import match_sift
    from nefsac.data.cache import MatchCache
    cache = MatchCache(CACHE)
    out = []
    for p in pairs:
        if scale != 1.0:
            import cv2
            from nefsac.data.matching import load_gray
            key = cache.make_key(img1=p.image1, img2=p.image2, scale=scale, ratio=ratio, mf=max_features, v=2)
            def compute():
                a = load_gray(p.image1); b = load_gray(p.image2)
                a = cv2.resize(a, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
                b = cv2.resize(b, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
                m = match_sift(a, b, max_features=max_features, ratio=ratio)
                return dict(x1=m.x1, x2=m.x2, ratio=m.ratio)
            d = cache.get_or_compute(key, compute, required=("x1", "x2", "ratio"))
            x1, x2, rat = d["x1"], d["x2"], d["ratio"]
            S = np.diag([scale, scale, 1.0])
            K1, K2 = S @ p.K1, S @ p.K2
            s1 = (int(round(p.image_size1[0] * scale)), int(round(p.image_size1[1] * scale)))
            s2 = (int(round(p.image_size2[0] * scale)), int(round(p.image_size2[1] * scale)))
        else:
            m = match_sift(p.image1, p.image2, max_features=max_features, ratio=ratio, cache=cache)
            x1, x2, rat = m.x1, m.x2, m.ratio
            K1, K2, s1, s2 = p.K1, p.K2, p.image_size1, p.image_size2
        if len(x1) < 8:
            continue
        if p.dist1 is not None or p.dist2 is not None:
            from nefsac.data.matching import undistort_points
            x1 = undistort_points(x1, K1, p.dist1)
            x2 = undistort_points(x2, K2, p.dist2)
        out.append(Problem(p.name, np.ascontiguousarray(x1, float), np.ascontiguousarray(x2, float), K1, K2,
                           1.0 - np.asarray(rat, float), p.R, p.t, s1, s2, int(p.meta.get("gap", 0))))
    return out


def kitti_set(hard: bool, stride: int = 1) -> List[Problem]:
    from nefsac.data.kitti import load_kitti_pairs
    gaps = range(6, 13) if hard else range(1, 6)
    pairs = list(load_kitti_pairs(SHARED / "kitti", "06", gaps=gaps, stride=stride))
    return _matched(pairs, ratio=0.9 if hard else 0.8)


def strecha_set() -> List[Problem]:
    from nefsac.data.strecha import list_scenes, load_strecha_pairs
    pairs = []
    for scene in list_scenes(SHARED / "strecha"):
        pairs += list(load_strecha_pairs(scene, gaps=[1, 2]))
    return _matched(pairs, ratio=0.8, scale=0.5)


def tum_set(stride: int = 1) -> List[Problem]:
    from nefsac.data.tum import load_tum_pairs
    pairs = list(load_tum_pairs(SHARED / "tum-fr2-desk", gaps=[1, 2, 3]))[::stride]
    return _matched(pairs, ratio=0.8)


def have_shared() -> bool:
    return (SHARED / "kitti").exists()


def time_peers_single_threaded() -> None:
    """Peers timed as the benchmarks compare them: process CPU time (all the process's threads, robust to a loaded
    machine, and it would count helper threads) and OpenCV on one thread."""
    from nefsac.eval import peers  # noqa: PLC0415
    peers._clock = time.process_time
    try:
        import cv2  # noqa: PLC0415
        cv2.setNumThreads(1)
    except ImportError:
        pass


def errors(R, t, p: Problem):
    from nefsac.eval.metrics import rotation_error_deg, translation_error_deg
    if R is None or t is None:
        return float("inf"), float("inf")
    return rotation_error_deg(R, p.R), translation_error_deg(t, p.t)


def markdown_table(rows: List[Dict], columns: List[tuple]) -> str:
    head = "| " + " | ".join(c[0] for c in columns) + " |"
    sep = "|" + "|".join("---" for _ in columns) + "|"
    lines = [head, sep]
    for r in rows:
        cells = []
        for name, key, fmt in columns:
            v = r.get(key, "")
            cells.append(fmt.format(v) if isinstance(v, (int, float, np.floating)) and fmt else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
