// Nonlinear refinement (Levenberg-Marquardt) of E on its manifold (R in SO(3), t on the unit sphere) and of F
// with rank 2 kept exactly (SVD parametrization U diag(1, s, 0) V^T, as in Bartoli & Sturm 2004),
// minimizing a robust (Cauchy or truncated) loss of the Sampson error, with per-point weights.
#pragma once
#include "nefsac/geometry/types.hpp"

namespace nefsac {
struct RefineOptions {
  int max_iterations = 10;       // LM iterations
  double loss_scale = 0.0;       // Cauchy scale in the units of the coordinates given (0: plain least squares)
  double gradient_tol = 1e-10;
  double step_tol = 1e-9;
};
// x1, x2: normalized homogeneous points (z = 1); w per-point weights (nullptr: ones). Refines pose in place.
// Returns the number of iterations done; the pose is only ever replaced by one of lower cost.
int refine_essential(const Vec3* x1, const Vec3* x2, const double* w, int n, const RefineOptions& opt, Pose* pose);
// Refines F in place for the coordinates given (caller conditions them); rank 2 is preserved.
int refine_fundamental(const Vec3* x1, const Vec3* x2, const double* w, int n, const RefineOptions& opt, Mat3* F);
}  // namespace nefsac
