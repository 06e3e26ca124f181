"""Interleaved A/B of two builds of nefsac on the same correspondences: the estimator (E and F, default options and
the filtered uniform base) and the network's speed, single thread, process CPU time.

    python bench/bench_build_ab.py --a PATH_A --b PATH_B [--rounds 3] [--out bench/results/FILE.md]

PATH_A / PATH_B: a folder to put first on sys.path (holding the nefsac package with its _core extension), or
'installed' for the package installed in this interpreter. Each round runs every case in a fresh process of
each build, alternating which goes first; a case's time is its median over the rounds, and the report gives
per set the ratio B/A of the median and of the mean times, and whether both builds returned the same models.
Sets: synthetic driving and generic scenes at inlier ratio 0.3 (hard) and 0.7 (easy), and KITTI 06 hard (gaps
6-12, ratio 0.9) when ../shared is present.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def _sets(kitti: bool):
    sys.path.insert(0, str(HERE))
    from nefsac import synthetic
    sets = {}
    for ratio, tag in ((0.3, "synthetic 0.3"), (0.7, "synthetic 0.7 (easy)")):
        ps = []
        for kind in ("driving", "generic"):
            for seed in range(12):
                p = synthetic.make_pair(kind=kind, n=1000, inlier_ratio=ratio, noise_px=0.7, seed=900 + seed)
                ps.append(dict(x1=p.x1, x2=p.x2, K1=p.K1, K2=p.K2, q=p.quality, s1=p.image_size1, s2=p.image_size2))
        sets[tag] = ps
    if kitti:
        import common
        if common.have_shared():
            sets["KITTI 06 hard"] = [dict(x1=p.x1, x2=p.x2, K1=p.K1, K2=p.K2, q=p.quality, s1=p.size1, s2=p.size2)
                                     for p in common.kitti_set(hard=True, stride=3)]
    return sets


WORKER = r'''
import os, sys, json, pickle, time
for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[v] = "1"
path = sys.argv[1]
if path != "installed":
    sys.path.insert(0, path)
import numpy as np
import nefsac
from nefsac.filter import SampleFilter
sets = pickle.load(open(sys.argv[2], "rb"))
out = {"times": {}, "models": {}}
configs = {"E default": ("E", {}), "E uniform+filter": ("E", {"sampler": "uniform", "filter": "driving"}),
           "F default": ("F", {}), "F uniform+filter": ("F", {"sampler": "uniform", "filter": "driving"})}
for sname, pairs in sets.items():
    for cname, (prob, ov) in configs.items():
        ts, ms = [], []
        for i, p in enumerate(pairs):
            q = None if ov.get("sampler") == "uniform" else p["q"]
            t0 = time.process_time()
            if prob == "E":
                r = nefsac.estimate_essential(p["x1"], p["x2"], p["K1"], p["K2"], quality=q, seed=i, **ov)
                m = r.E
            else:
                r = nefsac.estimate_fundamental(p["x1"], p["x2"], quality=q, image_size1=p["s1"], image_size2=p["s2"],
                                                seed=i, **ov)
                m = r.F
            ts.append(time.process_time() - t0)
            ms.append([round(float(v), 6) for v in np.asarray(m).ravel()])
        out["times"][f"{sname} | {cname}"] = ts
        out["models"][f"{sname} | {cname}"] = ms
rng = np.random.default_rng(0)
for name in ("E_driving", "E_driving_fast", "F_driving", "F_driving_fast"):
    f = SampleFilter.load(name)
    b = rng.uniform(-1, 1, (4000, f.sample_size, 4)).astype(np.float32)
    f.score(b)
    best = float("inf")
    for _ in range(5):
        t0 = time.process_time()
        f.score(b)
        best = min(best, time.process_time() - t0)
    out["times"][f"network | {name} (4,000 samples)"] = [best]
print(json.dumps(out))
'''


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--a", required=True)
    ap.add_argument("--b", required=True)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-kitti", action="store_true")
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    import pickle
    sets = _sets(not args.no_kitti)
    tmp = Path(tempfile.mkdtemp())
    (tmp / "sets.pkl").write_bytes(pickle.dumps(sets))
    (tmp / "worker.py").write_text(WORKER)
    runs = {"A": [], "B": []}
    for r in range(args.rounds):
        order = ("A", "B") if r % 2 == 0 else ("B", "A")
        for who in order:
            path = args.a if who == "A" else args.b
            env = dict(os.environ)
            env.pop("PYTHONPATH", None)
            res = subprocess.run([sys.executable, str(tmp / "worker.py"), path, str(tmp / "sets.pkl")], env=env,
                                 capture_output=True, text=True, check=True)
            runs[who].append(json.loads(res.stdout.strip().splitlines()[-1]))
            print(f"round {r + 1} {who} done", file=sys.stderr)
    lines = [f"A: {args.a}  B: {args.b}  rounds: {args.rounds} (interleaved, single thread, process CPU time)", "",
             "| case | pairs | median ms A | median ms B | B/A median | B/A mean | same models |", "|---|---|---|---|---|---|---|"]
    for key in runs["A"][0]["times"]:
        ta = np.median(np.array([run["times"][key] for run in runs["A"]]), axis=0)
        tb = np.median(np.array([run["times"][key] for run in runs["B"]]), axis=0)
        same = ""
        if key in runs["A"][0]["models"]:
            ma, mb = runs["A"][0]["models"][key], runs["B"][0]["models"][key]
            same = f"{sum(x == y for x, y in zip(ma, mb))}/{len(ma)}"
        lines.append(f"| {key} | {len(ta)} | {1e3 * np.median(ta):.3f} | {1e3 * np.median(tb):.3f} | "
                     f"{np.median(tb) / np.median(ta):.3f} | {tb.mean() / ta.mean():.3f} | {same} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
