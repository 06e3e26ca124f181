"""
nefsac native core: robust two-view estimation and the NeFSAC sample filter
"""

from collections.abc import Sequence
from typing import Annotated

import numpy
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
