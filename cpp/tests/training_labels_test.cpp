// Minimal-sample labels: exact data gives ~0 errors for all-inlier samples, outliers a large Sampson error,
// determinism across thread counts, the expert-prior errors, and the labelling throughput.
#include <chrono>
#include <ctime>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "check.hpp"
#include "nefsac/training/labels.hpp"
#include "nefsac/geometry/epipolar.hpp"

using namespace nefsac;

namespace {

struct Data {
  std::vector<double> x1, x2;
  std::vector<bool> inlier;
  Mat3 K, R;
  Vec3 t;
};

// Driving-like pair: yaw-only rotation, forward translation, points in front of both cameras, exact projections;
// the last n_out correspondences are random outliers.
Data make_data(int n_in, int n_out, unsigned seed, double yaw_deg = 3.0) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Data d;
  d.K << 700, 0, 600, 0, 700, 185, 0, 0, 1;
  d.R = Eigen::AngleAxisd(yaw_deg * M_PI / 180.0, Vec3::UnitY()).toRotationMatrix();
  d.t = Vec3(0.1, 0.0, -1.0);
  while (int(d.inlier.size()) < n_in) {
    Vec3 X((u(rng) - 0.5) * 20.0, (u(rng) - 0.7) * 5.0, 5.0 + 40.0 * u(rng));
    Vec3 X2 = d.R * X + d.t;
    if (X2(2) < 1.0) continue;
    Vec3 p1 = d.K * X, p2 = d.K * X2;
    p1 /= p1(2);
    p2 /= p2(2);
    if (p1(0) < 0 || p1(0) > 1200 || p1(1) < 0 || p1(1) > 370 || p2(0) < 0 || p2(0) > 1200 || p2(1) < 0 ||
        p2(1) > 370)
      continue;
    d.x1.insert(d.x1.end(), {p1(0), p1(1)});
    d.x2.insert(d.x2.end(), {p2(0), p2(1)});
    d.inlier.push_back(true);
  }
  for (int i = 0; i < n_out; ++i) {
    d.x1.insert(d.x1.end(), {1200 * u(rng), 370 * u(rng)});
    d.x2.insert(d.x2.end(), {1200 * u(rng), 370 * u(rng)});
    d.inlier.push_back(false);
  }
  return d;
}

LabelPair pair_of(const Data& d) {
  LabelPair p;
  p.x1 = d.x1.data();
  p.x2 = d.x2.data();
  p.n = int(d.inlier.size());
  p.K1 = p.K2 = d.K;
  p.R = d.R;
  p.t = d.t;
  return p;
}

struct Out {
  std::vector<double> pose, rot, trans, samp, drive, photo;
  std::vector<int32_t> ns;
  explicit Out(int64_t B) : pose(B), rot(B), trans(B), samp(B), drive(B), photo(B), ns(B) {}
  LabelOutput view() { return {pose.data(), rot.data(), trans.data(), samp.data(), drive.data(), photo.data(), ns.data()}; }
};

}  // namespace

TEST_CASE("samples: distinct indices, deterministic across thread counts") {
  const int64_t B = 5000;
  std::vector<int32_t> a(B * 5), b(B * 5), c(B * 5);
  draw_minimal_samples(100, 5, B, 7, a.data(), 1);
  draw_minimal_samples(100, 5, B, 7, b.data(), 2);
  draw_minimal_samples(100, 5, B, 8, c.data(), 2);
  CHECK(a == b);
  CHECK(a != c);
  bool distinct = true, in_range = true;
  for (int64_t s = 0; s < B; ++s)
    for (int i = 0; i < 5; ++i) {
      in_range &= a[s * 5 + i] >= 0 && a[s * 5 + i] < 100;
      for (int j = 0; j < i; ++j) distinct &= a[s * 5 + i] != a[s * 5 + j];
    }
  CHECK(distinct);
  CHECK(in_range);
}

