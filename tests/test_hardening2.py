"""Hostile use (issue 37): threaded work never aborts the interpreter, user files never run code or
inflate memory, one far-away point never disables an estimator, and every bad input is a ValueError (API) or
exit code 2 with one line (CLI). One test (or a few) per item of the issue, in its order; docs/hardening.md
describes the contracts."""
import json
import os
import pickle
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

import nefsac
from nefsac import _core, synthetic
from nefsac.filter import SampleFilter, load_weights, save_weights
from nefsac.prior import CorrespondencePrior, load_prior_arrays, save_prior

FAST = dict(max_iterations=60, min_iterations=0)
PKG_PARENT = str(Path(nefsac.__file__).resolve().parents[1])


@pytest.fixture(scope="module")
def pair():
    return synthetic.make_pair(kind="generic", n=200, inlier_ratio=0.8, noise_px=0.5, seed=4)


def child(script: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """Runs a Python script in a fresh interpreter importing this nefsac (a crash there fails only the test)."""
    env = dict(os.environ, PYTHONPATH=PKG_PARENT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, text=True,
                          timeout=timeout, env=env)


# Sets RLIMIT_AS to the child's current address space plus HEADROOM MB (after the imports and inputs).
LIMIT = """
import os, resource
def limit(headroom_mb):
    vm = int(open("/proc/self/statm").read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    lim = vm + (headroom_mb << 20)
    resource.setrlimit(resource.RLIMIT_AS, (lim, resource.getrlimit(resource.RLIMIT_AS)[1]))  # soft limit only
"""


# ------------------------------------------------------------------------------------------------ 1. threads
@pytest.mark.parametrize("headroom", [48, 160])
def test_threads_never_abort_under_an_address_space_limit(headroom):
    """256 threads cannot all start under the limit (8 MB stacks): the batch API and the filter's scoring go on
    with fewer threads, or raise MemoryError; the interpreter never aborts (no std::terminate)."""
    r = child(LIMIT + f"""
import numpy as np, nefsac
from nefsac import synthetic
p = synthetic.make_pair(kind="generic", n=200, inlier_ratio=0.8, noise_px=0.5, seed=1)
f = nefsac.SampleFilter.load("E_driving")
x = np.random.default_rng(0).uniform(-1, 1, (256 * 300, 5, 4)).astype(np.float32)
ref = f.score(x[:2000], threads=1)
limit({headroom})
out = []
for job in ("E", "F", "score", "indices"):
    try:
        if job == "E":
            rs = nefsac.estimate_essential_batch([(p.x1, p.x2, p.K1, p.K2)] * 300, threads=256, max_iterations=30, min_iterations=0)
            assert len(rs) == 300 and all(r.success for r in rs)
        elif job == "F":
            rs = nefsac.estimate_fundamental_batch([(p.x1, p.x2)] * 100, threads=256, max_iterations=30, min_iterations=0,
                                                   filter="driving", sampler="uniform")
            assert len(rs) == 100
        elif job == "score":
            s = f.score(x, threads=256)
            assert np.array_equal(s[:2000], ref)
        else:
            f.set_points(x[:4000].reshape(-1, 4))
            s = f.score_indices(np.arange(256 * 300 * 5, dtype=np.int32).reshape(-1, 5) % 20000, threads=256)
            assert s.shape == (256 * 300,)
        out.append(job + ":ok")
    except MemoryError:
        out.append(job + ":MemoryError")
print(" ".join(out))
""")
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    assert all(w.split(":")[1] in ("ok", "MemoryError") for w in r.stdout.split()), r.stdout
    assert len(r.stdout.split()) == 4, r.stdout


def test_large_pairs_on_threads_under_a_memory_limit():
    """Four big pairs on four threads under a tight limit: the result of one thread, or MemoryError (a worker's
    bad_alloc is rethrown after the join)."""
    r = child(LIMIT + """
import numpy as np, nefsac
from nefsac import synthetic
p = synthetic.make_pair(kind="generic", n=150000, inlier_ratio=0.6, noise_px=0.5, seed=2)
pairs = [(p.x1, p.x2, p.K1, p.K2)] * 4
out = []
for headroom in (24, 64, 400):
    limit(headroom)
    try:
        rs = nefsac.estimate_essential_batch(pairs, threads=4, max_iterations=10, min_iterations=0)
        out.append("ok" if all(r.inliers.shape == (150000,) for r in rs) else "bad")
    except MemoryError:
        out.append("MemoryError")
    resource.setrlimit(resource.RLIMIT_AS, (resource.getrlimit(resource.RLIMIT_AS)[1],) * 2)
print(" ".join(out))
""", timeout=120)
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    assert set(r.stdout.split()) <= {"ok", "MemoryError"} and len(r.stdout.split()) == 3, r.stdout


def test_thread_results_do_not_depend_on_the_fallback(pair):
    """Fewer threads (as after a failed thread creation) give the same results as one thread."""
    items = [(pair.x1, pair.x2, pair.K1, pair.K2)] * 6
    one = nefsac.estimate_essential_batch(items, threads=1, **FAST)
    many = nefsac.estimate_essential_batch(items, threads=64, **FAST)
    for a, b in zip(one, many):
        assert np.array_equal(a.E, b.E) and np.array_equal(a.inliers, b.inliers)


# ------------------------------------------------------------------------------------------------ CLI helpers
def cli(capsys, *argv):
    from nefsac.cli import main  # noqa: PLC0415
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ------------------------------------------------------------------------------------------------ 2. gap ranges
def test_gap_ranges_are_bounded_before_building(tmp_path, capsys):
    from nefsac.cli import MAX_GAP, parse_gaps  # noqa: PLC0415
    t0 = time.perf_counter()
    for gaps in ("1-99999999999", "1-100001", "100001", "0-3", "-5", "1-" + "9" * 5000):
        rc, out, err = cli(capsys, "pairs", "--dataset", "kitti", "--root", tmp_path, "--gaps", gaps,
                           "--out", tmp_path / "x.npz")
        assert rc == 2 and "--gaps" in one_line(err), (gaps, err)
    assert time.perf_counter() - t0 < 5.0
    assert parse_gaps(f"1-{MAX_GAP}")[-1] == MAX_GAP and parse_gaps("3,1-2") == [1, 2, 3]
    pytest.importorskip("torch")
    for bad in (["--kitti-gaps", "1-99999999999"], ["--kitti-gaps", "x"], ["--kitti-frames", "5-1"],
                ["--kitti-frames", "0-99999999999"], ["--samples-per-pair", "-3"], ["--inlier-fraction", "2"]):
        rc, out, err = cli(capsys, "train", "--problem", "E", "--domain", "driving", "--out", tmp_path / "m.npz",
                           *bad)
        assert rc == 2 and bad[0] in one_line(err), (bad, err)


# ------------------------------------------------------------------------------------------------ 3. pose --json
def _texture_pair(tmp_path: Path):
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(3)
    img = cv2.GaussianBlur((rng.uniform(0, 255, (360, 480))).astype(np.uint8), (0, 0), 1.5)
    img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)
    H = np.array([[1.01, 0.02, 6.0], [-0.015, 0.99, 3.0], [1e-5, 2e-5, 1.0]])
    img2 = cv2.warpPerspective(img, H, (480, 360))
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    cv2.imwrite(str(a), img)
    cv2.imwrite(str(b), img2)
    return a, b


