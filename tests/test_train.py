"""A tiny NeFSAC training run: the loss decreases and the export loads in SampleFilter."""
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from nefsac.filter import SampleFilter  # noqa: E402
from nefsac.train import dataset as D  # noqa: E402
from nefsac.train.precision import evaluate_precision, summarize  # noqa: E402
from nefsac.train.train import TrainConfig, export_model, train_model  # noqa: E402


def test_tiny_training_run(tmp_path):
    recs = D.synthetic_pairs("driving", 6, seed=1)
    assert len(recs) >= 4
    pool = D.build_pool(recs, "E", samples_per_pair=512, seed=0)
    assert pool.inputs.shape[1:] == (5, 4) and len(pool) == 512 * len(recs)
    cfg = TrainConfig(problem="E", domain="driving", batch_size=256, max_steps=40, eval_every=20, lr=3e-3,
                      progress=False, threads=1, val_fraction=0.2, patience=100)
    res = train_model(pool, cfg)
    assert res.history[-1]["train_loss"] < res.history[0]["train_loss"] * 1.05 or \
        res.history[-1]["val_loss"] < res.history[0]["val_loss"]
    path = export_model(res, tmp_path / "tiny_E.npz", {"pairs": len(recs)})
    filt = SampleFilter.load(path)
    assert filt.problem == "E" and filt.sample_size == 5
    assert filt.meta["training"]["domain"] == "driving"
    ls = filt.score(pool.inputs[:10])
    assert ls.shape == (10,) and np.all(np.isfinite(ls))
    # the native scores match the torch model
    with torch.no_grad():
        _, ref = res.model(torch.from_numpy(pool.inputs[:10]))
    np.testing.assert_allclose(ls, ref.numpy(), rtol=1e-3, atol=1e-4)
    res2 = train_model(pool, cfg)   # deterministic for a seed
    np.testing.assert_allclose(res2.history[-1]["train_loss"], res.history[-1]["train_loss"], rtol=1e-5)
    prec = evaluate_precision(recs[:2], "E", {"ours": filt}, num_samples=2048)
    s = summarize(prec)
    assert len(s["ours"]["mean"]) == 9 and 0.0 <= s["random"]["mean"][0] <= 1.0


def test_device_selection():
    """"auto" trains on a CUDA GPU when torch sees one, else on the CPU; an unavailable device is a ValueError
    before any work. (This project's CI has no GPU: the CUDA path itself runs only where one is present.)"""
    from nefsac.train.train import resolve_device
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto").type == expected
    assert resolve_device("cpu").type == "cpu"
    with pytest.raises(ValueError, match="device"):
        resolve_device("not-a-device")
    if not torch.cuda.is_available():
        recs = D.synthetic_pairs("driving", 2, seed=1)
        pool = D.build_pool(recs, "E", samples_per_pair=64, seed=0)
        with pytest.raises(ValueError, match="no CUDA GPU"):
            train_model(pool, TrainConfig(problem="E", domain="driving", max_steps=2, progress=False,
                                          device="cuda"))
    # the CPU path named explicitly gives the same run as "auto" on a CPU-only machine
    recs = D.synthetic_pairs("driving", 4, seed=2)
    pool = D.build_pool(recs, "E", samples_per_pair=128, seed=0)
    cfg = dict(problem="E", domain="driving", batch_size=64, max_steps=6, eval_every=3, progress=False, threads=1,
               patience=100)
    a = train_model(pool, TrainConfig(device="cpu", **cfg))
    assert next(a.model.parameters()).device.type == "cpu"
    if not torch.cuda.is_available():
        b = train_model(pool, TrainConfig(device="auto", **cfg))
        assert a.history[-1]["train_loss"] == b.history[-1]["train_loss"]


def test_train_cli_sample_mix(tmp_path):
    """`nefsac train --inlier-fraction --near-fraction` reach the pool and are recorded in the model's metadata."""
    from nefsac.train.cli import main
    out = tmp_path / "m.npz"
    rc = main(["--problem", "E", "--domain", "driving", "--data", "synthetic", "--synthetic-pairs", "3",
               "--pairs", "0", "--samples-per-pair", "64", "--max-steps", "3", "--eval-every", "2",
               "--inlier-fraction", "0.25", "--near-fraction", "0.4", "--threads", "1", "--no-progress",
               "--out", str(out)])
    assert rc == 0
    meta = SampleFilter.load(out).meta
    data = meta["training"].get("data", meta["training"])
    flat = str(meta)
    assert "'near_fraction': 0.4" in flat and "'inlier_fraction': 0.25" in flat, data
    with pytest.raises(SystemExit):
        main(["--problem", "E", "--domain", "driving", "--near-fraction", "x", "--out", str(out)])


