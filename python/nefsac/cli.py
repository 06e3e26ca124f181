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
import dataclasses
import errno
import functools
import inspect
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

__all__ = ["main", "CLIError", "parse_gaps", "parse_intrinsics", "read_calibration", "parse_methods"]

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


# ------------------------------------------------------------------------------------------------ helpers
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


def _exists(p: Path) -> bool:
    """Path.exists that says False for a name the file system cannot take (too long, a NUL byte)."""
    try:
        return p.exists()
    except (OSError, ValueError):
        return False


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
            from .data.kitti import read_calib  # noqa: PLC0415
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
                from .data.strecha import read_camera  # noqa: PLC0415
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


def _auto_value(text: str) -> Any:
    low = text.strip().lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if low in ("none", "null"):
        return None
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


# ------------------------------------------------------------------------------------------------ pairs
def _matcher_settings(args) -> Dict[str, Any]:
    return dict(max_features=int(args.max_features), ratio=float(args.ratio), rootsift=bool(args.rootsift),
                mutual=bool(args.mutual), scale=float(args.scale))


def _match_task(task: Dict[str, Any]) -> Dict[str, Any]:
    """SIFT-match one pair (in a worker process): reads the cache or computes and stores."""
    import cv2  # noqa: PLC0415
    cv2.setNumThreads(1)
    from .data.cache import MatchCache, file_hash  # noqa: PLC0415
    from .data.matching import SIFT_VERSION, load_gray, match_sift  # noqa: PLC0415
    s = task["settings"]
    t0 = time.perf_counter()
    mc = MatchCache(task["cache"]) if task["cache"] else None
    im1, im2 = task["image1"], task["image2"]
    for im in (im1, im2):
        if not im or not os.path.exists(im):
            raise FileNotFoundError(f"image file not found: {im}")
    kw = dict(max_features=s["max_features"], ratio=s["ratio"], rootsift=s["rootsift"], mutual=s["mutual"])
    if s["scale"] == 1.0:
        hits = mc.hits if mc is not None else 0
        m = match_sift(im1, im2, cache=mc, **kw)
        hit = mc is not None and mc.hits > hits
        out = dict(x1=m.x1, x2=m.x2, ratio=m.ratio)
    else:
        def compute():
            sc = s["scale"]
            a = cv2.resize(load_gray(im1), None, fx=sc, fy=sc, interpolation=cv2.INTER_AREA)
            b = cv2.resize(load_gray(im2), None, fx=sc, fy=sc, interpolation=cv2.INTER_AREA)
            m = match_sift(a, b, cache=None, **kw)
            return dict(x1=m.x1, x2=m.x2, ratio=m.ratio, nk=np.array([m.n_keypoints1, m.n_keypoints2]))
        if mc is None:
            out, hit = compute(), False
        else:
            key = mc.make_key(h1=file_hash(im1), h2=file_hash(im2), scale=s["scale"], resize="INTER_AREA",
                              version=SIFT_VERSION, opencv=cv2.__version__, **kw)
            hits = mc.hits
            out = mc.get_or_compute(key, compute, required=("x1", "x2", "ratio"))
            hit = mc.hits > hits
    return dict(index=task["index"], x1=np.asarray(out["x1"], np.float64).reshape(-1, 2),
                x2=np.asarray(out["x2"], np.float64).reshape(-1, 2),
                ratio=np.asarray(out["ratio"], np.float64).reshape(-1), hit=bool(hit),
                seconds=time.perf_counter() - t0)


def _scaled_K(K: np.ndarray, s: float) -> np.ndarray:
    """Intrinsics of the image resized by ``s`` (cv2.resize pixel-centre convention: x' = s (x + 0.5) - 0.5)."""
    A = np.array([[s, 0.0, 0.5 * s - 0.5], [0.0, s, 0.5 * s - 0.5], [0.0, 0.0, 1.0]])
    return A @ np.asarray(K, np.float64)