def test_pose_filter_json(tmp_path, capsys):
    a, b = _texture_pair(tmp_path)
    for problem, extra in (("F", []), ("E", ["--K", "400,400,240,180"])):
        rc, out, err = cli(capsys, "pose", a, b, "--problem", problem, "--filter", "photo", "--json",
                           "--max-features", "1500", "-o", "filter_cascade=0.5", *extra)
        assert rc in (0, 1), err
        res = json.loads(out)  # the loaded filter is written as its path
        assert isinstance(res["options"]["filter"], str) and res["options"]["filter"].endswith(".npz")
        assert res["options"]["filter_cascade"] == 0.5 and res["problem"] == problem


# ------------------------------------------------------------------------------------------------ 4. no unpickling
class _Payload:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def _model_npz_with_pickle(path: Path, marker: Path, key: str):
    f = SampleFilter.load("E_driving")
    payload = dict(f.arrays)
    payload["__meta__"] = np.array(json.dumps(f.meta))
    payload[key] = np.array([_Payload(marker)], dtype=object)
    np.savez(path, **payload)  # numpy pickles object arrays (np.save's allow_pickle=True default)


@pytest.mark.parametrize("key", ["aggr_weights", "extra_member"])
def test_model_files_are_never_unpickled(tmp_path, key):
    marker = tmp_path / "ran"
    bad = tmp_path / "payload.npz"
    _model_npz_with_pickle(bad, marker, key)
    if key == "aggr_weights":
        with pytest.raises(ValueError, match="aggr_weights"):
            SampleFilter.load(bad)
    else:  # an unknown member is never read
        assert SampleFilter.load(bad).problem == "E"
    torch = pytest.importorskip("torch")
    from nefsac.train.recipes import checkpoint_from_export  # noqa: PLC0415
    if key == "aggr_weights":
        with pytest.raises(ValueError):
            checkpoint_from_export(str(bad), str(tmp_path / "ck.pt"))
    else:
        checkpoint_from_export(str(bad), str(tmp_path / "ck.pt"))
    assert not marker.exists()
    del torch


