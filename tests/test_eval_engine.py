"""``nefsac eval --engine threads|ray``: the per-pair results of the default in-process loop, whatever the engine,
the worker count or the chunking; the memory-heavy fields (masks, stats) only when asked for."""
import json

import numpy as np
import pytest

from nefsac import distributed, synthetic
from nefsac.cli import main
from nefsac.eval.methods import parse_methods
from nefsac.eval.sets import PairRecord, save_pair_set

SPECS = ["nefsac", "nefsac@mag:score=magsac++,sampler=uniform"]
SAME = ("name", "R_err", "t_err", "inliers", "models", "iterations", "error", "filter_used")


def _records(n=6):
    recs = []
    for s in range(n):
        p = synthetic.make_pair(kind="driving", n=200, inlier_ratio=0.5, seed=300 + s)
        recs.append(PairRecord(name=f"syn/{s}", x1=p.x1, x2=p.x2, quality=p.quality, K1=p.K1, K2=p.K2,
                               image_size1=p.image_size1, image_size2=p.image_size2, R=p.R, t=p.t, gap=1))
    return recs


@pytest.fixture(scope="module")
def pair_set(tmp_path_factory):
    path = tmp_path_factory.mktemp("evset") / "syn.npz"
    save_pair_set(path, _records(), {"dataset": "synthetic"})
    return path


def _eval(tmp_path, capsys, pair_set, name, *extra):
    out = tmp_path / name
    rc = main(["eval", str(pair_set), "--methods", ",".join(SPECS), "--out", str(out), "--json", "--no-progress",
               *extra])
    so, err = capsys.readouterr()
    assert rc == 0, err
    return json.loads((out / "results.json").read_text())["per_pair"], json.loads(so)


def _same(a, b):
    assert set(a) == set(b)
    for label in a:
        assert len(a[label]) == len(b[label])
        for ra, rb in zip(a[label], b[label]):
            assert {k: ra[k] for k in SAME} == {k: rb[k] for k in SAME}, label


@pytest.fixture(scope="module")
def default_run(tmp_path_factory, pair_set):
    out = tmp_path_factory.mktemp("evdef") / "ev"
    assert main(["eval", str(pair_set), "--methods", ",".join(SPECS), "--out", str(out), "--no-progress"]) == 0
    return json.loads((out / "results.json").read_text())["per_pair"]


def test_threads_engine_matches_the_default_loop(tmp_path, capsys, pair_set, default_run):
    got, summary = _eval(tmp_path, capsys, pair_set, "thr", "--engine", "threads", "--workers", "2",
                         "--chunk-size", "2")
    _same(got, default_run)
    assert summary["pairs"] == 6 and got["nefsac"][0]["inliers"] > 50
    assert all(r["cpu_seconds"] > 0 for r in got["nefsac"])
    md = (tmp_path / "thr" / "report.md").read_text()
    assert "Engine: threads (2 workers, 2 pairs per task); ms: CPU time of the worker's thread." in md


def test_engine_flags_need_an_engine(tmp_path, capsys, pair_set):
    for extra in (["--workers", "2"], ["--address", "auto"], ["--chunk-size", "3"],
                  ["--engine", "threads", "--address", "auto"]):
        rc = main(["eval", str(pair_set), "--methods", "nefsac", "--out", str(tmp_path / "x"), *extra])
        _, err = capsys.readouterr()
        assert rc == 2 and ("--engine" in err), (extra, err)


def test_keep_adds_masks_and_stats_only_when_asked():
    recs = _records(3)
    methods = parse_methods(SPECS + ["opencv-RANSAC"], "E")
    lean = distributed.evaluate(recs, SPECS + ["opencv-RANSAC"], "E", 1.0, workers=1, methods=methods)
    full = distributed.evaluate(recs, SPECS + ["opencv-RANSAC"], "E", 1.0, workers=1, methods=methods,
                                keep=("mask", "stats"))
    _same(lean, full)
    for label in lean:
        for a, b in zip(lean[label], full[label]):
            assert "inlier_mask" not in a and "stats" not in a
            assert b["inlier_mask"].dtype == bool and b["inlier_mask"].shape == (a["n"],)
            assert int(b["inlier_mask"].sum()) == a["inliers"]
    assert full["nefsac"][0]["stats"]["models_evaluated"] == full["nefsac"][0]["models"]
    assert full["opencv-RANSAC"][0]["stats"] is None  # peers report no stats
    with pytest.raises(ValueError, match="keep"):
        distributed.evaluate(recs, SPECS, keep=("bogus",))


def test_map_chunks_checks_its_arguments():
    with pytest.raises(ValueError, match="engine"):
        distributed.map_chunks(distributed.EvalWorker, (), [], engine="dask")
    with pytest.raises(ValueError, match="workers"):
        distributed.map_chunks(distributed.EvalWorker, (), [], workers=-1)
    with pytest.raises(ValueError, match="chunk_size"):
        distributed.map_chunks(distributed.EvalWorker, (), [], chunk_size=0)
    with pytest.raises(ValueError, match="address"):
        distributed.map_chunks(distributed.EvalWorker, (), [], address="auto")


# ------------------------------------------------------------------------------------------------ Ray


def test_ray_engine_matches_the_default_loop(cluster, tmp_path, capsys, pair_set, default_run):
    got, summary = _eval(tmp_path, capsys, pair_set, "ray", "--engine", "ray", "--workers", "2", "--chunk-size", "2")
    _same(got, default_run)
    assert summary["pairs"] == 6
    assert "Engine: ray (2 workers, 2 pairs per task)" in (tmp_path / "ray" / "report.md").read_text()


def test_ray_engine_recovers_from_a_killed_actor(kill_first_worker, cluster, pair_set, default_run):
    from nefsac.eval.sets import load_pair_set
    got = distributed.evaluate(load_pair_set(pair_set), SPECS, "E", 1.0, engine="ray", workers=2, chunk_size=1,
                               on_chunk=kill_first_worker)
    assert kill_first_worker.killed
    _same(got, default_run)


def test_ray_engine_keep_ships_masks_only_when_asked(cluster):
    recs = _records(2)
    lean = distributed.evaluate(recs, ["nefsac"], "E", 1.0, engine="ray", workers=2, chunk_size=1)
    full = distributed.evaluate(recs, ["nefsac"], "E", 1.0, engine="ray", workers=2, chunk_size=1, keep=("mask",))
    _same(lean, full)
    assert "inlier_mask" not in lean["nefsac"][0] and "stats" not in full["nefsac"][0]
    assert [int(np.sum(r["inlier_mask"])) for r in full["nefsac"]] == [r["inliers"] for r in lean["nefsac"]]
