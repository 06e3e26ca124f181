// Unit tests of the robust policy components: RNG, samplers, SPRT, scores, termination. Seeded.
#include <algorithm>
#include <cmath>
#include <set>
#include <thread>
#include <vector>

#include "check.hpp"
#include "nefsac/robust/rng.hpp"
#include "nefsac/robust/sampler.hpp"
#include "nefsac/robust/score.hpp"
#include "nefsac/robust/sprt.hpp"
#include "nefsac/robust/termination.hpp"

using namespace nefsac;

TEST_CASE("rng is deterministic per seed and uniform in range") {
  Rng a(42), b(42), c(43);
  bool differ = false;
  for (int i = 0; i < 1000; ++i) {
    const uint64_t va = a.next(), vb = b.next(), vc = c.next();
    CHECK(va == vb);
    differ |= (va != vc);
  }
  CHECK(differ);
  Rng r(1);
  std::vector<int> hist(7, 0);
  for (int i = 0; i < 70000; ++i) {
    const uint32_t v = r.uniform(7);
    CHECK(v < 7);
    ++hist[v];
  }
  for (int h : hist) CHECK_MSG(std::abs(h - 10000) < 500, "bin %d", h);
  for (int i = 0; i < 1000; ++i) { const double u = r.uniform01(); CHECK(u >= 0.0 && u < 1.0); }
}

TEST_CASE("uniform sampler draws distinct indices covering all points") {
  Rng rng(3);
  UniformSampler s(20, 5);
  std::vector<int> seen(20, 0);
  int idx[5];
  for (int it = 0; it < 2000; ++it) {
    s.next(rng, idx);
    std::set<int> u(idx, idx + 5);
    CHECK(u.size() == 5);
    for (int i : idx) { CHECK(i >= 0 && i < 20); ++seen[i]; }
  }
  for (int v : seen) CHECK(v > 300);
}

TEST_CASE("uniform sampler batches: distinct indices, uniform, seeded, as many draws as asked") {
  // next_batch maps both 32-bit halves of each draw (a network batch's samples): every index in range, distinct
  // within a sample, each point drawn with probability m / n (7 of 13: the rejection threshold is not zero there).
  const int n = 13, m = 7, count = 4000;
  UniformSampler s(n, m);
  Rng r1(11), r2(11);
  std::vector<int> a(size_t(count) * m), b(size_t(count) * m, -1);
  s.next_batch(r1, a.data(), count);
  s.next_batch(r2, b.data(), count);
  CHECK(a == b);  // the seed decides
  std::vector<int> seen(n, 0);
  for (int k = 0; k < count; ++k) {
    std::set<int> u(a.begin() + size_t(k) * m, a.begin() + size_t(k + 1) * m);
    CHECK(u.size() == size_t(m));
    for (int i : u) { CHECK(i >= 0 && i < n); ++seen[size_t(i)]; }
  }
  const double expect = double(count) * m / n;  // 2154; binomial sd ~ 31
  for (int v : seen) CHECK_MSG(std::abs(v - expect) < 160, "count %d", v);
}

TEST_CASE("PROSAC starts from the best points and grows to all") {
  const int N = 200, m = 5;
  std::vector<int> order(N);
  for (int i = 0; i < N; ++i) order[i] = N - 1 - i;  // storage index N-1 is the best
  ProsacSampler s(order, m, 200000);
  Rng rng(5);
  int idx[m];
  s.next(rng, idx);
  for (int i : idx) CHECK(i >= N - m);  // the first sample is the top m
  int max_rank_early = 0;
  for (int it = 0; it < 50; ++it) {
    s.next(rng, idx);
    for (int i : idx) max_rank_early = std::max(max_rank_early, N - 1 - i);
  }
  CHECK_MSG(max_rank_early < 60, "early samples reach rank %d", max_rank_early);
  for (int it = 0; it < 300000; ++it) s.next(rng, idx);
  CHECK(s.current_n() == N);
  // Eventually uniform over all: low-quality points appear.
  int low = 0;
  for (int it = 0; it < 1000; ++it) { s.next(rng, idx); for (int i : idx) low += (i < N / 2); }
  CHECK(low > 1500);
}

namespace {
struct SumRanker : SampleRanker {
  int m;
  explicit SumRanker(int m_) : m(m_) {}
  void score(const int* idx, int B, float* out) override {
    for (int b = 0; b < B; ++b) { float s = 0; for (int i = 0; i < m; ++i) s += idx[b * m + i]; out[b] = -s; }
  }
};
}  // namespace