def test_checkpoints_are_read_with_weights_only(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    from nefsac.train.train import load_checkpoint  # noqa: PLC0415
    marker = tmp_path / "ran"
    bad = tmp_path / "payload.pt"
    torch.save({"state_dict": {"w": torch.zeros(2)}, "x": _Payload(marker)}, bad)
    with pytest.raises(ValueError, match="payload.pt"):
        load_checkpoint(bad)
    rc, out, err = cli(capsys, "train", "--problem", "E", "--domain", "driving", "--out", tmp_path / "m.npz",
                       "--init", bad)
    assert rc == 2 and "payload.pt" in one_line(err)
    assert not marker.exists()
    good = tmp_path / "good.pt"
    torch.save({"state_dict": {"w": torch.zeros(2)}, "config": {"lr": 0.1, "widths": (1, 2)}, "step": 3}, good)
    assert load_checkpoint(good)["step"] == 3


# ------------------------------------------------------------------------------------------------ 5. names
def test_the_current_directory_never_shadows_shipped_models(tmp_path, monkeypatch, pair):
    monkeypatch.chdir(tmp_path)
    for name in ("prior_E", "driving", "E_driving_fast", "photo"):
        (tmp_path / name).mkdir()
    (tmp_path / "prior_F").write_bytes(b"junk")
    (tmp_path / "F_driving_fast").write_bytes(b"junk")
    r = nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2, filter="driving", sampler="uniform", **FAST)
    assert r.success  # the default prior (prior_E) and the shipped model, not the folders
    r = nefsac.estimate_fundamental(pair.x1, pair.x2, filter="driving", sampler="uniform", **FAST)
    assert r.success and r.stats["samples_scored"] >= 0
    assert SampleFilter.load("driving", problem="E").path.parent.name == "models"
    assert CorrespondencePrior.load("F").path.parent.name == "models"
    # a path is a path: given as one, the local file is read (and refused here)
    with pytest.raises(ValueError):
        CorrespondencePrior.load("./prior_F")
    with pytest.raises(ValueError, match="directory"):
        SampleFilter.load(Path("driving"))
    from nefsac._files import is_path  # noqa: PLC0415
    assert is_path("a/b") and is_path("m.npz") and is_path(Path("x")) and not is_path("E_driving")


# ------------------------------------------------------------------------------------------------ 6. bombs
def _add_zero_member(path: Path, name: str, nbytes: int):
    """Appends a deflated member of nbytes zeros (a few hundred KB on disk), written in chunks."""
    with zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED) as zf:
        with zf.open(name, "w", force_zip64=True) as f:
            header = {"descr": "|u1", "fortran_order": False, "shape": (nbytes,)}
            np.lib.format.write_array_header_1_0(f, header)
            chunk = bytes(1 << 20)
            for _ in range(nbytes >> 20):
                f.write(chunk)


def _write_fake_header_member(path: Path, name: str, shape, descr="<f4"):
    """A member whose header claims `shape` while holding almost no data."""
    import io  # noqa: PLC0415
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    with zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(name, buf.getvalue() + bytes(64))


def _peak_mb_loading(path: Path, how: str) -> float:
    r = child(f"""
import resource, nefsac
from nefsac.filter import SampleFilter
from nefsac.prior import CorrespondencePrior
from nefsac.eval.sets import load_pair_set
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
{how}({str(path)!r})
print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024.0)
""")
    assert r.returncode == 0, r.stderr[-2000:]
    return float(r.stdout.split()[-1])


