"""The correspondence prior (nefsac.prior): native inference against the float64 reference, the weight file
format and its errors, the shipped priors' ranking of inliers, and its use inside the filtered estimator
(``filter_prior``): it changes the run, it ends hard F runs sooner, and a random (untrained) prior still finds
the model."""
import json

import numpy as np
import pytest

import nefsac
from nefsac import synthetic
from nefsac.filter import normalize_correspondences
from nefsac.prior import CorrespondencePrior, _shapes, load_prior_arrays, reference_logits, save_prior


def random_arrays(C=32, B=6, seed=0, scale=0.3):
    rng = np.random.default_rng(seed)
    return {k: (rng.normal(size=s) * (scale if len(s) == 2 else 1.0)).astype(np.float32)
            for k, s in _shapes(C, B).items()}


def meta(C=32, B=6, problem="F"):
    return {"problem": problem, "width": C, "blocks": B, "input_normalization": "image_unit"}


@pytest.mark.parametrize("C, B", [(32, 6), (6, 2), (1, 0)])
@pytest.mark.parametrize("n", [1, 16, 37, 1000])
def test_native_logits_match_the_reference(C, B, n):
    arr, m = random_arrays(C, B, seed=C + B), meta(C, B)
    pts = np.random.default_rng(n).uniform(-1, 1, (n, 4)).astype(np.float32)
    got = CorrespondencePrior(arr, m).logits(pts)
    want = reference_logits(arr, m, pts)
    assert got.dtype == np.float32 and got.shape == (n,)
    assert np.max(np.abs(got - want)) <= 1e-5 * max(1.0, np.max(np.abs(want)))


def test_weight_file_round_trip_and_errors(tmp_path):
    arr, m = random_arrays(8, 2), meta(8, 2)
    path = save_prior(tmp_path / "p.npz", arr, m)
    a2, m2 = load_prior_arrays(path)
    assert m2["kind"] == "prior" and m2["format_version"] == 1
    assert all(np.array_equal(arr[k], a2[k]) for k in arr)
    pts = np.random.default_rng(1).uniform(-1, 1, (50, 4)).astype(np.float32)
    assert np.array_equal(CorrespondencePrior.load(path).logits(pts), CorrespondencePrior(arr, m).logits(pts))
    with pytest.raises(FileNotFoundError):
        CorrespondencePrior.load(tmp_path / "missing.npz")
    bad = dict(arr)
    bad.pop("block1.1.shift")
    with pytest.raises(ValueError, match="missing array 'block1.1.shift'"):
        CorrespondencePrior(bad, m)
    bad = dict(arr, **{"in.weight": np.zeros((8, 3), np.float32)})
    with pytest.raises(ValueError, match="shape"):
        CorrespondencePrior(bad, m)
    bad = dict(arr)
    bad["out.weight"] = bad["out.weight"].copy()
    bad["out.weight"][2] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        CorrespondencePrior(bad, m)
    with pytest.raises(ValueError, match="newer"):
        save_prior(tmp_path / "q.npz", arr, {**m, "format_version": 2})
    with pytest.raises(ValueError, match="problem"):
        CorrespondencePrior(arr, {**m, "problem": "H"})
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable"):
        CorrespondencePrior.load(tmp_path / "junk.npz")
    p = CorrespondencePrior(arr, m)
    with pytest.raises(ValueError, match=r"shape \(n, 4\)"):
        p.logits(np.zeros((5, 3), np.float32))
    with pytest.raises(ValueError, match="NaN"):
        p.logits(np.full((5, 4), np.nan, np.float32))


def test_load_cached_rechecks_user_files_but_not_shipped_priors(tmp_path, monkeypatch):
    from nefsac import prior as prior_mod  # noqa: PLC0415
    arr, m = random_arrays(8, 2), meta(8, 2)
    path = save_prior(tmp_path / "p.npz", arr, m)
    first = prior_mod.load_cached(path, "F")
    assert prior_mod.load_cached(path, "F") is first  # unchanged file: the cached prior
    save_prior(path, random_arrays(8, 3), meta(8, 3))  # a new file at the same path (blocks 3: another size)
    second = prior_mod.load_cached(path, "F")
    assert second is not first and second.meta["blocks"] == 3
    shipped = prior_mod.load_cached(True, "F")
    calls = []
    real_stat = prior_mod.os.stat
    monkeypatch.setattr(prior_mod.os, "stat", lambda *a, **k: calls.append(a) or real_stat(*a, **k))
    assert prior_mod.load_cached(True, "F") is shipped and calls == []  # a file of the package: no stat a call
    assert prior_mod.load_cached(path, "F") is second and len(calls) == 1  # a user's file: one stat a call


def _auc(score, y):
    r = np.empty(len(score))
    r[np.argsort(score, kind="stable")] = np.arange(len(score))
    npos = y.sum()
    return (r[y].sum() - npos * (npos - 1) / 2) / (npos * (len(y) - npos))


