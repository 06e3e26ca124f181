// Seven-point fundamental matrix: the 1 or 3 real roots of det(F1 + a F2) = 0.
// R. Hartley, A. Zisserman, "Multiple View Geometry in Computer Vision", 2nd ed., Sec. 11.1.2.
#pragma once
#include "nefsac/geometry/types.hpp"

namespace nefsac {
// x1, x2: 7 homogeneous points (z = 1), already conditioned by the caller (e.g. Hartley normalization).
// Clears `Fs` and appends every real solution (unit Frobenius norm). Returns the count; 0 when degenerate.
int solve_fundamental_7pt(const Vec3* x1, const Vec3* x2, std::vector<Mat3>* Fs);
}  // namespace nefsac