def test_hard_motion_curriculum(tmp_path, shared_data, monkeypatch):
    """The curriculum's hard pools have the requested inlier ratios; two tiny rounds chain their checkpoints."""
    from nefsac.train import recipes
    monkeypatch.setenv("NEFSAC_SHARED", str(shared_data.parent))  # the installed package is not next to ../shared
    pool = recipes.hard_motion_pool("E", 4, (0.1, 0.2), samples_per_pair=64)
    recs = D.pose_pairs("driving", 4, seed=5, gaps=range(3, 15), inlier_ratio=(0.1, 0.2), points=(500, 3000))
    assert all(0.1 <= r.meta["inlier_ratio"] <= 0.2 and 500 <= r.n <= 3000 for r in recs)
    assert len(pool) == 64 * len(recs)
    base_recs = D.synthetic_pairs("driving", 3, seed=1)
    base = D.build_pool(base_recs, "E", samples_per_pair=64, seed=0)
    base.save(tmp_path / "base.npz")
    cfg = TrainConfig(problem="E", domain="driving", batch_size=64, max_steps=3, eval_every=2, progress=False,
                      threads=1, checkpoint=str(tmp_path / "ck0.pt"))
    train_model(base, cfg)
    hist = recipes.curriculum("E", str(tmp_path / "ck0.pt"), str(tmp_path / "base.npz"),
                              [(3, (0.2, 0.4)), (3, (0.1, 0.3))], [0.05, 0.05], str(tmp_path / "out.npz"),
                              str(tmp_path / "work"), log=lambda s: None)
    assert len(hist) == 2 and (tmp_path / "work" / "ckpt_E_round1.pt").is_file()
    meta = SampleFilter.load(tmp_path / "out.npz").meta
    assert "recipes.curriculum" in str(meta)


def test_photo_recipe_inputs(tmp_path, shared_data, monkeypatch):
    """The photo curriculum's inputs: a checkpoint from a shipped export reproduces its weights exactly, and the
    photo base pool holds the requested pose, photo and generic pairs."""
    from nefsac.train import recipes
    from nefsac.train.model import ARRAY_KEYS, NeFSACNet
    monkeypatch.setenv("NEFSAC_SHARED", str(shared_data.parent))
    src = SampleFilter.load("E_photo").path
    ck = recipes.checkpoint_from_export(str(src), str(tmp_path / "init.pt"))
    net = NeFSACNet(5)
    net.load_state_dict(torch.load(ck, weights_only=False)["state_dict"])
    got, want = net.to_arrays(), np.load(src, allow_pickle=True)
    assert all(np.array_equal(got[k], want[k]) for k in ARRAY_KEYS)
    pool = recipes.photo_base_pool("E", poses=3, synthetic=2, generic=2, samples_per_pair=32)
    assert pool.summary["sources"] == {"poses": 3, "synthetic": 4} and len(pool) == 32 * 7
    assert sum("synthetic/generic/" in n for n in pool.names) == 2



def test_photo_pose_split_holds_poses_out(shared_data, monkeypatch):
    """The held-out photo poses never reach a training pool: 'train' and 'test' draws are disjoint, 'test' is about
    a tenth, and a bad split name is a ValueError."""
    monkeypatch.setenv("NEFSAC_SHARED", str(shared_data.parent))
    from nefsac.data.poses_only import load_poses_only
    names = [p.name for p in list(load_poses_only("yfcc")) + list(load_poses_only("megadepth"))]
    test = {n for n in names if D.photo_pose_split(n) == "test"}
    assert 0.07 < len(test) / len(names) < 0.13
    train = D.pose_pairs("photo", 60, seed=3)
    held = D.pose_pairs("photo", 20, seed=3, split="test")
    assert train and held
    assert all(r.name.removeprefix("poses/") not in test for r in train)
    assert all(r.name.removeprefix("poses/") in test for r in held)
    with pytest.raises(ValueError, match="split"):
        D.pose_pairs("photo", 2, split="val")

@pytest.mark.parametrize("spec", ["photo:1,2", "photo:a,b,c", "photo:"])
def test_recipes_cli_rejects_bad_photo_base(tmp_path, spec):
    from nefsac.train import recipes
    with pytest.raises(SystemExit):
        recipes.main(["--problem", "E", "--domain", "photo", "--init", str(tmp_path / "ck.pt"), "--base-pool", spec,
                      "--rounds", "1:0.1-0.2", "--minutes", "0.01", "--workdir", str(tmp_path), "--out",
                      str(tmp_path / "o.npz")])


def test_set_branch_exponents_scales_only_the_exponents(tmp_path):
    """The calibration helper multiplies the aggregation exponents per branch, keeps every other array and the
    learned exponents in the metadata, and the ranking follows the new exponents."""
    from nefsac.train import recipes
    src = SampleFilter.load("F_driving")
    out = recipes.set_branch_exponents(str(src.path), str(tmp_path / "cal.npz"), (1.0, 0.0, 0.5), note="test")
    cal = SampleFilter.load(out)
    want = src.aggr_weights * np.array([1.0, 0.0, 0.5], dtype=np.float32)
    assert np.allclose(cal.aggr_weights, want) and cal.meta["calibration"]["scale"] == [1.0, 0.0, 0.5]
    assert np.allclose(cal.meta["calibration"]["learned_aggr_weights"], src.aggr_weights)
    x = np.random.default_rng(0).uniform(-1, 1, (64, 7, 4)).astype(np.float32)
    br = cal.branches(x)
    assert np.allclose(br, src.branches(x), rtol=1e-5)  # the branches are untouched
    logp = np.log(br) @ want.astype(np.float64)
    assert np.allclose(cal.score(x), logp, rtol=1e-4, atol=1e-4)  # score() is the log of the product
    with pytest.raises(ValueError, match="scale"):
        recipes.set_branch_exponents(str(src.path), str(tmp_path / "bad.npz"), (1.0, -1.0, 1.0), note="x")
