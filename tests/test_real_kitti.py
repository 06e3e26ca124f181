"""Real data: SIFT (ratio 0.8) on shared KITTI 06 pairs with frame gaps 1-5; the estimated pose matches the
ground truth. Skipped when ../shared is absent."""
import numpy as np
import pytest

import nefsac
from nefsac.eval.metrics import rotation_error_deg, translation_error_deg


@pytest.fixture(scope="module")
def kitti_problems(shared_data, tmp_path_factory):
    pytest.importorskip("cv2")
    from nefsac.data.kitti import KittiSequence
    from nefsac.data.matching import match_sift
    seq = KittiSequence(shared_data / "kitti", "06")
    cache = tmp_path_factory.mktemp("matches")
    out = []
    # frames 0-10 have a known ground-truth yaw offset at larger gaps; use later frames
    for i, gap in [(12, 1), (16, 2), (20, 3), (25, 4), (30, 5), (35, 1), (38, 2), (41, 3), (44, 4), (45, 5)]:
        p = seq.pair(i, i + gap)
        m = match_sift(p.image1, p.image2, ratio=0.8, cache=cache)
        out.append((p, m))
    return out


def test_kitti_essential_matches_ground_truth(kitti_problems):
    r_err, t_err = [], []
    for p, m in kitti_problems:
        r = nefsac.estimate_essential(m.x1, m.x2, p.K1, p.K2, quality=m.quality)
        assert r.success, (p.name, r)
        r_err.append(rotation_error_deg(r.R, p.R))
        t_err.append(translation_error_deg(r.t, p.t))
    assert np.median(r_err) < 0.1, r_err
    assert np.median(t_err) < 2.0, t_err


def test_kitti_fundamental_fits_ground_truth(kitti_problems):
    from nefsac.data import fundamental_from_pose
    meds = []
    for p, m in kitti_problems[:5]:
        r = nefsac.estimate_fundamental(m.x1, m.x2, quality=m.quality, image_size1=p.image_size1,
                                        image_size2=p.image_size2)
        assert r.success
        # the inliers of the estimate are consistent with the ground-truth geometry
        Fgt = fundamental_from_pose(p.R, p.t, p.K1, p.K2)
        x1, x2 = m.x1[r.inliers], m.x2[r.inliers]
        h1, h2 = np.c_[x1, np.ones(len(x1))], np.c_[x2, np.ones(len(x2))]
        Fx1, Ftx2 = h1 @ Fgt.T, h2 @ Fgt
        num = np.sum(h2 * Fx1, 1)
        den = Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2 + Ftx2[:, 0] ** 2 + Ftx2[:, 1] ** 2
        meds.append(np.median(np.abs(num) / np.sqrt(den)))
    assert np.median(meds) < 1.0, meds
