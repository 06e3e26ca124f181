// Single-core fp32 FMA throughput microbenchmark (used by bench_filter_speed.py).
// Runs NACC independent accumulator chains of fused multiply-adds (enough to cover FMA latency on all ports),
// for the widest vector ISA the compiler was told about (-march=native), and reports the best-of-N rate in
// GFMA/s (one FMA = one multiply-add per lane; FLOP/s = 2x this). Timed by the wall clock (best of N: noise
// from a shared machine only lowers a run's rate); the thread-CPU-clock rate is printed for information (in a
// VM with steal-time accounting it can over-estimate).
// Build: g++ -O3 -march=native -o fma_peak fma_peak.cpp
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <immintrin.h>
#include <time.h>

#if defined(__AVX512F__)
using V = __m512;
static constexpr int kLanes = 16;
static const char* kIsa = "avx512f";
static inline V vset(float x) { return _mm512_set1_ps(x); }
static inline V vfma(V a, V b, V c) { return _mm512_fmadd_ps(a, b, c); }
static inline V vadd(V a, V b) { return _mm512_add_ps(a, b); }
static inline float vsum(V a) { return _mm512_reduce_add_ps(a); }
#elif defined(__AVX2__) && defined(__FMA__)
using V = __m256;
static constexpr int kLanes = 8;
static const char* kIsa = "avx2+fma";
static inline V vset(float x) { return _mm256_set1_ps(x); }
static inline V vfma(V a, V b, V c) { return _mm256_fmadd_ps(a, b, c); }
static inline V vadd(V a, V b) { return _mm256_add_ps(a, b); }
static inline float vsum(V a) {
  alignas(32) float t[8]; _mm256_store_ps(t, a); float s = 0; for (float x : t) s += x; return s;
}
#else
#error "fma_peak needs AVX2+FMA or AVX-512 (compile with -march=native on an x86-64 machine that has them)"
#endif

// Independent chains: >= FMA latency (4) x FMA ports (2), with margin, and with the two constants within the
// register file: 16 of 32 zmm; 12 of 16 ymm on AVX2 (16 chains there spilled three accumulators to the stack, whose
// store-to-load round trips cap the probe at ~1.3 FMAs a cycle: 28.7 GFMA/s on a Zen 3 core, not the core's peak).
#if defined(__AVX512F__)
static constexpr int NACC = 16;
#else
static constexpr int NACC = 12;
#endif

__attribute__((noinline)) static float run(long iters, float m, float a) {
  const V vm = vset(m), va = vset(a);
  V c[NACC];
#pragma GCC unroll 16
  for (int k = 0; k < NACC; ++k) c[k] = vset(1.0f + 0.01f * k);
  for (long it = 0; it < iters; ++it) {
#pragma GCC unroll 16
    for (int k = 0; k < NACC; ++k) c[k] = vfma(c[k], vm, va);
  }
  V s = c[0];
#pragma GCC unroll 16
  for (int k = 1; k < NACC; ++k) s = vadd(s, c[k]);
  return vsum(s);
}

static double cpu_now() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(int argc, char** argv) {
  const long iters = argc > 1 ? std::atol(argv[1]) : 20000000L;
  const int reps = argc > 2 ? std::atoi(argv[2]) : 7;
  double best_cpu = 0, best_wall = 0;
  float sink = 0;
  run(iters / 10, 0.999999f, 1e-7f);  // warm up (frequency ramp, AVX-512 license)
  for (int r = 0; r < reps; ++r) {
    const double c0 = cpu_now();
    auto t0 = std::chrono::steady_clock::now();
    sink += run(iters, 0.999999f, 1e-7f);
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double cpu = cpu_now() - c0;
    const double fmas = double(iters) * NACC * kLanes * 1e-9;
    best_cpu = std::max(best_cpu, fmas / cpu);
    best_wall = std::max(best_wall, fmas / wall);
  }
  std::printf("isa=%s lanes=%d chains=%d best_gfma_per_s=%.3f gflops=%.3f cpu_clock_gfma_per_s=%.3f (sink %g)\n",
              kIsa, kLanes, NACC, best_wall, 2 * best_wall, best_cpu, double(sink));
  return 0;
}
