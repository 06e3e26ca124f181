"""``nefsac eval``: estimators on correspondence sets, a report with AUCs, errors, timings and CDF plots
(the methods: :mod:`nefsac.eval.methods`)."""
from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path
from typing import Any, Dict, List, Sequence

from ..eval.methods import Method, MethodError, default_methods, environment, parse_methods
from ._common import (CLIError, _dump_json, _exists, _Formatter, _positive_int, _progress, _threshold,
                      add_engine_arguments, engine_flags_error)


def register(sub) -> argparse.ArgumentParser:
    """Add the ``eval`` subcommand to ``sub``."""
    e = sub.add_parser("eval", help="run estimators on correspondence sets and write a report",
                       formatter_class=_Formatter, description=(
                           "Run a set of estimators, single-threaded, on the same cached correspondences and write "
                           "DIR/report.md (AUC@5/10/20 of the max(R, t) error, median errors, median and mean ms, "
                           "models evaluated, failure rate), CDF plots of rotation error, translation error and run "
                           "time (and, for sequences, CDFs by frame gap) and DIR/results.json (per-pair records).\n\n"
                           "Methods (comma-separated, or --methods repeated):\n"
                           "  nefsac                      the default configuration\n"
                           "  nefsac:key=value[,key=value] RansacOptions overrides, e.g. nefsac:score=magsac++,"
                           "sampler=uniform\n"
                           "  nefsac@NAME:key=value       the same, labelled NAME in the report\n"
                           "  opencv-RANSAC, opencv-USAC_DEFAULT, opencv-USAC_MAGSAC, opencv-USAC_ACCURATE, poselib, "
                           "pycolmap, pymagsac (E); opencv-FM_RANSAC, opencv-USAC_DEFAULT, opencv-USAC_FM_8PTS, poselib-F, ... (F)\n"
                           "  PEER:key=value              peer keywords, e.g. poselib:max_iters=1000\n"
                           "Default: nefsac and every installed peer."))
    e.add_argument("sets", nargs="*", metavar="SET", help="correspondence sets written by 'nefsac pairs'")
    e.add_argument("--problem", default="E", type=str.upper, choices=("E", "F"))
    e.add_argument("--methods", action="append", default=None, help="estimators (see above)")
    e.add_argument("--threshold", type=_threshold, default=1.0, help="inlier threshold in pixels (all methods)")
    e.add_argument("--out", default=None, help="output folder (required unless --replot)")
    e.add_argument("--replot", default=None, metavar="DIR", help="re-render DIR/report.md and the plots from "
                   "DIR/results.json of an earlier run, without estimating")
    e.add_argument("--title", default=None, help="report title")
    e.add_argument("--stride", type=_positive_int, default=1, help="take every N-th pair of each set")
    e.add_argument("--max-pairs", type=_positive_int, default=None, help="at most this many pairs in all")
    e.add_argument("--gap-ref", default=None, help="reference method of the by-gap plots (default: the first)")
    e.add_argument("--no-warmup", action="store_true", help="do not run each method once before timing")
    e.add_argument("--timing", choices=("cpu", "wall"), default="cpu", help="run time reported: CPU time of the "
                   "process (robust to other load; every method runs single-threaded) or wall time")
    add_engine_arguments(e, "run the per-pair evaluation on nefsac.distributed's engine: 'threads' (WORKERS threads "
                         "of this process) or 'ray' (WORKERS Ray actors, each keeping the methods and their filters "
                         "loaded; pip install 'nefsac[distributed]'); the per-pair results are those of the default "
                         "in-process loop, cpu timing is per thread (default: the single-threaded in-process loop)")
    e.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_eval)
    return e


def _replot(args) -> int:
    """Rewrite report.md and the plots of an earlier run from its results.json (no estimation)."""
    d = Path(args.replot)
    j = d / "results.json" if d.is_dir() else d
    if not j.exists():
        raise CLIError(f"--replot: no results.json in {d}")
    try:
        payload = json.loads(j.read_text())
        methods = [Method(label=m["label"], kind="nefsac" if m["base"] == "nefsac" else "peer", base=m["base"],
                          params=m.get("params") or {}) for m in payload["methods"]]
        results = {}
        for label, recs in payload["per_pair"].items():
            for r in recs:
                for k in ("R_err", "t_err"):
                    if r.get(k) is None:
                        r[k] = float("inf")
            results[label] = recs
    except (ValueError, KeyError, TypeError) as e:
        raise CLIError(f"--replot: {j} is not a results.json of 'nefsac eval' ({e})") from None
    if args.out is None:
        args.out = str(j.parent)
    args.threshold = payload.get("threshold", args.threshold)
    args.timing = payload.get("timing", "wall")
    if args.title is None:
        args.title = payload.get("title")
    return _write_eval(args, payload.get("problem", "E"), methods, range(int(payload.get("pairs", 0))), results,
                       payload.get("sets", []), float(payload.get("seconds", 0.0)), env=payload.get("environment"))



