#include "nefsac/robust/sampler.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <memory>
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

namespace {
// One spare set of batch buffers per thread (the last RankedSampler's, when not over kSpareMaxBytes).
thread_local std::unique_ptr<RankedSampler::BatchBuffers> t_spare_buffers;
constexpr std::size_t kSpareMaxBytes = std::size_t(16) << 20;
}  // namespace

void RankedSampler::BatchBuffers::swap(BatchBuffers& o) noexcept {
  pool.swap(o.pool);
  scores.swap(o.scores);
  order.swap(o.order);
  keys.swap(o.keys);
  examined.swap(o.examined);
}
std::size_t RankedSampler::BatchBuffers::bytes() const {
  return pool.capacity() * sizeof(int) + scores.capacity() * sizeof(float) + order.capacity() * sizeof(int) +
         keys.capacity() * sizeof(uint64_t) + examined.capacity() * sizeof(int);
}

RankedSampler::RankedSampler(Sampler* base, SampleRanker* ranker, int batch, int keep)
    : base_(base), ranker_(ranker), m_(base->sample_size()), capacity_(0), batch_limit_(std::max(1, batch)) {
  set_batch(batch, keep);
  if (t_spare_buffers) {
    buf_.swap(*t_spare_buffers);
    t_spare_buffers.reset();
  }
}

RankedSampler::~RankedSampler() {
  if (buf_.bytes() == 0 || buf_.bytes() > kSpareMaxBytes) return;
  if (!t_spare_buffers) t_spare_buffers = std::make_unique<BatchBuffers>();
  buf_.swap(*t_spare_buffers);
}

void RankedSampler::set_batch(int batch, int keep) {
  batch_ = std::max(1, batch);
  keep_ = std::min(std::max(1, keep), batch_);
}

void RankedSampler::set_guided(bool on, int n) {
  guided_ = on && n > m_;
  if (guided_ && n_ != n) {
    n_ = n;
    votes_.assign(size_t(n), 0.0f);
    seen_.assign(size_t(n), 0.0f);
    alias_.assign(size_t(n), 0);
    small_.assign(size_t(n), 0);
    large_.assign(size_t(n), 0);
    weight_.assign(size_t(n), 0.0);
  }
}

// Vose's alias method (M. D. Vose, "A linear algorithm for generating random numbers with a given distribution",
// IEEE TSE 1991): O(n) to build, O(1) per draw.
void RankedSampler::build_alias() {
  static_assert(kVotePower == 2.0, "the weights below are squared");
  // Plain arrays and counters, the weights in a loop of their own (vectorised) and the split into small and large
  // columns without a branch (it was unpredictable): the same table as a push_back construction.
  const int n = n_;
  double* w = weight_.data();
  const float* votes = votes_.data();
  const float* seen = seen_.data();
  for (int i = 0; i < n; ++i) {
    const double r = (double(votes[i]) + 0.5) / (double(seen[i]) + 0.5 * kVoteRate);
    w[i] = r * r;
  }
  // The ranker's per-point weights, multiplied in.
  if (const double* pw = ranker_ ? ranker_->point_weights() : nullptr)
    for (int i = 0; i < n; ++i) w[i] *= pw[i];
  double total = 0.0;
  for (int i = 0; i < n; ++i) total += w[i];  // in index order
  const double mix = kVoteUniform / n, scale = (1.0 - kVoteUniform) / total;
  int* small = small_.data();
  int* large = large_.data();
  int ns = 0, nl = 0;
  for (int i = 0; i < n; ++i) {
    const double wi = (w[i] * scale + mix) * n;  // mean 1
    w[i] = wi;
    const int is_small = wi < 1.0;
    small[ns] = i;
    large[nl] = i;
    ns += is_small;
    nl += 1 - is_small;
  }
  while (ns > 0 && nl > 0) {
    const int s = small[--ns], l = large[nl - 1];
    // the coin of column s, in 2^-32, and its alias
    alias_[s] = uint64_t(uint32_t(std::clamp(w[s], 0.0, 1.0) * 4294967295.0)) << 32 | uint32_t(l);
    w[l] -= 1.0 - w[s];
    if (w[l] < 1.0) { --nl; small[ns++] = l; }
  }
  // Probability 1 (the threshold's missing 2^-32 is moot: these columns are their own alias).
  for (int j = 0; j < nl; ++j) alias_[size_t(large[j])] = uint64_t(UINT32_MAX) << 32 | uint32_t(large[j]);
  for (int j = 0; j < ns; ++j) alias_[size_t(small[j])] = uint64_t(UINT32_MAX) << 32 | uint32_t(small[j]);  // rounding leftovers
}

