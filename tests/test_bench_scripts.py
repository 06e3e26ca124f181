"""The benchmark scripts run against the nefsac that is importable (installed, or an in-place build on PYTHONPATH),
never a checkout's python/ folder put first on sys.path; the generated benchmark docs are up to date."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import nefsac

REPO = Path(__file__).resolve().parents[1]
# every script with an argument parser (bench_easy_overhead.py runs on import; fingerprint.py is checked by CI)
SCRIPTS = ["bench_budget.py", "bench_build_ab.py", "bench_estimators.py", "bench_filter_speed.py", "bench_labels.py",
           "bench_scale.py", "soak.py", "make_docs.py"]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(nefsac.__file__).resolve().parents[1])  # the nefsac under test, wherever it is
    return env


@pytest.mark.parametrize("script", SCRIPTS)
def test_bench_scripts_import_the_package_not_the_checkout(tmp_path, script):
    # a copy of bench/ beside a python/nefsac that cannot be imported: a script that puts the checkout's python/
    # first on sys.path (as a fresh clone without a build has it) fails on it
    shutil.copytree(REPO / "bench", tmp_path / "bench", ignore=shutil.ignore_patterns("results", "__pycache__"))
    fake = tmp_path / "python" / "nefsac"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('the checkout shadowed the package under test')\n")
    p = subprocess.run([sys.executable, str(tmp_path / "bench" / script), "--help"], cwd=tmp_path, env=_env(),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "shadowed" not in p.stderr and "usage" in p.stdout.lower()


def test_benchmark_docs_are_generated_from_the_current_results():
    p = subprocess.run([sys.executable, str(REPO / "bench" / "make_docs.py"), "--check"], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    text = (REPO / "docs" / "benchmarks.md").read_text()
    for f in sorted((REPO / "bench" / "results").glob("estimators_*.md")):
        assert f"bench/results/{f.name}" in text  # every current estimator table is in the docs
