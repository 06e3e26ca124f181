// Scores of a hypothesis: MSAC (truncated quadratic, Torr & Zisserman 2000) and MAGSAC++ (Barath et al.,
// CVPR 2020: the loss marginalized over a uniform noise scale up to sigma_max). Both are costs in [0, n]
// (an outlier costs 1), lower is better; residuals are Sampson errors in pixels.
#pragma once

#include "nefsac/robust/options.hpp"

namespace nefsac {
class Scorer {
 public:
  Scorer(ScoreKind kind, double threshold_px);
  ScoreKind kind() const { return kind_; }
  double threshold() const { return thr_; }
  double threshold_sq() const { return thr2_; }
  double inv_threshold_sq() const { return inv_thr2_; }  // MSAC's cost(r2) = r2 * inv_threshold_sq() inside
  // Cost of one point from its squared residual, in [0, 1].
  double cost(double r2) const {
    if (r2 >= thr2_) return 1.0;
    if (kind_ == ScoreKind::Msac) return r2 * inv_thr2_;
    const double u = r2 * table_scale_;
    const int i = int(u);
    const double f = u - i;
    return loss_[i] + f * (loss_[i + 1] - loss_[i]);
  }
  // Weight for iteratively reweighted least squares at this residual (1 inside the threshold for MSAC;
  // the marginal inlier likelihood for MAGSAC++, normalized to 1 at zero residual). 0 outside.
  double weight(double r2) const {
    if (r2 >= thr2_) return 0.0;
    if (kind_ == ScoreKind::Msac) return 1.0;
    const double u = r2 * table_scale_;
    const int i = int(u);
    const double f = u - i;
    return weight_[i] + f * (weight_[i + 1] - weight_[i]);
  }

 private:
  ScoreKind kind_;
  double thr_, thr2_, inv_thr2_, table_scale_ = 0.0;
  // MAGSAC++ tables, uniform in (r / threshold)^2 over [0, 1]: the same for every threshold, built once per
  // process and shared (building them took ~0.4 ms, a third of a MAGSAC++ F call on KITTI 06 hard).
  const double* loss_ = nullptr;
  const double* weight_ = nullptr;
};
}  // namespace nefsac
