"""Threads, determinism: batches give bit-identical results on 1, 2 and 8 threads over 500 pairs; concurrent calls
from Python threads (single, batch, shared SampleFilter) are safe and equal to sequential calls."""
import threading

import numpy as np
import pytest

import nefsac
from nefsac import synthetic
from nefsac.filter import SampleFilter

OPTS = dict(max_iterations=60, min_iterations=5)
KINDS = ("generic", "driving", "photo")


@pytest.fixture(scope="module")
def pairs():
    out = []
    for i in range(500):
        deg = "collinear" if i % 50 == 7 else ("planar" if i % 25 == 3 else None)
        out.append(synthetic.make_pair(kind=KINDS[i % 3], n=30 + (i * 7) % 40, inlier_ratio=0.4 + 0.1 * (i % 6),
                                       noise_px=0.5, seed=i, degenerate=deg))
    return out


def signature(r):
    """Everything but the timings, as bytes: equal signatures = bit-identical results."""
    s = r.stats
    parts = [r.F.tobytes(), r.inliers.tobytes(), np.float64(r.cost).tobytes(), str((r.success, r.reason)).encode(),
             str([s[k] for k in ("iterations", "models_evaluated", "samples_rejected", "models_rejected",
                                 "sprt_rejections", "lo_runs", "degenerate_samples", "sampler")]).encode(),
             np.float64(s["inlier_ratio"]).tobytes()]
    if hasattr(r, "E"):
        parts += [r.E.tobytes(), r.R.tobytes(), r.t.tobytes()]
    return b"|".join(parts)


@pytest.mark.parametrize("problem", ["E", "F"])
def test_batch_bit_identical_on_1_2_8_threads(pairs, problem):
    if problem == "E":
        items = [(p.x1, p.x2, p.K1, p.K2, p.quality) if i % 2 else (p.x1, p.x2, p.K1, p.K2)
                 for i, p in enumerate(pairs)]
        fn = nefsac.estimate_essential_batch
    else:
        items = [(p.x1, p.x2, p.quality, p.image_size1, p.image_size2) if i % 2 else (p.x1, p.x2)
                 for i, p in enumerate(pairs)]
        fn = nefsac.estimate_fundamental_batch
    runs = {t: [signature(r) for r in fn(items, threads=t, **OPTS)] for t in (1, 2, 8)}
    assert len(runs[1]) == 500
    differing = [i for i in range(500) if not (runs[1][i] == runs[2][i] == runs[8][i])]
    assert not differing, f"{len(differing)} pairs differ between thread counts, e.g. {differing[:5]}"
    # and the batch equals one call per pair (spot check): filter='auto' picks each pair's own camera's model
    for i in range(0, 500, 50):
        p = pairs[i]
        if problem == "E":
            single = nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality if i % 2 else None,
                                               **OPTS)
        else:
            single = nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality if i % 2 else None,
                                                 image_size1=p.image_size1 if i % 2 else None,
                                                 image_size2=p.image_size2 if i % 2 else None, **OPTS)
        assert signature(single) == runs[1][i], i
    assert sum(r.count(b"True, 'converged'") + r.count(b"True, 'max_iterations'") for r in runs[1]) > 300


def _small_filter(problem):
    rng = np.random.default_rng(7)
    w1, w2, wh = 8, 16, 8
    shapes = {"aggr_weights": (3,), "mlp1.layers.0.weight": (w1, 4), "mlp1.layers.0.bias": (w1,),
              "mlp1.layers.1.weight": (w1, w1), "mlp1.layers.1.bias": (w1,),
              "mlp2.layers.0.weight": (w2, 2 * w1), "mlp2.layers.0.bias": (w2,),
              "mlp2.layers.1.weight": (w2, w2), "mlp2.layers.1.bias": (w2,),
              "mlp_fin.layers.0.weight": (wh, w2), "mlp_fin.layers.0.bias": (wh,),
              "mlp_fin.layers.1.weight": (3, wh), "mlp_fin.layers.1.bias": (3,)}
    arrays = {k: (rng.standard_normal(s) * 0.4).astype(np.float32) for k, s in shapes.items()}
    return SampleFilter(arrays, {"problem": problem})


