#!/usr/bin/env python3
"""Argument fuzzing of the ``nefsac`` command line with atheris, in process (``nefsac.cli.main``).

Each input picks a subcommand (pose, pairs, eval, train, none) and builds its argument list from a grammar of
the real flags and of hostile values (huge, negative, non-finite and malformed numbers, ranges such as
1-99999999999, names over 255 bytes, missing / folder / damaged files, raw strings from the input), against
small fixtures made at start-up: two textured images, a four-frame KITTI-like sequence, a correspondence set and
a damaged one, calibration files, a model file. It runs in a temporary folder (relative outputs land there).

Contract checked on every execution: ``main`` returns 0, 1 or 2 (nothing escapes it: an exception would be a
crash, and so would a signal); its stderr holds no traceback; a non-zero code comes with exactly one
``error:`` line. ``--jobs`` is forced to 1 (no process pool inside the fuzzer); ``train`` never gets ``--out``
(its runs end in argument errors or --help, never in training). An execution using more than --max-cpu
seconds of CPU time (default 10) is a hang.

Usage:
  PYTHONPATH=python .venv/bin/python tools/fuzz_cli.py -max_total_time=60 -max_len=128
"""
from __future__ import annotations

import atexit
import contextlib
import io
import os
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import atheris

with atheris.instrument_imports(include=["nefsac"]):
    import nefsac  # noqa: F401
    from nefsac import cli, synthetic
    from nefsac.eval.sets import PairRecord, save_pair_set

warnings.simplefilter("ignore")
np.seterr(all="ignore")

_TMP = Path(tempfile.mkdtemp(prefix="nefsac_fuzz_cli_", dir="/dev/shm" if os.path.isdir("/dev/shm") else None))
atexit.register(shutil.rmtree, _TMP, True)
os.environ["NEFSAC_CACHE"] = str(_TMP / "cache")
F = {}  # fixture name -> path


def _setup():
    import cv2  # noqa: PLC0415
    cv2.setNumThreads(1)
    (_TMP / "cwd").mkdir()
    os.chdir(_TMP / "cwd")  # relative outputs of fuzzed arguments (--out ., --show x.png) land in the temp folder
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (150, 200)).astype(np.uint8), (0, 0), 1.2)
    img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)
    H = np.array([[1.01, 0.01, 3.0], [-0.01, 0.99, 2.0], [1e-5, 0.0, 1.0]])
    F["a.png"], F["b.png"] = _TMP / "a.png", _TMP / "b.png"
    cv2.imwrite(str(F["a.png"]), img)
    cv2.imwrite(str(F["b.png"]), cv2.warpPerspective(img, H, (200, 150)))
    F["text.png"] = _TMP / "text.png"
    F["text.png"].write_text("not an image")
    F["dir"] = _TMP / "adir"
    F["dir"].mkdir()
    seq = _TMP / "kitti" / "sequences" / "06"
    (seq / "image_0").mkdir(parents=True)
    (_TMP / "kitti" / "poses").mkdir()
    for i in range(4):
        shift = np.array([[1.0, 0, 2.0 * i], [0, 1.0, 0.5 * i]])
        cv2.imwrite(str(seq / "image_0" / f"{i:06d}.png"), cv2.warpAffine(img, shift, (200, 150)))
    P = "100 0 100 0 0 100 75 0 0 0 1 0"
    (seq / "calib.txt").write_text(f"P0: {P}\nP1: {P}\n")
    (_TMP / "kitti" / "poses" / "06.txt").write_text(
        "\n".join(f"1 0 0 0 0 1 0 0 0 0 1 {0.5 * i}" for i in range(4)) + "\n")
    F["kitti"] = _TMP / "kitti"
    recs = []
    for i in range(2):
        s = synthetic.make_pair(kind="generic", n=60, inlier_ratio=0.8, seed=i)
        recs.append(PairRecord(name=f"p{i}", x1=s.x1, x2=s.x2, quality=s.quality, K1=s.K1, K2=s.K2,
                               image_size1=s.image_size1, image_size2=s.image_size2, R=s.R, t=s.t, gap=i + 1,
                               dataset="synthetic"))
    F["set.npz"] = save_pair_set(_TMP / "set.npz", recs, {"dataset": "synthetic"})
    with np.load(F["set.npz"]) as z:
        d = {k: z[k] for k in z.files}
    d["offsets"] = d["offsets"][:2]
    F["bad_set.npz"] = _TMP / "bad_set.npz"
    np.savez(F["bad_set.npz"], **d)
    F["calib.txt"] = seq / "calib.txt"
    F["K.txt"] = _TMP / "K.txt"
    F["K.txt"].write_text("100 0 100\n0 100 75\n0 0 1\n")
    F["inf.camera"] = _TMP / "inf.camera"
    F["inf.camera"].write_text("1e400 " * 26)
    F["neg.txt"] = _TMP / "neg.txt"
    F["neg.txt"].write_text("-100 0 -100\n0 -100 -75\n0 0 -1\n")
    from nefsac.filter import SampleFilter, save_weights  # noqa: PLC0415
    f = SampleFilter.load("F_photo_fast")
    F["model.npz"] = save_weights(_TMP / "model.npz", f.arrays, f.meta)
    F["junk.npz"] = _TMP / "junk.npz"
    F["junk.npz"].write_bytes(b"PK\x03\x04junk")


