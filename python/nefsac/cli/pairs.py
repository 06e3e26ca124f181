"""``nefsac pairs``: a correspondence set with ground truth from a dataset (:func:`nefsac.data.pairs.build_pair_set`)."""
from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from ._common import (MAX_FEATURES, MAX_SCALE, CLIError, _bounded, _dump_json, _Formatter, _positive_int, _progress,
                      _ratio, parse_gaps)


def register(sub) -> argparse.ArgumentParser:
    """Add the ``pairs`` subcommand to ``sub`` (an argparse subparsers object)."""
    from ..data.pairs import DATASETS  # noqa: PLC0415
    p = sub.add_parser("pairs", help="build a correspondence set with ground truth from a dataset",
                       formatter_class=_Formatter, description=(
                           "SIFT-match the image pairs of a dataset (ratio test, optional RootSIFT / mutual check / "
                           "down-scaling) and write one set file with, per pair: name, x1, x2, quality (1 - "
                           "ratio), K1, K2, image sizes, the ground-truth R, t and the frame gap. Matches are "
                           "cached on disk by image content and settings, so a second run only reads. PhotoTourism "
                           "scenes ship their matches (matches.h5, match_conf.h5): they are read and filtered by "
                           "--ratio instead of matched."))
    p.add_argument("--dataset", required=True, choices=DATASETS)
    p.add_argument("--root", required=True, help="dataset folder (kitti/malaga: the folder holding sequences/ "
                   "and poses/, or one sequence folder; strecha / phototourism: one scene or a folder of scenes; "
                   "tum: the sequence folder; scannet: the SuperGlue pair list file)")
    p.add_argument("--sequence", default=None, help="kitti / malaga sequence (e.g. 06); strecha / phototourism: "
                   "comma-separated scene names to keep")
    p.add_argument("--gaps", type=parse_gaps, default=None, help="frame gaps, e.g. 1-5 or 1,2,3 (default 1; "
                   "sequences and Strecha only)")
    p.add_argument("--stride", type=_positive_int, default=1, help="take every N-th first frame (kitti) / pair")
    p.add_argument("--max-pairs", type=_positive_int, default=None, help="stop after this many pairs")
    p.add_argument("--ratio", type=_ratio, default=0.8, help="Lowe ratio-test threshold")
    p.add_argument("--max-features", type=_bounded(int, 1, MAX_FEATURES, f"an integer in [1, {MAX_FEATURES}]"), default=8000,
                   help="SIFT keypoints per image")
    p.add_argument("--rootsift", action=argparse.BooleanOptionalAction, default=True, help="RootSIFT descriptors")
    p.add_argument("--mutual", action="store_true", help="keep mutual nearest neighbours only")
    p.add_argument("--scale", type=_bounded(float, 1e-3, MAX_SCALE, f"a factor in [0.001, {MAX_SCALE:g}]"), default=1.0, help="resize the images by this factor before "
                   "matching (K and image sizes are scaled to match)")
    p.add_argument("--min-matches", type=int, default=8, help="drop pairs with fewer correspondences")
    p.add_argument("--jobs", type=_positive_int, default=2, help="matching processes")
    p.add_argument("--cache", default=None, help="match cache folder (default $NEFSAC_CACHE or "
                   "~/.cache/nefsac/matches)")
    p.add_argument("--no-cache", action="store_true", help="do not read or write the match cache")
    p.add_argument("--pairs-file", default=None, help="scannet: the SuperGlue pair list (when --root is the image "
                   "folder)")
    p.add_argument("--image-root", default=None, help="scannet: folder the pair list's image names are relative to")
    p.add_argument("--out", required=True, help="output set: SET.npz (one file) or a folder (one npz per pair)")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_pairs)
    return p


def cmd_pairs(args) -> int:
    from ..data.pairs import PairSetError, PairSetSpec, build_pair_set  # noqa: PLC0415
    from ..eval.sets import save_pair_set  # noqa: PLC0415

    out = Path(args.out)
    if out.exists() and out.is_dir() and out.suffix.lower() == ".npz":
        raise CLIError(f"--out {out} is a folder")
    if not out.parent.exists():
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise CLIError(f"--out: cannot create {out.parent}: {e}") from None
    spec = PairSetSpec(**{f.name: getattr(args, f.name) for f in dataclasses.fields(PairSetSpec)})
    try:
        built = build_pair_set(spec, progress=None if args.no_progress else
                               (lambda total, desc: _progress(total=total, desc=desc)))
    except PairSetError as e:
        raise CLIError(str(e), code=e.code) from None
    import cv2  # noqa: PLC0415
    from .. import __version__  # noqa: PLC0415
    meta = dict(dataset=args.dataset, root=str(Path(args.root).resolve()), sequence=args.sequence,
                gaps=args.gaps, stride=args.stride, max_pairs=args.max_pairs, min_matches=args.min_matches,
                matcher=dict(built.settings, kind="sift" if built.matched else "shipped"), cache=built.cache_dir,
                created=time.strftime("%Y-%m-%d %H:%M:%S"), nefsac=__version__, opencv=cv2.__version__,
                command="nefsac " + " ".join(args._argv), dropped=built.dropped)
    try:
        path = save_pair_set(out, built.records, meta)
    except OSError as e:
        raise CLIError(f"--out: cannot write {out}: {e}") from None
    records, dropped, tasks, hits, cache_dir = built.records, built.dropped, built.matched, built.cache_hits, built.cache_dir
    counts = np.array([r.n for r in records])
    gaps = sorted({r.gap for r in records if r.gap})
    summary = dict(out=str(path), pairs=len(records), dropped=len(dropped), shipped=built.shipped,
                   matched=tasks, cache_hits=int(hits), cache_misses=tasks - int(hits),
                   median_matches=float(np.median(counts)), min_matches=int(counts.min()),
                   max_matches=int(counts.max()), gaps=gaps, seconds=built.seconds)
    if args.json:
        print(_dump_json(summary))
    else:
        print(f"wrote {path}: {len(records)} pairs ({len(dropped)} dropped with < {args.min_matches} matches), "
              f"matches median {summary['median_matches']:.0f} [{summary['min_matches']}, "
              f"{summary['max_matches']}]" + (f", gaps {gaps[0]}-{gaps[-1]}" if gaps else ""))
        if tasks:
            print(f"SIFT: {tasks} pairs, cache {hits} hit / {tasks - hits} computed"
                  + (f" in {cache_dir}" if cache_dir else " (no cache)")
                  + f"; {summary['seconds']:.1f} s")
    return 0

