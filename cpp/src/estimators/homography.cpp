// Robust homography: LO-RANSAC on the 4-point solver with MSAC scoring of the transfer error in pixels.
#include "nefsac/estimators/homography.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "nefsac/parallel.hpp"
#include "nefsac/robust/rng.hpp"
#include "nefsac/solvers/homography.hpp"

namespace nefsac {
namespace {

// Hartley's similarity of n points: centroid to the origin, mean distance sqrt(2). False if they coincide.
bool similarity(const double* x, int n, Mat3* T) {
  double cx = 0.0, cy = 0.0;
  for (int i = 0; i < n; ++i) { cx += x[2 * i]; cy += x[2 * i + 1]; }
  cx /= n;
  cy /= n;
  double d = 0.0;
  for (int i = 0; i < n; ++i) d += std::hypot(x[2 * i] - cx, x[2 * i + 1] - cy);
  d /= n;
  if (!(d > 1e-12) || !std::isfinite(d)) return false;
  const double s = std::sqrt(2.0) / d;
  *T << s, 0.0, -s * cx, 0.0, s, -s * cy, 0.0, 0.0, 1.0;
  return true;
}

struct Scored {
  double cost = std::numeric_limits<double>::infinity();
  int inliers = 0;
};

class Problem {
 public:
  Problem(const double* x1, const double* x2, int n, const HomographyOptions& o, const Mat3& T1, const Mat3& T2)
      : x1_(x1), x2_(x2), n_(n), t2_(o.threshold * o.threshold), T1_(T1), T2_(T2), T1inv_(T1.inverse()),
        T2inv_(T2.inverse()), c1_(n), c2_(n) {
    for (int i = 0; i < n; ++i) {
      c1_[size_t(i)] = T1 * Vec3(x1[2 * i], x1[2 * i + 1], 1.0);
      c2_[size_t(i)] = T2 * Vec3(x2[2 * i], x2[2 * i + 1], 1.0);
    }
  }
  Mat3 to_pixels(const Mat3& Hc) const { return T2inv_ * Hc * T1_; }
  // MSAC cost of a pixel homography; stops once the cost passes `bound` (it cannot be the best then).
  Scored score(const Mat3& H, double bound) const {
    Scored s;
    double c = 0.0;
    for (int i = 0; i < n_; ++i) {
      const double e = homography_transfer_sq(H, x1_[2 * i], x1_[2 * i + 1], x2_[2 * i], x2_[2 * i + 1]);
      if (e <= t2_) { c += e / t2_; ++s.inliers; } else { c += 1.0; }
      if (c > bound) return Scored{};
    }
    s.cost = c;
    return s;
  }
  void mask(const Mat3& H, std::vector<uint8_t>* m) const {
    m->assign(size_t(n_), 0);
    for (int i = 0; i < n_; ++i)
      (*m)[size_t(i)] = homography_transfer_sq(H, x1_[2 * i], x1_[2 * i + 1], x2_[2 * i], x2_[2 * i + 1]) <= t2_;
  }
  // Weighted DLT on the inliers of H (conditioned coordinates): weights 1 - e^2 / t^2.
  bool refit(const Mat3& H, Mat3* Hc) {
    g1_.clear(); g2_.clear(); w_.clear();
    for (int i = 0; i < n_; ++i) {
      const double e = homography_transfer_sq(H, x1_[2 * i], x1_[2 * i + 1], x2_[2 * i], x2_[2 * i + 1]);
      if (e <= t2_) {
        g1_.push_back(c1_[size_t(i)]);
        g2_.push_back(c2_[size_t(i)]);
        w_.push_back(std::max(1.0 - e / t2_, 1e-3));
      }
    }
    if (g1_.size() < 5) return false;
    return fit_homography_linear(g1_.data(), g2_.data(), w_.data(), int(g1_.size()), Hc) && Hc->allFinite();
  }
  // Levenberg-Marquardt on the transfer error of the inliers of the pixel homography H (in conditioned
  // coordinates: the same minimizer, a similarity away), Hc(2, 2) = 1; the refined pixel homography in *out.
  bool refine(const Mat3& H, int iters, Mat3* out) const {
    std::vector<int> in;
    for (int i = 0; i < n_; ++i)
      if (homography_transfer_sq(H, x1_[2 * i], x1_[2 * i + 1], x2_[2 * i], x2_[2 * i + 1]) <= t2_) in.push_back(i);
    if (in.size() < 5) return false;
    Mat3 Hc = T2_ * H * T1inv_;
    if (!(std::abs(Hc(2, 2)) > 1e-12 * Hc.norm())) return false;
    Hc /= Hc(2, 2);
    auto cost = [&](const Mat3& M) {
      double c = 0.0;
      for (int i : in) {
        const Vec3 &a = c1_[size_t(i)], &b = c2_[size_t(i)];
        const Vec3 p = M * a;
        if (p(2) == 0.0) return std::numeric_limits<double>::infinity();
        c += (p(0) / p(2) - b(0)) * (p(0) / p(2) - b(0)) + (p(1) / p(2) - b(1)) * (p(1) / p(2) - b(1));
      }
      return c;
    };
    double c0 = cost(Hc), lambda = 1e-3;
    for (int it = 0; it < iters && std::isfinite(c0); ++it) {
      Eigen::Matrix<double, 8, 8> A = Eigen::Matrix<double, 8, 8>::Zero();
      Eigen::Matrix<double, 8, 1> g = Eigen::Matrix<double, 8, 1>::Zero();
      for (int i : in) {
        const Vec3 &a = c1_[size_t(i)], &b = c2_[size_t(i)];
        const Vec3 p = Hc * a;
        const double w = p(2), px = p(0) / w, py = p(1) / w;
        Eigen::Matrix<double, 8, 1> jx, jy;
        jx << a(0) / w, a(1) / w, 1.0 / w, 0.0, 0.0, 0.0, -px * a(0) / w, -px * a(1) / w;
        jy << 0.0, 0.0, 0.0, a(0) / w, a(1) / w, 1.0 / w, -py * a(0) / w, -py * a(1) / w;
        A.noalias() += jx * jx.transpose() + jy * jy.transpose();
        g.noalias() += jx * (px - b(0)) + jy * (py - b(1));
      }
      bool improved = false;
      for (int k = 0; k < 6 && !improved; ++k) {
        Eigen::Matrix<double, 8, 8> D = A;
        D.diagonal() *= (1.0 + lambda);
        const Eigen::Matrix<double, 8, 1> d = D.ldlt().solve(-g);
        if (!d.allFinite()) break;
        Mat3 C = Hc;
        for (int q = 0; q < 8; ++q) C(q / 3, q % 3) += d(q);
        const double c1 = cost(C);
        if (c1 < c0) { Hc = C; improved = c0 - c1 > 1e-12 * c0; c0 = c1; lambda = std::max(lambda * 0.1, 1e-9); }
        else lambda *= 10.0;
        if (c1 < c0 || improved) break;
      }
      if (!improved) break;
    }
    *out = to_pixels(Hc);
    return out->allFinite();
  }
  bool solve(const int* idx, Mat3* Hc) const {
    Vec3 a[4], b[4];
    for (int k = 0; k < 4; ++k) { a[k] = c1_[size_t(idx[k])]; b[k] = c2_[size_t(idx[k])]; }
    return solve_homography_4pt(a, b, Hc) && Hc->allFinite();
  }

