#!/usr/bin/env python3
"""Structure-aware fuzzing of nefsac's file readers with atheris: filter weights (SampleFilter.load,
nefsac.filter.load_weights), correspondence priors (CorrespondencePrior.load) and correspondence sets
(nefsac.eval.sets.load_pair_set / load_pair_set_meta, one file and a folder).

Every input starts from a valid file of the kind, made at start-up, and applies a few mutations chosen by a
FuzzedDataProvider at the level where the format has structure:
  zip       drop / duplicate / rename / reorder members, add an unknown member (a deflated bomb of zeros
            among them), truncate a member's data, flip bytes of the archive, store vs deflate
  .npy      change a member's header: dtype (descr: other kinds, byte orders, object, strings, huge
            itemsizes), shape (empty, extra dimensions, off by one, huge: 10**12 elements), fortran_order,
            header version; or replace its data by fewer / more bytes
  meta      the JSON of __meta__ / set.json: drop or retype keys (format_version, problem, widths, width,
            blocks, sample_size, files), huge and non-finite numbers, deep nesting, not an object
Contract checked on every execution: the reader returns or raises ValueError (FileNotFoundError where a file
is missing); any other exception is a crash. Memory: the process runs under an address-space limit
(--as-limit-mb, default 1024 MB above the set-up; a MemoryError is a crash: the readers must refuse what does
not fit from the headers). An execution using more than --max-cpu seconds of CPU time (default 1) is a hang.

Usage:
  PYTHONPATH=python .venv/bin/python tools/fuzz_models.py -runs=20000 -max_len=256 -print_final_stats=1
  (any libFuzzer flag passes through; -max_total_time=60 bounds the time). At exit it prints executions,
  the slowest execution and the count of each outcome.
"""
from __future__ import annotations

import atexit
import io
import json
import os
import resource
import shutil
import sys
import tempfile
import time
import warnings
import zipfile
from pathlib import Path

import numpy as np

import atheris

with atheris.instrument_imports(include=["nefsac"]):
    import nefsac  # noqa: F401
    from nefsac import synthetic
    from nefsac.eval.sets import PairRecord, load_pair_set, load_pair_set_meta, save_pair_set
    from nefsac.filter import SampleFilter, load_weights
    from nefsac.prior import CorrespondencePrior, load_prior_arrays

warnings.simplefilter("ignore")
np.seterr(all="ignore")

_TMP = Path(tempfile.mkdtemp(prefix="nefsac_fuzz_models_", dir="/dev/shm" if os.path.isdir("/dev/shm") else None))
atexit.register(shutil.rmtree, _TMP, True)
_VALID = {}  # kind -> {member name: bytes of the .npy}
_SET_JSON = {}


def _members(path: Path):
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def _setup():
    f = SampleFilter.load("E_driving_fast")
    p = save_weights_tmp(f)
    _VALID["filter"] = _members(p)
    pr = CorrespondencePrior.load("F")
    from nefsac.prior import save_prior  # noqa: PLC0415
    _VALID["prior"] = _members(save_prior(_TMP / "p0.npz", pr.arrays, pr.meta))
    recs = []
    for i in range(2):
        s = synthetic.make_pair(kind="generic", n=20 + 5 * i, inlier_ratio=0.8, seed=i)
        recs.append(PairRecord(name=f"p{i}", x1=s.x1, x2=s.x2, quality=s.quality if i else None, K1=s.K1, K2=s.K2,
                               image_size1=(640, 480), image_size2=(640, 480), R=np.eye(3), t=np.array([1.0, 0, 0]),
                               gap=i + 1, dataset="synthetic"))
    _VALID["set"] = _members(save_pair_set(_TMP / "s0.npz", recs, {"dataset": "synthetic"}))
    folder = save_pair_set(_TMP / "s0dir", recs[:1], {"dataset": "synthetic"})
    _VALID["setpair"] = _members(folder / "00000.npz")
    _SET_JSON["set.json"] = (folder / "set.json").read_text()


