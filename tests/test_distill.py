"""Distillation of a filter into a narrower network (nefsac.train.distill): the student learns the teacher's
ranking, keeps its exponents, exports to the native scorer, and is deterministic for a seed."""
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from nefsac.filter import SampleFilter  # noqa: E402
from nefsac.train import dataset as D  # noqa: E402
from nefsac.train.distill import (DistillConfig, distill, distill_inputs, distill_records,  # noqa: E402
                                  export_student, teacher_outputs)
from nefsac.train.model import NeFSACNet  # noqa: E402


def _spearman(a, b):
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def test_student_learns_the_teachers_ranking(tmp_path):
    tf = SampleFilter.load("E_driving")  # a shipped model: a random one scores every sample alike
    teacher = NeFSACNet.from_arrays(tf.arrays, 5)
    w_teacher = teacher.aggr_weights.detach().numpy().copy()
    recs = D.synthetic_pairs("driving", 6, seed=2)
    X = distill_inputs(recs[:4], "E", samples_per_pair=512, seed=0)
    assert X.dtype == np.float32 and X.shape[1:] == (5, 4) and 1500 <= len(X) <= 4 * 512
    Xt = distill_inputs(recs[4:], "E", samples_per_pair=512, seed=1)  # pairs the student never saw
    cfg = DistillConfig(width2=16, width_head=16, max_steps=300, batch_size=256, lr=3e-3, val_fraction=0.1,
                        copy_mlp1=False)
    res = distill(teacher, X, cfg, log=lambda *_: None)
    st = res.model
    assert (st.width1, st.width2, st.width_head) == (32, 16, 16) and res.steps == 300
    np.testing.assert_allclose(st.aggr_weights.detach().numpy(), w_teacher, rtol=1e-6)  # copied, frozen
    _, lt = teacher_outputs(teacher, Xt)
    with torch.no_grad():
        ls = st(torch.from_numpy(Xt))[1].numpy()
        torch.manual_seed(cfg.seed)
        ls0 = NeFSACNet(5, 32, 16, 16)(torch.from_numpy(Xt))[1].numpy()  # the student before training
    rho, rho0 = _spearman(ls, lt), _spearman(ls0, lt)
    assert rho > 0.65 and rho > rho0 + 0.15, (rho, rho0)
    # the export loads in the native scorer and scores as the torch student does
    path = export_student(res, tmp_path / "student.npz", tf, cfg, data={"pairs": 4})
    f = SampleFilter.load(path)
    assert f.problem == "E" and f.widths == {"width1": 32, "width2": 16, "width_head": 16}
    assert f.meta["training"]["steps"] == 300 and f.meta["training"]["config"]["width2"] == 16
    np.testing.assert_allclose(f.score(Xt[:64]), ls[:64], rtol=1e-3, atol=1e-4)
    # deterministic for a seed (a step budget, not a time budget)
    res2 = distill(teacher, X, cfg, log=lambda *_: None)
    assert res2.val_loss == pytest.approx(res.val_loss, rel=1e-6)


def test_point_symmetric_student_exports_and_scores_as_torch(tmp_path):
    """--point-symmetric: the one-pass student (half the work per sample) trains, keeps the teacher's exponents
    and exports with the flag, which the native scorer honours."""
    tf = SampleFilter.load("F_driving_fast")
    teacher = NeFSACNet.from_arrays(tf.arrays, 7, point_symmetric=tf.point_symmetric)
    X = distill_inputs(D.synthetic_pairs("driving", 3, seed=3), "F", samples_per_pair=256, seed=0)
    cfg = DistillConfig(width2=16, width_head=16, max_steps=40, batch_size=128, point_symmetric=True)
    res = distill(teacher, X, cfg, log=lambda *_: None)
    assert res.model.point_symmetric and res.steps == 40
    np.testing.assert_allclose(res.model.aggr_weights.detach().numpy(), teacher.aggr_weights.detach().numpy(),
                               rtol=1e-6)  # the teacher's exponents, copied and frozen
    path = export_student(res, tmp_path / "sym.npz", tf, cfg)
    f = SampleFilter.load(path)
    assert f.point_symmetric and f.meta["point_symmetric"] is True
    with torch.no_grad():
        ls = res.model(torch.from_numpy(X[:64]))[1].numpy()
    np.testing.assert_allclose(f.score(X[:64]), ls, rtol=1e-4, atol=1e-4)


def test_distill_records_rejects_unknown_domain():
    with pytest.raises(ValueError, match="domain"):
        distill_records("indoor")
