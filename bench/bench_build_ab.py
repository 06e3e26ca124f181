"""Interleaved A/B of two builds of nefsac on the same correspondences: the estimator (E and F, default options and
the filtered uniform base) and the network's speed, single thread, process CPU time.

    python bench/bench_build_ab.py --a PATH_A --b PATH_B [--rounds 3] [--out bench/results/FILE.md]

PATH_A / PATH_B: a folder to put first on sys.path (holding the nefsac package with its _core extension), or
'installed' for the package installed in this interpreter. One worker process per build; the driver hands them
the same pair one after the other, alternating which goes first, so that both see the same phase of a noisy
machine. A pair's time is its median over the rounds; the report gives per set the ratio B/A of the median and of
the mean times, and whether both builds returned the same models (to 6 decimals).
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
configs = {"E default": ("E", {}), "E uniform+filter": ("E", {"sampler": "uniform", "filter": "driving"}),
           "F default": ("F", {}), "F uniform+filter": ("F", {"sampler": "uniform", "filter": "driving"})}
filters = {}
rng = np.random.default_rng(0)
batches = {}
def run(sname, cname, i):
    if sname == "network":
        f = filters.get(cname) or filters.setdefault(cname, SampleFilter.load(cname))
        b = batches.get(cname)
        if b is None:
            b = batches.setdefault(cname, rng.uniform(-1, 1, (4000, f.sample_size, 4)).astype(np.float32))
            f.score(b)
        t0 = time.process_time()
        f.score(b)
        return time.process_time() - t0, None
    prob, ov = configs[cname]
    p = sets[sname][i]
    q = None if ov.get("sampler") == "uniform" else p["q"]
    t0 = time.process_time()
    if prob == "E":
        r = nefsac.estimate_essential(p["x1"], p["x2"], p["K1"], p["K2"], quality=q, seed=i, **ov)
        m = r.E
    else:
        r = nefsac.estimate_fundamental(p["x1"], p["x2"], quality=q, image_size1=p["s1"], image_size2=p["s2"],
                                        seed=i, **ov)
        m = r.F
    return time.process_time() - t0, [round(float(v), 6) for v in np.asarray(m).ravel()]
print("ready", flush=True)
for line in sys.stdin:
    sname, cname, i = line.rstrip("\n").split("|")
    t, m = run(sname, cname, int(i))
    print(json.dumps([t, m]), flush=True)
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
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    procs = {}
    for who, path in (("A", args.a), ("B", args.b)):
        procs[who] = subprocess.Popen([sys.executable, str(tmp / "worker.py"), path, str(tmp / "sets.pkl")], env=env,
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert procs[who].stdout.readline().strip() == "ready"

    def ask(who, key):
        procs[who].stdin.write(key + "\n")
        procs[who].stdin.flush()
        return json.loads(procs[who].stdout.readline())

    cases = [(s, c, i) for s in sets for c in ("E default", "E uniform+filter", "F default", "F uniform+filter")
             for i in range(len(sets[s]))]
    cases += [("network", n, 0) for n in ("E_driving", "E_driving_fast", "F_driving", "F_driving_fast")]
    times = {"A": {}, "B": {}}
    models = {"A": {}, "B": {}}
    for r in range(args.rounds):
        for j, (sname, cname, i) in enumerate(cases):
            order = ("A", "B") if (r + j) % 2 == 0 else ("B", "A")  # per case, alternating: the same machine phase
            for who in order:
                t, m = ask(who, f"{sname}|{cname}|{i}")
                times[who].setdefault((sname, cname), {}).setdefault(i, []).append(t)
                models[who].setdefault((sname, cname), {})[i] = m
        print(f"round {r + 1} done", file=sys.stderr)
    for p in procs.values():
        p.stdin.close()
        p.wait()
    lines = [f"A: {args.a}  B: {args.b}  rounds: {args.rounds} (interleaved per pair, alternating order; single "
             "thread, process CPU time; a pair's time is its median over the rounds)", "",
             "| set | method | pairs | median ms A | median ms B | B/A median | B/A mean | same models |",
             "|---|---|---|---|---|---|---|---|"]
    for key in times["A"]:
        ta = np.array([np.median(v) for _, v in sorted(times["A"][key].items())])
        tb = np.array([np.median(v) for _, v in sorted(times["B"][key].items())])
        same = ""
        if key[0] != "network":
            ma, mb = models["A"][key], models["B"][key]
            same = f"{sum(ma[i] == mb[i] for i in ma)}/{len(ma)}"
        lines.append(f"| {key[0]} | {key[1]} | {len(ta)} | {1e3 * np.median(ta):.3f} | {1e3 * np.median(tb):.3f} | "
                     f"{np.median(tb) / np.median(ta):.3f} | {tb.mean() / ta.mean():.3f} | {same} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
