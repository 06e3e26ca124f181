"""Hostile inputs (issue 4, "Hardening"): every bad input raises a ValueError naming the argument and what is
wrong; odd but valid input (views, byte orders, degeneracies, a million points) works. Complements
tests/test_api.py (the basic bad-input table), tests/test_filter.py (weight-file errors) and
tests/test_data_loaders.py (the cache through match_sift)."""
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

import nefsac
from nefsac import _core, synthetic
from nefsac.filter import ARRAY_KEYS, SampleFilter, save_weights

FAST = dict(max_iterations=40, min_iterations=0)


@pytest.fixture(scope="module")
def pair():
    return synthetic.make_pair(kind="generic", n=120, inlier_ratio=0.7, noise_px=0.5, seed=3)


_P = object()  # "the pair's own K"


def run(problem, x1, x2, p, batch=False, K1=_P, K2=_P, quality=None, **kw):
    """One estimate of `problem` ("E" or "F"), single or as a one-pair batch."""
    kw = {**FAST, **kw}
    K1 = p.K1 if K1 is _P else K1
    K2 = p.K2 if K2 is _P else K2
    if problem == "E":
        if batch:
            item = (x1, x2, K1, K2) if quality is None else (x1, x2, K1, K2, quality)
            return nefsac.estimate_essential_batch([item], threads=1, **kw)[0]
        return nefsac.estimate_essential(x1, x2, K1, K2, quality=quality, **kw)
    if batch:
        item = (x1, x2) if quality is None else (x1, x2, quality)
        return nefsac.estimate_fundamental_batch([item], threads=1, **kw)[0]
    return nefsac.estimate_fundamental(x1, x2, quality=quality, **kw)


def same(a, b):
    assert a.success == b.success and a.reason == b.reason
    assert np.array_equal(a.F, b.F) and np.array_equal(a.inliers, b.inliers) and a.cost == b.cost
    assert a.stats["iterations"] == b.stats["iterations"]


def well_formed(r, n):
    assert isinstance(r.success, bool) and r.inliers.shape == (n,) and r.inliers.dtype == bool
    assert r.num_inliers == r.inliers.sum()
    if r.success:
        assert np.all(np.isfinite(r.F))


MODES = [("E", False), ("F", False), ("E", True), ("F", True)]
mode_ids = ["E", "F", "E_batch", "F_batch"]


# ------------------------------------------------------------------------------------------------ shapes, dtypes
@pytest.mark.parametrize("problem, batch", MODES, ids=mode_ids)
@pytest.mark.parametrize("arg", ["x1", "x2"])
@pytest.mark.parametrize("bad, match", [
    (lambda x: x[:, :1], r"must have shape \(n, 2\), got \(120, 1\)"),
    (lambda x: np.c_[x, x[:, :1]], r"must have shape \(n, 2\), got \(120, 3\)"),
    (lambda x: x.ravel(), r"must have shape \(n, 2\), got \(240,\)"),
    (lambda x: x[None], r"must have shape \(n, 2\), got \(1, 120, 2\)"),
    (lambda x: x.T.copy(), r"must have shape \(n, 2\), got \(2, 120\)"),
    (lambda x: np.float64(3.0), r"must have shape \(n, 2\), got \(\)"),
    (lambda x: x.astype(np.int64), "integer dtype int64"),
    (lambda x: x.astype(np.int32), "integer dtype int32"),
    (lambda x: x.astype(np.uint16), "integer dtype uint16"),
    (lambda x: x.astype(np.float16), "must be float64 or float32, got float16"),
    (lambda x: x.astype(np.longdouble), "must be float64 or float32, got float128"),
    (lambda x: x.astype(object), "got dtype object"),
    (lambda x: x.astype(np.complex128), "got dtype complex128"),
    (lambda x: x.astype(bool), "got dtype bool"),
    (lambda x: x.astype(str), "got dtype <U"),
    (lambda x: None, "is required"),
    (lambda x: [[1.0, 2.0], [3.0]], "must be an .n, 2. array"),
])
def test_points_bad_shape_or_dtype(pair, problem, batch, arg, bad, match):
    args = {"x1": pair.x1, "x2": pair.x2}
    args[arg] = bad(args[arg])
    if isinstance(args[arg], np.ndarray) and args[arg].dtype == np.longdouble and np.longdouble().itemsize == 8:
        pytest.skip("longdouble is float64 on this platform")
    with pytest.raises(ValueError, match=(rf"pairs\[0\]: {arg} " if batch else rf"^{arg} ") + ".*" + match):
        run(problem, args["x1"], args["x2"], pair, batch=batch)


