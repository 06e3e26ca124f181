// The estimate: model, pose, full inlier mask against the returned model, statistics and a reason code.
#pragma once
#include <cstdint>
#include <vector>

#include "nefsac/geometry/types.hpp"

namespace nefsac {

enum class Reason {
  Converged,        // the termination criterion was met at the requested confidence
  MaxIterations,    // max_iterations examined before the confidence was reached
  TooFewPoints,     // fewer correspondences than a minimal sample
  DegenerateInput,  // all points (nearly) coincident or collinear in an image
  NoModel,          // no sample gave a model with enough support
  NoMotion,         // the inliers show no parallax (zero motion)
};

inline const char* reason_name(Reason r) {
  switch (r) {
    case Reason::Converged: return "converged";
    case Reason::MaxIterations: return "max_iterations";
    case Reason::TooFewPoints: return "too_few_points";
    case Reason::DegenerateInput: return "degenerate_input";
    case Reason::NoModel: return "no_model";
    case Reason::NoMotion: return "no_motion";
  }
  return "unknown";
}

struct Stats {
  int64_t iterations = 0;         // minimal samples examined (drawn and handed to the sample check)
  int64_t models_evaluated = 0;   // hypotheses verified against the data (after the model checks)
  int64_t samples_rejected = 0;   // samples refused by the sample check (before solving)
  int64_t models_rejected = 0;    // hypotheses refused by the model check (cheirality, orientation)
  int64_t sprt_rejections = 0;    // hypotheses stopped early by SPRT
  int64_t points_verified = 0;    // point residuals computed verifying the loop's hypotheses (SPRT stops early)
  int64_t lo_runs = 0;            // local optimizations run
  int64_t degenerate_samples = 0;   // F: 7-point samples flagged by DEGENSAC
  int64_t samples_scored = 0;     // NeFSAC: samples drawn into the filter's batches and ranked
  int64_t samples_evaluated = 0;  // of those, scored in full by the ranker (fewer where it ranks in stages)
  int64_t filter_batches = 0;     // NeFSAC: batches drawn
  int64_t filter_guided_batches = 0;  // NeFSAC: of those, drawn from the correspondences' votes
  int64_t samples_filtered = 0;   // NeFSAC: examined samples that came from the filter's ranked batches
  double filter_hits = 0.0;       // NeFSAC: of those, all-inlier for the best model of the loop (guided ones weighted)
  double inlier_ratio = 0.0;      // of the returned model
  double refine_threshold = 0.0;  // pixels: the threshold the polish and the final refinement ran at (refine_noise_sigmas)
  double seconds_total = 0.0;
  double seconds_sampling = 0.0;  // drawing samples (and the sample check)
  double seconds_solver = 0.0;    // minimal solvers + model checks
  double seconds_scoring = 0.0;   // verification and scoring of hypotheses
  double seconds_lo = 0.0;        // local optimization
  double seconds_refine = 0.0;    // final polish (final_lo_rounds) and final refinement
  double seconds_filter = 0.0;    // NeFSAC batches: drawing, scoring and ranking samples
  int sampler_used = 0;           // 0 uniform, 1 prosac
};

struct Result {
  bool success = false;
  Reason reason = Reason::NoModel;
  Mat3 model = Mat3::Zero();      // E (normalized coordinates) or F (pixels), unit Frobenius norm
  Mat3 F = Mat3::Zero();          // the model as a fundamental matrix in pixels
  Pose pose;                      // E only: the (R, t) with the most inliers in front; t unit
  std::vector<uint8_t> inliers;   // full mask against the returned model
  int num_inliers = 0;
  double cost = 0.0;              // the score's cost of the returned model (lower is better)
  Stats stats;
};

}  // namespace nefsac
