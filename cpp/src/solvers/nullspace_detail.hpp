// Private helper of the minimal solvers (not part of the public API): orthonormal null space of the N x 9
// epipolar constraint matrix by a hand-rolled Householder QR with column pivoting of its transpose
// (fixed sizes, no allocation, and much cheaper than the generic Eigen decomposition for these tiny sizes).
#pragma once
#include <cmath>
#include <utility>

#include "nefsac/geometry/types.hpp"

namespace nefsac {
namespace detail {

// rows[k] = kron(x2_k, x1_k) (row-major E). Writes the 9 - N orthonormal null vectors to null[0 .. 8-N] and
// returns |R(N-1, N-1)| / |R(0, 0)| (0 for a zero or non-finite matrix): a small value flags rank < N.
template <int N>
double epipolar_null_space(const Vec3* x1, const Vec3* x2, double (*null)[9]) {
  static_assert(N >= 1 && N < 9, "N constraints in 9 unknowns");
  double c[N][9];  // the columns of A^T (one per correspondence)
  for (int k = 0; k < N; ++k)
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) c[k][3 * i + j] = x2[k](i) * x1[k](j);
  double v[N][9];  // Householder vectors (v[k][k..8]); H_k = I - beta_k v v^T
  double beta[N];
  double r00 = 0.0, rlast = 0.0;
  for (int k = 0; k < N; ++k) {
    // Pivot: the remaining column of largest norm (norms recomputed, the sizes are tiny).
    int p = k;
    double best = -1.0;
    for (int j = k; j < N; ++j) {
      double s = 0.0;
      for (int i = k; i < 9; ++i) s += c[j][i] * c[j][i];
      if (s > best) {
        best = s;
        p = j;
      }
    }
    if (p != k)
      for (int i = 0; i < 9; ++i) std::swap(c[p][i], c[k][i]);
    const double norm = std::sqrt(best);
    if (!(norm > 0.0) || !std::isfinite(norm)) return 0.0;
    const double alpha = c[k][k] > 0.0 ? -norm : norm;  // R(k, k)
    if (k == 0) r00 = std::abs(alpha);
    if (k == N - 1) rlast = std::abs(alpha);
    for (int i = 0; i < 9; ++i) v[k][i] = i < k ? 0.0 : c[k][i];
    v[k][k] -= alpha;
    double vv = 0.0;
    for (int i = k; i < 9; ++i) vv += v[k][i] * v[k][i];
    beta[k] = vv > 0.0 ? 2.0 / vv : 0.0;
    for (int j = k + 1; j < N; ++j) {
      double d = 0.0;
      for (int i = k; i < 9; ++i) d += v[k][i] * c[j][i];
      d *= beta[k];
      for (int i = k; i < 9; ++i) c[j][i] -= d * v[k][i];
    }
  }
  // Null vectors: Q e_j = H_0 H_1 ... H_{N-1} e_j, j = N .. 8.
  for (int j = N; j < 9; ++j) {
    double* y = null[j - N];
    for (int i = 0; i < 9; ++i) y[i] = i == j ? 1.0 : 0.0;
    for (int k = N - 1; k >= 0; --k) {
      double d = 0.0;
      for (int i = k; i < 9; ++i) d += v[k][i] * y[i];
      d *= beta[k];
      for (int i = k; i < 9; ++i) y[i] -= d * v[k][i];
    }
  }
  return r00 > 0.0 ? rlast / r00 : 0.0;
}

}  // namespace detail
}  // namespace nefsac
