// DEGENSAC's degeneracy test of a 7-point sample: is the F it gave explained by a dominant plane?
// O. Chum, T. Werner, J. Matas, "Two-view geometry estimation unaffected by a dominant plane", CVPR 2005.
// If 5 (or more) of the 7 points lie on a plane, one of the triplets {0,1,2}, {3,4,5}, {0,1,6}, {3,4,6}, {2,5,6}
// is made of plane points only, and the homography compatible with F through it (Hartley & Zisserman,
// Result 13.6) is the plane's. The recovery (F = [e']_x H from two off-plane points, plane and parallax) is
// fundamental_from_homography_2pt in nefsac/solvers/homography.hpp, driven by the estimator loop.
#pragma once
#include "nefsac/geometry/types.hpp"

namespace nefsac {
// Number of the triplets above and the triplets themselves (indices into the 7-point sample).
constexpr int kDegensacTriplets = 5;
extern const int kDegensacTriplet[kDegensacTriplets][3];

// Returns true when the 7-point sample is H-degenerate (>= 5 of the 7 points on a plane homography consistent
// with F); *H receives it (unit Frobenius norm; H may be nullptr).
// F: the 7-point solution (x2^T F x1 = 0) for x1, x2: the 7 sample correspondences, homogeneous (any z != 0),
// in the same coordinates as F (e.g. the conditioned ones). h_threshold_sq: squared one-sided transfer error
// |x2 - H x1|^2 (homography_transfer_sq) below which a point is on the plane, in squared units of those
// coordinates (pixels^2 * cond_per_px^2 for conditioned points).
// When several homographies qualify, the one with the most consistent points (then the smallest summed error)
// is returned.
bool degensac_sample_is_degenerate(const Mat3& F, const Vec3* x1, const Vec3* x2, double h_threshold_sq, Mat3* H);

// The number of the n points with homography_transfer_sq(H, ...) < h_threshold_sq (homogeneous, any z != 0).
int degensac_count_on_plane(const Mat3& H, const Vec3* x1, const Vec3* x2, int n, double h_threshold_sq);
}  // namespace nefsac
