"""``nefsac train --engine threads|ray``: the labelled pool of the default in-process loop, array for array, whatever
the engine, the worker count or the chunking (each pair's samples are seeded from (seed, the pair's index))."""
import sys

import numpy as np
import pytest

from nefsac import distributed
from nefsac.train import dataset as D

KW = dict(samples_per_pair=96, seed=3, near_fraction=0.2)


def _tiny(rec):
    """A pair too small to sample (skipped by every engine: the later pairs keep their indices)."""
    return D.PairRecord("tiny", rec.x1[:3], rec.x2[:3], rec.K1, rec.K2, rec.size1, rec.size2, rec.R, rec.t,
                        source="synthetic")


@pytest.fixture(scope="module")
def records():
    recs = D.synthetic_pairs("driving", 5, seed=1)
    recs.insert(2, _tiny(recs[0]))
    return recs


@pytest.fixture(scope="module")
def default_pools(records):
    return {p: D.build_pool(records, p, **KW) for p in "EF"}


def _same_pool(a, b):
    assert a.problem == b.problem and a.names == b.names and a.summary == b.summary
    assert a.inputs.dtype == b.inputs.dtype and a.inputs.shape == b.inputs.shape
    assert a.inputs.tobytes() == b.inputs.tobytes()
    assert a.pair_id.dtype == b.pair_id.dtype and a.pair_id.tobytes() == b.pair_id.tobytes()
    assert set(a.errors) == set(b.errors) == set(D.ERROR_KEYS)
    for k in a.errors:
        assert a.errors[k].dtype == b.errors[k].dtype and a.errors[k].tobytes() == b.errors[k].tobytes(), k


@pytest.mark.parametrize("problem", ["E", "F"])
@pytest.mark.parametrize("workers,chunk", [(1, 1), (2, 2), (2, 16), (0, 4)])
def test_threads_engine_gives_the_default_pool(records, default_pools, problem, workers, chunk):
    got = D.build_pool(records, problem, engine="threads", workers=workers, chunk_size=chunk, **KW)
    _same_pool(got, default_pools[problem])
    assert "tiny" not in got.names and len(got.names) == len(records) - 1


def test_the_comparison_sees_a_different_seed(records, default_pools):
    other = D.build_pool(records, "E", engine="threads", workers=2, chunk_size=2, **{**KW, "seed": 4})
    with pytest.raises(AssertionError):
        _same_pool(other, default_pools["E"])


def test_label_pair_is_seeded_by_the_pair_index(records):
    a = D.label_pair(records[3], 3, "E", 64, seed=3)
    b = D.label_pair(records[3], 3, "E", 64, seed=3, threads=1)
    c = D.label_pair(records[3], 4, "E", 64, seed=3)
    assert a[0].tobytes() == b[0].tobytes()
    assert a[0].tobytes() != c[0].tobytes()
    assert D.label_pair(records[2], 2, "E", 64) is None  # the tiny pair


def test_real_motion_pool(shared_data, monkeypatch):
    monkeypatch.setenv("NEFSAC_SHARED", str(shared_data.parent))
    recs = D.pose_pairs("driving", 3, seed=2)
    assert recs
    ref = D.build_pool(recs, "F", **KW)
    _same_pool(D.build_pool(recs, "F", engine="threads", workers=2, chunk_size=1, **KW), ref)


def test_build_pool_checks_the_engine_arguments(records):
    for kw, word in ((dict(workers=2), "workers"), (dict(address="auto"), "address"),
                     (dict(chunk_size=4), "chunk_size"), (dict(engine="threads", address="auto"), "address"),
                     (dict(engine="spark"), "engine"), (dict(engine="threads", chunk_size=0), "chunk_size"),
                     (dict(engine="threads", workers=-1), "workers")):
        with pytest.raises(ValueError, match=word):
            D.build_pool(records, "E", samples_per_pair=8, **kw)


