// Robust homography: the 4-point solver as a Problem of Ransac<Problem>, scored on the one-sided transfer error in
// pixels (see estimators/homography.hpp).
#include "nefsac/estimators/homography.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>

#include "nefsac/estimators/prepare.hpp"
#include "nefsac/estimators/problem_base.hpp"
#include "nefsac/estimators/run.hpp"
#include "nefsac/robust/ransac.hpp"
#include "nefsac/solvers/homography.hpp"

namespace nefsac {
namespace {

class HomographyProblem : ProblemBase {
 public:
  static constexpr int kMinimal = 4;
  static constexpr int kNonMinimal = 5;
  static constexpr bool kDegeneracy = false;
  static constexpr bool kPointCheck = false;

  explicit HomographyProblem(const Correspondences& d) : ProblemBase(d) {}

  // The residual (robust/verifier.hpp): the conditioned model in pixels, T2^-1 M T1, and its transfer errors.
  static Mat3 pixel_model(const Correspondences& d, const Mat3& M) { return d.T2.inverse() * M * d.T1; }
  static void residuals_sq(const Mat3& H, const double* x1, const double* y1, const double* x2, const double* y2,
                           int b, double* r2) {
    for (int j = 0; j < b; ++j) r2[j] = homography_transfer_sq(H, x1[j], y1[j], x2[j], y2[j]);
  }

