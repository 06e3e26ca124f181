"""The default pipeline, one test per rule: filter='auto' picks the shipped model of the camera's domain,
filter=None is the plain estimator, sampler='auto' is 'uniform' under a filter and 'prosac' without one, the
a-contrario significance test (significance), the batch functions under the same rules, E's no_motion without a
model, and the structured-outlier pairs of nefsac.synthetic."""
import inspect

import numpy as np
import pytest

import nefsac
from nefsac import synthetic

K_WIDE = np.array([[707.0912, 0.0, 601.8873], [0.0, 707.0912, 183.1104], [0.0, 0.0, 1.0]])   # KITTI, 1241 x 376
K_PHOTO = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])             # 640 x 480


def signature(r, ignore=()):
    """Everything but the timings (and the stats named in ``ignore``), as bytes: equal signatures = bit-identical
    results."""
    s = r.stats
    parts = [r.F.tobytes(), r.inliers.tobytes(), np.float64(r.cost).tobytes(), str((r.success, r.reason)).encode(),
             str(sorted((k, v) for k, v in s.items() if not k.startswith("seconds") and k not in ignore)).encode()]
    if hasattr(r, "E"):
        parts += [r.E.tobytes(), r.R.tobytes(), r.t.tobytes()]
    return b"|".join(parts)


def random_matches(n=500, size=(640, 480), seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform([0, 0], size, (n, 2)), rng.uniform([0, 0], size, (n, 2))


@pytest.fixture(scope="module")
def driving():
    return synthetic.make_pair(kind="driving", n=600, inlier_ratio=0.5, noise_px=0.5, seed=1)


@pytest.fixture(scope="module")
def photo():
    return synthetic.make_pair(kind="photo", n=600, inlier_ratio=0.5, noise_px=0.5, seed=1)


# ------------------------------------------------------------------------------------------------ filter='auto'
def test_auto_filter_picks_the_domain_from_K_for_E(driving, photo):
    assert inspect.signature(nefsac.estimate_essential).parameters["filter"].default == "auto"
    assert driving.image_size1[0] >= 2 * driving.image_size1[1] and photo.image_size1[0] < 2 * photo.image_size1[1]
    for p, domain in ((driving, "driving"), (photo, "photo")):
        r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality)
        assert r.success and r.stats["filter_model"] == domain, r.stats
        # the result is the plain run's or the run that names that shipped model, as stats['pipeline'] says
        named = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, filter=domain)
        plain = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, filter=None)
        assert "filter_model" not in named.stats and "pipeline" not in named.stats
        same = named if r.stats["pipeline"] == "filtered" else plain
        assert signature(same) == signature(r, ignore=("filter_model", "pipeline", "pipeline_selection"))
    # the rule reads the principal point: the same points with a wide or a 4:3 camera
    x1, x2 = photo.x1, photo.x2
    assert nefsac.estimate_essential(x1, x2, K_WIDE, K_WIDE).stats["filter_model"] == "driving"
    assert nefsac.estimate_essential(x1, x2, K_PHOTO, K_PHOTO).stats["filter_model"] == "photo"
    # an explicit filter='auto' is the default
    a = nefsac.estimate_essential(x1, x2, photo.K1, photo.K2, filter="auto")
    b = nefsac.estimate_essential(x1, x2, photo.K1, photo.K2)
    assert signature(a) == signature(b)


def test_auto_filter_picks_the_domain_from_the_image_size_or_the_points_for_F(driving, photo):
    # from image_size1
    for p, domain in ((driving, "driving"), (photo, "photo")):
        r = nefsac.estimate_fundamental(p.x1, p.x2, image_size1=p.image_size1, image_size2=p.image_size2)
        assert r.success and r.stats["filter_model"] == domain
    r = nefsac.estimate_fundamental(photo.x1, photo.x2, image_size1=(1241, 376), image_size2=(1241, 376))
    assert r.stats["filter_model"] == "driving"   # the image size, not the points, where it is given
    r = nefsac.estimate_fundamental(driving.x1, driving.x2, image_size1=(640, 480), image_size2=(640, 480))
    assert r.stats["filter_model"] == "photo"
    # without an image size: the points' extent in image 1
    for p, domain in ((driving, "driving"), (photo, "photo")):
        span = np.ptp(p.x1, axis=0)
        assert (span[0] >= 2 * span[1]) == (domain == "driving")
        assert nefsac.estimate_fundamental(p.x1, p.x2).stats["filter_model"] == domain


