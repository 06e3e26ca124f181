"""Data layer: loaders, pose conventions (checked numerically against SIFT matches), matching and cache."""
import os
from pathlib import Path

import numpy as np
import pytest

from nefsac.data import Pair, image_size, quat_to_rotation, relative_pose_c2w, relative_pose_w2c
from nefsac.synthetic import make_pair, rotation_about_axis, sampson_error

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"

cv2 = pytest.importorskip("cv2")
cv2.setNumThreads(1)


def need(sub):
    p = DATA / sub
    if not p.exists():
        pytest.skip(f"{p} not available")
    return p


def _sampson_median(pair, scale=1.0, max_features=8000, undistort=False):
    from nefsac.data import matching
    if scale != 1.0:
        imgs = [cv2.resize(matching.load_gray(p), None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
                for p in (pair.image1, pair.image2)]
        S = np.diag([scale, scale, 1.0])
        K1, K2 = S @ pair.K1, S @ pair.K2
        m = matching.match_sift(imgs[0], imgs[1], max_features=max_features)
    else:
        K1, K2 = pair.K1, pair.K2
        m = matching.match_sift(pair.image1, pair.image2, max_features=max_features)
    x1, x2 = m.x1, m.x2
    if undistort:
        x1 = matching.undistort_points(x1, K1, pair.dist1)
        x2 = matching.undistort_points(x2, K2, pair.dist2)
    F = np.linalg.inv(K2).T @ pair.E @ np.linalg.inv(K1)
    # the inverse convention (x1 = R x2 + t) as a control: it must fit clearly worse unless R ~ I
    Fi = np.linalg.inv(K2).T @ pair.E.T @ np.linalg.inv(K1)
    return float(np.median(sampson_error(F, x1, x2))), float(np.median(sampson_error(Fi, x1, x2))), len(x1)


# ----------------------------------------------------------------------------------------- helpers
def test_relative_pose_helpers():
    rng = np.random.default_rng(0)
    R1 = rotation_about_axis(rng.normal(size=3), 0.4)
    R2 = rotation_about_axis(rng.normal(size=3), 0.7)
    C1, C2 = rng.normal(size=3), rng.normal(size=3)
    X = rng.normal(size=(10, 3)) * 5
    x1 = (X - C1) @ R1               # camera-to-world R, so world-to-camera is R^T
    x2 = (X - C2) @ R2
    T1, T2 = np.eye(4), np.eye(4)
    T1[:3, :3], T1[:3, 3] = R1, C1
    T2[:3, :3], T2[:3, 3] = R2, C2
    R, t = relative_pose_c2w(T1, T2)
    assert np.allclose(x1 @ R.T + t, x2)
    R, t = relative_pose_w2c(np.linalg.inv(T1), np.linalg.inv(T2))
    assert np.allclose(x1 @ R.T + t, x2)
    # quaternion: 90 degrees about z
    Rq = quat_to_rotation(0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4))
    assert np.allclose(Rq, [[0, -1, 0], [1, 0, 0], [0, 0, 1]])


def test_image_size_png_jpeg(tmp_path):
    img = np.zeros((37, 53), np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), img)
    cv2.imwrite(str(tmp_path / "a.jpg"), img)
    assert image_size(tmp_path / "a.png") == (53, 37)
    assert image_size(tmp_path / "a.jpg") == (53, 37)


# ----------------------------------------------------------------------------------------- KITTI
def test_kitti_calib_with_and_without_labels(tmp_path):
    from nefsac.data.kitti import read_calib
    P0 = "7.07e+02 0 6.01e+02 0 0 7.07e+02 1.83e+02 0 0 0 1 0"
    P1 = "7.07e+02 0 6.01e+02 -3.79e+02 0 7.07e+02 1.83e+02 0 0 0 1 0"
    (tmp_path / "a.txt").write_text(f"P0: {P0}\nP1: {P1}\n")
    (tmp_path / "b.txt").write_text(f"{P0}\n{P1}")
    for f in ("a.txt", "b.txt"):
        K, P = read_calib(tmp_path / f, 0)
        assert np.allclose(K, [[707, 0, 601], [0, 707, 183], [0, 0, 1]])
        _, P = read_calib(tmp_path / f, 1)
        assert P[0, 3] == -379.0


