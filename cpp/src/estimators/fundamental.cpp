// Fundamental matrix estimation: 7-point minimal solver, oriented epipolar constraint, DEGENSAC,
// LS / LM with rank 2, all in Hartley-conditioned coordinates; scored in pixels.
#include <algorithm>
#include <cmath>

#include "nefsac/estimators/estimators.hpp"
#include "nefsac/estimators/prepare.hpp"
#include "nefsac/estimators/problem_base.hpp"
#include "nefsac/estimators/run.hpp"
#include "nefsac/geometry/epipolar.hpp"
#include "nefsac/robust/degensac.hpp"
#include "nefsac/robust/ransac.hpp"
#include "nefsac/solvers/fundamental_7pt.hpp"
#include "nefsac/solvers/homography.hpp"
#include "nefsac/solvers/linear.hpp"
#include "nefsac/solvers/refine.hpp"

namespace nefsac {
namespace {

class FundamentalProblem : ProblemBase {
 public:
  static constexpr int kMinimal = 7;
  static constexpr int kNonMinimal = 8;
  static constexpr bool kDegeneracy = true;
  // Every inlier must satisfy the oriented epipolar constraint (robust/verifier.hpp, evaluate): the sign of
  // (e' x x2) . (F x1) that most of the model's first inliers share (point_setup, point_ok below).
  static constexpr bool kPointCheck = true;
  // The adaptive filter's tuning for F (FilterPolicy; bench/results/ holds the measurements behind the values).
  static constexpr FilterPolicy filter_policy() {
    FilterPolicy p;
    // F's samples are cheap to examine and its runs need the guided hits: they count in full, and F guides its
    // batches once a model is known (KITTI 06 hard's inlier ratios, ~0.35, end sooner).
    p.guided_hit_weight = 1.0;
    p.guide_beyond_scarce = true;
    // F's cost comparison is close (cheap samples), so the assumed gain decides it: 8 (4 left hard pairs
    // unfiltered, 32 switched easy pairs on), and a filter that is off must promise half the unfiltered cost.
    p.assumed_gain = 8.0;
    p.counted_assumed_gain = 8.0;
    p.switch_on_margin = 0.5;
    // Counted unit costs, measured as E's.
    p.cost_draw = 0.16e-6;
    p.cost_solve = 0.9e-6;
    p.cost_model = 0.11e-6;
    p.cost_point = 7.1e-9;
    p.cost_scored = 0.02e-6;
    // F's 7-point samples cost 3-17 scores by model: at 16 only the hardest pairs go deep.
    p.scarce_cost_ratio = 16.0;
    return p;
  }

  FundamentalProblem(const Correspondences& d, double h_threshold_cond)
      : ProblemBase(d), h_thr_sq_(h_threshold_cond * h_threshold_cond) {}

  bool sample_ok(const int* idx) const { return distinct(idx, kMinimal); }
  int solve(const int* idx, std::vector<Mat3>* out) {
    gather(idx, kMinimal);
    return solve_fundamental_7pt(g1_.data(), g2_.data(), out);
  }
  // The epipole e' of image 2 (F^T e' = 0): the largest cross product of two columns of F; false when F has rank < 2.
  static bool epipole2(const Mat3& F, Vec3* e_out) {
    const Vec3 c0 = F.col(0), c1 = F.col(1), c2 = F.col(2);
    Vec3 e = c0.cross(c1);
    const Vec3 e02 = c0.cross(c2), e12 = c1.cross(c2);
    if (e02.squaredNorm() > e.squaredNorm()) e = e02;
    if (e12.squaredNorm() > e.squaredNorm()) e = e12;
    *e_out = e;
    return e.squaredNorm() >= 1e-30;
  }
  // Oriented epipolar constraint (Chum, Werner, Matas 2004): (e' x x2_i) . (F x1_i) has one sign on the sample.
  bool check(const Mat3& F, const int* idx) {
    Vec3 e;
    if (!epipole2(F, &e)) return false;
    double sign0 = 0.0;
    for (int i = 0; i < kMinimal; ++i) {
      const Vec3 a = d_.c1(idx[i]);
      const Vec3 b = d_.c2(idx[i]);
      const double s = e.cross(b).dot(F * a);
      if (i == 0) sign0 = s;
      else if (s * sign0 < 0.0) return false;
    }
    return true;
  }
  // The same constraint on every inlier: the sign is the one most of the first k inliers idx[0..k) share.
  bool point_setup(const Mat3& F, const int* idx, int k) {
    Vec3 e;
    if (!epipole2(F, &e)) return false;
    // (e x c2_i) . (F c1_i) = -c2_i^T [e]_x F c1_i = p2_i^T N p1_i on the pixel points p = (x, y, 1), with
    // N = -T2^T [e]_x F T1: one bilinear form per point (the cross and matrix products per point were 5% of a
    // PROSAC F run).
    chk_N_ = -(d_.T2.transpose() * skew(e) * F * d_.T1);
    int pos = 0;
    for (int i = 0; i < k; ++i) pos += oriented(idx[i]) > 0.0;
    if (2 * pos < k) chk_N_ = -chk_N_;
    return true;
  }
  bool point_ok(int i) const { return oriented(i) > 0.0; }
  bool fit(const int* idx, const double* w, int n, Mat3* F) {
    gather(idx, n);
    return fit_fundamental_linear(g1_.data(), g2_.data(), w, n, F);
  }
  bool refine(const int* idx, const double* w, int n, int iters, double loss_scale, Mat3* F) {
    gather(idx, n);
    RefineOptions o;
    o.max_iterations = iters;
    o.loss_scale = loss_scale;
    refine_fundamental(g1_.data(), g2_.data(), w, n, o, F);
    return F->allFinite();
  }
  bool degenerate(const Mat3& F, const int* idx, Mat3* H) {
    gather(idx, kMinimal);
    return degensac_sample_is_degenerate(F, g1_.data(), g2_.data(), h_thr_sq_, H);
  }
  bool from_homography(const Mat3& H, int i, int j, Mat3* F) {
    const Vec3 a[2] = {d_.c1(i), d_.c1(j)}, b[2] = {d_.c2(i), d_.c2(j)};
    return fundamental_from_homography_2pt(H, a, b, F) && F->allFinite();
  }

