"""The native core: one of the two builds of the library that the package ships, chosen at import.

``_core_v3`` is compiled for x86-64-v3 (AVX2, FMA, BMI2; Intel Haswell, AMD Zen and later) and holds the avx2,
avx512, avx512bf16 and amx kernels; ``_core_base`` for the architecture's baseline (x86-64-v2, armv8-a) with the
generic kernels. The base build, which runs anywhere, is imported first and asked (cpuid, and the OS's XSAVE state)
whether the CPU has AVX2; the v3 build is then loaded unless ``NEFSAC_CPU=generic``. The chosen module replaces this
one in ``sys.modules``, so ``nefsac._core`` is the extension module itself. Which kernels run inside it is the
native code's choice (``nefsac.cpu_info()``).
"""
import importlib
import os
import sys

from . import _core_base


def _stack() -> str:
    if os.environ.get("NEFSAC_CPU", "").strip() == "generic":
        return "_core_base"
    try:
        return "_core_v3" if "avx2" in _core_base._cpu_levels() else "_core_base"
    except Exception:  # noqa: BLE001 - a build without the v3 stack's levels
        return "_core_base"


_module = _core_base if _stack() == "_core_base" else importlib.import_module(f"{__package__}._core_v3")
sys.modules[__name__] = _module
