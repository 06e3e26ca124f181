"""Distillation of a NeFSAC filter into a narrower network (a cheaper scorer with the teacher's ranking).

The sample filter's cost in the RANSAC loop is the network's: on hard pairs scoring takes about half of an E estimate
and two thirds of an F one (bench/results). The bulk of a cached score is mlp2's second layer, width2^2
multiply-adds per point and image order, so halving width2 cuts the arithmetic about 3.5x. A narrow network trained
from the labels alone would need the teachers' whole curriculum; instead the student learns the teacher's outputs
on the samples the loop scores: its three branch logits, and the ranking score prod B_i^w_i with the teacher's
aggregation exponents w (copied, frozen), on the teacher's own kind of data.

* :func:`distill_records`: the training pairs of a domain (real motion with synthetic structure at ordinary and
  low inlier ratios, synthetic scenes, and for driving the real KITTI 06 training frames 0-30), never the
  benchmark's scenes or the held-out photo poses;
* :func:`distill_inputs`: minimal samples of those pairs in the model's input convention (uniform, all-inlier and
  hard negatives: m - 1 inliers and one outlier, the samples a filter must rank apart at the top);
* :func:`distill`: the student, trained by Adam with a cosine learning rate for a time budget; the loss is a Huber
  loss on the teacher's logits (clipped to +-15: below that the samples are hopeless whatever the exact value) plus
  a squared error on the log-score, both weighted 5x on the teacher's top decile of each batch (the top of the
  ranking is what the sampler examines);
* ``python -m nefsac.train.distill --teacher E_photo --domain photo --out E_photo_w32.npz``: the command line.

Needs torch (the ``train`` extra).
"""
from __future__ import annotations

import argparse
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

__all__ = ["DistillConfig", "DistillResult", "distill_records", "distill_inputs", "teacher_outputs", "distill",
           "export_student", "main"]


@dataclass
class DistillConfig:
    width1: int = 32
    width2: int = 32
    width_head: int = 32
    minutes: float = 10.0          # training time budget (wall clock)
    max_steps: int = 0             # 0: no limit but the budget
    batch_size: int = 2048
    lr: float = 2e-3               # peak learning rate (cosine decay to lr / 100 over the budget)
    top_weight: float = 5.0        # weight of the teacher's top decile of each batch
    logit_clip: float = 15.0
    score_weight: float = 0.5      # weight of the log-score term against the logit term
    val_fraction: float = 0.05
    seed: int = 0
    threads: int = 1
    copy_mlp1: bool = True         # start the student's mlp1 from the teacher's (same width1 only)
    point_symmetric: bool = False  # the point-symmetric student (NeFSACNet(point_symmetric=True)): half the work


@dataclass
class DistillResult:
    model: object                  # NeFSACNet
    steps: int
    seconds: float
    val_loss: float
    val_top_overlap: float         # share of the teacher's top 1/40 of the validation samples in the student's
    history: List[dict] = field(default_factory=list)


def distill_records(domain: str, scale: float = 1.0, seed: int = 31) -> list:
    """Training pairs of ``domain`` ('photo' or 'driving'); ``scale`` multiplies every count."""
    from .dataset import kitti_pairs, pose_pairs, synthetic_pairs  # noqa: PLC0415
    n = lambda k: max(1, int(round(k * scale)))  # noqa: E731
    if domain == "photo":
        recs = pose_pairs("photo", n(500), seed=seed)
        recs += pose_pairs("photo", n(300), seed=seed + 1, inlier_ratio=(0.04, 0.4))
        recs += synthetic_pairs("photo", n(150), seed=seed) + synthetic_pairs("generic", n(150), seed=seed)
    elif domain == "driving":
        recs = pose_pairs("driving", n(400), seed=seed)
        recs += pose_pairs("driving", n(300), seed=seed + 1, gaps=range(3, 15), inlier_ratio=(0.04, 0.4))
        recs += synthetic_pairs("driving", n(150), seed=seed)
        for ratio in (0.8, 0.9):  # real KITTI 06 training frames (SIFT matches, cached)
            recs += kitti_pairs((0, 30), range(1, 13), ratio=ratio)[:: max(1, int(round(1 / scale)))]
    else:
        raise ValueError(f"domain must be 'photo' or 'driving', got {domain!r}")
    if not recs:
        raise FileNotFoundError("no training pairs (../shared/data/poses-only; set NEFSAC_SHARED)")
    return recs


