"""Kernel levels: detection, NEFSAC_CPU, and results that do not depend on the level."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import nefsac

ROOT = Path(__file__).resolve().parent.parent
FINGERPRINT = ROOT / "bench" / "fingerprint.py"
LEVELS = ("generic", "avx2", "avx512", "avx512bf16", "amx")
STACK = {"generic": "_core_base", "avx2": "_core_v3", "avx512": "_core_v3", "avx512bf16": "_core_v3",
         "amx": "_core_v3"}


def _run(code: str, level: str = None, **kw):
    env = dict(os.environ)
    env.pop("NEFSAC_CPU", None)
    if level is not None:
        env["NEFSAC_CPU"] = level
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300, **kw)


def test_cpu_info_reports_the_levels():
    info = nefsac.cpu_info()
    assert info["level"] in LEVELS and info["best"] in LEVELS
    assert info["available"][0] == "generic" and info["level"] in info["available"]
    assert set(info["available"]) <= set(info["compiled"])
    assert LEVELS.index(info["level"]) <= LEVELS.index(info["best"])
    assert info["forced"] == bool(os.environ.get("NEFSAC_CPU"))
    if not info["forced"]:
        assert info["level"] == info["best"] == info["available"][-1]
    f = info["features"]
    if "avx2" in info["available"]:
        assert f["avx2"] and f["fma"] and f["os_avx"]
    if "avx512" in info["available"]:
        assert f["avx512f"] and f["avx512bw"] and f["os_avx512"]
    assert nefsac._core.bfloat16_supported() == (info["level"] in ("avx512bf16", "amx"))
    assert info["module"] == STACK[info["level"]] == nefsac._core.__name__.rsplit(".", 1)[-1]


def test_nefsac_cpu_forces_each_available_level():
    for level in nefsac.cpu_info()["available"]:
        r = _run("import nefsac, json; print(json.dumps(nefsac.cpu_info()))", level)
        assert r.returncode == 0, r.stderr
        info = json.loads(r.stdout)
        assert info["level"] == level and info["forced"] and info["module"] == STACK[level]


def test_nefsac_cpu_errors_name_the_variable():
    r = _run("import nefsac", "sse9")
    assert r.returncode != 0 and "NEFSAC_CPU='sse9' is not a level" in r.stderr and "ValueError" in r.stderr
    missing = [lv for lv in LEVELS if lv not in nefsac.cpu_info()["available"]]
    if missing:
        r = _run("import nefsac", missing[-1])
        assert r.returncode != 0 and f"NEFSAC_CPU='{missing[-1]}' asks for a level" in r.stderr
        assert "available here: generic" in r.stderr


def test_bf16_is_opt_in():
    assert nefsac.RansacOptions().filter_precision == "fp32"
    from nefsac import synthetic
    p = synthetic.make_pair(kind="driving", n=400, inlier_ratio=0.4, seed=1)
    r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, filter="driving", sampler="uniform",
                                  filter_mode="fixed", seed=1)
    assert r.stats["filter_precision"] == "fp32"


def _fingerprints(tmp_path, levels):
    outs = {}
    for level in levels:
        out = tmp_path / f"{level}.json"
        r = _run(f"import runpy, sys; sys.argv = ['fingerprint', 'run', '--quick', '--out', {str(out)!r}]; "
                 f"runpy.run_path({str(FINGERPRINT)!r}, run_name='__main__')", level)
        assert r.returncode == 0, r.stderr[-2000:]
        outs[level] = json.loads(out.read_text())
        assert outs[level]["level"] == level
    return outs


@pytest.mark.skipif(not FINGERPRINT.is_file(), reason="needs the source tree's bench/fingerprint.py")
def test_every_level_gives_identical_results(tmp_path):
    """The fixed suite (E and F, every sampler and score, with and without the filter, raw network and prior
    scores) under each level this machine has: bit-identical models, masks, counted stats and scores within a
    stack of the library; across the two stacks the estimates agree (the same success and reason, inlier counts
    within 2%, on all but a few of the cases)."""
    levels = nefsac.cpu_info()["available"]
    outs = _fingerprints(tmp_path, levels)
    for stack in sorted(set(STACK[lv] for lv in levels)):
        group = [lv for lv in levels if STACK[lv] == stack]
        ref = outs[group[0]]
        assert len(ref["cases"]) >= 60
        assert sum(1 for c in ref["cases"].values() if c.get("stats", {}).get("samples_scored", 0) > 0) >= 10
        for level in group[1:]:
            r = subprocess.run([sys.executable, str(FINGERPRINT), "compare", str(tmp_path / f"{group[0]}.json"),
                                str(tmp_path / f"{level}.json")], capture_output=True, text=True)
            assert r.returncode == 0, f"{group[0]} vs {level}:\n{r.stdout}"
    if "generic" in levels and len(levels) > 1:
        a, b = outs["generic"]["cases"], outs[levels[-1]]["cases"]
        assert set(a) == set(b)
        est = [k for k in a if k.startswith(("E/", "F/"))]
        agree = sum(a[k]["success"] == b[k]["success"] and a[k]["reason"] == b[k]["reason"]
                    and abs(a[k]["num_inliers"] - b[k]["num_inliers"]) <= 0.02 * max(a[k]["num_inliers"], 1)
                    for k in est)
        assert agree >= 0.9 * len(est), f"{agree} of {len(est)}"


@pytest.mark.skipif(not FINGERPRINT.is_file(), reason="needs the source tree's bench/fingerprint.py")
def test_fingerprint_compare_reports_a_difference(tmp_path):
    a = {"level": "x", "quick": True, "cases": {"E/a": {"success": True, "mask": "00", "model_exact": "1",
                                                         "model": [1.0], "stats": {"iterations": 5}}}}
    b = json.loads(json.dumps(a))
    b["cases"]["E/a"]["stats"]["iterations"] = 6
    pa, pb = tmp_path / "a.json", tmp_path / "b.json"
    pa.write_text(json.dumps(a)), pb.write_text(json.dumps(b))
    r = subprocess.run([sys.executable, str(FINGERPRINT), "compare", str(pa), str(pb)], capture_output=True, text=True)
    assert r.returncode == 1 and "E/a: stats" in r.stdout
    b["cases"]["E/a"]["stats"]["iterations"] = 5
    b["cases"]["E/a"]["model_exact"] = "2"
    pb.write_text(json.dumps(b))
    r = subprocess.run([sys.executable, str(FINGERPRINT), "compare", str(pa), str(pb)], capture_output=True, text=True)
    assert r.returncode == 1
    r = subprocess.run([sys.executable, str(FINGERPRINT), "compare", str(pa), str(pb), "--rounded"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout


def test_network_scores_do_not_depend_on_the_level():
    """Raw float32 scores of a shipped model under every available level, bit for bit within a stack (the levels
    of the v3 stack: avx2, avx512, avx512bf16, amx), and close across the two."""
    levels = nefsac.cpu_info()["available"]
    code = ("import numpy as np, sys; from nefsac.filter import SampleFilter; "
            "f = SampleFilter.load('F_driving'); rng = np.random.default_rng(4); "
            "b = rng.uniform(-1, 1, (77, 7, 4)).astype(np.float32); "
            "sys.stdout.write(np.asarray(f.score(b), dtype=np.float32).tobytes().hex())")
    outs = {lv: _run(code, lv) for lv in levels}
    for lv, r in outs.items():
        assert r.returncode == 0, r.stderr[-2000:]
    scores = {lv: np.frombuffer(bytes.fromhex(r.stdout), dtype=np.float32) for lv, r in outs.items()}
    ref = scores[levels[0]]
    assert ref.size == 77 and np.isfinite(ref).all()
    for lv in levels[1:]:
        first = next(x for x in levels if STACK[x] == STACK[lv])
        if first != lv:
            assert outs[lv].stdout == outs[first].stdout, lv
        np.testing.assert_allclose(scores[lv], ref, rtol=1e-4, atol=1e-4)
