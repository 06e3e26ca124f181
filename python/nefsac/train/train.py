"""Training of the NeFSAC filter network (Cavalli et al., ECCV 2022, Sec. 3.2 and supplement).

Loss per batch (soft labels from :func:`nefsac.train.labels.branch_labels`)::

    sum_i X_i(B_i, l_i) + X_agg(prod_i B_i^w_i, l_1 l_2)

X_i is a class-weighted binary cross-entropy with soft labels: ``-(a_i l log p + b_i (1 - l) log(1 - p))`` with
``a_i = N / (2 P_i)``, ``b_i = N / (2 (N - P_i))`` from running (soft) counts of positives ``P_i`` over the ``N``
supervised samples of branch i (inverse class frequency). Branch 2 (pose) is supervised only on all-inlier samples
(mask), branch 3 (expert) only when the domain has an expert prior. The aggregate ``prod_i B_i^w_i`` is computed
from detached branch outputs so that its loss trains only the learned exponents ``w_i`` (kept >= 0).

Variants (``variant``): ``"expert"`` (3 branches; default for driving/photo), ``"no_expert"`` (B1, B2 only; w3 = 0),
``"no_branching"`` (one output trained on l1 l2 directly, w = (1, 0, 0)).

Adam, a validation split by pairs, early stopping on the validation loss, checkpoints of the best model, a
wall-clock budget, and a seed that makes a run deterministic (single-process CPU torch).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Dict, Optional

import numpy as np

from .dataset import Pool
from .labels import EXPERT_KEYS, branch_labels

__all__ = ["TrainConfig", "TrainResult", "train_model", "export_model", "VARIANTS"]

VARIANTS = ("expert", "no_expert", "no_branching")


@dataclass
class TrainConfig:
    problem: str = "E"
    domain: str = "driving"
    variant: str = "expert"
    width1: int = 32
    width2: int = 64
    width_head: int = 32
    batch_size: int = 2048
    lr: float = 2e-3
    weight_decay: float = 0.0
    max_epochs: int = 30
    max_steps: Optional[int] = None
    max_minutes: float = 15.0
    val_fraction: float = 0.1
    eval_every: int = 400             # steps between validations
    patience: int = 6                 # validations without improvement before stopping
    lr_decay_after: int = 3           # validations without improvement before halving the learning rate
    seed: int = 0
    threads: int = 2
    progress: bool = True
    checkpoint: Optional[str] = None  # path of the best-model checkpoint (torch state dict)
    init: Optional[str] = None        # start from this checkpoint of ours (fine-tuning); None: from scratch
    device: str = "auto"              # "auto": a CUDA GPU when torch sees one, else the CPU; or "cpu", "cuda:0"


@dataclass
class TrainResult:
    model: object
    history: list
    best_val_loss: float
    steps: int
    seconds: float
    config: dict
    aggr_weights: list = field(default_factory=list)


def _class_weighted_bce(logp, log1mp, l, mask, pos, tot):
    """Soft-label class-weighted BCE averaged over the supervised samples; pos/tot: running counts."""
    pos_frac = min(max(pos / max(tot, 1e-9), 1e-4), 1 - 1e-4)
    a, b = 0.5 / pos_frac, 0.5 / (1.0 - pos_frac)
    loss = -(a * l * logp + b * (1.0 - l) * log1mp) * mask
    return loss.sum() / mask.sum().clamp_min(1.0)


def _log1mexp(x):
    """log(1 - exp(x)) for x <= 0, stable."""
    import torch  # noqa: PLC0415
    x = x.clamp(max=-1e-7)
    return torch.where(x > -0.693, torch.log(-torch.expm1(x)), torch.log1p(-torch.exp(x)))


class _Objective:
    def __init__(self, variant: str, has_expert: bool):
        self.variant = variant
        self.has_expert = has_expert and variant == "expert"
        self.counts = np.zeros((4, 2))  # per branch (3) + aggregate: [positives, total]

    def __call__(self, net, x, l, mask, target, update_counts: bool):
        import torch  # noqa: PLC0415
        import torch.nn.functional as F  # noqa: PLC0415
        logits, _ = net(x)
        logp, log1mp = F.logsigmoid(logits), F.logsigmoid(-logits)
        if self.variant == "no_branching":
            mask = torch.zeros_like(mask)
            mask[:, 0] = 1.0
            l = l.clone()
            l[:, 0] = target
        elif not self.has_expert:
            mask = mask.clone()
            mask[:, 2] = 0.0
        if update_counts:
            self.counts[:3, 0] += (l * mask).sum(0).detach().cpu().numpy()
            self.counts[:3, 1] += mask.sum(0).detach().cpu().numpy()
        total = 0.0
        parts = []
        for i in range(3):
            if self.counts[i, 1] <= 0 or float(mask[:, i].sum()) == 0.0:
                parts.append(0.0)
                continue
            li = _class_weighted_bce(logp[:, i], log1mp[:, i], l[:, i], mask[:, i], *self.counts[i])
            total = total + li
            parts.append(float(li.detach()))
        if self.variant != "no_branching":
            w = net.aggr_weights
            log_s = (logp.detach() * w).sum(-1)
            if update_counts:
                self.counts[3] += (float(target.sum()), len(target))
            la = _class_weighted_bce(log_s, _log1mexp(log_s), target, torch.ones_like(target), *self.counts[3])
            total = total + la
            parts.append(float(la.detach()))
        else:
            parts.append(0.0)
        return total, parts


def _tensors(pool: Pool, domain: str):
    import torch  # noqa: PLC0415
    bl = branch_labels(pool.errors, domain)
    return (torch.from_numpy(np.ascontiguousarray(pool.inputs, dtype=np.float32)), torch.from_numpy(bl["l"]),
            torch.from_numpy(bl["mask"]), torch.from_numpy(bl["target"]))


def _split(pool: Pool, val_fraction: float, seed: int):
    rng = np.random.default_rng([seed, 5])
    n_pairs = len(pool.names)
    val_pairs = rng.permutation(n_pairs)[: max(1, int(round(n_pairs * val_fraction)))] if val_fraction > 0 else []
    is_val = np.isin(pool.pair_id, val_pairs)
    return pool.subset(~is_val), pool.subset(is_val)


def load_checkpoint(path) -> dict:
    """A training checkpoint (``--checkpoint`` output: ``{"state_dict": ..., "config": ..., ...}``), read with
    ``torch.load(weights_only=True)``: tensors and plain containers only, never an arbitrary pickled object (a
    checkpoint is a pickle; an untrusted one could otherwise run code). ValueError naming the file."""
    import torch  # noqa: PLC0415
    try:
        ck = torch.load(str(path), weights_only=True, map_location="cpu")
    except FileNotFoundError:
        raise
    except Exception as e:  # noqa: BLE001 - UnpicklingError (a payload refused), RuntimeError (not a checkpoint), ...
        raise ValueError(f"--init {path}: not a checkpoint of ours (tensors only; read with "
                         f"weights_only=True): {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}") from None
    if not isinstance(ck, dict) or not isinstance(ck.get("state_dict"), dict):
        raise ValueError(f"--init {path}: not a checkpoint of ours (no state_dict)")
    return ck


def train_model(pool: Pool, config: TrainConfig, val_pool: Optional[Pool] = None,
                log: Optional[Callable[[str], None]] = None,
                val_metric: Optional[Callable[[object], float]] = None) -> TrainResult:
    """Train a NeFSACNet on a labelled pool (split by pairs into train/validation unless ``val_pool`` is given).

    ``val_metric(net) -> float`` (higher is better; the net on the CPU in eval mode), when given, selects the
    checkpoint and drives early stopping instead of the validation loss (e.g. the filter precision on held-out
    training pairs: :func:`nefsac.train.precision.precision_metric`)."""
    import torch  # noqa: PLC0415

    from .model import NeFSACNet  # noqa: PLC0415
    if config.variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {config.variant!r}")
    if config.domain not in EXPERT_KEYS:
        raise ValueError(f"domain must be one of {tuple(EXPERT_KEYS)}, got {config.domain!r}")
    log = log or (lambda s: None)
    torch.manual_seed(config.seed)
    torch.set_num_threads(max(1, int(config.threads)))
    if val_pool is None:
        train_pool, val_pool = _split(pool, config.val_fraction, config.seed)
    else:
        train_pool = pool
    if len(train_pool) == 0:
        raise ValueError("empty training pool")
    xt, lt, mt, tt = _tensors(train_pool, config.domain)
    xv, lv, mv, tv = _tensors(val_pool, config.domain) if len(val_pool) else (None,) * 4

    m = {"E": 5, "F": 7}[config.problem]
    net = NeFSACNet(m, config.width1, config.width2, config.width_head)
    has_expert = EXPERT_KEYS[config.domain] is not None
    with torch.no_grad():
        if config.variant == "no_branching":
            net.aggr_weights.copy_(torch.tensor([1.0, 0.0, 0.0]))
        elif config.variant == "no_expert" or not has_expert:
            net.aggr_weights.copy_(torch.tensor([1.0, 1.0, 0.0]))
    if config.init:
        net.load_state_dict(load_checkpoint(config.init)["state_dict"])
    dev = resolve_device(config.device)
    net.to(dev)
    freeze_w = config.variant == "no_branching"
    w_mask = torch.tensor([1.0, 1.0, 1.0 if (has_expert and config.variant == "expert") else 0.0], device=dev)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    obj = _Objective(config.variant, has_expert)
    gen = torch.Generator().manual_seed(config.seed)

    N = len(xt)
    steps_per_epoch = max(1, N // config.batch_size)
    max_steps = config.max_steps or config.max_epochs * steps_per_epoch
    best, best_state, bad, since_decay = math.inf, None, 0, 0
    history = []
    t0 = time.time()
    step = 0
    bar = None
    if config.progress:
        try:
            from tqdm import tqdm  # noqa: PLC0415
            bar = tqdm(total=max_steps, desc=f"train {config.problem}/{config.domain}/{config.variant}", leave=False)
        except ImportError:
            bar = None
    stop = False
    running = []
    while not stop:
        perm = torch.randperm(N, generator=gen)
        for k in range(steps_per_epoch):
            idx = perm[k * config.batch_size:(k + 1) * config.batch_size]
            net.train()
            loss, parts = obj(net, *(a[idx].to(dev, non_blocking=True) for a in (xt, lt, mt, tt)),
                              update_counts=True)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if freeze_w:
                net.aggr_weights.grad = None
            else:
                net.aggr_weights.grad = net.aggr_weights.grad * w_mask
            opt.step()
            with torch.no_grad():
                net.aggr_weights.clamp_(min=0.0)
                net.aggr_weights.mul_(w_mask if not freeze_w else 1.0)
            running.append(float(loss.detach()))
            step += 1
            if bar is not None:
                bar.update(1)
            last = step >= max_steps or (time.time() - t0) > 60.0 * config.max_minutes
            if step % config.eval_every == 0 or last:
                vl = _validate(net, obj, xv, lv, mv, tv, device=dev) if xv is not None and len(xv) else float(np.mean(running))
                rec = {"step": step, "train_loss": float(np.mean(running)), "val_loss": vl}
                if val_metric is not None:
                    net.to("cpu")
                    net.eval()
                    metric = float(val_metric(net))
                    net.to(dev)
                    rec["val_metric"] = metric
                    vl = -metric   # selection below: lower is better
                rec.update({
                       "seconds": round(time.time() - t0, 1), "lr": opt.param_groups[0]["lr"],
                       "aggr_weights": [round(float(v), 4) for v in net.aggr_weights.detach()]})
                history.append(rec)
                running = []
                log(json.dumps(rec))
                if bar is not None:
                    bar.set_postfix(val=f"{vl:.4f}", best=f"{min(best, vl):.4f}")
                if vl < best - 1e-5:
                    best, bad, since_decay = vl, 0, 0
                    best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
                    if config.checkpoint:
                        Path(config.checkpoint).parent.mkdir(parents=True, exist_ok=True)
                        torch.save({"state_dict": best_state, "config": asdict(config), "step": step,
                                    "val_loss": vl}, config.checkpoint)
                else:
                    bad += 1
                    since_decay += 1
                    if since_decay >= config.lr_decay_after:
                        for g in opt.param_groups:
                            g["lr"] *= 0.5
                        since_decay = 0
                if bad >= config.patience:
                    stop = True
            if last:
                stop = True
            if stop:
                break
    if bar is not None:
        bar.close()
    if best_state is not None:
        net.load_state_dict(best_state)
    net.to("cpu")
    return TrainResult(model=net, history=history, best_val_loss=float(best), steps=step,
                       seconds=time.time() - t0, config=asdict(config),
                       aggr_weights=[float(v) for v in net.aggr_weights.detach()])


def resolve_device(device: str = "auto"):
    """The torch device to train on: "auto" picks a CUDA GPU when torch sees one, else the CPU."""
    import torch  # noqa: PLC0415
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError) as e:
        raise ValueError(f"device: {e}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device!r}: torch sees no CUDA GPU")
    return dev


def _validate(net, obj, xv, lv, mv, tv, batch=16384, device="cpu"):
    import torch  # noqa: PLC0415
    net.eval()
    tot, n = 0.0, 0
    with torch.no_grad():
        for s in range(0, len(xv), batch):
            loss, _ = obj(net, *(a[s:s + batch].to(device) for a in (xv, lv, mv, tv)), update_counts=False)
            b = len(xv[s:s + batch])
            tot += float(loss) * b
            n += b
    return tot / max(n, 1)


def export_model(result: TrainResult, path, data_summary: Optional[dict] = None, extra: Optional[dict] = None):
    """Write the trained model with :func:`nefsac.filter.save_weights` (versioned format, metadata)."""
    from ..filter import DEFAULT_NORMALIZATION, save_weights  # noqa: PLC0415
    cfg = result.config
    training = {
        "domain": cfg["domain"], "variant": cfg["variant"], "steps": result.steps,
        "seconds": round(result.seconds, 1), "best_val_loss": result.best_val_loss,
        "aggr_weights": result.aggr_weights, "seed": cfg["seed"], "batch_size": cfg["batch_size"],
        "lr": cfg["lr"], "date": time.strftime("%Y-%m-%d"),
        "labels": {"sampson_px": [2.0, 5.0], "pose_deg": [5.0, 30.0], "expert_deg": [5.0, 30.0],
                   "expert": EXPERT_KEYS[cfg["domain"]] if cfg["variant"] == "expert" else None},
        "data": data_summary or {},
        "history_tail": result.history[-3:],
    }
    if extra:
        training.update(extra)
    meta = {"problem": cfg["problem"], "input_normalization": DEFAULT_NORMALIZATION[cfg["problem"]],
            "widths": {"width1": cfg["width1"], "width2": cfg["width2"], "width_head": cfg["width_head"]},
            "training": training}
    return save_weights(path, result.model.to_arrays(), meta)
