// Five-point relative pose: all real essential matrices through 5 calibrated correspondences.
// D. Nister, "An efficient solution to the five-point relative pose problem", PAMI 2004;
// H. Stewenius, C. Engels, D. Nister, "Recent developments on direct relative orientation", ISPRS 2006.
#pragma once
#include "nefsac/geometry/types.hpp"

namespace nefsac {
// x1, x2: 5 normalized homogeneous points (K^-1 applied, z = 1). Clears `Es` (capacity is kept) and appends
// every real solution (up to 10), each scaled to unit Frobenius norm. Returns the number of solutions;
// 0 for a (near-)degenerate sample.
int solve_essential_5pt(const Vec3* x1, const Vec3* x2, std::vector<Mat3>* Es);
}  // namespace nefsac