def test_kitti_shared_sequence():
    root = need("kitti")
    from nefsac.data.kitti import KittiSequence, load_kitti_pairs
    seq = KittiSequence(root, "06")
    assert len(seq) == 51 and seq.image_size == (1226, 370)
    assert np.isclose(seq.K[0, 0], 707.0912) and np.isclose(seq.K[1, 2], 183.1104)
    pairs = list(load_kitti_pairs(root, "06", gaps=range(1, 4), stride=10))
    assert {p.meta["gap"] for p in pairs} == {1, 2, 3}
    p = pairs[0]
    assert p.image_size1 == (1226, 370) and p.t[2] < 0      # driving forward: camera 1 is behind camera 2
    assert 0.5 < p.baseline < 2.0                            # metres per frame
    # conventions checked numerically: SIFT matches under the GT F
    for i, j in ((0, 1), (40, 45)):
        med, med_inv, n = _sampson_median(seq.pair(i, j), max_features=4000)
        assert n > 100 and med < 1.0, (i, j, med)
    # (frames 0-10 of sequence 06 fit the GT worse, ~3-5 px at gap 5-10: the GT rotation there is off by ~0.5 deg)


# ----------------------------------------------------------------------------------------- Strecha
def test_strecha_shared():
    root = need("strecha")
    from nefsac.data.strecha import list_scenes, load_strecha_pairs, read_camera
    scenes = {s.name: s for s in list_scenes(root)}
    assert "fountain-P11" in scenes
    cam = read_camera(scenes["fountain-P11"] / "gt_dense_cameras" / "0000.jpg.camera")
    assert cam.size == (3072, 2048) and np.isclose(cam.K[0, 0], 2759.48)
    assert np.allclose(cam.R_c2w @ cam.R_c2w.T, np.eye(3), atol=1e-5)
    pairs = list(load_strecha_pairs(scenes["fountain-P11"], gaps=1))
    assert len(pairs) == 10
    for name in ("fountain-P11", "Herz-Jesus-P8"):
        if name not in scenes:
            continue
        p = next(load_strecha_pairs(scenes[name], pairs=[(0, 1)]))
        med, med_inv, n = _sampson_median(p, scale=0.25, max_features=3000)
        assert n > 100 and med < 0.5 and med_inv > 5 * med, (name, med, med_inv)


# ----------------------------------------------------------------------------------------- TUM
def test_tum_groundtruth_and_association(tmp_path):
    from nefsac.data.tum import associate, read_groundtruth
    (tmp_path / "gt.txt").write_text("# comment\n1.00 0 0 0 0 0 0 1\n1.10 1 0 0 0 0 0 1\n1.20 2 0 0 0 0 0.7071068 0.7071068\n")
    ts, T = read_groundtruth(tmp_path / "gt.txt")
    assert ts.tolist() == [1.0, 1.1, 1.2] and np.allclose(T[2, :3, :3], quat_to_rotation(0, 0, 0.7071068, 0.7071068))
    P, dt = associate(np.array([1.04, 1.16, 5.0]), ts, T, max_dt=0.05)
    assert np.allclose(P[0, :3, 3], [0, 0, 0]) and np.allclose(P[1, :3, 3], [2, 0, 0]) and np.isnan(P[2]).all()
    P, _ = associate(np.array([1.05]), ts, T, max_dt=0.1, interpolate=True)
    assert np.allclose(P[0, :3, 3], [0.5, 0, 0])


