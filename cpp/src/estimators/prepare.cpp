#include "nefsac/estimators/prepare.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <numeric>
#include <vector>

namespace nefsac {

void prepare_correspondences(const PairInput& in, const Mat3& T1, const Mat3& T2, Rng& rng, Correspondences* d) {
  const int n = in.n;
  d->n = n;
  d->T1 = T1; d->T2 = T2;
  d->original.resize(n);
  std::iota(d->original.begin(), d->original.end(), 0);
  for (int i = n - 1; i > 0; --i) std::swap(d->original[i], d->original[rng.uniform(uint32_t(i + 1))]);
  d->x1.resize(n); d->y1.resize(n); d->x2.resize(n); d->y2.resize(n);
  for (int i = 0; i < n; ++i) {
    const int o = d->original[i];
    d->x1[i] = in.x1[2 * o]; d->y1[i] = in.x1[2 * o + 1];
    d->x2[i] = in.x2[2 * o]; d->y2[i] = in.x2[2 * o + 1];
  }
  d->cond_per_px = 0.25 * (std::abs(T1(0, 0)) + std::abs(T1(1, 1)) + std::abs(T2(0, 0)) + std::abs(T2(1, 1)));
}

namespace {
// Points of a robust statistic: every point up to kRobustSample of them, else an evenly strided subset of that
// size (deterministic; the medians of a conditioning need not be exact, and the cost stays O(kRobustSample) at
// 10^6 points).
constexpr int kRobustSample = 4096;
// The conditioning's medians: at most this many strided points (a median of 256 is within a few percent of the
// full one, and F's conditioning of 1,000 points then costs ~5 us instead of ~15).
constexpr int kConditioningSample = 256;

double median_of(std::vector<double>& v) {
  if (v.empty()) return 0.0;
  const size_t h = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + h, v.end());
  return v[h];
}

// Coincident or collinear within tol pixels (the minor axis' standard deviation under tol), from the covariance
// of the points within `radius` of (cx, cy) (all of them when radius is infinite).
bool spread_degenerate(const std::vector<double>& x, const std::vector<double>& y, const uint8_t* mask, double tol,
                       double cx, double cy, double radius) {
  const int n_all = int(x.size());
  int n = 0;
  double sx = 0, sy = 0;
  const double r2 = radius * radius;
  auto in = [&](int i) {
    if (mask && !mask[i]) return false;
    if (std::isinf(radius)) return true;
    const double dx = x[i] - cx, dy = y[i] - cy;
    return dx * dx + dy * dy <= r2;
  };
  for (int i = 0; i < n_all; ++i) if (in(i)) { sx += x[i]; sy += y[i]; ++n; }
  if (n < 3) return true;
  const double mx = sx / n, my = sy / n;
  double sxx = 0, syy = 0, sxy = 0;
  for (int i = 0; i < n_all; ++i) {
    if (!in(i)) continue;
    const double dx = x[i] - mx, dy = y[i] - my;
    sxx += dx * dx; syy += dy * dy; sxy += dx * dy;
  }
  sxx /= n; syy /= n; sxy /= n;
  const double tr = sxx + syy, det = sxx * syy - sxy * sxy;
  const double disc = std::sqrt(std::max(0.0, 0.25 * tr * tr - det));
  const double l_max = 0.5 * tr + disc, l_min = std::max(0.0, 0.5 * tr - disc);
  return l_max < tol * tol || l_min < std::max(tol * tol, 1e-12 * l_max);
}

// Coincident or collinear within tol pixels. The covariance of all points is the first test; where it says
// degenerate, a far-away point may have dominated it (one point at 1e10 px makes 199 good ones look like a line
// against it), so the verdict stands only if the points within kTrim median distances of the coordinate-wise
// median are degenerate too: an outlier is an outlier, not a verdict on the data.
bool image_degenerate(const std::vector<double>& x, const std::vector<double>& y, const uint8_t* mask, double tol) {
  if (!spread_degenerate(x, y, mask, tol, 0.0, 0.0, std::numeric_limits<double>::infinity())) return false;
  constexpr double kTrim = 10.0;
  const int n_all = int(x.size());
  std::vector<int> idx;
  for (int i = 0; i < n_all; ++i) if (!mask || mask[i]) idx.push_back(i);
  if (idx.size() < 3) return true;
  const size_t step = std::max<size_t>(1, idx.size() / kRobustSample);
  std::vector<double> vx, vy;
  for (size_t k = 0; k < idx.size(); k += step) { vx.push_back(x[size_t(idx[k])]); vy.push_back(y[size_t(idx[k])]); }
  std::vector<double> dist(vx.size());
  const double mx = median_of(vx), my = median_of(vy);
  for (size_t k = 0, j = 0; k < idx.size(); k += step, ++j)
    dist[j] = std::hypot(x[size_t(idx[k])] - mx, y[size_t(idx[k])] - my);
  const double r = median_of(dist);
  // More than half the points coincide (r = 0): the covariance of all points said degenerate, so they are.
  if (!(r > 0.0)) return true;
  return spread_degenerate(x, y, mask, tol, mx, my, kTrim * r);
}
}  // namespace

bool input_degenerate(const Correspondences& d, double tol_px, const uint8_t* mask) {
  return image_degenerate(d.x1, d.y1, mask, tol_px) || image_degenerate(d.x2, d.y2, mask, tol_px);
}

