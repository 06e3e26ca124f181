// Batched, multi-threaded minimal-sample labelling for training the NeFSAC filter (see labels.hpp).
#include "nefsac/training/labels.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "nefsac/estimators/prepare.hpp"
#include "nefsac/parallel.hpp"
#include "nefsac/geometry/epipolar.hpp"
#include "nefsac/robust/rng.hpp"
#include "nefsac/solvers/essential_5pt.hpp"
#include "nefsac/solvers/fundamental_7pt.hpp"

namespace nefsac {
namespace {

constexpr double kRadToDeg = 57.29577951308232;

double acos_deg(double c) { return std::acos(std::clamp(c, -1.0, 1.0)) * kRadToDeg; }

// Runs fn(chunk) for chunk in [0, chunks) on `threads` threads (parallel_for: dynamic assignment, exceptions
// rethrown after the join; results are per chunk, so the outcome does not depend on the assignment).
template <class Fn>
void parallel_chunks(int64_t chunks, int threads, Fn&& fn) {
  if (chunks <= 0) return;
  parallel_for(size_t(chunks), threads, [&](size_t c) { fn(int64_t(c)); });
}

uint64_t chunk_seed(uint64_t seed, int64_t chunk) {
  // splitmix-style mixing of (seed, chunk) so that neighbouring chunks get unrelated streams.
  uint64_t z = seed * 0x9e3779b97f4a7c15ULL + uint64_t(chunk) * 0xd1b54a32d192ed03ULL + 0x632be59bd9b4e019ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

Vec3 normalized(const Mat3& Kinv, double x, double y) {
  Vec3 h = Kinv * Vec3(x, y, 1.0);
  return h / h(2);
}

struct PoseErrors {
  double pose = 180.0, rot = 180.0, trans = 180.0;
};

PoseErrors pose_errors(const Pose& p, const Mat3& R_gt, const Vec3& t_gt_unit, bool has_t) {
  PoseErrors e;
  e.rot = acos_deg(0.5 * ((p.R * R_gt.transpose()).trace() - 1.0));
  const double nt = p.t.norm();
  if (!has_t) {
    e.trans = 0.0;
  } else if (nt > 0.0) {
    e.trans = acos_deg(std::abs(p.t.dot(t_gt_unit)) / nt);
  }
  e.pose = std::max(e.rot, e.trans);
  return e;
}

Mat3 rot_z(double deg) {
  const double a = deg / kRadToDeg, c = std::cos(a), s = std::sin(a);
  Mat3 R;
  R << c, -s, 0, s, c, 0, 0, 0, 1;
  return R;
}


}  // namespace

double vertical_axis_residual(const Mat3& R) {
  // max_psi trace(R_y(psi)^T R) = sqrt((R00 + R22)^2 + (R02 - R20)^2) + R11.
  const double a = R(0, 0) + R(2, 2), b = R(0, 2) - R(2, 0);
  return acos_deg(0.5 * (std::sqrt(a * a + b * b) + R(1, 1) - 1.0));
}

double driving_prior_error(const Mat3& R, const Vec3& t) {
  const double nt = t.norm();
  const double elev = nt > 0.0 ? std::asin(std::min(1.0, std::abs(t(1)) / nt)) * kRadToDeg : 0.0;
  return std::max(vertical_axis_residual(R), elev);
}

double photo_prior_error(const Mat3& R) {
  static const Mat3 Rz[3] = {Mat3::Identity(), rot_z(90.0), rot_z(-90.0)};
  double best = 180.0;
  for (const Mat3& Z : Rz) best = std::min(best, vertical_axis_residual(Z.transpose() * R));
  return best;
}

std::vector<double> ground_truth_sampson(const LabelPair& pair) {
  const Mat3 E = essential_from_pose(pair.R, pair.t);
  const Mat3 F = fundamental_from_essential(E, pair.K1.inverse(), pair.K2.inverse());
  std::vector<double> s(pair.n);
  for (int i = 0; i < pair.n; ++i)
    s[i] = std::sqrt(sampson_sq(F, pair.x1[2 * i], pair.x1[2 * i + 1], pair.x2[2 * i], pair.x2[2 * i + 1]));
  return s;
}

void draw_minimal_samples(int n, int m, int64_t B, uint64_t seed, int32_t* out, int threads) {
  if (m < 1 || n < m) throw std::invalid_argument("draw_minimal_samples: need n >= m >= 1");
  if (B < 0) throw std::invalid_argument("draw_minimal_samples: negative sample count");
  const int64_t chunks = (B + kLabelChunk - 1) / kLabelChunk;
  parallel_chunks(chunks, threads, [&](int64_t c) {
    Rng rng(chunk_seed(seed, c));
    const int64_t end = std::min(B, (c + 1) * kLabelChunk);
    for (int64_t b = c * kLabelChunk; b < end; ++b) {
      int32_t* s = out + b * m;
      for (int k = 0; k < m; ++k) {
        int32_t v;
        bool dup;
        do {
          v = int32_t(rng.uniform(uint32_t(n)));
          dup = false;
          for (int j = 0; j < k; ++j) dup |= (s[j] == v);
        } while (dup);
        s[k] = v;
      }
    }
  });
}

void label_minimal_samples(const LabelPair& pair, LabelProblem problem, const int32_t* indices, int64_t B,
                           const LabelOutput& out, int threads) {
  const int m = label_sample_size(problem);
  const int n = pair.n;
  if (n < m) throw std::invalid_argument("label_minimal_samples: fewer correspondences than the sample size");
  if (std::abs(pair.K1.determinant()) < 1e-12 || std::abs(pair.K2.determinant()) < 1e-12)
    throw std::invalid_argument("label_minimal_samples: singular intrinsics");
  for (int64_t i = 0; i < B * m; ++i)
    if (indices[i] < 0 || indices[i] >= n) throw std::invalid_argument("label_minimal_samples: index out of range");

  const Mat3 K1inv = pair.K1.inverse(), K2inv = pair.K2.inverse();
  const std::vector<double> point_sampson = ground_truth_sampson(pair);
  const bool has_t = pair.t.norm() > 1e-12;
  const Vec3 t_unit = has_t ? Vec3(pair.t.normalized()) : Vec3::Zero();

  // Normalized (K^-1) points for E and for the pose of F; conditioned pixels for the 7-point solver.
  std::vector<Vec3> n1(n), n2(n), c1, c2;
  for (int i = 0; i < n; ++i) {
    n1[i] = normalized(K1inv, pair.x1[2 * i], pair.x1[2 * i + 1]);
    n2[i] = normalized(K2inv, pair.x2[2 * i], pair.x2[2 * i + 1]);
  }
  Mat3 T1 = Mat3::Identity(), T2 = Mat3::Identity();
  if (problem == LabelProblem::Fundamental) {
    T1 = hartley_conditioning(pair.x1, n);
    T2 = hartley_conditioning(pair.x2, n);
    c1.resize(n);
    c2.resize(n);
    for (int i = 0; i < n; ++i) {
      c1[i] = T1 * Vec3(pair.x1[2 * i], pair.x1[2 * i + 1], 1.0);
      c2[i] = T2 * Vec3(pair.x2[2 * i], pair.x2[2 * i + 1], 1.0);
    }
  }
  const Mat3 T2t = T2.transpose();
  const Mat3 K2t = pair.K2.transpose();

  const int64_t chunks = (B + kLabelChunk - 1) / kLabelChunk;
  parallel_chunks(chunks, threads, [&](int64_t c) {
    std::vector<Mat3> models;
    models.reserve(10);
    Vec3 s1[7], s2[7], q1[7], q2[7];
    const int64_t end = std::min(B, (c + 1) * kLabelChunk);
    for (int64_t b = c * kLabelChunk; b < end; ++b) {
      const int32_t* idx = indices + b * m;
      double smax = 0.0;
      for (int k = 0; k < m; ++k) {
        s1[k] = n1[idx[k]];
        s2[k] = n2[idx[k]];
        smax = std::max(smax, point_sampson[idx[k]]);
      }
      int ns;
      if (problem == LabelProblem::Essential) {
        ns = solve_essential_5pt(s1, s2, &models);
      } else {
        for (int k = 0; k < m; ++k) {
          q1[k] = c1[idx[k]];
          q2[k] = c2[idx[k]];
        }
        ns = solve_fundamental_7pt(q1, q2, &models);
        for (Mat3& M : models) M = K2t * (T2t * M * T1) * pair.K1;  // conditioned F -> pixel F -> E
      }
      PoseErrors best;
      double drive = 180.0, photo = 180.0;
      int usable = 0;
      for (const Mat3& E : models) {
        Pose p;
        // 5-point solutions are exact essential matrices (SVD-free decomposition); K2^T F K1 of a 7-point F is not, so
        // it goes through the SVD-based projection of pose_from_essential.
        const int in_front = problem == LabelProblem::Essential ? pose_from_essential_fast(E, s1, s2, m, &p)
                                                                : pose_from_essential(E, s1, s2, m, &p);
        if (in_front == 0) continue;
        ++usable;
        const PoseErrors e = pose_errors(p, pair.R, t_unit, has_t);
        if (e.pose < best.pose) best = e;
        drive = std::min(drive, driving_prior_error(p.R, p.t));
        photo = std::min(photo, photo_prior_error(p.R));
      }
      (void)ns;
      if (out.pose_error) out.pose_error[b] = best.pose;
      if (out.rot_error) out.rot_error[b] = best.rot;
      if (out.trans_error) out.trans_error[b] = best.trans;
      if (out.sampson) out.sampson[b] = smax;
      if (out.driving_error) out.driving_error[b] = drive;
      if (out.photo_error) out.photo_error[b] = photo;
      if (out.num_solutions) out.num_solutions[b] = usable;
    }
  });
}

}  // namespace nefsac
