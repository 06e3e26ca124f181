"""Synthetic COLMAP databases (through pycolmap's Database API): known cameras, keypoints and raw matches with
outliers, for tests and the scale benchmark of :mod:`nefsac.colmap`.

Every image sees the same ``points`` 3D points of a scene in front of a ring of cameras; keypoint k of an image
is the (noisy) projection of point k, so a correct match pairs equal indices. A pair's raw matches are a random
subset of the points plus ``outlier_ratio`` wrong pairings. ``planar=True`` puts the points on one plane (the
verification then finds PLANAR pairs; the cameras then span a narrower arc, facing the plane), ``rotation_only=True`` keeps every camera at one centre (PANORAMIC).
"""
from __future__ import annotations

import os
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

__all__ = ["make_synthetic_database", "ring_poses"]


def ring_poses(n: int, radius: float = 4.0, rng: Optional[np.random.Generator] = None,
               rotation_only: bool = False, arc: float = 0.9 * np.pi) -> List[Tuple[np.ndarray, np.ndarray]]:
    """(R, t) cam_from_world of ``n`` cameras on an arc of ``arc`` radians looking at the origin
    (x_cam = R X + t)."""
    out = []
    for i in range(n):
        a = (i / max(n - 1, 1) - 0.5) * arc
        if rotation_only:
            c = np.array([0.0, 0.0, -radius])
            look = np.array([np.sin(a) * 0.5, 0.0, 1.0])
        else:
            c = np.array([radius * np.sin(a), 0.3 * np.cos(3 * a), -radius * np.cos(a)])
            look = -c
        z = look / np.linalg.norm(look)
        x = np.cross(np.array([0.0, 1.0, 0.0]), z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        out.append((R, -R @ c))
    return out


def make_synthetic_database(path: Any, num_images: int = 8, points: int = 600, pairs: Optional[Iterable[Tuple[int, int]]] = None,
                            matches_per_pair: int = 300, outlier_ratio: float = 0.3, noise: float = 0.5,
                            model: str = "PINHOLE", params: Optional[Sequence[float]] = None, width: int = 1024,
                            height: int = 768, prior_focal_length: bool = True, planar: bool = False,
                            rotation_only: bool = False, seed: int = 0,
                            db_params: Optional[Sequence[float]] = None) -> Dict[str, Any]:
    """Writes a database and returns its ground truth: ``{"poses": [(R, t) per image id - 1], "K": K,
    "image_ids": [...], "pairs": [(id1, id2), ...]}``.

    ``pairs``: image index pairs (0-based) to match; default all. ``model``/``params``: the COLMAP camera of
    every image (default PINHOLE f=0.9 width); keypoints are distorted through it (``img_from_cam``).
    ``db_params``: other parameters to write for that camera (wrong intrinsics), default ``params``.
    """
    import pycolmap  # noqa: PLC0415
    rng = np.random.default_rng(seed)
    f = 0.9 * width
    if params is None:
        params = {"PINHOLE": [f, f, width / 2, height / 2], "SIMPLE_PINHOLE": [f, width / 2, height / 2],
                  "SIMPLE_RADIAL": [f, width / 2, height / 2, -0.05],
                  "OPENCV": [f, f, width / 2, height / 2, -0.05, 0.01, 0.0, 0.0]}[model]
    cam = pycolmap.Camera(model=model, width=width, height=height, params=np.asarray(params, np.float64))
    cam.has_prior_focal_length = bool(prior_focal_length)
    K = np.asarray(cam.calibration_matrix())
    if planar:
        X = np.c_[rng.uniform(-2, 2, points), rng.uniform(-1.5, 1.5, points), np.zeros(points)]
    else:
        X = rng.uniform(-1.5, 1.5, (points, 3))
    poses = ring_poses(num_images, rng=rng, rotation_only=rotation_only, arc=(0.4 if planar else 0.9) * np.pi)
    if os.path.exists(path):
        os.remove(path)
    db = pycolmap.Database.open(os.fspath(path))
    kps = []
    try:
        written = cam
        if db_params is not None:
            written = pycolmap.Camera(model=model, width=width, height=height,
                                      params=np.asarray(db_params, np.float64))
            written.has_prior_focal_length = bool(prior_focal_length)
        cid = db.write_camera(written)
        ids = []
        for i, (R, t) in enumerate(poses):
            img = pycolmap.Image(name=f"img{i:05d}.png", camera_id=cid)
            ids.append(db.write_image(img))
            xc = X @ R.T + t
            x = np.asarray(cam.img_from_cam(np.ascontiguousarray(xc)), np.float64) + rng.normal(0, noise, (points, 2))
            kps.append(x.astype(np.float32))
            db.write_keypoints(ids[-1], kps[-1])
        todo = list(pairs) if pairs is not None else [(i, j) for i in range(num_images) for j in range(i + 1, num_images)]
        m_in = int(round(matches_per_pair * (1 - outlier_ratio)))
        m_out = matches_per_pair - m_in
        for i, j in todo:
            inl = rng.choice(points, size=min(m_in, points), replace=False)
            a = rng.integers(0, points, m_out)
            b = (a + rng.integers(1, points, m_out)) % points  # never the right point
            mt = np.r_[np.c_[inl, inl], np.c_[a, b]].astype(np.uint32)
            # unique keypoint indices on each side, as a matcher's output (mutual best)
            _, keep1 = np.unique(mt[:, 0], return_index=True)
            mt = mt[np.sort(keep1)]
            _, keep2 = np.unique(mt[:, 1], return_index=True)
            mt = mt[np.sort(keep2)]
            db.write_matches(ids[i], ids[j], mt[rng.permutation(mt.shape[0])])
    finally:
        db.close()
    return {"poses": poses, "K": K, "image_ids": ids, "pairs": [(ids[i], ids[j]) for i, j in todo], "points": X}
