// The correspondence prior's channel products (see nefsac/filter/prior.hpp), compiled once per instruction-set
// level (cpp/src/filter/kernels/network_<level>.cpp includes this file in the level's namespace, NEFSAC_KNS).
// The v3 stack's levels all run the AVX2 kernel (bit-identical logits); the generic level the portable loop below.
#ifndef NEFSAC_KNS
#error "define NEFSAC_KNS before including prior_kernels.inc"
#endif
#include <algorithm>
#include <cstddef>

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#endif
#if defined(__GNUC__)  // GCC and Clang: the three vectors become opaque register values (an empty asm)
#define NEFSAC_IN_REGISTERS(a, b, c) __asm__("" : "+x"(a), "+x"(b), "+x"(c))
#else
#define NEFSAC_IN_REGISTERS(a, b, c) ((void)0)
#endif

namespace nefsac {
namespace kernels {
namespace NEFSAC_KNS {
namespace {
constexpr int kLanes = 8;   // points per vector; the activations' rows are padded to whole tiles
constexpr int kTile = 24;   // points per product tile (three AVX2 vectors)
using std::size_t;
}  // namespace

// out (C x np) = W (C x C, row-major) * in (C x np), rows of `in` and `out` one channel over the points (stride
// np, a multiple of kTile). AVX2: for each tile of 24 points (its 32 input rows, 3 KB at C = 32, stay in L1 across
// the output channels), tiles of 4 output channels: 12 accumulators, each k three loads of 8 inputs and four
// broadcasts of W for 12 FMAs (a 4 x 16 tile takes 12 loads for 8 FMAs, GCC folding the input loads into the
// FMAs' operands, and streams the whole input from L2 once per channel tile; this one is 1.4x faster for the whole
// network at n = 1,000), and the inputs kept in registers (below) another 1.4x for the product alone (~80% of the
// peak).
// Also adds each output channel's sum over the first n points to sums[c] (the context normalisation's mean), so
// the normalisation reads each row twice (deviation, then the affine map and ReLU) instead of three times.
// lane_sums: scratch of C x kLanes floats.
void prior_channel_product(const float* W, const float* in, float* out, int C, int n, int np, double* sums,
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


}  // namespace NEFSAC_KNS
}  // namespace kernels
}  // namespace nefsac
