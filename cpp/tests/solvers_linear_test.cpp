// Weighted 8-point fits of E and F.
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include <Eigen/SVD>

#include "check.hpp"
#include "nefsac/geometry/epipolar.hpp"
#include "nefsac/solvers/linear.hpp"

using namespace nefsac;

namespace {

struct Scene {
  Mat3 R;
  Vec3 t;
  std::vector<Vec3> x1, x2;
};

Scene random_scene(std::mt19937& rng, int n, double baseline = 1.0) {
  std::uniform_real_distribution<double> uv(-0.7, 0.7), depth(2.0, 10.0), ang(-0.5, 0.5);
  std::normal_distribution<double> g;
  Scene s;
  s.R = Eigen::AngleAxisd(ang(rng), Vec3(g(rng), g(rng), g(rng)).normalized()).toRotationMatrix();
  s.t = baseline * Vec3(g(rng), g(rng), g(rng)).normalized();
  while (int(s.x1.size()) < n) {
    const Vec3 X = depth(rng) * Vec3(uv(rng), uv(rng), 1.0);
    const Vec3 Y = s.R * X + s.t;
    if (Y(2) < 1.0) continue;
    s.x1.push_back(X / X(2));
    s.x2.push_back(Y / Y(2));
  }
  return s;
}

double sign_invariant_error(const Mat3& A, const Mat3& B) {
  const Mat3 a = A / A.norm(), b = B / B.norm();
  return std::min((a - b).norm(), (a + b).norm());
}

}  // namespace

TEST_CASE("fit_essential_linear: noise-free recovery (1e-8), singular values (1, 1, 0), weights") {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> uw(0.1, 3.0);
  double worst = 0.0;
  int fails = 0;
  const int trials = 1000;
  for (int k = 0; k < trials; ++k) {
    const int n = 8 + k % 50;
    Scene s = random_scene(rng, n);
    std::vector<double> w(n);
    for (double& x : w) x = uw(rng);
    Mat3 E;
    const bool ok = fit_essential_linear(s.x1.data(), s.x2.data(), k % 2 ? w.data() : nullptr, n, &E);
    CHECK(ok);
    if (!ok) continue;
    const double err = sign_invariant_error(E, essential_from_pose(s.R, s.t));
    worst = std::max(worst, err);
    if (!(err < 1e-8)) ++fails;
    const Vec3 sv = Eigen::JacobiSVD<Mat3>(E).singularValues();
    CHECK(std::abs(sv(0) - 1.0) < 1e-12 && std::abs(sv(1) - 1.0) < 1e-12 && std::abs(sv(2)) < 1e-12);
  }
  std::printf("  E 8-point: %d trials, failures (1e-8) %d, max err %.3g\n", trials, fails, worst);
  CHECK(fails == 0);
}

TEST_CASE("fit_fundamental_linear: noise-free recovery in pixels (1e-8), rank 2") {
  std::mt19937 rng(12);
  std::uniform_real_distribution<double> f(400.0, 1600.0), c(200.0, 700.0), uw(0.1, 3.0);
  double worst = 0.0, worst_det = 0.0;
  int fails = 0;
  const int trials = 1000;
  for (int k = 0; k < trials; ++k) {
    const int n = 8 + k % 50;
    Scene s = random_scene(rng, n);
    Mat3 K1 = Mat3::Identity(), K2 = Mat3::Identity();
    K1(0, 0) = K1(1, 1) = f(rng); K1(0, 2) = c(rng); K1(1, 2) = c(rng);
    K2(0, 0) = K2(1, 1) = f(rng); K2(0, 2) = c(rng); K2(1, 2) = c(rng);
    std::vector<Vec3> p1(n), p2(n);
    for (int i = 0; i < n; ++i) {
      p1[i] = K1 * s.x1[i];
      p2[i] = K2 * s.x2[i];
    }
    std::vector<double> w(n);
    for (double& x : w) x = uw(rng);
    Mat3 F;
    const bool ok = fit_fundamental_linear(p1.data(), p2.data(), k % 2 ? w.data() : nullptr, n, &F);
    CHECK(ok);
    if (!ok) continue;
    const Mat3 Ft = fundamental_from_essential(essential_from_pose(s.R, s.t), K1.inverse(), K2.inverse());
    const double err = sign_invariant_error(F, Ft);
    worst = std::max(worst, err);
    if (!(err < 1e-8)) ++fails;
    worst_det = std::max(worst_det, std::abs((F / F.norm()).determinant()));
    CHECK(std::abs(F.norm() - 1.0) < 1e-12);
  }
  std::printf("  F 8-point: %d trials, failures (1e-8) %d, max err %.3g, max |det F| %.3g\n", trials, fails, worst,
              worst_det);
  CHECK(fails == 0);
  CHECK(worst_det < 1e-12);
}

