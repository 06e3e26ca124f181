// Local optimization of Ransac<Problem>: LO-RANSAC on every new best model, and after the loop the polish and the
// final refinement at the inliers' noise scale.
#pragma once
#include <algorithm>
#include <cmath>
#include <limits>

#include "nefsac/robust/data.hpp"
#include "nefsac/robust/options.hpp"
#include "nefsac/robust/rng.hpp"
#include "nefsac/robust/verifier.hpp"

namespace nefsac {

template <class Problem>
class LocalOptimizer {
 public:
  LocalOptimizer(Problem& problem, Verifier<Problem>& verifier, const Correspondences& data, const RansacOptions& opt,
                 Rng& rng)
      : P_(problem), v_(verifier), d_(data), opt_(opt), rng_(rng) {}

  // LO-RANSAC (Chum, Matas, Kittler 2003; LO+ of Lebeda, Matas, Chum 2012) on a new best: inner RANSAC on
  // non-minimal samples of the inliers, IRLS with a shrinking threshold, then (LoRefine) a nonlinear step; each
  // candidate kept only when it lowers the cost. lo_rounds > 1 repeats it from its own result while that lowers
  // the cost (in forward motion the cost is flat along the translation and one run stops short of the optimum).
  void optimize(Best* b) {
    for (int r = 0; r < opt_.lo_rounds; ++r) {
      const double before = b->cost;
      optimize_once(b);
      if (!(b->cost < before)) break;
    }
  }

  // After the loop: the polish and the final refinement at end_threshold(), then the scorer back at the
  // threshold for the returned mask and cost. Returns the end threshold (pixels).
  double finish(Best* b) {
    const double end_thr = end_threshold(b->model);
    const bool narrowed = end_thr < opt_.threshold;
    if (narrowed) {
      v_.set_scorer(Scorer(ScoreKind::Msac, end_thr));
      const Eval ev = v_.evaluate(b->model, std::numeric_limits<double>::infinity(), false);
      b->cost = ev.cost;
      b->inliers = ev.fits;
    }
    polish(b);
    if (opt_.final_refinement && b->inliers >= Problem::kNonMinimal) refine(b);
    if (narrowed) {
      v_.set_scorer(Scorer(opt_.score, opt_.threshold));
      b->cost = v_.evaluate(b->model, std::numeric_limits<double>::infinity(), false).cost;
    }
    return end_thr;
  }

  // The threshold of the polish and the final refinement (pixels): with MSAC and refine_noise_sigmas > 0,
  // min(threshold, refine_noise_sigmas x sigma), sigma the noise scale of M's inliers (their median residual, the Sampson error
  // / 0.6745, the MAD scale of a zero-mean residual), at least threshold / 4; else the threshold. The MSAC
  // threshold bounds an inlier's residual, usually a few times the actual noise: at the noise's own scale the
  // polish and the refinement see the inliers' core rather than the band's edge.
  double end_threshold(const Mat3& M) {
    const double t = opt_.threshold;
    if (!(opt_.refine_noise_sigmas > 0.0) || v_.scorer().kind() != ScoreKind::Msac) return t;
    const Mat3 F = pixel_model<Problem>(d_, M);
    const double thr2 = v_.scorer().threshold_sq();
    std::vector<double>& r2s = v_.weight_buffer();  // scratch
    double r2b[kSampsonBlock];
    int k = 0;
    for (int i0 = 0; i0 < d_.n; i0 += kSampsonBlock) {
      const int b = std::min(kSampsonBlock, d_.n - i0);
      residuals_block<Problem>(F, d_, i0, b, r2b);
      for (int j = 0; j < b; ++j)
        if (r2b[j] < thr2) r2s[size_t(k++)] = r2b[j];
    }
    if (k < kMinNoisePoints) return t;
    std::nth_element(r2s.begin(), r2s.begin() + k / 2, r2s.begin() + k);
    const double sigma = std::sqrt(r2s[size_t(k / 2)]) / 0.6745;
    return std::min(t, std::max(0.25 * t, opt_.refine_noise_sigmas * sigma));
  }
  static constexpr int kMinNoisePoints = 16;  // inliers needed to read the noise scale

