// Native float32 inference of the NeFSAC minimal-sample scoring network (Cavalli et al., ECCV 2022).
//
// Network (per minimal sample of m correspondences, channels (x1, y1, x2, y2)):
//   f_i  = LReLU(W1b LReLU(W1a x_i + b1a) + b1b)                      mlp1, 4 -> width1 -> width1
//   g    = max_i f_i                                                   pooled point feature
//   y_i  = LReLU(W2b LReLU(W2a [f_i; g] + b2a) + b2b)                  mlp2, 2*width1 -> width2 -> width2
//   e    = max_i y_i                                                   sample feature
//   z    = max(e(x1,y1,x2,y2), e(x2,y2,x1,y1))                         image-swap invariance
//   l    = Wfb LReLU(Wfa z + bfa) + bfb                                head -> 3 logits
//   log_score = sum_j aggr_j * log_sigmoid(l_j)                        (score = prod_j sigmoid(l_j)^aggr_j)
// LReLU has slope 0.01.
//
// Point-symmetric variant (NetworkWeights::point_symmetric; beyond the paper, for distilled students): the
// image swap is absorbed per correspondence, f_i = mlp1(x1, y1, x2, y2) + mlp1(x2, y2, x1, y1), and one pass of
// the rest follows (g, y_i, e as above, z = e): image-swap invariant by construction, at half the per-sample work
// of the two passes (one pooled row, m rows of mlp2's second layer instead of 2m), and half the point cache.
//
// Input conventions (the weights decide, nothing is normalised here): essential-matrix models take camera
// coordinates (K^-1 applied to pixels); fundamental-matrix models take each image's pixels mapped to [-1, 1] by
// that image's own width and height (x' = 2x/W - 1, y' = 2y/H - 1).
//
// Evaluation uses the structure of the network: mlp1 and the point half of mlp2's first layer depend on one
// correspondence only, so NetworkScorer::set_points caches, per correspondence and per image order, f_i and
// A_i = W2a[:, :width1] f_i + b2a; a sample then costs the pooled half W2a[:, width1:] g, the per-point
// LReLU(A_i + P), mlp2's second layer on 2m rows, the max-pools and the head (about 47k multiply-adds for
// m = 5 at the default widths). Kernels are register-blocked float32 FMA loops (AVX-512 / AVX2+FMA / portable),
// over chunks of kChunk samples; log_sigmoid / sigmoid are vectorised polynomial approximations (log-score
// absolute error < 1e-6 beyond float32 rounding of the logits; branch probabilities below exp(-87) ~ 1.6e-38
// are clamped to about that value, the log-score is not).
//
// Kernels: one build per instruction-set level (cpp/src/filter/kernels/network_<level>.cpp), chosen at run time
// (nefsac/cpu/cpu.hpp); their float32 results are bit-identical within a stack of the library.
// Precision: float32 throughout; vs a float64 forward the log-score differs by ~1e-6 * |log-score| at worst
// (float32 rounding of the logits), i.e. the score to ~1e-5 relative.
// Speed (one core, AVX-512, 2000 cached points): ~6.5 ms per 10,000 E samples, ~9 ms per 10,000 F samples,
// about 65% of the core's fp32 FMA peak (bench/bench_filter_speed.py). For very large point sets (n >~ 20,000) the cached path becomes memory bound
// and is no faster than score_samples.
#pragma once
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

namespace nefsac {

// Weights in torch layout: every W is [out, in], row-major (a Linear computes x @ W^T + b).
struct NetworkWeights {
  int sample_size = 5;
  int width1 = 32, width2 = 64, width_head = 32;
  std::vector<float> mlp1_w0, mlp1_b0, mlp1_w1, mlp1_b1;  // [width1, 4], [width1], [width1, width1], [width1]
  std::vector<float> mlp2_w0, mlp2_b0, mlp2_w1, mlp2_b1;  // [width2, 2*width1], [width2], [width2, width2], [width2]
  std::vector<float> fin_w0, fin_b0, fin_w1, fin_b1;      // [width_head, width2], [width_head], [3, width_head], [3]
  float aggr[3] = {1.f, 1.f, 1.f};                        // branch exponents of the score
  bool point_symmetric = false;  // f_i summed over both image orders, one pass (see the top of this file)