TEST_CASE("linear fits with noise stay close; zero weights ignore outliers") {
  std::mt19937 rng(13);
  std::normal_distribution<double> noise(0.0, 1e-3);
  std::uniform_real_distribution<double> u(-0.7, 0.7);
  double worst = 0.0;
  for (int k = 0; k < 200; ++k) {
    const int n = 100;
    Scene s = random_scene(rng, n);
    std::vector<double> w(n, 1.0);
    for (int i = 0; i < n; ++i) {
      s.x2[i](0) += noise(rng);
      s.x2[i](1) += noise(rng);
      if (i % 5 == 0) {  // outliers, weighted out
        s.x2[i] = Vec3(u(rng), u(rng), 1.0);
        w[i] = 0.0;
      }
    }
    Mat3 E, F;
    CHECK(fit_essential_linear(s.x1.data(), s.x2.data(), w.data(), n, &E));
    CHECK(fit_fundamental_linear(s.x1.data(), s.x2.data(), w.data(), n, &F));
    worst = std::max(worst, sign_invariant_error(E, essential_from_pose(s.R, s.t)));
  }
  std::printf("  E 8-point with 1e-3 noise and weighted-out outliers: max err %.3g\n", worst);
  CHECK(worst < 0.1);
}

// Reference: Hartley conditioning, the SVD of the n x 9 design matrix, the projection onto (1, 1, 0).
bool reference_essential(const std::vector<Vec3>& x1, const std::vector<Vec3>& x2, Mat3* E, double* gap) {
  const int n = int(x1.size());
  auto cond = [&](const std::vector<Vec3>& x) {
    Vec3 c = Vec3::Zero();
    for (const Vec3& p : x) c += p;
    c /= n;
    double ss = 0.0;
    for (const Vec3& p : x) ss += (p - c).head<2>().squaredNorm();
    const double sc = std::sqrt(2.0) / std::sqrt(ss / n);
    Mat3 T;
    T << sc, 0, -sc * c(0), 0, sc, -sc * c(1), 0, 0, 1;
    return T;
  };
  const Mat3 T1 = cond(x1), T2 = cond(x2);
  Eigen::MatrixXd A(n, 9);
  for (int i = 0; i < n; ++i) {
    const Vec3 a = T1 * x1[i], b = T2 * x2[i];
    for (int p = 0; p < 3; ++p)
      for (int q = 0; q < 3; ++q) A(i, 3 * p + q) = b(p) * a(q);
  }
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeFullV);
  const Eigen::VectorXd sv = svd.singularValues();
  const double s9 = sv.size() > 8 ? sv(8) : 0.0;  // n = 8: eight singular values, the ninth is zero
  *gap = sv(7) / std::max(s9, 1e-300);
  Mat3 G;
  for (int p = 0; p < 3; ++p)
    for (int q = 0; q < 3; ++q) G(p, q) = svd.matrixV()(3 * p + q, 8);
  Eigen::JacobiSVD<Mat3> s2(T2.transpose() * G * T1, Eigen::ComputeFullU | Eigen::ComputeFullV);
  *E = s2.matrixU() * Vec3(1, 1, 0).asDiagonal() * s2.matrixV().transpose();
  return true;
}

