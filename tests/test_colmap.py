"""nefsac.colmap: two-view verification of COLMAP databases (synthetic databases written through pycolmap)."""
import os
import shutil
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

pycolmap = pytest.importorskip("pycolmap")

from nefsac import colmap  # noqa: E402
from nefsac.colmap_synthetic import make_synthetic_database  # noqa: E402

FAST = dict(filter=None)  # the synthetic pairs are easy: the filter's adaptive rule would not switch on anyway


def _rel(gt, i1, i2):
    R1, t1 = gt["poses"][i1 - 1]
    R2, t2 = gt["poses"][i2 - 1]
    R = R2 @ R1.T
    return R, t2 - R @ t1


def _angle(R):
    return np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


@pytest.fixture(scope="module")
def base_db(tmp_path_factory):
    p = tmp_path_factory.mktemp("colmap") / "base.db"
    gt = make_synthetic_database(p, num_images=6, seed=1)
    return p, gt


def _copy(src, tmp_path, name="db.db"):
    dst = tmp_path / name
    shutil.copy(src, dst)
    return dst


def test_calibrated_rows_read_by_pycolmap_with_the_true_poses(base_db, tmp_path):
    path, gt = base_db
    db = _copy(path, tmp_path)
    s = colmap.verify_database(db, options=colmap.VerifyOptions(**FAST), threads=2, progress=False)
    assert s.pairs == 15 and s.verified == 15 and s.configs == {"CALIBRATED": 15}
    d = pycolmap.Database.open(str(db))
    pids, geoms = d.read_two_view_geometries()
    d.close()
    assert len(pids) == 15
    for pid, g in zip(pids, geoms):
        assert g.config == pycolmap.TwoViewGeometryConfiguration.CALIBRATED
        i1, i2 = colmap.images_from_pair_id(pid)
        R, t = _rel(gt, i1, i2)
        pose = g.cam2_from_cam1
        assert _angle(pose.rotation.matrix() @ R.T) < 0.5
        assert np.degrees(np.arccos(np.clip(pose.translation @ t / np.linalg.norm(t), -1, 1))) < 1.0
        im = np.asarray(g.inlier_matches)
        assert im.shape[0] >= 150 and (im[:, 0] == im[:, 1]).mean() > 0.98  # the synthetic inliers pair equal ids


@pytest.mark.parametrize("kw, expect", [
    (dict(planar=True), {"PLANAR"}),
    (dict(rotation_only=True), {"PANORAMIC"}),
    (dict(prior_focal_length=False), {"UNCALIBRATED"}),
    (dict(model="OPENCV"), {"CALIBRATED"}),
    (dict(model="SIMPLE_RADIAL"), {"CALIBRATED"}),
])
def test_configurations(tmp_path, kw, expect):
    db = tmp_path / "c.db"
    make_synthetic_database(db, num_images=4, seed=2, **kw)
    s = colmap.verify_database(db, options=colmap.VerifyOptions(**FAST), threads=1, progress=False)
    assert set(s.configs) == expect, s.line()


def test_distorted_keypoints_are_undistorted_before_E(tmp_path):
    """With a strongly distorting camera, E on raw keypoints loses inliers; undistorted it keeps them."""
    db = tmp_path / "d.db"
    gt = make_synthetic_database(db, num_images=3, seed=4, model="SIMPLE_RADIAL",
                                 params=[900.0, 512.0, 384.0, -0.25], outlier_ratio=0.2)
    with colmap.ColmapDatabase(db) as d:
        tasks = d.tasks([(p, None) for p in next(d.iter_pair_ids(10))])
    o = colmap.VerifyOptions(threshold=1.0, **FAST)
    for t in tasks:
        g = colmap.verify_pair(t, o)
        raw = colmap.PairTask(**{**t.__dict__, "x1": t.raw1, "x2": t.raw2})
        g_raw = colmap.verify_pair(raw, o)
        assert g.config_name == "CALIBRATED" and g.inlier_matches.shape[0] > 1.08 * g_raw.inlier_matches.shape[0]
        i1, i2 = colmap.images_from_pair_id(t.pair_id)
        R, _ = _rel(gt, i1, i2)
        Rq = pycolmap.Rotation3d(np.r_[g.qvec[1:], g.qvec[:1]]).matrix()
        assert _angle(Rq @ R.T) < 0.3


