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

__all__ = ["RATES", "good_samples", "pool_precision", "evaluate_precision", "summarize", "plot_precision",
           "format_table"]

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
                       progress: bool = False) -> Dict[str, np.ndarray]:
    """Per-pair precision curves: {"random": (P, R), name: (P, R), ...} plus "pool_precision" (P,) and names."""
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
        lab = label_samples(rec.x1, rec.x2, rec.K1, rec.K2, rec.R, rec.t, problem, num_samples,
                            seed=seed * 1000003 + pi, threads=threads)
        good = good_samples(lab)
        pts = pair_inputs(rec, problem)
        out["random"].append(np.full(len(rates), good.mean()))
        for k, sc in scorers.items():
            out[k].append(pool_precision(_score(sc, pts, lab["indices"]), good, rates))
        names.append(rec.name)
    res = {k: np.array(v).reshape(-1, len(rates)) for k, v in out.items()}
    res["names"] = np.array(names)
    return res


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
