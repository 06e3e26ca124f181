// Weighted (normalized) 8-point fits of E and F: Hartley conditioning, the smallest eigenvector of the 9x9
// weighted normal matrix sum_i w_i a_i a_i^T (a_i = kron(x2_i, x1_i)), then the projection onto rank 2
// (F) or onto the essential manifold (E: singular values 1, 1, 0). O(n) time, fixed-size storage only.
#include "nefsac/solvers/linear.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#endif

namespace nefsac {
namespace {

// Cyclic Jacobi eigen decomposition of a symmetric 9x9 matrix (in place): A becomes diagonal (the
// eigenvalues), V holds the eigenvectors as columns. Accurate for the small eigenvalues that matter here.
void jacobi_eigen9(double (&A)[9][9], double (&V)[9][9]) {
  for (int i = 0; i < 9; ++i)
    for (int j = 0; j < 9; ++j) V[i][j] = i == j ? 1.0 : 0.0;
  double norm2 = 0.0;
  for (int i = 0; i < 9; ++i)
    for (int j = 0; j < 9; ++j) norm2 += A[i][j] * A[i][j];
  for (int sweep = 0; sweep < 50; ++sweep) {
    double off = 0.0;
    for (int p = 0; p < 9; ++p)
      for (int q = p + 1; q < 9; ++q) off += A[p][q] * A[p][q];
    if (!(off > 1e-32 * norm2)) break;
    for (int p = 0; p < 9; ++p)
      for (int q = p + 1; q < 9; ++q) {
        const double apq = A[p][q];
        if (apq == 0.0) continue;
        const double theta = (A[q][q] - A[p][p]) / (2.0 * apq);
        const double at = std::abs(theta);
        double t = at > 1e150 ? 0.5 / theta : 1.0 / (at + std::sqrt(theta * theta + 1.0));
        if (theta < 0.0 && at <= 1e150) t = -t;
        const double c = 1.0 / std::sqrt(t * t + 1.0), sn = t * c;
        for (int k = 0; k < 9; ++k) {
          const double akp = A[k][p], akq = A[k][q];
          A[k][p] = c * akp - sn * akq;
          A[k][q] = sn * akp + c * akq;
        }
        for (int k = 0; k < 9; ++k) {
          const double apk = A[p][k], aqk = A[q][k];
          A[p][k] = c * apk - sn * aqk;
          A[q][k] = sn * apk + c * aqk;
        }
        for (int k = 0; k < 9; ++k) {
          const double vkp = V[k][p], vkq = V[k][q];
          V[k][p] = c * vkp - sn * vkq;
          V[k][q] = sn * vkp + c * vkq;
        }
      }
  }
}

inline double weight(const double* w, int i) { return w ? w[i] : 1.0; }

// The eigenvector of the smallest eigenvalue of the symmetric PSD 9x9 matrix A. First the fast path
// (smallest_eigenvector_fast: ~1.5 us, taken on well-posed fits; a 35-point LO fit went 4.7 -> 2.6 us with it,
// KITTI 06 hard F 1.14 -> 1.04 ms median with PROSAC, 2.46 -> 2.30 ms uniform + filter); where it declines, about
// 3 us (the Jacobi sweeps below take about 8): three inverse iterations (Cholesky of A plus a tiny shift) bring the start close
// to the smallest eigenvectors, then Rayleigh quotient iterations (LDLT of A - mu I) converge cubically. The
// uniqueness test of the caller (second eigenvalue > 1e-11 x the largest) uses the trace for the largest
// eigenvalue and, for the second, the Rayleigh quotient of a few inverse iterations on A + trace v v^T (whose
// smallest eigenvalue is A's second). False (the caller falls back to Jacobi) when a factorization fails, the
// iteration does not settle or ends above its start, or it settled on another eigenvector than the smallest
// (A - mu I not positive semi-definite).
using Mat9 = Eigen::Matrix<double, 9, 9>;
using Vec9 = Eigen::Matrix<double, 9, 1>;
bool inverse_iterations(const Mat9& A, double shift, int iters, Vec9* v) {
  const Eigen::LLT<Mat9> llt(A + shift * Mat9::Identity());
  if (llt.info() != Eigen::Success) return false;
  for (int it = 0; it < iters; ++it) {
    *v = llt.solve(*v);
    const double nv = v->norm();
    if (!(nv > 0.0) || !std::isfinite(nv)) return false;
    *v /= nv;
  }
  return true;
}

// The fast path, tried first (~1 us): inverse iteration on A + s I with s = kFastShift x trace, one Cholesky
// factorization, until the vector settles (at most 12 steps). Settling alone does not make the vector unique: with
// two (near-)zero eigenvalues the iteration enters their plane and stays (8 points of which two coincide). So the
// gap is certified apart: A + trace v v^T - kSecondTol x trace I (whose eigenvalues are A's but the smallest, lifted
// by the trace) must factor, i.e. A's second eigenvalue exceeds kSecondTol x trace, the callers' uniqueness bound;
// then *second reports 2 kSecondTol. Otherwise (no settling, no certificate) false, and the caller runs the
// Rayleigh quotient iterations below, which decide the degenerate cases.
constexpr double kFastShift = 1e-9;
constexpr double kSecondTol = 1e-11;  // the uniqueness bound on the second eigenvalue / trace (fit_conditioned)
bool smallest_eigenvector_fast(const Mat9& A, double tr, Vec9* v, double* second) {
  const double s = kFastShift * tr;
  const Eigen::LLT<Mat9> llt(A + s * Mat9::Identity());
  if (llt.info() != Eigen::Success) return false;
  // The inverse (A + s I)^-1 = L^-T L^-1 once (L^-1 by columns: independent chains), then each step is a 9 x 9
  // matrix-vector product: the two triangular solves of a step were dependent chains of divisions and
  // multiply-adds, about a microsecond of the 8-point fit's 3 in LO (AVX2 core).
  double L[9][9], Li[9][9] = {};
  for (int i = 0; i < 9; ++i)
    for (int j = 0; j <= i; ++j) L[i][j] = llt.matrixLLT()(i, j);
  for (int j = 0; j < 9; ++j) {
    Li[j][j] = 1.0 / L[j][j];
    for (int i = j + 1; i < 9; ++i) {
      double acc = 0.0;
      for (int k = j; k < i; ++k) acc -= L[i][k] * Li[k][j];
      Li[i][j] = acc / L[i][i];
    }
  }
  Mat9 Inv;
  for (int p = 0; p < 9; ++p)
    for (int q = 0; q <= p; ++q) {
      double acc = 0.0;
      for (int k = p; k < 9; ++k) acc += Li[k][p] * Li[k][q];
      Inv(p, q) = Inv(q, p) = acc;
    }
  for (int i = 0; i < 9; ++i) (*v)(i) = 1.0 + 0.1 * i;  // any start without symmetry
  v->normalize();
  for (int it = 0; it < 12; ++it) {
    Vec9 u;
    u.noalias() = Inv * *v;
    const double nu = u.norm();
    if (!(nu > 0.0) || !std::isfinite(nu)) return false;
    u /= nu;
    if (u.dot(*v) < 0.0) u = -u;
    const double change = (u - *v).norm();
    *v = u;
    if (it >= 1 && change < 1e-10) {
      const Mat9 lifted = A + tr * (*v * v->transpose()) - kSecondTol * tr * Mat9::Identity();
      if (Eigen::LLT<Mat9>(lifted).info() != Eigen::Success) return false;
      *second = 2.0 * kSecondTol;  // certified above the bound (see above)
      return true;
    }
  }
  return false;
}

bool smallest_eigenvector_rqi(const double (&Mr)[9][9], Vec9* v, double* second) {
  Mat9 A;
  for (int p = 0; p < 9; ++p)
    for (int q = 0; q < 9; ++q) A(p, q) = Mr[p][q];
  const double tr = A.trace();
  if (!(tr > 0.0) || !std::isfinite(tr)) return false;
  if (smallest_eigenvector_fast(A, tr, v, second)) return true;
  for (int i = 0; i < 9; ++i) (*v)(i) = 1.0 + 0.1 * i;  // any start without symmetry
  v->normalize();
  if (!inverse_iterations(A, 1e-15 * tr, 3, v)) return false;
  const double mu0 = v->dot(A * *v);
  double mu = mu0;
  bool settled = false;
  for (int it = 0; it < 8 && !settled; ++it) {
    const Eigen::LDLT<Mat9> ldlt(A - mu * Mat9::Identity());
    Vec9 u = ldlt.solve(*v);
    const double nu = u.norm();
    if (!(nu > 0.0) || !std::isfinite(nu)) { settled = true; break; }  // A - mu I singular: v is the vector
    u /= nu;
    if (u.dot(*v) < 0.0) u = -u;
    settled = (u - *v).squaredNorm() < 1e-20;
    *v = u;
    mu = v->dot(A * *v);
  }
  if (!settled || !(mu <= mu0 * (1.0 + 1e-9) + 1e-300)) return false;
  // RQI may settle on another eigenvector: A - (mu - delta) I must be positive definite (no eigenvalue below).
  const double delta = 1e-12 * tr + 1e-9 * std::abs(mu);
  if (Eigen::LLT<Mat9>(A - (mu - delta) * Mat9::Identity()).info() != Eigen::Success) return false;
  Vec9 u;
  for (int i = 0; i < 9; ++i) u(i) = 1.0 - 0.1 * i;
  u -= u.dot(*v) * *v;
  const double nu = u.norm();
  if (!(nu > 0.0)) return false;
  u /= nu;
  const Mat9 A2 = A + tr * (*v * v->transpose());
  if (!inverse_iterations(A2, 1e-15 * tr, 3, &u)) return false;
  *second = u.dot(A2 * u) / tr;
  return true;
}

// Weighted Hartley conditioning: centroid at the origin, RMS distance sqrt(2).
bool conditioning(const Vec3* x, const double* w, int n, Mat3* T) {
  double sw = 0.0, cx = 0.0, cy = 0.0;
  for (int i = 0; i < n; ++i) {
    const double wi = weight(w, i);
    if (!(wi > 0.0)) continue;
    sw += wi;
    cx += wi * x[i](0);
    cy += wi * x[i](1);
  }
  if (!(sw > 0.0)) return false;
  cx /= sw;
  cy /= sw;
  double ss = 0.0;
  for (int i = 0; i < n; ++i) {
    const double wi = weight(w, i);
    if (!(wi > 0.0)) continue;
    const double dx = x[i](0) - cx, dy = x[i](1) - cy;
    ss += wi * (dx * dx + dy * dy);
  }
  const double rms = std::sqrt(ss / sw);
  if (!(rms > 0.0) || !std::isfinite(rms)) return false;
  const double s = std::sqrt(2.0) / rms;
  *T << s, 0.0, -s * cx,
        0.0, s, -s * cy,
        0.0, 0.0, 1.0;
  return true;
}

// M = sum_i w_i r_i r_i^T over the points of positive weight, r_i = kron(T2 x2_i, T1 x1_i) (symmetric, full).
// With AVX2: chunks of up to kChunk points gathered into structure-of-arrays rows r_p (zero-padded to a multiple
// of 4), then M's lower triangle as 45 four-lane dot products, a row of accumulators in registers at a time
// (the scalar loop's 45 multiply-adds per point were ~1.5 us of a 49-point LO fit's ~5 on the Zen 3 core). The
// sums round differently from the point-by-point ones, in the last bits.
#if defined(__AVX2__) && defined(__FMA__)
constexpr int kNormalChunk = 64;  // points per structure-of-arrays chunk (stack arrays of 18 x 64 doubles)
template <int P>
inline void normal_row(const double (&r)[9][kNormalChunk], const double (&wr)[9][kNormalChunk], int c, __m256d* acc) {
  __m256d row[P + 1];
  for (int q = 0; q <= P; ++q) row[q] = _mm256_setzero_pd();
  for (int j = 0; j < c; j += 4) {
    const __m256d wp = _mm256_load_pd(&wr[P][j]);
    for (int q = 0; q <= P; ++q) row[q] = _mm256_fmadd_pd(wp, _mm256_load_pd(&r[q][j]), row[q]);
  }
  for (int q = 0; q <= P; ++q) acc[q] = _mm256_add_pd(acc[q], row[q]);
}
#endif

void normal_matrix(const Vec3* x1, const Vec3* x2, const double* w, int n, const Mat3& T1, const Mat3& T2,
                   double (&M)[9][9]) {
#if defined(__AVX2__) && defined(__FMA__)
  constexpr int kChunk = kNormalChunk;
  alignas(32) double ab[7][kChunk];  // a = T1 x1 (3 rows), b = T2 x2 (3 rows), w
  alignas(32) double r[9][kChunk], wr[9][kChunk];
  __m256d acc[45];
  for (int k = 0; k < 45; ++k) acc[k] = _mm256_setzero_pd();
  for (int i0 = 0; i0 < n; i0 += kChunk) {
    const int end = std::min(n, i0 + kChunk);
    int c = 0;
    for (int i = i0; i < end; ++i) {
      const double wi = weight(w, i);
      if (!(wi > 0.0)) continue;
      const Vec3 a = T1 * x1[i];
      const Vec3 b = T2 * x2[i];
      ab[0][c] = a(0), ab[1][c] = a(1), ab[2][c] = a(2);
      ab[3][c] = b(0), ab[4][c] = b(1), ab[5][c] = b(2);
      ab[6][c] = wi;
      ++c;
    }
    for (; c % 4; ++c)
      for (int p = 0; p < 7; ++p) ab[p][c] = 0.0;
    for (int j = 0; j < c; j += 4) {
      const __m256d wv = _mm256_load_pd(&ab[6][j]);
      for (int p = 0; p < 3; ++p) {
        const __m256d bp = _mm256_load_pd(&ab[3 + p][j]);
        for (int q = 0; q < 3; ++q) {
          const __m256d v = _mm256_mul_pd(bp, _mm256_load_pd(&ab[q][j]));
          _mm256_store_pd(&r[3 * p + q][j], v);
          _mm256_store_pd(&wr[3 * p + q][j], _mm256_mul_pd(wv, v));
        }
      }
    }
    normal_row<0>(r, wr, c, acc + 0);
    normal_row<1>(r, wr, c, acc + 1);
    normal_row<2>(r, wr, c, acc + 3);
    normal_row<3>(r, wr, c, acc + 6);
    normal_row<4>(r, wr, c, acc + 10);
    normal_row<5>(r, wr, c, acc + 15);
    normal_row<6>(r, wr, c, acc + 21);
    normal_row<7>(r, wr, c, acc + 28);
    normal_row<8>(r, wr, c, acc + 36);
  }
  int k = 0;
  for (int p = 0; p < 9; ++p)
    for (int q = 0; q <= p; ++q, ++k) {
      const __m128d h = _mm_add_pd(_mm256_castpd256_pd128(acc[k]), _mm256_extractf128_pd(acc[k], 1));
      M[p][q] = M[q][p] = _mm_cvtsd_f64(_mm_add_sd(h, _mm_unpackhi_pd(h, h)));
    }
#else
  for (int p = 0; p < 9; ++p)
    for (int q = 0; q < 9; ++q) M[p][q] = 0.0;
  for (int i = 0; i < n; ++i) {
    const double wi = weight(w, i);
    if (!(wi > 0.0)) continue;
    const Vec3 a = T1 * x1[i];
    const Vec3 b = T2 * x2[i];
    double r[9];
    for (int p = 0; p < 3; ++p)
      for (int q = 0; q < 3; ++q) r[3 * p + q] = b(p) * a(q);
    for (int p = 0; p < 9; ++p) {
      const double wr = wi * r[p];
      for (int q = 0; q <= p; ++q) M[p][q] += wr * r[q];
    }
  }
  for (int p = 0; p < 9; ++p)
    for (int q = p + 1; q < 9; ++q) M[p][q] = M[q][p];
#endif
}

// Conditioned weighted 8-point: the least-squares G (unit norm) for the conditioned coordinates, and T1, T2.
bool fit_conditioned(const Vec3* x1, const Vec3* x2, const double* w, int n, Mat3* G, Mat3* T1, Mat3* T2) {
  if (n < 8 || !x1 || !x2) return false;
  int npos = 0;
  for (int i = 0; i < n; ++i) {
    const double wi = weight(w, i);
    if (!std::isfinite(wi) || wi < 0.0) return false;
    if (wi > 0.0) {
      if (!x1[i].allFinite() || !x2[i].allFinite()) return false;
      ++npos;
    }
  }
  if (npos < 8) return false;
  if (!conditioning(x1, w, n, T1) || !conditioning(x2, w, n, T2)) return false;
  double M[9][9];
  normal_matrix(x1, x2, w, n, *T1, *T2, M);
  {
    Vec9 v;
    double second;
    if (smallest_eigenvector_rqi(M, &v, &second)) {
      // A second (near-)zero eigenvalue: the solution is not unique (e.g. zero translation, repeated points).
      if (!(second > kSecondTol)) return false;
      for (int p = 0; p < 3; ++p)
        for (int q = 0; q < 3; ++q) (*G)(p, q) = v(3 * p + q);
      return G->allFinite();
    }
  }
  double V[9][9];
  jacobi_eigen9(M, V);
  // Order the eigenvalues: the smallest (solution), the second smallest (uniqueness) and the largest (scale).
  int i0 = 0;
  for (int i = 1; i < 9; ++i)
    if (M[i][i] < M[i0][i0]) i0 = i;
  double second = 1e300, largest = 0.0;
  for (int i = 0; i < 9; ++i) {
    if (i != i0) second = std::min(second, M[i][i]);
    largest = std::max(largest, M[i][i]);
  }
  // A second (near-)zero eigenvalue: the solution is not unique (e.g. zero translation, repeated points).
  if (!(second > 1e-11 * largest)) return false;
  for (int p = 0; p < 3; ++p)
    for (int q = 0; q < 3; ++q) (*G)(p, q) = V[3 * p + q][i0];
  return G->allFinite();
}

}  // namespace

bool fit_essential_linear(const Vec3* x1, const Vec3* x2, const double* w, int n, Mat3* E) {
  Mat3 G, T1, T2;
  if (!fit_conditioned(x1, x2, w, n, &G, &T1, &T2)) return false;
  const Mat3 E0 = T2.transpose() * G * T1;
  Eigen::JacobiSVD<Mat3> svd(E0, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Vec3 s = svd.singularValues();
  if (!(s(1) > 1e-10 * s(0))) return false;  // rank < 2: no essential matrix near it
  const Mat3 Ep = svd.matrixU() * Vec3(1.0, 1.0, 0.0).asDiagonal() * svd.matrixV().transpose();
  if (!Ep.allFinite()) return false;
  *E = Ep;
  return true;
}

bool fit_fundamental_linear(const Vec3* x1, const Vec3* x2, const double* w, int n, Mat3* F) {
  Mat3 G, T1, T2;
  if (!fit_conditioned(x1, x2, w, n, &G, &T1, &T2)) return false;
  Eigen::JacobiSVD<Mat3> svd(G, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Vec3 s = svd.singularValues();
  if (!(s(1) > 1e-10 * s(0))) return false;
  s(2) = 0.0;
  const Mat3 G2 = svd.matrixU() * s.asDiagonal() * svd.matrixV().transpose();
  Mat3 Fm = T2.transpose() * G2 * T1;
  const double nrm = Fm.norm();
  if (!(nrm > 0.0) || !std::isfinite(nrm)) return false;
  Fm /= nrm;
  if (!Fm.allFinite()) return false;
  *F = Fm;
  return true;
}

}  // namespace nefsac
