// Batch estimators on several threads: bit-identical results on 1, 2 and 8 threads (E and F, many pairs generated
// here), equal to the single-call API, plus a fuzz-ish stress of hostile but finite inputs (coincident,
// collinear, duplicated, tiny, huge, zero motion, minimal n). Built by scripts/sanitize with
// -DNEFSAC_SANITIZE=thread (data races in run_batch or in shared state) and address,undefined.
#include <algorithm>
#include <cmath>
#include <numeric>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <thread>
#include <vector>

#include "check.hpp"
#include "nefsac/estimators/estimators.hpp"
#include "nefsac/estimators/prepare.hpp"

using namespace nefsac;

namespace {

struct PairData {
  std::vector<double> x1, x2, q;  // (n, 2) row-major pixels, (n) quality
  Mat3 K1 = Mat3::Identity(), K2 = Mat3::Identity();
  int n = 0;
};

Mat3 rotation(double ax, double ay, double az) {
  return (Eigen::AngleAxisd(az, Vec3::UnitZ()) * Eigen::AngleAxisd(ay, Vec3::UnitY()) *
          Eigen::AngleAxisd(ax, Vec3::UnitX()))
      .toRotationMatrix();
}

// A random scene seen by two cameras: inliers (with pixel noise) and uniform outliers; `kind` picks degeneracies:
// 0 generic, 1 planar, 2 zero motion, 3 all points coincident, 4 collinear, 5 duplicated points.
PairData make_pair(uint32_t seed, int n, double inlier_ratio, int kind) {
  std::mt19937_64 g(seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  std::normal_distribution<double> N(0.0, 0.5);
  PairData p;
  p.n = n;
  const double f = 500.0 + 400.0 * U(g);
  p.K1 << f, 0, 320, 0, f, 240, 0, 0, 1;
  p.K2 = p.K1;
  const Mat3 R = rotation(0.2 * (U(g) - 0.5), 0.3 * (U(g) - 0.5), 0.1 * (U(g) - 0.5));
  Vec3 t(U(g) - 0.5, 0.2 * (U(g) - 0.5), U(g) - 0.5);
  t = t.normalized() * (kind == 2 ? 0.0 : 0.5);
  const int n_in = int(std::lround(n * inlier_ratio));
  const Vec3 anchor(U(g) - 0.5, U(g) - 0.5, 5.0);
  const Vec3 dir(U(g) - 0.5, U(g) - 0.5, U(g) - 0.5);
  for (int i = 0; i < n; ++i) {
    double u1, v1, u2, v2;
    if (i < n_in) {
      Vec3 X;
      if (kind == 1) X = Vec3(4 * (U(g) - 0.5), 3 * (U(g) - 0.5), 0.0);
      else if (kind == 3) X = anchor;
      else if (kind == 4) X = anchor + 3.0 * (U(g) - 0.5) * dir;
      else X = Vec3(4 * (U(g) - 0.5), 3 * (U(g) - 0.5), 3.0 + 8.0 * U(g));
      if (kind == 1) X.z() = 6.0 + 0.3 * X.x();
      const Vec3 a = p.K1 * X, b = p.K2 * (R * X + t);
      const double noise = kind == 3 ? 0.0 : 1.0;
      u1 = a.x() / a.z() + noise * N(g); v1 = a.y() / a.z() + noise * N(g);
      u2 = b.x() / b.z() + noise * N(g); v2 = b.y() / b.z() + noise * N(g);
    } else {
      u1 = 640 * U(g); v1 = 480 * U(g); u2 = 640 * U(g); v2 = 480 * U(g);
    }
    if (kind == 5 && i > 0 && i % 3 == 0) {  // duplicates of the previous correspondence
      u1 = p.x1[2 * (i - 1)]; v1 = p.x1[2 * (i - 1) + 1]; u2 = p.x2[2 * (i - 1)]; v2 = p.x2[2 * (i - 1) + 1];
    }
    p.x1.push_back(u1); p.x1.push_back(v1);
    p.x2.push_back(u2); p.x2.push_back(v2);
    p.q.push_back(i < n_in ? 0.5 + 0.5 * U(g) : 0.7 * U(g));
  }
  return p;
}

PairInput input_of(const PairData& p, bool quality) {
  PairInput in;
  in.x1 = p.x1.data(); in.x2 = p.x2.data(); in.n = p.n;
  in.quality = quality ? p.q.data() : nullptr;
  in.K1 = p.K1; in.K2 = p.K2;
  in.width1 = in.width2 = 640; in.height1 = in.height2 = 480;
  return in;
}

bool same_bits(const Mat3& a, const Mat3& b) { return std::memcmp(a.data(), b.data(), sizeof(double) * 9) == 0; }
bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof(double)) == 0; }

