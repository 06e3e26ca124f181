"""The native pose from F: FundamentalResult.relative_pose(K1, K2), nefsac.pose and _core.pose_from_essential.

Against the truth of synthetic pairs, against cv2.recoverPose on the same E and points, the errors (ValueErrors
naming the argument), a failed result, and the CLI's F path (no OpenCV for the pose)."""
import sys

import numpy as np
import pytest

import nefsac
from nefsac import _core, synthetic
from nefsac.eval.metrics import rotation_error_deg, translation_error_deg
from nefsac.pose import RelativePose, pose_from_essential, pose_from_fundamental


def _signed_t_deg(t, t_gt):
    c = np.dot(t, t_gt) / (np.linalg.norm(t) * np.linalg.norm(t_gt))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def _normalized(x, K):
    h = np.column_stack([x, np.ones(len(x))]) @ np.linalg.inv(K).T
    return np.ascontiguousarray(h[:, :2] / h[:, 2:3])


CASES = [("generic", 1000, 0.5, 1), ("driving", 800, 0.4, 2), ("photo", 600, 0.6, 3), ("generic", 300, 0.3, 4)]


@pytest.mark.parametrize("kind,n,ratio,seed", CASES)
def test_relative_pose_is_the_truth(kind, n, ratio, seed):
    p = synthetic.make_pair(kind=kind, n=n, inlier_ratio=ratio, seed=seed)
    r = nefsac.estimate_fundamental(p.x1, p.x2, threshold=1.0, seed=seed)
    assert r.success, r
    pose = r.relative_pose(p.K1, p.K2)
    assert isinstance(pose, RelativePose)
    R, t, count, in_front = pose
    assert R.shape == (3, 3) and t.shape == (3,) and in_front.shape == (n,) and in_front.dtype == bool
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(R), 1.0)
    assert np.isclose(np.linalg.norm(t), 1.0)
    assert rotation_error_deg(R, p.R) < 1.0, rotation_error_deg(R, p.R)
    assert _signed_t_deg(t, p.t) < 3.0, _signed_t_deg(t, p.t)  # the sign too: x2 = R x1 + t
    assert count == in_front.sum() and not np.any(in_front & ~r.inliers)
    assert count >= 0.95 * r.num_inliers
    # the estimate's own points are the default; passing them gives the same pose
    again = r.relative_pose(p.K1, p.K2, p.x1, p.x2)
    assert np.array_equal(again.R, R) and np.array_equal(again.t, t) and again.num_in_front == count


@pytest.mark.parametrize("kind,n,ratio,seed", CASES)
def test_agrees_with_cv2_recover_pose(kind, n, ratio, seed):
    cv2 = pytest.importorskip("cv2")
    p = synthetic.make_pair(kind=kind, n=n, inlier_ratio=ratio, seed=seed)
    r = nefsac.estimate_fundamental(p.x1, p.x2, threshold=1.0, seed=seed)
    assert r.success
    pose = r.relative_pose(p.K1, p.K2)
    E = p.K2.T @ r.F @ p.K1
    E = E / np.linalg.norm(E)
    x1n, x2n = _normalized(p.x1[r.inliers], p.K1), _normalized(p.x2[r.inliers], p.K2)
    c, Rc, tc, mc = cv2.recoverPose(E, x1n, x2n, np.eye(3))
    assert np.allclose(pose.R, Rc, atol=1e-6), (pose.R, Rc)
    assert np.allclose(pose.t, tc.reshape(3), atol=1e-6), (pose.t, tc)
    # cv2 also drops points farther than distanceThresh (50 baselines by default: many on a driving pair, with its
    # short baseline); without that cut the counts agree to a few points (DLT and midpoint triangulations)
    assert c <= pose.num_in_front
    cf, Rf, tf, mf, _ = cv2.recoverPose(E, x1n, x2n, np.eye(3), distanceThresh=1e12)
    assert np.allclose(pose.R, Rf, atol=1e-6) and np.allclose(pose.t, tf.reshape(3), atol=1e-6)
    assert abs(pose.num_in_front - cf) <= 3, (pose.num_in_front, cf)
    # the native binding on the same E and points: the same pose and count
    R2, t2, c2, m2 = _core.pose_from_essential(E, x1n, x2n)
    assert np.array_equal(R2, pose.R) and np.array_equal(t2, pose.t) and c2 == pose.num_in_front
    assert np.array_equal(m2, pose.in_front[r.inliers])
    assert np.all(m2[(mc.reshape(-1) > 0)])  # what cv2 keeps, the native test keeps


