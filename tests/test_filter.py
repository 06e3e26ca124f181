"""nefsac.filter: native NeFSAC inference (parity with the authors' models), cached path, invariances, errors."""
import json
import os
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest

from nefsac import _core
from nefsac.filter import (ARRAY_KEYS, SampleFilter, available_models, load_weights, normalize_correspondences,
                           normalize_points, save_weights)

from conftest import REFERENCE_DIR as REF_DIR  # noqa: E402
REF_MODELS = ["E_kitti", "E_phototourism", "F_kitti", "F_phototourism"]
needs_ref = pytest.mark.skipif(not (REF_DIR / "nefsac_E_kitti.npz").is_file(),
                               reason=f"reference models not available in {REF_DIR}")


def random_arrays(seed=0, w1=32, w2=64, wh=32):
    rng = np.random.default_rng(seed)
    shapes = {
        "aggr_weights": (3,),
        "mlp1.layers.0.weight": (w1, 4), "mlp1.layers.0.bias": (w1,),
        "mlp1.layers.1.weight": (w1, w1), "mlp1.layers.1.bias": (w1,),
        "mlp2.layers.0.weight": (w2, 2 * w1), "mlp2.layers.0.bias": (w2,),
        "mlp2.layers.1.weight": (w2, w2), "mlp2.layers.1.bias": (w2,),
        "mlp_fin.layers.0.weight": (wh, w2), "mlp_fin.layers.0.bias": (wh,),
        "mlp_fin.layers.1.weight": (3, wh), "mlp_fin.layers.1.bias": (3,),
    }
    out = {}
    for k, s in shapes.items():
        fan_in = s[1] if len(s) == 2 else 8
        out[k] = (rng.standard_normal(s) / np.sqrt(fan_in)).astype(np.float32)
    out["aggr_weights"] = np.array([0.7, 0.85, -0.01], np.float32)
    return out


def make_filter(problem="E", seed=0, **widths):
    return SampleFilter(random_arrays(seed, **widths), {"problem": problem})


def ref_tolerance(score_ref, branches_ref):
    """Relative tolerance of float32 inference vs the float64 reference: 1e-5, widened to 1e-6 * |log value| for
    values below e^-10 (5e-5). There the error is float32 rounding of the logits / log-score themselves (~16 ulps
    of a magnitude-L log value is 1e-6 L of relative error in exp of it): a float32 numpy forward of the same
    network shows the same errors (1.2e-5 on E_kitti, whose branches go down to 1e-22, |logit| = 51)."""
    b = np.clip(branches_ref, 1e-300, 1 - 1e-16)
    z = np.abs(np.log(b) - np.log1p(-b))
    tol_branch = 1e-5 * np.maximum(1.0, z / 10.0)
    tol_score = 1e-5 * np.maximum(1.0, np.abs(np.log(score_ref)) / 10.0)
    return tol_score, tol_branch


# ---------------------------------------------------------------------------------------------------------------
# Parity with the authors' models
# ---------------------------------------------------------------------------------------------------------------
@needs_ref
@pytest.mark.parametrize("name", REF_MODELS)
def test_reference_parity(name):
    filt = SampleFilter.load(f"reference_{name}")
    assert filt.problem == name[0] and filt.sample_size == (5 if name[0] == "E" else 7)
    assert filt.input_normalization == ("camera" if name[0] == "E" else "image_unit")
    assert "Luca Cavalli" in filt.meta["license"]
    cases = np.load(REF_DIR / f"nefsac_{name}_cases.npz")
    ls, br = filt.score_and_branches(cases["inputs"])
    assert ls.dtype == np.float32 and ls.shape == (128,) and br.shape == (128, 3)
    tol_s, tol_b = ref_tolerance(cases["score"], cases["branches"])
    rel_s = np.abs(np.exp(ls.astype(np.float64)) / cases["score"] - 1)
    rel_b = np.abs(br.astype(np.float64) / cases["branches"] - 1)
    assert np.all(rel_s <= tol_s), rel_s.max()
    assert np.all(rel_b <= tol_b), rel_b.max()
    # the large majority of cases is well inside the plain 1e-5
    assert np.mean(rel_s <= 1e-5) > 0.95 and np.mean(rel_b <= 1e-5) > 0.95
    # cached path on the same samples
    pts = cases["inputs"].reshape(-1, 4)
    filt.set_points(pts)
    ls2, br2 = filt.score_indices(np.arange(len(pts)).reshape(128, -1), return_branches=True)
    np.testing.assert_array_equal(ls2, ls)
    np.testing.assert_array_equal(br2, br)