def test_undistort_points_camera_dict_matches_pycolmap():
    cam = {"model": "OPENCV", "width": 640, "height": 480, "params": [500, 510, 320, 240, -0.2, 0.05, 0.001, 0.0]}
    x = np.array([[10.0, 20.0], [320.0, 240.0], [600.0, 400.0]])
    u, K = colmap.undistort_points(cam, x)
    pc = pycolmap.Camera(model="OPENCV", width=640, height=480, params=cam["params"])
    n = (np.linalg.inv(K) @ np.c_[u, np.ones(3)].T).T
    back = np.asarray(pc.img_from_cam(np.ascontiguousarray(n)))
    assert np.allclose(back, x, atol=1e-6)
    assert np.allclose(u[1], [320, 240])
    with pytest.raises(ValueError, match="camera"):
        colmap.undistort_points({"model": "OPENCV", "width": 640, "height": 480, "params": [1, 2]}, x)


def test_results_do_not_depend_on_threads_or_chunking(base_db, tmp_path):
    path, _ = base_db
    rows = []
    for threads, chunk in ((1, 256), (2, 4), (2, 1)):
        db = _copy(path, tmp_path, f"t{threads}_{chunk}.db")
        colmap.verify_database(db, options=colmap.VerifyOptions(chunk_size=chunk, **FAST), threads=threads,
                               progress=False)
        rows.append(colmap.read_geometries(db))
    assert rows[0] == rows[1] == rows[2]
    db = _copy(path, tmp_path, "seed.db")
    colmap.verify_database(db, options=colmap.VerifyOptions(seed=7, **FAST), threads=2, progress=False)
    other = colmap.read_geometries(db)
    assert other.keys() == rows[0].keys() and other != rows[0]  # the seed changes the estimates


def test_reports_keep_only_the_fields_asked_for(base_db, tmp_path):
    path, _ = base_db
    opts = colmap.VerifyOptions(**FAST)
    db = _copy(path, tmp_path, "plain.db")
    s = colmap.verify_database(db, options=opts, threads=2, progress=False)
    assert s.reports is None  # the default keeps the counts alone
    rows = colmap.read_geometries(db)
    runs = {}
    for keep in (colmap.KEEP_FIELDS, (), ("stats",)):
        d = _copy(path, tmp_path, f"keep{len(keep)}.db")
        s = colmap.verify_database(d, options=opts, threads=2, progress=False, return_reports=True, keep=keep)
        assert colmap.read_geometries(d) == rows  # the writer gets every field whatever keep says
        assert len(s.reports) == s.pairs == len(rows)
        runs[len(keep)] = {g.pair_id: g for g in s.reports}
    full, bare, stats = runs[4], runs[0], runs[1]
    for pid, g in full.items():
        b = bare[pid]
        assert g.inlier_matches.shape[0] == g.num_inliers == b.num_inliers > 0
        assert g.stats["E_inliers"] > 0 and g.qvec is not None and g.E is not None
        assert b.inlier_matches is None and b.E is b.F is b.H is b.qvec is b.tvec is b.stats is None
        assert (b.config, b.reason, b.num_matches) == (g.config, g.reason, g.num_matches)
        assert stats[pid].stats == g.stats and stats[pid].inlier_matches is None
        assert rows[pid][2] == g.inlier_matches.tobytes()
    with pytest.raises(ValueError, match="keep"):
        colmap.verify_database(db, options=opts, progress=False, keep=("masks",))
    with colmap.ColmapDatabase(path) as d:
        tasks = d.tasks([(p, None) for p in next(d.iter_pair_ids(3))])
    lean = colmap.verify_tasks(tasks, opts, keep=())
    assert all(g.inlier_matches is None and g.num_inliers > 0 for g in lean)
    assert [g.num_inliers for g in lean] == [g.num_inliers for g in colmap.verify_tasks(tasks, opts)]


def test_pair_seed_and_ids():
    assert colmap.pair_seed(0, 5) != colmap.pair_seed(0, 6) != colmap.pair_seed(1, 5)
    assert 0 <= colmap.pair_seed(2**64 - 1, 2**40) < 2**63
    pid = colmap.pair_id_from_images(7, 3)
    assert colmap.images_from_pair_id(pid) == (3, 7)


