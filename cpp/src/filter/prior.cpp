#include "nefsac/filter/prior.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#endif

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
constexpr int kLanes = 16;  // points per tile: two AVX2 float vectors (the loops below are written for the
                            // compiler's vectoriser: fixed-width inner loops over contiguous points)

// out (C x np) = W (C x C, row-major) * in (C x np); rows of `in` and `out` hold one channel over the points
// (stride np, a multiple of kLanes). AVX2: tiles of 4 output channels x 16 points, 8 vector accumulators, each k
// two loads of 8 input values and 4 broadcasts of W.
void channel_product(const float* W, const float* in, float* out, int C, int np) {
  int c = 0;
#if defined(__AVX2__) && defined(__FMA__)
  for (; c + 4 <= C; c += 4) {
    const float* w0 = W + size_t(c) * C;
    for (int j = 0; j < np; j += kLanes) {
      __m256 a0 = _mm256_setzero_ps(), b0 = a0, a1 = a0, b1 = a0, a2 = a0, b2 = a0, a3 = a0, b3 = a0;
      for (int k = 0; k < C; ++k) {
        const float* x = in + size_t(k) * np + j;
        const __m256 x0 = _mm256_loadu_ps(x), x1 = _mm256_loadu_ps(x + 8);
        __m256 w = _mm256_broadcast_ss(w0 + k);
        a0 = _mm256_fmadd_ps(w, x0, a0); b0 = _mm256_fmadd_ps(w, x1, b0);
        w = _mm256_broadcast_ss(w0 + C + k);
        a1 = _mm256_fmadd_ps(w, x0, a1); b1 = _mm256_fmadd_ps(w, x1, b1);
        w = _mm256_broadcast_ss(w0 + 2 * C + k);
        a2 = _mm256_fmadd_ps(w, x0, a2); b2 = _mm256_fmadd_ps(w, x1, b2);
        w = _mm256_broadcast_ss(w0 + 3 * C + k);
        a3 = _mm256_fmadd_ps(w, x0, a3); b3 = _mm256_fmadd_ps(w, x1, b3);
      }
      float* o = out + size_t(c) * np + j;
      _mm256_storeu_ps(o, a0); _mm256_storeu_ps(o + 8, b0);
      _mm256_storeu_ps(o + np, a1); _mm256_storeu_ps(o + np + 8, b1);
      _mm256_storeu_ps(o + 2 * size_t(np), a2); _mm256_storeu_ps(o + 2 * size_t(np) + 8, b2);
      _mm256_storeu_ps(o + 3 * size_t(np), a3); _mm256_storeu_ps(o + 3 * size_t(np) + 8, b3);
    }
  }
#endif
  for (; c < C; ++c) {  // portable path, and widths that are not a multiple of 4
    const float* w = W + size_t(c) * C;
    for (int j = 0; j < np; j += kLanes) {
      float acc[kLanes] = {};
      for (int k = 0; k < C; ++k) {
        const float* x = in + size_t(k) * np + j;
        for (int l = 0; l < kLanes; ++l) acc[l] += w[k] * x[l];
      }
      float* o = out + size_t(c) * np + j;
      for (int l = 0; l < kLanes; ++l) o[l] = acc[l];
    }
  }
}
// Sum of v[i] (center = 0) or of (v[i] - center)^2 over n values, in 16 independent partial sums (a single
// running sum is one dependent add per value: ~4 cycles each, most of the network's time).
float row_sum(const float* v, int n, float center) {
  float part[kLanes] = {};
  int i = 0;
  const bool squares = center != 0.0f;
  for (; i + kLanes <= n; i += kLanes) {
    if (squares) {
      for (int l = 0; l < kLanes; ++l) { const float d = v[i + l] - center; part[l] += d * d; }
    } else {
      for (int l = 0; l < kLanes; ++l) part[l] += v[i + l];
    }
  }
  for (int l = 0; i < n; ++i, ++l) {
    const float d = squares ? (v[i] - center) * (v[i] - center) : v[i];
    part[l] += d;
  }
  float t = 0.0f;
  for (int l = 0; l < kLanes; ++l) t += part[l];
  return t;
}
}  // namespace

void PriorNetwork::logits(const float* pts, int n, float* out) const {
  if (n <= 0) return;
  const int C = w_.width;
  const int np = (n + kLanes - 1) / kLanes * kLanes;  // points padded to whole tiles (the pad is zero, unused)
  // Activations as C rows of np points: the context normalisation's mean and deviation run along rows.
  std::vector<float> x(size_t(C) * np, 0.0f), h(size_t(C) * np, 0.0f), z(size_t(C) * np, 0.0f);
  for (int c = 0; c < C; ++c) {
    const float w0 = w_.in_w[size_t(c) * 4 + 0], w1 = w_.in_w[size_t(c) * 4 + 1];
    const float w2 = w_.in_w[size_t(c) * 4 + 2], w3 = w_.in_w[size_t(c) * 4 + 3], b = w_.in_b[size_t(c)];
    float* xr = &x[size_t(c) * np];
    for (int i = 0; i < n; ++i) {
      const float* p = pts + size_t(i) * 4;
      xr[i] = w0 * p[0] + w1 * p[1] + w2 * p[2] + w3 * p[3] + b;
    }
  }
  const float inv_n = 1.0f / float(n);
  for (int b = 0; b < w_.blocks; ++b) {
    const float* src = x.data();
    for (int j = 0; j < 2; ++j) {
      const size_t l = size_t(2 * b + j);
      channel_product(&w_.layer_w[l * size_t(C) * size_t(C)], src, z.data(), C, np);
      for (int c = 0; c < C; ++c) {
        const float* zr = &z[size_t(c) * np];
        float* hr = &h[size_t(c) * np];
        const float mu = row_sum(zr, n, 0.0f) * inv_n;
        const float var = row_sum(zr, n, mu) * inv_n;  // population variance
        const float a = w_.scale[l * size_t(C) + size_t(c)] / (std::sqrt(var) + 1e-3f);
        const float s = w_.shift[l * size_t(C) + size_t(c)];
        // (z - mu) a, not z a - mu a: a is large where a channel barely varies (1 / 1e-3 at zero spread)
        for (int i = 0; i < n; ++i) hr[i] = std::max((zr[i] - mu) * a + s, 0.0f);
      }
      src = h.data();
    }
    for (size_t q = 0; q < x.size(); ++q) x[q] += h[q];
  }
  for (int i = 0; i < n; ++i) out[i] = w_.out_b;
  for (int c = 0; c < C; ++c) {
    const float wc = w_.out_w[size_t(c)];
    const float* xr = &x[size_t(c) * np];
    for (int i = 0; i < n; ++i) out[i] += wc * xr[i];
  }
}

}  // namespace nefsac
