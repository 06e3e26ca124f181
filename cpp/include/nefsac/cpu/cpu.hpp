// Instruction-set levels and run-time kernel selection.
//
// The library is built as two stacks on x86-64 (CMakeLists.txt): the base stack for x86-64-v2 with the generic
// kernels, and the v3 stack for x86-64-v3 (AVX2, FMA) with the avx2, avx512, avx512bf16 and amx kernels of the
// network, the correspondence prior and the Sampson block, each in its own files (cpp/src/*/kernels/). The Python
// package loads the v3 stack where the CPU has AVX2; inside it the best level that the CPU (cpuid) and the OS (the
// XSAVE state in XCR0, and Linux's grant of the AMX tile state) support is picked at run time, or the one forced
// with the environment variable NEFSAC_CPU=generic|avx2|avx512|avx512bf16|amx (read once).
//
// The float32 kernels of the v3 stack's levels compute the same operations in the same order (fused multiply-adds):
// within a stack the results do not depend on the level. The two stacks differ in the last bits (the v3 stack's
// compiler fuses multiply-adds everywhere, the base stack's generic kernels do not; docs/cpu-levels.md). bfloat16 is a
// separate, opt-in precision (filter_precision='bf16').
#pragma once
#include <string>

namespace nefsac {

enum class CpuLevel : int { Generic = 0, Avx2 = 1, Avx512 = 2, Avx512Bf16 = 3, Amx = 4 };
constexpr int kNumCpuLevels = 5;

const char* cpu_level_name(CpuLevel level);
// Parses a level name; returns false for an unknown name.
bool parse_cpu_level(const std::string& name, CpuLevel* level);

struct CpuInfo {
  // What cpuid reports (and, for the AVX/AVX-512/AMX state, what the OS enables).
  bool x86 = false, sse42 = false, avx = false, avx2 = false, fma = false, f16c = false, bmi2 = false;
  bool avx512f = false, avx512bw = false, avx512dq = false, avx512vl = false, avx512bf16 = false;
  bool amx_tile = false, amx_bf16 = false;
  bool os_avx = false, os_avx512 = false, os_amx = false;  // XCR0 state bits; os_amx: and Linux granted XTILEDATA
  CpuLevel best = CpuLevel::Generic;    // the best level this CPU and OS support and the package has kernels for
  CpuLevel chosen = CpuLevel::Generic;  // the level in use: this stack's best, or NEFSAC_CPU's
  bool forced = false;                  // chosen came from NEFSAC_CPU
  std::string vendor, brand;
  bool compiled[kNumCpuLevels] = {};    // levels the package has kernels for (in one of its two stacks)
};

// Detected once (thread-safe). Throws std::runtime_error when NEFSAC_CPU names an unknown level, or one that this
// CPU, OS or build lacks; the message names the variable and the levels available.
const CpuInfo& cpu_info();
inline CpuLevel cpu_level() { return cpu_info().chosen; }
// The CPU's and the OS's features and best level, without NEFSAC_CPU (chosen = best); never throws.
const CpuInfo& cpu_hardware();
// True when `level` can run here (in the package, and supported by the CPU and OS).
bool cpu_level_available(CpuLevel level);
// True when `level` can run here and this build of the library (its stack) has its kernels.
bool cpu_level_in_stack(CpuLevel level);

}  // namespace nefsac