@pytest.mark.parametrize("problem, batch", MODES, ids=mode_ids)
def test_views_and_byte_orders_give_the_contiguous_result(pair, problem, batch):
    x1, x2, q = pair.x1, pair.x2, pair.quality
    ref = run(problem, x1.copy(), x2.copy(), pair, batch=batch, quality=q.copy())
    wide = np.zeros((len(x1), 6))
    wide[:, 1:5:3] = x2  # a column-strided view
    variants = [
        (np.asfortranarray(x1), wide[:, 1:5:3], q),
        (x1[::-1].copy()[::-1], x2[::-1].copy()[::-1], q[::-1].copy()[::-1]),  # negative strides, same values
        (np.repeat(x1, 2, axis=0)[::2], x2, np.repeat(q, 3)[::3]),             # row-strided
        (x1.astype(">f8"), x2.astype(">f8"), q.astype(">f8")),                  # big-endian
        (x1.tolist(), x2.tolist(), q.tolist()),                                 # nested lists
    ]
    assert variants[1][0].strides[0] < 0 and not variants[0][1].flags.c_contiguous
    for a, b, qq in variants:
        same(run(problem, a, b, pair, batch=batch, quality=qq), ref)
    if problem == "E":  # K as views too
        K1v = np.asfortranarray(pair.K1)
        K2v = pair.K2[::-1, ::-1].copy()[::-1, ::-1]
        same(run(problem, x1, x2, pair, batch=batch, quality=q, K1=K1v, K2=K2v), ref)
    # float32 input is accepted (values rounded to float32, so not the same result) and well formed
    well_formed(run(problem, x1.astype(np.float32), x2.astype(np.float32), pair, batch=batch), len(x1))


# ------------------------------------------------------------------------------------------------ sizes
@pytest.mark.parametrize("problem, batch", MODES, ids=mode_ids)
def test_empty_and_below_minimal(pair, problem, batch):
    m = 5 if problem == "E" else 7
    for n in (0, 1, m - 1):
        with pytest.raises(ValueError, match=rf"x1 has {n} correspondences, fewer than a minimal sample \({m}\)"):
            run(problem, pair.x1[:n], pair.x2[:n], pair, batch=batch)
    with pytest.raises(ValueError, match=r"x1 must have shape \(n, 2\), got \(0,\)"):
        run(problem, np.zeros(0), np.zeros(0), pair, batch=batch)
    if problem == "F":  # 7 points always fit a 7-point model: F needs one more to verify it
        with pytest.raises(ValueError, match=r"x1 has 7 correspondences: F needs at least 8"):
            run(problem, pair.x1[:7], pair.x2[:7], pair, batch=batch)
    # the fewest points accepted: runs (a model may or may not be found), well formed
    need = 5 if problem == "E" else 8
    well_formed(run(problem, pair.x1[:need], pair.x2[:need], pair, batch=batch), need)


@pytest.mark.parametrize("problem, batch", MODES, ids=mode_ids)
def test_mismatched_lengths(pair, problem, batch):
    with pytest.raises(ValueError, match="x1 and x2 must have the same length, got 120 and 119"):
        run(problem, pair.x1, pair.x2[:-1], pair, batch=batch)
    with pytest.raises(ValueError, match="x1 and x2 must have the same length, got 119 and 120"):
        run(problem, pair.x1[1:], pair.x2, pair, batch=batch)


def _fast_scene(n, seed=0, inlier_ratio=0.6):
    """A large scene without nefsac.synthetic's visibility loop (vectorized; a million points in < 1 s)."""
    rng = np.random.default_rng(seed)
    K = synthetic.KITTI_K
    R = synthetic.rotation_about_axis([0.1, 1.0, 0.05], 0.05)
    t = np.array([0.1, 0.02, 1.0])
    X = np.c_[rng.uniform(-8, 8, n), rng.uniform(-2, 2, n), rng.uniform(5, 40, n)]
    x1 = X @ K.T
    x1 = x1[:, :2] / x1[:, 2:]
    Y = (X @ R.T + t) @ K.T
    x2 = Y[:, :2] / Y[:, 2:]
    x1 += rng.normal(0, 0.5, x1.shape)
    x2 += rng.normal(0, 0.5, x2.shape)
    out = rng.random(n) > inlier_ratio
    x2[out] = rng.uniform([0, 0], [1226, 370], (out.sum(), 2))
    return x1, x2, K, rng.random(n)


@pytest.mark.parametrize("problem", ["E", "F"])
def test_a_million_points(problem):
    n = 10**6
    x1, x2, K, q = _fast_scene(n)
    t0 = time.perf_counter()
    if problem == "E":
        r = nefsac.estimate_essential(x1, x2, K, K, quality=q, max_iterations=25, min_iterations=0)
    else:
        r = nefsac.estimate_fundamental(x1, x2, quality=q, max_iterations=25, min_iterations=0)
    elapsed = time.perf_counter() - t0
    assert r.success, r
    well_formed(r, n)
    assert r.num_inliers > 0.4 * n
    assert r.stats["iterations"] <= 25
    assert elapsed < 120.0, elapsed  # seconds on a single, possibly shared, core: 2-10 s measured



