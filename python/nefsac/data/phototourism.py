"""PhotoTourism pairs in the layout of the CVPR 2020 RANSAC tutorial data (Image Matching Challenge subset).

Per scene folder (``<root>/<split>/<scene>/``)::

    matches.h5     key "img1-img2" -> (N, 4) float pixels [x1 y1 x2 y2]
    match_conf.h5  key "img1-img2" -> (N,) or (N, 1): SIFT second-nearest-neighbour ratio (lower = better)
    K1_K2.h5       key "img1-img2" -> (1, 2, 3, 3) intrinsics of both images (any shape reshaping to (2, 3, 3))
    Fgt.h5         key "img1-img2" -> (3, 3) ground-truth F (pixels)
    R.h5, T.h5     key "img"       -> world-to-camera rotation (3, 3) and translation (3,) / (3, 1)
    images/img.jpg (optional)

Relative pose: R = R2 R1^T, t = T2 - R T1 (x2 = R x1 + t, translation up to the reconstruction's scale).
Match quality is 1 - ratio (set ``conf_is_ratio=False`` if the scores are already higher-is-better).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Iterator, Optional, Union

import numpy as np

from . import Pair, image_size

__all__ = ["load_phototourism_pairs", "list_scenes", "REQUIRED_FILES"]

REQUIRED_FILES = ("matches.h5", "K1_K2.h5", "R.h5", "T.h5")


def list_scenes(root: Union[str, os.PathLike]) -> list:
    root = Path(root)
    if all((root / f).exists() for f in REQUIRED_FILES):
        return [root]
    return sorted(p.parent for p in root.rglob("matches.h5") if all((p.parent / f).exists() for f in REQUIRED_FILES))


def _load_h5(path: Path, keys: Optional[Iterable[str]] = None) -> dict:
    import h5py  # noqa: PLC0415
    out = {}
    try:
        with h5py.File(path, "r") as f:
            for k in (f.keys() if keys is None else keys):
                if k in f:
                    out[k] = np.asarray(f[k][...])
    except OSError as e:
        raise OSError(f"cannot read {path}: {e}") from e
    return out


def _size_from_K(K):
    w, h = int(round(2 * K[0, 2])), int(round(2 * K[1, 2]))
    return w + (w % 2), h + (h % 2)


def load_phototourism_pairs(scene_dir: Union[str, os.PathLike], max_pairs: Optional[int] = None,
                            conf_is_ratio: bool = True, with_matches: bool = True) -> Iterator[Pair]:
    scene_dir = Path(scene_dir)
    missing = [f for f in REQUIRED_FILES if not (scene_dir / f).exists()]
    if missing:
        raise FileNotFoundError(f"{scene_dir}: missing {', '.join(missing)}")
    import h5py  # noqa: PLC0415
    with h5py.File(scene_dir / "matches.h5", "r") as f:
        keys = sorted(f.keys())
    if max_pairs is not None:
        keys = keys[:max_pairs]
    K12 = _load_h5(scene_dir / "K1_K2.h5", keys)
    Fgt = _load_h5(scene_dir / "Fgt.h5", keys) if (scene_dir / "Fgt.h5").exists() else {}
    Rs = _load_h5(scene_dir / "R.h5")
    Ts = _load_h5(scene_dir / "T.h5")
    matches = _load_h5(scene_dir / "matches.h5", keys) if with_matches else {}
    conf = _load_h5(scene_dir / "match_conf.h5", keys) if with_matches and (scene_dir / "match_conf.h5").exists() \
        else {}
    img_dir = scene_dir / "images"
    for key in keys:
        parts = key.split("-")
        if len(parts) != 2:
            raise ValueError(f"{scene_dir}: pair key {key!r} is not 'img1-img2'")
        a, b = parts
        if a not in Rs or b not in Rs or a not in Ts or b not in Ts:
            raise KeyError(f"{scene_dir}: no R/T for {a!r} or {b!r}")
        Ks = np.asarray(K12[key], dtype=np.float64).reshape(-1, 3, 3)
        K1, K2 = Ks[0], Ks[1]
        R1, R2 = np.asarray(Rs[a], float).reshape(3, 3), np.asarray(Rs[b], float).reshape(3, 3)
        T1, T2 = np.asarray(Ts[a], float).reshape(3), np.asarray(Ts[b], float).reshape(3)
        R = R2 @ R1.T
        t = T2 - R @ T1
        paths, sizes = [], []
        for name, K in ((a, K1), (b, K2)):
            p = next((img_dir / (name + ext) for ext in (".jpg", ".png", ".JPG") if (img_dir / (name + ext)).exists()),
                     None)
            paths.append(str(p) if p is not None else None)
            sizes.append(image_size(p) if p is not None else _size_from_K(K))
        x1 = x2 = q = None
        if with_matches:
            m = np.asarray(matches[key], dtype=np.float64).reshape(-1, 4)
            x1, x2 = np.ascontiguousarray(m[:, :2]), np.ascontiguousarray(m[:, 2:])
            if key in conf:
                c = np.asarray(conf[key], dtype=np.float64).reshape(-1)
                q = np.clip(1.0 - c, 0.0, 1.0) if conf_is_ratio else c
        F = np.asarray(Fgt[key], float).reshape(3, 3) if key in Fgt else None
        yield Pair(name=f"phototourism/{scene_dir.name}/{key}", image1=paths[0], image2=paths[1], K1=K1, K2=K2,
                   image_size1=sizes[0], image_size2=sizes[1], R=R, t=t, dataset="phototourism",
                   meta={"scene": scene_dir.name, "key": key}, x1=x1, x2=x2, quality=q, F_gt=F)
