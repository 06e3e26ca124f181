// Options of the robust estimator: a plain struct with defaults (units in comments), its field table (the one
// list of the options' names, ranges and choices, which the bindings parse and the Python dataclass is checked
// against) and check().
#pragma once
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <type_traits>

namespace nefsac {

enum class SamplerKind { Uniform, Prosac };
enum class ScoreKind { Msac, MagsacPP };
enum class LocalOptKind { None, Lo, LoRefine };  // none | LO-RANSAC (inner LS + IRLS) | LO + nonlinear step
enum class FilterMode { Fixed, Adaptive };
// What the adaptive rule weighs: costs counted from the run's work at fixed unit costs (deterministic for a seed),
// or measured with the clock (follows the machine's load; a loaded run may take another path).
enum class FilterCosts { Counted, Measured };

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
  double lo_threshold_multiplier = 3.0;  // IRLS starts at this multiple of the threshold
  int final_lo_rounds = 4;       // final polish: rounds of inner-LO fits on the best model, while they lower the cost
  int final_lo_iterations = 20;  // inner-LO fits per polish round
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
  // Initial SPRT epsilon (inlier ratio; raised to the best model's as the run finds better ones). It must not
  // exceed the inlier ratio of the models to keep (at 0.1, filtered runs at a nominal inlier ratio of 0.1 ended
  // without a good model).
  double sprt_epsilon = 0.05;
  double sprt_time_model = 200;  // cost of one hypothesis, in point verifications (SPRT's t_M)
  // The sample filter's loop options (the ranker itself, and its own options, are given to the estimator apart)
  int filter_batch = 10000;      // N: samples drawn and scored per batch
  int filter_keep = 500;         // k: best samples of a batch that are examined, in order
  FilterMode filter_mode = FilterMode::Adaptive;
  bool filter_guided = true;     // adaptive, uniform base: scarce all-inlier samples -> vote-guided batches
  FilterCosts filter_costs = FilterCosts::Counted;  // adaptive: the costs its rule and its budget weigh

  std::string check() const;  // empty when valid, else the name of the first bad option and why
};

// The range of a numeric option: lo < v (lo <= v when !lo_open), v < hi (v <= hi when !hi_open).
struct OptionRange {
  double lo, hi;
  bool lo_open = false, hi_open = false;
};
constexpr double kNoBound = std::numeric_limits<double>::infinity();
// The names of an enum option's values, in the enum's order.
template <class E, int N>
struct OptionChoices {
  const char* names[N];
};

// The field table of RansacOptions: calls v(name, member pointer, range) for each number and bool (a bool's range
// is unused), v(name, member pointer, choices) for each enum, in the order of the struct.
template <class V>
void visit_option_fields(V&& v) {
  using O = RansacOptions;
  v("threshold", &O::threshold, OptionRange{0.0, 1e300, true, true});
  v("confidence", &O::confidence, OptionRange{0.0, 1.0, true, true});
  v("min_iterations", &O::min_iterations, OptionRange{0.0, kNoBound});
  v("max_iterations", &O::max_iterations, OptionRange{1.0, kNoBound});
  v("seed", &O::seed, OptionRange{0.0, kNoBound});
  v("sampler", &O::sampler, OptionChoices<SamplerKind, 2>{{"uniform", "prosac"}});
  v("score", &O::score, OptionChoices<ScoreKind, 2>{{"msac", "magsac++"}});
  v("sprt", &O::sprt, OptionRange{0.0, 1.0});
  v("local_optimization", &O::local_optimization, OptionChoices<LocalOptKind, 3>{{"none", "lo", "lo+refine"}});
  v("lo_iterations", &O::lo_iterations, OptionRange{0.0, kNoBound});
  v("lo_sample_size", &O::lo_sample_size, OptionRange{0.0, kNoBound});
  v("lo_irls_iterations", &O::lo_irls_iterations, OptionRange{0.0, kNoBound});
  v("lo_rounds", &O::lo_rounds, OptionRange{1.0, kNoBound});
  v("lo_threshold_multiplier", &O::lo_threshold_multiplier, OptionRange{1.0, kNoBound});
  v("final_lo_rounds", &O::final_lo_rounds, OptionRange{0.0, kNoBound});
  v("final_lo_iterations", &O::final_lo_iterations, OptionRange{0.0, kNoBound});
  v("final_refinement", &O::final_refinement, OptionRange{0.0, 1.0});
  v("refine_iterations", &O::refine_iterations, OptionRange{0.0, kNoBound});
  v("refine_threshold_multiplier", &O::refine_threshold_multiplier, OptionRange{1.0, 1e6, false, true});
  v("refine_noise_sigmas", &O::refine_noise_sigmas, OptionRange{0.0, 1e6, false, true});
  v("degensac", &O::degensac, OptionRange{0.0, 1.0});
  v("prosac_growth_max_samples", &O::prosac_growth_max_samples, OptionRange{1.0, kNoBound});
  v("sprt_delta", &O::sprt_delta, OptionRange{0.0, 1.0, true, true});
  v("sprt_epsilon", &O::sprt_epsilon, OptionRange{0.0, 1.0, true, true});
  v("sprt_time_model", &O::sprt_time_model, OptionRange{0.0, kNoBound, true, true});
  v("filter_batch", &O::filter_batch, OptionRange{1.0, double(kMaxFilterBatch)});
  v("filter_keep", &O::filter_keep, OptionRange{1.0, kNoBound});
  v("filter_mode", &O::filter_mode, OptionChoices<FilterMode, 2>{{"fixed", "adaptive"}});
  v("filter_guided", &O::filter_guided, OptionRange{0.0, 1.0});
  v("filter_costs", &O::filter_costs, OptionChoices<FilterCosts, 2>{{"counted", "measured"}});
}

// Whether x lies in r; else a message "must be ..." naming the bound it misses.
inline std::string option_range_error(double x, const OptionRange& r) {
  if (std::isnan(x)) return "must be a number";
  auto num = [](double b) {
    std::string s = std::to_string(b);
    s.erase(s.find_last_not_of('0') + 1);
    if (!s.empty() && s.back() == '.') s.pop_back();
    return b >= 1e300 ? std::string("1e300") : s;
  };
  if (r.lo_open ? !(x > r.lo) : !(x >= r.lo)) return std::string("must be ") + (r.lo_open ? "> " : ">= ") + num(r.lo);
  if (r.hi != kNoBound && (r.hi_open ? !(x < r.hi) : !(x <= r.hi)))
    return std::string("must be ") + (r.hi_open ? "< " : "<= ") + num(r.hi);
  return {};
}

// The first field of s outside its table's range: "<name> must be ...", else empty. table(v) visits the fields.
template <class S, class Table>
std::string option_fields_error(const S& s, Table&& table) {
  std::string err;
  table([&](const char* name, auto member, const auto& spec) {
    using Spec = std::decay_t<decltype(spec)>;
    if constexpr (std::is_same_v<Spec, OptionRange>) {
      using T = std::decay_t<decltype(s.*member)>;
      if constexpr (!std::is_same_v<T, bool>) {
        if (err.empty()) {
          const std::string e = option_range_error(double(s.*member), spec);
          if (!e.empty()) err = std::string(name) + " " + e;
        }
      }
    }
  });
  return err;
}

inline std::string RansacOptions::check() const {
  std::string err = option_fields_error(*this, [](auto&& v) { visit_option_fields(v); });
  if (!err.empty()) return err;
  if (min_iterations > max_iterations) return "min_iterations must be <= max_iterations";
  if (filter_keep > filter_batch) return "filter_keep must be <= filter_batch";
  return {};
}

}  // namespace nefsac
