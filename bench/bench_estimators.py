"""Benchmark of nefsac against the peers on the same correspondences, single thread.

Sets: synthetic (generic, driving and photo-collection scenes, inlier ratio 0.1-0.7), KITTI 06 easy (gaps 1-5, ratio 0.8),
KITTI 06 hard (gaps 6-12, ratio 0.9), Strecha (fountain-P11 and Herz-Jesus-P8, consecutive and next-but-one
views, half resolution), TUM fr2/desk (gaps 1-3). Reports AUC@5/10/20 of max(R, t) error, median errors, median and mean ms, models
evaluated; writes bench/results/estimators_<problem>_<sets>_<date>.md and .json (bench/make_docs.py turns the
newest file of each problem and set into docs/benchmarks.md and the README's results).

    python bench/bench_estimators.py --problem E [--sets synthetic,kitti-easy,kitti-hard,strecha,tum] [--stride 1]
        [--filter auto | NAME | PATH] [--seeds K]

``--filter auto`` uses the shipped model of each set's domain: driving for KITTI and synthetic driving scenes,
photo for Strecha, TUM and synthetic photo and generic scenes (the distilled ``*_fast`` models that these names
resolve to; the ``-w64`` row uses the full-width model they were distilled from).
``--seeds K`` runs every method with seeds 0..K-1 on each pair and reports the mean and range of the per-seed AUCs:
on small sets one seed's luck moves AUC@10 by several points (F on TUM, 54 pairs: nefsac 49.7-54.1 over five
seeds, PoseLib-F 51.3-53.4).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

# Single thread for real: OpenBLAS's worker threads spin after a BLAS call and time.process_time() counts every
# thread of the process (set before numpy loads).
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

import nefsac  # noqa: E402
from nefsac.eval import peers  # noqa: E402
from nefsac.eval.metrics import summarize  # noqa: E402

NEFSAC_E = {
    "nefsac": {},
    "nefsac-uniform-msac": {"sampler": "uniform", "score": "msac"},
    "nefsac-magsac++": {"score": "magsac++"},
    # without the final polish (final_lo_rounds=0): the estimator before the polish became the default
    "nefsac-nopolish": {"final_lo_rounds": 0},
    # LO repeated from its own result while it lowers the cost (forward motion's flat cost; not the default)
    "nefsac-lo8": {"lo_rounds": 8},
}
# With --filter: the same estimator with the NeFSAC filter, fixed (N=10000, k=500) and adaptive.
FILTERED = {
    "nefsac+filter-fixed": {"filter_mode": "fixed"},
    "nefsac+filter-adaptive": {"filter_mode": "adaptive"},
    "nefsac-uniform+filter-fixed": {"sampler": "uniform", "filter_mode": "fixed"},
    "nefsac-uniform+filter-adaptive": {"sampler": "uniform", "filter_mode": "adaptive"},
    # the adaptive rule on clock-measured costs (filter_costs='measured'; the default counts them)
    "nefsac-uniform+filter-adaptive-measured": {"sampler": "uniform", "filter_mode": "adaptive", "filter_costs": "measured"},
    # without the correspondence prior (filter_prior=False: the guided batches weighted by the votes alone)
    "nefsac-uniform+filter-adaptive-noprior": {"sampler": "uniform", "filter_mode": "adaptive", "filter_prior": False},
    # without the prior cascade (filter_cascade=1: the network scores every sample of a batch)
    "nefsac-uniform+filter-adaptive-nocascade": {"sampler": "uniform", "filter_mode": "adaptive", "filter_cascade": 1.0},
    # without the vote-guided batches (filter_guided=False: every batch from the base sampler, as in the paper)
    "nefsac-uniform+filter-adaptive-unguided": {"sampler": "uniform", "filter_mode": "adaptive", "filter_guided": False},
    # the same with the full-width model that the default ('driving' / 'photo': the distilled *_fast) learned from
    "nefsac-uniform+filter-adaptive-w64": {"sampler": "uniform", "filter_mode": "adaptive", "_teacher": True},
    # the same with the network in float32 (the rows above use filter_precision='auto': bf16 on AMX machines)
    "nefsac-uniform+filter-adaptive-fp32": {"sampler": "uniform", "filter_mode": "adaptive", "filter_precision": "fp32"},
    "nefsac-magsac+++filter-adaptive": {"score": "magsac++", "filter_mode": "adaptive"},
}


def run_nefsac(problem: str, cfg: dict, p: common.Problem, threshold: float, seed: int = 0):
    cfg = {**cfg, "seed": seed} if seed else cfg
    if problem == "E":
        t0 = time.process_time()
        r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, threshold=threshold, **cfg)
        dt = time.process_time() - t0
        R, t = (r.R, r.t) if r.success else (None, None)
    else:
        t0 = time.process_time()
        r = nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality, image_size1=p.size1, image_size2=p.size2,
                                        threshold=threshold, **cfg)
        dt = time.process_time() - t0
        R = t = None  # timed: the F estimation alone, as for the peers
        if r.success:  # nefsac's own pose from F: the native cheirality test, not OpenCV's
            try:
                R, t, *_ = r.relative_pose(p.K1, p.K2)
            except ValueError:  # no inlier in front of both cameras: a failed pose
                R = t = None
    return R, t, dt, r.stats["models_evaluated"]


def run_peer(problem: str, name: str, p: common.Problem, threshold: float, seed: int = 0):
    # seed: PoseLib's and COLMAP's RNG seeds (OpenCV's and pymagsac's are not exposed per call)
    res = peers.run_peer(name, p.x1, p.x2, p.K1, p.K2, threshold=threshold, problem=problem,
                         image_size1=p.size1, image_size2=p.size2, seed=seed)
    seconds = res.extra.get("seconds_estimate", res.seconds) if problem == "F" else res.seconds
    return res.R, res.t, seconds, (res.models if res.models is not None else res.iterations)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problem", default="E", choices=["E", "F"])
    ap.add_argument("--sets", default="synthetic,kitti-easy,kitti-hard,strecha,tum")
    ap.add_argument("--stride", type=int, default=1, help="KITTI frame stride")
    ap.add_argument("--synthetic-count", type=int, default=20)
    ap.add_argument("--synthetic-kinds", default="generic,driving,photo")
    ap.add_argument("--synthetic-ratios", default="0.1,0.3,0.5,0.7")
    ap.add_argument("--synthetic-noise", type=float, default=0.7,
                    help="pixel noise of the synthetic correspondences (default 0.7 px, under the 1 px threshold; "
                         "sets at other noise levels are named synth-<kind>-<ratio>-n<noise>)")
    ap.add_argument("--threshold", type=float, default=1.0)
    ap.add_argument("--methods", default="", help="comma list to restrict methods")
    ap.add_argument("--out", default="")
    ap.add_argument("--filter", default="", help="NeFSAC model (name or path, or 'auto': each set's domain): "
                                                 "adds the filtered configurations")
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--seeds", type=int, default=1,
                    help="run every method with RNG seeds 0..K-1 on each pair: AUCs are the means of the per-seed "
                         "AUCs, with the per-seed AUC@10 range (the spread that the luck of one seed gives); the "
                         "other columns pool the K runs")
    ap.add_argument("--plots", default=None, help="folder for the per-set CDF PNGs (default: none)")
    args = ap.parse_args(argv)
    common.time_peers_single_threaded()
    sets = {}
    for s in args.sets.split(","):
        if s == "synthetic":
            for kind in args.synthetic_kinds.split(","):
                for ratio in (float(r) for r in args.synthetic_ratios.split(",")):
                    tag = "" if args.synthetic_noise == 0.7 else f"-n{args.synthetic_noise:g}"
                    sets[f"synth-{kind}-{ratio}{tag}"] = common.synthetic_set(kind, ratio, args.synthetic_count,
                                                                              noise=args.synthetic_noise)
        elif not common.have_shared():
            print(f"skipping {s}: ../shared/data not found", file=sys.stderr)
        elif s == "kitti-easy":
            sets[s] = common.kitti_set(False, args.stride)
        elif s == "kitti-hard":
            sets[s] = common.kitti_set(True, args.stride)
        elif s == "strecha":
            sets[s] = common.strecha_set()
        elif s == "tum":
            sets[s] = common.tum_set()
    ours = dict(NEFSAC_E)
    loaded = {}

    def filter_for(set_name: str, teacher: bool = False):
        name = args.filter
        if name == "auto":
            name = "driving" if set_name.startswith(("kitti", "synth-driving")) else "photo"
        if teacher and name in ("driving", "photo"):
            name = f"{args.problem}_{name}"  # the full-width model of the domain, not its distilled *_fast
        if name not in loaded:
            loaded[name] = nefsac.SampleFilter.load(name, problem=args.problem)
        return loaded[name]

    if args.filter:
        for k, v in FILTERED.items():
            ours[k] = dict(v)
    methods = list(ours) + ([] if args.no_peers else peers.available_peers(args.problem))
    if args.methods:
        keep = set(args.methods.split(","))
        methods = [m for m in methods if m in keep]
    rows, raw = [], {}
    for set_name, problems in sets.items():
        print(f"== {set_name}: {len(problems)} pairs, median {int(np.median([len(p.x1) for p in problems]))} matches",
              flush=True)
        # Pairs outer, methods inner: every method meets the same machine load (the machine is noisy).
        recs = {m: [] for m in methods}
        flt = filter_for(set_name) if args.filter else None
        flt_teacher = filter_for(set_name, teacher=True) if args.filter else None
        order_rng = np.random.default_rng(12345)
        for p in problems:
            # A seeded random order per pair: the first call on a pair (after the previous pair's peers ran)
            # pays cold instruction caches and branch predictors, ~0.4 ms at KITTI's 1-2 ms per call when
            # nefsac always came first (KITTI 06 hard: nefsac 2.00 ms vs the same configuration run later 1.64),
            # and with a rotation the call right after a given peer still paid part of it.
            for seed in range(args.seeds):
                order = [methods[j] for j in order_rng.permutation(len(methods))]
                for m in order:
                    if m in ours:
                        if m in FILTERED:
                            cfg = dict(ours[m])
                            cfg["filter"] = flt_teacher if cfg.pop("_teacher", False) else flt
                        else:
                            cfg = ours[m]
                        R, t, dt, models = run_nefsac(args.problem, cfg, p, args.threshold, seed)
                    else:
                        R, t, dt, models = run_peer(args.problem, m, p, args.threshold, seed)
                    re, te = common.errors(R, t, p)
                    recs[m].append({"R_err": re, "t_err": te, "seconds": dt, "models": models, "seed": seed})
        for m in methods:
            s = summarize(recs[m])
            if args.seeds > 1:
                # AUCs: the mean of the per-seed AUCs (the interpolated AUC of the pooled errors differs from it)
                per = [summarize([r for r in recs[m] if r["seed"] == k]) for k in range(args.seeds)]
                for key in [k for k in s if k.startswith("auc@")]:
                    s[key] = float(np.mean([q[key] for q in per]))
                a10 = [q["auc@10"] for q in per]
                s["auc10_range"] = f"{min(a10):.2f}-{max(a10):.2f}"
            row = {"set": set_name, "method": m, **s}
            rows.append(row)
            raw.setdefault(set_name, {})[m] = recs[m]
            print(f"  {m:24s} AUC@10 {s['auc@10']:6.2f}  medR {s['median_R_err']:.3f}  medt {s['median_t_err']:.3f}"
                  f"  med {s['median_ms']:7.2f} ms  mean {s['mean_ms']:7.2f} ms  models {s['mean_models']:.0f}",
                  flush=True)
    cols = [("set", "set", ""), ("method", "method", ""), ("AUC@5", "auc@5", "{:.2f}"), ("AUC@10", "auc@10", "{:.2f}"),
            ("AUC@20", "auc@20", "{:.2f}"), ("med R err", "median_R_err", "{:.3f}"),
            ("med t err", "median_t_err", "{:.3f}"), ("med ms", "median_ms", "{:.2f}"), ("mean ms", "mean_ms", "{:.2f}"),
            ("med models", "median_models", "{:.0f}"), ("models", "mean_models", "{:.0f}"),
            ("fail", "failure_rate", "{:.3f}")]
    if args.seeds > 1:
        cols.insert(4, (f"AUC@10 per seed ({args.seeds})", "auc10_range", "{}"))
    table = common.markdown_table(rows, cols)
    common.RESULTS.mkdir(parents=True, exist_ok=True)
    # synth-<kind>-<ratio> sets are named synthetic-<ratio> (all kinds), the real ones by their own name
    tags = sorted({"synthetic-" + r["set"].rsplit("-", 1)[1] if r["set"].startswith("synth-") else r["set"]
                   for r in rows})
    set_tag = "+".join(tags) or "none"
    out = Path(args.out) if args.out else common.RESULTS / f"estimators_{args.problem}_{set_tag}_{common.today()}.md"
    seeds = (f" Each method ran with seeds 0-{args.seeds - 1} on every pair (PoseLib's and COLMAP's seeds too;"
             f" OpenCV's and pymagsac's are not exposed): AUCs are the means of the per-seed AUCs, 'per seed' their"
             f" range for AUC@10, the other columns pool the {args.seeds} runs.") if args.seeds > 1 else ""
    out.write_text(f"# Estimators, problem {args.problem}, threshold {args.threshold} px, single thread"
                   f"{', filter ' + args.filter if args.filter else ''}\n\n"
                   f"{common.machine_line()} Date: {common.today()}.\n\n"
                   f"AUC in percent.{seeds}\n\n{table}\n")
    out.with_suffix(".json").write_text(json.dumps(raw, default=float))
    plots = args.plots or "none"
    if plots != "none":
        from nefsac.eval.report import plot_cdfs  # noqa: PLC0415
        for set_name, res in raw.items():
            plot_cdfs(res, plots, prefix=f"{set_name}_", auto_range=True, title=f"{args.problem}, {set_name}",
                      highlight=[m for m in res if m.startswith("nefsac")])
    print(table)


if __name__ == "__main__":
    main()
