"""nefsac: fast, accurate two-view geometry with neurally filtered minimal samples.

The estimators (:func:`estimate_essential`, :func:`estimate_fundamental` and their ``_batch`` twins) run in a
native C++17 core with the GIL released. Thresholds are in pixels. See README.md.
"""
from ._api import estimate_essential, estimate_essential_batch, estimate_fundamental, estimate_fundamental_batch
from .options import RansacOptions
from .result import EssentialResult, FundamentalResult

__version__ = "0.1.0"

__all__ = [
    "estimate_essential", "estimate_fundamental", "estimate_essential_batch", "estimate_fundamental_batch",
    "RansacOptions", "EssentialResult", "FundamentalResult", "SampleFilter", "CorrespondencePrior",
]


def __getattr__(name):  # SampleFilter and CorrespondencePrior are imported lazily (they need nothing beyond numpy)
    if name == "SampleFilter":
        from .filter import SampleFilter
        return SampleFilter
    if name == "CorrespondencePrior":
        from .prior import CorrespondencePrior
        return CorrespondencePrior
    raise AttributeError(f"module 'nefsac' has no attribute {name!r}")
