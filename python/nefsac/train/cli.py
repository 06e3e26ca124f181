"""``nefsac train``: build a labelled pool, train a NeFSAC filter and export it.

    nefsac train --problem E --domain driving --data kitti,poses,synthetic --out python/nefsac/models/E_driving.npz

``add_arguments(parser)`` declares the options on an argparse parser; ``run(args) -> int`` executes (0 = success).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ..cli._common import MAX_GAP, _bounded, add_engine_arguments, engine_flags_error, parse_frames, parse_gaps

__all__ = ["add_arguments", "run", "main", "DATA_SOURCES"]

_count = _bounded(int, 0, 10**7, "a count in [0, 10000000]")
_positive = _bounded(int, 1, 10**9, "an integer in [1, 1000000000]")
_fraction = _bounded(float, 0.0, 1.0, "a fraction in [0, 1]")

DATA_SOURCES = ("kitti", "strecha", "tum", "poses", "synthetic")
DEFAULT_DATA = {"driving": "kitti,poses,synthetic", "photo": "strecha,tum,poses,synthetic",
                "generic": "poses,synthetic"}


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("--problem", choices=("E", "F"), required=True)
    parser.add_argument("--domain", choices=("driving", "photo", "generic"), required=True)
    parser.add_argument("--data", default=None,
                        help="comma-separated sources among " + ",".join(DATA_SOURCES) +
                             " (default per domain: driving=kitti,poses,synthetic; photo=strecha,tum,poses,synthetic)"
                             "; or a pool .npz saved with --save-pool")
    parser.add_argument("--out", required=True, help="output weight file (.npz)")
    parser.add_argument("--variant", choices=("expert", "no_expert", "no_branching"), default="expert")
    parser.add_argument("--kitti-frames", default="0-30", type=parse_frames,
                        help="KITTI 06 frames used for training (default 0-30)")
    parser.add_argument("--kitti-gaps", default="1-12", type=parse_gaps,
                        help=f"KITTI frame gaps a-b or a,b,c, each in [1, {MAX_GAP}] (default 1-12)")
    parser.add_argument("--cached-matches-only", action="store_true",
                        help="use only real pairs whose SIFT matches are already cached")
    parser.add_argument("--pairs", type=_count, default=900, help="real-motion synthetic-structure pairs")
    parser.add_argument("--synthetic-pairs", type=_count, default=300, help="synthetic-scene pairs")
    parser.add_argument("--samples-per-pair", type=_positive, default=2048)
    parser.add_argument("--minutes", type=_bounded(float, 0.0, 1e6, "minutes in [0, 1e6]"), default=15.0, help="wall-clock training budget")
    parser.add_argument("--max-steps", type=_positive, default=None)
    parser.add_argument("--batch-size", type=_positive, default=1024)
    parser.add_argument("--lr", type=_bounded(float, 1e-12, 10.0, "a learning rate in [1e-12, 10]"), default=2e-3)
    parser.add_argument("--eval-every", type=_positive, default=300)
    parser.add_argument("--patience", type=_positive, default=6)
    parser.add_argument("--seed", type=_bounded(int, 0, 2**63 - 1, "a seed in [0, 2**63)"), default=0)
    parser.add_argument("--threads", type=_bounded(int, 0, 4096, "threads in [0, 4096]"), default=1, help="torch threads (labelling uses all cores)")
    parser.add_argument("--device", default="auto",
                        help="torch device: auto (a CUDA GPU when present, else the CPU), cpu, cuda, cuda:N")
    parser.add_argument("--save-pool", default=None, help="also save the labelled pool (.npz)")
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--inlier-fraction", type=_fraction, default=0.5,
                        help="fraction of each pair's samples drawn among its ground-truth inliers")
    parser.add_argument("--near-fraction", type=_fraction, default=0.0,
                        help="fraction of hard negatives: m - 1 ground-truth inliers and one other match")
    parser.add_argument("--init", default=None, help="fine-tune from a checkpoint of ours (--checkpoint output)")
    parser.add_argument("--real-weight", type=_positive, default=1,
                        help="repeat the samples of real (SIFT) pairs this many times in the pool")
    add_engine_arguments(parser, "label the pool on nefsac.distributed's engine: 'threads' (WORKERS threads of this "
                         "process) or 'ray' (WORKERS Ray actors; pip install 'nefsac[distributed]'), each labelling "
                         "on one core; the pool is that of the default in-process loop (default: the pairs one "
                         "after the other, each labelled on all cores)")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def check_engine(args):
    """The engine flags' error (a message for exit code 2), or None: --address, --workers and --chunk-size need
    --engine, --address needs --engine ray, and an engine labels a new pool (not one loaded with --data)."""
    err = engine_flags_error(args)
    engine = getattr(args, "engine", None)
    if err or engine is None:
        return err
    if _is_pool_file(args.data):
        return f"--engine labels a new pool; --data {args.data} is a labelled pool already"
    if engine == "ray":
        from ..distributed import _ray  # noqa: PLC0415
        try:
            _ray()
        except ImportError as e:
            return str(e)
    return None


def _is_pool_file(data) -> bool:
    return bool(data) and data.endswith(".npz") and Path(data).is_file()


def _frames(s):
    return s if isinstance(s, tuple) else parse_frames(s)


def _gaps(s):
    return list(s) if isinstance(s, (list, tuple)) else parse_gaps(s)


def build_records(args):
    from . import dataset as D  # noqa: PLC0415
    srcs = (args.data or DEFAULT_DATA[args.domain]).split(",")
    bad = [s for s in srcs if s not in DATA_SOURCES]
    if bad:
        raise ValueError(f"unknown data source(s) {bad}; expected {DATA_SOURCES}")
    prog = not args.no_progress
    recs = []
    for s in srcs:
        if s == "kitti":
            for ratio in (0.8, 0.9):
                recs += D.kitti_pairs(_frames(args.kitti_frames), gaps=_gaps(args.kitti_gaps), ratio=ratio,
                                      progress=prog, cache="only" if args.cached_matches_only else True)
        elif s == "strecha":
            recs += D.strecha_pairs(progress=prog)
        elif s == "tum":
            recs += D.tum_pairs(progress=prog)
        elif s == "poses":
            recs += D.pose_pairs(args.domain, args.pairs, args.seed)
        elif s == "synthetic":
            recs += D.synthetic_pairs(args.domain, args.synthetic_pairs, args.seed)
    return recs, srcs


def run(args) -> int:
    err = check_engine(args)
    if err:
        print(f"nefsac train: {err}", file=sys.stderr)
        return 2
    try:
        import torch  # noqa: F401,PLC0415
    except ImportError:
        print("nefsac train: PyTorch is required (pip install 'nefsac[train]')", file=sys.stderr)
        return 2
    from .dataset import Pool, build_pool  # noqa: PLC0415
    from .train import TrainConfig, export_model, load_checkpoint, train_model  # noqa: PLC0415
    if args.init:  # before the pool is built: a bad --init is an input error (exit 2)
        try:
            load_checkpoint(args.init)
        except (ValueError, OSError) as e:
            print(f"nefsac train: {e}", file=sys.stderr)
            return 2
    t0 = time.time()
    try:
        if _is_pool_file(args.data):
            pool = Pool.load(args.data)
            srcs = [args.data]
        else:
            recs, srcs = build_records(args)
            if not recs:
                print("nefsac train: no training pairs found", file=sys.stderr)
                return 1
            pool = build_pool(recs, args.problem, args.samples_per_pair, seed=args.seed,
                              inlier_fraction=args.inlier_fraction, near_fraction=args.near_fraction,
                              progress=not args.no_progress, engine=args.engine,
                              **(dict(workers=args.workers, address=args.address, chunk_size=args.chunk_size)
                                 if args.engine else {}))
            if args.save_pool:
                pool.save(args.save_pool)
    except (ValueError, FileNotFoundError, OSError) as e:
        print(f"nefsac train: {e}", file=sys.stderr)
        return 1
    if pool.problem != args.problem:
        print(f"nefsac train: the pool is for problem {pool.problem}, not {args.problem}", file=sys.stderr)
        return 1
    pool = pool.oversample_real(args.real_weight)
    t_data = time.time() - t0
    print(f"pool: {len(pool)} samples from {len(pool.names)} pairs ({t_data:.0f} s)", file=sys.stderr)
    cfg = TrainConfig(problem=args.problem, domain=args.domain, variant=args.variant, batch_size=args.batch_size,
                      lr=args.lr, max_minutes=args.minutes, max_steps=args.max_steps, eval_every=args.eval_every,
                      patience=args.patience, seed=args.seed, threads=args.threads, device=args.device,
                      progress=not args.no_progress, checkpoint=args.checkpoint, max_epochs=1000,
                      init=args.init)
    res = train_model(pool, cfg, log=lambda s: print(s, file=sys.stderr))
    summary = {"sources": srcs, "kitti_frames": args.kitti_frames, "kitti_gaps": args.kitti_gaps, **pool.summary,
               "samples_per_pair": args.samples_per_pair, "data_seconds": round(t_data, 1),
               "real_weight": args.real_weight, "init": args.init,
               "inlier_fraction": args.inlier_fraction, "near_fraction": args.near_fraction}
    if getattr(args, "engine", None):
        summary["engine"] = {"engine": args.engine, "workers": args.workers, "chunk_size": args.chunk_size,
                             "address": args.address}
    path = export_model(res, args.out, summary)
    print(json.dumps({"out": str(path), "steps": res.steps, "seconds": round(res.seconds, 1),
                      "best_val_loss": res.best_val_loss, "aggr_weights": res.aggr_weights}))
    return 0


def main(argv=None) -> int:
    p = add_arguments(argparse.ArgumentParser(prog="nefsac train", description=__doc__.splitlines()[0]))
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
