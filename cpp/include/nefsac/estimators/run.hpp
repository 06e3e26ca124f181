// The robust loop for one problem with the set-up E and F share: samplers (PROSAC or uniform, wrapped by the
// ranked sampler when a NeFSAC filter is given), the filter control and the filter's statistics.
#pragma once
#include "nefsac/estimators/prepare.hpp"
#include "nefsac/robust/ransac.hpp"

namespace nefsac {

template <class Problem>
void run_robust(Problem& problem, const PairInput& in, const Correspondences& d, const RansacOptions& opt, Rng& rng,
                RankerFactory* filter, double models_per_sample, Result* res) {
  SamplerSet samplers;
  make_samplers(in, d, opt, Problem::kMinimal, filter != nullptr, &samplers);
  FilterControl fc;
  if (filter) {
    fc.ranked = samplers.ranked.get();
    fc.make = [&]() { return filter->make(d, in); };
    // The prior's cost counts as set-up where the run pays for it: F guides its batches once a model is known
    // (kGuideBeyondScarce); E guides only while all-inlier samples are scarce, where the budget, not this cost,
    // decides.
    fc.prior_seconds = Problem::kGuideBeyondScarce ? filter->prior_seconds(d.n) : 0.0;
    fc.setup_seconds = filter->setup_seconds(d.n) + fc.prior_seconds;
    fc.score_seconds_per_sample = filter->score_seconds_per_sample();
    fc.cascade_score_seconds_per_sample = filter->cascade_score_seconds_per_sample();
    fc.cascade = filter->has_cascade();
    fc.prior = filter->has_prior();
  }
  Ransac<Problem> ransac(problem, d, opt, *samplers.sampler, rng, samplers.prosac ? &samplers.prosac_order : nullptr,
                         models_per_sample, std::move(fc));
  ransac.run(res);
  res->stats.sampler_used = samplers.prosac ? 1 : 0;
  if (samplers.ranked) {
    res->stats.samples_scored = samplers.ranked->samples_scored();
    const int64_t evaluated = ransac.ranker() ? ransac.ranker()->samples_evaluated() : 0;
    res->stats.samples_network = evaluated >= 0 ? evaluated : res->stats.samples_scored;
    res->stats.filter_batches = samplers.ranked->batches();
    res->stats.filter_guided_batches = samplers.ranked->guided_batches();
    res->stats.samples_filtered = ransac.samples_filtered();
    res->stats.filter_hits = ransac.filter_hits();
    res->stats.seconds_filter = samplers.ranked->seconds_scoring() + ransac.filter_setup_seconds();
  }
  if (ransac.ranker()) filter->release(ransac.ranker());
}

}  // namespace nefsac
