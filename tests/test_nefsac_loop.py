"""NeFSAC inside the estimator: the ranked sampler, fixed and adaptive filtering, worst case, options, stats."""
import numpy as np
import pytest

import nefsac
from nefsac import synthetic
from nefsac.eval.metrics import rotation_error_deg, translation_error_deg
from nefsac.filter import ARRAY_KEYS, SampleFilter

SHAPES = {"aggr_weights": (3,), "mlp1.layers.0.weight": (32, 4), "mlp1.layers.0.bias": (32,),
          "mlp1.layers.1.weight": (32, 32), "mlp1.layers.1.bias": (32,), "mlp2.layers.0.weight": (64, 64),
          "mlp2.layers.0.bias": (64,), "mlp2.layers.1.weight": (64, 64), "mlp2.layers.1.bias": (64,),
          "mlp_fin.layers.0.weight": (32, 64), "mlp_fin.layers.0.bias": (32,), "mlp_fin.layers.1.weight": (3, 32),
          "mlp_fin.layers.1.bias": (3,)}


def random_filter(problem="E", seed=0):
    rng = np.random.default_rng(seed)
    arrays = {k: (rng.standard_normal(SHAPES[k]) * (0.5 if k != "aggr_weights" else 0.3) + (1 if k == "aggr_weights" else 0)).astype(np.float32)
              for k in ARRAY_KEYS}
    return SampleFilter(arrays, {"problem": problem, "training": {"note": "random, untrained"}})


def pose_err(r, p):
    if not r.success:
        return 180.0
    return max(rotation_error_deg(r.R, p.R), translation_error_deg(r.t, p.t))


def hard_pairs(count=6, ratio=0.2):
    return [synthetic.make_pair(kind="driving", n=800, inlier_ratio=ratio, noise_px=0.5, seed=100 + s)
            for s in range(count)]


def test_random_untrained_filter_still_finds_the_model():
    flt = random_filter()
    base, filt = [], []
    for p in hard_pairs():
        r0 = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter=None)
        r1 = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter=flt, filter_mode="fixed")
        assert r1.success and r1.stats["samples_scored"] > 0
        base.append(pose_err(r0, p))
        filt.append(pose_err(r1, p))
    assert np.median(filt) < 5.0, filt
    assert np.median(filt) <= np.median(base) * 1.5 + 0.2, (base, filt)


def test_fixed_filter_scores_batches_and_reports_stats():
    p = hard_pairs(1)[0]
    r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter=random_filter(),
                                  filter_mode="fixed", filter_batch=2000, filter_keep=100)
    st = r.stats
    assert st["samples_scored"] == 2000 * st["filter_batches"]
    assert st["samples_filtered"] == st["iterations"] <= 100 * st["filter_batches"]  # fixed: every sample is ranked
    assert st["filter_batches"] >= 1 and st["seconds_filter"] > 0
    r2 = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter=random_filter(),
                                   filter_mode="fixed", filter_batch=1000, filter_keep=100)
    assert r2.stats["samples_scored"] == 1000 * r2.stats["filter_batches"]
    r3 = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter=random_filter(),
                                   filter_mode="fixed", filter_batch=2000, filter_keep=50)
    assert r3.stats["filter_batches"] != st["filter_batches"] or r3.stats["iterations"] != st["iterations"]


def test_adaptive_filter_skips_easy_pairs():
    p = synthetic.make_pair(kind="driving", n=800, inlier_ratio=0.8, noise_px=0.5, seed=3)
    flt = random_filter()
    r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, filter=flt)
    assert r.success and r.stats["samples_scored"] == 0
    # the default sampler under a filter is the uniform one: the unfiltered run of the same sampler, exactly
    assert r.stats["sampler"] == "uniform"
    base = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, filter=None, sampler="uniform")
    assert np.array_equal(r.E, base.E)


