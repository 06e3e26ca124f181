"""SIFT matching with OpenCV: ratio test, optional RootSIFT and mutual nearest-neighbour check.

Returns pixel correspondences x1, x2 (n, 2) float64 and the ratio (best / second-best distance) per
match; ``quality = 1 - ratio`` (higher is better).
"""
from __future__ import annotations

import os
from collections import OrderedDict
from dataclasses import dataclass
from typing import Optional, Union

import numpy as np

from .cache import MatchCache, file_hash

__all__ = ["Matches", "load_gray", "match_sift", "undistort_points", "SIFT_VERSION"]

SIFT_VERSION = 1     # bump to invalidate cached matches when the matcher changes

ImageLike = Union[str, os.PathLike, np.ndarray]


@dataclass
class Matches:
    x1: np.ndarray
    x2: np.ndarray
    ratio: np.ndarray
    n_keypoints1: int = 0
    n_keypoints2: int = 0

    @property
    def quality(self) -> np.ndarray:
        return 1.0 - self.ratio

    def __len__(self) -> int:
        return int(self.x1.shape[0])


def load_gray(image: ImageLike) -> np.ndarray:
    """uint8 grey image from a path or an array; a clear OSError naming the file when unreadable."""
    import cv2  # noqa: PLC0415
    if isinstance(image, np.ndarray):
        img = image
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
        if img.dtype != np.uint8:
            img = np.clip(img, 0, 255).astype(np.uint8)
        return img
    path = os.fspath(image)
    if not os.path.exists(path):
        raise OSError(f"image file not found: {path}")
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None or img.size == 0:
        raise OSError(f"cannot decode image file: {path}")
    return img


def _root_sift(desc: np.ndarray) -> np.ndarray:
    d = desc / (np.abs(desc).sum(axis=1, keepdims=True) + 1e-7)
    return np.sqrt(d).astype(np.float32)


def _detect(img: np.ndarray, max_features: int, rootsift: bool):
    import cv2  # noqa: PLC0415
    sift = cv2.SIFT_create(nfeatures=max_features)
    kps, desc = sift.detectAndCompute(img, None)
    if desc is None or len(kps) == 0:
        return np.zeros((0, 2)), np.zeros((0, 128), np.float32)
    pts = np.array([k.pt for k in kps], dtype=np.float64)
    desc = desc.astype(np.float32)
    if rootsift:
        desc = _root_sift(desc)
    return pts, desc


_FEATURES: "OrderedDict[tuple, tuple]" = OrderedDict()   # in-process LRU of detections on image files
_FEATURES_MAX = 64


def _features(image: ImageLike, max_features: int, rootsift: bool):
    """Keypoints and descriptors of one image; detections on files are memoised by content hash, so matching
    one frame against many (a sequence at several gaps and ratios) detects it once."""
    if isinstance(image, np.ndarray):
        return _detect(load_gray(image), max_features, rootsift)
    key = (file_hash(image), int(max_features), bool(rootsift))
    hit = _FEATURES.get(key)
    if hit is not None:
        _FEATURES.move_to_end(key)
        return hit
    out = _detect(load_gray(image), max_features, rootsift)
    _FEATURES[key] = out
    while len(_FEATURES) > _FEATURES_MAX:
        _FEATURES.popitem(last=False)
    return out


def _compute(img1, img2, max_features, ratio, rootsift, mutual) -> dict:
    import cv2  # noqa: PLC0415
    p1, d1 = _features(img1, max_features, rootsift)
    p2, d2 = _features(img2, max_features, rootsift)
    empty = dict(x1=np.zeros((0, 2)), x2=np.zeros((0, 2)), ratio=np.zeros(0), nk=np.array([len(p1), len(p2)]))
    if len(p1) < 2 or len(p2) < 2:
        return empty
    bf = cv2.BFMatcher(cv2.NORM_L2)
    knn = bf.knnMatch(d1, d2, k=2)
    q, tr, rat = [], [], []
    for m in knn:
        if len(m) < 2:
            continue
        a, b = m
        r = a.distance / b.distance if b.distance > 0 else 1.0
        if r < ratio:
            q.append(a.queryIdx)
            tr.append(a.trainIdx)
            rat.append(r)
    q, tr, rat = np.array(q, int), np.array(tr, int), np.array(rat, float)
    if mutual and len(q):
        back = bf.match(d2, d1)
        best_back = np.full(len(p2), -1, int)
        for m in back:
            best_back[m.queryIdx] = m.trainIdx
        keep = best_back[tr] == q
        q, tr, rat = q[keep], tr[keep], rat[keep]
    if len(q) == 0:
        return empty
    return dict(x1=np.ascontiguousarray(p1[q]), x2=np.ascontiguousarray(p2[tr]), ratio=rat,
                nk=np.array([len(p1), len(p2)]))


def match_sift(image1: ImageLike, image2: ImageLike, max_features: int = 8000, ratio: float = 0.8,
               rootsift: bool = True, mutual: bool = False,
               cache: Optional[Union[MatchCache, str, os.PathLike, bool]] = None) -> Matches:
    """SIFT + ratio-test matches between two images (paths or arrays).

    ``cache``: a :class:`MatchCache`, a directory, ``True`` (default directory) or None (no cache); the key is
    the two images' content hashes plus the matcher settings, so renamed or copied images still hit."""
    import cv2  # noqa: PLC0415
    settings = dict(max_features=int(max_features), ratio=float(ratio), rootsift=bool(rootsift),
                    mutual=bool(mutual), version=SIFT_VERSION, opencv=cv2.__version__)

    def compute():
        return _compute(image1, image2, max_features, ratio, rootsift, mutual)

    if cache is None or cache is False or isinstance(image1, np.ndarray) or isinstance(image2, np.ndarray):
        out = compute()
    else:
        mc = cache if isinstance(cache, MatchCache) else MatchCache(None if cache is True else cache)
        key = mc.make_key(h1=file_hash(image1), h2=file_hash(image2), **settings)
        out = mc.get_or_compute(key, compute, required=("x1", "x2", "ratio", "nk"))
    nk = np.asarray(out["nk"]).reshape(-1)
    return Matches(x1=np.ascontiguousarray(out["x1"], dtype=np.float64).reshape(-1, 2),
                   x2=np.ascontiguousarray(out["x2"], dtype=np.float64).reshape(-1, 2),
                   ratio=np.asarray(out["ratio"], dtype=np.float64).reshape(-1),
                   n_keypoints1=int(nk[0]), n_keypoints2=int(nk[1]))


def undistort_points(x: np.ndarray, K: np.ndarray, dist: Optional[np.ndarray]) -> np.ndarray:
    """Pixel points with lens distortion removed (same K), via cv2.undistortPoints."""
    if dist is None or not np.any(dist) or len(x) == 0:
        return np.asarray(x, dtype=np.float64)
    import cv2  # noqa: PLC0415
    u = cv2.undistortPoints(np.asarray(x, np.float64).reshape(-1, 1, 2), np.asarray(K, np.float64),
                            np.asarray(dist, np.float64), P=np.asarray(K, np.float64))
    return np.ascontiguousarray(u.reshape(-1, 2), dtype=np.float64)
