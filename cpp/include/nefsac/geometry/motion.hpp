// Motion between two views: the one-sided homography transfer error and the no-motion test of an E estimate.
#pragma once
#include <cstdint>

#include "nefsac/geometry/types.hpp"

namespace nefsac {

// The squared one-sided transfer error |x2 - H x1|^2 (inhomogeneous points; 1e300 where H x1 is at infinity).
inline double homography_transfer_sq(const Mat3& H, double x1, double y1, double x2, double y2) {
  const double u = H(0, 0) * x1 + H(0, 1) * y1 + H(0, 2);
  const double v = H(1, 0) * x1 + H(1, 1) * y1 + H(1, 2);
  const double w = H(2, 0) * x1 + H(2, 1) * y1 + H(2, 2);
  if (w == 0.0) return 1e300;
  const double du = u / w - x2, dv = v / w - y2;
  return du * du + dv * dv;
}

// Pixel points (structure of arrays) with an inlier mask.
struct MaskedPoints {
  const double *x1, *y1, *x2, *y2;
  const uint8_t* inliers;
  int n;
};

// No motion: the inliers show no parallax. True when a homography maps the inliers to within a tolerance
// (median transfer error, pixels): the identity (x2 = x1) within `threshold`; with E given (normalized
// coordinates, K1 and K2 with K(2, 2) = 1), also K2 R K1^-1 for either rotation of E's decomposition within
// 2 x threshold (they carry E's error), and the rotation fitted to the inliers' unit rays r1, r2 (nr of them;
// orthogonal Procrustes, refitted twice on the half it maps closest) within 1.25 x threshold (under pure
// rotation E's own rotation is poorly determined; the fitted one leaves only the noise).
bool shows_no_motion(const MaskedPoints& pts, double threshold, const Mat3* E, const Mat3& K1, const Mat3& K2,
                     const Vec3* r1, const Vec3* r2, int nr);

}  // namespace nefsac
