import numpy as np
import pytest

from nefsac.eval.metrics import (pose_auc, pose_error_deg, rotation_error_deg, summarize,
                                 translation_error_deg)
from nefsac.synthetic import rotation_about_axis


def test_rotation_error():
    R = rotation_about_axis([0.3, 1, 0.2], np.deg2rad(7.0))
    assert rotation_error_deg(R, np.eye(3)) == pytest.approx(7.0, abs=1e-9)
    assert rotation_error_deg(R, R) == pytest.approx(0.0, abs=1e-5)
    assert rotation_error_deg(None, R) == np.inf
    assert rotation_error_deg(np.full((3, 3), np.nan), R) == np.inf


def test_translation_error_sign_agnostic():
    t = np.array([1.0, 0, 0])
    assert translation_error_deg(-t, t) == pytest.approx(0.0)
    assert translation_error_deg(3 * t, t) == pytest.approx(0.0)
    assert translation_error_deg([0, 1, 0], t) == pytest.approx(90.0)
    a = np.deg2rad(30)
    assert translation_error_deg([np.cos(a), np.sin(a), 0], t) == pytest.approx(30.0)
    assert translation_error_deg([-np.cos(a), -np.sin(a), 0], t) == pytest.approx(30.0)
    assert translation_error_deg([-np.cos(a), np.sin(a), 0], t) == pytest.approx(30.0)
    assert translation_error_deg(None, t) == np.inf
    assert translation_error_deg(np.zeros(3), t) == np.inf
    assert np.isnan(translation_error_deg(t, np.zeros(3)))


def test_pose_error_is_max():
    R = rotation_about_axis([0, 1, 0], np.deg2rad(3.0))
    a = np.deg2rad(8)
    assert pose_error_deg(R, [np.sin(a), 0, np.cos(a)], np.eye(3), [0, 0, 1]) == pytest.approx(8.0)
    assert pose_error_deg(R, [0, 0, 1], np.eye(3), [0, 0, 1]) == pytest.approx(3.0)
    assert pose_error_deg(R, [0, 0, 1], np.eye(3), np.zeros(3)) == pytest.approx(3.0)   # pure rotation gt
    assert pose_error_deg(None, None, np.eye(3), [0, 0, 1]) == np.inf


def _auc_reference(errors, T, steps=200001):
    """Numerical integral of the empirical recall curve (right-continuous step function) up to T."""
    e = np.sort(np.asarray(errors, float))
    x = np.linspace(0, T, steps)
    rec = np.searchsorted(e, x, side="right") / len(e)
    return np.trapz(rec, x) / T if hasattr(np, "trapz") else np.trapezoid(rec, x) / T


def test_pose_auc_values():
    assert pose_auc([0, 0, 0], [5]) == [pytest.approx(1.0)]
    assert pose_auc([np.inf] * 4, [5, 10]) == [0.0, 0.0]
    assert pose_auc([], [5]) == [0.0]
    # a single error e < T: recall rises linearly from 0 at 0 to 1 at e (SuperGlue's trapezoid), then 1
    assert pose_auc([2.0], [5])[0] == pytest.approx((0.5 * 2 + 3) / 5)
    # half failures
    assert pose_auc([0.0, np.inf], [10])[0] == pytest.approx(0.5)
    # error exactly at the threshold counts with zero area
    assert pose_auc([5.0], [5])[0] == pytest.approx(0.5)
    # with many samples, close to the integral of the step recall curve
    rng = np.random.default_rng(0)
    errs = np.concatenate([rng.exponential(4.0, 3000), np.full(300, np.inf)])
    for T, a in zip((5, 10, 20), pose_auc(errs, (5, 10, 20))):
        assert a == pytest.approx(_auc_reference(errs, T), abs=2e-3)
    # monotone in the errors
    assert pose_auc(errs * 0.5, [10])[0] > pose_auc(errs, [10])[0]


def test_summarize():
    recs = [dict(R_err=1.0, t_err=2.0, seconds=0.010, models=100),
            dict(R_err=3.0, t_err=1.0, seconds=0.020, models=300),
            dict(R_err=np.inf, t_err=np.inf, seconds=0.030, models=None)]
    s = summarize(recs)
    assert s["n"] == 3
    assert s["median_R_err"] == pytest.approx(3.0) and s["mean_R_err"] == pytest.approx(2.0)
    assert s["median_pose_err"] == pytest.approx(3.0)
    assert s["failure_rate"] == pytest.approx(1 / 3)
    assert s["median_ms"] == pytest.approx(20.0) and s["mean_ms"] == pytest.approx(20.0)
    assert s["mean_models"] == pytest.approx(200.0)
    assert s["auc@5"] == pytest.approx(100 * pose_auc([2.0, 3.0, np.inf], [5])[0])
    assert s["auc@5"] < s["auc@10"] < s["auc@20"]
