// Tests of the LM refiners of E (R, t on their manifolds) and F (rank 2, U diag(1, s, 0) V^T).
#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <new>
#include <random>

#include "check.hpp"
#include "fixtures.hpp"
#include "nefsac/solvers/refine.hpp"

namespace nefsac::detail {
// Defined in cpp/src/solvers/refine.cpp (not in the public header): the analytic Jacobians and retractions.
double essential_sampson_jacobian(const Mat3& R, const Vec3& t, const Vec3& x1, const Vec3& x2, double J[5]);
void essential_retract(const Mat3& R, const Vec3& t, const double delta[5], Mat3* R_out, Vec3* t_out);
double fundamental_sampson_jacobian(const Mat3& U, double s, const Mat3& V, const Vec3& x1, const Vec3& x2,
                                    double J[7]);
void fundamental_retract(const Mat3& U, double s, const Mat3& V, const double delta[7], Mat3* U_out,
                         double* s_out, Mat3* V_out);
}  // namespace nefsac::detail

// Counts heap allocations, to check that the refiners allocate nothing per call. (GCC's
// -Wmismatched-new-delete does not know that these replacements pair malloc with free on purpose.)
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
#endif
static std::atomic<long> g_allocations{0};
void* operator new(std::size_t n) {
  ++g_allocations;
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

using namespace nefsac;
using namespace nefsac_test;

namespace {
double sampson(const Mat3& E, const Vec3& x1, const Vec3& x2) {
  const Vec3 a = E * x1, b = E.transpose() * x2;
  return x2.dot(a) / std::sqrt(a(0) * a(0) + a(1) * a(1) + b(0) * b(0) + b(1) * b(1));
}
double cost(const Mat3& E, const std::vector<Vec3>& x1, const std::vector<Vec3>& x2, double scale,
            const std::vector<double>* w = nullptr) {
  double c = 0;
  for (size_t i = 0; i < x1.size(); ++i) {
    const double r = sampson(E, x1[i], x2[i]);
    const double wi = w ? (*w)[i] : 1.0;
    c += wi * (scale > 0 ? 0.5 * scale * scale * std::log1p(r * r / (scale * scale)) : 0.5 * r * r);
  }
  return c;
}
double rot_angle(const Mat3& A, const Mat3& B) {
  const double c = std::clamp(((A.transpose() * B).trace() - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(c);
}
double dir_angle(const Vec3& a, const Vec3& b) {
  return std::acos(std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0));
}

struct Scene {
  Pose pose;
  std::vector<Vec3> x1, x2;
  std::vector<bool> inlier;
};
// n points in front of both cameras, normalized coordinates, Gaussian noise sigma (normalized units) on x2,
// a fraction of outliers (x2 replaced by a random point in the field of view).
Scene make_scene(std::mt19937& g, int n, double sigma, double outlier_frac) {
  Scene s;
  std::uniform_real_distribution<double> U(-1, 1);
  std::normal_distribution<double> N(0, 1);
  s.pose.R = rot(rand_unit(g) * (10 + 20 * std::abs(U(g))) * kDeg);
  s.pose.t = (Vec3(U(g), 0.3 * U(g), 0.3 * U(g)) + Vec3(0.5, 0, 0)).normalized();
  while ((int)s.x1.size() < n) {
    const Vec3 X(2 * U(g), 2 * U(g), 4 + 3 * std::abs(U(g)));
    const Vec3 Y = s.pose.R * X + s.pose.t;
    if (Y(2) < 0.5) continue;
    Vec3 a = X / X(2), b = Y / Y(2);
    const bool out = std::abs(U(g)) < outlier_frac;
    if (out) {
      b = Vec3(0.7 * U(g), 0.7 * U(g), 1);
    } else {
      b(0) += sigma * N(g);
      b(1) += sigma * N(g);
    }
    s.x1.push_back(a);
    s.x2.push_back(b);
    s.inlier.push_back(!out);
  }
  return s;
}
Pose perturb(const Pose& p, std::mt19937& g, double rot_deg, double t_deg) {
  Pose q;
  q.R = p.R * rot(rand_unit(g) * rot_deg * kDeg);
  Vec3 axis = p.t.cross(rand_unit(g)).normalized();
  q.t = rot(axis * t_deg * kDeg) * p.t;
  return q;
}
Mat3 E_of(const Pose& p) { return skew(p.t.normalized()) * p.R; }
}  // namespace

TEST_CASE("essential Jacobian matches central finite differences") {
  std::mt19937 g(11);
  Scene s = make_scene(g, 30, 1e-2, 0.2);  // noisy: residuals are not zero
  const Pose& P = s.pose;
  double maxerr = 0, maxJ = 0;
  for (int i = 0; i < 30; ++i) {
    double J[5];
    const double r = detail::essential_sampson_jacobian(P.R, P.t, s.x1[i], s.x2[i], J);
    CHECK_NEAR(r, sampson(E_of(P), s.x1[i], s.x2[i]), 1e-12);
    for (int k = 0; k < 5; ++k) {
      const double h = 1e-6;
      double dp[5] = {0, 0, 0, 0, 0}, dm[5] = {0, 0, 0, 0, 0};
      dp[k] = h;
      dm[k] = -h;
      Mat3 Rp, Rm;
      Vec3 tp, tm;
      detail::essential_retract(P.R, P.t, dp, &Rp, &tp);
      detail::essential_retract(P.R, P.t, dm, &Rm, &tm);
      const double fd = (sampson(E_of({Rp, tp}), s.x1[i], s.x2[i]) - sampson(E_of({Rm, tm}), s.x1[i], s.x2[i])) /
                        (2 * h);
      maxerr = std::max(maxerr, std::abs(fd - J[k]));
      maxJ = std::max(maxJ, std::abs(J[k]));
    }
  }
  CHECK_MSG(maxerr < 1e-7 * std::max(1.0, maxJ), "max |J - fd| = %g (max |J| %g)", maxerr, maxJ);
}

TEST_CASE("essential retraction stays on the manifold") {
  std::mt19937 g(12);
  Scene s = make_scene(g, 1, 0, 0);
  const double d[5] = {0.3, -0.2, 0.1, 0.4, -0.5};
  Mat3 R;
  Vec3 t;
  detail::essential_retract(s.pose.R, s.pose.t, d, &R, &t);
  CHECK_NEAR((R.transpose() * R - Mat3::Identity()).norm(), 0.0, 1e-14);
  CHECK_NEAR(R.determinant(), 1.0, 1e-14);
  CHECK_NEAR(t.norm(), 1.0, 1e-14);
  CHECK_NEAR(dir_angle(t, s.pose.t), std::sqrt(0.4 * 0.4 + 0.5 * 0.5), 1e-12);
}

TEST_CASE("fundamental Jacobian matches central finite differences") {
  std::mt19937 g(13);
  Scene s = make_scene(g, 30, 1e-2, 0.2);
  const Mat3 U = rot(rand_unit(g) * 0.7), V = rot(rand_unit(g) * 1.3);
  const double sv = 0.6;
  auto Fof = [](const Mat3& U_, double s_, const Mat3& V_) {
    return Mat3(U_ * Eigen::Vector3d(1, s_, 0).asDiagonal() * V_.transpose());
  };
  double maxerr = 0, maxJ = 0;
  for (int i = 0; i < 30; ++i) {
    double J[7];
    const double r = detail::fundamental_sampson_jacobian(U, sv, V, s.x1[i], s.x2[i], J);
    CHECK_NEAR(r, sampson(Fof(U, sv, V), s.x1[i], s.x2[i]), 1e-12);
    for (int k = 0; k < 7; ++k) {
      const double h = 1e-6;
      double dp[7] = {0}, dm[7] = {0};
      dp[k] = h;
      dm[k] = -h;
      Mat3 Up, Um, Vp, Vm;
      double sp, sm;
      detail::fundamental_retract(U, sv, V, dp, &Up, &sp, &Vp);
      detail::fundamental_retract(U, sv, V, dm, &Um, &sm, &Vm);
      const double fd =
          (sampson(Fof(Up, sp, Vp), s.x1[i], s.x2[i]) - sampson(Fof(Um, sm, Vm), s.x1[i], s.x2[i])) / (2 * h);
      maxerr = std::max(maxerr, std::abs(fd - J[k]));
      maxJ = std::max(maxJ, std::abs(J[k]));
    }
  }
  CHECK_MSG(maxerr < 1e-7 * std::max(1.0, maxJ), "max |J - fd| = %g (max |J| %g)", maxerr, maxJ);
}

TEST_CASE("refine_essential: perturbed pose on noisy data converges near the truth") {
  std::mt19937 g(21);
  for (int trial = 0; trial < 10; ++trial) {
    Scene s = make_scene(g, 300, 1e-3, 0.0);  // ~1 px at f = 1000
    Pose p0 = perturb(s.pose, g, 1.0 + 2.0 * (trial % 3) / 2.0, 3.0);
    Pose p = p0;
    RefineOptions opt;
    opt.max_iterations = 20;
    const double c0 = cost(E_of(p0), s.x1, s.x2, 0);
    const int it = refine_essential(s.x1.data(), s.x2.data(), nullptr, 300, opt, &p);
    const double c1 = cost(E_of(p), s.x1, s.x2, 0);
    const double ct = cost(E_of(s.pose), s.x1, s.x2, 0);
    CHECK(it >= 1 && it <= 20);
    CHECK(c1 < c0);
    CHECK_MSG(c1 <= ct * (1 + 1e-9), "refined cost %g above the true pose's %g", c1, ct);  // the LS optimum
    CHECK(rot_angle(p.R, s.pose.R) < rot_angle(p0.R, s.pose.R));
    CHECK_MSG(rot_angle(p.R, s.pose.R) < 0.3 * kDeg, "rotation error %g deg", rot_angle(p.R, s.pose.R) / kDeg);
    CHECK_MSG(dir_angle(p.t, s.pose.t) < 2.0 * kDeg, "translation error %g deg", dir_angle(p.t, s.pose.t) / kDeg);
    CHECK(dir_angle(p.t, s.pose.t) < dir_angle(p0.t, s.pose.t));
    CHECK_NEAR(p.t.norm(), 1.0, 1e-12);
    CHECK_NEAR((p.R.transpose() * p.R - Mat3::Identity()).norm(), 0.0, 1e-12);
    CHECK_NEAR(p.R.determinant(), 1.0, 1e-12);
  }
}

TEST_CASE("refine_essential: exact data converges to the exact pose") {
  std::mt19937 g(22);
  Scene s = make_scene(g, 100, 0.0, 0.0);
  Pose p = perturb(s.pose, g, 2.0, 2.0);
  RefineOptions opt;
  opt.max_iterations = 30;
  refine_essential(s.x1.data(), s.x2.data(), nullptr, 100, opt, &p);
  CHECK_MSG(rot_angle(p.R, s.pose.R) < 1e-8, "rotation error %g rad", rot_angle(p.R, s.pose.R));
  CHECK_MSG(dir_angle(p.t, s.pose.t) < 1e-8, "translation error %g rad", dir_angle(p.t, s.pose.t));
}

TEST_CASE("refine_essential: outliers with the Cauchy loss, and with zero weights") {
  std::mt19937 g(23);
  for (int trial = 0; trial < 5; ++trial) {
    Scene s = make_scene(g, 400, 1e-3, 0.3);
    Pose p0 = perturb(s.pose, g, 2.0, 3.0);
    RefineOptions opt;
    opt.max_iterations = 30;
    opt.loss_scale = 2e-3;
    Pose p = p0;
    refine_essential(s.x1.data(), s.x2.data(), nullptr, 400, opt, &p);
    CHECK(cost(E_of(p), s.x1, s.x2, opt.loss_scale) < cost(E_of(p0), s.x1, s.x2, opt.loss_scale));
    CHECK_MSG(rot_angle(p.R, s.pose.R) < 0.3 * kDeg, "Cauchy: rotation error %g deg",
              rot_angle(p.R, s.pose.R) / kDeg);
    CHECK_MSG(dir_angle(p.t, s.pose.t) < 2.0 * kDeg, "Cauchy: translation error %g deg",
              dir_angle(p.t, s.pose.t) / kDeg);

    // Least squares with the outliers weighted 0 (and the inliers weighted 2: weights scale, not shift, the cost).
    std::vector<double> w(400);
    for (int i = 0; i < 400; ++i) w[i] = s.inlier[i] ? 2.0 : 0.0;
    RefineOptions ls;
    ls.max_iterations = 30;
    Pose q = p0;
    refine_essential(s.x1.data(), s.x2.data(), w.data(), 400, ls, &q);
    CHECK(cost(E_of(q), s.x1, s.x2, 0, &w) < cost(E_of(p0), s.x1, s.x2, 0, &w));
    CHECK_MSG(rot_angle(q.R, s.pose.R) < 0.3 * kDeg, "weights: rotation error %g deg",
              rot_angle(q.R, s.pose.R) / kDeg);
    CHECK_MSG(dir_angle(q.t, s.pose.t) < 2.0 * kDeg, "weights: translation error %g deg",
              dir_angle(q.t, s.pose.t) / kDeg);
  }
}

TEST_CASE("refine_essential: never raises the cost, degenerate inputs are left alone") {
  std::mt19937 g(24);
  Scene s = make_scene(g, 50, 1e-3, 0.0);
  RefineOptions opt;
  // Starting at an optimum already: the pose may only move to a strictly lower cost.
  Pose p = s.pose;
  refine_essential(s.x1.data(), s.x2.data(), nullptr, 50, opt, &p);
  Pose q = p;
  refine_essential(s.x1.data(), s.x2.data(), nullptr, 50, opt, &q);
  CHECK(cost(E_of(q), s.x1, s.x2, 0) <= cost(E_of(p), s.x1, s.x2, 0));
  // n = 0, zero iterations, zero translation: untouched.
  Pose z = s.pose;
  z.t *= 3.0;
  CHECK(refine_essential(s.x1.data(), s.x2.data(), nullptr, 0, opt, &z) == 0);
  CHECK(z.t == s.pose.t * 3.0);
  RefineOptions none;
  none.max_iterations = 0;
  CHECK(refine_essential(s.x1.data(), s.x2.data(), nullptr, 50, none, &z) == 0);
  Pose zt;
  zt.t.setZero();
  CHECK(refine_essential(s.x1.data(), s.x2.data(), nullptr, 50, opt, &zt) == 0);
  CHECK(zt.R == Mat3::Identity() && zt.t == Vec3::Zero());
  // All weights zero: nothing to fit.
  std::vector<double> w0(50, 0.0);
  Pose pw = perturb(s.pose, g, 2, 2), pw0 = pw;
  refine_essential(s.x1.data(), s.x2.data(), w0.data(), 50, opt, &pw);
  CHECK(pw.R == pw0.R && pw.t == pw0.t);
}

namespace {
// A conditioned-pixel F: K2^-T E K1^-1 for image points that are pixel coordinates scaled by 1/f.
struct FScene {
  Mat3 F;
  std::vector<Vec3> x1, x2;
  std::vector<bool> inlier;
};
FScene make_fscene(std::mt19937& g, int n, double sigma, double outlier_frac) {
  Scene s = make_scene(g, n, 0.0, 0.0);
  std::uniform_real_distribution<double> U(-1, 1);
  std::normal_distribution<double> N(0, 1);
  // Intrinsics (in units where the image is ~[-1, 1]^2): different focal lengths, offset principal points.
  Mat3 K1, K2;
  K1 << 1.1, 0.0, 0.05, 0, 1.1, -0.03, 0, 0, 1;
  K2 << 0.9, 0.001, -0.02, 0, 0.95, 0.04, 0, 0, 1;
  FScene f;
  f.F = K2.inverse().transpose() * E_of(s.pose) * K1.inverse();
  f.F /= f.F.norm();
  for (int i = 0; i < n; ++i) {
    Vec3 a = K1 * s.x1[i], b = K2 * s.x2[i];
    const bool out = std::abs(U(g)) < outlier_frac;
    if (out) {
      b = Vec3(0.7 * U(g), 0.7 * U(g), 1);
    } else {
      b(0) += sigma * N(g);
      b(1) += sigma * N(g);
    }
    f.x1.push_back(a);
    f.x2.push_back(b);
    f.inlier.push_back(!out);
  }
  return f;
}
Mat3 perturb_f(const Mat3& F, std::mt19937& g, double deg, double ds) {
  Eigen::JacobiSVD<Mat3> svd(F, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Vec3 sv = svd.singularValues();
  Mat3 U = svd.matrixU() * rot(rand_unit(g) * deg * kDeg);
  Mat3 V = svd.matrixV() * rot(rand_unit(g) * deg * kDeg);
  Mat3 Fp = U * Vec3(sv(0), sv(1) * (1 + ds), 0).asDiagonal() * V.transpose();
  return Fp / Fp.norm();
}
double sv_ratio(const Mat3& F) {
  Eigen::JacobiSVD<Mat3> svd(F);
  return svd.singularValues()(2) / svd.singularValues()(0);
}
}  // namespace

TEST_CASE("refine_fundamental: perturbed F converges, rank 2 exactly, cost reduced") {
  std::mt19937 g(31);
  for (int trial = 0; trial < 8; ++trial) {
    FScene s = make_fscene(g, 300, 1e-3, 0.0);
    const Mat3 F0 = perturb_f(s.F, g, 1.0, 0.05);
    Mat3 F = F0;
    RefineOptions opt;
    opt.max_iterations = 30;
    const int it = refine_fundamental(s.x1.data(), s.x2.data(), nullptr, 300, opt, &F);
    CHECK(it >= 1);
    CHECK(cost(F, s.x1, s.x2, 0) < cost(F0, s.x1, s.x2, 0));
    CHECK_MSG(cost(F, s.x1, s.x2, 0) <= cost(s.F, s.x1, s.x2, 0) * (1 + 1e-9), "refined %g, true %g",
              cost(F, s.x1, s.x2, 0), cost(s.F, s.x1, s.x2, 0));
    CHECK_MSG(sv_ratio(F) < 1e-14, "sigma3/sigma1 = %g", sv_ratio(F));
    CHECK_NEAR(F.norm(), 1.0, 1e-12);
    CHECK(F.allFinite());
  }
}

TEST_CASE("refine_fundamental: exact data recovers F exactly; outliers with the Cauchy loss") {
  std::mt19937 g(32);
  {
    FScene s = make_fscene(g, 100, 0.0, 0.0);
    Mat3 F = perturb_f(s.F, g, 1.0, 0.05);
    RefineOptions opt;
    opt.max_iterations = 40;
    refine_fundamental(s.x1.data(), s.x2.data(), nullptr, 100, opt, &F);
    const double sign = F.cwiseProduct(s.F).sum() < 0 ? -1 : 1;
    CHECK_MSG((sign * F - s.F).norm() < 1e-8, "|F - F_true| = %g", (sign * F - s.F).norm());
    CHECK(sv_ratio(F) < 1e-14);
  }
  for (int trial = 0; trial < 4; ++trial) {
    FScene s = make_fscene(g, 400, 1e-3, 0.3);
    const Mat3 F0 = perturb_f(s.F, g, 1.0, 0.05);
    Mat3 F = F0;
    RefineOptions opt;
    opt.max_iterations = 40;
    opt.loss_scale = 2e-3;
    refine_fundamental(s.x1.data(), s.x2.data(), nullptr, 400, opt, &F);
    CHECK(cost(F, s.x1, s.x2, opt.loss_scale) < cost(F0, s.x1, s.x2, opt.loss_scale));
    CHECK(sv_ratio(F) < 1e-14);
    // Inlier residuals of the refined F are at the noise level.
    double mean_in = 0;
    int nin = 0;
    for (int i = 0; i < 400; ++i)
      if (s.inlier[i]) {
        mean_in += std::abs(sampson(F, s.x1[i], s.x2[i]));
        ++nin;
      }
    mean_in /= nin;
    CHECK_MSG(mean_in < 1.5e-3, "mean inlier |Sampson| %g", mean_in);
  }
}

TEST_CASE("refine_fundamental: a not-quite-rank-2 input, degenerate inputs") {
  std::mt19937 g(33);
  FScene s = make_fscene(g, 100, 1e-3, 0.0);
  Mat3 F = perturb_f(s.F, g, 1.0, 0.0);
  Eigen::JacobiSVD<Mat3> svd(F, Eigen::ComputeFullU | Eigen::ComputeFullV);
  F = svd.matrixU() * Vec3(svd.singularValues()(0), svd.singularValues()(1), 1e-3).asDiagonal() *
      svd.matrixV().transpose();  // rank 3
  Mat3 F0 = F;
  RefineOptions opt;
  refine_fundamental(s.x1.data(), s.x2.data(), nullptr, 100, opt, &F);
  CHECK(F != F0);
  CHECK(sv_ratio(F) < 1e-14);
  CHECK(cost(F, s.x1, s.x2, 0) < cost(F0, s.x1, s.x2, 0));
  Mat3 Z = Mat3::Zero();
  CHECK(refine_fundamental(s.x1.data(), s.x2.data(), nullptr, 100, opt, &Z) == 0);
  CHECK(Z == Mat3::Zero());
  Mat3 Fn = F0;
  CHECK(refine_fundamental(s.x1.data(), s.x2.data(), nullptr, 0, opt, &Fn) == 0);
  CHECK(Fn == F0);
}

TEST_CASE("the refiners do not allocate on the heap") {
  std::mt19937 g(42);
  Scene s = make_scene(g, 500, 1e-3, 0.2);
  FScene f = make_fscene(g, 500, 1e-3, 0.2);
  Pose p = perturb(s.pose, g, 2.0, 2.0);
  Mat3 F = perturb_f(f.F, g, 1.0, 0.05);
  RefineOptions opt;
  opt.loss_scale = 2e-3;
  {
    const long b0 = g_allocations.load();
    std::vector<int>* v = new std::vector<int>(10);
    delete v;
    CHECK(g_allocations.load() >= b0 + 2);  // the counter does see allocations
  }
  const long before = g_allocations.load();
  refine_essential(s.x1.data(), s.x2.data(), nullptr, 500, opt, &p);
  refine_fundamental(f.x1.data(), f.x2.data(), nullptr, 500, opt, &F);
  CHECK_MSG(g_allocations.load() == before, "%ld allocations", g_allocations.load() - before);
}

TEST_CASE("timing: refine_essential on 1000 points (printed)") {
  std::mt19937 g(41);
  Scene s = make_scene(g, 1000, 1e-3, 0.2);
  RefineOptions opt;
  opt.max_iterations = 10;
  opt.loss_scale = 2e-3;
  const int reps = 200;
  int iters = 0;
  Pose start = perturb(s.pose, g, 2.0, 2.0);
  auto t0 = std::chrono::steady_clock::now();
  for (int r = 0; r < reps; ++r) {
    Pose p = start;
    iters += refine_essential(s.x1.data(), s.x2.data(), nullptr, 1000, opt, &p);
  }
  auto t1 = std::chrono::steady_clock::now();
  const double us = std::chrono::duration<double, std::micro>(t1 - t0).count() / reps;
  std::printf("  refine_essential, 1000 points, Cauchy, max 10 it: %.1f us/call (%.1f iterations, %.2f us/it)\n",
              us, double(iters) / reps, us * reps / iters);
  FScene f = make_fscene(g, 1000, 1e-3, 0.2);
  Mat3 F0 = perturb_f(f.F, g, 1.0, 0.05);
  iters = 0;
  t0 = std::chrono::steady_clock::now();
  for (int r = 0; r < reps; ++r) {
    Mat3 F = F0;
    iters += refine_fundamental(f.x1.data(), f.x2.data(), nullptr, 1000, opt, &F);
  }
  t1 = std::chrono::steady_clock::now();
  const double usf = std::chrono::duration<double, std::micro>(t1 - t0).count() / reps;
  std::printf("  refine_fundamental, 1000 points, Cauchy, max 10 it: %.1f us/call (%.1f iterations)\n", usf,
              double(iters) / reps);
  CHECK(us > 0);
}

TEST_MAIN()
