// Shared by refine_essential.cpp and refine_fundamental.cpp (private to the solvers layer): the Sampson
// gradient, the normal equations' lanes (scalar and AVX2), the LM step and its constants.
#pragma once
#include <Eigen/Core>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <limits>

#include "nefsac/solvers/refine.hpp"

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#endif

namespace nefsac {
namespace detail {
// Exposed (not in the public header) so that the unit tests can check the analytic Jacobians.
double essential_sampson_jacobian(const Mat3& R, const Vec3& t, const Vec3& x1, const Vec3& x2, double J[5]);
void essential_retract(const Mat3& R, const Vec3& t, const double delta[5], Mat3* R_out, Vec3* t_out);
double fundamental_sampson_jacobian(const Mat3& U, double s, const Mat3& V, const Vec3& x1, const Vec3& x2,
                                    double J[7]);
void fundamental_retract(const Mat3& U, double s, const Mat3& V, const double delta[7], Mat3* U_out,
                         double* s_out, Mat3* V_out);
}  // namespace detail

namespace {
using Vec5 = Eigen::Matrix<double, 5, 1>;
using Mat5 = Eigen::Matrix<double, 5, 5>;
using Vec7 = Eigen::Matrix<double, 7, 1>;
using Mat7 = Eigen::Matrix<double, 7, 7>;

inline Mat3 skew3(const Vec3& v) {
  Mat3 S;
  S << 0.0, -v(2), v(1), v(2), 0.0, -v(0), -v(1), v(0), 0.0;
  return S;
}

// Rodrigues' formula.
inline Mat3 so3_exp(const Vec3& w) {
  const double th2 = w.squaredNorm();
  const Mat3 K = skew3(w);
  if (th2 < 1e-16) return Mat3::Identity() + K + 0.5 * K * K;
  const double th = std::sqrt(th2);
  return Mat3::Identity() + (std::sin(th) / th) * K + ((1.0 - std::cos(th)) / th2) * (K * K);
}

// Orthonormal basis (b1, b2) of the plane orthogonal to the unit vector t; a deterministic function of t.
inline void tangent_basis(const Vec3& t, Vec3* b1, Vec3* b2) {
  int k = 0;
  if (std::abs(t(1)) < std::abs(t(k))) k = 1;
  if (std::abs(t(2)) < std::abs(t(k))) k = 2;
  Vec3 e = Vec3::Zero();
  e(k) = 1.0;
  *b1 = t.cross(e).normalized();
  *b2 = t.cross(*b1);
}

inline Vec3 sphere_retract(const Vec3& t, const Vec3& b1, const Vec3& b2, double v0, double v1) {
  const Vec3 u = v0 * b1 + v1 * b2;
  const double th = u.norm();
  if (th < 1e-300) return t;
  return (std::cos(th) * t + (std::sin(th) / th) * u).normalized();
}

// Re-orthonormalizes a rotation (polar factor via SVD is overkill; Gram-Schmidt on the columns suffices).
inline Mat3 orthonormalize(const Mat3& R) {
  Vec3 c0 = R.col(0).normalized();
  Vec3 c1 = (R.col(1) - c0.dot(R.col(1)) * c0).normalized();
  Mat3 Q;
  Q.col(0) = c0;
  Q.col(1) = c1;
  Q.col(2) = c0.cross(c1);
  return Q;
}

// Sampson residual of one point and the rank-1 factors (p, q) of its gradient dr/dM = p x1^T + x2 q^T.
// a = M x1, b = M^T x2 are returned too. False when the denominator vanishes.
inline bool sampson_grad(const Mat3& M, const Vec3& x1, const Vec3& x2, double* r, Vec3* p, Vec3* q, Vec3* a,
                         Vec3* b) {
  *a = M * x1;
  *b = M.transpose() * x2;
  const double num = x2.dot(*a);
  const double den = (*a)(0) * (*a)(0) + (*a)(1) * (*a)(1) + (*b)(0) * (*b)(0) + (*b)(1) * (*b)(1);
  if (!(den > 1e-300)) return false;
  const double inv_s = 1.0 / std::sqrt(den);
  *r = num * inv_s;
  const double c = *r * inv_s * inv_s;  // num / den^{3/2}
  *p = inv_s * x2;
  (*p)(0) -= c * (*a)(0);
  (*p)(1) -= c * (*a)(1);
  *q = Vec3(-c * (*b)(0), -c * (*b)(1), 0.0);
  return true;
}

struct Loss {
  double s2 = 0.0;  // squared Cauchy scale; 0: least squares
  explicit Loss(double scale) : s2(scale > 0.0 ? scale * scale : 0.0) {}
  double rho(double r2) const { return s2 > 0.0 ? 0.5 * s2 * std::log1p(r2 / s2) : 0.5 * r2; }
  double weight(double r2) const { return s2 > 0.0 ? 1.0 / (1.0 + r2 / s2) : 1.0; }
};

// Sum of w_i rho(r_i^2). The Cauchy terms of unit weight (all of them under MSAC) are multiplied as
// 1 + r^2/s^2 and their logarithm taken once per 32 points: log1p per point was an eighth of a whole E
// estimate. The factors lie in [1, 1 + r^2/s^2] with r^2/s^2 bounded by the caller's point selection; the
// product is flushed early above 1e200, so it cannot overflow, and its rounding (32 ulps) is far below the
// costs' differences that LM compares.
class CostSum {
 public:
  explicit CostSum(const Loss& loss) : s2_(loss.s2) {}
  void add(double w, double r2) {
    if (s2_ <= 0.0) { sum_ += w * 0.5 * r2; return; }
    if (w != 1.0 || !(r2 < 1e100 * s2_)) { sum_ += w * 0.5 * s2_ * std::log1p(r2 / s2_); return; }
    prod_ *= 1.0 + r2 / s2_;
    if (++k_ == 32 || prod_ > 1e200) flush();
  }
  double total() {
    flush();
    return sum_;
  }

