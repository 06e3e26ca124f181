"""PyTorch NeFSAC scoring network (training side; the runtime package never imports torch).

Same architecture and parameter names as the authors' model (Cavalli et al., ECCV 2022), so that
``to_arrays()`` / ``from_arrays()`` round-trip with the reference ``.npz`` files and with
``nefsac.filter.save_weights`` / ``SampleFilter`` (the native float32 inference):

    mlp1:    Linear(4, w1), LReLU, Linear(w1, w1), LReLU               per point
    pool:    [f_i, max_i f_i]                                          (2*w1 per point)
    mlp2:    Linear(2*w1, w2), LReLU, Linear(w2, w2), LReLU            per point, then max over points
    swap:    max(extract(x1, y1, x2, y2), extract(x2, y2, x1, y1))
    mlp_fin: Linear(w2, wh), LReLU, Linear(wh, 3)                      -> 3 branch logits
    log_score = sum_i aggr_weights[i] * log_sigmoid(logit_i)

LeakyReLU slope 0.01. Default widths (32, 64, 32) give 11,718 parameters.

``point_symmetric=True`` (beyond the paper; the distilled ``F_driving_fast``): the swap per correspondence instead,
``f_i = mlp1(x_i) + mlp1(swap(x_i))``, then one pass of pool, mlp2 and max: the same arrays, invariant by
construction, half the per-sample arithmetic (``point_symmetric`` in the weight file's ``__meta__``).
"""
from __future__ import annotations

from typing import Any, Dict, Mapping, Optional, Tuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["NeFSACNet", "ARRAY_KEYS", "DEFAULT_PARAM_COUNT"]

ARRAY_KEYS = (
    "aggr_weights",
    "mlp1.layers.0.weight", "mlp1.layers.0.bias", "mlp1.layers.1.weight", "mlp1.layers.1.bias",
    "mlp2.layers.0.weight", "mlp2.layers.0.bias", "mlp2.layers.1.weight", "mlp2.layers.1.bias",
    "mlp_fin.layers.0.weight", "mlp_fin.layers.0.bias", "mlp_fin.layers.1.weight", "mlp_fin.layers.1.bias",
)
DEFAULT_PARAM_COUNT = 11718
NEGATIVE_SLOPE = 0.01
_SWAP = (2, 3, 0, 1)


class _MLP(nn.Module):
    """Two Linear layers with LeakyReLU after the first and (if ``final_act``) after the second."""

    def __init__(self, d_in: int, d_hidden: int, d_out: int, final_act: bool = True):
        super().__init__()
        self.layers = nn.ModuleList([nn.Linear(d_in, d_hidden), nn.Linear(d_hidden, d_out)])
        self.final_act = final_act

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.leaky_relu(self.layers[0](x), NEGATIVE_SLOPE)
        x = self.layers[1](x)
        return F.leaky_relu(x, NEGATIVE_SLOPE) if self.final_act else x