TEST_CASE("fit_essential_linear is the least-squares solution under heavy noise and forward motion") {
  // The eigenvector comes from inverse / Rayleigh-quotient iterations with a Jacobi fallback: it must match
  // the SVD reference wherever the solution is well defined (a gap between the two smallest singular values).
  std::mt19937 rng(21);
  std::normal_distribution<double> g;
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int compared = 0, bad = 0;
  double worst = 0.0;
  for (int k = 0; k < 2000; ++k) {
    const double noise = std::pow(10.0, -5.0 + 4.0 * (k % 9) / 8.0);  // 1e-5 .. 1e-1
    const bool forward = k % 2 == 0;
    const int n = 8 + k % 70;
    const Mat3 R = Eigen::AngleAxisd(0.2 * u(rng), Vec3(u(rng), u(rng), u(rng)).normalized()).toRotationMatrix();
    Vec3 t = forward ? Vec3(0.05 * u(rng), 0.05 * u(rng), 1.0) : Vec3(1.0, 0.3 * u(rng), 0.3 * u(rng));
    t.normalize();
    std::vector<Vec3> x1, x2;
    while (int(x1.size()) < n) {
      const Vec3 X(4.0 * u(rng), 2.0 * u(rng), 5.0 + 20.0 * std::abs(u(rng)));
      const Vec3 Y = R * X + t;
      if (Y(2) < 1.0) continue;
      Vec3 a = X / X(2), b = Y / Y(2);
      a.head<2>() += noise * Eigen::Vector2d(g(rng), g(rng));
      b.head<2>() += noise * Eigen::Vector2d(g(rng), g(rng));
      x1.push_back(a);
      x2.push_back(b);
    }
    Mat3 E, Eref;
    double gap;
    if (!fit_essential_linear(x1.data(), x2.data(), nullptr, n, &E)) continue;
    reference_essential(x1, x2, &Eref, &gap);
    if (gap < 1.05) continue;  // nearly repeated smallest singular value: either vector is a solution
    ++compared;
    const double err = sign_invariant_error(E, Eref);
    worst = std::max(worst, err);
    if (!(err < 1e-6)) ++bad;
  }
  std::printf("  E 8-point vs SVD reference: %d compared, %d off by > 1e-6, worst %.3g\n", compared, bad, worst);
  CHECK(compared > 1500);
  CHECK(bad == 0);
}

TEST_CASE("linear fits: degenerate input returns false, never NaN") {
  std::mt19937 rng(14);
  for (int k = 0; k < 100; ++k) {
    const int n = 20;
    Scene s = random_scene(rng, n);
    Mat3 E = Mat3::Constant(7.0), F = Mat3::Constant(7.0);
    // zero translation (pure rotation): a 3-parameter family of solutions
    std::vector<Vec3> r2(n);
    for (int i = 0; i < n; ++i) {
      const Vec3 Y = s.R * s.x1[i];
      r2[i] = Y / Y(2);
    }
    CHECK(!fit_essential_linear(s.x1.data(), r2.data(), nullptr, n, &E));
    CHECK(!fit_fundamental_linear(s.x1.data(), r2.data(), nullptr, n, &F));
    CHECK(E == Mat3::Constant(7.0) && F == Mat3::Constant(7.0));  // untouched on failure
    // too few points, or too few with a positive weight
    CHECK(!fit_essential_linear(s.x1.data(), s.x2.data(), nullptr, 7, &E));
    std::vector<double> w(n, 0.0);
    for (int i = 0; i < 7; ++i) w[i] = 1.0;
    CHECK(!fit_essential_linear(s.x1.data(), s.x2.data(), w.data(), n, &E));
    CHECK(!fit_fundamental_linear(s.x1.data(), s.x2.data(), w.data(), n, &F));
    // only 7 distinct correspondences among 8
    std::vector<Vec3> a1(s.x1.begin(), s.x1.begin() + 8), a2(s.x2.begin(), s.x2.begin() + 8);
    a1[7] = a1[0];
    a2[7] = a2[0];
    CHECK(!fit_essential_linear(a1.data(), a2.data(), nullptr, 8, &E));
    CHECK(!fit_fundamental_linear(a1.data(), a2.data(), nullptr, 8, &F));
    // all points identical
    std::vector<Vec3> c1(n, s.x1[0]), c2(n, s.x2[0]);
    CHECK(!fit_fundamental_linear(c1.data(), c2.data(), nullptr, n, &F));
    // non-finite input or weight
    std::vector<Vec3> d1 = s.x1;
    d1[3](0) = std::nan("");
    CHECK(!fit_essential_linear(d1.data(), s.x2.data(), nullptr, n, &E));
    std::vector<double> wn(n, 1.0);
    wn[2] = std::nan("");
    CHECK(!fit_fundamental_linear(s.x1.data(), s.x2.data(), wn.data(), n, &F));
    CHECK(E == Mat3::Constant(7.0) && F == Mat3::Constant(7.0));
  }
}

TEST_MAIN()