def test_adaptive_filter_keeps_a_margin_before_switching_on():
    # F on synthetic photo scenes at inlier ratio 0.7 (uniform base, F_photo, the full-width model): the cost
    # comparison is close, and switched on as soon as it favoured the filter the rule did so in 10-25% of these
    # pairs (2-5 of 20) for 1.16x the unfiltered time over the easy-pair benchmark; with the switch-on margin
    # (kSwitchOnMargin 0.5) 1 of 20 here. Timing-based, so with room. (The distilled F_photo_fast behind
    # filter="photo" costs under half as much per score, and the rule switches it on in 11-12 of these 20 at
    # ~1.04x: docs/benchmarks.md, easy pairs; the margin is tested on the model it was set for.)
    on = 0
    for seed in range(20):
        p = synthetic.make_pair(kind="photo", n=1000, inlier_ratio=0.7, noise_px=0.7, seed=seed)
        r = nefsac.estimate_fundamental(p.x1, p.x2, image_size1=p.image_size1, image_size2=p.image_size2,
                                        sampler="uniform", filter="F_photo")
        assert r.success
        on += r.stats["filter_batches"] > 0
    assert on <= 3, on


def test_adaptive_filter_turns_on_for_hard_pairs():
    p = hard_pairs(1, ratio=0.15)[0]
    r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter=random_filter())
    assert r.stats["samples_scored"] > 0


def test_filter_for_fundamental_and_problem_mismatch():
    p = hard_pairs(1, ratio=0.4)[0]
    r = nefsac.estimate_fundamental(p.x1, p.x2, sampler="uniform", filter=random_filter("F"), filter_mode="fixed",
                                    image_size1=p.image_size1, image_size2=p.image_size2)
    assert r.success and r.stats["samples_scored"] > 0
    with pytest.raises(ValueError, match="filter"):
        nefsac.estimate_fundamental(p.x1, p.x2, filter=random_filter("E"))
    with pytest.raises(ValueError, match="filter"):
        nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, filter=random_filter("F"))
    with pytest.raises((ValueError, FileNotFoundError)):
        nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, filter="/nonexistent/model.npz")


def test_filtered_batch_is_deterministic_across_threads():
    flt = random_filter()
    pairs = [(p.x1, p.x2, p.K1, p.K2, p.quality) for p in hard_pairs(6, ratio=0.3)]
    a = nefsac.estimate_essential_batch(pairs, threads=1, filter=flt, filter_mode="fixed", sampler="uniform")
    b = nefsac.estimate_essential_batch(pairs, threads=3, filter=flt, filter_mode="fixed", sampler="uniform")
    for x, y in zip(a, b):
        assert np.array_equal(x.E, y.E) and x.stats["samples_scored"] == y.stats["samples_scored"]


def test_reference_kitti_filter_cuts_models_on_hard_driving_pairs(shared_data):
    ref = shared_data.parent / "reference" / "nefsac-original" / "nefsac_E_kitti.npz"
    if not ref.exists():
        pytest.skip("reference weights absent")
    flt = SampleFilter.load(ref)
    m0, m1 = [], []
    e0, e1 = [], []
    for p in hard_pairs(6, ratio=0.3):
        r0 = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter=None)
        r1 = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter=flt, filter_mode="fixed")
        m0.append(r0.stats["models_evaluated"])
        m1.append(r1.stats["models_evaluated"])
        e0.append(pose_err(r0, p))
        e1.append(pose_err(r1, p))
    assert np.median(m1) < np.median(m0), (m0, m1)
    assert np.median(e1) < 2.0


