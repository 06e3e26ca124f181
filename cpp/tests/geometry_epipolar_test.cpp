// Epipolar helpers: skew, E/F construction, Sampson error, decomposition of E, triangulation, cheirality.
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include <Eigen/Geometry>

#include "check.hpp"
#include "nefsac/geometry/epipolar.hpp"

using namespace nefsac;

namespace {

Mat3 random_rotation(std::mt19937& rng, double max_angle) {
  std::normal_distribution<double> g;
  std::uniform_real_distribution<double> u(-max_angle, max_angle);
  Vec3 axis(g(rng), g(rng), g(rng));
  return Eigen::AngleAxisd(u(rng), axis.normalized()).toRotationMatrix();
}

struct Scene {
  Mat3 R;
  Vec3 t;
  std::vector<Vec3> x1, x2;
  std::vector<double> d1, d2;  // true depths
};

Scene random_scene(std::mt19937& rng, int n) {
  std::uniform_real_distribution<double> uv(-0.7, 0.7), depth(2.0, 10.0), base(0.2, 2.0);
  std::normal_distribution<double> g;
  Scene s;
  s.R = random_rotation(rng, 0.6);
  s.t = base(rng) * Vec3(g(rng), g(rng), g(rng)).normalized();
  while (int(s.x1.size()) < n) {
    const Vec3 X = depth(rng) * Vec3(uv(rng), uv(rng), 1.0);
    const Vec3 Y = s.R * X + s.t;
    if (Y(2) < 0.5) continue;
    s.x1.push_back(X / X(2));
    s.x2.push_back(Y / Y(2));
    s.d1.push_back(X(2));
    s.d2.push_back(Y(2));
  }
  return s;
}

Mat3 random_K(std::mt19937& rng) {
  std::uniform_real_distribution<double> f(500.0, 1500.0), c(200.0, 600.0);
  Mat3 K = Mat3::Identity();
  K(0, 0) = f(rng);
  K(1, 1) = K(0, 0) * 1.01;
  K(0, 2) = c(rng);
  K(1, 2) = c(rng);
  return K;
}

}  // namespace

TEST_CASE("skew and essential_from_pose") {
  std::mt19937 rng(1);
  std::normal_distribution<double> g;
  for (int k = 0; k < 100; ++k) {
    const Vec3 a(g(rng), g(rng), g(rng)), b(g(rng), g(rng), g(rng));
    CHECK((skew(a) * b - a.cross(b)).norm() < 1e-14);
    Scene s = random_scene(rng, 20);
    const Mat3 E = essential_from_pose(s.R, s.t);
    for (int i = 0; i < 20; ++i) CHECK(std::abs(s.x2[i].dot(E * s.x1[i])) < 1e-14);
  }
}

TEST_CASE("fundamental_from_essential is consistent with pixels") {
  std::mt19937 rng(2);
  double worst = 0.0;
  for (int k = 0; k < 100; ++k) {
    Scene s = random_scene(rng, 20);
    const Mat3 K1 = random_K(rng), K2 = random_K(rng);
    Mat3 F = fundamental_from_essential(essential_from_pose(s.R, s.t), K1.inverse(), K2.inverse());
    F /= F.norm();
    for (int i = 0; i < 20; ++i) {
      const Vec3 p1 = K1 * s.x1[i], p2 = K2 * s.x2[i];
      // Pixel-scale check: the Sampson error (squared pixels) of exact data is ~0.
      worst = std::max(worst, sampson_sq(F, p1(0), p1(1), p2(0), p2(1)));
      CHECK(std::abs(p2.dot(F * p1)) < 1e-9 * p1.norm() * p2.norm());
    }
  }
  std::printf("  max Sampson error of exact pixel data: %.3g px^2\n", worst);
  CHECK(worst < 1e-16);
}

