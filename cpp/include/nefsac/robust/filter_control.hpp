// The adaptive filter's controller: decides, between batches of the ranked sampler, whether the next samples come
// filtered (and with which batch size N and kept count k), keeps the cost accounting (counted or measured) and the
// time budget, and records the examined filtered samples behind termination's p_f. It sees the ranker only
// through SampleRanker and the factory's RankerCosts.
//  fixed:    the filter is on from the first sample with N = filter_batch, k = filter_keep.
//  adaptive: the first kWarmup samples are drawn unfiltered. Then, between batches (while off: when steer_due),
//            the rule compares the predicted cost of the remaining work unfiltered, rem_u * c_sample, with the
//            predicted cost filtered, rem_f * c_sample + ceil(rem_f / k) * N * c_score + the setup still to pay
//            (rem_u, rem_f: examined samples still needed by termination at p_r and at the predicted p_f), and
//            switches on when that is under FilterPolicy::switch_on_margin of the unfiltered cost (stays on while
//            it is cheaper at all), or when the unfiltered run would end short of the confidence.
//            Batches start small (k = kFirstKeep, N = kAdaptiveRate k) and grow; while all-inlier samples are
//            scarce and examining is dear they stay at kScarceKeep and deepen instead. With a uniform base, batches
//            may be guided (RankedSampler::set_guided).
//            Budget: max_iterations is spent in time, as max_iterations unfiltered samples at the cost of an
//            unfiltered examined sample (LO and the ranker apart): a batch shrinks to fit what is left, and the run
//            stops when it is spent.
//            Costs: 'counted' takes them from the run's work at the policy's fixed unit costs (a seed gives the
//            same path on any machine and load); 'measured' reads them from the clock.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <vector>

#include "nefsac/robust/clock.hpp"
#include "nefsac/robust/options.hpp"
#include "nefsac/robust/result.hpp"
#include "nefsac/robust/sampler.hpp"
#include "nefsac/robust/sprt.hpp"
#include "nefsac/robust/termination.hpp"

namespace nefsac {

// The per-problem tuning of the controller (a Problem's filter_policy(); the defaults are neutral).
struct FilterPolicy {
  double guided_hit_weight = 1.0;    // a guided sample's weight in termination's count, relative to a base one
  bool guide_beyond_scarce = false;  // guide the batches once a model is known, not only while hits are scarce
  double assumed_gain = 8.0;         // measured costs: the filter's precision gain over p_r assumed before its
                                     //   samples are seen (ratio)
  double counted_assumed_gain = 8.0;  // the same with counted costs (ratio)
  double switch_on_margin = 1.0;     // a filter that is off goes on when filtered < this x unfiltered cost (ratio)
  double cost_draw = 1e-7;           // counted: a draw with its sample check (seconds)
  double cost_solve = 1e-6;          // counted: a minimal solve with its model checks (seconds)
  double cost_model = 1e-7;          // counted: a verified model (seconds)
  double cost_point = 1e-8;          // counted: each point a model verified (seconds)
  double cost_scored = 2e-8;         // counted: a scored sample's draw and ranking, on top of the ranker's own
                                     //   predicted score cost (seconds)
  double scarce_cost_ratio = 8.0;    // scarce batches where an examined sample costs over this many scores (ratio)
};

// What the controller is handed: the ranked sampler, how to make the ranker (on first use), and its costs.
struct FilterHooks {
  RankedSampler* ranked = nullptr;  // null: no filter
  std::function<std::unique_ptr<SampleRanker>()> make;
  RankerCosts costs;
};

// The examined filtered samples (m points each) and whether each came from a guided half, judged against the
// current best model's inlier mask: termination's hits (guided ones weighted) and the steering's base-half counts.
class ExaminedRecord {
 public:
  ExaminedRecord(int m, double guided_hit_weight) : m_(m), guided_weight_(guided_hit_weight) {}
  // A new examined sample; judged at once when a model is known (mask: its inliers, storage order).
  void add(const int* sample, bool guided, const uint8_t* mask, int64_t max_iterations) {
    ++counts_.examined;
    counts_.weighted += guided ? guided_weight_ : 1.0;
    base_examined_ += !guided;
    if (guided_.capacity() == 0) {  // once, when the filter first runs: room for up to 2^17 samples
      const size_t cap = size_t(std::min<int64_t>(max_iterations, int64_t(1) << 17));
      points_.reserve(cap * size_t(m_));
      guided_.reserve(cap);
    }
    points_.insert(points_.end(), sample, sample + m_);
    guided_.push_back(uint8_t(guided));
    if (mask) judge(sample, guided, mask);
  }
  // Every examined sample judged again against a new best model: p_f is the all-inlier fraction of the examined
  // filtered samples for the current best, as eps is the current best's inlier fraction.
  void rejudge(const uint8_t* mask) {
    counts_.hits = 0.0;
    base_hits_ = base_inlier_points_ = base_judged_ = 0;
    for (size_t s = 0; s < guided_.size(); ++s) judge(&points_[s * size_t(m_)], guided_[s] != 0, mask);
  }
  const FilteredCounts& counts() const { return counts_; }
  int64_t base_examined() const { return base_examined_; }
  int64_t base_hits() const { return base_hits_; }                     // all-inlier base samples
  int64_t base_inlier_points() const { return base_inlier_points_; }  // their points that are inliers
  int64_t base_judged() const { return base_judged_; }                 // base samples judged against a model

