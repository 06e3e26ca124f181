// The NeFSAC network's kernels (see nefsac/filter/network.hpp), compiled once per instruction-set level: each
// cpp/src/filter/kernels/network_<level>.cpp defines NEFSAC_KNS (the level's namespace) and includes this file
// under that level's compiler flags. Everything here lives in nefsac::kernels::NEFSAC_KNS or in an unnamed
// namespace, and nothing instantiates a template shared with other files, so that no code compiled for one level
// can be picked by the linker for another (tests/test_cpu_levels.py checks the objects' symbols).
//
// Float32 results are bit-identical across the levels: every output is the same sequence of fused multiply-adds
// (the generic level's through __builtin_fmaf), max-pools are exact, and the only reduction across a vector's
// lanes (the head's output layer) is one sequential chain over the true width.
#ifndef NEFSAC_KNS
#error "define NEFSAC_KNS before including network_kernels.inc"
#endif
#include "nefsac/filter/network.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>

#if defined(__AMX_TILE__) && defined(__AMX_BF16__) && defined(__AVX512BF16__) && defined(__AVX512F__)
#define NEFSAC_HAVE_AMX 1
#endif
// bf16 products: on the AMX tile unit, else with AVX512-BF16's VDPBF16PS (AMD Zen 4, Intel Cooper Lake): the
// same packed operands and float32 accumulation, 32 bf16 multiply-adds per instruction against float32's 16.
#if defined(NEFSAC_HAVE_AMX) || (defined(__AVX512BF16__) && defined(__AVX512F__))
#define NEFSAC_HAVE_BF16 1
#endif

#if defined(__AVX512F__) || (defined(__AVX2__) && defined(__FMA__))
// GCC 12 reports false -Wmaybe-uninitialized positives from inside its own AVX-512 intrinsic headers.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#include <immintrin.h>
#endif

namespace nefsac {
namespace kernels {
namespace NEFSAC_KNS {

#if defined(NEFSAC_HAVE_BF16)
constexpr bool kBf16Compiled = true;
#else
constexpr bool kBf16Compiled = false;
#endif

// The network at this level: weights re-laid out for its vector length, scratch, and the point cache.
class Scorer final : public detail::ScorerBackend {
 public:
  Scorer(const NetworkWeights& w, NetworkPrecision precision);  // w already checked
  bool bf16() const override { return bf16_; }
  void set_points(const float* points, int n) override;
  void score_indices(const int32_t* idx, int B, float* log_score, float* branches) override;
  void score_samples(const float* samples, int B, float* log_score, float* branches) override;
  std::size_t memory_bytes() const override;

 private:
  static constexpr int kChunk = NetworkScorer::kChunk;
  void compute_point_cache(const float* points, int n, float* C, float* tmp) const;
  // With bf16_, runs inside an AmxScope (the tile configuration), which its callers hold for the whole batch.
  void score_chunk(const int32_t* idx, int S, const float* C, float* log_score, float* branches);
  bool flat_maxpool() const;  // mlp2's second layer over a chunk's rows at once