def save_weights_tmp(f):
    from nefsac.filter import save_weights  # noqa: PLC0415
    return save_weights(_TMP / "f0.npz", f.arrays, f.meta)


def _pick(fdp, seq):
    return seq[fdp.ConsumeIntInRange(0, len(seq) - 1)]


# ------------------------------------------------------------------------------------------------ .npy level
DESCRS = ["<f4", ">f4", "<f8", "<f2", "<i4", "|u1", "|b1", "<c8", "|O", "<U5", "<U1000000000", "|V16", "<M8[s]",
          "[('a', '<f4')]", "<f16" if hasattr(np, "float128") else "<f8"]
HUGE = [0, 1, 3, 4, 32, 10**6, 10**9, 10**12, 2**62, -1]


def _npy(header: dict, data: bytes, version=(1, 0)) -> bytes:
    buf = io.BytesIO()
    if version == (1, 0):
        np.lib.format.write_array_header_1_0(buf, header)
    else:
        np.lib.format.write_array_header_2_0(buf, header)
    return buf.getvalue() + data


def _parse(npy: bytes):
    f = io.BytesIO(npy)
    version = np.lib.format.read_magic(f)
    shape, fortran, dtype = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                             else np.lib.format.read_array_header_2_0)(f)
    return {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": fortran, "shape": shape}, npy[f.tell():]


def _mutate_npy(fdp, npy: bytes) -> bytes:
    try:
        header, data = _parse(npy)
    except Exception:  # noqa: BLE001 - an earlier mutation broke it: raw bytes
        return npy
    m = fdp.ConsumeIntInRange(0, 9)
    if m == 0:
        d = _pick(fdp, DESCRS)
        header["descr"] = eval(d) if d.startswith("[") else d  # noqa: S307 - a literal of the list above
    elif m == 1:
        shape = list(header["shape"])
        op = fdp.ConsumeIntInRange(0, 4)
        if op == 0 or not shape:
            shape = shape + [_pick(fdp, HUGE)]
        elif op == 1:
            shape = shape[:-1]
        elif op == 2:
            shape[fdp.ConsumeIntInRange(0, len(shape) - 1)] = _pick(fdp, HUGE)
        elif op == 3:
            shape = []
        else:
            shape = [s + fdp.ConsumeIntInRange(-1, 1) for s in shape]
        header["shape"] = tuple(shape)
    elif m == 2:
        header["fortran_order"] = not header["fortran_order"]
    elif m == 3:
        data = data[: fdp.ConsumeIntInRange(0, len(data))]
    elif m == 4:
        data = data + bytes(fdp.ConsumeIntInRange(1, 64))
    elif m == 5:
        b = bytearray(data)
        for _ in range(fdp.ConsumeIntInRange(1, 4)):
            if b:
                b[fdp.ConsumeIntInRange(0, len(b) - 1)] = _pick(fdp, [0x00, 0x7F, 0xFF, 0x80, 0xC0])
        data = bytes(b)
    elif m == 6:  # a raw header edit (not a dict, a bad magic)
        raw = bytearray(npy)
        raw[fdp.ConsumeIntInRange(0, min(len(raw) - 1, 127))] ^= fdp.ConsumeIntInRange(1, 255)
        return bytes(raw)
    elif m == 7:
        try:
            return _npy(header, data, version=(2, 0))
        except Exception:  # noqa: BLE001
            return npy
    try:
        return _npy(header, data)
    except Exception:  # noqa: BLE001 - numpy refuses to write some headers: keep the bytes
        return npy


# ------------------------------------------------------------------------------------------------ meta level
def _mutate_meta_obj(fdp, meta):
    keys = ["format_version", "problem", "widths", "width", "blocks", "sample_size", "input_normalization",
            "point_symmetric", "cascade", "kind", "files", "pairs", "dataset", "training"]
    values = [None, True, 0, 1, 2, -1, 1.5, 2**70, float("inf"), float("nan"), "E", "F", "1", "", [1], {},
              {"width1": 10**9, "width2": 1, "width_head": 1}, {"width1": -3}, ["../x.npz"], ["00000.npz"] * 3,
              "x" * 10000, [[[[[]]]]]]
    if not isinstance(meta, dict) or fdp.ConsumeIntInRange(0, 9) == 0:
        return _pick(fdp, values + ["[1, 2]"])
    for _ in range(fdp.ConsumeIntInRange(1, 3)):
        k = _pick(fdp, keys)
        if fdp.ConsumeIntInRange(0, 3) == 0:
            meta.pop(k, None)
        else:
            meta[k] = _pick(fdp, values)
    return meta


def _meta_npy(fdp, npy: bytes) -> bytes:
    try:
        text = str(np.lib.format.read_array(io.BytesIO(npy), allow_pickle=False)[()])
        meta = json.loads(text)
    except Exception:  # noqa: BLE001
        return npy
    meta = _mutate_meta_obj(fdp, meta)
    text = json.dumps(meta) if fdp.ConsumeIntInRange(0, 7) else json.dumps(meta)[: fdp.ConsumeIntInRange(0, 40)]
    buf = io.BytesIO()
    np.save(buf, np.array(text))
    return buf.getvalue()


# ------------------------------------------------------------------------------------------------ zip level
def _write_zip(path: Path, members: dict, fdp) -> None:
    method = zipfile.ZIP_DEFLATED if fdp.ConsumeIntInRange(0, 3) == 0 else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, "w", compression=method) as zf:
        for name, data in members.items():
            if isinstance(data, tuple):  # ("bomb", nbytes): a deflated member of zeros, streamed
                with zf.open(name, "w", force_zip64=True) as f:
                    np.lib.format.write_array_header_1_0(f, {"descr": "|u1", "fortran_order": False,
                                                             "shape": (data[1],)})
                    chunk = bytes(1 << 20)
                    for _ in range(data[1] >> 20):
                        f.write(chunk)
                continue
            zf.writestr(zipfile.ZipInfo(name), data, compress_type=method)


