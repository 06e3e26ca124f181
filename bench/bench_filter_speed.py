#!/usr/bin/env python3
"""Speed of the native NeFSAC network vs the PyTorch forward, against the measured single-core FMA peak.

Times, for 10,000 E (m = 5) and F (m = 7) samples drawn from 2,000 correspondences:
  * native cached path  (_NetworkScorer.set_points once, then score_indices)  - what the RANSAC loop uses
  * native direct path  (score_samples on (B, m, 4) coordinates)
  * PyTorch forward of nefsac.train.model.NeFSACNet (float32, no_grad) with torch.set_num_threads(1) and (2)
Native code is single-threaded. Figures: best and median wall clock over repeats, and the median thread CPU
time (robust to preemption on this shared machine; the percentages of peak are given for both).
The fp32 FMA peak comes from bench/fma_peak.cpp (built here with g++ -O3 -march=native): independent
vector FMA chains (16 with AVX-512, 12 with AVX2: all in registers) in ~1 ms bursts, best of many, in GFMA/s (multiply-adds per second; FLOP/s = 2x), sampled
before, after and between the native timings (this host's clock drifts: see PeakProbe).

Usage: PYTHONPATH=python .venv/bin/python bench/bench_filter_speed.py [--repeats 30] [--samples 10000]
Writes bench/results/filter-speed_<date>.md.
"""
from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
# nefsac is the installed package (or an in-place build on PYTHONPATH=python); the checkout's python/ is not put
# first on sys.path, where a fresh clone has no extension and would shadow the installed package.

from nefsac import _core  # noqa: E402
from nefsac.filter import SampleFilter, available_models  # noqa: E402

REF_DIR = Path(os.environ.get("NEFSAC_REFERENCE_DIR", Path(__file__).resolve().parents[2] / "shared" / "reference" / "nefsac-original"))


class PeakProbe:
    """The single-core fp32 FMA peak, sampled all through the run: bench/fma_peak.cpp (built here with g++ -O3
    -march=native), bursts of 500,000 x chains x lanes multiply-adds (~1 ms: the length of one timed network call; long bursts on a
    shared machine rarely get a clean window). ``sample(bursts)`` runs one batch of bursts and keeps the best
    wall-clock and thread-CPU-clock rates seen so far (GFMA/s). The machine's clock rate drifts on this host (the
    best burst of a few seconds can read 98 or 124 GFMA/s), so the timings below sample the peak between their
    repeats too: the best peak and the best network time then come from the same window of time."""

    def __init__(self):
        self._dir = tempfile.TemporaryDirectory()
        self.exe = Path(self._dir.name) / "fma_peak"
        subprocess.run(["g++", "-O3", "-march=native", "-o", str(self.exe), str(HERE / "fma_peak.cpp")], check=True)
        self.best, self.best_cpu, self.line, self.samples = 0.0, 0.0, "", 0
        self.window = 0.0  # best wall-clock rate since the last reset (one timed row's window)

    def sample(self, bursts: int = 100) -> None:
        out = subprocess.run([str(self.exe), "500000", str(bursts)], check=True, capture_output=True, text=True).stdout
        g = float(re.search(r"best_gfma_per_s=([0-9.]+)", out).group(1))  # best wall-clock rate
        c = float(re.search(r"cpu_clock_gfma_per_s=([0-9.]+)", out).group(1))
        self.best_cpu = max(self.best_cpu, c)
        self.window = max(self.window, g)
        self.samples += bursts
        if g > self.best:
            self.best, self.line = g, out.strip()


def timeit(fn, repeats: int, probe: "PeakProbe | None" = None):
    """(median wall ms, best wall ms, median thread-CPU ms) over repeats; with a probe, ten peak bursts before
    every fifth repeat, then an untimed call (the probe's process start evicts the caches the call warmed)."""
    fn()  # warm up
    wall, cput = [], []
    if probe is not None:
        probe.window = 0.0
    for r in range(repeats):
        if probe is not None and r % 5 == 0:
            probe.sample(10)
            fn()
        c0, t0 = time.thread_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cput.append(time.thread_time() - c0)
    return statistics.median(wall) * 1e3, min(wall) * 1e3, statistics.median(cput) * 1e3


