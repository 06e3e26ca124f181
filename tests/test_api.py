"""The estimation API: accuracy on synthetic scenes, masks, determinism, threads, bad input, degeneracy."""
import threading

import numpy as np
import pytest

import nefsac
from nefsac import synthetic
from nefsac.eval.metrics import rotation_error_deg, translation_error_deg


def sampson_px(F, x1, x2):
    h1 = np.c_[x1, np.ones(len(x1))]
    h2 = np.c_[x2, np.ones(len(x2))]
    Fx1 = h1 @ F.T
    Ftx2 = h2 @ F
    num = np.sum(h2 * Fx1, axis=1)
    den = Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2 + Ftx2[:, 0] ** 2 + Ftx2[:, 1] ** 2
    return np.abs(num) / np.sqrt(den)


def depths(R, t, K1, K2, x1, x2):
    """Midpoint triangulation depths (lambda1, lambda2) of each correspondence under the pose (R, t)."""
    a = (R @ (np.linalg.inv(K1) @ np.c_[x1, np.ones(len(x1))].T)).T
    b = (np.linalg.inv(K2) @ np.c_[x2, np.ones(len(x2))].T).T
    aa, bb, ab = np.sum(a * a, 1), np.sum(b * b, 1), np.sum(a * b, 1)
    at, bt = a @ t, b @ t
    det = np.sum(np.cross(a, b) ** 2, 1)
    return (ab * bt - bb * at) / det, (aa * bt - ab * at) / det


def assert_essential_mask(r, x1, x2, K1, K2, thr=1.0):
    """E's mask: the points within thr px (Sampson) that lie in front of both cameras of (R, t), or whose rays
    part by less than 4 x the threshold (as an angle: their depths' signs are not judged)."""
    near = sampson_px(r.F, x1, x2) < thr
    l1, l2 = depths(r.R, r.t, K1, K2, x1, x2)
    a = (r.R @ (np.linalg.inv(K1) @ np.c_[x1, np.ones(len(x1))].T)).T
    b = (np.linalg.inv(K2) @ np.c_[x2, np.ones(len(x2))].T).T
    sin = np.linalg.norm(np.cross(a, b), axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    cond = 0.25 * (1 / K1[0, 0] + 1 / K1[1, 1] + 1 / K2[0, 0] + 1 / K2[1, 1])
    low = sin <= 4.0 * thr * cond
    front = ((l1 > 0) & (l2 > 0)) | low
    ambiguous = np.minimum(np.abs(l1), np.abs(l2)) < 1e-9 * np.maximum(np.abs(l1), np.abs(l2)).clip(1.0)
    ambiguous |= np.abs(sin - 4.0 * thr * cond) < 1e-9
    assert not np.any(r.inliers & ~near)
    assert np.array_equal((r.inliers == (near & front)) | ambiguous, np.ones(len(x1), bool))


@pytest.mark.parametrize("kind", ["generic", "driving", "photo"])
@pytest.mark.parametrize("ratio", [0.2, 0.5, 0.8])
def test_essential_recovers_pose(kind, ratio):
    errs = []
    for seed in range(3):
        p = synthetic.make_pair(kind=kind, n=600, inlier_ratio=ratio, noise_px=0.5, seed=seed)
        r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality)
        assert r.success, r
        errs.append(max(rotation_error_deg(r.R, p.R), translation_error_deg(r.t, p.t)))
        assert abs(np.linalg.norm(r.t) - 1) < 1e-9
        assert np.allclose(r.R @ r.R.T, np.eye(3), atol=1e-9) and np.linalg.det(r.R) > 0
        # the mask is the full mask against the returned model: within the threshold and in front of both cameras
        assert r.inliers.dtype == bool and r.inliers.shape == (600,)
        assert_essential_mask(r, p.x1, p.x2, p.K1, p.K2)
        assert r.num_inliers == r.inliers.sum()
        # E and F are consistent
        F = np.linalg.inv(p.K2).T @ r.E @ np.linalg.inv(p.K1)
        assert np.allclose(F / np.linalg.norm(F) * np.sign(F[2, 2] * r.F[2, 2]), r.F, atol=1e-6)
        # recall of the true inliers
        assert (r.inliers & p.inliers).sum() >= 0.6 * p.inliers.sum()
    assert np.median(errs) < 2.0, errs


