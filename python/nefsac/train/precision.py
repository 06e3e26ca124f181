"""Filter-precision evaluation of the paper (Cavalli et al., ECCV 2022, Sec. 4.1, Fig. 3).

Per test pair: a pool of N = 2^16 random minimal samples, ranked by a model's score (best first); for filtering
rates r in {1, 2, 4, ..., 256} the precision of the top k = N / r samples, a sample being *good* when its best
solution has rotation and translation errors under 10 degrees and its largest Sampson error under 2 px. Reported:
mean and interquartile range across pairs, and the gain (precision / precision of the unfiltered pool, r = 1).

``scorers`` map a name to a :class:`nefsac.filter.SampleFilter` (native inference) or to a callable
``(inputs (B, m, 4) float32) -> scores (B,)``. Ties are broken by the random order of the pool.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Callable, Dict, Mapping, Optional, Sequence, Union

import numpy as np

from .dataset import PairRecord, pair_inputs
from .labels import SAMPLE_SIZE, label_samples

__all__ = ["RATES", "good_samples", "pool_precision", "evaluate_precision", "precision_metric", "summarize",
           "plot_precision", "format_table"]

RATES = (1, 2, 4, 8, 16, 32, 64, 128, 256)
POOL_SIZE = 1 << 16


def good_samples(lab: Mapping[str, np.ndarray], max_angle: float = 10.0, max_sampson: float = 2.0) -> np.ndarray:
    return (lab["rot_error"] < max_angle) & (lab["trans_error"] < max_angle) & (lab["sampson"] < max_sampson)


def pool_precision(scores: np.ndarray, good: np.ndarray, rates: Sequence[int] = RATES) -> np.ndarray:
    """Precision of the top N / r samples by score (descending; stable, so ties keep the pool's random order)."""
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    g = good[order]
    cs = np.cumsum(g)
    N = len(g)
    return np.array([cs[max(1, N // r) - 1] / max(1, N // r) for r in rates])


def _score(scorer, inputs_points: np.ndarray, indices: np.ndarray) -> np.ndarray:
    if hasattr(scorer, "set_points") and hasattr(scorer, "score_indices"):
        scorer.set_points(inputs_points)
        return np.asarray(scorer.score_indices(indices), dtype=np.float64)
    return np.asarray(scorer(inputs_points[indices]), dtype=np.float64)


def evaluate_precision(records: Sequence[PairRecord], problem: str, scorers: Mapping[str, Union[object, Callable]],
                       num_samples: int = POOL_SIZE, rates: Sequence[int] = RATES, seed: int = 0, threads: int = 0,
                       progress: bool = False, labels_cache=None) -> Dict[str, np.ndarray]:
    """Per-pair precision curves: {"random": (P, R), name: (P, R), ...} and "names".

    ``labels_cache``: optional folder where each pair's labelled pool (indices and good flags) is stored and
    reused (keyed by pair name, problem, pool size and seed), so that several models are compared on the very
    same pools."""
    m = SAMPLE_SIZE[problem]
    out = {"random": []}
    for k in scorers:
        out[k] = []
    names = []
    it = records
    if progress:
        try:
            from tqdm import tqdm  # noqa: PLC0415
            it = tqdm(records, desc=f"precision {problem}", leave=False)
        except ImportError:
            pass
    for pi, rec in enumerate(it):
        if rec.n < m:
            continue
        cache_file = None
        if labels_cache is not None:
            tag = f"{rec.name}_{rec.n}_{rec.meta.get('ratio', '')}_{problem}_{num_samples}_{seed}_{pi}"
            cache_file = Path(labels_cache) / (tag.replace("/", "_") + ".npz")
        if cache_file is not None and cache_file.is_file():
            with np.load(cache_file) as z:
                lab, good = {"indices": z["indices"]}, z["good"]
        else:
            lab = label_samples(rec.x1, rec.x2, rec.K1, rec.K2, rec.R, rec.t, problem, num_samples,
                                seed=seed * 1000003 + pi, threads=threads)
            good = good_samples(lab)
            if cache_file is not None:
                cache_file.parent.mkdir(parents=True, exist_ok=True)
                np.savez(cache_file, indices=lab["indices"], good=good)
        pts = pair_inputs(rec, problem)
        out["random"].append(np.full(len(rates), good.mean()))
        for k, sc in scorers.items():
            out[k].append(pool_precision(_score(sc, pts, lab["indices"]), good, rates))
        names.append(rec.name)
    res = {k: np.array(v).reshape(-1, len(rates)) for k, v in out.items()}
    res["names"] = np.array(names)
    return res


def precision_metric(records: Sequence[PairRecord], problem: str, num_samples: int = 1 << 14, rate: int = 64,
                     seed: int = 1, threads: int = 0) -> Callable[[object], float]:
    """A model-selection metric for :func:`nefsac.train.train.train_model`: ``metric(net) ->`` the mean over
    ``records`` of the precision of the top ``num_samples / rate`` of a random pool of ``num_samples`` minimal
    samples per pair, scored by a torch ``NeFSACNet``. The pools are labelled once, here. Use pairs that are
    not in the training pool and not in any test set (e.g. a slice of the training sequence)."""
    import torch  # noqa: PLC0415
    pools = []
    for pi, rec in enumerate(records):
        if rec.n < SAMPLE_SIZE[problem]:
            continue
        lab = label_samples(rec.x1, rec.x2, rec.K1, rec.K2, rec.R, rec.t, problem, num_samples,
                            seed=seed * 1000003 + pi, threads=threads)
        good = good_samples(lab)
        if good.any():
            pools.append((torch.from_numpy(pair_inputs(rec, problem)[lab["indices"]]), good))
    if not pools:
        raise ValueError("precision_metric: no pair with a good sample in its pool")

    def metric(net) -> float:
        vals = []
        with torch.no_grad():
            for x, good in pools:
                _, log_score = net(x)
                vals.append(pool_precision(log_score.numpy(), good, (rate,))[0])
        return float(np.mean(vals))

    metric.pairs = len(pools)
    return metric


def summarize(res: Mapping[str, np.ndarray], rates: Sequence[int] = RATES) -> Dict[str, dict]:
    """Mean, quartiles and gain (mean precision / mean unfiltered precision) per scorer and rate."""
    base = float(np.mean(res["random"][:, 0])) if len(res["random"]) else float("nan")
    summ = {}
    for k, v in res.items():
        if k == "names":
            continue
        if len(v) == 0:
            continue
        mean = v.mean(0)
        summ[k] = {"mean": mean.tolist(), "q25": np.quantile(v, 0.25, axis=0).tolist(),
                   "q75": np.quantile(v, 0.75, axis=0).tolist(),
                   "gain": (mean / base).tolist() if base > 0 else [float("nan")] * len(rates),
                   "pairs": int(len(v))}
    summ["_rates"] = list(rates)
    return summ


def format_table(summaries: Mapping[str, Mapping[str, dict]], rate: int = 64) -> str:
    """Markdown table of precision and gain at 1/rate for {set_name: summarize(...)}."""
    lines = [f"| set | scorer | pairs | precision (all) | precision top 1/{rate} | gain at 1/{rate} |",
             "|---|---|---|---|---|---|"]
    for set_name, summ in summaries.items():
        ri = list(summ["_rates"]).index(rate)
        for k, s in summ.items():
            if k.startswith("_") or k == "random":
                continue
            lines.append(f"| {set_name} | {k} | {s['pairs']} | {summ['random']['mean'][0]:.4f} | "
                         f"{s['mean'][ri]:.4f} | {s['gain'][ri]:.2f}x |")
    return "\n".join(lines)


def plot_precision(summ: Mapping[str, dict], path, title: str = "") -> Optional[Path]:
    """PNG of mean precision vs filtering rate with interquartile bars (matplotlib Agg). None without matplotlib."""
    try:
        import matplotlib  # noqa: PLC0415
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415
    except ImportError:
        return None
    rates = summ["_rates"]
    fig, ax = plt.subplots(figsize=(6, 4), dpi=110)
    for k, s in summ.items():
        if k.startswith("_"):
            continue
        mean, lo, hi = np.array(s["mean"]), np.array(s["q25"]), np.array(s["q75"])
        ax.errorbar(rates, mean, yerr=[np.maximum(mean - lo, 0), np.maximum(hi - mean, 0)], capsize=3,
                    marker="o", ms=3, label=k, linestyle="--" if k == "random" else "-")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("filtering rate r (keep N / r of N = 2^16 samples)")
    ax.set_ylabel("precision (R, t < 10 deg, Sampson < 2 px)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def save_summary(summaries, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summaries, indent=1))
    return path


# ---------------------------------------------------------------------------------------------------------------
# Held-out KITTI 06 evaluation (the shipped models' target) and ablations
# ---------------------------------------------------------------------------------------------------------------
KITTI_SETS = {"easy": (range(1, 6), 0.8), "hard": (range(6, 13), 0.9)}


def kitti_heldout_sets(frames=(31, 50), sets=("easy", "hard")):
    from .dataset import kitti_pairs  # noqa: PLC0415
    return {s: kitti_pairs(frames, gaps=KITTI_SETS[s][0], ratio=KITTI_SETS[s][1]) for s in sets}


def main(argv=None) -> int:
    """python -m nefsac.train.precision --problem E --models ours=E_driving,reference=reference_E_kitti --out DIR"""
    import argparse  # noqa: PLC0415

    from ..filter import SampleFilter  # noqa: PLC0415
    ap = argparse.ArgumentParser(description="NeFSAC filter precision on held-out KITTI 06 frames")
    ap.add_argument("--problem", choices=("E", "F"), required=True)
    ap.add_argument("--models", required=True, help="name=model,name=model (paths or SampleFilter names)")
    ap.add_argument("--frames", default="31-50")
    ap.add_argument("--sets", default="easy,hard")
    ap.add_argument("--num-samples", type=int, default=POOL_SIZE)
    ap.add_argument("--out", required=True, help="output folder (JSON summary, PNG plots)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--labels-cache", default=None, help="folder to store/reuse the labelled test pools")
    a = ap.parse_args(argv)
    lo, hi = (int(v) for v in a.frames.split("-"))
    scorers = {}
    for item in a.models.split(","):
        name, model = item.split("=", 1)
        scorers[name] = SampleFilter.load(model, problem=a.problem)
    sets = kitti_heldout_sets((lo, hi), a.sets.split(","))
    out = Path(a.out)
    summaries = {}
    for s, recs in sets.items():
        res = evaluate_precision(recs, a.problem, scorers, a.num_samples, seed=a.seed, progress=True,
                                 labels_cache=a.labels_cache)
        summ = summarize(res)
        summaries[f"{a.problem}/{s}"] = summ
        plot_precision(summ, out / f"precision_{a.problem}_{s}.png",
                       f"KITTI 06 frames {lo}-{hi}, {s} ({len(recs)} pairs), {a.problem}")
    save_summary(summaries, out / f"precision_{a.problem}.json")
    print(format_table(summaries))
    return 0


if __name__ == "__main__":
    import sys  # noqa: PLC0415
    sys.exit(main())