// Everything but the timings.
bool identical(const Result& a, const Result& b) {
  const Stats &s = a.stats, &u = b.stats;
  return a.success == b.success && a.reason == b.reason && same_bits(a.model, b.model) && same_bits(a.F, b.F) &&
         same_bits(a.pose.R, b.pose.R) && std::memcmp(a.pose.t.data(), b.pose.t.data(), 3 * sizeof(double)) == 0 &&
         a.inliers == b.inliers && a.num_inliers == b.num_inliers && same_bits(a.cost, b.cost) &&
         s.iterations == u.iterations && s.models_evaluated == u.models_evaluated &&
         s.samples_rejected == u.samples_rejected && s.models_rejected == u.models_rejected &&
         s.sprt_rejections == u.sprt_rejections && s.lo_runs == u.lo_runs &&
         s.degenerate_samples == u.degenerate_samples && same_bits(s.inlier_ratio, u.inlier_ratio) &&
         s.sampler_used == u.sampler_used;
}

RansacOptions small_options() {
  RansacOptions o;
  o.max_iterations = 300;
  o.min_iterations = 10;
  return o;
}

std::vector<PairData> many_pairs(int count) {
  std::vector<PairData> pairs;
  for (int i = 0; i < count; ++i) {
    const int kind = i % 11 < 6 ? 0 : (i % 11) - 5;  // mostly generic, every degeneracy represented
    pairs.push_back(make_pair(1000u + uint32_t(i), 60 + (i * 37) % 140, 0.35 + 0.06 * (i % 10), kind));
  }
  return pairs;
}

}  // namespace

TEST_CASE("essential batch: bit-identical on 1, 2 and 8 threads and equal to single calls") {
  const auto pairs = many_pairs(66);
  std::vector<PairInput> ins;
  for (size_t i = 0; i < pairs.size(); ++i) ins.push_back(input_of(pairs[i], i % 2 == 0));
  const RansacOptions o = small_options();
  const auto r1 = estimate_essential_batch(ins, o, 1);
  const auto r2 = estimate_essential_batch(ins, o, 2);
  const auto r8 = estimate_essential_batch(ins, o, 8);
  CHECK(r1.size() == ins.size() && r2.size() == ins.size() && r8.size() == ins.size());
  int successes = 0, differing = 0;
  for (size_t i = 0; i < ins.size(); ++i) {
    differing += !(identical(r1[i], r2[i]) && identical(r1[i], r8[i]));
    successes += r1[i].success;
    if (i % 5 == 0) CHECK_MSG(identical(r1[i], estimate_essential(ins[i], o)), "pair %zu: batch != single call", i);
  }
  CHECK_MSG(differing == 0, "%d of %zu pairs differ between thread counts", differing, ins.size());
  CHECK_MSG(successes >= 30, "only %d successes", successes);
}

TEST_CASE("fundamental batch: bit-identical on 1, 2 and 8 threads and equal to single calls") {
  const auto pairs = many_pairs(66);
  std::vector<PairInput> ins;
  for (size_t i = 0; i < pairs.size(); ++i) ins.push_back(input_of(pairs[i], i % 3 != 0));
  RansacOptions o = small_options();
  o.score = ScoreKind::MagsacPP;
  const auto r1 = estimate_fundamental_batch(ins, o, 1);
  const auto r2 = estimate_fundamental_batch(ins, o, 2);
  const auto r8 = estimate_fundamental_batch(ins, o, 8);
  int successes = 0, differing = 0;
  for (size_t i = 0; i < ins.size(); ++i) {
    differing += !(identical(r1[i], r2[i]) && identical(r1[i], r8[i]));
    successes += r1[i].success;
    if (i % 5 == 0) CHECK_MSG(identical(r1[i], estimate_fundamental(ins[i], o)), "pair %zu: batch != single", i);
  }
  CHECK_MSG(differing == 0, "%d of %zu pairs differ between thread counts", differing, ins.size());
  CHECK_MSG(successes >= 30, "only %d successes", successes);
}

