// The NeFSAC network's kernels (see nefsac/filter/network.hpp), compiled once per instruction-set level: each
// cpp/src/filter/kernels/network_<level>.cpp defines NEFSAC_KNS (the level's namespace) and includes this file
// under that level's compiler flags. Everything here lives in nefsac::kernels::NEFSAC_KNS or in an unnamed
// namespace, and nothing instantiates a template shared with other files, so that no code compiled for one level
// can be picked by the linker for another (tests/test_cpu_levels.py checks the objects' symbols).
//
// Float32 results are bit-identical across the levels of the v3 stack (avx2, avx512, avx512bf16, amx): every
// output is the same sequence of fused multiply-adds, max-pools are exact and add the bias first on every path,
// and the only reduction across a vector's lanes (the head's output layer) is one sequential chain over the true
// width. The generic level (the base stack) multiplies and adds unfused: the last bits differ from those.
#ifndef NEFSAC_KNS
#error "define NEFSAC_KNS before including network_kernels.inc"
#endif
#include "nefsac/filter/network.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <cstdlib>
#include <limits>
#include <new>
#if defined(__linux__)
#include <sys/mman.h>
#endif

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
#if defined(__SSE4_1__) && !defined(__AVX2__)
#include <smmintrin.h>
#endif

namespace nefsac {
namespace kernels {
namespace NEFSAC_KNS {

// A scalar multiply-add: fused on the levels with an FMA unit (all of the v3 stack's), plain in the generic level.
inline float fmadd(float a, float b, float c) {
#if defined(__FMA__)
  return __builtin_fmaf(a, b, c);
#else
  return a * b + c;
#endif
}

#if defined(NEFSAC_HAVE_BF16)
constexpr bool kBf16Compiled = true;
#else
constexpr bool kBf16Compiled = false;
#endif

// 64-byte aligned float buffer (no std::vector so that resizing never value-initialises hot buffers twice). One
// class per level, not a shared one: every function a kernel file instantiates must be its level's own, or the
// linker could pick a copy compiled for a higher level for everyone (the kernel_symbols test).
class FloatBuffer {
 public:
  FloatBuffer() = default;
  FloatBuffer(const FloatBuffer&) = delete;
  FloatBuffer& operator=(const FloatBuffer&) = delete;
  ~FloatBuffer() { std::free(p_); }
  // Discards the contents when it grows. Large buffers (the point cache, accessed at random) are 2 MiB aligned and
  // asked to be backed by transparent huge pages: with 4 KiB pages, random row accesses into a cache of many MiB
  // miss the TLB on every row.
  void resize(std::size_t n) {
    if (n <= cap_ && p_) {
      n_ = n;
      return;
    }
    constexpr std::size_t kHuge = std::size_t(2) << 20;
    const std::size_t raw = (n > 0 ? n : 1) * sizeof(float);
    const std::size_t align = raw >= kHuge ? kHuge : 64;
    const std::size_t bytes = (raw + align - 1) / align * align;
    void* p = std::aligned_alloc(align, bytes);
    if (!p) throw std::bad_alloc();
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    if (align == kHuge) (void)madvise(p, bytes, MADV_HUGEPAGE);  // best effort
#endif
    std::free(p_);
    p_ = static_cast<float*>(p);
    n_ = n;
    cap_ = bytes / sizeof(float);
  }
  float* data() { return p_; }
  const float* data() const { return p_; }
  std::size_t size() const { return n_; }

