// PriorNetwork: parity with a naive double-precision forward pass (widths that are and are not a multiple of the
// 4-channel tile, point counts around the 16-point tile), weight checks, thread safety of logits().
#include <cmath>
#include <random>
#include <stdexcept>
#include <thread>
#include <vector>

#include "check.hpp"
#include "random_models.hpp"
#include "nefsac/filter/prior.hpp"

using nefsac::PriorNetwork;
using nefsac::PriorWeights;
using nefsac_test::random_prior;

namespace {

// The network as documented in prior.hpp, in double, one point at a time where it can be.
std::vector<double> naive(const PriorWeights& w, const std::vector<float>& pts, int n) {
  const int C = w.width;
  std::vector<std::vector<double>> x(C, std::vector<double>(n)), h, z(C, std::vector<double>(n));
  for (int c = 0; c < C; ++c)
    for (int i = 0; i < n; ++i) {
      double s = w.in_b[c];
      for (int q = 0; q < 4; ++q) s += double(w.in_w[c * 4 + q]) * pts[i * 4 + q];
      x[c][i] = s;
    }
  for (int b = 0; b < w.blocks; ++b) {
    h = x;
    for (int j = 0; j < 2; ++j) {
      const int l = 2 * b + j;
      for (int c = 0; c < C; ++c)
        for (int i = 0; i < n; ++i) {
          double s = 0;
          for (int k = 0; k < C; ++k) s += double(w.layer_w[(std::size_t(l) * C + c) * C + k]) * h[k][i];
          z[c][i] = s;
        }
      for (int c = 0; c < C; ++c) {
        double mu = 0, var = 0;
        for (int i = 0; i < n; ++i) mu += z[c][i];
        mu /= n;
        for (int i = 0; i < n; ++i) var += (z[c][i] - mu) * (z[c][i] - mu);
        const double sd = std::sqrt(var / n);
        for (int i = 0; i < n; ++i)
          h[c][i] = std::max(0.0, w.scale[l * C + c] * (z[c][i] - mu) / (sd + 1e-3) + w.shift[l * C + c]);
      }
    }
    for (int c = 0; c < C; ++c)
      for (int i = 0; i < n; ++i) x[c][i] += h[c][i];
  }
  std::vector<double> out(n, w.out_b);
  for (int c = 0; c < C; ++c)
    for (int i = 0; i < n; ++i) out[i] += double(w.out_w[c]) * x[c][i];
  return out;
}

}  // namespace

namespace {
// The native logits of n random points (seeded by n) against the naive forward pass: max error and the scale of
// the logits (at least 1).
struct Deviation { double err = 0.0, scale = 1.0; };
Deviation deviation_from_naive(const PriorNetwork& net, int n) {
  std::mt19937 rng{unsigned(n)};
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  std::vector<float> pts(std::size_t(n) * 4);
  for (auto& v : pts) v = u(rng);
  std::vector<float> got(n, -1.f);
  net.logits(pts.data(), n, got.data());
  const std::vector<double> want = naive(net.weights(), pts, n);
  Deviation d;
  for (double v : want) d.scale = std::max(d.scale, std::abs(v));
  for (int i = 0; i < n; ++i) d.err = std::max(d.err, std::abs(got[i] - want[i]));
  return d;
}
}  // namespace

TEST_CASE("prior logits match a naive double forward pass") {
  for (int C : {32, 6, 1}) {
    for (int blocks : {0, 2, 6}) {
      const PriorNetwork net(random_prior(C, blocks, unsigned(C * 10 + blocks)));
      for (int n : {1, 2, 15, 16, 17, 23, 24, 25, 47, 300}) {  // around the 24-point tiles
        const Deviation d = deviation_from_naive(net, n);
        CHECK_MSG(d.err <= 2e-5 * d.scale, "C=%d blocks=%d n=%d: max error %.3g (scale %.3g)", C, blocks, n, d.err,
                  d.scale);
      }
    }
  }
}

TEST_CASE("prior logits on a pair too large for the kept scratch, then a small one") {
  // 3 x 8 x 180,000 floats is over the 4M floats a thread keeps: the large pair's activations are its own.
  const PriorNetwork net(random_prior(8, 2, 3));
  for (int n : {180000, 40}) {
    const Deviation d = deviation_from_naive(net, n);
    CHECK_MSG(d.err <= 1e-4 * d.scale, "n=%d: max error %.3g (scale %.3g)", n, d.err, d.scale);
  }
}

TEST_CASE("prior weights are checked") {
  PriorWeights w = random_prior(8, 2, 1);
  w.layer_w.pop_back();
  bool threw = false;
  try { PriorNetwork bad(w); } catch (const std::invalid_argument&) { threw = true; }
  CHECK(threw);
  w = random_prior(8, 2, 1);
  w.scale[3] = std::nanf("");
  threw = false;
  try { PriorNetwork bad(w); } catch (const std::invalid_argument&) { threw = true; }
  CHECK(threw);
  w = random_prior(8, 2, 1);
  w.width = 0;
  threw = false;
  try { PriorNetwork bad(w); } catch (const std::invalid_argument&) { threw = true; }
  CHECK(threw);
}

TEST_CASE("prior logits are the same from several threads at once") {
  const PriorNetwork net(random_prior(32, 3, 7));
  const int n = 777;
  std::vector<float> pts(std::size_t(n) * 4);
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  for (auto& v : pts) v = u(rng);
  std::vector<float> ref(n);
  net.logits(pts.data(), n, ref.data());
  std::vector<std::vector<float>> outs(4, std::vector<float>(n));
  std::vector<std::thread> ts;
  for (int t = 0; t < 4; ++t) ts.emplace_back([&, t]() { net.logits(pts.data(), n, outs[t].data()); });
  for (auto& t : ts) t.join();
  for (const auto& o : outs) CHECK(o == ref);
}

TEST_MAIN()