@pytest.mark.parametrize("problem", ["E", "F"])
def test_shipped_priors_rank_inliers_first(problem):
    """On scenes of the benchmark's generator (never trained on: the priors saw SIFT-like outliers, a fifth of them uniform as the generator's), the
    shipped priors rank inliers above outliers: ROC AUC > 0.85 on every kind, seeds 500-505."""
    prior = CorrespondencePrior.load(problem)
    assert prior.problem == problem and repr(prior).startswith("CorrespondencePrior(")
    for kind in ("generic", "driving", "photo"):
        aucs = []
        for seed in range(500, 506):
            p = synthetic.make_pair(kind=kind, n=800, inlier_ratio=0.3, noise_px=0.7, seed=seed)
            if problem == "E":
                pr = prior.probabilities(p.x1, p.x2, K1=p.K1, K2=p.K2)
            else:
                pr = prior.probabilities(p.x1, p.x2, image_size1=p.image_size1, image_size2=p.image_size2)
            assert pr.shape == (p.n,) and np.all((pr > 0) & (pr < 1))
            aucs.append(_auc(pr, p.inliers.astype(bool)))
        assert np.mean(aucs) > 0.85, (kind, aucs)


def test_filter_prior_changes_the_run_and_is_checked():
    p = synthetic.make_pair(kind="generic", n=800, inlier_ratio=0.3, noise_px=0.7, seed=7)
    run = lambda **kw: nefsac.estimate_fundamental(p.x1, p.x2, image_size1=p.image_size1,
                                                   image_size2=p.image_size2, sampler="uniform", filter="photo", **kw)
    on, off = run(), run(filter_prior=False)
    assert on.stats["filter_guided_batches"] >= 1
    assert (on.stats["samples_scored"], on.stats["iterations"]) != (off.stats["samples_scored"], off.stats["iterations"])
    assert np.array_equal(run(filter_prior=None).inliers, off.inliers)
    explicit = run(filter_prior=CorrespondencePrior.load("F"))
    assert explicit.stats["iterations"] == on.stats["iterations"] and np.array_equal(explicit.inliers, on.inliers)
    with pytest.raises(ValueError, match="a prior for E, not for F"):
        run(filter_prior="E")
    with pytest.raises(ValueError, match=r"prior \(filter_prior\) must be"):
        run(filter_prior=2.5)
    # without a filter the prior is never loaded (a missing path is not an error then)
    nefsac.estimate_fundamental(p.x1, p.x2, filter=None, filter_prior="/no/such/prior.npz")


def test_prior_ends_hard_f_runs_sooner_at_the_same_accuracy():
    """F at inlier ratio 0.3, uniform base, adaptive filter, generic scenes (validation seeds 200-215): with the
    shipped prior the guided batches are dense in inliers from the first one on. Measured on 16 pairs: median
    samples scored ~24,000 -> ~3,000 and examined samples ~1,100 -> ~300 at the same mean error; the test asks
    for half the scores and no worse errors (+10% slack)."""
    from nefsac.eval.metrics import rotation_error_deg, translation_error_deg  # noqa: PLC0415
    scored, errs = {True: [], False: []}, {True: [], False: []}
    for seed in range(200, 216):
        p = synthetic.make_pair(kind="generic", n=1000, inlier_ratio=0.3, noise_px=0.7, seed=seed)
        for on in (True, False):
            r = nefsac.estimate_fundamental(p.x1, p.x2, image_size1=p.image_size1, image_size2=p.image_size2,
                                            sampler="uniform", filter="photo", filter_prior=on)
            assert r.success
            R, t, *_ = r.relative_pose(p.K1, p.K2)
            scored[on].append(r.stats["samples_scored"])
            errs[on].append(max(rotation_error_deg(R, p.R), translation_error_deg(t, p.t)))
    assert np.median(scored[True]) < 0.5 * np.median(scored[False]), (np.median(scored[True]), np.median(scored[False]))
    assert np.median(errs[True]) <= 1.1 * np.median(errs[False]) + 0.02, (np.median(errs[True]), np.median(errs[False]))


def test_a_random_prior_still_finds_the_model(tmp_path):
    """Worst case: an untrained prior (random weights) weights the guided half at random; the base half and the
    votes still find the model: F at inlier ratio 0.4 on driving and generic scenes, every pair within 2 degrees,
    as with the prior off."""
    from nefsac.eval.metrics import rotation_error_deg  # noqa: PLC0415
    rnd = CorrespondencePrior(random_arrays(32, 6, seed=3, scale=0.6), meta(32, 6))
    for kind, flt in (("driving", "driving"), ("generic", "photo")):
        for seed in range(3):
            p = synthetic.make_pair(kind=kind, n=800, inlier_ratio=0.4, noise_px=0.5, seed=900 + seed)
            r = nefsac.estimate_fundamental(p.x1, p.x2, image_size1=p.image_size1, image_size2=p.image_size2,
                                            sampler="uniform", filter=flt, filter_prior=rnd)
            assert r.success
            R, *_ = r.relative_pose(p.K1, p.K2)
            assert rotation_error_deg(R, p.R) < 2.0, (kind, seed)