def distill_inputs(records: Sequence, problem: str, samples_per_pair: int = 2048, seed: int = 0,
                   inlier_fraction: float = 0.25, near_fraction: float = 0.25) -> np.ndarray:
    """(N, m, 4) float32 minimal samples of ``records`` in the model's input convention."""
    from .dataset import draw_pool_samples, pair_inputs  # noqa: PLC0415
    from .labels import SAMPLE_SIZE  # noqa: PLC0415
    m = SAMPLE_SIZE[problem]
    out = []
    for pi, rec in enumerate(records):
        if rec.n < m + 2:
            continue
        rng = np.random.default_rng([seed, pi])
        s = draw_pool_samples(rec, m, samples_per_pair, rng, inlier_fraction, near_fraction)
        out.append(pair_inputs(rec, problem)[s])
    if not out:
        raise ValueError("distill_inputs: no pair has enough correspondences")
    return np.ascontiguousarray(np.concatenate(out), dtype=np.float32)


def teacher_outputs(teacher, inputs: np.ndarray, batch: int = 65536):
    """(logits (N, 3), log-score (N,)) of a teacher NeFSACNet (float32, no grad)."""
    import torch  # noqa: PLC0415
    zs, ls = [], []
    teacher.eval()
    with torch.no_grad():
        for b0 in range(0, len(inputs), batch):
            z, s = teacher(torch.from_numpy(inputs[b0:b0 + batch]))
            zs.append(z.numpy())
            ls.append(s.numpy())
    return np.concatenate(zs).astype(np.float32), np.concatenate(ls).astype(np.float32)


def _load_teacher(name_or_path: str):
    from ..filter import SampleFilter  # noqa: PLC0415
    from .model import NeFSACNet  # noqa: PLC0415
    filt = SampleFilter.load(name_or_path)
    return filt, NeFSACNet.from_arrays(filt.arrays, filt.sample_size, point_symmetric=filt.point_symmetric)


