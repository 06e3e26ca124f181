// The robust loop for one problem with the set-up E and F share: samplers (PROSAC or uniform, wrapped by the
// ranked sampler when a sample filter is given), the filter's hooks and its statistics.
#pragma once
#include "nefsac/estimators/prepare.hpp"
#include "nefsac/robust/ransac.hpp"

namespace nefsac {

template <class Problem>
void run_robust(Problem& problem, const PairInput& in, const Correspondences& d, const RansacOptions& opt, Rng& rng,
                RankerFactory* filter, double models_per_sample, Result* res) {
  SamplerSet samplers;
  make_samplers(in, d, opt, Problem::kMinimal, filter != nullptr, &samplers);
  FilterHooks fh;
  if (filter) {
    fh.ranked = samplers.ranked.get();
    fh.make = [&]() { return filter->make(d, in); };
    fh.costs = filter->costs(d.n);
  }
  Ransac<Problem> ransac(problem, d, opt, *samplers.sampler, rng, samplers.prosac ? &samplers.prosac_order : nullptr,
                         models_per_sample, std::move(fh));
  ransac.run(res);
  res->stats.sampler_used = samplers.prosac ? 1 : 0;
  if (samplers.ranked) {
    res->stats.samples_scored = samplers.ranked->samples_scored();
    const SampleRanker* ranker = ransac.filter().ranker();
    const int64_t evaluated = ranker ? ranker->samples_evaluated() : 0;
    res->stats.samples_evaluated = evaluated >= 0 ? evaluated : res->stats.samples_scored;
    res->stats.filter_batches = samplers.ranked->batches();
    res->stats.filter_guided_batches = samplers.ranked->guided_batches();
    res->stats.samples_filtered = ransac.filter().samples_filtered();
    res->stats.filter_hits = ransac.filter().filter_hits();
    res->stats.seconds_filter = samplers.ranked->seconds_scoring() + ransac.filter().setup_seconds();
  }
  if (filter) filter->release(ransac.take_ranker());
}

}  // namespace nefsac