def test_essential_result_conventions_match():
    """The pose from F and an E estimate's pose follow the same conventions (x2 = R x1 + t, unit t)."""
    p = synthetic.make_pair(kind="driving", n=800, inlier_ratio=0.5, seed=11)
    re = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, threshold=1.0, seed=1)
    rf = nefsac.estimate_fundamental(p.x1, p.x2, threshold=1.0, seed=1)
    assert re.success and rf.success
    R, t, *_ = rf.relative_pose(p.K1, p.K2)
    assert rotation_error_deg(R, re.R) < 1.0 and _signed_t_deg(t, re.t) < 3.0
    # and the essential matrix of the truth through nefsac.pose gives the truth back
    E = synthetic.skew(p.t) @ p.R
    inl = p.inliers
    pe = pose_from_essential(E, _normalized(p.x1[inl], p.K1), _normalized(p.x2[inl], p.K2))
    assert rotation_error_deg(pe.R, p.R) < 1e-6 and _signed_t_deg(pe.t, p.t) < 1e-5
    assert pe.num_in_front >= 0.9 * inl.sum()  # noisy far points of a driving scene may land behind


def test_pose_from_fundamental_mask_and_cv2_layout():
    p = synthetic.make_pair(kind="generic", n=400, inlier_ratio=0.7, seed=5)
    F = p.F
    full = pose_from_fundamental(F, p.x1, p.x2, p.K1, p.K2, mask=p.inliers)
    assert rotation_error_deg(full.R, p.R) < 0.5 and translation_error_deg(full.t, p.t) < 2.0
    assert not np.any(full.in_front & ~p.inliers)
    # cv2's (n, 1, 2) point layout and float32 are accepted by the binding
    x1n = _normalized(p.x1[p.inliers], p.K1)
    x2n = _normalized(p.x2[p.inliers], p.K2)
    E = p.K2.T @ F @ p.K1
    a = _core.pose_from_essential(E, x1n, x2n)
    b = _core.pose_from_essential(E, x1n.reshape(-1, 1, 2), x2n.reshape(-1, 1, 2).astype(np.float32))
    assert np.allclose(a[0], b[0], atol=1e-5) and abs(a[2] - b[2]) <= 2


def test_binding_errors_name_the_argument():
    x = np.zeros((5, 2))
    E = np.eye(3)
    for bad, name in ((np.eye(2), "E"), (np.zeros(9), "E"), (None, "E"), ("abc", "E"),
                      (np.array([[np.nan, 0, 0], [0, 1, 0], [0, 0, 0]]), "E")):
        with pytest.raises(ValueError, match=rf"^{name}"):
            _core.pose_from_essential(bad, x, x)
    for bad in (np.zeros((5, 3)), np.zeros(10), np.zeros((0, 2)), None, np.full((5, 2), np.inf),
                np.array([["a", "b"]] * 5)):
        with pytest.raises(ValueError, match=r"^x1"):
            _core.pose_from_essential(E, bad, x)
        with pytest.raises(ValueError, match=r"^x2"):
            _core.pose_from_essential(E, x, bad)
    with pytest.raises(ValueError, match="same length"):
        _core.pose_from_essential(E, x, np.zeros((4, 2)))
    # a degenerate E (rank far from 2, or zero) gives no pose, not an exception
    R, t, c, m = _core.pose_from_essential(np.zeros((3, 3)), x + 0.1, x - 0.1)
    assert c == 0 and np.array_equal(R, np.eye(3)) and np.array_equal(t, np.zeros(3)) and not m.any()


def test_relative_pose_errors():
    p = synthetic.make_pair(kind="generic", n=300, inlier_ratio=0.6, seed=7)
    r = nefsac.estimate_fundamental(p.x1, p.x2, threshold=1.0)
    assert r.success
    with pytest.raises(ValueError, match="K1"):
        r.relative_pose(p.K1.T, p.K2)  # transposed: last row is not [0, 0, 1]
    with pytest.raises(ValueError, match="K2"):
        r.relative_pose(p.K1, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="K1"):
        r.relative_pose(np.eye(2), p.K2)
    with pytest.raises(ValueError, match="K2"):
        r.relative_pose(p.K1, None)
    with pytest.raises(ValueError, match="x1 and x2"):
        r.relative_pose(p.K1, p.K2, p.x1)
    with pytest.raises(ValueError, match="x1"):
        r.relative_pose(p.K1, p.K2, p.x1[:10], p.x2)
    with pytest.raises(ValueError, match="x1 must hold the estimate's 300"):
        r.relative_pose(p.K1, p.K2, p.x1[:10], p.x2[:10])  # not the estimate's points
    for bad in (np.eye(2), None, [["a"] * 3] * 3, np.full((3, 3), np.nan)):
        with pytest.raises(ValueError, match=r"^F"):
            pose_from_fundamental(bad, p.x1, p.x2, p.K1, p.K2)
    with pytest.raises(ValueError, match="mask"):
        pose_from_fundamental(r.F, p.x1, p.x2, p.K1, p.K2, mask=np.zeros(300, bool))


