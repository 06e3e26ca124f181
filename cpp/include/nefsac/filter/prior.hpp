// Correspondence prior (beyond the paper): a context-normalised PointNet (K. M. Yi, E. Trulls, Y. Ono, V. Lepetit,
// M. Salzmann, P. Fua, "Learning to Find Good Correspondences", CVPR 2018) that maps all n correspondences of a
// pair, in the NeFSAC filter's input convention, to one inlier logit each. The estimator weights the guided half
// of the filter's batches by its probabilities (robust/sampler.hpp, RankedSampler; python/nefsac/prior.py).
//
//   x = W_in p + b_in                                  (C x n), p = (x1, y1, x2, y2) per column
//   per block: h = x; twice: h = relu(scale .* CN(W h) + shift); x = x + h
//   logit = w_out . x + b_out
//   CN(z): each row (channel) minus its mean over the n columns, over (its population std + 1e-3)
//
// float32 throughout, the channel products in 4 x 24 AVX2 FMA tiles (a portable loop elsewhere); O(blocks C^2 n):
// 12.3M multiply-adds for C = 32, 6 blocks, n = 1,000 (~0.5 ms on this project's AVX2 core), paid once per
// estimate, when the sampler first draws a guided batch (estimators/network_ranker.cpp).
#pragma once
#include <vector>

namespace nefsac {

struct PriorWeights {
  int width = 0, blocks = 0;
  std::vector<float> in_w;     // C x 4, row-major
  std::vector<float> in_b;     // C
  std::vector<float> layer_w;  // 2 blocks x C x C, row-major, layer l = 2 b + j
  std::vector<float> scale;    // 2 blocks x C
  std::vector<float> shift;    // 2 blocks x C
  std::vector<float> out_w;    // C
  float out_b = 0.0f;
  // Throws std::invalid_argument on inconsistent sizes or non-finite values.
  void check() const;
};

class PriorNetwork {
 public:
  explicit PriorNetwork(PriorWeights w);  // checks w
  const PriorWeights& weights() const { return w_; }
  // pts: n x 4 row-major; writes n logits. Thread-safe (scratch is local).
  void logits(const float* pts, int n, float* out) const;

 private:
  PriorWeights w_;
};

}  // namespace nefsac
