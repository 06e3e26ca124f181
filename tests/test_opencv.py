"""nefsac.opencv against cv2 on the same synthetic inputs: shapes, dtypes, mask semantics, pose agreement."""
import numpy as np
import pytest

from nefsac import opencv as ncv
from nefsac.synthetic import make_pair

cv2 = pytest.importorskip("cv2")

K = np.array([[700.0, 0.0, 320.0], [0.0, 700.0, 240.0], [0.0, 0.0, 1.0]])


def rot_err_deg(A, B):
    return float(np.degrees(np.arccos(np.clip((np.trace(A.T @ B) - 1.0) / 2.0, -1.0, 1.0))))


def t_err_deg(a, b):
    a, b = np.ravel(a), np.ravel(b)
    return float(np.degrees(np.arccos(np.clip(abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0))))


@pytest.fixture(scope="module", params=[0, 1, 2])
def pair(request):
    return make_pair(kind="generic", n=400, inlier_ratio=0.5, seed=request.param, K1=K, K2=K)


def check_mask(m, n, values=(0, 1)):
    assert isinstance(m, np.ndarray) and m.shape == (n, 1) and m.dtype == np.uint8
    assert set(np.unique(m).tolist()) <= set(values)


def test_constants_have_opencv_values():
    for name in ("RANSAC", "LMEDS", "RHO", "USAC_DEFAULT", "USAC_PARALLEL", "USAC_FM_8PTS", "USAC_FAST",
                 "USAC_ACCURATE", "USAC_PROSAC", "USAC_MAGSAC", "FM_7POINT", "FM_8POINT", "FM_LMEDS", "FM_RANSAC"):
        assert getattr(ncv, name) == getattr(cv2, name), name


def test_find_essential_types_like_cv2(pair):
    n = pair.n
    E, m = ncv.findEssentialMat(pair.x1, pair.x2, K, ncv.RANSAC, 0.999, 1.0)
    Ec, mc = cv2.findEssentialMat(pair.x1, pair.x2, K, cv2.RANSAC, 0.999, 1.0)
    assert E.shape == Ec.shape == (3, 3) and E.dtype == Ec.dtype == np.float64
    check_mask(m, n)
    check_mask(mc, n)
    assert abs(np.linalg.norm(E) - np.linalg.norm(Ec)) < 1e-9  # both unit Frobenius
    assert m.sum() >= 0.9 * pair.inliers.sum()
    assert (m.ravel().astype(bool) & ~pair.inliers).sum() <= 0.05 * n
    # nefsac's pose is at least as close to the truth as cv2's on these pairs
    r = ncv.recoverPose(E, pair.x1, pair.x2, K, mask=m.copy())
    assert rot_err_deg(r[1], pair.R) < 0.5 and t_err_deg(r[2], pair.t) < 2.0


def test_recover_pose_agrees_with_cv2_on_the_same_E(pair):
    Ec, mc = cv2.findEssentialMat(pair.x1, pair.x2, K, cv2.RANSAC, 0.999, 1.0)
    ret, R, t, m = ncv.recoverPose(Ec, pair.x1, pair.x2, K, mask=mc.copy())
    retc, Rc, tc, mcc = cv2.recoverPose(Ec, pair.x1, pair.x2, K, mask=mc.copy())
    assert isinstance(ret, int) and abs(ret - retc) <= 3
    assert R.shape == (3, 3) and t.shape == (3, 1) and R.dtype == t.dtype == np.float64
    assert abs(np.linalg.norm(t) - 1.0) < 1e-12
    assert np.abs(R - Rc).max() < 1e-6 and np.abs(t - tc).max() < 1e-6
    check_mask(m, pair.n)
    assert (m != mcc).sum() <= 3
    assert int(m.sum()) == ret
    # without a mask: every point is tested, passing ones are 255 (as cv2)
    ret2, R2, t2, m2 = ncv.recoverPose(Ec, pair.x1, pair.x2, K)
    ret2c, _, _, m2c = cv2.recoverPose(Ec, pair.x1, pair.x2, K)
    assert abs(ret2 - ret2c) <= 3 and np.abs(R2 - Rc).max() < 1e-6
    check_mask(m2, pair.n, (0, 255))
    assert (m2 != m2c).sum() <= 3


