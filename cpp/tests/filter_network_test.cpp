// NetworkScorer: parity with a naive double-precision forward pass, cached == direct, invariances, errors.
#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include "check.hpp"
#include "random_models.hpp"
#include "nefsac/filter/network.hpp"

using nefsac::NetworkScorer;
using nefsac::NetworkPrecision;
using nefsac::NetworkWeights;
using nefsac_test::random_weights;

namespace {

double lrelu(double x) { return x > 0 ? x : 0.01 * x; }

// Straightforward forward pass of the original network (double precision) for one sample.
void naive_forward(const NetworkWeights& w, const float* x, double* log_score, double* branches) {
  const int m = w.sample_size, w1 = w.width1, w2 = w.width2, wh = w.width_head;
  auto lin = [](const std::vector<float>& W, const std::vector<float>& b, const std::vector<double>& in, int out) {
    std::vector<double> y(out);
    const int n_in = int(in.size());
    for (int j = 0; j < out; ++j) {
      double s = b[j];
      for (int k = 0; k < n_in; ++k) s += double(W[std::size_t(j) * n_in + k]) * in[k];
      y[j] = s;
    }
    return y;
  };
  std::vector<double> z(w2, -1e300);
  auto mlp1 = [&](std::vector<double> in) {
    auto h = lin(w.mlp1_w0, w.mlp1_b0, in, w1);
    for (auto& v : h) v = lrelu(v);
    auto f = lin(w.mlp1_w1, w.mlp1_b1, h, w1);
    for (auto& v : f) v = lrelu(v);
    return f;
  };
  // Two passes, one per image order, maxed at the end; point-symmetric: one pass on f(order 0) + f(order 1).
  for (int order = 0; order < (w.point_symmetric ? 1 : 2); ++order) {
    std::vector<std::vector<double>> f(m);
    std::vector<double> g(w1, -1e300);
    for (int i = 0; i < m; ++i) {
      const float* p = x + 4 * i;
      const std::vector<double> in0{p[0], p[1], p[2], p[3]}, in1{p[2], p[3], p[0], p[1]};
      f[i] = mlp1(order == 0 ? in0 : in1);
      if (w.point_symmetric) {
        const auto f1 = mlp1(in1);
        for (int k = 0; k < w1; ++k) f[i][k] += f1[k];
      }
      for (int k = 0; k < w1; ++k) g[k] = std::max(g[k], f[i][k]);
    }
    for (int i = 0; i < m; ++i) {
      std::vector<double> cat(f[i]);
      cat.insert(cat.end(), g.begin(), g.end());
      auto h = lin(w.mlp2_w0, w.mlp2_b0, cat, w2);
      for (auto& v : h) v = lrelu(v);
      auto y = lin(w.mlp2_w1, w.mlp2_b1, h, w2);
      for (int k = 0; k < w2; ++k) z[k] = std::max(z[k], lrelu(y[k]));
    }
  }
  auto u = lin(w.fin_w0, w.fin_b0, z, wh);
  for (auto& v : u) v = lrelu(v);
  auto l = lin(w.fin_w1, w.fin_b1, u, 3);
  *log_score = 0;
  for (int j = 0; j < 3; ++j) {
    const double ls = std::min(l[j], 0.0) - std::log1p(std::exp(-std::fabs(l[j])));
    *log_score += w.aggr[j] * ls;
    branches[j] = std::exp(ls);
  }
}

std::vector<float> random_points(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  std::vector<float> p(std::size_t(n) * 4);
  for (auto& v : p) v = u(rng);
  return p;
}

std::vector<float> gather(const std::vector<float>& pts, const std::vector<int32_t>& idx) {
  std::vector<float> s(idx.size() * 4);
  for (std::size_t i = 0; i < idx.size(); ++i)
    for (int c = 0; c < 4; ++c) s[i * 4 + c] = pts[std::size_t(idx[i]) * 4 + c];
  return s;
}

// B index tuples of size m into n points (seeded).
std::vector<int32_t> random_indices(int n, int B, int m, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> ud(0, n - 1);
  std::vector<int32_t> idx(std::size_t(B) * m);
  for (auto& i : idx) i = ud(rng);
  return idx;
}

double check_parity(int m, int w1, int w2, int wh, int B, NetworkPrecision prec = NetworkPrecision::Float32,
                    double tol = 1e-4, bool point_symmetric = false) {
  NetworkWeights w = random_weights(m, w1, w2, wh, 7u + m + w1 + w2 + wh);
  w.point_symmetric = point_symmetric;
  NetworkScorer sc(w, prec);
  CHECK(sc.sample_size() == m);
  const std::vector<float> x = random_points(B * m, 11);
  std::vector<float> ls(B), br(std::size_t(B) * 3);
  sc.score_samples(x.data(), B, ls.data(), br.data());
  double worst = 0;
  for (int b = 0; b < B; ++b) {
    double rls, rbr[3];
    naive_forward(w, x.data() + std::size_t(b) * m * 4, &rls, rbr);
    worst = std::max(worst, std::fabs(ls[b] - rls) / (1.0 + std::fabs(rls)));
    for (int j = 0; j < 3; ++j) worst = std::max(worst, std::fabs(br[b * 3 + j] - rbr[j]) / std::max(rbr[j], 1e-30));
  }
  CHECK_MSG(worst < tol, "m=%d widths=%d/%d/%d worst relative error %g", m, w1, w2, wh, worst);
  return worst;
}

}  // namespace

