"""Controlled easy-pair cost of the adaptive NeFSAC filter: per pair, the unfiltered estimator and the same call with
filter=<domain model> (filter_mode 'adaptive', the default) alternate, 5 rounds with the order swapped every round,
process CPU time, single thread; median per arm and their ratio (target: at most 1.10).

    PYTHONPATH=python .venv/bin/python bench/bench_easy_overhead.py E            (writes bench/results/easy-overhead_<date>.md)
    PYTHONPATH=python .venv/bin/python bench/bench_easy_overhead.py F --append   (adds F's rows)
    [--out PATH]: another file than bench/results/easy-overhead_<date>.md

The bench_estimators tables run many configurations in a fixed order per pair, so a row's time also depends on the
row before it (caches): this interleaved A/B is the clean measurement for easy pairs."""
import os, sys, time

# Single thread for real: OpenBLAS's worker threads spin after a BLAS call and time.process_time() counts every
# thread of the process (set before numpy loads).
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parent))
import common, nefsac
P = sys.argv[1]
rows = []
sets = {"kitti-easy": common.kitti_set(False, 1), "strecha": common.strecha_set(), "tum": common.tum_set()}
# synthetic pairs at inlier ratio 0.7 (1000 matches): easy for the RANSAC count, but not at its min_iterations floor
for kind in ("generic", "driving", "photo"):
    sets[f"synth-{kind}-0.7"] = common.synthetic_set(kind, 0.7, 20)
for name, probs in sets.items():
    flt = nefsac.SampleFilter.load("driving" if name.startswith(("kitti", "synth-driving")) else "photo", problem=P)
    for sampler in ("prosac", "uniform"):
        a, b, on = [], [], 0
        for rep in range(5):
            for p in probs:
                for which in ((0, 1) if rep % 2 == 0 else (1, 0)):
                    kw = dict(sampler=sampler, threshold=1.0)
                    if which: kw["filter"] = flt
                    t0 = time.process_time()
                    if P == "E":
                        r = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, **kw)
                    else:
                        r = nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality, image_size1=p.size1, image_size2=p.size2, **kw)
                    (b if which else a).append(time.process_time() - t0)
                    on += bool(which and r.stats["samples_scored"] > 0)
        line = (f"| {P} | {name} | {sampler} | {len(probs)} | {np.median(a)*1e3:.3f} | {np.median(b)*1e3:.3f} | "
                f"{np.median(b)/np.median(a):.3f} | {on / (5 * len(probs)):.2f} |")
        print(line, flush=True)
        rows.append(line)
out = Path(sys.argv[sys.argv.index("--out") + 1]) if "--out" in sys.argv else common.RESULTS / f"easy-overhead_{common.today()}.md"
head = ("# Easy pairs: cost of passing the adaptive filter (interleaved A/B, median ms)\n\n"
        "Per pair the unfiltered estimator and the same call with filter=<domain model> (adaptive) alternate, 5 rounds,\n"
        "order swapped every round, process CPU time, single thread, E then F. 'filtered runs': the fraction of the\n"
        "filter arm's runs in which the adaptive rule switched the network on (elsewhere the ratio is the cost of\n"
        "passing a filter: resolving it and the rule's bookkeeping). Target: ratio at most 1.10.\n\n"
        "| problem | set | sampler | pairs | unfiltered | adaptive filter | ratio | filtered runs |\n"
        "|---|---|---|---|---|---|---|---|\n")
old = out.read_text() if out.exists() and "--append" in sys.argv else head
out.write_text(old + "\n".join(rows) + "\n")