def test_shipped_prior_cards_document_their_training():
    for problem in ("E", "F"):
        m = CorrespondencePrior.load(problem).meta
        assert m["problem"] == problem and m["kind"] == "prior"
        assert "validation" in m["training"] and m["training"]["validation"]["auc"] > 0.8
        json.dumps(m)


def test_filter_cascade_changes_the_run_and_is_checked():
    """The prior cascade (filter_cascade): the network scores about that share of each batch, the rest is ranked
    by the prior alone; 1 scores every sample; without a prior, or with PROSAC, it changes nothing."""
    p = synthetic.make_pair(kind="generic", n=1000, inlier_ratio=0.3, noise_px=0.7, seed=11)
    run = lambda **kw: nefsac.estimate_fundamental(p.x1, p.x2, image_size1=p.image_size1,
                                                   image_size2=p.image_size2, sampler="uniform", filter="photo", **kw)
    key = lambda r: (r.stats["iterations"], r.stats["models_evaluated"], r.stats["samples_scored"],
                     r.stats["samples_network"], r.inliers.tobytes())
    auto, tenth, quarter, full = run(), run(filter_cascade=0.1), run(filter_cascade=0.25), run(filter_cascade=1.0)
    assert key(auto) == key(tenth)  # F_photo_fast recommends no share: the default 0.1
    assert full.stats["samples_network"] == full.stats["samples_scored"] > 0
    for r, share in ((tenth, 0.1), (quarter, 0.25)):
        assert r.success and r.stats["samples_scored"] > 0
        # per batch half: ceil(share x half), at least 32 (NetworkRankerFactory::kCascadeMin)
        assert r.stats["samples_network"] <= share * r.stats["samples_scored"] + 64 * r.stats["filter_batches"]
        assert r.stats["samples_network"] >= share * r.stats["samples_scored"]
    assert len({key(tenth), key(quarter), key(full)}) == 3
    # nothing to rank by without a prior; PROSAC's batches and the fixed mode's never use the prior
    assert key(run(filter_prior=False, filter_cascade=0.1)) == key(run(filter_prior=False, filter_cascade=1.0))
    pq = lambda c: nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality, image_size1=p.image_size1,
                                               image_size2=p.image_size2, filter="photo", filter_cascade=c,
                                               filter_mode="fixed", filter_batch=2000, filter_keep=50)
    assert pq(0.1).stats["samples_network"] == pq(0.1).stats["samples_scored"] > 0
    assert key(pq(0.1)) == key(pq(1.0))
    fx = lambda c: run(filter_cascade=c, filter_mode="fixed", filter_batch=2000, filter_keep=50)
    assert key(fx(0.1)) == key(fx(1.0))
    for bad in (0, 0.0, -0.5, 1.5, float("nan"), "0.1", True):
        with pytest.raises(ValueError, match="filter_cascade"):
            run(filter_cascade=bad)


def test_models_recommend_their_cascade_share(tmp_path):
    """A model's metadata may recommend its share (``cascade``); filter_cascade=None (the default) takes it, else
    the problem's default: 0.1 for F, 1 (off) for E (the shipped models recommend none)."""
    from nefsac.filter import SampleFilter, load_weights  # noqa: PLC0415
    drv = SampleFilter.load("driving", problem="E")
    assert drv.cascade is None and SampleFilter.load("photo", problem="F").cascade is None
    p = synthetic.make_pair(kind="driving", n=800, inlier_ratio=0.2, noise_px=0.7, seed=4)
    run = lambda flt, **kw: nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter=flt, **kw)
    key = lambda r: (r.stats["iterations"], r.stats["samples_scored"], r.stats["samples_network"], r.inliers.tobytes())
    auto, quarter = run(drv), run(drv, filter_cascade=0.25)
    assert auto.stats["samples_scored"] > 0 and key(auto) == key(run(drv, filter_cascade=1.0))
    assert auto.stats["samples_network"] == auto.stats["samples_scored"]
    assert quarter.stats["samples_network"] < quarter.stats["samples_scored"] and key(quarter) != key(auto)
    arrays, meta = load_weights(drv.path, "E")
    for bad in (0, 1.5, "x", True):
        with pytest.raises(ValueError, match="cascade"):
            SampleFilter(arrays, {**meta, "cascade": bad})
    mine = SampleFilter(arrays, {**meta, "cascade": 0.25})
    assert mine.cascade == 0.25 and mine.meta["cascade"] == 0.25
    assert key(run(mine)) == key(quarter)
    assert key(run(mine, filter_cascade=1.0)) == key(auto)  # the option overrides the recommendation
