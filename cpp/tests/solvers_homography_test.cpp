// Tests of the homography solvers: 4-point, weighted DLT, H from F + 3 points, plane-and-parallax F.
#include <Eigen/Geometry>
#include <random>

#include "check.hpp"
#include "fixtures.hpp"
#include "nefsac/solvers/homography.hpp"

using namespace nefsac;
using namespace nefsac_test;

namespace {

// Two calibrated cameras (x2 = R x1 + t) with intrinsics K1, K2 (pixels), a plane n^T X = d in camera 1.
struct PlaneScene {
  Mat3 R, K1, K2;
  Vec3 t, n;
  double d;
  Mat3 H;  // pixels: x2 ~ H x1 for points on the plane
  Mat3 F;  // pixels
  Vec3 e2;  // epipole in image 2 (F^T e2 = 0)
};
PlaneScene make_plane_scene(std::mt19937& g) {
  std::uniform_real_distribution<double> U(-1, 1);
  PlaneScene s;
  s.R = rot(rand_unit(g) * 15 * kDeg);
  s.t = Vec3(1.0 + 0.3 * U(g), 0.3 * U(g), 0.2 * U(g));
  s.n = (Vec3(0.2 * U(g), 0.2 * U(g), 1.0)).normalized();
  s.d = 5.0;
  s.K1 << 800, 0, 320, 0, 820, 240, 0, 0, 1;
  s.K2 << 900, 0, 300, 0, 880, 250, 0, 0, 1;
  s.H = s.K2 * (s.R + s.t * s.n.transpose() / s.d) * s.K1.inverse();
  s.F = s.K2.inverse().transpose() * skew(s.t) * s.R * s.K1.inverse();
  s.e2 = s.K2 * s.t;
  return s;
}
// A correspondence (pixels) of a 3D point on the plane (on = true) or off it (depth varied by up to +-40%).
void make_point(const PlaneScene& s, std::mt19937& g, bool on, Vec3* x1, Vec3* x2) {
  std::uniform_real_distribution<double> U(-1, 1);
  for (;;) {
    const Vec3 ray(0.4 * U(g), 0.3 * U(g), 1.0);
    double depth = s.d / s.n.dot(ray);  // lambda with n^T (lambda ray) = d
    if (!on) depth *= 1.0 + (U(g) > 0 ? 1 : -1) * (0.15 + 0.25 * std::abs(U(g)));
    const Vec3 X = depth * ray;
    const Vec3 Y = s.R * X + s.t;
    if (Y(2) < 0.5) continue;
    *x1 = dehom(s.K1 * X);
    *x2 = dehom(s.K2 * Y);
    return;
  }
}
double transfer(const Mat3& H, const Vec3& a, const Vec3& b) {
  return std::sqrt(homography_transfer_sq(H, a(0), a(1), b(0), b(1)));
}
}  // namespace

TEST_CASE("solve_homography_4pt: exact data gives the exact homography") {
  std::mt19937 g(1);
  for (int trial = 0; trial < 50; ++trial) {
    PlaneScene s = make_plane_scene(g);
    Vec3 a[4], b[4];
    for (int i = 0; i < 4; ++i) make_point(s, g, true, &a[i], &b[i]);
    Mat3 H;
    CHECK(solve_homography_4pt(a, b, &H));
    CHECK_MSG(proj_dist(H, s.H) < 1e-9, "trial %d: %g", trial, proj_dist(H, s.H));
    CHECK_NEAR(H.norm(), 1.0, 1e-12);
    for (int i = 0; i < 10; ++i) {
      Vec3 p, q;
      make_point(s, g, true, &p, &q);
      CHECK(transfer(H, p, q) < 1e-6);  // pixels
    }
  }
  // A random projective map of random points (not from a scene), incl. a mirror (det < 0).
  std::uniform_real_distribution<double> U(-1, 1);
  for (int trial = 0; trial < 50; ++trial) {
    Mat3 Ht = Mat3::Identity() + 0.3 * Mat3::Random();
    if (trial % 2) Ht.row(0) *= -1;
    Vec3 a[4], b[4];
    for (int i = 0; i < 4; ++i) {
      a[i] = Vec3(U(g), U(g), 1);
      b[i] = dehom(Ht * a[i]);
    }
    Mat3 H;
    CHECK(solve_homography_4pt(a, b, &H));
    CHECK(proj_dist(H, Ht) < 1e-9);
  }
}