TEST_CASE("batches from several threads at once (shared options, shared inputs)") {
  const auto pairs = many_pairs(24);
  std::vector<PairInput> ins;
  for (const auto& p : pairs) ins.push_back(input_of(p, true));
  const RansacOptions o = small_options();
  const auto ref_e = estimate_essential_batch(ins, o, 1);
  const auto ref_f = estimate_fundamental_batch(ins, o, 1);
  std::vector<std::vector<Result>> out(4);
  std::vector<std::thread> callers;
  for (int t = 0; t < 4; ++t)
    callers.emplace_back([&, t] {
      out[t] = t % 2 ? estimate_fundamental_batch(ins, o, 2) : estimate_essential_batch(ins, o, 3);
    });
  for (auto& th : callers) th.join();
  for (int t = 0; t < 4; ++t) {
    const auto& ref = t % 2 ? ref_f : ref_e;
    int differing = 0;
    for (size_t i = 0; i < ins.size(); ++i) differing += !identical(out[t][i], ref[i]);
    CHECK_MSG(differing == 0, "caller %d: %d pairs differ", t, differing);
  }
}

TEST_CASE("PROSAC order: decreasing quality, ties by the caller's index, NaN last, -0 ties +0") {
  // prosac_order_by_quality (a radix sort) against the comparison sort it replaced, on qualities with many ties,
  // NaNs, infinities, signed zeros and subnormals, in a random storage order.
  std::mt19937 gen(7);
  const double special[] = {0.0, -0.0, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity(),
                            -std::numeric_limits<double>::infinity(), 4.9e-324, -4.9e-324, 1e308, -1e308};
  for (int n : {0, 1, 2, 7, 100, 1000, 3000}) {
    std::vector<double> q(static_cast<size_t>(n));
    for (int j = 0; j < n; ++j) {
      const int r = int(gen() % 10);
      q[size_t(j)] = r < 3 ? special[gen() % 9] : r < 6 ? double(int(gen() % 5) - 2) * 0.25
                                                        : std::ldexp(double(gen()) - 2147483648.0, int(gen() % 40) - 20);
    }
    std::vector<int> original(static_cast<size_t>(n));
    std::iota(original.begin(), original.end(), 0);
    std::shuffle(original.begin(), original.end(), gen);
    struct Key { double q; int orig, i; };
    std::vector<Key> keys(static_cast<size_t>(n));
    for (int i = 0; i < n; ++i) {
      const double qi = q[size_t(original[size_t(i)])];
      keys[size_t(i)] = {qi == qi ? qi : -std::numeric_limits<double>::infinity(), original[size_t(i)], i};
    }
    std::sort(keys.begin(), keys.end(),
              [](const Key& a, const Key& b) { return a.q > b.q || (a.q == b.q && a.orig < b.orig); });
    std::vector<int> ref(static_cast<size_t>(n)), got;
    for (int i = 0; i < n; ++i) ref[size_t(i)] = keys[size_t(i)].i;
    prosac_order_by_quality(q.data(), original, &got);
    CHECK_MSG(got == ref, "n = %d", n);
  }
}

TEST_CASE("empty batch, zero threads (all cores), more threads than pairs") {
  const RansacOptions o = small_options();
  CHECK(estimate_essential_batch({}, o, 8).empty());
  CHECK(estimate_fundamental_batch({}, o, 0).empty());
  const PairData p = make_pair(7, 80, 0.7, 0);
  const std::vector<PairInput> one = {input_of(p, false)};
  const auto a = estimate_essential_batch(one, o, 0), b = estimate_essential_batch(one, o, 64);
  CHECK(a.size() == 1 && b.size() == 1 && identical(a[0], b[0]));
}