  int m_, w1_, w2_, wh_;      // sample size and true widths
  int orders_ = 2;            // image orders evaluated per sample: 2, or 1 for a point-symmetric model
  int w1p_, w2p_, whp_;       // widths padded to the vector length (zero weights / biases in the padding)
  float aggr_[3];
  // Transposed, padded weights: WT[k * ld + out].
  detail::FloatBuffer w1a_t_[2], b1a_, w1b_t_, b1b_, w2a_lt_, w2a_rt_, b2a_, w2b_t_, b2b_, wfa_t_, bfa_, wfb_, bfb_;
  // Point cache (set_points): per point [f(o=0) | A(o=0) | f(o=1) | A(o=1)], ldc_ floats ([f | A] with f summed
  // over the orders for a point-symmetric model).
  int n_ = 0, ldc_ = 0;
  detail::FloatBuffer cache_, cacheTmp_;
  // Per-chunk scratch.
  detail::FloatBuffer G_, P_, H_, Z_, U_;
  int sp_ = 0;                              // kChunk rounded up to the vector length
  detail::FloatBuffer Lg_, LS_, BR_;        // logits / log-scores / branches of a chunk, by branch
  detail::FloatBuffer locCache_, locTmp_;  // direct path: per-chunk point cache
  std::unique_ptr<int32_t[]> locIdx_;
  // BFloat16 path: the weights in the tile unit's pair-interleaved layout, a chunk's activations in bf16 (rows
  // padded to 16), the float32 outputs of the pooled-half and head products (P_, Uf_), and the 16 x 32 float
  // scratch through which mlp2's second layer goes straight into the max-pool (tileScratch_). kp_: width2 padded
  // to 32 (one tile row). The pooled half of mlp2's first layer and the head's first layer run there too (kp1_:
  // width1 padded to 32).
  bool bf16_ = false;
  int kp_ = 0, kp1_ = 0, rows_ = 0, rowsG_ = 0, rowsZ_ = 0;
  detail::FloatBuffer w2b_bf16_, w2a_rt_bf16_, wfa_bf16_, Hb_, Gb_, Zb_, tileScratch_, Uf_;
};

// ---------------------------------------------------------------------------------------------------------------
// Vector abstraction: L lanes; tiles of up to RMAX rows x CBMAX vectors of accumulators.
// ---------------------------------------------------------------------------------------------------------------
namespace {
#define NEFSAC_INLINE inline __attribute__((always_inline))

#if defined(__AVX512F__)
constexpr int L = 16, CBMAX = 4, RMAX = 5;  // 20 accumulators + 4 weight vectors + broadcast (32 zmm)
using V = __m512;
NEFSAC_INLINE V vload(const float* p) { return _mm512_loadu_ps(p); }
NEFSAC_INLINE void vstore(float* p, V v) { _mm512_storeu_ps(p, v); }
NEFSAC_INLINE V vset1(float x) { return _mm512_set1_ps(x); }
NEFSAC_INLINE V vzero() { return _mm512_setzero_ps(); }
NEFSAC_INLINE V vfma(V a, V b, V c) { return _mm512_fmadd_ps(a, b, c); }
NEFSAC_INLINE V vadd(V a, V b) { return _mm512_add_ps(a, b); }
NEFSAC_INLINE V vmul(V a, V b) { return _mm512_mul_ps(a, b); }
NEFSAC_INLINE V vmax(V a, V b) { return _mm512_max_ps(a, b); }
NEFSAC_INLINE float vsum(V a) { return _mm512_reduce_add_ps(a); }
NEFSAC_INLINE V vmin(V a, V b) { return _mm512_min_ps(a, b); }
NEFSAC_INLINE V vdiv(V a, V b) { return _mm512_div_ps(a, b); }
NEFSAC_INLINE V vabs(V a) { return _mm512_abs_ps(a); }
NEFSAC_INLINE V vsel_ge0(V z, V a, V b) { return _mm512_mask_blend_ps(_mm512_cmp_ps_mask(z, vzero(), _CMP_GE_OQ), b, a); }
NEFSAC_INLINE V vround(V a) { return _mm512_roundscale_ps(a, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC); }
NEFSAC_INLINE V vscale2(V p, V n) { return _mm512_scalef_ps(p, n); }  // p * 2^n, n integral
#elif defined(__AVX2__) && defined(__FMA__)
constexpr int L = 8, CBMAX = 2, RMAX = 5;  // 10 accumulators + 2 weights + broadcast + 2 running max (16 ymm)
// Tiles of 6 rows too (12 accumulators + 2 weights + broadcast: 15 ymm), so that nrows = 5a + 6b leaves no
// partial tile (see tile6_count): on the Zen 3 core a 5- or 6-row tile ran at ~97% of the FMA peak in isolation,
// a 4-row one at ~68%, 2 rows ~50%, 1 row ~30% (8 or fewer independent chains for the 2 FMA pipes).
#define NEFSAC_TILE56 1
using V = __m256;
NEFSAC_INLINE V vload(const float* p) { return _mm256_loadu_ps(p); }
NEFSAC_INLINE void vstore(float* p, V v) { _mm256_storeu_ps(p, v); }
NEFSAC_INLINE V vset1(float x) { return _mm256_set1_ps(x); }
NEFSAC_INLINE V vzero() { return _mm256_setzero_ps(); }
NEFSAC_INLINE V vfma(V a, V b, V c) { return _mm256_fmadd_ps(a, b, c); }
NEFSAC_INLINE V vadd(V a, V b) { return _mm256_add_ps(a, b); }
NEFSAC_INLINE V vmul(V a, V b) { return _mm256_mul_ps(a, b); }
NEFSAC_INLINE V vmax(V a, V b) { return _mm256_max_ps(a, b); }
NEFSAC_INLINE float vsum(V a) {
  __m128 s = _mm_add_ps(_mm256_castps256_ps128(a), _mm256_extractf128_ps(a, 1));
  s = _mm_add_ps(s, _mm_movehl_ps(s, s));
  s = _mm_add_ss(s, _mm_movehdup_ps(s));
  return _mm_cvtss_f32(s);
}
NEFSAC_INLINE V vmin(V a, V b) { return _mm256_min_ps(a, b); }
NEFSAC_INLINE V vdiv(V a, V b) { return _mm256_div_ps(a, b); }
NEFSAC_INLINE V vabs(V a) { return _mm256_andnot_ps(_mm256_set1_ps(-0.f), a); }
NEFSAC_INLINE V vsel_ge0(V z, V a, V b) { return _mm256_blendv_ps(b, a, _mm256_cmp_ps(z, vzero(), _CMP_GE_OQ)); }
NEFSAC_INLINE V vround(V a) { return _mm256_round_ps(a, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC); }
NEFSAC_INLINE V vscale2(V p, V n) {  // p * 2^n for integral n in [-126, 127]
  const __m256i e = _mm256_slli_epi32(_mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)), 23);
  return _mm256_mul_ps(p, _mm256_castsi256_ps(e));
}
#else
// Portable fallback: plain loops, the multiply-adds fused (std::fma) as on the vector levels, so that the results
// are bit-identical to theirs (at the cost of speed where the CPU has no FMA unit).
constexpr int L = 8, CBMAX = 1, RMAX = 4;
struct V { float v[L]; };
NEFSAC_INLINE V vload(const float* p) { V r; for (int i = 0; i < L; ++i) r.v[i] = p[i]; return r; }
NEFSAC_INLINE void vstore(float* p, V a) { for (int i = 0; i < L; ++i) p[i] = a.v[i]; }
NEFSAC_INLINE V vset1(float x) { V r; for (int i = 0; i < L; ++i) r.v[i] = x; return r; }
NEFSAC_INLINE V vzero() { return vset1(0.f); }
NEFSAC_INLINE V vfma(V a, V b, V c) { V r; for (int i = 0; i < L; ++i) r.v[i] = __builtin_fmaf(a.v[i], b.v[i], c.v[i]); return r; }
NEFSAC_INLINE V vadd(V a, V b) { V r; for (int i = 0; i < L; ++i) r.v[i] = a.v[i] + b.v[i]; return r; }
NEFSAC_INLINE V vmul(V a, V b) { V r; for (int i = 0; i < L; ++i) r.v[i] = a.v[i] * b.v[i]; return r; }
NEFSAC_INLINE V vmax(V a, V b) { V r; for (int i = 0; i < L; ++i) r.v[i] = a.v[i] > b.v[i] ? a.v[i] : b.v[i]; return r; }
NEFSAC_INLINE float vsum(V a) { float s = 0; for (int i = 0; i < L; ++i) s += a.v[i]; return s; }
NEFSAC_INLINE V vmin(V a, V b) { V r; for (int i = 0; i < L; ++i) r.v[i] = a.v[i] < b.v[i] ? a.v[i] : b.v[i]; return r; }
NEFSAC_INLINE V vdiv(V a, V b) { V r; for (int i = 0; i < L; ++i) r.v[i] = a.v[i] / b.v[i]; return r; }
NEFSAC_INLINE V vabs(V a) { V r; for (int i = 0; i < L; ++i) r.v[i] = std::fabs(a.v[i]); return r; }
NEFSAC_INLINE V vsel_ge0(V z, V a, V b) { V r; for (int i = 0; i < L; ++i) r.v[i] = z.v[i] >= 0.f ? a.v[i] : b.v[i]; return r; }
NEFSAC_INLINE V vround(V a) { V r; for (int i = 0; i < L; ++i) r.v[i] = std::nearbyint(a.v[i]); return r; }
NEFSAC_INLINE V vscale2(V p, V n) { V r; for (int i = 0; i < L; ++i) r.v[i] = std::ldexp(p.v[i], int(n.v[i])); return r; }
#endif

NEFSAC_INLINE V vsub(V a, V b) { return vfma(b, vset1(-1.f), a); }  // a - b (exact: b * -1 is exact)
NEFSAC_INLINE V vsub0(V a) { return vmul(a, vset1(-1.f)); }            // -a

constexpr float kSlope = 0.01f;
// LeakyReLU(x) = max(x, 0.01 x) (exact for slope < 1; monotone, so it commutes with max-pooling).
NEFSAC_INLINE V lrelu(V x) { return vmax(x, vmul(x, vset1(kSlope))); }
inline float lrelu(float x) { return x > 0.f ? x : kSlope * x; }

inline int padded(int w) { return (w + L - 1) / L * L; }

// exp(x) for x <= 0, clamped below at exp(-87) (1.6e-38, the float normal range). Cody-Waite reduction
// x = n ln2 + r, |r| <= ln2/2, and the degree-7 Taylor polynomial of e^r (truncation < 6e-9 relative).
NEFSAC_INLINE V vexp_nonpos(V x) {
  x = vmax(x, vset1(-87.f));
  const V n = vround(vmul(x, vset1(1.44269504088896341f)));
  V r = vfma(n, vset1(-0.693359375f), x);  // ln2 split in a short high part (exact product) and the rest
  r = vfma(n, vset1(2.12194440054713772e-4f), r);
  V p = vset1(1.f / 5040.f);
  p = vfma(p, r, vset1(1.f / 720.f));
  p = vfma(p, r, vset1(1.f / 120.f));
  p = vfma(p, r, vset1(1.f / 24.f));
  p = vfma(p, r, vset1(1.f / 6.f));
  p = vfma(p, r, vset1(0.5f));
  p = vfma(p, r, vset1(1.f));
  p = vfma(p, r, vset1(1.f));
  return vscale2(p, n);
}

// log(1 + t) for t in [0, 1]: degree-9 polynomial in s = 2t - 1 (a Chebyshev least-squares fit of ours),
// absolute error < 8e-8 in float32 evaluation; absolute accuracy is what the log-score needs.
NEFSAC_INLINE V vlog1p_unit(V t) {
  const V s = vfma(t, vset1(2.f), vset1(-1.f));
  V p = vset1(7.329344147e-06f);
  p = vfma(p, s, vset1(-2.402918344e-05f));
  p = vfma(p, s, vset1(6.353888685e-05f));
  p = vfma(p, s, vset1(-2.240365944e-04f));
  p = vfma(p, s, vset1(8.238473155e-04f));
  p = vfma(p, s, vset1(-3.088101146e-03f));
  p = vfma(p, s, vset1(1.234553332e-02f));
  p = vfma(p, s, vset1(-5.555534206e-02f));
  p = vfma(p, s, vset1(3.333333407e-01f));
  p = vfma(p, s, vset1(4.054651038e-01f));
  return p;
}

enum Act { kNone = 0, kLRelu = 1 };

// out[r][0 : CB*L] = act(bias + sum_k in[r][k] * wt[k][0 : CB*L]) for r < R.
// acc[r][0 : CB*L] = bias + sum_k in[r][k] * wt[k][0 : CB*L] for r < R (bias null: zero), in registers.
template <int R, int CB>
NEFSAC_INLINE void fma_tile(const float* __restrict in, int ldi, int K, const float* __restrict wt, int ldw,
                            const float* __restrict bias, V (&acc)[R][CB]) {
#pragma GCC unroll 4
  for (int c = 0; c < CB; ++c) {
    const V b = bias ? vload(bias + c * L) : vzero();
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) acc[r][c] = b;
  }
  for (int k = 0; k < K; ++k) {
    const float* w = wt + std::size_t(k) * ldw;
    V wv[CB];
#pragma GCC unroll 4
    for (int c = 0; c < CB; ++c) wv[c] = vload(w + c * L);
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) {
      const V x = vset1(in[std::size_t(r) * ldi + k]);
#pragma GCC unroll 4
      for (int c = 0; c < CB; ++c) acc[r][c] = vfma(x, wv[c], acc[r][c]);
    }
  }
}