// The batch draws: samples of m distinct indices, each index from draw() and redrawn when it repeats one of the
// sample's. Callers run draw() on a local copy of the generator (its state then stays in registers: through a
// reference every output store may alias it, and each draw reloaded and stored the state); for m = 5 and 7 the
// loop is compile-time-sized (the duplicate checks unrolled, the drawn indices held in registers). The same
// sequence of generator calls and the same samples as per-sample loops, at 0.95x their time in a filtered F run
// on synthetic driving scenes at 0.3 (paired).
namespace {
template <int M, class Draw>
inline void distinct_samples_m(int m_rt, int* idx, int count, Draw& draw) {
  const int m = M > 0 ? M : m_rt;
  for (int b = 0; b < count; ++b) {
    int* out = idx + size_t(b) * m;
    int local[M > 0 ? M : 1];
    int* v = M > 0 ? local : out;
#pragma GCC unroll 8
    for (int i = 0; i < m; ++i) {
      for (;;) {
        const int c = draw();
        bool dup = false;
#pragma GCC unroll 8
        for (int j = 0; j < i; ++j) dup |= (v[j] == c);
        if (!dup) { v[i] = c; break; }
      }
    }
    if constexpr (M > 0) {
#pragma GCC unroll 8
      for (int i = 0; i < m; ++i) out[i] = v[i];
    }
  }
}
template <class Draw>
void distinct_samples(int m, int* idx, int count, Draw&& draw) {
  if (m == 7) distinct_samples_m<7>(m, idx, count, draw);
  else if (m == 5) distinct_samples_m<5>(m, idx, count, draw);
  else distinct_samples_m<0>(m, idx, count, draw);
}
}  // namespace

void RankedSampler::draw_guided(Rng& rng_io, int* idx, int count) const {
  Rng rng = rng_io;
  const uint32_t n = uint32_t(n_);
  const uint64_t* alias = alias_.data();
  distinct_samples(m_, idx, count, [&]() {
    uint32_t coin;  // one draw per point: the column from its high bits, the coin from its low bits
    const int c0 = int(rng.uniform_with_low(n, &coin));
    const uint64_t a = alias[size_t(c0)];
    return coin < uint32_t(a >> 32) ? c0 : int(uint32_t(a));
  });
  rng_io = rng;
}

void UniformSampler::next_batch(Rng& rng_io, int* idx, int count) {
  Rng rng = rng_io;
  const uint32_t n = uint32_t(n_), t = uint32_t(-n) % n;
  uint64_t word = 0;
  bool half = false;  // the low half of word is unused
  distinct_samples(m_, idx, count, [&]() {
    for (;;) {
      uint32_t x;
      if (half) { x = uint32_t(word); half = false; }
      else { word = rng.next(); x = uint32_t(word >> 32); half = true; }
      const uint64_t mm = uint64_t(x) * n;
      if (uint32_t(mm) >= t) return int(mm >> 32);  // below t: rejected, so that the mapping stays exactly uniform
    }
  });
  rng_io = rng;
}