@pytest.mark.parametrize("problem", ["E", "F"])
def test_a_million_points_peak_memory(problem):
    """Peak RSS of a fresh process estimating on 10^6 correspondences with the default pipeline (its plain and
    filtered stages: the run has no time to converge) stays under 240 MB (the bench's child); the plain estimator's
    share is 100 MB, the filtered stage's per-correspondence inputs add about 20 MB."""
    import importlib.util  # noqa: PLC0415
    path = Path(__file__).resolve().parents[1] / "bench" / "bench_scale.py"
    spec = importlib.util.spec_from_file_location("bench_scale", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    row = mod.run_one(problem, 10**6, 20, 1, pythonpath=os.environ.get("PYTHONPATH"))  # as this process imports
    assert row["success"]
    assert row["peak_mb"] < mod.LIMIT_MB, row
    # the estimator's own share, net of the interpreter and the input arrays: about 120 bytes per point
    assert row["peak_mb"] - row["data_mb"] < 150.0, row

# ------------------------------------------------------------------------------------------------ NaN, inf
@pytest.mark.parametrize("problem, batch", MODES, ids=mode_ids)
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("where", [(0, 0), (119, 1), (57, 0)])
def test_non_finite_points(pair, problem, batch, value, where):
    for arg in ("x1", "x2"):
        args = {"x1": pair.x1.copy(), "x2": pair.x2.copy()}
        args[arg][where] = value
        with pytest.raises(ValueError, match=f"{arg} contains NaN or inf"):
            run(problem, args["x1"], args["x2"], pair, batch=batch)
        # float32 too
        with pytest.raises(ValueError, match=f"{arg} contains NaN or inf"):
            run(problem, args["x1"].astype(np.float32), args["x2"].astype(np.float32), pair, batch=batch)


@pytest.mark.parametrize("problem, batch", MODES, ids=mode_ids)
@pytest.mark.parametrize("bad, match", [
    (lambda q: np.r_[np.nan, q[1:]], "quality contains NaN or inf"),
    (lambda q: np.r_[q[:-1], np.inf], "quality contains NaN or inf"),
    (lambda q: q[:-1], r"quality must have shape \(120,\) \(one value per correspondence\), got \(119,\)"),
    (lambda q: np.r_[q, 0.5], r"quality must have shape \(120,\).*got \(121,\)"),
    (lambda q: q[:, None], r"quality must have shape \(120,\).*got \(120, 1\)"),
    (lambda q: np.float64(0.5), r"quality must have shape \(120,\).*got \(\)"),
    (lambda q: q.astype(np.complex128), "quality must be a real array.*complex128"),
    (lambda q: q.astype(object), "quality must be a real array.*object"),
    (lambda q: q.astype(str), "quality must be a real array"),
])
def test_bad_quality(pair, problem, batch, bad, match):
    with pytest.raises(ValueError, match=(r"pairs\[0\]: " if batch else "^") + match):
        run(problem, pair.x1, pair.x2, pair, batch=batch, quality=bad(pair.quality))


@pytest.mark.parametrize("batch", [False, True])
@pytest.mark.parametrize("arg", ["K1", "K2"])
@pytest.mark.parametrize("bad, match", [
    (lambda K: np.where(np.eye(3) > 0, np.nan, K), "contains NaN or inf"),
    (lambda K: np.r_[K[:2], [[0, 0, np.inf]]], "contains NaN or inf"),
    (lambda K: np.zeros((3, 3)), "is singular"),
    (lambda K: np.ones((3, 3)), "is singular"),                        # rank 1
    (lambda K: np.r_[K[:2], [[0, 0, 0.0]]], "is singular"),            # K[2, 2] = 0
    (lambda K: np.c_[K[:, :1], K[:, :1], K[:, 2:]], "is singular"),    # two equal columns
    (lambda K: np.diag([1e-14, 1e-14, 1.0]), "is singular"),           # condition number 1e14
    (lambda K: K[:2, :2], r"must have shape \(3, 3\), got \(2, 2\)"),
    (lambda K: K.ravel(), r"must have shape \(3, 3\), got \(9,\)"),
    (lambda K: K.astype(np.complex128), "must be a real"),
    (lambda K: K.astype(object), "must be a real"),
    (lambda K: None, "is required"),
    (lambda K: "K", "must be a real"),
])
def test_bad_intrinsics(pair, batch, arg, bad, match):
    Ks = {"K1": pair.K1, "K2": pair.K2}
    Ks[arg] = bad(Ks[arg])
    with pytest.raises(ValueError, match=(r"pairs\[0\]: " if batch else "^") + arg + " " + match):
        run("E", pair.x1, pair.x2, pair, batch=batch, K1=Ks["K1"], K2=Ks["K2"])


def test_intrinsics_of_other_real_dtypes_work(pair):
    ref = run("E", pair.x1, pair.x2, pair)
    Ki = np.round(pair.K1).astype(np.int64)
    r = run("E", pair.x1, pair.x2, pair, K1=Ki, K2=Ki)  # an integer K is a valid camera matrix
    well_formed(r, 120)
    same(run("E", pair.x1, pair.x2, pair, K1=pair.K1.astype(np.float32).astype(np.float64),
             K2=pair.K2.astype(np.float32).astype(np.float64)),
         run("E", pair.x1, pair.x2, pair, K1=pair.K1.astype(np.float32), K2=pair.K2.astype(np.float32)))
    assert ref.success


# ------------------------------------------------------------------------------------------------ degeneracies
@pytest.mark.parametrize("problem, batch", MODES, ids=mode_ids)
def test_coincident_duplicate_collinear_and_no_motion(pair, problem, batch):
    n = 80
    K = pair.K1
    same_pt = np.tile([[300.0, 200.0]], (n, 1))
    r = run(problem, same_pt, same_pt + 5.0, pair, batch=batch)
    assert not r.success and r.reason == "degenerate_input"
    well_formed(r, n)
    # duplicates: each correspondence 4 times (a valid scene, just repeated)
    d1, d2 = np.repeat(pair.x1[:30], 4, axis=0), np.repeat(pair.x2[:30], 4, axis=0)
    well_formed(run(problem, d1, d2, pair, batch=batch), 120)
    # all points on a line in both images
    s = np.linspace(0, 1, n)
    line1 = np.c_[50 + 500 * s, 40 + 300 * s]
    line2 = np.c_[60 + 480 * s, 30 + 310 * s]
    r = run(problem, line1, line2, pair, batch=batch)
    assert not r.success and r.reason == "degenerate_input"
    # a line in one image only
    r = run(problem, line1, pair.x2[:n], pair, batch=batch)
    assert not r.success and r.reason in ("degenerate_input", "no_model")
    # zero motion: x2 == x1 (F: every skew-symmetric matrix fits, the 7-point samples give no usable model)
    r = run(problem, pair.x1, pair.x1.copy(), pair, batch=batch)
    assert not r.success and r.reason in ("no_motion", "degenerate_input", "no_model"), r.reason
    # synthetic no_motion is t = 0 with a rotation: E flags it (the rotation alone explains the points)
    p = synthetic.make_pair(kind="generic", n=100, inlier_ratio=1.0, seed=2, degenerate="no_motion")
    r = run(problem, p.x1, p.x2, p, batch=batch)
    well_formed(r, 100)
    if problem == "E":
        assert not r.success and r.reason == "no_motion", r.reason
    # synthetic degeneracies
    for deg in ("coincident", "collinear"):
        p = synthetic.make_pair(kind="generic", n=100, inlier_ratio=1.0, seed=2, degenerate=deg)
        r = run(problem, p.x1, p.x2, p, batch=batch)
        well_formed(r, 100)
        assert not r.success, (deg, r)
        assert r.reason in ("degenerate_input", "no_model", "no_motion"), (deg, r.reason)
    del K


def test_all_points_on_a_plane():
    p = synthetic.make_pair(kind="generic", n=200, inlier_ratio=1.0, noise_px=0.3, seed=5, degenerate="planar")
    # E is defined for a planar scene (the 5-point solver handles it)
    r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, max_iterations=200)
    assert r.success, r
    from nefsac.eval.metrics import rotation_error_deg
    assert rotation_error_deg(r.R, p.R) < 2.0
    # F is not (a one-parameter family fits a plane): any answer, but well formed, and DEGENSAC notices
    r = nefsac.estimate_fundamental(p.x1, p.x2, max_iterations=200)
    well_formed(r, 200)
    assert r.stats["degenerate_samples"] > 0


