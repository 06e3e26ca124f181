"""Relative pose from an essential or fundamental matrix, natively (the core's cheirality test, no OpenCV).

Conventions are those of :class:`nefsac.EssentialResult`: x2 = R x1 + t (a point in camera 1's frame mapped to
camera 2's), ``t`` of unit norm, E = [t]_x R with x2n^T E x1n = 0 in normalized coordinates, and
F = K2^-T E K1^-1 in pixels, so E = K2^T F K1.

:meth:`nefsac.FundamentalResult.relative_pose` is the usual entry point; the functions here serve any E or F.
"""

from typing import Any, NamedTuple, Optional

import numpy as np

from . import _core

__all__ = ["RelativePose", "pose_from_essential", "pose_from_fundamental"]


class RelativePose(NamedTuple):
    """A relative pose chosen by the cheirality test.

    Attributes:
        R: (3, 3) rotation, x2 = R x1 + t.
        t: (3,) translation of unit norm (the scale of a two-view pose is unknown).
        num_in_front: the number of the tested correspondences triangulated in front of both cameras.
        in_front: (n,) bool, those correspondences (False for the points left out of the test, e.g. outliers).
    """

    R: np.ndarray
    t: np.ndarray
    num_in_front: int
    in_front: np.ndarray


def pose_from_essential(E: Any, x1: Any, x2: Any) -> RelativePose:
    """The pose of an essential matrix with the most correspondences in front of both cameras.

    Args:
        E: (3, 3) essential matrix (any scale), x2n^T E x1n = 0.
        x1, x2: (n, 2) normalized camera coordinates (K^-1 applied to the pixels, not pixels), n >= 1.

    Returns:
        :class:`RelativePose` (R, t, num_in_front, in_front). With no point in front of both cameras under any of
        the four decompositions (or a degenerate E), num_in_front is 0, R the identity and t zero.

    Raises:
        ValueError: bad shape, dtype or length, NaN or inf, naming the argument.
    """
    R, t, n, mask = _core.pose_from_essential(E, x1, x2)
    return RelativePose(R, t, int(n), mask)


def _camera(name: str, K: Any) -> np.ndarray:
    from ._api import _intrinsics  # noqa: PLC0415 (_api imports result, which imports this module)
    k = _intrinsics(name, K)  # refuses a transposed K (last row not (0, 0, 1)), which would give a wrong pose
    return k


def _normalized(x: np.ndarray, K: np.ndarray) -> np.ndarray:
    """K^-1 [x, 1], dehomogenized: pixels to normalized camera coordinates."""
    h = np.column_stack([x, np.ones(len(x))]) @ np.linalg.inv(K).T
    return np.ascontiguousarray(h[:, :2] / h[:, 2:3])


def pose_from_fundamental(F: Any, x1: Any, x2: Any, K1: Any, K2: Any, mask: Any = None) -> RelativePose:
    """The pose of a fundamental matrix given the intrinsics: E = K2^T F K1, then :func:`pose_from_essential` on the
    correspondences normalized by K1 and K2.

    Args:
        F: (3, 3) fundamental matrix in pixels, x2^T F x1 = 0.
        x1, x2: (n, 2) pixel coordinates.
        K1, K2: (3, 3) intrinsics of the two cameras (last row [0, 0, 1]).
        mask: optional (n,) bool, the correspondences to test (e.g. the inliers); all of them when None.

    Returns:
        :class:`RelativePose`; ``in_front`` has one entry per correspondence of x1 (False outside ``mask``).

    Raises:
        ValueError: bad F, points, K or mask, naming the argument.
    """
    from ._api import _points  # noqa: PLC0415
    a, b = _points("x1", x1), _points("x2", x2)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"x1 and x2 must have the same length, got {a.shape[0]} and {b.shape[0]}")
    k1, k2 = _camera("K1", K1), _camera("K2", K2)
    try:
        Fm = None if F is None else np.asarray(F, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"F must be a real (3, 3) array: {e}") from None
    if Fm is None or Fm.shape != (3, 3):
        raise ValueError(f"F must be a real (3, 3) array, got {'None' if Fm is None else Fm.shape}")
    if not np.isfinite(Fm).all():
        raise ValueError("F contains NaN or inf")
    n = a.shape[0]
    if mask is None:
        sel = np.ones(n, bool)
    else:
        sel = np.asarray(mask)
        if sel.shape != (n,):
            raise ValueError(f"mask must have shape ({n},) (one value per correspondence), got {sel.shape}")
        sel = sel.astype(bool)
    if not sel.any():
        raise ValueError("mask selects no correspondence: the cheirality test needs at least one")
    E = k2.T @ Fm @ k1
    s = np.linalg.norm(E)
    if s > 0:
        E = E / s
    R, t, count, front = _core.pose_from_essential(E, _normalized(a[sel], k1), _normalized(b[sel], k2))
    in_front = np.zeros(n, bool)
    in_front[sel] = front
    return RelativePose(R, t, int(count), in_front)