 private:
  void judge(const int* smp, bool guided, const uint8_t* mask) {
    int in = 0;
    for (int j = 0; j < m_; ++j) in += mask[smp[j]] != 0;
    counts_.hits += (guided ? guided_weight_ : 1.0) * (in == m_);
    if (!guided) {
      base_hits_ += in == m_;
      base_inlier_points_ += in;
      ++base_judged_;
    }
  }
  int m_;
  double guided_weight_;
  FilteredCounts counts_;
  int64_t base_examined_ = 0, base_hits_ = 0, base_inlier_points_ = 0, base_judged_ = 0;
  std::vector<int> points_;
  std::vector<uint8_t> guided_;
};

class FilterController {
 public:
  static constexpr int64_t kWarmup = 20;            // samples drawn unfiltered before the first decision
  static constexpr int64_t kSteerInterval = 16;     // while off, the rule re-runs at least this often (samples)
  static constexpr int64_t kDeferCount = 20;        // an early model's count under this x min_iterations: wait
  static constexpr double kBatchGain = 16.0;        // gain assumed when sizing a batch (ratio)
  static constexpr int64_t kAdaptiveRate = 40;      // N / k of a batch
  static constexpr int64_t kFirstKeep = 64;         // k of the first batch (doubling with each batch)
  static constexpr int64_t kScoreBoundKeep = 32;    // k where a batch's scores cost more than its examined samples
  static constexpr int64_t kWeightedRate = 20;      // N / k of guided batches weighted by point weights, not scarce
  static constexpr int64_t kMarginalRate = 8;       // N / k of the probes of a marginal run
  static constexpr int64_t kMarginalBatches = 2;    // probes of a marginal run
  static constexpr int64_t kScarceRate = 160;       // the largest N / k of scarce batches
  static constexpr int64_t kScarceKeep = 64;        // k of scarce batches
  static constexpr int64_t kScarceCountFactor = 10;  // scarce: termination count over this x max_iterations

  // m: the minimal sample size; n: the points; prosac: the base sampler is PROSAC (no guided batches).
  FilterController(const FilterPolicy& policy, FilterHooks hooks, const RansacOptions& opt, const Sprt& sprt, int m,
                   int n, bool prosac)
      : p_(policy), h_(std::move(hooks)), opt_(opt), sprt_(sprt), m_(m), n_(n), prosac_(prosac),
        record_(m, policy.guided_hit_weight) {
    // The point weights count as set-up where the runs pay for them: where batches are guided once a model is
    // known (guide_beyond_scarce); elsewhere they are guided only while hits are scarce, where the budget decides.
    if (!p_.guide_beyond_scarce) h_.costs.weights_seconds = 0.0;
    setup_total_ = h_.costs.setup_seconds + h_.costs.weights_seconds;
  }