def test_filter_precision_option():
    pairs = hard_pairs(3, ratio=0.25)
    kw = dict(sampler="uniform", filter="driving", filter_mode="fixed", filter_batch=4000, filter_keep=200)
    with pytest.raises(ValueError, match="filter_precision"):
        nefsac.estimate_essential(pairs[0].x1, pairs[0].x2, pairs[0].K1, pairs[0].K2, filter_precision="fp16", **kw)
    runs = {}
    precisions = ("fp32", "auto") + (("bf16",) if nefsac._core.bfloat16_supported() else ())
    if not nefsac._core.bfloat16_supported():
        with pytest.raises(ValueError, match="filter_precision"):
            nefsac.estimate_essential(pairs[0].x1, pairs[0].x2, pairs[0].K1, pairs[0].K2, filter_precision="bf16", **kw)
    for prec in precisions:
        runs[prec] = [nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, filter_precision=prec, **kw) for p in pairs]
        for r, p in zip(runs[prec], pairs):
            assert r.success and r.stats["samples_scored"] > 0 and pose_err(r, p) < 3.0
    same = "bf16" if "bf16" in runs else "fp32"  # 'auto' is bf16 where supported, else fp32
    for x, y in zip(runs["auto"], runs[same]):
        assert np.array_equal(x.E, y.E) and x.stats["iterations"] == y.stats["iterations"]
    assert all(r.stats["filter_precision"] == "fp32" for r in runs["fp32"])
    assert all(r.stats["filter_precision"] == same for r in runs["auto"])
    r0 = nefsac.estimate_essential(pairs[0].x1, pairs[0].x2, pairs[0].K1, pairs[0].K2, filter=None)
    assert r0.stats["filter_precision"] == "none"


def test_adaptive_filter_turns_on_when_the_budget_cannot_reach_the_confidence():
    # F at inlier ratio 0.3: the 7-point count for 0.999 confidence is ~31,000 samples, beyond max_iterations
    # (10,000): unfiltered, the run would stop short of the confidence, so the adaptive rule filters whatever the
    # cost; an easy pair of the same scene type still never pays for the network.
    p = synthetic.make_pair(kind="generic", n=1000, inlier_ratio=0.3, noise_px=0.7, seed=4)
    kw = dict(sampler="uniform", image_size1=p.image_size1, image_size2=p.image_size2)
    r = nefsac.estimate_fundamental(p.x1, p.x2, filter="photo", **kw)
    assert r.success and r.stats["samples_scored"] > 0
    r0 = nefsac.estimate_fundamental(p.x1, p.x2, filter=None, **kw)
    assert r0.reason == "max_iterations"
    easy = synthetic.make_pair(kind="generic", n=1000, inlier_ratio=0.95, noise_px=0.7, seed=4)
    re = nefsac.estimate_fundamental(easy.x1, easy.x2, filter="photo", sampler="uniform",
                                     image_size1=easy.image_size1, image_size2=easy.image_size2)
    assert re.success and re.stats["samples_scored"] == 0


def test_adaptive_filter_spends_max_iterations_in_time():
    # The same hard F pair: unfiltered, the run stops at max_iterations short of the confidence; the adaptive
    # filter takes over (the budget rule) but spends max_iterations as time (max_iterations unfiltered samples at
    # their counted cost), so it costs at most what the unfiltered run costs (it used to score up to 10,000
    # batches' worth). In counted work, not the clock: a test may not depend on the CPU or its kernel level.
    p = synthetic.make_pair(kind="generic", n=1000, inlier_ratio=0.3, noise_px=0.7, seed=4)
    kw = dict(sampler="uniform", image_size1=p.image_size1, image_size2=p.image_size2)
    r = nefsac.estimate_fundamental(p.x1, p.x2, filter="photo", **kw)
    base = nefsac.estimate_fundamental(p.x1, p.x2, filter=None, **kw)
    assert base.success and base.reason == "max_iterations"
    assert r.success and r.stats["samples_scored"] > 0
    assert r.stats["iterations"] <= base.stats["iterations"]
    assert r.stats["models_evaluated"] <= base.stats["models_evaluated"]
    assert r.stats["points_verified"] <= base.stats["points_verified"]
    assert r.stats["samples_scored"] <= 4 * nefsac.RansacOptions().filter_batch