template <int R, int CB, int ACT>
NEFSAC_INLINE void dense_tile(const float* __restrict in, int ldi, int K, const float* __restrict wt, int ldw,
                              const float* __restrict bias, float* __restrict out, int ldo) {
  V acc[R][CB];
  fma_tile<R, CB>(in, ldi, K, wt, ldw, bias, acc);
#pragma GCC unroll 8
  for (int r = 0; r < R; ++r)
#pragma GCC unroll 4
    for (int c = 0; c < CB; ++c) vstore(out + std::size_t(r) * ldo + c * L, ACT == kLRelu ? lrelu(acc[r][c]) : acc[r][c]);
}

template <int CB, int ACT, int R = RMAX - 1>
NEFSAC_INLINE void dense_tail(int rows, const float* in, int ldi, int K, const float* wt, int ldw, const float* bias,
                              float* out, int ldo) {
  if constexpr (R >= 1) {
    if (rows == R) dense_tile<R, CB, ACT>(in, ldi, K, wt, ldw, bias, out, ldo);
    else dense_tail<CB, ACT, R - 1>(rows, in, ldi, K, wt, ldw, bias, out, ldo);
  }
}

// Number of 6-row tiles that, with 5-row ones, cover nrows exactly (nrows = 5a + 6b, b = nrows mod 5); 0 where
// nrows has no such split (1-4, 7-9, 13, 14, 19) or without 6-row tiles.
inline int tile6_count(int nrows) {
#if defined(NEFSAC_TILE56)
  static_assert(RMAX == 5, "the 5 + 6 row schedule");
  const int b = nrows % 5;
  return nrows >= 6 * b ? b : 0;
#else
  (void)nrows;
  return 0;
#endif
}

template <int CB, int ACT>
void dense_rows(const float* in, int ldi, int nrows, int K, const float* wt, int ldw, const float* bias, float* out,
                int ldo) {
  int r = 0;
#if defined(NEFSAC_TILE56)
  for (int t = tile6_count(nrows); t > 0; --t, r += 6)
    dense_tile<6, CB, ACT>(in + std::size_t(r) * ldi, ldi, K, wt, ldw, bias, out + std::size_t(r) * ldo, ldo);
#endif
  for (; r + RMAX <= nrows; r += RMAX)
    dense_tile<RMAX, CB, ACT>(in + std::size_t(r) * ldi, ldi, K, wt, ldw, bias, out + std::size_t(r) * ldo, ldo);
  if (r < nrows)
    dense_tail<CB, ACT>(nrows - r, in + std::size_t(r) * ldi, ldi, K, wt, ldw, bias, out + std::size_t(r) * ldo, ldo);
}

template <int ACT, int CB = CBMAX>
NEFSAC_INLINE void dense_cols(int cb, const float* in, int ldi, int nrows, int K, const float* wt, int ldw,
                              const float* bias, float* out, int ldo) {
  if constexpr (CB >= 1) {
    if (cb == CB) dense_rows<CB, ACT>(in, ldi, nrows, K, wt, ldw, bias, out, ldo);
    else dense_cols<ACT, CB - 1>(cb, in, ldi, nrows, K, wt, ldw, bias, out, ldo);
  }
}

// out[r][:Np] = act(bias + in[r][:K] @ wt[:K][:Np]) for r < nrows, where Np = nv * L and ldw = Np.
template <int ACT>
void dense(const float* in, int ldi, int nrows, int K, const float* wt, int nv, const float* bias, float* out,
           int ldo) {
  const int ldw = nv * L;
  for (int c = 0; c < nv; c += CBMAX) {
    const int cb = std::min(CBMAX, nv - c);
    dense_cols<ACT>(cb, in, ldi, nrows, K, wt + c * L, ldw, bias ? bias + c * L : nullptr, out + c * L, ldo);
  }
}

// run[c] = max(run[c], max_r (bias + in[r] @ wt)[c-block]) for a tile of R rows.
template <int R, int CB>
NEFSAC_INLINE void maxpool_tile(const float* __restrict in, int ldi, int K, const float* __restrict wt, int ldw,
                                const float* __restrict bias, V (&run)[CB]) {
  V acc[R][CB];
  fma_tile<R, CB>(in, ldi, K, wt, ldw, bias, acc);
#pragma GCC unroll 4
  for (int c = 0; c < CB; ++c) {
    V m = acc[0][c];
#pragma GCC unroll 8
    for (int r = 1; r < R; ++r) m = vmax(m, acc[r][c]);
    run[c] = vmax(run[c], m);
  }
}

template <int CB, int R = RMAX - 1>
NEFSAC_INLINE void maxpool_tail(int rows, const float* in, int ldi, int K, const float* wt, int ldw, const float* bias,
                                V (&run)[CB]) {
  if constexpr (R >= 1) {
    if (rows == R) maxpool_tile<R, CB>(in, ldi, K, wt, ldw, bias, run);
    else maxpool_tail<CB, R - 1>(rows, in, ldi, K, wt, ldw, bias, run);
  }
}

template <int CB>
void maxpool_rows(const float* in, int ldi, int nrows, int K, const float* wt, int ldw, const float* bias,
                  float* out) {
  V run[CB];
#pragma GCC unroll 4
  for (int c = 0; c < CB; ++c) run[c] = vset1(-std::numeric_limits<float>::infinity());
  int r = 0;
#if defined(NEFSAC_TILE56)
  for (int t = tile6_count(nrows); t > 0; --t, r += 6) maxpool_tile<6, CB>(in + std::size_t(r) * ldi, ldi, K, wt, ldw, bias, run);
#endif
  for (; r + RMAX <= nrows; r += RMAX) maxpool_tile<RMAX, CB>(in + std::size_t(r) * ldi, ldi, K, wt, ldw, bias, run);
  if (r < nrows) maxpool_tail<CB>(nrows - r, in + std::size_t(r) * ldi, ldi, K, wt, ldw, bias, run);
#pragma GCC unroll 4
  for (int c = 0; c < CB; ++c) vstore(out + c * L, lrelu(run[c]));
}

template <int CB = CBMAX>
NEFSAC_INLINE void maxpool_cols(int cb, const float* in, int ldi, int nrows, int K, const float* wt, int ldw,
                                const float* bias, float* out) {
  if constexpr (CB >= 1) {
    if (cb == CB) maxpool_rows<CB>(in, ldi, nrows, K, wt, ldw, bias, out);
    else maxpool_cols<CB - 1>(cb, in, ldi, nrows, K, wt, ldw, bias, out);
  }
}

// out[:Np] = LReLU(max_r (bias + in[r][:K] @ wt[:K][:Np])) over r < nrows (= max_r LReLU(...)).
void dense_maxpool_lrelu(const float* in, int ldi, int nrows, int K, const float* wt, int nv, const float* bias,
                         float* out) {
  const int ldw = nv * L;
  for (int c = 0; c < nv; c += CBMAX)
    maxpool_cols(std::min(CBMAX, nv - c), in, ldi, nrows, K, wt + c * L, ldw, bias + c * L, out + c * L);
}

