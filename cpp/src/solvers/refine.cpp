// Levenberg-Marquardt refinement of E on its manifold and of F with rank 2 kept exactly.
//
// Residual (both problems): the signed Sampson error r = x2^T M x1 / sqrt(d), with
// d = (M x1)_0^2 + (M x1)_1^2 + (M^T x2)_0^2 + (M^T x2)_1^2, for M = E or F.
// Its gradient with respect to the entries of M is a sum of two rank-1 matrices,
//   dr/dM = p x1^T + x2 q^T,   p = x2 / sqrt(d) - (r / d) (a0, a1, 0)^T,   q = -(r / d) (b0, b1, 0)^T,
// with a = M x1, b = M^T x2, so that every Jacobian below is a few cross products per point.
//
// Essential: E = [t]_x R, local parameters (w, v) in R^3 x R^2:
//   R <- R exp([w]_x)                         dE/dw_k = E [e_k]_x
//   t <- cos|u| t + sin|u| u/|u|, u = B v     dE/dv_j = [B_j]_x R   (B: orthonormal basis of t's tangent plane)
//   dr/dw = x1 x (E^T p) + q x (E^T x2),   dr/dt = (R x1) x p + (R q) x x2,   dr/dv = B^T dr/dt.
// Fundamental (Bartoli & Sturm 2004): F = U diag(1, s, 0) V^T, U, V in SO(3), local parameters (a, b, s):
//   U <- U exp([a]_x), V <- V exp([b]_x), s <- s + ds.  With u1 = U^T p, v1 = V^T x1, u2 = U^T x2, v2 = V^T q,
//   D = diag(1, s, 0):  dr/da = (D v1) x u1 + (D v2) x u2,  dr/db = (D u1) x v1 + (D u2) x v2,
//   dr/ds = u1_1 v1_1 + u2_1 v2_1.
// Loss: sum_i w_i rho(r_i), rho(r) = s^2/2 log(1 + r^2/s^2) (Cauchy) or r^2/2; Gauss-Newton/IRLS normal equations
// with weights w_i / (1 + r_i^2/s^2), accumulated point by point (no n x k Jacobian, no heap allocation).
#include "nefsac/solvers/refine.hpp"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <limits>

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

