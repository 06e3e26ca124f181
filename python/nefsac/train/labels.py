"""Minimal-sample labels for training and evaluating the NeFSAC filter (native, batched, multi-threaded).

:func:`label_samples` draws ``num_samples`` random minimal samples of one image pair with ground truth (or takes
``samples``), solves each with the project's minimal solvers (E: 5-point on K^-1 coordinates; F: 7-point on
Hartley-conditioned pixels, then E = K2^T F K1 for the pose) and returns per sample (all float64 unless noted):

``indices`` (B, m) int32
    the sample (m = 5 for E, 7 for F); drawn in chunks of 1024 with per-chunk seeds derived from (seed, chunk), so
    the result depends on ``seed`` and never on ``threads``.
``pose_error``
    degrees, min over the solver's solutions of max(rotation error, translation angle error); 180 when there is no
    solution. ``rot_error``, ``trans_error``: the parts of that solution (translation sign-agnostic, as in
    :mod:`nefsac.eval.metrics`; each E's pose chosen by cheirality on the sample's points).
``sampson``
    pixels, the largest Sampson distance of the sample's correspondences under the ground-truth F.
``driving_error``
    degrees, expert prior of autonomous driving (camera x right, y down, z forward): min over solutions of
    max(rotation residual, translation elevation); rotation residual = min_psi angle(R_y(psi)^T R) (what is left
    after the best rotation about the vertical camera axis), translation elevation = asin(|t_y| / |t|).
``photo_error``
    degrees, expert prior of photo collections ("the relative rotation is almost horizontal or almost vertical"):
    min over solutions and rho in {0, +-90 deg} of the rotation residual of R_z(rho)^T R (a rotation about gravity,
    possibly with one photo taken in portrait). Translation free.
``num_solutions`` (B,) int32
    solutions with a pose that has at least one point in front of both cameras.

The expert errors depend on the sample only, never on the ground truth.

Soft labels (supplement of the paper): :func:`soft_label` maps an error linearly from 1 at ``e_min`` to 0 at
``e_max``; :func:`branch_labels` applies Sampson 2 -> 5 px, pose 5 -> 30 deg, expert 5 -> 30 deg (the paper maps
the expert errors "with the same thresholds as the pose errors") and the pose-branch mask (supervised only on
all-inlier samples: Sampson label 1, i.e. max Sampson < 2 px).
"""
from __future__ import annotations

from typing import Dict, Optional

import numpy as np

__all__ = [
    "label_samples",
    "draw_samples",
    "soft_label",
    "branch_labels",
    "SAMPSON_RANGE",
    "POSE_RANGE",
    "EXPERT_RANGE",
    "EXPERT_KEYS",
]

SAMPLE_SIZE = {"E": 5, "F": 7}
SAMPSON_RANGE = (2.0, 5.0)     # px: label 1 below 2, 0 above 5, linear between
POSE_RANGE = (5.0, 30.0)       # deg
EXPERT_RANGE = (5.0, 30.0)     # deg (same thresholds as the pose error)
#: which error field feeds the expert branch of each domain
EXPERT_KEYS = {"driving": "driving_error", "photo": "photo_error", "generic": None}


def _core():
    from nefsac import _core  # noqa: PLC0415
    return _core


def _points(x, name):
    x = np.ascontiguousarray(np.asarray(x, dtype=np.float64))
    if x.ndim != 2 or x.shape[1] != 2:
        raise ValueError(f"{name}: expected shape (n, 2), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name}: non-finite coordinates")
    return x


def _mat(M, name, shape=(3, 3)):
    M = np.ascontiguousarray(np.asarray(M, dtype=np.float64).reshape(shape))
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name}: non-finite values")
    return M


