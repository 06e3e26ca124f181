#!/usr/bin/env python3
"""Speed of the native NeFSAC network vs the PyTorch forward, against the measured single-core FMA peak.

Times, for 10,000 E (m = 5) and F (m = 7) samples drawn from 2,000 correspondences:
  * native cached path  (_NetworkScorer.set_points once, then score_indices)  - what the RANSAC loop uses
  * native direct path  (score_samples on (B, m, 4) coordinates)
  * PyTorch forward of nefsac.train.model.NeFSACNet (float32, no_grad) with torch.set_num_threads(1) and (2)
Native code is single-threaded. Figures are medians over repeats (wall clock), plus the best; the native
thread CPU time is shown too because this machine is shared (wall time includes preemption).
The fp32 FMA peak comes from bench/fma_peak.cpp (built here with g++ -O3 -march=native): 16 independent
vector FMA chains, best of several runs, in GFMA/s (multiply-adds per second; FLOP/s = 2x).

Usage: PYTHONPATH=python .venv/bin/python bench/bench_filter_speed.py [--repeats 15] [--samples 10000]
Writes bench/results/filter_speed.md.
"""
from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "python"))

from nefsac.filter import SampleFilter  # noqa: E402

REF_DIR = Path(os.environ.get("NEFSAC_REFERENCE_DIR", "/work/shared/reference/nefsac-original"))


def fma_peak(runs: int = 3) -> tuple[float, str]:
    src = HERE / "fma_peak.cpp"
    with tempfile.TemporaryDirectory() as d:
        exe = Path(d) / "fma_peak"
        subprocess.run(["g++", "-O3", "-march=native", "-o", str(exe), str(src)], check=True)
        best, line = 0.0, ""
        for _ in range(runs):
            out = subprocess.run([str(exe), "20000000", "5"], check=True, capture_output=True, text=True).stdout
            g = float(re.search(r"best_gfma_per_s=([0-9.]+)", out).group(1))
            if g > best:
                best, line = g, out.strip()
    return best, line


def timeit(fn, repeats: int, cpu: bool = False):
    fn()  # warm up
    wall, cput = [], []
    for _ in range(repeats):
        c0, t0 = time.thread_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cput.append(time.thread_time() - c0)
    return statistics.median(wall) * 1e3, min(wall) * 1e3, statistics.median(cput) * 1e3


def macs_per_sample(m: int, w1=32, w2=64, wh=32, direct=False) -> int:
    cached = 2 * (w1 * w2 + m * w2 * w2) + w2 * wh + wh * 3
    point = 4 * w1 + w1 * w1 + w1 * w2  # mlp1 + point half of mlp2's first layer, per point and image order
    return cached + (2 * m * point if direct else 0)