def test_tum_shared():
    root = need("tum-fr2-desk")
    from nefsac.data.tum import load_tum_pairs
    pairs = list(load_tum_pairs(root, gaps=1))
    assert len(pairs) == 19
    assert all(p.meta["gt_dt1"] < 0.001 for p in pairs)
    assert np.isclose(pairs[0].K1[0, 0], 520.9) and pairs[0].image_size1 == (640, 480)
    p = next(load_tum_pairs(root, pairs=[(0, 3)]))
    med, med_inv, n = _sampson_median(p, max_features=4000)
    assert n > 100 and med < 1.0 and med_inv > 5 * med, (med, med_inv)


# ----------------------------------------------------------------------------------------- SuperGlue / ScanNet
def test_scannet_shared():
    root = need("scannet-sample")
    from nefsac.data.scannet import load_superglue_pairs
    pairs = list(load_superglue_pairs(root / "scannet_sample_pairs_with_gt.txt", root / "scannet_sample_images"))
    assert len(pairs) == 15
    assert all(p.image1 and os.path.exists(p.image1) for p in pairs)
    assert pairs[0].image_size1 == (1296, 968)
    # SIFT fails on most of these wide-baseline pairs; scene0758 is solvable: PoseLib agrees with the GT
    # convention x1 = R x0 + t, not with its inverse
    pytest.importorskip("poselib")
    from nefsac.data import matching
    from nefsac.eval import metrics, peers
    p = next(q for q in pairs if "scene0758" in q.name)
    m = matching.match_sift(p.image1, p.image2)
    r = peers.poselib_essential(m.x1, m.x2, p.K1, p.K2, threshold=2.0, image_size1=p.image_size1,
                                image_size2=p.image_size2)
    assert metrics.rotation_error_deg(r.R, p.R) < 20.0
    assert metrics.rotation_error_deg(r.R, p.R.T) > 45.0


# ----------------------------------------------------------------------------------------- PhotoTourism fixture
def _write_phototourism_fixture(scene_dir: Path, n_pairs=2):
    h5py = pytest.importorskip("h5py")
    scene_dir.mkdir(parents=True)
    rng = np.random.default_rng(0)
    # world-to-camera poses of three images
    Rw = {f"im{k}": rotation_about_axis([0, 1, 0], 0.2 * k) @ rotation_about_axis(rng.normal(size=3), 0.05)
          for k in range(3)}
    Tw = {f"im{k}": rng.normal(size=3) for k in range(3)}
    K = np.array([[800.0, 0, 512], [0, 800, 384], [0, 0, 1]])
    truth = {}
    with h5py.File(scene_dir / "matches.h5", "w") as fm, h5py.File(scene_dir / "match_conf.h5", "w") as fc, \
            h5py.File(scene_dir / "K1_K2.h5", "w") as fk, h5py.File(scene_dir / "Fgt.h5", "w") as ff, \
            h5py.File(scene_dir / "R.h5", "w") as fr, h5py.File(scene_dir / "T.h5", "w") as ft:
        for k in Rw:
            fr[k] = Rw[k]
            ft[k] = Tw[k].reshape(3, 1)
        for a, b in [("im0", "im1"), ("im1", "im2")][:n_pairs]:
            R = Rw[b] @ Rw[a].T
            t = Tw[b] - R @ Tw[a]
            sp = make_pair("photo", n=300, seed=1, R=R, t=t, K1=K, K2=K)
            key = f"{a}-{b}"
            fm[key] = np.hstack([sp.x1, sp.x2])
            fc[key] = (1.0 - sp.quality).reshape(-1, 1)
            fk[key] = np.stack([K, K])[None]
            ff[key] = sp.F
            truth[key] = (R, t, sp)
    return truth


