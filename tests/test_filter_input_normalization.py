"""The estimators feed a filter its points in the convention its metadata names (input_normalization), read by
the native ranker factory (estimators/network_ranker.hpp: filter_input_points), not inferred from the problem."""
import pytest

import nefsac
from nefsac import synthetic
from nefsac.filter import SampleFilter


def _run_e(f, p):
    return nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, filter=f, filter_mode="fixed", filter_batch=2000,
                                     filter_keep=100, sampler="uniform", seed=5, filter_prior=None)


def test_the_metadata_convention_reaches_the_estimator():
    p = synthetic.make_pair(kind="generic", n=600, inlier_ratio=0.3, noise_px=0.5, seed=7)
    f = SampleFilter.load("photo", problem="E")
    assert f.input_normalization == "camera" and f._native.input_normalization == "camera"
    cam = _run_e(f, p)
    assert _run_e(f, p).inliers.tobytes() == cam.inliers.tobytes()  # deterministic
    f._native.input_normalization = "image_unit"  # as a model whose metadata says so
    try:
        unit = _run_e(f, p)
    finally:
        f._native.input_normalization = "camera"
    # the network sees other inputs: another ranking of the same batches
    assert (unit.stats["filter_hits"], unit.stats["models_evaluated"]) != \
        (cam.stats["filter_hits"], cam.stats["models_evaluated"])


def test_camera_convention_needs_the_calibrated_problem():
    p = synthetic.make_pair(kind="generic", n=300, inlier_ratio=0.5, noise_px=0.5, seed=8)
    f = SampleFilter.load("driving", problem="F")
    f._native.input_normalization = "camera"
    try:
        with pytest.raises(ValueError, match="camera-normalized model needs the calibrated"):
            nefsac.estimate_fundamental(p.x1, p.x2, filter=f)
    finally:
        f._native.input_normalization = "image_unit"
    with pytest.raises(ValueError, match="input_normalization must be"):
        f._native.input_normalization = "pixels"
