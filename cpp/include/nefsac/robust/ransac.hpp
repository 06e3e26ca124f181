// The generic robust loop. It only wires the stages:
//   sampler (uniform | PROSAC, optionally ranked by a sample filter: FilterController) -> sample check -> minimal
//   solver -> model check (and DEGENSAC's degeneracy test, degensac.hpp) -> verifier (verifier.hpp: SPRT, an
//   exact early exit, the point check) -> local optimization on every new best (local_opt.hpp) -> termination
//   (termination.hpp: RANSAC or PROSAC count, SPRT-aware, with the filtered samples) -> polish and final
//   refinement (local_opt.hpp) -> inlier mask.
// A Problem supplies the geometry (see estimators/essential.cpp and estimators/fundamental.cpp):
//   static constexpr int kMinimal, kNonMinimal;  static constexpr bool kDegeneracy, kPointCheck;
//   bool sample_ok(const int* idx);
//   int solve(const int* idx, std::vector<Mat3>* models);           // minimal solver, conditioned coordinates
//   bool check(const Mat3& M, const int* idx);                      // model check on the sample
//   bool fit(const int* idx, const double* w, int n, Mat3* M);      // weighted least squares
//   bool refine(const int* idx, const double* w, int n, int iters, double loss_scale, Mat3* M);
//   bool point_setup(const Mat3& M, const int* idx, int k);         // kPointCheck only: for model M, from k of
//   bool point_ok(int i);                                           //   its inliers; point i passes
//   bool degenerate(const Mat3& M, const int* idx, Mat3* H);        // kDegeneracy only
//   bool from_homography(const Mat3& H, int i, int j, Mat3* M);      // kDegeneracy only
//   static constexpr FilterPolicy filter_policy();                  // optional: the filter's tuning (default {})
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <type_traits>
#include <utility>
#include <vector>

#include "nefsac/robust/clock.hpp"
#include "nefsac/robust/data.hpp"
#include "nefsac/robust/degensac.hpp"
#include "nefsac/robust/filter_control.hpp"
#include "nefsac/robust/local_opt.hpp"
#include "nefsac/robust/options.hpp"
#include "nefsac/robust/result.hpp"
#include "nefsac/robust/rng.hpp"
#include "nefsac/robust/sampler.hpp"
#include "nefsac/robust/termination.hpp"
#include "nefsac/robust/verifier.hpp"

namespace nefsac {

// A Problem's FilterPolicy: its filter_policy() where it has one, else the defaults.
template <class Problem, class = void>
struct ProblemFilterPolicy {
  static constexpr FilterPolicy get() { return FilterPolicy{}; }
};
template <class Problem>
struct ProblemFilterPolicy<Problem, std::void_t<decltype(Problem::filter_policy())>> {
  static constexpr FilterPolicy get() { return Problem::filter_policy(); }
};

template <class Problem>
class Ransac {
 public:
  // prosac_order: PROSAC's quality order (null: another base sampler); models_per_sample: SPRT's m_S.
  Ransac(Problem& problem, const Correspondences& data, const RansacOptions& opt, Sampler& sampler, Rng& rng,
         const std::vector<int>* prosac_order, double models_per_sample, FilterHooks filter = {})
      : P_(problem), d_(data), opt_(opt), sampler_(sampler), rng_(rng), prosac_order_(prosac_order),
        ver_(problem, data, opt, models_per_sample), lo_(problem, ver_, data, opt, rng),
        pnp_(problem, ver_, data, opt.confidence, rng),
        ctl_(ProblemFilterPolicy<Problem>::get(), std::move(filter), opt, ver_.sprt(), Problem::kMinimal, data.n,
             prosac_order != nullptr) {
    mask_sorted_.resize(prosac_order_ ? size_t(d_.n) : 0);
    best_mask_.assign(size_t(d_.n), 0);
    models_.reserve(16);
  }

