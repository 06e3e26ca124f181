"""Training of the correspondence prior: a per-correspondence inlier classifier (beyond the paper).

The NeFSAC filter ranks minimal samples; the vote-guided batches (README "Vote-guided batches") turn its rankings
into per-correspondence sampling weights, but the votes carry little information per point: on synthetic F scenes
at inlier ratio 0.3 an inlier is voted for only ~1.35x as often as an outlier (the top 1/40 of random 7-point
samples hold ~2 inliers), so the weights sharpen slowly. A network that sees every correspondence at once can
tell inliers apart directly: a context-normalised PointNet (Yi, Trulls, Ono, Lepetit, Salzmann, Fua, "Learning to
Find Good Correspondences", CVPR 2018). Each layer is a per-correspondence linear map followed by context
normalisation (each channel centred and scaled over the correspondences of the pair), batch normalisation and a
ReLU, in residual blocks of two such layers; the output is one inlier logit per correspondence.

    input (n, 4) in the filter's convention -> Linear(4, C) -> blocks x [x + (L-CN-BN-ReLU)^2 (x)] -> Linear(C, 1)

In the estimator its probabilities, squared, weight the guided half of the filter's batches from the first batch
on (``RansacOptions.filter_prior``; runtime: :mod:`nefsac.prior`, native inference).

Training data: the filters' own sources, never the benchmark's scenes, KITTI 06, or the held-out photo poses:
synthetic driving, photo and generic scenes and real relative motion with synthetic structure (KITTI 02-10 but 06,
YFCC and MegaDepth training poses), with SIFT-like outliers (near misses, repeated texture, other keypoints'
matches, uniform; :func:`nefsac.train.dataset.sift_like_outliers`) at inlier ratios 0.05-0.9 and 0.3-1.5 px of
noise. Labels: Sampson error against the ground-truth pose under 2 px. Loss: class-balanced binary cross-entropy.

    python -m nefsac.train.prior --problem F --minutes 10 --out python/nefsac/models/prior_F.npz

Needs torch (the ``train`` extra).
"""
from __future__ import annotations

import argparse
import datetime
import time
from pathlib import Path
from typing import List, Optional, Sequence

import numpy as np

__all__ = ["PriorNet", "prior_records", "train_prior", "export_prior", "main"]


def _torch():
    import torch  # noqa: PLC0415
    return torch


def _build(width: int, blocks: int):
    torch = _torch()
    nn = torch.nn

    class ContextNorm(nn.Module):
        """Each channel centred and scaled over the correspondences of its pair (population std + 1e-3)."""

        def forward(self, x):  # (B, C, n)
            mu = x.mean(2, keepdim=True)
            sd = (x - mu).pow(2).mean(2, keepdim=True).sqrt()
            return (x - mu) / (sd + 1e-3)

    class Block(nn.Module):
        def __init__(self, c):
            super().__init__()
            self.lin = nn.ModuleList([nn.Conv1d(c, c, 1, bias=False) for _ in range(2)])
            self.bn = nn.ModuleList([nn.BatchNorm1d(c) for _ in range(2)])
            self.cn = ContextNorm()

        def forward(self, x):
            h = x
            for lin, bn in zip(self.lin, self.bn):
                h = torch.relu(bn(self.cn(lin(h))))
            return x + h

    class PriorNet(nn.Module):
        """(B, 4, n) correspondences -> (B, n) inlier logits."""

        def __init__(self):
            super().__init__()
            self.inp = nn.Conv1d(4, width, 1)
            self.blocks = nn.ModuleList([Block(width) for _ in range(blocks)])
            self.out = nn.Conv1d(width, 1, 1)
            self.width, self.nblocks = width, blocks

        def forward(self, x):
            x = self.inp(x)
            for b in self.blocks:
                x = b(x)
            return self.out(x)[:, 0]

    return PriorNet()


def PriorNet(width: int = 32, blocks: int = 6):  # noqa: N802 (a factory: torch is imported on use)
    """The correspondence prior network (torch), ``width`` channels, ``blocks`` residual blocks."""
    return _build(width, blocks)


