// CPU and OS feature detection, and the choice of kernel level; see nefsac/cpu/cpu.hpp.
#include "nefsac/cpu/cpu.hpp"

#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <stdexcept>

#if defined(__x86_64__) || defined(__i386__)
#include <cpuid.h>
#define NEFSAC_X86 1
#endif
#if defined(__linux__)
#include <sys/syscall.h>
#include <unistd.h>
#endif

namespace nefsac {

namespace {
const char* const kNames[kNumCpuLevels] = {"generic", "avx2", "avx512", "avx512bf16", "amx"};

#if defined(NEFSAC_X86)
void cpuid(unsigned leaf, unsigned sub, unsigned r[4]) {
  r[0] = r[1] = r[2] = r[3] = 0;
  __cpuid_count(leaf, sub, r[0], r[1], r[2], r[3]);
}
uint64_t xgetbv0() {
  uint32_t lo = 0, hi = 0;
  __asm__ volatile("xgetbv" : "=a"(lo), "=d"(hi) : "c"(0));
  return (uint64_t(hi) << 32) | lo;
}
bool bit(unsigned v, int b) { return (v >> b) & 1u; }

void detect_x86(CpuInfo* c) {
  c->x86 = true;
  unsigned r[4];
  cpuid(0, 0, r);
  const unsigned max_leaf = r[0];
  char vendor[13] = {};
  std::memcpy(vendor, &r[1], 4);
  std::memcpy(vendor + 4, &r[3], 4);
  std::memcpy(vendor + 8, &r[2], 4);
  c->vendor = vendor;
  cpuid(0x80000000u, 0, r);
  if (r[0] >= 0x80000004u) {
    char brand[49] = {};
    for (unsigned i = 0; i < 3; ++i) {
      cpuid(0x80000002u + i, 0, r);
      std::memcpy(brand + 16 * i, r, 16);
    }
    c->brand = brand;
    while (!c->brand.empty() && c->brand.back() == ' ') c->brand.pop_back();
  }
  if (max_leaf < 1) return;
  cpuid(1, 0, r);
  c->sse42 = bit(r[2], 20);
  c->fma = bit(r[2], 12);
  c->f16c = bit(r[2], 29);
  const bool osxsave = bit(r[2], 27);
  c->avx = bit(r[2], 28);
  const uint64_t xcr0 = osxsave ? xgetbv0() : 0;
  c->os_avx = (xcr0 & 0x6) == 0x6;                    // SSE and AVX state
  c->os_avx512 = c->os_avx && (xcr0 & 0xE0) == 0xE0;  // opmask, ZMM_Hi256, Hi16_ZMM
  if (max_leaf >= 7) {
    cpuid(7, 0, r);
    const unsigned max_sub = r[0];
    c->avx2 = bit(r[1], 5);
    c->bmi2 = bit(r[1], 8);
    c->avx512f = bit(r[1], 16);
    c->avx512dq = bit(r[1], 17);
    c->avx512bw = bit(r[1], 30);
    c->avx512vl = bit(r[1], 31);
    c->amx_bf16 = bit(r[3], 22);
    c->amx_tile = bit(r[3], 24);
    if (max_sub >= 1) {
      cpuid(7, 1, r);
      c->avx512bf16 = bit(r[0], 5);
    }
  }
  bool amx_state = (xcr0 & 0x60000) == 0x60000;  // XTILECFG, XTILEDATA
#if defined(__linux__) && defined(SYS_arch_prctl)
  // Linux hands out the tile data state only on request (ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA).
  if (amx_state && c->amx_tile) amx_state = syscall(SYS_arch_prctl, 0x1023, 18) == 0;
#else
  amx_state = false;
#endif
  c->os_amx = amx_state;
}
#endif

bool supported(const CpuInfo& c, CpuLevel l) {
  switch (l) {
    case CpuLevel::Generic: return true;
    case CpuLevel::Avx2: return c.x86 && c.avx && c.avx2 && c.fma && c.f16c && c.bmi2 && c.os_avx;
    case CpuLevel::Avx512:
      return supported(c, CpuLevel::Avx2) && c.avx512f && c.avx512bw && c.avx512dq && c.avx512vl && c.os_avx512;
    case CpuLevel::Avx512Bf16: return supported(c, CpuLevel::Avx512) && c.avx512bf16;
    case CpuLevel::Amx: return supported(c, CpuLevel::Avx512Bf16) && c.amx_tile && c.amx_bf16 && c.os_amx;
  }
  return false;
}

std::string available_list(const CpuInfo& c) {
  std::string s;
  for (int i = 0; i < kNumCpuLevels; ++i)
    if (c.compiled[i] && supported(c, CpuLevel(i))) s += (s.empty() ? "" : ", ") + std::string(kNames[i]);
  return s;
}

// The levels of this stack (the build of the library this file is part of; CMakeLists.txt, nefsac_stack).
constexpr bool kStack[kNumCpuLevels] = {
#if defined(NEFSAC_LEVEL_generic)
    true,
#else
    false,
#endif
#if defined(NEFSAC_LEVEL_avx2)
    true,
#else
    false,
#endif
#if defined(NEFSAC_LEVEL_avx512)
    true,
#else
    false,
#endif
#if defined(NEFSAC_LEVEL_avx512bf16)
    true,
#else
    false,
#endif
#if defined(NEFSAC_LEVEL_amx)
    true,
#else
    false,
#endif
};

CpuInfo detect_hardware() {
  CpuInfo c;
#if defined(NEFSAC_X86)
  detect_x86(&c);
#endif
  c.compiled[0] = true;
#if defined(NEFSAC_PACKAGE_X86)
  for (int i = 1; i < kNumCpuLevels; ++i) c.compiled[i] = true;  // across the package's two stacks
#endif
  for (int i = 0; i < kNumCpuLevels; ++i)
    if (c.compiled[i] && supported(c, CpuLevel(i))) c.best = CpuLevel(i);
  c.chosen = c.best;
  return c;
}

CpuInfo detect() {
  CpuInfo c = detect_hardware();
  // This stack's best level (the package's other stack is loaded instead where it serves the CPU better).
  c.chosen = CpuLevel::Generic;
  for (int i = 0; i < kNumCpuLevels; ++i)
    if (kStack[i] && supported(c, CpuLevel(i))) c.chosen = CpuLevel(i);
  const char* env = std::getenv("NEFSAC_CPU");
  if (env && *env) {
    CpuLevel want;
    if (!parse_cpu_level(env, &want))
      throw std::runtime_error(std::string("NEFSAC_CPU='") + env +
                               "' is not a level: use generic, avx2, avx512, avx512bf16 or amx (available here: " +
                               available_list(c) + ")");
    if (!c.compiled[int(want)] || !supported(c, want))
      throw std::runtime_error(std::string("NEFSAC_CPU='") + env + "' asks for a level that this " +
                               (c.compiled[int(want)] ? "CPU or OS" : "build") + " lacks (available here: " +
                               available_list(c) + ")");
    if (!kStack[int(want)])
      throw std::runtime_error(std::string("NEFSAC_CPU='") + env +
                               "': this build of the library has not that level (import nefsac, whose _core "
                               "module loads the build that has it)");
    c.chosen = want;
    c.forced = true;
  }
  if (!kStack[int(c.chosen)]) throw std::runtime_error("nefsac: this CPU cannot run this build of the library");
  return c;
}
}  // namespace

const char* cpu_level_name(CpuLevel level) {
  const int i = int(level);
  return i >= 0 && i < kNumCpuLevels ? kNames[i] : "unknown";
}

bool parse_cpu_level(const std::string& name, CpuLevel* level) {
  for (int i = 0; i < kNumCpuLevels; ++i)
    if (name == kNames[i]) {
      *level = CpuLevel(i);
      return true;
    }
  return false;
}

const CpuInfo& cpu_hardware() {
  static const CpuInfo info = detect_hardware();
  return info;
}

const CpuInfo& cpu_info() {
  static const CpuInfo info = detect();  // a throw leaves it uninitialised: the next call throws again
  return info;
}

bool cpu_level_available(CpuLevel level) {
  const CpuInfo& c = cpu_info();
  const int i = int(level);
  return i >= 0 && i < kNumCpuLevels && c.compiled[i] && supported(c, level);
}

bool cpu_level_in_stack(CpuLevel level) {
  const int i = int(level);
  return i >= 0 && i < kNumCpuLevels && kStack[i] && supported(cpu_info(), level);
}

}  // namespace nefsac