def _load_dataset_pairs(args) -> list:
    """The loader's Pair records for the ``pairs`` arguments (errors as CLIError naming the path)."""
    from . import data  # noqa: PLC0415
    root = Path(args.root)
    if not _exists(root):
        raise CLIError(f"--root not found: {root}")
    ds = args.dataset
    gaps = args.gaps if args.gaps is not None else [1]
    try:
        if ds in ("kitti", "malaga"):
            seq = args.sequence
            if seq is None and (root / "sequences").is_dir():
                seqs = sorted(p.name for p in (root / "sequences").iterdir() if p.is_dir())
                if len(seqs) != 1:
                    raise CLIError(f"{root}/sequences holds {len(seqs)} sequences ({', '.join(seqs[:8])}); "
                                   f"choose one with --sequence")
                seq = seqs[0]
            if ds == "kitti":
                pairs = list(data.kitti.load_kitti_pairs(root, seq, gaps=gaps, stride=args.stride))
            else:
                pairs = list(data.malaga.load_malaga_pairs(root, seq, gaps=gaps, stride=args.stride))
        elif ds == "strecha":
            scenes = [root] if (root / "gt_dense_cameras").is_dir() else data.strecha.list_scenes(root)
            if args.sequence:
                want = set(args.sequence.split(","))
                scenes = [s for s in scenes if s.name in want]
            if not scenes:
                raise CLIError(f"--root {root}: no Strecha scene (a folder with gt_dense_cameras/)"
                               + (f" named {args.sequence}" if args.sequence else ""))
            pairs = [p for s in scenes for p in data.strecha.load_strecha_pairs(s, gaps=gaps)][::args.stride]
        elif ds == "tum":
            pairs = list(data.tum.load_tum_pairs(root, gaps=gaps))[::args.stride]
        elif ds == "scannet":
            if root.is_file():
                pairs_file, image_root = root, Path(args.image_root) if args.image_root else root.parent
            else:
                if not args.pairs_file:
                    raise CLIError("--dataset scannet: give the SuperGlue pair list as --root FILE or --pairs-file")
                pairs_file = _existing_file(args.pairs_file, "--pairs-file")
                image_root = Path(args.image_root) if args.image_root else root
            pairs = list(data.scannet.load_superglue_pairs(pairs_file, image_root))[::args.stride]
        elif ds == "phototourism":
            scenes = data.phototourism.list_scenes(root)
            if args.sequence:
                want = set(args.sequence.split(","))
                scenes = [s for s in scenes if s.name in want]
            if not scenes:
                raise CLIError(f"--root {root}: no PhotoTourism scene (a folder with "
                               f"{', '.join(data.phototourism.REQUIRED_FILES)})")
            pairs = [p for s in scenes for p in data.phototourism.load_phototourism_pairs(s)][::args.stride]
        else:  # pragma: no cover - argparse choices
            raise CLIError(f"unknown dataset {ds!r}")
    except CLIError:
        raise
    except (FileNotFoundError, OSError, KeyError, ValueError) as e:
        msg = str(e).strip("'\"")
        raise CLIError(f"--dataset {ds} --root {root}: {msg}") from None
    if args.max_pairs is not None:
        pairs = pairs[: args.max_pairs]
    if not pairs:
        raise CLIError(f"--dataset {ds} --root {root}: no pairs (check --sequence / --gaps / --stride)")
    return pairs


