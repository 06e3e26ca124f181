"""The ``nefsac`` command line (also ``python -m nefsac``).

Subcommands::

    nefsac pairs --dataset kitti --root DIR --sequence 06 --gaps 1-5 --out easy.npz
        build a correspondence set (SIFT + ratio test, cached on disk) with ground-truth poses
    nefsac eval easy.npz --problem E --methods nefsac,nefsac:score=magsac++,opencv-USAC_DEFAULT,poselib --out DIR
        run estimators on the same correspondences; DIR/report.md (AUC, errors, timings) and CDF plots
    nefsac pose IMG1 IMG2 --K fx,fy,cx,cy [--show matches.png]
        relative pose (or F) of two images
    nefsac train ...
        train a NeFSAC sample filter (needs the 'train' extra)

Every subcommand has ``--help``; errors print one line naming the file or argument and exit non-zero
(2: bad arguments or inputs, 1: the computation failed); ``--json`` prints machine-readable output on
stdout; progress bars go to stderr.
"""
from __future__ import annotations

import argparse
import errno
import importlib.util
import os
import sys
from typing import Optional, Sequence, Tuple

from ..data.pairs import PairSetError
from ..eval.methods import MethodError, parse_methods, run_method
from . import eval as _eval_cmd
from . import pairs as _pairs_cmd
from . import pose as _pose_cmd
from ._common import (MAX_FEATURES, MAX_GAP, MAX_SCALE, TRAIN_EXTRA_MSG, CLIError, _Formatter, _Parser, _progress,  # noqa: F401
                      parse_frames, parse_gaps, parse_intrinsics, read_calibration)
from .eval import cmd_eval  # noqa: F401 (re-exported)
from .pairs import cmd_pairs  # noqa: F401
from .pose import cmd_pose  # noqa: F401

__all__ = ["main", "build_parser", "CLIError", "parse_gaps", "parse_frames", "parse_intrinsics", "read_calibration",
           "parse_methods"]

_run_method = run_method  # the evaluation of one method on one pair (nefsac.eval.methods.run_method)

# Subcommands in modules of their own: each exposes register(subparsers). A module outside this package
# (nefsac.cli_colmap, when installed) is added the same way.
_SUBCOMMANDS = (_pairs_cmd, _eval_cmd, _pose_cmd)
_EXTRA_SUBCOMMANDS = ("nefsac.cli_colmap",)


def _import_train():
    from ..train import cli as train_cli  # noqa: PLC0415
    return train_cli.add_arguments, train_cli.run


def _register_train(sub, with_train: bool) -> Optional[str]:
    reason = None
    t = sub.add_parser("train", help="train a NeFSAC sample filter (needs the 'train' extra)",
                       formatter_class=_Formatter, description="Train a NeFSAC minimal-sample filter "
                       "(implemented by nefsac.train.cli; needs the 'train' extra: pip install nefsac[train]).")
    if with_train:
        try:
            add_arguments, run = _import_train()
        except Exception as exc:  # noqa: BLE001 - ImportError, or torch failing to load
            reason = f"{TRAIN_EXTRA_MSG} ({type(exc).__name__}: {exc})"
            t.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
            t.set_defaults(func=None, train_unavailable=reason)
        else:
            add_arguments(t)
            t.set_defaults(func=lambda a: int(run(a) or 0))
    else:
        t.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
        t.set_defaults(func=None)
    return reason


def _extra_modules():
    mods = []
    for name in _EXTRA_SUBCOMMANDS:
        if importlib.util.find_spec(name) is not None:
            mods.append(importlib.import_module(name))
    return mods


def build_parser(with_train: bool = False) -> Tuple[argparse.ArgumentParser, Optional[str]]:
    """The argument parser; ``with_train`` imports the training CLI (its arguments) and returns the reason
    when it cannot be imported."""
    from .. import __version__  # noqa: PLC0415
    extra = _extra_modules()
    names = ["pairs", "eval", "pose", "train"] + [getattr(m, "COMMAND", m.__name__.rsplit("_", 1)[-1]) for m in extra]
    ap = _Parser(prog="nefsac", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"nefsac {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="{" + ",".join(names) + "}")
    for mod in _SUBCOMMANDS:
        mod.register(sub)
    reason = _register_train(sub, with_train)
    for mod in extra:
        mod.register(sub)
    return ap, reason


def _first_positional(argv: Sequence[str]) -> Optional[str]:
    for a in argv:
        if not a.startswith("-"):
            return a
        if a == "--":
            return None
    return None



def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of the ``nefsac`` console script; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    cmd = _first_positional(argv)
    parser, train_reason = build_parser(with_train=(cmd == "train"))
    if cmd == "train" and train_reason is not None:
        if any(a in ("-h", "--help") for a in argv[argv.index("train") + 1:]):
            print(f"usage: nefsac train ...\n\n{train_reason}")
            return 0
        sys.stderr.write(f"nefsac train: error: {train_reason}\n")
        return 2
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:          # --help, --version and argument errors
        return int(e.code) if isinstance(e.code, int) else (0 if e.code is None else 2)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    args._argv = argv
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        return 1
    except (CLIError, MethodError, PairSetError) as e:
        sys.stderr.write(f"nefsac {args.command}: error: {e}\n")
        return e.code
    except OSError as e:
        # a path the user named that cannot be used (missing, a folder, no permission, too long, not a folder
        # where one was expected) is bad input; other system errors are failures of the run
        if not isinstance(e, (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError)) \
                and e.errno not in (errno.ENAMETOOLONG, errno.ELOOP, errno.EINVAL):
            msg = str(e).strip().splitlines()[0] if str(e).strip() else ""
            sys.stderr.write(f"nefsac {args.command}: error: {type(e).__name__}: {msg}\n")
            return 1
        msg = f"{e.strerror}: {e.filename}" if e.strerror and e.filename else str(e)
        sys.stderr.write(f"nefsac {args.command}: error: {msg}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write(f"nefsac {args.command}: interrupted\n")
        return 130
    except Exception as e:  # noqa: BLE001 - one line, traceback on request
        if os.environ.get("NEFSAC_DEBUG"):
            raise
        msg = str(e).strip().splitlines()[0] if str(e).strip() else ""
        sys.stderr.write(f"nefsac {args.command}: error: {type(e).__name__}: {msg} "
                         f"(set NEFSAC_DEBUG=1 for the traceback)\n")
        return 1



if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
