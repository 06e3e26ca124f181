// Robust homography x2 ~ H x1 from pixel correspondences: LO-RANSAC over the 4-point solver, MSAC scoring on the
// one-sided transfer error in pixels, the standard adaptive termination, a weighted-DLT local optimization on each
// new best model. The planar / panoramic test of nefsac.colmap and nefsac.estimate_homography use it.
#pragma once
#include <cstdint>
#include <vector>

#include "nefsac/geometry/types.hpp"
#include "nefsac/robust/result.hpp"

namespace nefsac {

struct HomographyOptions {
  double threshold = 4.0;     // pixels: an inlier's transfer error |x2 - H x1| is at most this
  double confidence = 0.999;  // of having drawn an all-inlier sample when the run stops
  int min_iterations = 50;
  int max_iterations = 10000;
  uint64_t seed = 0;
  int lo_refits = 3;          // weighted DLT refits per local optimization (0: none)
};

struct HomographyResult {
  Mat3 H = Mat3::Identity();     // pixels, H(2, 2) = 1 where it is not ~0, else unit Frobenius norm
  std::vector<uint8_t> inliers;  // caller's order, against H
  int num_inliers = 0;
  bool success = false;
  Reason reason = Reason::NoModel;
  double cost = 0.0;             // MSAC cost (sum of min(e^2, t^2) / t^2)
  int64_t iterations = 0, models = 0, lo_runs = 0;
  double seconds = 0.0;
};

// x1, x2: n points each, row-major (x, y) pixels.
HomographyResult estimate_homography(const double* x1, const double* x2, int n, const HomographyOptions& opt);

struct HomographyInput {
  const double* x1 = nullptr;
  const double* x2 = nullptr;
  int n = 0;
};
// Every pair with the same options on up to `threads` threads (<= 0: all cores); results in input order, not
// depending on the thread count.
std::vector<HomographyResult> estimate_homography_batch(const std::vector<HomographyInput>& in,
                                                        const HomographyOptions& opt, int threads);

}  // namespace nefsac