def test_filter_none_is_the_plain_estimator(driving):
    p = driving
    r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, filter=None)
    assert r.success and r.stats["sampler"] == "prosac"
    assert r.stats["filter_batches"] == 0 and r.stats["samples_scored"] == 0 and r.stats["filter_precision"] == "none"
    assert "filter_model" not in r.stats
    # without a quality PROSAC has no order: the uniform sampler, as stats say
    assert nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, filter=None).stats["sampler"] == "uniform"
    f = nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality, filter=None)
    assert f.success and f.stats["sampler"] == "prosac" and f.stats["filter_batches"] == 0
    # a filter in use reports its precision and runs over the uniform sampler
    d = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, filter="driving")
    assert d.stats["filter_precision"] != "none" and d.stats["sampler"] == "uniform"
    # the default's plain stage is this plain estimator
    r2 = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality)
    if r2.stats["pipeline"] != "filtered":
        assert signature(r2, ignore=("filter_model", "pipeline", "pipeline_selection")) == signature(r)


# ------------------------------------------------------------------------------------------------ two stages
def test_default_pipeline_runs_the_filter_where_the_plain_run_is_hard():
    from nefsac import _api
    easy = synthetic.make_pair(kind="driving", n=600, inlier_ratio=0.8, noise_px=0.5, seed=6)
    r = nefsac.estimate_essential(easy.x1, easy.x2, easy.K1, easy.K2, quality=easy.quality)
    assert r.stats["pipeline"] == "plain" and r.num_inliers >= _api._HARD_INLIER_SHARE * easy.n
    # a hard pair runs both; the returned result is the one of lower cost
    hard = synthetic.make_structured_pair(kind="photo", n=1000, inlier_ratio=0.25, structured_fraction=0.3, seed=2)
    args = (hard.x1, hard.x2, hard.K1, hard.K2)
    d = nefsac.estimate_essential(*args, quality=hard.quality)
    plain = nefsac.estimate_essential(*args, quality=hard.quality, filter=None)
    filt = nefsac.estimate_essential(*args, quality=hard.quality, filter="photo")
    assert d.stats["pipeline"] in ("filtered", "plain-kept")
    best = filt if d.stats["pipeline"] == "filtered" else plain
    assert best.cost == min(plain.cost, filt.cost) == d.cost
    assert signature(d, ignore=("filter_model", "pipeline", "pipeline_selection")) == signature(best)
    # a batch applies the same rule pair by pair
    b = nefsac.estimate_essential_batch([args + (hard.quality,), (easy.x1, easy.x2, easy.K1, easy.K2, easy.quality)])
    assert [x.stats["pipeline"] for x in b] == [d.stats["pipeline"], "plain"]
    assert signature(b[0]) == signature(d) and signature(b[1]) == signature(r)


# ------------------------------------------------------------------------------------------------ sampler='auto'
def test_auto_sampler_is_uniform_under_a_filter_and_prosac_without():
    assert nefsac.RansacOptions().sampler == "auto"
    # a hard pair, on which the filter ranks batches (fixed mode: from the first sample), and an easy one
    hard = synthetic.make_pair(kind="driving", n=800, inlier_ratio=0.25, noise_px=0.5, seed=3)
    easy = synthetic.make_pair(kind="driving", n=600, inlier_ratio=0.6, noise_px=0.5, seed=4)
    for p, extra in ((hard, dict(filter_mode="fixed")), (easy, {})):
        E = lambda **kw: nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, **extra, **kw)
        F = lambda **kw: nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality, image_size1=p.image_size1,
                                                     image_size2=p.image_size2, **extra, **kw)
        for run in (E, F):
            for flt in ("driving",):
                auto, uniform = run(filter=flt, sampler="auto"), run(filter=flt, sampler="uniform")
                prosac = run(filter=flt, sampler="prosac")
                assert signature(auto) == signature(uniform) != signature(prosac)
                assert auto.stats["sampler"] == "uniform"
            # filter='auto' with sampler='auto' is the two-stage pipeline: the plain run (PROSAC), then on hard
            # pairs the filtered uniform run, the lower cost kept
            d = run()
            assert d.stats["pipeline"] in ("plain", "plain-kept", "filtered")
            assert d.stats["sampler"] == ("uniform" if d.stats["pipeline"] == "filtered" else "prosac")
            # an explicit sampler leaves one run: filter='auto' is then the named model
            one = run(filter="auto", sampler="uniform")
            assert "pipeline" not in one.stats and one.stats["filter_model"] == "driving"
            assert signature(one, ignore=("filter_model",)) == signature(run(filter="driving", sampler="uniform"))
            if extra:
                assert auto.stats["filter_batches"] > 0
            auto, prosac = run(filter=None, sampler="auto"), run(filter=None, sampler="prosac")
            assert signature(auto) == signature(prosac) != signature(run(filter=None, sampler="uniform"))
            assert auto.stats["sampler"] == "prosac"
    # the default, with options given as an object, is the same
    o = nefsac.RansacOptions()
    a = nefsac.estimate_essential(easy.x1, easy.x2, easy.K1, easy.K2, quality=easy.quality, options=o, filter=None)
    b = nefsac.estimate_essential(easy.x1, easy.x2, easy.K1, easy.K2, quality=easy.quality, filter=None,
                                  sampler="prosac")
    assert signature(a) == signature(b)