@needs_ref
def test_reference_file_directly_and_problem_argument(tmp_path):
    filt = SampleFilter.load(REF_DIR / "nefsac_F_kitti.npz")
    assert filt.problem == "F"
    anon = tmp_path / "weights.npz"
    shutil.copy(REF_DIR / "nefsac_E_kitti.npz", anon)
    with pytest.raises(ValueError, match="problem"):
        SampleFilter.load(anon)
    assert SampleFilter.load(anon, problem="E").sample_size == 5
    with pytest.raises(ValueError, match="problem"):
        SampleFilter.load(REF_DIR / "nefsac_E_kitti.npz", problem="F")
    assert "reference_E_kitti" in available_models()


# ---------------------------------------------------------------------------------------------------------------
# Native paths and invariances (random weights: no reference files needed)
# ---------------------------------------------------------------------------------------------------------------
def numpy_forward(arrays, x, point_symmetric=False):
    def lr(v):
        return np.where(v > 0, v, 0.01 * v)

    A = {k: v.astype(np.float64) for k, v in arrays.items()}

    def lin(p, h, i):
        return h @ A[f"{p}.layers.{i}.weight"].T + A[f"{p}.layers.{i}.bias"]

    def mlp1(x):
        return lr(lin("mlp1", lr(lin("mlp1", x, 0)), 1))

    def ext(f):
        h = np.concatenate([f, np.broadcast_to(f.max(1, keepdims=True), f.shape)], -1)
        return lr(lin("mlp2", lr(lin("mlp2", h, 0)), 1)).max(1)

    x = x.astype(np.float64)
    xs = x[..., [2, 3, 0, 1]]
    e = ext(mlp1(x) + mlp1(xs)) if point_symmetric else np.maximum(ext(mlp1(x)), ext(mlp1(xs)))
    z = lin("mlp_fin", lr(lin("mlp_fin", e, 0)), 1)
    log_sig = np.minimum(z, 0) - np.log1p(np.exp(-np.abs(z)))
    return log_sig @ A["aggr_weights"], np.exp(log_sig)