def test_decompression_bombs_are_not_read(tmp_path, pair):
    f = SampleFilter.load("E_driving")
    model = save_weights(tmp_path / "model.npz", f.arrays, f.meta)
    _add_zero_member(model, "bomb.npy", 128 << 20)
    assert model.stat().st_size < 2 << 20
    prior_src = CorrespondencePrior.load("E")
    prior = save_prior(tmp_path / "prior.npz", prior_src.arrays, prior_src.meta)
    _add_zero_member(prior, "bomb.npy", 128 << 20)
    from nefsac.eval.sets import PairRecord, load_pair_set, save_pair_set  # noqa: PLC0415
    rec = PairRecord(name="p", x1=pair.x1, x2=pair.x2, quality=None, K1=pair.K1, K2=pair.K2, image_size1=(640, 480),
                     image_size2=(640, 480), R=np.eye(3), t=np.array([1.0, 0, 0]))
    sset = save_pair_set(tmp_path / "set.npz", [rec], {"dataset": "synthetic"})
    _add_zero_member(sset, "bomb.npy", 128 << 20)
    assert _peak_mb_loading(model, "SampleFilter.load") < 40  # reading the member: 128 MB and more
    assert _peak_mb_loading(prior, "CorrespondencePrior.load") < 40
    assert _peak_mb_loading(sset, "load_pair_set") < 40
    # a known member whose header asks for gigabytes is refused from its header
    for shape in [(10**9,), (3, 10**9)]:
        bad = tmp_path / "big_model.npz"
        payload = {k: v for k, v in f.arrays.items() if k != "aggr_weights"}
        np.savez(bad, __meta__=np.array(json.dumps(f.meta)), **payload)
        _write_fake_header_member(bad, "aggr_weights.npy", shape)
        with pytest.raises(ValueError, match="aggr_weights.*shape"):
            SampleFilter.load(bad)
    bad = tmp_path / "big_set.npz"
    with np.load(sset) as z:
        members = {k: z[k] for k in z.files if k not in ("x1", "bomb")}
    np.savez(bad, **members)
    _write_fake_header_member(bad, "x1.npy", (10**10, 2), "<f8")
    with pytest.raises(ValueError, match="big_set.npz.*shape"):
        load_pair_set(bad)
    meta_bomb = tmp_path / "meta.npz"
    np.savez(meta_bomb, **{k: v for k, v in f.arrays.items()})
    _write_fake_header_member(meta_bomb, "__meta__.npy", (), "<U100000000")
    with pytest.raises(ValueError, match="__meta__"):
        load_weights(meta_bomb)


# ------------------------------------------------------------------------------------------------ 7. far points
@pytest.mark.parametrize("far", [1e10, 1e155, -1e12])
def test_one_far_point_is_an_outlier_not_a_verdict(pair, far):
    clean_e = nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2)
    clean_f = nefsac.estimate_fundamental(pair.x1, pair.x2)
    for which in ("x1", "x2"):
        x1, x2 = pair.x1.copy(), pair.x2.copy()
        (x1 if which == "x1" else x2)[7] = [far, far / 3]
        e = nefsac.estimate_essential(x1, x2, pair.K1, pair.K2)
        f = nefsac.estimate_fundamental(x1, x2)
        assert e.success and f.success, (e, f)
        assert e.num_inliers >= clean_e.num_inliers - 10 and f.num_inliers >= clean_f.num_inliers - 10


def test_collinear_points_with_a_far_point_are_still_degenerate():
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 500, 100)
    x1 = np.c_[t, 2 * t + 3]
    x2 = np.c_[t + 5, 2 * t + 1]
    x1[0] = [1e10, 2e10 + 3]  # far, but on the line
    assert nefsac.estimate_fundamental(x1, x2).reason == "degenerate_input"
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    assert nefsac.estimate_essential(x1, x2, K, K).reason == "degenerate_input"