TEST_CASE("sampson_sq matches finite differences and the iterated geometric error") {
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.5);  // pixels
  for (int k = 0; k < 50; ++k) {
    Scene s = random_scene(rng, 5);
    const Mat3 K1 = random_K(rng), K2 = random_K(rng);
    const Mat3 F = fundamental_from_essential(essential_from_pose(s.R, s.t), K1.inverse(), K2.inverse());
    for (int i = 0; i < 5; ++i) {
      const Vec3 p1 = K1 * s.x1[i], p2 = K2 * s.x2[i];
      Eigen::Vector4d X(p1(0) + noise(rng), p1(1) + noise(rng), p2(0) + noise(rng), p2(1) + noise(rng));
      auto eps = [&](const Eigen::Vector4d& v) {
        return Vec3(v(2), v(3), 1.0).dot(F * Vec3(v(0), v(1), 1.0));
      };
      // (a) Sampson = eps^2 / |grad eps|^2 with a central-difference gradient.
      Eigen::Vector4d grad;
      for (int j = 0; j < 4; ++j) {
        Eigen::Vector4d a = X, b = X;
        const double h = 1e-3;
        a(j) += h;
        b(j) -= h;
        grad(j) = (eps(a) - eps(b)) / (2 * h);
      }
      const double numeric = eps(X) * eps(X) / grad.squaredNorm();
      const double s2 = sampson_sq(F, X(0), X(1), X(2), X(3));
      CHECK_NEAR(s2, numeric, 1e-9 * (1.0 + numeric));
      // (b) First-order geometric error: iterate the linearized projection onto the variety eps = 0; the
      // distance converges to the true geometric error, which Sampson approximates to first order.
      Eigen::Vector4d Y = X;
      for (int it = 0; it < 20; ++it) {
        Eigen::Vector4d gY;
        const double v = eps(Y);
        const Vec3 Fx1 = F * Vec3(Y(0), Y(1), 1.0), Ftx2 = F.transpose() * Vec3(Y(2), Y(3), 1.0);
        gY << Ftx2(0), Ftx2(1), Fx1(0), Fx1(1);
        Y = X - gY * ((v + gY.dot(X - Y)) / gY.squaredNorm());
      }
      CHECK(std::abs(eps(Y)) < 1e-12 * (1.0 + std::abs(eps(X))));
      const double geometric = (Y - X).squaredNorm();
      CHECK(std::abs(s2 - geometric) <= 1e-2 * geometric + 1e-12);
    }
  }
  CHECK(sampson_sq(Mat3::Zero(), 1, 2, 3, 4) == 0.0);
}

TEST_CASE("decompose_essential: the true pose is among the four, unit t, proper rotations") {
  std::mt19937 rng(4);
  int found = 0;
  const int trials = 1000;
  for (int k = 0; k < trials; ++k) {
    Scene s = random_scene(rng, 1);
    Mat3 E = essential_from_pose(s.R, s.t);
    if (k % 2) E = -3.7 * E;  // scale and sign do not matter
    Mat3 Rs[4];
    Vec3 ts[4];
    CHECK(decompose_essential(E, Rs, ts));
    bool ok = false;
    for (int j = 0; j < 4; ++j) {
      CHECK(std::abs(ts[j].norm() - 1.0) < 1e-12);
      CHECK((Rs[j] * Rs[j].transpose() - Mat3::Identity()).norm() < 1e-12);
      CHECK(std::abs(Rs[j].determinant() - 1.0) < 1e-12);
      if ((Rs[j] - s.R).norm() < 1e-9 && (ts[j] - s.t.normalized()).norm() < 1e-9) ok = true;
    }
    found += ok;
  }
  CHECK(found == trials);
  Mat3 Rs[4];
  Vec3 ts[4];
  CHECK(!decompose_essential(Mat3::Zero(), Rs, ts));
  Mat3 rank1 = Vec3(1, 2, 3) * Vec3(0.5, -1, 2).transpose();
  CHECK(!decompose_essential(rank1, Rs, ts));
  Mat3 bad = Mat3::Identity();
  bad(1, 1) = std::nan("");
  CHECK(!decompose_essential(bad, Rs, ts));
}

