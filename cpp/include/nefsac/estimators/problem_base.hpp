// What the E and F problems share: the data, the gather buffers of the solvers, and the sample check.
#pragma once
#include <cstdint>
#include <vector>

#include "nefsac/robust/data.hpp"

namespace nefsac {

class ProblemBase {
 protected:
  explicit ProblemBase(const Correspondences& d) : d_(d), g1_(d.n), g2_(d.n) {}
  // No two points of the sample coincide in either image (conditioned coordinates).
  bool distinct(const int* idx, int m) const {
    Vec3 a[kMaxSample], b[kMaxSample];
    for (int i = 0; i < m; ++i) { a[i] = d_.c1(idx[i]); b[i] = d_.c2(idx[i]); }
    for (int i = 0; i < m; ++i)
      for (int j = 0; j < i; ++j) {
        if ((a[i] - a[j]).squaredNorm() < 1e-16) return false;
        if ((b[i] - b[j]).squaredNorm() < 1e-16) return false;
      }
    return true;
  }
  // Copies the conditioned points of idx[0..n) into g1_, g2_ (contiguous input for the solvers).
  void gather(const int* idx, int n) {
    for (int i = 0; i < n; ++i) { g1_[i] = d_.c1(idx[i]); g2_[i] = d_.c2(idx[i]); }
  }
  // Copies the conditioned points under mask (storage order) into g1_, g2_; returns their number.
  int gather_mask(const std::vector<uint8_t>& mask) {
    int k = 0;
    for (int i = 0; i < d_.n; ++i)
      if (mask[size_t(i)]) { g1_[size_t(k)] = d_.c1(i); g2_[size_t(k)] = d_.c2(i); ++k; }
    return k;
  }
  static constexpr int kMaxSample = 7;
  const Correspondences& d_;
  std::vector<Vec3> g1_, g2_;
};

}  // namespace nefsac