def test_adaptive_filter_stays_off_when_no_batch_fits_the_budget():
    # Inlier ratio 0.5, max_iterations = 120: the 7-point count for the confidence (~1,500) is beyond the cap, so the
    # budget rule alone would switch the filter on as soon as a model is found; but the whole budget is 120
    # samples' time, less than the feature cache plus the smallest batch (16 examined samples of 640 scored ones):
    # the filter never runs, and the run ends at its cap as the unfiltered one does. (With F_photo the cap was 200;
    # the distilled F_photo_fast's batch fits in 200 samples' time.)
    p = synthetic.make_pair(kind="generic", n=1000, inlier_ratio=0.5, noise_px=0.7, seed=4)
    kw = dict(sampler="uniform", image_size1=p.image_size1, image_size2=p.image_size2, max_iterations=120)
    r0 = nefsac.estimate_fundamental(p.x1, p.x2, filter=None, **kw)
    assert r0.success and r0.reason == "max_iterations"
    # The rule compares measured costs: a preemption inside the 120 samples inflates their mean cost, so one of
    # three runs is allowed to filter (seen once in a full suite run on a loaded 2-core machine).
    runs = [nefsac.estimate_fundamental(p.x1, p.x2, filter="photo", **kw) for _ in range(3)]
    assert all(r.success and r.reason == "max_iterations" for r in runs)
    off = [r.stats["samples_scored"] == 0 and r.stats["iterations"] == 120 for r in runs]
    assert sum(off) >= 2, [(r.stats["samples_scored"], r.stats["iterations"]) for r in runs]
    # The fixed mode has no time budget: it filters from the first sample.
    rf = nefsac.estimate_fundamental(p.x1, p.x2, filter="photo", filter_mode="fixed", **kw)
    assert rf.stats["samples_scored"] > 0


def test_adaptive_filter_keeps_filtering_after_an_unlucky_first_batch():
    # With a fixed prior gain, a first (64-sample) batch without an all-inlier sample among its examined ones
    # switched a good filter off for good: the run went on unfiltered for 6,000-9,000 samples where ~400
    # filtered ones suffice. The inlier fraction of the examined samples' points tells the filter is good.
    # Measured on these 20 pairs: 2-4 such give-ups with the prior gain alone (the count varies with the machine's
    # load: the rule compares measured costs), 0 with the point-based prior; one is tolerated for a loaded machine.
    gave_up = []
    for seed in range(20):
        p = synthetic.make_pair(kind="generic", n=1000, inlier_ratio=0.3, noise_px=0.7, seed=seed)
        r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, sampler="uniform", filter="photo",
                                      filter_mode="adaptive")
        assert r.success, seed
        if r.stats["filter_batches"] <= 1 and r.stats["iterations"] > 2000:
            gave_up.append(seed)
    assert len(gave_up) <= 1, gave_up


def test_adaptive_filter_raises_its_rate_while_all_inlier_samples_are_scarce():
    # E at inlier ratio 0.1 (an all-inlier sample in ~100,000): no model passes SPRT for most of the run, and an
    # examined sample (the 5-point solver, ~7 us) costs ~25 scores, so the batches keep 64 samples of up to 10,000
    # (rate 160) instead of doubling k at rate 40 (500 of 10,000 after four batches: rate 20).
    p = synthetic.make_pair(kind="driving", n=1000, inlier_ratio=0.1, noise_px=0.7, seed=1)
    r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter="driving")
    st = r.stats
    r0 = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter=None)
    assert r0.stats["samples_filtered"] == 0 and r0.stats["samples_scored"] == 0
    assert st["filter_batches"] >= 4 and st["samples_filtered"] > 0
    if st["filter_precision"] != "bf16":  # an examined sample costs ~10 float32 scores: near the gate (8)
        pytest.skip("the float32 network is within the cost gate's margin on this CPU")
    assert st["samples_scored"] >= 80 * st["samples_filtered"], st
    assert st["samples_filtered"] <= 64 * st["filter_batches"], st


