// Minimal solvers: 5-point essential matrix and 7-point fundamental matrix.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "check.hpp"
#include "nefsac/geometry/epipolar.hpp"
#include "nefsac/solvers/essential_5pt.hpp"
#include "nefsac/solvers/fundamental_7pt.hpp"
#include "../src/solvers/nullspace_detail.hpp"

using namespace nefsac;

namespace {

Mat3 random_rotation(std::mt19937& rng, double max_angle) {
  std::normal_distribution<double> g;
  std::uniform_real_distribution<double> u(-max_angle, max_angle);
  const double az = g(rng), ay = g(rng), ax = g(rng);  // one draw per statement (see fixtures.hpp)
  Vec3 axis(ax, ay, az);
  axis.normalize();
  return Eigen::AngleAxisd(u(rng), axis).toRotationMatrix();
}

// A random calibrated two-view configuration with n correspondences: points at depth 2-10 in front of both
// cameras, inside a ~70 degree field of view in both images. x2 = R x1 + t.
struct Scene {
  Mat3 R;
  Vec3 t;
  std::vector<Vec3> x1, x2;
};

Scene random_scene(std::mt19937& rng, int n, double baseline = 1.0) {
  std::uniform_real_distribution<double> uv(-0.7, 0.7), depth(2.0, 10.0);
  std::normal_distribution<double> g;
  Scene s;
  s.R = random_rotation(rng, 0.5);
  const double dz = g(rng), dy = g(rng), dx = g(rng);
  Vec3 dir(dx, dy, dz);
  s.t = baseline * dir.normalized();
  while (int(s.x1.size()) < n) {
    const double v = uv(rng), u = uv(rng), d = depth(rng);
    const Vec3 X = d * Vec3(u, v, 1.0);
    const Vec3 Y = s.R * X + s.t;
    if (Y(2) < 1.0) continue;
    const Vec3 y = Y / Y(2);
    if (std::abs(y(0)) > 0.7 || std::abs(y(1)) > 0.7) continue;
    s.x1.push_back(X / X(2));
    s.x2.push_back(y);
  }
  return s;
}

double sign_invariant_error(const Mat3& A, const Mat3& B) {
  const Mat3 a = A / A.norm(), b = B / B.norm();
  return std::min((a - b).norm(), (a + b).norm());
}

double best_error(const std::vector<Mat3>& Ms, const Mat3& truth) {
  double best = 1e300;
  for (const Mat3& M : Ms) best = std::min(best, sign_invariant_error(M, truth));
  return best;
}

bool all_finite_unit(const std::vector<Mat3>& Ms) {
  for (const Mat3& M : Ms)
    if (!M.allFinite() || std::abs(M.norm() - 1.0) > 1e-9) return false;
  return true;
}

}  // namespace

TEST_CASE("5pt: noise-free random configurations recover E (1e-8), <= 10 solutions, even but for rare clusters") {
  std::mt19937 rng(12345);
  const int trials = 10000;
  int fails = 0, bad_count = 0, odd_count = 0, not_unit = 0, total = 0;
  double max_err = 0.0, max_residual = 0.0, max_det = 0.0, max_trace = 0.0;
  std::vector<Mat3> Es;
  for (int k = 0; k < trials; ++k) {
    Scene s = random_scene(rng, 5);
    const Mat3 Et = essential_from_pose(s.R, s.t);
    const int n = solve_essential_5pt(s.x1.data(), s.x2.data(), &Es);
    total += n;
    if (n != int(Es.size()) || n > 10) ++bad_count;
    // Real solutions come in even numbers in exact arithmetic; in floating point a root of a tight cluster can
    // be dropped by the polish (1 of these 10,000 on a Zen 3 build with AVX2, none with AVX-512), never the
    // true one (fails counts those).
    if (n % 2 != 0) ++odd_count;
    if (!all_finite_unit(Es)) ++not_unit;
    const double err = n > 0 ? best_error(Es, Et) : 1e300;
    if (!(err < 1e-8)) {
      ++fails;
      if (fails <= 5) std::printf("  5pt failure trial %d: n = %d err = %.3g\n", k, n, err);
    } else {
      max_err = std::max(max_err, err);
    }
    for (const Mat3& E : Es) {
      for (int i = 0; i < 5; ++i) max_residual = std::max(max_residual, std::abs(s.x2[i].dot(E * s.x1[i])));
      max_det = std::max(max_det, std::abs(E.determinant()));
      const Mat3 C = 2.0 * E * E.transpose() * E - (E * E.transpose()).trace() * E;
      max_trace = std::max(max_trace, C.norm());
    }
  }
  std::printf("  5pt: %d trials, failures %d (fraction %.2g), max err %.3g, mean #solutions %.2f, odd counts %d\n",
              trials, fails, double(fails) / trials, max_err, double(total) / trials, odd_count);
  std::printf("  5pt: max |x2'Ex1| %.3g, max |det E| %.3g, max |2EE'E - tr(EE')E| %.3g\n", max_residual, max_det,
              max_trace);
  CHECK(fails == 0);
  CHECK(bad_count == 0);
  CHECK(odd_count <= trials / 2000);
  CHECK(not_unit == 0);
  CHECK(max_residual < 1e-10);
  CHECK(max_det < 1e-10);
  CHECK(max_trace < 1e-10);
}