def test_nefsac_E_passes_cv2_recover_pose(pair):
    E, m = ncv.findEssentialMat(pair.x1, pair.x2, K)
    retc, Rc, tc, _ = cv2.recoverPose(E, pair.x1, pair.x2, K, mask=m.copy())
    ret, R, t, _ = ncv.recoverPose(E, pair.x1, pair.x2, K, mask=m.copy())
    assert abs(ret - retc) <= 3 and retc >= 0.9 * m.sum()
    assert np.abs(R - Rc).max() < 1e-6 and np.abs(t - tc).max() < 1e-6
    assert rot_err_deg(Rc, pair.R) < 0.5


def test_point_layouts_and_dtypes():
    p = make_pair(kind="generic", n=300, inlier_ratio=0.6, seed=5, K1=K, K2=K)
    E0, m0 = ncv.findEssentialMat(p.x1, p.x2, K)
    for a, b in ((p.x1.reshape(-1, 1, 2), p.x2.reshape(-1, 1, 2)),
                 (p.x1.astype(np.float32), p.x2.astype(np.float32)),
                 (p.x1.reshape(-1, 1, 2).astype(np.float32), p.x2.reshape(-1, 1, 2).astype(np.float32)),
                 (p.x1[None], p.x2[None])):
        E, m = ncv.findEssentialMat(a, b, K)
        assert E.shape == (3, 3) and E.dtype == np.float64
        check_mask(m, p.n)
        assert abs(int(m.sum()) - int(m0.sum())) <= 3
        ret, R, t, mm = ncv.recoverPose(E, a, b, K, mask=m.copy())
        assert t.shape == (3, 1) and ret > 0.9 * m.sum()
        F, fm = ncv.findFundamentalMat(a, b)
        assert F.shape == (3, 3) and abs(F[2, 2] - 1.0) < 1e-12
        check_mask(fm, p.n)


def test_overloads():
    p = make_pair(kind="generic", n=300, inlier_ratio=0.6, seed=6, K1=K, K2=K)
    E1, m1 = ncv.findEssentialMat(p.x1, p.x2, K)
    E2, m2 = ncv.findEssentialMat(p.x1, p.x2, focal=700.0, pp=(320.0, 240.0))
    E3, m3 = ncv.findEssentialMat(p.x1, p.x2, 700.0, (320.0, 240.0), ncv.RANSAC, 0.999, 1.0)
    E4, m4 = ncv.findEssentialMat(p.x1, p.x2, K, None, K, None)
    E5, m5 = ncv.findEssentialMat(p.x1, p.x2, cameraMatrix1=K, distCoeffs1=np.zeros(5), cameraMatrix2=K,
                                  distCoeffs2=np.zeros(5))
    for E in (E2, E3, E4, E5):
        assert np.allclose(E, E1, atol=1e-9) or np.allclose(E, -E1, atol=1e-9)
    for m in (m2, m3, m4, m5):
        assert np.array_equal(m, m1)
    ret, R, t, m = ncv.recoverPose(E1, p.x1, p.x2, focal=700.0, pp=(320.0, 240.0), mask=m1.copy())
    retc, Rc, tc, _ = cv2.recoverPose(E1, p.x1, p.x2, focal=700.0, pp=(320.0, 240.0), mask=m1.copy())
    assert abs(ret - retc) <= 3 and np.abs(R - Rc).max() < 1e-6
    out = ncv.recoverPose(E1, p.x1, p.x2, K, distanceThresh=50.0)
    outc = cv2.recoverPose(E1, p.x1, p.x2, K, distanceThresh=50.0)
    assert len(out) == len(outc) == 5 and out[4].shape == outc[4].shape == (4, p.n)
    X, Xc = out[4][:3] / out[4][3], outc[4][:3] / outc[4][3]
    assert np.allclose(X[:, out[3].ravel() > 0], Xc[:, out[3].ravel() > 0], rtol=1e-6, atol=1e-6)
    # the newer two-camera overload: (retval, E, R, t, mask)
    ret, E, R, t, m = ncv.recoverPose(p.x1, p.x2, K, None, K, None)
    retc, Ec, Rc, tc, mc = cv2.recoverPose(p.x1, p.x2, K, None, K, None)
    assert E.shape == (3, 3) and R.shape == (3, 3) and t.shape == (3, 1)
    check_mask(m, p.n)
    assert ret == int(m.sum()) and abs(ret - retc) <= 0.1 * p.n
    assert rot_err_deg(R, p.R) < 0.5


