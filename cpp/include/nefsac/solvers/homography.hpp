// Homographies for DEGENSAC: the 4-point DLT and the homography compatible with F through 3 points.
// O. Chum, T. Werner, J. Matas, "Two-view geometry estimation unaffected by a dominant plane", CVPR 2005;
// Hartley & Zisserman, Result 13.6 (H = A - e' (M^-1 b)^T).
#pragma once
#include "nefsac/geometry/motion.hpp"  // homography_transfer_sq
#include "nefsac/geometry/types.hpp"

namespace nefsac {
// x2 ~ H x1 from 4 points (homogeneous, z = 1). False if three points are collinear.
bool solve_homography_4pt(const Vec3* x1, const Vec3* x2, Mat3* H);
// Weighted DLT from n >= 4 points (conditioned internally). w may be nullptr.
bool fit_homography_linear(const Vec3* x1, const Vec3* x2, const double* w, int n, Mat3* H);
// The homography induced by the plane through 3 correspondences, compatible with F (x2^T F x1 = 0).
bool homography_from_fundamental_3pt(const Mat3& F, const Vec3* x1, const Vec3* x2, Mat3* H);
// Plane and parallax (H&Z 13.3): F = [e']_x H with the epipole e' from two correspondences off the plane.
bool fundamental_from_homography_2pt(const Mat3& H, const Vec3* x1, const Vec3* x2, Mat3* F);
}  // namespace nefsac