def label_samples(x1, x2, K1, K2, R, t, problem: str = "E", num_samples: int = 65536, seed: int = 0,
                  threads: int = 0, samples: Optional[np.ndarray] = None) -> Dict[str, np.ndarray]:
    """Label random (or the given ``samples`` (B, m)) minimal samples of one pair; see the module docstring.

    x1, x2: (n, 2) pixels; K1, K2: intrinsics; R, t: ground truth with x2 = R x1 + t (t any scale).
    threads <= 0: all hardware threads. The GIL is released while labelling."""
    if problem not in SAMPLE_SIZE:
        raise ValueError(f"problem must be 'E' or 'F', got {problem!r}")
    m = SAMPLE_SIZE[problem]
    x1, x2 = _points(x1, "x1"), _points(x2, "x2")
    if x1.shape != x2.shape:
        raise ValueError(f"x1 and x2 must have the same shape, got {x1.shape} and {x2.shape}")
    if len(x1) < m:
        raise ValueError(f"need at least {m} correspondences for problem {problem!r}, got {len(x1)}")
    K1, K2, R = _mat(K1, "K1"), _mat(K2, "K2"), _mat(R, "R")
    t = _mat(t, "t", (3,))
    for K, nm in ((K1, "K1"), (K2, "K2")):
        if abs(np.linalg.det(K)) < 1e-12:
            raise ValueError(f"{nm} is singular")
    if samples is not None:
        s = np.asarray(samples)
        if s.dtype.kind not in "iu" or s.ndim != 2 or s.shape[1] != m:
            raise ValueError(f"samples: expected an integer (B, {m}) array, got shape {s.shape} dtype {s.dtype}")
        if s.size and (s.min() < 0 or s.max() >= len(x1)):
            raise ValueError(f"samples: indices must lie in [0, {len(x1)})")
        s = np.ascontiguousarray(s, dtype=np.int32)
        return dict(_core()._label_given_samples(x1, x2, K1, K2, R, t, problem, s, int(threads)))
    if int(num_samples) < 0:
        raise ValueError("num_samples must be >= 0")
    return dict(_core()._label_random_samples(x1, x2, K1, K2, R, t, problem, int(num_samples),
                                              int(seed) & 0xFFFFFFFFFFFFFFFF, int(threads)))


def draw_samples(n: int, m: int, num_samples: int, seed: int = 0, threads: int = 0) -> np.ndarray:
    """(num_samples, m) int32 minimal samples of distinct indices in [0, n) (the same as label_samples draws)."""
    if m < 1 or n < m:
        raise ValueError(f"need n >= m >= 1, got n={n}, m={m}")
    return _core()._draw_minimal_samples(int(n), int(m), int(num_samples), int(seed) & 0xFFFFFFFFFFFFFFFF,
                                         int(threads))


def soft_label(error, e_min: float, e_max: float) -> np.ndarray:
    """1 for error <= e_min, 0 for error >= e_max, linear between (float32; NaN counts as the maximum error)."""
    e = np.asarray(error, dtype=np.float64)
    e = np.where(np.isfinite(e), e, np.inf)
    return np.clip((e_max - e) / (e_max - e_min), 0.0, 1.0).astype(np.float32)


def branch_labels(labels: Dict[str, np.ndarray], domain: str = "driving") -> Dict[str, np.ndarray]:
    """Soft labels of the three branches from :func:`label_samples` output.

    Returns ``l`` (B, 3) float32 (Sampson, pose, expert), ``mask`` (B, 3) float32 (pose branch only on all-inlier
    samples; expert branch off for domain "generic") and ``target`` (B,) = l1 * l2 (the aggregate's label)."""
    if domain not in EXPERT_KEYS:
        raise ValueError(f"domain must be one of {tuple(EXPERT_KEYS)}, got {domain!r}")
    l1 = soft_label(labels["sampson"], *SAMPSON_RANGE)
    l2 = soft_label(labels["pose_error"], *POSE_RANGE)
    key = EXPERT_KEYS[domain]
    B = len(l1)
    l3 = soft_label(labels[key], *EXPERT_RANGE) if key else np.zeros(B, np.float32)
    mask = np.ones((B, 3), np.float32)
    mask[:, 1] = (l1 >= 1.0).astype(np.float32)
    if key is None:
        mask[:, 2] = 0.0
    return {"l": np.stack([l1, l2, l3], axis=1), "mask": mask, "target": (l1 * l2).astype(np.float32)}