# ------------------------------------------------------------------------------------------------ significance
def test_random_matches_are_not_significant():
    x1, x2 = random_matches()
    e = nefsac.estimate_essential(x1, x2, K_PHOTO, K_PHOTO)
    f = nefsac.estimate_fundamental(x1, x2, image_size1=(640, 480), image_size2=(640, 480))
    for r in (e, f):
        assert r.success is False and r.reason == "not_significant", r
        assert r.stats["log10_nfa"] > 0.0
        # the model and its mask stay, for inspection
        assert r.num_inliers > 0 and r.inliers.sum() == r.num_inliers and np.abs(r.F).sum() > 0


def test_a_pair_with_30_percent_inliers_is_significant():
    for kind in ("generic", "driving", "photo"):
        p = synthetic.make_pair(kind=kind, n=500, inlier_ratio=0.3, noise_px=0.5, seed=0)
        e = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality)
        f = nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality, image_size1=p.image_size1,
                                        image_size2=p.image_size2)
        for r in (e, f):
            assert r.success and r.reason != "not_significant", (kind, r)
            assert r.stats["log10_nfa"] < 0.0


def test_significance_none_turns_the_test_off():
    x1, x2 = random_matches()
    off = nefsac.estimate_essential(x1, x2, K_PHOTO, K_PHOTO, significance=None)
    on = nefsac.estimate_essential(x1, x2, K_PHOTO, K_PHOTO)
    assert off.success and off.reason != "not_significant"
    # the same run, only the verdict differs; the evidence is still reported
    assert off.stats["log10_nfa"] == on.stats["log10_nfa"] > 0.0
    assert np.array_equal(off.E, on.E) and np.array_equal(off.inliers, on.inliers)
    assert nefsac.estimate_fundamental(x1, x2, significance=None).success
    # a bound above the evidence accepts the model; one below a true model's evidence rejects it
    assert nefsac.estimate_essential(x1, x2, K_PHOTO, K_PHOTO, significance=on.stats["log10_nfa"] + 1.0).success
    p = synthetic.make_pair(kind="generic", n=500, inlier_ratio=0.3, noise_px=0.5, seed=0)
    good = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2)
    strict = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, significance=good.stats["log10_nfa"] - 1.0)
    assert good.success and not strict.success and strict.reason == "not_significant"


@pytest.mark.parametrize("value, match", [
    ("0", "significance must be a number"), (True, "significance must be a number"),
    ([0.0], "significance must be a number"), (float("inf"), "significance must be finite"),
    (float("nan"), "significance must be finite"), (1e301, "significance must be <"),
    (-1e301, "significance must be >"),
])
def test_significance_is_checked(value, match):
    x1, x2 = random_matches(50)
    with pytest.raises(ValueError, match=match):
        nefsac.RansacOptions(significance=value)
    with pytest.raises(ValueError, match=match):
        nefsac.estimate_essential(x1, x2, K_PHOTO, K_PHOTO, significance=value)
    with pytest.raises(ValueError, match=match):
        nefsac.estimate_fundamental_batch([(x1, x2)], significance=value)
    assert nefsac.RansacOptions(significance=np.float32(-2.0)).significance == -2.0