def _mutated_file(fdp, kind: str, path: Path) -> None:
    members = dict(_VALID[kind])
    names = list(members)
    for _ in range(fdp.ConsumeIntInRange(1, 3)):
        level = fdp.ConsumeIntInRange(0, 9)
        name = _pick(fdp, names)
        if level <= 3 and name in members:
            members[name] = _mutate_npy(fdp, members[name])
        elif level == 4 and "__meta__.npy" in members:
            members["__meta__.npy"] = _meta_npy(fdp, members["__meta__.npy"])
        elif level == 5:
            members.pop(name, None)
        elif level == 6 and name in members:
            members[_pick(fdp, ["extra.npy", name[:-4] + "x.npy", "a/b.npy", "__meta__.npy", name + ".npy",
                                "dir/"])] = members[name]
        elif level == 7:
            members["bomb.npy"] = ("bomb", _pick(fdp, [1 << 20, 16 << 20]))
        elif level == 8 and name in members:  # a member's data swapped with another's
            other = _pick(fdp, names)
            if other in members:
                members[name], members[other] = members[other], members[name]
        else:  # reorder
            members = dict(reversed(list(members.items())))
    _write_zip(path, members, fdp)
    if fdp.ConsumeIntInRange(0, 7) == 0:  # archive-level damage
        b = bytearray(path.read_bytes())
        if fdp.ConsumeBool():
            b = b[: fdp.ConsumeIntInRange(0, len(b))]
        else:
            for _ in range(fdp.ConsumeIntInRange(1, 4)):
                if b:
                    b[fdp.ConsumeIntInRange(0, len(b) - 1)] ^= fdp.ConsumeIntInRange(1, 255)
        path.write_bytes(bytes(b))


