// Epipolar geometry helpers: E/F construction, Sampson error, decomposition of E with cheirality.
// Convention everywhere: x2^T E x1 = 0 with x2 = R x1 + t, E = [t]_x R;  F = K2^-T E K1^-1.
#pragma once
#include "nefsac/geometry/types.hpp"

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#endif


namespace nefsac {

Mat3 skew(const Vec3& v);
Mat3 essential_from_pose(const Mat3& R, const Vec3& t);
// F (pixels) from E (normalized): K2^-T E K1^-1. Kinv are the inverses of the intrinsics.
Mat3 fundamental_from_essential(const Mat3& E, const Mat3& K1inv, const Mat3& K2inv);

// Squared Sampson error of one correspondence (inhomogeneous 2D points) under F.
// With F in pixels the result is in squared pixels.
inline double sampson_sq(const Mat3& F, double x1, double y1, double x2, double y2) {
  const double Fx1_0 = F(0, 0) * x1 + F(0, 1) * y1 + F(0, 2);
  const double Fx1_1 = F(1, 0) * x1 + F(1, 1) * y1 + F(1, 2);
  const double Fx1_2 = F(2, 0) * x1 + F(2, 1) * y1 + F(2, 2);
  const double Ftx2_0 = F(0, 0) * x2 + F(1, 0) * y2 + F(2, 0);
  const double Ftx2_1 = F(0, 1) * x2 + F(1, 1) * y2 + F(2, 1);
  const double num = x2 * Fx1_0 + y2 * Fx1_1 + Fx1_2;
  const double den = Fx1_0 * Fx1_0 + Fx1_1 * Fx1_1 + Ftx2_0 * Ftx2_0 + Ftx2_1 * Ftx2_1;
  return den > 0.0 ? num * num / den : (num == 0.0 ? 0.0 : 1e300);
}

// Squared Sampson errors of b <= kSampsonBlock consecutive points (structure-of-arrays input): sampson_sq's
// arithmetic, four points at a time with AVX2 (GCC 12 left the plain loop scalar, its ternary blocking the
// vectorizer: 5% of a filtered F run's CPU time on KITTI 06 hard went to the scalar divisions), the rest one by one.
// The products may round differently from sampson_sq's (fused or not), in the last bits only. Inline, not
// dispatched: every level of the v3 stack (x86-64-v3, so AVX2 and FMA everywhere) runs this same code, and the base
// stack the one-by-one loop; a call through the kernel table per block of 16 cost F up to ~10% of its time.
constexpr int kSampsonBlock = 16;
inline void sampson_sq_block(const Mat3& F, const double* __restrict x1, const double* __restrict y1,
                             const double* __restrict x2, const double* __restrict y2, int b,
                             double* __restrict r2) {
  int i = 0;
#if defined(__AVX2__) && defined(__FMA__)
  const __m256d f00 = _mm256_set1_pd(F(0, 0)), f01 = _mm256_set1_pd(F(0, 1)), f02 = _mm256_set1_pd(F(0, 2));
  const __m256d f10 = _mm256_set1_pd(F(1, 0)), f11 = _mm256_set1_pd(F(1, 1)), f12 = _mm256_set1_pd(F(1, 2));
  const __m256d f20 = _mm256_set1_pd(F(2, 0)), f21 = _mm256_set1_pd(F(2, 1)), f22 = _mm256_set1_pd(F(2, 2));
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
  for (; i < b; ++i) r2[i] = sampson_sq(F, x1[i], y1[i], x2[i], y2[i]);
}

// The four (R, t) candidates of an essential matrix (t unit norm). Returns false if E is not rank-2-like.
bool decompose_essential(const Mat3& E, Mat3 Rs[4], Vec3 ts[4]);

// Depths of the triangulated point (midpoint method) of normalized homogeneous x1 (z=1) and x2 under (R, t):
// lambda1 * x1 in camera 1, lambda2 * x2 in camera 2. Returns false when the rays are parallel.
bool triangulate_depths(const Mat3& R, const Vec3& t, const Vec3& x1, const Vec3& x2, double* lambda1, double* lambda2);

// Chooses, among the four decompositions of E, the pose with the most points in front of both cameras.
// x1, x2: n normalized homogeneous points (z = 1). Returns the number of points in front (0 on failure).
int pose_from_essential(const Mat3& E, const Vec3* x1, const Vec3* x2, int n, Pose* pose);

// The same choice without an SVD (closed-form twisted pair, see epipolar.cpp): for the solver's nearly exact
// essential matrices in the hot loop (cheirality of a minimal sample, labelling). The rotation is exact only for
// an exact E (singular values s, s, 0); pose_from_essential projects a noisy E properly.
int pose_from_essential_fast(const Mat3& E, const Vec3* x1, const Vec3* x2, int n, Pose* pose);

// True when some decomposition of E puts all n points in front of both cameras (early exit; no SVD).
bool essential_cheirality(const Mat3& E, const Vec3* x1, const Vec3* x2, int n);

// True when all n points triangulate in front of both cameras under pose.
bool all_in_front(const Pose& pose, const Vec3* x1, const Vec3* x2, int n);

}  // namespace nefsac
