"""SuperGlue-format pair lists (ScanNet, YFCC; also the LoFTR MegaDepth-1500 list).

SuperGlue format, one pair a line::

    name0 name1 rot0 rot1 K0(9, row-major) K1(9) T_0to1(16, row-major 4x4)

T_0to1 maps camera-0 coordinates to camera-1 (x1 = R x0 + t); metres for ScanNet, up to scale for YFCC.
rot0/rot1 are EXIF-like quarter-turn flags (0 everywhere in the shipped lists).

MegaDepth-1500 (as written in ../shared/data/poses-only)::

    scene name0 name1 K0(9) K1(9) T_0to1(16) overlap
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterator, List, Optional, Tuple, Union

import numpy as np

from . import Pair, image_size

__all__ = ["read_superglue_pairs", "read_megadepth_pairs", "load_superglue_pairs", "size_from_K",
           "SCANNET_IMAGE_SIZE"]

SCANNET_IMAGE_SIZE = (1296, 968)


def size_from_K(K: np.ndarray) -> Tuple[int, int]:
    """Image size guessed from a centred principal point (rounded up to even numbers)."""
    w, h = int(round(2 * K[0, 2])), int(round(2 * K[1, 2]))
    return w + (w % 2), h + (h % 2)


def read_superglue_pairs(path: Union[str, os.PathLike]) -> List[dict]:
    out = []
    with open(path) as f:
        for ln, line in enumerate(f, 1):
            v = line.split()
            if not v:
                continue
            if len(v) < 38:
                raise ValueError(f"{path}:{ln}: expected 38 fields (SuperGlue format), got {len(v)}")
            nums = np.array(v[2:38], dtype=np.float64)
            out.append(dict(name0=v[0], name1=v[1], rot0=int(nums[0]), rot1=int(nums[1]),
                            K0=nums[2:11].reshape(3, 3), K1=nums[11:20].reshape(3, 3),
                            T=nums[20:36].reshape(4, 4), extra=v[38:]))
    return out


def read_megadepth_pairs(path: Union[str, os.PathLike]) -> List[dict]:
    out = []
    with open(path) as f:
        for ln, line in enumerate(f, 1):
            v = line.split()
            if not v:
                continue
            if len(v) < 37:
                raise ValueError(f"{path}:{ln}: expected 38 fields (MegaDepth-1500 format), got {len(v)}")
            nums = np.array(v[3:37], dtype=np.float64)
            out.append(dict(scene=v[0], name0=v[1], name1=v[2], rot0=0, rot1=0,
                            K0=nums[0:9].reshape(3, 3), K1=nums[9:18].reshape(3, 3),
                            T=nums[18:34].reshape(4, 4),
                            overlap=float(v[37]) if len(v) > 37 else None))
    return out


def load_superglue_pairs(pairs_file: Union[str, os.PathLike], image_root: Optional[Union[str, os.PathLike]] = None,
                         dataset: str = "scannet", image_size_default: Optional[Tuple[int, int]] = None,
                         fmt: str = "auto") -> Iterator[Pair]:
    """Pairs of a SuperGlue (or MegaDepth-1500) list.

    image paths are ``image_root/name`` when image_root is given and the file exists, else None;
    image sizes are read from the images, else ``image_size_default`` (ScanNet: 1296x968), else from K."""
    pairs_file = Path(pairs_file)
    if fmt == "auto":
        first = next((ln.split() for ln in open(pairs_file) if ln.strip()), [])
        fmt = "megadepth" if len(first) == 38 and not _is_number(first[2]) else "superglue"
    recs = read_megadepth_pairs(pairs_file) if fmt == "megadepth" else read_superglue_pairs(pairs_file)
    if image_size_default is None and dataset == "scannet":
        image_size_default = SCANNET_IMAGE_SIZE
    root = Path(image_root) if image_root is not None else None
    for k, r in enumerate(recs):
        paths, sizes = [], []
        for name, K in ((r["name0"], r["K0"]), (r["name1"], r["K1"])):
            p = root / name if root is not None else None
            if p is not None and p.exists():
                paths.append(str(p))
                sizes.append(image_size(p))
            else:
                paths.append(None)
                sizes.append(tuple(image_size_default) if image_size_default else size_from_K(K))
        meta = {"index": k, "rot0": r["rot0"], "rot1": r["rot1"]}
        if "overlap" in r:
            meta.update(scene=r["scene"], overlap=r["overlap"])
        yield Pair(name=f"{dataset}/{r['name0']}-{r['name1']}", image1=paths[0], image2=paths[1],
                   K1=r["K0"].copy(), K2=r["K1"].copy(), image_size1=sizes[0], image_size2=sizes[1],
                   R=r["T"][:3, :3].copy(), t=r["T"][:3, 3].copy(), dataset=dataset, meta=meta)


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False
