"""The homography on real planar scenes: Strecha fountain-P11's wall, seen from neighbouring views.

The ground truth is derived from the dataset's own cameras: the SIFT matches that agree with the true epipolar
geometry (Sampson error under 2 px) are triangulated with the true poses, a plane is fitted to the 3D points (a
3-point RANSAC at 0.5% of the median depth, then least squares), and H = K2 (R + t n^T / d) K1^-1 maps the plane
from image 1 to image 2. The estimators are compared on the plane's points: the median distance between H x1 and
the true H x1, in full-resolution pixels. Needs ../shared (skipped without it).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import nefsac

SHARED = Path(os.environ.get("NEFSAC_SHARED", Path(__file__).resolve().parents[2] / "shared")) / "data"
FOUNTAIN = SHARED / "strecha" / "fountain-P11"


def transfer(H, x):
    y = np.c_[x, np.ones(len(x))] @ np.asarray(H).T
    return y[:, :2] / y[:, 2:]


def plane_ground_truth(pair, x1, x2, seed=0):
    """(H of the dominant plane from the true poses, indices of the matches on it, count of true-E matches)."""
    import cv2  # noqa: PLC0415
    tx = np.array([[0, -pair.t[2], pair.t[1]], [pair.t[2], 0, -pair.t[0]], [-pair.t[1], pair.t[0], 0]])
    F = np.linalg.inv(pair.K2).T @ tx @ pair.R @ np.linalg.inv(pair.K1)
    h1, h2 = np.c_[x1, np.ones(len(x1))], np.c_[x2, np.ones(len(x2))]
    Fx1, Ftx2 = h1 @ F.T, h2 @ F
    sampson = np.sum(h2 * Fx1, 1) ** 2 / (Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2 + Ftx2[:, 0] ** 2 + Ftx2[:, 1] ** 2)
    ok = np.flatnonzero(sampson < 4.0)
    X = cv2.triangulatePoints(pair.K1 @ np.c_[np.eye(3), np.zeros(3)], pair.K2 @ np.c_[pair.R, pair.t],
                              x1[ok].T, x2[ok].T)
    X = (X[:3] / X[3]).T
    front = X[:, 2] > 0
    ok, X = ok[front], X[front]
    tol = 0.005 * np.median(X[:, 2])
    rng = np.random.default_rng(seed)
    best = np.zeros(len(X), bool)
    for _ in range(2000):
        s = X[rng.choice(len(X), 3, replace=False)]
        n = np.cross(s[1] - s[0], s[2] - s[0])
        if np.linalg.norm(n) < 1e-12:
            continue
        n /= np.linalg.norm(n)
        inl = np.abs(X @ n - n @ s[0]) < tol
        if inl.sum() > best.sum():
            best = inl
    c = X[best].mean(0)
    n = np.linalg.svd(X[best] - c)[2][2]
    d = n @ c
    on = np.abs(X @ n - d) < tol
    H = pair.K2 @ (pair.R + np.outer(pair.t, n) / d) @ np.linalg.inv(pair.K1)
    return H / H[2, 2], ok[on], len(ok)


def half_resolution_matches(pair, max_features=4000):
    """SIFT matches on the images at half size (faster), in full-resolution pixels."""
    import cv2  # noqa: PLC0415
    from nefsac.data.matching import match_sift  # noqa: PLC0415
    imgs = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in (pair.image1, pair.image2)]
    small = [cv2.resize(im, (im.shape[1] // 2, im.shape[0] // 2), interpolation=cv2.INTER_AREA) for im in imgs]
    m = match_sift(small[0], small[1], max_features=max_features, ratio=0.8)
    return 2.0 * m.x1 + 0.5, 2.0 * m.x2 + 0.5  # pixel centres of the half-size image in the full one


def fountain_pairs(pairs):
    from nefsac.data.strecha import load_strecha_pairs  # noqa: PLC0415
    return list(load_strecha_pairs(FOUNTAIN, pairs=pairs))


@pytest.mark.skipif(not FOUNTAIN.is_dir(), reason="needs ../shared/data/strecha")
@pytest.mark.parametrize("views", [(5, 6), (6, 7), (2, 4)])
def test_real_plane_as_accurate_as_opencv_and_poselib(views):
    cv2 = pytest.importorskip("cv2")
    (pair,) = fountain_pairs([views])
    x1, x2 = half_resolution_matches(pair)
    H_gt, plane, n_true = plane_ground_truth(pair, x1, x2)
    # the data: a real plane that holds most of the true matches, its H within ~1 px of them
    assert len(plane) >= 0.4 * n_true and len(plane) >= 150, (len(plane), n_true)
    assert np.median(np.linalg.norm(transfer(H_gt, x1[plane]) - x2[plane], axis=1)) < 1.5
    err = lambda H: float(np.median(np.linalg.norm(transfer(H, x1[plane]) - transfer(H_gt, x1[plane]), axis=1)))  # noqa: E731
    r = nefsac.estimate_homography(x1, x2, threshold=2.0, seed=1)
    assert r.success and r.reason == "converged", r
    Hc, mc = cv2.findHomography(x1, x2, cv2.USAC_DEFAULT, 2.0)
    assert err(r.H) < 1.0, err(r.H)
    assert err(r.H) <= max(1.5 * err(Hc), 0.5), (err(r.H), err(Hc))
    assert r.num_inliers >= 0.97 * int(mc.sum())
    assert r.inliers[plane].mean() > 0.8  # the plane's points are H's inliers
    poselib = pytest.importorskip("poselib")
    Hp, info = poselib.estimate_homography(x1, x2, {"max_reproj_error": 2.0}, {})
    assert err(r.H) <= max(1.5 * err(np.asarray(Hp)), 0.5), (err(r.H), err(np.asarray(Hp)))
    assert r.num_inliers >= 0.97 * info["num_inliers"]