@pytest.mark.parametrize("problem,widths", [("E", {}), ("F", {}), ("E", dict(w1=17, w2=40, wh=9))])
def test_matches_numpy_forward(problem, widths):
    arrays = random_arrays(3, **widths)
    filt = SampleFilter(arrays, {"problem": problem})
    m = filt.sample_size
    x = np.random.default_rng(1).uniform(-1, 1, (53, m, 4)).astype(np.float32)
    ls, br = filt.score_and_branches(x)
    rls, rbr = numpy_forward(arrays, x)
    np.testing.assert_allclose(ls, rls, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(br, rbr, rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("problem,widths", [("E", dict(w2=16, wh=16)), ("F", dict(w2=16, wh=16)), ("F", {}),
                                            ("E", dict(w1=17, w2=40, wh=9))])
def test_point_symmetric_model_matches_numpy_forward_and_is_invariant(problem, widths, tmp_path):
    """The point-symmetric variant (mlp1 summed over both image orders, one pass): the numpy forward, cached ==
    direct, swap and permutation invariance, another network than the two-pass one, the flag kept by the file."""
    arrays = random_arrays(8, **widths)
    filt = SampleFilter(arrays, {"problem": problem, "point_symmetric": True})
    assert filt.point_symmetric and filt._native.point_symmetric and filt.precision == "fp32"
    assert "point_symmetric=True" in repr(filt) and "point_symmetric" not in repr(make_filter(problem))
    m = filt.sample_size
    rng = np.random.default_rng(4)
    x = rng.uniform(-1, 1, (61, m, 4)).astype(np.float32)
    ls, br = filt.score_and_branches(x)
    rls, rbr = numpy_forward(arrays, x, point_symmetric=True)
    np.testing.assert_allclose(ls, rls, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(br, rbr, rtol=1e-4, atol=1e-7)
    assert np.abs(ls - SampleFilter(arrays, {"problem": problem}).score(x)).max() > 1e-3
    np.testing.assert_allclose(filt.score(x[..., [2, 3, 0, 1]]), ls, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(filt.score(x[:, ::-1]), ls, rtol=1e-6, atol=1e-6)
    pts = rng.uniform(-1, 1, (300, 4)).astype(np.float32)
    idx = rng.integers(0, 300, (77, m))
    filt.set_points(pts)
    np.testing.assert_array_equal(filt.score_indices(idx), filt.score(pts[idx]))
    path = save_weights(tmp_path / "sym", arrays, {"problem": problem, "point_symmetric": True})
    back = SampleFilter.load(path)
    assert back.point_symmetric and back.native_args()[1]["point_symmetric"] is True
    np.testing.assert_array_equal(back.score(x), ls)
    with pytest.raises(ValueError, match="point_symmetric"):
        SampleFilter(arrays, {"problem": problem, "point_symmetric": "yes"})


def _cached_filter(problem, seed, rng_seed, n, B):
    """A random filter with n random points cached, and B random index samples into them."""
    filt = make_filter(problem, seed=seed)
    rng = np.random.default_rng(rng_seed)
    pts = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
    idx = rng.integers(0, n, (B, filt.sample_size))
    filt.set_points(pts)
    return filt, pts, idx, rng


@pytest.mark.parametrize("problem", ["E", "F"])
def test_cached_equals_direct(problem):
    filt, pts, idx, _ = _cached_filter(problem, 4, 2, 500, 1003)
    ls_c, br_c = filt.score_indices(idx, return_branches=True)
    ls_d, br_d = filt.score_and_branches(pts[idx])
    np.testing.assert_array_equal(ls_c, ls_d)
    np.testing.assert_array_equal(br_c, br_d)
    np.testing.assert_array_equal(filt.branches(pts[idx]), br_d)
    assert filt.score(pts[idx[:0]]).shape == (0,)
    assert filt.score_indices(idx[:0]).shape == (0,)


def test_swap_and_permutation_invariance():
    filt = make_filter("F", seed=5)
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, (200, 7, 4)).astype(np.float32)
    base = filt.score(x)
    swapped = x[..., [2, 3, 0, 1]]
    np.testing.assert_allclose(filt.score(swapped), base, rtol=1e-6, atol=1e-6)
    perm = np.stack([x[b, rng.permutation(7)] for b in range(len(x))])
    np.testing.assert_allclose(filt.score(perm), base, rtol=1e-6, atol=1e-6)


def test_threads_share_a_filter():
    filt = make_filter("E", seed=6)
    x = np.random.default_rng(4).uniform(-1, 1, (2000, 5, 4)).astype(np.float32)
    expected = filt.score(x)
    results = [None] * 4

    def work(i):
        results[i] = filt.score(x)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r in results:
        np.testing.assert_array_equal(r, expected)


@pytest.mark.parametrize("problem", ["E", "F"])
def test_native_threads_split_the_batch_with_the_same_scores(problem):
    """threads > 1 splits a batch between native threads; each sample is scored alone, so the scores are the same
    bit for bit, the other threads' scorers follow set_points, and bad indices still raise."""
    filt, pts, idx, rng = _cached_filter(problem, 7, 5, 400, 1537)
    m = filt.sample_size
    one = filt.score_indices(idx, return_branches=True)
    for threads in (2, 3, 0):
        many = filt.score_indices(idx, return_branches=True, threads=threads)
        np.testing.assert_array_equal(many[0], one[0])
        np.testing.assert_array_equal(many[1], one[1])
        np.testing.assert_array_equal(filt.score_and_branches(pts[idx], threads=threads)[1], one[1])
    np.testing.assert_array_equal(filt.score(pts[idx], threads=2), one[0])
    np.testing.assert_array_equal(filt.branches(pts[idx], threads=2), one[1])
    # new points: the second thread's scorer must score against them, not its old cache
    pts2 = rng.uniform(-1, 1, (300, 4)).astype(np.float32)
    idx2 = rng.integers(0, 300, (1200, m))
    filt.set_points(pts2)
    np.testing.assert_array_equal(filt.score_indices(idx2, threads=2), filt.score_indices(idx2))
    np.testing.assert_array_equal(filt.score_indices(idx2, threads=2), filt.score(pts2[idx2]))
    bad = idx2.copy()
    bad[-1, 0] = 300  # in the second thread's half
    with pytest.raises(ValueError, match="indices"):
        filt.score_indices(bad, threads=2)
    with pytest.raises(IndexError):
        filt._native.score_indices(np.ascontiguousarray(bad, dtype=np.int32), 2)
    for t in (-1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="threads"):
            filt.score(pts2[idx2], threads=t)
        with pytest.raises(ValueError, match="threads"):
            filt.score_indices(idx2, threads=t)


# ---------------------------------------------------------------------------------------------------------------
# Input errors
# ---------------------------------------------------------------------------------------------------------------
def test_bad_inputs():
    filt = make_filter("E")
    good = np.zeros((3, 5, 4), np.float32)
    with pytest.raises(ValueError, match=r"\(B, 5, 4\)"):
        filt.score(np.zeros((3, 7, 4), np.float32))  # F-sized sample into an E model
    with pytest.raises(ValueError):
        filt.score(np.zeros((3, 5, 3), np.float32))
    with pytest.raises(ValueError):
        filt.score(np.zeros((5, 4), np.float32))
    with pytest.raises(ValueError, match="non-finite"):
        bad = good.copy()
        bad[1, 2, 3] = np.nan
        filt.score(bad)
    with pytest.raises(ValueError):
        filt.score(np.array([["a"]]))
    assert filt.score(good.astype(np.float64)).dtype == np.float32  # converted
    assert filt.score(good[:, ::-1]).shape == (3,)  # non-contiguous: converted
    filt.set_points(np.zeros((10, 4)))
    with pytest.raises(ValueError, match=r"\[0, 10\)"):
        filt.score_indices(np.full((2, 5), 10))
    with pytest.raises(ValueError, match=r"\[0, 10\)"):
        filt.score_indices(np.full((2, 5), -1))
    with pytest.raises(ValueError):
        filt.score_indices(np.zeros((2, 5), np.float32))
    with pytest.raises(ValueError):
        filt.score_indices(np.zeros((2, 7), np.int32))
    with pytest.raises(ValueError):
        filt.set_points(np.zeros((10, 2)))


def test_native_binding_validation():
    filt = make_filter("E")
    nat = filt._native
    assert nat.sample_size == 5
    with pytest.raises(ValueError, match="samples.*float32"):
        nat.score_samples(np.zeros((2, 5, 4), np.float64))
    with pytest.raises(ValueError, match="samples.*shape"):
        nat.score_samples(np.zeros((2, 7, 4), np.float32))
    with pytest.raises(ValueError, match="samples.*contiguous"):
        nat.score_samples(np.zeros((2, 5, 8), np.float32)[:, :, ::2])
    with pytest.raises(ValueError, match="indices.*int32"):
        nat.score_indices(np.zeros((2, 5), np.int64))
    with pytest.raises(ValueError, match="points.*shape"):
        nat.set_points(np.zeros((4, 3), np.float32))
    nat.set_points(np.zeros((4, 4), np.float32))
    with pytest.raises(IndexError, match="outside"):
        nat.score_indices(np.full((1, 5), 4, np.int32))
    args, kw = filt.native_args()
    with pytest.raises(ValueError, match="mlp2_w1"):
        bad = list(args)
        bad[ARRAY_KEYS.index("mlp2.layers.1.weight")] = np.zeros((64, 63), np.float32)
        _core._NetworkScorer(*bad, **kw)
    with pytest.raises(ValueError, match="non-finite"):
        bad = list(args)
        bad[1] = bad[1].copy()
        bad[1][0, 0] = np.inf
        _core._NetworkScorer(*bad, **kw)
    ls, br = _core._NetworkScorer(*args, **kw).score_samples(np.zeros((0, 5, 4), np.float32))
    assert ls.shape == (0,) and br.shape == (0, 3)


# ---------------------------------------------------------------------------------------------------------------
# Weight files
# ---------------------------------------------------------------------------------------------------------------
def test_save_load_roundtrip(tmp_path):
    arrays = random_arrays(7)
    meta = {"problem": "F", "training": {"dataset": "synthetic", "epochs": 3}, "license": "test"}
    path = save_weights(tmp_path / "F_test", arrays, meta)
    assert path.name == "F_test.npz"
    with np.load(path, allow_pickle=False) as z:
        stored = json.loads(str(z["__meta__"][()]))
    assert stored["format_version"] == 1 and stored["sample_size"] == 7
    assert stored["input_normalization"] == "image_unit"
    assert stored["widths"] == {"width1": 32, "width2": 64, "width_head": 32}
    filt = SampleFilter.load(path)
    assert filt.problem == "F" and filt.meta["training"]["epochs"] == 3 and filt.meta["license"] == "test"
    x = np.random.default_rng(0).uniform(-1, 1, (20, 7, 4))
    np.testing.assert_array_equal(filt.score(x), SampleFilter(arrays, {"problem": "F"}).score(x))
    for k in ARRAY_KEYS:
        np.testing.assert_array_equal(filt.arrays[k], arrays[k])
    # problem= is checked against the meta
    with pytest.raises(ValueError, match="problem"):
        SampleFilter.load(path, problem="E")
    # save_weights validates too
    with pytest.raises(ValueError, match="sample_size"):
        save_weights(tmp_path / "bad", arrays, {"problem": "E", "sample_size": 7})
    with pytest.raises(ValueError, match="problem"):
        save_weights(tmp_path / "bad", arrays, {"problem": "H"})
    with pytest.raises(ValueError, match="widths"):
        save_weights(tmp_path / "bad", arrays, {"problem": "E", "widths": {"width1": 16, "width2": 64,
                                                                           "width_head": 32}})


def _write(path, arrays, meta=None):
    payload = dict(arrays)
    if meta is not None:
        payload["__meta__"] = np.array(meta if isinstance(meta, str) else json.dumps(meta))
    np.savez(path, **payload)
    return path


def test_load_errors(tmp_path):
    arrays = random_arrays(8)
    meta = {"format_version": 1, "problem": "E"}
    good = _write(tmp_path / "good.npz", arrays, meta)
    assert SampleFilter.load(good).problem == "E"

    with pytest.raises(FileNotFoundError):
        SampleFilter.load(tmp_path / "missing.npz")
    with pytest.raises(FileNotFoundError, match="unknown model"):
        SampleFilter.load("no_such_model_name")
    with pytest.raises(ValueError, match="directory"):
        SampleFilter.load(tmp_path)

    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ValueError, match="cannot read"):
        SampleFilter.load(trunc)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match="cannot read"):
        SampleFilter.load(junk)

    missing = {k: v for k, v in arrays.items() if k != "mlp2.layers.1.bias"}
    with pytest.raises(ValueError, match="missing"):
        SampleFilter.load(_write(tmp_path / "missing_key.npz", missing, meta))

    shape = dict(arrays, **{"mlp_fin.layers.1.weight": np.zeros((4, 32), np.float32)})
    with pytest.raises(ValueError, match="shape"):
        SampleFilter.load(_write(tmp_path / "shape.npz", shape, meta))

    nan = dict(arrays)
    nan["mlp1.layers.1.weight"] = nan["mlp1.layers.1.weight"].copy()
    nan["mlp1.layers.1.weight"][3, 4] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        SampleFilter.load(_write(tmp_path / "nan.npz", nan, meta))

    with pytest.raises(ValueError, match="JSON"):
        SampleFilter.load(_write(tmp_path / "badjson.npz", arrays, "{not json"))
    with pytest.raises(ValueError, match="format_version"):
        SampleFilter.load(_write(tmp_path / "future.npz", arrays, {"format_version": 99, "problem": "E"}))
    with pytest.raises(ValueError, match="problem"):
        SampleFilter.load(_write(tmp_path / "noproblem.npz", arrays, {"format_version": 1}))
    with pytest.raises(ValueError, match="widths"):
        SampleFilter.load(_write(tmp_path / "widths.npz", arrays,
                                 {"problem": "E", "widths": {"width1": 32, "width2": 32, "width_head": 32}}))
    # no meta, no nefsac_E_/nefsac_F_ name: the problem must be given
    with pytest.raises(ValueError, match="problem"):
        SampleFilter.load(_write(tmp_path / "anon.npz", arrays))
    assert SampleFilter.load(_write(tmp_path / "nefsac_F_mine.npz", arrays)).problem == "F"
    arrays_out, meta_out = load_weights(good)
    assert meta_out["sample_size"] == 5 and set(arrays_out) == set(ARRAY_KEYS)


# ---------------------------------------------------------------------------------------------------------------
# Input conventions
# ---------------------------------------------------------------------------------------------------------------
def test_normalize_points():
    x = np.array([[0.0, 0.0], [640.0, 480.0], [320.0, 240.0]])
    # the estimators' arithmetic (x * (2 / W) - 1, K^-1 x): exact to the rounding of the scale
    np.testing.assert_allclose(normalize_points(x, image_size=(640, 480)), [[-1, -1], [1, 1], [0, 0]], atol=1e-15)
    K = np.array([[500.0, 0, 320], [0, 400.0, 240], [0, 0, 1]])
    np.testing.assert_allclose(normalize_points(x, K=K), [[-0.64, -0.6], [0.64, 0.6], [0, 0]], atol=1e-15)
    with pytest.raises(ValueError):
        normalize_points(x)
    with pytest.raises(ValueError):
        normalize_points(x, K=K, image_size=(640, 480))
    with pytest.raises(ValueError):
        normalize_points(x[:, :1], K=K)
    c = normalize_correspondences(x, x[::-1], image_size1=(640, 480), image_size2=(1280, 960))
    assert c.shape == (3, 4) and c.dtype == np.float32
    np.testing.assert_allclose(c[0], [-1, -1, -0.5, -0.5])  # (320, 240) in a 1280 x 960 image


@needs_ref
@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("name", ["E_kitti", "F_phototourism"])
def test_torchscript_import(tmp_path, name):
    """An authors'-style TorchScript archive (a traced model holding the 13 tensors under the reference names,
    here nested one level as a wrapper would) loads like their npz and scores identically."""
    torch = pytest.importorskip("torch")
    from nefsac.train.model import NeFSACNet

    ref = SampleFilter.load(f"reference_{name}")
    net = NeFSACNet.from_arrays(ref.arrays, sample_size=ref.sample_size).eval()

    class Wrapper(torch.nn.Module):
        def __init__(self, inner):
            super().__init__()
            self.model = inner

        def forward(self, x):
            return self.model(x)[0]

    x = torch.zeros(2, ref.sample_size, 4)
    path = tmp_path / f"nefsac_{name}.pt"
    torch.jit.trace(Wrapper(net), x).save(str(path))
    loaded = SampleFilter.load(path)
    assert loaded.problem == ref.problem and "TorchScript" in loaded.meta["source"]
    assert "BSD" in loaded.meta["license"] or "Redistribution" in loaded.meta["license"]
    samples = np.random.default_rng(0).normal(0, 0.5, (64, ref.sample_size, 4)).astype(np.float32)
    np.testing.assert_array_equal(loaded.score(samples), ref.score(samples))
    # a TorchScript file without the tensors, or a damaged one: a ValueError naming the file
    bad = tmp_path / "nefsac_E_bad.pt"
    torch.jit.trace(torch.nn.Linear(4, 2), torch.zeros(1, 4)).save(str(bad))
    with pytest.raises(ValueError, match="nefsac_E_bad.pt.*no tensor"):
        SampleFilter.load(bad)
    broken = tmp_path / "nefsac_E_broken.pt"
    broken.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(ValueError, match="nefsac_E_broken.pt"):
        SampleFilter.load(broken)


def test_bf16_precision_ranks_like_fp32():
    with pytest.raises(ValueError, match="precision"):
        SampleFilter.load("E_driving", precision="fp16")
    assert SampleFilter.load("E_driving").precision == "fp32"
    if not _core.bfloat16_supported():
        with pytest.raises(ValueError, match="BF16"):
            SampleFilter.load("E_driving", precision="bf16")
        assert SampleFilter.load("E_driving", precision="auto").precision == "fp32"
        pytest.skip("neither AMX-BF16 nor AVX512-BF16 on this machine: the fallback is what runs")
    rng = np.random.default_rng(5)
    # the full-width models and the distilled ones (widths 32/32/32 and 32/16/16: padded differently for the tiles)
    # a point-symmetric model (F_driving_fast) computes in float32 whatever it is asked
    assert SampleFilter.load("F_driving_fast", precision="bf16").precision == "fp32"
    for name, m in (("E_driving", 5), ("F_driving", 7), ("E_driving_fast", 5), ("E_photo_fast", 5),
                    ("F_photo_fast", 7)):
        f32 = SampleFilter.load(name)
        f16 = SampleFilter.load(name, precision="bf16")
        assert f16.precision == "bf16" and SampleFilter.load(name, precision="auto").precision == "bf16"
        pts = (rng.standard_normal((1500, 4)) * 0.4).astype(np.float32)
        idx = rng.integers(0, len(pts), (6400, m)).astype(np.int32)
        a, b = f32.score(pts[idx]), f16.score(pts[idx])
        assert not np.array_equal(a, b)  # the bf16 path really runs
        assert np.median(np.abs(a - b) / (1 + np.abs(a))) < 5e-3  # measured 1e-3 - 2e-3 (bf16 keeps 8 bits)
        top = 6400 // 64
        overlap = len(set(np.argsort(-a)[:top]) & set(np.argsort(-b)[:top])) / top
        assert overlap >= 0.9, overlap
        f16.set_points(pts)
        assert np.array_equal(f16.score_indices(idx[:100]), b[:100])  # cached == direct in bf16 too


def test_estimators_cache_loaded_models_and_notice_a_changed_file(tmp_path, monkeypatch):
    from nefsac.filter import load_cached
    a = load_cached("driving", "E")
    assert load_cached("driving", "E") is a and a.problem == "E"  # shipped name: loaded once
    with monkeypatch.context() as mp:  # a shipped model is not re-checked on each call (package files do not change)
        def no_stat(*args, **kwargs):
            raise AssertionError("stat called for a shipped model")
        mp.setattr(os, "stat", no_stat)
        assert load_cached("driving", "E") is a
    assert load_cached("driving", "F") is not a and load_cached("driving", "F").problem == "F"
    path = save_weights(tmp_path / "E_mine", random_arrays(1), {"problem": "E"})
    first = load_cached(path)
    assert load_cached(path) is first
    x = np.random.default_rng(0).uniform(-1, 1, (10, 5, 4))
    save_weights(tmp_path / "E_mine", random_arrays(2), {"problem": "E", "training": {"note": "retrained"}})
    st = os.stat(path)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a new file on a coarse-clock file system
    second = load_cached(path)
    assert second is not first and second.meta["training"]["note"] == "retrained"
    assert not np.array_equal(second.score(x), first.score(x))
    # the estimator goes through the cache: same results as with the SampleFilter object
    import nefsac
    from nefsac import synthetic
    p = synthetic.make_pair(kind="driving", n=400, inlier_ratio=0.4, seed=3)
    r1 = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, filter="driving", filter_mode="fixed")
    r2 = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, filter=SampleFilter.load("driving", problem="E"),
                                   filter_mode="fixed")
    np.testing.assert_array_equal(r1.E, r2.E)


