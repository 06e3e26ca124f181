"""The Ray engine of :func:`nefsac.colmap.verify_database` (the optional extra ``nefsac[distributed]``).

The driver reads the pairs of a COLMAP database in tasks of ``chunk_size`` pairs (100-1,000 is the useful range:
the per-task overhead, docs/colmap.md, is then a small share), ships each task's data to a pool of actors and
writes what comes back:

- the unit of work is :func:`nefsac.colmap.verify_pair`, pure and seeded from (seed, pair id), so the rows do not
  depend on the engine, the number of workers or the chunking (tests/test_distributed.py compares them with the
  threads engine's byte for byte);
- an actor keeps the estimators' options and the filter's weights loaded and runs its task on as many threads as
  it has CPUs (the native estimators release the GIL); a killed actor is restarted and its task retried (the
  work has no side effects);
- each finished task is appended to the shard folder as one ``shard-<first>-<last>.npz`` (written under a
  temporary name, then renamed: a shard is complete or absent); the driver alone writes the database, one
  transaction per shard. A run killed at any point resumes: the shards present are merged first, the pairs with
  a row are skipped. The folder is removed when a run completes.

``address``: ``ray.init``'s (None: a local cluster of ``workers`` CPUs; 'auto': the cluster this machine is part
of; 'ray://HEAD:10001': a remote cluster through Ray Client). nefsac must be installed on every node.

The same engine serves ``nefsac eval`` (:func:`evaluate`): :func:`map_chunks` runs a worker class's ``run`` over
chunks of items, on threads of this process or on Ray actors (which keep the parsed methods and their filters
loaded), and returns the results in the items' order whatever the engine, the worker count or the chunking. It
serves the label generation of ``nefsac train`` too (:func:`label_pool`, :class:`LabelWorker`): each pair's samples
are seeded from (seed, the pair's index), so the labelled pool is the same array for array.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .colmap import (ColmapDatabase, PairGeometry, PairTask, Progress, Summary, VerifyOptions, _check_keep, _chunks,
                     verify_tasks)

__all__ = ["verify_database_ray", "write_shard", "read_shard", "worker_pids", "map_chunks", "evaluate",
           "EvalWorker", "ENGINES", "LabelWorker", "label_pool"]

ENGINES = ("threads", "ray")

_ACTORS: List[Any] = []  # the actors of the run in progress (worker_pids)
_REASON_CHARS = 200
_STATS = ("E_inliers", "F_inliers", "H_inliers")


def _ray():
    try:
        import ray  # noqa: PLC0415
    except ImportError:
        raise ImportError("the ray engine needs Ray: pip install 'nefsac[distributed]' (or pip install ray)") from None
    return ray


# ---------------------------------------------------------------------------------------------------------------
# Shards: plain arrays (np.load with allow_pickle=False reads them back)


def write_shard(path: Any, geoms: Sequence[PairGeometry]) -> None:
    """Writes one task's results atomically (a temporary file renamed into place)."""
    n = len(geoms)
    counts = np.array([g.inlier_matches.shape[0] for g in geoms], np.int64)
    inl = (np.concatenate([np.asarray(g.inlier_matches, np.uint32).reshape(-1, 2) for g in geoms])
           if n else np.zeros((0, 2), np.uint32))
    mats = {}
    for k in ("F", "E", "H"):
        a = np.full((n, 3, 3), np.nan)
        for i, g in enumerate(geoms):
            if getattr(g, k) is not None:
                a[i] = getattr(g, k)
        mats[k] = a
    q = np.full((n, 4), np.nan)
    t = np.full((n, 3), np.nan)
    for i, g in enumerate(geoms):
        if g.qvec is not None:
            q[i], t[i] = g.qvec, g.tvec
    has = np.array([[getattr(g, k) is not None for k in ("F", "E", "H", "qvec")] for g in geoms], bool).reshape(n, 4)
    stats = np.array([[-1, -1, -1] if g.stats is None else [g.stats[k] for k in _STATS] for g in geoms],
                     np.int64).reshape(n, 3)
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, pair_id=np.array([g.pair_id for g in geoms], np.int64),
                 config=np.array([g.config for g in geoms], np.int32),
                 num_matches=np.array([g.num_matches for g in geoms], np.int64),
                 reason=np.array([g.reason[:_REASON_CHARS] for g in geoms], f"<U{_REASON_CHARS}"),
                 counts=counts, inliers=inl, F=mats["F"], E=mats["E"], H=mats["H"], qvec=q, tvec=t, has=has,
                 stats=stats)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def read_shard(path: Any) -> List[PairGeometry]:
    """The results of a shard file; a ValueError names a file that is not one."""
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in ("pair_id", "config", "num_matches", "reason", "counts", "inliers", "F", "E", "H",
                                   "qvec", "tvec", "has", "stats")}
    except (OSError, KeyError, ValueError) as e:
        raise ValueError(f"{path}: not a nefsac shard ({e})") from None
    n = d["pair_id"].shape[0]
    if any(d[k].shape[0] != n for k in ("config", "num_matches", "reason", "counts", "F", "qvec", "has", "stats")) \
            or int(d["counts"].sum()) != d["inliers"].shape[0]:
        raise ValueError(f"{path}: inconsistent shard")
    out, off = [], 0
    for i in range(n):
        c = int(d["counts"][i])
        has = d["has"][i]
        out.append(PairGeometry(int(d["pair_id"][i]), int(d["config"][i]),
                                np.ascontiguousarray(d["inliers"][off:off + c], np.uint32),
                                F=d["F"][i].copy() if has[0] else None, E=d["E"][i].copy() if has[1] else None,
                                H=d["H"][i].copy() if has[2] else None, qvec=d["qvec"][i].copy() if has[3] else None,
                                tvec=d["tvec"][i].copy() if has[3] else None, reason=str(d["reason"][i]),
                                num_matches=int(d["num_matches"][i]),
                                stats=None if d["stats"][i][0] < 0 else dict(zip(_STATS, map(int, d["stats"][i])))))
        off += c
    return out


