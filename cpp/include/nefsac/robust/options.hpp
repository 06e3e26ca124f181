// Options of the robust estimator: a plain struct with defaults (units in comments) and check().
#pragma once
#include <cstdint>
#include <string>

namespace nefsac {

enum class SamplerKind { Uniform, Prosac };
enum class ScoreKind { Msac, MagsacPP };
enum class LocalOptKind { None, Lo, LoRefine };  // none | LO-RANSAC (inner LS + IRLS) | LO + nonlinear step
enum class FilterMode { Fixed, Adaptive };
// What the adaptive rule weighs: costs counted from the run's work at fixed unit costs (deterministic for a seed),
// or measured with the clock (follows the machine's load; a loaded run may take another path).
enum class FilterCosts { Counted, Measured };
// Arithmetic of the network's bulk layer (nefsac::NetworkPrecision): Auto = BFloat16 where the machine runs it.
enum class FilterPrecision { Auto, Float32, BFloat16 };

// The largest filter_batch accepted: the batch buffers are sized by the batches drawn, at most
// kMaxFilterBatch * (m + 3) * 4 bytes (~40 MB for F).
constexpr int kMaxFilterBatch = 1 << 20;

struct RansacOptions {
  double threshold = 1.0;        // inlier threshold on the Sampson error, pixels
  double confidence = 0.999;     // probability of having drawn an all-inlier sample at termination
  int64_t min_iterations = 50;   // minimal samples examined before termination may stop the run
  int64_t max_iterations = 10000;  // hard cap on minimal samples examined
  uint64_t seed = 0;             // seeds the per-call RNG
  SamplerKind sampler = SamplerKind::Prosac;  // PROSAC when a quality is given, else uniform
  ScoreKind score = ScoreKind::Msac;
  bool sprt = true;              // SPRT verification (Chum & Matas 2008)
  LocalOptKind local_optimization = LocalOptKind::LoRefine;
  int lo_iterations = 10;        // inner RANSAC iterations of one LO run
  int lo_sample_size = 0;        // inner sample size (0: 7 * minimal sample size, capped by the inliers / 2)
  int lo_irls_iterations = 3;    // iteratively reweighted LS steps with a shrinking threshold
  int lo_rounds = 1;             // LO repeated on its own result while it lowers the cost, at most this often
  int final_lo_rounds = 4;       // final polish: rounds of inner-LO fits on the best model, while they lower the cost
  int final_lo_iterations = 20;  // inner-LO fits per polish round
  double lo_threshold_multiplier = 3.0;  // IRLS starts at this multiple of the threshold
  bool final_refinement = true;  // nonlinear refinement on the final inliers (E: on (R, t); F: rank 2)
  int refine_iterations = 20;    // LM iterations of the final refinement
  double refine_threshold_multiplier = 2.0;  // the final refinement uses points within this x threshold
  // MSAC: the polish and the final refinement run at min(threshold, this x the inliers' noise scale), the scale
  // read from the loop's best model (median inlier Sampson error / 0.6745), at least threshold / 4; 0: at the
  // threshold. The returned inlier mask and cost are at the threshold either way.
  double refine_noise_sigmas = 2.5;
  bool degensac = true;          // F only: DEGENSAC homography test + plane-and-parallax
  int prosac_growth_max_samples = 200000;  // PROSAC's T_N
  double sprt_delta = 0.05;      // initial SPRT delta (probability a point fits a bad model), adapted
  // Initial SPRT epsilon (inlier ratio; raised to the best model's as the run finds better ones). It must not exceed
  // the inlier ratio of the models to keep: at a nominal 0.1 with 0.7 px noise under a 1 px threshold a good model
  // holds ~8.7% of the points, and at 0.1 the test (A ~7.4, delta measured 0.003-0.005) rejected a good model's
  // verification often enough that filtered runs ended without one (session 14: 0.1 -> 0.05, E synthetic at
  // inlier ratio 0.1, 16 pairs x 3 scenes x 2 seed sets, sum of AUC@10 405 -> 435; at 0.3 and on KITTI 06 hard
  // the same AUC, 1-4% more time rejecting bad models before the first good one).
  double sprt_epsilon = 0.05;
  double sprt_time_model = 200;  // cost of one hypothesis, in point verifications (SPRT's t_M)
  // NeFSAC filter (the ranker itself is passed to the estimator separately)
  int filter_batch = 10000;      // N: samples drawn and scored per batch
  int filter_keep = 500;         // k: best samples of a batch that are examined, in order
  FilterMode filter_mode = FilterMode::Adaptive;
  bool filter_guided = true;     // adaptive, uniform base: scarce all-inlier samples -> vote-guided batches
  FilterCosts filter_costs = FilterCosts::Counted;  // adaptive: the costs its rule and its budget weigh
  FilterPrecision filter_precision = FilterPrecision::Float32;  // read by the NetworkRankerFactory of the bindings
  // With a correspondence prior (uniform base, guided batches): the share of each batch half that the network
  // scores, the half's samples first ranked by the product of their points' prior probabilities (the prior
  // cascade; 1: the network scores every sample). 0: the filter model's recommendation, else the problem's
  // default (NetworkRankerFactory: F 0.1; E 1, off). Read by the bindings, which build the NetworkRankerFactory.
  double filter_cascade = 0.0;

  // Empty when valid, else the name of the first bad option and why.
  std::string check() const {
    if (!(threshold > 0.0) || !(threshold < 1e300)) return "threshold must be a positive finite number of pixels";
    if (!(confidence > 0.0 && confidence < 1.0)) return "confidence must be in (0, 1)";
    if (min_iterations < 0) return "min_iterations must be >= 0";
    if (max_iterations < 1) return "max_iterations must be >= 1";
    if (min_iterations > max_iterations) return "min_iterations must be <= max_iterations";
    if (!(filter_cascade >= 0.0 && filter_cascade <= 1.0)) return "filter_cascade must be in [0, 1] (0: the model's)";
    if (lo_iterations < 0) return "lo_iterations must be >= 0";
    if (lo_sample_size < 0) return "lo_sample_size must be >= 0";
    if (lo_irls_iterations < 0) return "lo_irls_iterations must be >= 0";
    if (lo_rounds < 1) return "lo_rounds must be >= 1";
    if (final_lo_rounds < 0) return "final_lo_rounds must be >= 0";
    if (final_lo_iterations < 0) return "final_lo_iterations must be >= 0";
    if (!(lo_threshold_multiplier >= 1.0)) return "lo_threshold_multiplier must be >= 1";
    if (refine_iterations < 0) return "refine_iterations must be >= 0";
    if (!(refine_threshold_multiplier >= 1.0 && refine_threshold_multiplier < 1e6)) return "refine_threshold_multiplier must be >= 1";
    if (!(refine_noise_sigmas >= 0.0 && refine_noise_sigmas < 1e6)) return "refine_noise_sigmas must be in [0, 1e6) (0: off)";
    if (prosac_growth_max_samples < 1) return "prosac_growth_max_samples must be >= 1";
    if (!(sprt_delta > 0.0 && sprt_delta < 1.0)) return "sprt_delta must be in (0, 1)";
    if (!(sprt_epsilon > 0.0 && sprt_epsilon < 1.0)) return "sprt_epsilon must be in (0, 1)";
    if (!(sprt_time_model > 0.0)) return "sprt_time_model must be > 0";
    if (filter_batch < 1 || filter_batch > kMaxFilterBatch) return "filter_batch must be in [1, 1048576]";
    if (filter_keep < 1 || filter_keep > filter_batch) return "filter_keep must be in [1, filter_batch]";
    return {};
  }
};

}  // namespace nefsac
