// Non-minimal least-squares fits used by local optimization: weighted (normalized) 8-point algorithm.
// R. Hartley, "In defense of the eight-point algorithm", PAMI 1997.
#pragma once
#include "nefsac/geometry/types.hpp"

namespace nefsac {
// Weighted linear fit of E from n >= 8 normalized homogeneous correspondences (z = 1), then projection onto
// the essential manifold (singular values 1, 1, 0). w may be nullptr (all ones). False if degenerate.
bool fit_essential_linear(const Vec3* x1, const Vec3* x2, const double* w, int n, Mat3* E);
// Weighted 8-point fit of F with rank-2 enforcement. The function conditions the points internally
// (Hartley normalization) and returns F for the coordinates given. False if degenerate.
bool fit_fundamental_linear(const Vec3* x1, const Vec3* x2, const double* w, int n, Mat3* F);
}  // namespace nefsac