def test_extreme_but_finite_coordinates(pair):
    for scale in (1e-300, 1e-12, 1e9, 1e150, 1e300):
        for problem in ("E", "F"):
            r = run(problem, pair.x1 * scale, pair.x2 * scale, pair)
            well_formed(r, 120)
    big = pair.x1.copy()
    big[0] = 1e308
    for problem in ("E", "F"):
        well_formed(run(problem, big, pair.x2, pair), 120)


# ------------------------------------------------------------------------------------------------ options
BAD_OPTIONS = [
    ("threshold", -1.0, "threshold must be > 0"), ("threshold", 0, "threshold must be > 0"),
    ("threshold", float("inf"), "threshold must be finite"), ("threshold", "1", "threshold must be a number"),
    ("threshold", None, "threshold must be a number"), ("threshold", True, "threshold must be a number"),
    ("threshold", 1e300, r"threshold must be < 1e\+300"),
    ("confidence", 1.0, "confidence must be < 1"), ("confidence", -0.5, "confidence must be > 0"),
    ("confidence", float("nan"), "confidence must be finite"),
    ("min_iterations", -1, "min_iterations must be >= 0"), ("min_iterations", 1.5, "min_iterations must be an integer"),
    ("max_iterations", 0, "max_iterations must be >= 1"), ("max_iterations", 2**63, r"max_iterations must be <= "),
    ("max_iterations", "10", "max_iterations must be an integer"),
    ("seed", -1, "seed must be >= 0"), ("seed", 2**64, r"seed must be < 2\*\*64"), ("seed", 0.5, "seed must be an integer"),
    ("sampler", "random", "sampler must be one of"), ("sampler", None, "sampler must be one of"),
    ("sampler", ["uniform"], "sampler must be one of"),
    ("score", "lmeds", "score must be one of"),
    ("sprt", 1, "sprt must be a bool"), ("sprt", "yes", "sprt must be a bool"),
    ("local_optimization", "gc-ransac", "local_optimization must be one of"),
    ("lo_iterations", -1, "lo_iterations must be >= 0"), ("lo_iterations", 2**40, "lo_iterations must be <= 2147483647"),
    ("lo_sample_size", -3, "lo_sample_size must be >= 0"), ("lo_sample_size", 2**31, "lo_sample_size must be <= "),
    ("lo_irls_iterations", -1, "lo_irls_iterations must be >= 0"),
    ("lo_rounds", 0, "lo_rounds must be >= 1"),
    ("final_lo_rounds", -1, "final_lo_rounds must be >= 0"),
    ("final_lo_iterations", -1, "final_lo_iterations must be >= 0"),
    ("lo_threshold_multiplier", 0.5, "lo_threshold_multiplier must be >= 1"),
    ("final_refinement", "no", "final_refinement must be a bool"),
    ("refine_iterations", -1, "refine_iterations must be >= 0"), ("refine_iterations", 2**31, "refine_iterations must be <="),
    ("refine_noise_sigmas", -0.5, "refine_noise_sigmas must be >= 0"), ("refine_noise_sigmas", float("nan"), "refine_noise_sigmas must be finite"),
    ("refine_noise_sigmas", "2", "refine_noise_sigmas must be a number"),
    ("degensac", None, "degensac must be a bool"),
    ("prosac_growth_max_samples", 0, "prosac_growth_max_samples must be >= 1"),
    ("prosac_growth_max_samples", 2**31, "prosac_growth_max_samples must be <="),
    ("sprt_delta", 0.0, "sprt_delta must be > 0"), ("sprt_delta", 1.0, "sprt_delta must be < 1"),
    ("sprt_epsilon", 1.5, "sprt_epsilon must be < 1"), ("sprt_time_model", 0.0, "sprt_time_model must be > 0"),
    ("sprt_time_model", float("-inf"), "sprt_time_model must be finite"),
    ("filter_batch", 0, "filter_batch must be >= 1"), ("filter_batch", 2**31, "filter_batch must be <="),
    ("filter_keep", 0, "filter_keep must be >= 1"), ("filter_keep", 10**6, "filter_keep must be <= filter_batch"),
    ("filter_mode", "always", "filter_mode must be one of"),
    ("filter_guided", "yes", "filter_guided must be a bool"),
    ("filter_costs", "clock", "filter_costs must be one of"),
    ("filter", 3, "filter must be None, 'auto', a model name, a path or a nefsac.SampleFilter"),
    ("filter_prior", 3, r"prior \(filter_prior\) must be True, False, None, a path or a nefsac.CorrespondencePrior"),
]


