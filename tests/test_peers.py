"""Peer estimators recover the pose of synthetic pairs (loose bounds: these are other people's code)."""
import numpy as np
import pytest

from nefsac.eval import metrics, peers
from nefsac.synthetic import make_pair

E_PEERS = peers.available_peers("E")
F_PEERS = peers.available_peers("F")


@pytest.fixture(scope="module")
def pairs():
    return [make_pair(kind, n=600, inlier_ratio=0.5, noise_px=0.5, seed=s)
            for kind, s in (("generic", 11), ("driving", 12), ("photo", 13))]


@pytest.mark.parametrize("name", E_PEERS)
def test_essential_peers_recover_pose(name, pairs):
    for p in pairs:
        r = peers.run_peer(name, p.x1, p.x2, p.K1, p.K2, threshold=1.5, problem="E",
                           image_size1=p.image_size1, image_size2=p.image_size2)
        assert r.ok, (name, p.kind, r.error)
        assert r.model.shape == (3, 3) and r.inliers.shape == (p.n,) and r.inliers.dtype == bool
        assert r.seconds > 0
        assert metrics.rotation_error_deg(r.R, p.R) < 5.0, (name, p.kind)
        assert metrics.translation_error_deg(r.t, p.t) < 10.0, (name, p.kind)
        assert abs(np.linalg.norm(r.t) - 1) < 1e-9
        tp = (r.inliers & p.inliers).sum()
        assert tp / max(r.inliers.sum(), 1) > 0.9 and tp / p.inliers.sum() > 0.6, (name, p.kind)
        R, t, model, mask, sec, models = r.as_tuple()
        assert mask is r.inliers


@pytest.mark.parametrize("name", F_PEERS)
def test_fundamental_peers(name, pairs):
    from nefsac.synthetic import sampson_error
    good = 0
    # pymagsac draws from an unseeded RNG: one of ~100 full test runs saw a pair fail these checks, so it gets
    # three tries per pair (the seeded peers one).
    tries = 3 if name.startswith("pymagsac") else 1
    for p in pairs:
        for attempt in range(tries):
            r = peers.run_peer(name, p.x1, p.x2, p.K1, p.K2, threshold=1.5, problem="F",
                               image_size1=p.image_size1, image_size2=p.image_size2)
            tp = (r.inliers & p.inliers).sum()
            # the estimated F is mostly true inliers and explains the true inliers
            ok = (r.ok and tp / max(r.inliers.sum(), 1) > 0.9
                  and np.median(sampson_error(r.model, p.x1[p.inliers], p.x2[p.inliers])) < 2.0)
            if ok or attempt == tries - 1:
                break
        assert r.ok, (name, p.kind, r.error)
        assert tp / max(r.inliers.sum(), 1) > 0.9, (name, p.kind)
        assert np.median(sampson_error(r.model, p.x1[p.inliers], p.x2[p.inliers])) < 2.0, (name, p.kind)
        good += metrics.pose_error_deg(r.R, r.t, p.R, p.t) < 10.0
    # pose from F (E = K2^T F K1) is good on most pairs; pymagsac draws from an unseeded RNG (not reproducible
    # run to run: one CI run had a single good pose), so it only has to work on one
    assert good >= (1 if name.startswith("pymagsac") else 2), name


def test_peers_fail_gracefully():
    x = np.random.default_rng(0).uniform(0, 100, (4, 2))
    K = np.diag([100.0, 100.0, 1.0])
    for name in E_PEERS:
        r = peers.run_peer(name, x, x + 1, K, K, threshold=1.0)
        assert not r.ok and r.R is None and r.inliers.shape == (4,)
    for name in F_PEERS:
        r = peers.run_peer(name, x, x + 1, K, K, threshold=1.0, problem="F")
        assert not r.ok
    with pytest.raises(KeyError):
        peers.run_peer("nope", x, x, K, K)


def test_poselib_reports_iterations(pairs):
    if "poselib" not in E_PEERS:
        pytest.skip("poselib missing")
    r = peers.poselib_essential(pairs[0].x1, pairs[0].x2, pairs[0].K1, pairs[0].K2, threshold=1.5)
    assert r.iterations is not None and r.iterations >= 1