TEST_CASE("ranked sampler hands out the best k of each batch in order; no ranker is a pass-through") {
  UniformSampler base(100, 5);
  SumRanker rk(5);
  RankedSampler rs(&base, &rk, 1000, 50);
  Rng rng(9);
  int idx[5];
  float prev = 1e30f;
  for (int it = 0; it < 50; ++it) {
    rs.next(rng, idx);
    float s = 0; for (int i : idx) s += i;
    CHECK(-s <= prev);
    prev = -s;
  }
  CHECK(rs.samples_scored() == 1000);
  CHECK(rs.batches() == 1);
  rs.next(rng, idx);
  CHECK(rs.batches() == 2);
  // The best of 1000 random samples has a small index sum.
  CHECK(prev > -170.0f);  // mean sum of a random sample is 247.5
  UniformSampler b1(100, 5), b2(100, 5);
  RankedSampler pass(&b1, nullptr, 1000, 50);
  Rng r1(11), r2(11);
  int a[5], b[5];
  for (int it = 0; it < 100; ++it) {
    pass.next(r1, a); b2.next(r2, b);
    for (int i = 0; i < 5; ++i) CHECK(a[i] == b[i]);
  }
}

namespace {
// Scores a sample by how many of its points are "inliers" (index < n_in), with a little deterministic jitter.
struct InlierCountRanker : SampleRanker {
  int m, n_in;
  InlierCountRanker(int m_, int n_in_) : m(m_), n_in(n_in_) {}
  void score(const int* idx, int B, float* out) override {
    for (int b = 0; b < B; ++b) {
      int c = 0;
      for (int i = 0; i < m; ++i) c += idx[b * m + i] < n_in;
      out[b] = float(c) + 1e-3f * float((idx[b * m] * 7919) % 101);
    }
  }
};
int all_inlier(const int* s, int m, int n_in) { for (int i = 0; i < m; ++i) if (s[i] >= n_in) return 0; return 1; }
}  // namespace

TEST_CASE("guided batches draw from the votes: more all-inlier samples, base samples still examined") {
  const int n = 1000, n_in = 100, m = 5, N = 4000, k = 200;  // inlier ratio 0.1
  UniformSampler base(n, m);
  InlierCountRanker rk(m, n_in);
  RankedSampler rs(&base, &rk, N, k);
  rs.set_guided(true, n);
  Rng rng(5);
  int idx[m];
  // Batch 1 is the base sampler's (nothing voted yet); batches 2-4 are guided.
  for (int it = 0; it < k; ++it) rs.next(rng, idx);
  CHECK(rs.batches() == 1 && rs.guided_batches() == 0);
  int distinct_ok = 1, hits = 0, base_like = 0;
  for (int it = 0; it < 3 * k; ++it) {
    rs.next(rng, idx);
    hits += all_inlier(idx, m, n_in);
    std::set<int> u(idx, idx + m);
    distinct_ok &= int(u.size()) == m;
    for (int i : idx) distinct_ok &= (i >= 0 && i < n);
  }
  CHECK(distinct_ok);
  CHECK(rs.batches() == 4 && rs.guided_batches() == 3);
  // Unguided, the top 200 of 4000 uniform samples hold ~0.4 all-inlier samples a batch (4000 * 1e-5 = 0.04 drawn,
  // plus the ranking): the votes concentrate the guided half on the inliers.
  CHECK(hits >= 30);
  // The same with guidance off: the base sampler only.
  UniformSampler base2(n, m);
  RankedSampler off(&base2, &rk, N, k);
  off.set_guided(false, n);
  Rng rng2(5);
  int hits_off = 0;
  for (int it = 0; it < 4 * k; ++it) { off.next(rng2, idx); if (it >= k) hits_off += all_inlier(idx, m, n_in); }
  CHECK(off.guided_batches() == 0);
  CHECK(hits_off < 5);
  // Alternation: with guidance, every other examined sample is a base one (a base sample's points are uniform:
  // some of the examined samples hold outliers even though guided ones rarely do).
  for (int it = 0; it < k; ++it) { rs.next(rng, idx); base_like += 1 - all_inlier(idx, m, n_in); }
  CHECK(base_like >= k / 4);
}

namespace {
// Draws `count` samples from a fresh RankedSampler (batch N, keep k, guided on) over n points.
std::vector<int> ranked_draws(int n, int m, int N, int k, int count, uint64_t seed) {
  UniformSampler base(n, m);
  InlierCountRanker rk(m, n / 5);
  RankedSampler rs(&base, &rk, N, k);
  rs.set_guided(true, n);
  Rng rng(seed);
  std::vector<int> out(size_t(count) * m);
  for (int it = 0; it < count; ++it) rs.next(rng, &out[size_t(it) * m]);
  return out;
}
}  // namespace

