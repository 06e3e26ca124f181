"""The options nested by concern (sprt, lo, refine, filter) with their flat keywords as aliases, and the filter and
prior models as arguments of the estimate."""
import pickle
import warnings

import numpy as np
import pytest

import nefsac
from nefsac import synthetic
from nefsac.options import DEFAULTS, GROUPS


@pytest.fixture(scope="module")
def pair():
    return synthetic.make_pair(kind="photo", n=400, inlier_ratio=0.5, noise_px=0.5, seed=11)


def test_groups_and_flat_keywords_set_the_same_fields():
    nested = nefsac.RansacOptions(sprt=nefsac.SprtOptions(delta=0.1, epsilon=0.02), lo={"iterations": 5, "mode": "lo"},
                                  refine=nefsac.RefineOptions(iterations=7), filter={"batch": 2000, "keep": 100})
    flat = nefsac.RansacOptions(sprt_delta=0.1, sprt_epsilon=0.02, lo_iterations=5, local_optimization="lo",
                                refine_iterations=7, filter_batch=2000, filter_keep=100)
    assert nested == flat and nested.to_dict() == flat.to_dict()
    assert flat.sprt.delta == 0.1 and flat.lo.mode == "lo" and flat.refine.iterations == 7 and flat.filter.keep == 100
    assert nefsac.RansacOptions() != flat
    # a field left out of a group object takes its default
    assert nefsac.RansacOptions(sprt_delta=0.3).replace(sprt=nefsac.SprtOptions()).sprt_delta == DEFAULTS["sprt_delta"]


def test_flat_keyword_wins_over_its_group_and_bools_switch_groups():
    o = nefsac.RansacOptions(sprt=nefsac.SprtOptions(delta=0.1), sprt_delta=0.2)
    assert o.sprt.delta == 0.2
    o = nefsac.RansacOptions(sprt=False, final_refinement=False)
    assert o.sprt.enabled is False and not o.sprt and not o.refine and o.refine.enabled is False
    assert nefsac.RansacOptions().sprt and nefsac.RansacOptions().refine


def test_views_write_through_validated():
    o = nefsac.RansacOptions()
    o.lo.iterations = 17
    o.filter.mode = "fixed"
    assert o.lo_iterations == 17 and o.filter_mode == "fixed"
    o.sprt_epsilon = 0.01
    assert o.sprt.epsilon == 0.01
    with pytest.raises(ValueError, match=r"lo_iterations must be >= 0, got -1 \(lo.iterations\)"):
        o.lo.iterations = -1
    assert o.lo.iterations == 17  # left unchanged
    with pytest.raises(ValueError, match=r"filter_keep must be <= filter_batch \(filter.keep, filter.batch\)"):
        o.filter.keep = o.filter.batch + 1
    with pytest.raises(ValueError, match=r"did you mean 'iterations'"):
        o.lo.iteration = 3
    with pytest.raises(AttributeError, match="no option 'iteration'"):
        o.lo.iteration  # noqa: B018
    o.refine = {"noise_sigmas": 0.0}
    assert o.refine_noise_sigmas == 0.0 and o.refine_iterations == DEFAULTS["refine_iterations"]


def test_free_groups_validate_and_compare():
    with pytest.raises(ValueError, match=r"did you mean 'delta'"):
        nefsac.SprtOptions(deltaa=0.1)
    with pytest.raises(ValueError, match=r"sprt_delta must be < 1.*\(sprt.delta\)"):
        nefsac.SprtOptions(delta=1.0)
    g = nefsac.LocalOptimizationOptions(iterations=3)
    with pytest.raises(ValueError, match="lo_rounds"):
        g.rounds = 0
    g.rounds = 2
    assert g == nefsac.LocalOptimizationOptions(iterations=3, rounds=2) != nefsac.LocalOptimizationOptions()
    assert g.replace(rounds=5).rounds == 5 and g.rounds == 2
    assert "iterations=3" in repr(g)
    with pytest.raises(ValueError, match="unknown option"):
        nefsac.RansacOptions(lo={"no_such_field": 1})


