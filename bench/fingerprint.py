"""Results fingerprint: a fixed suite of estimates whose results (success, reason, inlier masks, models, counted
stats) and raw network scores are recorded, to compare builds, kernel levels and CPUs.

    python bench/fingerprint.py run [--quick] --out FILE      run the suite, write its fingerprint (JSON)
    python bench/fingerprint.py record [--out FILE]           the same, into bench/fingerprint.json (the guard)
    python bench/fingerprint.py compare A [B] [--rounded]     A against B (or against a fresh run): exit 1 on a
                                                              difference, listing the cases that differ

The suite: synthetic generic, driving and photo scenes at inlier ratios 0.3 and 0.7 (E and F; PROSAC and uniform
sampling; MSAC and MAGSAC++; without the filter, and with it in fixed and adaptive mode, with and without the
prior; --quick: one seed and fewer filter configurations), and the raw scores of the shipped E and F networks and
priors on fixed batches. Everything runs single-threaded with fixed seeds and the
default filter_precision (fp32), so the fingerprint does not depend on the CPU: compare checks bit-exact models and
scores by default (the cross-level test, the emulated-CPU check), --rounded compares models to 9 significant
digits (for builds that are expected to round differently, such as -march=native).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from pathlib import Path

# numpy's own vector kernels differ by CPU (its AVX-512 sin, cos and exp round differently from its AVX2 ones), and
# the synthetic scenes use them: numpy runs at its AVX2 level here on every CPU, so that the suite's inputs are the
# same everywhere and a difference is nefsac's (set before numpy loads).
os.environ.setdefault("NPY_DISABLE_CPU_FEATURES",
                      "AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL AVX512_SPR")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "fingerprint.json"
_TIME_WORDS = ("seconds", "time", "_ms", "elapsed")


def _sha(a: np.ndarray) -> str:
    return hashlib.sha1(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]


def _stats(st: dict) -> dict:
    out = {}
    for k, v in sorted(st.items()):
        if any(w in k for w in _TIME_WORDS):
            continue
        if isinstance(v, (bool, int, str)) or v is None:
            out[k] = v
        elif isinstance(v, float):
            out[k] = float(f"{v:.9g}")
    return out


def _result(res) -> dict:
    model = np.asarray(res.E if hasattr(res, "E") else res.F, dtype=np.float64)
    mask = np.asarray(res.inliers, dtype=bool)
    return {
        "success": bool(res.success), "reason": str(res.reason), "num_inliers": int(mask.sum()),
        "mask": _sha(np.packbits(mask)), "model_exact": _sha(model),
        "model": [float(f"{v:.9g}") for v in model.ravel()], "stats": _stats(res.stats),
    }


def _synthetic_cases(quick: bool):
    from nefsac import synthetic
    kinds = ("generic", "driving", "photo")
    ratios = (0.3, 0.7)
    for kind in kinds:
        for ratio in ratios:
            for seed in ((11,) if quick else (11, 12)):
                yield f"{kind}-{ratio}-{seed}", synthetic.make_pair(kind=kind, n=600, inlier_ratio=ratio,
                                                                   noise_px=0.7, seed=seed)


def _configs(quick: bool):
    # the plain estimator pinned (filter=None, PROSAC), the default pipeline ('default': filter='auto') beside it
    base = [("prosac-msac", {"filter": None, "sampler": "prosac"}),
            ("uniform-msac", {"filter": None, "sampler": "uniform"}),
            ("prosac-magsac", {"filter": None, "sampler": "prosac", "score": "magsac++"}),
            ("default", {})]
    filt = [("uniform-adaptive", {"sampler": "uniform", "filter": "driving"}),
            ("uniform-fixed", {"sampler": "uniform", "filter": "driving", "filter_mode": "fixed"}),
            ("prosac-adaptive", {"filter": "photo", "sampler": "prosac"}),
            ("uniform-adaptive-noprior", {"sampler": "uniform", "filter": "photo", "filter_prior": False})]
    return base + (filt[:2] if quick else filt)


def _estimates(quick: bool) -> dict:
    import nefsac
    out = {}
    cfgs = _configs(quick)
    for name, pair in _synthetic_cases(quick):
        for cname, ov in cfgs:
            opts = dict(ov, seed=5)
            q = None if opts.get("sampler") == "uniform" else pair.quality
            r = nefsac.estimate_essential(pair.x1, pair.x2, pair.K1, pair.K2, quality=q, **opts)
            out[f"E/{name}/{cname}"] = _result(r)
            r = nefsac.estimate_fundamental(pair.x1, pair.x2, quality=q, image_size1=pair.image_size1,
                                            image_size2=pair.image_size2, **opts)
            out[f"F/{name}/{cname}"] = _result(r)
    return out


def _network_scores() -> dict:
    from nefsac.filter import SampleFilter, available_models
    out = {}
    rng = np.random.default_rng(0)
    for name in ("E_driving", "E_photo_fast", "F_driving", "F_photo_fast"):
        if name not in available_models():
            continue
        f = SampleFilter.load(name)
        m = f.sample_size
        batch = rng.uniform(-1, 1, size=(300, m, 4)).astype(np.float32)
        s = np.asarray(f.score(batch), dtype=np.float32)
        out[f"net/{name}"] = {"scores": _sha(s), "first": [float(v) for v in s[:4]]}
    try:
        from nefsac.prior import CorrespondencePrior
        pts = rng.uniform(-1, 1, size=(777, 4)).astype(np.float32)
        for pname in ("prior_E", "prior_F"):
            pr = CorrespondencePrior.load(pname)
            lg = np.asarray(pr.logits(pts), dtype=np.float32)
            out[f"prior/{pname}"] = {"logits": _sha(lg), "first": [float(v) for v in lg[:4]]}
    except Exception as e:  # noqa: BLE001 - the fingerprint records what it could not run
        out["prior/error"] = {"error": type(e).__name__ + ": " + str(e)[:200]}
    return out


def run(quick: bool) -> dict:
    import nefsac
    info = nefsac.cpu_info()
    cases = {}
    cases.update(_network_scores())
    cases.update(_estimates(quick))
    return {"level": info["level"], "cpu": info["brand"], "quick": quick, "cases": cases}


def compare(a: dict, b: dict, rounded: bool) -> list:
    diffs = []
    ca, cb = a["cases"], b["cases"]
    for k in sorted(set(ca) | set(cb)):
        if k not in ca or k not in cb:
            diffs.append(f"{k}: only in {'A' if k in ca else 'B'}")
            continue
        x, y = dict(ca[k]), dict(cb[k])
        if rounded:
            x.pop("model_exact", None), y.pop("model_exact", None)
        if x != y:
            fields = sorted(f for f in set(x) | set(y) if x.get(f) != y.get(f))
            diffs.append(f"{k}: {', '.join(fields)}")
    return diffs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--quick", action="store_true")
    r.add_argument("--out", required=True)
    rec = sub.add_parser("record")
    rec.add_argument("--out", default=str(DEFAULT_OUT))
    rec.add_argument("--quick", action="store_true")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b", nargs="?")
    c.add_argument("--rounded", action="store_true")
    args = ap.parse_args(argv)
    if args.cmd in ("run", "record"):
        fp = run(args.quick)
        Path(args.out).write_text(json.dumps(fp, indent=1, sort_keys=True) + "\n")
        print(f"{len(fp['cases'])} cases at level {fp['level']} -> {args.out}")
        return 0
    a = json.loads(Path(args.a).read_text())
    b = json.loads(Path(args.b).read_text()) if args.b else run(a.get("quick", False))
    diffs = compare(a, b, args.rounded)
    if diffs:
        print(f"{len(diffs)} of {len(a['cases'])} cases differ (A: level {a['level']}, B: level {b['level']}):")
        for d in diffs[:50]:
            print("  " + d)
        return 1
    print(f"identical: {len(a['cases'])} cases (A: level {a['level']}, B: level {b['level']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