#if defined(NEFSAC_TILE56)
// The max-pooled product over the rows of many samples at once (rows_per rows each, consecutive): tiles of 5 and
// 6 rows run across sample boundaries and each row's result goes to its own sample's maximum, z[s][:CB L]
// (initialized by the caller). For 2m = 14 (F) the rows of one sample split only as 5 + 5 + 4.
template <int R, int CB>
NEFSAC_INLINE void maxpool_tile_seg(const float* __restrict in, int ldi, int K, const float* __restrict wt, int ldw,
                                    int row0, int rows_per, float* __restrict z, int ldz) {
  V acc[R][CB];
  fma_tile<R, CB>(in, ldi, K, wt, ldw, nullptr, acc);
  int s = row0 / rows_per;
  int next = (s + 1) * rows_per;  // the first row of the next sample
  V m[CB];
#pragma GCC unroll 4
  for (int c = 0; c < CB; ++c) m[c] = acc[0][c];
  auto flush = [&]() {
#pragma GCC unroll 4
    for (int c = 0; c < CB; ++c) {
      float* zc = z + std::size_t(s) * ldz + c * L;
      vstore(zc, vmax(vload(zc), m[c]));
    }
  };
#pragma GCC unroll 8
  for (int r = 1; r < R; ++r) {
    if (row0 + r == next) {
      flush();
      ++s;
      next += rows_per;
#pragma GCC unroll 4
      for (int c = 0; c < CB; ++c) m[c] = acc[r][c];
    } else {
#pragma GCC unroll 4
      for (int c = 0; c < CB; ++c) m[c] = vmax(m[c], acc[r][c]);
    }
  }
  flush();
}
template <int CB>
void maxpool_seg_rows(const float* in, int ldi, int nrows, int K, const float* wt, int ldw, int rows_per, float* z,
                      int ldz) {
  int r = 0;
  for (int t = tile6_count(nrows); t > 0; --t, r += 6)
    maxpool_tile_seg<6, CB>(in + std::size_t(r) * ldi, ldi, K, wt, ldw, r, rows_per, z, ldz);
  for (; r + RMAX <= nrows; r += RMAX)
    maxpool_tile_seg<RMAX, CB>(in + std::size_t(r) * ldi, ldi, K, wt, ldw, r, rows_per, z, ldz);
  for (; r < nrows; ++r) maxpool_tile_seg<1, CB>(in + std::size_t(r) * ldi, ldi, K, wt, ldw, r, rows_per, z, ldz);
}
// z[s][:Np] = LReLU(bias + max over sample s's rows of in[r] @ wt), S samples of rows_per rows each.
void dense_maxpool_lrelu_flat(const float* in, int ldi, int S, int rows_per, int K, const float* wt, int nv,
                              const float* bias, float* z, int ldz) {
  const int ldw = nv * L;
  for (int s = 0; s < S; ++s)
    for (int v = 0; v < nv; ++v) vstore(z + std::size_t(s) * ldz + v * L, vset1(-std::numeric_limits<float>::infinity()));
  for (int c = 0; c < nv; c += CBMAX) {
    if (nv - c >= 2) maxpool_seg_rows<2>(in, ldi, S * rows_per, K, wt + c * L, ldw, rows_per, z + c * L, ldz);
    else maxpool_seg_rows<1>(in, ldi, S * rows_per, K, wt + c * L, ldw, rows_per, z + c * L, ldz);
  }
  for (int s = 0; s < S; ++s)
    for (int v = 0; v < nv; ++v) {
      float* zv = z + std::size_t(s) * ldz + v * L;
      vstore(zv, lrelu(vadd(vload(zv), vload(bias + v * L))));  // bias and LReLU commute with the max
    }
}
#endif

// Transposed copy with zero padding: dst[k][j] = src[j][col0 + k] for j < out, k < kin; dst is kin x outp.
void transpose_pad(const std::vector<float>& src, int out, int in_total, int col0, int kin, int outp,
                   detail::FloatBuffer& dst, const int* col_perm = nullptr) {
  dst.resize(std::size_t(kin) * outp);
  std::fill(dst.data(), dst.data() + dst.size(), 0.f);
  for (int k = 0; k < kin; ++k) {
    const int col = col0 + (col_perm ? col_perm[k] : k);
    for (int j = 0; j < out; ++j) dst.data()[std::size_t(k) * outp + j] = src[std::size_t(j) * in_total + col];
  }
}
void copy_pad(const std::vector<float>& src, int n, int np, detail::FloatBuffer& dst) {
  dst.resize(np);
  std::fill(dst.data(), dst.data() + np, 0.f);
  std::copy(src.begin(), src.begin() + n, dst.data());
}

constexpr int kRowBlock = 256;  // rows of the mlp1 hidden layer computed at a time (scratch size)

// float -> bfloat16, round to nearest even (finite inputs).
inline uint16_t to_bf16(float x) {
  uint32_t u;
  std::memcpy(&u, &x, 4);
  return uint16_t((u + 0x7FFFu + ((u >> 16) & 1u)) >> 16);
}

#if defined(NEFSAC_HAVE_AMX)

struct alignas(64) TileConfig {
  uint8_t palette = 1, start_row = 0;
  uint8_t reserved[14] = {};
  uint16_t colsb[16] = {};
  uint8_t rows[16] = {};
};

// Tile configuration for the products below (eight 16 x 64-byte tiles), loaded for the lifetime of the scope
// (the tile state is per thread) and released after it.
struct AmxScope {
  explicit AmxScope(bool on) : on_(on) {
    if (!on_) return;
    TileConfig cfg;
    for (int t = 0; t < 8; ++t) {
      cfg.rows[t] = 16;
      cfg.colsb[t] = 64;
    }
    _tile_loadconfig(&cfg);
  }
  ~AmxScope() {
    if (on_) _tile_release();
  }
  AmxScope(const AmxScope&) = delete;
  AmxScope& operator=(const AmxScope&) = delete;
  bool on_;
};

// B's blocks for output columns nb * 16 .. nb * 16 + 31 (two_n: both 16-column blocks) into tiles 4-7.
NEFSAC_INLINE void amx_load_b(const uint16_t* Bv, int n, int nb, bool two_n, bool two_k) {
  const int ldb = n * 4;
  const uint16_t* b0 = Bv + std::size_t(nb) * 32;                            // k pairs 0..15
  const uint16_t* b1 = Bv + std::size_t(16) * n * 2 + std::size_t(nb) * 32;  // k pairs 16..31
  _tile_loadd(4, b0, ldb);
  if (two_n) _tile_loadd(5, b0 + 32, ldb);
  if (two_k) {
    _tile_loadd(6, b1, ldb);
    if (two_n) _tile_loadd(7, b1 + 32, ldb);
  }
}
// Tiles 0 (and 1) = the 16 rows of A at a (bf16, kp per row) times the B blocks in tiles 4-7; both accumulators'
// products back to back (independent work while one's result is pending).
NEFSAC_INLINE void amx_block(const uint16_t* a, int kp, bool two_n, bool two_k) {
  const int lda = kp * 2;
  _tile_loadd(2, a, lda);
  if (two_k) _tile_loadd(3, a + 32, lda);
  _tile_zero(0);
  if (two_n) _tile_zero(1);
  _tile_dpbf16ps(0, 2, 4);
  if (two_n) _tile_dpbf16ps(1, 2, 5);
  if (two_k) {
    _tile_dpbf16ps(0, 3, 6);
    if (two_n) _tile_dpbf16ps(1, 3, 7);
  }
}

// C[rows x n] (float32, ldc = n) = A[rows x kp] (bf16, row-major) @ B, B given pair-interleaved as
// Bv[kp / 2][n][2] (bf16). rows % 16 == 0, n % 16 == 0, kp in {32, 64}; inside an AmxScope. Tiles: 0, 1
// accumulators (two column blocks), 2, 3 the A blocks of the two k halves, 4-7 the B blocks (resident across rows).
void amx_gemm_bf16(const uint16_t* A, int rows, int kp, const uint16_t* Bv, int n, float* C) {
  const int nblocks = n / 16, ldc = n * 4;
  const bool two_k = kp == 64;
  for (int nb = 0; nb < nblocks; nb += 2) {
    const bool two_n = nb + 1 < nblocks;
    amx_load_b(Bv, n, nb, two_n, two_k);
    for (int r0 = 0; r0 < rows; r0 += 16) {
      float* c = C + std::size_t(r0) * n + nb * 16;
      amx_block(A + std::size_t(r0) * kp, kp, two_n, two_k);
      _tile_stored(0, c, ldc);
      if (two_n) _tile_stored(1, c + 16, ldc);
    }
  }
}

// The same product fused with a max over consecutive rows: Z[s][0 : n] = max over rows s R .. s R + R - 1 of
// (A @ B) for s < S (A holds S R rows, zero-padded to a multiple of 16). Each 16-row block of products goes through
// a 16 x 32 float scratch (2 KB) and into the running maxima at once: storing the whole product (S R x n floats,
// 57 KB for an F chunk) overflowed L1 and cost 2.5x the tile products themselves.
void amx_gemm_bf16_rowmax(const uint16_t* A, int S, int R, int kp, const uint16_t* Bv, int n, float* Z,
                          float* scratch) {
  const int valid = S * R, rows = (valid + 15) / 16 * 16;
  const int nblocks = n / 16;
  const bool two_k = kp == 64;
  const V lowest = vset1(-std::numeric_limits<float>::infinity());
  for (int nb = 0; nb < nblocks; nb += 2) {
    const bool two_n = nb + 1 < nblocks;
    amx_load_b(Bv, n, nb, two_n, two_k);
    for (int s = 0; s < S; ++s) {
      vstore(Z + std::size_t(s) * n + nb * 16, lowest);
      if (two_n) vstore(Z + std::size_t(s) * n + nb * 16 + 16, lowest);
    }
    for (int r0 = 0; r0 < rows; r0 += 16) {
      amx_block(A + std::size_t(r0) * kp, kp, two_n, two_k);
      _tile_stored(0, scratch, 128);
      if (two_n) _tile_stored(1, scratch + 16, 128);
      // Running maxima in registers; a sample's partial maximum carries over to the next block through Z.
      const int end = std::min(16, valid - r0);
      int left = R - r0 % R;  // rows of the current sample from r0 on
      float* z = Z + std::size_t(r0 / R) * n + nb * 16;
      V m0 = vload(z), m1 = two_n ? vload(z + 16) : lowest;
      for (int j = 0; j < end; ++j) {
        m0 = vmax(m0, vload(scratch + j * 32));
        if (two_n) m1 = vmax(m1, vload(scratch + j * 32 + 16));
        if (--left == 0) {
          vstore(z, m0);
          if (two_n) vstore(z + 16, m1);
          left = R;
          z += n;
          m0 = m1 = lowest;
        }
      }
      if (left != R) {
        vstore(z, m0);
        if (two_n) vstore(z + 16, m1);
      }
    }
  }
}

