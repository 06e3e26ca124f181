// The filter layer's kernel table (kernels.hpp): the entry points of this stack's levels, declared here once.
#include "kernels.hpp"

#include <stdexcept>
#include <string>

namespace nefsac {
namespace kernels {
#define NEFSAC_DECLARE_NETWORK(ns) \
  namespace ns { detail::ScorerBackend* make_scorer(const NetworkWeights& w, NetworkPrecision precision); }
#define NEFSAC_DECLARE_PRIOR(ns)                                                                                \
  namespace ns {                                                                                               \
  void prior_channel_product(const float* W, const float* in, float* out, int C, int n, int np, double* sums, \
                             float* lane_sums);                                                                \
  }
#if defined(NEFSAC_LEVEL_generic)
NEFSAC_DECLARE_NETWORK(generic)
NEFSAC_DECLARE_PRIOR(generic)
#endif
#if defined(NEFSAC_LEVEL_avx2)
NEFSAC_DECLARE_NETWORK(avx2)
NEFSAC_DECLARE_NETWORK(avx512)
NEFSAC_DECLARE_NETWORK(avx512bf16)
NEFSAC_DECLARE_NETWORK(amx)
NEFSAC_DECLARE_PRIOR(avx2)  // the prior and higher levels: the AVX2 kernels (no wider kernel pays there)
#endif
}  // namespace kernels

const FilterKernels& filter_kernels(CpuLevel level) {
  static const FilterKernels table[kNumCpuLevels] = {
#if defined(NEFSAC_LEVEL_generic)
      {CpuLevel::Generic, false, kernels::generic::make_scorer, kernels::generic::prior_channel_product},
#else
      {CpuLevel::Generic, false, nullptr, nullptr},  // in the base stack
#endif
#if defined(NEFSAC_LEVEL_avx2)
      {CpuLevel::Avx2, false, kernels::avx2::make_scorer, kernels::avx2::prior_channel_product},
      {CpuLevel::Avx512, false, kernels::avx512::make_scorer, kernels::avx2::prior_channel_product},
      {CpuLevel::Avx512Bf16, true, kernels::avx512bf16::make_scorer, kernels::avx2::prior_channel_product},
      {CpuLevel::Amx, true, kernels::amx::make_scorer, kernels::avx2::prior_channel_product},
#endif
  };
  if (!cpu_level_in_stack(level))
    throw std::invalid_argument(std::string("kernel level '") + cpu_level_name(level) + "' is not available here");
  return table[int(level)];
}

const FilterKernels& filter_kernels() {
  static const FilterKernels& k = filter_kernels(cpu_level());
  return k;
}

}  // namespace nefsac
