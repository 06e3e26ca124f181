// Samplers of minimal samples (indices into the storage order of Correspondences).
//  - UniformSampler: m distinct indices uniformly at random.
//  - ProsacSampler: O. Chum, J. Matas, "Matching with PROSAC - progressive sample consensus", CVPR 2005:
//    samples from a growing top-n of the points sorted by decreasing quality.
//  - RankedSampler: the sample filter's hook. Draws a batch of N samples from a base sampler, ranks them with a
//    SampleRanker and hands out the best k in decreasing score. With no ranker it is a
//    pass-through (the do-nothing default). Guided batches (set_guided; beyond the paper): the top 1/kVoteRate
//    of each batch's base-sampler samples votes for their correspondences (a guided half's top, a quarter vote
//    each); later batches draw half their samples
//    from per-correspondence weights built from the votes (Vose's alias method), rank the two halves apart and
//    hand out their best alternately (see refill).
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "nefsac/robust/rng.hpp"

namespace nefsac {

class Sampler {
 public:
  virtual ~Sampler() = default;
  virtual int sample_size() const = 0;
  // Writes the next sample's m indices.
  virtual void next(Rng& rng, int* idx) = 0;
  // Writes count samples (m indices each) for a ranked batch (RankedSampler): the next() draws by default.
  virtual void next_batch(Rng& rng, int* idx, int count) {
    const int m = sample_size();
    for (int b = 0; b < count; ++b) next(rng, idx + std::size_t(b) * m);
  }
};

class UniformSampler final : public Sampler {
 public:
  UniformSampler(int n, int m) : n_(n), m_(m) {}
  int sample_size() const override { return m_; }
  void next(Rng& rng, int* idx) override {
    for (int i = 0; i < m_; ++i) {
      for (;;) {
        const int c = int(rng.uniform(uint32_t(n_)));
        bool dup = false;
        for (int j = 0; j < i; ++j) dup |= (idx[j] == c);
        if (!dup) { idx[i] = c; break; }
      }
    }
  }
  // A batch's samples from both 32-bit halves of each 64-bit draw (Lemire's mapping with rejection on each half,
  // the threshold computed once): half the generator calls of next() and no virtual call per sample. The draws
  // of the ranked batches were ~8% of a filtered F run's per-score cost. Portable and seeded as next().
  void next_batch(Rng& rng, int* idx, int count) override;

 private:
  int n_, m_;
};

class ProsacSampler final : public Sampler {
 public:
  // order: storage indices sorted by decreasing quality (order[0] is the best match).
  ProsacSampler(std::vector<int> order, int m, int64_t growth_max_samples);
  int sample_size() const override { return m_; }
  void next(Rng& rng, int* idx) override;
  int current_n() const { return n_; }
  const std::vector<int>& order() const { return order_; }