#endif  // NEFSAC_HAVE_AMX

#if defined(NEFSAC_HAVE_BF16) && !defined(NEFSAC_HAVE_AMX)
// The same two products with VDPBF16PS (operands as for the tile unit: A row-major bf16 with kp per row, B
// pair-interleaved Bv[kp / 2][n][2]). Only the first `pairs` k pairs are read: the rest is zero padding (kp is a
// multiple of 32, F's mlp2 and head have K = 16). Register tiles of R rows x CB 16-column blocks.
template <int R, int CB>
NEFSAC_INLINE void dp_tile(const uint16_t* __restrict a, int kp, int pairs, const uint16_t* __restrict b, int n,
                           __m512 (&acc)[R][CB]) {
#pragma GCC unroll 8
  for (int r = 0; r < R; ++r)
#pragma GCC unroll 4
    for (int c = 0; c < CB; ++c) acc[r][c] = _mm512_setzero_ps();
  for (int p = 0; p < pairs; ++p) {
    __m512bh bv[CB];
#pragma GCC unroll 4
    for (int c = 0; c < CB; ++c)
      bv[c] = (__m512bh)_mm512_loadu_si512(b + (std::size_t(p) * n + c * 16) * 2);
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) {
      int32_t pair;
      std::memcpy(&pair, a + std::size_t(r) * kp + 2 * p, 4);
      const __m512bh av = (__m512bh)_mm512_set1_epi32(pair);
#pragma GCC unroll 4
      for (int c = 0; c < CB; ++c) acc[r][c] = _mm512_dpbf16_ps(acc[r][c], av, bv[c]);
    }
  }
}

template <int R, int CB>
NEFSAC_INLINE void dp_store(const uint16_t* a, int kp, int pairs, const uint16_t* b, int n, float* c, int ldc) {
  __m512 acc[R][CB];
  dp_tile<R, CB>(a, kp, pairs, b, n, acc);
#pragma GCC unroll 8
  for (int r = 0; r < R; ++r)
#pragma GCC unroll 4
    for (int q = 0; q < CB; ++q) _mm512_storeu_ps(c + std::size_t(r) * ldc + q * 16, acc[r][q]);
}

template <int CB>
void dp_gemm_cols(const uint16_t* A, int rows, int kp, int pairs, const uint16_t* b, int n, float* C) {
  constexpr int RT = CB == 1 ? 8 : CB == 2 ? 6 : 4;
  int r = 0;
  for (; r + RT <= rows; r += RT) dp_store<RT, CB>(A + std::size_t(r) * kp, kp, pairs, b, n, C + std::size_t(r) * n, n);
  for (; r < rows; ++r) dp_store<1, CB>(A + std::size_t(r) * kp, kp, pairs, b, n, C + std::size_t(r) * n, n);
}

// C[rows x n] = A @ B (rows any, n % 16 == 0).
void dp_gemm_bf16(const uint16_t* A, int rows, int kp, int pairs, const uint16_t* Bv, int n, float* C) {
  const int nblocks = n / 16;
  int nb = 0;
  for (; nb + 4 <= nblocks; nb += 4) dp_gemm_cols<4>(A, rows, kp, pairs, Bv + nb * 32, n, C + nb * 16);
  for (; nb + 2 <= nblocks; nb += 2) dp_gemm_cols<2>(A, rows, kp, pairs, Bv + nb * 32, n, C + nb * 16);
  for (; nb < nblocks; ++nb) dp_gemm_cols<1>(A, rows, kp, pairs, Bv + nb * 32, n, C + nb * 16);
}

// Z[s][0 : n] = max over rows s R .. s R + R - 1 of (A @ B), for s < S; R = 2m (10 or 14) as two tiles of m rows.
template <int M, int CB>
void dp_rowmax_cols(const uint16_t* A, int S, int kp, int pairs, const uint16_t* b, int n, float* Z) {
  for (int s = 0; s < S; ++s) {
    const uint16_t* a = A + std::size_t(s) * 2 * M * kp;
    __m512 acc[M][CB], run[CB];
    dp_tile<M, CB>(a, kp, pairs, b, n, acc);
#pragma GCC unroll 4
    for (int c = 0; c < CB; ++c) {
      run[c] = acc[0][c];
#pragma GCC unroll 8
      for (int r = 1; r < M; ++r) run[c] = _mm512_max_ps(run[c], acc[r][c]);
    }
    dp_tile<M, CB>(a + std::size_t(M) * kp, kp, pairs, b, n, acc);
#pragma GCC unroll 4
    for (int c = 0; c < CB; ++c) {
#pragma GCC unroll 8
      for (int r = 0; r < M; ++r) run[c] = _mm512_max_ps(run[c], acc[r][c]);
      _mm512_storeu_ps(Z + std::size_t(s) * n + c * 16, run[c]);
    }
  }
}

template <int M>
void dp_rowmax_m(const uint16_t* A, int S, int kp, int pairs, const uint16_t* Bv, int n, float* Z) {
  const int nblocks = n / 16;
  int nb = 0;
  if constexpr (M <= 5)
    for (; nb + 2 <= nblocks; nb += 2) dp_rowmax_cols<M, 2>(A, S, kp, pairs, Bv + nb * 32, n, Z + nb * 16);
  for (; nb < nblocks; ++nb) dp_rowmax_cols<M, 1>(A, S, kp, pairs, Bv + nb * 32, n, Z + nb * 16);
}

// Any R: through the plain product and a scratch row (R = 2m for m other than 5 and 7).
void dp_rowmax_generic(const uint16_t* A, int S, int R, int kp, int pairs, const uint16_t* Bv, int n, float* Z,
                       float* row) {
  for (int s = 0; s < S; ++s) {
    float* z = Z + std::size_t(s) * n;
    for (int r = 0; r < R; ++r) {
      dp_gemm_bf16(A + (std::size_t(s) * R + r) * kp, 1, kp, pairs, Bv, n, row);
      for (int v = 0; v < n; v += 16) {
        const __m512 x = _mm512_loadu_ps(row + v);
        _mm512_storeu_ps(z + v, r == 0 ? x : _mm512_max_ps(_mm512_loadu_ps(z + v), x));
      }
    }
  }
}

void dp_gemm_bf16_rowmax(const uint16_t* A, int S, int R, int kp, int pairs, const uint16_t* Bv, int n, float* Z,
                         float* scratch) {
  if (R == 10) dp_rowmax_m<5>(A, S, kp, pairs, Bv, n, Z);
  else if (R == 14) dp_rowmax_m<7>(A, S, kp, pairs, Bv, n, Z);
  else dp_rowmax_generic(A, S, R, kp, pairs, Bv, n, Z, scratch);
}
#endif

#if defined(NEFSAC_HAVE_BF16)
// The products of the bf16 path: the tile unit where present, else VDPBF16PS (`pairs`: the k pairs holding data).
void gemm_bf16(const uint16_t* A, int rows, int kp, int pairs, const uint16_t* Bv, int n, float* C) {
#if defined(NEFSAC_HAVE_AMX)
  (void)pairs;
  amx_gemm_bf16(A, (rows + 15) / 16 * 16, kp, Bv, n, C);
#else
  dp_gemm_bf16(A, rows, kp, pairs, Bv, n, C);
#endif
}
void gemm_bf16_rowmax(const uint16_t* A, int S, int R, int kp, int pairs, const uint16_t* Bv, int n, float* Z,
                      float* scratch) {
#if defined(NEFSAC_HAVE_AMX)
  (void)pairs;
  amx_gemm_bf16_rowmax(A, S, R, kp, Bv, n, Z, scratch);
#else
  dp_gemm_bf16_rowmax(A, S, R, kp, pairs, Bv, n, Z, scratch);
#endif
}

