// DEGENSAC degeneracy test (Chum, Werner, Matas, CVPR 2005).
#include "nefsac/robust/degensac.hpp"

#include <cmath>

#include "nefsac/solvers/homography.hpp"

namespace nefsac {
const int kDegensacTriplet[kDegensacTriplets][3] = {{0, 1, 2}, {3, 4, 5}, {0, 1, 6}, {3, 4, 6}, {2, 5, 6}};

namespace {
inline double transfer_sq(const Mat3& H, const Vec3& a, const Vec3& b) {
  if (a(2) == 0.0 || b(2) == 0.0) return 1e300;
  return homography_transfer_sq(H, a(0) / a(2), a(1) / a(2), b(0) / b(2), b(1) / b(2));
}
}  // namespace

int degensac_count_on_plane(const Mat3& H, const Vec3* x1, const Vec3* x2, int n, double h_threshold_sq) {
  int c = 0;
  for (int i = 0; i < n; ++i) c += transfer_sq(H, x1[i], x2[i]) < h_threshold_sq;
  return c;
}

bool degensac_sample_is_degenerate(const Mat3& F, const Vec3* x1, const Vec3* x2, double h_threshold_sq, Mat3* H) {
  int best_count = 0;
  double best_err = 0.0;
  Mat3 best = Mat3::Zero();
  for (int k = 0; k < kDegensacTriplets; ++k) {
    Vec3 a[3], b[3];
    for (int j = 0; j < 3; ++j) {
      a[j] = x1[kDegensacTriplet[k][j]];
      b[j] = x2[kDegensacTriplet[k][j]];
    }
    Mat3 Hk;
    if (!homography_from_fundamental_3pt(F, a, b, &Hk)) continue;
    int count = 0;
    double err = 0.0;
    for (int i = 0; i < 7; ++i) {
      const double e = transfer_sq(Hk, x1[i], x2[i]);
      if (e < h_threshold_sq) {
        ++count;
        err += e;
      }
    }
    if (count > best_count || (count == best_count && count > 0 && err < best_err)) {
      best_count = count;
      best_err = err;
      best = Hk;
    }
  }
  if (best_count < 5) return false;
  if (H) *H = best;
  return true;
}
}  // namespace nefsac