 private:
  std::vector<int> order_;
  int N_, m_, n_;
  int64_t t_ = 0;
  double Tn_;        // T_n (real-valued expected count of samples from the top n)
  int64_t Tn_prime_; // T'_n
  int64_t TN_;
};

// The kind of a batch about to be scored (RankedSampler): drawn from the base sampler alone, or a guided one
// (drawn partly from per-point weights, see set_guided).
enum class BatchKind { Base, Guided };

// Ranks a batch of samples: higher score is better. The robust layer's only view of a sample filter.
class SampleRanker {
 public:
  virtual ~SampleRanker() = default;
  // idx: B * m storage indices; writes B scores.
  virtual void score(const int* idx, int B, float* scores) = 0;
  // Optional per-point sampling weights for the guided half of the batches (storage order, n values, positive);
  // nullptr: none.
  virtual const double* point_weights() const { return nullptr; }
  // Called before each batch is scored, with its kind.
  virtual void begin_batch(BatchKind kind) { (void)kind; }
  // Samples scored in full since the call began (a ranker may rank some by a cheaper first stage); -1: every
  // sample scored counts.
  virtual int64_t samples_evaluated() const { return -1; }
};

// The predicted costs of a ranker, in seconds, for the adaptive filter's rule (its own measurements refine the
// score costs in the measured mode).
struct RankerCosts {
  double setup_seconds = 0.0;          // making the ranker for a call, the point weights apart
  double weights_seconds = 0.0;        // computing its point weights (0: none)
  double score_seconds = 1e-6;         // scoring one sample
  double guided_score_seconds = 1e-6;  // scoring one sample of a guided batch
  bool point_weights = false;          // the rankers give point_weights()
};

class RankedSampler final : public Sampler {
 public:
  RankedSampler(Sampler* base, SampleRanker* ranker, int batch, int keep);
  ~RankedSampler() override;  // hands the batch buffers back to this thread's spare set (BatchBuffers)
  // The batch buffers, taken from this thread's spare set at construction and handed back at destruction (up to
  // 16 MB), so that consecutive calls on one thread reuse them: fresh ones (~0.45 MB at N = 10,000, F) cost their
  // page faults and zeroing on every call, 9% of a filtered F run on synthetic driving scenes at 0.3 (8.4 -> 7.6 ms
  // median, paired). Sized in refill; their contents never carry over.
  struct BatchBuffers {
    std::vector<int> pool;       // batch * m
    std::vector<float> scores;   // batch
    std::vector<int> order;      // batch
    std::vector<uint64_t> keys;  // batch: (score, draw order) as one sortable integer
    std::vector<int> examined;   // keep: the order in which the kept samples are handed out
    void swap(BatchBuffers& o) noexcept;
    std::size_t bytes() const;
  };
  RankedSampler(const RankedSampler&) = delete;
  RankedSampler& operator=(const RankedSampler&) = delete;
  int sample_size() const override { return m_; }
  void next(Rng& rng, int* idx) override;
  void set_ranker(SampleRanker* r) { ranker_ = r; }
  bool active() const { return ranker_ != nullptr; }
  // True between batches (the next sample would draw and score a new batch).
  bool exhausted() const { return cursor_ >= available_; }
  // Changes N and k for the next batch (the adaptive filter uses this).
  void set_batch(int batch, int keep);
  // Guided batches: from the next batch on (once a batch has voted, or at once where the ranker gives
  // point_weights), draw from the vote weights (times the ranker's point_weights), n points.
  void set_guided(bool on, int n);
  int64_t guided_batches() const { return guided_batches_; }
  // Whether the sample handed out last came from a batch's guided half.
  bool last_guided() const { return cursor_ > 0 && examined_[cursor_ - 1] < guided_count_; }
  int64_t samples_scored() const { return scored_; }
  int64_t batches() const { return batches_; }
  // Voting: the top 1/kVoteRate of a batch's base samples vote for their points (the guided half's top with
  // weight kGuidedVoteWeight); weight_i = (votes_i + 1/2) /
  // (appearances_i + kVoteRate / 2) (the base rate 1/kVoteRate when a point has no record), raised to
  // kVotePower, times the ranker's point_weights() where it gives them, mixed with
  // kVoteUniform of the uniform distribution so that no point's weight vanishes.
  static constexpr int kVoteRate = 40;
  static constexpr double kVotePower = 2.0;
  static constexpr double kVoteUniform = 0.3;
  // The guided half's votes count this much (1: they feed on themselves; 0: the base half alone).
  static constexpr double kGuidedVoteWeight = 0.25;
  double seconds_scoring() const { return seconds_; }  // the batches: drawing N samples, scoring, ranking

 private:
  void refill(Rng& rng);
  void build_alias();
  void draw_guided(Rng& rng, int* idx, int count) const;  // count samples from the vote weights
  Sampler* base_;
  SampleRanker* ranker_;
  int m_, batch_, keep_;
  int capacity_;                // buffer size in samples: grown (doubling) with the batches drawn
  int batch_limit_;             // the constructor's batch: the adaptive filter's batches never exceed it
  BatchBuffers buf_;
  std::vector<int>& pool_ = buf_.pool;
  std::vector<float>& scores_ = buf_.scores;
  std::vector<int>& order_ = buf_.order;
  std::vector<uint64_t>& keys_ = buf_.keys;
  std::vector<int>& examined_ = buf_.examined;
  int cursor_ = 0, available_ = 0;
  int guided_count_ = 0;        // the current batch's guided half: pool entries [0, guided_count_)
  int64_t scored_ = 0, batches_ = 0, guided_batches_ = 0;
  double seconds_ = 0.0;
  // Guidance (allocated at the first set_guided(true, n)).
  bool guided_ = false, votes_recorded_ = false;
  int n_ = 0;
  std::vector<float> votes_, seen_;     // per point: top-fraction votes, appearances in scored batches
  // Walker / Vose alias table of the weights, one word per column: its coin in 2^-32 (high half) and its alias
  // (low half), so that a draw reads one word (the guided draws were ~10% of F's filtered runs on synthetic
  // driving scenes; two arrays cost a second load per point).
  std::vector<uint64_t> alias_;
  std::vector<int> small_, large_;  // n each: the alias construction's stacks
  std::vector<double> weight_;
};

}  // namespace nefsac