 private:
  float* p_ = nullptr;
  std::size_t n_ = 0, cap_ = 0;
};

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
  FloatBuffer w1a_t_[2], b1a_, w1b_t_, b1b_, w2a_lt_, w2a_rt_, b2a_, w2b_t_, b2b_, wfa_t_, bfa_, wfb_, bfb_;
  // Point cache (set_points): per point [f(o=0) | A(o=0) | f(o=1) | A(o=1)], ldc_ floats ([f | A] with f summed
  // over the orders for a point-symmetric model).
  int n_ = 0, ldc_ = 0;
  FloatBuffer cache_, cacheTmp_;
  // Per-chunk scratch.
  FloatBuffer G_, P_, H_, Z_, U_;
  int sp_ = 0;                              // kChunk rounded up to the vector length
  FloatBuffer Lg_, LS_, BR_;        // logits / log-scores / branches of a chunk, by branch
  FloatBuffer locCache_, locTmp_;  // direct path: per-chunk point cache
  FloatBuffer locIdx_;  // int32 indices 0, 1, ... of the direct path (kChunk x m)
  // BFloat16 path: the weights in the tile unit's pair-interleaved layout, a chunk's activations in bf16 (rows
  // padded to 16), the float32 outputs of the pooled-half and head products (P_, Uf_), and the 16 x 32 float
  // scratch through which mlp2's second layer goes straight into the max-pool (tileScratch_). kp_: width2 padded
  // to 32 (one tile row). The pooled half of mlp2's first layer and the head's first layer run there too (kp1_:
  // width1 padded to 32).
  bool bf16_ = false;
  int kp_ = 0, kp1_ = 0, rows_ = 0, rowsG_ = 0, rowsZ_ = 0;
  FloatBuffer w2b_bf16_, w2a_rt_bf16_, wfa_bf16_, Hb_, Gb_, Zb_, tileScratch_, Uf_;
};

namespace {
#include "network_tiles.inc"

void transpose_pad(const std::vector<float>& src, int out, int in_total, int col0, int kin, int outp,
                   FloatBuffer& dst, const int* col_perm = nullptr) {
  dst.resize(std::size_t(kin) * outp);
  std::fill(dst.data(), dst.data() + dst.size(), 0.f);
  for (int k = 0; k < kin; ++k) {
    const int col = col0 + (col_perm ? col_perm[k] : k);
    for (int j = 0; j < out; ++j) dst.data()[std::size_t(k) * outp + j] = src[std::size_t(j) * in_total + col];
  }
}
void copy_pad(const std::vector<float>& src, int n, int np, FloatBuffer& dst) {
  dst.resize(np);
  std::fill(dst.data(), dst.data() + np, 0.f);
  std::copy(src.begin(), src.begin() + n, dst.data());
}

constexpr int kRowBlock = 256;  // rows of the mlp1 hidden layer computed at a time (scratch size)

#include "network_bf16.inc"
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
  locIdx_.resize(std::size_t(S) * m_);
  int32_t* li = reinterpret_cast<int32_t*>(locIdx_.data());  // fresh storage: its elements are int32 from here on
  for (int i = 0; i < S * m_; ++i) li[i] = i;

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
                   FloatBuffer& dst) {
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
    auto zeroed = [](FloatBuffer& b, std::size_t n) {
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
// g[:NV L] = max_i rows[i][:NV L] (i < m): NV independent max chains over row pointers computed once (re-deriving
// each row's address per vector would be half of the pooling's instructions at F's widths).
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
      for (int k = 1; k < wh_; ++k) acc = fmadd(u[k], wj[k], acc);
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
  for (const FloatBuffer* b :
       {&w1a_t_[0], &w1a_t_[1], &b1a_, &w1b_t_, &b1b_, &w2a_lt_, &w2a_rt_, &b2a_, &w2b_t_, &b2b_, &wfa_t_, &bfa_, &wfb_,
        &bfb_, &cache_, &cacheTmp_, &G_, &P_, &H_, &Z_, &U_, &Lg_, &LS_, &BR_, &locCache_, &locTmp_, &w2b_bf16_,
        &w2a_rt_bf16_, &wfa_bf16_, &Hb_, &Gb_, &Zb_, &tileScratch_, &Uf_})
    floats += b->size();
  return floats * sizeof(float) + locIdx_.size() * sizeof(int32_t);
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
    score_chunk(reinterpret_cast<const int32_t*>(locIdx_.data()), S, locCache_.data(), log_score + b0,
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