TEST_CASE("direct path matches a naive double forward (default widths, E and F)") {
  check_parity(5, 32, 64, 32, 45);
  check_parity(7, 32, 64, 32, 23);
}

TEST_CASE("odd widths and sample sizes (padding, tails)") {
  check_parity(1, 3, 5, 7, 9);
  check_parity(4, 17, 33, 19, 41);
  check_parity(9, 40, 80, 48, 21);
}

TEST_CASE("point-symmetric models: the naive forward, every width and tile path, never bf16") {
  // the 2-pass tile paths differ from the 1-pass ones: m rows (E: 5, a whole tile; F: 7, the flat max-pool)
  for (auto [m, w1, w2, wh] : {std::array<int, 4>{5, 32, 16, 16}, {7, 32, 16, 16}, {5, 32, 64, 32},
                               {7, 32, 64, 32}, {1, 3, 5, 7}, {4, 17, 33, 19}, {9, 40, 80, 48}})
    check_parity(m, w1, w2, wh, 37, NetworkPrecision::Float32, 1e-4, true);
  NetworkWeights w = random_weights(7, 32, 16, 16, 4);
  w.point_symmetric = true;
  CHECK(NetworkScorer(w, NetworkPrecision::BFloat16).precision() == NetworkPrecision::Float32);
  // and it is another network than the two-pass one on the same arrays
  NetworkScorer sym(w);
  w.point_symmetric = false;
  NetworkScorer two(w);
  const std::vector<float> x = random_points(7 * 4, 3);
  std::vector<float> a(4), b(4);
  sym.score_samples(x.data(), 4, a.data(), nullptr);
  two.score_samples(x.data(), 4, b.data(), nullptr);
  CHECK(a != b);
}

TEST_CASE("cached path equals direct path exactly") {
  for (int m : {5, 7, -5, -7}) {  // negative: the point-symmetric variant
    NetworkWeights w = random_weights(std::abs(m), 32, 64, 32, 3u + std::abs(m));
    w.point_symmetric = m < 0;
    m = std::abs(m);
    NetworkScorer sc(w);
    const int n = 300, B = 77;
    const std::vector<float> pts = random_points(n, 5);
    const std::vector<int32_t> idx = random_indices(n, B, m, 9);
    const std::vector<float> samples = gather(pts, idx);
    std::vector<float> ls1(B), ls2(B), br1(std::size_t(B) * 3), br2(std::size_t(B) * 3);
    sc.set_points(pts.data(), n);
    CHECK(sc.num_points() == n);
    sc.score_indices(idx.data(), B, ls1.data(), br1.data());
    sc.score_samples(samples.data(), B, ls2.data(), br2.data());
    bool same = true;
    for (int b = 0; b < B; ++b) {
      same = same && ls1[b] == ls2[b];
      for (int j = 0; j < 3; ++j) same = same && br1[b * 3 + j] == br2[b * 3 + j];
    }
    CHECK_MSG(same, "m=%d cached and direct results differ", m);
    // score_samples must not have clobbered the point cache
    std::vector<float> ls3(B);
    sc.score_indices(idx.data(), B, ls3.data(), nullptr);
    CHECK(std::equal(ls1.begin(), ls1.end(), ls3.begin()));
  }
}

