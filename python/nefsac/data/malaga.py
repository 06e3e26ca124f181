"""Malaga Urban (2014) -> KITTI-like layout, and a loader on that layout.

The dataset ships, per extract (e.g. ``malaga-urban-dataset-extract-07``):

* ``..._rectified_1024x768_Images/img_CAMERA1_<unix time>_left.jpg`` (and ``_right.jpg``): rectified stereo;
* ``camera_params_rectified_a=0_1024x768.txt``: ``cx=... cy=... fx=... fy=...`` of the rectified images;
* ``..._all-sensors_GPS.txt``: a ``%``-commented header naming the columns, then one GPS fix a line with
  ``Time`` (unix seconds) and ``Local_X Local_Y Local_Z`` (metres, local ENU frame; X east, Y north, Z up).

The dataset has no full 6-DoF camera ground truth.  :func:`convert_to_kitti_layout` writes::

    out/sequences/XX/image_0/000000.jpg ...   (symlinks, or copies, of the left images in time order)
    out/sequences/XX/calib.txt                 "P0: fx 0 cx 0 0 fy cy 0 0 0 1 0"
    out/sequences/XX/times.txt                 image timestamps (s)
    out/poses/XX.txt                           camera-to-world 3x4 per frame (KITTI convention)

Poses come from ``poses=`` (an (N, 3, 4) / (N, 4, 4) camera-to-world array or a KITTI-format file, e.g.
from a visual-odometry or SfM run, preferred) or, failing that, from the GPS: camera centre = GPS position
interpolated at the image time, optical axis = the horizontal direction of travel, no pitch/roll.  That GPS
pose is approximate (consumer GPS, metre-level noise; camera mounting offsets ignored): use it for
translation-direction sanity checks at large frame gaps, not for sub-degree rotation ground truth.
Then :func:`load_malaga_pairs` is :func:`nefsac.data.kitti.load_kitti_pairs` on that layout.
"""
from __future__ import annotations

import os
import re
import shutil
from pathlib import Path
from typing import Iterable, Iterator, Optional, Union

import numpy as np

from . import Pair
from .kitti import load_kitti_pairs, read_poses

__all__ = ["read_camera_params", "read_gps", "gps_camera_poses", "convert_to_kitti_layout", "load_malaga_pairs",
           "MALAGA_IMAGE_RE"]

MALAGA_IMAGE_RE = re.compile(r"img_CAMERA1_(\d+(?:\.\d+)?)_(left|right)\.(jpg|png)$", re.IGNORECASE)


def read_camera_params(path: Union[str, os.PathLike]) -> np.ndarray:
    """K from a Malaga camera_params file (lines such as ``fx=795.11588``; other lines ignored)."""
    vals = {}
    for line in Path(path).read_text().splitlines():
        m = re.match(r"\s*(cx|cy|fx|fy)\s*[=:\s]\s*([-+0-9.eE]+)", line, re.IGNORECASE)
        if m and m.group(1).lower() not in vals:
            vals[m.group(1).lower()] = float(m.group(2))
    missing = {"cx", "cy", "fx", "fy"} - set(vals)
    if missing:
        raise ValueError(f"{path}: missing {sorted(missing)}")
    return np.array([[vals["fx"], 0, vals["cx"]], [0, vals["fy"], vals["cy"]], [0, 0, 1.0]])


def read_gps(path: Union[str, os.PathLike]):
    """(time (N,), local xyz (N, 3)) from an ``*_GPS.txt`` file (columns found by name in the header)."""
    header = None
    rows = []
    for line in Path(path).read_text().splitlines():
        s = line.strip()
        if not s:
            continue
        if s[0] in "%#":
            names = s.lstrip("%#").split()
            if any("local" in n.lower() for n in names):
                header = [n.lower() for n in names]
            continue
        rows.append([float(v) for v in s.split()])
    data = np.array(rows)
    it, ix = 0, (8, 9, 10)
    if header is not None and len(header) == data.shape[1]:
        it = next(i for i, n in enumerate(header) if n.startswith("time"))
        loc = [i for i, n in enumerate(header) if "local" in n]
        if len(loc) >= 3:
            ix = tuple(loc[:3])
    return data[:, it], data[:, list(ix)]


