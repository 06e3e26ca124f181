// The network kernels' vector abstraction (L lanes per vector: AVX-512, AVX2+FMA or portable) and register
// tiles; included by network_kernels.inc inside its level's unnamed namespace.

// ---------------------------------------------------------------------------------------------------------------
// Vector abstraction: L lanes; tiles of up to RMAX rows x CBMAX vectors of accumulators.
// ---------------------------------------------------------------------------------------------------------------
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
#elif defined(__SSE4_1__)
// The base stack's generic level on x86-64 (x86-64-v2: SSE4.2): 4 lanes, a multiply and an add where the vector
// levels fuse them (a fused std::fma is a library call per element without an FMA unit: ~20x slower). Its scores
// differ from theirs in the last bits, as everything else in the base stack does from the v3 stack.
constexpr int L = 4, CBMAX = 2, RMAX = 4;  // 8 accumulators + 2 weights + broadcast (16 xmm)
using V = __m128;
NEFSAC_INLINE V vload(const float* p) { return _mm_loadu_ps(p); }
NEFSAC_INLINE void vstore(float* p, V v) { _mm_storeu_ps(p, v); }
NEFSAC_INLINE V vset1(float x) { return _mm_set1_ps(x); }
NEFSAC_INLINE V vzero() { return _mm_setzero_ps(); }
NEFSAC_INLINE V vfma(V a, V b, V c) { return _mm_add_ps(_mm_mul_ps(a, b), c); }
NEFSAC_INLINE V vadd(V a, V b) { return _mm_add_ps(a, b); }
NEFSAC_INLINE V vmul(V a, V b) { return _mm_mul_ps(a, b); }
NEFSAC_INLINE V vmax(V a, V b) { return _mm_max_ps(a, b); }
NEFSAC_INLINE float vsum(V a) {
  __m128 s = _mm_add_ps(a, _mm_movehl_ps(a, a));
  s = _mm_add_ss(s, _mm_movehdup_ps(s));
  return _mm_cvtss_f32(s);
}
NEFSAC_INLINE V vmin(V a, V b) { return _mm_min_ps(a, b); }
NEFSAC_INLINE V vdiv(V a, V b) { return _mm_div_ps(a, b); }
NEFSAC_INLINE V vabs(V a) { return _mm_andnot_ps(_mm_set1_ps(-0.f), a); }
NEFSAC_INLINE V vsel_ge0(V z, V a, V b) { return _mm_blendv_ps(b, a, _mm_cmpge_ps(z, vzero())); }
NEFSAC_INLINE V vround(V a) { return _mm_round_ps(a, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC); }
NEFSAC_INLINE V vscale2(V p, V n) {  // p * 2^n for integral n in [-126, 127]
  const __m128i e = _mm_slli_epi32(_mm_add_epi32(_mm_cvtps_epi32(n), _mm_set1_epi32(127)), 23);
  return _mm_mul_ps(p, _mm_castsi128_ps(e));
}
#else
// Portable fallback (the base stack's generic level elsewhere than x86): plain loops that the compiler vectorises
// with what the baseline has, a multiply and an add where the vector levels fuse them.
constexpr int L = 8, CBMAX = 1, RMAX = 4;
struct V { float v[L]; };
NEFSAC_INLINE V vload(const float* p) { V r; for (int i = 0; i < L; ++i) r.v[i] = p[i]; return r; }
NEFSAC_INLINE void vstore(float* p, V a) { for (int i = 0; i < L; ++i) p[i] = a.v[i]; }
NEFSAC_INLINE V vset1(float x) { V r; for (int i = 0; i < L; ++i) r.v[i] = x; return r; }
NEFSAC_INLINE V vzero() { return vset1(0.f); }
NEFSAC_INLINE V vfma(V a, V b, V c) { V r; for (int i = 0; i < L; ++i) r.v[i] = a.v[i] * b.v[i] + c.v[i]; return r; }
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
                                    const float* __restrict bias, int row0, int rows_per, float* __restrict z,
                                    int ldz) {
  V acc[R][CB];
  fma_tile<R, CB>(in, ldi, K, wt, ldw, bias, acc);  // the bias first, as dense_maxpool_lrelu: the same rounding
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
void maxpool_seg_rows(const float* in, int ldi, int nrows, int K, const float* wt, int ldw, const float* bias,
                      int rows_per, float* z, int ldz) {
  int r = 0;
  for (int t = tile6_count(nrows); t > 0; --t, r += 6)
    maxpool_tile_seg<6, CB>(in + std::size_t(r) * ldi, ldi, K, wt, ldw, bias, r, rows_per, z, ldz);
  for (; r + RMAX <= nrows; r += RMAX)
    maxpool_tile_seg<RMAX, CB>(in + std::size_t(r) * ldi, ldi, K, wt, ldw, bias, r, rows_per, z, ldz);
  for (; r < nrows; ++r)
    maxpool_tile_seg<1, CB>(in + std::size_t(r) * ldi, ldi, K, wt, ldw, bias, r, rows_per, z, ldz);
}
// z[s][:Np] = LReLU(max over sample s's rows of (bias + in[r] @ wt)), S samples of rows_per rows each: the
// same operations as dense_maxpool_lrelu's, so the same bits, whichever path a level takes.
void dense_maxpool_lrelu_flat(const float* in, int ldi, int S, int rows_per, int K, const float* wt, int nv,
                              const float* bias, float* z, int ldz) {
  const int ldw = nv * L;
  for (int s = 0; s < S; ++s)
    for (int v = 0; v < nv; ++v) vstore(z + std::size_t(s) * ldz + v * L, vset1(-std::numeric_limits<float>::infinity()));
  for (int c = 0; c < nv; c += CBMAX) {
    if (nv - c >= 2)
      maxpool_seg_rows<2>(in, ldi, S * rows_per, K, wt + c * L, ldw, bias + c * L, rows_per, z + c * L, ldz);
    else
      maxpool_seg_rows<1>(in, ldi, S * rows_per, K, wt + c * L, ldw, bias + c * L, rows_per, z + c * L, ldz);
  }
  for (int s = 0; s < S; ++s)
    for (int v = 0; v < nv; ++v) {
      float* zv = z + std::size_t(s) * ldz + v * L;
      vstore(zv, lrelu(vload(zv)));
    }
}
#endif

// Transposed copy with zero padding: dst[k][j] = src[j][col0 + k] for j < out, k < kin; dst is kin x outp.
