import numpy as np
import pytest

from nefsac.synthetic import (SyntheticPair, make_pair, sampson_error, skew, essential_from_pose,
                              fundamental_from_essential, rotation_about_axis)

KINDS = ["generic", "driving", "photo"]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_shapes_dtypes_and_inlier_fraction(kind, seed):
    p = make_pair(kind, n=800, inlier_ratio=0.3, noise_px=0.7, seed=seed)
    assert isinstance(p, SyntheticPair) and p.kind == kind
    for x in (p.x1, p.x2):
        assert x.shape == (800, 2) and x.dtype == np.float64 and x.flags.c_contiguous
    assert p.inliers.shape == (800,) and p.inliers.dtype == bool
    assert p.quality.shape == (800,) and p.quality.dtype == np.float64
    assert np.all((p.quality >= 0) & (p.quality <= 1))
    assert p.inliers.sum() == 240
    # shuffled: inliers are not all in front
    assert not p.inliers[:240].all()
    for M in (p.K1, p.K2, p.R, p.E, p.F):
        assert M.shape == (3, 3) and M.dtype == np.float64
    assert p.t.shape == (3,) and abs(np.linalg.norm(p.t) - 1) < 1e-12
    assert np.allclose(p.R @ p.R.T, np.eye(3), atol=1e-10) and abs(np.linalg.det(p.R) - 1) < 1e-10
    assert abs(np.linalg.norm(p.E) - 1) < 1e-12 and abs(np.linalg.norm(p.F) - 1) < 1e-12
    # inside images
    for x, (w, h) in ((p.x1, p.image_size1), (p.x2, p.image_size2)):
        assert np.all((x[:, 0] >= 0) & (x[:, 0] < w) & (x[:, 1] >= 0) & (x[:, 1] < h))
    # 3D points in front of both cameras
    X = p.points3d[p.inliers]
    X2 = X @ p.R.T + p.t * p.meta["baseline"]
    assert np.all(X[:, 2] > 0) and np.all(X2[:, 2] > 0)


@pytest.mark.parametrize("kind", KINDS)
def test_epipolar_constraint_and_consistency(kind):
    noise = 0.5
    for seed in range(3):
        p = make_pair(kind, n=1000, inlier_ratio=0.5, noise_px=noise, seed=seed)
        s_in = sampson_error(p.F, p.x1[p.inliers], p.x2[p.inliers])
        assert np.all(s_in < 3 * noise * 1.5)          # Gaussian tails: allow a little
        assert np.median(s_in) < noise
        s_out = sampson_error(p.F, p.x1[~p.inliers], p.x2[~p.inliers])
        assert np.median(s_out) > 5 * noise
        # E and F consistent
        E = skew(p.t) @ p.R
        assert np.allclose(p.E, E / np.linalg.norm(E), atol=1e-12)
        F = np.linalg.inv(p.K2).T @ p.E @ np.linalg.inv(p.K1)
        F /= np.linalg.norm(F)
        assert min(np.abs(p.F - F).max(), np.abs(p.F + F).max()) < 1e-12
        assert np.allclose(fundamental_from_essential(p.E, p.K1, p.K2), p.F)
        # essential matrix singular values (s, s, 0)
        sv = np.linalg.svd(p.E, compute_uv=False)
        assert abs(sv[0] - sv[1]) < 1e-10 and sv[2] < 1e-10
        # noise-free check with the 3D points
        X = p.points3d[p.inliers]
        h1 = X / X[:, 2:3]
        X2 = X @ p.R.T + p.t * p.meta["baseline"]
        h2 = X2 / X2[:, 2:3]
        assert np.abs(np.einsum("ij,jk,ik->i", h2, p.E, h1)).max() < 1e-9


def test_determinism():
    a = make_pair("photo", n=300, seed=7)
    b = make_pair("photo", n=300, seed=7)
    c = make_pair("photo", n=300, seed=8)
    for f in ("x1", "x2", "R", "t", "K1", "K2", "inliers", "quality", "F"):
        assert np.array_equal(getattr(a, f), getattr(b, f))
    assert not np.array_equal(a.x1, c.x1)


def test_driving_domain():
    for seed in range(5):
        p = make_pair("driving", n=500, seed=seed)
        assert p.image_size1 == (1226, 370)
        assert np.isclose(p.K1[0, 0], 707.0912) and np.isclose(p.K1[0, 2], 601.8873)
        assert 0.5 <= p.meta["baseline"] <= 3.0 + 1e-9
        assert p.t[2] < -0.95                     # forward motion: camera-1 is behind camera-2
        ang = np.rad2deg(np.arccos(np.clip((np.trace(p.R) - 1) / 2, -1, 1)))
        assert ang < 6.0
        z = p.points3d[p.inliers, 2]
        assert z.min() >= 3.0 - 1e-9 and z.max() <= 80.0 * 1.01