 private:
  // Inner RANSAC of LO: `iterations` least-squares fits to random lo_sample_size subsets of the inliers of the
  // best model, each kept when it lowers the cost.
  void inner_lo(int iterations, Best* b) {
    const int k = v_.collect(b->model, v_.scorer().threshold_sq(), true);
    int s = opt_.lo_sample_size > 0 ? opt_.lo_sample_size : 7 * Problem::kMinimal;
    s = std::min(s, std::max(Problem::kNonMinimal, k / 2));
    if (!(k > s && s >= Problem::kNonMinimal)) return;
    int* idx = v_.idx();
    double* w = v_.weights();
    for (int it = 0; it < iterations; ++it) {
      for (int j = 0; j < s; ++j) {  // partial Fisher-Yates on the inlier list
        const int r = j + int(rng_.uniform(uint32_t(k - j)));
        std::swap(idx[j], idx[r]);
        std::swap(w[j], w[r]);
      }
      Mat3 M;
      if (!P_.fit(idx, w, s, &M)) continue;
      consider(M, b);
    }
  }

  // Keeps M when its full verification lowers the best cost.
  bool consider(const Mat3& M, Best* b) {
    const Eval ev = v_.evaluate(M, b->cost, false);
    if (ev.stopped || !(ev.cost < b->cost)) return false;
    b->model = M; b->cost = ev.cost; b->inliers = ev.fits;
    return true;
  }

  void optimize_once(Best* b) {
    const double thr2 = v_.scorer().threshold_sq();
    inner_lo(opt_.lo_iterations, b);
    // IRLS with a threshold shrinking from lo_threshold_multiplier x the threshold to the threshold.
    const int irls = opt_.lo_irls_iterations;
    for (int j = 0; j < irls; ++j) {
      const double mult = irls > 1 ? std::pow(opt_.lo_threshold_multiplier, double(irls - 1 - j) / (irls - 1)) : 1.0;
      const int kk = v_.collect(b->model, thr2 * mult * mult, true);
      if (kk < Problem::kNonMinimal) break;
      Mat3 M;
      if (P_.fit(v_.idx(), v_.weights(), kk, &M)) consider(M, b);
    }
    if (opt_.local_optimization == LocalOptKind::LoRefine) {
      const int kk = v_.collect(b->model, thr2, true);
      Mat3 M = b->model;
      if (kk >= Problem::kNonMinimal && P_.refine(v_.idx(), v_.weights(), kk, 4, v_.loss_scale(), &M)) consider(M, b);
    }
  }

  // The polish: rounds of final_lo_iterations inner-LO fits on the best model's inliers, re-collected each round,
  // while a round lowers the cost (at most final_lo_rounds): where the truncated cost is flat and rough (forward
  // motion, low inlier ratios) the subsets reach lower minima near the one in-loop LO stopped at.
  void polish(Best* b) {
    if (opt_.local_optimization == LocalOptKind::None || b->inliers < Problem::kNonMinimal) return;
    for (int r = 0; r < opt_.final_lo_rounds; ++r) {
      const double before = b->cost;
      inner_lo(opt_.final_lo_iterations, b);
      if (!(b->cost < before)) break;
    }
  }

  // The final refinement: LM (robust Cauchy loss at the end threshold) on the points within
  // refine_threshold_multiplier x that, twice (re-selecting the points). A result is kept unless it loses more
  // than 5% of the inliers; the second round runs only when the first changed the inlier count by over 0.5%.
  void refine(Best* b) {
    const double mult = opt_.refine_threshold_multiplier;
    for (int round = 0; round < 2; ++round) {
      const int k = v_.collect(b->model, v_.scorer().threshold_sq() * mult * mult, true);
      if (k < Problem::kNonMinimal) break;
      Mat3 M = b->model;
      if (!P_.refine(v_.idx(), v_.weights(), k, opt_.refine_iterations, v_.loss_scale(), &M)) break;
      const Eval ev = v_.evaluate(M, std::numeric_limits<double>::infinity(), false);
      if (ev.fits < 0.95 * b->inliers) break;
      const bool settled = std::abs(ev.fits - b->inliers) <= b->inliers / 200;  // inlier set kept: done
      b->model = M; b->cost = ev.cost; b->inliers = ev.fits;
      if (settled) break;
    }
  }

  Problem& P_;
  Verifier<Problem>& v_;
  const Correspondences& d_;
  const RansacOptions& opt_;
  Rng& rng_;
};

}  // namespace nefsac