def test_small_motions_are_not_read_as_no_motion():
    # Baseline 0.05 at depths 3-15: the rotation fitted to the inliers leaves 1.5-2.3 px (the noise alone leaves
    # 0.74-0.98 px under pure rotation, test_degenerate_inputs_fail_with_reason). At twice the threshold, 3 of
    # these 4 pairs read no motion (as 12 of TUM fr2/desk's 54 did); the translation is still found.
    good = 0
    for seed in range(4):
        p = synthetic.make_pair(kind="generic", n=400, inlier_ratio=0.8, noise_px=0.5, seed=seed, baseline=0.05)
        r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2)
        assert r.success, (seed, r.reason)
        good += translation_error_deg(r.t, p.t) < 5.0
    assert good >= 3


def test_essential_inliers_lie_in_front_of_both_cameras():
    # Forward motion: random outliers that fall within the epipolar band pull the epipole; about half of them
    # lie behind a camera, and E scores those as outliers (as PoseLib does). Seeded: 16 of the 49 outliers
    # within 1 px of the returned models are inliers (Sampson alone: all 49).
    out_in, out_near = 0, 0
    for seed in range(8):
        p = synthetic.make_pair(kind="driving", n=1000, inlier_ratio=0.3, noise_px=0.7, seed=seed)
        r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform")
        assert r.success
        assert_essential_mask(r, p.x1, p.x2, p.K1, p.K2)
        near = sampson_px(r.F, p.x1, p.x2) < 1.0
        assert (near & ~r.inliers).sum() > 0  # the check removed some points
        out_in += (r.inliers & ~p.inliers).sum()
        out_near += (near & ~p.inliers).sum()
    assert out_in < 0.5 * out_near, (out_in, out_near)


def test_fundamental_inliers_keep_the_oriented_constraint():
    # F's counterpart of E's cheirality: the oriented epipolar constraint per point (Chum, Werner, Matas 2004)
    # removes the band outliers on the wrong side (weaker: a point behind both cameras passes). Seeded: 37 of
    # the 62 outliers within 1 px of the returned models are inliers (Sampson alone: all 62).
    out_in, out_near, excluding = 0, 0, 0
    for seed in range(8):
        p = synthetic.make_pair(kind="driving", n=1000, inlier_ratio=0.3, noise_px=0.7, seed=seed)
        r = nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality)
        assert r.success
        assert_fundamental_mask(r, p.x1, p.x2)
        near = sampson_px(r.F, p.x1, p.x2) < 1.0
        excluding += (near & ~r.inliers).sum() > 0  # the check removed some point within 1 px
        out_in += (r.inliers & ~p.inliers).sum()
        out_near += (near & ~p.inliers).sum()
    assert excluding >= 6, excluding
    assert out_in < 0.75 * out_near, (out_in, out_near)


def assert_fundamental_mask(r, x1, x2, thr=1.0):
    """F's mask: the points within thr px (Sampson) whose (e' x x2) . (F x1) has the sign of most of them."""
    F = r.F
    near = sampson_px(F, x1, x2) < thr
    e = np.linalg.svd(F.T)[2][-1]  # left null vector: F^T e' = 0
    h1, h2 = np.c_[x1, np.ones(len(x1))], np.c_[x2, np.ones(len(x2))]
    o = np.sum(np.cross(e, h2) * (h1 @ F.T), axis=1)
    o *= np.sign(np.sum(np.sign(o[r.inliers])))
    ambiguous = np.abs(o) < 1e-5 * np.abs(o).max()  # points at the epipole: rounding decides
    assert not np.any(r.inliers & ~near)
    assert np.array_equal((r.inliers == (near & (o > 0))) | ambiguous, np.ones(len(x1), bool))


@pytest.mark.parametrize("kind", ["generic", "driving"])
def test_fundamental_recovers_geometry(kind):
    for seed in range(3):
        p = synthetic.make_pair(kind=kind, n=600, inlier_ratio=0.5, noise_px=0.5, seed=seed)
        r = nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality, image_size1=p.image_size1,
                                        image_size2=p.image_size2)
        assert r.success
        assert abs(np.linalg.svd(r.F, compute_uv=False)[2]) < 1e-9  # rank 2
        assert_fundamental_mask(r, p.x1, p.x2)
        # the true inliers fit the estimate
        assert np.median(sampson_px(r.F, p.x1[p.inliers], p.x2[p.inliers])) < 1.0
        assert (r.inliers & p.inliers).sum() >= 0.7 * p.inliers.sum()