 private:
  const double *x1_, *x2_;
  int n_;
  double t2_;
  Mat3 T1_, T2_, T1inv_, T2inv_;
  std::vector<Vec3> c1_, c2_, g1_, g2_;
  std::vector<double> w_;
};

Mat3 normalized(const Mat3& H) {
  const double h = H(2, 2);
  if (std::abs(h) > 1e-12 * H.norm()) return H / h;
  return H / H.norm();
}

}  // namespace

HomographyResult estimate_homography(const double* x1, const double* x2, int n, const HomographyOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  HomographyResult res;
  res.inliers.assign(size_t(std::max(n, 0)), 0);
  auto done = [&]() {
    res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return res;
  };
  if (n < 5) {  // 4 points always fit: a fifth must verify the model
    res.reason = Reason::TooFewPoints;
    return done();
  }
  Mat3 T1, T2;
  if (!similarity(x1, n, &T1) || !similarity(x2, n, &T2)) {
    res.reason = Reason::DegenerateInput;
    return done();
  }
  Problem p(x1, x2, n, opt, T1, T2);
  Rng rng(opt.seed);
  Mat3 best = Mat3::Identity(), Hc;
  Scored best_s;
  int64_t needed = opt.max_iterations;
  const double log_fail = std::log(std::max(1.0 - opt.confidence, 1e-300));
  int idx[4];
  int64_t it = 0;
  for (; it < opt.max_iterations && (it < opt.min_iterations || it < needed); ++it) {
    for (int k = 0; k < 4; ++k) {
      bool dup;
      do {
        idx[k] = int(rng.uniform(uint32_t(n)));
        dup = false;
        for (int j = 0; j < k; ++j) dup |= idx[j] == idx[k];
      } while (dup);
    }
    if (!p.solve(idx, &Hc)) continue;
    ++res.models;
    Mat3 H = p.to_pixels(Hc);
    Scored s = p.score(H, best_s.cost);
    if (!(s.cost < best_s.cost)) continue;
    // local optimization: weighted DLT refits on the inliers while the cost drops
    for (int r = 0; r < opt.lo_refits; ++r) {
      Mat3 Hr;
      if (!p.refit(H, &Hr)) break;
      const Mat3 Hp = p.to_pixels(Hr);
      const Scored sr = p.score(Hp, s.cost);
      if (!(sr.cost < s.cost)) break;
      H = Hp;
      s = sr;
    }
    if (opt.lo_refits > 0) ++res.lo_runs;
    best = H;
    best_s = s;
    const double w = double(s.inliers) / n;
    const double p4 = w * w * w * w;
    needed = p4 >= 1.0 ? 0 : (p4 <= 0.0 ? opt.max_iterations
                                         : int64_t(std::ceil(log_fail / std::log1p(-p4))));
  }
  res.iterations = it;
  if (!std::isfinite(best_s.cost)) {
    res.reason = Reason::NoModel;
    return done();
  }
  // The final polish: Levenberg-Marquardt on the inliers' transfer error, kept where the MSAC cost does not rise.
  if (opt.lo_refits > 0) {
    Mat3 Hr;
    if (p.refine(best, 10, &Hr)) {
      const Scored sr = p.score(Hr, best_s.cost * (1.0 + 1e-12) + 1e-300);
      if (sr.cost <= best_s.cost) { best = Hr; best_s = sr; }
    }
  }
  res.H = normalized(best);
  res.cost = best_s.cost;
  p.mask(res.H, &res.inliers);
  res.num_inliers = int(std::count(res.inliers.begin(), res.inliers.end(), uint8_t(1)));
  res.success = res.num_inliers >= 5;
  if (!res.success) {
    std::fill(res.inliers.begin(), res.inliers.end(), uint8_t(0));
    res.num_inliers = 0;
    res.reason = Reason::NoModel;
  } else {
    res.reason = (it >= opt.max_iterations && it < needed) ? Reason::MaxIterations : Reason::Converged;
  }
  return done();
}

std::vector<HomographyResult> estimate_homography_batch(const std::vector<HomographyInput>& in,
                                                        const HomographyOptions& opt, int threads) {
  std::vector<HomographyResult> out(in.size());
  parallel_for(in.size(), threads, [&](size_t i) { out[i] = estimate_homography(in[i].x1, in[i].x2, in[i].n, opt); });
  return out;
}

}  // namespace nefsac