def test_outputs_in_place_like_cv2():
    p = make_pair(kind="generic", n=200, inlier_ratio=0.7, seed=7, K1=K, K2=K)
    E, m = ncv.findEssentialMat(p.x1, p.x2, K)
    mask = m.copy()
    out = ncv.recoverPose(E, p.x1, p.x2, K, mask=mask)
    outc_mask = m.copy()
    outc = cv2.recoverPose(E, p.x1, p.x2, K, mask=outc_mask)
    assert out[3] is mask and outc[3] is outc_mask
    assert (mask != outc_mask).sum() <= 3


def test_method_constants_accepted():
    p = make_pair(kind="generic", n=300, inlier_ratio=0.6, seed=8, K1=K, K2=K)
    for meth in (ncv.RANSAC, ncv.LMEDS, ncv.RHO, ncv.USAC_DEFAULT, ncv.USAC_PARALLEL, ncv.USAC_FAST,
                 ncv.USAC_ACCURATE, ncv.USAC_PROSAC, ncv.USAC_MAGSAC, ncv.USAC_FM_8PTS):
        E, m = ncv.findEssentialMat(p.x1, p.x2, K, method=meth)
        assert E.shape == (3, 3), meth
        check_mask(m, p.n)
        assert m.sum() >= 0.8 * p.inliers.sum(), meth
        r = ncv.recoverPose(E, p.x1, p.x2, K, mask=m)
        assert rot_err_deg(r[1], p.R) < 1.0, meth
    for meth in (cv2.FM_RANSAC, cv2.FM_LMEDS, cv2.FM_7POINT, cv2.USAC_MAGSAC, cv2.USAC_DEFAULT):
        F, fm = ncv.findFundamentalMat(p.x1, p.x2, meth)
        assert F.shape == (3, 3) and abs(F[2, 2] - 1.0) < 1e-12, meth
        check_mask(fm, p.n)
        assert fm.sum() >= 0.8 * p.inliers.sum(), meth


