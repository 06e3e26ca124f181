// Robust homography x2 ~ H x1 from pixel correspondences, a Problem of the robust loop Ransac<Problem> (the
// machinery of E and F: uniform or PROSAC sampling, SPRT, LO-RANSAC, MSAC or MAGSAC++ scoring, the adaptive
// termination, the polish and the final refinement): the 4-point solver in Hartley-conditioned coordinates, the
// one-sided transfer error |x2 - H x1|^2 in pixels as the residual, weighted DLT as the least-squares fit, a
// Levenberg-Marquardt refinement of the transfer error. No sample filter, no point check, no degeneracy stage.
// The planar / panoramic test of nefsac.colmap and nefsac.estimate_homography use it.
#pragma once
#include <cstdint>
#include <vector>

#include "nefsac/estimators/estimators.hpp"
#include "nefsac/geometry/types.hpp"
#include "nefsac/robust/options.hpp"
#include "nefsac/robust/result.hpp"

namespace nefsac {

struct HomographyResult {
  Mat3 H = Mat3::Identity();     // pixels, H(2, 2) = 1 where it is not ~0, else unit Frobenius norm
  std::vector<uint8_t> inliers;  // caller's order, against H (all zero unless success)
  int num_inliers = 0;
  bool success = false;
  Reason reason = Reason::NoModel;
  double cost = 0.0;             // the score's cost of H (MSAC: sum of min(e^2, t^2) / t^2)
  Stats stats;
};

// in.x1, in.x2: in.n points each, row-major (x, y) pixels; in.quality (optional): PROSAC's order. The options'
// filter fields are not read (the loop runs unfiltered); K1, K2 and the image sizes are not read.
HomographyResult estimate_homography(const PairInput& in, const RansacOptions& opt);

// Every pair with the same options on up to `threads` threads (<= 0: all cores); results in input order, not
// depending on the thread count.
std::vector<HomographyResult> estimate_homography_batch(const std::vector<PairInput>& in, const RansacOptions& opt,
                                                        int threads);

}  // namespace nefsac
