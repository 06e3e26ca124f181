"""Shared pieces of the ``nefsac`` subcommands: the error type, argument parsers and converters, JSON output,
progress bars."""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, List, Optional, Tuple

import numpy as np

DATASETS = ("kitti", "strecha", "tum", "scannet", "phototourism", "malaga")

TRAIN_EXTRA_MSG = "training needs the 'train' extra: pip install nefsac[train]"



class CLIError(Exception):
    """A user error: printed as one line (no traceback), exit code ``code``."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code



class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")



class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Raw description; '(default: X)' appended where the default says something (not None / False)."""

    def _get_help_string(self, action):
        h = action.help or ""
        d = action.default
        if "%(default)" in h or d is None or d is False or d is argparse.SUPPRESS or "default" in h:
            return h
        if action.option_strings and action.nargs != 0 or isinstance(d, bool):
            return h + " (default: %(default)s)"
        return h



def _progress(iterable=None, total=None, desc="", enabled=True):
    """tqdm on stderr when installed, else a plain counter printed to stderr every ~10 %."""
    if not enabled:
        return iterable if iterable is not None else _NullBar()
    try:
        from tqdm import tqdm  # noqa: PLC0415
        return tqdm(iterable, total=total, desc=desc, file=sys.stderr, dynamic_ncols=True, leave=False)
    except ImportError:
        return _PlainBar(iterable, total, desc)



class _NullBar:
    def update(self, n=1):
        pass

    def close(self):
        pass

    def set_postfix_str(self, s):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *a):
        pass



class _PlainBar(_NullBar):
    def __init__(self, iterable, total, desc):
        self.iterable, self.total, self.desc, self.n, self.last = iterable, total, desc, 0, -1
        if self.total is None and iterable is not None and hasattr(iterable, "__len__"):
            self.total = len(iterable)

    def __iter__(self):
        for x in self.iterable:
            yield x
            self.update()

    def update(self, n=1):
        self.n += n
        if self.total:
            step = int(10 * self.n / self.total)
            if step != self.last:
                self.last = step
                sys.stderr.write(f"{self.desc}: {self.n}/{self.total}\n")