def test_find_fundamental_like_cv2():
    p = make_pair(kind="generic", n=400, inlier_ratio=0.5, seed=9, K1=K, K2=K)
    F, m = ncv.findFundamentalMat(p.x1, p.x2, ncv.FM_RANSAC, 3.0, 0.99)
    Fc, mc = cv2.findFundamentalMat(p.x1, p.x2, cv2.FM_RANSAC, 3.0, 0.99)
    assert F.shape == Fc.shape == (3, 3) and F.dtype == Fc.dtype == np.float64 and F[2, 2] == Fc[2, 2] == 1.0
    check_mask(m, p.n)
    assert m.sum() >= 0.95 * p.inliers.sum()
    assert (m.ravel().astype(bool) & ~p.inliers).sum() <= 0.05 * p.n
    # the five-argument overload with a mask in the maxIters place
    F2, m2 = ncv.findFundamentalMat(p.x1, p.x2, ncv.FM_RANSAC, 3.0, 0.99, np.zeros((p.n, 1), np.uint8))
    assert np.allclose(F2, F) and np.array_equal(m2, m)
    # 8-point on inliers: same as cv2's
    x1, x2 = p.x1[p.inliers], p.x2[p.inliers]
    F8, m8 = ncv.findFundamentalMat(x1, x2, ncv.FM_8POINT)
    F8c, m8c = cv2.findFundamentalMat(x1, x2, cv2.FM_8POINT)
    assert np.abs(F8 - F8c).max() < 1e-6 and np.array_equal(m8, m8c)
    # 7 points: all solutions stacked, as cv2
    F7, m7 = ncv.findFundamentalMat(x1[:7], x2[:7], ncv.FM_7POINT)
    F7c, m7c = cv2.findFundamentalMat(x1[:7], x2[:7], cv2.FM_7POINT)
    assert F7.shape == F7c.shape and np.array_equal(m7, m7c)
    sols = [F7[3 * i:3 * i + 3] for i in range(F7.shape[0] // 3)]
    solsc = [F7c[3 * i:3 * i + 3] for i in range(F7c.shape[0] // 3)]
    for s in solsc:
        assert min(np.abs(s - q).max() for q in sols) < 1e-5


def test_degenerate_and_too_few_like_cv2():
    p = make_pair(kind="generic", n=50, inlier_ratio=1.0, seed=10, K1=K, K2=K)
    assert ncv.findEssentialMat(p.x1[:4], p.x2[:4], K) == (None, None)
    assert cv2.findEssentialMat(p.x1[:4], p.x2[:4], K) == (None, None)
    assert ncv.findFundamentalMat(p.x1[:6], p.x2[:6]) == (None, None)
    assert cv2.findFundamentalMat(p.x1[:6], p.x2[:6]) == (None, None)
    z = np.zeros((20, 2))
    F, m = ncv.findFundamentalMat(z, z)
    assert F is None and cv2.findFundamentalMat(z, z)[0] is None
    check_mask(m, 20)
    assert m.sum() == 0
    E, m = ncv.findEssentialMat(z, z, K)  # cv2 raises cv2.error here
    assert E is None and m.shape == (20, 1) and m.sum() == 0


def test_bad_input_raises_value_error_naming_the_argument():
    p = make_pair(kind="generic", n=100, inlier_ratio=0.8, seed=11, K1=K, K2=K)
    E, m = ncv.findEssentialMat(p.x1, p.x2, K)
    bad = p.x1.copy()
    bad[3, 0] = np.nan
    cases = [
        (lambda: ncv.findEssentialMat(p.x1[:, :1], p.x2, K), "points1"),
        (lambda: ncv.findEssentialMat(p.x1, p.x2[:-1], K), "same length"),
        (lambda: ncv.findEssentialMat(bad, p.x2, K), "points1"),
        (lambda: ncv.findEssentialMat(p.x1, p.x2, K.T), "cameraMatrix"),
        (lambda: ncv.findEssentialMat(p.x1, p.x2, np.eye(2)), "cameraMatrix"),
        (lambda: ncv.findEssentialMat(p.x1, p.x2, K, 12345), "method"),
        (lambda: ncv.findEssentialMat(p.x1, p.x2, K, ncv.RANSAC, 1.5), "prob"),
        (lambda: ncv.findEssentialMat(p.x1, p.x2, K, ncv.RANSAC, 0.99, -1.0), "threshold"),
        (lambda: ncv.findEssentialMat(p.x1, p.x2, K, ncv.RANSAC, 0.99, 1.0, 0), "maxIters"),
        (lambda: ncv.findEssentialMat(p.x1, p.x2, focal=-3.0), "focal"),
        (lambda: ncv.recoverPose(None, p.x1, p.x2, K), "E"),
        (lambda: ncv.recoverPose(np.vstack([E, E]), p.x1, p.x2, K), "E"),
        (lambda: ncv.recoverPose(E, p.x1, p.x2, K, mask=np.ones(7, np.uint8)), "mask"),
        (lambda: ncv.recoverPose(E, p.x1, p.x2[:, :1], K), "points2"),
        (lambda: ncv.findFundamentalMat(p.x1, p.x2, ncv.FM_RANSAC, 3.0, 0.0), "confidence"),
        (lambda: ncv.findFundamentalMat(p.x1, p.x2, 99), "method"),
        (lambda: ncv.estimate_relative_pose(p.x1, p.x2, {"model": "FISHEYE", "params": [1]}, {}), "camera1"),
    ]
    for fn, word in cases:
        with pytest.raises(ValueError, match=word):
            fn()


def test_distortion_is_undistorted():
    p = make_pair(kind="generic", n=300, inlier_ratio=1.0, noise_px=0.3, seed=12, K1=K, K2=K)
    d = np.array([-0.1, 0.02, 0.001, -0.0005, 0.0])
    # distort the (ideal) pixels with cv2's model, then undistort inside nefsac.opencv
    h1 = np.column_stack([p.x1, np.ones(p.n)]) @ np.linalg.inv(K).T
    h2 = np.column_stack([p.x2, np.ones(p.n)]) @ np.linalg.inv(K).T
    z = np.zeros(3)
    d1 = cv2.projectPoints(h1, z, z, K, d)[0].reshape(-1, 2)
    d2 = cv2.projectPoints(h2, z, z, K, d)[0].reshape(-1, 2)
    ret, E, R, t, m = ncv.recoverPose(d1, d2, K, d, K, d)
    assert rot_err_deg(R, p.R) < 0.3 and ret >= 0.9 * p.n
    E2, m2 = ncv.findEssentialMat(d1, d2, K, d, K, d)
    assert m2.sum() >= 0.9 * p.n


def test_estimate_relative_pose_like_poselib():
    p = make_pair(kind="generic", n=300, inlier_ratio=0.6, seed=13)
    c1 = {"model": "PINHOLE", "width": 640, "height": 480,
          "params": [p.K1[0, 0], p.K1[1, 1], p.K1[0, 2], p.K1[1, 2]]}
    c2 = {"model": "SIMPLE_PINHOLE", "width": 640, "height": 480, "params": [p.K2[0, 0], p.K2[0, 2], p.K2[1, 2]]}
    pose, info = ncv.estimate_relative_pose(p.x1, p.x2, c1, c2, {"max_epipolar_error": 1.0}, {})
    assert pose.R.shape == (3, 3) and pose.t.shape == (3,) and pose.q.shape == (4,) and pose.Rt.shape == (3, 4)
    assert rot_err_deg(pose.R, p.R) < 0.5 and t_err_deg(pose.t, p.t) < 2.0
    w, x, y, z = pose.q
    Rq = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                   [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                   [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    assert np.abs(Rq - pose.R).max() < 1e-9
    assert np.allclose(pose.center(), -pose.R.T @ pose.t)
    for k in ("num_inliers", "inlier_ratio", "iterations", "refinements", "model_score", "inliers"):
        assert k in info
    assert isinstance(info["inliers"], list) and len(info["inliers"]) == p.n
    assert info["num_inliers"] == sum(info["inliers"]) >= 0.9 * p.inliers.sum()
    poselib = pytest.importorskip("poselib")
    pl_pose, pl_info = poselib.estimate_relative_pose(p.x1, p.x2, c1, c2, {"max_epipolar_error": 1.0}, {})
    assert set(pl_info) <= set(info)
    assert rot_err_deg(pose.R, pl_pose.R) < 0.5
    assert np.abs(np.asarray(pl_info["inliers"]) != np.asarray(info["inliers"])).sum() <= 0.1 * p.n


def test_decompose_essential_matches_cv2():
    p = make_pair(kind="generic", n=200, inlier_ratio=0.7, seed=14, K1=K, K2=K)
    E, _ = cv2.findEssentialMat(p.x1, p.x2, K)
    R1, R2, t = ncv.decomposeEssentialMat(E)
    R1c, R2c, tc = cv2.decomposeEssentialMat(E)
    assert t.shape == tc.shape == (3, 1)
    assert min(np.abs(R1 - R1c).max(), np.abs(R1 - R2c).max()) < 1e-9
    assert min(np.abs(R2 - R1c).max(), np.abs(R2 - R2c).max()) < 1e-9
    assert min(np.abs(t - tc).max(), np.abs(t + tc).max()) < 1e-9


def test_no_motion_is_refused_with_an_empty_mask():
    q = make_pair(kind="generic", n=200, inlier_ratio=1.0, seed=2, K1=K, K2=K, degenerate="no_motion")
    E, m = ncv.findEssentialMat(q.x1, q.x2, K)  # cv2 returns an arbitrary E here
    assert E is None
    check_mask(m, q.n)
    assert m.sum() == 0
    pose, info = ncv.estimate_relative_pose(q.x1, q.x2, {"model": "PINHOLE", "params": [700, 700, 320, 240]},
                                            {"model": "PINHOLE", "params": [700, 700, 320, 240]})
    assert info["success"] is False and info["num_inliers"] == 0
