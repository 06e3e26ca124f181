import numpy as np
import pytest

pytest.importorskip("matplotlib")

from nefsac.eval.report import plot_cdfs, summary_table, write_report


def _results():
    rng = np.random.default_rng(0)
    res = {}
    for m, scale in (("good", 1.0), ("bad", 8.0)):
        recs = [dict(R_err=float(rng.exponential(scale)), t_err=float(rng.exponential(2 * scale)),
                     seconds=float(rng.uniform(0.001, 0.02)), models=int(rng.integers(50, 500)))
                for _ in range(50)]
        recs.append(dict(R_err=np.inf, t_err=np.inf, seconds=0.05, models=None))
        res[m] = recs
    return res


def test_summary_table():
    md = summary_table(_results(), sort_by="auc@10")
    lines = md.strip().splitlines()
    assert lines[0].startswith("| method | pairs | AUC@5 | AUC@10 | AUC@20")
    assert len(lines) == 4 and lines[2].startswith("| good | 51 |")
    assert "2.0" in lines[2].split("|")[-2]         # failure % = 1/51


def test_write_report(tmp_path):
    p = write_report(_results(), tmp_path, title="synthetic")
    text = p.read_text()
    assert "# synthetic" in text and "| good |" in text
    for stem in ("rotation", "translation", "runtime"):
        f = tmp_path / f"{stem}_cdf.png"
        assert f.exists() and f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(plot_cdfs({"empty": []}, tmp_path / "e")) == 3
