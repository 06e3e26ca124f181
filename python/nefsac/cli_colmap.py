"""``nefsac colmap verify``: two-view verification of a COLMAP database (nefsac.colmap)."""
from __future__ import annotations

import argparse
import json
import sys
from typing import Any

__all__ = ["register"]

_DESCRIPTION = (
    "Verify the matched image pairs of a COLMAP database (cameras, keypoints and raw matches, e.g. from COLMAP's "
    "or pycolmap's matchers with geometric verification skipped) and write its two_view_geometries table, which "
    "COLMAP's and pycolmap's mappers read unchanged. Per pair as COLMAP decides: E where both cameras have a prior "
    "focal length (keypoints undistorted through the camera model), else F; H for planar or panoramic pairs; the "
    "configuration, the inlier matches and cam2_from_cam1 (docs/colmap.md). Pairs that already have a row are "
    "skipped (a killed run resumes), unless --overwrite. Progress on stderr, a summary line on stdout.\n\n"
    "Engines: threads (this process), ray (nefsac[distributed]; --address auto or ray://HOST:10001 joins a running "
    "cluster, none starts a local one).")


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def _count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return v


def register(subparsers: Any) -> None:
    """Adds the ``colmap`` command (with its ``verify`` subcommand) to the CLI's subparsers."""
    c = subparsers.add_parser("colmap", help="COLMAP databases: two-view verification",
                              description="COLMAP databases.")
    csub = c.add_subparsers(dest="colmap_command", metavar="SUBCOMMAND")
    v = csub.add_parser("verify", help="verify the matched pairs of a COLMAP database",
                        formatter_class=argparse.RawDescriptionHelpFormatter, description=_DESCRIPTION)
    v.add_argument("database", metavar="DATABASE", help="the COLMAP database (modified in place)")
    v.add_argument("--pairs", default=None, metavar="FILE",
                   help="verify only these pairs: lines 'NAME1 NAME2 [THRESHOLD]' (image names; COLMAP's match "
                        "list format, an optional per-pair threshold in pixels)")
    v.add_argument("--threads", type=_count, default=0,
                   help="worker threads (threads engine) or Ray workers (ray engine); 0: all cores")
    v.add_argument("--engine", choices=("threads", "ray"), default="threads")
    v.add_argument("--address", default=None,
                   help="ray engine: the cluster (ray.init's address: 'auto', 'ray://HOST:10001'); default: a "
                        "local cluster")
    v.add_argument("--threshold", type=_positive_float, default=4.0, help="inlier threshold in pixels (COLMAP's "
                   "max_error)")
    v.add_argument("--min-inliers", type=_count, default=15, help="fewer inliers make a pair DEGENERATE")
    v.add_argument("--seed", type=_count, default=0, help="seed of the run (each pair's from seed and pair id)")
    v.add_argument("--filter", default="photo", help="NeFSAC sample filter (adaptive: used where it pays): a "
                   "model name, a path, or 'none'")
    v.add_argument("--no-fundamental-check", action="store_true",
                   help="calibrated pairs: trust the intrinsics, skip F and COLMAP's E/F inlier-ratio test")
    v.add_argument("--chunk", type=_count, default=256, help="pairs per chunk (one transaction each)")
    v.add_argument("--overwrite", action="store_true", help="re-verify pairs that already have a row")
    v.add_argument("--no-progress", action="store_true", help="no progress bar")
    v.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    v.set_defaults(func=_cmd_verify, command="colmap")
    c.set_defaults(func=lambda a: (c.print_help(sys.stderr), 2)[1], command="colmap")


def _cmd_verify(args: argparse.Namespace) -> int:
    from .colmap import DatabaseError, VerifyOptions, verify_database  # noqa: PLC0415
    try:
        flt = None if str(args.filter).lower() in ("none", "") else args.filter
        opts = VerifyOptions(threshold=args.threshold, min_num_inliers=args.min_inliers, seed=args.seed,
                             filter=flt, check_fundamental=not args.no_fundamental_check,
                             chunk_size=max(args.chunk, 1))
        s = verify_database(args.database, pairs_file=args.pairs, options=opts, threads=args.threads,
                            engine=args.engine, address=args.address, overwrite=args.overwrite,
                            progress=False if args.no_progress else None)
    except (DatabaseError, ValueError, ImportError) as e:
        sys.stderr.write(f"nefsac colmap verify: error: {e}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("nefsac colmap verify: interrupted (the chunks written so far are kept; rerun to "
                         "resume)\n")
        return 130
    if args.json:
        print(json.dumps({"pairs": s.pairs, "verified": s.verified, "seconds": s.seconds, "configs": s.configs,
                          "reasons": s.reasons}))
    else:
        print(s.line())
    return 0
