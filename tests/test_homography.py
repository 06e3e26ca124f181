"""nefsac.estimate_homography (the robust loop of E and F on the 4-point solver) against OpenCV's USAC_DEFAULT and
PoseLib on synthetic planar scenes; each option it reads changes its behaviour."""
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
    c = nefsac.estimate_homography(x1, x2, threshold=2.0, seed=2)  # other samples (the refinement may meet)
    assert c.stats["points_verified"] != a.stats["points_verified"]
    a0, c0 = (nefsac.estimate_homography(x1, x2, threshold=2.0, seed=s, local_optimization="none") for s in (1, 2))
    assert not np.array_equal(a0.H, c0.H)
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


def test_sampler_prosac_follows_quality():
    x1, x2, _, inl = _scene(4, n=600, outliers=0.7)
    q = inl + np.random.default_rng(0).uniform(0, 0.5, inl.size)  # the inliers ranked first, mostly
    pro = nefsac.estimate_homography(x1, x2, quality=q, threshold=2.0, sampler="prosac", seed=1)
    uni = nefsac.estimate_homography(x1, x2, quality=q, threshold=2.0, sampler="uniform", seed=1)
    assert pro.stats["sampler"] == "prosac" and uni.stats["sampler"] == "uniform"
    assert pro.success and uni.success
    assert pro.stats["iterations"] < uni.stats["iterations"]
    batch = nefsac.estimate_homography_batch([(x1, x2, q)], threshold=2.0, sampler="prosac", seed=1)
    assert np.array_equal(batch[0].H, pro.H) and batch[0].stats["sampler"] == "prosac"
    with pytest.raises(ValueError, match="quality"):
        nefsac.estimate_homography(x1, x2, quality=q[:10])


def test_score_magsac_differs_from_msac():
    x1, x2, H_gt, inl = _scene(5)
    ms = nefsac.estimate_homography(x1, x2, threshold=2.0, score="msac", seed=1)
    mg = nefsac.estimate_homography(x1, x2, threshold=2.0, score="magsac++", seed=1)
    assert ms.success and mg.success
    assert not np.array_equal(ms.H, mg.H) and ms.cost != mg.cost
    assert _corner_error(mg.H, H_gt) < 3.0 and (mg.inliers == inl).mean() > 0.95


def test_sprt_stops_bad_models_early():
    x1, x2, _, _ = _scene(6, n=2000, outliers=0.6)
    on = nefsac.estimate_homography(x1, x2, threshold=2.0, sprt=True, seed=1)
    off = nefsac.estimate_homography(x1, x2, threshold=2.0, sprt=False, seed=1)
    assert on.success and off.success
    assert on.stats["sprt_rejections"] > 0 and off.stats["sprt_rejections"] == 0
    per_model = lambda r: r.stats["points_verified"] / r.stats["models_evaluated"]  # noqa: E731
    assert per_model(on) < per_model(off)


def test_collinear_samples_refused_and_confidence():
    x1, x2, _, _ = _scene(7)
    lo = nefsac.estimate_homography(x1, x2, threshold=2.0, confidence=0.9, min_iterations=0, seed=1)
    hi = nefsac.estimate_homography(x1, x2, threshold=2.0, confidence=0.99999, min_iterations=0, seed=1)
    assert lo.stats["iterations"] < hi.stats["iterations"]
    # points on two lines: many samples hold three collinear points
    t = np.linspace(0, 1, 60)
    y1 = np.r_[np.c_[100 + 600 * t, 100 + 0 * t], np.c_[100 + 0 * t, 100 + 400 * t], [[500.0, 400.0], [300, 350]]]
    r = nefsac.estimate_homography(y1, y1 + 3.0, threshold=1.0, seed=1)
    assert r.stats["samples_rejected"] > 0
