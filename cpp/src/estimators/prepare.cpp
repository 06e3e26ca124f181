#include "nefsac/estimators/prepare.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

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
// Coincident or collinear within tol pixels (the minor axis' standard deviation under tol).
bool image_degenerate(const std::vector<double>& x, const std::vector<double>& y, const uint8_t* mask, double tol) {
  const int n_all = int(x.size());
  int n = 0;
  double mx = 0, my = 0;
  for (int i = 0; i < n_all; ++i) if (!mask || mask[i]) { mx += x[i]; my += y[i]; ++n; }
  if (n < 3) return true;
  mx /= n; my /= n;
  double sxx = 0, syy = 0, sxy = 0;
  for (int i = 0; i < n_all; ++i) {
    if (mask && !mask[i]) continue;
    const double dx = x[i] - mx, dy = y[i] - my;
    sxx += dx * dx; syy += dy * dy; sxy += dx * dy;
  }
  sxx /= n; syy /= n; sxy /= n;
  const double tr = sxx + syy, det = sxx * syy - sxy * sxy;
  const double disc = std::sqrt(std::max(0.0, 0.25 * tr * tr - det));
  const double l_max = 0.5 * tr + disc, l_min = std::max(0.0, 0.5 * tr - disc);
  return l_max < tol * tol || l_min < std::max(tol * tol, 1e-12 * l_max);
}
}  // namespace

bool input_degenerate(const Correspondences& d, double tol_px, const uint8_t* mask) {
  return image_degenerate(d.x1, d.y1, mask, tol_px) || image_degenerate(d.x2, d.y2, mask, tol_px);
}

Mat3 hartley_conditioning(const double* x, int n) {
  double mx = 0, my = 0;
  for (int i = 0; i < n; ++i) { mx += x[2 * i]; my += x[2 * i + 1]; }
  mx /= n; my /= n;
  double dist = 0;
  for (int i = 0; i < n; ++i) {
    const double dx = x[2 * i] - mx, dy = x[2 * i + 1] - my;
    dist += std::sqrt(dx * dx + dy * dy);
  }
  if (!std::isfinite(dist)) {  // squares beyond the double range (coordinates over ~1e154): hypot's scaling
    dist = 0;
    for (int i = 0; i < n; ++i) dist += std::hypot(x[2 * i] - mx, x[2 * i + 1] - my);
  }
  dist /= n;
  const double s = dist > 1e-12 ? std::sqrt(2.0) / dist : 1.0;
  Mat3 T;
  T << s, 0, -s * mx, 0, s, -s * my, 0, 0, 1;
  return T;
}

void make_samplers(const PairInput& in, const Correspondences& d, const RansacOptions& opt, int m,
                   bool ranked, SamplerSet* s) {
  s->prosac = opt.sampler == SamplerKind::Prosac && in.quality != nullptr;
  if (s->prosac) {
    s->prosac_order.resize(d.n);
    const double* q = in.quality;
    const std::vector<int>& orig = d.original;
    // Decreasing quality; ties by the caller's index (deterministic: a total order, so std::sort gives what the
    // stable sort with an indirect comparator gave, at a third of its cost). A NaN quality (the Python API
    // refuses it; the core may still see one) ranks last, as -inf: the comparator stays a strict weak order.
    struct Key { double q; int orig, i; };
    std::vector<Key> keys(size_t(d.n));
    for (int i = 0; i < d.n; ++i) {
      const double qi = q[orig[size_t(i)]];
      keys[size_t(i)] = {qi == qi ? qi : -std::numeric_limits<double>::infinity(), orig[size_t(i)], i};
    }
    std::sort(keys.begin(), keys.end(), [](const Key& a, const Key& b) { return a.q > b.q || (a.q == b.q && a.orig < b.orig); });
    for (int i = 0; i < d.n; ++i) s->prosac_order[size_t(i)] = keys[size_t(i)].i;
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
  if (res->inliers.empty()) return;
  std::vector<uint8_t> mask(d.n, 0);
  for (int i = 0; i < d.n; ++i) mask[d.original[i]] = res->inliers[i];
  res->inliers.swap(mask);
}

}  // namespace nefsac
