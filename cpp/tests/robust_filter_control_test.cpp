// The adaptive filter's controller driven with a fake ranker: its decisions (warm-up, switch-on, batch sizes,
// deferral, staying off where scores are dear), the time budget, and the examined-sample record behind p_f.
#include <cstdint>
#include <memory>
#include <vector>

#include "check.hpp"
#include "nefsac/robust/filter_control.hpp"
#include "nefsac/robust/options.hpp"
#include "nefsac/robust/sampler.hpp"
#include "nefsac/robust/sprt.hpp"

using namespace nefsac;

namespace {
// Scores a sample by how many of its points are "inliers" (index < n_in): a perfect filter.
struct FakeRanker final : SampleRanker {
  int m, n_in;
  int64_t batches = 0;
  FakeRanker(int m_, int n_in_) : m(m_), n_in(n_in_) {}
  void score(const int* idx, int B, float* out) override {
    for (int b = 0; b < B; ++b) {
      int in = 0;
      for (int i = 0; i < m; ++i) in += idx[b * m + i] < n_in;
      out[b] = float(in);
    }
  }
  void begin_batch(BatchKind) override { ++batches; }
};

struct Rig {
  static constexpr int n = 400, m = 5, n_in = 240;
  RansacOptions opt;
  Sprt sprt{opt.sprt_epsilon, opt.sprt_delta, opt.sprt_time_model, 4.0};
  UniformSampler base{n, m};
  RankedSampler ranked{&base, nullptr, 10000, 500};
  Stats st;
  int made = 0;
  std::vector<uint8_t> mask = std::vector<uint8_t>(n, 0);
  Rng rng{3};
  FilterPolicy policy;

  Rig() {
    for (int i = 0; i < n_in; ++i) mask[size_t(i)] = 1;
    policy.cost_draw = 1e-7;
    policy.cost_solve = 5e-6;
    policy.cost_model = 3e-8;
    policy.cost_point = 1e-8;
  }
  FilterController make(double score_seconds, bool prosac = false) {
    FilterHooks h;
    h.ranked = &ranked;
    h.make = [this]() { ++made; return std::unique_ptr<SampleRanker>(new FakeRanker(m, n_in)); };
    h.costs.setup_seconds = 1e-5;
    h.costs.score_seconds = h.costs.guided_score_seconds = score_seconds;
    return FilterController(policy, std::move(h), opt, sprt, m, n, prosac);
  }
  // One loop step as Ransac::run takes it (no model found unless `have`); false when the budget stops the run.
  bool step(FilterController& c, int64_t it, bool have, int64_t needed) {
    if (!c.before_sample(it, have, needed, st, Clock::now(), Clock::now())) return false;
    const bool filtered = c.filtering();
    int sample[m];
    ranked.next(rng, sample);
    if (filtered) c.record_filtered(sample, have);
    c.count_sample(it, filtered, true, c.model_cost(n), Clock::now(), Clock::now(), 0.0);
    return true;
  }
};
}  // namespace

TEST_CASE("fixed mode filters from the first sample with the options' batch") {
  Rig r;
  r.opt.filter_mode = FilterMode::Fixed;
  r.opt.filter_batch = 1000;
  r.opt.filter_keep = 50;
  FilterController c = r.make(1e-7);
  CHECK(c.enabled() && !c.filtering());
  CHECK(r.step(c, 0, false, r.opt.max_iterations));
  CHECK(r.made == 1 && c.ranker() != nullptr);
  CHECK(r.ranked.samples_scored() == 1000 && r.ranked.batches() == 1);
  for (int64_t it = 1; it < 50; ++it) r.step(c, it, false, r.opt.max_iterations);
  CHECK(r.ranked.batches() == 1 && r.ranked.exhausted());
  CHECK(c.samples_filtered() == 50);
}

TEST_CASE("adaptive: unfiltered warm-up, then a small first batch where scores are cheap") {
  Rig r;
  FilterController c = r.make(1e-7);
  for (int64_t it = 0; it < FilterController::kWarmup; ++it) {
    CHECK(r.step(c, it, false, r.opt.max_iterations));
    CHECK(!c.filtering());
  }
  CHECK(r.made == 0 && r.ranked.samples_scored() == 0);
  CHECK(r.step(c, FilterController::kWarmup, false, r.opt.max_iterations));
  CHECK(r.made == 1);
  // No model yet: k = 64 at rate 40.
  CHECK(r.ranked.samples_scored() == 64 * FilterController::kAdaptiveRate);
  CHECK(c.samples_filtered() == 1);
}

TEST_CASE("adaptive: dear scores keep the filter off, and the ranker is never made") {
  Rig r;
  FilterController c = r.make(1e-3);  // a score costs 200 examined samples
  for (int64_t it = 0; it < 500; ++it) r.step(c, it, false, r.opt.max_iterations);
  CHECK(r.made == 0 && !c.filtering() && r.ranked.samples_scored() == 0);
  CHECK(c.take_ranker() == nullptr);
}

TEST_CASE("adaptive: an early model with a modest count defers the switch-on to min_iterations") {
  Rig r;
  FilterController c = r.make(1e-7);
  const int64_t needed = 200;  // under kDeferCount x min_iterations
  c.new_best(r.mask.data(), 0.6 * 0.6 * 0.6 * 0.6 * 0.6, needed);
  for (int64_t it = 0; it < r.opt.min_iterations; ++it) {
    r.step(c, it, true, needed);
    CHECK(!c.filtering());
  }
  CHECK(r.made == 0);
}

TEST_CASE("adaptive counted budget: a filtered run stops at max_iterations unfiltered samples' cost") {
  Rig r;
  r.opt.max_iterations = 3000;
  r.opt.min_iterations = 0;
  FilterController c = r.make(4e-7);
  int64_t it = 0;
  bool stopped = false;
  for (; it < r.opt.max_iterations; ++it)
    if (!r.step(c, it, false, r.opt.max_iterations)) { stopped = true; break; }
  CHECK(r.made == 1 && r.ranked.samples_scored() > 0);
  CHECK_MSG(stopped && it < r.opt.max_iterations, "stopped %d at %lld", int(stopped), (long long)it);
}

TEST_CASE("the examined record: hits re-judged at each new best, and the filtered termination count") {
  Rig r;
  r.opt.filter_mode = FilterMode::Fixed;
  r.opt.filter_batch = 2000;
  r.opt.filter_keep = 100;
  FilterController c = r.make(1e-7);
  std::vector<uint8_t> none(size_t(Rig::n), 0);
  c.new_best(none.data(), 1e-4, 100000);  // a model none of whose points are the ranker's inliers
  for (int64_t it = 0; it < 100; ++it) r.step(c, it, true, 100000);
  CHECK(c.samples_filtered() == 100 && c.filter_hits() == 0.0);
  const int64_t plain = 100000;
  // No hit: the filtered samples count as random ones (p_f = p_r): the RANSAC count at p_r, ~69,000, capped.
  CHECK(c.needed(100, true, plain) == r.opt.max_iterations);
  // The model whose inliers the ranker favours: the top 100 of 2,000 (~150 all-inlier) all hit, re-judged now.
  const double pr = 0.6 * 0.6 * 0.6 * 0.6 * 0.6;
  c.new_best(r.mask.data(), pr, plain);
  CHECK(c.filter_hits() == 100.0);
  CHECK(c.needed(100, true, plain) == 100);  // p_f ~ 1: the run may stop now
  CHECK(c.needed(100, false, plain) == plain);  // without a model: the plain count
}

TEST_MAIN()
