// Training labels for the NeFSAC sample filter: draw minimal samples of one image pair with ground truth, solve
// each with the project's minimal solvers and measure how good the sample is (Cavalli et al., ECCV 2022, Sec. 3.2
// and supplement "Implementation details").
//
// Per sample (m = 5 for E, m = 7 for F):
//   pose_error   = min over the solver's solutions of max(rotation error, translation angle error), degrees;
//                  180 when the solver returns no usable solution. rot_error / trans_error: that solution's parts.
//                  Rotation error: angle of R_est R_gt^T. Translation error: angle between t_est and t_gt, sign-
//                  agnostic (acos |<t_est, t_gt>|), as in nefsac.eval.metrics. The pose of each E is chosen among
//                  its four decompositions by cheirality on the sample's own points (pose_from_essential).
//   sampson      = max over the sample's points of the Sampson distance (pixels) under the ground-truth F.
//   driving_error (expert branch, autonomous driving; camera frame x right, y down, z forward):
//                  min over solutions of max(rotation residual, translation elevation), degrees, where
//                  rotation residual = min_psi angle(R_y(psi)^T R)  (the part of R that is not a rotation about the
//                  vertical camera axis; closed form: acos((sqrt((R00+R22)^2 + (R02-R20)^2) + R11 - 1) / 2)),
//                  translation elevation = asin(|t_y| / |t|)  (vertical component of the unit translation as an
//                  angle). 0 for a planar motion (yaw + horizontal translation), e.g. KITTI.
//   photo_error  (expert branch, photo collections; "the relative rotation is either almost horizontal or almost
//                  vertical"): min over solutions and over rho in {0, +90, -90} degrees of the rotation residual of
//                  R_z(rho)^T R, degrees: the relative rotation is a rotation about the vertical (gravity) axis,
//                  possibly composed with a 90-degree roll (one photo in landscape, the other in portrait).
//                  The translation is not constrained.
//   Expert errors depend on the sample only (not on the ground truth): they tell whether the sample admits a
//   motion that satisfies the prior.
//
// Determinism: samples are drawn in chunks of kLabelChunk; chunk c uses its own Rng seeded from (seed, c), so the
// result depends on (seed, n, m, B) only, never on the thread count.
#pragma once
#include <cstdint>
#include <vector>

#include "nefsac/geometry/types.hpp"

namespace nefsac {

enum class LabelProblem { Essential, Fundamental };

constexpr int64_t kLabelChunk = 1024;

struct LabelPair {
  const double* x1 = nullptr;  // n x 2 pixels, row-major
  const double* x2 = nullptr;
  int n = 0;
  Mat3 K1 = Mat3::Identity(), K2 = Mat3::Identity();
  Mat3 R = Mat3::Identity();   // ground truth: x2 = R x1 + t
  Vec3 t = Vec3::Zero();
};

// Output arrays (each of length B, indices B x m); the caller owns the storage. Any pointer except indices may be
// nullptr to skip that output.
struct LabelOutput {
  double* pose_error = nullptr;
  double* rot_error = nullptr;
  double* trans_error = nullptr;
  double* sampson = nullptr;
  double* driving_error = nullptr;
  double* photo_error = nullptr;
  int32_t* num_solutions = nullptr;
};

inline int label_sample_size(LabelProblem p) { return p == LabelProblem::Essential ? 5 : 7; }

// B samples of m distinct indices in [0, n) (n >= m), written to out (B x m). Deterministic in (seed, n, m, B).
void draw_minimal_samples(int n, int m, int64_t B, uint64_t seed, int32_t* out, int threads = 0);

// Labels B given samples (B x m indices into the pair's points). threads <= 0: hardware concurrency.
// Throws std::invalid_argument on bad input (n < m, index out of range, non-invertible K).
void label_minimal_samples(const LabelPair& pair, LabelProblem problem, const int32_t* indices, int64_t B,
                           const LabelOutput& out, int threads = 0);

// Per-point Sampson distance (pixels) under the ground-truth F of the pair (n values).
std::vector<double> ground_truth_sampson(const LabelPair& pair);

// The expert errors of one relative pose (degrees), as defined above.
double driving_prior_error(const Mat3& R, const Vec3& t);
double photo_prior_error(const Mat3& R);
// min_psi angle(R_y(psi)^T R), degrees.
double vertical_axis_residual(const Mat3& R);

}  // namespace nefsac