@pytest.mark.parametrize("problem, batch", MODES, ids=mode_ids)
@pytest.mark.parametrize("name, value, match", BAD_OPTIONS, ids=[f"{n}={v!r}"[:40] for n, v, _ in BAD_OPTIONS])
def test_every_option_out_of_range(pair, problem, batch, name, value, match):
    with pytest.raises(ValueError, match=match):
        run(problem, pair.x1, pair.x2, pair, batch=batch, **{name: value})
    # the same through RansacOptions and through an options dict
    with pytest.raises(ValueError, match=match):
        nefsac.RansacOptions(**{name: value})
    with pytest.raises(ValueError, match=match):
        kw = {**FAST, name: value}
        if problem == "E":
            nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2, options=kw)
        else:
            nefsac.estimate_fundamental(pair.x1, pair.x2, options=kw)


@pytest.mark.parametrize("problem, batch", MODES, ids=mode_ids)
def test_unknown_option_keys(pair, problem, batch):
    for key in ("thresh", "Threshold", "max_iter", "", "filter_batch "):
        with pytest.raises(ValueError, match="unknown option"):
            run(problem, pair.x1, pair.x2, pair, batch=batch, **{key: 1})
    with pytest.raises(ValueError, match="unknown option"):
        nefsac.estimate_fundamental(pair.x1, pair.x2, options={"bogus": 1})
    with pytest.raises(ValueError, match="keys must be option names"):
        nefsac.estimate_fundamental(pair.x1, pair.x2, options={3: 1})
    with pytest.raises(ValueError, match="options must be"):
        nefsac.estimate_fundamental(pair.x1, pair.x2, options=[("threshold", 1.0)])
    # the native layer rejects unknown keys and bad values by itself too
    with pytest.raises(ValueError, match="unknown option 'bogus'"):
        _core.estimate_fundamental(pair.x1, pair.x2, None, {"bogus": 1})
    with pytest.raises(ValueError, match="options.sampler: unknown value"):
        _core.estimate_fundamental(pair.x1, pair.x2, None, {"sampler": "nope"})
    with pytest.raises(ValueError, match="options.threshold"):
        _core.estimate_fundamental(pair.x1, pair.x2, None, {"threshold": -1.0})
    # ... and values of the wrong type or range (were std::bad_cast RuntimeErrors, or silently truncated)
    for opts, match in [({"lo_iterations": 2**40}, "options.lo_iterations: out of range"),
                        ({"filter_batch": 2**31}, "options.filter_batch: out of range"),
                        ({"max_iterations": 2**63}, "options.max_iterations: expected an integer"),
                        ({"threshold": "x"}, "options.threshold: expected a number"),
                        ({"sprt": "yes"}, "options.sprt: expected a bool"),
                        ({"seed": -1}, "options.seed: expected an integer")]:
        with pytest.raises(ValueError, match=match):
            _core.estimate_fundamental(pair.x1, pair.x2, None, opts)


def test_numpy_scalars_are_valid_option_values(pair):
    ref = run("E", pair.x1, pair.x2, pair, threshold=1.5, max_iterations=30, sprt=False, seed=4)
    r = run("E", pair.x1, pair.x2, pair, threshold=np.float32(1.5), max_iterations=np.int64(30),
            sprt=np.bool_(False), seed=np.uint64(4))
    same(r, ref)
    assert nefsac.RansacOptions(threshold=np.float32(2.0)).threshold == 2.0