TEST_CASE("ranked samplers reuse the thread's batch buffers without carrying anything over") {
  // A RankedSampler takes the thread's spare batch buffers and hands its own back at destruction: a sampler's
  // draws must not depend on the samplers before it (other sample sizes, larger and smaller batches).
  const std::vector<int> a = ranked_draws(300, 7, 500, 40, 400, 3);
  const std::vector<int> b = ranked_draws(900, 5, 4000, 100, 300, 4);  // larger batch, smaller m
  const std::vector<int> f = ranked_draws(900, 7, 4000, 100, 300, 4);  // the same batch, larger m
  const std::vector<int> c = ranked_draws(300, 7, 500, 40, 400, 3);
  const std::vector<int> d = ranked_draws(50, 9, 100, 10, 200, 5);     // smaller batch, larger m
  const std::vector<int> e = ranked_draws(300, 7, 500, 40, 400, 3);
  CHECK(a == c);
  CHECK(a == e);
  CHECK(a != b);
  CHECK(b == ranked_draws(900, 5, 4000, 100, 300, 4));
  CHECK(d == ranked_draws(50, 9, 100, 10, 200, 5));
  CHECK(f == ranked_draws(900, 7, 4000, 100, 300, 4));
  for (size_t i = 0; i < d.size(); ++i) CHECK(d[i] >= 0 && d[i] < 50);
}

TEST_CASE("uniform batches follow the documented mapping for every sample size") {
  // next_batch: each 64-bit draw gives two 32-bit variates (high half first), each mapped by Lemire's
  // multiply-shift with rejection below 2^32 mod n; a duplicate within the sample is redrawn. m = 5 and 7 run
  // compile-time-sized code, other m the generic loop: all must match this reference.
  for (int m : {2, 5, 6, 7, 8}) {
    const int n = 37, count = 300;
    UniformSampler s(n, m);
    Rng r1(21), r2(21);
    std::vector<int> got(size_t(count) * m);
    s.next_batch(r1, got.data(), count);
    std::vector<int> ref(size_t(count) * m);
    const uint32_t t = uint32_t(-uint32_t(n)) % uint32_t(n);
    uint64_t word = 0;
    bool half = false;
    for (int b = 0; b < count; ++b)
      for (int i = 0; i < m; ++i)
        for (;;) {
          uint32_t x;
          if (half) { x = uint32_t(word); half = false; }
          else { word = r2.next(); x = uint32_t(word >> 32); half = true; }
          const uint64_t mm = uint64_t(x) * uint32_t(n);
          if (uint32_t(mm) < t) continue;
          const int c = int(mm >> 32);
          if (std::find(ref.begin() + size_t(b) * m, ref.begin() + size_t(b) * m + i, c) !=
              ref.begin() + size_t(b) * m + i)
            continue;
          ref[size_t(b) * m + i] = c;
          break;
        }
    CHECK_MSG(got == ref, "m = %d", m);
    CHECK(r1.next() == r2.next());  // and the generator advanced by as many draws
  }
}

TEST_CASE("SPRT design and adaptation") {
  Sprt s(0.5, 0.05, 200, 4);
  CHECK(s.A() > 1.0);
  CHECK(s.log_fit() < 0.0);
  CHECK(s.log_miss() > 0.0);
  const double a0 = s.A();
  s.update_epsilon(0.8);
  CHECK(s.epsilon() == 0.8);
  CHECK(s.A() != a0);
  for (int i = 0; i < 19; ++i) s.update_delta(20, 100);
  CHECK(std::abs(s.delta() - (0.05 + 19 * 0.2) / 20) < 0.02);  // the initial delta counts as one observation
  CHECK(s.acceptance_probability() > 0.0 && s.acceptance_probability() < 1.0);
  // A good model (80% fits) survives long streams, a bad one (5%) is rejected quickly.
  Sprt t(0.5, 0.05, 200, 4);
  Rng rng(1);
  double llr = 0; int rejected_at = -1;
  for (int i = 0; i < 1000; ++i) { llr += (rng.uniform01() < 0.05) ? t.log_fit() : t.log_miss(); if (llr > t.log_threshold()) { rejected_at = i; break; } }
  CHECK(rejected_at >= 0 && rejected_at < 50);
  llr = 0; bool good_rejected = false;
  for (int i = 0; i < 1000; ++i) { llr += (rng.uniform01() < 0.8) ? t.log_fit() : t.log_miss(); good_rejected |= llr > t.log_threshold(); }
  CHECK(!good_rejected);
}

