// Epipolar geometry helpers (see nefsac/geometry/epipolar.hpp for the conventions).
#include "nefsac/geometry/epipolar.hpp"


#include <cmath>

namespace nefsac {

Mat3 skew(const Vec3& v) {
  Mat3 S;
  S << 0.0, -v(2), v(1),
       v(2), 0.0, -v(0),
       -v(1), v(0), 0.0;
  return S;
}

Mat3 essential_from_pose(const Mat3& R, const Vec3& t) { return skew(t) * R; }

Mat3 fundamental_from_essential(const Mat3& E, const Mat3& K1inv, const Mat3& K2inv) {
  return K2inv.transpose() * E * K1inv;
}

bool decompose_essential(const Mat3& E, Mat3 Rs[4], Vec3 ts[4]) {
  if (!E.allFinite()) return false;
  Eigen::JacobiSVD<Mat3> svd(E, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Vec3 s = svd.singularValues();
  // Rank 2 at least (the two leading singular values of an essential matrix are equal; noisy ones are tolerated).
  if (!(s(0) > 0.0) || !(s(1) > 1e-10 * s(0))) return false;
  Mat3 U = svd.matrixU();
  Mat3 V = svd.matrixV();
  // Proper rotations: flipping the sign of U or V only changes the sign of E (same set of four candidates).
  if (U.determinant() < 0.0) U = -U;
  if (V.determinant() < 0.0) V = -V;
  Mat3 W;
  W << 0.0, -1.0, 0.0,
       1.0, 0.0, 0.0,
       0.0, 0.0, 1.0;
  const Mat3 R1 = U * W * V.transpose();
  const Mat3 R2 = U * W.transpose() * V.transpose();
  const Vec3 t = U.col(2);  // unit norm
  Rs[0] = R1; ts[0] = t;
  Rs[1] = R1; ts[1] = -t;
  Rs[2] = R2; ts[2] = t;
  Rs[3] = R2; ts[3] = -t;
  return true;
}

bool triangulate_depths(const Mat3& R, const Vec3& t, const Vec3& x1, const Vec3& x2, double* lambda1,
                        double* lambda2) {
  // Midpoint method in camera-2 coordinates: minimize |lambda1 a + t - lambda2 b|^2 with a = R x1, b = x2.
  const Vec3 a = R * x1;
  const Vec3& b = x2;
  const double aa = a.dot(a), bb = b.dot(b), ab = a.dot(b);
  const double at = a.dot(t), bt = b.dot(t);
  const double det = a.cross(b).squaredNorm();  // = aa bb - ab^2, without the cancellation
  if (!(det > 1e-18 * aa * bb)) return false;  // parallel rays (or non-finite input)
  const double inv = 1.0 / det;
  *lambda1 = (ab * bt - bb * at) * inv;
  *lambda2 = (aa * bt - ab * at) * inv;
  return std::isfinite(*lambda1) && std::isfinite(*lambda2);
}

namespace {
int count_in_front(const Mat3& R, const Vec3& t, const Vec3* x1, const Vec3* x2, int n) {
  int c = 0;
  for (int i = 0; i < n; ++i) {
    double l1, l2;
    if (triangulate_depths(R, t, x1[i], x2[i], &l1, &l2) && l1 > 0.0 && l2 > 0.0) ++c;
  }
  return c;
}
}  // namespace

int pose_from_essential(const Mat3& E, const Vec3* x1, const Vec3* x2, int n, Pose* pose) {
  Mat3 Rs[4];
  Vec3 ts[4];
  if (n <= 0 || !decompose_essential(E, Rs, ts)) return 0;
  int best = 0, best_k = -1;
  for (int k = 0; k < 4; ++k) {
    const int c = count_in_front(Rs[k], ts[k], x1, x2, n);
    if (c > best) {
      best = c;
      best_k = k;
    }
  }
  if (best_k < 0) return 0;
  pose->R = Rs[best_k];
  pose->t = ts[best_k];
  return best;
}

namespace {
// Pose of an essential matrix without an SVD: t spans the left null space of E (t^T E = 0, the largest cross
// product of two columns), and with E scaled to singular values (1, 1, 0) the twisted pair of rotations is
// R = cof(E) -/+ [t]_x E  (from cof([t]_x R) = t t^T R and [t]_x [t]_x = t t^T - I).
bool twisted_pair(const Mat3& E_in, Mat3 Rs[2], Vec3* t_out) {
  const double fn = E_in.norm();
  if (!(fn > 0.0) || !std::isfinite(fn)) return false;
  const Mat3 E = E_in * (std::sqrt(2.0) / fn);
  const Vec3 a = E.col(0).cross(E.col(1)), b = E.col(0).cross(E.col(2)), c = E.col(1).cross(E.col(2));
  const double na = a.squaredNorm(), nb = b.squaredNorm(), nc = c.squaredNorm();
  Vec3 t = na >= nb && na >= nc ? a : (nb >= nc ? b : c);
  const double nt = t.norm();
  if (!(nt > 1e-12)) return false;
  t /= nt;
  Mat3 cof;
  cof.row(0) = E.row(1).cross(E.row(2));
  cof.row(1) = E.row(2).cross(E.row(0));
  cof.row(2) = E.row(0).cross(E.row(1));
  const Mat3 tE = skew(t) * E;
  Rs[0] = cof - tE;
  Rs[1] = cof + tE;
  *t_out = t;
  return true;
}
}  // namespace

// The candidate with the most points in front of both cameras is kept, as pose_from_essential does.
int pose_from_essential_fast(const Mat3& E, const Vec3* x1, const Vec3* x2, int n, Pose* pose) {
  Mat3 Rs[2];
  Vec3 t;
  if (n <= 0 || !twisted_pair(E, Rs, &t)) return 0;
  int best = 0;
  for (int r = 0; r < 2; ++r)
    for (int sgn = -1; sgn <= 1; sgn += 2) {
      const Vec3 ts = double(sgn) * t;
      const int cnt = count_in_front(Rs[r], ts, x1, x2, n);
      if (cnt > best) {
        best = cnt;
        pose->R = Rs[r];
        pose->t = ts;
      }
    }
  return best;
}

bool essential_cheirality(const Mat3& E, const Vec3* x1, const Vec3* x2, int n) {
  Mat3 Rs[2];
  Vec3 t;
  if (n <= 0 || !twisted_pair(E, Rs, &t)) return false;
  for (int r = 0; r < 2; ++r)
    for (int sgn = -1; sgn <= 1; sgn += 2) {
      const Vec3 ts = double(sgn) * t;
      int i = 0;
      for (; i < n; ++i) {
        double l1, l2;
        if (!triangulate_depths(Rs[r], ts, x1[i], x2[i], &l1, &l2) || !(l1 > 0.0) || !(l2 > 0.0)) break;
      }
      if (i == n) return true;
    }
  return false;
}

bool all_in_front(const Pose& pose, const Vec3* x1, const Vec3* x2, int n) {
  for (int i = 0; i < n; ++i) {
    double l1, l2;
    if (!triangulate_depths(pose.R, pose.t, x1[i], x2[i], &l1, &l2) || !(l1 > 0.0) || !(l2 > 0.0)) return false;
  }
  return true;
}


}  // namespace nefsac
