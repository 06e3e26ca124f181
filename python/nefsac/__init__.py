"""nefsac: fast, accurate two-view geometry with neurally filtered minimal samples.

The estimators (:func:`estimate_essential`, :func:`estimate_fundamental` and their ``_batch`` twins) run in a
native C++17 core with the GIL released. Thresholds are in pixels. See README.md.
"""
try:
    from . import _core
except ImportError as _e:  # the extension is missing: a source checkout without a build shadows an installed nefsac
    import os as _os
    _here = _os.path.dirname(__file__)
    if not any(n.startswith("_core_base") and n.endswith((".so", ".pyd")) for n in _os.listdir(_here)):
        raise ImportError(f"nefsac's native extension is not built in {_here}: install the package (pip install .) "
                          f"or build it in place (scripts/dev-build); a source checkout on sys.path or PYTHONPATH "
                          f"hides an installed nefsac") from _e
    raise
from ._api import estimate_essential, estimate_essential_batch, estimate_fundamental, estimate_fundamental_batch
from ._api import estimate_homography, estimate_homography_batch
from .options import FilterOptions, LocalOptimizationOptions, RansacOptions, RefineOptions, SprtOptions
from .result import EssentialResult, FundamentalResult, HomographyResult

__version__ = "0.1.0"


def cpu_info() -> dict:
    """The instruction-set levels of this CPU and the one whose kernels run.

    Returns a dict: ``level`` (in use), ``best`` (the best this CPU, OS and build support), ``forced`` (True when the
    environment variable ``NEFSAC_CPU`` chose ``level``), ``available`` and ``compiled`` (level names, lowest
    first: generic, avx2, avx512, avx512bf16, amx), ``vendor``, ``brand`` and ``features`` (cpuid and OS flags).
    Float32 results are the same on every level; ``NEFSAC_CPU=generic|avx2|avx512|avx512bf16|amx``, set before
    the import, forces a lower level (a level this machine lacks is a ValueError at import)."""
    return _core.cpu_info()


cpu_info()  # a bad NEFSAC_CPU fails here, naming the variable, not inside the first estimate

__all__ = [
    "estimate_essential", "estimate_fundamental", "estimate_essential_batch", "estimate_fundamental_batch",
    "estimate_homography", "estimate_homography_batch", "HomographyResult",
    "RansacOptions", "SprtOptions", "LocalOptimizationOptions", "RefineOptions", "FilterOptions", "EssentialResult", "FundamentalResult", "SampleFilter", "CorrespondencePrior", "cpu_info",
]


def __getattr__(name):  # SampleFilter and CorrespondencePrior are imported lazily (they need nothing beyond numpy)
    if name == "SampleFilter":
        from .filter import SampleFilter
        globals()[name] = SampleFilter  # resolved once
        return SampleFilter
    if name == "CorrespondencePrior":
        from .prior import CorrespondencePrior
        globals()[name] = CorrespondencePrior
        return CorrespondencePrior
    raise AttributeError(f"module 'nefsac' has no attribute {name!r}")