class NeFSACNet(nn.Module):
    """NeFSAC minimal-sample scorer.

    ``sample_size`` (5 for E, 7 for F) is only used to check inputs (None: any m). ``forward(x)`` with x of
    shape (B, m, 4) returns ``(logits (B, 3), log_score (B,))``; with ``detach_branches=True`` the log-score
    is computed from detached branch log-probabilities, so that its loss trains only ``aggr_weights``
    (the paper does not propagate the aggregate loss into the branches).
    """

    def __init__(self, sample_size: Optional[int] = 5, width1: int = 32, width2: int = 64, width_head: int = 32,
                 point_symmetric: bool = False):
        super().__init__()
        if sample_size is not None and int(sample_size) < 1:
            raise ValueError(f"sample_size must be positive, got {sample_size}")
        for name, w in (("width1", width1), ("width2", width2), ("width_head", width_head)):
            if int(w) < 1:
                raise ValueError(f"{name} must be positive, got {w}")
        self.sample_size = None if sample_size is None else int(sample_size)
        self.width1, self.width2, self.width_head = int(width1), int(width2), int(width_head)
        self.point_symmetric = bool(point_symmetric)
        self.mlp1 = _MLP(4, self.width1, self.width1)
        self.mlp2 = _MLP(2 * self.width1, self.width2, self.width2)
        self.mlp_fin = _MLP(self.width2, self.width_head, 3, final_act=False)
        self.aggr_weights = nn.Parameter(torch.ones(3))
        self.register_buffer("_swap", torch.tensor(_SWAP), persistent=False)

    # --- forward ----------------------------------------------------------------------------------------------
    def extract(self, x: torch.Tensor) -> torch.Tensor:
        """Permutation-invariant sample feature (B, width2) for one image order."""
        f = self.mlp1(x)                                    # (B, m, w1)
        g = f.max(dim=1, keepdim=True).values.expand_as(f)  # pooled, broadcast back onto every point
        y = self.mlp2(torch.cat([f, g], dim=-1))            # (B, m, w2)
        return y.max(dim=1).values

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """Image-swap-invariant sample feature (B, width2)."""
        xs = x.index_select(-1, self._swap)
        if self.point_symmetric:
            f = self.mlp1(x) + self.mlp1(xs)
            g = f.max(dim=1, keepdim=True).values.expand_as(f)
            return self.mlp2(torch.cat([f, g], dim=-1)).max(dim=1).values
        return torch.maximum(self.extract(x), self.extract(xs))

    def forward(self, x: torch.Tensor, detach_branches: bool = False) -> Tuple[torch.Tensor, torch.Tensor]:
        if x.ndim != 3 or x.shape[-1] != 4 or (self.sample_size is not None and x.shape[1] != self.sample_size):
            m = "m" if self.sample_size is None else self.sample_size
            raise ValueError(f"x: expected shape (B, {m}, 4), got {tuple(x.shape)}")
        logits = self.mlp_fin(self.features(x))
        log_branch = F.logsigmoid(logits)
        if detach_branches:
            log_branch = log_branch.detach()
        log_score = (log_branch * self.aggr_weights).sum(dim=-1)
        return logits, log_score

    # --- weights exchange -------------------------------------------------------------------------------------
    def to_arrays(self) -> Dict[str, np.ndarray]:
        """The 13 parameters as float32 numpy arrays keyed as the reference npz (Linear W is [out, in])."""
        sd = self.state_dict()
        return {k: sd[k].detach().cpu().to(torch.float32).numpy().copy() for k in ARRAY_KEYS}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, Any], sample_size: Optional[int] = None,
                    point_symmetric: bool = False) -> "NeFSACNet":
        """Build from the 13 arrays (reference key names; widths inferred from the shapes). ``sample_size``
        defaults to ``arrays['__meta__']['sample_size']`` when present (an npz of ours), else None (any m);
        ``point_symmetric`` likewise (the meta's, when an ``__meta__`` is given)."""
        missing = [k for k in ARRAY_KEYS if k not in arrays]
        if missing:
            raise ValueError(f"from_arrays: missing arrays {missing}")
        if sample_size is None and "__meta__" in arrays:
            import json

            meta = arrays["__meta__"]
            meta = json.loads(str(np.asarray(meta)[()])) if not isinstance(meta, Mapping) else meta
            sample_size = meta.get("sample_size")
            point_symmetric = bool(meta.get("point_symmetric", point_symmetric))
        w1 = int(np.shape(arrays["mlp1.layers.0.weight"])[0])
        w2 = int(np.shape(arrays["mlp2.layers.0.weight"])[0])
        wh = int(np.shape(arrays["mlp_fin.layers.0.weight"])[0])
        net = cls(sample_size, w1, w2, wh, point_symmetric=point_symmetric)
        sd = net.state_dict()
        new_sd = {}
        for k in ARRAY_KEYS:
            t = torch.as_tensor(np.asarray(arrays[k]), dtype=torch.float32)
            if tuple(t.shape) != tuple(sd[k].shape):
                raise ValueError(f"from_arrays: {k!r} has shape {tuple(t.shape)}, expected {tuple(sd[k].shape)}")
            if not torch.isfinite(t).all():
                raise ValueError(f"from_arrays: {k!r} has non-finite values")
            new_sd[k] = t
        net.load_state_dict(new_sd, strict=True)
        return net

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())
