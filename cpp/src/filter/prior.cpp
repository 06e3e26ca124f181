#include "nefsac/filter/prior.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#endif
#if defined(__GNUC__)  // GCC and Clang: the three vectors become opaque register values (an empty asm)
#define NEFSAC_IN_REGISTERS(a, b, c) __asm__("" : "+x"(a), "+x"(b), "+x"(c))
#else
#define NEFSAC_IN_REGISTERS(a, b, c) ((void)0)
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
constexpr int kLanes = 8;   // points per vector; the activations' rows are padded to whole tiles
constexpr int kTile = 24;   // points per product tile (three AVX2 vectors)

// out (C x np) = W (C x C, row-major) * in (C x np), rows of `in` and `out` one channel over the points (stride
// np, a multiple of kTile). AVX2: for each tile of 24 points (its 32 input rows, 3 KB at C = 32, stay in L1 across
// the output channels), tiles of 4 output channels: 12 accumulators, each k three loads of 8 inputs and four
// broadcasts of W for 12 FMAs. The 4 x 16 tile it replaced (session 23) took 12 loads for 8 FMAs (GCC folds the
// input loads into the FMAs' operands) and streamed the whole input from L2 once per channel tile; this one is
// 1.4x faster for the whole network (n = 1,000, interleaved: median 1,089 -> 764 us), and the inputs kept in
// registers (below) another 1.4x for the product alone (best 40 -> 28 us a layer at n = 1,000: ~80% of the peak).
// Also adds each output channel's sum over the first n points to sums[c] (the context normalisation's mean), so
// the normalisation reads each row twice (deviation, then the affine map and ReLU) instead of three times.
// lane_sums: scratch of C x kLanes floats.
void channel_product(const float* W, const float* in, float* out, int C, int n, int np, double* sums,
                     float* lane_sums) {
  int c0 = 0;
#if defined(__AVX2__) && defined(__FMA__)
  const int C4 = C / 4 * 4;
  alignas(32) float part[4][kTile];
  std::fill(lane_sums, lane_sums + size_t(C4) * kLanes, 0.0f);
  for (int j = 0; j < np; j += kTile) {
    const int valid = std::min(kTile, n - j);  // points of this tile that count in the sums (> 0: np < n + kTile)
    for (int c = 0; c < C4; c += 4) {
      const float* w0 = W + size_t(c) * C;
      __m256 a0 = _mm256_setzero_ps(), b0 = a0, d0 = a0, a1 = a0, b1 = a0, d1 = a0;
      __m256 a2 = a0, b2 = a0, d2 = a0, a3 = a0, b3 = a0, d3 = a0;
      const float* x = in + j;
      for (int k = 0; k < C; ++k, x += np) {
        __m256 x0 = _mm256_loadu_ps(x), x1 = _mm256_loadu_ps(x + 8), x2 = _mm256_loadu_ps(x + 16);
        // Opaque to the compiler from here: GCC would otherwise fold the three loads into each of the 12 FMAs'
        // operands (16 loads for 12 FMAs, past the two loads a cycle; 7 with the inputs in registers).
        NEFSAC_IN_REGISTERS(x0, x1, x2);
        __m256 w = _mm256_broadcast_ss(w0 + k);
        a0 = _mm256_fmadd_ps(w, x0, a0); b0 = _mm256_fmadd_ps(w, x1, b0); d0 = _mm256_fmadd_ps(w, x2, d0);
        w = _mm256_broadcast_ss(w0 + C + k);
        a1 = _mm256_fmadd_ps(w, x0, a1); b1 = _mm256_fmadd_ps(w, x1, b1); d1 = _mm256_fmadd_ps(w, x2, d1);
        w = _mm256_broadcast_ss(w0 + 2 * C + k);
        a2 = _mm256_fmadd_ps(w, x0, a2); b2 = _mm256_fmadd_ps(w, x1, b2); d2 = _mm256_fmadd_ps(w, x2, d2);
        w = _mm256_broadcast_ss(w0 + 3 * C + k);
        a3 = _mm256_fmadd_ps(w, x0, a3); b3 = _mm256_fmadd_ps(w, x1, b3); d3 = _mm256_fmadd_ps(w, x2, d3);
      }
      float* o = out + size_t(c) * np + j;
      _mm256_storeu_ps(o, a0); _mm256_storeu_ps(o + 8, b0); _mm256_storeu_ps(o + 16, d0); o += np;
      _mm256_storeu_ps(o, a1); _mm256_storeu_ps(o + 8, b1); _mm256_storeu_ps(o + 16, d1); o += np;
      _mm256_storeu_ps(o, a2); _mm256_storeu_ps(o + 8, b2); _mm256_storeu_ps(o + 16, d2); o += np;
      _mm256_storeu_ps(o, a3); _mm256_storeu_ps(o + 8, b3); _mm256_storeu_ps(o + 16, d3);
      if (valid == kTile) {  // the tile's sums per channel, 8 lanes each (reduced after the product)
        float* sv = lane_sums + size_t(c) * kLanes;
        _mm256_storeu_ps(sv, _mm256_add_ps(_mm256_loadu_ps(sv), _mm256_add_ps(_mm256_add_ps(a0, b0), d0)));
        _mm256_storeu_ps(sv + 8, _mm256_add_ps(_mm256_loadu_ps(sv + 8), _mm256_add_ps(_mm256_add_ps(a1, b1), d1)));
        _mm256_storeu_ps(sv + 16, _mm256_add_ps(_mm256_loadu_ps(sv + 16), _mm256_add_ps(_mm256_add_ps(a2, b2), d2)));
        _mm256_storeu_ps(sv + 24, _mm256_add_ps(_mm256_loadu_ps(sv + 24), _mm256_add_ps(_mm256_add_ps(a3, b3), d3)));
      } else {  // the last tile: its padded points apart
        _mm256_store_ps(part[0], a0); _mm256_store_ps(part[0] + 8, b0); _mm256_store_ps(part[0] + 16, d0);
        _mm256_store_ps(part[1], a1); _mm256_store_ps(part[1] + 8, b1); _mm256_store_ps(part[1] + 16, d1);
        _mm256_store_ps(part[2], a2); _mm256_store_ps(part[2] + 8, b2); _mm256_store_ps(part[2] + 16, d2);
        _mm256_store_ps(part[3], a3); _mm256_store_ps(part[3] + 8, b3); _mm256_store_ps(part[3] + 16, d3);
        for (int q = 0; q < 4; ++q) {
          float t = 0.0f;
          for (int l = 0; l < valid; ++l) t += part[q][l];
          sums[c + q] += double(t);
        }
      }
    }
  }
  for (int c = 0; c < C4; ++c) {
    double t = 0.0;
    for (int l = 0; l < kLanes; ++l) t += double(lane_sums[size_t(c) * kLanes + l]);
    sums[c] += t;
  }
  c0 = C4;
#endif
  for (int c = c0; c < C; ++c) {  // portable path, and the channels past a multiple of 4
    const float* w = W + size_t(c) * C;
    for (int j = 0; j < np; j += kTile) {
      float acc[kTile] = {};
      for (int k = 0; k < C; ++k) {
        const float* x = in + size_t(k) * np + j;
        for (int l = 0; l < kTile; ++l) acc[l] += w[k] * x[l];
      }
      float* o = out + size_t(c) * np + j;
      float t = 0.0f;
      for (int l = 0; l < kTile; ++l) {
        o[l] = acc[l];
        if (j + l < n) t += acc[l];
      }
      sums[c] += double(t);
    }
  }
}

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
      channel_product(&w_.layer_w[l * size_t(C) * size_t(C)], src, z, C, n, np, sums.data(), lane_sums);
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
