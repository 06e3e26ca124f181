// Geometry helpers shared by the C++ tests (scenes, random rotations, projective comparisons).
#pragma once
#include <Eigen/Geometry>
#include <random>

#include "nefsac/geometry/epipolar.hpp"  // skew
#include "nefsac/geometry/types.hpp"

namespace nefsac_test {
using nefsac::Mat3;
using nefsac::Vec3;

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

// Rotation by the axis-angle vector w (radians).
inline Mat3 rot(const Vec3& w) {
  const double a = w.norm();
  return a == 0 ? Mat3::Identity() : Mat3(Eigen::AngleAxisd(a, w / a));
}
inline Vec3 rand_unit(std::mt19937& g) {
  std::normal_distribution<double> N(0, 1);
  // One draw per statement, in the order GCC evaluates arguments on x86-64 (right to left; aarch64 goes left to
  // right): the same scenes on both.
  const double z = N(g), y = N(g), x = N(g);
  return Vec3(x, y, z).normalized();
}
// |A - c B| minimized over the scalar c, relative to |A| (projective equality test).
inline double proj_dist(const Mat3& A, const Mat3& B) {
  const double c = A.cwiseProduct(B).sum() / B.squaredNorm();
  return (A - c * B).norm() / A.norm();
}
inline Vec3 dehom(const Vec3& x) { return x / x(2); }
}  // namespace nefsac_test