// Harder (but exact) data: smaller baselines (less parallax: the ten solutions cluster, and the univariate
// polynomial can lose a near-double real pair) and planar scenes. Failure rates are reported and bounded.
TEST_CASE("5pt: small baselines and planar scenes") {
  struct Setting { double baseline; bool planar; double max_fail_rate; };
  const Setting settings[] = {{0.3, false, 0.005}, {0.3, true, 0.005}, {1.0, true, 0.005}, {0.05, false, 0.05}};
  std::mt19937 rng(777);
  std::vector<Mat3> Es;
  for (const Setting& st : settings) {
    const int trials = 4000;
    int fails = 0;
    double max_err = 0.0;
    for (int k = 0; k < trials; ++k) {
      Scene s = random_scene(rng, 5, st.baseline);
      if (st.planar) {  // all five points on one plane n.X = 5 (the 5-point solver must still work)
        std::normal_distribution<double> g;
        const Vec3 nrm = Vec3(0.3 * g(rng), 0.3 * g(rng), 1.0).normalized();
        for (int i = 0; i < 5; ++i) {
          const Vec3 X = (5.0 / nrm.dot(s.x1[i])) * s.x1[i];
          const Vec3 Y = s.R * X + s.t;
          s.x2[i] = Y / Y(2);
        }
      }
      const Mat3 Et = essential_from_pose(s.R, s.t);
      solve_essential_5pt(s.x1.data(), s.x2.data(), &Es);
      CHECK(all_finite_unit(Es));
      const double err = Es.empty() ? 1e300 : best_error(Es, Et);
      if (!(err < 1e-8)) ++fails;
      else max_err = std::max(max_err, err);
    }
    std::printf("  5pt baseline %.2f%s: failures (1e-8) %d / %d, max err of the others %.3g\n", st.baseline,
                st.planar ? " planar" : "", fails, trials, max_err);
    CHECK(fails <= st.max_fail_rate * trials);
  }
}

TEST_CASE("5pt: degenerate samples give no solution and never NaN") {
  std::mt19937 rng(4242);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<Mat3> Es;
  for (int k = 0; k < 200; ++k) {
    Scene s = random_scene(rng, 5);
    // (a) 3D points on a line: collinear in both images.
    std::vector<Vec3> a1(5), a2(5);
    const Vec3 P = Vec3(u(rng), u(rng), 5.0), D = Vec3(u(rng), u(rng), 0.3 * u(rng));
    for (int i = 0; i < 5; ++i) {
      const Vec3 X = P + (i - 2) * 0.5 * D;
      const Vec3 Y = s.R * X + s.t;
      a1[i] = X / X(2);
      a2[i] = Y / Y(2);
    }
    CHECK(solve_essential_5pt(a1.data(), a2.data(), &Es) == 0);
    CHECK(Es.empty());
    // (b) a repeated correspondence.
    std::vector<Vec3> b1 = s.x1, b2 = s.x2;
    b1[4] = b1[1];
    b2[4] = b2[1];
    CHECK(solve_essential_5pt(b1.data(), b2.data(), &Es) == 0);
    // (c) the same point five times.
    std::vector<Vec3> c1(5, s.x1[0]), c2(5, s.x2[0]);
    CHECK(solve_essential_5pt(c1.data(), c2.data(), &Es) == 0);
    // (d) non-finite input.
    std::vector<Vec3> d1 = s.x1;
    d1[2](0) = std::nan("");
    CHECK(solve_essential_5pt(d1.data(), s.x2.data(), &Es) == 0);
    // (e) zero translation (pure rotation): anything returned must be finite.
    std::vector<Vec3> e2(5);
    for (int i = 0; i < 5; ++i) {
      const Vec3 Y = s.R * s.x1[i];
      e2[i] = Y / Y(2);
    }
    solve_essential_5pt(s.x1.data(), e2.data(), &Es);
    CHECK(all_finite_unit(Es));
    // (f) random garbage and nearly collinear points.
    std::vector<Vec3> f1(5), f2(5);
    for (int i = 0; i < 5; ++i) {
      f1[i] = Vec3(u(rng), u(rng), 1.0);
      f2[i] = Vec3(u(rng), 1e-9 * u(rng), 1.0);
    }
    solve_essential_5pt(f1.data(), f2.data(), &Es);
    CHECK(all_finite_unit(Es));
    for (int i = 0; i < 5; ++i) f2[i] = Vec3(1e8 * u(rng), 1e-8 * u(rng), 1.0);
    solve_essential_5pt(f1.data(), f2.data(), &Es);
    CHECK(all_finite_unit(Es));
  }
}

