"""The Ray engine of nefsac.colmap on a local cluster (2 workers on the loopback), against the threads engine."""
import shutil
import time

import numpy as np
import pytest

pytest.importorskip("pycolmap")
ray = pytest.importorskip("ray")

from nefsac import colmap, distributed  # noqa: E402
from nefsac.colmap_synthetic import make_synthetic_database  # noqa: E402

OPTS = colmap.VerifyOptions(filter=None, chunk_size=5)


@pytest.fixture(scope="module")
def dbs(tmp_path_factory):
    d = tmp_path_factory.mktemp("ray")
    base = d / "base.db"
    make_synthetic_database(base, num_images=7, seed=5, outlier_ratio=0.4)  # 21 pairs: 5 tasks
    ref = d / "threads.db"
    shutil.copy(base, ref)
    colmap.verify_database(ref, options=OPTS.replace(chunk_size=64), threads=2, progress=False)
    return base, colmap.read_geometries(ref)


def test_ray_writes_the_rows_of_the_threads_engine(cluster, dbs, tmp_path):
    base, want = dbs
    db = tmp_path / "ray.db"
    shutil.copy(base, db)
    s = colmap.verify_database(db, options=OPTS, threads=2, engine="ray", progress=False)
    assert s.pairs == 21 and s.verified == 21
    assert colmap.read_geometries(db) == want
    assert not (tmp_path / "ray.db.nefsac-shards").exists()  # removed once the run completed


def test_ray_reports_match_the_threads_engine(cluster, dbs, tmp_path):
    base, want = dbs
    reports = {}
    for engine in ("threads", "ray"):
        for keep in ((), ("stats", "inlier_matches")):
            db = tmp_path / f"{engine}{len(keep)}.db"
            shutil.copy(base, db)
            s = colmap.verify_database(db, options=OPTS, threads=2, engine=engine, progress=False,
                                       return_reports=True, keep=keep)
            assert colmap.read_geometries(db) == want
            reports[engine, len(keep)] = {g.pair_id: g for g in s.reports}
    for n in (0, 2):
        thr, ray_ = reports["threads", n], reports["ray", n]
        assert thr.keys() == ray_.keys() and len(thr) == 21
        for pid, g in thr.items():
            r = ray_[pid]
            assert (g.config, g.reason, g.num_inliers, g.stats) == (r.config, r.reason, r.num_inliers, r.stats)
            assert (g.inlier_matches is None) == (n == 0) and r.E is None
            if n:
                assert np.array_equal(g.inlier_matches, r.inlier_matches) and g.stats is not None
    assert all(g.stats is None for g in reports["ray", 0].values())


def test_ray_recovers_from_a_killed_worker(kill_first_worker, cluster, dbs, tmp_path):
    base, want = dbs
    db = tmp_path / "kill.db"
    shutil.copy(base, db)
    s = distributed.verify_database_ray(db, options=OPTS, workers=2, progress=False, on_chunk=kill_first_worker,
                                        in_flight=1)
    assert kill_first_worker.killed and s.pairs == 21
    assert colmap.read_geometries(db) == want


def test_ray_killed_driver_resumes_from_its_shards(cluster, dbs, tmp_path):
    base, want = dbs
    db = tmp_path / "resume.db"
    shutil.copy(base, db)
    shards = tmp_path / "shards"

    class Killed(Exception):
        pass

    seen = []

    def stop(n):
        seen.append(n)
        if len(seen) == 2:
            raise Killed

    with pytest.raises(Killed):
        distributed.verify_database_ray(db, options=OPTS, workers=2, progress=False, shard_dir=shards,
                                        on_chunk=stop)
    assert len(list(shards.glob("shard-*.npz"))) == 2
    partial = colmap.read_geometries(db)
    assert len(partial) == 10 and all(partial[p] == want[p] for p in partial)
    # the rows of one shard lost (the driver died between the shard and its transaction): merged again
    con = __import__("sqlite3").connect(db)
    con.execute("DELETE FROM two_view_geometries WHERE pair_id = ?", (min(partial),))
    con.commit()
    con.close()
    resumed = []
    s = distributed.verify_database_ray(db, options=OPTS, workers=2, progress=False, shard_dir=shards,
                                        on_chunk=resumed.append)
    assert sum(resumed) == 11  # only the pairs without a row or a shard were verified again
    assert s.pairs == 21 and colmap.read_geometries(db) == want
    assert not shards.exists()


def test_shard_round_trip_and_bad_shard(tmp_path, dbs):
    base, _ = dbs
    with colmap.ColmapDatabase(base) as d:
        tasks = d.tasks([(p, None) for p in next(d.iter_pair_ids(3))])
    geoms = colmap.verify_tasks(tasks, OPTS) + [colmap._degenerate(99, "too_few_matches", 3)]
    distributed.write_shard(tmp_path / "s.npz", geoms)
    back = distributed.read_shard(tmp_path / "s.npz")
    assert len(back) == 4 and all(a.same_as(b) for a, b in zip(geoms, back))
    assert [g.stats for g in back] == [g.stats for g in geoms] and back[0].stats["E_inliers"] >= 0
    assert back[3].stats is None and [g.num_inliers for g in back] == [g.num_inliers for g in geoms]
    (tmp_path / "bad.npz").write_bytes(b"junk")
    with pytest.raises(ValueError, match="not a nefsac shard"):
        distributed.read_shard(tmp_path / "bad.npz")
