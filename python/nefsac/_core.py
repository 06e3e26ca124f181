"""The native core: one of the two builds of the library that the package ships, chosen at import.

``_core_v3`` is compiled for x86-64-v3 (AVX2, FMA, BMI2; Intel Haswell, AMD Zen and later) and holds the avx2,
avx512, avx512bf16 and amx kernels; ``_core_base`` for the architecture's baseline (x86-64-v2, armv8-a) with the
generic kernels. The v3 build is loaded where the CPU has AVX2 and ``NEFSAC_CPU`` does not ask for ``generic``; the
module replaces this one in ``sys.modules``, so ``nefsac._core`` is the extension module itself. Which kernels run
inside it is the native code's choice (``nefsac.cpu_info()``).
"""
import importlib
import os
import platform
import sys

_V3_FLAGS = {"avx", "avx2", "fma", "bmi1", "bmi2", "f16c", "movbe", "abm"}  # x86-64-v3; abm: LZCNT


def _cpu_flags():
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def _stack() -> str:
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return "_core_base"
    want = os.environ.get("NEFSAC_CPU", "").strip()
    if want == "generic":
        return "_core_base"
    if _V3_FLAGS <= _cpu_flags():
        return "_core_v3"
    return "_core_base"  # and a NEFSAC_CPU above generic is refused there, naming the levels this CPU has


_module = importlib.import_module(f"{__package__}.{_stack()}")
sys.modules[__name__] = _module
