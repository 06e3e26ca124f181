// The verifier of Ransac<Problem>: scores a model on every point (MSAC | MAGSAC++), with SPRT and an exact early
// exit once the model cannot beat the best, and applies the Problem's per-point check to the points under the
// threshold. Also collects a model's inliers (with IRLS weights) for LO and the refinement, and its inlier mask.
#pragma once
#include <algorithm>
#include <cstdint>
#include <limits>
#include <type_traits>
#include <vector>

#include "nefsac/geometry/epipolar.hpp"
#include "nefsac/robust/data.hpp"
#include "nefsac/robust/options.hpp"
#include "nefsac/robust/score.hpp"
#include "nefsac/robust/sprt.hpp"

namespace nefsac {

// A Problem's residual: the Sampson error of the model as a fundamental matrix in pixels (Correspondences::
// to_pixels) unless the Problem has its own, in which case it supplies both halves:
//   static Mat3 pixel_model(const Correspondences& d, const Mat3& M);   // the conditioned model in pixels
//   static void residuals_sq(const Mat3& P, const double* x1, const double* y1, const double* x2,
//                            const double* y2, int b, double* r2);      // b squared residuals (pixels^2)
// (E and F use the Sampson default; the homography its transfer error.)
template <class Problem, class = void>
struct HasResiduals : std::false_type {};
template <class Problem>
struct HasResiduals<Problem, std::void_t<decltype(&Problem::residuals_sq)>> : std::true_type {};

template <class Problem>
inline Mat3 pixel_model(const Correspondences& d, const Mat3& M) {
  if constexpr (HasResiduals<Problem>::value) return Problem::pixel_model(d, M);
  else return d.to_pixels(M);
}
// Squared residuals of the pixel model P on points [i0, i0 + b) of d into r2.
template <class Problem>
inline void residuals_block(const Mat3& P, const Correspondences& d, int i0, int b, double* r2) {
  if constexpr (HasResiduals<Problem>::value)
    Problem::residuals_sq(P, d.x1.data() + i0, d.y1.data() + i0, d.x2.data() + i0, d.y2.data() + i0, b, r2);
  else
    sampson_sq_block(P, d.x1.data() + i0, d.y1.data() + i0, d.x2.data() + i0, d.y2.data() + i0, b, r2);
}

// The best model so far (conditioned coordinates), its cost and inlier count.
struct Best {
  Mat3 model = Mat3::Zero();
  double cost = std::numeric_limits<double>::infinity();
  int inliers = 0;
  bool found = false;
};

// One model's verification: its cost, the inliers counted, the points tested, and whether it stopped early
// (by SPRT or because it could no longer beat the best cost).
struct Eval {
  double cost = 0;
  int fits = 0;
  int tested = 0;
  bool stopped = false;
  bool by_sprt = false;
};

template <class Problem>
class Verifier {
 public:
  Verifier(Problem& problem, const Correspondences& data, const RansacOptions& opt, double models_per_sample)
      : P_(problem), d_(data), scorer_(opt.score, opt.threshold),
        sprt_(opt.sprt_epsilon, opt.sprt_delta, opt.sprt_time_model, models_per_sample) {
    idx_.resize(size_t(d_.n));
    w_.resize(size_t(d_.n));
    if constexpr (Problem::kPointCheck) { chk_idx_.resize(size_t(d_.n)); chk_r2_.resize(size_t(d_.n)); }
  }

  Sprt& sprt() { return sprt_; }
  const Sprt& sprt() const { return sprt_; }
  const Scorer& scorer() const { return scorer_; }
  void set_scorer(const Scorer& s) { scorer_ = s; }
  // The refiner's robust loss scale: the threshold in conditioned units.
  double loss_scale() const { return scorer_.threshold() * d_.cond_per_px; }
  // The points (and weights) of the last collect(); also scratch for the callers between collects.
  int* idx() { return idx_.data(); }
  double* weights() { return w_.data(); }
  std::vector<double>& weight_buffer() { return w_; }

  // The point check runs on the models that reach the end of the points (the candidates for a new best): their
  // inliers, kept from the pass, are checked against the set-up chosen on the first kCheckPoints of them (random
  // storage order); each one that fails costs an outlier's 1 instead of its residual's. The early exits stay
  // exact: the check only raises a cost. (In forward motion, outliers within the epipolar band pull the epipole
  // far more than the short-flow inliers, and about half of them lie behind a camera.)
  static constexpr int kCheckPoints = 100;