// Fuzz-ish stress: hostile finite inputs straight into the C++ API (which trusts its caller for NaN / shapes,
// the Python layer validates those). Every call must return a well-formed result; sanitizers watch the rest.
TEST_CASE("stress: hostile finite inputs give well-formed results") {
  std::mt19937_64 g(99);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  const double scales[] = {1e-300, 1e-9, 1.0, 1e3, 1e9, 1e150};
  int calls = 0;
  for (int it = 0; it < 240; ++it) {
    const int kind = it % 6;
    const int n = std::max(5, int(5 + (it * 13) % 60));
    PairData p = make_pair(5000u + uint32_t(it), n, U(g), kind);
    const double s = scales[(it / 6) % 6];
    for (auto& v : p.x1) v *= s;
    for (auto& v : p.x2) v *= (it % 4 == 0) ? s : 1.0;
    if (it % 7 == 3) for (int i = 0; i < n; ++i) { p.x2[2 * i] = p.x1[2 * i]; p.x2[2 * i + 1] = p.x1[2 * i + 1]; }
    if (it % 9 == 4) std::fill(p.q.begin(), p.q.end(), 0.0);  // all ties
    if (it % 11 == 5) p.K1(0, 0) = p.K1(1, 1) = 1e-6;         // nearly singular (still invertible)
    RansacOptions o;
    o.max_iterations = 1 + (it * 7) % 60;
    o.min_iterations = 0;
    o.threshold = (it % 5 == 0) ? 1e-6 : (it % 5 == 1 ? 1e6 : 1.0);
    o.score = it % 2 ? ScoreKind::MagsacPP : ScoreKind::Msac;
    o.local_optimization = LocalOptKind(it % 3);
    o.sprt = it % 4 != 1;
    o.lo_sample_size = (it % 8 == 2) ? 5 : 0;
    o.sampler = it % 3 ? SamplerKind::Prosac : SamplerKind::Uniform;
    o.refine_noise_sigmas = (it % 6 == 2) ? 0.0 : (it % 6 == 3 ? 1e5 : 2.5);
    CHECK(o.check().empty());
    for (int problem = 0; problem < 2; ++problem) {
      const PairInput in = input_of(p, it % 2 == 0);
      const Result r = problem == 0 ? estimate_essential(in, o) : estimate_fundamental(in, o);
      ++calls;
      // (TooFewPoints, F with n < 7 here, returns before the data are read: its mask may be empty.)
      if (r.reason == Reason::TooFewPoints) CHECK(!r.success && (r.inliers.empty() || int(r.inliers.size()) == n));
      else CHECK_MSG(int(r.inliers.size()) == n, "it %d: mask size %zu != %d", it, r.inliers.size(), n);
      int count = 0;
      for (uint8_t b : r.inliers) count += b != 0;
      CHECK_MSG(count == r.num_inliers, "it %d: num_inliers %d != mask %d", it, r.num_inliers, count);
      if (r.success) CHECK_MSG(r.F.allFinite() && r.model.allFinite() && std::isfinite(r.cost), "it %d", it);
      CHECK(r.stats.iterations <= o.max_iterations);
      // The end stage's threshold: within [threshold / 4, threshold] for MSAC, the threshold otherwise.
      if (r.success) {
        const double t_end = r.stats.refine_threshold, t = o.threshold;
        if (o.score == ScoreKind::Msac && o.refine_noise_sigmas > 0.0)
          CHECK_MSG(t_end >= 0.25 * t && t_end <= t, "it %d: refine_threshold %g of %g", it, t_end, t);
        else
          CHECK_MSG(t_end == t, "it %d: refine_threshold %g != %g", it, t_end, t);
      }
    }
  }
  CHECK(calls == 480);
  {
    RansacOptions o;
    o.refine_noise_sigmas = -1.0;
    CHECK(!o.check().empty());
    o.refine_noise_sigmas = std::numeric_limits<double>::quiet_NaN();
    CHECK(!o.check().empty());
    o.refine_noise_sigmas = 0.0;
    CHECK(o.check().empty());
  }
  // Fewer points than a minimal sample.
  const PairData p = make_pair(3, 6, 1.0, 0);
  PairInput in = input_of(p, false);
  in.n = 4;
  CHECK(estimate_essential(in, RansacOptions()).reason == Reason::TooFewPoints);
  in.n = 6;
  CHECK(estimate_fundamental(in, RansacOptions()).reason == Reason::TooFewPoints);
  in.n = 0;
  CHECK(estimate_essential(in, RansacOptions()).reason == Reason::TooFewPoints);
}

TEST_MAIN()