def distill(teacher, inputs: np.ndarray, config: DistillConfig = DistillConfig(), log=print) -> DistillResult:
    """Train a student of ``config``'s widths on the outputs of ``teacher`` (a NeFSACNet) over ``inputs``."""
    import torch  # noqa: PLC0415

    from .model import NeFSACNet  # noqa: PLC0415
    cfg = config
    torch.set_num_threads(max(1, int(cfg.threads)))
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    zt, lt = teacher_outputs(teacher, inputs)
    m = inputs.shape[1]
    student = NeFSACNet(m, cfg.width1, cfg.width2, cfg.width_head, point_symmetric=cfg.point_symmetric)
    with torch.no_grad():
        student.aggr_weights.copy_(teacher.aggr_weights.detach())
        if cfg.copy_mlp1 and cfg.width1 == teacher.width1:
            student.mlp1.load_state_dict(teacher.mlp1.state_dict())
    student.aggr_weights.requires_grad_(False)
    perm = rng.permutation(len(inputs))
    nv = max(1, int(len(inputs) * cfg.val_fraction))
    val, tr = perm[:nv], perm[nv:]
    X = torch.from_numpy(inputs)
    Zt = torch.from_numpy(np.clip(zt, -cfg.logit_clip, cfg.logit_clip))
    Lt = torch.from_numpy(np.maximum(lt, -3.0 * cfg.logit_clip))
    params = [p for p in student.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=cfg.lr)

    def loss_of(idx):
        xb, zb, lb = X[idx], Zt[idx], Lt[idx]
        z, ls = student(xb)
        thr = torch.quantile(lb, 0.9)
        w = 1.0 + (cfg.top_weight - 1.0) * (lb >= thr).to(z.dtype)
        zl = torch.nn.functional.huber_loss(z.clamp(-cfg.logit_clip, cfg.logit_clip), zb, reduction="none",
                                            delta=1.0).sum(1)
        sl = (ls.clamp(min=-3.0 * cfg.logit_clip) - lb) ** 2
        return ((zl + cfg.score_weight * sl) * w).sum() / w.sum()

    budget = cfg.minutes * 60.0
    t0 = time.time()
    step, history = 0, []
    order, cursor = rng.permutation(tr), 0
    while True:
        elapsed = time.time() - t0
        if elapsed >= budget or (cfg.max_steps and step >= cfg.max_steps):
            break
        frac = min(1.0, elapsed / budget) if not cfg.max_steps else step / cfg.max_steps
        for g in opt.param_groups:
            g["lr"] = cfg.lr * (0.01 + 0.99 * 0.5 * (1.0 + math.cos(math.pi * frac)))
        if cursor + cfg.batch_size > len(order):
            order, cursor = rng.permutation(tr), 0
        idx = torch.from_numpy(order[cursor:cursor + cfg.batch_size])
        cursor += cfg.batch_size
        student.train()
        opt.zero_grad()
        loss = loss_of(idx)
        loss.backward()
        opt.step()
        step += 1
        if step % 500 == 0:
            history.append({"step": step, "seconds": round(time.time() - t0, 1), "loss": float(loss.detach())})
            log(f"distill step {step} {time.time() - t0:.0f}s loss {float(loss.detach()):.4f}")
    student.eval()
    with torch.no_grad():
        vidx = torch.from_numpy(val[:200000])
        val_loss = float(loss_of(vidx))
        _, ls = student(X[vidx])
        k = max(1, len(vidx) // 40)
        a = set(np.argsort(-Lt[vidx].numpy())[:k].tolist())
        b = set(np.argsort(-ls.numpy())[:k].tolist())
    return DistillResult(student, step, time.time() - t0, val_loss, len(a & b) / k, history)


def export_student(result: DistillResult, path, teacher_filter, config: DistillConfig, data: Optional[dict] = None):
    """Write the student with :func:`nefsac.filter.save_weights` (the teacher's problem and input convention)."""
    from ..filter import save_weights  # noqa: PLC0415
    net = result.model
    meta = {"problem": teacher_filter.problem, "input_normalization": teacher_filter.input_normalization,
            "widths": {"width1": net.width1, "width2": net.width2, "width_head": net.width_head},
            "point_symmetric": bool(net.point_symmetric),
            "training": {"distilled_from": Path(teacher_filter.path).stem if teacher_filter.path else "arrays",
                         "config": asdict(config), "steps": result.steps, "seconds": round(result.seconds, 1),
                         "val_loss": result.val_loss, "val_top40_overlap": result.val_top_overlap,
                         "aggr_weights": [float(x) for x in net.aggr_weights.detach()],
                         "date": time.strftime("%Y-%m-%d"), "data": data or {},
                         "history_tail": result.history[-3:]}}
    return save_weights(path, net.to_arrays(), meta)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m nefsac.train.distill", description=__doc__.split("\n")[0])
    ap.add_argument("--teacher", required=True, help="a shipped model name (E_photo ...) or an exported .npz")
    ap.add_argument("--domain", required=True, choices=["photo", "driving"])
    ap.add_argument("--out", required=True)
    ap.add_argument("--width2", type=int, default=32)
    ap.add_argument("--width-head", type=int, default=32)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--max-steps", type=int, default=0)
    ap.add_argument("--scale", type=float, default=1.0, help="multiplies the number of training pairs")
    ap.add_argument("--samples-per-pair", type=int, default=2048)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--point-symmetric", action="store_true",
                    help="the point-symmetric student: mlp1 summed over both image orders, one pass (half the work)")
    a = ap.parse_args(argv)
    tf, teacher = _load_teacher(a.teacher)
    t0 = time.time()
    recs = distill_records(a.domain, scale=a.scale)
    X = distill_inputs(recs, tf.problem, a.samples_per_pair, seed=a.seed)
    print(f"{len(recs)} pairs, {len(X)} samples ({time.time() - t0:.0f} s)")
    cfg = DistillConfig(width2=a.width2, width_head=a.width_head, minutes=a.minutes, max_steps=a.max_steps, lr=a.lr,
                        seed=a.seed, threads=a.threads, point_symmetric=a.point_symmetric)
    res = distill(teacher, X, cfg)
    sources: Dict[str, int] = {}
    for r in recs:
        sources[r.source] = sources.get(r.source, 0) + 1
    out = export_student(res, a.out, tf, cfg, data={"pairs": len(recs), "samples": int(len(X)), "sources": sources,
                                                     "samples_per_pair": a.samples_per_pair, "scale": a.scale})
    print(f"wrote {out}: {res.steps} steps, {res.seconds:.0f} s, val loss {res.val_loss:.4f}, "
          f"top-1/40 overlap with the teacher {res.val_top_overlap:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
