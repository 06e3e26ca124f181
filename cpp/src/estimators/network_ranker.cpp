#include "nefsac/estimators/network_ranker.hpp"

#include <algorithm>
#include <stdexcept>
#include <vector>

#include "nefsac/robust/data.hpp"

namespace nefsac {
namespace {
class NetworkRanker final : public SampleRanker {
 public:
  NetworkRanker(const NetworkWeights& w, NetworkPrecision p, const std::vector<float>& points, int n)
      : scorer_(w, p) {
    scorer_.set_points(points.data(), n);
  }
  void score(const int* idx, int B, float* scores) override {
    static_assert(sizeof(int) == sizeof(int32_t), "indices are passed as int32");
    scorer_.score_indices(reinterpret_cast<const int32_t*>(idx), B, scores, nullptr);
  }

 private:
  NetworkScorer scorer_;
};

// Scale of one image to [-1, 1]: x' = 2 x / W - 1 (bounding box of the points when W, H are unknown).
void unit_scale(const std::vector<double>& x, const std::vector<double>& y, int W, int H, double* sx, double* sy) {
  double w = W, h = H;
  if (W <= 0 || H <= 0) {
    w = 1.0 + *std::max_element(x.begin(), x.end());
    h = 1.0 + *std::max_element(y.begin(), y.end());
  }
  *sx = 2.0 / std::max(w, 1.0);
  *sy = 2.0 / std::max(h, 1.0);
}
}  // namespace

NetworkRankerFactory::NetworkRankerFactory(const NetworkWeights& weights, bool essential, FilterPrecision precision)
    : weights_(weights), essential_(essential) {
  // A point-symmetric model always computes in float32 (NetworkScorer).
  const bool bf16 = (precision == FilterPrecision::BFloat16 ||
                     (precision == FilterPrecision::Auto && NetworkScorer::bfloat16_supported())) &&
                    !weights.point_symmetric;
  precision_ = bf16 ? NetworkPrecision::BFloat16 : NetworkPrecision::Float32;
  weights_.check();
  if (weights_.sample_size != (essential ? 5 : 7))
    throw std::invalid_argument("filter: the model's sample size does not match the problem");
  const double w1 = weights_.width1, w2 = weights_.width2, wh = weights_.width_head, m = weights_.sample_size;
  const double passes = weights_.point_symmetric ? 1.0 : 2.0;  // image orders evaluated per sample
  const double macs = passes * (w2 * w1 + m * w2 * w2) + wh * w2 + 3.0 * wh;
#if defined(__AVX512F__)
  score_seconds_ = bf16 ? 0.088e-6 + 5.4e-12 * macs : 0.052e-6 * passes + 13.8e-12 * macs;
#else
  // 8-lane float32 kernels (AVX2, or the portable fallback): fitted to the best times of
  // bench/results/filter_speed_zen3_s18.md (AMD EPYC Zen 3, AVX2 only; the four shipped distilled and the two
  // reference models within 5-15% of their best times there). The 16-lane constants above underrated these kernels 1.8-2.1x in session 17, so
  // that easy pairs switched the filter on: synthetic pairs at inlier ratio 0.7, uniform base, 1.16-1.25x (E) and
  // up to 1.20x (F) the unfiltered time; session 17's fit (0.13 us + 36.7 ps) is 25-30% above session 18's kernels.
  // The fixed part is per pass (pooling, the per-point rows): a point-symmetric F_*_fast (one pass, 2,608
  // multiply-adds) read 0.125 us a sample against the two-pass 0.215 us (4,912) in one paired run (session 20);
  // this gives 0.123 and 0.238.
  score_seconds_ = 0.055e-6 * passes + 26e-12 * macs;
#endif
}

SampleRanker* NetworkRankerFactory::make(const Correspondences& d, const PairInput& in) {
  std::vector<float> pts(size_t(d.n) * 4);
  if (essential_) {
    for (int i = 0; i < d.n; ++i) {  // conditioned coordinates of E are K^-1 x
      const Vec3 a = d.c1(i), b = d.c2(i);
      pts[4 * i + 0] = float(a(0)); pts[4 * i + 1] = float(a(1));
      pts[4 * i + 2] = float(b(0)); pts[4 * i + 3] = float(b(1));
    }
  } else {
    double sx1, sy1, sx2, sy2;
    unit_scale(d.x1, d.y1, in.width1, in.height1, &sx1, &sy1);
    unit_scale(d.x2, d.y2, in.width2, in.height2, &sx2, &sy2);
    for (int i = 0; i < d.n; ++i) {
      pts[4 * i + 0] = float(d.x1[i] * sx1 - 1.0); pts[4 * i + 1] = float(d.y1[i] * sy1 - 1.0);
      pts[4 * i + 2] = float(d.x2[i] * sx2 - 1.0); pts[4 * i + 3] = float(d.y2[i] * sy2 - 1.0);
    }
  }
  return new NetworkRanker(weights_, precision_, pts, d.n);
}

void NetworkRankerFactory::release(SampleRanker* r) { delete r; }

}  // namespace nefsac