def test_phototourism_fixture(tmp_path):
    from nefsac.data.phototourism import list_scenes, load_phototourism_pairs
    truth = _write_phototourism_fixture(tmp_path / "val" / "scene")
    assert list_scenes(tmp_path) == [tmp_path / "val" / "scene"]
    pairs = list(load_phototourism_pairs(tmp_path / "val" / "scene"))
    assert [p.meta["key"] for p in pairs] == sorted(truth)
    for p in pairs:
        R, t, sp = truth[p.meta["key"]]
        assert np.allclose(p.R, R) and np.allclose(p.t, t)
        assert np.allclose(p.x1, sp.x1) and np.allclose(p.quality, sp.quality)
        assert p.image1 is None and p.image_size1 == (1024, 768)
        s = sampson_error(p.F, p.x1[sp.inliers], p.x2[sp.inliers])
        assert np.median(s) < 0.6
        assert min(np.abs(p.F - p.F_gt).max(), np.abs(p.F + p.F_gt).max()) < 1e-9
    with pytest.raises(FileNotFoundError):
        next(load_phototourism_pairs(tmp_path))


# ----------------------------------------------------------------------------------------- Malaga
def test_malaga_conversion(tmp_path):
    from nefsac.data.malaga import convert_to_kitti_layout, load_malaga_pairs, read_camera_params
    ext = tmp_path / "malaga-urban-dataset-extract-01"
    imgdir = ext / "malaga-urban-dataset-extract-01_rectified_1024x768_Images"
    imgdir.mkdir(parents=True)
    img = np.zeros((768, 1024), np.uint8)
    times = 1261228749.0 + 0.05 * np.arange(6)
    for t in times:
        cv2.imwrite(str(imgdir / f"img_CAMERA1_{t:.6f}_left.jpg"), img)
        cv2.imwrite(str(imgdir / f"img_CAMERA1_{t:.6f}_right.jpg"), img)
    (ext / "camera_params_rectified_a=0_1024x768.txt").write_text(
        "# rectified\ncx=517.12973\ncy=395.59665\nfx=795.11588\nfy=795.11588\nbaseline=0.119471\n")
    # GPS: driving north (local Y) at 10 m/s
    gt = 1261228748.0 + 0.2 * np.arange(30)
    rows = [f"{t:.3f} 36.7 -4.4 100 1 8 10 0 0.0 {10 * (t - gt[0]):.3f} 0.0 0 0" for t in gt]
    (ext / "malaga-urban-dataset-extract-01_all-sensors_GPS.txt").write_text(
        "% Time Lat Lon Alt fix sats speed dir Local_X Local_Y Local_Z rawlog_ID Geocen_X\n" + "\n".join(rows))
    assert np.isclose(read_camera_params(ext / "camera_params_rectified_a=0_1024x768.txt")[0, 0], 795.11588)
    seq_dir = convert_to_kitti_layout(ext, tmp_path / "kittilike", sequence="01")
    assert len(list((seq_dir / "image_0").iterdir())) == 6
    pairs = list(load_malaga_pairs(tmp_path / "kittilike", "01", gaps=2))
    assert len(pairs) == 4 and pairs[0].dataset == "malaga"
    p = pairs[0]
    assert np.isclose(p.K1[0, 2], 517.12973) and p.image_size1 == (1024, 768)
    assert np.allclose(p.R, np.eye(3), atol=1e-6)
    assert np.allclose(p.t, [0, 0, -1.0], atol=1e-6)         # 2 frames at 0.05 s, 10 m/s: 1 m forward


