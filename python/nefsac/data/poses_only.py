"""Real relative poses and intrinsics without images (``../shared/data/poses-only``), for
"real motion, synthetic structure" data.

Domains:
  * ``kitti``: ``kitti/XX.txt`` camera-to-world 3x4 per frame (metres); pairs by frame gap; intrinsics and
    image size per sequence as in KITTI's calib files;
  * ``yfcc``: ``yfcc/yfcc_test_pairs_with_gt.txt`` (SuperGlue format, translation up to scale, ~640x480);
  * ``megadepth``: ``megadepth-1500/megadepth_1500_pairs_with_gt.txt`` (translation up to scale);
  * ``scannet``: ``scannet-1500/scannet_test_pairs_with_gt.txt`` (SuperGlue format, metres).

All yield :class:`nefsac.data.Pair` with ``image1 = image2 = None``.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Iterator, Optional, Sequence, Union

import numpy as np

from . import Pair, normalize_gaps, relative_pose_c2w
from .kitti import read_poses
from .scannet import load_superglue_pairs

__all__ = ["KITTI_SEQUENCE_CAMERAS", "load_poses_only", "synthetic_from_pose", "DOMAIN_KIND", "default_root"]

# sequence -> (fx, cx, cy, width, height); fx = fy
KITTI_SEQUENCE_CAMERAS = {
    **{f"{s:02d}": (718.856, 607.1928, 185.2157, 1241, 376) for s in (0, 1, 2)},
    "03": (721.5377, 609.5593, 172.854, 1242, 375),
    **{f"{s:02d}": (707.0912, 601.8873, 183.1104, 1226, 370) for s in range(4, 11)},
}

#: which synthetic-structure kind goes with each pose domain
DOMAIN_KIND = {"kitti": "driving", "yfcc": "photo", "megadepth": "photo", "scannet": "generic"}

_FILES = {
    "yfcc": "yfcc/yfcc_test_pairs_with_gt.txt",
    "megadepth": "megadepth-1500/megadepth_1500_pairs_with_gt.txt",
    "scannet": "scannet-1500/scannet_test_pairs_with_gt.txt",
}


def default_root() -> Path:
    """``<repo>/../shared/data/poses-only`` (or $NEFSAC_POSES_ONLY, or $NEFSAC_SHARED/data/poses-only)."""
    env = os.environ.get("NEFSAC_POSES_ONLY")
    if env:
        return Path(env)
    shared = os.environ.get("NEFSAC_SHARED")
    if shared:
        return Path(shared) / "data" / "poses-only"
    return Path(__file__).resolve().parents[3].parent / "shared" / "data" / "poses-only"


def _kitti(root: Path, sequences, gaps, stride, max_pairs) -> Iterator[Pair]:
    seqs = sorted(p.stem for p in (root / "kitti").glob("[0-9][0-9].txt")) if sequences is None else \
        [f"{int(s):02d}" for s in sequences]
    count = 0
    for seq in seqs:
        T = read_poses(root / "kitti" / f"{seq}.txt")
        fx, cx, cy, w, h = KITTI_SEQUENCE_CAMERAS[seq]
        K = np.array([[fx, 0, cx], [0, fx, cy], [0, 0, 1.0]])
        for gap in normalize_gaps(gaps):
            for i in range(0, len(T) - gap, stride):
                if max_pairs is not None and count >= max_pairs:
                    return
                R, t = relative_pose_c2w(T[i], T[i + gap])
                yield Pair(name=f"kitti/{seq}/{i:06d}-{i + gap:06d}", image1=None, image2=None, K1=K.copy(),
                           K2=K.copy(), image_size1=(w, h), image_size2=(w, h), R=R, t=t, dataset="kitti",
                           meta={"sequence": seq, "frame1": i, "frame2": i + gap, "gap": gap, "domain": "kitti"})
                count += 1


def load_poses_only(domain: str, root: Optional[Union[str, os.PathLike]] = None,
                    sequences: Optional[Sequence[Union[int, str]]] = None, gaps: Union[int, Iterable[int]] = 1,
                    stride: int = 1, max_pairs: Optional[int] = None) -> Iterator[Pair]:
    """Real relative poses of one domain: "kitti" | "yfcc" | "megadepth" | "scannet".

    ``sequences``, ``gaps``, ``stride`` apply to KITTI; ``max_pairs`` to all."""
    root = Path(root) if root is not None else default_root()
    if domain == "kitti":
        yield from _kitti(root, sequences, gaps, stride, max_pairs)
        return
    if domain not in _FILES:
        raise ValueError(f"unknown domain {domain!r}; expected kitti, yfcc, megadepth or scannet")
    path = root / _FILES[domain]
    if not path.exists():
        raise FileNotFoundError(f"missing {path}")
    for k, p in enumerate(load_superglue_pairs(path, None, dataset=domain,
                                               image_size_default=(1296, 968) if domain == "scannet" else None)):
        if max_pairs is not None and k >= max_pairs:
            return
        p.meta["domain"] = domain
        yield p


def synthetic_from_pose(pair: Pair, kind: Optional[str] = None, n: int = 1000, inlier_ratio: float = 0.5,
                        noise_px: float = 0.5, seed: int = 0, **kw):
    """SyntheticPair with the real motion and intrinsics of ``pair`` and synthetic structure.

    ``kind`` defaults from the pair's domain (kitti -> driving, yfcc/megadepth -> photo, scannet -> generic).
    KITTI translations are metric and used as they are; for up-to-scale domains the scene depth adapts to
    the baseline; ScanNet uses indoor depths (0.5-8 m) unless ``depth_range`` is given."""
    from ..synthetic import make_pair  # noqa: PLC0415
    domain = pair.meta.get("domain", pair.dataset)
    if kind is None:
        kind = DOMAIN_KIND.get(domain, "generic")
    if domain == "scannet" and "depth_range" not in kw:
        kw["depth_range"] = (0.5, 8.0)
    sp = make_pair(kind=kind, n=n, inlier_ratio=inlier_ratio, noise_px=noise_px, seed=seed, R=pair.R, t=pair.t,
                   K1=pair.K1, K2=pair.K2, image_size1=tuple(pair.image_size1), image_size2=tuple(pair.image_size2),
                   **kw)
    sp.meta["source_pair"] = pair.name
    return sp