def cmd_eval(args) -> int:
    from ..eval.sets import load_pair_set, load_pair_set_meta  # noqa: PLC0415

    err = engine_flags_error(args)
    if err:
        raise CLIError(err)
    engine = getattr(args, "engine", None)

    if args.replot:
        if args.sets:
            raise CLIError("--replot re-renders an earlier run: give no SET")
        return _replot(args)
    if not args.sets:
        raise CLIError("give at least one correspondence set (SET.npz written by 'nefsac pairs')")
    if args.out is None:
        raise CLIError("--out DIR is required")
    problem = args.problem.upper()
    set_paths = []
    for s in args.sets:
        p = Path(s)
        if not _exists(p):
            raise CLIError(f"correspondence set not found: {s}")
        set_paths.append(p)
    specs = list(args.methods or default_methods(problem))
    try:
        methods = parse_methods(specs, problem)
    except MethodError as e:
        raise CLIError(str(e), code=e.code) from None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CLIError(f"--out {out} exists and is not a folder")
    records, set_info = [], []
    for p in set_paths:
        try:
            recs = load_pair_set(p)
            meta = load_pair_set_meta(p)
        except (OSError, ValueError) as e:
            raise CLIError(str(e)) from None
        recs = recs[:: args.stride]
        set_info.append(dict(path=str(p), pairs=len(recs), dataset=meta.get("dataset"),
                             gaps=sorted({r.gap for r in recs if r.gap}), matcher=meta.get("matcher")))
        records += recs
    if args.max_pairs is not None:
        records = records[: args.max_pairs]
    if not records:
        raise CLIError("the correspondence sets hold no pairs")
    import cv2  # noqa: PLC0415
    cv2.setNumThreads(1)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CLIError(f"--out: cannot create {out}: {e}") from None

    if engine is not None:
        return _eval_on_engine(args, problem, specs, methods, records, set_info)
    if not args.no_warmup:    # first calls pay imports and allocations; not timed
        for m in methods:
            m.run(records[0], problem, args.threshold)
    results: Dict[str, List[Dict[str, Any]]] = {m.label: [] for m in methods}
    t0 = time.perf_counter()
    bar = _progress(total=len(records), desc=f"eval {problem} ({len(methods)} methods)",
                    enabled=not args.no_progress)
    try:
        for rec in records:
            for m in methods:
                r = m.run(rec, problem, args.threshold)
                r["seconds"] = r["cpu_seconds"] if args.timing == "cpu" else r["wall_seconds"]
                results[m.label].append(r)
            bar.update()
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    return _write_eval(args, problem, methods, records, results, set_info, wall)


def _eval_on_engine(args, problem, specs, methods, records, set_info) -> int:
    """The per-pair evaluation through nefsac.distributed's engine (--engine threads|ray)."""
    from .. import distributed  # noqa: PLC0415
    t0 = time.perf_counter()
    bar = _progress(total=len(records), desc=f"eval {problem} ({len(methods)} methods, {args.engine})",
                    enabled=not args.no_progress)
    try:
        results = distributed.evaluate(records, specs, problem, args.threshold, engine=args.engine,
                                       workers=args.workers, address=args.address, chunk_size=args.chunk_size,
                                       timing=args.timing, warmup=not args.no_warmup, methods=methods,
                                       on_chunk=bar.update)
    except ImportError as e:
        raise CLIError(str(e)) from None
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    return _write_eval(args, problem, methods, records, results, set_info, wall)


def _ranges(vals: Sequence[int]) -> str:
    """[1, 2, 3, 5] -> '1-3,5'."""
    vals = sorted(vals)
    out, k = [], 0
    while k < len(vals):
        j = k
        while j + 1 < len(vals) and vals[j + 1] == vals[j] + 1:
            j += 1
        out.append(f"{vals[k]}-{vals[j]}" if j > k else f"{vals[k]}")
        k = j + 1
    return ",".join(out)



