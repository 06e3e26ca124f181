// nefsac._core.cpu_info: the instruction-set levels detected and the one in use (nefsac/cpu/cpu.hpp).
#include <stdexcept>

#include <nanobind/stl/string.h>

#include "bindings.hpp"
#include "nefsac/cpu/cpu.hpp"

#ifndef NEFSAC_MODULE
#define NEFSAC_MODULE _core_base
#endif
#define NEFSAC_STR_(x) #x
#define NEFSAC_STR(x) NEFSAC_STR_(x)

void bind_cpu(nb::module_& m) {
  m.def(
      "cpu_info",
      []() {
        const nefsac::CpuInfo* c = nullptr;
        try {
          c = &nefsac::cpu_info();
        } catch (const std::runtime_error& e) {
          throw nb::value_error(e.what());  // NEFSAC_CPU names an unknown level, or one this machine lacks
        }
        nb::dict d;
        d["level"] = nefsac::cpu_level_name(c->chosen);
        d["best"] = nefsac::cpu_level_name(c->best);
        d["forced"] = c->forced;
        d["module"] = NEFSAC_STR(NEFSAC_MODULE);
        nb::list avail, compiled;
        for (int i = 0; i < nefsac::kNumCpuLevels; ++i) {
          const auto l = nefsac::CpuLevel(i);
          if (c->compiled[i]) compiled.append(nefsac::cpu_level_name(l));
          if (nefsac::cpu_level_available(l)) avail.append(nefsac::cpu_level_name(l));
        }
        d["available"] = avail;
        d["compiled"] = compiled;
        d["vendor"] = c->vendor;
        d["brand"] = c->brand;
        nb::dict f;
        f["sse4_2"] = c->sse42, f["avx"] = c->avx, f["avx2"] = c->avx2, f["fma"] = c->fma, f["f16c"] = c->f16c;
        f["bmi2"] = c->bmi2, f["avx512f"] = c->avx512f, f["avx512bw"] = c->avx512bw, f["avx512dq"] = c->avx512dq;
        f["avx512vl"] = c->avx512vl, f["avx512_bf16"] = c->avx512bf16, f["amx_tile"] = c->amx_tile;
        f["amx_bf16"] = c->amx_bf16, f["os_avx"] = c->os_avx, f["os_avx512"] = c->os_avx512, f["os_amx"] = c->os_amx;
        d["features"] = f;
        return d;
      },
      "The CPU's instruction-set levels and the one whose kernels run (NEFSAC_CPU forces a lower one): a dict with "
      "level, best, forced, module, available, compiled, vendor, brand and features.");
  m.def(
      "_cpu_levels",
      []() {
        const nefsac::CpuInfo& c = nefsac::cpu_hardware();
        nb::list out;
        for (int i = 0; i <= int(c.best); ++i)
          if (c.compiled[i]) out.append(nefsac::cpu_level_name(nefsac::CpuLevel(i)));
        return out;
      },
      "The levels this CPU and OS support (cpuid, XCR0), lowest first, whatever NEFSAC_CPU says: for nefsac/_core.py.");
}
