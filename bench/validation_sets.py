"""Hard validation sets, each split into a tuning half and a validation half.

Defaults are tuned on the ``tune`` half only and reported on the ``val`` half. The split is by content that a
held-out set would also differ in:

- ``kitti-hard``: KITTI 06, frame gaps 6-20, SIFT ratio 0.9, 4,000 keypoints. Pairs starting at frames 0-25 tune,
  26-50 validate.
- ``strecha-wide``: every pair of a scene (wide baselines), half resolution, ratio 0.85. fountain-P11 tunes,
  Herz-Jesus-P8 validates (a scene-level split, as a held-out scene would be).
- ``middlebury``: every pair of the sparse rings at view gaps 1-3 (object-centric, dino nearly textureless).
  temple tunes, dino validates.
- ``tum``: TUM fr2/desk, gaps 5-15, ratio 0.9. Even pairs (by index) tune, odd ones validate.
- ``scannet``: the ScanNet sample pairs (indoor, wide baselines, 15 pairs): even tune, odd validate.
- ``synthetic-structured``: synthetic photo and driving scenes whose outliers include clusters that agree with
  a wrong motion (repetitive facades, road markings; :func:`nefsac.synthetic.make_structured_pair`). Seeds 0-39
  tune, 1000-1039 validate.
- ``kitti-easy`` and ``strecha-easy``: the easy pairs whose cost a default must keep (KITTI 06 gaps 1-5, ratio
  0.8; Strecha consecutive and next-but-one views), split as their hard sets.
- ``synthetic-highway``: forward motion with few features (150-400 correspondences, inlier ratio 0.25-0.5).
  Seeds as above.

Real data is read from ../shared/data (never copied); the SIFT matches are cached under .cache/matches.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Dict, List

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from common import SHARED, Problem  # noqa: E402

SETS = ("kitti-hard", "strecha-wide", "middlebury", "tum", "scannet", "synthetic-structured", "synthetic-highway")
EASY = ("kitti-easy", "strecha-easy")   # the cost of easy pairs (a default must not slow them)
REAL = SETS[:5] + EASY


def _kitti(half: str) -> List[Problem]:
    from nefsac.data.kitti import load_kitti_pairs
    pairs = [p for p in load_kitti_pairs(SHARED / "kitti", "06", gaps=range(6, 21))]
    keep = [p for p in pairs if (int(p.meta["frame1"]) <= 25) == (half == "tune")]
    return common._matched(keep, ratio=0.9, max_features=4000)


def _kitti_easy(half: str) -> List[Problem]:
    from nefsac.data.kitti import load_kitti_pairs
    pairs = [p for p in load_kitti_pairs(SHARED / "kitti", "06", gaps=range(1, 6))]
    keep = [p for p in pairs if (int(p.meta["frame1"]) <= 25) == (half == "tune")]
    return common._matched(keep, ratio=0.8)


def _strecha_easy(half: str) -> List[Problem]:
    from nefsac.data.strecha import list_scenes, load_strecha_pairs
    out = []
    for scene in list_scenes(SHARED / "strecha"):
        if ("fountain" in scene.name.lower()) == (half == "tune"):
            out += list(load_strecha_pairs(scene, gaps=[1, 2]))
    return common._matched(out, ratio=0.8, scale=0.5)


def _strecha(half: str) -> List[Problem]:
    from nefsac.data.strecha import list_scenes, load_strecha_pairs
    out = []
    for scene in list_scenes(SHARED / "strecha"):
        if ("fountain" in scene.name.lower()) != (half == "tune"):
            continue
        out += list(load_strecha_pairs(scene, gaps=None))
    return common._matched(out, ratio=0.85, scale=0.5)


def _middlebury_pairs(folder: Path, gaps=(1, 2, 3)):
    from nefsac.data import Pair
    lines = (folder / f"{folder.name.replace('SparseRing', 'SR')}_par.txt").read_text().split("\n")
    cams = []
    for ln in lines[1:]:
        v = ln.split()
        if len(v) != 22:
            continue
        nums = np.array(v[1:], float)
        cams.append((v[0], nums[:9].reshape(3, 3), nums[9:18].reshape(3, 3), nums[18:21]))
    for g in gaps:
        for i in range(len(cams)):
            j = (i + g) % len(cams)
            (n1, K1, R1, t1), (n2, K2, R2, t2) = cams[i], cams[j]
            R = R2 @ R1.T
            t = t2 - R @ t1
            yield Pair(name=f"{folder.name}/{n1}-{n2}", image1=str(folder / n1), image2=str(folder / n2),
                       K1=K1, K2=K2, image_size1=(640, 480), image_size2=(640, 480), R=R, t=t,
                       dataset="middlebury", meta={"gap": g})


def _middlebury(half: str) -> List[Problem]:
    root = SHARED / "middlebury-multiview"
    folder = root / ("templeSparseRing" if half == "tune" else "dinoSparseRing")
    return common._matched(list(_middlebury_pairs(folder)), ratio=0.85)


def _tum(half: str) -> List[Problem]:
    from nefsac.data.tum import load_tum_pairs
    pairs = list(load_tum_pairs(SHARED / "tum-fr2-desk", gaps=[5, 10, 15]))
    pairs = pairs[0::2] if half == "tune" else pairs[1::2]
    return common._matched(pairs, ratio=0.9)


def _scannet(half: str) -> List[Problem]:
    from nefsac.data.scannet import load_superglue_pairs
    root = SHARED / "scannet-sample"
    pairs = list(load_superglue_pairs(root / "scannet_sample_pairs_with_gt.txt", root / "scannet_sample_images"))
    pairs = pairs[0::2] if half == "tune" else pairs[1::2]
    return common._matched(pairs, ratio=0.9)


def _seeds(half: str, count: int) -> range:
    return range(0, count) if half == "tune" else range(1000, 1000 + count)


def _structured(half: str, count: int = 40) -> List[Problem]:
    from nefsac import synthetic
    out = []
    for s in _seeds(half, count):
        kind = ("photo", "driving")[s % 2]
        rng = np.random.default_rng(s)
        n, ratio = int(rng.integers(500, 1500)), float(rng.uniform(0.15, 0.4))
        # the wrong clusters hold 30-90% as many matches as the true inliers: hard, but decidable
        frac = min(1.0, float(rng.uniform(0.3, 0.9)) * ratio / (1.0 - ratio))
        p = synthetic.make_structured_pair(kind=kind, n=n, inlier_ratio=ratio, structured_fraction=frac,
                                           noise_px=float(rng.uniform(0.4, 1.0)), seed=s)
        out.append(Problem(f"structured-{kind}-{s}", p.x1, p.x2, p.K1, p.K2, p.quality, p.R, p.t,
                           p.image_size1, p.image_size2))
    return out


def _highway(half: str, count: int = 40) -> List[Problem]:
    from nefsac import synthetic
    out = []
    for s in _seeds(half, count):
        rng = np.random.default_rng(10_000 + s)
        p = synthetic.make_pair(kind="driving", n=int(rng.integers(150, 400)),
                                inlier_ratio=float(rng.uniform(0.25, 0.5)), noise_px=float(rng.uniform(0.5, 1.0)),
                                seed=s)
        out.append(Problem(f"highway-{s}", p.x1, p.x2, p.K1, p.K2, p.quality, p.R, p.t,
                           p.image_size1, p.image_size2))
    return out


_BUILDERS = {"kitti-hard": _kitti, "strecha-wide": _strecha, "middlebury": _middlebury, "tum": _tum,
             "scannet": _scannet, "synthetic-structured": _structured, "synthetic-highway": _highway, "kitti-easy": _kitti_easy, "strecha-easy": _strecha_easy}


def load(name: str, half: str) -> List[Problem]:
    if name not in _BUILDERS:
        raise ValueError(f"unknown set {name!r}; expected one of {SETS + EASY}")
    if half not in ("tune", "val"):
        raise ValueError(f"half must be 'tune' or 'val', got {half!r}")
    if name in REAL and not common.have_shared():
        return []
    return _BUILDERS[name](half)


def load_all(names, half: str) -> Dict[str, List[Problem]]:
    return {n: load(n, half) for n in names}
