// Weighted (normalized) 8-point fits of E and F: Hartley conditioning, the smallest eigenvector of the 9x9
// weighted normal matrix sum_i w_i a_i a_i^T (a_i = kron(x2_i, x1_i)), then the projection onto rank 2
// (F) or onto the essential manifold (E: singular values 1, 1, 0). O(n) time, fixed-size storage only.
#include "nefsac/solvers/linear.hpp"

#include <cmath>

namespace nefsac {
namespace {

using Mat9 = Eigen::Matrix<double, 9, 9>;
using Vec9 = Eigen::Matrix<double, 9, 1>;

inline double weight(const double* w, int i) { return w ? w[i] : 1.0; }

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
  Mat9 M = Mat9::Zero();
  for (int i = 0; i < n; ++i) {
    const double wi = weight(w, i);
    if (!(wi > 0.0)) continue;
    const Vec3 a = *T1 * x1[i];
    const Vec3 b = *T2 * x2[i];
    Vec9 r;
    for (int p = 0; p < 3; ++p)
      for (int q = 0; q < 3; ++q) r(3 * p + q) = b(p) * a(q);
    M.selfadjointView<Eigen::Lower>().rankUpdate(r, wi);
  }
  M.triangularView<Eigen::StrictlyUpper>() = M.transpose();
  Eigen::SelfAdjointEigenSolver<Mat9> es(M);
  if (es.info() != Eigen::Success) return false;
  const Vec9 ev = es.eigenvalues();
  // A second (near-)zero eigenvalue: the solution is not unique (e.g. zero translation, repeated points).
  if (!(ev(1) > 1e-11 * ev(8))) return false;
  const Vec9 v = es.eigenvectors().col(0);
  for (int p = 0; p < 3; ++p)
    for (int q = 0; q < 3; ++q) (*G)(p, q) = v(3 * p + q);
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