# ------------------------------------------------------------------------------------------------ targets
def _load(fdp) -> str:
    kind = _pick(fdp, ["filter", "filter", "prior", "prior", "set", "set", "folder"])
    if kind == "folder":
        d = _TMP / "folder"
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir()
        _mutated_file(fdp, "setpair", d / "00000.npz")
        meta = json.loads(_SET_JSON["set.json"])
        if fdp.ConsumeBool():
            meta = _mutate_meta_obj(fdp, meta)
        (d / "set.json").write_text(json.dumps(meta) if fdp.ConsumeIntInRange(0, 7) else "{")
        recs = load_pair_set(d)
        load_pair_set_meta(d)
        return f"folder:ok{len(recs)}"
    path = _TMP / f"{kind}.npz"
    _mutated_file(fdp, kind, path)
    if kind == "filter":
        f = SampleFilter.load(path, problem=_pick(fdp, [None, "E", "F"]))
        ls = f.score(np.zeros((2, f.sample_size, 4), np.float32))
        assert ls.shape == (2,)
        load_weights(path)
    elif kind == "prior":
        p = CorrespondencePrior.load(path)
        assert p.logits(np.zeros((3, 4), np.float32)).shape == (3,)
        load_prior_arrays(path)
    else:
        recs = load_pair_set(path)
        load_pair_set_meta(path)
        for r in recs:
            assert r.x1.shape == r.x2.shape and r.x1.ndim == 2 and r.x1.shape[1] == 2
    return f"{kind}:ok"


_STATS = {"execs": 0, "max_cpu": 0.0, "max_wall": 0.0, "outcomes": {}, "t0": time.time()}
_RUNS = [-1]
MAX_CPU = 1.0


def TestOneInput(data: bytes) -> None:
    t0, c0 = time.perf_counter(), time.process_time()
    fdp = atheris.FuzzedDataProvider(data)
    try:
        out = _load(fdp)
    except (ValueError, FileNotFoundError) as e:
        out = f"{type(e).__name__}"
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    st = _STATS
    st["execs"] += 1
    st["outcomes"][out] = st["outcomes"].get(out, 0) + 1
    st["max_cpu"], st["max_wall"] = max(st["max_cpu"], cpu), max(st["max_wall"], wall)
    if st["execs"] == _RUNS[0] or time.time() - st.setdefault("last", st["t0"]) > 10:  # libFuzzer exits from C
        st["last"] = time.time()
        _report()
    if cpu > MAX_CPU:
        raise RuntimeError(f"hang: one execution took {cpu:.2f} s of CPU time")


def _report():
    st = _STATS
    print(f"[fuzz_models] executions={st['execs']} seconds={time.time() - st['t0']:.0f} "
          f"max_cpu_s={st['max_cpu']:.4f} max_wall_s={st['max_wall']:.4f}", flush=True)
    print("[fuzz_models] outcomes " + " ".join(f"{k}={v}" for k, v in sorted(st["outcomes"].items())), flush=True)


def _as_limit(headroom_mb: int) -> None:
    vm = int(open("/proc/self/statm").read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    soft = vm + (headroom_mb << 20)
    resource.setrlimit(resource.RLIMIT_AS, (soft, resource.getrlimit(resource.RLIMIT_AS)[1]))


def main():
    global MAX_CPU
    args = list(sys.argv)
    headroom = 1024
    for flag in ("--max-cpu", "--as-limit-mb"):
        if flag in args:
            i = args.index(flag)
            if flag == "--max-cpu":
                MAX_CPU = float(args[i + 1])
            else:
                headroom = int(args[i + 1])
            del args[i: i + 2]
    for a in args:
        if a.startswith("-runs="):
            _RUNS[0] = int(a.split("=", 1)[1])
    _setup()
    _as_limit(headroom)
    atexit.register(_report)
    atheris.Setup(args, TestOneInput)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