def _jsonable(x: Any) -> Any:
    """Plain JSON values (inf / nan -> None, numpy -> lists and scalars)."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, Path):
        return str(x)
    return x



def _dump_json(obj: Any) -> str:
    return json.dumps(_jsonable(obj), indent=1, allow_nan=False)



from ..data.pairs import _exists  # noqa: E402  (Path.exists, False for a name the file system cannot take)



def _existing_file(path: str, what: str) -> Path:
    p = Path(path)
    if not _exists(p):
        raise CLIError(f"{what} not found: {path}")
    if p.is_dir():
        raise CLIError(f"{what} is a folder, expected a file: {path}")
    return p



MAX_GAP = 100_000  # frame gaps: the longest sequences hold a few thousand frames

MAX_FEATURES = 10_000_000  # SIFT keypoints per image (OpenCV takes a C int; more is no use)

MAX_SCALE = 16.0  # image resize factor of 'pairs --scale' (larger ones exhaust OpenCV's image size)



def parse_gaps(text: str) -> List[int]:
    """'1-5' -> [1..5], '1,2,3' -> [1, 2, 3], '1-3,8' -> [1, 2, 3, 8]. Each gap in [1, MAX_GAP], checked before
    any range is built (argparse.ArgumentTypeError: exit 2)."""
    out = set()
    try:
        for part in str(text).replace(" ", "").split(","):
            if not part:
                continue
            if "-" in part:
                a, b = part.split("-", 1)
                a, b = int(a), int(b)
                if b < a:
                    raise ValueError
                if a <= 0 or b > MAX_GAP:
                    raise argparse.ArgumentTypeError(f"invalid gaps {text!r}: frame gaps must lie in "
                                                     f"[1, {MAX_GAP}]")
                out.update(range(a, b + 1))
            else:
                v = int(part)
                if v <= 0 or v > MAX_GAP:
                    raise argparse.ArgumentTypeError(f"invalid gaps {text!r}: frame gaps must lie in "
                                                     f"[1, {MAX_GAP}]")
                out.add(v)
    except ValueError:  # int() of a non-number (or of more digits than Python converts)
        raise argparse.ArgumentTypeError(f"invalid gaps {text[:80]!r}: expected e.g. 1-5 or 1,2,3") from None
    if not out:
        raise argparse.ArgumentTypeError(f"invalid gaps {text!r}: frame gaps must be positive integers")
    return sorted(out)



def parse_frames(text: str) -> Tuple[int, int]:
    """'a-b' -> (a, b), 0 <= a <= b (a frame range; argparse.ArgumentTypeError otherwise)."""
    try:
        a, b = str(text).replace(" ", "").split("-")
        a, b = int(a), int(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid frame range {text[:80]!r}: expected a-b, e.g. 0-30") from None
    if a < 0 or b < a or b > 10_000_000:
        raise argparse.ArgumentTypeError(f"invalid frame range {text!r}: expected 0 <= a <= b <= 10000000")
    return a, b



def _bounded(kind: type, lo: float, hi: float, what: str):
    """An argparse type: a number of `kind` in [lo, hi] (finite), else exit 2 naming the range."""
    def conv(text: str):
        try:
            v = kind(text)
        except (ValueError, OverflowError):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text[:80]!r}") from None
        if not (lo <= v <= hi):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text[:80]!r}")
        return v
    return conv



def _non_negative_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return v


ENGINE_CHUNK = 16  # --chunk-size's default: pairs per task


def add_engine_arguments(parser: argparse.ArgumentParser, engine_help: str) -> None:
    """nefsac.distributed's flags, shared by the commands that run on its engine: --engine threads|ray (described
    by ``engine_help``), --address, --workers, --chunk-size."""
    parser.add_argument("--engine", choices=("threads", "ray"), default=None, help=engine_help)
    parser.add_argument("--address", default=None, help="--engine ray: the cluster (ray.init's address: 'auto', "
                        "'ray://HEAD:10001'; default: a local cluster of WORKERS CPUs)")
    parser.add_argument("--workers", type=_non_negative_int, default=0, help="--engine: threads or Ray actors (0: "
                        "all cores, or the cluster's CPUs)")
    parser.add_argument("--chunk-size", type=_positive_int, default=ENGINE_CHUNK,
                        help=f"--engine: pairs per task (default {ENGINE_CHUNK})")


def engine_flags_error(args) -> Optional[str]:
    """The message (exit 2) for engine flags that need another: --address, --workers and --chunk-size need
    --engine, --address needs --engine ray; None when they are consistent."""
    engine = getattr(args, "engine", None)
    if engine is None:
        for flag, val, default in (("--address", getattr(args, "address", None), None),
                                   ("--workers", getattr(args, "workers", 0), 0),
                                   ("--chunk-size", getattr(args, "chunk_size", ENGINE_CHUNK), ENGINE_CHUNK)):
            if val != default:
                return f"{flag} needs --engine threads|ray"
    elif args.address is not None and engine != "ray":
        return "--address needs --engine ray"
    return None


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v



def _ratio(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1], got {text!r}") from None
    if not 0.0 < v <= 1.0:
        raise argparse.ArgumentTypeError(f"the ratio-test threshold must be in (0, 1], got {text!r}")
    return v



def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v



def _threshold(text: str) -> float:
    """An inlier threshold in pixels: as RansacOptions.threshold takes it, in (0, 1e300)."""
    v = _positive_float(text)
    if not v < 1e300:
        raise argparse.ArgumentTypeError(f"expected a threshold in (0, 1e300) pixels, got {text!r}")
    return v



def _numbers(text: str) -> List[float]:
    seps = text.replace(",", " ").replace(";", " ").replace("[", " ").replace("]", " ")
    return [float(v) for v in seps.split()]



def parse_intrinsics(text: str, what: str = "--K") -> np.ndarray:
    """'fx,fy,cx,cy' (or 'f,cx,cy') or nine numbers of a row-major 3x3 matrix -> K."""
    try:
        v = _numbers(text)
    except ValueError:
        raise CLIError(f"{what}: cannot parse {text!r} as numbers (expected fx,fy,cx,cy or 9 numbers of a 3x3 "
                       f"matrix)") from None
    if len(v) == 3:
        v = [v[0], v[0], v[1], v[2]]
    if len(v) == 4:
        fx, fy, cx, cy = v
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    elif len(v) == 9:
        K = np.array(v, dtype=np.float64).reshape(3, 3)
    else:
        raise CLIError(f"{what}: expected 4 numbers (fx,fy,cx,cy) or 9 (a 3x3 matrix), got {len(v)} in {text!r}")
    _check_K(K, what)
    return K



def _check_K(K: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(K)):
        raise CLIError(f"{what}: the camera matrix has non-finite values")
    if not abs(K[2, 2]) > 1e-12 * float(np.abs(K).max()) or not np.linalg.cond(K) <= 1e12:  # scale-free
        raise CLIError(f"{what}: the camera matrix is singular")
    if K[2, 2] < 0:
        raise CLIError(f"{what}: K[2, 2] must be positive (1 for a camera matrix), got {K[2, 2]:g}")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CLIError(f"{what}: focal lengths must be positive, got fx={K[0, 0]:g}, fy={K[1, 1]:g}")
    if abs(K[2, 2] - 1.0) > 1e-9:
        K /= K[2, 2]



def read_calibration(path: str, what: str = "--calib", camera: int = 0) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """K (and distortion when the file has it) from a KITTI calib.txt (P0 line), a 3x3 text matrix, or a
    Strecha ``.camera`` file."""
    p = _existing_file(path, f"{what} file")
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise CLIError(f"{what}: cannot read {path}: {e}") from None
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    try:
        if any(":" in ln for ln in lines):                                  # KITTI "P0: ..." (labelled)
            from ..data.kitti import read_calib  # noqa: PLC0415
            K, _ = read_calib(p, camera)
            dist = None
        else:
            rows = [_numbers(ln) for ln in lines]
            flat = [v for r in rows for v in r]
            if len(rows) >= 1 and all(len(r) == 12 for r in rows):          # KITTI without labels
                K = np.array(rows[camera], dtype=np.float64).reshape(3, 4)[:, :3]
                dist = None
            elif len(flat) == 9:                                             # 3x3 matrix
                K = np.array(flat, dtype=np.float64).reshape(3, 3)
                dist = None
            elif len(flat) >= 24 or p.suffix == ".camera":                   # Strecha .camera
                from ..data.strecha import read_camera  # noqa: PLC0415
                cam = read_camera(p)
                K = cam.K.copy()
                dist = cam.dist.copy() if np.any(cam.dist) else None
            elif len(flat) == 4:
                fx, fy, cx, cy = flat
                K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
                dist = None
            else:
                raise ValueError(f"{len(flat)} numbers: not a KITTI calib.txt (12 numbers a line), a 3x3 matrix "
                                 f"(9) or a Strecha .camera file (26)")
    except (ValueError, OverflowError) as e:
        msg = str(e)
        raise CLIError(f"{what}: cannot read a camera matrix from {path}: {msg}" if str(path) not in msg
                       else f"{what}: {msg}") from None
    _check_K(K, what)
    return K, dist

