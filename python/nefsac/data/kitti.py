"""KITTI odometry loader.

Layout (official)::

    root/sequences/XX/image_0/000000.png ...
    root/sequences/XX/calib.txt      lines "P0: 12 numbers" (the label may be missing)
    root/poses/XX.txt                one row-major 3x4 camera-to-world [R|t] per frame (metres)

Also accepted: a single sequence folder holding ``image_0/`` (or ``image_l/``), ``calib.txt`` and
``poses.txt``.  Relative pose of frames i -> j: [R|t] = T_j^-1 T_i, so x_j = R x_i + t.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Iterator, List, Optional, Tuple, Union

import numpy as np

from . import Pair, image_size, normalize_gaps, relative_pose_c2w

__all__ = ["read_calib", "read_poses", "KittiSequence", "load_kitti_pairs"]


def read_calib(path: Union[str, os.PathLike], camera: int = 0) -> Tuple[np.ndarray, np.ndarray]:
    """K (3x3) and P (3x4) of camera ``camera`` from a KITTI calib.txt (with or without "P0:" labels)."""
    path = Path(path)
    rows = []
    labelled = {}
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        label = None
        if ":" in line:
            label, line = line.split(":", 1)
            label = label.strip()
        try:
            vals = [float(v) for v in line.split()]
        except ValueError as e:
            raise ValueError(f"{path}: unreadable calibration line {line[:60]!r}: {e}") from None
        if label is not None:
            labelled[label] = vals
        rows.append(vals)
    key = f"P{camera}"
    if key in labelled:
        vals = labelled[key]
    elif not labelled:
        if camera >= len(rows):
            raise ValueError(f"{path}: no projection matrix for camera {camera}")
        vals = rows[camera]
    else:
        raise ValueError(f"{path}: no '{key}:' line")
    if len(vals) != 12:
        raise ValueError(f"{path}: {key} has {len(vals)} numbers, expected 12")
    P = np.array(vals, dtype=np.float64).reshape(3, 4)
    return P[:, :3].copy(), P


def read_poses(path: Union[str, os.PathLike]) -> np.ndarray:
    """(N, 4, 4) camera-to-world poses from a KITTI poses file (12 numbers a line)."""
    try:
        data = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except ValueError as e:
        raise ValueError(f"{path}: unreadable poses file: {e}") from None
    if data.size == 0:
        raise ValueError(f"{path}: no poses")
    if data.shape[1] == 13:          # some copies prefix a timestamp / frame index
        data = data[:, 1:]
    if data.shape[1] != 12:
        raise ValueError(f"{path}: expected 12 numbers per line, got {data.shape[1]}")
    T = np.tile(np.eye(4), (len(data), 1, 1))
    T[:, :3, :] = data.reshape(-1, 3, 4)
    return T


class KittiSequence:
    """One KITTI odometry sequence: images, K (of the chosen camera) and camera-to-world poses."""

    def __init__(self, root: Union[str, os.PathLike], sequence: Union[str, int, None] = None, camera: int = 0):
        root = Path(root)
        seq = None if sequence is None else (f"{int(sequence):02d}" if str(sequence).isdigit() else str(sequence))
        if seq is not None and (root / "sequences" / seq).is_dir():
            seq_dir = root / "sequences" / seq
            poses = root / "poses" / f"{seq}.txt"
            if not poses.exists():
                poses = seq_dir / "poses.txt"
        else:
            seq_dir = root if seq is None else root / seq
            poses = seq_dir / "poses.txt"
        if not seq_dir.is_dir():
            raise FileNotFoundError(f"KITTI sequence folder not found: {seq_dir}")
        img_dir = None
        for cand in (f"image_{camera}", "image_l" if camera == 0 else "image_r"):
            if (seq_dir / cand).is_dir():
                img_dir = seq_dir / cand
                break
        if img_dir is None:
            raise FileNotFoundError(f"no image_{camera}/ folder in {seq_dir}")
        calib = seq_dir / "calib.txt"
        if not calib.exists():
            raise FileNotFoundError(f"missing {calib}")
        self.name = seq if seq is not None else seq_dir.name
        self.seq_dir = seq_dir
        self.image_dir = img_dir
        self.K, self.P = read_calib(calib, camera)
        self.images: List[Path] = sorted(p for p in img_dir.iterdir() if p.suffix.lower() in (".png", ".jpg"))
        self.poses: Optional[np.ndarray] = read_poses(poses) if poses.exists() else None
        if self.poses is not None and len(self.poses) < len(self.images):
            raise ValueError(f"{poses}: {len(self.poses)} poses for {len(self.images)} images in {img_dir} "
                             f"(the trajectory is shorter than the frame list)")
        self.image_size = image_size(self.images[0]) if self.images else None

    def __len__(self) -> int:
        return len(self.images)

    def pair(self, i: int, j: int) -> Pair:
        if self.poses is None:
            raise ValueError(f"sequence {self.name} has no ground-truth poses")
        R, t = relative_pose_c2w(self.poses[i], self.poses[j])
        return Pair(
            name=f"kitti/{self.name}/{i:06d}-{j:06d}", image1=str(self.images[i]), image2=str(self.images[j]),
            K1=self.K.copy(), K2=self.K.copy(), image_size1=self.image_size, image_size2=self.image_size,
            R=R, t=t, dataset="kitti", meta={"sequence": self.name, "frame1": i, "frame2": j, "gap": j - i})


def load_kitti_pairs(root: Union[str, os.PathLike], sequence: Union[str, int, None] = "06",
                     gaps: Union[int, Iterable[int]] = 1, stride: int = 1, start: int = 0,
                     max_pairs: Optional[int] = None, camera: int = 0) -> Iterator[Pair]:
    """Pairs (i, i + gap) for each gap in ``gaps`` (an int, list or range) and i = start, start + stride, ..."""
    seq = KittiSequence(root, sequence, camera)
    count = 0
    for gap in normalize_gaps(gaps):
        for i in range(start, len(seq) - gap, stride):
            if max_pairs is not None and count >= max_pairs:
                return
            yield seq.pair(i, i + gap)
            count += 1