def test_a_failed_result_refuses():
    p = synthetic.make_pair(kind="generic", n=200, seed=3, degenerate="no_motion")
    r = nefsac.estimate_fundamental(p.x1, p.x2, threshold=1.0)
    if r.success:  # the degenerate pair may still fit an F; build a failed result by hand then
        r = nefsac.FundamentalResult(F=r.F, inliers=np.zeros(200, bool), num_inliers=0, success=False,
                                     reason="degenerate_input", cost=0.0, stats={})
    with pytest.raises(ValueError, match=r"failed \(reason="):
        r.relative_pose(p.K1, p.K2)
    # a result built by hand holds no points: relative_pose asks for them
    q = synthetic.make_pair(kind="generic", n=300, inlier_ratio=0.6, seed=8)
    good = nefsac.estimate_fundamental(q.x1, q.x2, threshold=1.0)
    bare = nefsac.FundamentalResult(F=good.F, inliers=good.inliers, num_inliers=good.num_inliers, success=True,
                                    reason=good.reason, cost=good.cost, stats=good.stats)
    assert bare == good  # the kept points are not compared
    with pytest.raises(ValueError, match="pass x1 and x2"):
        bare.relative_pose(q.K1, q.K2)
    assert rotation_error_deg(bare.relative_pose(q.K1, q.K2, q.x1, q.x2).R, q.R) < 1.0


def test_the_result_keeps_its_own_points():
    """Changing the caller's arrays after the estimate does not change the pose (the result holds a copy)."""
    p = synthetic.make_pair(kind="generic", n=400, inlier_ratio=0.6, seed=9)
    x1, x2 = p.x1.copy(), p.x2.copy()
    r = nefsac.estimate_fundamental(x1, x2, threshold=1.0)
    before = r.relative_pose(p.K1, p.K2)
    x1[:] = 0.0
    x2[:] = 1.0
    after = r.relative_pose(p.K1, p.K2)
    assert np.array_equal(before.R, after.R) and before.num_in_front == after.num_in_front
    # the batch results hold theirs too
    rs = nefsac.estimate_fundamental_batch([(p.x1, p.x2)], threads=1, threshold=1.0)
    assert rotation_error_deg(rs[0].relative_pose(p.K1, p.K2).R, p.R) < 1.0


_CLI_NO_CV2_POSE = r"""
import sys
import cv2
import nefsac
import nefsac.opencv
from nefsac import cli
from nefsac.eval import peers

def boom(*a, **k):
    raise AssertionError("OpenCV's pose used for nefsac's F result")

cv2.recoverPose = boom
peers.pose_from_fundamental = peers.pose_from_essential = nefsac.opencv.recoverPose = boom
calls = []
real = nefsac.FundamentalResult.relative_pose
nefsac.FundamentalResult.relative_pose = lambda self, *a, **k: calls.append(1) or real(self, *a, **k)
rc = cli.main(sys.argv[1:])
assert rc == 0 and calls == [1], (rc, calls)
"""


def test_cli_pose_from_f_uses_no_opencv_for_the_pose():
    """`nefsac pose --problem F`'s pose comes from relative_pose: cv2.recoverPose and the peers' pose helpers are
    never called (OpenCV still matches the SIFT features). In a subprocess: SIFT's threads in this process would
    make a later forking test (test_cli's pair set with --jobs 2) hang."""
    pytest.importorskip("cv2")
    import json
    import os
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    kitti = Path(os.environ.get("NEFSAC_SHARED", root.parent / "shared")) / "data" / "kitti" / "sequences" / "06"
    if not (kitti / "image_0" / "000010.png").is_file():
        pytest.skip("KITTI sample data absent")
    env = dict(os.environ)  # the same nefsac as this process (the installed package, or PYTHONPATH's)
    out = subprocess.run([sys.executable, "-c", _CLI_NO_CV2_POSE, "pose", str(kitti / "image_0" / "000010.png"),
                          str(kitti / "image_0" / "000012.png"), "--K", "707.0912,707.0912,601.8873,183.1104",
                          "--problem", "F", "--json", "--max-features", "2000"],
                         capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["success"] and res["R"] is not None and res["rotation_deg"] < 2.0
    assert abs(res["t"][2]) > 0.95  # driving forward


def test_cli_eval_f_uses_relative_pose(monkeypatch):
    """`nefsac eval`'s nefsac methods on F get their pose from relative_pose, not the peers' helpers."""
    from types import SimpleNamespace
    from nefsac import cli
    from nefsac.eval import peers

    def boom(*a, **k):
        raise AssertionError("OpenCV's pose used for nefsac's F result")

    monkeypatch.setattr(peers, "pose_from_fundamental", boom)
    monkeypatch.setattr(peers, "pose_from_essential", boom)
    p = synthetic.make_pair(kind="driving", n=500, inlier_ratio=0.5, seed=21)
    rec = SimpleNamespace(x1=p.x1, x2=p.x2, K1=p.K1, K2=p.K2, R=p.R, t=p.t, quality=None, name="syn", gap=1,
                          n=500, image_size1=p.image_size1, image_size2=p.image_size2)
    (m,) = cli.parse_methods(["nefsac"], "F", load_filters=False)
    out = cli._run_method(m, rec, "F", 1.0)
    assert out["error"] is None, out
    assert out["R_err"] < 1.0 and out["t_err"] < 3.0, out
