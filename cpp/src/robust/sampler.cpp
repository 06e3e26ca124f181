#include "nefsac/robust/sampler.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>

namespace nefsac {

ProsacSampler::ProsacSampler(std::vector<int> order, int m, int64_t growth_max_samples)
    : order_(std::move(order)), N_(int(order_.size())), m_(m), n_(m), TN_(growth_max_samples) {
  // T_m = T_N * prod_{i=0}^{m-1} (m - i) / (N - i)
  double Tn = double(TN_);
  for (int i = 0; i < m_; ++i) Tn *= double(m_ - i) / double(N_ - i);
  Tn_ = Tn;
  Tn_prime_ = 1;
}

void ProsacSampler::next(Rng& rng, int* idx) {
  ++t_;
  // Grow the top-n set when its share of samples is used up (T'_{n+1} = T'_n + ceil(T_{n+1} - T_n)).
  while (t_ > Tn_prime_ && n_ < N_) {
    const double Tn1 = Tn_ * double(n_ + 1) / double(n_ + 1 - m_);
    Tn_prime_ += int64_t(std::ceil(Tn1 - Tn_));
    Tn_ = Tn1;
    ++n_;
  }
  if (t_ > Tn_prime_ || n_ == m_) {
    // PROSAC has become RANSAC on the top n (or the first sample): m distinct among the top n.
    for (int i = 0; i < m_; ++i) {
      for (;;) {
        const int c = int(rng.uniform(uint32_t(n_)));
        bool dup = false;
        for (int j = 0; j < i; ++j) dup |= (idx[j] == order_[c]);
        if (!dup) { idx[i] = order_[c]; break; }
      }
    }
    return;
  }
  // m - 1 among the top n - 1, plus the n-th point.
  for (int i = 0; i < m_ - 1; ++i) {
    for (;;) {
      const int c = int(rng.uniform(uint32_t(n_ - 1)));
      bool dup = false;
      for (int j = 0; j < i; ++j) dup |= (idx[j] == order_[c]);
      if (!dup) { idx[i] = order_[c]; break; }
    }
  }
  idx[m_ - 1] = order_[n_ - 1];
}

RankedSampler::RankedSampler(Sampler* base, SampleRanker* ranker, int batch, int keep)
    : base_(base), ranker_(ranker), m_(base->sample_size()), capacity_(std::max(1, batch)) {
  set_batch(batch, keep);
}

void RankedSampler::set_batch(int batch, int keep) {
  batch_ = std::max(1, batch);
  keep_ = std::min(std::max(1, keep), batch_);
}

void RankedSampler::refill(Rng& rng) {
  // The buffers are sized at the first batch, for the largest batch seen (the constructor's, which the adaptive
  // filter never exceeds): a call whose filter never switches on does not pay for them (280 KB at N = 10,000, zeroed:
  // a few percent of an easy pair).
  if (int(scores_.size()) < batch_) {
    capacity_ = std::max(capacity_, batch_);
    pool_.resize(size_t(capacity_) * m_);
    scores_.resize(capacity_);
    order_.resize(capacity_);
  }
  // Timed from the draws on: drawing N base samples is part of a batch's cost (~8% of it for E at 0.25 us a score).
  const auto t0 = std::chrono::steady_clock::now();
  for (int b = 0; b < batch_; ++b) base_->next(rng, &pool_[size_t(b) * m_]);
  ranker_->score(pool_.data(), batch_, scores_.data());
  std::iota(order_.begin(), order_.begin() + batch_, 0);
  // Best k in decreasing score; ties by draw order so the result is deterministic. A NaN score (the network
  // overflowing float32 on extreme coordinates) ranks last: NaN in the comparison breaks the strict weak order.
  const float* s = scores_.data();
  auto key = [s](int i) { const float v = s[i]; return v == v ? v : -std::numeric_limits<float>::infinity(); };
  std::partial_sort(order_.begin(), order_.begin() + keep_, order_.begin() + batch_, [&key](int a, int b) {
    const float ka = key(a), kb = key(b);
    return ka > kb || (ka == kb && a < b);
  });
  seconds_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  scored_ += batch_;
  ++batches_;
  cursor_ = 0;
  available_ = keep_;
}

void RankedSampler::next(Rng& rng, int* idx) {
  if (ranker_ == nullptr) { base_->next(rng, idx); return; }
  if (cursor_ >= available_) refill(rng);
  const int* src = &pool_[size_t(order_[cursor_++]) * m_];
  for (int i = 0; i < m_; ++i) idx[i] = src[i];
}

}  // namespace nefsac