def test_guided_batches_with_a_uniform_base_only():
    # E at inlier ratio 0.1, uniform base: the batches after the first draw half their samples from the
    # correspondences' votes (filter_guided, the default); with the correspondence prior (filter_prior, the
    # default) the first one too. Off: none; with PROSAC (match quality given), in fixed mode, or on an easy pair
    # (which never filters): none either.
    p = synthetic.make_pair(kind="driving", n=1000, inlier_ratio=0.1, noise_px=0.7, seed=1)
    run = lambda **kw: nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, filter="driving", **kw).stats
    st = run(sampler="uniform", filter_prior=False)
    assert st["filter_batches"] >= 2 and st["filter_guided_batches"] >= 1, st
    assert st["filter_guided_batches"] <= st["filter_batches"] - 1  # the first batch votes, it is not guided
    st = run(sampler="uniform")
    assert st["filter_guided_batches"] == st["filter_batches"] >= 1, st  # the prior guides the first batch
    off = run(sampler="uniform", filter_guided=False)
    assert off["filter_batches"] >= 2 and off["filter_guided_batches"] == 0
    assert run(sampler="uniform", filter_mode="fixed", max_iterations=2000)["filter_guided_batches"] == 0
    prosac = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, sampler="prosac", filter="driving")
    assert prosac.stats["filter_guided_batches"] == 0
    easy = synthetic.make_pair(kind="driving", n=800, inlier_ratio=0.6, noise_px=0.5, seed=2)
    e = nefsac.estimate_essential(easy.x1, easy.x2, easy.K1, easy.K2, sampler="uniform", filter="driving")
    assert e.success and e.stats["filter_guided_batches"] == 0


def test_guided_batches_end_f_runs_sooner_at_inlier_ratio_0_35():
    # Not only while all-inlier samples are scarce: F on driving scenes at inlier ratio 0.35 (KITTI 06 hard's
    # range), uniform base. The guided half's all-inlier samples count fully towards F's termination
    # (kGuidedHitWeight 1), so the guided runs stop after fewer batches (2-5 vs 3-16 here) on as many inliers.
    # (Seed 1 ends within its first batch, guided or not, since F scores the oriented constraint per point.)
    for seed in (0, 2, 3, 4):
        p = synthetic.make_pair(kind="driving", n=800, inlier_ratio=0.35, noise_px=0.5, seed=seed)
        run = lambda g: nefsac.estimate_fundamental(p.x1, p.x2, sampler="uniform", filter="driving", filter_guided=g)
        on, off = run(True), run(False)
        assert on.success and off.success
        assert on.stats["filter_guided_batches"] >= 1 and off.stats["filter_guided_batches"] == 0
        assert on.stats["samples_scored"] < off.stats["samples_scored"], (seed, on.stats, off.stats)
        assert on.num_inliers >= 0.97 * off.num_inliers, seed


def test_guided_batches_find_more_models_at_inlier_ratio_0_1():
    # The effect, seeded, within the same time budget (adaptive mode: the budget is the unfiltered run's time):
    # over 40 synthetic driving pairs at inlier ratio 0.1 (uniform base, E_driving_fast) guidance raises AUC@10
    # (89.8-90.1 vs 80.1-85.6 unguided in three runs). On photo scenes both solve 27-30 of 40 pairs to 5 degrees.
    pairs = [synthetic.make_pair(kind="driving", n=1000, inlier_ratio=0.1, noise_px=0.7, seed=200 + s) for s in range(40)]

    def auc10(guided):
        return 100 * np.mean([max(0.0, 1 - pose_err(nefsac.estimate_essential(
            p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter="driving", filter_guided=guided), p) / 10) for p in pairs])
    assert auc10(True) >= auc10(False) + 2.0


