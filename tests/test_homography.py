"""nefsac.estimate_homography against OpenCV's USAC_DEFAULT and PoseLib on synthetic planar scenes."""
import numpy as np
import pytest

import nefsac

cv2 = pytest.importorskip("cv2")


def _scene(seed, n=400, outliers=0.4, noise=0.5):
    """A plane seen by two cameras: x2 = H x1 with H = K (R - t n^T / d) K^-1, plus outliers."""
    rng = np.random.default_rng(seed)
    K = np.array([[800.0, 0, 400], [0, 800, 300], [0, 0, 1]])
    a = rng.normal(0, 0.15, 3)
    S = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    R = np.eye(3) + np.sin(np.linalg.norm(a)) / np.linalg.norm(a) * S + \
        (1 - np.cos(np.linalg.norm(a))) / np.linalg.norm(a) ** 2 * S @ S
    t = rng.normal(0, 0.3, 3)
    nrm = np.array([0.1, -0.2, 1.0])
    nrm /= np.linalg.norm(nrm)
    H = K @ (R - np.outer(t, nrm) / 5.0) @ np.linalg.inv(K)
    H /= H[2, 2]
    x1 = rng.uniform([0, 0], [800, 600], (n, 2))
    p = np.c_[x1, np.ones(n)] @ H.T
    x2 = p[:, :2] / p[:, 2:] + rng.normal(0, noise, (n, 2))
    out = rng.random(n) < outliers
    x2[out] = rng.uniform([0, 0], [800, 600], (int(out.sum()), 2))
    return x1, x2, H, ~out


def _transfer_rms(H, x1, x2, mask):
    p = np.c_[x1[mask], np.ones(mask.sum())] @ H.T
    return float(np.sqrt(np.mean(np.sum((p[:, :2] / p[:, 2:] - x2[mask]) ** 2, axis=1))))


def _corner_error(H, H_gt):
    c = np.array([[0, 0, 1], [800, 0, 1], [800, 600, 1], [0, 600, 1.0]])
    a, b = c @ H.T, c @ H_gt.T
    return float(np.max(np.linalg.norm(a[:, :2] / a[:, 2:] - b[:, :2] / b[:, 2:], axis=1)))


@pytest.mark.parametrize("seed", range(6))
def test_as_accurate_as_opencv_usac(seed):
    x1, x2, H_gt, inl = _scene(seed)
    r = nefsac.estimate_homography(x1, x2, threshold=2.0, seed=seed)
    assert r.success and r.reason == "converged" and r.H[2, 2] == pytest.approx(1.0)
    Hc, m = cv2.findHomography(x1, x2, cv2.USAC_DEFAULT, 2.0)
    assert (r.inliers == inl).mean() > 0.97
    assert r.num_inliers >= 0.97 * int(m.sum())
    assert _corner_error(r.H, H_gt) <= max(1.5 * _corner_error(Hc, H_gt), 1.0)
    assert _transfer_rms(r.H, x1, x2, inl) < 1.0


def test_agrees_with_poselib():
    poselib = pytest.importorskip("poselib")
    for seed in range(3):
        x1, x2, H_gt, inl = _scene(10 + seed)
        r = nefsac.estimate_homography(x1, x2, threshold=2.0)
        Hp, info = poselib.estimate_homography(x1, x2, {"max_reproj_error": 2.0}, {})
        assert r.num_inliers >= 0.97 * info["num_inliers"]
        assert _corner_error(r.H, H_gt) <= max(1.5 * _corner_error(np.asarray(Hp), H_gt), 1.0)


def test_options_seed_batch_and_bad_input():
    x1, x2, _, _ = _scene(3)
    a = nefsac.estimate_homography(x1, x2, threshold=2.0, seed=1)
    b = nefsac.estimate_homography(x1, x2, threshold=2.0, seed=1)
    assert np.array_equal(a.H, b.H) and np.array_equal(a.inliers, b.inliers)
    c = nefsac.estimate_homography(x1, x2, threshold=2.0, seed=2)
    assert not np.array_equal(a.H, c.H)
    tight = nefsac.estimate_homography(x1, x2, threshold=0.3, seed=1)
    assert tight.num_inliers < a.num_inliers
    capped = nefsac.estimate_homography(x1, x2, threshold=2.0, min_iterations=1, max_iterations=2, seed=1)
    assert capped.stats["iterations"] <= 2
    nolo = nefsac.estimate_homography(x1, x2, threshold=2.0, seed=1, local_optimization="none")
    assert nolo.stats["lo_runs"] == 0 and a.stats["lo_runs"] > 0
    batch = nefsac.estimate_homography_batch([(x1, x2)] * 3 + [(x2, x1)], threshold=2.0, seed=1, threads=2)
    assert all(np.array_equal(r.H, a.H) for r in batch[:3]) and batch[3].success
    with pytest.raises(ValueError, match="at least 5"):
        nefsac.estimate_homography(x1[:4], x2[:4])
    with pytest.raises(ValueError, match="same length"):
        nefsac.estimate_homography(x1, x2[:10])
    with pytest.raises(ValueError, match="filter"):
        nefsac.estimate_homography(x1, x2, filter="photo")
    with pytest.raises(ValueError, match=r"pairs\[0\]"):
        nefsac.estimate_homography_batch([(x1[:3], x2[:3])])
    same = nefsac.estimate_homography(np.zeros((10, 2)), np.zeros((10, 2)))
    assert not same.success and same.reason == "degenerate_input" and same.num_inliers == 0
    rng = np.random.default_rng(0)
    noise = nefsac.estimate_homography(rng.uniform(0, 800, (50, 2)), rng.uniform(0, 800, (50, 2)), threshold=0.5)
    assert noise.num_inliers <= 10