  bool enabled() const { return h_.ranked != nullptr; }
  bool filtering() const { return h_.ranked && h_.ranked->active(); }  // the next sample comes from a batch

  // Before each sample (enabled() only): steers between batches; false once the adaptive budget is spent.
  // last_read: the loop's latest clock read, standing for now.
  bool before_sample(int64_t it, bool have, int64_t needed, const Stats& st, Clock::time_point t_start,
                     Clock::time_point last_read) {
    const bool adaptive = opt_.filter_mode == FilterMode::Adaptive;
    const bool due = h_.ranked->exhausted() && (!adaptive || h_.ranked->active() || steer_due(it));
    if (adaptive && (ranker_ || due)) {
      const double spent = counted() ? counted_elapsed() : seconds_between(t_start, last_read) - st.seconds_lo;
      if (ranker_ && spent >= budget_seconds()) return false;
      if (due) steer(it, have, needed, st, spent);
    } else if (due) {
      steer(it, have, needed, st, 0.0);
    }
    return true;
  }

  // The termination count with the filtered samples: at most `needed` (the plain count).
  int64_t needed(int64_t it, bool have, int64_t needed) const {
    if (!have || record_.counts().examined == 0) return needed;
    return std::min(needed, filtered_needed(record_.counts(), it, p_random_, accept(), opt_.confidence,
                                            opt_.max_iterations));
  }

  // An examined sample from a batch (after its draw); judged against the best model's mask when have.
  void record_filtered(const int* sample, bool have) {
    record_.add(sample, h_.ranked->last_guided(), have ? mask_ : nullptr, opt_.max_iterations);
  }

  // Counted cost of verifying one model that tested `tested` points.
  double model_cost(int tested) const { return p_.cost_model + p_.cost_point * double(tested); }

  // An examined sample's cost (drawing to scoring, LO apart): counted from its work (ok: it was solved;
  // verify_counted: its models' model_cost), or measured from t_examine to end (verify: its verification).
  void count_sample(int64_t it, bool filtered, bool ok, double verify_counted, Clock::time_point t_examine,
                    Clock::time_point end, double verify) {
    if (!h_.ranked) return;
    if (counted()) {
      examined_seconds_ += p_.cost_draw + (ok ? p_.cost_solve : 0.0) + verify_counted;
      verify_seconds_ += verify_counted;
      ++examined_count_;
      if (!filtered) { unfiltered_verify_seconds_ += verify_counted; ++unfiltered_verify_count_; }
      return;
    }
    if (it < kWarmup / 2) return;  // the first samples pay the call's cold caches
    examined_seconds_ += seconds_between(t_examine, end);
    verify_seconds_ += verify;
    ++examined_count_;
    if (!filtered) { unfiltered_verify_seconds_ += verify; ++unfiltered_verify_count_; }
  }

  // A new best model: its inlier mask (kept until the next), p_r and its uncapped termination count.
  void new_best(const uint8_t* mask, double p_random, int64_t uncapped_needed) {
    mask_ = mask;
    p_random_ = p_random;
    uncapped_needed_ = uncapped_needed;
    record_.rejudge(mask);
    steer_pending_ = true;
  }

  SampleRanker* ranker() const { return ranker_.get(); }
  std::unique_ptr<SampleRanker> take_ranker() { return std::move(ranker_); }
  int64_t samples_filtered() const { return record_.counts().examined; }
  double filter_hits() const { return record_.counts().hits; }
  double setup_seconds() const { return setup_seconds_; }