TEST_CASE("E and F labels: exact inlier samples ~0 error, outliers high Sampson") {
  const Data d = make_data(200, 100, 1);
  const LabelPair p = pair_of(d);
  for (LabelProblem prob : {LabelProblem::Essential, LabelProblem::Fundamental}) {
    const int m = label_sample_size(prob);
    const int64_t B = 2000;
    std::vector<int32_t> idx(B * m);
    draw_minimal_samples(p.n, m, B, 3, idx.data(), 2);
    Out o(B);
    label_minimal_samples(p, prob, idx.data(), B, o.view(), 2);
    int clean = 0, clean_ok = 0, dirty = 0, dirty_high = 0;
    for (int64_t s = 0; s < B; ++s) {
      bool all_in = true;
      for (int k = 0; k < m; ++k) all_in &= d.inlier[idx[s * m + k]];
      if (all_in) {
        ++clean;
        CHECK(o.samp[s] < 1e-6);
        // exact data: the true pose is among the solutions (rare near-degenerate samples excepted)
        if (o.pose[s] < 1e-3 && o.rot[s] < 1e-3 && o.trans[s] < 1e-3) ++clean_ok;
        if (o.pose[s] < 1e-3) CHECK(o.drive[s] < 1e-2);  // planar motion: the driving prior holds
      } else {
        ++dirty;
        if (o.samp[s] > 5.0) ++dirty_high;
      }
    }
    std::printf("  %s: %d clean (%d exact), %d with outliers (%d Sampson > 5 px)\n",
                prob == LabelProblem::Essential ? "E" : "F", clean, clean_ok, dirty, dirty_high);
    CHECK(clean > 50);
    CHECK(clean_ok >= int(0.95 * clean));
    CHECK(dirty_high >= int(0.95 * dirty));
    // determinism across thread counts
    Out o1(B);
    label_minimal_samples(p, prob, idx.data(), B, o1.view(), 1);
    CHECK(o1.pose == o.pose);
    CHECK(o1.drive == o.drive);
  }
}

TEST_CASE("expert priors") {
  const Mat3 yaw = Eigen::AngleAxisd(0.3, Vec3::UnitY()).toRotationMatrix();
  CHECK_NEAR(vertical_axis_residual(yaw), 0.0, 1e-6);
  const Mat3 pitch = Eigen::AngleAxisd(5.0 * M_PI / 180.0, Vec3::UnitX()).toRotationMatrix();
  CHECK_NEAR(vertical_axis_residual(pitch), 5.0, 1e-6);
  CHECK_NEAR(vertical_axis_residual(pitch * yaw), 5.0, 1e-6);
  CHECK_NEAR(driving_prior_error(yaw, Vec3(0.1, 0.0, 1.0)), 0.0, 1e-6);
  CHECK_NEAR(driving_prior_error(yaw, Vec3(0.0, std::sin(0.1), std::cos(0.1))), 0.1 * 180.0 / M_PI, 1e-6);
  const Mat3 roll90 = Eigen::AngleAxisd(M_PI / 2, Vec3::UnitZ()).toRotationMatrix();
  CHECK_NEAR(photo_prior_error(roll90 * yaw), 0.0, 1e-6);
  CHECK_NEAR(photo_prior_error(yaw), 0.0, 1e-6);
  const Mat3 roll45 = Eigen::AngleAxisd(M_PI / 4, Vec3::UnitZ()).toRotationMatrix();
  CHECK_NEAR(photo_prior_error(roll45), 45.0, 1e-6);
}

TEST_CASE("throughput (E, 2 threads)") {
  const Data d = make_data(600, 400, 2);
  const LabelPair p = pair_of(d);
  const int64_t B = 200000;
  std::vector<int32_t> idx(B * 5);
  Out o(B);
  auto t0 = std::chrono::steady_clock::now();
  const std::clock_t c0 = std::clock();
  draw_minimal_samples(p.n, 5, B, 1, idx.data(), 2);
  label_minimal_samples(p, LabelProblem::Essential, idx.data(), B, o.view(), 2);
  double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double cpu = double(std::clock() - c0) / CLOCKS_PER_SEC;
  // wall-clock rate on 2 threads (depends on the machine's load) and per CPU-second (x2 = two idle cores)
  std::printf("  E labels: %.0f samples/s wall (2 threads), %.0f samples per CPU-second\n", B / s, B / cpu);
  std::vector<int32_t> idx7(B * 7);
  t0 = std::chrono::steady_clock::now();
  draw_minimal_samples(p.n, 7, B, 1, idx7.data(), 2);
  label_minimal_samples(p, LabelProblem::Fundamental, idx7.data(), B, o.view(), 2);
  s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("  F labels: %.0f samples/s (2 threads)\n", B / s);
  CHECK(o.pose[0] >= 0.0);
}

TEST_MAIN()