TEST_CASE("bfloat16 path: close to the double forward, cached == direct, fp32 fallback where unsupported") {
  if (!NetworkScorer::bfloat16_supported()) {
    const NetworkWeights w = random_weights(5, 32, 64, 32, 1);
    CHECK(NetworkScorer(w, NetworkPrecision::BFloat16).precision() == NetworkPrecision::Float32);
    std::printf("  (no AMX-BF16 here: only the fallback is tested)\n");
    return;
  }
  {
    const NetworkWeights w = random_weights(5, 32, 64, 32, 1);
    CHECK(NetworkScorer(w, NetworkPrecision::BFloat16).precision() == NetworkPrecision::BFloat16);
    CHECK(NetworkScorer(w).precision() == NetworkPrecision::Float32);
    // width2 = 80 pads to 96 > 64: beyond the tile kernel, computed in float32
    const NetworkWeights wide = random_weights(9, 40, 80, 48, 2);
    CHECK(NetworkScorer(wide, NetworkPrecision::BFloat16).precision() == NetworkPrecision::Float32);
  }
  // 8 significant bits in one layer: a few 1e-3 relative on these random weights; and it must differ from fp32
  // (the path is really taken).
  const double e1 = check_parity(5, 32, 64, 32, 45, NetworkPrecision::BFloat16, 5e-3);
  const double e2 = check_parity(7, 32, 64, 32, 23, NetworkPrecision::BFloat16, 5e-3);
  const double e3 = check_parity(4, 17, 33, 19, 41, NetworkPrecision::BFloat16, 5e-3);  // width2 48: k padded to 64
  // width2 16 (one column block, k 32) and 6 rows a sample: samples straddle the 16-row blocks of the fused
  // product-and-max.
  const double e4 = check_parity(3, 8, 16, 16, 37, NetworkPrecision::BFloat16, 5e-3);
  CHECK(e1 > 1e-6 && e2 > 1e-6 && e3 > 1e-6 && e4 > 1e-6);
  std::printf("  bf16 worst relative errors %.2g %.2g %.2g %.2g\n", e1, e2, e3, e4);
  for (int m : {5, 7}) {
    const NetworkWeights w = random_weights(m, 32, 64, 32, 3u + m);
    NetworkScorer sc(w, NetworkPrecision::BFloat16);
    const int n = 300, B = 77;  // 77 = 3 chunks + a tail: partial row blocks
    const std::vector<float> pts = random_points(n, 5);
    const std::vector<int32_t> idx = random_indices(n, B, m, 9);
    const std::vector<float> samples = gather(pts, idx);
    std::vector<float> ls1(B), ls2(B), ls3(B);
    sc.set_points(pts.data(), n);
    sc.score_indices(idx.data(), B, ls1.data(), nullptr);
    sc.score_samples(samples.data(), B, ls2.data(), nullptr);
    CHECK_MSG(std::equal(ls1.begin(), ls1.end(), ls2.begin()), "m=%d bf16 cached and direct differ", m);
    // a sample's score does not depend on its batch
    sc.score_indices(idx.data() + std::size_t(30) * m, 1, ls3.data(), nullptr);
    CHECK(ls3[0] == ls1[30]);
  }
}

