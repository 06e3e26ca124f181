"""A-contrario significance of an estimated two-view model (the number of false alarms, as in AC-RANSAC / ORSA:
Moisan and Stival 2004; Moisan, Moulon, Monasse 2012).

A model that random matches would explain as well must not claim success. Under the background hypothesis the
n correspondences are independent and uniform over the images, so a point of image 2 falls within the inlier
band of a random epipolar line with probability ``alpha`` <= 2 * threshold * diagonal / area (the band's area over
the image's, with the line as long as the image's diagonal at most). The number of false alarms of a model with k
inliers,

    NFA = (n - m) * models_per_sample * C(n, k) * C(k, m) * alpha ** (k - m),

bounds the expected number of models, over every minimal sample and every inlier count, that random matches would
support as well. NFA < 1 (log10 NFA < 0) is significant. The bound is conservative: the area is the bounding box
of the image-2 points (the image where it is known, which is larger), so a true model needs a few more inliers
than the strict test would ask, and random matches never pass it (500 uniform matches: log10 NFA 12-13).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Optional, Tuple

import numpy as np

_LN10 = math.log(10.0)
MINIMAL = {"E": 5, "F": 7}
MODELS_PER_SAMPLE = {"E": 10, "F": 3}   # the most real solutions of the 5-point and 7-point solvers


def _log10_binom(n: int, k: int) -> float:
    return (math.lgamma(n + 1) - math.lgamma(k + 1) - math.lgamma(n - k + 1)) / _LN10


def band_probability(x2: np.ndarray, threshold: float, image_size: Optional[Tuple[int, int]] = None) -> float:
    """alpha: the chance that a uniform point of image 2 lies within ``threshold`` pixels of a random epipolar
    line, 2 * threshold * diagonal / area over the image (``image_size`` = (width, height)) or, without it, over
    the bounding box of the points (at least 1 px a side)."""
    if image_size is not None and image_size[0] > 0 and image_size[1] > 0:
        w, h = float(image_size[0]), float(image_size[1])
    else:
        x2 = np.asarray(x2, float).reshape(-1, 2)
        if len(x2) == 0:
            return 1.0
        span = x2.max(axis=0) - x2.min(axis=0)
        w, h = max(float(span[0]), 1.0), max(float(span[1]), 1.0)
    return min(1.0, 2.0 * float(threshold) * math.hypot(w, h) / (w * h))


def log10_nfa(n: int, k: int, problem: str, alpha: float) -> float:
    """log10 of the number of false alarms of a model with ``k`` inliers among ``n`` correspondences (+inf when
    k does not exceed the minimal sample)."""
    m = MINIMAL[problem]
    if k <= m or n <= m:
        return math.inf
    if alpha >= 1.0:
        return math.inf
    return (math.log10((n - m) * MODELS_PER_SAMPLE[problem]) + _log10_binom(n, k) + _log10_binom(k, m)
            + (k - m) * math.log10(max(alpha, 1e-300)))


def apply(result, x2, threshold: float, problem: str, bound: Optional[float],
          image_size: Optional[Tuple[int, int]] = None):
    """Adds ``stats['log10_nfa']`` to a successful result and, when it is not below ``bound`` (None: no test),
    marks the result ``success=False, reason='not_significant'``; the model and the inlier mask stay, so that a
    caller can still inspect them. Returns the result."""
    if not result.success:
        return result
    alpha = band_probability(x2, threshold, image_size)
    lnfa = log10_nfa(int(np.asarray(x2).reshape(-1, 2).shape[0]), int(result.num_inliers), problem, alpha)
    result.stats["log10_nfa"] = lnfa
    if bound is not None and not lnfa < bound:
        return dataclasses.replace(result, success=False, reason="not_significant")
    return result