 private:
  void flush() {
    if (k_ > 0) sum_ += 0.5 * s2_ * std::log(prod_);
    prod_ = 1.0;
    k_ = 0;
  }
  double s2_, sum_ = 0.0, prod_ = 1.0;
  int k_ = 0;
};

// H += wr J J^T (lower triangle only), g += wr r J.
template <int K>
inline void accumulate_lower(const Eigen::Matrix<double, K, 1>& J, double wr, double r,
                             Eigen::Matrix<double, K, K>* H, Eigen::Matrix<double, K, 1>* g) {
  const Eigen::Matrix<double, K, 1> wJ = wr * J;
  for (int c = 0; c < K; ++c)
    for (int k = c; k < K; ++k) (*H)(k, c) += wJ(k) * J(c);
  *g += r * wJ;
}
template <int K>
inline void symmetrize(Eigen::Matrix<double, K, K>* H) {
  for (int c = 0; c < K; ++c)
    for (int k = c + 1; k < K; ++k) (*H)(c, k) = (*H)(k, c);
}

#if defined(__AVX2__) && defined(__FMA__)
inline __m256d lane4(const Vec3* x, int i, int k) {
  return _mm256_set_pd(x[i + 3](k), x[i + 2](k), x[i + 1](k), x[i](k));
}
// Lanes of the normal equations (lower triangle by columns, then g) of K parameters.
template <int K>
struct System4 {
  __m256d h[K * (K + 1) / 2], g[K];
  System4() {
    for (auto& v : h) v = _mm256_setzero_pd();
    for (auto& v : g) v = _mm256_setzero_pd();
  }
  // H += wr J J^T, g += wr r J on each lane.
  void add(const __m256d (&J)[K], __m256d wr, __m256d r) {
    __m256d wJ[K];
    for (int k = 0; k < K; ++k) wJ[k] = _mm256_mul_pd(wr, J[k]);
    int e = 0;
    for (int c = 0; c < K; ++c)
      for (int k = c; k < K; ++k, ++e) h[e] = _mm256_fmadd_pd(wJ[k], J[c], h[e]);
    for (int k = 0; k < K; ++k) g[k] = _mm256_fmadd_pd(r, wJ[k], g[k]);
  }
  // The lanes summed into H (lower triangle) and g.
  void reduce(Eigen::Matrix<double, K, K>* H, Eigen::Matrix<double, K, 1>* gv) const {
    alignas(32) double t[4];
    int e = 0;
    for (int c = 0; c < K; ++c)
      for (int k = c; k < K; ++k, ++e) {
        _mm256_store_pd(t, h[e]);
        (*H)(k, c) = (t[0] + t[1]) + (t[2] + t[3]);
      }
    for (int k = 0; k < K; ++k) {
      _mm256_store_pd(t, g[k]);
      (*gv)(k) = (t[0] + t[1]) + (t[2] + t[3]);
    }
  }
};
// Residual, gradient factors and masks of sampson_grad on four points (lanes): a = M x1, b = M^T x2, r, and
// p, q with q = -(qn0, qn1, 0). ok: lanes with w_i > 0 and a denominator above 1e-300 (others: finite values,
// r = 0). Returns the lane mask (bit l: lane l ok).
struct Sampson4 {
  __m256d X[3], Y[3], a[3], b[3], r, p[3], qn0, qn1, ok, wi;
  int mask;
};
inline void sampson_grad4(const Mat3& M, const Vec3* x1, const Vec3* x2, const double* w, int i, Sampson4* o) {
  auto B = [](double v) { return _mm256_set1_pd(v); };
  for (int k = 0; k < 3; ++k) { o->X[k] = lane4(x1, i, k); o->Y[k] = lane4(x2, i, k); }
  o->wi = w ? _mm256_loadu_pd(w + i) : B(1.0);
  for (int k = 0; k < 3; ++k) {
    o->a[k] = _mm256_fmadd_pd(B(M(k, 0)), o->X[0], _mm256_fmadd_pd(B(M(k, 1)), o->X[1], _mm256_mul_pd(B(M(k, 2)), o->X[2])));
    o->b[k] = _mm256_fmadd_pd(B(M(0, k)), o->Y[0], _mm256_fmadd_pd(B(M(1, k)), o->Y[1], _mm256_mul_pd(B(M(2, k)), o->Y[2])));
  }
  const __m256d num = _mm256_fmadd_pd(o->Y[0], o->a[0], _mm256_fmadd_pd(o->Y[1], o->a[1], _mm256_mul_pd(o->Y[2], o->a[2])));
  const __m256d den = _mm256_fmadd_pd(o->a[0], o->a[0], _mm256_fmadd_pd(o->a[1], o->a[1],
                      _mm256_fmadd_pd(o->b[0], o->b[0], _mm256_mul_pd(o->b[1], o->b[1]))));
  o->ok = _mm256_and_pd(_mm256_cmp_pd(den, B(1e-300), _CMP_GT_OQ), _mm256_cmp_pd(o->wi, B(0.0), _CMP_GT_OQ));
  o->mask = _mm256_movemask_pd(o->ok);
  if (o->mask == 0) return;
  const __m256d inv_s = _mm256_div_pd(B(1.0), _mm256_sqrt_pd(_mm256_blendv_pd(B(1.0), den, o->ok)));
  o->r = _mm256_and_pd(_mm256_mul_pd(num, inv_s), o->ok);
  const __m256d c = _mm256_mul_pd(_mm256_mul_pd(o->r, inv_s), inv_s);
  o->p[0] = _mm256_sub_pd(_mm256_mul_pd(inv_s, o->Y[0]), _mm256_mul_pd(c, o->a[0]));
  o->p[1] = _mm256_sub_pd(_mm256_mul_pd(inv_s, o->Y[1]), _mm256_mul_pd(c, o->a[1]));
  o->p[2] = _mm256_mul_pd(inv_s, o->Y[2]);
  o->qn0 = _mm256_mul_pd(c, o->b[0]);
  o->qn1 = _mm256_mul_pd(c, o->b[1]);
}
// IRLS weight of the ok lanes (0 elsewhere); the costs of the ok lanes into cost, in point order.
inline __m256d irls_weight4(const Sampson4& o, const Loss& loss, CostSum* cost) {
  const __m256d r2 = _mm256_mul_pd(o.r, o.r);
  const __m256d lw = loss.s2 > 0.0
                         ? _mm256_div_pd(_mm256_set1_pd(1.0), _mm256_fmadd_pd(r2, _mm256_set1_pd(1.0 / loss.s2), _mm256_set1_pd(1.0)))
                         : _mm256_set1_pd(1.0);
  alignas(32) double rr[4], ww[4];
  _mm256_store_pd(rr, r2);
  _mm256_store_pd(ww, o.wi);
  for (int l = 0; l < 4; ++l)
    if (o.mask >> l & 1) cost->add(ww[l], rr[l]);
  return _mm256_and_pd(_mm256_mul_pd(o.wi, lw), o.ok);
}
inline void cross4(const __m256d (&a)[3], const __m256d (&b)[3], __m256d (&c)[3]) {
  c[0] = _mm256_fmsub_pd(a[1], b[2], _mm256_mul_pd(a[2], b[1]));
  c[1] = _mm256_fmsub_pd(a[2], b[0], _mm256_mul_pd(a[0], b[2]));
  c[2] = _mm256_fmsub_pd(a[0], b[1], _mm256_mul_pd(a[1], b[0]));
}
#endif  // AVX2 && FMA

// Marquardt damping: A = H + lambda * diag(H), with a floor on the diagonal so that flat directions
// (gauge freedoms, e.g. s = 1 for F) stay solvable. A is solved by an in-place Cholesky factorization
// (K <= 7); a non-positive pivot yields NaN, which the caller treats as a failed step.
template <int K>
Eigen::Matrix<double, K, 1> lm_step(const Eigen::Matrix<double, K, K>& H, const Eigen::Matrix<double, K, 1>& g,
                                    double lambda) {
  double A[K][K];
  const double floor = 1e-12 * (H.diagonal().maxCoeff() + 1e-300);
  for (int r = 0; r < K; ++r)
    for (int c = 0; c <= r; ++c) A[r][c] = H(r, c);
  for (int k = 0; k < K; ++k) A[k][k] += lambda * std::max(H(k, k), floor) + 1e-300;
  Eigen::Matrix<double, K, 1> x;
  for (int j = 0; j < K; ++j) {  // A = L L^T, L stored in the lower triangle of A
    double d = A[j][j];
    for (int k = 0; k < j; ++k) d -= A[j][k] * A[j][k];
    if (!(d > 0.0)) {
      x.setConstant(std::numeric_limits<double>::quiet_NaN());
      return x;
    }
    A[j][j] = std::sqrt(d);
    for (int r = j + 1; r < K; ++r) {
      double v = A[r][j];
      for (int k = 0; k < j; ++k) v -= A[r][k] * A[j][k];
      A[r][j] = v / A[j][j];
    }
  }
  for (int r = 0; r < K; ++r) {  // L y = -g
    double v = -g(r);
    for (int k = 0; k < r; ++k) v -= A[r][k] * x(k);
    x(r) = v / A[r][r];
  }
  for (int r = K - 1; r >= 0; --r) {  // L^T x = y
    double v = x(r);
    for (int k = r + 1; k < K; ++k) v -= A[k][r] * x(k);
    x(r) = v / A[r][r];
  }
  return x;
}

constexpr double kLambda0 = 1e-4;
constexpr double kLambdaMin = 1e-12;
constexpr double kLambdaMax = 1e12;
// Converged when an accepted step lowers the cost by less than this fraction. 1e-6: the pose is then settled far
// below its noise (synthetic scenes at inlier ratio 0.3, E and F, 20-24 pairs each: AUC@5/10/20 the same to 0.01
// as at 1e-12), and the final refinement costs a third less (F, KITTI 06 hard: 0.38 -> 0.26 ms median).
constexpr double kRelCostTol = 1e-6;
}  // namespace
}  // namespace nefsac
