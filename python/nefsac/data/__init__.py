"""Dataset loaders yielding :class:`Pair` records with ground-truth relative pose.

Convention everywhere: x2 = R x1 + t maps camera-1 coordinates into camera 2;
E = [t]_x R, F = K2^-T E K1^-1, pixel coordinates (x right, y down).

Loaders (imported lazily so that ``import nefsac.data`` needs numpy only):
  kitti.load_kitti_pairs, strecha.load_strecha_pairs, tum.load_tum_pairs,
  scannet.load_superglue_pairs, phototourism.load_phototourism_pairs,
  malaga.load_malaga_pairs, poses_only.load_poses_only / synthetic_from_pose,
  matching.match_sift, cache.MatchCache; pairs.build_pair_set (a correspondence set with ground truth, the
  ``nefsac pairs`` command).
"""
from __future__ import annotations

import importlib
import os
import struct
from dataclasses import dataclass, field
from typing import Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np

__all__ = [
    "Pair",
    "relative_pose_c2w",
    "relative_pose_w2c",
    "essential_from_pose",
    "fundamental_from_pose",
    "image_size",
    "normalize_gaps",
    "quat_to_rotation",
]


@dataclass
class Pair:
    """One image pair with ground truth.  ``t`` is metric when the dataset is, otherwise up to scale."""
    name: str
    image1: Optional[str]
    image2: Optional[str]
    K1: np.ndarray
    K2: np.ndarray
    image_size1: Tuple[int, int]          # (width, height)
    image_size2: Tuple[int, int]
    R: np.ndarray                         # x2 = R x1 + t
    t: np.ndarray
    dataset: str = ""
    meta: dict = field(default_factory=dict)   # frame gap, frame ids, timestamps, scene, ...
    dist1: Optional[np.ndarray] = None    # OpenCV distortion coefficients (k1 k2 p1 p2 k3) if any
    dist2: Optional[np.ndarray] = None
    #: pre-computed correspondences when the dataset ships them (e.g. PhotoTourism h5)
    x1: Optional[np.ndarray] = None
    x2: Optional[np.ndarray] = None
    quality: Optional[np.ndarray] = None
    F_gt: Optional[np.ndarray] = None     # dataset-provided F if any (else use .F)

    @property
    def E(self) -> np.ndarray:
        return essential_from_pose(self.R, self.t)

    @property
    def F(self) -> np.ndarray:
        return fundamental_from_pose(self.R, self.t, self.K1, self.K2)

    @property
    def baseline(self) -> float:
        return float(np.linalg.norm(self.t))

    @property
    def rotation_deg(self) -> float:
        c = np.clip((np.trace(self.R) - 1.0) / 2.0, -1.0, 1.0)
        return float(np.degrees(np.arccos(c)))


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def essential_from_pose(R, t) -> np.ndarray:
    """E = [t]_x R with unit Frobenius norm (t may be metric)."""
    E = _skew(np.asarray(t, float).reshape(3)) @ np.asarray(R, float)
    n = np.linalg.norm(E)
    return E / n if n > 0 else E


def fundamental_from_pose(R, t, K1, K2) -> np.ndarray:
    F = np.linalg.inv(np.asarray(K2, float)).T @ essential_from_pose(R, t) @ np.linalg.inv(np.asarray(K1, float))
    n = np.linalg.norm(F)
    return F / n if n > 0 else F


def relative_pose_c2w(T1, T2) -> Tuple[np.ndarray, np.ndarray]:
    """Relative pose from camera-to-world 4x4 (or 3x4) poses: x2 = R x1 + t with [R|t] = T2^-1 T1."""
    A = _as4(T1)
    B = _as4(T2)
    T = np.linalg.inv(B) @ A
    return T[:3, :3].copy(), T[:3, 3].copy()


def relative_pose_w2c(T1, T2) -> Tuple[np.ndarray, np.ndarray]:
    """Relative pose from world-to-camera poses: [R|t] = T2 T1^-1, i.e. R = R2 R1^T, t = t2 - R t1."""
    A = _as4(T1)
    B = _as4(T2)
    R = B[:3, :3] @ A[:3, :3].T
    t = B[:3, 3] - R @ A[:3, 3]
    return R, t


def _as4(T) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape == (4, 4):
        return T
    if T.shape == (3, 4):
        out = np.eye(4)
        out[:3] = T
        return out
    raise ValueError(f"expected a 3x4 or 4x4 pose, got shape {T.shape}")


def quat_to_rotation(qx, qy, qz, qw) -> np.ndarray:
    """Rotation matrix of a (Hamilton, scalar-last) unit quaternion."""
    q = np.array([qx, qy, qz, qw], dtype=np.float64)
    q /= np.linalg.norm(q)
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def normalize_gaps(gaps: Union[int, Iterable[int]]) -> List[int]:
    if isinstance(gaps, (int, np.integer)):
        return [int(gaps)]
    out = sorted({int(g) for g in gaps})
    if any(g <= 0 for g in out):
        raise ValueError("frame gaps must be positive")
    return out


def image_size(path: Union[str, os.PathLike]) -> Tuple[int, int]:
    """(width, height) of a PNG or JPEG from its header (falls back to OpenCV for other formats)."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            head = f.read(26)
            if head[:8] == b"\x89PNG\r\n\x1a\n":
                w, h = struct.unpack(">II", head[16:24])
                return int(w), int(h)
            if head[:2] == b"\xff\xd8":
                f.seek(2)
                while True:
                    b = f.read(1)
                    while b and b != b"\xff":
                        b = f.read(1)
                    while b == b"\xff":
                        b = f.read(1)
                    if not b:
                        break
                    marker = b[0]
                    if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                        continue
                    seg = f.read(2)
                    if len(seg) < 2:
                        break
                    L = struct.unpack(">H", seg)[0]
                    if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
                        data = f.read(5)
                        h, w = struct.unpack(">HH", data[1:5])
                        return int(w), int(h)
                    f.seek(L - 2, 1)
    except OSError as e:
        raise OSError(f"cannot read image {path}: {e}") from e
    import cv2  # noqa: PLC0415
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise OSError(f"cannot read image {path}")
    return int(img.shape[1]), int(img.shape[0])


_LAZY = {"kitti", "strecha", "tum", "scannet", "phototourism", "malaga", "poses_only", "matching", "cache"}


def __getattr__(name):
    if name in _LAZY:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(name)
