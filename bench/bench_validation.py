"""nefsac against the peers on the hard validation sets (bench/validation_sets.py), one half at a time.

    python bench/bench_validation.py --problem E --half val [--sets kitti-hard,strecha-wide,...] [--seeds 3]
        [--methods nefsac,nefsac-plain,poselib,...] [--config 'name={"min_iterations": 1000}' ...]

Every method runs on the same correspondences, single thread, interleaved per pair (the order of the methods
rotates from pair to pair). Reports per set AUC@5/10/20 of max(R, t) error, median errors, median and mean ms,
models evaluated, and the ratio of each method's median time to OpenCV USAC_DEFAULT's; with ``--seeds K`` the
AUCs are means over the seeds 0..K-1 (the per-seed AUC@10 range is shown). Writes
bench/results/validation_<problem>_<half>_<date>.md and .json (per-pair records).
"""
from __future__ import annotations

import argparse
import datetime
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
import validation_sets  # noqa: E402

import nefsac  # noqa: E402
from nefsac.eval import peers  # noqa: E402
from nefsac.eval.metrics import summarize  # noqa: E402

# nefsac configurations: options passed to the estimator ('filter': 'domain' picks the set's shipped domain).
NEFSAC = {
    "nefsac": {},
    "nefsac-plain": {"filter": None},
}
PEERS = {"E": ["poselib", "opencv-USAC_DEFAULT", "opencv-USAC_MAGSAC"],
         "F": ["poselib-F", "opencv-USAC_DEFAULT", "opencv-USAC_MAGSAC"]}
DOMAIN = {"kitti-hard": "driving", "synthetic-highway": "driving"}


def run_nefsac(problem, cfg, p, set_name, threshold, seed):
    cfg = dict(cfg)
    if cfg.get("filter") == "domain":
        cfg["filter"] = DOMAIN.get(set_name, "photo")
    elif cfg.get("filter") == "aspect":  # the image's aspect ratio: driving where it is wide
        cfg["filter"] = "driving" if p.K1[0, 2] >= 2.0 * p.K1[1, 2] else "photo"
    t0 = time.process_time()
    if problem == "E":
        r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, threshold=threshold, seed=seed,
                                      **cfg)
        dt = time.process_time() - t0
        R, t = (r.R, r.t) if r.success else (None, None)
    else:
        r = nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality, image_size1=p.size1, image_size2=p.size2,
                                        threshold=threshold, seed=seed, **cfg)
        dt = time.process_time() - t0
        R = t = None
        if r.success:
            try:
                R, t, *_ = r.relative_pose(p.K1, p.K2)
            except ValueError:
                R = t = None
    extra = {"success": bool(r.success), "reason": r.reason, "inliers": int(r.num_inliers)}
    for k in ("filter_model", "log10_nfa", "filter_batches"):
        if k in r.stats:
            v = r.stats[k]
            extra[k] = v if isinstance(v, (bool, str)) else float(v)
    return R, t, dt, r.stats["models_evaluated"], extra


def run_peer(problem, name, p, threshold, seed):
    res = peers.run_peer(name, p.x1, p.x2, p.K1, p.K2, threshold=threshold, problem=problem,
                         image_size1=p.size1, image_size2=p.size2, seed=seed)
    seconds = res.extra.get("seconds_estimate", res.seconds) if problem == "F" else res.seconds
    return res.R, res.t, seconds, (res.models if res.models is not None else res.iterations), {}