# ------------------------------------------------------------------------------------------------ the CLI

def _train(tmp_path, name, *extra):
    from nefsac.train.cli import main
    out = tmp_path / f"{name}.npz"
    rc = main(["--problem", "E", "--domain", "driving", "--data", "synthetic", "--synthetic-pairs", "4",
               "--pairs", "0", "--samples-per-pair", "64", "--max-steps", "2", "--eval-every", "2", "--threads", "1",
               "--no-progress", "--out", str(out), "--save-pool", str(tmp_path / f"{name}-pool.npz"), *extra])
    return rc, out, tmp_path / f"{name}-pool.npz"


def test_cli_engine_saves_the_default_pool(tmp_path):
    pytest.importorskip("torch")
    from nefsac.filter import SampleFilter
    rc, _, ref = _train(tmp_path, "default")
    assert rc == 0
    rc, out, got = _train(tmp_path, "thr", "--engine", "threads", "--workers", "2", "--chunk-size", "1")
    assert rc == 0
    a, b = D.Pool.load(ref), D.Pool.load(got)
    a.summary.pop("pool_file"), b.summary.pop("pool_file")
    _same_pool(a, b)
    assert "'engine': 'threads'" in str(SampleFilter.load(out).meta)


def test_cli_engine_flags(tmp_path, capsys, monkeypatch):
    from nefsac.train.cli import main
    base = ["--problem", "E", "--domain", "driving", "--data", "synthetic", "--out", str(tmp_path / "m.npz")]
    pool = tmp_path / "pool.npz"
    D.build_pool(D.synthetic_pairs("driving", 1, seed=1), "E", samples_per_pair=8).save(pool)
    for extra, msg in ((["--workers", "2"], "--workers needs --engine threads|ray"),
                       (["--address", "auto"], "--address needs --engine threads|ray"),
                       (["--chunk-size", "3"], "--chunk-size needs --engine threads|ray"),
                       (["--engine", "threads", "--address", "auto"], "--address needs --engine ray"),
                       (["--engine", "threads", "--data", str(pool)], "labelled pool already")):
        assert main(base + extra) == 2, extra
        _, err = capsys.readouterr()
        assert msg in err and err.startswith("nefsac train: "), (extra, err)
    for extra in (["--workers", "-1"], ["--chunk-size", "0"], ["--engine", "spark"]):
        with pytest.raises(SystemExit) as e:
            main(base + extra)
        assert e.value.code == 2
        capsys.readouterr()
    monkeypatch.setitem(sys.modules, "ray", None)  # Ray not installed
    assert main(base + ["--engine", "ray"]) == 2
    _, err = capsys.readouterr()
    assert "nefsac[distributed]" in err


def test_top_level_cli_exit_code(tmp_path, capsys):
    pytest.importorskip("torch")
    from nefsac.cli import main
    assert main(["train", "--problem", "E", "--domain", "driving", "--address", "auto",
                 "--out", str(tmp_path / "m.npz")]) == 2
    assert "--address needs --engine" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------------ Ray


def test_ray_engine_gives_the_default_pool(cluster, records, default_pools):
    for problem in "EF":
        got = D.build_pool(records, problem, engine="ray", workers=2, chunk_size=2, **KW)
        _same_pool(got, default_pools[problem])


def test_ray_engine_recovers_from_a_killed_actor(kill_first_worker, cluster, records, default_pools):
    got = distributed.label_pool(records, "E", engine="ray", workers=2, chunk_size=1, on_chunk=kill_first_worker, **KW)
    assert kill_first_worker.killed
    ref = [D.label_pair(r, i, "E", **KW) for i, r in enumerate(records)]
    assert len(got) == len(ref) and got[2] is None
    for g, r in zip(got, ref):
        if r is not None:
            assert g[0].tobytes() == r[0].tobytes()
            assert all(g[1][k].tobytes() == r[1][k].tobytes() for k in D.ERROR_KEYS)