def test_killed_run_keeps_rows_and_resumes(base_db, tmp_path):
    path, _ = base_db
    ref = _copy(path, tmp_path, "ref.db")
    o = colmap.VerifyOptions(chunk_size=4, **FAST)
    colmap.verify_database(ref, options=o, threads=1, progress=False)
    want = colmap.read_geometries(ref)
    db = _copy(path, tmp_path)
    con = sqlite3.connect(db)  # a row of an earlier run, not in the first chunk, must survive the kill
    last = max(want)
    con.execute("INSERT INTO two_view_geometries (pair_id, rows, cols, data, config) VALUES (?, 0, 2, NULL, 1)",
                (last,))
    con.commit()
    con.close()

    class Killed(Exception):
        pass

    def kill(n):
        raise Killed

    with pytest.raises(Killed):
        colmap.verify_database(db, options=o, threads=1, progress=False, on_chunk=kill)
    got = colmap.read_geometries(db)
    assert len(got) == 5 and got[last] == (0, 2, None, 1, None, None, None, None, None)
    assert all(got[p] == want[p] for p in got if p != last)
    s = colmap.verify_database(db, options=o, threads=2, progress=False)  # resumes: skips the rows it has
    assert s.pairs == 10
    got = colmap.read_geometries(db)
    assert all(got[p] == want[p] for p in want if p != last) and got[last][3] == 1
    s = colmap.verify_database(db, options=o, threads=2, progress=False, overwrite=True)
    assert s.pairs == 15 and colmap.read_geometries(db) == want


def test_pairs_file_and_per_pair_threshold(base_db, tmp_path):
    path, _ = base_db
    db = _copy(path, tmp_path)
    pf = tmp_path / "pairs.txt"
    pf.write_text("# two pairs\nimg00000.png img00001.png\nimg00002.png img00001.png 0.05\n\n")
    s = colmap.verify_database(db, pairs_file=pf, options=colmap.VerifyOptions(**FAST), progress=False)
    assert s.pairs == 2
    rows = colmap.read_geometries(db)
    tight = rows[colmap.pair_id_from_images(2, 3)]
    loose = rows[colmap.pair_id_from_images(1, 2)]
    assert tight[0] < loose[0]  # the 0.05 px threshold keeps fewer inliers
    for bad, msg in (("img00000.png nope.png\n", "no image named"), ("a b c d\n", "expected"),
                     ("img00000.png img00001.png -1\n", "positive"), ("img00000.png img00000.png\n", "itself")):
        pf.write_text(bad)
        with pytest.raises(ValueError, match=msg):
            colmap.verify_database(db, pairs_file=pf, progress=False)
    with pytest.raises(ValueError, match="pairs file"):
        colmap.verify_database(db, pairs_file=tmp_path / "missing.txt", progress=False)


def test_bad_files_give_clear_errors(tmp_path, base_db):
    with pytest.raises(colmap.DatabaseError, match="no such file"):
        colmap.verify_database(tmp_path / "none.db", progress=False)
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"not a database at all" * 10)
    with pytest.raises(colmap.DatabaseError, match="not an SQLite"):
        colmap.verify_database(junk, progress=False)
    trunc = tmp_path / "trunc.db"
    trunc.write_bytes(base_db[0].read_bytes()[:5000])
    with pytest.raises(colmap.DatabaseError):
        colmap.verify_database(trunc, progress=False)
    foreign = tmp_path / "foreign.db"
    con = sqlite3.connect(foreign)
    con.execute("CREATE TABLE t (a INTEGER)")
    con.commit()
    con.close()
    with pytest.raises(colmap.DatabaseError, match="no table"):
        colmap.verify_database(foreign, progress=False)
    db = _copy(base_db[0], tmp_path)
    con = sqlite3.connect(db, isolation_level=None)
    con.execute("BEGIN EXCLUSIVE")
    try:
        with pytest.raises(colmap.DatabaseError, match="cannot write|unreadable"):
            colmap.ColmapDatabase(db, timeout=0.1).check_writable()
    finally:
        con.execute("ROLLBACK")
        con.close()
    with pytest.raises(ValueError, match="engine"):
        colmap.verify_database(db, engine="mpi", progress=False)
    with pytest.raises(ValueError, match="threshold"):
        colmap.VerifyOptions(threshold=0)
    with pytest.raises(ValueError, match="seed"):
        colmap.VerifyOptions(ransac={"seed": 3})
    with pytest.raises(ValueError):
        colmap.VerifyOptions(ransac={"no_such_option": 1})


