// Epipolar geometry helpers: E/F construction, Sampson error, decomposition of E with cheirality.
// Convention everywhere: x2^T E x1 = 0 with x2 = R x1 + t, E = [t]_x R;  F = K2^-T E K1^-1.
#pragma once
#include "nefsac/geometry/types.hpp"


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
// arithmetic, four points at a time (fused multiply-adds: the products may round differently from sampson_sq's,
// in the last bits only), the rest one by one; the kernel of the level in use (geometry/kernels/), bit-identical
// on every level of a stack of the library.
constexpr int kSampsonBlock = 16;
void sampson_sq_block(const Mat3& F, const double* __restrict x1, const double* __restrict y1,
                      const double* __restrict x2, const double* __restrict y2, int b, double* __restrict r2);
// The same kernel as a function pointer (F: Mat3::data(), column-major), for loops over many blocks: fetched once.
using SampsonBlockKernel = void (*)(const double* F, const double* x1, const double* y1, const double* x2,
                                    const double* y2, int b, double* r2);
SampsonBlockKernel sampson_block_kernel();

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
