"""Accuracy against time at several iteration budgets: nefsac and the peers, on the same correspondences.

The issue's time bound compares nefsac with OpenCV's USAC_DEFAULT at OpenCV's default budget (maxIters=1000,
which ``bench_estimators.py`` uses). Where inlier ratios are low, that budget stops OpenCV short of its
confidence: it is cheap and inaccurate there (F at inlier ratio 0.3: AUC@10 ~78 against nefsac's ~93-96). This
script runs each method at several budgets (nefsac ``max_iterations``, OpenCV ``maxIters``, PoseLib
``max_iterations`` and COLMAP ``max_num_trials``), so that each method traces a curve of AUC@10 against median
time: which method is more accurate at a given time, and how much time each needs for a given accuracy.

    python bench/bench_budget.py --problem F [--sets synth-generic-0.3,synth-photo-0.3,synth-driving-0.3,kitti-hard]
        [--count 48] [--budgets 1000,3000,10000,30000] [--out bench/results/budget_F_<date>.md]

Writes the table (.md), the raw records (.json) and one PNG per set (AUC@10 against median ms, log scale).
nefsac runs with the uniform base sampler, unfiltered and with the adaptive filter (``filter="driving"`` for
driving scenes and KITTI, ``"photo"`` otherwise); its ``max_iterations`` in adaptive mode is a time budget
(the time of that many unfiltered samples, README "The budget is time"). Single thread, process CPU time,
pairs outer and methods inner in a seeded random order, as in bench_estimators.py.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

import nefsac  # noqa: E402
from nefsac.eval import peers  # noqa: E402
from nefsac.eval.metrics import summarize  # noqa: E402

# method -> (how to run it at a budget); peers by their registry names
OURS = {"nefsac-uniform": {"sampler": "uniform"},
        "nefsac-uniform+filter": {"sampler": "uniform", "filter_mode": "adaptive"},
        # the vote-guided batches without the correspondence prior 
        "nefsac-uniform+filter-noprior": {"sampler": "uniform", "filter_mode": "adaptive", "filter_prior": False}}
PEERS = {"E": ["opencv-USAC_DEFAULT", "opencv-USAC_MAGSAC", "poselib", "pycolmap"],
         "F": ["opencv-USAC_DEFAULT", "opencv-USAC_MAGSAC", "poselib-F", "pycolmap-F"]}
# the budget each method uses by default (marked in the table)
DEFAULTS = {"nefsac": 10000, "opencv": 1000, "poselib": 100000, "pycolmap": 100000}


def load_sets(names, count):
    sets = {}
    for s in names:
        if s.startswith("synth-"):
            _, kind, ratio = s.split("-")
            sets[s] = common.synthetic_set(kind, float(ratio), count)
        elif not common.have_shared():
            print(f"skipping {s}: ../shared/data not found", file=sys.stderr)
        elif s in ("kitti-hard", "kitti-easy"):
            sets[s] = common.kitti_set(s == "kitti-hard", 1)
        elif s == "strecha":
            sets[s] = common.strecha_set()
        elif s == "tum":
            sets[s] = common.tum_set()
        else:
            raise SystemExit(f"unknown set {s!r}")
    return sets


def run_ours(problem, cfg, p, threshold, budget, flt):
    cfg = {**cfg, "max_iterations": int(budget), "min_iterations": min(50, int(budget))}
    if "filter_mode" in cfg:
        cfg["filter"] = flt
    t0 = time.process_time()
    if problem == "E":
        r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, threshold=threshold, **cfg)
        dt = time.process_time() - t0
        R, t = (r.R, r.t) if r.success else (None, None)
    else:
        r = nefsac.estimate_fundamental(p.x1, p.x2, image_size1=p.size1, image_size2=p.size2, threshold=threshold,
                                        **cfg)
        dt = time.process_time() - t0
        R = t = None
        if r.success:  # nefsac's own pose from F: the native cheirality test, not OpenCV's
            try:
                R, t, *_ = r.relative_pose(p.K1, p.K2)
            except ValueError:  # no inlier in front of both cameras: a failed pose
                R = t = None
    return R, t, dt, r.stats["models_evaluated"]


def run_peer(problem, name, p, threshold, budget):
    kw = {"max_iters": int(budget)}
    if name.startswith(("poselib", "pycolmap")):
        kw["min_iters"] = min(1000, int(budget))
    res = peers.run_peer(name, p.x1, p.x2, p.K1, p.K2, threshold=threshold, problem=problem,
                         image_size1=p.size1, image_size2=p.size2, **kw)
    seconds = res.extra.get("seconds_estimate", res.seconds) if problem == "F" else res.seconds
    return res.R, res.t, seconds, (res.models if res.models is not None else res.iterations)


def plot(set_name, rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    by = {}
    for r in rows:
        if r["set"] == set_name:
            by.setdefault(r["method"], []).append(r)
    for m, rs in by.items():
        rs = sorted(rs, key=lambda r: r["budget"])
        x = [r["median_ms"] for r in rs]
        y = [r["auc@10"] for r in rs]
        style = "-o" if m.startswith("nefsac") else "--s"
        line, = ax.plot(x, y, style, label=m, ms=4)
        for r in rs:
            mark = "*" if r["default"] else ""
            ax.annotate(f"{r['budget'] // 1000}k{mark}", (r["median_ms"], r["auc@10"]), fontsize=7,
                        textcoords="offset points", xytext=(3, 3), color=line.get_color())
    ax.set_xscale("log")
    ax.set_xlabel("median time per pair, ms (log)")
    ax.set_ylabel("AUC@10 of max(R, t) error, %")
    ax.set_title(f"{set_name}: accuracy against time over iteration budgets (* = default)", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problem", default="F", choices=["E", "F"])
    ap.add_argument("--sets", default="synth-generic-0.3,synth-photo-0.3,synth-driving-0.3")
    ap.add_argument("--count", type=int, default=48, help="synthetic pairs per set (seeds 0..count-1)")
    ap.add_argument("--budgets", default="1000,3000,10000,30000")
    ap.add_argument("--peer-budgets", default="", help="budgets of PoseLib and COLMAP (default: --budgets)")
    ap.add_argument("--methods", default="", help="comma list to restrict methods")
    ap.add_argument("--threshold", type=float, default=1.0)
    ap.add_argument("--out", default="")
    ap.add_argument("--plots", default="", help="folder for the PNGs (default: next to --out)")
    args = ap.parse_args(argv)
    common.time_peers_single_threaded()
    budgets = [int(b) for b in args.budgets.split(",")]
    slow_budgets = [int(b) for b in args.peer_budgets.split(",")] if args.peer_budgets else budgets
    methods = list(OURS) + [m for m in PEERS[args.problem] if m in peers.available_peers(args.problem)]
    if args.methods:
        keep = set(args.methods.split(","))
        methods = [m for m in methods if m in keep]
    runs = [(m, b) for m in methods
            for b in (slow_budgets if m.startswith(("poselib", "pycolmap")) else budgets)]
    sets = load_sets(args.sets.split(","), args.count)
    filters = {}
    rows, raw = [], {}
    for set_name, problems in sets.items():
        dom = "driving" if set_name.startswith(("kitti", "synth-driving")) else "photo"
        flt = filters.setdefault(dom, nefsac.SampleFilter.load(dom, problem=args.problem))
        print(f"== {set_name}: {len(problems)} pairs", flush=True)
        recs = {r: [] for r in runs}
        order_rng = np.random.default_rng(12345)
        for p in problems:
            for j in order_rng.permutation(len(runs)):
                m, b = runs[j]
                if m in OURS:
                    R, t, dt, models = run_ours(args.problem, OURS[m], p, args.threshold, b, flt)
                else:
                    R, t, dt, models = run_peer(args.problem, m, p, args.threshold, b)
                re, te = common.errors(R, t, p)
                recs[(m, b)].append({"R_err": re, "t_err": te, "seconds": dt, "models": models})
        for (m, b) in runs:
            s = summarize(recs[(m, b)])
            default = b == DEFAULTS[m.split("-")[0]]
            row = {"set": set_name, "method": m, "budget": b, "default": default, **s}
            rows.append(row)
            raw[f"{set_name}|{m}|{b}"] = recs[(m, b)]
            print(f"  {m:24s} {b:6d}{'*' if default else ' '} AUC@10 {s['auc@10']:6.2f}  med {s['median_ms']:8.2f} ms"
                  f"  mean {s['mean_ms']:8.2f} ms  models {s['median_models']:.0f}", flush=True)
    out = Path(args.out) if args.out else Path(__file__).resolve().parent / "results" / f"budget_{args.problem}_{time.strftime('%Y-%m-%d', time.gmtime())}.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"# Accuracy against time over iteration budgets, problem {args.problem}, threshold {args.threshold} px,"
             " single thread", "",
             "budget: nefsac max_iterations (adaptive filter: a time budget), OpenCV maxIters, PoseLib"
             " max_iterations, COLMAP max_num_trials; * = the method's default. nefsac rows: uniform base sampler.", "",
             "| set | method | budget | AUC@5 | AUC@10 | AUC@20 | med R err | med t err | med ms | mean ms |"
             " med models |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['set']} | {r['method']} | {r['budget']}{'*' if r['default'] else ''} | {r['auc@5']:.2f} |"
                     f" {r['auc@10']:.2f} | {r['auc@20']:.2f} | {r['median_R_err']:.3f} | {r['median_t_err']:.3f} |"
                     f" {r['median_ms']:.2f} | {r['mean_ms']:.2f} | {r['median_models']:.0f} |")
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps({"rows": rows, "records": raw}, default=float))
    pdir = Path(args.plots) if args.plots else out.parent / (out.stem + "_plots")
    pdir.mkdir(parents=True, exist_ok=True)
    for set_name in sets:
        plot(set_name, rows, pdir / f"{set_name}.png")
    print(f"wrote {out}, {pdir}/")


if __name__ == "__main__":
    main()