def test_float32_and_any_memory_order():
    p = synthetic.make_pair(kind="driving", n=400, inlier_ratio=0.6, seed=1)
    r64 = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2)
    x1f = np.asfortranarray(p.x1)
    x2s = np.zeros((400, 4))
    x2s[:, ::2] = p.x2
    r = nefsac.estimate_essential(x1f, x2s[:, ::2], p.K1, p.K2)
    assert np.array_equal(r.E, r64.E)
    r32 = nefsac.estimate_essential(p.x1.astype(np.float32), p.x2.astype(np.float32), p.K1, p.K2)
    assert r32.success and rotation_error_deg(r32.R, p.R) < 1.0


def test_determinism_and_seed():
    p = synthetic.make_pair(kind="generic", n=500, inlier_ratio=0.3, seed=2)
    a = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform")
    b = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform")
    assert np.array_equal(a.E, b.E) and np.array_equal(a.inliers, b.inliers)
    assert a.stats["iterations"] == b.stats["iterations"]
    c = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", seed=123)
    assert not np.array_equal(a.E, c.E) or a.stats["iterations"] != c.stats["iterations"]


def test_batch_is_independent_of_thread_count():
    pairs = []
    for s in range(12):
        p = synthetic.make_pair(kind="driving", n=300, inlier_ratio=0.4, seed=s)
        pairs.append((p.x1, p.x2, p.K1, p.K2, p.quality))
    one = nefsac.estimate_essential_batch(pairs, threads=1)
    two = nefsac.estimate_essential_batch(pairs, threads=2)
    four = nefsac.estimate_essential_batch(pairs, threads=4)
    single = [nefsac.estimate_essential(*q[:4], quality=q[4]) for q in pairs]
    for a, b, c, d in zip(one, two, four, single):
        assert np.array_equal(a.E, b.E) and np.array_equal(a.E, c.E) and np.array_equal(a.E, d.E)
        assert np.array_equal(a.inliers, c.inliers)
    fp = [(q[0], q[1], q[4]) for q in pairs]
    f1 = nefsac.estimate_fundamental_batch(fp, threads=1)
    f2 = nefsac.estimate_fundamental_batch(fp, threads=3)
    for a, b in zip(f1, f2):
        assert np.array_equal(a.F, b.F)


def test_python_threads_release_the_gil():
    p = synthetic.make_pair(kind="driving", n=2000, inlier_ratio=0.3, seed=5)
    ref = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform")
    out = [None] * 4

    def work(i):
        out[i] = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform")

    ts = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    [t.start() for t in ts]
    [t.join() for t in ts]
    for r in out:
        assert np.array_equal(r.E, ref.E)


def test_degenerate_inputs_fail_with_reason():
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    x = np.tile([[100.0, 200.0]], (50, 1))
    r = nefsac.estimate_essential(x, x + 3, K, K)
    assert not r.success and r.reason == "degenerate_input"
    t = np.linspace(0, 1, 50)
    line = np.c_[100 + 300 * t, 50 + 200 * t]
    r = nefsac.estimate_essential(line, line + np.c_[t, t * 2], K, K)
    assert not r.success and r.reason == "degenerate_input"
    r = nefsac.estimate_fundamental(line, line * 1.1)
    assert not r.success and r.reason == "degenerate_input"
    rng = np.random.default_rng(0)
    pts = rng.uniform([0, 0], [640, 480], size=(100, 2))
    r = nefsac.estimate_essential(pts, pts.copy(), K, K)
    assert not r.success and r.reason == "no_motion"
    # pure rotation (t = 0, R != I): no parallax, t undefined
    p = synthetic.make_pair(kind="generic", n=300, inlier_ratio=0.8, seed=2, degenerate="no_motion")
    assert not np.allclose(p.R, np.eye(3))
    r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2)
    assert not r.success and r.reason == "no_motion", r
    for deg in ("coincident", "collinear"):
        p = synthetic.make_pair(kind="generic", n=200, inlier_ratio=1.0, seed=1, degenerate=deg)
        r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2)
        assert not r.success and r.reason in ("degenerate_input", "no_model"), (deg, r.reason)


def test_too_few_inliers_no_model():
    rng = np.random.default_rng(3)
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    x1 = rng.uniform([0, 0], [640, 480], size=(6, 2))
    x2 = rng.uniform([0, 0], [640, 480], size=(6, 2))
    r = nefsac.estimate_essential(x1, x2, K, K)
    # 6 random matches: at most a minimal sample agrees with any model, which random matches always support
    assert r.success is False and r.reason in ("no_model", "not_significant"), r
    if r.reason == "not_significant":
        assert r.stats["log10_nfa"] >= 0.0


