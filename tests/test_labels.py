"""Native minimal-sample labels (nefsac.train.labels): exact data, determinism, soft labels."""
import numpy as np
import pytest

from nefsac.synthetic import make_pair
from nefsac.train.labels import branch_labels, draw_samples, label_samples, soft_label


@pytest.fixture(scope="module")
def pair():
    return make_pair("driving", n=300, inlier_ratio=0.7, noise_px=0.0, seed=3)


@pytest.mark.parametrize("problem,m", [("E", 5), ("F", 7)])
def test_exact_inlier_samples_have_zero_error(pair, problem, m):
    lab = label_samples(pair.x1, pair.x2, pair.K1, pair.K2, pair.R, pair.t, problem, 4000, seed=1)
    assert lab["indices"].shape == (4000, m)
    clean = pair.inliers[lab["indices"]].all(axis=1)
    assert clean.sum() > 50
    assert np.all(lab["sampson"][clean] < 1e-6)
    assert np.mean(lab["pose_error"][clean] < 1e-3) > 0.95
    assert np.all(lab["pose_error"] >= np.maximum(lab["rot_error"], lab["trans_error"]) - 1e-9)
    # driving scene: nearly planar motion, so the expert error of the true solution is small
    ok = clean & (lab["pose_error"] < 1e-3)
    assert np.median(lab["driving_error"][ok]) < 2.0
    # samples with an outlier: large Sampson error
    assert np.mean(lab["sampson"][~clean] > 5.0) > 0.9


def test_deterministic_across_threads_and_given_samples(pair):
    a = label_samples(pair.x1, pair.x2, pair.K1, pair.K2, pair.R, pair.t, "E", 3000, seed=7, threads=1)
    b = label_samples(pair.x1, pair.x2, pair.K1, pair.K2, pair.R, pair.t, "E", 3000, seed=7, threads=2)
    c = label_samples(pair.x1, pair.x2, pair.K1, pair.K2, pair.R, pair.t, "E", 3000, seed=8)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a["indices"], c["indices"])
    np.testing.assert_array_equal(draw_samples(pair.n, 5, 3000, seed=7), a["indices"])
    g = label_samples(pair.x1, pair.x2, pair.K1, pair.K2, pair.R, pair.t, "E", samples=a["indices"][:100])
    np.testing.assert_array_equal(g["pose_error"], a["pose_error"][:100])
    s = a["indices"]
    assert all(len(set(r)) == 5 for r in s[:500])


def test_bad_input(pair):
    with pytest.raises(ValueError):
        label_samples(pair.x1[:4], pair.x2[:4], pair.K1, pair.K2, pair.R, pair.t, "E", 10)
    with pytest.raises(ValueError):
        label_samples(pair.x1, pair.x2, pair.K1, pair.K2, pair.R, pair.t, "X", 10)
    with pytest.raises(ValueError):
        label_samples(pair.x1, pair.x2, pair.K1, pair.K2, pair.R, pair.t, "E", samples=np.zeros((3, 7), int))


def test_soft_labels():
    np.testing.assert_allclose(soft_label([0, 2, 3.5, 5, 9, np.nan], 2, 5), [1, 1, 0.5, 0, 0, 0])
    np.testing.assert_allclose(soft_label([4, 17.5, 31], 5, 30), [1, 0.5, 0])
    errs = {"sampson": np.array([1.0, 3.5, 9.0]), "pose_error": np.array([1.0, 1.0, 1.0]),
            "driving_error": np.array([40.0, 0.0, 17.5]), "photo_error": np.zeros(3)}
    bl = branch_labels(errs, "driving")
    np.testing.assert_allclose(bl["l"][:, 0], [1, 0.5, 0])
    np.testing.assert_allclose(bl["mask"][:, 1], [1, 0, 0])      # pose branch only on all-inlier samples
    np.testing.assert_allclose(bl["l"][:, 2], [0, 1, 0.5])
    np.testing.assert_allclose(bl["target"], [1, 0.5, 0])
    assert np.all(branch_labels(errs, "generic")["mask"][:, 2] == 0)


def test_pool_samples_hard_negatives_and_concat():
    from nefsac.train import dataset as D
    recs = D.synthetic_pairs("driving", 3, seed=2)
    rec = recs[0]
    gt = D.ground_truth_inliers(rec)
    rng = np.random.default_rng(0)
    s = D.draw_pool_samples(rec, 5, 400, rng, inlier_fraction=0.25, near_fraction=0.5)
    assert s.shape == (400, 5) and all(len(set(r)) == 5 for r in s)
    n_in = gt[s].sum(axis=1)
    assert np.all(n_in[:100] == 5)   # among the ground-truth inliers
    assert np.all(n_in[100:300] == 4)  # hard negatives: exactly one outlier
    uniform = D.draw_pool_samples(rec, 5, 400, np.random.default_rng(0), inlier_fraction=0.0)
    assert (gt[uniform].sum(axis=1) == 4).mean() < 0.5  # the option changes the draw
    with pytest.raises(ValueError, match="near_fraction"):
        D.build_pool(recs, "E", 64, inlier_fraction=0.6, near_fraction=0.6)
    a = D.build_pool(recs[:2], "E", 64, seed=0, near_fraction=0.3)
    b = D.build_pool(recs[2:], "E", 64, seed=0)
    c = D.Pool.concat([a, b])
    assert len(c) == len(a) + len(b) and c.names == a.names + b.names
    assert np.array_equal(c.pair_id[len(a):], b.pair_id + len(a.names))
    assert np.array_equal(c.inputs[:len(a)], a.inputs)
    with pytest.raises(ValueError):
        D.Pool.concat([])
