// DEGENSAC's degeneracy test of a 7-point sample: is the F it gave explained by a dominant plane?
// O. Chum, T. Werner, J. Matas, "Two-view geometry estimation unaffected by a dominant plane", CVPR 2005.
// If 5 (or more) of the 7 points lie on a plane, one of the triplets {0,1,2}, {3,4,5}, {0,1,6}, {3,4,6}, {2,5,6}
// is made of plane points only, and the homography compatible with F through it (Hartley & Zisserman,
// Result 13.6) is the plane's. The recovery (F = [e']_x H from two off-plane points, plane and parallax) is
// fundamental_from_homography_2pt in nefsac/solvers/homography.hpp, run by PlaneAndParallax below.
#pragma once
#include <algorithm>
#include <cstdint>
#include <vector>

#include "nefsac/geometry/types.hpp"
#include "nefsac/robust/data.hpp"
#include "nefsac/robust/rng.hpp"
#include "nefsac/robust/termination.hpp"
#include "nefsac/robust/verifier.hpp"
#include "nefsac/solvers/homography.hpp"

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

// DEGENSAC's plane-and-parallax for Ransac<Problem>: given the plane H (conditioned coordinates) of a degenerate
// sample's model, models F = [e']_x H from pairs of correspondences off the plane (Problem::from_homography), each
// kept when it lowers the best cost.
template <class Problem>
class PlaneAndParallax {
 public:
  PlaneAndParallax(Problem& problem, Verifier<Problem>& verifier, const Correspondences& data, double confidence,
                   Rng& rng)
      : P_(problem), v_(verifier), d_(data), confidence_(confidence), rng_(rng), off_(size_t(data.n)) {}

  void run(const Mat3& H_cond, Best* b) {
    const Mat3 Hpix = d_.T2.inverse() * H_cond * d_.T1;
    int k = 0;
    const double thr2 = v_.scorer().threshold_sq();
    for (int i = 0; i < d_.n; ++i)
      if (homography_transfer_sq(Hpix, d_.x1[i], d_.y1[i], d_.x2[i], d_.y2[i]) > thr2) off_[k++] = i;
    if (k < 2) return;
    const int draws = std::min<int64_t>(100, ransac_needed(double(b->inliers) / d_.n, 2, confidence_));
    for (int it = 0; it < draws; ++it) {
      const int a = off_[rng_.uniform(uint32_t(k))];
      int c = off_[rng_.uniform(uint32_t(k))];
      if (a == c) continue;
      Mat3 M;
      if (!P_.from_homography(H_cond, a, c, &M)) continue;
      const Eval ev = v_.evaluate(M, b->cost, false);
      if (!ev.stopped && ev.cost < b->cost) { b->model = M; b->cost = ev.cost; b->inliers = ev.fits; }
    }
  }

 private:
  Problem& P_;
  Verifier<Problem>& v_;
  const Correspondences& d_;
  double confidence_;
  Rng& rng_;
  std::vector<int> off_;  // the correspondences off the plane
};
}  // namespace nefsac
