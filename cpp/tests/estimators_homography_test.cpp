// The homography as a Problem of Ransac<Problem>: recovery of a planar scene's H with outliers (uniform and
// PROSAC, MSAC and MAGSAC++), the residual hook of the verifier (the transfer error; Sampson where a Problem has
// none), the batch equal to single calls on any thread count, degenerate inputs.
#include <cmath>
#include <random>
#include <vector>

#include "check.hpp"
#include "nefsac/estimators/homography.hpp"
#include "nefsac/robust/verifier.hpp"

using namespace nefsac;

namespace {

struct PlanarPair {
  std::vector<double> x1, x2, q;
  std::vector<uint8_t> inlier;
  Mat3 H;
  int n = 0;
};

PlanarPair make_pair(uint32_t seed, int n, double outliers) {
  std::mt19937_64 g(seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  std::normal_distribution<double> N(0.0, 0.5);
  PlanarPair p;
  p.n = n;
  p.H << 1.05, 0.02, 12.0, -0.03, 0.97, -8.0, 1e-5, -2e-5, 1.0;
  for (int i = 0; i < n; ++i) {
    const double x = 800 * U(g), y = 600 * U(g);
    const Vec3 h = p.H * Vec3(x, y, 1.0);
    const bool in = U(g) >= outliers;
    p.x1.push_back(x); p.x1.push_back(y);
    if (in) { p.x2.push_back(h(0) / h(2) + N(g)); p.x2.push_back(h(1) / h(2) + N(g)); }
    else { p.x2.push_back(800 * U(g)); p.x2.push_back(600 * U(g)); }
    p.inlier.push_back(in);
    p.q.push_back(in + 0.5 * U(g));
  }
  return p;
}

double corner_error(const Mat3& A, const Mat3& B) {
  double e = 0.0;
  for (double x : {0.0, 800.0})
    for (double y : {0.0, 600.0}) {
      const Vec3 a = A * Vec3(x, y, 1.0), b = B * Vec3(x, y, 1.0);
      e = std::max(e, std::hypot(a(0) / a(2) - b(0) / b(2), a(1) / a(2) - b(1) / b(2)));
    }
  return e;
}

PairInput input_of(const PlanarPair& p, bool quality) {
  PairInput in;
  in.x1 = p.x1.data();
  in.x2 = p.x2.data();
  in.n = p.n;
  if (quality) in.quality = p.q.data();
  return in;
}

struct NoHook {};
struct WithHook {
  static Mat3 pixel_model(const Correspondences&, const Mat3& M) { return M; }
  static void residuals_sq(const Mat3&, const double*, const double*, const double*, const double*, int, double*) {}
};
static_assert(!HasResiduals<NoHook>::value, "a Problem without residuals_sq scores with the Sampson error");
static_assert(HasResiduals<WithHook>::value, "a Problem with residuals_sq scores with it");

}  // namespace

TEST_CASE("homography: recovers a planar H under 50% outliers (uniform, PROSAC; MSAC, MAGSAC++)") {
  const PlanarPair p = make_pair(1, 500, 0.5);
  for (int variant = 0; variant < 3; ++variant) {
    RansacOptions o;
    o.threshold = 2.0;
    o.seed = 3;
    if (variant == 2) o.score = ScoreKind::MagsacPP;
    const HomographyResult r = estimate_homography(input_of(p, variant == 1), o);
    CHECK(r.success);
    CHECK(r.reason == Reason::Converged);
    CHECK_NEAR(r.H(2, 2), 1.0, 1e-12);
    CHECK_MSG(corner_error(r.H, p.H) < 1.0, "variant %d corner error %.3f", variant, corner_error(r.H, p.H));
    int agree = 0;
    for (int i = 0; i < p.n; ++i) agree += r.inliers[size_t(i)] == p.inlier[size_t(i)];
    CHECK(agree >= 0.97 * p.n);
    CHECK(r.stats.sampler_used == (variant == 1 ? 1 : 0));
  }
}

TEST_CASE("homography: batch equals single calls on 1 and 3 threads; degenerate inputs") {
  std::vector<PlanarPair> ps;
  for (uint32_t s = 0; s < 5; ++s) ps.push_back(make_pair(10 + s, 200, 0.3));
  std::vector<PairInput> in;
  for (const auto& p : ps) in.push_back(input_of(p, false));
  RansacOptions o;
  o.threshold = 2.0;
  const auto b1 = estimate_homography_batch(in, o, 1), b3 = estimate_homography_batch(in, o, 3);
  for (size_t i = 0; i < in.size(); ++i) {
    const HomographyResult r = estimate_homography(in[i], o);
    CHECK(r.H == b1[i].H && r.H == b3[i].H && r.inliers == b3[i].inliers);
  }
  std::vector<double> same(20, 5.0);
  PairInput d;
  d.x1 = same.data(); d.x2 = same.data(); d.n = 10;
  const HomographyResult r = estimate_homography(d, o);
  CHECK(!r.success && r.reason == Reason::DegenerateInput && r.inliers.size() == 10);
  d.n = 4;
  CHECK(estimate_homography(d, o).reason == Reason::TooFewPoints);
}

TEST_MAIN()