def test_bad_pairs_get_reasons(base_db, tmp_path):
    path, _ = base_db
    db = _copy(path, tmp_path)
    con = sqlite3.connect(db)
    ids = [r[0] for r in con.execute("SELECT pair_id FROM matches ORDER BY pair_id")]
    con.execute("UPDATE matches SET data = ? WHERE pair_id = ?", (b"\x01\x02\x03", ids[0]))
    con.execute("UPDATE matches SET rows = 5, data = ? WHERE pair_id = ?",
                (np.arange(10, dtype=np.uint32).tobytes(), ids[1]))
    con.execute("UPDATE matches SET rows = 20, data = ? WHERE pair_id = ?",
                (np.full(40, 10**6, dtype=np.uint32).tobytes(), ids[2]))
    con.commit()
    con.close()
    s = colmap.verify_database(db, options=colmap.VerifyOptions(**FAST), threads=2, progress=False)
    assert s.pairs == 15 and s.verified == 12
    assert s.reasons == {"corrupt_matches": 1, "too_few_matches": 1, "match_index_out_of_range": 1}
    rows = colmap.read_geometries(db)
    assert rows[ids[0]][3] == colmap.CONFIGURATIONS["DEGENERATE"] and rows[ids[0]][0] == 0


def test_incremental_mapping_consumes_the_database(base_db, tmp_path):
    path, gt = base_db
    db = _copy(path, tmp_path)
    colmap.verify_database(db, options=colmap.VerifyOptions(**FAST), progress=False)
    out = tmp_path / "sparse"
    out.mkdir()
    recs = pycolmap.incremental_mapping(str(db), str(tmp_path), str(out))
    assert len(recs) == 1
    rec = recs[0]
    assert rec.num_reg_images() == 6 and rec.num_points3D() > 300
    assert rec.compute_mean_reprojection_error() < 1.5


@pytest.mark.skipif(not hasattr(pycolmap, "global_mapping"), reason="pycolmap without global_mapping")
def test_global_mapping_consumes_the_database(base_db, tmp_path):
    import importlib.util
    path, gt = base_db
    db = _copy(path, tmp_path)
    colmap.verify_database(db, options=colmap.VerifyOptions(**FAST), progress=False)
    spec = importlib.util.spec_from_file_location("bench_colmap", colmap.__file__.rsplit("/python/", 1)[0]
                                                  + "/bench/bench_colmap.py")
    if spec is None or not os.path.exists(spec.origin):
        pytest.skip("bench/ absent (installed package)")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    con = sqlite3.connect(db)
    names = [n for (n,) in con.execute("SELECT name FROM images ORDER BY image_id")]
    con.close()
    poses = {n: (np.asarray(R), np.asarray(t)) for n, (R, t) in zip(names, gt["poses"])}
    res = {kind: bench.mapping(db, tmp_path, tmp_path / kind, names, poses, 1, kind=kind)
           for kind in ("incremental", "global")}
    for kind, m in res.items():
        assert m["reg"] == 6 and m["points"] > 300 and m["reproj"] < 1.5, kind
        assert m["auc5"] > 80, kind  # the relative poses of the reconstruction against the synthetic truth