def test_concurrent_python_threads_are_safe(pairs):
    sub = pairs[:40]
    filt_e, filt_f = _small_filter("E"), _small_filter("F")
    fopts = dict(OPTS, filter_mode="fixed", filter_batch=64, filter_keep=8)
    jobs = []
    for i, p in enumerate(sub):
        jobs.append(("E", lambda p=p: nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, quality=p.quality, **OPTS)))
        jobs.append(("F", lambda p=p: nefsac.estimate_fundamental(p.x1, p.x2, quality=p.quality, **OPTS)))
        if i % 4 == 0:  # a SampleFilter shared by all threads
            jobs.append(("Ef", lambda p=p: nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, filter=filt_e, **fopts)))
            jobs.append(("Ff", lambda p=p: nefsac.estimate_fundamental(p.x1, p.x2, filter=filt_f,
                                                                       image_size1=p.image_size1,
                                                                       image_size2=p.image_size2, **fopts)))
    batch_items = [(p.x1, p.x2, p.K1, p.K2) for p in sub]
    jobs.append(("B", lambda: nefsac.estimate_essential_batch(batch_items, threads=3, **OPTS)))
    jobs.append(("Bf", lambda: nefsac.estimate_fundamental_batch([(p.x1, p.x2) for p in sub], threads=2,
                                                                 filter=filt_f, **fopts)))
    scores_in = np.random.default_rng(0).uniform(-1, 1, (256, 5, 4))
    jobs.append(("S", lambda: filt_e.score(scores_in)))

    def sig(out):
        if isinstance(out, list):
            return [signature(r) for r in out]
        if isinstance(out, np.ndarray):
            return out.tobytes()
        return signature(out)

    reference = [sig(fn()) for _, fn in jobs]
    results = [None] * len(jobs)
    errors = []

    def worker(offset):
        try:
            for k in range(len(jobs)):
                j = (k + offset) % len(jobs)
                got = sig(jobs[j][1]())
                if results[j] is None:
                    results[j] = got
                if got != reference[j]:
                    errors.append((jobs[j][0], j))
        except Exception as e:  # noqa: BLE001
            errors.append(repr(e))

    threads = [threading.Thread(target=worker, args=(o * 7,)) for o in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors[:5]
    assert all(r is not None for r in results)


def test_filtered_calls_independent_of_earlier_calls_on_the_thread():
    """Each thread keeps its last network ranker and batch buffers for the next filtered call: a call's
    result must not depend on what ran before it on that thread. The same calls, each on a fresh thread (nothing
    kept), against one thread running them back to back with other models, problems, point counts and batch
    sizes in between."""
    fd, fp, ed = (SampleFilter.load(n, problem=p) for n, p in (("driving", "F"), ("photo", "F"), ("driving", "E")))
    p1 = synthetic.make_pair(kind="driving", n=900, inlier_ratio=0.35, noise_px=0.7, seed=3)
    p2 = synthetic.make_pair(kind="photo", n=400, inlier_ratio=0.4, noise_px=0.7, seed=4)
    p3 = synthetic.make_pair(kind="driving", n=700, inlier_ratio=0.35, noise_px=0.7, seed=5)
    base = dict(sampler="uniform", filter_mode="fixed", threshold=1.0, max_iterations=3000)

    def f_call(p, flt, **kw):
        return lambda: nefsac.estimate_fundamental(p.x1, p.x2, image_size1=p.image_size1, image_size2=p.image_size2,
                                                   filter=flt, **{**base, **kw})

    def e_call(p, flt, **kw):
        return lambda: nefsac.estimate_essential(p.x1, p.x2, p.K1, p.K2, filter=flt, **{**base, **kw})

    p4 = synthetic.make_pair(kind="photo", n=500, inlier_ratio=0.35, noise_px=0.7, seed=6)
    # consecutive calls with one model and other points (the kept ranker reused), then other models and sizes
    calls = [f_call(p1, fd), f_call(p2, fd), f_call(p2, fp, filter_batch=3000, filter_keep=100), f_call(p1, fp),
             e_call(p3, ed), e_call(p4, ed, filter_batch=20000, filter_keep=400), f_call(p1, fd), e_call(p3, ed)]

    def sig(r):
        return signature(r) + str((r.stats["samples_scored"], r.stats["filter_batches"])).encode()

    fresh = []
    for c in calls:
        out = {}
        t = threading.Thread(target=lambda: out.update(r=c()))
        t.start()
        t.join()
        fresh.append(sig(out["r"]))
    again = [sig(c()) for c in calls]
    assert len(set(fresh)) >= 6  # the calls differ from each other (the checks below can fail)
    differing = [i for i in range(len(calls)) if fresh[i] != again[i]]
    assert not differing, f"calls {differing} changed with what ran before them on the thread"