// ---------- essential ----------
inline void essential_point(const Mat3& E, const Mat3& R, const Vec3& b1, const Vec3& b2, const Vec3& x1,
                            const Vec3& x2, double* r, Vec5* J, bool* ok) {
  Vec3 p, q, a, b;
  *ok = sampson_grad(E, x1, x2, r, &p, &q, &a, &b);
  if (!*ok) return;
  const Vec3 jw = x1.cross(E.transpose() * p) + q.cross(b);
  const Vec3 jt = (R * x1).cross(p) + (R * q).cross(x2);
  *J << jw(0), jw(1), jw(2), b1.dot(jt), b2.dot(jt);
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
// essential_point on four lanes, accumulated into acc.
inline void essential_point4(const Mat3& E, const Mat3& R, const Vec3& t1, const Vec3& t2, const Vec3* x1,
                             const Vec3* x2, const double* w, int i, const Loss& loss, System4<5>* acc, CostSum* cost) {
  auto B = [](double v) { return _mm256_set1_pd(v); };
  Sampson4 o;
  sampson_grad4(E, x1, x2, w, i, &o);
  if (o.mask == 0) return;
  const __m256d zero = _mm256_setzero_pd();
  const __m256d q[3] = {_mm256_sub_pd(zero, o.qn0), _mm256_sub_pd(zero, o.qn1), zero};
  __m256d Etp[3], Rx1[3], Rq[3];
  for (int k = 0; k < 3; ++k) {
    Etp[k] = _mm256_fmadd_pd(B(E(0, k)), o.p[0], _mm256_fmadd_pd(B(E(1, k)), o.p[1], _mm256_mul_pd(B(E(2, k)), o.p[2])));
    Rx1[k] = _mm256_fmadd_pd(B(R(k, 0)), o.X[0], _mm256_fmadd_pd(B(R(k, 1)), o.X[1], _mm256_mul_pd(B(R(k, 2)), o.X[2])));
    Rq[k] = _mm256_fmadd_pd(B(R(k, 0)), q[0], _mm256_mul_pd(B(R(k, 1)), q[1]));
  }
  __m256d jw[3], jw2[3], jt[3], jt2[3];
  cross4(o.X, Etp, jw);
  cross4(q, o.b, jw2);
  cross4(Rx1, o.p, jt);
  cross4(Rq, o.Y, jt2);
  __m256d J[5];
  for (int k = 0; k < 3; ++k) { J[k] = _mm256_add_pd(jw[k], jw2[k]); jt[k] = _mm256_add_pd(jt[k], jt2[k]); }
  J[3] = _mm256_fmadd_pd(B(t1(0)), jt[0], _mm256_fmadd_pd(B(t1(1)), jt[1], _mm256_mul_pd(B(t1(2)), jt[2])));
  J[4] = _mm256_fmadd_pd(B(t2(0)), jt[0], _mm256_fmadd_pd(B(t2(1)), jt[1], _mm256_mul_pd(B(t2(2)), jt[2])));
  acc->add(J, irls_weight4(o, loss, cost), o.r);
}
#endif

// Robust cost at (R, t) and, if H != nullptr, the IRLS normal equations H = sum w J J^T, g = sum w r J.
double essential_system(const Mat3& R, const Vec3& t, const Vec3* x1, const Vec3* x2, const double* w, int n,
                        const Loss& loss, Mat5* H, Vec5* g) {
  const Mat3 E = skew3(t) * R;
  Vec3 b1, b2;
  tangent_basis(t, &b1, &b2);
  CostSum cost(loss);
  if (H) {
    H->setZero();
    g->setZero();
  }
  int i0 = 0;
#if defined(__AVX2__) && defined(__FMA__)
  if (H) {  // four points at a time (the rest, and the cost alone, below)
    System4<5> acc;
    for (; i0 + 4 <= n; i0 += 4) essential_point4(E, R, b1, b2, x1, x2, w, i0, loss, &acc, &cost);
    acc.reduce(H, g);
  }
#endif
  for (int i = i0; i < n; ++i) {
    const double wi = w ? w[i] : 1.0;
    if (!(wi > 0.0)) continue;
    double r;
    Vec5 J;
    bool ok;
    if (H) {
      essential_point(E, R, b1, b2, x1[i], x2[i], &r, &J, &ok);
    } else {
      const Vec3 a = E * x1[i];
      const Vec3 b = E.transpose() * x2[i];
      const double den = a(0) * a(0) + a(1) * a(1) + b(0) * b(0) + b(1) * b(1);
      ok = den > 1e-300;
      r = ok ? x2[i].dot(a) / std::sqrt(den) : 0.0;
    }
    if (!ok) continue;
    const double r2 = r * r;
    cost.add(wi, r2);
    if (H) {
      const double wr = wi * loss.weight(r2);
      accumulate_lower<5>(J, wr, r, H, g);
    }
  }
  if (H) symmetrize<5>(H);
  return cost.total();
}

// ---------- fundamental ----------
inline void fundamental_point(const Mat3& F, const Mat3& U, double s, const Mat3& V, const Vec3& x1,
                              const Vec3& x2, double* r, Vec7* J, bool* ok) {
  Vec3 p, q, a, b;
  *ok = sampson_grad(F, x1, x2, r, &p, &q, &a, &b);
  if (!*ok) return;
  const Vec3 u1 = U.transpose() * p, v1 = V.transpose() * x1;
  const Vec3 u2 = U.transpose() * x2, v2 = V.transpose() * q;
  const Vec3 Dv1(v1(0), s * v1(1), 0.0), Dv2(v2(0), s * v2(1), 0.0);
  const Vec3 Du1(u1(0), s * u1(1), 0.0), Du2(u2(0), s * u2(1), 0.0);
  const Vec3 ja = Dv1.cross(u1) + Dv2.cross(u2);
  const Vec3 jb = Du1.cross(v1) + Du2.cross(v2);
  *J << ja(0), ja(1), ja(2), jb(0), jb(1), jb(2), u1(1) * v1(1) + u2(1) * v2(1);
}

inline Mat3 compose_f(const Mat3& U, double s, const Mat3& V) {
  return U.col(0) * V.col(0).transpose() + s * (U.col(1) * V.col(1).transpose());
}

double sampson_cost(const Mat3& M, const Vec3* x1, const Vec3* x2, const double* w, int n, const Loss& loss) {
  CostSum cost(loss);
  for (int i = 0; i < n; ++i) {
    const double wi = w ? w[i] : 1.0;
    if (!(wi > 0.0)) continue;
    const Vec3 a = M * x1[i];
    const Vec3 b = M.transpose() * x2[i];
    const double den = a(0) * a(0) + a(1) * a(1) + b(0) * b(0) + b(1) * b(1);
    if (!(den > 1e-300)) continue;
    const double num = x2[i].dot(a);
    cost.add(wi, num * num / den);
  }
  return cost.total();
}

#if defined(__AVX2__) && defined(__FMA__)
// fundamental_point on four lanes, accumulated into acc (the same arithmetic, fused where the compiler fused it,
// so the last bits may differ; the lanes of the normal equations are summed at the end).
inline void fundamental_point4(const Mat3& F, const Mat3& U, double s, const Mat3& V, const Vec3* x1, const Vec3* x2,
                               const double* w, int i, const Loss& loss, System4<7>* acc, CostSum* cost) {
  auto B = [](double v) { return _mm256_set1_pd(v); };
  auto fma = [](__m256d a, __m256d b, __m256d c) { return _mm256_fmadd_pd(a, b, c); };
  auto mul = [](__m256d a, __m256d b) { return _mm256_mul_pd(a, b); };
  auto sub = [](__m256d a, __m256d b) { return _mm256_sub_pd(a, b); };
  Sampson4 o;
  sampson_grad4(F, x1, x2, w, i, &o);
  if (o.mask == 0) return;
  // u1 = U^T p, v1 = V^T x1, u2 = U^T x2, v2 = V^T q.
  auto tmul = [&](const Mat3& M, int k, const __m256d (&z)[3]) {
    return fma(B(M(0, k)), z[0], fma(B(M(1, k)), z[1], mul(B(M(2, k)), z[2])));
  };
  const __m256d u10 = tmul(U, 0, o.p), u11 = tmul(U, 1, o.p), u12 = tmul(U, 2, o.p);
  const __m256d v10 = tmul(V, 0, o.X), v11 = tmul(V, 1, o.X), v12 = tmul(V, 2, o.X);
  const __m256d u20 = tmul(U, 0, o.Y), u21 = tmul(U, 1, o.Y), u22 = tmul(U, 2, o.Y);
  auto nmul2 = [&](int k) {  // V^T q with q = -(qn0, qn1, 0)
    return _mm256_xor_pd(fma(B(V(0, k)), o.qn0, mul(B(V(1, k)), o.qn1)), B(-0.0));
  };
  const __m256d v20 = nmul2(0), v21 = nmul2(1), v22 = nmul2(2);
  const __m256d S = B(s);
  // D x = (x0, s x1, 0); (D x) x y = (s x1 y2, -x0 y2, x0 y1 - s x1 y0).
  auto cross_d = [&](__m256d x0, __m256d x1, __m256d y0, __m256d y1, __m256d y2, __m256d* c0, __m256d* c1,
                     __m256d* c2) {
    const __m256d sx1 = mul(S, x1);
    *c0 = mul(sx1, y2);
    *c1 = _mm256_xor_pd(mul(x0, y2), B(-0.0));
    *c2 = sub(mul(x0, y1), mul(sx1, y0));
  };
  __m256d J[7], t0, t1, t2;
  cross_d(v10, v11, u10, u11, u12, &J[0], &J[1], &J[2]);
  cross_d(v20, v21, u20, u21, u22, &t0, &t1, &t2);
  J[0] = _mm256_add_pd(J[0], t0); J[1] = _mm256_add_pd(J[1], t1); J[2] = _mm256_add_pd(J[2], t2);
  cross_d(u10, u11, v10, v11, v12, &J[3], &J[4], &J[5]);
  cross_d(u20, u21, v20, v21, v22, &t0, &t1, &t2);
  J[3] = _mm256_add_pd(J[3], t0); J[4] = _mm256_add_pd(J[4], t1); J[5] = _mm256_add_pd(J[5], t2);
  J[6] = fma(u11, v11, mul(u21, v21));
  acc->add(J, irls_weight4(o, loss, cost), o.r);
}
#endif

double fundamental_system(const Mat3& U, double s, const Mat3& V, const Vec3* x1, const Vec3* x2,
                          const double* w, int n, const Loss& loss, Mat7* H, Vec7* g) {
  const Mat3 F = compose_f(U, s, V);
  H->setZero();
  g->setZero();
  CostSum cost(loss);
  int i0 = 0;
#if defined(__AVX2__) && defined(__FMA__)
  {  // four points at a time, the rest below
    System4<7> acc;
    for (; i0 + 4 <= n; i0 += 4) fundamental_point4(F, U, s, V, x1, x2, w, i0, loss, &acc, &cost);
    acc.reduce(H, g);
  }
#endif
  for (int i = i0; i < n; ++i) {
    const double wi = w ? w[i] : 1.0;
    if (!(wi > 0.0)) continue;
    double r;
    Vec7 J;
    bool ok;
    fundamental_point(F, U, s, V, x1[i], x2[i], &r, &J, &ok);
    if (!ok) continue;
    const double r2 = r * r;
    cost.add(wi, r2);
    const double wr = wi * loss.weight(r2);
    accumulate_lower<7>(J, wr, r, H, g);
  }
  symmetrize<7>(H);
  return cost.total();
}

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

namespace detail {
double essential_sampson_jacobian(const Mat3& R, const Vec3& t, const Vec3& x1, const Vec3& x2, double J[5]) {
  const Vec3 tu = t.normalized();
  Vec3 b1, b2;
  tangent_basis(tu, &b1, &b2);
  double r = 0.0;
  Vec5 Jv = Vec5::Zero();
  bool ok;
  essential_point(skew3(tu) * R, R, b1, b2, x1, x2, &r, &Jv, &ok);
  for (int k = 0; k < 5; ++k) J[k] = ok ? Jv(k) : 0.0;
  return ok ? r : 0.0;
}
void essential_retract(const Mat3& R, const Vec3& t, const double d[5], Mat3* R_out, Vec3* t_out) {
  const Vec3 tu = t.normalized();
  Vec3 b1, b2;
  tangent_basis(tu, &b1, &b2);
  *R_out = R * so3_exp(Vec3(d[0], d[1], d[2]));
  *t_out = sphere_retract(tu, b1, b2, d[3], d[4]);
}
double fundamental_sampson_jacobian(const Mat3& U, double s, const Mat3& V, const Vec3& x1, const Vec3& x2,
                                    double J[7]) {
  double r = 0.0;
  Vec7 Jv = Vec7::Zero();
  bool ok;
  fundamental_point(compose_f(U, s, V), U, s, V, x1, x2, &r, &Jv, &ok);
  for (int k = 0; k < 7; ++k) J[k] = ok ? Jv(k) : 0.0;
  return ok ? r : 0.0;
}
void fundamental_retract(const Mat3& U, double s, const Mat3& V, const double d[7], Mat3* U_out, double* s_out,
                         Mat3* V_out) {
  *U_out = U * so3_exp(Vec3(d[0], d[1], d[2]));
  *V_out = V * so3_exp(Vec3(d[3], d[4], d[5]));
  *s_out = s + d[6];
}
}  // namespace detail

int refine_essential(const Vec3* x1, const Vec3* x2, const double* w, int n, const RefineOptions& opt, Pose* pose) {
  if (!pose || !x1 || !x2 || n <= 0 || opt.max_iterations <= 0) return 0;
  const double tn = pose->t.norm();
  if (!(tn > 0.0) || !std::isfinite(tn) || !pose->R.allFinite()) return 0;
  const Loss loss(opt.loss_scale);
  Mat3 R = pose->R;
  Vec3 t = pose->t / tn;  // E's scale does not change the Sampson error: same cost as the pose given
  Mat5 H;
  Vec5 g;
  double cost = essential_system(R, t, x1, x2, w, n, loss, &H, &g);
  if (!std::isfinite(cost)) return 0;
  double lambda = kLambda0;
  bool improved = false;
  int iter = 0;
  while (iter < opt.max_iterations) {
    if (g.cwiseAbs().maxCoeff() <= opt.gradient_tol) break;
    ++iter;
    const Vec5 d = lm_step<5>(H, g, lambda);
    if (!d.allFinite()) {
      lambda *= 10.0;
      if (lambda > kLambdaMax) break;
      continue;
    }
    if (d.norm() <= opt.step_tol) break;
    Vec3 b1, b2;
    tangent_basis(t, &b1, &b2);
    const Mat3 Rn = R * so3_exp(d.head<3>());
    const Vec3 tn_ = sphere_retract(t, b1, b2, d(3), d(4));
    Mat5 Hn;
    Vec5 gn;
    const double cn = essential_system(Rn, tn_, x1, x2, w, n, loss, &Hn, &gn);
    if (cn < cost) {
      const bool tiny = cost - cn <= kRelCostTol * cost;
      R = Rn;
      t = tn_;
      cost = cn;
      H = Hn;
      g = gn;
      improved = true;
      lambda = std::max(lambda * 0.1, kLambdaMin);
      if (tiny) break;
    } else {
      lambda *= 10.0;
      if (lambda > kLambdaMax) break;
    }
  }
  if (improved) {
    const Mat3 Rq = orthonormalize(R);
    // Re-orthonormalization moves R by ~1e-16; keep it only if it does not raise the cost.
    if (essential_system(Rq, t, x1, x2, w, n, loss, nullptr, nullptr) <= cost) R = Rq;
    pose->R = R;
    pose->t = t;
  }
  return iter;
}

int refine_fundamental(const Vec3* x1, const Vec3* x2, const double* w, int n, const RefineOptions& opt, Mat3* F) {
  if (!F || !x1 || !x2 || n <= 0 || opt.max_iterations <= 0 || !F->allFinite()) return 0;
  const double fnorm = F->norm();
  if (!(fnorm > 0.0)) return 0;
  const Loss loss(opt.loss_scale);
  const double cost_in = sampson_cost(*F, x1, x2, w, n, loss);
  Eigen::JacobiSVD<Mat3> svd(*F / fnorm, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Mat3 U = svd.matrixU(), V = svd.matrixV();
  const Vec3 sv = svd.singularValues();
  if (!(sv(0) > 0.0)) return 0;
  // The third singular vectors multiply 0: flipping them makes U, V proper rotations without changing F.
  if (U.determinant() < 0.0) U.col(2) *= -1.0;
  if (V.determinant() < 0.0) V.col(2) *= -1.0;
  double s = sv(1) / sv(0);
  Mat7 H;
  Vec7 g;
  double cost = fundamental_system(U, s, V, x1, x2, w, n, loss, &H, &g);
  if (!std::isfinite(cost)) return 0;
  double lambda = kLambda0;
  int iter = 0;
  while (iter < opt.max_iterations) {
    if (g.cwiseAbs().maxCoeff() <= opt.gradient_tol) break;
    ++iter;
    const Vec7 d = lm_step<7>(H, g, lambda);
    if (!d.allFinite()) {
      lambda *= 10.0;
      if (lambda > kLambdaMax) break;
      continue;
    }
    if (d.norm() <= opt.step_tol) break;
    const Mat3 Un = U * so3_exp(d.head<3>());
    const Mat3 Vn = V * so3_exp(d.segment<3>(3));
    const double sn = s + d(6);
    Mat7 Hn;
    Vec7 gn;
    const double cn = fundamental_system(Un, sn, Vn, x1, x2, w, n, loss, &Hn, &gn);
    if (cn < cost) {
      const bool tiny = cost - cn <= kRelCostTol * cost;
      U = Un;
      V = Vn;
      s = sn;
      cost = cn;
      H = Hn;
      g = gn;
      lambda = std::max(lambda * 0.1, kLambdaMin);
      if (tiny) break;
    } else {
      lambda *= 10.0;
      if (lambda > kLambdaMax) break;
    }
  }
  // Output: exactly rank 2 (outer products of two column pairs), the input's Frobenius norm.
  const Mat3 Fo = compose_f(U, s, V) * (fnorm / std::sqrt(1.0 + s * s));
  if (sampson_cost(Fo, x1, x2, w, n, loss) < cost_in) *F = Fo;
  return iter;
}
}  // namespace nefsac