# ------------------------------------------------------------------------------------------------ batches
@pytest.mark.parametrize("problem", ["E", "F"])
def test_batch_containers(pair, problem):
    fn = nefsac.estimate_essential_batch if problem == "E" else nefsac.estimate_fundamental_batch
    good = (pair.x1, pair.x2, pair.K1, pair.K2) if problem == "E" else (pair.x1, pair.x2)
    for bad, match in [(None, "pairs must be an iterable"), (3, "pairs must be an iterable"),
                       ("pairs", "pairs must be an iterable"), (np.zeros((2, 2)), "pairs must be an iterable"),
                       ([good, 3], r"pairs\[1\] must be a tuple"), ([None], r"pairs\[0\] must be a tuple"),
                       ([good, "ab"], r"pairs\[1\] must be a tuple"), ([good, (pair.x1,)], r"pairs\[1\] must be \(")]:
        with pytest.raises(ValueError, match=match):
            fn(bad, **FAST)
    assert fn([], **FAST) == []
    assert len(fn(iter([good, list(good)]), threads=2, **FAST)) == 2  # any iterable of sequences
    for threads in (-1, 1.5, "2", True):
        with pytest.raises(ValueError, match="threads must be a non-negative integer"):
            fn([good], threads=threads, **FAST)
    same(fn([good], threads=2**40, **FAST)[0], fn([good], threads=1, **FAST)[0])  # absurd counts are capped
    if problem == "F":
        for size, match in [((0, 10), "must be positive"), ((2**40, 10), "must be at most"),
                            (("a", 3), r"must be \(width, height\)"), ((float("nan"), 3), r"must be \(width, height\)"),
                            ((1, 2, 3), r"must be \(width, height\)")]:
            with pytest.raises(ValueError, match=r"pairs\[0\]: image_size1 " + match):
                fn([(pair.x1, pair.x2, None, size, (640, 480))], **FAST)
            with pytest.raises(ValueError, match="image_size2 " + match):
                nefsac.estimate_fundamental(pair.x1, pair.x2, image_size2=size, **FAST)


def test_batch_error_names_the_pair(pair):
    good = (pair.x1, pair.x2, pair.K1, pair.K2)
    bad_x = pair.x1.copy()
    bad_x[4, 1] = np.nan
    with pytest.raises(ValueError, match=r"pairs\[2\]: x1 contains NaN or inf"):
        nefsac.estimate_essential_batch([good, good, (bad_x, pair.x2, pair.K1, pair.K2)], **FAST)
    with pytest.raises(ValueError, match=r"pairs\[1\]: K2 is singular"):
        nefsac.estimate_essential_batch([good, (pair.x1, pair.x2, pair.K1, np.zeros((3, 3)))], **FAST)
    with pytest.raises(ValueError, match=r"pairs\[0\]: quality must have shape"):
        nefsac.estimate_fundamental_batch([(pair.x1, pair.x2, pair.quality[:3])], **FAST)


# ------------------------------------------------------------------------------------------------ weight files
def _small_arrays(seed=0, w1=4, w2=8, wh=4):
    rng = np.random.default_rng(seed)
    shapes = {"aggr_weights": (3,), "mlp1.layers.0.weight": (w1, 4), "mlp1.layers.0.bias": (w1,),
              "mlp1.layers.1.weight": (w1, w1), "mlp1.layers.1.bias": (w1,),
              "mlp2.layers.0.weight": (w2, 2 * w1), "mlp2.layers.0.bias": (w2,),
              "mlp2.layers.1.weight": (w2, w2), "mlp2.layers.1.bias": (w2,),
              "mlp_fin.layers.0.weight": (wh, w2), "mlp_fin.layers.0.bias": (wh,),
              "mlp_fin.layers.1.weight": (3, wh), "mlp_fin.layers.1.bias": (3,)}
    return {k: (rng.standard_normal(s) * 0.5).astype(np.float32) for k, s in shapes.items()}


def _npz(path, arrays, meta):
    payload = dict(arrays)
    if meta is not None:
        payload["__meta__"] = np.array(meta if isinstance(meta, str) else json.dumps(meta))
    with open(path, "wb") as f:
        np.savez(f, **payload)
    return path


