// The geometry layer's kernel table: one entry per instruction-set level (nefsac/cpu/cpu.hpp).
#pragma once
#include "nefsac/cpu/cpu.hpp"

namespace nefsac {

struct GeometryKernels {
  CpuLevel level;
  // Squared Sampson errors of b points (structure of arrays) under F (9 doubles, column-major).
  void (*sampson_sq_block)(const double* F, const double* x1, const double* y1, const double* x2, const double* y2,
                           int b, double* r2);
};

const GeometryKernels& geometry_kernels();                // the level in use
const GeometryKernels& geometry_kernels(CpuLevel level);  // a given level's; it must be cpu_level_available()

}  // namespace nefsac
