#include "nefsac/filter/prior.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>

#include "kernels/kernels.hpp"

namespace nefsac {
namespace {
bool finite(const std::vector<float>& v) {
  for (float x : v)
    if (!std::isfinite(x)) return false;
  return true;
}
}  // namespace

void PriorWeights::check() const {
  if (width < 1 || width > 1024 || blocks < 0 || blocks > 64)
    throw std::invalid_argument("prior: width must be in [1, 1024] and blocks in [0, 64]");
  const size_t C = size_t(width), L = 2 * size_t(blocks);
  if (in_w.size() != C * 4 || in_b.size() != C || layer_w.size() != L * C * C || scale.size() != L * C ||
      shift.size() != L * C || out_w.size() != C)
    throw std::invalid_argument("prior: array sizes do not match width and blocks");
  if (!finite(in_w) || !finite(in_b) || !finite(layer_w) || !finite(scale) || !finite(shift) || !finite(out_w) ||
      !std::isfinite(out_b))
    throw std::invalid_argument("prior: non-finite weights");
}

PriorNetwork::PriorNetwork(PriorWeights w) : w_(std::move(w)) { w_.check(); }

namespace {
constexpr int kLanes = 8;   // points per vector; the activations' rows are padded to whole tiles
constexpr int kTile = 24;   // points per product tile (three AVX2 vectors)

// Sum of (v[i] - center)^2 over n values, in kTile independent partial sums (a single running sum is one
// dependent add per value: ~4 cycles each).
float centered_squares(const float* v, int n, float center) {
  float part[kTile] = {};
  int i = 0;
  for (; i + kTile <= n; i += kTile)
    for (int l = 0; l < kTile; ++l) { const float d = v[i + l] - center; part[l] += d * d; }
  for (int l = 0; i < n; ++i, ++l) { const float d = v[i] - center; part[l] += d * d; }
  float t = 0.0f;
  for (int l = 0; l < kTile; ++l) t += part[l];
  return t;
}

// This thread's activations (three C x np buffers and the row sums' lanes), kept between calls: no allocation
// per estimate once the largest pair (up to the cap in logits) has been seen.
std::vector<float>& scratch() {
  thread_local std::vector<float> s;
  return s;
}
}  // namespace

void PriorNetwork::logits(const float* pts, int n, float* out) const {
  if (n <= 0) return;
  const int C = w_.width;
  const int np = (n + kTile - 1) / kTile * kTile;  // points padded to whole tiles (the pad is finite, unused)
  const size_t plane = size_t(C) * np;
  const size_t need = 3 * plane + size_t(C) * kLanes;
  // Kept for the thread's next call up to 16 MB (n ~ 40,000 at C = 32), as the estimators' other per-thread
  // buffers; a larger pair's activations are freed on return.
  constexpr size_t kKeepFloats = size_t(4) << 20;
  std::vector<float> local;
  std::vector<float>& buf = need <= kKeepFloats ? scratch() : local;
  if (buf.size() < need) buf.resize(need);
  // Activations as C rows of np points: the context normalisation's mean and deviation run along rows.
  float* x = buf.data();
  float* h = x + plane;
  float* z = h + plane;
  float* lane_sums = z + plane;  // C x kLanes partial sums of the product's rows
  for (int c = 0; c < C; ++c) {
    const float w0 = w_.in_w[size_t(c) * 4 + 0], w1 = w_.in_w[size_t(c) * 4 + 1];
    const float w2 = w_.in_w[size_t(c) * 4 + 2], w3 = w_.in_w[size_t(c) * 4 + 3], b = w_.in_b[size_t(c)];
    float* xr = x + size_t(c) * np;
    for (int i = 0; i < n; ++i) {
      const float* p = pts + size_t(i) * 4;
      xr[i] = w0 * p[0] + w1 * p[1] + w2 * p[2] + w3 * p[3] + b;
    }
    for (int i = n; i < np; ++i) xr[i] = 0.0f;
  }
  const float inv_n = 1.0f / float(n);
  std::vector<double> sums(static_cast<size_t>(C));
  for (int b = 0; b < w_.blocks; ++b) {
    const float* src = x;
    for (int j = 0; j < 2; ++j) {
      const size_t l = size_t(2 * b + j);
      std::fill(sums.begin(), sums.end(), 0.0);
      filter_kernels().prior_channel_product(&w_.layer_w[l * size_t(C) * size_t(C)], src, z, C, n, np, sums.data(), lane_sums);
      const bool residual = j == 1;  // the block's second layer adds its output to x in the same pass
      for (int c = 0; c < C; ++c) {
        const float* zr = z + size_t(c) * np;
        const float mu = float(sums[size_t(c)]) * inv_n;
        const float var = centered_squares(zr, n, mu) * inv_n;  // population variance
        const float a = w_.scale[l * size_t(C) + size_t(c)] / (std::sqrt(var) + 1e-3f);
        const float s = w_.shift[l * size_t(C) + size_t(c)];
        // (z - mu) a, not z a - mu a: a is large where a channel barely varies (1 / 1e-3 at zero spread)
        if (residual) {
          float* xr = x + size_t(c) * np;
          for (int i = 0; i < np; ++i) xr[i] += std::max((zr[i] - mu) * a + s, 0.0f);
        } else {
          float* hr = h + size_t(c) * np;
          for (int i = 0; i < np; ++i) hr[i] = std::max((zr[i] - mu) * a + s, 0.0f);
        }
      }
      src = h;
    }
  }
  for (int i = 0; i < n; ++i) out[i] = w_.out_b;
  for (int c = 0; c < C; ++c) {
    const float wc = w_.out_w[size_t(c)];
    const float* xr = x + size_t(c) * np;
    for (int i = 0; i < n; ++i) out[i] += wc * xr[i];
  }
}

}  // namespace nefsac