def test_adaptive_filter_stays_on_until_its_prior_has_had_a_chance():
    # E, generic scene at inlier ratio 0.3 (seed 22), uniform base, E_photo: the first two batches examine 96 base
    # samples with a model known and none is all-inlier, where the prior gain (4x p_r = 1.2e-3) expects one in
    # ~200. The filter stays on and finds its hits (under 1,000 samples examined in all); switched off there, the
    # run went on unfiltered to ~8,700 samples.
    p = synthetic.make_pair(kind="generic", n=1000, inlier_ratio=0.3, noise_px=0.7, seed=22)
    r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter="photo")
    assert r.success and r.reason == "converged", r.reason
    assert r.stats["filter_batches"] >= 3 and r.stats["iterations"] < 1000, r.stats
    assert pose_err(r, p) < 2.0


def test_f_batches_keep_their_first_size_where_scores_dominate():
    # F's 7-point samples cost less than the 40 scores each examined one comes with (~1.3 us against ~6 us), so
    # the adaptive batches keep one size instead of doubling (a doubled last batch was mostly scored
    # for nothing). At inlier ratio 0.4, clear of the scarce regime (no model yet, or a termination count over
    # 10 x max_iterations: there the rate doubles instead). The rule compares measured costs, so a run whose
    # samples pay a preempted core can read them the other way: most of six pairs must show it.
    # Once the batches' cost is measured they keep k = 32 of N = 1,280 (kScoreBoundKeep: the last batch's
    # unexamined tail is the waste); the first batch, sized on the cost priors and the warm-up's cold samples,
    # may be the general first size (64 of 2,560). A run that ends within its first batch shows neither (some
    # pairs stop after a few filtered samples): the first six pairs that drew
    # two batches or more are judged.
    constant = judged = 0
    for seed in range(16):
        p = synthetic.make_pair(kind="driving", n=800, inlier_ratio=0.4, noise_px=0.5, seed=seed)
        # without the prior: with it these runs end within their first batch
        st = nefsac.estimate_fundamental(p.x1, p.x2, sampler="uniform", filter="driving", filter_prior=False).stats
        b = st["filter_batches"]
        if b < 2:
            continue
        judged += 1
        constant += st["samples_scored"] <= 2560 + 1280 * (b - 1) and st["samples_filtered"] <= 64 + 32 * (b - 1)
        if judged == 6:
            break
    assert judged == 6 and constant >= 4, (judged, constant)


def test_marginal_runs_probe_with_small_unguided_batches():
    # F on synthetic photo scenes at inlier ratio 0.7, uniform base (the switch-on pays the correspondence prior):
    # the warm-up finds a model, so the first switch-on waits for min_iterations (50), and where the filter then
    # switches on, the best model's count is within max_iterations (the unfiltered run would end within its
    # budget): the first two batches are cheap probes, unguided, at rate 8 (kMarginalRate: at most 8 x 64 scored
    # each), without the prior or its cascade (the network scores every sample). A run that goes on past them gets
    # the prior-guided batches. E, whose switch-on costs only its feature cache, keeps its rule: no probes.
    probes = past = 0
    for seed in range(12):
        p = synthetic.make_pair(kind="photo", n=1000, inlier_ratio=0.7, noise_px=0.7, seed=seed)
        r = nefsac.estimate_fundamental(p.x1, p.x2, image_size1=p.image_size1, image_size2=p.image_size2,
                                        sampler="uniform", filter="photo")
        st = r.stats
        assert r.success
        if st["filter_batches"] == 0:
            continue
        assert st["iterations"] - st["samples_filtered"] >= 50, (seed, st)  # unfiltered until then
        if st["filter_batches"] <= 2:
            probes += 1
            assert st["filter_guided_batches"] == 0 and st["samples_network"] == st["samples_scored"], st
            assert st["samples_scored"] <= 8 * 64 * st["filter_batches"], (seed, st)
        else:
            past += 1
            assert 1 <= st["filter_guided_batches"] <= st["filter_batches"] - 2, (seed, st)
    assert probes >= 3 and past >= 1, (probes, past)
    # Without the prior the switch-on is cheap (the feature cache) and F keeps the regular batches.
    p = synthetic.make_pair(kind="photo", n=1000, inlier_ratio=0.6, noise_px=0.7, seed=1)
    st = nefsac.estimate_fundamental(p.x1, p.x2, image_size1=p.image_size1, image_size2=p.image_size2,
                                     sampler="uniform", filter="photo", filter_prior=False).stats
    assert st["filter_batches"] >= 1 and st["samples_scored"] > 8 * 64 * st["filter_batches"], st
    for seed in range(6):
        p = synthetic.make_pair(kind="photo", n=1000, inlier_ratio=0.7, noise_px=0.7, seed=seed)
        st = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter="photo").stats
        assert st["filter_batches"] == 0 or st["samples_scored"] > 8 * 64, (seed, st)  # E: rate 40


