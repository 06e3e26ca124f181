// Tests of the DEGENSAC degeneracy test of a 7-point sample and of the plane-and-parallax recovery.
#include <Eigen/Geometry>
#include <algorithm>
#include <random>

#include "check.hpp"
#include "fixtures.hpp"
#include "nefsac/robust/degensac.hpp"
#include "nefsac/solvers/homography.hpp"

using namespace nefsac;
using namespace nefsac_test;

namespace {

struct PlaneScene {
  Mat3 R, K1, K2, H, F;
  Vec3 t, n;
  double d;
};
PlaneScene make_plane_scene(std::mt19937& g) {
  std::uniform_real_distribution<double> U(-1, 1);
  PlaneScene s;
  s.R = rot(rand_unit(g) * 15 * kDeg);
  // One draw per statement (argument order is unspecified: x86-64 right to left, aarch64 left to right).
  const double tz = U(g), ty = U(g), tx = U(g);
  s.t = Vec3(1.0 + 0.3 * tx, 0.3 * ty, 0.2 * tz);
  const double ny = U(g), nx = U(g);
  s.n = (Vec3(0.2 * nx, 0.2 * ny, 1.0)).normalized();
  s.d = 5.0;
  s.K1 << 800, 0, 320, 0, 820, 240, 0, 0, 1;
  s.K2 << 900, 0, 300, 0, 880, 250, 0, 0, 1;
  s.H = s.K2 * (s.R + s.t * s.n.transpose() / s.d) * s.K1.inverse();
  s.F = s.K2.inverse().transpose() * skew(s.t) * s.R * s.K1.inverse();
  s.F /= s.F.norm();
  return s;
}
// A pixel correspondence of a 3D point on the plane, or off it (depth changed by 15 to 40 percent).
void make_point(const PlaneScene& s, std::mt19937& g, bool on, Vec3* x1, Vec3* x2) {
  std::uniform_real_distribution<double> U(-1, 1);
  for (;;) {
    const double ry = U(g), rx = U(g);
    const Vec3 ray(0.4 * rx, 0.3 * ry, 1.0);
    double depth = s.d / s.n.dot(ray);
    if (!on) depth *= 1.0 + (U(g) > 0 ? 1 : -1) * (0.15 + 0.25 * std::abs(U(g)));
    const Vec3 X = depth * ray;
    const Vec3 Y = s.R * X + s.t;
    if (Y(2) < 0.5) continue;
    *x1 = dehom(s.K1 * X);
    *x2 = dehom(s.K2 * Y);
    return;
  }
}
// Hartley conditioning of a point set (centroid 0, mean distance sqrt 2), as the estimator does.
Mat3 conditioner(const Vec3* x, int n) {
  Eigen::Vector2d c(0, 0);
  for (int i = 0; i < n; ++i) c += x[i].head<2>();
  c /= n;
  double md = 0;
  for (int i = 0; i < n; ++i) md += (x[i].head<2>() - c).norm();
  const double s = std::sqrt(2.0) / (md / n);
  Mat3 T;
  T << s, 0, -s * c(0), 0, s, -s * c(1), 0, 0, 1;
  return T;
}
const double kThrPx = 2.0;  // plane consistency threshold, pixels
}  // namespace

TEST_CASE("a sample with 5 (or 6, or 7) of its 7 points on a plane is degenerate, for every layout") {
  std::mt19937 g(7);
  int layouts = 0;
  for (int off_a = 0; off_a < 7; ++off_a)
    for (int off_b = off_a + 1; off_b < 7; ++off_b) {
      PlaneScene s = make_plane_scene(g);
      Vec3 x1[7], x2[7];
      for (int i = 0; i < 7; ++i) make_point(s, g, i != off_a && i != off_b, &x1[i], &x2[i]);
      Mat3 H;
      const bool deg = degensac_sample_is_degenerate(s.F, x1, x2, kThrPx * kThrPx, &H);
      CHECK_MSG(deg, "off-plane points %d, %d", off_a, off_b);
      if (deg) {
        CHECK_MSG(proj_dist(H, s.H) < 1e-7, "off-plane %d,%d: |H - H_true| %g", off_a, off_b, proj_dist(H, s.H));
        CHECK(degensac_count_on_plane(H, x1, x2, 7, kThrPx * kThrPx) == 5);
      }
      ++layouts;
    }
  CHECK(layouts == 21);
  for (int off = -1; off < 7; ++off) {  // 6 on the plane; all 7
    PlaneScene s = make_plane_scene(g);
    Vec3 x1[7], x2[7];
    for (int i = 0; i < 7; ++i) make_point(s, g, i != off, &x1[i], &x2[i]);
    Mat3 H;
    CHECK(degensac_sample_is_degenerate(s.F, x1, x2, kThrPx * kThrPx, &H));
    CHECK(proj_dist(H, s.H) < 1e-7);
    CHECK(degensac_count_on_plane(H, x1, x2, 7, kThrPx * kThrPx) == (off < 0 ? 7 : 6));
    CHECK(degensac_sample_is_degenerate(s.F, x1, x2, kThrPx * kThrPx, nullptr));
  }
}