def test_cli_verify(base_db, tmp_path):
    path, _ = base_db
    db = _copy(path, tmp_path)
    env = dict(os.environ)
    import nefsac
    env["PYTHONPATH"] = os.path.dirname(os.path.dirname(nefsac.__file__)) + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run([sys.executable, "-m", "nefsac", "colmap", "verify", str(db), "--threads", "2",
                        "--filter", "none"], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "verify [" in r.stderr and "pairs 15, verified 15" in r.stdout
    r = subprocess.run([sys.executable, "-m", "nefsac", "colmap", "verify", str(tmp_path / "none.db")],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode != 0 and "no such file" in r.stderr and "Traceback" not in r.stderr


def test_homography_fit_finds_the_plane_among_outliers():
    rng = np.random.default_rng(0)
    H = np.array([[1.1, 0.05, 20.0], [-0.03, 0.95, -10.0], [1e-4, -5e-5, 1.0]])
    x1 = rng.uniform(0, 800, (300, 2))
    p = np.c_[x1, np.ones(300)] @ H.T
    x2 = p[:, :2] / p[:, 2:] + rng.normal(0, 0.3, (300, 2))
    out = rng.random(300) < 0.15
    x2[out] = rng.uniform(0, 800, (out.sum(), 2))
    Hf, inl = colmap._fit_homography(x1, x2, np.ones(300, bool), 2.0, 0.8, seed=3)
    assert Hf is not None and (inl == ~out).mean() > 0.98
    assert np.allclose(Hf / Hf[2, 2], H, rtol=0, atol=np.abs(H) * 0.02 + 1e-6)
    Hg, inl2 = colmap._fit_homography(x1, x2, np.ones(300, bool), 2.0, 0.8, seed=3)
    assert np.array_equal(Hf, Hg) and np.array_equal(inl, inl2)  # seeded
    assert colmap._fit_homography(x1[:4], x2[:4], np.ones(4, bool), 2.0) == (None, None)


def _tasks(db):
    with colmap.ColmapDatabase(db) as d:
        return d.tasks([(p, None) for p in next(d.iter_pair_ids(100))])


def test_wrong_intrinsics_fall_back_to_F_unless_trusted(tmp_path):
    db = tmp_path / "w.db"
    make_synthetic_database(db, num_images=3, seed=6, db_params=[200.0, 200.0, 512.0, 384.0])
    tasks = _tasks(db)
    strict = [colmap.verify_pair(t, colmap.VerifyOptions(**FAST)).config_name for t in tasks]
    trust = [colmap.verify_pair(t, colmap.VerifyOptions(check_fundamental=False, **FAST)) for t in tasks]
    assert strict.count("UNCALIBRATED") >= 2
    assert all(g.F is None for g in trust) and [g.config_name for g in trust] != strict


def test_options_change_the_decision(tmp_path):
    make_synthetic_database(tmp_path / "p.db", num_images=3, seed=2, planar=True)
    make_synthetic_database(tmp_path / "r.db", num_images=3, seed=2, rotation_only=True)
    planar, rot = _tasks(tmp_path / "p.db")[0], _tasks(tmp_path / "r.db")[0]
    o = colmap.VerifyOptions(**FAST)
    assert colmap.verify_pair(planar, o).config_name == "PLANAR"
    assert colmap.verify_pair(planar, o.replace(max_H_inlier_ratio=1.0)).config_name == "CALIBRATED"
    assert colmap.verify_pair(rot, o).config_name == "PANORAMIC"
    assert colmap.verify_pair(rot, o.replace(panoramic_tolerance=0.0)).config_name == "PLANAR"
    g = colmap.verify_pair(planar, o.replace(compute_pose=False))
    assert g.qvec is None and colmap.verify_pair(planar, o).qvec is not None
    assert colmap.verify_pair(planar, o.replace(min_num_inliers=10**6)).reason == "too_few_matches"
    assert colmap.verify_pair(planar, o.replace(threshold=1e-3)).config_name == "DEGENERATE"


def test_watermark(tmp_path):
    rng = np.random.default_rng(1)
    n = 200
    x1 = np.r_[np.c_[rng.uniform(0, 60, n // 2), rng.uniform(0, 480, n // 2)],
               np.c_[rng.uniform(580, 640, n // 2), rng.uniform(0, 480, n // 2)]]
    x2 = x1 + [0.3, 0.2] + rng.normal(0, 0.2, x1.shape)
    x2[:20] = rng.uniform(0, 640, (20, 2))
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    t = colmap.PairTask(1, np.c_[np.arange(n), np.arange(n)].astype(np.uint32), x1, x2, x1, x2, K, K, (640, 480),
                        (640, 480), False)
    o = colmap.VerifyOptions(**FAST)
    assert colmap.verify_pair(t, o).config_name == "WATERMARK"
    assert colmap.verify_pair(t, o.replace(detect_watermark=False)).config_name != "WATERMARK"
    assert colmap.verify_pair(t, o.replace(watermark_border_size=0.0)).config_name != "WATERMARK"


def test_verify_options_take_the_filter_group_not_a_model_in_ransac():
    from nefsac.colmap import VerifyOptions, _estimators
    v = VerifyOptions(ransac={"filter": {"batch": 2000, "keep": 100}, "lo_iterations": 3})
    assert _estimators(v).base["E"]["filter_batch"] == 2000 and _estimators(v).base["F"]["lo_iterations"] == 3
    with pytest.raises(ValueError, match="'filter' is a VerifyOptions field"):
        VerifyOptions(ransac={"filter": "driving"})
    with pytest.raises(ValueError, match="'seed' is a VerifyOptions field"):
        VerifyOptions(ransac={"seed": 3})