GOOD = dict(n=50)


def _ok_pair():
    p = synthetic.make_pair(kind="generic", n=50, inlier_ratio=0.8, seed=0)
    return p


@pytest.mark.parametrize("bad, match", [
    (dict(x1=np.zeros((50, 3))), "x1 must have shape"),
    (dict(x2=np.zeros((50,))), "x2 must have shape"),
    (dict(x1=np.zeros((50, 2), dtype=np.int64)), "x1 must be float"),
    (dict(x1=np.zeros((50, 2), dtype=np.complex128)), "x1 must be a real"),
    (dict(x1=np.zeros((50, 2), dtype=object)), "x1 must be a real"),
    (dict(x1=np.zeros((50, 2), dtype=np.float16)), "x1 must be float64 or float32"),
    (dict(x2=np.zeros((49, 2))), "same length"),
    (dict(x1=np.zeros((4, 2)), x2=np.zeros((4, 2))), "fewer than a minimal sample"),
    (dict(x1=np.zeros((0, 2)), x2=np.zeros((0, 2))), "fewer than a minimal sample"),
    (dict(nan_x1=True), "x1 contains NaN"),
    (dict(inf_x2=True), "x2 contains NaN or inf"),
    (dict(K1=np.zeros((3, 3))), "K1 is singular"),
    (dict(K2=np.eye(2)), r"K2 must have shape \(3, 3\)"),
    (dict(K1=np.full((3, 3), np.nan)), "K1 contains NaN"),
    (dict(quality=np.ones(10)), "quality must have shape"),
    (dict(quality=np.full(50, np.nan)), "quality contains NaN"),
    (dict(threshold=0.0), "threshold must be >"),
    (dict(threshold=-1.0), "threshold must be >"),
    (dict(threshold=float("nan")), "threshold must be finite"),
    (dict(confidence=1.0), "confidence must be <"),
    (dict(confidence=0.0), "confidence must be >"),
    (dict(max_iterations=0), "max_iterations must be >="),
    (dict(min_iterations=20000), "min_iterations must be <="),
    (dict(sampler="random"), "sampler must be one of"),
    (dict(score="ransac"), "score must be one of"),
    (dict(local_optimization="gc"), "local_optimization must be one of"),
    (dict(filter_keep=20000), "filter_keep must be <="),
    (dict(sprt="yes"), "sprt must be a bool"),
    (dict(thresh=1.0), "unknown option"),
])
def test_bad_input_raises_value_error_naming_the_argument(bad, match):
    p = _ok_pair()
    args = dict(x1=p.x1.copy(), x2=p.x2.copy(), K1=p.K1, K2=p.K2)
    over = {}
    for k, v in bad.items():
        if k in args:
            args[k] = v
        elif k == "nan_x1":
            args["x1"][3, 1] = np.nan
        elif k == "inf_x2":
            args["x2"][7, 0] = np.inf
        else:
            over[k] = v
    with pytest.raises(ValueError, match=match):
        nefsac.estimate_essential(args["x1"], args["x2"], args["K1"], args["K2"], **over)


def test_fundamental_bad_input():
    p = _ok_pair()
    with pytest.raises(ValueError, match="fewer than a minimal sample"):
        nefsac.estimate_fundamental(p.x1[:6], p.x2[:6])
    with pytest.raises(ValueError, match="image_size1"):
        nefsac.estimate_fundamental(p.x1, p.x2, image_size1=(0, 10))
    with pytest.raises(ValueError, match="image_size2"):
        nefsac.estimate_fundamental(p.x1, p.x2, image_size2="big")
    with pytest.raises(ValueError, match="options must be"):
        nefsac.estimate_fundamental(p.x1, p.x2, options=3)
    with pytest.raises(ValueError, match=r"pairs\[1\]"):
        nefsac.estimate_fundamental_batch([(p.x1, p.x2), (p.x1[:3], p.x2[:3])])
    with pytest.raises(ValueError, match="threads"):
        nefsac.estimate_fundamental_batch([(p.x1, p.x2)], threads=-1)