def cmd_pairs(args) -> int:
    from .data.cache import default_cache_dir  # noqa: PLC0415
    from .data.matching import undistort_points  # noqa: PLC0415
    from .eval.sets import PairRecord, save_pair_set  # noqa: PLC0415

    out = Path(args.out)
    if out.exists() and out.is_dir() and out.suffix.lower() == ".npz":
        raise CLIError(f"--out {out} is a folder")
    if not out.parent.exists():
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise CLIError(f"--out: cannot create {out.parent}: {e}") from None
    t_start = time.perf_counter()
    pairs = _load_dataset_pairs(args)
    settings = _matcher_settings(args)
    cache_dir = None if args.no_cache else str(Path(args.cache) if args.cache else default_cache_dir())
    shipped = [p for p in pairs if p.x1 is not None]
    tasks = []
    for k, p in enumerate(pairs):
        if p.x1 is not None:
            continue
        for im in (p.image1, p.image2):
            if not im or not os.path.exists(im):
                raise CLIError(f"pair {p.name}: image file not found: {im or '(no image in the dataset)'}")
        tasks.append(dict(index=k, image1=p.image1, image2=p.image2, settings=settings, cache=cache_dir))

    results: Dict[int, Dict[str, Any]] = {}
    hits = 0
    show = not args.no_progress
    if tasks:
        bar = _progress(total=len(tasks), desc=f"matching {args.dataset}", enabled=show)
        try:
            if args.jobs <= 1 or len(tasks) == 1:
                for t in tasks:
                    r = _match_task(t)
                    results[r["index"]] = r
                    hits += r["hit"]
                    bar.update()
            else:
                from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: PLC0415
                import multiprocessing as mp  # noqa: PLC0415
                ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
                with ProcessPoolExecutor(max_workers=min(args.jobs, len(tasks)), mp_context=ctx) as ex:
                    futs = [ex.submit(_match_task, t) for t in tasks]
                    try:
                        for f in as_completed(futs):
                            r = f.result()
                            results[r["index"]] = r
                            hits += r["hit"]
                            bar.update()
                    except BaseException:
                        for f in futs:
                            f.cancel()
                        raise
        except (FileNotFoundError, OSError) as e:
            raise CLIError(str(e)) from None
        finally:
            bar.close()

    records, dropped = [], []
    ratio_thr = float(args.ratio)
    for k, p in enumerate(pairs):
        K1, K2 = np.asarray(p.K1, np.float64), np.asarray(p.K2, np.float64)
        s1, s2 = tuple(int(v) for v in p.image_size1), tuple(int(v) for v in p.image_size2)
        if p.x1 is not None:        # correspondences shipped with the dataset (PhotoTourism h5)
            x1, x2 = np.asarray(p.x1, np.float64), np.asarray(p.x2, np.float64)
            q = None if p.quality is None else np.asarray(p.quality, np.float64)
            if q is not None:        # the ratio test on the shipped ratios
                keep = (1.0 - q) < ratio_thr
                x1, x2, q = x1[keep], x2[keep], q[keep]
                order = np.argsort(-q, kind="stable")
                x1, x2, q = x1[order], x2[order], q[order]
        else:
            r = results[k]
            x1, x2, q = r["x1"], r["x2"], 1.0 - r["ratio"]
            sc = settings["scale"]
            if sc != 1.0:
                K1, K2 = _scaled_K(K1, sc), _scaled_K(K2, sc)
                s1 = (int(round(s1[0] * sc)), int(round(s1[1] * sc)))
                s2 = (int(round(s2[0] * sc)), int(round(s2[1] * sc)))
            if p.dist1 is not None:
                x1 = undistort_points(x1, K1, p.dist1)
            if p.dist2 is not None:
                x2 = undistort_points(x2, K2, p.dist2)
        if len(x1) < args.min_matches:
            dropped.append(dict(name=p.name, matches=int(len(x1))))
            continue
        records.append(PairRecord(
            name=p.name, x1=np.ascontiguousarray(x1), x2=np.ascontiguousarray(x2), quality=q, K1=K1, K2=K2,
            image_size1=s1, image_size2=s2, R=np.asarray(p.R, np.float64), t=np.asarray(p.t, np.float64),
            gap=int(p.meta.get("gap", 0) or 0), dataset=p.dataset or args.dataset, image1=p.image1 or "",
            image2=p.image2 or "",
            meta={k2: v for k2, v in p.meta.items() if isinstance(v, (int, float, str, bool))}))
    if not records:
        raise CLIError(f"no pair kept: all {len(pairs)} pairs have fewer than --min-matches {args.min_matches} "
                       f"correspondences", code=1)
    import cv2  # noqa: PLC0415
    from . import __version__  # noqa: PLC0415
    meta = dict(dataset=args.dataset, root=str(Path(args.root).resolve()), sequence=args.sequence,
                gaps=args.gaps, stride=args.stride, max_pairs=args.max_pairs, min_matches=args.min_matches,
                matcher=dict(settings, kind="sift" if tasks else "shipped"), cache=cache_dir,
                created=time.strftime("%Y-%m-%d %H:%M:%S"), nefsac=__version__, opencv=cv2.__version__,
                command="nefsac " + " ".join(args._argv), dropped=dropped)
    try:
        path = save_pair_set(out, records, meta)
    except OSError as e:
        raise CLIError(f"--out: cannot write {out}: {e}") from None
    counts = np.array([r.n for r in records])
    gaps = sorted({r.gap for r in records if r.gap})
    summary = dict(out=str(path), pairs=len(records), dropped=len(dropped), shipped=len(shipped),
                   matched=len(tasks), cache_hits=int(hits), cache_misses=len(tasks) - int(hits),
                   median_matches=float(np.median(counts)), min_matches=int(counts.min()),
                   max_matches=int(counts.max()), gaps=gaps, seconds=time.perf_counter() - t_start)
    if args.json:
        print(_dump_json(summary))
    else:
        print(f"wrote {path}: {len(records)} pairs ({len(dropped)} dropped with < {args.min_matches} matches), "
              f"matches median {summary['median_matches']:.0f} [{summary['min_matches']}, "
              f"{summary['max_matches']}]" + (f", gaps {gaps[0]}-{gaps[-1]}" if gaps else ""))
        if tasks:
            print(f"SIFT: {len(tasks)} pairs, cache {hits} hit / {len(tasks) - hits} computed"
                  + (f" in {cache_dir}" if cache_dir else " (no cache)")
                  + f"; {summary['seconds']:.1f} s")
    return 0


# ------------------------------------------------------------------------------------------------ methods
@dataclasses.dataclass
class Method:
    """An estimator configuration of ``nefsac eval``."""
    label: str
    kind: str                     # "nefsac" or "peer"
    base: str                     # "nefsac" or the peer's name
    params: Dict[str, Any]
    options: Any = None           # RansacOptions for nefsac
    fn: Optional[Callable] = None  # the peer function

    def run(self, rec, problem: str, threshold: float) -> Dict[str, Any]:
        return _run_method(self, rec, problem, threshold)


