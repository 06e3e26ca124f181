#!/usr/bin/env python3
"""Time and peak memory against the number of correspondences n (10^3 .. 10^6), E and F.

Each (problem, n) runs in a fresh subprocess (so that the peak resident set size, VmHWM (``ru_maxrss`` off Linux), which also
counts native allocations that tracemalloc cannot see, belongs to that n alone). The child builds the
correspondences (vectorized, 60% inliers), records its peak RSS with the data in memory, runs the estimator with
a fixed number of iterations (min_iterations = max_iterations, so the work per hypothesis is what scales) and
records the peak RSS again. Reported: seconds, microseconds per correspondence, peak RSS, and the estimator's
own peak (peak after minus peak before). Checks: time grows linearly (per-point cost at 10^6 within 2.5x of the
one at 10^4) and the peak RSS at 10^6 is under 240 MB (the default pipeline's filtered stage keeps the
network's and the prior's per-correspondence inputs: about 20 MB more than the plain estimator at 10^6).

Usage: PYTHONPATH=python .venv/bin/python bench/bench_scale.py [--iterations 50] [--repeats 1]
Writes bench/results/scale_<date>.md (and prints it).
"""
from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NS = (10**3, 10**4, 10**5, 10**6)
LIMIT_MB = 240.0

CHILD = r"""
import json, resource, sys, time
import numpy as np
problem, n, iters, repeats = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
import nefsac
from nefsac import synthetic

def peak_mb():
    # VmHWM: this process's own high-water mark (ru_maxrss can carry the forking parent's over exec)
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kilobytes

base = peak_mb()
rng = np.random.default_rng(0)
K = synthetic.KITTI_K
R = synthetic.rotation_about_axis([0.1, 1.0, 0.05], 0.05)
t = np.array([0.1, 0.02, 1.0])
x1 = np.empty((n, 2)); x2 = np.empty((n, 2))
for s in range(0, n, 65536):  # in chunks: the generator's temporaries stay small
    e = min(n, s + 65536); m = e - s
    X = np.c_[rng.uniform(-8, 8, m), rng.uniform(-2, 2, m), rng.uniform(5, 40, m)]
    a = X @ K.T; b = (X @ R.T + t) @ K.T
    x1[s:e] = a[:, :2] / a[:, 2:] + rng.normal(0, 0.5, (m, 2))
    x2[s:e] = b[:, :2] / b[:, 2:] + rng.normal(0, 0.5, (m, 2))
out = rng.random(n) > 0.6
x2[out] = rng.uniform([0, 0], [1226, 370], (int(out.sum()), 2))
q = rng.random(n)
del X, a, b, out
before = peak_mb()
opts = dict(max_iterations=iters, min_iterations=iters, seed=1)
best = float("inf")
for _ in range(repeats):
    t0 = time.perf_counter()
    if problem == "E":
        r = nefsac.estimate_essential(x1, x2, K, K, quality=q, **opts)
    else:
        r = nefsac.estimate_fundamental(x1, x2, quality=q, image_size1=(1226, 370), image_size2=(1226, 370), **opts)
    best = min(best, time.perf_counter() - t0)
after = peak_mb()
print(json.dumps(dict(problem=problem, n=n, seconds=best, success=r.success, inliers=int(r.num_inliers),
                      iterations=r.stats["iterations"], base_mb=base, data_mb=before, peak_mb=after)))
"""


def run_one(problem: str, n: int, iters: int, repeats: int, pythonpath: "str | None" = str(ROOT / "python")) -> dict:
    """One fresh process; ``pythonpath=None`` uses the installed package (the tests), else the source tree."""
    env = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    out = subprocess.run([sys.executable, "-c", CHILD, problem, str(n), str(iters), str(repeats)],
                         capture_output=True, text=True, check=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--iterations", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / f"scale_{time.strftime('%Y-%m-%d', time.gmtime())}.md"))
    args = ap.parse_args()
    rows = []
    for problem in ("E", "F"):
        for n in NS:
            r = run_one(problem, n, args.iterations, args.repeats if n < 10**6 else 1)
            rows.append(r)
            print(json.dumps(r), flush=True)
    lines = [
        "# Scale: time and peak memory against n",
        "",
        f"`bench/bench_scale.py --iterations {args.iterations}`: one fresh process per row, "
        f"{args.iterations} hypotheses exactly (min = max iterations), 60% inliers, default options otherwise "
        "(SPRT, LO+refine, final refinement). Peak RSS from the child's VmHWM (`/proc/self/status`; `ru_maxrss` elsewhere) (native memory "
        "included); 'estimator' is the peak after the call minus the peak with the data built. "
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}, single thread "
        "(timings on a shared machine: compare within a table only).",
        "",
        "| problem | n | seconds | us / point | success | inliers | peak RSS MB | estimator peak MB |",
        "|---|---:|---:|---:|---|---:|---:|---:|",
    ]
    ok = True
    for r in rows:
        lines.append(f"| {r['problem']} | {r['n']:,} | {r['seconds']:.3f} | {1e6 * r['seconds'] / r['n']:.3f} | "
                     f"{r['success']} | {r['inliers']:,} | {r['peak_mb']:.1f} | {r['peak_mb'] - r['data_mb']:.1f} |")
    lines.append("")
    for problem in ("E", "F"):
        by = {r["n"]: r for r in rows if r["problem"] == problem}
        per4 = by[10**4]["seconds"] / 10**4
        per6 = by[10**6]["seconds"] / 10**6
        linear = per6 <= 2.5 * per4
        under = by[10**6]["peak_mb"] < LIMIT_MB
        ok &= linear and under and all(r["success"] for r in by.values())
        lines.append(f"- {problem}: per-point cost at 10^6 / at 10^4 = {per6 / per4:.2f} "
                     f"({'linear' if linear else 'NOT linear'}); peak RSS at 10^6 = {by[10**6]['peak_mb']:.1f} MB "
                     f"({'under' if under else 'OVER'} {LIMIT_MB:.0f} MB).")
    text = "\n".join(lines) + "\n"
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    print(text)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