TEST_CASE("triangulate_depths recovers the true depths (and their signs)") {
  std::mt19937 rng(5);
  double worst = 0.0;
  for (int k = 0; k < 200; ++k) {
    Scene s = random_scene(rng, 10);
    for (int i = 0; i < 10; ++i) {
      double l1 = 0, l2 = 0;
      CHECK(triangulate_depths(s.R, s.t, s.x1[i], s.x2[i], &l1, &l2));
      worst = std::max(worst, std::abs(l1 - s.d1[i]) / s.d1[i] + std::abs(l2 - s.d2[i]) / s.d2[i]);
      // The flipped baseline puts the point behind both cameras.
      CHECK(triangulate_depths(s.R, -s.t, s.x1[i], s.x2[i], &l1, &l2));
      CHECK(l1 < 0.0 && l2 < 0.0);
    }
  }
  CHECK(worst < 1e-9);
  // Parallel rays (zero baseline, same direction) are rejected.
  double l1, l2;
  const Vec3 x(0.1, 0.2, 1.0);
  CHECK(!triangulate_depths(Mat3::Identity(), Vec3(1, 0, 0), x, x, &l1, &l2));
}

TEST_CASE("pose_from_essential chooses the right pose by cheirality; all_in_front") {
  std::mt19937 rng(6);
  const int trials = 1000;
  int ok = 0;
  for (int k = 0; k < trials; ++k) {
    Scene s = random_scene(rng, 8);
    const Mat3 E = (k % 3 ? 1.0 : -2.0) * essential_from_pose(s.R, s.t);
    Pose pose;
    const int n = pose_from_essential(E, s.x1.data(), s.x2.data(), 8, &pose);
    CHECK(n == 8);
    CHECK(std::abs(pose.t.norm() - 1.0) < 1e-12);
    if ((pose.R - s.R).norm() < 1e-9 && (pose.t - s.t.normalized()).norm() < 1e-9) ++ok;
    CHECK(all_in_front(pose, s.x1.data(), s.x2.data(), 8));
    Pose wrong = pose;
    wrong.t = -wrong.t;
    CHECK(!all_in_front(wrong, s.x1.data(), s.x2.data(), 8));
  }
  CHECK(ok == trials);
  Pose p;
  std::vector<Vec3> x(3, Vec3(0, 0, 1));
  CHECK(pose_from_essential(Mat3::Zero(), x.data(), x.data(), 3, &p) == 0);
}

TEST_CASE("closed-form decomposition (no SVD): pose_from_essential_fast and essential_cheirality") {
  std::mt19937 rng(16);
  std::normal_distribution<double> N(0, 1);
  const int trials = 1000;
  int same = 0, agree = 0;
  for (int k = 0; k < trials; ++k) {
    Scene s = random_scene(rng, 5);
    const Mat3 E = (k % 3 ? 1.0 : -3.0) * essential_from_pose(s.R, s.t);
    Pose fast, ref;
    CHECK(pose_from_essential_fast(E, s.x1.data(), s.x2.data(), 5, &fast) == 5);
    CHECK(pose_from_essential(E, s.x1.data(), s.x2.data(), 5, &ref) == 5);
    if ((fast.R - ref.R).norm() < 1e-9 && (fast.t - ref.t).norm() < 1e-9) ++same;
    CHECK(essential_cheirality(E, s.x1.data(), s.x2.data(), 5));
    // Against the SVD-based test on a wrong essential matrix (random pose): the same verdict.
    const Vec3 w(N(rng), N(rng), N(rng));
    const Mat3 Rw = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
    const Mat3 Ew = essential_from_pose(Rw, Vec3(N(rng), N(rng), N(rng)));
    Pose pb;
    const bool by_svd = pose_from_essential(Ew, s.x1.data(), s.x2.data(), 5, &pb) == 5;
    if (essential_cheirality(Ew, s.x1.data(), s.x2.data(), 5) == by_svd) ++agree;
  }
  CHECK(same == trials);
  CHECK(agree == trials);
  std::vector<Vec3> x(3, Vec3(0, 0, 1));
  Pose p;
  CHECK(pose_from_essential_fast(Mat3::Zero(), x.data(), x.data(), 3, &p) == 0);
  CHECK(!essential_cheirality(Mat3::Zero(), x.data(), x.data(), 3));
  CHECK(!essential_cheirality(Mat3::Constant(std::nan("")), x.data(), x.data(), 3));
}

TEST_MAIN()