void RankedSampler::refill(Rng& rng) {
  // The buffers are sized at the first batch and grow with the batches drawn, doubling up to the constructor's
  // N (not N itself, which the adaptive filter may never reach: 600 samples drawn under filter_batch = 10^6
  // allocate for 600, not 10^6); a call whose filter never switches on does not pay for them (280 KB at
  // N = 10,000, zeroed: a few percent of an easy pair).
  // Buffers handed over from an earlier call on this thread may be larger, or sized for another sample size.
  if (scores_.size() < size_t(batch_) || pool_.size() < size_t(batch_) * m_) {
    capacity_ = std::max(batch_, std::min(2 * capacity_, std::max(batch_limit_, batch_)));
    const size_t cap = size_t(capacity_);
    pool_.resize(std::max(pool_.size(), cap * m_));
    scores_.resize(std::max(scores_.size(), cap));
    order_.resize(std::max(order_.size(), cap));
    keys_.resize(std::max(keys_.size(), cap));
    examined_.reserve(cap);
  }
  // Timed from the draws on: drawing N base samples is part of a batch's cost (~8% of it for E at 0.25 us a score).
  const auto t0 = std::chrono::steady_clock::now();
  // Guided: the first half of the batch from the vote weights, the second from the base sampler; each half is
  // ranked on its own and the examined samples alternate between the two, so guided samples (which the ranker
  // tends to like, being built from points it liked) never crowd the base samples out of the top k; the guided
  // half's votes count kGuidedVoteWeight, so the weights can sharpen without feeding on themselves.
  const bool guide = guided_ && (votes_recorded_ || (ranker_ && ranker_->point_weights()));
  const int ng = guide ? batch_ / 2 : 0;
  guided_count_ = ng;
  if (guide) {
    build_alias();
    draw_guided(rng, pool_.data(), ng);
    ++guided_batches_;
  }
  base_->next_batch(rng, &pool_[size_t(ng) * m_], batch_ - ng);
  ranker_->begin_batch(guide ? BatchKind::Guided : BatchKind::Base);
  if (ng > 0) {  // each half in its own call: a ranker may rank within a call (a staged ranker)
    ranker_->score(pool_.data(), ng, scores_.data());
    ranker_->score(pool_.data() + size_t(ng) * m_, batch_ - ng, scores_.data() + ng);
  } else {
    ranker_->score(pool_.data(), batch_, scores_.data());
  }
  // Best k in decreasing score; ties by draw order so the result is deterministic. A NaN score (the ranker
  // overflowing float32 on extreme coordinates) ranks last, as -inf; -0 and +0 tie. Each sample's (score, draw
  // order) is one 64-bit key whose integer order is that total order (the score's bits made monotonic, then the
  // complemented index): selecting on plain integers cost half of the comparator on scores through the indices
  // (3% of F's filtered CPU time on KITTI 06 hard).
  const float* s = scores_.data();
  uint64_t* keys = keys_.data();
  for (int i = 0; i < batch_; ++i) {
    float v = s[i] == s[i] ? s[i] + 0.0f : -std::numeric_limits<float>::infinity();  // NaN -> -inf, -0 -> +0
    uint32_t u;
    std::memcpy(&u, &v, 4);
    u = (u & 0x80000000u) ? ~u : (u | 0x80000000u);  // float order as unsigned order
    keys[i] = (uint64_t(u) << 32) | uint64_t(~uint32_t(i));
  }
  // The top `top` of the samples [first, last), best first, into order_[first, first + top): selection, then a
  // sort of the selected (the same result as a partial sort).
  auto top_sorted = [this, keys](int first, int top, int last) {
    if (top <= 0 || first >= last) return;
    top = std::min(top, last - first);
    uint64_t* b = keys + first;
    uint64_t* e = keys + last;
    if (b + top < e) std::nth_element(b, b + top, e, std::greater<uint64_t>());
    std::sort(b, b + top, std::greater<uint64_t>());
    for (int r = 0; r < top; ++r) order_[size_t(first + r)] = int(~uint32_t(b[r]));
  };
  const int nb = batch_ - ng;                                   // base samples, at order_[ng, batch_)
  const int kg = guide ? std::min(ng, keep_ / 2) : 0;           // examined guided samples
  const int kb = std::min(nb, keep_ - kg);                      // examined base samples
  const int voters = guided_ ? std::min(nb, std::max(1, nb / kVoteRate)) : 0;      // of the base half
  const int gvoters = guide ? std::min(ng, std::max(1, ng / kVoteRate)) : 0;        // of the guided half
  if (ng > 0) top_sorted(0, std::max(kg, gvoters), ng);
  top_sorted(ng, std::max(kb, voters), batch_);
  if (guided_) {
    // Samples [first, last) of the batch appeared; the top `top` of them (order_[first, first + top)) vote.
    auto tally = [this](int first, int last, int top, float w) {
      for (size_t j = size_t(first) * m_, e = size_t(last) * m_; j < e; ++j) seen_[pool_[j]] += w;
      for (int r = 0; r < top; ++r) {
        const int* smp = &pool_[size_t(order_[first + r]) * m_];
        for (int i = 0; i < m_; ++i) votes_[smp[i]] += w;
      }
    };
    tally(ng, batch_, voters, 1.0f);
    tally(0, ng, gvoters, float(kGuidedVoteWeight));
    votes_recorded_ = true;
  }
  // The examined order: base and guided alternating (base first), into examined_.
  examined_.clear();
  for (int r = 0; r < std::max(kg, kb); ++r) {
    if (r < kb) examined_.push_back(order_[ng + r]);
    if (r < kg) examined_.push_back(order_[r]);
  }
  seconds_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  scored_ += batch_;
  ++batches_;
  cursor_ = 0;
  available_ = int(examined_.size());
}

void RankedSampler::next(Rng& rng, int* idx) {
  if (ranker_ == nullptr) { base_->next(rng, idx); return; }
  if (cursor_ >= available_) refill(rng);
  const int* src = &pool_[size_t(examined_[cursor_++]) * m_];
  for (int i = 0; i < m_; ++i) idx[i] = src[i];
}

}  // namespace nefsac