def test_nested_round_trips():
    o = nefsac.RansacOptions(threshold=2.0, lo={"iterations": 4}, filter={"cascade": 0.5}, significance=None)
    d = o.to_dict(nested=True)
    assert set(d) == {"threshold", "confidence", "min_iterations", "max_iterations", "seed", "sampler", "score",
                      "degensac", "prosac_growth_max_samples", "significance", "selection", *GROUPS}
    assert d["lo"]["iterations"] == 4 and d["filter"]["cascade"] == 0.5
    assert nefsac.RansacOptions(**d) == o == nefsac.RansacOptions(**o.to_dict())
    assert pickle.loads(pickle.dumps(o)) == o
    assert "lo=LocalOptimizationOptions(" in repr(o) and "filter=FilterOptions(" in repr(o)


def test_nested_and_flat_options_give_the_same_result(pair):
    a = nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2, filter=None, seed=3,
                                  options=nefsac.RansacOptions(lo={"iterations": 3}, sprt={"enabled": False}))
    b = nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2, filter=None, seed=3, lo_iterations=3,
                                  sprt=False)
    c = nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2, filter=None, seed=3)
    assert np.array_equal(a.E, b.E) and np.array_equal(a.inliers, b.inliers)
    assert a.stats["sprt_rejections"] == 0 < c.stats["sprt_rejections"]


def test_filter_and_prior_are_arguments_of_the_estimate(pair):
    run = lambda **kw: nefsac.estimate_fundamental(pair.x1, pair.x2, sampler="uniform", seed=1, **kw)  # noqa: E731
    on = run(filter="photo")
    assert on.stats["filter_batches"] > 0 and run(filter=None).stats["filter_batches"] == 0
    no_prior = run(filter="photo", prior=False)
    alias = run(filter="photo", filter_prior=False)
    counted = lambda st: {k: v for k, v in st.items() if not k.startswith("seconds_")}  # noqa: E731
    assert np.array_equal(no_prior.inliers, alias.inliers) and counted(no_prior.stats) == counted(alias.stats)
    with pytest.raises(ValueError, match="prior .*must be"):
        run(filter="photo", prior=2.5)
    with pytest.raises(ValueError, match="filter must be"):
        run(filter=3)


def test_models_in_the_options_are_deprecated_but_still_used(pair):
    with pytest.warns(DeprecationWarning, match="filter model is an argument of the estimate"):
        o = nefsac.RansacOptions(filter="photo", sampler="uniform", seed=1)
    assert isinstance(o.filter, nefsac.FilterOptions)  # the attribute is the group
    r = nefsac.estimate_fundamental(pair.x1, pair.x2, options=o)
    want = nefsac.estimate_fundamental(pair.x1, pair.x2, sampler="uniform", seed=1, filter="photo")
    assert np.array_equal(r.inliers, want.inliers) and r.stats["filter_batches"] > 0
    # the estimate's own argument wins
    assert nefsac.estimate_fundamental(pair.x1, pair.x2, options=o, filter=None).stats["filter_batches"] == 0
    with pytest.warns(DeprecationWarning, match="prior model"):
        o2 = nefsac.RansacOptions(filter_prior=False, sampler="uniform", seed=1)
    r2 = nefsac.estimate_fundamental(pair.x1, pair.x2, options=o2, filter="photo")
    assert np.array_equal(r2.inliers, run_no_prior(pair).inliers)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        nefsac.RansacOptions(filter={"batch": 100, "keep": 10})  # a group: no warning


def run_no_prior(pair):
    return nefsac.estimate_fundamental(pair.x1, pair.x2, sampler="uniform", seed=1, filter="photo", prior=False)


def test_signature_and_dir_list_every_keyword():
    import inspect
    from nefsac.options import FLAT_NAMES
    params = inspect.signature(nefsac.RansacOptions).parameters
    assert set(params) == set(FLAT_NAMES) | set(GROUPS)
    assert all(p.kind is p.KEYWORD_ONLY for p in params.values())
    assert params["threshold"].default == 1.0 and params["lo_iterations"].default == DEFAULTS["lo_iterations"]
    assert {"lo", "filter", "sprt_delta", "final_lo_rounds"} <= set(dir(nefsac.RansacOptions()))
