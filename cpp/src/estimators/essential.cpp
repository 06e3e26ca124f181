// Essential matrix estimation: 5-point minimal solver, cheirality on the sample, LS / LM on (R, t).
#include <algorithm>
#include <cmath>

#include "nefsac/estimators/estimators.hpp"
#include "nefsac/estimators/prepare.hpp"
#include "nefsac/estimators/problem_base.hpp"
#include "nefsac/estimators/run.hpp"
#include "nefsac/geometry/epipolar.hpp"
#include "nefsac/geometry/motion.hpp"
#include "nefsac/robust/ransac.hpp"
#include "nefsac/solvers/essential_5pt.hpp"
#include "nefsac/solvers/homography.hpp"
#include "nefsac/solvers/linear.hpp"
#include "nefsac/solvers/refine.hpp"

namespace nefsac {
namespace {

class EssentialProblem : ProblemBase {
 public:
  static constexpr int kMinimal = 5;
  static constexpr int kNonMinimal = 8;
  static constexpr bool kDegeneracy = false;
  // The adaptive filter's tuning for E (FilterPolicy; bench/results/ holds the measurements behind the values).
  static constexpr FilterPolicy filter_policy() {
    FilterPolicy p;
    // A guided hit counts half: guided samples concentrate on the points the votes favour, and where those hold
    // a wrong model's inliers they keep confirming it.
    p.guided_hit_weight = 0.5;
    // Guided only while all-inlier samples are scarce, where guidance is what finds a model at all.
    p.guide_beyond_scarce = false;
    // An assumed gain of 4 with measured costs (the shipped models keep 29-40x; higher made the batches smaller and
    // more frequent); 8 with counted ones, whose early unit does not carry the call's cold caches.
    p.assumed_gain = 4.0;
    p.counted_assumed_gain = 8.0;
    p.switch_on_margin = 1.0;  // the low assumed gain already understates the filters
    // Counted unit costs: medians of unfiltered uniform-base runs (KITTI 06, synthetic scenes) on an AVX2 core.
    p.cost_draw = 0.12e-6;
    p.cost_solve = 7.0e-6;
    p.cost_model = 0.033e-6;
    p.cost_point = 9.3e-9;
    p.cost_scored = 0.02e-6;
    // E's 5-point samples cost 20-30 scores: its hard pairs at low inlier ratios go deep.
    p.scarce_cost_ratio = 8.0;
    return p;
  }

  // Every inlier must lie in front of both cameras (robust/verifier.hpp, evaluate): the cheirality of each point
  // under the threshold, against the decomposition of E that puts most of the model's first inliers in front.
  static constexpr bool kPointCheck = true;

  // min_parallax: rays closer than this angle (radians) are not judged (their depths' signs are the noise's).
  EssentialProblem(const Correspondences& d, double min_parallax)
      : ProblemBase(d), min_par2_(min_parallax * min_parallax) {}

  bool point_setup(const Mat3& E, const int* idx, int k) {
    gather(idx, k);
    return pose_from_essential(E, g1_.data(), g2_.data(), k, &check_pose_) > 0;
  }
  // A point is judged only where its rays part by more than min_parallax: below, noise decides the sign of its
  // depths (small motions: TUM fr2/desk, where judging every point cost 5.5 AUC@10), and such a point's short
  // flow carries little of the translation anyway; the band outliers that the check is for have long flows.
  bool point_ok(int i) const {
    const Vec3 a = check_pose_.R * d_.c1(i), b = d_.c2(i);
    if (a.cross(b).squaredNorm() <= min_par2_ * a.squaredNorm() * b.squaredNorm()) return true;
    double l1, l2;
    return triangulate_depths(check_pose_.R, check_pose_.t, d_.c1(i), d_.c2(i), &l1, &l2) && l1 > 0.0 && l2 > 0.0;
  }