# ------------------------------------------------------------------------------------------------ batches
def test_batches_apply_the_same_rules_on_any_thread_count(driving, photo):
    x1, x2 = random_matches()
    pe = [(driving.x1, driving.x2, driving.K1, driving.K2, driving.quality), (x1, x2, K_PHOTO, K_PHOTO),
          (photo.x1, photo.x2, photo.K1, photo.K2, photo.quality)]
    pf = [(driving.x1, driving.x2, driving.quality, driving.image_size1, driving.image_size2), (x1, x2),
          (photo.x1, photo.x2, photo.quality, photo.image_size1, photo.image_size2)]
    for fn, pairs in ((nefsac.estimate_essential_batch, pe), (nefsac.estimate_fundamental_batch, pf)):
        runs = {t: fn(pairs, threads=t) for t in (1, 2, 3)}
        assert [signature(r) for r in runs[1]] == [signature(r) for r in runs[2]] == [signature(r) for r in runs[3]]
        out = runs[1]
        # each pair gets its own camera's model (the pairs of a domain run as one native batch)
        assert [r.stats["filter_model"] for r in out] == ["driving", "photo", "photo"]
        assert out[0].success and out[2].success and out[0].stats["log10_nfa"] < 0 and out[2].stats["log10_nfa"] < 0
        assert not out[1].success and out[1].reason == "not_significant" and out[1].stats["log10_nfa"] > 0
        # every pair as a single call: the same result, in the caller's order
        for k in (0, 2):
            single = (nefsac.estimate_essential(*pe[k][:4], quality=pe[k][4]) if fn is nefsac.estimate_essential_batch
                      else nefsac.estimate_fundamental(pf[k][0], pf[k][1], quality=pf[k][2], image_size1=pf[k][3],
                                                       image_size2=pf[k][4]))
            assert signature(single) == signature(out[k])
        rev = fn(pairs[::-1], threads=2)
        assert [signature(r) for r in rev] == [signature(r) for r in out[::-1]]
        # a named filter serves every pair
        assert all(r.stats["filter_batches"] >= 0 and "filter_model" not in r.stats
                   for r in fn(pairs, threads=2, filter="photo"))
        # filter=None and significance=None apply to every pair
        plain = fn(pairs, threads=2, filter=None, significance=None)
        assert all("filter_model" not in r.stats and r.stats["filter_batches"] == 0 for r in plain)
        assert plain[1].success and plain[0].stats["sampler"] == "prosac"


# ------------------------------------------------------------------------------------------------ no_motion
def test_points_that_did_not_move_are_no_motion():
    rng = np.random.default_rng(5)
    x1 = rng.uniform([0, 0], [640, 480], (200, 2))
    for x2 in (x1.copy(), x1 + rng.normal(0.0, 0.1, x1.shape)):
        for flt in ("auto", None):
            r = nefsac.estimate_essential(x1, x2, K_PHOTO, K_PHOTO, filter=flt)
            assert not r.success and r.reason == "no_motion" and r.num_inliers == 0, r


# ------------------------------------------------------------------------------------------------ CLI methods
def test_method_specs_take_the_new_defaults():
    from nefsac.eval.methods import MethodError, parse_methods
    (m,) = parse_methods(["nefsac"])   # filter='auto' is not preloaded: it picks its model per pair
    assert m.filter == "auto" and m.options.sampler == "auto" and m.options.significance == 0.0
    (m,) = parse_methods(["nefsac:filter=none,significance=none"])
    assert m.filter is None and m.options.significance is None
    (m,) = parse_methods(["nefsac:filter=driving,significance=-3"])
    assert m.filter.problem == "E" and m.options.significance == -3.0
    with pytest.raises(MethodError, match="filter=no_such_model"):
        parse_methods(["nefsac:filter=no_such_model"])
    with pytest.raises(MethodError, match="significance"):
        parse_methods(["nefsac:significance=high"])