def _split_method_tokens(texts: Sequence[str]) -> List[str]:
    """Comma-separated method specs; a ``key=value`` token without a method name continues the previous spec
    (so ``nefsac:score=magsac++,sampler=uniform`` is one configuration)."""
    specs: List[str] = []
    for text in texts:
        for tok in str(text).split(","):
            tok = tok.strip()
            if not tok:
                continue
            head = tok.split("=", 1)[0]
            if "=" in tok and ":" not in head and "@" not in head and specs and ":" in specs[-1]:
                specs[-1] += "," + tok
            else:
                specs.append(tok)
    return specs


_OPTIONAL_TYPES = {"filter_cascade": float}  # options whose default is None: None or a value of this type


def _option_types() -> Dict[str, type]:
    from .options import RansacOptions  # noqa: PLC0415
    return {f.name: _OPTIONAL_TYPES.get(f.name, type(f.default)) for f in dataclasses.fields(RansacOptions)}


def _convert_option(spec: str, key: str, text: str, types: Dict[str, type]) -> Any:
    if key not in types:
        raise CLIError(f"method {spec!r}: unknown nefsac option {key!r}; valid options: {', '.join(sorted(types))}")
    ty = types[key]
    low = text.strip().lower()
    if key == "filter":
        return None if low in ("", "none", "null", "off") else text
    if key in _OPTIONAL_TYPES and low in ("", "none", "null"):
        return None
    if key == "filter_prior" and low not in ("1", "true", "yes", "on", "0", "false", "no", "off"):
        return None if low in ("", "none", "null") else text  # a prior's name or path
    if ty is bool:
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise CLIError(f"method {spec!r}: option {key} expects true/false, got {text!r}")
    if ty is int:
        try:
            v = int(text)  # exact for any size (float() would round 2**63 + 1)
        except ValueError:
            try:
                f = float(text)
                if not f.is_integer():
                    raise ValueError
                v = int(f)  # '1e4'; inf and nan raise OverflowError / ValueError
            except (ValueError, OverflowError):
                raise CLIError(f"method {spec!r}: option {key} expects an integer, got {text!r}") from None
        return v
    if ty is float:
        try:
            return float(text)
        except ValueError:
            raise CLIError(f"method {spec!r}: option {key} expects a number, got {text!r}") from None
    return text


def _parse_kv(spec: str, text: str) -> List[Tuple[str, str]]:
    out = []
    for kv in text.split(","):
        kv = kv.strip()
        if not kv:
            continue
        if "=" not in kv:
            raise CLIError(f"method {spec!r}: expected key=value, got {kv!r}")
        k, v = kv.split("=", 1)
        out.append((k.strip(), v.strip()))
    return out


_F_ALIASES = {"poselib": "poselib-F", "pycolmap": "pycolmap-F", "pymagsac": "pymagsac-F",
              "opencv-RANSAC": "opencv-FM_RANSAC"}
_MODULES = {"opencv": ("cv2", "opencv-python-headless"), "poselib": ("poselib", "poselib"),
            "pycolmap": ("pycolmap", "pycolmap"), "pymagsac": ("pymagsac", "pymagsac")}


def _peer_function(name: str, problem: str) -> Tuple[Callable, Callable]:
    """(callable, function whose signature lists the accepted keywords) of a peer name."""
    from .eval import peers  # noqa: PLC0415
    table = peers.ESSENTIAL_PEERS if problem == "E" else peers.FUNDAMENTAL_PEERS
    if problem == "F" and name not in table and name in _F_ALIASES:
        name = _F_ALIASES[name]
    if name.startswith("opencv-"):
        meth = name[len("opencv-"):]
        cv = peers._CV_E if problem == "E" else peers._CV_F
        if meth in cv:
            base = peers.opencv_essential if problem == "E" else peers.opencv_fundamental
            return functools.partial(base, method=meth), base
    if name in table:
        return table[name], table[name]
    known = sorted(set(table) | {f"opencv-{m}" for m in (peers._CV_E if problem == "E" else peers._CV_F)})
    raise CLIError(f"unknown method {name!r} for --problem {problem}; known: nefsac[@NAME][:key=value,...], "
                   f"{', '.join(known)}")


