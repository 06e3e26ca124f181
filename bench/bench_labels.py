#!/usr/bin/env python3
"""Throughput of the native minimal-sample labeller (``nefsac.train.labels.label_samples``), E and F.

Per configuration: one driving pair (1000 correspondences, 40% inliers, KITTI intrinsics), B = 2^16 random
minimal samples labelled (solve with the project's solvers, pose and Sampson errors against ground truth, expert
errors), best of --repeats runs; reported as labelled samples per second of wall time and per CPU-second, on
1 thread and on all cores. Writes bench/results/labels_<date>.md.

    python bench/bench_labels.py [--samples 65536] [--repeats 3]
"""
from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

from nefsac import synthetic
from nefsac.train.labels import label_samples

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=1 << 16)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / f"labels_{time.strftime('%Y-%m-%d', time.gmtime())}.md"))
    args = ap.parse_args(argv)
    p = synthetic.make_pair(kind="driving", n=1000, inlier_ratio=0.4, noise_px=0.7, seed=0)
    cores = os.cpu_count() or 1
    rows = []
    for problem in ("E", "F"):
        for threads in sorted({1, cores}):
            best_wall, best_cpu = np.inf, np.inf
            for r in range(args.repeats):
                w0, c0 = time.perf_counter(), time.process_time()
                lab = label_samples(p.x1, p.x2, p.K1, p.K2, p.R, p.t, problem=problem, num_samples=args.samples,
                                    seed=r, threads=threads)
                best_wall = min(best_wall, time.perf_counter() - w0)
                best_cpu = min(best_cpu, time.process_time() - c0)
            assert len(lab["sampson"]) == args.samples
            rows.append((problem, threads, args.samples / best_wall, args.samples / best_cpu))
            print(f"{problem} threads={threads}: {args.samples / best_wall:,.0f} samples/s wall, "
                  f"{args.samples / best_cpu:,.0f} per CPU-second", flush=True)
    lines = ["# Label throughput", "",
             f"`bench/bench_labels.py --samples {args.samples} --repeats {args.repeats}`: one synthetic driving pair "
             "(1000 correspondences, 40% inliers), random minimal samples labelled natively (solutions, pose error, "
             f"Sampson error, expert errors); best of {args.repeats}. Machine: {platform.machine()}, {cores} cores, "
             f"Python {platform.python_version()}.", "",
             "| problem | threads | samples / s (wall) | samples / CPU-second |", "|---|---:|---:|---:|"]
    lines += [f"| {pr} | {th} | {w:,.0f} | {c:,.0f} |" for pr, th, w, c in rows]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
