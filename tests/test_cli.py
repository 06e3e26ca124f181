"""The ``nefsac`` command line: pairs, eval, pose, train and the error paths (in-process, plus one subprocess)."""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cv2")

from conftest import SHARED
from nefsac import synthetic
from nefsac.cli import main, parse_gaps, parse_intrinsics, read_calibration, CLIError
from nefsac.eval.sets import PairRecord, load_pair_set, load_pair_set_meta, save_pair_set

ROOT = Path(__file__).resolve().parents[1]
KITTI = SHARED / "data" / "kitti"
KITTI_SEQ = KITTI / "sequences" / "06"
KITTI_K = "707.0912,707.0912,601.8873,183.1104"
need_kitti = pytest.mark.skipif(not (KITTI_SEQ / "image_0").is_dir(), reason="KITTI sample data absent")


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line_error(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# ------------------------------------------------------------------------------------------------ helpers
def test_parse_gaps_and_intrinsics(tmp_path):
    assert parse_gaps("1-5") == [1, 2, 3, 4, 5]
    assert parse_gaps("1,2,3") == [1, 2, 3]
    assert parse_gaps("6-8,12") == [6, 7, 8, 12]
    K = parse_intrinsics("700,710,600,180")
    assert K[0, 0] == 700 and K[1, 1] == 710 and K[0, 2] == 600 and K[1, 2] == 180 and K[2, 2] == 1
    assert np.allclose(parse_intrinsics("700 0 600; 0 700 180; 0 0 1"), parse_intrinsics("700,700,600,180"))
    with pytest.raises(CLIError, match="--K"):
        parse_intrinsics("1,2,3,4,5")
    (tmp_path / "K.txt").write_text("700 0 600\n0 700 180\n0 0 1\n")
    (tmp_path / "calib.txt").write_text("P0: 707.0912 0 601.8873 0 0 707.0912 183.1104 0 0 0 1 0\n"
                                        "P1: 707.0912 0 601.8873 -379.8145 0 707.0912 183.1104 0 0 0 1 0\n")
    (tmp_path / "0000.jpg.camera").write_text("2759.48 0 1520.69\n0 2764.16 1006.81\n0 0 1\n0 0 0\n"
                                              "1 0 0\n0 1 0\n0 0 1\n0 0 0\n3072 2048\n")
    assert np.allclose(read_calibration(str(tmp_path / "K.txt"))[0], parse_intrinsics("700,700,600,180"))
    assert np.isclose(read_calibration(str(tmp_path / "calib.txt"))[0][0, 2], 601.8873)
    assert np.isclose(read_calibration(str(tmp_path / "0000.jpg.camera"))[0][1, 1], 2764.16)
    with pytest.raises(CLIError, match="nope.txt"):
        read_calibration(str(tmp_path / "nope.txt"))


def test_set_roundtrip_file_and_folder(tmp_path):
    recs = []
    for i in range(3):
        p = synthetic.make_pair(n=50 + i, seed=i)
        recs.append(PairRecord(name=f"s{i}", x1=p.x1, x2=p.x2, quality=p.quality if i else None, K1=p.K1, K2=p.K2,
                               image_size1=p.image_size1, image_size2=p.image_size2, R=p.R, t=p.t, gap=i))
    for out in (tmp_path / "a.npz", tmp_path / "folder"):
        save_pair_set(out, recs, {"dataset": "synthetic"})
        back = load_pair_set(out)
        assert [r.name for r in back] == ["s0", "s1", "s2"] and load_pair_set_meta(out)["pairs"] == 3
        assert back[0].quality is None and np.array_equal(back[2].quality, recs[2].quality)
        assert np.array_equal(back[1].x2, recs[1].x2) and back[2].gap == 2 and back[1]["K1"].shape == (3, 3)
    with pytest.raises(FileNotFoundError, match="missing.npz"):
        load_pair_set(tmp_path / "missing.npz")


def test_help_everywhere(capsys):
    for argv in ([], ["pairs"], ["eval"], ["pose"], ["train"]):
        rc, out, err = run(capsys, *argv, "--help")
        assert rc == 0 and "usage" in out.lower()


# ------------------------------------------------------------------------------------------------ pairs
@pytest.fixture(scope="module")
def kitti_set(tmp_path_factory):
    """3 KITTI pairs matched once (module scope): (set path, cache dir, seconds of the first run)."""
    if not (KITTI_SEQ / "image_0").is_dir():
        pytest.skip("KITTI sample data absent")
    d = tmp_path_factory.mktemp("kitti")
    argv = ["pairs", "--dataset", "kitti", "--root", str(KITTI), "--sequence", "06", "--gaps", "1-5",
            "--max-pairs", "3", "--stride", "10", "--max-features", "2000", "--jobs", "2",
            "--cache", str(d / "cache"), "--out", str(d / "k3.npz"), "--json", "--no-progress"]
    t0 = time.perf_counter()
    rc = main(argv)
    first = time.perf_counter() - t0
    assert rc == 0
    return d / "k3.npz", d / "cache", first, argv


@need_kitti
def test_pairs_kitti_and_cache_hit(kitti_set, capsys, tmp_path):
    path, cache, first, argv = kitti_set
    recs = load_pair_set(path)
    assert len(recs) == 3 and [r.gap for r in recs] == [1, 1, 1]
    assert recs[0].name.startswith("kitti/06/000000-000001") and recs[1].name.endswith("000010-000011")
    for r in recs:
        assert r.x1.shape == r.x2.shape and r.n > 100 and r.quality.shape == (r.n,)
        assert np.all((r.quality > 0) & (r.quality <= 1)) and r.image_size1 == (1226, 370)
        assert np.isclose(r.K1[0, 0], 707.0912) and np.allclose(r.R @ r.R.T, np.eye(3), atol=1e-6)
    meta = load_pair_set_meta(path)
    assert meta["dataset"] == "kitti" and meta["matcher"]["ratio"] == 0.8 and meta["matcher"]["max_features"] == 2000
    capsys.readouterr()
    out2 = tmp_path / "again.npz"
    argv2 = [a if a != str(path) else str(out2) for a in argv]
    t0 = time.perf_counter()
    rc, out, err = run(capsys, *argv2)
    second = time.perf_counter() - t0
    assert rc == 0
    summary = json.loads(out)
    assert summary["cache_hits"] == 3 and summary["cache_misses"] == 0 and summary["pairs"] == 3
    assert second < first
    for a, b in zip(recs, load_pair_set(out2)):
        assert a.name == b.name and np.array_equal(a.x1, b.x1) and np.array_equal(a.quality, b.quality)


def _write_phototourism(scene: Path):
    h5py = pytest.importorskip("h5py")
    scene.mkdir(parents=True)
    Rw, Tw, pairs = {}, {}, {}
    for key, seed in (("a-b", 1), ("c-d", 2)):
        p = synthetic.make_pair(kind="photo", n=300, inlier_ratio=0.6, seed=seed)
        i, j = key.split("-")
        Rw[i], Tw[i] = np.eye(3), np.zeros(3)                # world = camera i
        Rw[j], Tw[j] = p.R, p.t
        pairs[key] = p
    with h5py.File(scene / "matches.h5", "w") as f:
        for k, p in pairs.items():
            f[k] = np.hstack([p.x1, p.x2])
    with h5py.File(scene / "match_conf.h5", "w") as f:
        for k, p in pairs.items():
            f[k] = (1.0 - p.quality).reshape(-1, 1)            # ratios, lower is better
    with h5py.File(scene / "K1_K2.h5", "w") as f:
        for k, p in pairs.items():
            f[k] = np.stack([p.K1, p.K2])[None]
    with h5py.File(scene / "R.h5", "w") as f:
        for k, v in Rw.items():
            f[k] = v
    with h5py.File(scene / "T.h5", "w") as f:
        for k, v in Tw.items():
            f[k] = v.reshape(3, 1)
    return pairs


def test_pairs_phototourism_fixture(tmp_path, capsys):
    pairs = _write_phototourism(tmp_path / "pt" / "val" / "scene1")
    rc, out, err = run(capsys, "pairs", "--dataset", "phototourism", "--root", tmp_path / "pt", "--ratio", "0.9",
                       "--out", tmp_path / "pt.npz", "--json", "--no-progress")
    assert rc == 0, err
    assert json.loads(out)["shipped"] == 2
    recs = load_pair_set(tmp_path / "pt.npz")
    assert [r.name for r in recs] == ["phototourism/scene1/a-b", "phototourism/scene1/c-d"]
    for r, p in zip(recs, pairs.values()):
        keep = (1.0 - p.quality) < 0.9
        assert r.n == keep.sum() and np.all(np.diff(r.quality) <= 0)        # filtered, best first
        assert np.allclose(r.R, p.R) and np.allclose(r.t, p.t) and np.allclose(r.K2, p.K2)
        assert r.gap == 0
    # the set is usable: nefsac recovers the synthetic poses
    rc, out, err = run(capsys, "eval", tmp_path / "pt.npz", "--methods", "nefsac", "--out", tmp_path / "ev",
                       "--json", "--no-progress", "--no-warmup")
    assert rc == 0, err
    assert json.loads(out)["summary"]["nefsac"]["auc@10"] > 50


# ------------------------------------------------------------------------------------------------ eval
def _synthetic_set(path: Path, gaps=(1, 2), per_gap=3):
    recs = []
    for g in gaps:
        for s in range(per_gap):
            p = synthetic.make_pair(kind="driving", n=300, inlier_ratio=0.5, seed=10 * g + s)
            recs.append(PairRecord(name=f"syn/{g}/{s}", x1=p.x1, x2=p.x2, quality=p.quality, K1=p.K1, K2=p.K2,
                                   image_size1=p.image_size1, image_size2=p.image_size2, R=p.R, t=p.t, gap=g))
    save_pair_set(path, recs, {"dataset": "synthetic", "gaps": list(gaps)})
    return path


def test_eval_report_and_plots(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    s = _synthetic_set(tmp_path / "syn.npz")
    out = tmp_path / "ev"
    rc, so, err = run(capsys, "eval", s, "--problem", "E", "--methods",
                      "nefsac,nefsac@mag:score=magsac++,sampler=uniform,opencv-RANSAC", "--out", out, "--json",
                      "--no-progress")
    assert rc == 0, err
    res = json.loads(so)
    assert set(res["summary"]) == {"nefsac", "mag", "opencv-RANSAC"} and res["pairs"] == 6
    assert res["summary"]["nefsac"]["auc@20"] > 50
    md = (out / "report.md").read_text()
    assert "| nefsac | 6 |" in md and "| mag | 6 |" in md and "| opencv-RANSAC | 6 |" in md
    assert "AUC@5" in md and "AUC@10 by frame gap" in md
    for png in ("rotation_cdf.png", "translation_cdf.png", "runtime_cdf.png", "gap_nefsac_vs_mag.png",
                "gap_nefsac_vs_opencv-RANSAC.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png
        assert f"]({png})" in md
    per_pair = json.loads((out / "results.json").read_text())["per_pair"]
    assert len(per_pair["mag"]) == 6 and per_pair["nefsac"][0]["models"] > 0
    assert per_pair["nefsac"][0]["cpu_seconds"] > 0 and per_pair["nefsac"][0]["wall_seconds"] > 0
    # --replot re-renders the report and plots from results.json without estimating
    (out / "report.md").unlink()
    (out / "rotation_cdf.png").unlink()
    rc, so, err = run(capsys, "eval", "--replot", out, "--no-progress")
    assert rc == 0, err
    assert (out / "report.md").read_text().count("| nefsac | 6 |") == 1 and (out / "rotation_cdf.png").exists()


def test_eval_reports_a_filter_that_went_unused(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    s = _synthetic_set(tmp_path / "syn.npz", gaps=(1,), per_gap=3)   # easy pairs: PROSAC converges first
    out = tmp_path / "evf"
    rc, so, err = run(capsys, "eval", s, "--methods", "nefsac@flt:filter=driving,sampler=prosac,"
                      "nefsac@fixed:filter=driving,"
                      "sampler=uniform,filter_mode=fixed", "--out", out, "--no-progress")
    assert rc == 0, err
    assert "flt: filter used in 0 of 3 pairs" in so and "fixed: filter" not in so, so
    md = (out / "report.md").read_text()
    assert "Filters: `flt`: used in 0 of 3 pairs" in md
    per_pair = json.loads((out / "results.json").read_text())["per_pair"]
    assert [r["filter_used"] for r in per_pair["flt"]] == [False] * 3
    assert [r["filter_used"] for r in per_pair["fixed"]] == [True] * 3


@need_kitti
def test_eval_kitti_set_fundamental(kitti_set, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    rc, so, err = run(capsys, "eval", kitti_set[0], "--problem", "F", "--methods", "nefsac,opencv-RANSAC",
                      "--out", tmp_path / "evF", "--no-progress")
    assert rc == 0, err
    assert "| nefsac | 3 |" in so and "| opencv-RANSAC | 3 |" in so          # opencv-RANSAC -> FM_RANSAC for F
    assert (tmp_path / "evF" / "report.md").exists() and (tmp_path / "evF" / "runtime_cdf.png").exists()


# ------------------------------------------------------------------------------------------------ pose
@need_kitti
def test_pose_kitti_with_K_and_show(tmp_path, capsys):
    im1, im2 = KITTI_SEQ / "image_0" / "000010.png", KITTI_SEQ / "image_0" / "000012.png"
    show = tmp_path / "matches.png"
    rc, out, err = run(capsys, "pose", im1, im2, "--K", KITTI_K, "--show", show, "--max-features", "2000")
    assert rc == 0, err
    assert "R =" in out and "t =" in out and "inliers" in out and "ms" in out
    assert show.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import cv2
    img = cv2.imread(str(show))
    assert img.shape[1] == 2 * 1226 and img.shape[0] == 370
    rc, out, err = run(capsys, "pose", im1, im2, "--calib", KITTI_SEQ / "calib.txt", "--json",
                       "--max-features", "2000")
    assert rc == 0, err
    res = json.loads(out)
    assert res["success"] and res["inliers"] > 100 and res["rotation_deg"] < 2.0
    assert abs(res["t"][2]) > 0.95 and res["timings_ms"]["estimation"] > 0       # driving forward
    assert len(res["inlier_mask"]) == res["matches"] == len(res["x1"]) == len(res["x2"])
    assert sum(res["inlier_mask"]) == res["inliers"]
    # the default filter='auto': the driving model for KITTI's wide camera, reported as a filter of the run
    assert res["options"]["filter"] == "auto" and res["stats"]["filter_model"] == "driving"
    assert set(res["filter"]) >= {"used", "batches"}
    rc, out, err = run(capsys, "pose", im1, im2, "--calib", KITTI_SEQ / "calib.txt", "--json",
                       "--max-features", "2000", "--filter", "none")   # the plain estimator: no filter
    res = json.loads(out)
    assert rc == 0 and res["success"] and res["filter"] is None and "filter_model" not in res["stats"]
    # an easy pair with a filter under PROSAC: PROSAC converges before the adaptive rule switches it on, and pose
    # says so
    rc, out, err = run(capsys, "pose", im1, im2, "--K", KITTI_K, "--filter", "driving", "--max-features", "2000",
                       "-o", "sampler=prosac")
    assert rc == 0, err
    assert "filter: driving not used: PROSAC converged first" in out, out
    rc, out, err = run(capsys, "pose", im1, im2, "--K", KITTI_K, "--filter", "driving", "--max-features", "2000",
                       "-o", "sampler=prosac", "--json")
    res = json.loads(out)
    assert res["filter"]["used"] is False and "PROSAC" in res["filter"]["reason"]
    assert res["stats"]["filter_batches"] == 0
    rc, out, err = run(capsys, "pose", im1, im2, "--K", KITTI_K, "--max-features", "2000", "--json",
                       "--filter", "driving", "-o", "sampler=uniform", "-o", "filter_mode=fixed")
    res = json.loads(out)
    assert res["filter"]["used"] is True and res["filter"]["batches"] > 0 and "reason" not in res["filter"]


# ------------------------------------------------------------------------------------------------ errors
def test_errors_one_line(tmp_path, capsys):
    rc, out, err = run(capsys, "eval", tmp_path / "missing.npz", "--out", tmp_path / "o")
    assert rc != 0 and "missing.npz" in one_line_error(err)
    s = _synthetic_set(tmp_path / "syn.npz", gaps=(1,), per_gap=1)
    rc, out, err = run(capsys, "eval", "--out", tmp_path / "o")
    assert rc == 2 and "SET" in one_line_error(err)
    rc, out, err = run(capsys, "eval", s, "--methods", "nefsac,ransac9000", "--out", tmp_path / "o")
    assert rc != 0 and "ransac9000" in one_line_error(err)
    rc, out, err = run(capsys, "eval", s, "--methods", "nefsac:bogus=1", "--out", tmp_path / "o")
    assert rc != 0 and "bogus" in one_line_error(err)
    rc, out, err = run(capsys, "eval", s, "--methods", "nefsac:max_iterations=abc", "--out", tmp_path / "o")
    assert rc != 0 and "max_iterations" in one_line_error(err)
    rc, out, err = run(capsys, "eval", s, "--methods", "nefsac:score=nope", "--out", tmp_path / "o")
    assert rc != 0 and "score" in one_line_error(err)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    rc, out, err = run(capsys, "eval", tmp_path / "junk.npz", "--out", tmp_path / "o")
    assert rc != 0 and "junk.npz" in one_line_error(err)
    rc, out, err = run(capsys, "pose", tmp_path / "nope1.png", tmp_path / "nope2.png", "--K", KITTI_K)
    assert rc != 0 and "nope1.png" in one_line_error(err)
    img = tmp_path / "a.png"
    import cv2
    cv2.imwrite(str(img), np.zeros((20, 20), np.uint8))
    rc, out, err = run(capsys, "pose", img, img, "--K", "1,2,x")
    assert rc != 0 and "--K" in one_line_error(err)
    rc, out, err = run(capsys, "pose", img, img, "--K", "1,2,3,4,5")
    assert rc != 0 and "--K" in one_line_error(err)
    rc, out, err = run(capsys, "pose", img, img)
    assert rc != 0 and "--K" in one_line_error(err)
    rc, out, err = run(capsys, "pose", img, img, "--calib", tmp_path / "nocalib.txt")
    assert rc != 0 and "nocalib.txt" in one_line_error(err)
    rc, out, err = run(capsys, "pairs", "--dataset", "kitti", "--root", tmp_path / "nokitti", "--out", tmp_path / "x.npz")
    assert rc != 0 and "nokitti" in one_line_error(err)
    rc, out, err = run(capsys, "pairs", "--dataset", "kitti", "--root", tmp_path, "--gaps", "5-1",
                       "--out", tmp_path / "x.npz")
    assert rc == 2 and "--gaps" in one_line_error(err)
    rc, out, err = run(capsys, "pairs", "--dataset", "nosuch", "--root", tmp_path, "--out", tmp_path / "x.npz")
    assert rc == 2 and "--dataset" in one_line_error(err)


def test_train_delegates_or_explains(capsys):
    try:
        import nefsac.train.cli  # noqa: F401
    except Exception:  # noqa: BLE001
        rc, out, err = run(capsys, "train", "--epochs", "1")
        assert rc == 2 and "pip install nefsac[train]" in one_line_error(err)
    else:
        rc, out, err = run(capsys, "train", "--help")
        assert rc == 0 and "usage" in out.lower()


def test_module_entry_point_subprocess(tmp_path):
    import nefsac  # the subprocess imports the same package (the installed one in CI, python/ in development)
    pkg_parent = str(Path(nefsac.__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=pkg_parent + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-m", "nefsac", "eval", str(tmp_path / "gone.npz"), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, env=env, timeout=60)
    assert p.returncode == 2 and "gone.npz" in one_line_error(p.stderr)
    p = subprocess.run([sys.executable, "-m", "nefsac", "--version"], capture_output=True, text=True, env=env,
                       timeout=60)
    assert p.returncode == 0 and "nefsac" in p.stdout


def test_progress_without_tqdm(monkeypatch, capsys):
    from nefsac import cli
    monkeypatch.setitem(sys.modules, "tqdm", None)          # import tqdm -> ImportError
    assert list(cli._progress(range(5), desc="work")) == [0, 1, 2, 3, 4]
    assert "work: 5/5" in capsys.readouterr().err
