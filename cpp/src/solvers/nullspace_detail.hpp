// Private helper of the minimal solvers (not part of the public API): orthonormal null space of the N x 9
// epipolar constraint matrix. Fast path: Gaussian elimination with row pivoting, the columns taken in a fixed
// order of expected magnitude (the constant column first, then the linear, then the quadratic terms), back
// substitution and Gram-Schmidt. It declines wherever a pivot falls below 1e-4 of its column's largest entry
// (near rank deficiency or an unlucky column order); those samples take a Householder QR with column pivoting
// of the transpose. The 7-point solver uses both; the 5-point one the QR alone (see essential_5pt.cpp). Fixed
// sizes, no allocation. On 20,000 random samples at three coordinate scales: 7x9 in 258 ns against 555 ns
// for the QR alone, 2-4 of 20,000 declined, projectors onto the two null spaces equal to 1.2e-12 (the 7-point null
// space was 10% of F's filtered CPU time on KITTI 06 hard).
#pragma once
#include <algorithm>
#include <cmath>
#include <utility>

#include "nefsac/geometry/types.hpp"

namespace nefsac {
namespace detail {

// rows[k] = kron(x2_k, x1_k) (row-major E). Writes the 9 - N orthonormal null vectors to null[0 .. 8-N] and
// returns |R(N-1, N-1)| / |R(0, 0)| (0 for a zero or non-finite matrix): a small value flags rank < N.
template <int N>
double epipolar_null_space_qr(const Vec3* x1, const Vec3* x2, double (*null)[9]) {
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

// The fast path (see the top): the null vectors and the last pivot over the first, or -1 where it declines.
template <int N>
double epipolar_null_space_lu(const Vec3* x1, const Vec3* x2, double (*null)[9]) {
  static_assert(N >= 1 && N < 9, "N constraints in 9 unknowns");
  constexpr int perm[9] = {8, 6, 7, 2, 5, 0, 1, 3, 4};  // 1; x1, y1; x2, y2; the products
  double a[N][9];
  double cmax[9] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
  for (int k = 0; k < N; ++k) {
    double r[9];
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) r[3 * i + j] = x2[k](i) * x1[k](j);
    for (int j = 0; j < 9; ++j) {
      a[k][j] = r[perm[j]];
      cmax[j] = std::max(cmax[j], std::abs(a[k][j]));
    }
  }
  double inv[N];
  double p0 = 0.0, plast = 0.0;
  for (int k = 0; k < N; ++k) {
    int pr = k;
    double best = std::abs(a[k][k]);
    for (int i = k + 1; i < N; ++i) {
      const double v = std::abs(a[i][k]);
      if (v > best) {
        best = v;
        pr = i;
      }
    }
    if (!(best > 1e-4 * cmax[k]) || !std::isfinite(best)) return -1.0;
    if (k == 0) p0 = best;
    if (k == N - 1) plast = best;
    if (pr != k)
      for (int j = k; j < 9; ++j) std::swap(a[pr][j], a[k][j]);
    inv[k] = 1.0 / a[k][k];
    for (int i = k + 1; i < N; ++i) {
      const double f = a[i][k] * inv[k];
      for (int j = k + 1; j < 9; ++j) a[i][j] -= f * a[k][j];
    }
  }
  for (int f = 0; f < 9 - N; ++f) {
    double x[9];
    for (int j = N; j < 9; ++j) x[j] = j == N + f ? 1.0 : 0.0;
    for (int i = N - 1; i >= 0; --i) {
      double s = a[i][N + f];
      for (int j = i + 1; j < N; ++j) s += a[i][j] * x[j];
      x[i] = -s * inv[i];
    }
    for (int j = 0; j < 9; ++j) null[f][perm[j]] = x[j];
  }
  for (int f = 0; f < 9 - N; ++f) {  // modified Gram-Schmidt
    double* y = null[f];
    for (int g = 0; g < f; ++g) {
      double d = 0.0;
      for (int i = 0; i < 9; ++i) d += null[g][i] * y[i];
      for (int i = 0; i < 9; ++i) y[i] -= d * null[g][i];
    }
    double nn = 0.0;
    for (int i = 0; i < 9; ++i) nn += y[i] * y[i];
    if (!(nn > 0.0) || !std::isfinite(nn)) return -1.0;
    const double s = 1.0 / std::sqrt(nn);
    for (int i = 0; i < 9; ++i) y[i] *= s;
  }
  return plast / p0;
}

// The orthonormal null space (the fast path, else the QR); returns a rank indicator, small for rank < N.
template <int N>
double epipolar_null_space(const Vec3* x1, const Vec3* x2, double (*null)[9]) {
  const double r = epipolar_null_space_lu<N>(x1, x2, null);
  return r >= 0.0 ? r : epipolar_null_space_qr<N>(x1, x2, null);
}

}  // namespace detail
}  // namespace nefsac