TEST_CASE("a general 7-point sample is not degenerate") {
  std::mt19937 g(8);
  int flagged = 0;
  for (int trial = 0; trial < 200; ++trial) {
    PlaneScene s = make_plane_scene(g);
    Vec3 x1[7], x2[7];
    for (int i = 0; i < 7; ++i) make_point(s, g, false, &x1[i], &x2[i]);
    Mat3 H = Mat3::Constant(42.0);
    const bool deg = degensac_sample_is_degenerate(s.F, x1, x2, kThrPx * kThrPx, &H);
    flagged += deg;
    if (!deg) CHECK(H == Mat3::Constant(42.0));  // untouched
  }
  // Off-plane points scattered over 15-40 % depth changes: at a 2 px threshold, 2 more of the 4 remaining
  // points falling on a random triplet's homography is rare.
  CHECK_MSG(flagged <= 2, "%d of 200 general samples flagged", flagged);
  // Only 4 on the plane (3 off): not degenerate.
  int flagged4 = 0;
  for (int trial = 0; trial < 100; ++trial) {
    PlaneScene s = make_plane_scene(g);
    Vec3 x1[7], x2[7];
    for (int i = 0; i < 7; ++i) make_point(s, g, i < 4, &x1[i], &x2[i]);
    std::shuffle(std::begin(x1), std::end(x1), std::mt19937(trial));
    std::shuffle(std::begin(x2), std::end(x2), std::mt19937(trial));  // same permutation
    flagged4 += degensac_sample_is_degenerate(s.F, x1, x2, kThrPx * kThrPx, nullptr);
  }
  CHECK_MSG(flagged4 <= 2, "%d of 100 samples with 4 coplanar points flagged", flagged4);
}

TEST_CASE("conditioned coordinates: the threshold scales with the conditioning") {
  std::mt19937 g(9);
  for (int trial = 0; trial < 20; ++trial) {
    PlaneScene s = make_plane_scene(g);
    Vec3 x1[7], x2[7];
    for (int i = 0; i < 7; ++i) make_point(s, g, i != 1 && i != 5, &x1[i], &x2[i]);
    const Mat3 T1 = conditioner(x1, 7), T2 = conditioner(x2, 7);
    Vec3 p1[7], p2[7];
    for (int i = 0; i < 7; ++i) {
      p1[i] = T1 * x1[i];
      p2[i] = T2 * x2[i];
    }
    const Mat3 T1i = T1.inverse(), T2i = T2.inverse();
    const Mat3 Fc = T2i.transpose() * s.F * T1i;  // p2^T Fc p1 = 0
    const double per_px = T2(0, 0);                                  // conditioned units per pixel, image 2
    Mat3 Hc;
    CHECK(degensac_sample_is_degenerate(Fc, p1, p2, std::pow(kThrPx * per_px, 2), &Hc));
    CHECK(proj_dist(T2i * Hc * T1, s.H) < 1e-7);
  }
}

TEST_CASE("plane and parallax: H from a degenerate sample + 2 off-plane points recovers F exactly") {
  std::mt19937 g(10);
  for (int trial = 0; trial < 30; ++trial) {
    PlaneScene s = make_plane_scene(g);
    Vec3 x1[7], x2[7];
    for (int i = 0; i < 7; ++i) make_point(s, g, i != 2 && i != 6, &x1[i], &x2[i]);
    // F: the true one (it satisfies the 7 epipolar constraints, as any 7-point solution does).
    Mat3 H;
    CHECK(degensac_sample_is_degenerate(s.F, x1, x2, kThrPx * kThrPx, &H));
    // Two off-plane points of "the data" (not those of the sample).
    Vec3 a[2], b[2];
    for (int i = 0; i < 2; ++i) make_point(s, g, false, &a[i], &b[i]);
    Mat3 F;
    CHECK(fundamental_from_homography_2pt(H, a, b, &F));
    CHECK_MSG(proj_dist(F, s.F) < 1e-7, "trial %d: %g", trial, proj_dist(F, s.F));
    // Every correspondence of the scene (on or off the plane) satisfies it.
    for (int i = 0; i < 20; ++i) {
      Vec3 p, q;
      make_point(s, g, i % 2 == 0, &p, &q);
      const Vec3 l = F * p;
      CHECK(std::abs(q.dot(l)) / l.head<2>().norm() < 1e-6);  // distance to the epipolar line, pixels
    }
  }
}

TEST_CASE("degenerate inputs of the test itself") {
  Vec3 x1[7], x2[7];
  for (int i = 0; i < 7; ++i) x1[i] = x2[i] = Vec3(i, i, 1);  // all collinear
  Mat3 H;
  CHECK(!degensac_sample_is_degenerate(Mat3::Zero(), x1, x2, 4.0, &H));
  CHECK(kDegensacTriplets == 5);
  // The triplets cover every pair of off-plane points (the paper's argument).
  for (int a = 0; a < 7; ++a)
    for (int b = a + 1; b < 7; ++b) {
      bool covered = false;
      for (int k = 0; k < kDegensacTriplets; ++k) {
        bool hit = false;
        for (int j = 0; j < 3; ++j) hit |= kDegensacTriplet[k][j] == a || kDegensacTriplet[k][j] == b;
        covered |= !hit;
      }
      CHECK(covered);
    }
}

TEST_MAIN()