TEST_CASE("solve_homography_4pt: collinear triples are refused") {
  Vec3 a[4] = {Vec3(0, 0, 1), Vec3(1, 0, 1), Vec3(2, 0, 1), Vec3(0, 1, 1)};
  Vec3 b[4] = {Vec3(0, 0, 1), Vec3(1, 0.1, 1), Vec3(2, 0.3, 1), Vec3(0, 1, 1)};
  Mat3 H;
  CHECK(!solve_homography_4pt(a, b, &H));
  CHECK(!solve_homography_4pt(b, a, &H));
  Vec3 c[4] = {Vec3(0, 0, 1), Vec3(1, 0, 1), Vec3(1, 1, 1), Vec3(0.5, 0.5, 1)};  // last on the diagonal
  CHECK(!solve_homography_4pt(c, b, &H));
  Vec3 d[4] = {Vec3(0, 0, 1), Vec3(1, 0, 1), Vec3(1, 1, 1), Vec3(0, 0, 1)};  // repeated point
  CHECK(!solve_homography_4pt(d, b, &H));
}

TEST_CASE("fit_homography_linear: exact, noisy, and weighted data") {
  std::mt19937 g(2);
  std::normal_distribution<double> N(0, 1);
  std::uniform_real_distribution<double> U(0, 1);
  for (int trial = 0; trial < 10; ++trial) {
    PlaneScene s = make_plane_scene(g);
    const int n = 200;
    std::vector<Vec3> a(n), b(n), bn(n);
    std::vector<double> w(n);
    for (int i = 0; i < n; ++i) {
      make_point(s, g, true, &a[i], &b[i]);
      bn[i] = b[i] + Vec3(0.5 * N(g), 0.5 * N(g), 0);  // 0.5 px noise
      w[i] = 1.0;
      if (i % 4 == 0) {  // outliers, weighted out
        bn[i] = Vec3(640 * U(g), 480 * U(g), 1);
        w[i] = 0.0;
      } else if (i % 4 == 1) {
        w[i] = 3.0;
      }
    }
    Mat3 H;
    CHECK(fit_homography_linear(a.data(), b.data(), nullptr, n, &H));
    CHECK_MSG(proj_dist(H, s.H) < 1e-9, "exact: %g", proj_dist(H, s.H));
    CHECK(fit_homography_linear(a.data(), b.data(), nullptr, 4, &H));  // the minimal case
    CHECK(proj_dist(H, s.H) < 1e-8);
    CHECK(fit_homography_linear(a.data(), bn.data(), w.data(), n, &H));
    double rms = 0;
    int m = 0;
    for (int i = 0; i < n; ++i)
      if (w[i] > 0) {
        rms += std::pow(transfer(H, a[i], b[i]), 2);
        ++m;
      }
    rms = std::sqrt(rms / m);
    CHECK_MSG(rms < 0.3, "noisy weighted: rms error to the true positions %g px", rms);
    // Without the weights the outliers ruin the fit.
    CHECK(fit_homography_linear(a.data(), bn.data(), nullptr, n, &H));
    double rms_bad = 0;
    for (int i = 0; i < n; ++i)
      if (w[i] > 0) rms_bad += std::pow(transfer(H, a[i], b[i]), 2);
    CHECK(std::sqrt(rms_bad / m) > 3 * rms);
  }
}

TEST_CASE("fit_homography_linear: degenerate inputs are refused") {
  std::vector<Vec3> a = {Vec3(0, 0, 1), Vec3(1, 0, 1), Vec3(2, 0, 1), Vec3(3, 0, 1), Vec3(4, 0, 1)};
  std::vector<Vec3> b = {Vec3(0, 0, 1), Vec3(1, 1, 1), Vec3(2, 0, 1), Vec3(3, 2, 1), Vec3(4, 1, 1)};
  Mat3 H;
  CHECK(!fit_homography_linear(a.data(), b.data(), nullptr, 5, &H));  // collinear in image 1
  CHECK(!fit_homography_linear(a.data(), b.data(), nullptr, 3, &H));  // too few
  std::vector<Vec3> c = {Vec3(0, 0, 1), Vec3(1, 0, 1), Vec3(1, 1, 1), Vec3(0, 1, 1), Vec3(0.3, 0.2, 1)};
  std::vector<double> w = {1, 1, 1, 0, 0};
  CHECK(!fit_homography_linear(c.data(), c.data(), w.data(), 5, &H));  // only 3 with weight
  std::vector<double> w0(5, 0.0);
  CHECK(!fit_homography_linear(c.data(), c.data(), w0.data(), 5, &H));
  CHECK(fit_homography_linear(c.data(), c.data(), nullptr, 5, &H));
  CHECK(proj_dist(H, Mat3::Identity()) < 1e-12);
}