// dst[0 .. 16 nv) = bf16(src[0 .. 16 nv)), in pairs of vectors (an odd last vector is padded with zeros).
NEFSAC_INLINE void store_bf16_row(uint16_t* dst, const float* src, int nv) {
  for (int v = 0; v < nv; v += 2) {
    const V lo = vload(src + v * L), hi = v + 1 < nv ? vload(src + (v + 1) * L) : vzero();
    _mm512_storeu_si512(dst + v * L, (__m512i)_mm512_cvtne2ps_pbh(hi, lo));
  }
}
#endif
}  // namespace


// ---------------------------------------------------------------------------------------------------------------
// NetworkScorer
// ---------------------------------------------------------------------------------------------------------------
Scorer::Scorer(const NetworkWeights& w, NetworkPrecision precision) {
  m_ = w.sample_size;
  w1_ = w.width1, w2_ = w.width2, wh_ = w.width_head;
  w1p_ = padded(w1_), w2p_ = padded(w2_), whp_ = padded(wh_);
  for (int i = 0; i < 3; ++i) aggr_[i] = w.aggr[i];
  orders_ = w.point_symmetric ? 1 : 2;
  static const int kId[4] = {0, 1, 2, 3}, kSwap[4] = {2, 3, 0, 1};  // image order 1 reads (x2, y2, x1, y1)
  transpose_pad(w.mlp1_w0, w1_, 4, 0, 4, w1p_, w1a_t_[0], kId);
  transpose_pad(w.mlp1_w0, w1_, 4, 0, 4, w1p_, w1a_t_[1], kSwap);
  copy_pad(w.mlp1_b0, w1_, w1p_, b1a_);
  transpose_pad(w.mlp1_w1, w1_, w1_, 0, w1_, w1p_, w1b_t_);
  copy_pad(w.mlp1_b1, w1_, w1p_, b1b_);
  transpose_pad(w.mlp2_w0, w2_, 2 * w1_, 0, w1_, w2p_, w2a_lt_);    // point half   [f_i; .]
  transpose_pad(w.mlp2_w0, w2_, 2 * w1_, w1_, w1_, w2p_, w2a_rt_);  // pooled half  [.; g]
  copy_pad(w.mlp2_b0, w2_, w2p_, b2a_);
  transpose_pad(w.mlp2_w1, w2_, w2_, 0, w2_, w2p_, w2b_t_);
  copy_pad(w.mlp2_b1, w2_, w2p_, b2b_);
  transpose_pad(w.fin_w0, wh_, w2_, 0, w2_, whp_, wfa_t_);
  copy_pad(w.fin_b0, wh_, whp_, bfa_);
  wfb_.resize(std::size_t(3) * whp_);
  std::fill(wfb_.data(), wfb_.data() + wfb_.size(), 0.f);
  for (int j = 0; j < 3; ++j)
    for (int k = 0; k < wh_; ++k) wfb_.data()[std::size_t(j) * whp_ + k] = w.fin_w1[std::size_t(j) * wh_ + k];
  copy_pad(w.fin_b1, 3, 3, bfb_);

  const int S = kChunk;
  G_.resize(std::size_t(orders_) * S * w1p_);
  P_.resize(std::size_t(orders_) * S * w2p_);
  Z_.resize(std::size_t(S) * w2p_);
  U_.resize(std::size_t(S) * whp_);
  ldc_ = orders_ * (w1p_ + w2p_);
  locCache_.resize(std::size_t(S) * m_ * ldc_);
  locTmp_.resize(std::size_t(2) * kRowBlock * w1p_);  // a point-symmetric model's second order uses the upper half
  std::fill(locTmp_.data(), locTmp_.data() + locTmp_.size(), 0.f);
  sp_ = (S + L - 1) / L * L;
  Lg_.resize(std::size_t(3) * sp_);
  LS_.resize(sp_);
  BR_.resize(std::size_t(3) * sp_);
  locIdx_.reset(new int32_t[std::size_t(S) * m_]);
  for (int i = 0; i < S * m_; ++i) locIdx_[i] = i;

  kp_ = (w2p_ + 31) / 32 * 32;
  kp1_ = (w1p_ + 31) / 32 * 32;
  bf16_ = precision == NetworkPrecision::BFloat16 && kBf16Compiled && L == 16 && kp_ <= 64 && kp1_ <= 64 &&
          orders_ == 2;
  H_.resize(std::size_t(orders_) * m_ * w2p_ * (flat_maxpool() ? S : 1));  // flat_maxpool() reads bf16_
  if (bf16_) {
    rows_ = (S * 2 * m_ + 15) / 16 * 16;
    rowsG_ = (2 * S + 15) / 16 * 16;
    rowsZ_ = (S + 15) / 16 * 16;
    // Weights (torch layout W[out][in_total], columns col0 .. col0 + K) transposed to k x out and pair-interleaved
    // for the tile unit: element (k, j) at ((k / 2) * np + j) * 2 + k % 2; zero padding to kp x np.
    auto pack = [](const std::vector<float>& W, int out, int in_total, int col0, int K, int kp, int np,
                   detail::FloatBuffer& dst) {
      dst.resize(std::size_t(kp) * np / 2);
      uint16_t* bv = reinterpret_cast<uint16_t*>(dst.data());
      std::fill(bv, bv + std::size_t(kp) * np, uint16_t(0));
      for (int k = 0; k < K; ++k)
        for (int j = 0; j < out; ++j)
          bv[(std::size_t(k / 2) * np + j) * 2 + k % 2] = to_bf16(W[std::size_t(j) * in_total + col0 + k]);
    };
    pack(w.mlp2_w1, w2_, w2_, 0, w2_, kp_, w2p_, w2b_bf16_);
    pack(w.mlp2_w0, w2_, 2 * w1_, w1_, w1_, kp1_, w2p_, w2a_rt_bf16_);  // pooled half
    pack(w.fin_w0, wh_, w2_, 0, w2_, kp_, whp_, wfa_bf16_);             // head
    // bf16 activations (padding rows and columns stay zero) and float32 products.
    auto zeroed = [](detail::FloatBuffer& b, std::size_t n) {
      b.resize(n);
      std::fill(b.data(), b.data() + n, 0.f);
    };
    zeroed(Hb_, std::size_t(rows_) * kp_ / 2);
    zeroed(Gb_, std::size_t(rowsG_) * kp1_ / 2);
    zeroed(Zb_, std::size_t(rowsZ_) * kp_ / 2);
    tileScratch_.resize(std::size_t(16) * 32);
    P_.resize(std::size_t(rowsG_) * w2p_);
    Uf_.resize(std::size_t(rowsZ_) * whp_);
  }
}

// Point cache C[n][ldc]: per point, for image order o = 0, 1: f (w1p floats, mlp1 output) then
// A = W2a[:, :w1] f + b2a (w2p floats). One point's data is contiguous (768 bytes at the default widths), so that
// the random row accesses of the scoring loop touch few pages and whole cache-line pairs.
void Scorer::compute_point_cache(const float* points, int n, float* C, float* tmp) const {
  const int nv1 = w1p_ / L, nv2 = w2p_ / L;
  if (orders_ == 1) {  // point-symmetric: f = mlp1(order 0) + mlp1(order 1), then A from the sum
    float* f1 = tmp + std::size_t(kRowBlock) * w1p_;
    for (int r0 = 0; r0 < n; r0 += kRowBlock) {
      const int rows = std::min(kRowBlock, n - r0);
      float* Fr = C + std::size_t(r0) * ldc_;
      dense<kLRelu>(points + std::size_t(r0) * 4, 4, rows, 4, w1a_t_[0].data(), nv1, b1a_.data(), tmp, w1p_);
      dense<kLRelu>(tmp, w1p_, rows, w1_, w1b_t_.data(), nv1, b1b_.data(), Fr, ldc_);
      dense<kLRelu>(points + std::size_t(r0) * 4, 4, rows, 4, w1a_t_[1].data(), nv1, b1a_.data(), tmp, w1p_);
      dense<kLRelu>(tmp, w1p_, rows, w1_, w1b_t_.data(), nv1, b1b_.data(), f1, w1p_);
      for (int r = 0; r < rows; ++r)
        for (int v = 0; v < nv1; ++v) {
          float* d = Fr + std::size_t(r) * ldc_ + v * L;
          vstore(d, vadd(vload(d), vload(f1 + std::size_t(r) * w1p_ + v * L)));
        }
      dense<kNone>(Fr, ldc_, rows, w1_, w2a_lt_.data(), nv2, b2a_.data(), Fr + w1p_, ldc_);
    }
    return;
  }
  for (int o = 0; o < 2; ++o) {
    float* Fo = C + std::size_t(o) * (w1p_ + w2p_);
    float* Ao = Fo + w1p_;
    for (int r0 = 0; r0 < n; r0 += kRowBlock) {
      const int rows = std::min(kRowBlock, n - r0);
      dense<kLRelu>(points + std::size_t(r0) * 4, 4, rows, 4, w1a_t_[o].data(), nv1, b1a_.data(), tmp, w1p_);
      dense<kLRelu>(tmp, w1p_, rows, w1_, w1b_t_.data(), nv1, b1b_.data(), Fo + std::size_t(r0) * ldc_, ldc_);
      dense<kNone>(Fo + std::size_t(r0) * ldc_, ldc_, rows, w1_, w2a_lt_.data(), nv2, b2a_.data(),
                   Ao + std::size_t(r0) * ldc_, ldc_);
    }
  }
}