  // Distinct points, no three of them collinear in either image (conditioned coordinates, where the points
  // spread over ~1: a triangle's doubled area under 1e-9 is a line).
  bool sample_ok(const int* idx) const {
    if (!distinct(idx, kMinimal)) return false;
    Vec3 a[4], b[4];
    for (int i = 0; i < 4; ++i) { a[i] = d_.c1(idx[i]); b[i] = d_.c2(idx[i]); }
    static constexpr int tri[4][3] = {{0, 1, 2}, {0, 1, 3}, {0, 2, 3}, {1, 2, 3}};
    for (const auto& t : tri) {
      if (std::abs(a[t[0]].cross(a[t[1]]).dot(a[t[2]])) < 1e-9) return false;
      if (std::abs(b[t[0]].cross(b[t[1]]).dot(b[t[2]])) < 1e-9) return false;
    }
    return true;
  }
  int solve(const int* idx, std::vector<Mat3>* out) {
    gather(idx, kMinimal);
    out->clear();
    Mat3 H;
    if (!solve_homography_4pt(g1_.data(), g2_.data(), &H) || !H.allFinite()) return 0;
    out->push_back(H);
    return 1;
  }
  // Orientation: H c1 = lambda c2 with one sign of lambda on the sample (the points lie on one side of the
  // plane's horizon in both views).
  bool check(const Mat3& H, const int* idx) {
    double s0 = 0.0;
    for (int i = 0; i < kMinimal; ++i) {
      const double s = H.row(2).dot(d_.c1(idx[i]));
      if (i == 0) s0 = s;
      else if (!(s * s0 > 0.0)) return false;
    }
    return true;
  }
  // Weighted DLT on the conditioned points (already Hartley-conditioned for the whole set: no per-fit
  // conditioning), the null vector of the 9 x 9 normal matrix by its symmetric eigensolver (a JacobiSVD of it
  // was most of LO's time).
  bool fit(const int* idx, const double* w, int n, Mat3* H) {
    using Mat9 = Eigen::Matrix<double, 9, 9>;
    using Vec9 = Eigen::Matrix<double, 9, 1>;
    if (n < kMinimal) return false;
    Mat9 A = Mat9::Zero();
    for (int i = 0; i < n; ++i) {
      const Vec3 p = d_.c1(idx[i]), q = d_.c2(idx[i]);
      Vec9 r1, r2;  // rows of the DLT (h = H row-major) for q = (x, y, 1)
      r1 << 0.0, 0.0, 0.0, -p(0), -p(1), -p(2), q(1) * p(0), q(1) * p(1), q(1) * p(2);
      r2 << p(0), p(1), p(2), 0.0, 0.0, 0.0, -q(0) * p(0), -q(0) * p(1), -q(0) * p(2);
      A.selfadjointView<Eigen::Lower>().rankUpdate(r1, w[i]);
      A.selfadjointView<Eigen::Lower>().rankUpdate(r2, w[i]);
    }
    const Eigen::SelfAdjointEigenSolver<Mat9> es(A);  // reads the lower triangle; eigenvalues ascending
    if (es.info() != Eigen::Success) return false;
    const Vec9 ev = es.eigenvalues();
    if (!(ev(1) > 1e-14 * ev(8))) return false;  // the null space must be one-dimensional
    const Vec9 h = es.eigenvectors().col(0);
    *H << h(0), h(1), h(2), h(3), h(4), h(5), h(6), h(7), h(8);
    return H->allFinite();
  }
  // Levenberg-Marquardt on the weighted transfer error of the n points (conditioned coordinates, H(2, 2) = 1),
  // robust by a Cauchy loss at loss_scale (conditioned units); the result kept where it lowers that cost.
  bool refine(const int* idx, const double* w, int n, int iters, double loss_scale, Mat3* H) {
    gather(idx, n);
    Mat3 Hc = *H;
    if (!(std::abs(Hc(2, 2)) > 1e-12 * Hc.norm())) return false;
    Hc /= Hc(2, 2);
    const double s2 = loss_scale > 0.0 ? loss_scale * loss_scale : std::numeric_limits<double>::infinity();
    const Vec3* a = g1_.data();
    const Vec3* b = g2_.data();
    auto cost = [&](const Mat3& M) {
      double c = 0.0;
      for (int i = 0; i < n; ++i) {
        const Vec3 p = M * a[i];
        if (p(2) == 0.0) return std::numeric_limits<double>::infinity();
        const double dx = p(0) / p(2) - b[i](0), dy = p(1) / p(2) - b[i](1), r2 = dx * dx + dy * dy;
        c += w[i] * (std::isfinite(s2) ? s2 * std::log1p(r2 / s2) : r2);
      }
      return c;
    };
    double c0 = cost(Hc), lambda = 1e-3;
    for (int it = 0; it < iters && std::isfinite(c0); ++it) {
      Eigen::Matrix<double, 8, 8> A = Eigen::Matrix<double, 8, 8>::Zero();
      Eigen::Matrix<double, 8, 1> g = Eigen::Matrix<double, 8, 1>::Zero();
      for (int i = 0; i < n; ++i) {
        const Vec3 p = Hc * a[i];
        const double z = p(2), px = p(0) / z, py = p(1) / z;
        const double rx = px - b[i](0), ry = py - b[i](1), r2 = rx * rx + ry * ry;
        const double wi = w[i] * (std::isfinite(s2) ? 1.0 / (1.0 + r2 / s2) : 1.0);  // IRLS weight of the loss
        Eigen::Matrix<double, 8, 1> jx, jy;
        jx << a[i](0) / z, a[i](1) / z, 1.0 / z, 0.0, 0.0, 0.0, -px * a[i](0) / z, -px * a[i](1) / z;
        jy << 0.0, 0.0, 0.0, a[i](0) / z, a[i](1) / z, 1.0 / z, -py * a[i](0) / z, -py * a[i](1) / z;
        A.selfadjointView<Eigen::Lower>().rankUpdate(jx, wi);
        A.selfadjointView<Eigen::Lower>().rankUpdate(jy, wi);
        g.noalias() += wi * (jx * rx + jy * ry);
      }
      A = A.selfadjointView<Eigen::Lower>();
      bool improved = false;
      for (int k = 0; k < 6; ++k) {
        Eigen::Matrix<double, 8, 8> D = A;
        D.diagonal() *= (1.0 + lambda);
        const Eigen::Matrix<double, 8, 1> d = D.ldlt().solve(-g);
        if (!d.allFinite()) break;
        Mat3 C = Hc;
        for (int q = 0; q < 8; ++q) C(q / 3, q % 3) += d(q);
        const double c1 = cost(C);
        if (c1 < c0) {
          improved = c0 - c1 > 1e-8 * c0;  // converged once a step gains under 1e-8 of the cost
          Hc = C; c0 = c1; lambda = std::max(lambda * 0.1, 1e-9);
          break;
        }
        lambda *= 10.0;
      }
      if (!improved) break;
    }
    if (!Hc.allFinite()) return false;
    *H = Hc;
    return true;
  }
};

Mat3 normalized(const Mat3& H) {
  const double h = H(2, 2);
  if (std::abs(h) > 1e-12 * H.norm()) return H / h;
  return H / H.norm();
}

}  // namespace

HomographyResult estimate_homography(const PairInput& in, const RansacOptions& opt) {
  const auto t0 = Clock::now();
  HomographyResult out;
  out.inliers.assign(size_t(std::max(in.n, 0)), 0);
  if (in.n < HomographyProblem::kMinimal + 1) {  // 4 points always fit: a fifth must verify the model
    out.reason = Reason::TooFewPoints;
    return out;
  }
  Rng rng(opt.seed);
  Correspondences d;
  prepare_correspondences(in, hartley_conditioning(in.x1, in.n), hartley_conditioning(in.x2, in.n), rng, &d);
  if (input_degenerate(d, opt.threshold)) {  // coincident or collinear points in an image: H is not defined
    out.reason = Reason::DegenerateInput;
    out.stats.seconds_total = seconds_since(t0);
    return out;
  }
  HomographyProblem problem(d);
  Result res;
  run_robust(problem, in, d, opt, rng, nullptr, 1.0, &res);
  out.stats = res.stats;
  out.reason = res.reason;
  out.cost = res.cost;
  if (res.inliers.empty()) { out.stats.seconds_total = seconds_since(t0); return out; }
  out.H = normalized(HomographyProblem::pixel_model(d, res.model));
  res.success = res.num_inliers >= HomographyProblem::kMinimal + 1 && out.H.allFinite();
  if (!res.success) res.reason = Reason::NoModel;
  to_caller_order(d, &res);
  out.inliers = std::move(res.inliers);
  out.num_inliers = res.num_inliers;
  out.success = res.success;
  out.reason = res.reason;
  out.stats.seconds_total = seconds_since(t0);
  return out;
}

std::vector<HomographyResult> estimate_homography_batch(const std::vector<PairInput>& in, const RansacOptions& opt,
                                                        int threads) {
  std::vector<HomographyResult> out(in.size());
  parallel_for(in.size(), threads, [&](size_t i) { out[i] = estimate_homography(in[i], opt); });
  return out;
}

}  // namespace nefsac
