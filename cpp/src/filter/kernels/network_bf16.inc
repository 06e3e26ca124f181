// The network kernels' bfloat16 products: on the AMX tile unit (amx level) or with AVX512-BF16's VDPBF16PS
// (avx512bf16); included by network_kernels.inc inside its level's unnamed namespace.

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
