"""Strecha et al. (CVPR 2008) multi-view benchmark loader (fountain-P11, Herz-Jesus-P8, ...).

Layout::

    scene/images/0000.jpg ...
    scene/gt_dense_cameras/0000.jpg.camera

``*.camera``: lines 1-3 K, line 4 radial distortion, lines 5-7 R (camera-to-world rotation), line 8
camera centre C (world), line 9 "width height".  Projection x ~ K R^T (X - C).  Relative pose i -> j:
R = R_j^T R_i, t = R_j^T (C_i - C_j) (metres).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path
from typing import Iterable, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np

from . import Pair, normalize_gaps

__all__ = ["StrechaCamera", "read_camera", "load_strecha_pairs", "list_scenes"]


@dataclass
class StrechaCamera:
    K: np.ndarray
    dist: np.ndarray
    R_c2w: np.ndarray
    C: np.ndarray
    size: Tuple[int, int]


def read_camera(path: Union[str, os.PathLike]) -> StrechaCamera:
    vals = [float(v) for v in Path(path).read_text().split()]
    if len(vals) < 24:
        raise ValueError(f"{path}: expected 26 numbers in a Strecha .camera file, got {len(vals)}")
    if not np.all(np.isfinite(vals)):
        raise ValueError(f"{path}: a Strecha .camera file of finite numbers expected (e.g. 1e400 overflows)")
    K = np.array(vals[0:9]).reshape(3, 3)
    dist = np.array(vals[9:12])
    R = np.array(vals[12:21]).reshape(3, 3)
    C = np.array(vals[21:24])
    size = (int(vals[24]), int(vals[25])) if len(vals) >= 26 else (int(round(2 * K[0, 2])), int(round(2 * K[1, 2])))
    return StrechaCamera(K=K, dist=dist, R_c2w=R, C=C, size=size)


def list_scenes(root: Union[str, os.PathLike]) -> List[Path]:
    root = Path(root)
    return sorted(p for p in root.iterdir() if (p / "gt_dense_cameras").is_dir())


def load_strecha_pairs(scene_dir: Union[str, os.PathLike], gaps: Union[int, Iterable[int], None] = 1,
                       pairs: Optional[Sequence[Tuple[int, int]]] = None) -> Iterator[Pair]:
    """Pairs of views (i, i + gap) of one scene (``gaps=None``: all i < j), or the explicit ``pairs``."""
    scene_dir = Path(scene_dir)
    cam_dir = scene_dir / "gt_dense_cameras"
    if not cam_dir.is_dir():
        raise FileNotFoundError(f"missing {cam_dir}")
    cam_files = sorted(cam_dir.glob("*.camera"))
    names = [f.name[: -len(".camera")] for f in cam_files]
    cams = [read_camera(f) for f in cam_files]
    n = len(cams)
    if pairs is None:
        if gaps is None:
            pairs = list(combinations(range(n), 2))
        else:
            pairs = [(i, i + g) for g in normalize_gaps(gaps) for i in range(n - g)]
    for i, j in pairs:
        a, b = cams[i], cams[j]
        R = b.R_c2w.T @ a.R_c2w
        t = b.R_c2w.T @ (a.C - b.C)
        im1 = scene_dir / "images" / names[i]
        im2 = scene_dir / "images" / names[j]
        yield Pair(
            name=f"strecha/{scene_dir.name}/{names[i]}-{names[j]}",
            image1=str(im1) if im1.exists() else None, image2=str(im2) if im2.exists() else None,
            K1=a.K.copy(), K2=b.K.copy(), image_size1=a.size, image_size2=b.size, R=R, t=t,
            dataset="strecha", meta={"scene": scene_dir.name, "frame1": i, "frame2": j, "gap": j - i},
            dist1=a.dist.copy() if np.any(a.dist) else None, dist2=b.dist.copy() if np.any(b.dist) else None)
