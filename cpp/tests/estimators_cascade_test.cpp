// The prior cascade of NetworkRankerFactory's rankers: before the point weights are asked for the network scores
// every sample; after, only the prior's top share of a call (by the sum of the points' log weights), with exactly
// the scores the network gives them alone, and the rest rank below every score. Counts and checks.
#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <stdexcept>
#include <vector>

#include "check.hpp"
#include "nefsac/estimators/network_ranker.hpp"
#include "nefsac/robust/data.hpp"
#include "random_models.hpp"

using nefsac::Correspondences;
using nefsac::NetworkRankerFactory;
using nefsac::PairInput;
using nefsac::PriorNetwork;

namespace {

struct Fixture {
  Correspondences d;
  PairInput in;
  std::vector<int> idx;  // B samples of m distinct points
  Fixture(int n, int m, int B, unsigned seed) {
    std::mt19937 g(seed);
    std::uniform_real_distribution<double> u(0.0, 640.0);
    d.n = n;
    for (int i = 0; i < n; ++i) {
      d.x1.push_back(u(g)), d.y1.push_back(0.75 * u(g)), d.x2.push_back(u(g)), d.y2.push_back(0.75 * u(g));
      d.original.push_back(i);
    }
    in.n = n, in.width1 = in.width2 = 640, in.height1 = in.height2 = 480;
    for (int b = 0; b < B; ++b) {
      std::vector<int> s;
      while (int(s.size()) < m) {
        const int v = int(g() % unsigned(n));
        if (std::find(s.begin(), s.end(), v) == s.end()) s.push_back(v);
      }
      idx.insert(idx.end(), s.begin(), s.end());
    }
  }
};

}  // namespace

TEST_CASE("the prior cascade scores the prior's top share with the network's own scores") {
  const int n = 300, m = 7, B = 1000;
  Fixture f(n, m, B, 5);
  auto prior = std::make_shared<const PriorNetwork>(nefsac_test::random_prior(8, 2, 3));
  const auto w = nefsac_test::random_weights(m, 32, 16, 16, 9);
  NetworkRankerFactory plain(w, false, nefsac::FilterPrecision::Float32, prior, 1.0);
  NetworkRankerFactory casc(w, false, nefsac::FilterPrecision::Float32, prior, 0.1);
  CHECK(!plain.has_cascade() && casc.has_cascade());
  CHECK(casc.costs(n).guided_score_seconds < 0.5 * casc.costs(n).score_seconds);
  CHECK(plain.costs(n).guided_score_seconds == plain.costs(n).score_seconds);
  CHECK(casc.costs(n).point_weights && casc.costs(n).weights_seconds > 0.0);
  std::unique_ptr<nefsac::SampleRanker> a = plain.make(f.d, f.in);
  std::vector<float> ref(B);
  a->score(f.idx.data(), B, ref.data());
  CHECK(a->samples_evaluated() == B);
  plain.release(std::move(a));
  std::unique_ptr<nefsac::SampleRanker> r = casc.make(f.d, f.in);
  std::vector<float> s(B);
  r->score(f.idx.data(), B, s.data());  // point weights not asked for yet: the network alone
  CHECK(s == ref && r->samples_evaluated() == B);
  const double* pw = r->point_weights();
  CHECK(pw != nullptr);
  r->score(f.idx.data(), B, s.data());
  const int top = 100;  // ceil(0.1 B)
  CHECK(r->samples_evaluated() == B + top);
  // The prior's sums in float as the ranker adds them, and their top-100 threshold (ties: the earlier sample).
  std::vector<float> sum(B);
  for (int b = 0; b < B; ++b) {
    float v = 0.f;
    for (int i = 0; i < m; ++i) v += float(std::log(pw[f.idx[size_t(b) * m + i]]));
    sum[size_t(b)] = v;
  }
  std::vector<float> sorted = sum;
  std::nth_element(sorted.begin(), sorted.begin() + (top - 1), sorted.end(), std::greater<float>());
  const float thr = sorted[top - 1];
  int scored = 0;
  for (int b = 0; b < B; ++b) {
    if (s[size_t(b)] == std::numeric_limits<float>::lowest()) {
      CHECK(sum[size_t(b)] <= thr);
      continue;
    }
    ++scored;
    CHECK(sum[size_t(b)] >= thr);
    CHECK(s[size_t(b)] == ref[size_t(b)]);  // a sample's score does not depend on its batch
  }
  CHECK(scored == top);
  // Calls of up to kCascadeMin samples: the network scores all of them.
  r->score(f.idx.data(), NetworkRankerFactory::kCascadeMin, s.data());
  CHECK(std::equal(s.begin(), s.begin() + NetworkRankerFactory::kCascadeMin, ref.begin()));
  casc.release(std::move(r));
  // The spare ranker the next call reuses starts its count afresh and forgets the prior's weights.
  std::unique_ptr<nefsac::SampleRanker> again = casc.make(f.d, f.in);
  CHECK(again->samples_evaluated() == 0);
  again->score(f.idx.data(), B, s.data());
  CHECK(s == ref);
  casc.release(std::move(again));
}

TEST_CASE("the cascade share is checked, and without a prior it does not apply") {
  const auto w = nefsac_test::random_weights(5, 16, 16, 16, 2);
  auto prior = std::make_shared<const PriorNetwork>(nefsac_test::random_prior(8, 2, 1));
  for (double bad : {-0.1, 1.5, std::nan("")}) {
    bool threw = false;
    try { NetworkRankerFactory f(w, true, nefsac::FilterPrecision::Float32, prior, bad); } catch (const std::invalid_argument&) { threw = true; }
    CHECK(threw);
  }
  NetworkRankerFactory none(w, true, nefsac::FilterPrecision::Float32, nullptr, 0.1);
  CHECK(!none.has_cascade() && none.cascade() == 1.0);
  NetworkRankerFactory e(w, true, nefsac::FilterPrecision::Float32, prior);  // 0: the problem's default (E: off)
  CHECK(!e.has_cascade() && e.cascade() == NetworkRankerFactory::kDefaultCascadeE);
  NetworkRankerFactory e4(w, true, nefsac::FilterPrecision::Float32, prior, 0.25);
  CHECK(e4.has_cascade() && e4.cascade() == 0.25);
  NetworkRankerFactory f(nefsac_test::random_weights(7, 16, 16, 16, 2), false, nefsac::FilterPrecision::Float32, prior);
  CHECK(f.cascade() == NetworkRankerFactory::kDefaultCascadeF);
}

TEST_MAIN()