NUMS = ["0", "1", "-1", "2", "0.5", "1e-300", "1e300", "1e400", "-1e400", "inf", "nan", "-0", "2147483648",
        "9223372036854775808", "18446744073709551616", "1e5", "abc", "", " 3", "0x10", "1_000", "3.7", "10000001"]
GAPS = ["1", "1-2", "1-99999999999", "0-3", "5-1", "-", "1,,2", "1-2-3", "100000", "100001", "a-b", "1-" + "9" * 30]
KS = ["100,100,100,75", "100,100,100", "1,2,x", "1,2,3,4,5", "0,0,0,0", "-100,-100,100,75", "1e400,1,1,1",
      "100,0,100,0,100,75,0,0,1", "-100,0,-100,0,-100,-75,0,0,-1", "1e-13,0,1e-11,0,1e-13,1e-11,0,0,1e-13", "nan,1,1,1"]
OPTS = ["seed=inf", "seed=-1", "seed=18446744073709551615", "seed=1e30", "threshold=1e300", "filter_cascade=0.5",
        "filter_cascade=none", "filter_cascade=2", "filter_batch=99999999", "filter_batch=64", "filter_keep=0",
        "sampler=bogus", "score=magsac++", "max_iterations=1e400", "max_iterations=20", "min_iterations=0",
        "filter_prior=false", "filter_prior=/no/such.npz", "bogus=1", "filter=driving", "noequals", "=", "sprt=maybe"]
METHODS = ["nefsac", "nefsac:max_iterations=20", "nefsac:seed=inf", "nefsac:filter=photo", "nefsac:filter=" + "m" * 300,
           "nefsac@x:score=magsac++", "opencv-RANSAC", "bogus", "nefsac:filter_cascade=0.2,sampler=uniform", "nefsac@",
           "poselib:max_iters=abc", "nefsac:lo_rounds=1e400"]
FILTERS = ["driving", "photo", "E_driving", "no_such_model", "m" * 300, "x/" * 200, "/no/such.npz", "./driving"]


def _file(fdp):
    name = fdp.ConsumeIntInRange(0, 14)
    keys = ["a.png", "b.png", "text.png", "dir", "set.npz", "bad_set.npz", "calib.txt", "K.txt", "inf.camera",
            "neg.txt", "model.npz", "junk.npz"]
    if name < len(keys):
        return str(F[keys[name]])
    return _pick(fdp, [str(_TMP / "missing.png"), "x" * 300, str(_TMP / ("y" * 300) / "z.npz")])