  // Throws std::invalid_argument with a message naming the offending array on wrong sizes, non-positive or
  // absurd widths / sample size, or non-finite values.
  void check() const;
};


// Arithmetic of the per-sample matrix products of the cached path (the pooled half of mlp2's first layer, mlp2's
// second layer on the 2m rows, the head's first layer: 47k of a cached E sample's 47.2k multiply-adds): Float32, or
// BFloat16 inputs and weights with float32 accumulation on the AMX tile unit (Intel AMX-BF16, Sapphire Rapids and
// later; Linux grants the tile state on request), else with AVX512-BF16's VDPBF16PS (AMD Zen 4, Intel Cooper Lake;
// E_driving_fast 1.55 -> 1.17 ms, F_driving_fast 1.08 -> 0.86 ms, full-width F_driving 6.85 -> 4.62 ms per 10,000
// cached samples on a Zen 4 core). The point cache, biases, activations, max-pools and the output
// layer stay float32. BFloat16 keeps 8 significant bits of those products' inputs: log-scores move by ~1e-3
// relative, the ranking (what the filter needs) hardly at all (bench/results/filter_speed.md: precision curves of
// the shipped models in fp32 and bf16 on held-out KITTI pools). 3x faster per sample (E ~2.2 ms, F ~2.8 ms per
// 10,000 cached samples).
enum class NetworkPrecision { Float32, BFloat16 };

namespace detail {
// One level's implementation of the network (cpp/src/filter/kernels/). Inputs are validated by NetworkScorer.
class ScorerBackend {
 public:
  virtual ~ScorerBackend();
  virtual bool bf16() const = 0;
  virtual void set_points(const float* points, int n) = 0;
  virtual void score_indices(const int32_t* idx, int B, float* log_score, float* branches) = 0;
  virtual void score_samples(const float* samples, int B, float* log_score, float* branches) = 0;
  virtual std::size_t memory_bytes() const = 0;
};
}  // namespace detail

// One per estimate call or per thread: not thread-safe (owns scratch buffers and the point cache); distinct
// instances share nothing and may run concurrently. Construction copies and re-lays out the weights (~40 KB) and
// sizes the scratch; nothing is allocated inside score_* afterwards (set_points allocates the point cache when it
// grows). Results for a sample do not depend on the batch it is scored in, nor on the path (cached == direct,
// bit for bit), nor in Float32 on the kernel level within a stack of the library (nefsac/cpu/cpu.hpp).
class NetworkScorer {
 public:
  // calls w.check(). BFloat16 where unsupported (the kernel level in use has neither AMX-BF16 nor AVX512-BF16, or
  // width2 > 64, or a point-symmetric model) computes in Float32: precision() tells which one is used.
  explicit NetworkScorer(const NetworkWeights& w, NetworkPrecision precision = NetworkPrecision::Float32);
  ~NetworkScorer();
  NetworkScorer(NetworkScorer&&) noexcept;
  NetworkScorer& operator=(NetworkScorer&&) noexcept;
  int sample_size() const { return m_; }
  NetworkPrecision precision() const;
  // True when the kernel level in use runs the BFloat16 path (avx512bf16 or amx).
  static bool bfloat16_supported();

  // samples: (B, m, 4) float32, C order, in the model's input convention.
  // log_score (B): sum_i aggr_i * log_sigmoid(z_i), computed stably. branches (B, 3): sigmoid(z_i), may be nullptr.
  void score_samples(const float* samples, int B, float* log_score, float* branches);

  // Cached path for the RANSAC loop: set the n correspondences once, (n, 4) float32 in the input convention
  // (allocates the cache: ~(width1 + width2) * 2 floats per point, half that for a point-symmetric model) ...
  void set_points(const float* points, int n);
  int num_points() const { return n_; }
  // Heap bytes held (weights, scratch and the point cache).
  std::size_t memory_bytes() const;
  // ... then score B index tuples, (B, m) int32 indices into those points. Throws std::out_of_range on an index
  // outside [0, n) (before writing any output).
  void score_indices(const int32_t* idx, int B, float* log_score, float* branches);

  // Number of samples processed per inner chunk (scratch is sized for this many).
  static constexpr int kChunk = 16;

 private:
  std::unique_ptr<detail::ScorerBackend> impl_;
  int m_ = 0, n_ = 0;
};

}  // namespace nefsac