TEST_CASE("7pt: noise-free random configurations recover F (1e-8), 1 or 3 solutions") {
  std::mt19937 rng(2024);
  std::uniform_real_distribution<double> uf(0.5, 2.0), uc(-0.2, 0.2);
  const int trials = 10000;
  int fails = 0, bad_count = 0, not_unit = 0, ones = 0, threes = 0;
  double max_err = 0.0, max_det = 0.0, max_residual = 0.0;
  std::vector<Mat3> Fs;
  for (int k = 0; k < trials; ++k) {
    Scene s = random_scene(rng, 7);
    // Random (already conditioned-scale) intrinsics: F = K2^-T E K1^-1.
    Mat3 K1 = Mat3::Identity(), K2 = Mat3::Identity();
    K1(0, 0) = uf(rng); K1(1, 1) = uf(rng); K1(0, 2) = uc(rng); K1(1, 2) = uc(rng);
    K2(0, 0) = uf(rng); K2(1, 1) = uf(rng); K2(0, 2) = uc(rng); K2(1, 2) = uc(rng);
    std::vector<Vec3> p1(7), p2(7);
    for (int i = 0; i < 7; ++i) {
      p1[i] = K1 * s.x1[i];
      p2[i] = K2 * s.x2[i];
    }
    const Mat3 Ft = fundamental_from_essential(essential_from_pose(s.R, s.t), K1.inverse(), K2.inverse());
    const int n = solve_fundamental_7pt(p1.data(), p2.data(), &Fs);
    if (n != int(Fs.size()) || !(n == 1 || n == 3)) ++bad_count;
    ones += n == 1;
    threes += n == 3;
    if (!all_finite_unit(Fs)) ++not_unit;
    const double err = n > 0 ? best_error(Fs, Ft) : 1e300;
    if (!(err < 1e-8)) {
      ++fails;
      if (fails <= 5) std::printf("  7pt failure trial %d: n = %d err = %.3g\n", k, n, err);
    } else {
      max_err = std::max(max_err, err);
    }
    for (const Mat3& F : Fs) {
      max_det = std::max(max_det, std::abs(F.determinant()));
      for (int i = 0; i < 7; ++i) max_residual = std::max(max_residual, std::abs(p2[i].dot(F * p1[i])));
    }
  }
  std::printf("  7pt: %d trials, failures %d (fraction %.2g), max err %.3g, 1 root %d, 3 roots %d\n", trials, fails,
              double(fails) / trials, max_err, ones, threes);
  std::printf("  7pt: max |det F| %.3g, max |x2'Fx1| %.3g\n", max_det, max_residual);
  CHECK(fails == 0);
  CHECK(bad_count == 0);
  CHECK(not_unit == 0);
  CHECK(max_det < 1e-12);
  CHECK(max_residual < 1e-12);
}

TEST_CASE("7pt: degenerate samples give no solution and never NaN") {
  std::mt19937 rng(99);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<Mat3> Fs;
  for (int k = 0; k < 200; ++k) {
    Scene s = random_scene(rng, 7);
    // (a) repeated correspondence
    std::vector<Vec3> a1 = s.x1, a2 = s.x2;
    a1[6] = a1[0];
    a2[6] = a2[0];
    CHECK(solve_fundamental_7pt(a1.data(), a2.data(), &Fs) == 0);
    CHECK(Fs.empty());
    // (b) collinear in both images
    std::vector<Vec3> b1(7), b2(7);
    const Vec3 P = Vec3(u(rng), u(rng), 5.0), D = Vec3(u(rng), u(rng), 0.3 * u(rng));
    for (int i = 0; i < 7; ++i) {
      const Vec3 X = P + (i - 3) * 0.3 * D;
      const Vec3 Y = s.R * X + s.t;
      b1[i] = X / X(2);
      b2[i] = Y / Y(2);
    }
    CHECK(solve_fundamental_7pt(b1.data(), b2.data(), &Fs) == 0);
    // (c) all seven points on a plane (x2 ~ H x1): a 3-parameter family of F, no isolated solution
    std::vector<Vec3> c2(7);
    const Vec3 nrm = Vec3(0.2 * u(rng), 0.2 * u(rng), 1.0).normalized();
    for (int i = 0; i < 7; ++i) {
      const Vec3 X = (6.0 / nrm.dot(s.x1[i])) * s.x1[i];
      const Vec3 Y = s.R * X + s.t;
      c2[i] = Y / Y(2);
    }
    CHECK(solve_fundamental_7pt(s.x1.data(), c2.data(), &Fs) == 0);
    // (d) non-finite input
    std::vector<Vec3> d2 = s.x2;
    d2[3](1) = std::numeric_limits<double>::infinity();
    CHECK(solve_fundamental_7pt(s.x1.data(), d2.data(), &Fs) == 0);
    // (e) garbage
    std::vector<Vec3> e1(7), e2(7);
    for (int i = 0; i < 7; ++i) {
      e1[i] = Vec3(u(rng), u(rng), 1.0);
      e2[i] = Vec3(1e7 * u(rng), 1e-7 * u(rng), 1.0);
    }
    solve_fundamental_7pt(e1.data(), e2.data(), &Fs);
    CHECK(all_finite_unit(Fs));
  }
}