def _pick(fdp, seq):
    return seq[fdp.ConsumeIntInRange(0, len(seq) - 1)]


def _value(fdp, pool):
    if fdp.ConsumeIntInRange(0, 7) == 0:
        return fdp.ConsumeUnicodeNoSurrogates(fdp.ConsumeIntInRange(0, 24))
    return _pick(fdp, pool)


FLAGS = {
    "pose": {"--K": KS, "--K2": KS, "--calib": "file", "--calib2": "file", "--problem": ["E", "F", "e", "X"],
             "--filter": FILTERS + ["file"], "--threshold": NUMS, "-o": OPTS, "--option": OPTS, "--ratio": NUMS,
             "--max-features": NUMS, "--rootsift": None, "--no-rootsift": None, "--mutual": None,
             "--show": ["out.png", "out.xyz", "sub/dir/out.png"], "--show-outliers": None, "--max-draw": NUMS,
             "--json": None, "--cache": ["cachedir"]},
    "pairs": {"--dataset": ["kitti", "strecha", "tum", "malaga", "phototourism", "scannet", "bogus"],
              "--root": ["kitti", "file", "missing"], "--sequence": ["06", "00", "x", ""], "--gaps": GAPS,
              "--stride": NUMS, "--max-pairs": NUMS, "--ratio": NUMS, "--max-features": NUMS, "--scale": NUMS,
              "--min-matches": NUMS, "--jobs": NUMS, "--no-cache": None, "--out": ["set_out.npz", "set_dir", "dir"],
              "--json": None, "--no-progress": None, "--rootsift": None, "--mutual": None},
    "eval": {"SET": "file", "--problem": ["E", "F", "Q"], "--methods": METHODS, "--threshold": NUMS,
             "--out": ["eval_out", "file"], "--stride": NUMS, "--max-pairs": NUMS, "--no-warmup": None,
             "--timing": ["cpu", "wall", "gpu"], "--json": None, "--no-progress": None, "--replot": ["eval_out", "file"],
             "--title": ["t"], "--gap-ref": ["nefsac", "x"]},
    "train": {"--problem": ["E", "F", "X"], "--domain": ["driving", "photo", "x"], "--kitti-gaps": GAPS,
              "--kitti-frames": GAPS, "--pairs": NUMS, "--samples-per-pair": NUMS, "--minutes": NUMS, "--lr": NUMS,
              "--seed": NUMS, "--threads": NUMS, "--inlier-fraction": NUMS, "--near-fraction": NUMS,
              "--init": "file", "--data": ["kitti", "x.npz", "file"], "--help": None},
}


def _argv(fdp):
    cmd = _pick(fdp, ["pose", "pose", "pose", "pairs", "pairs", "eval", "eval", "train", "none"])
    if cmd == "none":
        return [_pick(fdp, ["--version", "--help", "bogus", "", "-x"])]
    argv = [cmd]
    if cmd == "pose":
        argv += [_file(fdp) if fdp.ConsumeIntInRange(0, 5) == 0 else str(F["a.png"]),
                 _file(fdp) if fdp.ConsumeIntInRange(0, 5) == 0 else str(F["b.png"])]
        if fdp.ConsumeIntInRange(0, 3):
            argv += ["--K", "100,100,100,75", "--max-features", "400"]
    elif cmd == "pairs":
        argv += ["--dataset", "kitti", "--root", str(F["kitti"]), "--out", str(_TMP / "out" / "s.npz"),
                 "--no-progress", "--max-features", "300"]
    elif cmd == "eval":
        argv += [str(F["set.npz"]), "--out", str(_TMP / "eval_out"), "--methods",
                 "nefsac:max_iterations=20,min_iterations=0", "--no-progress", "--no-warmup"]
    for _ in range(fdp.ConsumeIntInRange(0, 4)):
        flag = _pick(fdp, sorted(FLAGS[cmd]))
        spec = FLAGS[cmd][flag]
        if flag == "SET":
            argv.insert(1, _file(fdp))
            continue
        argv.append(flag)
        if spec is None:
            continue
        if spec == "file":
            argv.append(_file(fdp))
        else:
            v = _value(fdp, spec)
            if v in ("kitti", "missing", "cachedir", "eval_out", "set_out.npz", "set_dir", "out.png", "out.xyz",
                     "sub/dir/out.png") and flag not in ("--data",):
                v = str(F["kitti"]) if v == "kitti" else str(_TMP / v)
            if flag in ("--out",) and v == "dir":
                v = str(F["dir"])
            argv.append(v)
    if cmd == "train":  # never a real training run
        argv = [a for a in argv if a != "--out"]
    argv = [("1" if argv[i - 1] == "--jobs" else a) if i else a for i, a in enumerate(argv)]
    if "--jobs" not in argv and cmd == "pairs":
        argv += ["--jobs", "1"]
    return argv


