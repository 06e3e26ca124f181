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

__all__ = ["summary_table", "plot_cdfs", "write_report", "gap_table", "plot_gap_cdfs", "auto_error_range"]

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


def _nice_ceil(v: float) -> float:
    """Smallest of 1, 2, 2.5, 5 x 10^k that is >= v."""
    if not (v > 0 and math.isfinite(v)):
        return 1.0
    k = math.floor(math.log10(v))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if m * 10 ** k >= v * (1 - 1e-9):
            return m * 10 ** k
    return 10.0 ** (k + 1)


def auto_error_range(results: Results, key: str, max_err: float = 20.0, quantile: float = 0.9) -> float:
    """x-axis limit of an error CDF: the largest per-method ``quantile`` of the errors (failures count as
    infinite, so a method failing on more than 1 - quantile of the pairs does not stretch the axis), rounded
    up to 1, 2, 2.5 or 5 x 10^k and capped at ``max_err``."""
    best = 0.0
    for recs in results.values():
        v = np.array([np.inf if r.get(key) is None else float(r[key]) for r in recs], dtype=np.float64)
        v = v[~np.isnan(v)]
        if len(v) == 0:
            continue
        q = float(np.quantile(v, quantile)) if np.isfinite(v).any() else np.inf
        if not math.isfinite(q):
            fin = v[np.isfinite(v)]
            q = float(fin.max()) if len(fin) else 0.0
        best = max(best, q)
    return min(float(max_err), _nice_ceil(best * 1.05)) if best > 0 else float(max_err)


def _style(k: int, m: str, highlight) -> dict:
    """Colour by index (tab10, then tab20b); highlighted methods solid and thicker, the others dashed."""
    import matplotlib.pyplot as plt  # noqa: PLC0415
    colour = plt.get_cmap("tab10")(k % 10) if k < 10 else plt.get_cmap("tab20b")((k - 10) % 20)
    if not highlight:
        return dict(color=colour, linewidth=1.3, linestyle="-")
    if m in highlight:
        return dict(color=colour, linewidth=2.0, linestyle="-")
    return dict(color=colour, linewidth=1.3, linestyle=(0, (4, 2)))


def plot_cdfs(results: Results, out_dir: Union[str, os.PathLike], prefix: str = "",
              max_err: float = 20.0, title: str = "", *, auto_range: bool = False,
              highlight: Sequence[str] = ()) -> List[Path]:
    """PNG CDFs of rotation error, translation error and run time per method; returns the paths.

    ``auto_range``: the error axes end where the curves flatten (:func:`auto_error_range`) instead of at
    ``max_err``; ``highlight``: methods drawn solid and thicker (the others dashed)."""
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
        fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
        xmax = auto_error_range(results, key, max_err) if (auto_range and not logx) else max_err
        for k, (m, recs) in enumerate(results.items()):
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
            if not logx and xs[-1] < xmax:
                xs, ys = np.append(xs, xmax), np.append(ys, ys[-1])
            ax.step(xs, ys, where="post", label=m, **_style(k, m, highlight))
        ax.set_xlabel(xlabel)
        ax.set_ylabel("fraction of pairs")
        if logx:
            ax.set_xscale("log")
        else:
            ax.set_xlim(0, xmax)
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
                 notes: str = "", *, auto_range: bool = False, highlight: Sequence[str] = ()) -> Path:
    """``out_dir/<prefix>report.md`` with the summary table and the three CDF plots (``auto_range``,
    ``highlight``: as in :func:`plot_cdfs`)."""
    out_dir = Path(out_dir)
    pngs = plot_cdfs(results, out_dir, prefix=prefix, max_err=max(thresholds), title=title, auto_range=auto_range,
                     highlight=highlight)
    md = [f"# {title}", ""]
    if notes:
        md += [notes, ""]
    md += [summary_table(results, thresholds), ""]
    md += [f"![{p.stem}]({p.name})" for p in pngs]
    path = out_dir / f"{prefix}report.md"
    path.write_text("\n".join(md) + "\n")
    return path


# ----------------------------------------------------------------------------------------- by frame gap
def _gaps_of(results: Results) -> List[int]:
    gaps = set()
    for recs in results.values():
        for r in recs:
            g = r.get("gap")
            if g is not None and int(g) > 0:
                gaps.add(int(g))
    return sorted(gaps)