def test_options_typed_strict_and_documented():
    o = nefsac.RansacOptions(threshold=2.0, score="magsac++")
    assert o.threshold == 2.0 and o.score == "magsac++"
    assert "threshold=2.0" in repr(o)
    d = o.to_dict()
    assert d["threshold"] == 2.0 and set(d) >= {"confidence", "sampler", "sprt", "degensac", "seed"}
    assert nefsac.RansacOptions(**d) == o
    with pytest.raises(ValueError, match="unknown option"):
        o.replace(bogus=1)
    with pytest.raises(ValueError, match="unknown option"):
        o.bogus = 3
    with pytest.raises(TypeError):
        nefsac.RansacOptions(2.0)
    assert "pixels" in nefsac.RansacOptions.__doc__
    p = _ok_pair()
    r1 = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, options=o)
    r2 = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, threshold=2.0, score="magsac++")
    assert np.array_equal(r1.E, r2.E)


# Every option changes behaviour: (option, alternative value, problem).
OPTION_CHANGES = [
    ("threshold", 2.5, "E"), ("confidence", 0.5, "E"), ("min_iterations", 400, "E"), ("max_iterations", 7, "E"),
    ("seed", 99, "E"), ("sampler", "uniform", "E"), ("score", "magsac++", "E"), ("sprt", False, "E"),
    ("local_optimization", "none", "E"), ("local_optimization", "lo", "E"), ("lo_iterations", 0, "E"),
    ("lo_sample_size", 9, "E"), ("lo_irls_iterations", 0, "E"), ("lo_rounds", 8, "E"), ("lo_threshold_multiplier", 1.0, "E"),
    ("final_lo_rounds", 0, "E"), ("final_lo_iterations", 60, "E"),
    ("final_refinement", False, "E"), ("refine_iterations", 1, "E"), ("refine_threshold_multiplier", 1.0, "E"), ("refine_noise_sigmas", 1.0, "F"),
    ("refine_noise_sigmas", 1.0, "E"), ("prosac_growth_max_samples", 50, "E"),
    ("sprt_delta", 0.45, "E"), ("sprt_epsilon", 0.6, "E"), ("sprt_time_model", 5.0, "E"),
    ("degensac", False, "F"), ("filter", None, "E"), ("filter", None, "F"),
]


def _signature(r):
    s = r.stats
    return (r.F.round(12).tobytes(), r.num_inliers, s["iterations"], s["models_evaluated"], s["sprt_rejections"],
            s["lo_runs"], s["degenerate_samples"], s["models_rejected"])


@pytest.mark.parametrize("name, value, problem", OPTION_CHANGES)
def test_every_option_changes_behaviour(name, value, problem):
    if problem == "E":
        p = synthetic.make_pair(kind="driving", n=800, inlier_ratio=0.35, noise_px=0.8, seed=11)
        run = lambda **kw: nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, **kw)
    else:
        p = synthetic.make_pair(kind="generic", n=800, inlier_ratio=0.5, noise_px=0.5, seed=4, planar_fraction=0.8)
        run = lambda **kw: nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality, **kw)
    base = {"min_iterations": 0} if name not in ("min_iterations",) else {}
    if name in ("sampler", "prosac_growth_max_samples"):  # PROSAC's options: the plain estimator, where it is the
        base["filter"] = None                              # default sampler (a filter makes it 'uniform')
    if name == "max_iterations":
        base["sampler"] = "uniform"
    if name == "final_lo_rounds":  # on this pair PROSAC's model is already polished
        base["sampler"] = "uniform"
    if name == "prosac_growth_max_samples":  # T_N only matters once PROSAC has run for a while
        q = np.random.default_rng(0).uniform(size=len(p.x1))
        run = lambda **kw: nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=q, **kw)
    if name == "sprt_delta":  # the initial delta weighs on the tests until it is re-estimated
        p = synthetic.make_pair(kind="driving", n=800, inlier_ratio=0.6, noise_px=0.8, seed=11)
        run = lambda **kw: nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, **kw)
        base.update(sampler="uniform", sprt_epsilon=0.5)
    assert _signature(run(**base)) != _signature(run(**{**base, name: value}))