# ---------------------------------------------------------------------------------------------------------------
# The actor


class _Verifier:
    """Keeps the options (and, through nefsac.colmap's per-process cache, the filter weights) of a run."""

    def __init__(self, options: VerifyOptions, threads: int):
        self.options = options
        self.threads = max(1, int(threads))
        from .colmap import _estimators  # noqa: PLC0415
        _estimators(options)  # load the filter's weights once per actor

    def run(self, tasks: List[PairTask], keep: Sequence[str] = ("inlier_matches", "models", "pose", "stats")
            ) -> List[PairGeometry]:
        return verify_tasks(tasks, self.options, self.threads, keep=keep)

    def pid(self) -> int:
        return os.getpid()


def worker_pids() -> List[int]:
    """Process ids of the actors of the run in progress (diagnostics; the tests kill one)."""
    ray = _ray()
    return [ray.get(a.pid.remote()) for a in list(_ACTORS)]


def _run_key(path: str, options: VerifyOptions) -> str:
    """What a shard folder belongs to: the database and the options (other options: other shards)."""
    h = hashlib.sha256(repr((os.path.abspath(path), options)).encode()).hexdigest()
    return h[:16]


def verify_database_ray(path: Any, pairs_file: Any = None, options: Optional[VerifyOptions] = None,
                        workers: int = 0, address: Optional[str] = None, overwrite: bool = False,
                        progress: Any = None, shard_dir: Any = None, tasks_per_chunk: Optional[int] = None,
                        on_chunk: Optional[Callable[[int], None]] = None, threads_per_worker: int = 1,
                        in_flight: int = 2, return_reports: bool = False, keep: Sequence[str] = ("stats",)
                        ) -> Summary:
    """:func:`nefsac.colmap.verify_database` on a Ray cluster (see the module's docstring).

    ``workers``: actors (0: the cluster's CPUs / ``threads_per_worker``), each with ``threads_per_worker`` CPUs
    and threads; ``in_flight``: tasks queued per actor; ``tasks_per_chunk``: pairs per task (default: the
    options' ``chunk_size``); ``return_reports``/``keep``: as :func:`~nefsac.colmap.verify_database`'s (the
    actors return what the database writer needs, the inlier matches, models and pose, plus the stats only when
    kept)."""
    ray = _ray()
    o = options or VerifyOptions()
    keep = _check_keep(keep)
    ship = ("inlier_matches", "models", "pose") + (("stats",) if "stats" in keep else ())
    path = os.fspath(path)
    per_task = int(tasks_per_chunk or o.chunk_size)
    if per_task < 1:
        raise ValueError(f"tasks_per_chunk must be positive, got {per_task}")
    t0 = time.perf_counter()
    summary = Summary(reports=[] if return_reports else None, keep=keep)
    shards = Path(shard_dir) if shard_dir is not None else Path(path + ".nefsac-shards")
    key = _run_key(path, o)
    with ColmapDatabase(path) as db:
        db.check_writable()
        pairs = db.read_pairs_file(pairs_file) if pairs_file is not None else None
        if overwrite and shards.exists():
            shutil.rmtree(shards)
        shards.mkdir(parents=True, exist_ok=True)
        kfile = shards / "run.key"
        if kfile.exists() and kfile.read_text().strip() != key:  # shards of other options: not ours to merge
            shutil.rmtree(shards)
            shards.mkdir(parents=True)
        kfile.write_text(key + "\n")
        merged = set()
        for f in sorted(shards.glob("shard-*.npz")):  # a killed run's finished tasks
            geoms = read_shard(f)
            db.write(geoms)
            merged.update(g.pair_id for g in geoms)
            for g in geoms:
                summary.add(g)
        if overwrite:
            wanted = pairs
        else:
            wanted = None if pairs is None else [p for p in pairs if p[0] not in merged]
        chunks = list(_chunks(db, wanted, per_task, skip_verified=not overwrite))
        total = sum(len(c) for c in chunks)
        bar = Progress(total, stream=progress or None, enabled=progress is not False)
        started_here = False
        if not ray.is_initialized():
            kw: Dict[str, Any] = dict(include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
            if address is None:
                kw["num_cpus"] = workers * threads_per_worker if workers else None
            ray.init(address=address, **kw)
            started_here = True
        try:
            n_act = workers or max(1, int(ray.cluster_resources().get("CPU", 1)) // threads_per_worker)
            actor_cls = ray.remote(num_cpus=threads_per_worker, max_restarts=-1, max_task_retries=-1)(_Verifier)
            opts_ref = ray.put(o)
            actors = [actor_cls.remote(opts_ref, threads_per_worker) for _ in range(n_act)]
            _ACTORS[:] = actors
            pending: Dict[Any, int] = {}
            queue = list(range(len(chunks)))
            load = {i: 0 for i in range(n_act)}
            owner: Dict[Any, int] = {}

            def submit():
                while queue:
                    a = min(load, key=load.get)
                    if load[a] >= in_flight:
                        return
                    k = queue.pop(0)
                    ref = actors[a].run.remote(db.tasks(chunks[k]), ship)
                    pending[ref], owner[ref] = k, a
                    load[a] += 1

            submit()
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                ref = ready[0]
                k, a = pending.pop(ref), owner.pop(ref)
                load[a] -= 1
                geoms = ray.get(ref)
                submit()
                c = chunks[k]
                write_shard(shards / f"shard-{c[0][0]:020d}-{c[-1][0]:020d}.npz", geoms)
                db.write(geoms)
                for g in geoms:
                    summary.add(g)
                bar.update(len(geoms))
                if on_chunk is not None:
                    on_chunk(len(geoms))
        finally:
            _ACTORS.clear()
            for a in locals().get("actors", []):
                try:
                    ray.kill(a)
                except Exception:  # noqa: BLE001 - an actor already gone
                    pass
            if started_here:
                ray.shutdown()
        bar.close()
    shutil.rmtree(shards, ignore_errors=True)
    summary.seconds = time.perf_counter() - t0
    return summary


# ---------------------------------------------------------------------------------------------------------------
# The generic engine: chunks of items through a worker class, on threads or on Ray actors


def _init_ray(ray, address: Optional[str], num_cpus: Optional[int]) -> bool:
    """Starts Ray unless it runs already; True when this call started it (and shuts it down)."""
    if ray.is_initialized():
        return False
    kw: Dict[str, Any] = dict(include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    if address is None:
        kw["num_cpus"] = num_cpus or None
    ray.init(address=address, **kw)
    return True


def map_chunks(worker_cls: type, init_args: Sequence[Any], items: Sequence[Any], engine: str = "threads",
               workers: int = 0, address: Optional[str] = None, chunk_size: int = 100, in_flight: int = 2,
               on_chunk: Optional[Callable[[int], None]] = None, local_worker: Any = None) -> List[Any]:
    """``worker_cls(*init_args).run(chunk)`` (a list with one result per item of the chunk) over ``items`` in
    chunks of ``chunk_size``; the results of every item, in the items' order.

    ``engine`` 'threads': one worker (``local_worker`` if given) shared by ``workers`` threads of this process
    (0: all cores; the work must release the GIL to gain); 'ray': ``workers`` actors (0: the cluster's CPUs), each
    built once and kept for the run (a killed actor is restarted and its chunk retried), at most ``in_flight``
    chunks queued per actor; ``address`` as ``ray.init``'s. ``on_chunk``: called with a chunk's item count as it
    finishes (progress)."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be 'threads' or 'ray', got {engine!r}")
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 0:
        raise ValueError(f"workers must be a non-negative integer (0: all cores), got {workers!r}")
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    if address is not None and engine != "ray":
        raise ValueError("address is the ray engine's (engine='ray')")
    items = list(items)
    chunks = [items[i:i + chunk_size] for i in range(0, len(items), chunk_size)]
    out: List[Optional[List[Any]]] = [None] * len(chunks)

    def done(k: int, res: List[Any]) -> None:
        if len(res) != len(chunks[k]):
            raise RuntimeError(f"worker returned {len(res)} results for a chunk of {len(chunks[k])}")
        out[k] = res
        if on_chunk is not None:
            on_chunk(len(res))

    if engine == "threads":
        from concurrent.futures import ThreadPoolExecutor  # noqa: PLC0415
        w = local_worker if local_worker is not None else worker_cls(*init_args)
        n = workers or (os.cpu_count() or 1)
        if n <= 1 or len(chunks) <= 1:
            for k, c in enumerate(chunks):
                done(k, w.run(c))
        else:
            with ThreadPoolExecutor(n) as pool:
                futs = [pool.submit(w.run, c) for c in chunks]
                for k, f in enumerate(futs):
                    done(k, f.result())
        return [r for res in out for r in res]  # type: ignore[union-attr]
    ray = _ray()
    started_here = _init_ray(ray, address, workers)
    actors: List[Any] = []
    try:
        n_act = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        n_act = max(1, min(n_act, len(chunks)))
        actor_cls = ray.remote(num_cpus=1, max_restarts=-1, max_task_retries=-1)(worker_cls)
        args_refs = [ray.put(a) for a in init_args]
        actors = [actor_cls.remote(*args_refs) for _ in range(n_act)]
        _ACTORS[:] = actors
        queue = list(range(len(chunks)))
        load = {i: 0 for i in range(n_act)}
        pending: Dict[Any, Tuple[int, int]] = {}

        def submit() -> None:
            while queue:
                a = min(load, key=load.get)
                if load[a] >= in_flight:
                    return
                k = queue.pop(0)
                pending[actors[a].run.remote(chunks[k])] = (k, a)
                load[a] += 1

        submit()
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            k, a = pending.pop(ready[0])
            load[a] -= 1
            res = ray.get(ready[0])
            submit()
            done(k, res)
    finally:
        _ACTORS.clear()
        for a in actors:
            try:
                ray.kill(a)
            except Exception:  # noqa: BLE001 - an actor already gone
                pass
        if started_here:
            ray.shutdown()
    return [r for res in out for r in res]  # type: ignore[union-attr]


# ---------------------------------------------------------------------------------------------------------------
# nefsac eval on the engine


class EvalWorker:
    """The per-pair work of ``nefsac eval``: every method on each pair of a chunk (a pure function of the pair,
    the method specs and the threshold: each nefsac method runs with its own ``seed`` option on every pair, as the
    in-process loop does, so the engines agree). Built once per actor: the methods are parsed and their filters
    loaded there, and the first pair is run once untimed (``warmup``)."""

    def __init__(self, specs: Sequence[str], problem: str, threshold: float, timing: str = "cpu",
                 keep: Sequence[str] = (), warmup: bool = True, methods: Any = None):
        from .eval.methods import KEEP_FIELDS, parse_methods  # noqa: PLC0415
        bad = [k for k in keep if k not in KEEP_FIELDS]
        if bad:
            raise ValueError(f"keep: unknown field {bad[0]!r}; valid: {', '.join(KEEP_FIELDS)}")
        if timing not in ("cpu", "wall"):
            raise ValueError(f"timing must be 'cpu' or 'wall', got {timing!r}")
        self.methods = methods if methods is not None else parse_methods(list(specs), problem)
        self.problem, self.threshold, self.timing, self.keep = problem, float(threshold), timing, tuple(keep)
        self._warm = not warmup
        try:
            import cv2  # noqa: PLC0415
            cv2.setNumThreads(1)
        except ImportError:
            pass

    def run(self, records: Sequence[Any]) -> List[Dict[str, Dict[str, Any]]]:
        """One ``{label: record}`` per pair (the records of :func:`nefsac.eval.methods.run_method`)."""
        if not self._warm and records:
            for m in self.methods:
                m.run(records[0], self.problem, self.threshold)
            self._warm = True
        out = []
        for rec in records:
            row = {}
            for m in self.methods:
                r = m.run(rec, self.problem, self.threshold, clock=time.thread_time, keep=self.keep)
                r["seconds"] = r["cpu_seconds"] if self.timing == "cpu" else r["wall_seconds"]
                row[m.label] = r
            out.append(row)
        return out

    def pid(self) -> int:
        return os.getpid()


def evaluate(records: Sequence[Any], specs: Sequence[str], problem: str = "E", threshold: float = 1.0,
             engine: str = "threads", workers: int = 0, address: Optional[str] = None, chunk_size: int = 16,
             timing: str = "cpu", keep: Sequence[str] = (), warmup: bool = True, methods: Any = None,
             on_chunk: Optional[Callable[[int], None]] = None) -> Dict[str, List[Dict[str, Any]]]:
    """``nefsac eval``'s per-pair evaluation on the engine: ``{label: [record per pair]}`` in the pairs' order.

    ``specs``: method specs (``nefsac:key=value``, peer names); ``methods``: the parsed ones, reused by the threads
    engine (the Ray actors parse ``specs`` themselves). ``keep``: the memory-heavy per-pair fields to return,
    among 'mask' (``inlier_mask``) and 'stats' (``stats``); by default neither is made, shipped or kept.
    ``cpu_seconds`` is the CPU time of the worker's thread."""
    w = None
    if engine == "threads":
        w = EvalWorker(specs, problem, threshold, timing, keep, warmup, methods=methods)
    rows = map_chunks(EvalWorker, (list(specs), problem, float(threshold), timing, tuple(keep), warmup), records,
                      engine=engine, workers=workers, address=address, chunk_size=chunk_size, on_chunk=on_chunk,
                      local_worker=w)
    labels = list(rows[0]) if rows else []
    return {label: [row[label] for row in rows] for label in labels}


# ---------------------------------------------------------------------------------------------------------------
# nefsac train's label generation on the engine


class LabelWorker:
    """The per-pair work of ``nefsac train``'s pool: :func:`nefsac.train.dataset.label_pair` on each ``(index,
    record)`` of a chunk, a pure function of the pair, its index among the records and the seed (never of the
    worker), labelled on ``threads`` native threads (1: the worker's own core)."""

    def __init__(self, problem: str, samples_per_pair: int, seed: int, inlier_fraction: float = 0.5,
                 near_fraction: float = 0.0, threads: int = 1):
        from .train.labels import SAMPLE_SIZE  # noqa: PLC0415
        if problem not in SAMPLE_SIZE:
            raise ValueError(f"problem must be 'E' or 'F', got {problem!r}")
        self.problem, self.samples_per_pair, self.seed = problem, int(samples_per_pair), int(seed)
        self.inlier_fraction, self.near_fraction, self.threads = float(inlier_fraction), float(near_fraction), \
            int(threads)

    def run(self, items: Sequence[Tuple[int, Any]]) -> List[Any]:
        """One ``(inputs, errors)`` (None for a pair too small to sample) per ``(index, record)``."""
        from .train.dataset import label_pair  # noqa: PLC0415
        return [label_pair(rec, int(i), self.problem, self.samples_per_pair, self.seed, self.inlier_fraction,
                           self.near_fraction, self.threads) for i, rec in items]

    def pid(self) -> int:
        return os.getpid()


def label_pool(records: Sequence[Any], problem: str, samples_per_pair: int = 2048, seed: int = 0,
               inlier_fraction: float = 0.5, near_fraction: float = 0.0, engine: str = "threads", workers: int = 0,
               address: Optional[str] = None, chunk_size: int = 16, progress: bool = False,
               on_chunk: Optional[Callable[[int], None]] = None) -> List[Any]:
    """The per-pair labels of :func:`nefsac.train.dataset.build_pool` (which assembles the pool from them) on the
    engine: :func:`~nefsac.train.dataset.label_pair`'s result for every record, in the records' order, the same
    whatever the engine, ``workers`` or ``chunk_size``. Each thread or actor labels on one core."""
    bar = None
    if progress:
        try:
            from tqdm import tqdm  # noqa: PLC0415
            bar = tqdm(total=len(records), desc=f"labels {problem} ({engine})", leave=False)
        except ImportError:
            pass

    def chunk_done(n: int) -> None:
        if bar is not None:
            bar.update(n)
        if on_chunk is not None:
            on_chunk(n)

    init = (problem, int(samples_per_pair), int(seed), float(inlier_fraction), float(near_fraction), 1)
    try:
        return map_chunks(LabelWorker, init, list(enumerate(records)), engine=engine, workers=workers,
                          address=address, chunk_size=chunk_size, on_chunk=chunk_done,
                          local_worker=LabelWorker(*init) if engine == "threads" else None)
    finally:
        if bar is not None:
            bar.close()