def test_f_guides_only_once_a_model_is_known():
    # F guides its batches beyond scarcity, but not before a model: on this synthetic generic pair at inlier ratio
    # 0.3 (seed 13, F_photo then, an off-domain scene) the guided half's votes went astray and halved the base samples
    # that could find a model: none within the budget. Guided from the first model on, the run finds it as the
    # unguided one does, and E (guided while scarce only) does not guide at 0.3 beyond its model-less first batch,
    # which the correspondence prior guides (filter_prior; without it, none). The pair is judged at an SPRT start of
    # 0.1: at 0.05 the bad models of its long model-less start take twice the points to reject, and within the
    # budget the run ends on a wrong model, guided or not.
    p = synthetic.make_pair(kind="generic", n=1000, inlier_ratio=0.3, noise_px=0.7, seed=13)
    r = nefsac.estimate_fundamental(p.x1, p.x2, image_size1=p.image_size1, image_size2=p.image_size2,
                                    sampler="uniform", filter="photo", sprt_epsilon=0.1)
    assert r.success and r.num_inliers >= 0.8 * p.inliers.sum(), (r.reason, r.num_inliers)  # ~86% within 1 px
    e = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter="photo", filter_prior=False)
    assert e.success and e.stats["filter_guided_batches"] == 0, e.stats
    e = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter="photo")
    assert e.success and e.stats["filter_guided_batches"] <= 1 and e.stats["filter_batches"] >= 2, e.stats


def test_termination_judges_every_filtered_sample_against_the_best_model():
    # p_f, the rate of all-inlier samples among the examined filtered ones, is counted against the current best
    # model over all of them (as eps of the RANSAC count is the best model's inlier fraction over all points),
    # re-counted at each new best: the samples examined before the model was found, the one that found it
    # included, count too.
    # stats["filter_hits"] is that count. A run stopped after its single, filtered sample: that sample found the
    # model, so it is a hit (unless LO moved the model off one of its points); it used to be a miss, always.
    singles = 0
    for p in hard_pairs(8, ratio=0.3):
        r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter="driving",
                                      filter_mode="fixed", filter_batch=400, filter_keep=1, max_iterations=1,
                                      min_iterations=0)
        assert r.stats["samples_filtered"] == 1 and r.stats["filter_hits"] in (0.0, 1.0), r.stats
        singles += r.success and r.stats["filter_hits"] == 1.0
        # Full runs (fixed mode: every sample filtered): a converged run's count meets the confidence.
        f = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter="driving",
                                      filter_mode="fixed")
        k, h = f.stats["samples_filtered"], f.stats["filter_hits"]
        assert f.success and 0 < h <= k, f.stats
        if f.reason == "converged":
            assert k * np.log1p(-min(h / k, 1 - 1e-12)) <= np.log(1 - 0.999) + 1e-9, (k, h)
    assert singles >= 3, singles