_STATS = {"execs": 0, "max_cpu": 0.0, "max_wall": 0.0, "outcomes": {}, "t0": time.time()}
_RUNS = [-1]
MAX_CPU = 10.0


def TestOneInput(data: bytes) -> None:
    fdp = atheris.FuzzedDataProvider(data)
    argv = _argv(fdp)
    t0, c0 = time.perf_counter(), time.process_time()
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main(argv)
        except SystemExit as e:  # argparse's --help / --version inside a nested parser
            rc = e.code if isinstance(e.code, int) else 2
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    text = err.getvalue()
    if rc not in (0, 1, 2) or "Traceback" in text:
        raise RuntimeError(f"argv {argv!r}: exit code {rc}, stderr {text[-2000:]!r}")
    errors = [ln for ln in text.splitlines() if "error:" in ln or "nefsac train:" in ln]
    if rc != 0 and len(errors) != 1 and not (rc == 1 and argv[0] == "pose" and "--json" in argv):
        raise RuntimeError(f"argv {argv!r}: exit code {rc} with {len(errors)} error lines: {text[-2000:]!r}")
    if rc == 1 and os.environ.get("FUZZ_CLI_LOG"):  # what a computation failure looked like
        with open(os.environ["FUZZ_CLI_LOG"], "a") as f:
            f.write(f"{argv!r}\n  {text.strip()[-300:]!r}\n")
    st = _STATS
    st["execs"] += 1
    key = f"{argv[0]}:{rc}"
    st["outcomes"][key] = st["outcomes"].get(key, 0) + 1
    st["max_cpu"], st["max_wall"] = max(st["max_cpu"], cpu), max(st["max_wall"], wall)
    if st["execs"] == _RUNS[0] or time.time() - st.setdefault("last", st["t0"]) > 10:
        st["last"] = time.time()
        _report()
    if cpu > MAX_CPU:
        raise RuntimeError(f"hang: argv {argv!r} took {cpu:.2f} s of CPU time")


def _report():
    st = _STATS
    print(f"[fuzz_cli] executions={st['execs']} seconds={time.time() - st['t0']:.0f} "
          f"max_cpu_s={st['max_cpu']:.3f} max_wall_s={st['max_wall']:.3f}", flush=True)
    print("[fuzz_cli] outcomes " + " ".join(f"{k}={v}" for k, v in sorted(st["outcomes"].items())), flush=True)


def main():
    global MAX_CPU
    args = list(sys.argv)
    if "--max-cpu" in args:
        i = args.index("--max-cpu")
        MAX_CPU = float(args[i + 1])
        del args[i: i + 2]
    for a in args:
        if a.startswith("-runs="):
            _RUNS[0] = int(a.split("=", 1)[1])
    _setup()
    atexit.register(_report)
    atheris.Setup(args, TestOneInput)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