def test_short_names_take_the_distilled_fast_models():
    # 'driving' / 'photo' resolve to the distilled 32/16/16 <problem>_<domain>_fast models (nefsac.train.distill)
    # the full-width models stay loadable by their own names; the earlier students are not shipped.
    for problem, domain in (("E", "driving"), ("E", "photo"), ("F", "driving"), ("F", "photo")):
        f = SampleFilter.load(domain, problem=problem)
        assert f.path.name == f"{problem}_{domain}_fast.npz"
        assert f.widths == {"width1": 32, "width2": 16, "width_head": 16}
        # F_driving_fast is point-symmetric (one pass)
        assert f.point_symmetric == (problem == "F" and domain == "driving")
        assert f.meta["training"]["distilled_from"] == f"{problem}_{domain}"
        full = SampleFilter.load(f"{problem}_{domain}")
        assert full.widths["width2"] == 64 and f.sample_size == full.sample_size
        np.testing.assert_allclose(f.aggr_weights, full.aggr_weights, rtol=1e-6)  # the teacher's exponents


@pytest.mark.parametrize("name", sorted(p.stem for p in (Path(__file__).resolve().parents[1] / "python" / "nefsac"
                                                         / "models").glob("*.npz") if not p.stem.startswith("prior_")))
def test_every_shipped_model_scores_as_pytorch(name):
    # native float32 vs the PyTorch forward of the same arrays, whatever the widths (the distilled models are
    # 32/32/32 and 32/16/16, padded differently from 32/64/32)
    torch = pytest.importorskip("torch")
    from nefsac.train.model import NeFSACNet

    f = SampleFilter.load(name)
    net = NeFSACNet.from_arrays(f.arrays, sample_size=f.sample_size, point_symmetric=f.point_symmetric).eval()
    x = (np.random.default_rng(3).standard_normal((500, f.sample_size, 4)) * 0.5).astype(np.float32)
    logits, ref = net(torch.from_numpy(x))
    with torch.no_grad():
        ref = ref.numpy()
        br = torch.sigmoid(logits).detach().numpy()
    np.testing.assert_allclose(f.score(x), ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(f.branches(x), br, rtol=1e-5, atol=1e-6)


def test_unknown_filter_lists_only_the_loadable_filters_of_the_problem():
    import nefsac
    from nefsac import synthetic
    p = synthetic.make_pair(kind="driving", n=200, inlier_ratio=0.6, seed=2)
    for problem in ("E", "F"):
        with pytest.raises(ValueError) as ei:
            if problem == "E":
                nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, filter="kitti")
            else:
                nefsac.estimate_fundamental(p.x1, p.x2, filter="kitti")
        msg = str(ei.value)
        listed = available_models(problem)
        assert f"available for {problem}: " + ", ".join(listed) in msg, msg
        other = "F" if problem == "E" else "E"
        assert "prior_" not in msg and f"{other}_driving" not in msg and listed[:2] == ["driving", "photo"]
        for name in listed:  # every name offered loads as a filter of this problem
            assert SampleFilter.load(name, problem=problem).problem == problem
    assert not any(n.startswith("prior_") for n in available_models())


def test_the_package_ships_weights_only_and_every_model_has_a_card():
    from nefsac.filter import MODELS_DIR
    files = sorted(p.name for p in MODELS_DIR.iterdir() if p.name != "__pycache__")
    assert files and all(f.endswith(".npz") for f in files), files  # no cards, figures or evaluation data
    assert not any(n in f for f in files for n in ("_w32", "_2pass"))  # superseded students: retrain (docs/models.md)
    cards = Path(__file__).resolve().parents[1] / "docs" / "models"
    if cards.is_dir():  # a source checkout
        index = (cards.parent / "models.md").read_text()
        for f in files:
            stem = f[:-4]
            assert (cards / f"{stem}.md").is_file(), stem
            assert f"`{stem}`" in index, stem