# ------------------------------------------------------------------------------------------------ 8. bounding box
def test_filter_input_without_image_sizes_uses_the_bounding_box():
    p = synthetic.make_pair(kind="driving", n=500, inlier_ratio=0.3, noise_px=0.5, seed=6)
    kw = dict(filter="driving", sampler="uniform", max_iterations=5000)
    base = nefsac.estimate_fundamental(p.x1, p.x2, **kw)
    shifted = nefsac.estimate_fundamental(p.x1 - 2000.0, p.x2 - 2000.0, **kw)
    assert shifted.success and base.success
    # the filter sees the same inputs up to rounding: about the same effort
    assert shifted.stats["iterations"] <= 2 * base.stats["iterations"] + 50, (base.stats, shifted.stats)


# ------------------------------------------------------------------------------------------------ 9. contract
def test_fundamental_needs_eight_points_and_failures_have_empty_masks(pair):
    with pytest.raises(ValueError, match="F needs at least 8"):
        nefsac.estimate_fundamental(pair.x1[:7], pair.x2[:7])
    with pytest.raises(ValueError, match=r"pairs\[0\]: .*F needs at least 8"):
        nefsac.estimate_fundamental_batch([(pair.x1[:7], pair.x2[:7])])
    rng = np.random.default_rng(1)
    failed = 0
    for i in range(120):
        n = int(rng.integers(8, 40))
        x1 = rng.uniform(0, 640, (n, 2))
        x2 = x1 + rng.normal(0, 30, (n, 2)) if i % 2 else rng.uniform(0, 640, (n, 2))
        for r in (nefsac.estimate_fundamental(x1, x2, threshold=0.5, **FAST),
                  nefsac.estimate_essential(x1, x2, pair.K1, pair.K2, threshold=0.5, **FAST)):
            assert r.inliers.shape == (n,)
            if not r.success:
                failed += 1
                if r.reason == "not_significant":  # a model was found and kept, for inspection: its own mask
                    assert r.stats["log10_nfa"] >= 0.0 and r.inliers.sum() == r.num_inliers > 0, r
                else:
                    assert r.num_inliers == 0 and not r.inliers.any(), r
    assert failed > 10


# ------------------------------------------------------------------------------------------------ 10. errors
def test_errors_are_value_errors_naming_the_argument(pair, tmp_path):
    prior = CorrespondencePrior.load("E")
    with pytest.raises(ValueError, match="filter must be"):
        nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2, filter=prior)
    with pytest.raises(ValueError, match="filter must be"):
        with pytest.warns(DeprecationWarning, match="argument of the estimate"):
            nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2, options=nefsac.RansacOptions(filter=prior))
    with pytest.raises(ValueError, match="prior .*must be"):
        nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2, filter="driving",
                                  filter_prior=SampleFilter.load("E_driving"))
    o = nefsac.RansacOptions()
    for name, value in (("sampler", 5), ("score", "bogus"), ("threshold", "1"), ("filter_batch", 2**40),
                        ("filter_keep", 10**5)):
        with pytest.raises(ValueError, match=name):
            setattr(o, name, value)
        assert getattr(o, name) == getattr(nefsac.RansacOptions(), name)  # left unchanged
    with pytest.raises(ValueError, match="options.sampler: expected a string"):
        _core._NativeOptions({"sampler": 5})
    long = "m" * 300
    for call in (lambda: nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2, filter=long),
                 lambda: nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2, filter="driving",
                                                   filter_prior=long),
                 lambda: nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2, filter=long + ".npz"),
                 lambda: SampleFilter.load(None), lambda: CorrespondencePrior.load(None),
                 lambda: SampleFilter.load(long), lambda: CorrespondencePrior.load(long)):
        with pytest.raises(ValueError):
            call()
    meta = dict(prior.meta)
    for version in ([1], 1e400, "1", 2**70, True, None, 1.5):
        p = tmp_path / "v.npz"
        np.savez(p, __meta__=np.array(json.dumps({**meta, "format_version": version})), **prior.arrays)
        with pytest.raises(ValueError, match="format_version"):
            CorrespondencePrior.load(p)
    for width in (1e400, "8", [8], 2**70):
        p = tmp_path / "w.npz"
        np.savez(p, __meta__=np.array(json.dumps({**meta, "width": width})), **prior.arrays)
        with pytest.raises(ValueError, match="width"):
            load_prior_arrays(p)