# ------------------------------------------------------------------------------------------------ structured pairs
def test_structured_outlier_pairs():
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match="structured_fraction"):
            synthetic.make_structured_pair(structured_fraction=bad)
    for kind in ("photo", "driving"):
        for frac in (0.0, 0.5, 1.0):
            p = synthetic.make_structured_pair(kind=kind, n=600, inlier_ratio=0.4, structured_fraction=frac, seed=2)
            s = p.meta["structured"]
            assert s.dtype == bool and s.shape == (p.n,) and not (s & p.inliers).any()
            assert s.sum() == round((~p.inliers).sum() * frac), (kind, frac, s.sum())
            # the true inliers still agree with the true motion, the structured ones do not
            F = synthetic.fundamental_from_pose(p.R, p.t, p.K1, p.K2)
            err = synthetic.sampson_error(F, p.x1, p.x2)
            assert np.median(err[p.inliers]) < 1.0
            if frac > 0:
                assert np.median(err[s]) > 5.0
                # and among themselves they agree with the wrong one
                Fw = synthetic.fundamental_from_pose(p.meta["wrong_R"], p.meta["wrong_t"], p.K1, p.K2)
                assert np.median(synthetic.sampson_error(Fw, p.x1[s], p.x2[s])) < 1.0
            r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality)
            assert r.success and r.stats["log10_nfa"] < 0.0
    p = synthetic.make_structured_pair(n=600, inlier_ratio=0.4, structured_fraction=0.5, clusters=2,
                                       wrong_angle_deg=30.0, seed=3)
    q = synthetic.make_structured_pair(n=600, inlier_ratio=0.4, structured_fraction=0.5, clusters=2,
                                       wrong_angle_deg=30.0, seed=3)
    assert np.array_equal(p.x1, q.x1) and np.array_equal(p.x2, q.x2)   # seeded


# ------------------------------------------------------------------------------------------------ selection
def test_selection_prefers_the_spread_support_over_a_cluster():
    """On scenes whose wrong matches form compact clusters agreeing with one wrong motion, the cluster's model can
    cost less than the true one: the default pipeline's spread rule takes the run whose inliers cover the image."""
    from nefsac.eval.metrics import pose_error_deg
    pairs = [synthetic.make_structured_pair(kind="photo", seed=s) for s in (3, 11, 13)]
    for p in pairs:
        a = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality)
        b = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, selection="cost")
        assert a.stats["pipeline_selection"] == "spread" and b.stats["pipeline_selection"] == "cost"
        assert a.stats["pipeline"] != b.stats["pipeline"]
        assert pose_error_deg(a.R, a.t, p.R, p.t) < 3.0 < 15.0 < pose_error_deg(b.R, b.t, p.R, p.t)
    batch = nefsac.estimate_essential_batch([(p.x1, p.x2, p.K1, p.K2, p.quality) for p in pairs], threads=2)
    for p, r in zip(pairs, batch):
        one = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality)
        assert np.array_equal(r.E, one.E) and r.stats["pipeline_selection"] == "spread"
    with pytest.raises(ValueError, match="selection must be one of"):
        nefsac.estimate_essential(pairs[0].x1, pairs[0].x2, pairs[0].K1, pairs[0].K2, selection="nfa")


def test_pick_rule():
    from types import SimpleNamespace as R
    from nefsac._api import _SPREAD_GRID, _pick, _spread
    rng = np.random.default_rng(0)
    x1 = rng.uniform(0, 640, (400, 2))
    spread_mask = np.zeros(400, bool)
    spread_mask[::4] = True                                      # 100 points over the whole image
    cluster = (x1[:, 0] < 640 / _SPREAD_GRID) & (x1[:, 1] < 640 / _SPREAD_GRID)  # one cell
    cluster |= spread_mask & (np.arange(400) < 40)              # plus a few spread points
    assert _spread(x1, spread_mask) > 1.2 * _spread(x1, cluster)
    plain = R(success=True, cost=10.0, inliers=cluster)
    filt = R(success=True, cost=12.0, inliers=spread_mask)
    assert _pick(plain, filt, x1, "cost")[1:] == ("plain-kept", "cost")
    assert _pick(plain, filt, x1, "spread")[1:] == ("filtered", "spread")
    assert _pick(filt, plain, x1, "spread")[1:] == ("plain-kept", "spread")  # either way round
    same = R(success=True, cost=12.0, inliers=cluster.copy())
    assert _pick(plain, same, x1, "spread")[1:] == ("plain-kept", "cost")   # equal spread: the cost decides
    assert _pick(plain, None, x1)[1:] == ("plain", None)
    assert _pick(R(success=False, cost=np.inf, inliers=cluster), filt, x1)[1:] == ("filtered", None)
    assert _pick(plain, R(success=False, cost=np.inf, inliers=cluster), x1)[1:] == ("plain-kept", None)
