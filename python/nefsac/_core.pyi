"""
nefsac native core: robust two-view estimation and the NeFSAC sample filter
"""

from collections.abc import Sequence
from typing import Annotated

import numpy
import numpy.typing
from numpy.typing import NDArray


def cpu_info() -> dict:
    """
    The CPU's instruction-set levels and the one whose kernels run (NEFSAC_CPU forces a lower one): a dict with level, best, forced, module, available, compiled, vendor, brand and features.
    """

def estimate_essential(x1: Annotated[NDArray[numpy.float64], dict(shape=(None, 2), order='C', device='cpu', writable=False)], x2: Annotated[NDArray[numpy.float64], dict(shape=(None, 2), order='C', device='cpu', writable=False)], K1: Annotated[NDArray[numpy.float64], dict(shape=(3, 3), order='C', device='cpu', writable=False)], K2: Annotated[NDArray[numpy.float64], dict(shape=(3, 3), order='C', device='cpu', writable=False)], quality: object | None, options: object, filter: object | None = None, prior: object | None = None) -> dict: ...

def estimate_fundamental(x1: Annotated[NDArray[numpy.float64], dict(shape=(None, 2), order='C', device='cpu', writable=False)], x2: Annotated[NDArray[numpy.float64], dict(shape=(None, 2), order='C', device='cpu', writable=False)], quality: object | None, options: object, width1: int = 0, height1: int = 0, width2: int = 0, height2: int = 0, filter: object | None = None, prior: object | None = None) -> dict: ...

def estimate_essential_batch(pairs: Sequence[tuple], options: object, threads: int = 0, filter: object | None = None, prior: object | None = None) -> list: ...

def estimate_fundamental_batch(pairs: Sequence[tuple], options: object, threads: int = 0, filter: object | None = None, prior: object | None = None) -> list: ...

def bfloat16_supported() -> bool:
    """
    True when the native network can run its bf16 (AMX) path on this machine.
    """

def pose_from_essential(E: numpy.typing.ArrayLike, x1: numpy.typing.ArrayLike, x2: numpy.typing.ArrayLike) -> tuple[numpy.ndarray, numpy.ndarray, int, numpy.ndarray]:
    """
    Relative pose from an essential matrix by the cheirality test, natively (no OpenCV).

    Decomposes E (x2^T E x1 = 0, E = [t]_x R) into its four (R, t) candidates and keeps the one with the
    most correspondences triangulated (midpoint method) in front of both cameras.

    Args:
        E: (3, 3) essential matrix (any scale; projected onto the essential manifold by its SVD).
        x1, x2: (n, 2) normalized camera coordinates (K^-1 applied, not pixels), n >= 1; cv2's (n, 1, 2)
            layout is accepted.

    Returns:
        (R, t, num_in_front, in_front): R (3, 3) and t (3,) with x2 = R x1 + t and |t| = 1; num_in_front
        the number of points in front of both cameras under (R, t); in_front the (n,) bool mask of those
        points. When no candidate puts any point in front (or E is degenerate), num_in_front is 0, R the
        identity, t zero and the mask all False.

    Raises:
        ValueError: a shape, dtype, length or non-finite value, naming the argument.

    Releases the GIL while it computes.
    """

def estimate_homography(x1: Annotated[NDArray[numpy.float64], dict(shape=(None, 2), order='C', device='cpu', writable=False)], x2: Annotated[NDArray[numpy.float64], dict(shape=(None, 2), order='C', device='cpu', writable=False)], quality: object | None, options: object) -> dict:
    """
    Robust homography x2 ~ H x1 (pixels): the USAC loop on the 4-point solver, the transfer error.
    """

def estimate_homography_batch(pairs: Sequence[tuple], options: object, threads: int = 0) -> list:
    """
    estimate_homography over many (x1, x2[, quality]) pairs on several threads (GIL released).
    """