# ------------------------------------------------------------------------------------------------ 11. CLI codes
def test_cli_bad_input_exits_2_with_one_line(tmp_path, capsys):
    a, b = _texture_pair(tmp_path)
    K = "400,400,240,180"
    for extra, name in ((["-o", "seed=inf"], "seed"), (["-o", "seed=nan"], "seed"), (["-o", "seed=-1"], "seed"),
                        (["-o", "max_iterations=1e400"], "max_iterations"), (["--threshold", "1e300"], "--threshold"),
                        (["--max-features", "2147483648"], "--max-features"), (["-o", "filter_cascade=2"],
                                                                               "filter_cascade"),
                        (["-o", "filter_batch=99999999"], "filter_batch"), (["--filter", "m" * 300], "--filter")):
        rc, out, err = cli(capsys, "pose", a, b, "--K", K, *extra)
        assert rc == 2 and name in one_line(err), (extra, err)
    for argv in (["pose", "x" * 300, b, "--K", K], ["pose", a, tmp_path / ("y" * 300) / "z.png", "--K", K],
                 ["pairs", "--dataset", "kitti", "--root", "r" * 300, "--out", tmp_path / "x.npz"],
                 ["eval", "s" * 300 + ".npz", "--out", tmp_path / "o"],
                 ["eval", a, "--out", tmp_path / ("o" * 300)]):
        rc, out, err = cli(capsys, *argv)
        assert rc == 2, (argv[:2], rc, err)
        one_line(err)
    cam = tmp_path / "x.camera"
    for text in ("1e400 " * 26, "1e400"):
        cam.write_text(text)
        rc, out, err = cli(capsys, "pose", a, b, "--calib", cam)
        assert rc == 2 and "--calib" in one_line(err)
    rc, out, err = cli(capsys, "pose", a, b, "--K=-400,0,-240,0,-400,-180,0,0,-1")
    assert rc == 2 and "K[2, 2]" in one_line(err)
    rc, out, err = cli(capsys, "pairs", "--dataset", "kitti", "--root", tmp_path, "--scale", "1e5",
                       "--out", tmp_path / "x.npz")
    assert rc == 2 and "--scale" in one_line(err)
    from nefsac.cli import parse_methods  # noqa: PLC0415
    m = parse_methods(["nefsac:filter_cascade=0.25,seed=18446744073709551615"], load_filters=False)[0]
    assert m.options.filter_cascade == 0.25 and m.options.seed == 2**64 - 1
    assert parse_methods(["nefsac:filter_cascade=none"], load_filters=False)[0].options.filter_cascade is None


def test_cli_damaged_pair_sets_exit_2_naming_the_file(tmp_path, capsys, pair):
    from nefsac.eval.sets import PairRecord, save_pair_set  # noqa: PLC0415
    rec = PairRecord(name="p", x1=pair.x1, x2=pair.x2, quality=pair.quality, K1=pair.K1, K2=pair.K2,
                     image_size1=(640, 480), image_size2=(640, 480), R=np.eye(3), t=np.array([1.0, 0, 0]))
    good = save_pair_set(tmp_path / "good.npz", [rec, rec], {"dataset": "synthetic"})
    with np.load(good) as z:
        d = {k: z[k] for k in z.files}
    damages = {
        "offsets_float": dict(d, offsets=d["offsets"].astype(np.float64)),
        "offsets_short": dict(d, offsets=d["offsets"][:2]),
        "offsets_decreasing": dict(d, offsets=np.array([0, 300, 200])),
        "no_name": {k: v for k, v in d.items() if k != "name"},
        "x1_3d": dict(d, x1=d["x1"][:, :, None]),
        "x2_short": dict(d, x2=d["x2"][:5]),
        "K1_shape": dict(d, K1=d["K1"][:, :2]),
        "size_str": dict(d, size1=np.array([["a", "b"], ["c", "d"]])),
        "meta_list": dict(d, __meta__=np.array("[1, 2]")),
        "pair_meta_bad": dict(d, pair_meta=np.array(["{", "{}"])),
        "name_int": dict(d, name=np.array([1, 2])),
        "gap_float": dict(d, gap=np.array([1.5, 2.0])),
    }
    for label, arrays in damages.items():
        p = tmp_path / f"{label}.npz"
        np.savez(p, **arrays)
        rc, out, err = cli(capsys, "eval", p, "--methods", "nefsac", "--out", tmp_path / "o", "--no-progress")
        assert rc == 2 and f"{label}.npz" in one_line(err), (label, rc, err)
    bad_text = np.frombuffer(np.array([0x110000, 65, 0xD800, 66], "<u4").tobytes(), "<U2")  # not code points
    for label, key in (("bad_chars_name", "name"), ("bad_chars_meta", "pair_meta")):
        p = tmp_path / f"{label}.npz"
        np.savez(p, **dict(d, **{key: bad_text}))
        rc, out, err = cli(capsys, "eval", p, "--methods", "nefsac", "--out", tmp_path / "o", "--no-progress")
        assert rc == 2 and f"{label}.npz" in one_line(err), (label, rc, err)
    folder = save_pair_set(tmp_path / "folder", [rec], {"dataset": "synthetic"})
    (folder / "set.json").write_text(json.dumps({"files": ["../good.npz"]}))
    rc, out, err = cli(capsys, "eval", folder, "--methods", "nefsac", "--out", tmp_path / "o", "--no-progress")
    assert rc == 2 and "folder" in one_line(err)


