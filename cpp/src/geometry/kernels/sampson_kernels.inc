// Squared Sampson errors of a block of points (see sampson_sq_block in nefsac/geometry/epipolar.hpp), compiled
// once per instruction-set level (cpp/src/geometry/kernels/sampson_<level>.cpp defines NEFSAC_KNS). With AVX2
// (every level of the v3 stack: bit-identical errors there) four points at a time with fused multiply-adds, the
// rest one by one with sampson_sq's arithmetic; the generic level all points one by one.
#ifndef NEFSAC_KNS
#error "define NEFSAC_KNS before including sampson_kernels.inc"
#endif
#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#endif

namespace nefsac {
namespace kernels {
namespace NEFSAC_KNS {

// F: 9 doubles, column-major (Eigen's Mat3 storage).
void sampson_sq_block(const double* F, const double* __restrict x1, const double* __restrict y1,
                      const double* __restrict x2, const double* __restrict y2, int b, double* __restrict r2) {
  const double F00 = F[0], F10 = F[1], F20 = F[2], F01 = F[3], F11 = F[4], F21 = F[5], F02 = F[6], F12 = F[7],
               F22 = F[8];
  int i = 0;
#if defined(__AVX2__) && defined(__FMA__)
  const __m256d f00 = _mm256_set1_pd(F00), f01 = _mm256_set1_pd(F01), f02 = _mm256_set1_pd(F02);
  const __m256d f10 = _mm256_set1_pd(F10), f11 = _mm256_set1_pd(F11), f12 = _mm256_set1_pd(F12);
  const __m256d f20 = _mm256_set1_pd(F20), f21 = _mm256_set1_pd(F21), f22 = _mm256_set1_pd(F22);
  const __m256d zero = _mm256_setzero_pd(), big = _mm256_set1_pd(1e300);
  for (; i + 4 <= b; i += 4) {
    const __m256d a1 = _mm256_loadu_pd(x1 + i), b1 = _mm256_loadu_pd(y1 + i);
    const __m256d a2 = _mm256_loadu_pd(x2 + i), b2 = _mm256_loadu_pd(y2 + i);
    const __m256d l0 = _mm256_fmadd_pd(f01, b1, _mm256_fmadd_pd(f00, a1, f02));  // F x1
    const __m256d l1 = _mm256_fmadd_pd(f11, b1, _mm256_fmadd_pd(f10, a1, f12));
    const __m256d l2 = _mm256_fmadd_pd(f21, b1, _mm256_fmadd_pd(f20, a1, f22));
    const __m256d m0 = _mm256_fmadd_pd(f10, b2, _mm256_fmadd_pd(f00, a2, f20));  // F^T x2
    const __m256d m1 = _mm256_fmadd_pd(f11, b2, _mm256_fmadd_pd(f01, a2, f21));
    const __m256d num = _mm256_fmadd_pd(a2, l0, _mm256_fmadd_pd(b2, l1, l2));
    const __m256d den = _mm256_fmadd_pd(l0, l0, _mm256_fmadd_pd(l1, l1, _mm256_fmadd_pd(m0, m0, _mm256_mul_pd(m1, m1))));
    const __m256d q = _mm256_div_pd(_mm256_mul_pd(num, num), den);
    // den > 0 ? num^2 / den : (num == 0 ? 0 : 1e300), as sampson_sq (NaN inputs: 1e300, not NaN).
    const __m256d alt = _mm256_blendv_pd(big, zero, _mm256_cmp_pd(num, zero, _CMP_EQ_OQ));
    _mm256_storeu_pd(r2 + i, _mm256_blendv_pd(alt, q, _mm256_cmp_pd(den, zero, _CMP_GT_OQ)));
  }
#endif
  for (; i < b; ++i) {  // sampson_sq
    const double X1 = x1[i], Y1 = y1[i], X2 = x2[i], Y2 = y2[i];
    const double Fx1_0 = F00 * X1 + F01 * Y1 + F02;
    const double Fx1_1 = F10 * X1 + F11 * Y1 + F12;
    const double Fx1_2 = F20 * X1 + F21 * Y1 + F22;
    const double Ftx2_0 = F00 * X2 + F10 * Y2 + F20;
    const double Ftx2_1 = F01 * X2 + F11 * Y2 + F21;
    const double num = X2 * Fx1_0 + Y2 * Fx1_1 + Fx1_2;
    const double den = Fx1_0 * Fx1_0 + Fx1_1 * Fx1_1 + Ftx2_0 * Ftx2_0 + Ftx2_1 * Ftx2_1;
    r2[i] = den > 0.0 ? num * num / den : (num == 0.0 ? 0.0 : 1e300);
  }
}

}  // namespace NEFSAC_KNS
}  // namespace kernels
}  // namespace nefsac