namespace {
// g[:NV L] = max_i rows[i][:NV L] (i < m): NV independent max chains over row pointers computed once (the loop
// before session 18 re-derived each row's address per vector: half of the pooling's instructions at F's widths).
template <int NV>
NEFSAC_INLINE void pool_rows(const float* const* rows, int m, float* g) {
  V acc[NV];
#pragma GCC unroll 8
  for (int v = 0; v < NV; ++v) acc[v] = vload(rows[0] + v * L);
  for (int i = 1; i < m; ++i) {
    const float* r = rows[i];
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) acc[v] = vmax(acc[v], vload(r + v * L));
  }
#pragma GCC unroll 8
  for (int v = 0; v < NV; ++v) vstore(g + v * L, acc[v]);
}
void pool_rows_any(const float* const* rows, int m, int nv, float* g) {
  for (int v = 0; v < nv; ++v) {
    V acc = vload(rows[0] + v * L);
    for (int i = 1; i < m; ++i) acc = vmax(acc, vload(rows[i] + v * L));
    vstore(g + v * L, acc);
  }
}
// h[i][:NV L] = LReLU(rows[i][:NV L] + p[:NV L]) for i < m, the pooled row p held in registers.
template <int NV>
NEFSAC_INLINE void h_rows(const float* const* rows, int m, const float* p, float* h, int ldh) {
  V pv[NV];
#pragma GCC unroll 8
  for (int v = 0; v < NV; ++v) pv[v] = vload(p + v * L);
  for (int i = 0; i < m; ++i) {
    const float* a = rows[i];
    float* hi = h + std::size_t(i) * ldh;
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) vstore(hi + v * L, lrelu(vadd(vload(a + v * L), pv[v])));
  }
}
void h_rows_any(const float* const* rows, int m, int nv, const float* p, float* h, int ldh) {
  for (int i = 0; i < m; ++i)
    for (int v = 0; v < nv; ++v) vstore(h + std::size_t(i) * ldh + v * L, lrelu(vadd(vload(rows[i] + v * L), vload(p + v * L))));
}
template <int NV = 8>
NEFSAC_INLINE void pool_dispatch(const float* const* rows, int m, int nv, float* g) {
  if constexpr (NV >= 1) {
    if (nv == NV) pool_rows<NV>(rows, m, g);
    else pool_dispatch<NV - 1>(rows, m, nv, g);
  } else {
    pool_rows_any(rows, m, nv, g);
  }
}
template <int NV = 8>
NEFSAC_INLINE void h_dispatch(const float* const* rows, int m, int nv, const float* p, float* h, int ldh) {
  if constexpr (NV >= 1) {
    if (nv == NV) h_rows<NV>(rows, m, p, h, ldh);
    else h_dispatch<NV - 1>(rows, m, nv, p, h, ldh);
  } else {
    h_rows_any(rows, m, nv, p, h, ldh);
  }
}
}  // namespace

// A sample's 2m rows of mlp2's second layer (m for a point-symmetric model) in whole register tiles (5 and 6 rows)
// where they split so (E: 10, or 5), else the chunk's rows at once with tiles across samples (F: 14 = 5 + 5 + 4 per
// sample, the 4-row tile at ~68%; or 7).
bool Scorer::flat_maxpool() const {
#if defined(NEFSAC_TILE56)
  const int rows = orders_ * m_;
  return !bf16_ && rows % 5 != 0 && tile6_count(rows) == 0;
#else
  return false;
#endif
}

