// Would integer arithmetic beat float32 for the network's bulk layer on an AVX2 core? A 5-row x 16-column
// register tile over K = 64 (the shape of mlp2's second layer on a sample's points), with the data in L1:
// float32 FMA (8 multiply-adds per instruction, 2 ports on Zen 3) against int16 VPMADDWD + VPADDD (16
// multiply-adds per pair of instructions). Reports GMAC/s for each; best of 5 rounds.
// Measured on AMD EPYC Zen 3 (AVX2): fp32 37-39, int16 33-37 GMAC/s: no gain. A chain probe on the same core
// read VPMADDWD at ~1 per cycle (2.1 G/s), VPMADDUBSW (int8 x uint8 -> saturated int16) at ~1.1 per cycle, so
// the integer multipliers give the same multiply-adds per cycle as the two FMA ports, and int8 would need its
// saturating int16 sums widened. The float32 kernels stay (network.cpp); the 5x-PyTorch target then needs the
// FMA peak itself where PyTorch runs fast (README, filter_precision).
// Build: g++ -O3 -march=native -o int16_vs_fp32_kernel bench/int16_vs_fp32_kernel.cpp
#include <immintrin.h>
#include <chrono>
#include <cstdio>
#include <cstdint>
#include <cstring>
#include <algorithm>
constexpr int K = 64, R = 5, CB = 2;
alignas(64) float inF[R * K]; alignas(64) float wF[K * CB * 8];
alignas(64) int16_t inI[R * K]; alignas(64) int16_t wI[K * CB * 8];
alignas(64) float outF[R * CB * 8]; alignas(64) int32_t outI[R * CB * 8];
__attribute__((noinline)) void kf(const float* in, const float* w, float* out) {
  __m256 acc[R][CB];
  for (int r = 0; r < R; ++r) for (int c = 0; c < CB; ++c) acc[r][c] = _mm256_setzero_ps();
#pragma GCC unroll 4
  for (int k = 0; k < K; ++k) {
    __m256 w0 = _mm256_load_ps(w + k * CB * 8), w1 = _mm256_load_ps(w + k * CB * 8 + 8);
#pragma GCC unroll 5
    for (int r = 0; r < R; ++r) { __m256 b = _mm256_broadcast_ss(in + r * K + k); acc[r][0] = _mm256_fmadd_ps(b, w0, acc[r][0]); acc[r][1] = _mm256_fmadd_ps(b, w1, acc[r][1]); }
  }
  for (int r = 0; r < R; ++r) for (int c = 0; c < CB; ++c) _mm256_store_ps(out + (r * CB + c) * 8, acc[r][c]);
}
__attribute__((noinline)) void ki(const int16_t* in, const int16_t* w, int32_t* out) {
  __m256i acc[R][CB];
  for (int r = 0; r < R; ++r) for (int c = 0; c < CB; ++c) acc[r][c] = _mm256_setzero_si256();
#pragma GCC unroll 4
  for (int k = 0; k < K; k += 2) {
    __m256i w0 = _mm256_load_si256((const __m256i*)(w + k * CB * 8)), w1 = _mm256_load_si256((const __m256i*)(w + k * CB * 8 + 16));
#pragma GCC unroll 5
    for (int r = 0; r < R; ++r) {
      int32_t pr; std::memcpy(&pr, in + r * K + k, 4);
      __m256i b = _mm256_set1_epi32(pr);
      acc[r][0] = _mm256_add_epi32(acc[r][0], _mm256_madd_epi16(b, w0));
      acc[r][1] = _mm256_add_epi32(acc[r][1], _mm256_madd_epi16(b, w1));
    }
  }
  for (int r = 0; r < R; ++r) for (int c = 0; c < CB; ++c) _mm256_store_si256((__m256i*)(out + (r * CB + c) * 8), acc[r][c]);
}
int main() {
  for (int i = 0; i < R * K; ++i) { inF[i] = 0.01f * (i % 7); inI[i] = i % 7; }
  for (int i = 0; i < K * CB * 8; ++i) { wF[i] = 0.01f * (i % 5); wI[i] = i % 5; }
  const long N = 2000000;
  double bf = 0, bi = 0;
  for (int rep = 0; rep < 5; ++rep) {
    auto t0 = std::chrono::steady_clock::now();
    for (long i = 0; i < N; ++i) { kf(inF, wF, outF); asm volatile("" ::: "memory"); }
    auto t1 = std::chrono::steady_clock::now();
    for (long i = 0; i < N; ++i) { ki(inI, wI, outI); asm volatile("" ::: "memory"); }
    auto t2 = std::chrono::steady_clock::now();
    double macs = double(N) * R * K * CB * 8 * 1e-9;
    bf = std::max(bf, macs / std::chrono::duration<double>(t1 - t0).count());
    bi = std::max(bi, macs / std::chrono::duration<double>(t2 - t1).count());
  }
  printf("fp32 FMA %.1f GMAC/s, int16 VPMADDWD %.1f GMAC/s (best of 5; checksum %g %d)\n", bf, bi, outF[3], outI[3]);
}