TEST_CASE("MSAC and MAGSAC++ costs and weights") {
  Scorer msac(ScoreKind::Msac, 2.0);
  CHECK_NEAR(msac.cost(0.0), 0.0, 1e-12);
  CHECK_NEAR(msac.cost(2.0), 0.5, 1e-12);
  CHECK_NEAR(msac.cost(4.0), 1.0, 1e-12);
  CHECK_NEAR(msac.cost(100.0), 1.0, 1e-12);
  CHECK_NEAR(msac.weight(1.0), 1.0, 1e-12);
  CHECK_NEAR(msac.weight(5.0), 0.0, 1e-12);
  Scorer mg(ScoreKind::MagsacPP, 2.0);
  CHECK_NEAR(mg.cost(0.0), 0.0, 1e-9);
  CHECK_NEAR(mg.weight(0.0), 1.0, 1e-9);
  double prev_c = -1, prev_w = 2;
  for (int i = 0; i <= 100; ++i) {
    const double r2 = 4.0 * i / 100.0 * 0.999;
    const double c = mg.cost(r2), w = mg.weight(r2);
    CHECK(c >= prev_c - 1e-12);
    CHECK(w <= prev_w + 1e-12);
    CHECK(c >= 0.0 && c <= 1.0);
    prev_c = c; prev_w = w;
  }
  CHECK(mg.cost(3.99) > 0.95);
  CHECK(mg.weight(3.99) < 0.05);
  CHECK_NEAR(mg.cost(4.5), 1.0, 1e-12);
  // Scale-free: the cost depends on r / threshold only.
  Scorer mg2(ScoreKind::MagsacPP, 1.0);
  CHECK_NEAR(mg.cost(1.0), mg2.cost(0.25), 1e-6);
  // The tables are shared by every scorer (built once): copies, reassignments and scorers made on other
  // threads at once read the same values.
  Scorer copy = msac;
  copy = mg;
  std::vector<double> ref;
  for (int i = 0; i <= 64; ++i) ref.push_back(mg.cost(4.0 * i / 64.0) + mg.weight(4.0 * i / 64.0));
  for (int i = 0; i <= 64; ++i) CHECK(copy.cost(4.0 * i / 64.0) + copy.weight(4.0 * i / 64.0) == ref[size_t(i)]);
  std::vector<std::vector<double>> got(4);
  std::vector<std::thread> th;
  for (int k = 0; k < 4; ++k)
    th.emplace_back([&got, k] {
      const Scorer s(ScoreKind::MagsacPP, 2.0);
      for (int i = 0; i <= 64; ++i) got[size_t(k)].push_back(s.cost(4.0 * i / 64.0) + s.weight(4.0 * i / 64.0));
    });
  for (auto& t : th) t.join();
  for (const auto& g : got) CHECK(g == ref);
}

TEST_CASE("termination counts") {
  // log(0.01) / log(1 - 0.5^5) = 145.05
  CHECK(ransac_needed(0.5, 5, 0.99) == 146);
  CHECK(ransac_needed(1.0, 5, 0.99) == 1);
  CHECK(ransac_needed(0.0, 5, 0.99) > 1000000000LL);
  CHECK(ransac_needed(0.5, 5, 0.99, 0.5) > ransac_needed(0.5, 5, 0.99));
  // PROSAC: inliers concentrated among the best-quality points stop much earlier than RANSAC on all.
  std::vector<uint8_t> mask(1000, 0);
  for (int i = 0; i < 100; ++i) mask[i] = 1;
  for (int i = 100; i < 1000; i += 10) mask[i] = 1;
  const int64_t k_all = ransac_needed(190.0 / 1000, 5, 0.999);
  const int64_t k_prosac = prosac_needed(mask, 5, 0.999, 0.01);
  CHECK(k_prosac < k_all / 100);
  // Non-randomness: a tiny top set does not count on its own when beta is large.
  std::vector<uint8_t> few(1000, 0);
  for (int i = 0; i < 8; ++i) few[i] = 1;
  CHECK(prosac_needed(few, 5, 0.999, 0.5) > 1000000);
  CHECK(prosac_needed(few, 5, 0.999, 0.01) < 100);
}

TEST_CASE("exact termination counts") {
  // C(6, 5) / C(10, 5) = 6 / 252; log(0.01) / log(1 - 6/252) = 191.1
  CHECK(std::abs(all_inlier_probability(6, 10, 5) - 6.0 / 252.0) < 1e-15);
  CHECK(ransac_needed_exact(6, 10, 5, 0.99) == 192);
  CHECK(all_inlier_probability(4, 10, 5) == 0.0);
  CHECK(ransac_needed_exact(4, 10, 5, 0.99) > 1000000000LL);
  CHECK(ransac_needed_exact(10, 10, 5, 0.99) == 1);
  // Without replacement the count exceeds eps^m's, most for few inliers; they meet as n grows.
  CHECK(ransac_needed_exact(12, 300, 5, 0.999) > 2 * ransac_needed(12.0 / 300, 5, 0.999));
  const double big = double(ransac_needed_exact(100000, 200000, 5, 0.999));
  CHECK(std::abs(big / double(ransac_needed(0.5, 5, 0.999)) - 1.0) < 1e-3);
}

TEST_MAIN()