def parse_configs(items):
    out = {}
    for it in items or []:
        name, _, js = it.partition("=")
        out[name.strip()] = json.loads(js) if js.strip() else {}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problem", default="E", choices=["E", "F"])
    ap.add_argument("--half", default="val", choices=["tune", "val"])
    ap.add_argument("--sets", default=",".join(validation_sets.SETS))
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--threshold", type=float, default=1.0)
    ap.add_argument("--methods", default="", help="comma list restricting the methods")
    ap.add_argument("--config", action="append", help="extra nefsac configuration NAME=JSON (repeatable)")
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--out", default="", help="output stem (default bench/results/validation_<P>_<half>_<date>)")
    args = ap.parse_args(argv)
    common.time_peers_single_threaded()

    configs = {**NEFSAC, **parse_configs(args.config)}
    methods = list(configs) + ([] if args.no_peers else [m for m in PEERS[args.problem]
                                                        if m in peers.available_peers(args.problem)])
    if args.methods:
        keep = args.methods.split(",")
        methods = [m for m in methods if m in keep]
    sets = validation_sets.load_all([s for s in args.sets.split(",") if s], args.half)
    records = {s: {m: [[] for _ in range(args.seeds)] for m in methods} for s in sets}
    k = 0
    for set_name, problems in sets.items():
        t0 = time.time()
        for p in problems:
            for seed in range(args.seeds):
                order = methods[k % len(methods):] + methods[:k % len(methods)]
                k += 1
                for m in order:
                    if m in configs:
                        R, t, dt, models, extra = run_nefsac(args.problem, configs[m], p, set_name, args.threshold,
                                                             seed)
                    else:
                        R, t, dt, models, extra = run_peer(args.problem, m, p, args.threshold, seed)
                    eR, et = common.errors(R, t, p)
                    records[set_name][m][seed].append(dict(pair=p.name, R_err=eR, t_err=et, seconds=dt,
                                                           models=models, **extra))
        print(f"{set_name}: {len(problems)} pairs x {args.seeds} seeds in {time.time() - t0:.0f} s", file=sys.stderr)

    date = datetime.date.today().isoformat()
    stem = Path(args.out) if args.out else common.RESULTS / f"validation_{args.problem}_{args.half}_{date}"
    lines = [f"# Validation sets, {args.problem}, {args.half} half ({date})", "",
             f"CPU: {_cpu()}; single thread; threshold {args.threshold} px; seeds 0..{args.seeds - 1}; "
             "AUC in percent (mean over seeds, per-seed AUC@10 range in brackets); time: process CPU ms; "
             "t/cv: median time over OpenCV USAC_DEFAULT's.", ""]
    summary = {}
    for set_name in sets:
        n = len(sets[set_name])
        lines += [f"## {set_name} ({n} pairs)", "",
                  "| method | AUC@5 | AUC@10 | AUC@20 | med R err | med t err | med ms | mean ms | t/cv | models |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        rows = {}
        for m in methods:
            per = [summarize(r) for r in records[set_name][m] if r]
            if not per:
                continue
            pooled = summarize([x for r in records[set_name][m] for x in r])
            row = {key: float(np.mean([s[key] for s in per])) for key in ("auc@5", "auc@10", "auc@20")}
            row.update({key: pooled[key] for key in ("median_R_err", "median_t_err", "median_ms", "mean_ms",
                                                      "mean_models")})
            row["auc10_range"] = (min(s["auc@10"] for s in per), max(s["auc@10"] for s in per))
            rows[m] = row
        ref = rows.get("opencv-USAC_DEFAULT", {}).get("median_ms")
        for m, r in rows.items():
            rng = f" [{r['auc10_range'][0]:.1f}-{r['auc10_range'][1]:.1f}]" if args.seeds > 1 else ""
            ratio = f"{r['median_ms'] / ref:.2f}" if ref else "-"
            lines.append(f"| {m} | {r['auc@5']:.1f} | {r['auc@10']:.1f}{rng} | {r['auc@20']:.1f} | "
                         f"{r['median_R_err']:.2f} | {r['median_t_err']:.2f} | {r['median_ms']:.2f} | "
                         f"{r['mean_ms']:.2f} | {ratio} | {r['mean_models']:.0f} |")
        lines.append("")
        summary[set_name] = rows
    stem.parent.mkdir(parents=True, exist_ok=True)
    Path(str(stem) + ".md").write_text("\n".join(lines) + "\n")
    Path(str(stem) + ".json").write_text(json.dumps(dict(summary=summary, records=records), default=float))
    print("\n".join(lines))


def _cpu() -> str:
    try:
        info = nefsac.cpu_info()
        return f"{info.get('brand', '?')} ({info.get('level')})"
    except Exception:  # noqa: BLE001
        return "?"


if __name__ == "__main__":
    main()
