// The correspondences of one estimate, laid out once: pixels (SoA, for scoring in pixels) in a random storage
// order so that SPRT sees an unbiased stream. The conditioned homogeneous points of the solvers are computed
// on demand (c1, c2: 9 multiply-adds) rather than stored: at n = 10^6 two Vec3 copies were 48 MB.
#pragma once
#include <vector>

#include "nefsac/geometry/types.hpp"

namespace nefsac {
struct Correspondences {
  int n = 0;
  std::vector<double> x1, y1, x2, y2;  // pixels, storage order
  std::vector<int> original;           // storage index -> caller's index
  Mat3 T1 = Mat3::Identity(), T2 = Mat3::Identity();  // pixel -> conditioned (K^-1 for E)
  double cond_per_px = 1.0;            // conditioned units per pixel (for thresholds of the refiners)
  // Conditioned point i of image 1 / 2: T (x, y, 1), scaled to z = 1.
  Vec3 c1(int i) const { return conditioned(T1, x1[size_t(i)], y1[size_t(i)]); }
  Vec3 c2(int i) const { return conditioned(T2, x2[size_t(i)], y2[size_t(i)]); }
  static Vec3 conditioned(const Mat3& T, double x, double y) {
    const Vec3 p = T * Vec3(x, y, 1.0);
    return p / p(2);
  }
  // The model in conditioned coordinates as a fundamental matrix in pixels.
  Mat3 to_pixels(const Mat3& M) const { return T2.transpose() * M * T1; }
};
}  // namespace nefsac