void Scorer::score_chunk(const int32_t* idx, int S, const float* C, float* log_score, float* branches) {
  const int m = m_, nv1 = w1p_ / L, nv2 = w2p_ / L, nvh = whp_ / L;
  const bool flat = flat_maxpool();  // mlp2's second layer over the chunk's rows after the sample loop
  float* G = G_.data();
  float* P = P_.data();
  float* H = H_.data();
  float* Z = Z_.data();
  float* U = U_.data();
  // Rows of the point cache are random accesses: prefetch them a little ahead of use.
  // off/len: the part of a cache row to fetch (floats): F rows for the pooling, A rows for the points.
  const int no = orders_;
  auto prefetch_rows = [&](int off, int len, int s) {
    const int32_t* ix = idx + std::size_t(s) * m;
    for (int o = 0; o < no; ++o)
      for (int i = 0; i < m; ++i) {
        const char* a = reinterpret_cast<const char*>(C + std::size_t(ix[i]) * ldc_ + o * (w1p_ + w2p_) + off);
        for (int b = 0; b < len * int(sizeof(float)); b += 64) __builtin_prefetch(a + b);
      }
  };
  // Distances (samples): a cache of a few thousand points lives in L2 / L3, whose latency is longer than one
  // sample's work in the second loop.
  constexpr int kAhead = 4, kAheadA = 3;
  for (int s = 0; s < std::min(S, kAhead); ++s) prefetch_rows(0, w1p_, s);
  // Pooled point features g (per sample and image order).
  for (int s = 0; s < S; ++s) {
    const int32_t* ix = idx + std::size_t(s) * m;
    if (s + kAhead < S) prefetch_rows(0, w1p_, s + kAhead);
    if (const int t = s - (S - kAheadA); t >= 0 && t < S) prefetch_rows(w1p_, w2p_, t);
    const float* rows[64];  // m <= 64 (NetworkWeights::check)
    for (int i = 0; i < m; ++i) rows[i] = C + std::size_t(ix[i]) * ldc_;
    for (int o = 0; o < no; ++o) {
      float* g = G + std::size_t(no * s + o) * w1p_;
      if (o == 1)
        for (int i = 0; i < m; ++i) rows[i] += w1p_ + w2p_;
      pool_dispatch(rows, m, nv1, g);
#if defined(NEFSAC_HAVE_BF16)
      if (bf16_) store_bf16_row(reinterpret_cast<uint16_t*>(Gb_.data()) + std::size_t(2 * s + o) * kp1_, g, nv1);
#endif
    }
  }
  // Pooled half of mlp2's first layer: P = g @ W2a[:, w1:]^T.
#if defined(NEFSAC_HAVE_BF16)
  if (bf16_)
    gemm_bf16(reinterpret_cast<const uint16_t*>(Gb_.data()), 2 * S, kp1_, (w1_ + 1) / 2,
              reinterpret_cast<const uint16_t*>(w2a_rt_bf16_.data()), w2p_, P);
  else
#endif
    dense<kNone>(G, w1p_, no * S, w1_, w2a_rt_.data(), nv2, nullptr, P, w2p_);
  // Per sample: h = LReLU(A_i + P) on orders x m rows (2m; m for a point-symmetric model), mlp2's second layer,
  // max over points and image orders.
  for (int s = 0; s < S; ++s) {
    const int32_t* ix = idx + std::size_t(s) * m;
    if (s + kAheadA < S) prefetch_rows(w1p_, w2p_, s + kAheadA);
#if defined(NEFSAC_HAVE_BF16)
    // The sample's 2m rows h = LReLU(A_i + P): emit(A row, P row, row index) for each image order and point.
    auto each_row = [&](auto&& emit) {
      for (int o = 0; o < 2; ++o) {
        const float* Ao = C + std::size_t(o) * (w1p_ + w2p_) + w1p_;
        const float* p = P + std::size_t(2 * s + o) * w2p_;
        for (int i = 0; i < m; ++i) emit(Ao + std::size_t(ix[i]) * ldc_, p, o * m + i);
      }
    };
    if (bf16_) {  // the rows straight to bf16, for one tile product over the chunk
      uint16_t* hb = reinterpret_cast<uint16_t*>(Hb_.data()) + std::size_t(s) * 2 * m * kp_;
      each_row([&](const float* a, const float* p, int r) {
        uint16_t* h = hb + std::size_t(r) * kp_;
        for (int v = 0; v < nv2; v += 2) {
          const V lo = lrelu(vadd(vload(a + v * L), vload(p + v * L)));
          const V hi = v + 1 < nv2 ? lrelu(vadd(vload(a + (v + 1) * L), vload(p + (v + 1) * L))) : vzero();
          _mm512_storeu_si512(h + v * L, (__m512i)_mm512_cvtne2ps_pbh(hi, lo));
        }
      });
      continue;
    }
#endif
    float* Hs = flat ? H + std::size_t(s) * no * m * w2p_ : H;  // flat: the chunk's rows, pooled after the loop
    {
      const float* rows[64];
      for (int i = 0; i < m; ++i) rows[i] = C + std::size_t(ix[i]) * ldc_ + w1p_;
      for (int o = 0; o < no; ++o) {
        if (o == 1)
          for (int i = 0; i < m; ++i) rows[i] += w1p_ + w2p_;
        h_dispatch(rows, m, nv2, P + std::size_t(no * s + o) * w2p_, Hs + std::size_t(o) * m * w2p_, w2p_);
      }
    }
    if (!flat) dense_maxpool_lrelu(H, w2p_, no * m, w2_, w2b_t_.data(), nv2, b2b_.data(), Z + std::size_t(s) * w2p_);
  }
#if defined(NEFSAC_TILE56)
  if (flat)
    dense_maxpool_lrelu_flat(H, w2p_, S, no * m, w2_, w2b_t_.data(), nv2, b2b_.data(), Z, w2p_);
#endif
#if defined(NEFSAC_HAVE_BF16)
  if (bf16_) {
    // mlp2's second layer with the max over the 2m rows of a sample, then bias and LReLU (both commute with the max).
    gemm_bf16_rowmax(reinterpret_cast<const uint16_t*>(Hb_.data()), S, 2 * m, kp_, (w2_ + 1) / 2,
                     reinterpret_cast<const uint16_t*>(w2b_bf16_.data()), w2p_, Z, tileScratch_.data());
    for (int s = 0; s < S; ++s) {
      float* z = Z + std::size_t(s) * w2p_;
      for (int v = 0; v < nv2; ++v) vstore(z + v * L, lrelu(vadd(vload(z + v * L), vload(b2b_.data() + v * L))));
      store_bf16_row(reinterpret_cast<uint16_t*>(Zb_.data()) + std::size_t(s) * kp_, z, nv2);
    }
    // Head's first layer on the tile unit too: U = LReLU(Z @ Wfa^T + bfa).
    float* Uf = Uf_.data();
    gemm_bf16(reinterpret_cast<const uint16_t*>(Zb_.data()), S, kp_, (w2_ + 1) / 2,
              reinterpret_cast<const uint16_t*>(wfa_bf16_.data()), whp_, Uf);
    for (int s = 0; s < S; ++s)
      for (int v = 0; v < nvh; ++v)
        vstore(U + std::size_t(s) * whp_ + v * L,
               lrelu(vadd(vload(Uf + std::size_t(s) * whp_ + v * L), vload(bfa_.data() + v * L))));
  }
#endif
  // Head.
  if (!bf16_) dense<kLRelu>(Z, w2p_, S, w2_, wfa_t_.data(), nvh, bfa_.data(), U, whp_);
  // Logits, stored by branch: Lg[j][s] (padding lanes zero).
  const float* wfb = wfb_.data();
  const int Sp = sp_;
  float* Lg = Lg_.data();
  for (int s = 0; s < S; ++s) {
    const float* u = U + std::size_t(s) * whp_;
    for (int j = 0; j < 3; ++j) {
      const float* wj = wfb + std::size_t(j) * whp_;
      // One sequential chain over the true width: the same rounding on every vector length (a lane-wise sum and
      // its horizontal reduction would depend on it).
      float acc = u[0] * wj[0];
      for (int k = 1; k < wh_; ++k) acc = __builtin_fmaf(u[k], wj[k], acc);
      Lg[j * Sp + s] = acc + bfb_.data()[j];
    }
  }
  for (int j = 0; j < 3; ++j) std::fill(Lg + j * Sp + S, Lg + (j + 1) * Sp, 0.f);
  // log_sigmoid(z) = min(z, 0) - log(1 + t), t = exp(-|z|); sigmoid(z) = (z >= 0 ? 1 : t) / (1 + t).
  float* LS = LS_.data();
  float* BR = BR_.data();
  const V one = vset1(1.f);
  for (int s0 = 0; s0 < S; s0 += L) {
    V acc = vzero();
    for (int j = 0; j < 3; ++j) {
      const V z = vload(Lg + j * Sp + s0);
      const V t = vexp_nonpos(vsub0(vabs(z)));
      acc = vfma(vset1(aggr_[j]), vsub(vmin(z, vzero()), vlog1p_unit(t)), acc);
      if (branches) vstore(BR + j * Sp + s0, vdiv(vsel_ge0(z, one, t), vadd(one, t)));
    }
    vstore(LS + s0, acc);
  }
  std::copy(LS, LS + S, log_score);
  if (branches)
    for (int s = 0; s < S; ++s)
      for (int j = 0; j < 3; ++j) branches[std::size_t(s) * 3 + j] = BR[j * Sp + s];
}

std::size_t Scorer::memory_bytes() const {
  std::size_t floats = 0;
  for (const detail::FloatBuffer* b :
       {&w1a_t_[0], &w1a_t_[1], &b1a_, &w1b_t_, &b1b_, &w2a_lt_, &w2a_rt_, &b2a_, &w2b_t_, &b2b_, &wfa_t_, &bfa_, &wfb_,
        &bfb_, &cache_, &cacheTmp_, &G_, &P_, &H_, &Z_, &U_, &Lg_, &LS_, &BR_, &locCache_, &locTmp_, &w2b_bf16_,
        &w2a_rt_bf16_, &wfa_bf16_, &Hb_, &Gb_, &Zb_, &tileScratch_, &Uf_})
    floats += b->size();
  return floats * sizeof(float) + std::size_t(kChunk) * m_ * sizeof(int32_t);
}

void Scorer::set_points(const float* points, int n) {
  cache_.resize(std::size_t(std::max(n, 1)) * ldc_);
  cacheTmp_.resize(std::size_t(2) * kRowBlock * w1p_);  // a point-symmetric model's second order: upper half
  n_ = n;
  if (n > 0) compute_point_cache(points, n, cache_.data(), cacheTmp_.data());
}

void Scorer::score_indices(const int32_t* idx, int B, float* log_score, float* branches) {
#if defined(NEFSAC_HAVE_AMX)
  const AmxScope amx(bf16_);  // score_chunk's tile products run inside it
#endif
  for (int b0 = 0; b0 < B; b0 += kChunk) {
    const int S = std::min(kChunk, B - b0);
    score_chunk(idx + std::size_t(b0) * m_, S, cache_.data(), log_score + b0,
                branches ? branches + std::size_t(b0) * 3 : nullptr);
  }
}

void Scorer::score_samples(const float* samples, int B, float* log_score, float* branches) {
#if defined(NEFSAC_HAVE_AMX)
  const AmxScope amx(bf16_);  // score_chunk's tile products run inside it
#endif
  for (int b0 = 0; b0 < B; b0 += kChunk) {
    const int S = std::min(kChunk, B - b0);
    const int n = S * m_;
    compute_point_cache(samples + std::size_t(b0) * m_ * 4, n, locCache_.data(), locTmp_.data());
    score_chunk(locIdx_.get(), S, locCache_.data(), log_score + b0,
                branches ? branches + std::size_t(b0) * 3 : nullptr);
  }
}


detail::ScorerBackend* make_scorer(const NetworkWeights& w, NetworkPrecision precision) {
  return new Scorer(w, precision);
}
bool bf16_compiled() { return kBf16Compiled; }

}  // namespace NEFSAC_KNS
}  // namespace kernels
}  // namespace nefsac