TEST_CASE("swap and permutation invariance") {
  for (const bool point_symmetric : {false, true}) {
  const int m = 5, B = 33;
  NetworkWeights w = random_weights(m, 32, 64, 32, 21);
  w.point_symmetric = point_symmetric;
  NetworkScorer sc(w);
  const std::vector<float> x = random_points(B * m, 13);
  std::vector<float> swapped(x.size()), permuted(x.size());
  for (int b = 0; b < B; ++b)
    for (int i = 0; i < m; ++i) {
      const float* p = x.data() + (std::size_t(b) * m + i) * 4;
      float* q = swapped.data() + (std::size_t(b) * m + i) * 4;
      q[0] = p[2], q[1] = p[3], q[2] = p[0], q[3] = p[1];
      const int j = (i * 3 + b) % m;  // a permutation of the points (3 is coprime with 5)
      std::copy(p, p + 4, permuted.data() + (std::size_t(b) * m + j) * 4);
    }
  std::vector<float> a(B), s(B), p(B);
  sc.score_samples(x.data(), B, a.data(), nullptr);
  sc.score_samples(swapped.data(), B, s.data(), nullptr);
  sc.score_samples(permuted.data(), B, p.data(), nullptr);
  double worst = 0;
  for (int b = 0; b < B; ++b) worst = std::max({worst, double(std::fabs(a[b] - s[b])), double(std::fabs(a[b] - p[b]))});
  CHECK_MSG(worst <= 1e-5, "invariance violated by %g (point_symmetric %d)", worst, int(point_symmetric));
  }
}

TEST_CASE("log-sigmoid / sigmoid tail over the whole logit range") {
  // Zero last-layer weights: the logits are exactly the biases, swept over [-100, 100].
  NetworkWeights w = random_weights(5, 32, 64, 32, 17);
  std::fill(w.fin_w1.begin(), w.fin_w1.end(), 0.f);
  const std::vector<float> x = random_points(5, 1);
  double worst_ls = 0, worst_br = 0;
  for (double z = -100; z <= 100; z += 0.37) {
    const float zf[3] = {float(z), float(-0.5 * z), float(0.25 * z)};
    for (int j = 0; j < 3; ++j) w.fin_b1[j] = zf[j];
    NetworkScorer sc(w);
    float ls, br[3];
    sc.score_samples(x.data(), 1, &ls, br);
    double ref = 0;
    for (int j = 0; j < 3; ++j) {
      const double zj = zf[j];
      const double lsj = std::min(zj, 0.0) - std::log1p(std::exp(-std::fabs(zj)));
      ref += w.aggr[j] * lsj;
      const double s = std::exp(lsj);
      if (zj >= -87.0) worst_br = std::max(worst_br, std::fabs(br[j] - s) / s);
      else CHECK(br[j] >= 0.f && br[j] <= 2e-38f);  // clamped at exp(-87)
    }
    worst_ls = std::max(worst_ls, std::fabs(ls - ref) / (1.0 + std::fabs(ref)));
  }
  CHECK_MSG(worst_ls < 5e-7, "log-score relative error %g", worst_ls);
  CHECK_MSG(worst_br < 2e-6, "branch relative error %g", worst_br);
}

TEST_CASE("bad weights and bad indices throw") {
  NetworkWeights w = random_weights(5, 32, 64, 32, 1);
  {
    NetworkWeights bad = w;
    bad.mlp2_w1.pop_back();
    bool threw = false;
    try { NetworkScorer sc(bad); } catch (const std::invalid_argument&) { threw = true; }
    CHECK(threw);
  }
  {
    NetworkWeights bad = w;
    bad.fin_b0[3] = std::nanf("");
    bool threw = false;
    try { NetworkScorer sc(bad); } catch (const std::invalid_argument&) { threw = true; }
    CHECK(threw);
  }
  {
    NetworkWeights bad = w;
    bad.sample_size = 0;
    bool threw = false;
    try { bad.check(); } catch (const std::invalid_argument&) { threw = true; }
    CHECK(threw);
  }
  NetworkScorer sc(w);
  const std::vector<float> pts = random_points(10, 2);
  sc.set_points(pts.data(), 10);
  std::vector<int32_t> idx = {0, 1, 2, 3, 10};
  float ls = 0;
  bool threw = false;
  try { sc.score_indices(idx.data(), 1, &ls, nullptr); } catch (const std::out_of_range&) { threw = true; }
  CHECK(threw);
  idx[4] = -1;
  threw = false;
  try { sc.score_indices(idx.data(), 1, &ls, nullptr); } catch (const std::out_of_range&) { threw = true; }
  CHECK(threw);
  sc.score_indices(idx.data(), 0, &ls, nullptr);  // empty batch: no-op
}

TEST_MAIN()