def gps_camera_poses(times: np.ndarray, gps_t: np.ndarray, gps_xyz: np.ndarray, smooth: int = 5) -> np.ndarray:
    """Approximate camera-to-world (N, 4, 4) poses at ``times`` from GPS positions (ENU, z up).

    Optical axis along the horizontal travel direction; camera y axis points down."""
    order = np.argsort(gps_t)
    gt, gx = gps_t[order], gps_xyz[order]
    C = np.column_stack([np.interp(times, gt, gx[:, k]) for k in range(3)])
    if smooth > 1 and len(gt) > smooth:
        ker = np.ones(smooth) / smooth
        gxs = np.column_stack([np.convolve(np.pad(gx[:, k], smooth // 2, mode="edge"), ker, "valid")[:len(gx)]
                               for k in range(3)])
    else:
        gxs = gx
    vel = np.column_stack([np.interp(times, gt, np.gradient(gxs[:, k], gt)) for k in range(3)])
    up = np.array([0.0, 0.0, 1.0])
    T = np.tile(np.eye(4), (len(times), 1, 1))
    last = np.array([0.0, 1.0, 0.0])
    for k in range(len(times)):
        h = vel[k].copy()
        h[2] = 0.0
        if np.linalg.norm(h) < 1e-3:        # standing still: keep the previous heading
            h = last
        h = h / np.linalg.norm(h)
        last = h
        z = h
        y = -up
        x = np.cross(y, z)
        T[k, :3, :3] = np.column_stack([x, y, z])
        T[k, :3, 3] = C[k]
    return T


def _find_one(root: Path, pattern: str) -> Optional[Path]:
    c = sorted(root.rglob(pattern))
    return c[0] if c else None


def convert_to_kitti_layout(extract_dir: Union[str, os.PathLike], out_root: Union[str, os.PathLike],
                            sequence: str = "00", poses=None, copy: bool = False,
                            camera_params: Optional[Union[str, os.PathLike]] = None,
                            gps: Optional[Union[str, os.PathLike]] = None) -> Path:
    """Write the KITTI-like layout described in the module docstring; returns the sequence folder."""
    extract_dir = Path(extract_dir)
    out_root = Path(out_root)
    imgs = []
    for p in extract_dir.rglob("*"):
        m = MALAGA_IMAGE_RE.search(p.name)
        if m and m.group(2).lower() == "left":
            imgs.append((float(m.group(1)), p))
    if not imgs:
        raise FileNotFoundError(f"no img_CAMERA1_*_left.jpg images under {extract_dir}")
    imgs.sort()
    times = np.array([t for t, _ in imgs])
    cam = Path(camera_params) if camera_params else _find_one(extract_dir, "camera_params_rectified*1024x768*.txt")
    if cam is None:
        cam = _find_one(extract_dir, "camera_params*.txt")
    if cam is None:
        raise FileNotFoundError(f"no camera_params*.txt under {extract_dir}")
    K = read_camera_params(cam)
    if poses is None:
        gps_path = Path(gps) if gps else _find_one(extract_dir, "*GPS.txt")
        if gps_path is None:
            raise FileNotFoundError(f"no poses given and no *GPS.txt under {extract_dir}")
        gt, gx = read_gps(gps_path)
        T = gps_camera_poses(times, gt, gx)
        source = f"GPS ({gps_path.name})"
    else:
        T = read_poses(poses) if isinstance(poses, (str, os.PathLike)) else np.asarray(poses, float)
        if T.shape[1:] == (3, 4):
            T = np.concatenate([T, np.tile([[[0, 0, 0, 1.0]]], (len(T), 1, 1))], axis=1)
        source = "given"
        if len(T) != len(imgs):
            raise ValueError(f"{len(T)} poses for {len(imgs)} images")
    # express in the first camera's frame, as KITTI does
    T = np.linalg.inv(T[0]) @ T
    seq_dir = out_root / "sequences" / sequence
    img_dir = seq_dir / "image_0"
    img_dir.mkdir(parents=True, exist_ok=True)
    for k, (_, src) in enumerate(imgs):
        dst = img_dir / f"{k:06d}{src.suffix.lower()}"
        if dst.exists() or dst.is_symlink():
            dst.unlink()
        if copy:
            shutil.copyfile(src, dst)
        else:
            os.symlink(os.path.abspath(src), dst)
    P = np.hstack([K, np.zeros((3, 1))])
    (seq_dir / "calib.txt").write_text("P0: " + " ".join(f"{v:.12e}" for v in P.ravel()) + "\n")
    np.savetxt(seq_dir / "times.txt", times, fmt="%.6f")
    (out_root / "poses").mkdir(parents=True, exist_ok=True)
    np.savetxt(out_root / "poses" / f"{sequence}.txt", T[:, :3, :].reshape(len(T), 12), fmt="%.9e")
    (seq_dir / "POSES_SOURCE.txt").write_text(f"poses: {source}\nextract: {extract_dir}\n")
    return seq_dir


def load_malaga_pairs(root: Union[str, os.PathLike], sequence: Union[str, int] = "00",
                      gaps: Union[int, Iterable[int]] = 1, **kw) -> Iterator[Pair]:
    """KITTI loader on a converted Malaga layout (see :func:`convert_to_kitti_layout`)."""
    for p in load_kitti_pairs(root, sequence, gaps=gaps, **kw):
        p.dataset = "malaga"
        p.name = p.name.replace("kitti/", "malaga/", 1)
        yield p
