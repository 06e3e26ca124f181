// The correspondences of one estimate, laid out once: pixels (SoA, for scoring in pixels) and conditioned
// homogeneous points (for the solvers), in a random storage order so that SPRT sees an unbiased stream.
#pragma once
#include <vector>

#include "nefsac/geometry/types.hpp"

namespace nefsac {
struct Correspondences {
  int n = 0;
  std::vector<double> x1, y1, x2, y2;  // pixels, storage order
  std::vector<Vec3> p1, p2;            // conditioned homogeneous points: p = T * (x, y, 1)
  std::vector<int> original;           // storage index -> caller's index
  Mat3 T1 = Mat3::Identity(), T2 = Mat3::Identity();  // pixel -> conditioned (K^-1 for E)
  double cond_per_px = 1.0;            // conditioned units per pixel (for thresholds of the refiners)
  // The model in conditioned coordinates as a fundamental matrix in pixels.
  Mat3 to_pixels(const Mat3& M) const { return T2.transpose() * M * T1; }
};
}  // namespace nefsac