def test_weight_files_fail_at_load_with_a_clear_error(tmp_path):
    arrays = _small_arrays()
    good = save_weights(tmp_path / "good", arrays, {"problem": "E"})
    assert SampleFilter.load(good).problem == "E"
    data = good.read_bytes()
    # truncated anywhere (not only in the middle)
    for cut in (0, 1, 4, 22, 30, len(data) // 3, len(data) - 23, len(data) - 1):
        p = tmp_path / f"cut{cut}.npz"
        p.write_bytes(data[:cut])
        with pytest.raises(ValueError, match=f"cut{cut}.npz: cannot read"):
            SampleFilter.load(p)
    # damaged bytes: a flipped compression-method field (was NotImplementedError), CRC, header bytes
    for off in (8, 9, 14, 30, 40, len(data) - 30, len(data) - 12):
        b = bytearray(data)
        b[off] ^= 0x5A
        p = tmp_path / f"flip{off}.npz"
        p.write_bytes(bytes(b))
        try:
            f = SampleFilter.load(p)
        except ValueError as e:
            assert f"flip{off}.npz" in str(e)
        else:  # a flip in a byte nobody reads: the file still loads and scores
            assert f.score(np.zeros((1, 5, 4))).shape == (1,)
    # a bare .npy under an .npz name (was TypeError from the context manager)
    p = tmp_path / "bare.npz"
    with open(p, "wb") as f:
        np.save(f, np.zeros(3))
    with pytest.raises(ValueError, match="bare.npz: cannot read.*not an .npz"):
        SampleFilter.load(p)
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(ValueError, match="empty.npz: cannot read"):
        SampleFilter.load(tmp_path / "empty.npz")
    # wrong versions, bad meta types (were AttributeError / TypeError)
    for meta, match in [({"format_version": 2, "problem": "E"}, "unsupported format_version 2"),
                        ({"format_version": 0, "problem": "E"}, "unsupported format_version 0"),
                        ({"format_version": "1", "problem": "E"}, "unsupported format_version '1'"),
                        ({"problem": ["E"]}, "'problem' must be 'E' or 'F'"),
                        ({"problem": None}, "'problem' must be 'E' or 'F'"),
                        ({"problem": "E", "widths": 5}, "widths must be an object"),
                        ({"problem": "E", "widths": [4, 8, 4]}, "widths must be an object"),
                        ({"problem": "E", "widths": {"width1": None, "width2": 8, "width_head": 4}}, "widths"),
                        ({"problem": "E", "widths": {"width1": "4", "width2": 8, "width_head": 4}}, "widths"),
                        ({"problem": "E", "sample_size": 7}, "sample_size 7 does not match"),
                        ({"problem": "F", "input_normalization": "pixels"}, "input_normalization must be one of"),
                        ("[1, 2]", "__meta__ must be a JSON object"), ("5", "__meta__ must be a JSON object"),
                        ("{", "__meta__ is not valid JSON")]:
        p = _npz(tmp_path / "meta.npz", arrays, meta)
        with pytest.raises(ValueError, match=match):
            SampleFilter.load(p)
        if not isinstance(meta, str):
            with pytest.raises(ValueError, match=match if "format_version" in match or "JSON" in match
                               else match.split(" ")[0].strip("'")):
                SampleFilter(arrays, meta)
    # wrong shapes of every kind, NaN / inf weights, non-numeric weights
    for key in ("aggr_weights", "mlp1.layers.0.weight", "mlp2.layers.0.weight", "mlp_fin.layers.1.bias"):
        for shape in [(), (0,), arrays[key].shape + (1,), tuple(s + 1 for s in arrays[key].shape)]:
            bad = dict(arrays, **{key: np.zeros(shape, np.float32)})
            with pytest.raises(ValueError, match="shape|cannot infer"):
                SampleFilter.load(_npz(tmp_path / "shape.npz", bad, {"problem": "E"}))
        for value in (np.nan, np.inf, -np.inf):
            bad = dict(arrays)
            bad[key] = bad[key].copy().reshape(-1)
            bad[key][-1] = value
            bad[key] = bad[key].reshape(arrays[key].shape)
            with pytest.raises(ValueError, match=f"{key}.*non-finite"):
                SampleFilter.load(_npz(tmp_path / "nan.npz", bad, {"problem": "E"}))
        bad = dict(arrays, **{key: arrays[key].astype(np.complex64)})
        with pytest.raises(ValueError, match="non-numeric dtype complex64"):
            SampleFilter.load(_npz(tmp_path / "cplx.npz", bad, {"problem": "E"}))
    # a float64 weight beyond float32's range is non-finite after the conversion
    bad = dict(arrays, aggr_weights=np.array([1e39, 1.0, 1.0]))
    with pytest.raises(ValueError, match="aggr_weights.*non-finite"):
        SampleFilter.load(_npz(tmp_path / "big.npz", bad, {"problem": "E"}))
    # directory, missing path, missing file named through the estimator options
    with pytest.raises(ValueError, match="is a directory"):
        SampleFilter.load(tmp_path)
    with pytest.raises(FileNotFoundError, match="no such model file"):
        SampleFilter.load(tmp_path / "nope" / "x.npz")
    p = synthetic.make_pair(kind="generic", n=60, seed=1)
    with pytest.raises(FileNotFoundError, match="x.npz"):
        nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, filter=str(tmp_path / "nope" / "x.npz"))
    with pytest.raises(ValueError, match="filter is a model for E, not for F"):
        nefsac.estimate_fundamental(p.x1, p.x2, filter=SampleFilter.load(good))


def test_filter_scores_hostile_samples():
    f = SampleFilter(_small_arrays(), {"problem": "F"})
    x = np.random.default_rng(0).uniform(-1, 1, (16, 7, 4))
    ref = f.score(x.astype(np.float32))
    np.testing.assert_array_equal(f.score(x[::-1].copy()[::-1]), ref)         # negative strides
    np.testing.assert_array_equal(f.score(np.asfortranarray(x)), ref)         # Fortran order
    np.testing.assert_array_equal(f.score(x.astype(">f8")), ref)              # big-endian
    assert f.score(np.zeros((0, 7, 4))).shape == (0,)
    for bad, match in [(x.astype(np.complex64), "numeric"), (x.astype(object), "numeric"), (x > 0, "numeric"),
                       (x[:, :5], r"\(B, 7, 4\)"), (x[..., :3], r"\(B, 7, 4\)"), (x[0], r"\(B, 7, 4\)"),
                       (np.where(x > 0.9, np.nan, x), "non-finite"), (x * 1e39, "non-finite")]:
        with pytest.raises(ValueError, match=match):
            f.score(bad)
    with pytest.raises(ValueError):
        f.score([[1.0, 2.0], [3.0]])


