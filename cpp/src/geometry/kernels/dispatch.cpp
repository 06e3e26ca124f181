// The geometry layer's kernel table (kernels.hpp).
#include "kernels.hpp"

#include <stdexcept>
#include <string>

namespace nefsac {
namespace kernels {
#define NEFSAC_DECLARE_SAMPSON(ns)                                                                             \
  namespace ns {                                                                                               \
  void sampson_sq_block(const double* F, const double* x1, const double* y1, const double* x2, const double* y2, \
                        int b, double* r2);                                                                    \
  }
#if defined(NEFSAC_LEVEL_generic)
NEFSAC_DECLARE_SAMPSON(generic)
#endif
#if defined(NEFSAC_LEVEL_avx2)
NEFSAC_DECLARE_SAMPSON(avx2)  // every higher level too: 4 doubles a vector is all the block needs
#endif
}  // namespace kernels

const GeometryKernels& geometry_kernels(CpuLevel level) {
  static const GeometryKernels table[kNumCpuLevels] = {
#if defined(NEFSAC_LEVEL_generic)
      {CpuLevel::Generic, kernels::generic::sampson_sq_block},
#else
      {CpuLevel::Generic, nullptr},  // in the base stack
#endif
#if defined(NEFSAC_LEVEL_avx2)
      {CpuLevel::Avx2, kernels::avx2::sampson_sq_block},
      {CpuLevel::Avx512, kernels::avx2::sampson_sq_block},
      {CpuLevel::Avx512Bf16, kernels::avx2::sampson_sq_block},
      {CpuLevel::Amx, kernels::avx2::sampson_sq_block},
#endif
  };
  if (!cpu_level_in_stack(level))
    throw std::invalid_argument(std::string("kernel level '") + cpu_level_name(level) + "' is not available here");
  return table[int(level)];
}

const GeometryKernels& geometry_kernels() {
  static const GeometryKernels& k = geometry_kernels(cpu_level());
  return k;
}

}  // namespace nefsac
