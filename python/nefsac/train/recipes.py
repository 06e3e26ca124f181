"""Training recipes beyond one ``nefsac train`` call: the hard-motion curriculum of the shipped driving models.

The precision that matters is on hard pairs (pools under 1% good): the top of the ranking must push down the
samples that look right, one outlier among inliers, under motions a short real snippet does not show. The
curriculum fine-tunes a model in rounds; each round adds a pool of real-motion synthetic-structure pairs (KITTI
trajectories 02-05, 07-10: never sequence 06, whose frames 31-50 are the test set) with lower inlier ratios than
the last, longer gaps (3-14 frames), 500-3000 matches, and per pair 35% all-inlier samples, 30% hard negatives
(4 or 6 ground-truth inliers and one outlier) and 35% uniform samples, on top of the base pool of the model's first
training::

    python -m nefsac.train.recipes --problem E --init CK_STAGE2 --base-pool POOL_STAGE1 \\
        --rounds 1200:0.1-0.5,2400:0.05-0.4,3600:0.03-0.35,4800:0.02-0.3 --minutes 13,13,13,17 --out E_driving.npz

Each round starts from the previous round's best checkpoint (validation loss on 10% of the pairs).
The shipped photo E model is the earlier single-stage one fine-tuned so (``--init`` takes an exported ``.npz``;
``--base-pool photo:400,120,80`` builds the photo base pool, :func:`photo_base_pool`)::

    python -m nefsac.train.recipes --problem E --domain photo --init python/nefsac/models/E_photo.npz \\
        --base-pool photo:400,120,80 --rounds 800:0.08-0.5,1600:0.04-0.4 --minutes 11,13 --out E_photo.npz

``--extra-pool`` adds saved pools to every round; ``--real-kitti-from R`` adds the real KITTI 06 frames 0-30
pairs from round R on (the F model: ``--real-kitti-from 1``).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

__all__ = ["hard_motion_pool", "real_kitti_pool", "photo_base_pool", "checkpoint_from_export", "set_branch_exponents",
           "curriculum", "main"]


def real_kitti_pool(problem: str, frames=(0, 30), samples_per_pair: int = 1024, seed: int = 7, threads: int = 1):
    """All real KITTI 06 pairs of the training frames whose SIFT matches are cached (gaps 1-12, ratios 0.8 and
    0.9), 35% all-inlier, 30% hard-negative and 35% uniform samples per pair."""
    from .dataset import build_pool, kitti_pairs  # noqa: PLC0415
    recs = []
    for ratio in (0.8, 0.9):
        recs += kitti_pairs(frames, range(1, 13), ratio=ratio, cache="only")
    return build_pool(recs, problem, samples_per_pair, seed=seed, inlier_fraction=0.35, near_fraction=0.3,
                      threads=threads)


def photo_base_pool(problem: str, poses: int = 400, synthetic: int = 120, generic: int = 80,
                    samples_per_pair: int = 1024, seed: int = 0, threads: int = 1):
    """The base pool of the photo curriculum: ``poses`` YFCC / MegaDepth relative poses with synthetic
    photo-collection structure, ``synthetic`` synthetic photo scenes and ``generic`` generic synthetic scenes (all
    with SIFT-like outliers), half the samples among the ground-truth inliers, half uniform."""
    from .dataset import build_pool, pose_pairs, synthetic_pairs  # noqa: PLC0415
    recs = pose_pairs("photo", poses, seed=seed)
    if not recs:
        raise FileNotFoundError("no real-motion poses found (../shared/data/poses-only; set NEFSAC_SHARED)")
    recs += synthetic_pairs("photo", synthetic, seed=seed) + synthetic_pairs("generic", generic, seed=seed)
    return build_pool(recs, problem, samples_per_pair, seed=seed, threads=threads)


def checkpoint_from_export(npz: str, out: str) -> str:
    """A training checkpoint (``--init``) from an exported model of ours (a shipped ``.npz``): fine-tuning a
    shipped model without its original checkpoint."""
    import numpy as np  # noqa: PLC0415
    import torch  # noqa: PLC0415

    from ..filter import load_weights  # noqa: PLC0415 - the checked reader (no pickle, headers first)
    from .model import NeFSACNet  # noqa: PLC0415
    arrays, meta = load_weights(npz)
    net = NeFSACNet.from_arrays(dict(arrays, __meta__=meta))
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    torch.save({"state_dict": net.state_dict()}, out)
    return out


def set_branch_exponents(npz: str, out: str, scale: Sequence[float], note: str, date: str = "") -> str:
    """A copy of an exported model whose aggregation exponents w (``aggr_weights``) are multiplied by ``scale``
    per branch (Sampson, pose, expert), the learned ones kept in the metadata (``calibration``). The product
    prod B_i^w_i is trained against the labels' product; the sampler ranks by it. Used on the photo models:
    their pose branch (w_1 ~0.35-0.43) ranked the all-inlier samples 2-4x worse at deep fractions than the
    Sampson branch alone (see the model cards). Needs no torch."""
    import numpy as np  # noqa: PLC0415

    from ..filter import load_weights, save_weights  # noqa: PLC0415
    if len(scale) != 3 or not all(float(x) >= 0.0 for x in scale):
        raise ValueError("scale must be three non-negative factors (Sampson, pose, expert)")
    arrays, meta = load_weights(npz)
    arrays = dict(arrays)
    learned = [float(x) for x in arrays["aggr_weights"]]
    arrays["aggr_weights"] = (arrays["aggr_weights"] * np.asarray(scale, dtype=np.float32)).astype(np.float32)
    meta = dict(meta)
    meta["calibration"] = {"learned_aggr_weights": learned, "scale": [float(x) for x in scale], "note": note,
                           "date": date}
    return str(save_weights(out, arrays, meta))


def hard_motion_pool(problem: str, pairs: int, inlier_ratio: Tuple[float, float], domain: str = "driving",
                     gaps: Sequence[int] = range(3, 15), points: Tuple[int, int] = (500, 3000), seed: int = 5,
                     pool_seed: int = 9, samples_per_pair: int = 1024, inlier_fraction: float = 0.35,
                     near_fraction: float = 0.3, threads: int = 1):
    """A labelled pool of ``pairs`` hard real-motion synthetic-structure pairs (see the module docstring)."""
    from .dataset import build_pool, pose_pairs  # noqa: PLC0415
    recs = pose_pairs(domain, pairs, seed=seed, gaps=gaps, inlier_ratio=inlier_ratio, points=points)
    if not recs:
        raise FileNotFoundError("no real-motion poses found (../shared/data/poses-only; set NEFSAC_SHARED)")
    return build_pool(recs, problem, samples_per_pair, seed=pool_seed, inlier_fraction=inlier_fraction,
                      near_fraction=near_fraction, threads=threads)


def curriculum(problem: str, init: str, base_pool: str, rounds: Sequence[Tuple[int, Tuple[float, float]]],
               minutes: Sequence[float], out: str, workdir: str, extra_pools: Sequence[str] = (), lr=5e-4,
               domain: str = "driving", threads: int = 1, log=print, real_kitti_from: Optional[int] = None
               ) -> List[dict]:
    """Runs the rounds; writes each round's checkpoint and export to ``workdir`` and the last export to ``out``.
    ``real_kitti_from``: from that round on, :func:`real_kitti_pool` joins the pool. ``lr``: one learning rate, or
    one per round."""
    from .dataset import Pool  # noqa: PLC0415
    from .train import TrainConfig, export_model, train_model  # noqa: PLC0415
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    base = Pool.load(base_pool)
    extra = [Pool.load(p) for p in extra_pools]
    ckpt, history, real = init, [], None
    for r, ((pairs, ir), mins) in enumerate(zip(rounds, minutes)):
        t0 = time.time()
        hard = hard_motion_pool(problem, pairs, ir, domain=domain, threads=threads)
        if real_kitti_from is not None and r >= real_kitti_from and real is None:
            real = real_kitti_pool(problem, threads=threads)
        pool = Pool.concat([base, hard] + extra + ([real] if real is not None else []))
        log(f"round {r}: {pairs} pairs, inlier ratio {ir[0]}-{ir[1]}: pool {len(pool)} samples ({time.time() - t0:.0f} s)")
        nxt = str(work / f"ckpt_{problem}_round{r}.pt")
        lr_r = lr[r] if isinstance(lr, (list, tuple)) else lr
        cfg = TrainConfig(problem=problem, domain=domain, lr=lr_r, max_minutes=mins, max_epochs=1000, threads=threads,
                          progress=False, checkpoint=nxt, init=ckpt, eval_every=200, patience=8, batch_size=2048)
        res = train_model(pool, cfg, log=lambda s: log(s))
        summary = {"recipe": "nefsac.train.recipes.curriculum", "round": r, "rounds": [[p, list(i)] for p, i in rounds],
                   "minutes": list(minutes), "init": init, "base_pool": base.summary, "hard_pool": hard.summary,
                   "extra_pools": [p.summary for p in extra], "lr": lr_r, "samples": len(pool),
                   "real_kitti_pool": real.summary if real is not None else None,
                   "near_fraction": 0.3, "inlier_fraction": 0.35}
        export_model(res, work / f"{problem}_round{r}.npz", summary)
        history.append({"round": r, "steps": res.steps, "best_val_loss": res.best_val_loss, "seconds": res.seconds})
        ckpt = nxt
    export_model(res, out, summary)
    return history


def _rounds(s: str):
    out = []
    for item in s.split(","):
        n, ir = item.split(":")
        lo, hi = ir.split("-")
        out.append((int(n), (float(lo), float(hi))))
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m nefsac.train.recipes", description=__doc__.splitlines()[0])
    ap.add_argument("--problem", choices=("E", "F"), required=True)
    ap.add_argument("--domain", default="driving", choices=("driving", "photo"))
    ap.add_argument("--init", required=True, help="checkpoint to start from (nefsac train --checkpoint), or an "
                    "exported model of ours (.npz, e.g. a shipped one)")
    ap.add_argument("--base-pool", required=True, help="pool of the first training (nefsac train --save-pool), or "
                    "'photo:POSES,SYNTHETIC,GENERIC' to build the photo base pool (photo_base_pool)")
    ap.add_argument("--rounds", required=True, help="PAIRS:LO-HI,... hard pairs and inlier-ratio range per round")
    ap.add_argument("--minutes", required=True, help="training minutes per round, comma-separated")
    ap.add_argument("--extra-pool", default="", help="saved pools added to every round, comma-separated")
    ap.add_argument("--real-kitti-from", type=int, default=None,
                    help="from this round on, add the real KITTI 06 frames 0-30 pairs (cached matches)")
    ap.add_argument("--lr", default="5e-4", help="learning rate, or one per round (comma-separated)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--workdir", default="nefsac-curriculum")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    rounds = _rounds(a.rounds)
    mins = [float(v) for v in a.minutes.split(",")]
    if len(mins) != len(rounds):
        ap.error("--minutes needs one value per round")
    lrs = [float(v) for v in a.lr.split(",")]
    if len(lrs) not in (1, len(rounds)):
        ap.error("--lr needs one value or one per round")
    init, base = a.init, a.base_pool
    if init.endswith(".npz"):
        init = checkpoint_from_export(init, str(Path(a.workdir) / f"init_{a.problem}.pt"))
    if base.startswith("photo:"):
        fields = base[len("photo:"):].split(",")
        if len(fields) != 3 or not all(f.strip().isdigit() for f in fields):
            ap.error(f"--base-pool photo:POSES,SYNTHETIC,GENERIC needs three counts, got {base!r}")
        counts = [int(f) for f in fields]
        pool = photo_base_pool(a.problem, *counts, threads=max(1, a.threads))
        base = str(Path(a.workdir) / f"base_{a.problem}_photo.npz")
        pool.save(base)
    hist = curriculum(a.problem, init, base, rounds, mins, a.out, a.workdir,
                      [p for p in a.extra_pool.split(",") if p], lrs if len(lrs) > 1 else lrs[0], a.domain, a.threads,
                      log=lambda s: print(s, file=sys.stderr, flush=True), real_kitti_from=a.real_kitti_from)
    print(json.dumps(hist))
    return 0


if __name__ == "__main__":
    sys.exit(main())