// The null space's fast path (elimination) against the QR, on the solvers' own kind of input: the same
// subspace (orthogonal projectors equal), orthonormal vectors, and a decline on rank-deficient samples.
template <int N>
void check_null_space_paths(std::mt19937& rng, int* declined) {
  std::normal_distribution<double> g;
  for (int k = 0; k < 300; ++k) {
    Scene s = random_scene(rng, N, k % 3 == 0 ? 0.01 : 1.0);
    for (int i = 0; i < N; ++i) s.x2[size_t(i)] += Vec3(1e-3 * g(rng), 1e-3 * g(rng), 0.0);
    double a[9 - N][9], b[9 - N][9];
    const double ra = detail::epipolar_null_space_lu<N>(s.x1.data(), s.x2.data(), a);
    const double rb = detail::epipolar_null_space_qr<N>(s.x1.data(), s.x2.data(), b);
    CHECK(rb > 1e-10);
    if (ra < 0.0) {
      ++*declined;
      continue;
    }
    CHECK(ra > 1e-10);
    double worst = 0.0;
    for (int i = 0; i < 9; ++i)
      for (int j = 0; j < 9; ++j) {
        double pa = 0.0, pb = 0.0;
        for (int f = 0; f < 9 - N; ++f) {
          pa += a[f][i] * a[f][j];
          pb += b[f][i] * b[f][j];
        }
        worst = std::max(worst, std::abs(pa - pb));
      }
    CHECK(worst < 1e-9);
    for (int f = 0; f < 9 - N; ++f)
      for (int h = 0; h < 9 - N; ++h) {
        double d = 0.0;
        for (int i = 0; i < 9; ++i) d += a[f][i] * a[h][i];
        CHECK(std::abs(d - (f == h ? 1.0 : 0.0)) < 1e-12);
      }
  }
  // A repeated correspondence: the fast path declines, and the QR reports the rank deficiency.
  Scene s = random_scene(rng, N);
  s.x1[size_t(N - 1)] = s.x1[0];
  s.x2[size_t(N - 1)] = s.x2[0];
  double a[9 - N][9];
  CHECK(detail::epipolar_null_space_lu<N>(s.x1.data(), s.x2.data(), a) < 0.0);
  CHECK(detail::epipolar_null_space<N>(s.x1.data(), s.x2.data(), a) < 1e-10);
}

TEST_CASE("null space: the elimination path spans the QR's null space, and declines on rank deficiency") {
  std::mt19937 rng(2024);
  int declined5 = 0, declined7 = 0;
  check_null_space_paths<5>(rng, &declined5);
  check_null_space_paths<7>(rng, &declined7);
  std::printf("  null space: declined %d / 300 (5x9), %d / 300 (7x9)\n", declined5, declined7);
  CHECK(declined5 < 30);
  CHECK(declined7 < 30);
}

TEST_CASE("timing (informational): 5pt and 7pt per call") {
  std::mt19937 rng(5);
  const int m = 2000;
  std::vector<Scene> scenes;
  for (int k = 0; k < m; ++k) scenes.push_back(random_scene(rng, 7));
  std::vector<Mat3> out;
  out.reserve(10);
  long total = 0;
  const int reps = 5;
  auto t0 = std::chrono::steady_clock::now();
  for (int r = 0; r < reps; ++r)
    for (const Scene& s : scenes) total += solve_essential_5pt(s.x1.data(), s.x2.data(), &out);
  auto t1 = std::chrono::steady_clock::now();
  for (int r = 0; r < reps; ++r)
    for (const Scene& s : scenes) total += solve_fundamental_7pt(s.x1.data(), s.x2.data(), &out);
  auto t2 = std::chrono::steady_clock::now();
  const double us5 = std::chrono::duration<double, std::micro>(t1 - t0).count() / (reps * m);
  const double us7 = std::chrono::duration<double, std::micro>(t2 - t1).count() / (reps * m);
  std::printf("  timing: solve_essential_5pt %.2f us/call, solve_fundamental_7pt %.2f us/call (%ld solutions)\n", us5,
              us7, total);
  CHECK(total > 0);
}

TEST_MAIN()
