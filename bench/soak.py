#!/usr/bin/env python3
"""Soak: many estimates in one process (default 10^5), RSS before and after must be flat (no leak).

Inputs come from nefsac.synthetic: a pool of pairs (100-200 points; generic, driving, photo; some degenerate:
planar, no motion, collinear, coincident) that is refreshed as the run goes (every 200th estimate replaces a pool
entry with a new pair), each estimate on a random subset with a fresh seed; E and F, single calls and small
batches, 1 in 10 with a NeFSAC SampleFilter (fixed mode) and 1 in 20 with bad input (which must raise ValueError).
Any failure other than ``success=False`` on input that may be degenerate (and the expected ValueErrors) aborts.

The resident set size (``/proc/self/statm``) is sampled after a warm-up (the first 2% of the estimates: allocator
pools, caches and lazily imported modules settle) and then every 10%; the run passes when the growth from the
warm-up to the end is under --max-growth-mb (default 8 MB).

Usage: PYTHONPATH=python taskset -c 1 .venv/bin/python bench/soak.py [--count 100000] [--json out.json]
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time

import numpy as np

import nefsac
from nefsac import synthetic
from nefsac.filter import SampleFilter

PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE / 2**20


def small_filter(problem, seed):
    rng = np.random.default_rng(seed)
    w1, w2, wh = 8, 16, 8
    shapes = {"aggr_weights": (3,), "mlp1.layers.0.weight": (w1, 4), "mlp1.layers.0.bias": (w1,),
              "mlp1.layers.1.weight": (w1, w1), "mlp1.layers.1.bias": (w1,),
              "mlp2.layers.0.weight": (w2, 2 * w1), "mlp2.layers.0.bias": (w2,),
              "mlp2.layers.1.weight": (w2, w2), "mlp2.layers.1.bias": (w2,),
              "mlp_fin.layers.0.weight": (wh, w2), "mlp_fin.layers.0.bias": (wh,),
              "mlp_fin.layers.1.weight": (3, wh), "mlp_fin.layers.1.bias": (3,)}
    return SampleFilter({k: (rng.standard_normal(s) * 0.4).astype(np.float32) for k, s in shapes.items()},
                        {"problem": problem})


KINDS = ("generic", "driving", "photo")
DEGENERATE = (None, None, None, None, None, None, "planar", "no_motion", "collinear", "coincident")


def new_pair(rng, seed):
    deg = DEGENERATE[int(rng.integers(len(DEGENERATE)))]
    return synthetic.make_pair(kind=KINDS[seed % 3], n=int(rng.integers(100, 201)),
                               inlier_ratio=float(rng.uniform(0.3, 0.9)), noise_px=0.5, seed=seed, degenerate=deg)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=100_000)
    ap.add_argument("--max-growth-mb", type=float, default=8.0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rng = np.random.default_rng(12345)
    pool = [new_pair(rng, s) for s in range(64)]
    filters = {"E": small_filter("E", 1), "F": small_filter("F", 2)}
    counts = {"estimates": 0, "success": 0, "failed_degenerate": 0, "failed_other": 0, "value_errors": 0}
    reasons = {}
    samples = []
    warmup = max(1, args.count // 50)
    t0 = time.perf_counter()
    next_seed = 64
    i = 0
    while i < args.count:
        if i % 200 == 199:
            pool[int(rng.integers(len(pool)))] = new_pair(rng, next_seed)
            next_seed += 1
        p = pool[int(rng.integers(len(pool)))]
        problem = "E" if rng.random() < 0.5 else "F"
        keep = np.sort(rng.choice(p.n, size=int(rng.integers(max(8, p.n // 2), p.n + 1)), replace=False))
        x1, x2, q = p.x1[keep], p.x2[keep], p.quality[keep]
        opts = dict(max_iterations=int(rng.integers(20, 120)), min_iterations=0, seed=int(rng.integers(1 << 31)))
        if rng.random() < 0.1:
            opts.update(filter=filters[problem], filter_mode="fixed", filter_batch=64, filter_keep=8)
        if rng.random() < 0.05:  # bad input: must be a ValueError, nothing else
            bad = x1.copy()
            bad[int(rng.integers(len(bad)))] = np.nan
            try:
                if problem == "E":
                    nefsac.estimate_essential(bad, x2, p.K1, p.K2, **opts)
                else:
                    nefsac.estimate_fundamental(bad, x2, **opts)
            except ValueError:
                counts["value_errors"] += 1
            else:
                raise AssertionError("NaN input did not raise ValueError")
            i += 1
            continue
        batch = rng.random() < 0.1
        if problem == "E":
            if batch:
                rs = nefsac.estimate_essential_batch([(x1, x2, p.K1, p.K2, q)] * 3, threads=2, **opts)
            else:
                rs = [nefsac.estimate_essential(x1, x2, p.K1, p.K2, quality=q, **opts)]
        else:
            if batch:
                rs = nefsac.estimate_fundamental_batch([(x1, x2, q, p.image_size1, p.image_size2)] * 3, threads=2,
                                                       **opts)
            else:
                rs = [nefsac.estimate_fundamental(x1, x2, quality=q, image_size1=p.image_size1,
                                                  image_size2=p.image_size2, **opts)]
        for r in rs:
            counts["estimates"] += 1
            reasons[r.reason] = reasons.get(r.reason, 0) + 1
            assert r.inliers.shape == (len(x1),) and r.num_inliers == r.inliers.sum()
            if r.success:
                counts["success"] += 1
                assert np.all(np.isfinite(r.F))
            elif r.reason not in ("degenerate_input", "no_motion", "no_model", "max_iterations"):
                raise AssertionError(f"unexpected failure {r}")
            elif p.meta.get("degenerate"):
                counts["failed_degenerate"] += 1  # success=False is the documented answer to degenerate input
            else:
                counts["failed_other"] += 1  # a hard subset (few inliers, few iterations): reported, allowed
        i += 1
        if i == warmup or i % max(1, args.count // 10) == 0 or i == args.count:
            gc.collect()
            samples.append((i, round(rss_mb(), 2), round(time.perf_counter() - t0, 1)))
            print(f"[soak] {i}/{args.count} rss={samples[-1][1]:.2f} MB t={samples[-1][2]:.0f} s", flush=True)
    start = next(s for s in samples if s[0] == warmup)
    growth = samples[-1][1] - start[1]
    report = dict(count=args.count, rss_after_warmup_mb=start[1], rss_end_mb=samples[-1][1], growth_mb=round(growth, 2),
                  samples=samples, counts=counts, reasons=reasons, seconds=round(time.perf_counter() - t0, 1))
    print(json.dumps(report, indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1)
    if growth > args.max_growth_mb:
        print(f"[soak] FAIL: RSS grew {growth:.2f} MB (limit {args.max_growth_mb} MB)")
        return 1
    print(f"[soak] OK: RSS {start[1]:.2f} MB after warm-up, {samples[-1][1]:.2f} MB at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
