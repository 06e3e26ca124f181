"""The Ray engine of nefsac.colmap on a local cluster (2 workers on the loopback), against the threads engine."""
import os
import shutil
import signal
import time

import pytest

pytest.importorskip("pycolmap")
ray = pytest.importorskip("ray")

from nefsac import colmap, distributed  # noqa: E402
from nefsac.colmap_synthetic import make_synthetic_database  # noqa: E402

OPTS = colmap.VerifyOptions(filter=None, chunk_size=5)


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    yield
    ray.shutdown()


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


def test_ray_recovers_from_a_killed_worker(cluster, dbs, tmp_path):
    base, want = dbs
    db = tmp_path / "kill.db"
    shutil.copy(base, db)
    killed = []

    def kill_one(n):
        if not killed:
            pid = distributed.worker_pids()[0]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    s = distributed.verify_database_ray(db, options=OPTS, workers=2, progress=False, on_chunk=kill_one,
                                        in_flight=1)
    assert killed and s.pairs == 21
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
    (tmp_path / "bad.npz").write_bytes(b"junk")
    with pytest.raises(ValueError, match="not a nefsac shard"):
        distributed.read_shard(tmp_path / "bad.npz")