def gap_table(results: Results, threshold: float = 10.0) -> str:
    """Markdown table of AUC@threshold (percent) per method (rows) and frame gap (columns); '' without gaps."""
    from .metrics import pose_auc  # noqa: PLC0415
    gaps = _gaps_of(results)
    if not gaps:
        return ""
    head = ["method"] + [f"gap {g}" for g in gaps]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * len(gaps)) + "|"]
    for m, recs in results.items():
        cells = [m]
        for g in gaps:
            sub = [r for r in recs if r.get("gap") is not None and int(r["gap"]) == g]
            if not sub:
                cells.append("-")
                continue
            R = np.array([r.get("R_err", np.inf) for r in sub], float)
            t = np.array([r.get("t_err", np.inf) for r in sub], float)
            pose = np.where(np.isnan(t), R, np.fmax(R, np.nan_to_num(t, nan=-np.inf)))
            cells.append(_fmt(100.0 * pose_auc(pose, [threshold])[0], 1))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _safe_name(s: str) -> str:
    out = "".join(c if c.isalnum() or c in "-_." else "_" for c in s)
    return out.strip("._") or "method"


def plot_gap_cdfs(results: Results, out_dir: Union[str, os.PathLike], reference: Optional[str] = None,
                  prefix: str = "", max_err: float = 20.0, title: str = "", auto_range: bool = True) -> List[Path]:
    """CDFs of rotation and translation error split by frame gap (records need ``gap``).

    One figure per method pair: ``reference`` (default: the first method, solid lines) against each other
    method (dashed), one colour per gap.  With a single method, one figure of that method.  ``auto_range``:
    the axes end where the pair's curves flatten.  Returns the paths (empty with fewer than two distinct gaps)."""
    import matplotlib  # noqa: PLC0415
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from matplotlib.lines import Line2D  # noqa: PLC0415

    gaps = _gaps_of(results)
    methods = list(results)
    if len(gaps) < 2 or not methods:
        return []
    ref = reference if reference in results else methods[0]
    others = [m for m in methods if m != ref] or [None]
    # ordinal palette (small gap: dark blue-purple -> large gap: orange), well separated up to ~10 gaps
    cmap = plt.get_cmap("plasma" if len(gaps) > 2 else "tab10")
    colours = {g: cmap(0.82 * k / max(1, len(gaps) - 1)) if len(gaps) > 2 else cmap(k)
               for k, g in enumerate(gaps)}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for other in others:
        pair = [(ref, "-")] + ([(other, "--")] if other is not None else [])
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110)
        for ax, (key, xlabel) in zip(axes, (("R_err", "rotation error (deg)"),
                                            ("t_err", "translation direction error (deg)"))):
            sub = {m: results[m] for m, _ in pair}
            xmax = auto_error_range(sub, key, max_err) if auto_range else max_err
            for m, style in pair:
                for g in gaps:
                    vals = [np.inf if r.get(key) is None else float(r[key])
                            for r in results[m] if r.get("gap") is not None and int(r["gap"]) == g]
                    x, y = _cdf(vals)
                    if len(x) == 0:
                        continue
                    xs = np.concatenate([[0.0], x])
                    ys = np.concatenate([[0.0], y])
                    if xs[-1] < xmax:
                        xs, ys = np.append(xs, xmax), np.append(ys, ys[-1])
                    ax.step(xs, ys, where="post", color=colours[g], linestyle=style, linewidth=1.4)
            ax.set_xlim(0, xmax)
            ax.set_ylim(0, 1.0)
            ax.set_xlabel(xlabel)
            ax.set_ylabel("fraction of pairs")
            ax.grid(alpha=0.3)
        handles = [Line2D([], [], color=colours[g], linewidth=2, label=f"gap {g}") for g in gaps]
        handles += [Line2D([], [], color="black", linestyle=s, label=m) for m, s in pair]
        axes[1].legend(handles=handles, fontsize=7, loc="lower right", ncol=2 if len(gaps) > 4 else 1)
        head = f"{ref} (solid) vs {other} (dashed)" if other is not None else ref
        fig.suptitle(f"{title}: {head}" if title else head, fontsize=10)
        fig.tight_layout()
        name = f"{prefix}gap_{_safe_name(ref)}" + (f"_vs_{_safe_name(other)}" if other is not None else "") + ".png"
        p = out_dir / name
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)
    return paths