def load_filter(problem: str) -> tuple[SampleFilter, str]:
    name = "kitti"
    path = REF_DIR / f"nefsac_{problem}_{name}.npz"
    if path.is_file():
        return SampleFilter.load(path), f"reference_{problem}_{name}"
    rng = np.random.default_rng(0)  # fall back to random weights of the default architecture
    from nefsac.train.model import NeFSACNet  # noqa: F401  (torch is needed below anyway)
    import torch

    torch.manual_seed(0)
    arrays = NeFSACNet(5 if problem == "E" else 7).to_arrays()
    del rng
    return SampleFilter(arrays, {"problem": problem}), "random weights"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=10000)
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--no-torch", action="store_true")
    ap.add_argument("--out", default=str(HERE / "results" / "filter_speed.md"))
    args = ap.parse_args()

    peak, peak_line = fma_peak()
    print(f"fp32 FMA peak (1 core): {peak:.1f} GFMA/s  [{peak_line}]")

    rows = []
    parity = {}
    for problem in ("E", "F"):
        filt, wname = load_filter(problem)
        m = filt.sample_size
        rng = np.random.default_rng(1)
        pts = rng.uniform(-1, 1, (args.points, 4)).astype(np.float32)
        idx = rng.integers(0, args.points, (args.samples, m)).astype(np.int32)
        samples = np.ascontiguousarray(pts[idx])
        nat = filt._native
        nat.set_points(pts)
        B = args.samples

        med, best, cpu = timeit(lambda: nat.score_indices(idx), args.repeats)
        mac = macs_per_sample(m)
        rows.append((problem, "native cached (score_indices)", med, best, cpu, mac, wname))
        med, best, cpu = timeit(lambda: nat.score_samples(samples), args.repeats)
        rows.append((problem, "native direct (score_samples)", med, best, cpu, macs_per_sample(m, direct=True), wname))
        t0 = time.perf_counter()
        nat.set_points(pts)
        rows.append((problem, f"native set_points ({args.points} points)", (time.perf_counter() - t0) * 1e3,
                     float("nan"), float("nan"), 0, wname))

        if not args.no_torch:
            import torch

            from nefsac.train.model import NeFSACNet

            net = NeFSACNet.from_arrays(filt.arrays, m).eval()
            xt = torch.from_numpy(samples)
            with torch.no_grad():
                ref = net(xt)[1].numpy()
            parity[problem] = float(np.max(np.abs(ref - nat.score_indices(idx)[0])))
            for threads in (1, 2):
                torch.set_num_threads(threads)

                def fwd():
                    with torch.no_grad():
                        net(xt)

                med, best, _ = timeit(fwd, max(3, args.repeats // 3))
                rows.append((problem, f"PyTorch {torch.__version__} forward, {threads} thread(s)", med, best,
                             float("nan"), macs_per_sample(m), wname))

    # ---- report -----------------------------------------------------------------------------------------------
    lines = []
    lines.append(f"# NeFSAC network speed: {args.samples} samples per call\n")
    lines.append(f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} logical CPUs; "
                 f"native code single-threaded (float32, -O3 -march=native).  ")
    lines.append(f"Single-core fp32 FMA peak (bench/fma_peak.cpp, 16 independent vector FMA chains, best of 3x5 "
                 f"runs): **{peak:.1f} GFMA/s** ({2 * peak:.1f} GFLOP/s). `{peak_line}`\n")
    lines.append("Multiply-adds per sample: E cached 47,200, F cached 63,584 (2 image orders x (pooled half "
                 "64x32 + m points x 64x64) + head 64x32 + 32x3); the direct path adds the per-point layers.\n")
    lines.append("| problem | path | median ms | best ms | native CPU ms | GMAC/s (median) | % of peak | weights |")
    lines.append("|---|---|---:|---:|---:|---:|---:|---|")
    torch_med = {}
    for problem, path, med, best, cpu, mac, wname in rows:
        if path.startswith("PyTorch") and "1 thread" in path:
            torch_med[problem] = med
        rate = mac * args.samples / (med * 1e-3) * 1e-9 if mac and med == med else float("nan")
        pct = f"{100 * rate / peak:.0f}%" if rate == rate and not path.startswith("PyTorch") else ""
        fmt = lambda v: "" if v != v else f"{v:.2f}"  # noqa: E731
        lines.append(f"| {problem} | {path} | {fmt(med)} | {fmt(best)} | {fmt(cpu)} | "
                     f"{'' if rate != rate or path.startswith('native set') else f'{rate:.1f}'} | {pct} | {wname} |")
    lines.append("")
    for problem in ("E", "F"):
        nat_rows = [r for r in rows if r[0] == problem and r[1].startswith("native cached")]
        if problem in torch_med and nat_rows:
            lines.append(f"- {problem}: native cached is {torch_med[problem] / nat_rows[0][2]:.1f}x faster than the "
                         f"1-thread PyTorch forward; max |log-score difference| vs PyTorch "
                         f"{parity.get(problem, float('nan')):.2e}.")
    lines.append("\nWall-clock medians include preemption on this shared machine; the native CPU-time column "
                 "is the calling thread's CPU time (the native work runs on it, GIL released).")
    report = "\n".join(lines) + "\n"
    print(report)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(report)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