def parse_methods(texts: Sequence[str], problem: str = "E", load_filters: bool = True) -> List[Method]:
    """Method specs -> :class:`Method` list (CLIError with the bad spec named)."""
    from .options import RansacOptions  # noqa: PLC0415
    import importlib  # noqa: PLC0415
    types = _option_types()
    out: List[Method] = []
    for spec in _split_method_tokens(texts):
        head, _, opts = spec.partition(":")
        base, _, label = head.partition("@")
        base = base.strip()
        if "@" in head and not label.strip():
            raise CLIError(f"method {spec!r}: empty name after '@'")
        pairs_kv = _parse_kv(spec, opts)
        if base == "nefsac":
            params = {k: _convert_option(spec, k, v, types) for k, v in pairs_kv}
            try:
                ro = RansacOptions(**params)
            except ValueError as e:
                raise CLIError(f"method {spec!r}: {e}") from None
            if load_filters and ro.filter is not None:
                from .filter import SampleFilter  # noqa: PLC0415
                try:
                    ro = ro.replace(filter=SampleFilter.load(ro.filter, problem=problem))
                except (OSError, ValueError) as e:
                    raise CLIError(f"method {spec!r}: filter={params['filter']}: {e}") from None
            out.append(Method(label=label.strip() or spec, kind="nefsac", base="nefsac", params=params, options=ro))
        else:
            fn, sig_fn = _peer_function(base, problem)
            mod, pkg = _MODULES.get(base.split("-")[0], (None, None))
            if mod is not None:
                try:
                    importlib.import_module(mod)
                except ImportError:
                    raise CLIError(f"method {base!r} needs the Python package {pkg} (pip install {pkg})") from None
            accepted = [p for p in inspect.signature(sig_fn).parameters.values()
                        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
                        and p.name not in ("x1", "x2", "K1", "K2", "method", "image_size1", "image_size2")]
            names = {p.name for p in accepted}
            params = {}
            for k, v in pairs_kv:
                if k not in names:
                    raise CLIError(f"method {spec!r}: unknown option {k!r} of {base}; valid: "
                                   f"{', '.join(sorted(names))}")
                params[k] = _auto_value(v)
            out.append(Method(label=label.strip() or spec, kind="peer", base=base, params=params, fn=fn))
    if not out:
        raise CLIError("--methods: no method given")
    seen = set()
    for m in out:
        if m.label in seen:
            raise CLIError(f"--methods: {m.label!r} appears twice (name one with nefsac@NAME:...)")
        seen.add(m.label)
    return out


def _run_method(m: Method, rec, problem: str, threshold: float) -> Dict[str, Any]:
    """Run one method on one pair -> per-pair record (errors in degrees, inf on failure)."""
    from .eval.metrics import rotation_error_deg, translation_error_deg  # noqa: PLC0415
    R = t = None
    models = iterations = None
    inliers = 0
    error = None
    if m.kind == "nefsac":
        import nefsac  # noqa: PLC0415
        opts = m.options if "threshold" in m.params else m.options.replace(threshold=threshold)
        c0, t0 = time.process_time(), time.perf_counter()
        try:
            if problem == "E":
                r = nefsac.estimate_essential(rec.x1, rec.x2, rec.K1, rec.K2, options=opts, quality=rec.quality)
                if r.success:
                    R, t = r.R, r.t
            else:
                r = nefsac.estimate_fundamental(rec.x1, rec.x2, options=opts, quality=rec.quality,
                                                image_size1=rec.image_size1, image_size2=rec.image_size2)
                if r.success:  # nefsac's own pose from F (native cheirality, no OpenCV)
                    R, t, *_ = r.relative_pose(rec.K1, rec.K2)
            seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
            models = int(r.stats.get("models_evaluated", 0))
            iterations = int(r.stats.get("iterations", 0))
            inliers = int(r.num_inliers)
            if not r.success:
                error = r.reason
        except ValueError as e:
            seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
            error = str(e)
    else:
        kw = dict(m.params)
        kw.setdefault("threshold", threshold)
        c0, t0 = time.process_time(), time.perf_counter()
        try:
            res = m.fn(rec.x1, rec.x2, rec.K1, rec.K2, image_size1=rec.image_size1, image_size2=rec.image_size2,
                       **kw)
            seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
            R, t = res.R, res.t
            models, iterations = res.models, res.iterations
            inliers = int(np.count_nonzero(res.inliers))
            error = res.error
            if not res.ok:
                R = t = None
        except Exception as e:  # noqa: BLE001 - a peer crashing on one pair is a failure of that pair
            seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
            error = f"{type(e).__name__}: {e}"
    if R is None or t is None:
        R_err = t_err = float("inf")
    else:
        R_err, t_err = rotation_error_deg(R, rec.R), translation_error_deg(t, rec.t)
    return dict(name=rec.name, gap=int(rec.gap), n=int(rec.n), R_err=R_err, t_err=t_err, seconds=float(seconds),
                wall_seconds=float(seconds), cpu_seconds=float(cpu), models=models, iterations=iterations,
                inliers=inliers, error=error)


# ------------------------------------------------------------------------------------------------ eval
def _default_methods(problem: str) -> List[str]:
    from .eval.peers import available_peers  # noqa: PLC0415
    return ["nefsac"] + available_peers(problem)