# ----------------------------------------------------------------------------------------- poses-only
def test_poses_only_shared():
    root = need("poses-only")
    from nefsac.data.poses_only import load_poses_only, synthetic_from_pose
    k = list(load_poses_only("kitti", root, sequences=[2, 5], gaps=[1, 10], stride=50))
    assert {p.meta["sequence"] for p in k} == {"02", "05"}
    p02 = next(p for p in k if p.meta["sequence"] == "02")
    assert p02.image_size1 == (1241, 376) and np.isclose(p02.K1[0, 0], 718.856)
    fwd = [p for p in k if p.meta["gap"] == 1 and p.baseline > 0.3]
    assert np.mean([p.t[2] < 0 for p in fwd]) > 0.9            # mostly forward driving
    for dom in ("yfcc", "megadepth", "scannet"):
        ps = list(load_poses_only(dom, root, max_pairs=5))
        assert len(ps) == 5
        for p in ps:
            assert np.allclose(p.R @ p.R.T, np.eye(3), atol=1e-4) and p.image1 is None
    yf = next(load_poses_only("yfcc", root))
    assert yf.image_size1 in ((640, 480), (480, 640)) or min(yf.image_size1) >= 300   # from K: ~640x480
    # real motion, synthetic structure
    for p in (k[0], yf, next(load_poses_only("megadepth", root)), next(load_poses_only("scannet", root))):
        sp = synthetic_from_pose(p, n=300, seed=0)
        assert np.allclose(sp.R, p.R) and np.allclose(sp.t, p.t / np.linalg.norm(p.t))
        assert np.allclose(sp.K1, p.K1) and sp.image_size1 == tuple(p.image_size1)
        assert np.median(sampson_error(sp.F, sp.x1[sp.inliers], sp.x2[sp.inliers])) < 0.6
        assert sp.kind == {"kitti": "driving", "yfcc": "photo", "megadepth": "photo", "scannet": "generic"}[
            p.meta["domain"]]


# ----------------------------------------------------------------------------------------- matching + cache
def _textured_pair(tmp_path):
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur((rng.uniform(0, 255, (240, 320))).astype(np.uint8), (0, 0), 2.0)
    base = cv2.normalize(base, None, 0, 255, cv2.NORM_MINMAX)
    H = np.array([[1.02, 0.03, 5.0], [-0.02, 0.99, 3.0], [1e-5, 0, 1]])
    warped = cv2.warpPerspective(base, H, (320, 240))
    p1, p2 = tmp_path / "a.png", tmp_path / "b.png"
    cv2.imwrite(str(p1), base)
    cv2.imwrite(str(p2), warped)
    return p1, p2, H


def test_matching_and_cache(tmp_path):
    from nefsac.data.cache import MatchCache
    from nefsac.data.matching import match_sift
    p1, p2, H = _textured_pair(tmp_path)
    cache = MatchCache(tmp_path / "cache")
    m = match_sift(p1, p2, max_features=1000, cache=cache)
    assert len(m) > 50 and m.x1.dtype == np.float64 and m.x1.shape == (len(m), 2)
    assert np.all((m.ratio >= 0) & (m.ratio < 0.8)) and np.allclose(m.quality, 1 - m.ratio)
    h = np.column_stack([m.x1, np.ones(len(m))]) @ H.T
    err = np.linalg.norm(h[:, :2] / h[:, 2:] - m.x2, axis=1)
    assert np.median(err) < 1.0
    assert cache.misses == 1
    m2 = match_sift(p1, p2, max_features=1000, cache=cache)
    assert cache.hits == 1 and np.array_equal(m.x1, m2.x1)
    # different settings -> different key
    m3 = match_sift(p1, p2, max_features=1000, mutual=True, cache=cache)
    assert cache.misses == 2 and len(m3) <= len(m)
    # content-keyed: a renamed copy hits
    p3 = tmp_path / "copy.png"
    p3.write_bytes(p1.read_bytes())
    match_sift(p3, p2, max_features=1000, cache=cache)
    assert cache.hits == 2
    # corrupt cache file is rebuilt
    for f in (tmp_path / "cache").rglob("*.npz"):
        f.write_bytes(b"garbage")
    m4 = match_sift(p1, p2, max_features=1000, cache=cache)
    assert cache.rebuilt >= 1 and np.array_equal(m.x1, m4.x1)
    # RootSIFT off still works
    assert len(match_sift(p1, p2, max_features=1000, rootsift=False)) > 50


def test_unreadable_images_name_the_file(tmp_path):
    from nefsac.data.matching import match_sift
    p1, p2, _ = _textured_pair(tmp_path)
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"not an image")
    with pytest.raises(OSError, match="broken.png"):
        match_sift(bad, p2)
    with pytest.raises(OSError, match="missing.png"):
        match_sift(tmp_path / "missing.png", p2, cache=tmp_path / "c")
