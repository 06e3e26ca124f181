// The NeFSAC network as the estimator's SampleRanker: points in the model's input convention, per-point
// features cached once per estimate (NetworkScorer::set_points), batches scored by NetworkScorer::score_indices.
#pragma once
#include <memory>

#include "nefsac/estimators/estimators.hpp"
#include "nefsac/filter/network.hpp"
#include "nefsac/robust/options.hpp"

namespace nefsac {

class NetworkRankerFactory final : public RankerFactory {
 public:
  // essential: the model takes K^-1-normalized coordinates; otherwise each image scaled to [-1, 1] by its width
  // and height (the points' bounding box when the image size is unknown).
  // precision: Auto runs the BFloat16 path where NetworkScorer::bfloat16_supported(), else Float32.
  NetworkRankerFactory(const NetworkWeights& weights, bool essential, FilterPrecision precision = FilterPrecision::Auto);
  SampleRanker* make(const Correspondences& data, const PairInput& input) override;  // thread-safe
  void release(SampleRanker* r) override;
  // Predicted cost of make() for n points and of scoring one sample, in seconds (used by the adaptive rule).
  double setup_seconds(int n) const { return 4e-7 * n + 2e-5; }
  // (bench/results/filter_speed.md: 6.7 / 9.0 ms per 10k E / F samples in float32, 3.5 / 4.2 in bfloat16).
  double score_seconds_per_sample() const {
    return precision_ == NetworkPrecision::BFloat16 ? (essential_ ? 3.5e-7 : 4.5e-7) : (essential_ ? 7e-7 : 1e-6);
  }
  NetworkPrecision precision() const { return precision_; }

 private:
  NetworkWeights weights_;
  bool essential_;
  NetworkPrecision precision_;
};

}  // namespace nefsac