Mat3 hartley_conditioning(const double* x, int n) {
  // Hartley's conditioning with robust statistics: the centre is the coordinate-wise median and the scale puts
  // the median distance from it at sqrt 2 (with the mean and the mean distance, one far-away point, at 1e10 or
  // 1e155 px, would squeeze every other point into a speck). Medians of up to kConditioningSample strided points.
  if (n <= 0) return Mat3::Identity();
  const int step = std::max(1, (n + kConditioningSample - 1) / kConditioningSample);
  std::vector<double> vx, vy;
  vx.reserve(size_t(n / step + 1));
  vy.reserve(size_t(n / step + 1));
  for (int i = 0; i < n; i += step) { vx.push_back(x[2 * i]); vy.push_back(x[2 * i + 1]); }
  const double mx = median_of(vx), my = median_of(vy);
  std::vector<double> dist;
  dist.reserve(vx.size());
  bool finite = true;
  for (int i = 0; i < n; i += step) {
    const double dx = x[2 * i] - mx, dy = x[2 * i + 1] - my;
    const double r = std::sqrt(dx * dx + dy * dy);
    finite = finite && std::isfinite(r);
    dist.push_back(r);
  }
  if (!finite) {  // squares beyond the double range (coordinates over ~1e154): hypot's scaling (~10x slower)
    dist.clear();
    for (int i = 0; i < n; i += step) dist.push_back(std::hypot(x[2 * i] - mx, x[2 * i + 1] - my));
  }
  double d = median_of(dist);
  if (!(d > 1e-12)) {  // more than half the points coincide: the mean distance of the others
    double sum = 0;
    int k = 0;
    for (double v : dist) if (v > 1e-12) { sum += v; ++k; }
    d = k ? sum / k : 0.0;
  }
  const double s = d > 1e-12 && std::isfinite(d) ? std::sqrt(2.0) / d : 1.0;
  Mat3 T;
  T << s, 0, -s * mx, 0, s, -s * my, 0, 0, 1;
  return T;
}

void prosac_order_by_quality(const double* q, const std::vector<int>& original, std::vector<int>* order) {
  // Decreasing quality; ties by the caller's index (a total order: deterministic). A NaN quality (the Python API
  // refuses it; the core may still see one) ranks last, as -inf; -0 and +0 tie. A stable LSD radix sort over a
  // 64-bit key whose integer order is the decreasing order of the quality, its input in increasing caller index
  // (so ties keep that order), passes whose byte is the same for every key skipped: the comparison sort it
  // replaces took 1-2% of an easy PROSAC call on 1,000 points (paired).
  const int n = int(original.size());
  std::vector<uint64_t> key(static_cast<size_t>(n)), key2(static_cast<size_t>(n));
  std::vector<int> at(static_cast<size_t>(n)), at2(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) at[size_t(original[size_t(i)])] = i;  // storage index of each caller index
  for (int j = 0; j < n; ++j) {
    const double qj = q[j] == q[j] ? q[j] + 0.0 : -std::numeric_limits<double>::infinity();  // NaN -> -inf, -0 -> +0
    uint64_t u;
    std::memcpy(&u, &qj, sizeof(u));
    u = (u >> 63) ? ~u : (u | (uint64_t(1) << 63));  // double order as unsigned order
    key[size_t(j)] = ~u;                               // decreasing quality first
  }
  for (int shift = 0; shift < 64; shift += 8) {
    size_t count[257] = {0};
    for (int j = 0; j < n; ++j) ++count[((key[size_t(j)] >> shift) & 0xff) + 1];
    if (n > 0 && count[((key[0] >> shift) & 0xff) + 1] == size_t(n)) continue;  // one byte value: order unchanged
    for (int b = 0; b < 256; ++b) count[b + 1] += count[b];
    for (int j = 0; j < n; ++j) {
      const size_t dst = count[(key[size_t(j)] >> shift) & 0xff]++;
      key2[dst] = key[size_t(j)];
      at2[dst] = at[size_t(j)];
    }
    key.swap(key2);
    at.swap(at2);
  }
  order->swap(at);
}

void make_samplers(const PairInput& in, const Correspondences& d, const RansacOptions& opt, int m,
                   bool ranked, SamplerSet* s) {
  s->prosac = opt.sampler == SamplerKind::Prosac && in.quality != nullptr;
  if (s->prosac) {
    prosac_order_by_quality(in.quality, d.original, &s->prosac_order);
    s->base = std::make_unique<ProsacSampler>(s->prosac_order, m, opt.prosac_growth_max_samples);
  } else {
    s->base = std::make_unique<UniformSampler>(d.n, m);
  }
  s->sampler = s->base.get();
  if (ranked) {
    s->ranked = std::make_unique<RankedSampler>(s->base.get(), nullptr, opt.filter_batch, opt.filter_keep);
    s->sampler = s->ranked.get();
  }
}

void to_caller_order(const Correspondences& d, Result* res) {
  if (!res->success) {
    res->inliers.assign(size_t(d.n), 0);
    res->num_inliers = 0;
    return;
  }
  if (res->inliers.empty()) return;
  std::vector<uint8_t> mask(d.n, 0);
  for (int i = 0; i < d.n; ++i) mask[d.original[i]] = res->inliers[i];
  res->inliers.swap(mask);
}

}  // namespace nefsac