  bool sample_ok(const int* idx) const { return distinct(idx, kMinimal); }
  int solve(const int* idx, std::vector<Mat3>* out) {
    gather(idx, kMinimal);
    return solve_essential_5pt(g1_.data(), g2_.data(), out);
  }
  // Cheirality: some decomposition of E puts all five points in front of both cameras.
  bool check(const Mat3& E, const int* idx) {
    gather(idx, kMinimal);
    return essential_cheirality(E, g1_.data(), g2_.data(), kMinimal);
  }
  bool fit(const int* idx, const double* w, int n, Mat3* E) {
    gather(idx, n);
    return fit_essential_linear(g1_.data(), g2_.data(), w, n, E);
  }
  bool refine(const int* idx, const double* w, int n, int iters, double loss_scale, Mat3* E) {
    gather(idx, n);
    Pose pose;
    // The decomposition is chosen on up to 100 points (the storage order is random).
    if (pose_from_essential(*E, g1_.data(), g2_.data(), std::min(n, 100), &pose) == 0) return false;
    RefineOptions o;
    o.max_iterations = iters;
    o.loss_scale = loss_scale;
    refine_essential(g1_.data(), g2_.data(), w, n, o, &pose);
    *E = essential_from_pose(pose.R, pose.t);
    return E->allFinite();
  }
  // Cheirality of E on every point under mask: how many lie in front of both cameras of the chosen pose.
  int pose_from_inliers(const Mat3& E, const std::vector<uint8_t>& mask, Pose* pose) {
    gathered_ = gather_mask(mask);
    return pose_from_essential(E, g1_.data(), g2_.data(), gathered_, pose);
  }
  // The unit rays of the points that the last pose_from_inliers gathered, normalized in place (the gather buffers
  // are free after it: no second copy of the inliers at n = 10^6); returns their number.
  int inlier_rays(const Vec3** r1, const Vec3** r2) {
    for (int k = 0; k < gathered_; ++k) { g1_[size_t(k)].normalize(); g2_[size_t(k)].normalize(); }
    *r1 = g1_.data();
    *r2 = g2_.data();
    const int k = gathered_;
    gathered_ = 0;
    return k;
  }

 private:
  Pose check_pose_;
  double min_par2_ = 0.0;
  int gathered_ = 0;
};

}  // namespace

constexpr double kMinParallaxThresholds = 4.0;

Result estimate_essential(const PairInput& input, const RansacOptions& opt, RankerFactory* filter) {
  // A camera matrix projects up to scale; the conditioning takes K^-1 as an affine map, so K[2, 2] = 1 here
  // (a K scaled by a constant gave no model).
  PairInput in = input;
  if (in.K1(2, 2) != 0.0) in.K1 /= in.K1(2, 2);
  if (in.K2(2, 2) != 0.0) in.K2 /= in.K2(2, 2);
  Result res;
  const auto t0 = Clock::now();
  if (in.n < EssentialProblem::kMinimal) {
    res.reason = Reason::TooFewPoints;
    res.inliers.assign(size_t(std::max(in.n, 0)), 0);
    return res;
  }
  Rng rng(opt.seed);
  Correspondences d;
  prepare_correspondences(in, in.K1.inverse(), in.K2.inverse(), rng, &d);
  if (input_degenerate(d, opt.threshold)) {
    res.reason = Reason::DegenerateInput;
    res.inliers.assign(in.n, 0);
    return res;
  }
  // Parallax below which cheirality is not judged: 4 x the threshold, as an angle (K^-1 conditioning). Judging
  // every point: TUM fr2/desk AUC@10 56.1 -> 50.6 (PoseLib 55.2); from 1 / 2 / 4 / 8 x: 53.9 / 54.1 / 56.3 / 56.7,
  // synthetic driving scenes at 0.3 (24 pairs, uniform base; 94.7 judging all) 93.1 / 94.0 / 94.1 / 93.6.
  EssentialProblem problem(d, kMinParallaxThresholds * opt.threshold * d.cond_per_px);
  run_robust(problem, in, d, opt, rng, filter, 4.0, &res);
  if (res.inliers.empty()) { res.inliers.assign(in.n, 0); res.stats.seconds_total = seconds_since(t0); return res; }
  // Pose from all inliers, gathered into the problem's buffers (no copy of the data: peak memory at n = 10^6).
  const int in_front = problem.pose_from_inliers(res.model, res.inliers, &res.pose);
  res.success = res.num_inliers >= EssentialProblem::kMinimal && in_front > 0;
  if (!res.success && res.reason != Reason::NoModel) res.reason = Reason::NoModel;
  if (res.success && input_degenerate(d, opt.threshold, res.inliers.data())) {
    res.success = false;
    res.reason = Reason::DegenerateInput;  // the inliers are collinear in an image: the model is not defined
  }
  // No motion: the inliers show no parallax (geometry/motion.hpp); the rays are the problem's gather buffers.
  const Vec3 *r1 = nullptr, *r2 = nullptr;
  const int nr = res.success ? problem.inlier_rays(&r1, &r2) : 0;
  const MaskedPoints pts{d.x1.data(), d.y1.data(), d.x2.data(), d.y2.data(), res.inliers.data(), d.n};
  if (shows_no_motion(pts, opt.threshold, res.success ? &res.model : nullptr, in.K1, in.K2, r1, r2, nr)) {
    res.success = false;
    res.reason = Reason::NoMotion;
  }
  to_caller_order(d, &res);
  res.stats.seconds_total = seconds_since(t0);
  return res;
}

std::vector<Result> estimate_essential_batch(const std::vector<PairInput>& in, const RansacOptions& opt, int threads,
                                             RankerFactory* filter) {
  return run_batch(in.size(), threads, [&](size_t i) { return estimate_essential(in[i], opt, filter); });
}

}  // namespace nefsac