def test_photo_domain():
    for seed in range(5):
        p = make_pair("photo", n=500, seed=seed)
        w = p.image_size1[0]
        assert 0.8 * w - 1e-6 <= p.K1[0, 0] <= 1.5 * w + 1e-6
        z = p.points3d[p.inliers, 2]
        assert np.median(z) > 10.0
        # rotation axis mostly vertical (gravity-aligned cameras)
        ang = np.arccos(np.clip((np.trace(p.R) - 1) / 2, -1, 1))
        assert ang > np.deg2rad(3)


def test_imposed_motion():
    R = rotation_about_axis([0, 1, 0], np.deg2rad(10))
    t = np.array([1.0, 0.0, 0.2])
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    p = make_pair("generic", n=400, seed=3, R=R, t=t, K1=K, K2=K)
    assert np.allclose(p.R, R) and np.allclose(p.t, t / np.linalg.norm(t))
    assert p.image_size1 == (640, 480) and np.allclose(p.K1, K)
    s = sampson_error(p.F, p.x1[p.inliers], p.x2[p.inliers])
    assert np.median(s) < 0.5
    # imposed unit translation with photo kind: depth adapts so there is overlap
    p2 = make_pair("photo", n=300, seed=1, R=R, t=t / np.linalg.norm(t), K1=K, K2=K)
    assert p2.inliers.sum() == 150


@pytest.mark.parametrize("kind", KINDS)
def test_degenerate_modes(kind):
    n = 400
    p = make_pair(kind, n=n, inlier_ratio=0.5, noise_px=0.0, seed=0, degenerate="planar")
    X = p.points3d[p.inliers]
    nrm, d = p.meta["plane"]
    assert np.abs(X @ nrm - d).max() < 1e-6 * max(1.0, abs(d))
    # planar: image-to-image homography fits the inliers exactly
    h1 = np.column_stack([p.x1[p.inliers], np.ones(200)])
    h2 = np.column_stack([p.x2[p.inliers], np.ones(200)])
    A = np.concatenate([np.column_stack([h1, np.zeros((200, 3)), -h1 * h2[:, :1]]),
                        np.column_stack([np.zeros((200, 3)), h1, -h1 * h2[:, 1:2]])])
    assert np.linalg.svd(A / np.abs(A).max(), compute_uv=False)[-1] < 1e-6

    p = make_pair(kind, n=n, inlier_ratio=0.5, noise_px=0.0, seed=0, degenerate="no_motion")
    assert np.all(p.t == 0) and np.all(p.E == 0)
    H = p.K2 @ p.R @ np.linalg.inv(p.K1)
    h = np.column_stack([p.x1[p.inliers], np.ones(200)]) @ H.T
    assert np.abs(h[:, :2] / h[:, 2:] - p.x2[p.inliers]).max() < 1e-6

    p = make_pair(kind, n=n, inlier_ratio=0.5, noise_px=0.0, seed=0, degenerate="collinear")
    for x in (p.x1[p.inliers], p.x2[p.inliers]):
        c = x - x.mean(0)
        sv = np.linalg.svd(c, compute_uv=False)
        assert sv[1] < 1e-6 * sv[0]

    p = make_pair(kind, n=n, inlier_ratio=0.5, noise_px=0.5, seed=0, degenerate="coincident")
    assert np.all(p.x1 == p.x1[0])
    s = sampson_error(p.F, p.x1[p.inliers], p.x2[p.inliers])
    assert np.median(s) < 0.5


def test_quality_correlates_with_inliers():
    p = make_pair("generic", n=4000, inlier_ratio=0.5, seed=0)
    qi, qo = p.quality[p.inliers], p.quality[~p.inliers]
    assert qi.mean() > qo.mean() + 0.2
    # overlap exists
    assert (qo > np.quantile(qi, 0.1)).mean() > 0.05
    # AUC of quality as an inlier classifier is high but not perfect
    auc = (qi[:, None] > qo[None, :]).mean()
    assert 0.8 < auc < 0.995


def test_edge_counts():
    p = make_pair("generic", n=50, inlier_ratio=0.0, seed=0)
    assert p.inliers.sum() == 0 and p.x1.shape == (50, 2)
    p = make_pair("driving", n=50, inlier_ratio=1.0, seed=0)
    assert p.inliers.all()
    with pytest.raises(ValueError):
        make_pair("nope")
    with pytest.raises(ValueError):
        make_pair(degenerate="weird")