def test_final_polish_lowers_forward_motion_errors():
    """The final polish (final_lo_rounds) on forward motion at inlier ratio 0.3: the sampling loop is the same
    (the polish runs after it), the final models are closer to the truth. Seeds 0-39 of the benchmark
    generator: AUC@10 PROSAC 92.4 -> 94.3, uniform 93.5 -> 94.0; mean max(R, t) error with PROSAC (the plain
    estimator, filter=None) 0.76 -> 0.57 degrees: it must fall by 15%."""
    err = {0: [], 4: []}
    for seed in range(40):
        p = synthetic.make_pair(kind="driving", n=1000, inlier_ratio=0.3, noise_px=0.7, seed=seed)
        its = set()
        for rounds in err:
            r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, final_lo_rounds=rounds,
                                          filter=None)
            assert r.success
            err[rounds].append(max(rotation_error_deg(r.R, p.R), translation_error_deg(r.t, p.t)))
            its.add((r.stats["iterations"], r.stats["models_evaluated"]))
        assert len(its) == 1  # the same sampling loop
    off, on = np.mean(err[0]), np.mean(err[4])
    assert on < 0.85 * off, (off, on)


def test_refinement_runs_at_the_inliers_noise():
    """refine_noise_sigmas: with 0.25 px of noise under a 2 px threshold the polish and the final refinement run
    at ~2.5 x 0.25 px (stats['refine_threshold']) and the poses come out closer to the truth than at the
    threshold; the returned mask stays the threshold's (it is recomputed from F here); the sampling loop is the
    same. Measured on these 16 pairs: mean max(R, t) error 0.251 -> 0.135 degrees, end
    thresholds 0.54-0.72 px."""
    err = {0.0: [], 2.5: []}
    for seed in range(16):
        p = synthetic.make_pair(kind="generic", n=600, inlier_ratio=0.5, noise_px=0.25, seed=700 + seed)
        its = set()
        for k in err:
            r = nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality, threshold=2.0, refine_noise_sigmas=k)
            assert r.success
            its.add((r.stats["iterations"], r.stats["models_evaluated"], r.stats["lo_runs"]))
            if k == 0.0:
                assert r.stats["refine_threshold"] == 2.0
            else:
                assert 0.4 < r.stats["refine_threshold"] < 0.9, r.stats["refine_threshold"]
            d = sampson_px(r.F, p.x1, p.x2)
            inl = r.inliers.astype(bool)
            assert inl.sum() == r.num_inliers and np.all(d[inl] < 2.0)
            assert np.mean(d[~inl] < 2.0) < 0.01  # all but the orientation check's rejects lie beyond 2 px
            R, t, *_ = r.relative_pose(p.K1, p.K2)
            err[k].append(max(rotation_error_deg(R, p.R), translation_error_deg(t, p.t)))
        assert len(its) == 1
    off, on = np.mean(err[0.0]), np.mean(err[2.5])
    assert on < 0.75 * off, (off, on)


def test_refinement_keeps_the_threshold_where_the_noise_fills_it():
    """Noise that fills the band (0.8 px under 1 px) or the MAGSAC++ score: the end threshold is the threshold
    and the result is that of refine_noise_sigmas=0, bit for bit."""
    p = synthetic.make_pair(kind="driving", n=800, inlier_ratio=0.4, noise_px=0.8, seed=3)
    for kw in ({}, {"score": "magsac++"}):
        a = nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality, refine_noise_sigmas=0.0, **kw)
        b = nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality, **kw)
        assert b.stats["refine_threshold"] == 1.0
        assert np.array_equal(a.F, b.F) and np.array_equal(a.inliers, b.inliers)


def test_final_polish_needs_local_optimization():
    p = synthetic.make_pair(kind="driving", n=600, inlier_ratio=0.4, noise_px=0.7, seed=5)
    run = lambda **kw: nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality,
                                                 local_optimization="none", **kw)
    a, b = run(final_lo_rounds=0), run(final_lo_rounds=8)
    assert np.array_equal(a.E, b.E) and a.num_inliers == b.num_inliers


def test_cached_options_keep_strict_validation():
    """Keyword-only calls reuse validated options; the cache must not let an invalid value through."""
    p = _ok_pair()
    run = lambda **kw: nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, **kw)
    a = run(sprt=True, threshold=2.0)
    for _ in range(2):  # 1 == True and hash(1) == hash(True): the type keeps them apart
        with pytest.raises(ValueError, match="sprt must be a bool"):
            run(sprt=1, threshold=2.0)
    b = run(sprt=True, threshold=2.0)
    assert np.array_equal(a.E, b.E)
    with pytest.raises(ValueError, match="threshold"):
        run(threshold=float("nan"))


