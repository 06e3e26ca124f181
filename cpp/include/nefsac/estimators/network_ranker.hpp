// The NeFSAC network as the estimator's SampleRanker: points in the model's input convention, per-point
// features cached once per estimate (NetworkScorer::set_points), batches scored by NetworkScorer::score_indices.
#pragma once
#include <memory>
#include <vector>

#include "nefsac/estimators/estimators.hpp"
#include "nefsac/filter/network.hpp"
#include "nefsac/filter/prior.hpp"
#include "nefsac/estimators/filter_options.hpp"

namespace nefsac {

// The filter model's input convention (its metadata's input_normalization): "camera", K^-1 x dehomogenised (the
// E problem's conditioned coordinates), or "image_unit", each image's pixels mapped to [-1, 1] by its width and
// height (the points' bounding box where the image size is unknown).
enum class InputNormalization { Camera, ImageUnit };
// The metadata's name of a convention, and the convention of a name (false: unknown).
const char* input_normalization_name(InputNormalization n);
bool parse_input_normalization(const char* name, InputNormalization* n);
// The points of an estimate (storage order) in the model's convention, (n, 4) float32 rows (x1, y1, x2, y2).
// Camera needs the E problem's conditioning (K^-1): essential.
void filter_input_points(InputNormalization norm, bool essential, const Correspondences& data, const PairInput& input,
                         std::vector<float>* points);

// One image's pixel points (x, y: n each) in a convention, as the estimators feed them: camera with K
// (K^-1 [x, y, 1]^T dehomogenised), image_unit with the image size W, H (0: the points' bounding box). out: n
// (x', y') pairs. nefsac.filter.normalize_points calls this.
void normalize_image_points(InputNormalization norm, const double* x, const double* y, int n, const Mat3& K, int W,
                            int H, double* out);

class NetworkRankerFactory final : public RankerFactory {
 public:
  // essential: the model takes K^-1-normalized coordinates; otherwise each image scaled to [-1, 1] by its width
  // and height (the points' bounding box when the image size is unknown).
  // precision: Auto runs the BFloat16 path where NetworkScorer::bfloat16_supported(), else Float32.
  // prior: optional correspondence prior (same input convention); its squared probabilities become the rankers'
  // point_weights() (RankedSampler's guided half).
  // cascade (with a prior, in [0, 1]; FilterOptions::cascade): once its point weights are computed, a
  // ranker scores a call's samples by the prior first (the sum of their points' log weights) and runs the network
  // on the top `cascade` share of them only (at least kCascadeMin); the rest rank below every network score. 1
  // or no prior: the network scores every sample; 0: `recommended` (the model's metadata) where it is > 0, else the
  // problem's default (kDefaultCascadeE / F). The one place the share's default is resolved.
  // The weights are checked (NetworkWeights::check) and shared with the rankers: the first form shares the
  // caller's (the Python filter's, without a copy per call), the second copies them once.
  NetworkRankerFactory(std::shared_ptr<const NetworkWeights> weights, bool essential,
                       FilterPrecision precision = FilterPrecision::Float32,
                       std::shared_ptr<const PriorNetwork> prior = nullptr, double cascade = 0.0,
                       double recommended = 0.0);
  NetworkRankerFactory(const NetworkWeights& weights, bool essential, FilterPrecision precision = FilterPrecision::Float32,
                       std::shared_ptr<const PriorNetwork> prior = nullptr, double cascade = 0.0, double recommended = 0.0)
      : NetworkRankerFactory(std::make_shared<const NetworkWeights>(weights), essential, precision, std::move(prior),
                             cascade, recommended) {}
  static constexpr int kCascadeMin = 32;  // calls of up to this many samples are scored by the network alone
  // The default shares (README, "Benchmarks"): E's is 1, the cascade off (E guides while all-inlier samples are
  // scarce, where a share of 0.25 saved time but gave mixed accuracy); F's 0.1.
  static constexpr double kDefaultCascadeE = 1.0, kDefaultCascadeF = 0.1;
  // Thread-safe. release() keeps the ranker as this thread's spare (one per thread, up to 16 MB), which the
  // next make() on that thread with the same weights and precision reuses with the new points.
  std::unique_ptr<SampleRanker> make(const Correspondences& data, const PairInput& input) override;
  void release(std::unique_ptr<SampleRanker> r) override;
  // Predicted costs, constants of the model's size, the same on every kernel level so that the adaptive rule
  // decides alike on every CPU: setup 0.16 us per point + 20 us (fitted to the 8-lane float32 kernels); a score
  // a + b x the cached path's multiply-adds (see the constructor); the prior's weights per point from its size.
  RankerCosts costs(int n) const override;
  double cascade() const { return cascade_; }  // 1 without a prior
  bool has_cascade() const { return cascade_ < 1.0; }
  NetworkPrecision precision() const { return precision_; }
  // The model's input convention (default: camera for E, image_unit for F); camera needs E (invalid_argument).
  void set_input_normalization(InputNormalization n);
  InputNormalization input_normalization() const { return normalization_; }

 private:
  std::shared_ptr<const NetworkWeights> weights_;  // never null
  bool essential_;
  InputNormalization normalization_;
  NetworkPrecision precision_;
  double score_seconds_ = 1e-6, cascade_score_seconds_ = 1e-6;
  std::shared_ptr<const PriorNetwork> prior_;
  double cascade_ = 1.0;
  double prior_seconds_per_point_ = 0.0;  // the prior's predicted cost per correspondence (see the constructor)
};

}  // namespace nefsac
