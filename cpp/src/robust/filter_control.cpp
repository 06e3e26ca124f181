#include "nefsac/robust/filter_control.hpp"

namespace nefsac {

void FilterController::steer(int64_t it, bool have, int64_t needed, const Stats& st, double elapsed) {
  steer_pending_ = false;
  last_steer_ = it;
  RankedSampler& rs = *h_.ranked;
  const int keep = opt_.filter_keep, batch = opt_.filter_batch;
  bool on, guide = false;
  int k = keep, N = batch;
  if (opt_.filter_mode == FilterMode::Fixed) {
    on = true;
  } else {
    // A model found in the warm-up is usually immature (its count still falls): the first switch-on waits for
    // min_iterations where the switch-on pays for point weights, else while the count is modest.
    const bool dear_setup = h_.costs.weights_seconds > 0.0;
    const bool defer = have && !ranker_ && it < opt_.min_iterations &&
                       (dear_setup || needed < kDeferCount * std::max<int64_t>(1, opt_.min_iterations));
    // Marginal (the switch-on pays for point weights, and the unfiltered run is predicted to end within its
    // budget): its first kMarginalBatches batches are cheap probes, unguided, at kMarginalRate.
    marginal_ = dear_setup && (ranker_ ? probing_ : have && uncapped_needed_ <= opt_.max_iterations) &&
                rs.batches() < kMarginalBatches;
    if (it < kWarmup || defer) {
      on = false;
    } else {
      // Remaining examined samples: rem_u unfiltered, rem_f filtered, p_f predicted as (hits + 1) / (K_f + 1 / p_0)
      // on the base half (p_0: expected_rate), never below the min_iterations floor. Without a model: the rest of
      // the budget unfiltered, a g-th of it filtered.
      const double g0 = assumed_gain();
      const double floor_left = double(std::max<int64_t>(0, opt_.min_iterations - it));
      double rem_u, rem_f;
      if (have) {
        const double pr = clamp_p(p_random_);
        const double pf = clamp_p(std::max(
            pr, (record_.base_hits() + 1.0) / (record_.base_examined() + 1.0 / expected_rate(pr))));
        rem_u = std::max(floor_left, std::min(double(needed - it), remaining(it, pr)));
        rem_f = std::max(floor_left, std::min(rem_u, remaining(it, pf)));
      } else {
        rem_u = double(opt_.max_iterations - it);
        rem_f = rem_u / g0;
      }
      // The cost of an examined sample (sampling, solver, scoring; the batches and LO apart) and of a score.
      const double c_sample = counted() ? examined_seconds_ / double(std::max<int64_t>(1, examined_count_))
                                        : (st.seconds_sampling - rs.seconds_scoring() + st.seconds_solver +
                                           st.seconds_scoring) / double(std::max<int64_t>(1, it));
      const double c_score = counted() ? counted_score_seconds()
                             : rs.samples_scored() > 0 ? rs.seconds_scoring() / double(rs.samples_scored())
                                                       : predicted_score_seconds();
      // Scarce: no model yet, or one whose count is far beyond the budget, and an examined sample costs many
      // scores: k stays at kScarceKeep and the rate doubles with each batch instead.
      const double unit = examined_count_ > 0 ? budget_seconds() / double(opt_.max_iterations) : c_sample;
      const bool scarce = (!have || uncapped_needed_ > kScarceCountFactor * opt_.max_iterations) &&
                          unit > p_.scarce_cost_ratio * c_score;
      // Guided batches (uniform base): while scarce, and once a model is known where the policy asks.
      guide = (scarce || (p_.guide_beyond_scarce && have)) && opt_.filter_guided && !prosac_ && !marginal_;
      const int64_t doubling = std::min<int64_t>(20, rs.batches());
      // Where a batch's scores cost more than its examined samples, k stays small: a doubled last batch, mostly
      // unexamined when the run stops, wastes its scores.
      const bool score_bound = double(kAdaptiveRate) * c_score > unit;
      const int64_t grow = scarce ? kScarceKeep : score_bound ? kScoreBoundKeep : kFirstKeep << doubling;
      const int64_t want = have ? std::min<int64_t>(grow, int64_t(rem_u / kBatchGain)) : grow;
      const int64_t base_rate = (h_.costs.point_weights && guide && !scarce) ? kWeightedRate : kAdaptiveRate;
      const int64_t rate = scarce ? std::min<int64_t>(kScarceRate, kAdaptiveRate << doubling)
                           : marginal_ ? kMarginalRate : base_rate;
      k = int(std::min<int64_t>(keep, std::max<int64_t>(16, want)));
      N = int(std::min<int64_t>(batch, std::max<int64_t>(k, int64_t(k) * rate)));
      if (scarce && !have) rem_f = rem_u / std::min<double>(kBatchGain, double(N) / k);
      const double batches = std::ceil(rem_f / k);
      // The setup still to pay: make() (the point weights apart while marginal), or the point weights that a
      // marginal start deferred, once the run is past its probes.
      const double setup = !ranker_ ? setup_total_ - (marginal_ ? h_.costs.weights_seconds : 0.0)
                           : (probing_ && !marginal_) ? h_.costs.weights_seconds : 0.0;
      const double filtered = batches * N * c_score + rem_f * c_sample + setup;
      on = rem_u > 0 && filtered < (rs.active() ? 1.0 : p_.switch_on_margin) * rem_u * c_sample;
      // No hit yet is weak evidence against a filter: a second batch before the costs may switch it off, and none
      // while its base samples number fewer than the one hit the assumed gain predicts.
      if (!on && rem_u > 0 && rs.batches() == 1 && record_.counts().hits == 0) on = true;
      if (!on && rem_u > 0 && have && rs.batches() >= 1 && record_.base_hits() == 0 &&
          double(record_.base_judged()) * assumed_gain() * clamp_p(p_random_) < 1.0)
        on = true;
      // Past min_iterations, a count the budget cannot reach: only the filter can reach the confidence.
      if (have && it >= opt_.min_iterations && uncapped_needed_ > opt_.max_iterations) on = true;
      // A batch (N scores, k examined samples, the setup the first time) must fit in the budget's rest, else it
      // shrinks to fit at the same rate N / k, or the filter stays off.
      if (on) {
        const double left = budget_seconds() - elapsed - setup;
        const double per_kept = c_sample + double(N) / double(k) * c_score;
        if (double(k) * per_kept > left) {
          const int64_t fit = int64_t(std::max(0.0, left / per_kept));
          if (fit < 16) {
            on = false;
          } else {
            N = int(int64_t(N) * fit / k);
            k = int(fit);
          }
        }
      }
    }
  }
  if (on) {
    if (!ranker_) {
      const auto t0 = Clock::now();
      ranker_ = h_.make();
      setup_seconds_ += seconds_since(t0);
      probing_ = marginal_;
    }
    if (!ranker_) { h_.ranked = nullptr; return; }
    rs.set_batch(N, k);
    rs.set_guided(guide, n_);
    if (!marginal_) probing_ = false;  // past the probes: the point weights are paid (and counted) from here
  }
  rs.set_ranker(on ? ranker_.get() : nullptr);
}

}  // namespace nefsac
