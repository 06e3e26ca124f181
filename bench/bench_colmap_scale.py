"""Scale of nefsac.colmap's verification: a synthetic COLMAP database of 100,000 pairs.

    bench/bench_colmap_scale.py [--pairs 100000] [--subset 10000] [--matches 200] [--work DIR] [--out FILE]

The database (``nefsac.colmap_synthetic``, written through pycolmap's Database API) holds ``--pairs`` image pairs
of ``--matches`` raw matches each (30% outliers) among the fewest images that have that many pairs. Measured,
each run in a fresh process on a fresh copy (peak resident memory from getrusage):

- the whole database, threads engine, 2 threads: pairs/s and peak memory (against the subset's peak memory:
  streaming keeps it flat in the number of pairs);
- the first ``--subset`` pairs (a pairs file), threads engine at 1 and 2 threads, Ray at 1 and 2 workers with
  tasks of 100 and 1,000 pairs: throughput against workers, and the Ray overhead per pair (the Ray run's time
  less the threads run's at the same workers, over the pairs), the cluster's start included and not.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))


def child(args) -> int:
    """One measured run (in its own process)."""
    from nefsac import colmap
    o = colmap.VerifyOptions(chunk_size=args.chunk)
    t_init = 0.0
    if args.engine == "ray":
        import ray
        t0 = time.perf_counter()
        ray.init(num_cpus=args.workers, include_dashboard=False, log_to_driver=False)
        t_init = time.perf_counter() - t0
    t0 = time.perf_counter()
    s = colmap.verify_database(args.db, pairs_file=args.pairs_file, options=o, threads=args.workers,
                               engine=args.engine, progress=False)
    secs = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps(dict(pairs=s.pairs, verified=s.verified, seconds=secs, ray_init=t_init, rss_mb=rss)))
    return 0


def overhead_child(args) -> int:
    """Ray's cost per pair without the work: a task's data to an actor that returns precomputed geometries of
    the same size, and back (the minimum of 7 round trips), against the driver's reading of the task and the
    verification itself (one thread)."""
    import ray
    from nefsac import colmap
    db = colmap.ColmapDatabase(args.db)
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)

    class Echo:
        def __init__(self, geoms):
            self.g = geoms

        def run(self, tasks):
            return self.g[:len(tasks)]

    ids = next(db.iter_pair_ids(1000))
    tasks = db.tasks([(p, None) for p in ids])
    t0 = time.perf_counter()
    geoms = colmap.verify_tasks(tasks[:300], colmap.VerifyOptions(), 1)
    verify_ms = (time.perf_counter() - t0) / 300 * 1e3
    geoms = colmap.verify_tasks(tasks, colmap.VerifyOptions(), 1)
    a = ray.remote(num_cpus=1)(Echo).remote(geoms)
    ray.get(a.run.remote(tasks[:1]))
    out = {"verify_ms": verify_ms}
    for n in (100, 1000):
        reads, trips = [], []
        for _ in range(7):
            t0 = time.perf_counter()
            tk = db.tasks([(p, None) for p in ids[:n]])
            t1 = time.perf_counter()
            ray.get(a.run.remote(tk))
            reads.append(time.perf_counter() - t1)
            trips.append(t1 - t0)
        out[str(n)] = {"read_ms": min(trips) / n * 1e3, "trip_ms": min(reads) / n * 1e3}
    print(json.dumps(out))
    return 0


def run(args, db: Path, engine: str, workers: int, chunk: int, pairs_file=None) -> dict:
    cmd = [sys.executable, __file__, "--child", "--db", str(db), "--engine", engine, "--workers", str(workers),
           "--chunk", str(chunk)]
    if pairs_file:
        cmd += ["--pairs-file", str(pairs_file)]
    env = dict(os.environ, PYTHONPATH=str(REPO / "python"))
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", type=int, default=100000)
    ap.add_argument("--subset", type=int, default=10000)
    ap.add_argument("--matches", type=int, default=200)
    ap.add_argument("--work", default=str(Path(os.environ.get("TMPDIR", "/tmp")) / "nefsac_bench_colmap_scale"))
    ap.add_argument("--out", default=str(REPO / "bench" / "results" / "colmap_scale_2026-12-24.md"))
    ap.add_argument("--skip-full", action="store_true", help="only the subset runs")
    ap.add_argument("--repeats", type=int, default=2, help="interleaved rounds of the subset runs (the fastest kept)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--db", help=argparse.SUPPRESS)
    ap.add_argument("--engine", default="threads", help=argparse.SUPPRESS)
    ap.add_argument("--workers", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--chunk", type=int, default=256, help=argparse.SUPPRESS)
    ap.add_argument("--pairs-file", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--overhead-only", action="store_true", help="only the round-trip measurement (its section "
                    "replaces the one of the results file)")
    ap.add_argument("--overhead-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args)
    if args.overhead_child:
        return overhead_child(args)
    from nefsac.colmap_synthetic import make_synthetic_database
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    n_img = 2
    while n_img * (n_img - 1) // 2 < args.pairs:
        n_img += 1
    base = work / f"synthetic_{args.pairs}_{args.matches}.db"
    if not base.exists():
        t0 = time.perf_counter()
        all_pairs = [(i, j) for i in range(n_img) for j in range(i + 1, n_img)][:args.pairs]
        make_synthetic_database(base.with_suffix(".tmp"), num_images=n_img, points=1500, pairs=all_pairs,
                                matches_per_pair=args.matches, outlier_ratio=0.3, seed=0)
        base.with_suffix(".tmp").rename(base)
        print(f"database: {n_img} images, {args.pairs} pairs, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    size_mb = base.stat().st_size / 2**20
    env = dict(os.environ, PYTHONPATH=str(REPO / "python"))
    r = subprocess.run([sys.executable, __file__, "--overhead-child", "--db", str(base)], capture_output=True,
                       text=True, env=env)
    if r.returncode != 0:
        raise SystemExit(f"the round-trip measurement failed:\n{r.stderr[-3000:]}")
    ov = json.loads(r.stdout.strip().splitlines()[-1])
    section = ["## Ray's round trip per pair", "",
               "A task's data (keypoints and matches of its pairs, as the driver ships them) to an actor that returns "
               "precomputed geometries of the same size, and back: Ray's scheduling and transfer cost per pair "
               "without the work (minimum of 7 trips), next to the driver's reading of the task and the "
               f"verification itself ({ov['verify_ms']:.2f} ms a pair on one thread, default options).", "",
               "| pairs per task | round trip ms per pair | share of the verification | driver's read ms per pair |",
               "|---|---|---|---|"]
    for n in ("100", "1000"):
        section.append(f"| {n} | {ov[n]['trip_ms']:.3f} | {ov[n]['trip_ms'] / ov['verify_ms']:.1%} | "
                       f"{ov[n]['read_ms']:.3f} |")
    if args.overhead_only:
        text = Path(args.out).read_text() if Path(args.out).exists() else ""
        head = text.split("## Ray's round trip per pair")[0].rstrip("\n")
        Path(args.out).write_text((head + "\n\n" if head else "") + "\n".join(section) + "\n")
        print(args.out)
        return 0
    # the subset: the first pairs, as a pairs file of image names
    pf = work / f"subset_{args.subset}.txt"
    names = [f"img{i:05d}.png" for i in range(n_img)]
    sub = [(i, j) for i in range(n_img) for j in range(i + 1, n_img)][:args.subset]
    pf.write_text("".join(f"{names[i]} {names[j]}\n" for i, j in sub))
    db = work / "run.db"
    rows = []

    def measure(label, engine, workers, chunk, pairs_file):
        for side in ("", "-journal", "-wal", "-shm"):  # a killed run's journal must not roll into the copy
            Path(str(db) + side).unlink(missing_ok=True)
        shutil.rmtree(str(db) + ".nefsac-shards", ignore_errors=True)
        shutil.copy(base, db)
        r = run(args, db, engine, workers, chunk, pairs_file)
        r.update(label=label, engine=engine, workers=workers, chunk=chunk)
        rows.append(r)
        print(f"{label}: {r}", file=sys.stderr)
        return r

    sub_runs = {}
    for rep in range(args.repeats):  # interleaved rounds; the fastest (the machine is shared) is kept
        for engine, workers, chunk in (("threads", 1, 256), ("threads", 2, 256), ("ray", 1, 100), ("ray", 1, 1000),
                                       ("ray", 2, 100), ("ray", 2, 1000)):
            r = measure(f"subset {engine} {workers}", engine, workers, chunk, pf)
            k = (engine, workers, chunk)
            if k not in sub_runs or r["seconds"] < sub_runs[k]["seconds"]:
                sub_runs[k] = r
    full = None if args.skip_full else measure("full threads 2", "threads", 2, 256, None)
    lines = [
        "# nefsac colmap verify at scale: a synthetic database",
        "",
        f"`bench/bench_colmap_scale.py --pairs {args.pairs} --subset {args.subset} --matches {args.matches} --repeats {args.repeats}` on this "
        f"{os.cpu_count()}-core machine (shared with other jobs: each figure the fastest of {args.repeats} interleaved "
        f"round(s)). "
        f"The database: {n_img} images (one PINHOLE camera with a prior focal length), {args.pairs} pairs of "
        f"{args.matches} raw matches (30% outliers), {size_mb:.0f} MB, written through pycolmap's Database API "
        "(`nefsac.colmap_synthetic`). Default options (E, F for COLMAP's E/F test, the H test; filter 'photo', "
        "adaptive). Each run in a fresh process on a fresh copy; memory is the process's peak resident set.",
        "",
        f"## Throughput against workers ({args.subset} pairs)",
        "",
        "| engine | workers | pairs per task | seconds | pairs/s | speed-up vs 1 | peak MB | Ray start s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (engine, workers, chunk), r in sub_runs.items():
        b1 = sub_runs[(engine, 1, chunk)]
        lines.append(f"| {engine} | {workers} | {chunk} | {r['seconds']:.1f} | {r['pairs'] / r['seconds']:.0f} | "
                     f"{(r['pairs'] / r['seconds']) / (b1['pairs'] / b1['seconds']):.2f} | {r['rss_mb']:.0f} | "
                     f"{r['ray_init']:.1f} |")
    lines += ["", "## Ray's overhead per pair", "",
              "(Ray run - threads run at the same number of workers) / pairs; the cluster's start is outside the "
              "timed run (column 'Ray start s' above).", "",
              "| workers | pairs per task | overhead per pair (ms) | share of the threads engine's time per pair |",
              "|---|---|---|---|"]
    for (engine, workers, chunk), r in sub_runs.items():
        if engine != "ray":
            continue
        t = sub_runs[("threads", workers, 256)]
        over = (r["seconds"] / r["pairs"] - t["seconds"] / t["pairs"]) * 1e3
        lines.append(f"| {workers} | {chunk} | {over:.3f} | {over / (t['seconds'] / t['pairs'] * 1e3):.2f} |")
    if full is not None:
        lines += ["", f"## The whole database ({args.pairs} pairs)", "",
                  "| engine | threads | seconds | pairs/s | pairs/s per core | peak MB | peak MB of the subset run |",
                  "|---|---|---|---|---|---|---|",
                  f"| threads | 2 | {full['seconds']:.0f} | {full['pairs'] / full['seconds']:.0f} | "
                  f"{full['pairs'] / full['seconds'] / 2:.0f} | {full['rss_mb']:.0f} | "
                  f"{sub_runs[('threads', 2, 256)]['rss_mb']:.0f} |"]
    lines += [""] + section
    Path(args.out).write_text("\n".join(lines) + "\n")
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