def prior_records(count: int, seed: int = 0, inlier_ratio=(0.05, 0.9)) -> List:
    """Training pairs: a third synthetic scenes (driving, photo, generic in turn), two thirds real motion with
    synthetic structure (driving: KITTI 02-10 but 06; photo: YFCC / MegaDepth training poses), SIFT-like outliers."""
    from .dataset import pose_pairs, synthetic_record  # noqa: PLC0415
    rng = np.random.default_rng([seed, 41])
    kinds = ("driving", "photo", "generic")
    recs = (synthetic_record(rng, kinds[i % 3], "driving" if i % 3 == 0 else "photo",
                             f"synthetic/{kinds[i % 3]}/{seed}/{i}", inlier_ratio) for i in range(count // 3))
    out = [r for r in recs if r is not None]
    rest = count - len(out)
    out += pose_pairs("driving", rest // 2, seed=seed, inlier_ratio=inlier_ratio)
    out += pose_pairs("photo", rest - rest // 2, seed=seed, inlier_ratio=inlier_ratio, split="train")
    return out


def _tensors(records, problem: str):
    from .dataset import ground_truth_inliers, pair_inputs  # noqa: PLC0415
    X, Y = [], []
    for r in records:
        y = ground_truth_inliers(r, 2.0)
        if r.n < 50 or y.sum() < 8:
            continue
        X.append(pair_inputs(r, problem).astype(np.float32))
        Y.append(y.astype(np.float32))
    return X, Y


def _batch(X, Y, rng, pairs: int, n_range=(200, 1500)):
    n = int(rng.integers(*n_range))
    xs, ys = [], []
    for j in rng.integers(0, len(X), pairs):
        m = len(X[j])
        pick = rng.choice(m, n, replace=m < n)
        xs.append(X[j][pick].T)
        ys.append(Y[j][pick])
    return np.stack(xs), np.stack(ys)


def _auc(logit, y):
    ranks = np.empty(len(logit))
    ranks[np.argsort(logit, kind="stable")] = np.arange(len(logit))
    p = y.sum()
    return float((ranks[y > 0].sum() - p * (p - 1) / 2) / (p * (len(y) - p)))


def evaluate(net, X, Y) -> dict:
    """Mean ROC AUC of the logits per pair, and the inlier mass of the squared-probability weights over the
    inlier ratio (the gain a guided draw gets per point)."""
    torch = _torch()
    net.eval()
    aucs, gains = [], []
    with torch.no_grad():
        for x, y in zip(X, Y):
            lg = net(torch.from_numpy(x.T[None].copy()))[0].numpy().astype(np.float64)
            aucs.append(_auc(lg, y))
            w = 1.0 / (1.0 + np.exp(-np.clip(lg, -30, 30))) ** 2
            gains.append((w * y).sum() / w.sum() / y.mean())
    return {"auc": float(np.mean(aucs)), "mass_gain": float(np.mean(gains))}


def train_prior(problem: str, minutes: float = 10.0, width: int = 32, blocks: int = 6, pairs: int = 6000,
                batch_pairs: int = 8, lr: float = 1e-3, seed: int = 0, log=print):
    """Trains a prior for ``problem`` ("E": K^-1-normalised inputs, "F": each image scaled to [-1, 1]) for a time
    budget (Adam, cosine learning rate). Returns (net, info)."""
    torch = _torch()
    torch.manual_seed(seed)
    t0 = time.time()
    X, Y = _tensors(prior_records(pairs, seed=seed), problem)
    Xv, Yv = _tensors(prior_records(120, seed=seed + 1000), problem)
    log(f"prior {problem}: {len(X)} training pairs, {len(Xv)} validation pairs ({time.time() - t0:.0f} s)")
    net = PriorNet(width, blocks)
    opt = torch.optim.Adam(net.parameters(), lr)
    rng = np.random.default_rng(seed)
    budget = minutes * 60.0
    t1 = time.time()
    it = 0
    while time.time() - t1 < budget:
        frac = (time.time() - t1) / budget
        for g in opt.param_groups:
            g["lr"] = lr * 0.5 * (1.0 + np.cos(np.pi * frac))
        xb, yb = _batch(X, Y, rng, batch_pairs)
        x, y = torch.from_numpy(xb), torch.from_numpy(yb)
        net.train()
        logit = net(x)
        pos = y.mean(1, keepdim=True).clamp(0.01, 0.99)
        w = torch.where(y > 0, 0.5 / pos, 0.5 / (1 - pos))
        loss = (torch.nn.functional.binary_cross_entropy_with_logits(logit, y, reduction="none") * w).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        it += 1
        if it % 500 == 0:
            ev = evaluate(net, Xv, Yv)
            log(f"  it {it} {time.time() - t1:.0f} s loss {loss.item():.3f} val AUC {ev['auc']:.3f} "
                f"mass gain {ev['mass_gain']:.2f}")
    ev = evaluate(net, Xv, Yv)
    info = {"iterations": it, "minutes": minutes, "pairs": len(X), "validation": ev, "seed": seed,
            "batch_pairs": batch_pairs, "lr": lr}
    log(f"prior {problem}: {it} iterations, validation AUC {ev['auc']:.3f}, mass gain {ev['mass_gain']:.2f}")
    return net, info


def to_arrays(net) -> dict:
    """The exported arrays: batch normalisation (eval mode) folded into a per-channel scale and shift."""
    arr = {"in.weight": net.inp.weight.detach().numpy()[:, :, 0], "in.bias": net.inp.bias.detach().numpy(),
           "out.weight": net.out.weight.detach().numpy()[0, :, 0], "out.bias": net.out.bias.detach().numpy()}
    for b, blk in enumerate(net.blocks):
        for j in range(2):
            bn = blk.bn[j]
            a = (bn.weight / torch_sqrt(bn.running_var + bn.eps)).detach().numpy()
            c = (bn.bias - bn.running_mean * (bn.weight / torch_sqrt(bn.running_var + bn.eps))).detach().numpy()
            arr[f"block{b}.{j}.weight"] = blk.lin[j].weight.detach().numpy()[:, :, 0]
            arr[f"block{b}.{j}.scale"] = a
            arr[f"block{b}.{j}.shift"] = c
    return {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in arr.items()}


def torch_sqrt(x):
    return _torch().sqrt(x)


def export_prior(net, path, problem: str, info: Optional[dict] = None) -> Path:
    from ..prior import save_prior  # noqa: PLC0415
    meta = {"problem": problem, "input_normalization": "camera" if problem == "E" else "image_unit",
            "width": int(net.width), "blocks": int(net.nblocks),
            "training": {**(info or {}), "date": datetime.date.today().isoformat(),
                         "recipe": "python -m nefsac.train.prior"}}
    return save_prior(path, to_arrays(net), meta)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problem", choices=["E", "F"], required=True)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--width", type=int, default=32)
    ap.add_argument("--blocks", type=int, default=6)
    ap.add_argument("--pairs", type=int, default=6000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--checkpoint", default="", help="also save the torch state dict here")
    args = ap.parse_args(argv)
    _torch().set_num_threads(1)
    net, info = train_prior(args.problem, args.minutes, args.width, args.blocks, args.pairs, seed=args.seed)
    if args.checkpoint:
        _torch().save(net.state_dict(), args.checkpoint)
    print("wrote", export_prior(net, args.out, args.problem, info))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