def test_sprt_starts_below_the_inlier_ratio_of_good_models():
    # SPRT's epsilon only grows (to the best model's inlier ratio), so its start must not exceed the inlier ratio of
    # the models to keep. At a nominal inlier ratio of 0.1 with 0.7 px noise under a 1 px threshold, a good model
    # holds ~8.7% of the points (a noisy minimal sample's fewer): the old start of 0.1 rejected good models'
    # verifications, and some filtered runs ended without a model. Seeded, 24 photo pairs, uniform base, the shipped
    # E_photo_fast in fixed mode (N = 10,000, k = 500, max_iterations examined samples), the end stage at the
    # threshold (refine_noise_sigmas=0): 16 solved to 5 degrees at the default 0.05, 15 at 0.1 (the 32/32/32 student
    # E_photo_w32, not shipped, reads 17 vs 14).
    pairs = [synthetic.make_pair(kind="photo", n=1000, inlier_ratio=0.1, noise_px=0.7, seed=400 + s) for s in range(24)]

    def solved(eps):
        return sum(pose_err(nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter="E_photo_fast",
                                                      filter_mode="fixed", sprt_epsilon=eps, refine_noise_sigmas=0.0),
                             p) < 5.0 for p in pairs)
    assert nefsac.RansacOptions().sprt_epsilon == 0.05
    assert solved(0.05) >= solved(0.1) + 1


def _run_keys(r):
    s = r.stats
    model = r.E if hasattr(r, "E") else r.F
    return (model.tobytes(), r.inliers.tobytes(), s["iterations"], s["models_evaluated"], s["samples_scored"],
            s["filter_batches"], s["samples_filtered"], s["points_verified"])


@pytest.mark.parametrize("problem", ["E", "F"])
def test_counted_filter_costs_repeat_bit_for_bit_across_threads(problem):
    # filter_costs='counted' (the default): the adaptive rule and its budget weigh counted work, not the clock, so
    # the same seed takes the same path however loaded the machine is; three threads load it here.
    pairs = [synthetic.make_pair(kind="driving", n=600, inlier_ratio=0.3, noise_px=0.7, seed=40 + s) for s in range(6)]
    kw = dict(sampler="uniform", filter="driving", filter_mode="adaptive")
    if problem == "E":
        args = [(p.x1, p.x2, p.K1, p.K2) for p in pairs]
        single = [nefsac.estimate_essential(*a, **kw) for a in args]
        batch = nefsac.estimate_essential_batch(args, threads=3, **kw)
    else:
        args = [(p.x1, p.x2) for p in pairs]
        single = [nefsac.estimate_fundamental(p.x1, p.x2, image_size1=p.image_size1, image_size2=p.image_size2, **kw)
                  for p in pairs]
        batch = nefsac.estimate_fundamental_batch([(p.x1, p.x2, None, p.image_size1, p.image_size2) for p in pairs],
                                                  threads=3, **kw)
    assert sum(r.stats["samples_scored"] > 0 for r in single) >= 4  # the filter ran: the rule decided something
    for a, b in zip(single, batch):
        assert _run_keys(a) == _run_keys(b)


def test_measured_filter_costs_follow_the_clock():
    # A budget-bound run (max_iterations spent as cost): counted, its length is a function of the seed; measured,
    # of the clock, so repeated runs stop at different samples. (Without the prior cascade, which makes measured
    # runs cheaper still. A measured run in a fast phase of the machine may converge within the budget: the clock
    # decides that too.)
    p = synthetic.make_pair(kind="driving", n=600, inlier_ratio=0.12, noise_px=0.7, seed=5)
    run = lambda costs: nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter="driving",
                                                  filter_costs=costs, max_iterations=400, seed=3, filter_cascade=1.0)
    counted = [run("counted") for _ in range(4)]
    assert all(r.reason == "max_iterations" and r.stats["samples_scored"] > 0 for r in counted)
    assert len({_run_keys(r) for r in counted}) == 1
    measured = [run("measured") for _ in range(4)]
    # Measured runs follow the clock: on a loaded or a fast machine one may also converge within the budget, so only
    # the spread of their lengths is asserted, not how they end.
    assert all(r.reason in ("max_iterations", "converged") for r in measured)
    assert len({r.stats["iterations"] for r in measured + counted[:1]}) >= 2
