"""Markdown tables and CDF plots from per-pair results.

``results``: dict method -> list of per-pair records, each a mapping with ``R_err`` and ``t_err`` (degrees,
inf for a failure), and optionally ``seconds`` and ``models`` (minimal models evaluated) / ``iterations``.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Sequence, Union

import numpy as np

from .metrics import DEFAULT_THRESHOLDS, summarize

__all__ = ["summary_table", "plot_cdfs", "write_report"]

Results = Mapping[str, Sequence[Mapping]]


def _fmt(v: float, digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if math.isinf(v):
        return "inf"
    return f"{v:.{digits}f}"


def summary_table(results: Results, thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
                  sort_by: Optional[str] = None) -> str:
    """Markdown table: AUC@T (percent), median rotation / translation errors (deg), median and mean run time
    (ms), mean models evaluated, failure rate.  ``sort_by`` e.g. "auc@10" (descending)."""
    rows = [(m, summarize(list(recs), thresholds)) for m, recs in results.items()]
    if sort_by:
        rows.sort(key=lambda r: -np.nan_to_num(r[1].get(sort_by, np.nan), nan=-np.inf))
    auc_cols = [f"AUC@{T:g}" for T in thresholds]
    head = ["method", "pairs"] + auc_cols + ["med. R err (deg)", "med. t err (deg)", "med. ms", "mean ms",
                                             "models", "fail %"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
    for m, s in rows:
        models = s["mean_models"] if not math.isnan(s["mean_models"]) else s["mean_iterations"]
        cells = [m, str(int(s["n"]))] + [_fmt(s[f"auc@{T:g}"]) for T in thresholds] + [
            _fmt(s["median_R_err"]), _fmt(s["median_t_err"]), _fmt(s["median_ms"]), _fmt(s["mean_ms"]),
            _fmt(models, 0), _fmt(100 * s["failure_rate"], 1)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _cdf(values):
    v = np.sort(np.asarray(values, dtype=np.float64))
    v = v[~np.isnan(v)]
    n = len(v)
    if n == 0:
        return np.zeros(0), np.zeros(0)
    y = np.arange(1, n + 1) / n
    fin = np.isfinite(v)
    return v[fin], y[fin]


def plot_cdfs(results: Results, out_dir: Union[str, os.PathLike], prefix: str = "",
              max_err: float = 20.0, title: str = "") -> List[Path]:
    """PNG CDFs of rotation error, translation error and run time per method; returns the paths."""
    import matplotlib  # noqa: PLC0415
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt  # noqa: PLC0415

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    specs = [("R_err", "rotation error (deg)", "rotation", False, 1.0),
             ("t_err", "translation direction error (deg)", "translation", False, 1.0),
             ("seconds", "run time (ms)", "runtime", True, 1000.0)]
    paths = []
    for key, xlabel, stem, logx, scale in specs:
        fig, ax = plt.subplots(figsize=(6, 4), dpi=110)
        for m, recs in results.items():
            vals = [r.get(key) for r in recs]
            vals = [np.inf if v is None else float(v) * scale for v in vals]
            if key == "seconds" and all(not np.isfinite(v) for v in vals):
                continue
            x, y = _cdf(vals)
            if len(x) == 0:
                ax.plot([], [], label=m)
                continue
            xs = np.concatenate([[x[0] if logx else 0.0], x])
            ys = np.concatenate([[0.0], y])
            if not logx and xs[-1] < max_err:
                xs, ys = np.append(xs, max_err), np.append(ys, ys[-1])
            ax.step(xs, ys, where="post", label=m)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("fraction of pairs")
        if logx:
            ax.set_xscale("log")
        else:
            ax.set_xlim(0, max_err)
        ax.set_ylim(0, 1.0)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="lower right")
        if title:
            ax.set_title(title)
        fig.tight_layout()
        p = out_dir / f"{prefix}{stem}_cdf.png"
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)
    return paths


def write_report(results: Results, out_dir: Union[str, os.PathLike], title: str = "Results",
                 thresholds: Sequence[float] = DEFAULT_THRESHOLDS, prefix: str = "",
                 notes: str = "") -> Path:
    """``out_dir/<prefix>report.md`` with the summary table and the three CDF plots."""
    out_dir = Path(out_dir)
    pngs = plot_cdfs(results, out_dir, prefix=prefix, max_err=max(thresholds), title=title)
    md = [f"# {title}", ""]
    if notes:
        md += [notes, ""]
    md += [summary_table(results, thresholds), ""]
    md += [f"![{p.stem}]({p.name})" for p in pngs]
    path = out_dir / f"{prefix}report.md"
    path.write_text("\n".join(md) + "\n")
    return path