def _environment() -> Dict[str, Any]:
    env = dict(python=platform.python_version(), machine=platform.machine(), cpus=os.cpu_count())
    try:
        with open("/proc/cpuinfo") as f:
            for ln in f:
                if ln.startswith("model name"):
                    env["cpu"] = ln.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import importlib  # noqa: PLC0415
    for mod, key in (("nefsac", "nefsac"), ("cv2", "opencv"), ("poselib", "poselib"), ("pycolmap", "pycolmap"),
                     ("pymagsac", "pymagsac")):
        try:
            v = getattr(importlib.import_module(mod), "__version__", None)
            if v:
                env[key] = str(v)
        except ImportError:
            pass
    return env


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
    from .eval.sets import load_pair_set, load_pair_set_meta  # noqa: PLC0415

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
    methods = parse_methods(args.methods or _default_methods(problem), problem)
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
    from .eval.metrics import summarize  # noqa: PLC0415
    from .eval.report import gap_table, plot_gap_cdfs, write_report  # noqa: PLC0415
    out = Path(args.out)
    title = args.title or ("nefsac eval: " + ", ".join(Path(s["path"]).stem for s in set_info) + f" ({problem})")
    env = env or _environment()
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
        from .eval.report import summary_table  # noqa: PLC0415
        print(summary_table(results), end="")
        print(f"wrote {report}, {len(pngs) + len(gap_pngs)} plots and {out / 'results.json'} ({wall:.1f} s)")
    return 0


# ------------------------------------------------------------------------------------------------ pose
def _camera(args, which: int) -> Tuple[Optional[np.ndarray], Optional[np.ndarray]]:
    k_text = args.K if which == 1 else args.K2
    calib = args.calib if which == 1 else args.calib2
    flag_k, flag_c = ("--K", "--calib") if which == 1 else ("--K2", "--calib2")
    if k_text is not None and calib is not None:
        raise CLIError(f"give either {flag_k} or {flag_c}, not both")
    if k_text is not None:
        return parse_intrinsics(k_text, flag_k), None
    if calib is not None:
        return read_calibration(calib, flag_c)
    return None, None


def _draw_matches(img1: str, img2: str, x1, x2, inliers, out: str, max_draw: int, outliers: bool,
                  title: str) -> Path:
    import cv2  # noqa: PLC0415
    a = cv2.imread(img1, cv2.IMREAD_COLOR)
    b = cv2.imread(img2, cv2.IMREAD_COLOR)
    h = max(a.shape[0], b.shape[0])
    pad = lambda im: cv2.copyMakeBorder(im, 0, h - im.shape[0], 0, 0, cv2.BORDER_CONSTANT, value=(0, 0, 0))  # noqa
    canvas = np.hstack([pad(a), pad(b)])
    off = np.array([a.shape[1], 0.0])
    rng = np.random.default_rng(0)
    inl = np.flatnonzero(inliers)
    if outliers:
        out_idx = np.flatnonzero(~inliers)
        if len(out_idx) > max_draw:
            out_idx = rng.choice(out_idx, max_draw, replace=False)
        for i in out_idx:
            p, q = tuple(np.round(x1[i]).astype(int)), tuple(np.round(x2[i] + off).astype(int))
            cv2.line(canvas, p, q, (0, 0, 230), 1, cv2.LINE_AA)
    if len(inl) > max_draw:
        inl = rng.choice(inl, max_draw, replace=False)
    for i in inl:
        colour = tuple(int(c) for c in rng.integers(60, 256, 3))
        p, q = tuple(np.round(x1[i]).astype(int)), tuple(np.round(x2[i] + off).astype(int))
        cv2.line(canvas, p, q, colour, 1, cv2.LINE_AA)
        cv2.circle(canvas, p, 3, colour, 1, cv2.LINE_AA)
        cv2.circle(canvas, q, 3, colour, 1, cv2.LINE_AA)
    scale = max(0.5, canvas.shape[1] / 2400.0)
    for col, th in (((0, 0, 0), 4), ((255, 255, 255), 1)):
        cv2.putText(canvas, title, (10, int(30 * scale)), cv2.FONT_HERSHEY_SIMPLEX, 0.8 * scale, col,
                    max(1, int(th * scale)), cv2.LINE_AA)
    outp = Path(out)
    if outp.parent and not outp.parent.exists():
        outp.parent.mkdir(parents=True, exist_ok=True)
    try:
        ok = cv2.imwrite(str(outp), canvas)
    except cv2.error as e:
        raise CLIError(f"--show: cannot write {out}: {str(e).strip().splitlines()[-1]}") from None
    if not ok:
        raise CLIError(f"--show: cannot write {out} (unsupported extension or folder not writable)")
    return outp


def _option_json(v: Any) -> Any:
    """An option's value for JSON: a loaded model (SampleFilter, CorrespondencePrior) as its file's path."""
    if hasattr(v, "_native"):
        return str(getattr(v, "path", None) or type(v).__name__)
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    return v


