// Scores of a hypothesis: MSAC (truncated quadratic, Torr & Zisserman 2000) and MAGSAC++ (Barath et al.,
// CVPR 2020: the loss marginalized over a uniform noise scale up to sigma_max). Both are costs in [0, n]
// (an outlier costs 1), lower is better; residuals are Sampson errors in pixels.
#pragma once

#include "nefsac/robust/options.hpp"

#if defined(__AVX2__)
#include <immintrin.h>
#endif

namespace nefsac {
// MSAC's sums over b squared residuals: *cost = sum of (r2 < thr2 ? r2 * inv_thr2 : 1), *fits = the count under
// thr2. Four partial sums (one per AVX2 lane, added at the end) instead of one chain: the chain of dependent
// additions, four cycles each, bound the verification of every model (~1.2 us of a 1,000-point pass on the Zen 3
// core, as long as the residuals themselves). The rounding differs from the sequential sum in the last bits, the same
// way in every build.
inline void msac_block_sums(const double* r2, int b, double thr2, double inv_thr2, double* cost, int* fits) {
  int j = 0, nin = 0;
  double c = 0.0;
#if defined(__AVX2__)
  const __m256d t = _mm256_set1_pd(thr2), inv = _mm256_set1_pd(inv_thr2), one = _mm256_set1_pd(1.0);
  __m256d acc = _mm256_setzero_pd();
  for (; j + 4 <= b; j += 4) {
    const __m256d r = _mm256_loadu_pd(r2 + j);
    const __m256d in = _mm256_cmp_pd(r, t, _CMP_LT_OQ);
    acc = _mm256_add_pd(acc, _mm256_blendv_pd(one, _mm256_mul_pd(r, inv), in));
    nin += __builtin_popcount(unsigned(_mm256_movemask_pd(in)));
  }
  const __m128d h = _mm_add_pd(_mm256_castpd256_pd128(acc), _mm256_extractf128_pd(acc, 1));
  c = _mm_cvtsd_f64(_mm_add_sd(h, _mm_unpackhi_pd(h, h)));
#else
  // The same four lanes and the same final additions as the AVX2 path: the sums do not depend on the build.
  double acc[4] = {0.0, 0.0, 0.0, 0.0};
  for (; j + 4 <= b; j += 4)
    for (int l = 0; l < 4; ++l) {
      const bool in = r2[j + l] < thr2;
      acc[l] += in ? r2[j + l] * inv_thr2 : 1.0;
      nin += in;
    }
  c = (acc[0] + acc[2]) + (acc[1] + acc[3]);
#endif
  for (; j < b; ++j) {
    const bool in = r2[j] < thr2;
    c += in ? r2[j] * inv_thr2 : 1.0;
    nin += in;
  }
  *cost = c;
  *fits = nin;
}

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