  // Runs the loop; fills result.model (conditioned coordinates), result.F, inliers (storage order), stats.
  void run(Result* res) {
    const auto t_start = Clock::now();
    int sample[Problem::kMinimal];
    Stats& st = res->stats;
    Best best;
    int64_t needed = opt_.max_iterations;
    res->reason = Reason::MaxIterations;
    Clock::time_point last_read = t_start;  // the loop's latest clock read (no extra read per sample)
    for (int64_t it = 0; it < opt_.max_iterations; ++it) {
      const int64_t need = ctl_.enabled() ? ctl_.needed(it, best.found, needed) : needed;
      if (best.found && it >= std::max<int64_t>(need, opt_.min_iterations)) { res->reason = Reason::Converged; break; }
      if (ctl_.enabled() && !ctl_.before_sample(it, best.found, needed, st, t_start, last_read)) break;
      const bool filtered = ctl_.filtering();
      const auto t0 = last_read;  // the sample's draw and the loop's bookkeeping since the last read
      sampler_.next(rng_, sample);
      const auto t_examine = filtered ? Clock::now() : t0;  // a filtered sample's cost starts after its batch
      ++st.iterations;
      const bool ok = P_.sample_ok(sample);
      const auto t1 = Clock::now();
      last_read = t1;
      st.seconds_sampling += seconds_between(t0, t1);
      if (filtered) ctl_.record_filtered(sample, best.found);
      if (!ok) { ++st.samples_rejected; ctl_.count_sample(it, filtered, false, 0.0, t_examine, t1, 0.0); continue; }
      const int nsol = P_.solve(sample, &models_);
      int valid = 0;
      for (int s = 0; s < nsol; ++s) {
        if (P_.check(models_[s], sample)) models_[valid++] = models_[s];
        else ++st.models_rejected;
      }
      const auto t2 = Clock::now();
      st.seconds_solver += seconds_between(t1, t2);
      double verify_counted = 0.0;  // the counted cost of verifying this sample's models
      const bool improved = verify(valid, sample, &best, &verify_counted, st);
      const auto t3 = Clock::now();
      last_read = t3;
      const double verify_seconds = seconds_between(t2, t3);
      st.seconds_scoring += verify_seconds;
      if (improved) {
        needed = new_best(&best, st);
        last_read = Clock::now();
        st.seconds_lo += seconds_between(t3, last_read);
      }
      ctl_.count_sample(it, filtered, true, verify_counted, t_examine, t3, verify_seconds);
    }
    if (!best.found) {
      res->reason = Reason::NoModel;
      st.seconds_total = seconds_since(t_start);
      return;
    }
    const auto t_ref = Clock::now();
    st.refine_threshold = lo_.finish(&best);
    st.seconds_refine = seconds_since(t_ref);
    res->model = best.model / best.model.norm();
    res->F = d_.to_pixels(res->model);
    res->F /= res->F.norm();
    res->cost = best.cost;
    res->inliers.assign(size_t(d_.n), 0);
    const int count = ver_.inlier_mask(res->model, res->inliers.data());
    res->num_inliers = count;
    st.inlier_ratio = double(count) / d_.n;
    st.seconds_total = seconds_since(t_start);
  }

  const FilterController& filter() const { return ctl_; }
  std::unique_ptr<SampleRanker> take_ranker() { return ctl_.take_ranker(); }

 private:
  // Verifies the sample's valid models against the best; true when one became the new best.
  bool verify(int valid, const int* sample, Best* best, double* verify_counted, Stats& st) {
    bool improved = false;
    for (int s = 0; s < valid; ++s) {
      ++st.models_evaluated;
      const Eval ev = ver_.evaluate(models_[s], best->cost, opt_.sprt);
      st.points_verified += ev.tested;
      *verify_counted += ctl_.model_cost(ev.tested);
      if (ev.stopped) {
        ver_.sprt().update_delta(ev.fits, ev.tested);
        if (ev.by_sprt) ++st.sprt_rejections;
        continue;
      }
      if (ev.cost < best->cost) {
        best->cost = ev.cost; best->inliers = ev.fits; best->model = models_[s]; best->found = true; improved = true;
        if constexpr (Problem::kDegeneracy) {
          Mat3 H;
          if (opt_.degensac && P_.degenerate(best->model, sample, &H)) {
            ++st.degenerate_samples;
            pnp_.run(H, best);
          }
        }
      }
    }
    return improved;
  }

  // A new best model: LO, SPRT's epsilon, and the termination count (returned, capped at max_iterations).
  int64_t new_best(Best* best, Stats& st) {
    if (opt_.local_optimization != LocalOptKind::None && best->inliers >= Problem::kNonMinimal) {
      lo_.optimize(best);
      ++st.lo_runs;
    }
    ver_.sprt().update_epsilon(double(best->inliers) / d_.n);
    const double accept = opt_.sprt ? ver_.sprt().acceptance_probability() : 1.0;
    const int count = ver_.inlier_mask(best->model, best_mask_.data());
    const double p_random = std::pow(double(count) / d_.n, Problem::kMinimal) * accept;
    int64_t k = ransac_needed(double(count) / d_.n, Problem::kMinimal, opt_.confidence, accept);
    if (prosac_order_) {
      const auto& ord = *prosac_order_;
      for (size_t i = 0; i < ord.size(); ++i) mask_sorted_[i] = best_mask_[size_t(ord[i])];
      k = std::min(k, prosac_needed(mask_sorted_, Problem::kMinimal, opt_.confidence, ver_.sprt().delta(), accept));
    }
    ctl_.new_best(best_mask_.data(), p_random, k);
    return std::min<int64_t>(k, opt_.max_iterations);
  }

  Problem& P_;
  const Correspondences& d_;
  const RansacOptions& opt_;
  Sampler& sampler_;
  Rng& rng_;
  const std::vector<int>* prosac_order_;
  Verifier<Problem> ver_;
  LocalOptimizer<Problem> lo_;
  PlaneAndParallax<Problem> pnp_;
  FilterController ctl_;
  std::vector<Mat3> models_;
  std::vector<uint8_t> best_mask_;    // the best model's inliers (storage order)
  std::vector<uint8_t> mask_sorted_;  // the same in PROSAC's order
};

}  // namespace nefsac
