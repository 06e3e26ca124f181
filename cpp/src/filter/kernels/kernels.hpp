// The filter layer's kernel table: one entry per instruction-set level (nefsac/cpu/cpu.hpp), each compiled in
// its own files of this folder under that level's flags.
#pragma once
#include "nefsac/cpu/cpu.hpp"
#include "nefsac/filter/network.hpp"

namespace nefsac {

struct FilterKernels {
  CpuLevel level;
  bool bf16;  // the network's BFloat16 path is compiled in (avx512bf16, amx)
  detail::ScorerBackend* (*make_scorer)(const NetworkWeights& w, NetworkPrecision precision);
  // out (C x np) = W (C x C) * in (C x np), and each output row's sum over its first n points added to sums
  // (prior.cpp; lane_sums: C x 8 floats of scratch).
  void (*prior_channel_product)(const float* W, const float* in, float* out, int C, int n, int np, double* sums,
                                float* lane_sums);
};

const FilterKernels& filter_kernels();                // the level in use (cpu_level())
const FilterKernels& filter_kernels(CpuLevel level);  // a given level's; it must be cpu_level_available()

}  // namespace nefsac
