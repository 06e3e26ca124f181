// Homographies: 4-point solver, weighted conditioned DLT, the homography compatible with F through 3 points
// (Hartley & Zisserman, Result 13.6) and plane-and-parallax F from H and two off-plane points (H&Z 13.3).
#include "nefsac/solvers/homography.hpp"

#include <Eigen/SVD>
#include <Eigen/LU>
#include <cmath>

namespace nefsac {
namespace {
using Vec9 = Eigen::Matrix<double, 9, 1>;
using Mat9 = Eigen::Matrix<double, 9, 9>;

inline Mat3 skew3(const Vec3& v) {
  Mat3 S;
  S << 0.0, -v(2), v(1), v(2), 0.0, -v(0), -v(1), v(0), 0.0;
  return S;
}

inline double det3(const Vec3& a, const Vec3& b, const Vec3& c) { return a.dot(b.cross(c)); }

// |det(a, b, c)| small relative to the norms: the three homogeneous points are (nearly) collinear.
inline bool collinear(const Vec3& a, const Vec3& b, const Vec3& c, double d) {
  return !(std::abs(d) > 1e-12 * a.norm() * b.norm() * c.norm());
}

// The matrix [l0 a, l1 b, l2 c] mapping e1, e2, e3, (1,1,1) to a, b, c, d (projective basis). False if degenerate.
inline bool basis_matrix(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d, Mat3* P) {
  const double dabc = det3(a, b, c), ddbc = det3(d, b, c), dadc = det3(a, d, c), dabd = det3(a, b, d);
  if (collinear(a, b, c, dabc) || collinear(d, b, c, ddbc) || collinear(a, d, c, dadc) || collinear(a, b, d, dabd))
    return false;
  P->col(0) = (ddbc / dabc) * a;
  P->col(1) = (dadc / dabc) * b;
  P->col(2) = (dabd / dabc) * c;
  return true;
}

inline bool normalize_frobenius(Mat3* M) {
  const double nrm = M->norm();
  if (!(nrm > 0.0) || !std::isfinite(nrm)) return false;
  *M /= nrm;
  return true;
}

// Weighted Hartley conditioning: weighted centroid to the origin, weighted mean distance sqrt(2).
inline bool conditioning(const Vec3* x, const double* w, int n, Mat3* T) {
  double sw = 0.0, cx = 0.0, cy = 0.0;
  for (int i = 0; i < n; ++i) {
    const double wi = w ? w[i] : 1.0;
    if (!(wi > 0.0)) continue;
    sw += wi;
    cx += wi * x[i](0) / x[i](2);
    cy += wi * x[i](1) / x[i](2);
  }
  if (!(sw > 0.0)) return false;
  cx /= sw;
  cy /= sw;
  double md = 0.0;
  for (int i = 0; i < n; ++i) {
    const double wi = w ? w[i] : 1.0;
    if (!(wi > 0.0)) continue;
    md += wi * std::hypot(x[i](0) / x[i](2) - cx, x[i](1) / x[i](2) - cy);
  }
  md /= sw;
  if (!(md > 0.0) || !std::isfinite(md)) return false;
  const double sc = std::sqrt(2.0) / md;
  *T << sc, 0.0, -sc * cx, 0.0, sc, -sc * cy, 0.0, 0.0, 1.0;
  return true;
}
}  // namespace

bool solve_homography_4pt(const Vec3* x1, const Vec3* x2, Mat3* H) {
  Mat3 P1, P2;
  if (!basis_matrix(x1[0], x1[1], x1[2], x1[3], &P1)) return false;
  if (!basis_matrix(x2[0], x2[1], x2[2], x2[3], &P2)) return false;
  // P1 is invertible (its columns are non-collinear); the adjugate avoids dividing by the determinant.
  Mat3 adj;
  adj.row(0) = P1.col(1).cross(P1.col(2)).transpose();
  adj.row(1) = P1.col(2).cross(P1.col(0)).transpose();
  adj.row(2) = P1.col(0).cross(P1.col(1)).transpose();
  if (P1.determinant() < 0.0) adj = -adj;  // keep det(H) sign-consistent (irrelevant projectively)
  *H = P2 * adj;
  return normalize_frobenius(H) && H->allFinite();
}

bool fit_homography_linear(const Vec3* x1, const Vec3* x2, const double* w, int n, Mat3* H) {
  if (n < 4 || !x1 || !x2 || !H) return false;
  Mat3 T1, T2;
  if (!conditioning(x1, w, n, &T1) || !conditioning(x2, w, n, &T2)) return false;
  Mat9 A = Mat9::Zero();
  int used = 0;
  for (int i = 0; i < n; ++i) {
    const double wi = w ? w[i] : 1.0;
    if (!(wi > 0.0)) continue;
    ++used;
    const Vec3 p = T1 * (x1[i] / x1[i](2));
    const Vec3 q = T2 * (x2[i] / x2[i](2));
    // Rows of the DLT (h = H row-major): [0, -p^T, y p^T] and [p^T, 0, -x p^T] for q = (x, y, 1).
    Vec9 r1, r2;
    r1 << 0.0, 0.0, 0.0, -p(0), -p(1), -p(2), q(1) * p(0), q(1) * p(1), q(1) * p(2);
    r2 << p(0), p(1), p(2), 0.0, 0.0, 0.0, -q(0) * p(0), -q(0) * p(1), -q(0) * p(2);
    A.selfadjointView<Eigen::Lower>().rankUpdate(r1, wi);
    A.selfadjointView<Eigen::Lower>().rankUpdate(r2, wi);
  }
  if (used < 4) return false;
  A = A.selfadjointView<Eigen::Lower>();
  // A is symmetric positive semi-definite: its singular vectors are its eigenvectors (decreasing order).
  Eigen::JacobiSVD<Mat9> svd(A, Eigen::ComputeFullV);
  const Vec9 ev = svd.singularValues();
  // The null space must be one-dimensional.
  if (!(ev(7) > 1e-14 * ev(0))) return false;
  const Vec9 h = svd.matrixV().col(8);
  Mat3 Hn;
  Hn << h(0), h(1), h(2), h(3), h(4), h(5), h(6), h(7), h(8);
  *H = T2.inverse() * Hn * T1;
  return normalize_frobenius(H) && H->allFinite();
}

bool homography_from_fundamental_3pt(const Mat3& F, const Vec3* x1, const Vec3* x2, Mat3* H) {
  // e': left null vector of F (F^T e' = 0), the best-conditioned cross product of two columns of F.
  const Vec3 c01 = F.col(0).cross(F.col(1)), c02 = F.col(0).cross(F.col(2)), c12 = F.col(1).cross(F.col(2));
  Vec3 e = c01;
  if (c02.squaredNorm() > e.squaredNorm()) e = c02;
  if (c12.squaredNorm() > e.squaredNorm()) e = c12;
  const double en = e.norm();
  if (!(en > 0.0) || !std::isfinite(en)) return false;
  e /= en;
  const Mat3 A = skew3(e) * F;
  Mat3 M;
  Vec3 b;
  for (int i = 0; i < 3; ++i) {
    const Vec3 xe = x2[i].cross(e);
    const double d = xe.squaredNorm();
    if (!(d > 1e-24 * x2[i].squaredNorm())) return false;  // x2_i at the epipole
    b(i) = x2[i].cross(A * x1[i]).dot(xe) / d;
    M.row(i) = x1[i].transpose();
  }
  const double dm = M.determinant();
  if (collinear(x1[0], x1[1], x1[2], dm)) return false;
  const Vec3 m = M.inverse() * b;
  *H = A - e * m.transpose();
  return normalize_frobenius(H) && H->allFinite();
}

bool fundamental_from_homography_2pt(const Mat3& H, const Vec3* x1, const Vec3* x2, Mat3* F) {
  Vec3 l[2];
  for (int i = 0; i < 2; ++i) {
    const Vec3 hx = H * x1[i];
    l[i] = hx.cross(x2[i]);
    // A point on the plane (H x1 ~ x2) carries no parallax.
    if (!(l[i].norm() > 1e-12 * hx.norm() * x2[i].norm())) return false;
  }
  Vec3 e = l[0].cross(l[1]);
  if (!(e.norm() > 1e-12 * l[0].norm() * l[1].norm())) return false;  // the two parallax lines coincide
  *F = skew3(e) * H;
  return normalize_frobenius(F) && F->allFinite();
}
}  // namespace nefsac