def _write_eval(args, problem, methods, records, results, set_info, wall, env=None) -> int:
    from ..eval.metrics import summarize  # noqa: PLC0415
    from ..eval.report import gap_table, plot_gap_cdfs, write_report  # noqa: PLC0415
    out = Path(args.out)
    title = args.title or ("nefsac eval: " + ", ".join(Path(s["path"]).stem for s in set_info) + f" ({problem})")
    env = env or environment()
    failures = {}
    for label, recs in results.items():
        errs = [r["error"] for r in recs if r["error"] and not math.isfinite(r["R_err"])]
        if errs:
            failures[label] = f"{len(errs)} failed, e.g. {errs[0]}"
    notes = [f"Problem **{problem}** ({'5-point essential' if problem == 'E' else '7-point fundamental'}), "
             f"threshold {args.threshold:g} px, {len(records)} pairs, single thread (cv2.setNumThreads(1)), "
             f"{env.get('cpu', platform.machine())}.",
             "",
             "Sets: " + "; ".join(f"`{s['path']}` ({s['pairs']} pairs, {s['dataset']}"
                                  + (f", gaps {_ranges(s['gaps'])}" if s.get("gaps") else "")
                                  + (f", ratio {s['matcher'].get('ratio')}, scale {s['matcher'].get('scale')}"
                                     if isinstance(s.get("matcher"), dict) else "") + ")" for s in set_info),
             "",
             "Methods: " + "; ".join(f"`{m.label}` = {m.base}" + (f" {m.params}" if m.params else "")
                                     for m in methods) + ".",
             "",
             "AUC@T: area under the recall curve of max(rotation error, translation direction error) up to T "
             "degrees (percent). Errors: median over all pairs, failures counted as infinite. ms: "
             + ("CPU time (process_time, robust to other load on the machine; all methods run single-threaded)"
                if getattr(args, "timing", "cpu") == "cpu" else "wall time")
             + " of the call including the peers' Python wrappers (F methods include the pose recovery). models: minimal models evaluated (nefsac; PoseLib "
             "reports RANSAC iterations instead, shown in that column; '-' when the peer reports neither). "
             "Versions: " + ", ".join(f"{k} {v}" for k, v in env.items() if k in
                                      ("nefsac", "opencv", "poselib", "pycolmap", "pymagsac")) + "."]
    if getattr(args, "engine", None):
        notes += ["", f"Engine: {args.engine} ({args.workers or 'all'} workers, {args.chunk_size} pairs per task"
                  + (f", cluster {args.address}" if args.address else "") + ")"
                  + ("; ms: CPU time of the worker's thread." if args.timing == "cpu" else ".")]
    unused = {}
    for label, recs in results.items():
        flags = [r.get("filter_used") for r in recs if r.get("filter_used") is not None]
        if flags and not all(flags):
            unused[label] = f"used in {sum(flags)} of {len(flags)} pairs"
    if unused:
        notes += ["", "Filters: " + "; ".join(f"`{k}`: {v}" for k, v in unused.items()) + " (elsewhere the run "
                  "ended before the adaptive rule switched the filter on, e.g. PROSAC converged first)."]
    if failures:
        notes += ["", "Failures: " + "; ".join(f"`{k}`: {v}" for k, v in failures.items()) + "."]
    report = write_report(results, out, title=title, notes="\n".join(notes), auto_range=True,
                          highlight=[m.label for m in methods if m.kind == "nefsac"])
    pngs = [out / f"{stem}_cdf.png" for stem in ("rotation", "translation", "runtime")]
    gap_pngs = plot_gap_cdfs(results, out, reference=args.gap_ref or methods[0].label, title=title.split(":")[-1]
                             .strip())
    gt = gap_table(results, 10.0)
    if gt and gap_pngs:
        with open(report, "a") as f:
            f.write("\n## AUC@10 by frame gap\n\n" + gt + "\n")
            f.write("CDFs by frame gap (colour: gap; solid: reference method, dashed: the other):\n\n")
            f.write("\n".join(f"![{p.stem}]({p.name})" for p in gap_pngs) + "\n")
    summary = {label: summarize(recs) for label, recs in results.items()}
    payload = dict(title=title, problem=problem, threshold=args.threshold, timing=getattr(args, "timing", "cpu"),
                   sets=set_info, pairs=len(records),
                   environment=env, methods=[dict(label=m.label, base=m.base, params=m.params) for m in methods],
                   summary=summary, seconds=wall, report=str(report), plots=[str(p) for p in pngs + gap_pngs],
                   per_pair=results)
    (out / "results.json").write_text(_dump_json(payload))
    if args.json:
        print(_dump_json({k: v for k, v in payload.items() if k != "per_pair"}))
    else:
        from ..eval.report import summary_table  # noqa: PLC0415
        print(summary_table(results), end="")
        for label, v in unused.items():
            print(f"{label}: filter {v} (the others ended before the adaptive rule switched it on)")
        print(f"wrote {report}, {len(pngs) + len(gap_pngs)} plots and {out / 'results.json'} ({wall:.1f} s)")
    return 0

