"""TUM RGB-D loader.

``groundtruth.txt``: ``timestamp tx ty tz qx qy qz qw``, the pose of the colour camera's optical centre in
the motion-capture world frame (camera-to-world, quaternion scalar last).  Images are named by timestamp
(``rgb/1311868169.163498.png``).  Each image is associated with the ground-truth sample nearest in time
(or linearly interpolated).  Relative pose i -> j: [R|t] = T_j^-1 T_i (metres).

Intrinsics are not in the dataset files; the published ones (colour camera) are used.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Iterator, Optional, Sequence, Tuple, Union

import numpy as np

from . import Pair, image_size, normalize_gaps, quat_to_rotation, relative_pose_c2w

__all__ = ["TUM_INTRINSICS", "read_groundtruth", "associate", "load_tum_pairs", "tum_camera"]

# fx, fy, cx, cy, (k1, k2, p1, p2, k3) of the colour cameras (TUM RGB-D "file formats" page)
TUM_INTRINSICS = {
    "fr1": ((517.3, 516.5, 318.6, 255.3), (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)),
    "fr2": ((520.9, 521.0, 325.1, 249.7), (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)),
    "fr3": ((535.4, 539.2, 320.1, 247.6), (0.0, 0.0, 0.0, 0.0, 0.0)),
}


def tum_camera(name: str) -> Tuple[np.ndarray, np.ndarray]:
    """K and distortion for "fr1" / "fr2" / "fr3" (also accepts "freiburg2_desk" etc.)."""
    key = name.lower()
    for k, alias in (("fr1", "freiburg1"), ("fr2", "freiburg2"), ("fr3", "freiburg3")):
        if k in key or alias in key:
            (fx, fy, cx, cy), d = TUM_INTRINSICS[k]
            return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), np.array(d, dtype=np.float64)
    raise ValueError(f"unknown TUM camera {name!r}; expected fr1, fr2 or fr3")


def read_groundtruth(path: Union[str, os.PathLike]) -> Tuple[np.ndarray, np.ndarray]:
    """(timestamps (N,), camera-to-world poses (N, 4, 4)) from a TUM groundtruth.txt."""
    rows = []
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            try:
                vals = [float(v) for v in line.split()]
            except ValueError as e:
                raise ValueError(f"{path}: unreadable ground-truth line {line[:60]!r}: {e}") from None
            if len(vals) != 8:
                raise ValueError(f"{path}: expected 8 numbers per line, got {len(vals)}")
            rows.append(vals)
    if not rows:
        raise ValueError(f"{path}: no ground-truth poses")
    data = np.array(rows)
    T = np.tile(np.eye(4), (len(data), 1, 1))
    for k, r in enumerate(data):
        T[k, :3, :3] = quat_to_rotation(*r[4:8])
        T[k, :3, 3] = r[1:4]
    return data[:, 0], T


def _slerp_pose(Ta, Tb, w):
    """Interpolate two poses (w in [0, 1]) via rotation-vector interpolation of the relative rotation."""
    Rrel = Ta[:3, :3].T @ Tb[:3, :3]
    c = np.clip((np.trace(Rrel) - 1) / 2, -1, 1)
    ang = np.arccos(c)
    T = np.eye(4)
    if ang < 1e-9:
        T[:3, :3] = Ta[:3, :3]
    else:
        axis = np.array([Rrel[2, 1] - Rrel[1, 2], Rrel[0, 2] - Rrel[2, 0], Rrel[1, 0] - Rrel[0, 1]]) / (2 * np.sin(ang))
        a = w * ang
        Kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        T[:3, :3] = Ta[:3, :3] @ (np.eye(3) + np.sin(a) * Kx + (1 - np.cos(a)) * Kx @ Kx)
    T[:3, 3] = (1 - w) * Ta[:3, 3] + w * Tb[:3, 3]
    return T


def associate(stamps: np.ndarray, gt_stamps: np.ndarray, gt_poses: np.ndarray, max_dt: float = 0.02,
              interpolate: bool = False) -> Tuple[np.ndarray, np.ndarray]:
    """Pose per query timestamp: nearest GT sample (or interpolated); returns (poses (M,4,4), |dt| (M,)).

    Rows with no GT sample within ``max_dt`` seconds get NaN poses."""
    order = np.argsort(gt_stamps)
    gs, gp = gt_stamps[order], gt_poses[order]
    idx = np.clip(np.searchsorted(gs, stamps), 1, len(gs) - 1)
    left, right = idx - 1, idx
    pick = np.where(np.abs(stamps - gs[left]) <= np.abs(stamps - gs[right]), left, right)
    dt = np.abs(stamps - gs[pick])
    out = gp[pick].copy()
    if interpolate:
        for k, s in enumerate(stamps):
            a, b = left[k], right[k]
            if gs[a] <= s <= gs[b] and gs[b] > gs[a]:
                out[k] = _slerp_pose(gp[a], gp[b], (s - gs[a]) / (gs[b] - gs[a]))
                dt[k] = min(s - gs[a], gs[b] - s)
    out[dt > max_dt] = np.nan
    return out, dt


def _find_layout(root: Path, groundtruth: Optional[Path], image_dir: Optional[Path]):
    if image_dir is None:
        if (root / "rgb").is_dir():
            image_dir = root / "rgb"
        else:
            cands = [d for d in sorted(root.rglob("*")) if d.is_dir() and any(d.glob("*.png"))]
            if not cands:
                raise FileNotFoundError(f"no image folder found under {root}")
            image_dir = cands[0]
    if groundtruth is None:
        if (root / "groundtruth.txt").exists():
            groundtruth = root / "groundtruth.txt"
        else:
            cands = sorted(root.rglob("*groundtruth*.txt"))
            if not cands:
                raise FileNotFoundError(f"no groundtruth.txt found under {root}")
            groundtruth = cands[0]
    return groundtruth, image_dir


def load_tum_pairs(root: Union[str, os.PathLike], gaps: Union[int, Iterable[int]] = 1,
                   pairs: Optional[Sequence[Tuple[int, int]]] = None, camera: Optional[str] = None,
                   groundtruth: Optional[Union[str, os.PathLike]] = None,
                   image_dir: Optional[Union[str, os.PathLike]] = None, max_dt: float = 0.02,
                   interpolate: bool = False) -> Iterator[Pair]:
    """Pairs of frames (i, i + gap) (or explicit index ``pairs``) of a TUM RGB-D sequence.

    ``camera``: "fr1" / "fr2" / "fr3"; by default guessed from the path (e.g. "freiburg2", "fr2_desk")."""
    root = Path(root)
    gt_path, img_dir = _find_layout(root, Path(groundtruth) if groundtruth else None,
                                    Path(image_dir) if image_dir else None)
    if camera is None:
        camera = str(root) + " " + gt_path.name
    K, dist = tum_camera(camera)
    gt_t, gt_T = read_groundtruth(gt_path)
    images = sorted(img_dir.glob("*.png"), key=lambda p: float(p.stem))
    stamps = np.array([float(p.stem) for p in images])
    poses, dt = associate(stamps, gt_t, gt_T, max_dt=max_dt, interpolate=interpolate)
    size = image_size(images[0]) if images else (640, 480)
    if pairs is None:
        pairs = [(i, i + g) for g in normalize_gaps(gaps) for i in range(len(images) - g)]
    for i, j in pairs:
        if np.isnan(poses[i]).any() or np.isnan(poses[j]).any():
            continue
        R, t = relative_pose_c2w(poses[i], poses[j])
        yield Pair(
            name=f"tum/{root.name}/{images[i].stem}-{images[j].stem}", image1=str(images[i]),
            image2=str(images[j]), K1=K.copy(), K2=K.copy(), image_size1=size, image_size2=size, R=R, t=t,
            dataset="tum", dist1=dist.copy(), dist2=dist.copy(),
            meta={"frame1": i, "frame2": j, "gap": j - i, "timestamp1": stamps[i], "timestamp2": stamps[j],
                  "gt_dt1": float(dt[i]), "gt_dt2": float(dt[j])})
