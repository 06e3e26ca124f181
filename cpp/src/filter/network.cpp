// The NeFSAC network: weights validation, and the scorer that validates inputs and runs the kernels of
// the level in use (kernels/network_kernels.inc); see nefsac/filter/network.hpp.
#include "nefsac/filter/network.hpp"

#include "kernels/kernels.hpp"

#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>

namespace nefsac {

// ---------------------------------------------------------------------------------------------------------------
// Weights validation
// ---------------------------------------------------------------------------------------------------------------
namespace {
void check_array(const char* name, const std::vector<float>& a, long expected, const char* formula) {
  if (long(a.size()) != expected)
    throw std::invalid_argument(std::string("NetworkWeights: ") + name + " has " + std::to_string(a.size()) +
                                " values, expected " + formula + " = " + std::to_string(expected));
  for (std::size_t i = 0; i < a.size(); ++i)
    if (!std::isfinite(a[i]))
      throw std::invalid_argument(std::string("NetworkWeights: ") + name + " has a non-finite value at flat index " +
                                  std::to_string(i));
}
void check_width(const char* name, int w) {
  if (w < 1 || w > 4096)
    throw std::invalid_argument(std::string("NetworkWeights: ") + name + " = " + std::to_string(w) +
                                " is outside [1, 4096]");
}
}  // namespace

void NetworkWeights::check() const {
  if (sample_size < 1 || sample_size > 64)
    throw std::invalid_argument("NetworkWeights: sample_size = " + std::to_string(sample_size) +
                                " is outside [1, 64] (5 for E, 7 for F)");
  check_width("width1", width1);
  check_width("width2", width2);
  check_width("width_head", width_head);
  const long w1 = width1, w2 = width2, wh = width_head;
  check_array("mlp1_w0", mlp1_w0, w1 * 4, "width1*4");
  check_array("mlp1_b0", mlp1_b0, w1, "width1");
  check_array("mlp1_w1", mlp1_w1, w1 * w1, "width1*width1");
  check_array("mlp1_b1", mlp1_b1, w1, "width1");
  check_array("mlp2_w0", mlp2_w0, w2 * 2 * w1, "width2*2*width1");
  check_array("mlp2_b0", mlp2_b0, w2, "width2");
  check_array("mlp2_w1", mlp2_w1, w2 * w2, "width2*width2");
  check_array("mlp2_b1", mlp2_b1, w2, "width2");
  check_array("fin_w0", fin_w0, wh * w2, "width_head*width2");
  check_array("fin_b0", fin_b0, wh, "width_head");
  check_array("fin_w1", fin_w1, 3 * wh, "3*width_head");
  check_array("fin_b1", fin_b1, 3, "3");
  for (int i = 0; i < 3; ++i)
    if (!std::isfinite(aggr[i]))
      throw std::invalid_argument("NetworkWeights: aggr[" + std::to_string(i) + "] is not finite");
}


namespace detail {
ScorerBackend::~ScorerBackend() = default;
}  // namespace detail

NetworkScorer::NetworkScorer(const NetworkWeights& w, NetworkPrecision precision) {
  w.check();
  const FilterKernels& k = filter_kernels();
  impl_.reset(k.make_scorer(w, k.bf16 ? precision : NetworkPrecision::Float32));
  m_ = w.sample_size;
}
NetworkScorer::~NetworkScorer() = default;
NetworkScorer::NetworkScorer(NetworkScorer&&) noexcept = default;
NetworkScorer& NetworkScorer::operator=(NetworkScorer&&) noexcept = default;

bool NetworkScorer::bfloat16_supported() { return filter_kernels().bf16; }

NetworkPrecision NetworkScorer::precision() const {
  return impl_->bf16() ? NetworkPrecision::BFloat16 : NetworkPrecision::Float32;
}

std::size_t NetworkScorer::memory_bytes() const { return impl_->memory_bytes(); }

void NetworkScorer::set_points(const float* points, int n) {
  if (n < 0) throw std::invalid_argument("NetworkScorer::set_points: negative number of points");
  if (n > 0 && !points) throw std::invalid_argument("NetworkScorer::set_points: null points");
  n_ = 0;  // a failed allocation leaves no points set
  impl_->set_points(points, n);
  n_ = n;
}

void NetworkScorer::score_indices(const int32_t* idx, int B, float* log_score, float* branches) {
  if (B < 0) throw std::invalid_argument("NetworkScorer::score_indices: negative batch size");
  if (B == 0) return;
  if (!idx || !log_score) throw std::invalid_argument("NetworkScorer::score_indices: null pointer");
  const std::size_t total = std::size_t(B) * m_;
  // One branch-free pass (vectorised: the per-index branch was ~3% of a small model's scoring), then the position
  // of the first bad index only when there is one.
  uint32_t bad = 0;
  for (std::size_t i = 0; i < total; ++i) bad |= uint32_t(uint32_t(idx[i]) >= uint32_t(n_));
  if (bad)
    for (std::size_t i = 0; i < total; ++i)
      if (idx[i] < 0 || idx[i] >= n_)
        throw std::out_of_range("NetworkScorer::score_indices: index " + std::to_string(idx[i]) +
                                " at flat position " + std::to_string(i) + " is outside [0, " + std::to_string(n_) +
                                ") (call set_points first)");
  impl_->score_indices(idx, B, log_score, branches);
}

void NetworkScorer::score_samples(const float* samples, int B, float* log_score, float* branches) {
  if (B < 0) throw std::invalid_argument("NetworkScorer::score_samples: negative batch size");
  if (B == 0) return;
  if (!samples || !log_score) throw std::invalid_argument("NetworkScorer::score_samples: null pointer");
  impl_->score_samples(samples, B, log_score, branches);
}

}  // namespace nefsac