def cmd_pose(args) -> int:
    import nefsac  # noqa: PLC0415
    from .data.matching import match_sift, undistort_points  # noqa: PLC0415
    from .options import RansacOptions  # noqa: PLC0415

    problem = args.problem.upper()
    img1 = _existing_file(args.image1, "image")
    img2 = _existing_file(args.image2, "image")
    K1, d1 = _camera(args, 1)
    K2, d2 = _camera(args, 2)
    if K2 is None:
        K2, d2 = K1, d1
    if problem == "E" and K1 is None:
        raise CLIError("--problem E needs the intrinsics: --K fx,fy,cx,cy, --K '9 numbers' or --calib FILE "
                       "(or use --problem F)")
    overrides: Dict[str, Any] = {"threshold": args.threshold}
    types = _option_types()
    for kv in args.option or []:
        for k, v in _parse_kv(f"--option {kv}", kv):
            overrides[k] = _convert_option(f"--option {kv}", k, v, types)
    if args.filter is not None:
        overrides["filter"] = args.filter
    try:
        opts = RansacOptions(**overrides)
    except ValueError as e:
        raise CLIError(f"--option: {e}") from None
    if opts.filter is not None:
        from .filter import SampleFilter  # noqa: PLC0415
        try:
            opts = opts.replace(filter=SampleFilter.load(opts.filter, problem=problem))
        except (OSError, ValueError) as e:
            raise CLIError(f"--filter {args.filter}: {e}") from None

    t0 = time.perf_counter()
    try:
        m = match_sift(img1, img2, max_features=args.max_features, ratio=args.ratio, rootsift=args.rootsift,
                       mutual=args.mutual, cache=args.cache if args.cache else None)
    except OSError as e:
        raise CLIError(str(e)) from None
    match_ms = 1e3 * (time.perf_counter() - t0)
    x1, x2, q = m.x1, m.x2, m.quality
    if d1 is not None:
        x1 = undistort_points(x1, K1, d1)
    if d2 is not None:
        x2 = undistort_points(x2, K2, d2)
    need = 5 if problem == "E" else 7
    if len(x1) < need:
        raise CLIError(f"only {len(x1)} SIFT matches between {img1} and {img2} (need at least {need})", code=1)
    t0 = time.perf_counter()
    try:
        if problem == "E":
            r = nefsac.estimate_essential(x1, x2, K1, K2, options=opts, quality=q)
        else:
            from .data import image_size  # noqa: PLC0415
            r = nefsac.estimate_fundamental(x1, x2, options=opts, quality=q, image_size1=image_size(img1),
                                            image_size2=image_size(img2))
    except ValueError as e:
        raise CLIError(str(e)) from None
    est_ms = 1e3 * (time.perf_counter() - t0)
    R = t = None
    if r.success:
        if problem == "E":
            R, t = r.R, r.t
        elif K1 is not None:  # nefsac's own pose from F (native cheirality, no OpenCV)
            try:
                R, t, *_ = r.relative_pose(K1, K2)
            except ValueError as e:  # e.g. no inlier in front of both cameras: F is reported, no pose
                sys.stderr.write(f"nefsac pose: warning: no pose from F: {e}\n")
    shown = None
    if args.show and r.success:
        shown = _draw_matches(str(img1), str(img2), m.x1, m.x2, r.inliers, args.show, args.max_draw,
                              args.show_outliers, f"{r.num_inliers}/{len(x1)} inliers ({problem}, nefsac)")
    rot_deg = None
    if R is not None:
        rot_deg = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
    payload = dict(image1=str(img1), image2=str(img2), problem=problem, success=r.success, reason=r.reason,
                   matches=len(x1), keypoints=[m.n_keypoints1, m.n_keypoints2], inliers=int(r.num_inliers),
                   R=R, t=t, rotation_deg=rot_deg, K1=K1, K2=K2,
                   E=r.E if problem == "E" else None, F=r.F,
                   timings_ms=dict(matching=match_ms, estimation=est_ms,
                                   estimator_internal=1e3 * r.stats.get("seconds_total", 0.0)),
                   stats=r.stats, options={k: _option_json(v) for k, v in opts.to_dict().items()},
                   show=str(shown) if shown else None)
    if args.json:
        print(_dump_json(payload))
    else:
        fmt = lambda M: "\n".join("  [" + "  ".join(f"{v: .6f}" for v in row) + "]" for row in np.atleast_2d(M))  # noqa
        print(f"images: {img1}  {img2}")
        print(f"matches: {len(x1)} (SIFT {m.n_keypoints1}/{m.n_keypoints2} keypoints, ratio {args.ratio:g}) "
              f"in {match_ms:.1f} ms")
        print(f"estimation ({problem}): {'ok' if r.success else 'FAILED'} ({r.reason}), "
              f"{r.num_inliers}/{len(x1)} inliers ({100.0 * r.num_inliers / max(1, len(x1)):.1f} %) "
              f"in {est_ms:.2f} ms")
        if problem == "F" and r.success:
            print("F =\n" + fmt(r.F))
        if R is not None:
            print("R =\n" + fmt(R))
            print("t = " + "[" + "  ".join(f"{v: .6f}" for v in t) + "]  (unit norm, x2 = R x1 + t)")
            print(f"rotation angle: {rot_deg:.3f} deg")
        st = r.stats
        keys = ("iterations", "models_evaluated", "samples_scored", "samples_network", "lo_runs", "sprt_rejections",
                "sampler", "inlier_ratio", "refine_threshold")
        print("stats: " + ", ".join(f"{k}={st[k]:.3f}" if isinstance(st.get(k), float) else f"{k}={st.get(k)}"
                                    for k in keys if k in st))
        stages = [(k[len('seconds_'):], 1e3 * v) for k, v in st.items() if k.startswith("seconds_") and v]
        if stages:
            print("time (ms): " + ", ".join(f"{k} {v:.2f}" for k, v in stages))
        if shown:
            print(f"wrote {shown}")
    if not r.success:
        if not args.json:
            sys.stderr.write(f"nefsac pose: error: no model found ({r.reason})\n")
        return 1
    return 0