def test_intrinsics_condition_is_scale_free():
    p = _ok_pair()
    r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2)
    s = nefsac.estimate_essential(p.x1, p.x2, p.K1 * 1e200, p.K2 * 1e5)  # K up to scale: the same cameras
    assert s.success and np.allclose(np.abs(r.E), np.abs(s.E), atol=1e-9)
    from nefsac._api import _condition_3x3
    for K in (p.K1, p.K1 * 1e200, p.K1 * 1e-200, np.diag([1.0, 1e-6, 1.0])):
        assert np.isclose(_condition_3x3(K), np.linalg.cond(K / np.abs(K).max(), "fro"), rtol=1e-9)


def test_cached_options_do_not_keep_a_filter():
    """The cached keyword options are filter-free: a call with a filter must not leave it to the next call."""
    p = synthetic.make_pair(kind="driving", n=600, inlier_ratio=0.5, noise_px=0.5, seed=2)
    flt = nefsac.SampleFilter.load("driving", problem="E")
    run = lambda **kw: nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, filter_mode="fixed", **kw)
    assert run(filter=flt).stats["samples_scored"] > 0
    assert run(filter=None).stats["samples_scored"] == 0
    assert run(filter="driving").stats["samples_scored"] > 0
    # a filter given by name is part of the cache key, not kept either
    assert run(filter=None).stats["samples_scored"] == 0
    from nefsac._api import _resolve
    from nefsac.filter import load_cached
    assert _resolve(None, {}, "E", "photo", "driving")[1] is load_cached("driving", problem="E")._native
    assert _resolve(None, {}, "E", "photo", "photo")[1] is load_cached("photo", problem="E")._native
    assert _resolve(None, {}, "E", "photo", None)[1] is None
    # the default 'auto' resolves to the shipped model of the call's domain, not to a filter of an earlier call
    assert _resolve(None, {}, "E", "driving")[1] is load_cached("driving", problem="E")._native
    assert _resolve(None, {}, "E", "photo")[1] is load_cached("photo", problem="E")._native
    with pytest.raises(ValueError, match="filter must be None"):
        run(filter=3)


def test_parsed_native_options_match_the_dict():
    # The options cache hands the core a parsed _NativeOptions instead of the 29-key dict (parsing it cost ~24 us a
    # call): both must give the same estimate, and the parsed form must refuse what the dict path refuses.
    from nefsac import _core
    p = synthetic.make_pair(kind="generic", n=300, inlier_ratio=0.6, noise_px=0.5, seed=4)
    d = nefsac.RansacOptions(seed=3, sampler="uniform")._native()
    a = _core.estimate_fundamental(p.x1, p.x2, None, d, 0, 0, 0, 0, None)
    b = _core.estimate_fundamental(p.x1, p.x2, None, _core._NativeOptions(d), 0, 0, 0, 0, None)
    assert a["success"] and np.array_equal(a["model"], b["model"]) and np.array_equal(a["inliers"], b["inliers"])
    with pytest.raises(ValueError, match="unknown option"):
        _core._NativeOptions({**d, "bogus": 1})
    with pytest.raises(ValueError, match="sampler"):
        _core._NativeOptions({**d, "sampler": "nope"})


def test_a_transposed_camera_matrix_is_refused_by_every_entry_point():
    # Invertible, so only its last row tells it apart: a transposed K would give a wrong pose silently.
    from nefsac import synthetic
    p = synthetic.make_pair(kind="generic", n=100, inlier_ratio=0.8, seed=2)
    with pytest.raises(ValueError, match=r"K1 must have the last row \(0, 0, 1\)"):
        nefsac.estimate_essential(p.x1, p.x2, p.K1.T, p.K2)
    with pytest.raises(ValueError, match=r"K2 must have the last row"):
        nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2.T)