# ------------------------------------------------------------------------------------------------ 12. filter_batch
def test_filter_batch_is_capped_and_its_buffer_sized_by_what_is_drawn():
    from nefsac.options import MAX_FILTER_BATCH  # noqa: PLC0415
    assert nefsac.RansacOptions(filter_batch=MAX_FILTER_BATCH, filter_keep=10).filter_batch == 2**20
    with pytest.raises(ValueError, match="filter_batch must be <= 1048576"):
        nefsac.RansacOptions(filter_batch=MAX_FILTER_BATCH + 1)
    with pytest.raises(ValueError, match="filter_batch"):
        _core._NativeOptions({**nefsac.RansacOptions()._native(), "filter_batch": 2**21})
    r = child("""
import resource, nefsac
from nefsac import synthetic
p = synthetic.make_pair(kind="driving", n=1000, inlier_ratio=0.3, noise_px=0.5, seed=1)
kw = dict(filter="driving", sampler="uniform", max_iterations=3000)
nefsac.estimate_fundamental(p.x1, p.x2, **kw)  # warm: the model, the prior, the allocator
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
r = nefsac.estimate_fundamental(p.x1, p.x2, filter_batch=2**20, filter_keep=500, **kw)
print(r.stats["samples_scored"], (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024.0)
""")
    assert r.returncode == 0, r.stderr[-2000:]
    scored, grown_mb = r.stdout.split()
    # the full buffer at 2**20 would be (7 + 3) * 4 * 2**20 bytes (42 MB) and more
    assert float(grown_mb) < 20.0, r.stdout


# ------------------------------------------------------------------------------------------------ 13. conversions
def test_strict_conversions(pair):
    for bad in ("12", b"12", "640x480", (True, 480), (640.5, 480), ("640", "480"), {"w": 1, "h": 2}):
        with pytest.raises(ValueError, match="image_size1"):
            nefsac.estimate_fundamental(pair.x1, pair.x2, image_size1=bad, **FAST)
    assert nefsac.estimate_fundamental(pair.x1, pair.x2, image_size1=(640.0, np.int32(480)),
                                       image_size2=[640, 480], **FAST).success
    ref = nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2, **FAST)
    for s in (1e-13, 1e-11, 1e13):  # a camera matrix is defined up to scale
        r = nefsac.estimate_essential(pair.x1, pair.x2, pair.K1 * s, pair.K2 * s, **FAST)
        assert r.success and abs(r.num_inliers - ref.num_inliers) <= 2
    for K in (-pair.K1, np.diag([500.0, 500.0, -1.0])):
        with pytest.raises(ValueError, match=r"K1\[2, 2\] must be positive"):
            nefsac.estimate_essential(pair.x1, pair.x2, K, pair.K2, **FAST)
    prior = CorrespondencePrior.load("F")
    pts = np.random.default_rng(0).uniform(-1, 1, (20, 4))
    for bad in (pts.astype(np.complex128), pts.astype(object), np.array([["a"] * 4] * 3)):
        with pytest.raises(ValueError, match="pts"):
            prior.logits(bad)
    arrays = prior.arrays
    arrays["in.weight"] = arrays["in.weight"].astype(np.complex64)
    with pytest.raises(ValueError, match="in.weight"):
        CorrespondencePrior(arrays, prior.meta)