def macs_per_sample(m: int, w1=32, w2=64, wh=32, direct=False, passes=2) -> int:
    """Cached-path multiply-adds of one sample: ``passes`` image orders (2; 1 for a point-symmetric model, whose
    point features sum both orders' mlp1 in the cache)."""
    cached = passes * (w1 * w2 + m * w2 * w2) + w2 * wh + wh * 3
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


def precision_curves(out_dir: Path) -> list:
    """Precision of the top N/r samples, shipped driving models, float32 vs bf16, held-out KITTI 06 pools."""
    from nefsac.train.precision import (evaluate_precision, format_table, kitti_heldout_sets, plot_precision,
                                        summarize)
    if not _core.bfloat16_supported():
        return ["", "(precision curves: no AMX-BF16 on this machine)"]
    sets = kitti_heldout_sets()
    summ = {}
    for problem in ("E", "F"):
        scorers = {"fp32": SampleFilter.load(f"{problem}_driving"),
                   "bf16": SampleFilter.load(f"{problem}_driving", precision="bf16")}
        for name, recs in sets.items():
            summ[f"{problem}/{name}"] = summarize(evaluate_precision(recs, problem, scorers))
    lines = ["", "## Ranking in bf16 vs float32: filter precision on held-out KITTI 06 pairs (frames 31-50)", "",
             "Shipped driving models; pools of 2^16 random minimal samples per pair (as in the models' cards).", "",
             format_table(summ)]
    for key, s in summ.items():
        png = plot_precision(s, out_dir / f"filter_precision_bf16_{key.replace('/', '_')}.png",
                             title=f"{key}: float32 vs bf16 ranking")
        if png:
            lines.append(f"- plot: {png.relative_to(out_dir.parent.parent)}")
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=10000)
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--no-torch", action="store_true")
    ap.add_argument("--precision-curves", action="store_true",
                    help="also compare the filter precision of the shipped driving models in float32 and bf16 on the "
                         "held-out KITTI 06 pools (needs ../shared; a few minutes)")
    ap.add_argument("--out", default=str(HERE / "results" / f"filter-speed_{time.strftime('%Y-%m-%d', time.gmtime())}.md"))
    args = ap.parse_args()

    probe = PeakProbe()
    for _ in range(3):
        probe.sample(100)
    print(f"fp32 FMA peak (1 core) before the timings: {probe.best:.1f} GFMA/s")

    rows = []
    window = {}  # (problem, path) -> the best peak burst sampled while that row was timed
    parity = {}
    bf16_agree = {}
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

        med, best, cpu = timeit(lambda: nat.score_indices(idx), args.repeats, probe)
        mac = macs_per_sample(m)
        rows.append((problem, "native cached (score_indices)", med, best, cpu, mac, wname))
        window[rows[-1][:2]] = probe.window
        med, best, cpu = timeit(lambda: nat.score_samples(samples), args.repeats, probe)
        rows.append((problem, "native direct (score_samples)", med, best, cpu, macs_per_sample(m, direct=True), wname))
        window[rows[-1][:2]] = probe.window
        # The same on two native threads (SampleFilter.score(..., threads=2)): the batch split in two halves, as
        # PyTorch's best row uses two threads. % of peak for these rows is against twice the one-core peak.
        med, best, cpu = timeit(lambda: nat.score_indices(idx, 2), args.repeats, probe)
        rows.append((problem, "native cached (score_indices), 2 threads", med, best, float("nan"), mac, wname))
        window[rows[-1][:2]] = probe.window
        med, best, cpu = timeit(lambda: nat.score_samples(samples, 2), args.repeats, probe)
        rows.append((problem, "native direct (score_samples), 2 threads", med, best, float("nan"),
                     macs_per_sample(m, direct=True), wname))
        window[rows[-1][:2]] = probe.window
        assert np.array_equal(nat.score_indices(idx, 2)[0], nat.score_indices(idx)[0])
        med, best, cpu = timeit(lambda: nat.set_points(pts), 10)
        rows.append((problem, f"native set_points ({args.points} points)", med, best, cpu, 0, wname))
        if _core.bfloat16_supported():  # mlp2's second layer in bf16 on the AMX tile unit
            f16 = SampleFilter(filt.arrays, filt.meta, precision="bf16")
            n16 = f16._native
            n16.set_points(pts)
            med, best, cpu = timeit(lambda: n16.score_indices(idx), args.repeats, probe)
            rows.append((problem, "native cached, bf16 (AMX)", med, best, cpu, mac, wname))
            window[rows[-1][:2]] = probe.window
            med, best, cpu = timeit(lambda: n16.score_samples(samples), args.repeats, probe)
            rows.append((problem, "native direct, bf16 (AMX)", med, best, cpu, macs_per_sample(m, direct=True), wname))
            window[rows[-1][:2]] = probe.window
            a, b = nat.score_indices(idx)[0], n16.score_indices(idx)[0]
            top = max(1, B // 64)
            bf16_agree[problem] = (float(np.median(np.abs(a - b) / (1 + np.abs(a)))),
                                   len(set(np.argsort(-a)[:top]) & set(np.argsort(-b)[:top])) / top)

        # The shipped distilled models (widths 32/16/16: what filter='driving' / 'photo' load; F_driving_fast is
        # point-symmetric), cached path only.
        for fast in (f"{problem}_driving_fast", f"{problem}_photo_fast"):
            if fast not in available_models():
                continue
            ff = SampleFilter.load(fast)
            w = ff.widths
            macf = macs_per_sample(m, w["width1"], w["width2"], w["width_head"], passes=1 if ff.point_symmetric else 2)
            for prec, label in (("fp32", "native cached"), ("bf16", "native cached, bf16 (AMX)")):
                if prec == "bf16" and not _core.bfloat16_supported():
                    continue
                nf = SampleFilter(ff.arrays, ff.meta, precision=prec)._native
                nf.set_points(pts)
                med, best, cpu = timeit(lambda: nf.score_indices(idx), args.repeats, probe)
                kind = ", point-symmetric" if ff.point_symmetric else ""
                rows.append((problem, f"{label}, {fast} ({w['width1']}/{w['width2']}/{w['width_head']}{kind})", med,
                             best, cpu, macf, fast))
                window[rows[-1][:2]] = probe.window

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

                med, best, cpu = timeit(fwd, max(3, args.repeats // 3))
                rows.append((problem, f"PyTorch {torch.__version__} forward, {threads} thread(s)", med, best,
                             cpu if threads == 1 else float("nan"), macs_per_sample(m), wname))

    for _ in range(3):  # again after the runs (the machine is shared): keep the best
        probe.sample(100)
    peak, peak_cpu, peak_line = probe.best, probe.best_cpu, probe.line

    # ---- report -----------------------------------------------------------------------------------------------
    lines = []
    lines.append(f"# NeFSAC network speed: {args.samples} samples per call\n")
    lines.append(f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} logical CPUs; "
                 f"native code single-threaded unless a row says 2 threads (float32, -O3 -march=native).  ")
    isa_m = re.search(r"isa=(\S+)", peak_line or "")
    isa = {"avx512f": "AVX-512", "avx2+fma": "AVX2"}.get(isa_m.group(1), isa_m.group(1)) if isa_m else "vector"
    chains_m, lanes_m = re.search(r"chains=(\d+)", peak_line or ""), re.search(r"lanes=(\d+)", peak_line or "")
    chains = int(chains_m.group(1)) if chains_m else 16
    burst_m = 500000 * chains * (int(lanes_m.group(1)) if lanes_m else 16) / 1e6
    lines.append(f"Single-core fp32 FMA peak (bench/fma_peak.cpp: {chains} independent {isa} FMA chains, bursts of "
                 f"{burst_m:.0f}M "
                 f"multiply-adds, the best of {probe.samples} bursts: 3x100 before and 3x100 after the timings, 10 "
                 f"before every 5th timed native call): **{peak:.1f} GFMA/s** by the wall clock ({2 * peak:.1f} "
                 f"GFLOP/s), {peak_cpu:.1f} GFMA/s by the thread CPU clock. `{peak_line}`\n")
    lines.append("Multiply-adds per sample: E cached 47,200, F cached 63,584 (2 image orders x (pooled half "
                 "64x32 + m points x 64x64) + head 64x32 + 32x3); the direct path adds the per-point layers; the "
                 "distilled *_fast models (32/16/16): E 3,888, F 4,912; F's point-symmetric *_fast students (one "
                 "pass) 2,608.\n")
    lines.append("| problem | path | best ms | median ms | CPU ms (median) | GMAC/s (best) | % of peak (best) "
                 "| % of window peak | % of peak (CPU) | weights |")
    lines.append("|---|---|---:|---:|---:|---:|---:|---:|---:|---|")
    torch_cpu, torch_best = {}, {}
    for problem, path, med, best, cpu, mac, wname in rows:
        if path.startswith("PyTorch"):
            torch_best[problem] = min(best, torch_best.get(problem, float("inf")))
            if "1 thread" in path:
                torch_cpu[problem] = cpu
        rate = mac * args.samples / (best * 1e-3) * 1e-9 if mac and best == best else float("nan")
        cores = 2 if path.startswith("native") and "2 threads" in path else 1
        pct = f"{100 * rate / (cores * peak):.0f}%" if rate == rate else ""
        wpk = window.get((problem, path), 0.0) * cores
        pct_w = f"{100 * rate / wpk:.0f}% of {wpk:.1f}" if rate == rate and wpk > 0 else ""
        rate_cpu = mac * args.samples / (cpu * 1e-3) * 1e-9 if mac and cpu == cpu else float("nan")
        pct_cpu = f"{100 * rate_cpu / peak_cpu:.0f}%" if rate_cpu == rate_cpu else ""
        fmt = lambda v: "" if v != v else f"{v:.2f}"  # noqa: E731
        lines.append(f"| {problem} | {path} | {fmt(best)} | {fmt(med)} | {fmt(cpu)} | "
                     f"{'' if rate != rate or path.startswith('native set') else f'{rate:.1f}'} | {pct} | {pct_w} | "
                     f"{pct_cpu} | {wname} |")
    lines.append("")
    for problem in ("E", "F"):
        cached = [r for r in rows if r[0] == problem and r[1].startswith("native cached")]
        direct = [r for r in rows if r[0] == problem and r[1].startswith("native direct")]
        two = [r for r in rows if r[0] == problem and r[1].startswith("native") and "2 threads" in r[1]]
        if problem in torch_cpu and cached:
            lines.append(f"- {problem}: native cached / direct are {torch_best[problem] / cached[0][3]:.1f}x / "
                         f"{torch_best[problem] / direct[0][3]:.1f}x faster than the best PyTorch forward "
                         f"(best times; by thread CPU time {torch_cpu[problem] / cached[0][4]:.1f}x / "
                         f"{torch_cpu[problem] / direct[0][4]:.1f}x vs 1-thread torch); "
                         f"max |log-score difference| vs PyTorch {parity.get(problem, float('nan')):.2e}." +
                         (f" On two threads, as PyTorch's best: cached / direct {torch_best[problem] / two[0][3]:.1f}x / "
                          f"{torch_best[problem] / two[1][3]:.1f}x (same scores bit for bit)." if len(two) == 2 else ""))
    for problem, (rel, overlap) in bf16_agree.items():
        c32 = [r for r in rows if r[0] == problem and r[1].startswith("native cached (")][0]
        c16 = [r for r in rows if r[0] == problem and r[1].startswith("native cached, bf16")][0]
        lines.append(f"- {problem} bf16 (AMX-BF16 tiles for the per-sample matrix products, the rest float32): cached path "
                     f"{c32[3] / c16[3]:.2f}x faster than float32 (best times; {c32[4] / c16[4]:.2f}x by CPU time); "
                     f"median |log-score difference| {rel:.1e} relative; top 1/64 of the {args.samples} samples "
                     f"{100 * overlap:.1f}% the same as in float32. The % of peak of these rows is against the "
                     f"float32 FMA peak (the tile unit's own bf16 peak is ~12x higher: the float32 rest dominates).")
    if args.precision_curves:
        lines += precision_curves(HERE / "results")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines.append(f"\nbest / median: wall clock over the repeats; noise on this shared machine (1-min load average "
                 f"{load:.1f} on {os.cpu_count()} CPUs at the end of the run) only adds time, so best times and the "
                 f"best-of-runs peak are the comparable pair when the machine is quiet. CPU ms: the calling thread's CPU "
                 f"time (the native work and 1-thread torch run on it, the GIL released), which excludes preemption; "
                 f"'% of peak (CPU)' compares it with the CPU-clock peak and is the robust figure under load. "
                 f"'% of window peak': against the best peak burst sampled between that row's own repeats (this "
                 f"host's clock drifts by up to ~25% over minutes: a row timed in a slow phase meets a slow peak). "
                 f"GMAC/s = network multiply-adds / best time.")
    report = "\n".join(lines) + "\n"
    print(report)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(report)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
