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
#include "refine_common.hpp"

namespace nefsac {
namespace {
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

}  // namespace nefsac