  Eval evaluate(const Mat3& M, double best_cost, bool use_sprt) {
    const Mat3 F = pixel_model<Problem>(d_, M);
    Eval e;
    const int n = d_.n;
    const double thr2 = scorer_.threshold_sq();
    const double lf = sprt_.log_fit(), lm = sprt_.log_miss(), la = sprt_.log_threshold();
    double llr = 0.0;
    const double* x1 = d_.x1.data(); const double* y1 = d_.y1.data();
    const double* x2 = d_.x2.data(); const double* y2 = d_.y2.data();
    // Residuals a block at a time (vectorized). MSAC: the block's cost, fit count and SPRT ratio summed at once
    // where neither early exit can fall inside it (the cost only grows, so it stays under best_cost if its end
    // does; the ratio stays under the SPRT threshold if every point could be a miss and a fit at once), else
    // point by point, as for MAGSAC++. The decisions are those of the point-by-point loop (to the sums' rounding).
    const bool msac = scorer_.kind() == ScoreKind::Msac;
    const double inv_thr2 = scorer_.inv_threshold_sq();
    const double up = std::max(lf, 0.0) + std::max(lm, 0.0);  // bound on a point's increase of the ratio
    int* __restrict chk_idx = chk_idx_.data();  // (locals: GCC re-read the vectors' pointers at every store)
    double* __restrict chk_r2 = chk_r2_.data();
    double r2b[kSampsonBlock];
    for (int i0 = 0; i0 < n; i0 += kSampsonBlock) {
      const int b = std::min(kSampsonBlock, n - i0);
      if constexpr (HasResiduals<Problem>::value) Problem::residuals_sq(F, x1 + i0, y1 + i0, x2 + i0, y2 + i0, b, r2b);
      else sampson_sq_block(F, x1 + i0, y1 + i0, x2 + i0, y2 + i0, b, r2b);
      if (msac && (!use_sprt || llr + b * up <= la)) {
        double bc;
        int nin;
        msac_block_sums(r2b, b, thr2, inv_thr2, &bc, &nin);
        if (e.cost + bc < best_cost) {
          if constexpr (Problem::kPointCheck) {
            int f = e.fits;  // the inliers' indices and residuals, branch-free
            for (int j = 0; j < b; ++j) {
              chk_idx[f] = i0 + j;
              chk_r2[f] = r2b[j];
              f += r2b[j] < thr2;
            }
          }
          e.fits += nin;
          e.cost += bc;
          llr += nin * lf + (b - nin) * lm;
          continue;
        }
      }
      for (int j = 0; j < b; ++j) {
        const double r2 = r2b[j];
        if (r2 < thr2) {
          if constexpr (Problem::kPointCheck) { chk_idx[e.fits] = i0 + j; chk_r2[e.fits] = r2; }
          ++e.fits; e.cost += scorer_.cost(r2); llr += lf;
        } else { e.cost += 1.0; llr += lm; }
        if (use_sprt && llr > la) { e.tested = i0 + j + 1; e.stopped = true; e.by_sprt = true; return e; }
        if (e.cost >= best_cost) { e.tested = i0 + j + 1; e.stopped = true; return e; }
      }
    }
    e.tested = n;
    if constexpr (Problem::kPointCheck) {
      const bool ok = e.fits > 0 && P_.point_setup(M, chk_idx_.data(), std::min(e.fits, kCheckPoints));
      int fits = 0;
      for (int j = 0; j < e.fits; ++j) {
        if (ok && P_.point_ok(chk_idx_[size_t(j)])) ++fits;
        else e.cost += 1.0 - scorer_.cost(chk_r2_[size_t(j)]);
      }
      e.fits = fits;
    }
    return e;
  }

  // Indices (idx()) and IRLS weights (weights()) of the points under thr2 for the conditioned model M that pass
  // the point check; returns the count.
  int collect(const Mat3& M, double thr2, bool weights) {
    const Mat3 F = pixel_model<Problem>(d_, M);
    int k = 0;
    double r2b[kSampsonBlock];
    for (int i0 = 0; i0 < d_.n; i0 += kSampsonBlock) {
      const int b = std::min(kSampsonBlock, d_.n - i0);
      residuals_block<Problem>(F, d_, i0, b, r2b);
      for (int j = 0; j < b; ++j) {
        const double r2 = r2b[j];
        if (!(r2 < thr2)) continue;
        idx_[k] = i0 + j;
        // MSAC keeps unit weights (the refiner's robust loss does the rest); MAGSAC++ uses its weights.
        w_[k] = weights ? std::max(1e-3, scorer_.weight(r2 * scorer_.threshold_sq() / thr2)) : 1.0;
        ++k;
      }
    }
    if constexpr (Problem::kPointCheck) {  // the points that fail the point check apart (see evaluate)
      if (k > 0 && P_.point_setup(M, idx_.data(), std::min(k, kCheckPoints))) {
        int kept = 0;
        for (int j = 0; j < k; ++j)
          if (P_.point_ok(idx_[size_t(j)])) { idx_[size_t(kept)] = idx_[size_t(j)]; w_[size_t(kept)] = w_[size_t(j)]; ++kept; }
        k = kept;
      } else {
        k = 0;
      }
    }
    return k;
  }

  // The inlier mask of the conditioned model M (with the point check): the count. Uses idx() (collect).
  int inlier_mask(const Mat3& M, uint8_t* mask) {
    const int k = collect(M, scorer_.threshold_sq(), false);
    std::fill(mask, mask + d_.n, uint8_t(0));
    for (int j = 0; j < k; ++j) mask[idx_[size_t(j)]] = 1;
    return k;
  }

 private:
  Problem& P_;
  const Correspondences& d_;
  Scorer scorer_;
  Sprt sprt_;
  std::vector<int> idx_;
  std::vector<double> w_;
  std::vector<int> chk_idx_;  // evaluate: the inliers before the point check, and their residuals
  std::vector<double> chk_r2_;
};

}  // namespace nefsac
