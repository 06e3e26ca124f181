// What the E and F problems share: the data, the gather buffers of the solvers, and the sample check.
#pragma once
#include <vector>

#include "nefsac/robust/data.hpp"

namespace nefsac {

class ProblemBase {
 protected:
  explicit ProblemBase(const Correspondences& d) : d_(d), g1_(d.n), g2_(d.n) {}
  // No two points of the sample coincide in either image (conditioned coordinates).
  bool distinct(const int* idx, int m) const {
    for (int i = 0; i < m; ++i)
      for (int j = 0; j < i; ++j) {
        if ((d_.p1[idx[i]] - d_.p1[idx[j]]).squaredNorm() < 1e-16) return false;
        if ((d_.p2[idx[i]] - d_.p2[idx[j]]).squaredNorm() < 1e-16) return false;
      }
    return true;
  }
  // Copies the conditioned points of idx[0..n) into g1_, g2_ (contiguous input for the solvers).
  void gather(const int* idx, int n) {
    for (int i = 0; i < n; ++i) { g1_[i] = d_.p1[idx[i]]; g2_[i] = d_.p2[idx[i]]; }
  }
  const Correspondences& d_;
  std::vector<Vec3> g1_, g2_;
};

}  // namespace nefsac