# ------------------------------------------------------------------------------------------------ train
def _import_train():
    from .train import cli as train_cli  # noqa: PLC0415
    return train_cli.add_arguments, train_cli.run


# ------------------------------------------------------------------------------------------------ parser
def build_parser(with_train: bool = False) -> Tuple[argparse.ArgumentParser, Optional[str]]:
    """The argument parser; ``with_train`` imports the training CLI (its arguments) and returns the reason
    when it cannot be imported."""
    from . import __version__  # noqa: PLC0415
    ap = _Parser(prog="nefsac", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"nefsac {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="{pairs,eval,pose,train}")

    # pairs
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

    # eval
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
    e.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_eval)

    # pose
    q = sub.add_parser("pose", help="relative pose (or F) of two images", formatter_class=_Formatter,
                       description="SIFT-match two images and estimate E (5-point, needs intrinsics) or F "
                       "(7-point); prints R, t (or F), the inliers and timings. Intrinsics: --K fx,fy,cx,cy, "
                       "--K with 9 numbers (a row-major 3x3 matrix), or --calib FILE (a KITTI calib.txt, a 3x3 "
                       "text matrix or a Strecha .camera file). The second camera defaults to the first.")
    q.add_argument("image1", metavar="IMG1")
    q.add_argument("image2", metavar="IMG2")
    q.add_argument("--K", default=None, help="intrinsics of camera 1: fx,fy,cx,cy or 9 numbers")
    q.add_argument("--K2", default=None, help="intrinsics of camera 2 (default: --K)")
    q.add_argument("--calib", default=None, help="calibration file of camera 1")
    q.add_argument("--calib2", default=None, help="calibration file of camera 2")
    q.add_argument("--problem", default="E", type=str.upper, choices=("E", "F"))
    q.add_argument("--filter", default=None, help="NeFSAC sample filter: a model name (driving, photo, ...) or "
                   "a model file")
    q.add_argument("--threshold", type=_threshold, default=1.0, help="inlier threshold (pixels)")
    q.add_argument("--option", "-o", action="append", default=None, metavar="KEY=VALUE",
                   help="any RansacOptions field, e.g. -o score=magsac++ (repeatable)")
    q.add_argument("--ratio", type=_ratio, default=0.8, help="Lowe ratio-test threshold")
    q.add_argument("--max-features", type=_bounded(int, 1, MAX_FEATURES, f"an integer in [1, {MAX_FEATURES}]"), default=8000,
                   help="SIFT keypoints per image")
    q.add_argument("--rootsift", action=argparse.BooleanOptionalAction, default=True, help="RootSIFT descriptors")
    q.add_argument("--mutual", action="store_true", help="mutual nearest neighbours only")
    q.add_argument("--cache", default=None, help="match cache folder (default: no cache)")
    q.add_argument("--show", default=None, metavar="OUT.png", help="draw the inlier matches side by side")
    q.add_argument("--show-outliers", action="store_true", help="also draw the outliers (red) in --show")
    q.add_argument("--max-draw", type=_positive_int, default=200, help="at most this many matches drawn")
    q.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    q.set_defaults(func=cmd_pose)

    from .cli_colmap import register as _register_colmap  # nefsac colmap (python/nefsac/cli_colmap.py)
    _register_colmap(sub)

    # train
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
    except CLIError as e:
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