 private:
  double oriented(int i) const {
    const Mat3& N = chk_N_;
    const double x1 = d_.x1[size_t(i)], y1 = d_.y1[size_t(i)], x2 = d_.x2[size_t(i)], y2 = d_.y2[size_t(i)];
    return x2 * (N(0, 0) * x1 + N(0, 1) * y1 + N(0, 2)) + y2 * (N(1, 0) * x1 + N(1, 1) * y1 + N(1, 2)) +
           (N(2, 0) * x1 + N(2, 1) * y1 + N(2, 2));
  }
  Mat3 chk_N_ = Mat3::Zero();
  double h_thr_sq_;
};

}  // namespace

Result estimate_fundamental(const PairInput& in, const RansacOptions& opt, RankerFactory* filter) {
  Result res;
  const auto t0 = Clock::now();
  // F needs a point beyond the 7-point sample: 7 points always fit (1-3 models) and verify nothing.
  if (in.n < FundamentalProblem::kMinimal + 1) {
    res.reason = Reason::TooFewPoints;
    res.inliers.assign(size_t(std::max(in.n, 0)), 0);
    return res;
  }
  Rng rng(opt.seed);
  Correspondences d;
  prepare_correspondences(in, hartley_conditioning(in.x1, in.n), hartley_conditioning(in.x2, in.n), rng, &d);
  if (input_degenerate(d, opt.threshold)) {
    res.reason = Reason::DegenerateInput;
    res.inliers.assign(in.n, 0);
    return res;
  }
  FundamentalProblem problem(d, opt.threshold * d.cond_per_px);
  run_robust(problem, in, d, opt, rng, filter, 1.5, &res);
  if (res.inliers.empty()) { res.inliers.assign(in.n, 0); res.stats.seconds_total = seconds_since(t0); return res; }
  res.model = res.F;  // F is reported in pixels
  res.success = res.num_inliers >= FundamentalProblem::kMinimal + 1;
  if (!res.success) res.reason = Reason::NoModel;
  std::vector<double> flow;  // squared (the median against the squared threshold: no hypot per inlier)
  flow.reserve(size_t(res.num_inliers));
  for (int i = 0; i < d.n; ++i)
    if (res.inliers[i]) {
      const double dx = d.x2[i] - d.x1[i], dy = d.y2[i] - d.y1[i];
      flow.push_back(dx * dx + dy * dy);
    }
  if (res.success && input_degenerate(d, opt.threshold, res.inliers.data())) {
    res.success = false;
    res.reason = Reason::DegenerateInput;  // the inliers are collinear in an image: the model is not defined
  }
  if (!flow.empty()) {
    std::nth_element(flow.begin(), flow.begin() + flow.size() / 2, flow.end());
    if (flow[flow.size() / 2] < opt.threshold * opt.threshold) { res.success = false; res.reason = Reason::NoMotion; }
  }
  to_caller_order(d, &res);
  res.stats.seconds_total = seconds_since(t0);
  return res;
}

std::vector<Result> estimate_fundamental_batch(const std::vector<PairInput>& in, const RansacOptions& opt, int threads,
                                               RankerFactory* filter) {
  return run_batch(in.size(), threads, [&](size_t i) { return estimate_fundamental(in[i], opt, filter); });
}

}  // namespace nefsac