TEST_CASE("homography_from_fundamental_3pt: plane points give the plane's homography") {
  std::mt19937 g(3);
  for (int trial = 0; trial < 50; ++trial) {
    PlaneScene s = make_plane_scene(g);
    Vec3 a[3], b[3];
    for (int i = 0; i < 3; ++i) make_point(s, g, true, &a[i], &b[i]);
    Mat3 H;
    CHECK(homography_from_fundamental_3pt(s.F, a, b, &H));
    CHECK_MSG(proj_dist(H, s.H) < 1e-8, "trial %d: %g", trial, proj_dist(H, s.H));
    // Any scale of F and of the homogeneous points gives the same H.
    Vec3 a2[3] = {2 * a[0], -a[1], 0.5 * a[2]}, b2[3] = {b[0], 3 * b[1], b[2]};
    Mat3 H2;
    CHECK(homography_from_fundamental_3pt(-7.0 * s.F, a2, b2, &H2));
    CHECK(proj_dist(H2, s.H) < 1e-8);
  }
}

TEST_CASE("homography_from_fundamental_3pt: arbitrary points give an H compatible with F") {
  std::mt19937 g(4);
  for (int trial = 0; trial < 50; ++trial) {
    PlaneScene s = make_plane_scene(g);
    Vec3 a[3], b[3];
    for (int i = 0; i < 3; ++i) make_point(s, g, false, &a[i], &b[i]);  // off the scene plane
    Mat3 H;
    CHECK(homography_from_fundamental_3pt(s.F, a, b, &H));
    for (int i = 0; i < 3; ++i) CHECK(transfer(H, a[i], b[i]) < 1e-6);
    // Compatibility (H&Z 13.1): H^T F is skew-symmetric.
    const Mat3 HF = H.transpose() * (s.F / s.F.norm());
    CHECK_MSG((HF + HF.transpose()).norm() < 1e-9 * HF.norm() + 1e-12, "%g", (HF + HF.transpose()).norm());
    // H maps the epipole e1 to e2 (when e1 is finite, as here).
    Eigen::JacobiSVD<Mat3> svd(s.F, Eigen::ComputeFullV);
    const Vec3 e1 = svd.matrixV().col(2);
    CHECK((H * e1).normalized().cross(s.e2.normalized()).norm() < 1e-8);
  }
  // Degenerate: collinear points in image 1.
  PlaneScene s = make_plane_scene(g);
  Vec3 a[3] = {Vec3(0, 0, 1), Vec3(100, 100, 1), Vec3(200, 200, 1)}, b[3];
  for (int i = 0; i < 3; ++i) {
    // the epipolar line of a[i], and a point on it
    const Vec3 l = s.F * a[i];
    b[i] = dehom(l.cross(Vec3(0, 1, -200)));
  }
  Mat3 H;
  CHECK(!homography_from_fundamental_3pt(s.F, a, b, &H));
  CHECK(!homography_from_fundamental_3pt(Mat3::Zero(), a, b, &H));
}

TEST_CASE("fundamental_from_homography_2pt: plane and parallax recovers F exactly") {
  std::mt19937 g(5);
  for (int trial = 0; trial < 50; ++trial) {
    PlaneScene s = make_plane_scene(g);
    Vec3 a[2], b[2];
    for (int i = 0; i < 2; ++i) make_point(s, g, false, &a[i], &b[i]);
    Mat3 F;
    CHECK(fundamental_from_homography_2pt(s.H, a, b, &F));
    CHECK_MSG(proj_dist(F, s.F) < 1e-8, "trial %d: %g", trial, proj_dist(F, s.F));
    CHECK_NEAR(F.norm(), 1.0, 1e-12);
    // Also from an H estimated from 4 plane points.
    Vec3 p[4], q[4];
    for (int i = 0; i < 4; ++i) make_point(s, g, true, &p[i], &q[i]);
    Mat3 H;
    CHECK(solve_homography_4pt(p, q, &H));
    CHECK(fundamental_from_homography_2pt(H, a, b, &F));
    CHECK(proj_dist(F, s.F) < 1e-7);
  }
  // A point on the plane has no parallax: refused.
  PlaneScene s = make_plane_scene(g);
  Vec3 a[2], b[2];
  make_point(s, g, false, &a[0], &b[0]);
  make_point(s, g, true, &a[1], &b[1]);
  Mat3 F;
  CHECK(!fundamental_from_homography_2pt(s.H, a, b, &F));
  // Twice the same point: the two lines coincide.
  a[1] = a[0];
  b[1] = b[0];
  CHECK(!fundamental_from_homography_2pt(s.H, a, b, &F));
}

TEST_CASE("homography_transfer_sq") {
  Mat3 H = Mat3::Identity();
  H(0, 2) = 2.0;
  CHECK_NEAR(homography_transfer_sq(H, 1, 1, 3, 2), 1.0, 1e-15);
  Mat3 Z = Mat3::Zero();
  CHECK(homography_transfer_sq(Z, 1, 1, 3, 2) >= 1e300);
}

TEST_MAIN()
