// Levenberg-Marquardt refinement of F with rank 2 kept exactly (the parametrisation: refine_essential.cpp).
#include "refine_common.hpp"

namespace nefsac {
namespace {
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

}  // namespace

namespace detail {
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