# ------------------------------------------------------------------------------------------------ input UX
def test_opencv_point_arrays_are_accepted():
    p = synthetic.make_pair(kind="driving", n=400, inlier_ratio=0.6, seed=31)
    c1, c2 = p.x1.reshape(-1, 1, 2), p.x2.reshape(-1, 1, 2).astype(np.float32)  # cv2's (n, 1, 2)
    ref, got = (nefsac.estimate_essential(p.x1, p.x2.astype(np.float32), p.K1, p.K2),
                nefsac.estimate_essential(c1, c2, p.K1, p.K2))
    np.testing.assert_array_equal(ref.E, got.E)
    np.testing.assert_array_equal(ref.inliers, got.inliers)
    refF, gotF = nefsac.estimate_fundamental(p.x1, p.x2.astype(np.float32)), nefsac.estimate_fundamental(c1, c2)
    np.testing.assert_array_equal(refF.F, gotF.F)
    assert gotF.relative_pose(p.K1, p.K2).R.shape == (3, 3)  # the kept points are (n, 2)
    (b,) = nefsac.estimate_essential_batch([(c1, c2, p.K1, p.K2)])
    np.testing.assert_array_equal(b.inliers, got.inliers)
    (bF,) = nefsac.estimate_fundamental_batch([(c1, c2)])
    np.testing.assert_array_equal(bF.F, nefsac.estimate_fundamental(p.x1, p.x2.astype(np.float32)).F)
    with pytest.raises(ValueError, match=r"x1 must have shape \(n, 2\), got \(400, 2, 1\) \(OpenCV's \(n, 1, 2\) is accepted too\)"):
        nefsac.estimate_essential(p.x1.reshape(-1, 2, 1), p.x2, p.K1, p.K2)


def test_options_and_quality_are_keyword_only_with_a_hint():
    p = synthetic.make_pair(kind="driving", n=200, inlier_ratio=0.6, seed=32)
    with pytest.raises(TypeError, match="F takes no intrinsics.*relative_pose"):
        nefsac.estimate_fundamental(p.x1, p.x2, p.K1, p.K2)
    with pytest.raises(TypeError, match="pass options and quality by keyword"):
        nefsac.estimate_fundamental(p.x1, p.x2, nefsac.RansacOptions())
    with pytest.raises(TypeError, match="pass options and quality by keyword"):
        nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, nefsac.RansacOptions())
    with pytest.raises(TypeError, match="options and threads by keyword"):
        nefsac.estimate_essential_batch([(p.x1, p.x2, p.K1, p.K2)], None, 1)
    with pytest.raises(TypeError, match="options and threads by keyword"):
        nefsac.estimate_fundamental_batch([(p.x1, p.x2)], nefsac.RansacOptions())
    r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, options=nefsac.RansacOptions(seed=3), quality=p.quality)
    assert r.success and r.message == ""


def test_normalized_coordinates_say_what_was_expected():
    p = synthetic.make_pair(kind="driving", n=500, inlier_ratio=0.6, seed=33)

    def normalized(x, K):
        return (np.c_[x, np.ones(len(x))] @ np.linalg.inv(K).T)[:, :2]

    n1, n2 = normalized(p.x1, p.K1), normalized(p.x2, p.K2)
    r = nefsac.estimate_essential(n1, n2, p.K1, p.K2)
    assert not r.success and r.reason == "degenerate_input"
    assert "normalized coordinates" in r.message and "K1 = K2 = I" in r.message and "message=" in repr(r)
    f = p.K1[0, 0]
    assert f"{1.0 / f:.2g}" in r.message
    ok = nefsac.estimate_essential(n1, n2, np.eye(3), np.eye(3), threshold=1.0 / f)  # what the message says
    assert ok.success and ok.message == ""
    assert max(rotation_error_deg(ok.R, p.R), translation_error_deg(ok.t, p.t)) < 2.0
    rF = nefsac.estimate_fundamental(n1, n2)
    assert not rF.success and rF.reason == "degenerate_input" and "F is estimated in pixels" in rF.message
    # genuinely degenerate pixels (all points coincident) keep the plain reason
    same = np.tile(p.x1[:1], (50, 1))
    d = nefsac.estimate_essential(same, same + 1.0, p.K1, p.K2)
    assert not d.success and d.message == ""


def test_a_preloaded_filter_is_reused_without_loading(monkeypatch):
    from nefsac import filter as filter_mod
    flt = nefsac.SampleFilter.load("driving", problem="E")  # load once ...
    p = synthetic.make_pair(kind="driving", n=400, inlier_ratio=0.3, seed=34)
    by_name = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter="driving")

    def no_load(*a, **k):
        raise AssertionError("the model was looked up again")

    monkeypatch.setattr(filter_mod, "load_cached", no_load)
    monkeypatch.setattr(filter_mod.SampleFilter, "load", no_load)
    for _ in range(2):  # ... and pass it on: no file is read or resolved per call
        r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter=flt)
        np.testing.assert_array_equal(r.E, by_name.E)
        assert r.stats["samples_scored"] == by_name.stats["samples_scored"] > 0
    with pytest.raises(AssertionError, match="looked up again"):
        nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, sampler="uniform", filter="photo")
