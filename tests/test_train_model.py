"""nefsac.train.model.NeFSACNet: parameter count, parity with the authors' models, weight exchange, invariances."""
import os
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from nefsac.train.model import ARRAY_KEYS, DEFAULT_PARAM_COUNT, NeFSACNet  # noqa: E402

from conftest import REFERENCE_DIR as REF_DIR  # noqa: E402
needs_ref = pytest.mark.skipif(not (REF_DIR / "nefsac_E_kitti.npz").is_file(),
                               reason=f"reference models not available in {REF_DIR}")


def test_param_count_and_keys():
    net = NeFSACNet(5)
    assert net.num_parameters() == DEFAULT_PARAM_COUNT == 11718
    assert sorted(net.state_dict().keys()) == sorted(ARRAY_KEYS)
    assert NeFSACNet(7, 16, 32, 8).num_parameters() == (4 * 16 + 16 + 16 * 16 + 16) + (32 * 32 + 32 + 32 * 32 + 32) \
        + (32 * 8 + 8 + 8 * 3 + 3) + 3


@needs_ref
@pytest.mark.parametrize("name", ["E_kitti", "E_phototourism", "F_kitti", "F_phototourism"])
def test_reference_parity(name):
    with np.load(REF_DIR / f"nefsac_{name}.npz") as z:
        arrays = {k: z[k] for k in z.files}
    cases = np.load(REF_DIR / f"nefsac_{name}_cases.npz")
    net = NeFSACNet.from_arrays(arrays, sample_size=cases["inputs"].shape[1])
    for k, v in net.to_arrays().items():
        np.testing.assert_array_equal(v, arrays[k])
    with torch.no_grad():
        logits, log_score = net.double()(torch.from_numpy(cases["inputs"]).double())
    np.testing.assert_allclose(np.exp(log_score.numpy()), cases["score"], rtol=1e-9)
    np.testing.assert_allclose(torch.sigmoid(logits).numpy(), cases["branches"], rtol=1e-9)
    with torch.no_grad():
        _, ls32 = net.float()(torch.from_numpy(cases["inputs"]))
    rel = np.abs(np.exp(ls32.double().numpy()) / cases["score"] - 1)
    assert rel.max() < 1e-4  # torch's float32 kernels (2.3e-5 on E_kitti); the native path is checked to 1e-5


@pytest.mark.parametrize("point_symmetric", [False, True])
def test_matches_native_filter(point_symmetric):
    pytest.importorskip("nefsac._core")
    from nefsac.filter import SampleFilter

    torch.manual_seed(0)
    net = NeFSACNet(7, point_symmetric=point_symmetric)
    with torch.no_grad():
        net.aggr_weights.copy_(torch.tensor([0.6, 0.9, 0.05]))
    filt = SampleFilter(net.to_arrays(), {"problem": "F", "point_symmetric": point_symmetric})
    back = NeFSACNet.from_arrays({**net.to_arrays(), "__meta__": filt.meta})
    assert back.point_symmetric == point_symmetric
    x = np.random.default_rng(0).uniform(-1, 1, (300, 7, 4)).astype(np.float32)
    with torch.no_grad():
        logits, log_score = net(torch.from_numpy(x))
    ls, br = filt.score_and_branches(x)
    np.testing.assert_allclose(ls, log_score.numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(br, torch.sigmoid(logits).numpy(), rtol=1e-4, atol=1e-7)


def test_invariances_and_input_checks():
    torch.manual_seed(1)
    net = NeFSACNet(5)
    x = torch.rand(64, 5, 4) * 2 - 1
    with torch.no_grad():
        _, a = net(x)
        _, s = net(x[..., [2, 3, 0, 1]])
        _, p = net(x[:, torch.randperm(5)])
    torch.testing.assert_close(a, s)
    torch.testing.assert_close(a, p)
    with pytest.raises(ValueError):
        net(torch.zeros(2, 7, 4))
    with pytest.raises(ValueError):
        NeFSACNet.from_arrays({"aggr_weights": np.ones(3)})
    bad = net.to_arrays()
    bad["mlp2.layers.0.weight"] = bad["mlp2.layers.0.weight"][:, :10]
    with pytest.raises(ValueError, match="shape"):
        NeFSACNet.from_arrays(bad)


def test_detach_branches_trains_only_aggr():
    torch.manual_seed(2)
    net = NeFSACNet(5)
    x = torch.rand(16, 5, 4)
    _, ls = net(x, detach_branches=True)
    ls.sum().backward()
    assert net.aggr_weights.grad is not None and net.aggr_weights.grad.abs().sum() > 0
    assert all(p.grad is None for n, p in net.named_parameters() if n != "aggr_weights")
    net.zero_grad(set_to_none=True)
    _, ls = net(x)
    ls.sum().backward()
    assert net.mlp1.layers[0].weight.grad is not None