 private:
  bool counted() const { return opt_.filter_costs == FilterCosts::Counted; }
  double accept() const { return opt_.sprt ? sprt_.acceptance_probability() : 1.0; }
  double assumed_gain() const { return counted() ? p_.counted_assumed_gain : p_.assumed_gain; }
  // Guided batches are the rule (adaptive, uniform base, guided beyond scarcity): their score cost is predicted.
  bool guided_costs() const {
    return !marginal_ && h_.costs.point_weights && !prosac_ && opt_.filter_guided &&
           opt_.filter_mode == FilterMode::Adaptive && p_.guide_beyond_scarce;
  }
  double predicted_score_seconds() const {
    return guided_costs() ? h_.costs.guided_score_seconds : h_.costs.score_seconds;
  }
  double counted_score_seconds() const { return predicted_score_seconds() + p_.cost_scored; }
  // counted: the run's cost so far (every examined sample, LO apart, the batches' scores, the setup once paid).
  double counted_elapsed() const {
    return examined_seconds_ + double(h_.ranked->samples_scored()) * counted_score_seconds() +
           (ranker_ ? setup_total_ - (probing_ ? h_.costs.weights_seconds : 0.0) : 0.0);
  }
  // The time budget, LO apart: max_iterations samples at the cost of an unfiltered examined sample (drawing,
  // checking and solving averaged over all examined samples; verifying over the unfiltered ones, whose models
  // SPRT rejects early).
  double budget_seconds() const {
    if (examined_count_ == 0) return std::numeric_limits<double>::infinity();
    const double rest = (examined_seconds_ - verify_seconds_) / double(examined_count_);
    const double verify = unfiltered_verify_count_ > 0 ? unfiltered_verify_seconds_ / double(unfiltered_verify_count_)
                                                       : verify_seconds_ / double(examined_count_);
    return double(opt_.max_iterations) * (rest + verify);
  }
  // While off, the rule re-runs when its inputs move: at the warm-up's end, at min_iterations, after a new best
  // model, and every kSteerInterval samples.
  bool steer_due(int64_t it) const {
    if (it < kWarmup) return false;
    return it == kWarmup || it == opt_.min_iterations || steer_pending_ || it - last_steer_ >= kSteerInterval;
  }
  // Examined samples still needed when each next one is all-inlier with probability p.
  double remaining(int64_t it, double p) const {
    return filtered_remaining(record_.counts(), it, p_random_, p, accept(), opt_.confidence);
  }
  // The steering's expectation of p_f before its evidence: eps_f^m, eps_f the inlier fraction of the examined
  // base samples' points, shrunk towards the assumed gain's g^(1/m) eps_r by two samples' worth of points (the
  // points tell a good filter from none long before the all-inlier samples do).
  double expected_rate(double pr) const {
    const double acc = opt_.sprt ? sprt_.acceptance_probability() : 1.0;
    const double eps_g = std::min(1.0, std::pow(assumed_gain() * pr / acc, 1.0 / m_));
    const double a = 2.0 * m_;
    const double eps_f = (double(record_.base_inlier_points()) + a * eps_g) / (double(m_) * double(record_.base_judged()) + a);
    return clamp_p(std::pow(eps_f, double(m_)) * acc);
  }
  // The rule (see the file's comment); elapsed: the run's cost so far (adaptive).
  void steer(int64_t it, bool have, int64_t needed, const Stats& st, double elapsed);

  FilterPolicy p_;
  FilterHooks h_;
  const RansacOptions& opt_;
  const Sprt& sprt_;
  int m_, n_;
  bool prosac_;
  ExaminedRecord record_;
  std::unique_ptr<SampleRanker> ranker_;
  const uint8_t* mask_ = nullptr;  // the best model's inliers (storage order)
  double p_random_ = 0.0;          // p_r of the best model
  int64_t uncapped_needed_ = 0;    // its termination count before the max_iterations cap
  bool steer_pending_ = false;     // a new best model since the rule last ran
  int64_t last_steer_ = 0;         // the sample at which it last ran
  double examined_seconds_ = 0.0;  // examined samples' cost (LO and the ranker apart; counted: every one's)
  double verify_seconds_ = 0.0;    // the part of it spent verifying models
  int64_t examined_count_ = 0;
  double unfiltered_verify_seconds_ = 0.0;  // verifying the models of unfiltered samples
  int64_t unfiltered_verify_count_ = 0;
  double setup_total_ = 0.0;       // predicted cost of make(), the point weights included
  double setup_seconds_ = 0.0;     // make(), measured
  bool marginal_ = false;          // the latest steering found the run marginal (kMarginalRate probes)
  bool probing_ = false;           // made for a marginal run, probes only so far: the point weights not yet paid
};

}  // namespace nefsac