# ------------------------------------------------------------------------------------------------ cache
def test_corrupt_cache_files_are_rebuilt(tmp_path):
    from nefsac.data.cache import MatchCache
    cache = MatchCache(tmp_path / "c")
    calls = []

    def compute():
        calls.append(1)
        return {"x1": np.arange(6.0).reshape(3, 2), "x2": np.ones((3, 2))}

    key = MatchCache.make_key(image="a", settings={"n": 1})
    first = cache.get_or_compute(key, compute, required=("x1", "x2"))
    path = cache.path(key)
    assert path.is_file() and len(calls) == 1
    good = path.read_bytes()
    corruptions = {
        "garbage": b"garbage",
        "empty": b"",
        "truncated": good[: len(good) // 2],
        "flipped": bytes(b ^ 0x33 if 30 <= i < 60 else b for i, b in enumerate(good)),
    }
    for name, blob in corruptions.items():
        path.write_bytes(blob)
        got = cache.get_or_compute(key, compute, required=("x1", "x2"))
        np.testing.assert_array_equal(got["x1"], first["x1"])
        assert path.is_file() and path.read_bytes() != blob, name
    # valid npz without the required arrays, or a pickled object array: rebuilt as well
    with open(path, "wb") as f:
        np.savez(f, other=np.zeros(2))
    assert set(cache.get_or_compute(key, compute, required=("x1", "x2"))) == {"x1", "x2"}
    with open(path, "wb") as f:
        np.savez(f, x1=np.array([{"a": 1}], dtype=object), x2=np.zeros(2))
    np.testing.assert_array_equal(cache.get_or_compute(key, compute, required=("x1", "x2"))["x1"], first["x1"])
    assert cache.rebuilt == len(corruptions) + 2 and len(calls) == 1 + len(corruptions) + 2
    # and a clean read afterwards is a hit
    hits = cache.hits
    cache.get_or_compute(key, compute, required=("x1", "x2"))
    assert cache.hits == hits + 1


# ------------------------------------------------------------------------------------------------ loaders
KITTI_P = "7.07e+02 0 6.01e+02 0 0 7.07e+02 1.83e+02 0 0 0 1 0"


def _kitti(tmp_path, frames=3, poses=3, calib=None):
    seq = tmp_path / "seq"
    (seq / "image_0").mkdir(parents=True)
    png = bytes.fromhex("89504e470d0a1a0a0000000d49484452") + (64).to_bytes(4, "big") + (48).to_bytes(4, "big")
    for i in range(frames):
        (seq / "image_0" / f"{i:06d}.png").write_bytes(png + bytes(20))
    (seq / "calib.txt").write_text(calib if calib is not None else f"P0: {KITTI_P}\nP1: {KITTI_P}\n")
    (seq / "poses.txt").write_text("\n".join("1 0 0 0 0 1 0 0 0 0 1 %d" % i for i in range(poses)))
    return seq


def test_kitti_loader_errors_name_the_file(tmp_path):
    from nefsac.data.kitti import KittiSequence, load_kitti_pairs
    seq = _kitti(tmp_path / "ok")
    assert len(list(load_kitti_pairs(seq, sequence=None))) == 2
    with pytest.raises(FileNotFoundError, match="calib.txt"):
        s = _kitti(tmp_path / "nocalib")
        (s / "calib.txt").unlink()
        KittiSequence(s)
    with pytest.raises(FileNotFoundError, match="image_0"):
        s = _kitti(tmp_path / "noimg")
        for f in (s / "image_0").iterdir():
            f.unlink()
        (s / "image_0").rmdir()
        KittiSequence(s)
    for name, calib in [("garbage", "P0: a b c\n"), ("short", "P0: 1 2 3\n"), ("nolabel", "P2: " + KITTI_P),
                        ("binary", "\x00\x01\x02 xx")]:
        s = _kitti(tmp_path / name, calib=calib)
        with pytest.raises(ValueError, match=r"calib\.txt"):
            KittiSequence(s)
    s = _kitti(tmp_path / "shortpose", frames=5, poses=3)
    with pytest.raises(ValueError, match=r"poses\.txt: 3 poses for 5 images"):
        KittiSequence(s)
    s = _kitti(tmp_path / "badpose")
    (s / "poses.txt").write_text("1 2 3\nfoo bar\n")
    with pytest.raises(ValueError, match=r"poses\.txt"):
        KittiSequence(s)
    s = _kitti(tmp_path / "emptypose")
    (s / "poses.txt").write_text("")
    with pytest.raises(ValueError, match=r"poses\.txt"):
        KittiSequence(s)


def test_tum_and_matching_errors_name_the_file(tmp_path):
    from nefsac.data.tum import read_groundtruth
    gt = tmp_path / "groundtruth.txt"
    gt.write_text("# header\n1.0 0 0 0 0 0 0 1\n2.0 0 0 zero 0 0 0 1\n")
    with pytest.raises(ValueError, match="groundtruth.txt"):
        read_groundtruth(gt)
    gt.write_text("1.0 0 0 0 0 0 1\n")
    with pytest.raises(ValueError, match="groundtruth.txt: expected 8 numbers"):
        read_groundtruth(gt)
    gt.write_text("# only comments\n")
    with pytest.raises(ValueError, match="groundtruth.txt: no ground-truth poses"):
        read_groundtruth(gt)
    pytest.importorskip("cv2")
    from nefsac.data.matching import match_sift
    with pytest.raises(OSError, match="absent.png"):
        match_sift(tmp_path / "absent.png", tmp_path / "absent2.png")
