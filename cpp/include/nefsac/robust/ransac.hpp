// The generic robust loop. It only wires the policy components:
//   sampler (uniform | PROSAC, optionally ranked by the NeFSAC filter) -> sample check -> minimal solver ->
//   model check (cheirality / orientation, DEGENSAC) -> verifier (SPRT, plus an exact early exit once a
//   hypothesis cannot beat the best) -> score (MSAC | MAGSAC++; a point counts as an inlier only when it passes
//   the Problem's point check: E cheirality, F orientation) -> local optimization on every new best ->
//   termination (RANSAC or PROSAC count, SPRT-aware) -> final refinement -> inlier mask.
// A Problem supplies the geometry (see estimators/essential.cpp and estimators/fundamental.cpp):
//   static constexpr int kMinimal, kNonMinimal;  static constexpr bool kDegeneracy;
//   bool sample_ok(const int* idx);
//   int solve(const int* idx, std::vector<Mat3>* models);           // minimal solver, conditioned coordinates
//   bool check(const Mat3& M, const int* idx);                      // model check on the sample
//   bool fit(const int* idx, const double* w, int n, Mat3* M);      // weighted least squares
//   bool refine(const int* idx, const double* w, int n, int iters, double loss_scale, Mat3* M);
//   static constexpr bool kPointCheck;                               // per-point check of the inliers:
//   bool point_setup(const Mat3& M, const int* idx, int k);         //   for model M, from k of its inliers
//   bool point_ok(int i);                                           //   point i passes
//   bool degenerate(const Mat3& M, const int* idx, Mat3* H);        // kDegeneracy only
//   bool from_homography(const Mat3& H, int i, int j, Mat3* M);      // kDegeneracy only
#pragma once
#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <vector>

#include "nefsac/geometry/epipolar.hpp"
#include "nefsac/robust/data.hpp"
#include "nefsac/robust/options.hpp"
#include "nefsac/robust/result.hpp"
#include "nefsac/robust/rng.hpp"
#include "nefsac/robust/sampler.hpp"
#include "nefsac/robust/score.hpp"
#include "nefsac/robust/sprt.hpp"
#include "nefsac/robust/termination.hpp"
#include "nefsac/solvers/homography.hpp"

namespace nefsac {

using Clock = std::chrono::steady_clock;
inline double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// How the loop drives the NeFSAC ranked sampler (see docs in README "NeFSAC in the loop").
//  fixed:    the filter is on from the first sample with N = filter_batch, k = filter_keep.
//  adaptive: the first kFilterWarmup samples are drawn unfiltered (min_iterations where a model known by then has a
//            modest count, or has any count and the switch-on pays the prior: kFilterDeferCount).
//            Then, and between batches (while off: when steer_due), the loop compares
//            the predicted cost of the remaining work unfiltered, rem_u * c_sample (rem_u: samples still needed
//            by termination if they come unfiltered, at least min_iterations in all, or the rest of the budget
//            while no model is found; c_sample: measured cost per examined sample, LO and the network apart),
//            with the predicted cost filtered: rem_f examined samples (the same count if they come from the
//            filter, at the predicted rate (hits + 1) / (K_f + 1 / p_0), p_0 from the inlier fraction of the
//            examined filtered samples' points, see prior_rate; guided samples apart) plus
//            ceil(rem_f / k) batches of N scored samples (c_score: measured) plus the one-time per-correspondence
//            feature cache, and switches on only when that is under Problem::kSwitchOnMargin of the unfiltered cost (stays
//            on while it is cheaper at all), or, past min_iterations, when the best model's termination count exceeds
//            max_iterations (unfiltered, the run would end short of the confidence). k = min(filter_keep,
//            max(16, min(rem_u / 16, 64 * 2^b))) after b batches (64 * 2^b while no model is known; 32
//            throughout where a batch's scores cost more than its examined samples, kScoreBoundKeep),
//            N = min(filter_batch, 40 k) (kAdaptiveRate; 20 k for guided batches beyond scarcity that a
//            correspondence prior weights, kPriorRate; 8 k, unguided and without the prior, for the first two
//            batches of a run whose count was within max_iterations at a switch-on that pays the prior,
//            kMarginalRate); while all-inlier samples are scarce and examining is
//            dear (kScarceRate), k = 64 and N = min(filter_batch, min(160, 40 * 2^b) k), and a model-less start
//            credits the filter with min(16, N / k) (kFilterBatchGain) instead of Problem::kFilterPriorGain.
//            With a uniform base (and filter_guided), while scarce (F: also once a model is known,
//            kGuideBeyondScarce): the batches
//            after the first are guided, the first too with a correspondence prior (filter_prior)
//            (RankedSampler::set_guided): half drawn from the correspondences' votes (times the prior's squared
//            probabilities), the halves ranked apart;
//            a guided sample counts Problem::kGuidedHitWeight of a base one in termination; the steering
//            judges the base half alone.
//            Budget: max_iterations is spent in time, as max_iterations samples at the measured cost of an
//            unfiltered examined sample (LO and the network apart; budget_seconds): a batch shrinks to fit what
//            is left, and the run stops when it is spent, so the filter never makes a run much slower than the
//            unfiltered one at its cap.
//            Costs (filter_costs): 'counted' (default) takes every cost above from the run's work at fixed unit
//            costs (Problem::kCostDraw / kCostSolve / kCostModel / kCostPoint per sample, solve, verified model
//            and verified point; a score at the network's prior plus Problem::kCostScored), so a seed gives the
//            same path on any load and any thread count; 'measured' reads them from the clock (it follows the
//            machine: the first samples' cold caches, a neighbour's load).
// The prior gain g0 (the precision gain assumed of a filter before its samples are seen) is the Problem's
// kFilterPriorGain with measured costs (estimators/*.cpp: E 4, F 8), kCountedPriorGain with counted ones (E 8, F 8).
constexpr double kFilterBatchGain = 16.0;  // gain assumed when sizing a batch
// Adaptive batches keep the top 1/40 of what they score: small batches need a higher rate than the paper's
// 500 of 10,000 to put as many good samples at the front (measured on a fifth of the KITTI 06 hard pairs, uniform
// base, before the warm-up became 20: rate 20 gave 3.9x fewer models, 40 gave 6.5x, at the same time; 80 and up
// made the batches too costly to switch on).
constexpr int64_t kAdaptiveRate = 40;
constexpr int64_t kFirstKeep = 64;  // k of the first adaptive batch (N = 40 k = 2,560)
// k where a batch's scores cost more than its examined samples (F): the last batch's unexamined tail is the waste,
// in proportion to k (session 14, F KITTI 06 hard, uniform base, three interleaved runs: median 2.23 -> 2.04 ms
// at 64 -> 32, 2.09 at 24, AUC@10 unchanged; synthetic scenes at 0.3, 48 validation pairs each: AUC@10 generic /
// driving / photo 95.9 / 92.0 / 86.5 -> 94.0 / 93.2 / 90.6, same time: those runs are bound by their budget).
constexpr int64_t kScoreBoundKeep = 32;
// Beyond scarcity, guided batches whose guided half is weighted by a correspondence prior (filter_prior; F, whose
// batches are guided once a model is known) keep the top 1/20 of what they score: the prior's weights already
// put a third to a half of the guided samples' points among the inliers, so the network's ranking needs less
// depth there, and F's batches cost more in scores than in examined samples (score-bound). Session 24, uniform
// base, interleaved, F synthetic scenes at 0.3 (24 benchmark pairs, then 48 validation pairs, seeds 400+), rate 40
// -> 20: median time generic 8.80 -> 6.60 / 7.18 -> 6.06 ms, photo 4.99 -> 3.93 / 5.49 -> 4.88, driving 3.38 ->
// 3.18 / 4.49 -> 4.49, KITTI 06 hard 3.30 -> 2.87; AUC@10 generic 96.70 -> 96.60 / 95.90 -> 96.37, photo 95.70 ->
// 95.50 / 86.29 -> 90.46, driving 92.79 -> 94.35 / 94.67 -> 91.82, KITTI 97.02 -> 96.94. Rate 10 lost photo pairs
// (95.70 -> 88.15) and 5 needed more models than it saved in scores. E's scarce batches keep their rule (rate 20
// there: no change beyond the noise at inlier ratio 0.1, where the budget binds).
constexpr int64_t kPriorRate = 20;
// Marginal runs (where the switch-on pays the correspondence prior: F's guided batches; E keeps its batches): a
// model is known whose termination count is within max_iterations at the first switch-on, so the unfiltered run is
// predicted to end within its budget and the filter can only save part of it. Their first kMarginalBatches
// batches are cheap probes: unguided, keeping the top 1/8 of what they score, so that neither the prior's weights
// (F: ~0.46 ms for 1,000 correspondences, ~200 unfiltered samples) nor its cascade are computed; a run still going
// after them gets the regular (for F prior-guided) batches and pays for the prior then. The counts at the first
// switch-on do not tell the two kinds of pair apart (F synthetic scenes at 0.7: 1,000-20,000, ending at ~250; at
// 0.5 about as many, ending at ~1,000): the probes make a switch-on that was not needed cheap, and the pairs that
// need more than two batches still get the guided ones. Session 26, interleaved per pair against session 25
// (builds side by side, seeds 5000+, uniform base, with the deferral to min_iterations above), ratio of median
// times to the unfiltered estimator and mean time: F at 0.7 photo / driving / generic (80 / 80 / 40 pairs) 1.27 /
// 1.12 / 1.06 -> 1.08 / 1.04 / 1.03, mean -4% / -6% / -5%; at 0.5 (64 pairs each) 0.49 / 0.52 / 0.50 -> 0.52 /
// 0.53 / 0.51, mean +1% to +4%; at 0.3 the same runs (no model at the warm-up). AUC@10 within 0.4. On E (probes
// and the deferral with any count) at 0.7 (48 / 48 / 32 pairs) 1.04 / 1.00 / 1.08 -> 0.94 / 0.97 / 0.97, at 0.5
// 0.51 / 0.63 / 0.48 -> 0.49 / 0.60 / 0.52, but E's runs at 0.3 with a model at the warm-up probed too (their
// count, ~2,800, is within max_iterations, where filtering saves 13-20x): AUC@10 on driving scenes 94.48 -> 94.33
// over five seeds, under PoseLib's 94.47; E's easy pairs were within 1.03x already, so E keeps its rule.
// Tried: probes for the whole marginal run (F at 0.7 a further -2% to -6%, but at 0.5 +11% to +30% in mean time:
// the prior's guidance is what ends those runs); one probe (F driving at 0.7 +6% over two); rates 4 (E photo at
// 0.5 lost a pair) and 16; the prior on 128 of the correspondences instead (its weights nearly uniform: a probe
// in effect, and worse on F driving at 0.7).
constexpr int64_t kMarginalRate = 8;
constexpr int64_t kMarginalBatches = 2;
// Tried (session 17, AVX2 core, not kept): F's score-bound batches at rate 20 instead of 40. KITTI 06 hard,
// uniform base: 0.595x -> 0.51x USAC_DEFAULT's median time in one paired run, -5% in three interleaved ones, 0.57x
// in a third run with the peers; synthetic scenes at 0.3 (48 pairs each) generic / driving / photo: 370 / 215 / 592
// -> 614 / 350 / 810 models (4.2x / 8.7x / 2.8x -> 2.5x / 5.3x / 2.0x fewer than unfiltered), the time as before
// (budget-bound). For E at 20: synthetic 0.3 models 372 / 292 / 375 -> 504 / 354 / 578, driving AUC@10 -1.0.
// While all-inlier samples are scarce (no model yet, or the best model's termination count over
// kScarceCountFactor x max_iterations: p_r under ~7e-5 for E at confidence 0.999) and an unfiltered sample costs
// over Problem::kScarceCostRatio scores, a batch keeps k = kScarceKeep and its rate N / k doubles from kAdaptiveRate with
// each batch up to kScarceRate (the first batch is the same small probe), instead of k doubling at rate 40 (down to
// 20 at k = 500 of 10,000). Where a batch holds few all-inlier samples, the trained filters still put them far up:
// E synthetic scenes at inlier ratio 0.1 (p_r ~1e-5), share of the all-inlier samples among 300,000 scored found in
// the top 1/40 / 1/200 / 1/1000: generic 0.76 / 0.57 / 0.14 (E_photo, previous release), driving 1.0 / 1.0 / 1.0 (E_driving), photo
// 1.0 / 0.83 / 0.5 (E_photo). The cost of finding one, (c_score + q c_sample) / (p_r capture(q)) at a kept fraction
// q, is then lowest near q = 1/160 for E (c_sample ~ 20-30 c_score): at rate 20 the examined samples cost as much
// as the scores. For F (an examined sample ~3-5 scores) deeper, cheap examination wins: its rule is unchanged.
// Measured (E, 40 pairs per set, uniform base, AUC@10 generic / driving / photo) at inlier ratio 0.1: 31.2 / 18.9 /
// 26.6 -> 31.3 / 40.1 / 50.1 with 2.4x fewer models, same time (the budget); at 0.3 unchanged (95.7 / 91.1 / 97.6,
// all 120 pairs within 5 degrees either way). Tried: rate 80 (32 / 37 / 37 at 0.1); a first batch of 64 of 10,000
// (two photo pairs lost at 0.3); shallow and deep batches alternating (25 / 25 / 31); scarce from the plain
// max_iterations count (p_r < 7e-4: E generic pairs at 0.3 whose filter ranks the good samples below its top
// 1/160 took 2-5x longer).
// Guided batches (filter_guided, beyond the paper): at p_r ~1e-5 even a perfect ranking finds ~0.1 all-inlier
// samples in a batch of 10,000, but the points of its top-ranked samples are inliers far more often than chance,
// so the votes of the base samples' top 1/40 make a sampling distribution whose inlier mass grows batch after
// batch (synthetic E at 0.1: 0.10 -> 0.2-0.3 over six batches of 10,000). Measured (uniform base, 40 pairs per
// scene, seeds 200-239, AUC@10 generic / photo / driving): 41.6 / 42.2 / 60.7 unguided -> 47.0 / 58.1 / 63.0
// with the base half voting alone -> 50.6 / 58.6 / 73.9 with the guided half's votes at a quarter weight (seeds
// 300-339: 37.3 / 55.0 / 64.7 -> 51.8 / 64.0 / 70.6). Tried: the whole batch guided (27 / 46 / 83: guided
// samples, built from points the network liked, crowd the top k, and where the network errs, as E_photo on
// generic scenes, the weights collapse onto outliers); a quarter guided, ranked together (37 / 46 / 84); the
// guided half voting at full weight (32 / 50 / 86: its votes feed on themselves) or at half weight (41 / 57 / 81).
// Guidance began as a remedy for scarcity only; for F it helps wherever the filter runs with a uniform base
// (session 12, Problem::kGuideBeyondScarce): F on KITTI 06 hard (inlier ratio ~0.35), median 4.6 -> 3.1 ms at the
// same AUC@10, F synthetic driving scenes at 0.3 13.2 -> 5.6 ms and AUC@10 80.6 -> 86.7. E guides while scarce
// only (estimators/essential.cpp: beyond, its guided hits confirmed wrong models on photo scenes).
constexpr int64_t kScarceRate = 160;
constexpr int64_t kScarceKeep = 64;
// Between the two: E's 5-point samples cost 20-30 bf16 scores (~11 in float32), F's 7-point ones 3-5 with the
// full-width models and 8-9 with the distilled *_fast ones in the loop (unit 1.3-1.55 us, a score 0.17 us with its
// draws and ranking), so F goes scarce on about half its hard pairs by the noise of that measurement. Tried in
// session 15: 16 (F never scarce with a model known). Paired, 48 validation pairs at inlier ratio 0.3, uniform
// base: driving -10% median time in three runs (4.83 -> 4.36, 5.18 -> 4.57, 4.32 -> 3.81 ms), generic 0 to -20%,
// KITTI 06 hard -2%; but photo scenes, whose budget-bound runs need the deep batches' hits, lost AUC@10 on the
// benchmark's pairs in two runs of two (91.9 / 92.2 -> 87.4 / 89.5 at the same time), and -1.4 on average over four
// validation runs. Not kept.
// The ratio is the Problem's kScarceCostRatio (estimators/*.cpp): E 8, F 16 since session 20 (F's point-symmetric
// students score at about half the two-pass students' cost, which at 8 put F's hard pairs in the scarce regime).
constexpr int64_t kScarceCountFactor = 10;
// Samples drawn unfiltered before the first decision. The prediction below never filters when the remaining
// work is only the min_iterations floor, so easy pairs stay unfiltered however early the decision comes.
constexpr int64_t kFilterWarmup = 20;
// A model known at the warm-up is usually immature: its count is often many times its final one (E, synthetic
// photo scenes at inlier ratio 0.7: 330 at sample 20, 94 at sample 40; F at 0.7: 1,000-20,000 at sample 20, ~250
// at the end), and switching on for it costs the setup and a first batch for a few saved samples. So the first
// switch-on waits for min_iterations while the count is under kFilterDeferCount x min_iterations (session 13: E
// synthetic 0.7, uniform base, 1.13-1.24x -> 1.00-1.04x the unfiltered time), and whatever the count where the
// switch-on pays the correspondence prior (F's guided batches, FilterControl::prior_seconds: ~0.46 ms, ~200 of
// its samples; E's switch-on costs its feature cache, ~20 samples, and keeps the session-13 rule). Hard pairs
// have no model at the warm-up (F and E at inlier ratio 0.4 and under, synthetic) and switch on there. F, the
// count ignored (session 26, with probes throughout marginal runs, 40 pairs per scene, seeds 3000+): at 0.7 photo
// / driving / generic, ratio of median times to the unfiltered estimator 1.02 / 1.08 / 1.09 -> 1.05 / 1.06 / 1.07,
// at 0.5 0.41 / 0.42 / 0.48 -> 0.38 / 0.41 / 0.47. E with the count ignored too: AUC@10 on driving scenes at 0.3
// (48 pairs, five seeds) 94.48 -> 94.33, under PoseLib's 94.47, with the probes.
constexpr int64_t kFilterDeferCount = 20;
// The cost comparison switches a filter that is off on only when the predicted filtered cost is under the
// Problem's kSwitchOnMargin x the unfiltered one (once on, it stays while cheaper at all): E 1, F 0.5
// (estimators/*.cpp).

struct FilterControl {
  RankedSampler* ranked = nullptr;  // null: no filter
  std::function<SampleRanker*()> make;  // builds the ranker on first use (caches per-point features)
  double score_seconds_per_sample = 1e-6;  // prior of the network's cost, refined from measurements
  double cascade_score_seconds_per_sample = 1e-6;  // the same through the prior cascade
  bool cascade = false;  // the rankers score their guided batches through the prior cascade
  double setup_seconds = 0.0;              // predicted cost of make(), the prior's included
  double prior_seconds = 0.0;              // of which the prior's point weights (never computed by marginal runs)
  bool prior = false;                      // the rankers weight the guided half by a correspondence prior
};

template <class Problem>
class Ransac {
 public:
  Ransac(Problem& problem, const Correspondences& data, const RansacOptions& opt, Sampler& sampler, Rng& rng,
         const std::vector<int>* prosac_order, double models_per_sample, FilterControl filter = {})
      : filter_(std::move(filter)), P_(problem), d_(data), opt_(opt), sampler_(sampler), rng_(rng), scorer_(opt.score, opt.threshold),
        sprt_(opt.sprt_epsilon, opt.sprt_delta, opt.sprt_time_model, models_per_sample), prosac_order_(prosac_order) {
    const int n = d_.n;
    idx_buf_.resize(n);
    w_buf_.resize(n);
    tmp_idx_.resize(n);
    mask_sorted_.resize(prosac_order_ ? n : 0);
    best_mask_.assign(n, 0);
    if constexpr (Problem::kPointCheck) { chk_idx_.resize(n); chk_r2_.resize(n); }
    models_.reserve(16);
  }

  // Runs the loop; fills result.model (conditioned coordinates), result.F, inliers (storage order), stats.
  void run(Result* res) {
    const auto t_start = Clock::now();
    constexpr int m = Problem::kMinimal;
    int sample[m];
    Stats& st = res->stats;
    const int n = d_.n;
    double best_cost = std::numeric_limits<double>::infinity();
    int best_inliers = 0;
    Mat3 best = Mat3::Zero();
    bool have = false;
    int64_t needed = opt_.max_iterations;
    res->reason = Reason::MaxIterations;

    const bool adaptive = opt_.filter_mode == FilterMode::Adaptive;
    Clock::time_point last_read = t_start;  // the latest clock read of the loop
    for (int64_t it = 0; it < opt_.max_iterations; ++it) {
      const int64_t need = (have && filtered_examined_ > 0) ? std::min(needed, filtered_needed(it)) : needed;
      if (have && it >= std::max<int64_t>(need, opt_.min_iterations)) { res->reason = Reason::Converged; break; }
      if (filter_.ranked) {
        // Adaptive filtering spends max_iterations in time (LO apart): once the network has been used, the run
        // ends when it has taken as long as max_iterations unfiltered samples would (see steer_filter).
        // While the filter is off, the rule is re-evaluated only when its inputs move (steer_due): evaluating it
        // and reading the clock on every sample cost F ~6% on easy pairs that never filter.
        const bool due = filter_.ranked->exhausted() &&
                         (!adaptive || filter_.ranked->active() || steer_due(it));
        if (adaptive && (ranker_ || due)) {
          // the last clock read stands for now (the loop's bookkeeping since is a few ns): no extra read per sample
          const double spent = counted() ? counted_elapsed()
                                         : std::chrono::duration<double>(last_read - t_start).count() - st.seconds_lo;
          if (ranker_ && spent >= budget_seconds()) break;
          if (due) steer_filter(it, have, needed, st, spent);
        } else if (due) {
          steer_filter(it, have, needed, st, 0.0);
        }
      }
      const bool filtered = filter_.ranked && filter_.ranked->active();
      const auto t0 = last_read;  // the sample's draw and the loop's bookkeeping since the last read
      sampler_.next(rng_, sample);
      // A filtered sample's cost starts after its draw from the ranked pool (where the network's batches run).
      const auto t_examine = filtered ? Clock::now() : t0;
      ++st.iterations;
      const bool ok = P_.sample_ok(sample);
      auto t1 = Clock::now();
      last_read = t1;
      st.seconds_sampling += std::chrono::duration<double>(t1 - t0).count();
      // Cost of an examined sample (drawing to scoring; LO, paid per new best rather than per sample, apart; the
      // network apart), split into its verification (scoring the models) and the rest: the unit of the time
      // budget (budget_seconds).
      // `end`: the clock read that closed the sample's work before any LO (no extra read per sample).
      // filter_costs='counted': the same unit from the work itself (Problem::kCost*), every sample counted.
      double verify_counted = 0.0;  // this sample's models: kCostModel + kCostPoint x points verified each
      auto count_examined = [&](Clock::time_point end, double verify) {
        if (!filter_.ranked) return;
        if (counted()) {
          examined_seconds_ += Problem::kCostDraw + (ok ? Problem::kCostSolve : 0.0) + verify_counted;
          verify_seconds_ += verify_counted;
          ++examined_count_;
          if (!filtered) { unfiltered_verify_seconds_ += verify_counted; ++unfiltered_verify_count_; }
          return;
        }
        if (it < kFilterWarmup / 2) return;  // the first samples pay the call's cold caches
        examined_seconds_ += std::chrono::duration<double>(end - t_examine).count();
        verify_seconds_ += verify;
        ++examined_count_;
        if (!filtered) { unfiltered_verify_seconds_ += verify; ++unfiltered_verify_count_; }
      };
      if (filtered) {
        // A guided sample is worth Problem::kGuidedHitWeight of a base one in the termination count (see
        // kGuidedHitWeight in estimators/*.cpp). The steering judges the filter on the base samples alone: a
        // guided half whose votes went astray must not switch off a filter whose base half still finds the
        // all-inlier samples (E generic scenes at 0.3, one of 24 pairs: off after two batches, then 8,500
        // unfiltered samples, 6x the unguided run's time).
        const bool guided = filter_.ranked->last_guided();
        const double w = guided ? Problem::kGuidedHitWeight : 1.0;
        ++filtered_examined_;
        filtered_samples_ += w;
        base_filtered_ += !guided;
        if (exam_guided_.capacity() == 0) {  // once, when the filter first runs (not on pairs that never filter):
          // room for every sample the run may examine (uninitialized, touched as used), up to 2^17 of them
          const size_t cap = size_t(std::min<int64_t>(opt_.max_iterations, int64_t(1) << 17));
          exam_pts_.reserve(cap * m);
          exam_guided_.reserve(cap);
        }
        exam_pts_.insert(exam_pts_.end(), sample, sample + m);
        exam_guided_.push_back(uint8_t(guided));
        if (have) judge_filtered(sample, guided);  // against the best model so far (re-judged at the next best)
      }
      if (!ok) { ++st.samples_rejected; count_examined(t1, 0.0); continue; }
      const int nsol = P_.solve(sample, &models_);
      int valid = 0;
      for (int s = 0; s < nsol; ++s) {
        if (P_.check(models_[s], sample)) models_[valid++] = models_[s];
        else ++st.models_rejected;
      }
      auto t2 = Clock::now();
      st.seconds_solver += std::chrono::duration<double>(t2 - t1).count();
      bool improved = false;
      for (int s = 0; s < valid; ++s) {
        ++st.models_evaluated;
        const Eval ev = evaluate(models_[s], best_cost, opt_.sprt);
        st.points_verified += ev.tested;
        verify_counted += Problem::kCostModel + Problem::kCostPoint * double(ev.tested);
        if (ev.stopped) {
          sprt_.update_delta(ev.fits, ev.tested);
          if (ev.by_sprt) ++st.sprt_rejections;
          continue;
        }
        if (ev.cost < best_cost) {
          best_cost = ev.cost; best_inliers = ev.fits; best = models_[s]; have = true; improved = true;
          if constexpr (Problem::kDegeneracy) {
            Mat3 H;
            if (opt_.degensac && P_.degenerate(best, sample, &H)) {
              ++st.degenerate_samples;
              plane_and_parallax(H, &best, &best_cost, &best_inliers);
            }
          }
        }
      }
      auto t3 = Clock::now();
      last_read = t3;
      const double verify_seconds = std::chrono::duration<double>(t3 - t2).count();
      st.seconds_scoring += verify_seconds;
      if (improved) {
        if (opt_.local_optimization != LocalOptKind::None && best_inliers >= Problem::kNonMinimal) {
          local_optimize(&best, &best_cost, &best_inliers);
          ++st.lo_runs;
        }
        sprt_.update_epsilon(double(best_inliers) / n);
        needed = termination(best);
        steer_pending_ = true;
        last_read = Clock::now();
        st.seconds_lo += std::chrono::duration<double>(last_read - t3).count();
      }
      count_examined(t3, verify_seconds);
    }
    if (!have) {
      res->reason = Reason::NoModel;
      st.seconds_total = seconds_since(t_start);
      return;
    }
    // Final refinement: LM (robust Cauchy loss at the end threshold: the threshold, or the inliers' noise scale
    // below) on the points within refine_threshold_multiplier x that, twice (re-selecting the points). The truncation at exactly the
    // threshold would bias the fit towards the points it already explains; the wider selection with the
    // robust loss does not. A result is kept unless it loses more than 5% of the inliers; the second round runs
    // only when the first changed the inlier count by more than 0.5%.
    const auto t_ref = Clock::now();  // the polish and the refinement: stats.seconds_refine
    // The polish and the refinement at the inliers' noise (refine_noise_sigmas), then the scorer back at the
    // threshold for the returned mask and cost.
    const double end_thr = end_threshold(best);
    st.refine_threshold = end_thr;
    const bool narrowed = end_thr < opt_.threshold;
    if (narrowed) {
      scorer_ = Scorer(ScoreKind::Msac, end_thr);
      const Eval ev = evaluate(best, std::numeric_limits<double>::infinity(), false);
      best_cost = ev.cost;
      best_inliers = ev.fits;
    }
    polish(&best, &best_cost, &best_inliers);
    if (opt_.final_refinement && best_inliers >= Problem::kNonMinimal) {
      const double mult = opt_.refine_threshold_multiplier;
      for (int round = 0; round < 2; ++round) {
        const int k = collect(best, scorer_.threshold_sq() * mult * mult, true);
        if (k < Problem::kNonMinimal) break;
        Mat3 M = best;
        if (!P_.refine(idx_buf_.data(), w_buf_.data(), k, opt_.refine_iterations, loss_scale(), &M)) break;
        const Eval ev = evaluate(M, std::numeric_limits<double>::infinity(), false);
        if (ev.fits < 0.95 * best_inliers) break;
        const bool settled = std::abs(ev.fits - best_inliers) <= best_inliers / 200;  // inlier set kept: done
        best = M; best_cost = ev.cost; best_inliers = ev.fits;
        if (settled) break;
      }
    }
    if (narrowed) {
      scorer_ = Scorer(opt_.score, opt_.threshold);
      best_cost = evaluate(best, std::numeric_limits<double>::infinity(), false).cost;
    }
    st.seconds_refine = seconds_since(t_ref);
    res->model = best / best.norm();
    res->F = d_.to_pixels(res->model);
    res->F /= res->F.norm();
    res->cost = best_cost;
    res->inliers.assign(n, 0);
    const int count = inlier_mask(res->model, res->inliers.data());
    res->num_inliers = count;
    st.inlier_ratio = double(count) / n;
    st.seconds_total = seconds_since(t_start);
  }

 private:
  // The adaptive run's time budget, LO apart: max_iterations unfiltered samples at the cost of an unfiltered
  // examined sample (the network apart), measured from the second half of the warm-up on: the first samples pay
  // the call's cold caches (a budget of 10,000 x the warm-up's mean cost let a filtered run take 1.3x the
  // unfiltered one at its cap, E, synthetic, inlier ratio 0.1: 78 vs 60 ms). Drawing, checking and solving a
  // sample cost the same filtered or not, and are averaged over all examined samples. Verifying its models does
  // not: SPRT rejects a random sample's models after a few points, a filtered sample's far more often survive to
  // score every point, and a unit averaged over filtered samples grew with the filter's precision (F, synthetic,
  // inlier ratio 0.3: 1.1-1.4x the unfiltered unit). The verification part is the mean over unfiltered samples.
  // What remains: samples examined between network batches solve ~15% slower than in a long unfiltered run (E,
  // inlier ratio 0.1: 8.5 vs 7.3 us; the batches evict the solver's caches), and so do the warm-up's unfiltered
  // ones (a unit from those alone: the same 1.14x median overrun, with a 0.95-1.37x spread instead of 1.09-1.16x).
  bool counted() const { return opt_.filter_costs == FilterCosts::Counted; }
  // The prior gain: Problem::kFilterPriorGain with measured costs, Problem::kCountedPriorGain with counted ones
  // (see estimators/essential.cpp: the measured rule's early unit carries the call's cold caches).
  double prior_gain() const { return counted() ? Problem::kCountedPriorGain : Problem::kFilterPriorGain; }
  // filter_costs='counted': a scored sample (the network's prior and its draw and ranking), and the run's cost so far
  // (every examined sample, LO apart, the batches' scores and the feature cache once built).
  double counted_score_seconds() const { return predicted_score_seconds() + Problem::kCostScored; }
  // The prior cascade runs on the guided batches, which the correspondence prior weights (adaptive mode, a uniform
  // base, filter_guided): for F, which guides once a model is known (kGuideBeyondScarce), nearly every batch, so
  // its rule predicts the cascade's cost; E guides only while all-inlier samples are scarce, where the budget
  // decides, and its rule keeps the network's cost. The fixed mode stays the paper's scheme.
  bool cascade_on() const {
    return !marginal_ && filter_.cascade && filter_.prior && prosac_order_ == nullptr && opt_.filter_guided &&
           opt_.filter_mode == FilterMode::Adaptive && Problem::kGuideBeyondScarce;
  }
  // The predicted cost of a score (the network's, or through the cascade).
  double predicted_score_seconds() const {
    return cascade_on() ? filter_.cascade_score_seconds_per_sample : filter_.score_seconds_per_sample;
  }
  double counted_elapsed() const {
    return examined_seconds_ + double(filter_.ranked->samples_scored()) * counted_score_seconds() +
           (ranker_ ? filter_.setup_seconds - (probing_ ? filter_.prior_seconds : 0.0) : 0.0);
  }
  double budget_seconds() const {
    if (examined_count_ == 0) return std::numeric_limits<double>::infinity();
    const double rest = (examined_seconds_ - verify_seconds_) / double(examined_count_);
    const double verify = unfiltered_verify_count_ > 0 ? unfiltered_verify_seconds_ / double(unfiltered_verify_count_)
                                                       : verify_seconds_ / double(examined_count_);
    return double(opt_.max_iterations) * (rest + verify);
  }

  // Whether the adaptive rule must be re-evaluated while the filter is off: at the end of the warm-up and at
  // min_iterations (the rule's thresholds), after a new best model (the remaining work changed), and every
  // kSteerInterval samples (the measured costs drift).
  static constexpr int64_t kSteerInterval = 16;
  bool steer_due(int64_t it) const {
    if (it < kFilterWarmup) return false;
    return it == kFilterWarmup || it == opt_.min_iterations || steer_pending_ || it - last_steer_ >= kSteerInterval;
  }

  // Switches the ranked sampler on or off between batches (FilterControl documents the rule).
  void steer_filter(int64_t it, bool have, int64_t needed, const Stats& st, double elapsed) {
    steer_pending_ = false;
    last_steer_ = it;
    RankedSampler& rs = *filter_.ranked;
    const int keep = opt_.filter_keep, batch = opt_.filter_batch;
    bool on, guide = false;
    int k = keep, N = batch;
    if (opt_.filter_mode == FilterMode::Fixed) {
      on = true;
    } else {
      // A model found in the warm-up is usually immature (its inlier count still grows): the first switch-on
      // waits for min_iterations, where the switch-on pays the prior (F), else while its count is modest (see
      // kFilterWarmup).
      const bool dear_setup = filter_.prior_seconds > 0.0;
      const bool defer = have && !ranker_ && it < opt_.min_iterations &&
                         (dear_setup || needed < kFilterDeferCount * std::max<int64_t>(1, opt_.min_iterations));
      // Marginal (where the switch-on pays the prior): at the first switch-on the unfiltered run is predicted to
      // end within its budget; its first kMarginalBatches batches are cheap probes (kMarginalRate). The costs
      // below (a score's, the setup's) are then theirs. A run whose filter went on otherwise never probes.
      marginal_ = dear_setup && (ranker_ ? probing_ : have && uncapped_needed_ <= opt_.max_iterations) &&
                  rs.batches() < kMarginalBatches;
      if (it < kFilterWarmup || defer) {
        on = false;
      } else {
        // Remaining examined samples: rem_u if they come unfiltered (all-inlier with probability p_r each), rem_f
        // if they come from the filter, with p_f predicted as (hits + 1) / (K_f + 1 / p_0): the prior p_0
        // (prior_rate) worth one all-inlier sample, then the measured rate of the examined filtered samples (the
        // base half of guided batches: see the loop). Both from the
        // miss probability of what was examined so far (filtered_needed), never below the min_iterations floor.
        // Without a model yet: the rest of the budget unfiltered, a g0-th of it filtered.
        const double g0 = prior_gain();
        const double floor_left = double(std::max<int64_t>(0, opt_.min_iterations - it));
        double rem_u, rem_f;
        if (have) {
          const double pr = clamp_p(p_random_);
          const double pf = clamp_p(std::max(pr, (base_all_inlier_ + 1.0) / (base_filtered_ + 1.0 / prior_rate(pr))));
          rem_u = std::max(floor_left, std::min(double(needed - it), remaining(it, pr)));
          rem_f = std::max(floor_left, std::min(rem_u, remaining(it, pf)));
        } else {
          rem_u = double(opt_.max_iterations - it);
          rem_f = rem_u / g0;
        }
        // Batches are sized for an optimistic gain (a batch too small only means drawing another one: the
        // precision of the top k of N depends on the rate N / k, not on N), start at k = 64 and at most double
        // with each batch, so that a pair the filter solves in one small batch never pays for 10,000 scores.
        // Measured cost of an examined sample (sampling, solver, scoring; the network's batches, timed inside the
        // sampler, excluded; LO too, which is paid per new best either way) and of scoring one sample.
        // filter_costs='counted': the same from the counted work (Problem::kCost*, the network's prior).
        const double c_sample = counted() ? examined_seconds_ / double(std::max<int64_t>(1, examined_count_))
                                          : (st.seconds_sampling - rs.seconds_scoring() + st.seconds_solver +
                                             st.seconds_scoring) / double(std::max<int64_t>(1, it));
        const double c_score = counted() ? counted_score_seconds()
                               : rs.samples_scored() > 0 ? rs.seconds_scoring() / double(rs.samples_scored())
                                                         : predicted_score_seconds();
        // While all-inlier samples are scarce and examining is dear (kScarceRate), k stays at kScarceKeep and the
        // rate doubles with each batch instead; a model-less start then credits the filter with the gain that
        // rate allows (at most kFilterBatchGain) rather than the prior Problem::kFilterPriorGain.
        const double unit = examined_count_ > 0 ? budget_seconds() / double(opt_.max_iterations) : c_sample;
        const bool scarce = (!have || uncapped_needed_ > kScarceCountFactor * opt_.max_iterations) &&
                            unit > Problem::kScarceCostRatio * c_score;
        // Uniform base: the batches after the first are drawn half from the correspondences' votes
        // (RankedSampler::set_guided): at inlier ratio 0.1 a uniform batch of 10,000 holds ~0.1 all-inlier
        // samples. Beyond scarcity where the Problem asks (kGuideBeyondScarce: F) and once a model is known: at
        // 0.3 the guided half raises the rate of all-inlier samples where the network's votes concentrate on
        // inliers (see kGuidedHitWeight for what it does to termination); before a model, votes that went astray
        // halve the base samples that could find one (F, synthetic generic scene at 0.3, F_photo: no model
        // within the budget, where the unguided filter found it).
        guide = (scarce || (Problem::kGuideBeyondScarce && have)) && opt_.filter_guided && prosac_order_ == nullptr &&
                !marginal_;
        const int64_t doubling = std::min<int64_t>(20, rs.batches());
        // Where a batch's scores cost more than its examined samples (rate x c_score > unit: F's 7-point samples,
        // ~1.5 us, against 40 scores at ~0.1 us in bf16), k stays at its first size: a doubled last batch, mostly
        // unexamined when the run stops, wasted up to half the scoring (F, KITTI 06 hard, uniform base: median
        // 3.02 -> 2.84 ms, mean 4.00 -> 3.51, AUC@10 96.85 -> 96.87). E's samples (~8 us against ~4.6 us of
        // scores) keep the doubling: constant batches lost 4.9 AUC@10 on synthetic driving scenes at 0.3.
        const bool score_bound = double(kAdaptiveRate) * c_score > unit;
        const int64_t grow = scarce ? kScarceKeep : score_bound ? kScoreBoundKeep : kFirstKeep << doubling;
        const int64_t want = have ? std::min<int64_t>(grow, int64_t(rem_u / kFilterBatchGain)) : grow;
        // Guided batches weighted by a correspondence prior, beyond scarcity (F), keep 1/kPriorRate of what they
        // score instead of 1/kAdaptiveRate (see kPriorRate).
        const int64_t base_rate = (filter_.prior && guide && !scarce) ? kPriorRate : kAdaptiveRate;
        const int64_t rate = scarce ? std::min<int64_t>(kScarceRate, kAdaptiveRate << doubling)
                             : marginal_ ? kMarginalRate : base_rate;
        k = int(std::min<int64_t>(keep, std::max<int64_t>(16, want)));
        N = int(std::min<int64_t>(batch, std::max<int64_t>(k, int64_t(k) * rate)));
        if (scarce && !have) rem_f = rem_u / std::min<double>(kFilterBatchGain, double(N) / k);
        // Filtered: rem_f examined samples in ceil(rem_f / k) batches of N scores (+ the feature cache once).
        const double batches = std::ceil(rem_f / k);
        // The setup still to pay: make() (the prior's weights apart while marginal), or the prior's weights that a
        // marginal start deferred, once the run is past its probes.
        const double setup = !ranker_ ? filter_.setup_seconds - (marginal_ ? filter_.prior_seconds : 0.0)
                             : (probing_ && !marginal_) ? filter_.prior_seconds : 0.0;
        const double filtered = batches * N * c_score + rem_f * c_sample + setup;
        on = rem_u > 0 && filtered < (rs.active() ? 1.0 : Problem::kSwitchOnMargin) * rem_u * c_sample;
        // One batch without an all-inlier sample among its examined ones is weak evidence against a filter the rule
        // switched on: the first batch examines 64 of 2,560, which hold ~1.6 all-inlier samples at a 1/40 capture
        // of 0.7 on an inlier-ratio-0.3 pair. Such a filter gets a second batch before the costs may switch it
        // off (20 generic pairs at 0.3, E_photo_fast: 2 runs went on unfiltered for 7,000-9,000 samples, 5-6x
        // the time, where a second batch solved them).
        if (!on && rem_u > 0 && rs.batches() == 1 && filtered_all_inlier_ == 0) on = true;
        // Likewise while its base samples, examined with a model known, number fewer than the one all-inlier
        // sample that the prior gain Problem::kFilterPriorGain predicts (1 / (g0 p_r)) and hold none: no hit yet is no
        // evidence against the filter (E generic scenes at 0.3, one pair of 24: off after 96 base samples at
        // p_r = 1.2e-3, then 8,500 unfiltered ones, 6x the time of a run whose filter went on to find its hits).
        if (!on && rem_u > 0 && have && rs.batches() >= 1 && base_all_inlier_ == 0 &&
            double(base_with_model_) * prior_gain() * clamp_p(p_random_) < 1.0)
          on = true;
        // Past the min_iterations floor (easy pairs have stopped there), a count that the remaining budget
        // cannot reach means the unfiltered run would end at max_iterations short of the confidence: the
        // filter is then the only way to reach it, whatever it costs within the same budget.
        if (have && it >= opt_.min_iterations && uncapped_needed_ > opt_.max_iterations) on = true;
        // The time budget: max_iterations samples at the mean cost of an examined one (budget_seconds). A batch
        // (N scores, k examined samples, the feature cache the first time) must fit in what is left of it, else
        // it shrinks to fit at the same rate N / k, or the filter stays off. So the adaptive filter never makes a
        // run slower than the unfiltered one at its max_iterations cap (up to the noise of the measured costs).
        if (on) {
          const double left = budget_seconds() - elapsed - setup;
          const double per_kept = c_sample + double(N) / double(k) * c_score;
          if (double(k) * per_kept > left) {
            const int64_t fit = int64_t(std::max(0.0, left / per_kept));
            if (fit < 16) {
              on = false;
            } else {
              N = int(int64_t(N) * fit / k);
              k = int(fit);
            }
          }
        }
      }
    }
    if (on) {
      if (!ranker_) {
        const auto t0 = Clock::now();
        ranker_ = filter_.make();
        setup_seconds_ += seconds_since(t0);
        probing_ = marginal_;
      }
      if (!ranker_) { filter_.ranked = nullptr; return; }
      rs.set_batch(N, k);
      rs.set_guided(guide, d_.n);
      if (!marginal_) probing_ = false;  // past the probes: the prior is paid (and counted) from here
    }
    rs.set_ranker(on ? ranker_ : nullptr);
  }

 public:
  SampleRanker* ranker() const { return ranker_; }
  int64_t samples_filtered() const { return filtered_examined_; }  // examined samples from the ranked batches
  double filter_hits() const { return filtered_all_inlier_; }       // of those, all-inlier (termination's count)
  double filter_setup_seconds() const { return setup_seconds_; }

 private:
  struct Eval { double cost = 0; int fits = 0; int tested = 0; bool stopped = false; bool by_sprt = false; };

  // Problem::kPointCheck: a point under the threshold is an inlier only when it passes the Problem's point check
  // (E: in front of both cameras of the model, as PoseLib scores; F: the oriented epipolar constraint). The check runs on the models that reach the end of the points (those under
  // the best cost, the candidates for a new best): their inliers, kept from the pass, are checked against the
  // decomposition chosen on the first kCheckPoints of them (random storage order), and each one that fails costs
  // an outlier's 1 instead of its residual's. The pass's early exits stay exact: the check only raises a cost.
  // Why: in forward motion, random outliers that fall within the epipolar band have long flow vectors along the
  // radial epipolar lines and so pull the epipole (the translation) far more than the short-flow inliers;
  // about half of them lie behind a camera. Synthetic driving scenes at inlier ratio 0.3, 24 pairs: 10-25
  // outliers within 3 px of our model, 5-11 of them among its inliers (PoseLib's: 1-2); least squares on the
  // true inliers from our model: median t error 0.27 deg against our 0.84. With the check, same pairs, uniform
  // base: E AUC@10 89.6 -> 94.7 (PoseLib 94.5), F (PROSAC) 85.1 -> 92.4.
  static constexpr int kCheckPoints = 100;
  Eval evaluate(const Mat3& M, double best_cost, bool use_sprt) {
    const Mat3 F = d_.to_pixels(M);
    Eval e;
    const int n = d_.n;
    const double thr2 = scorer_.threshold_sq();
    const double lf = sprt_.log_fit(), lm = sprt_.log_miss(), la = sprt_.log_threshold();
    double llr = 0.0;
    const double* x1 = d_.x1.data(); const double* y1 = d_.y1.data();
    const double* x2 = d_.x2.data(); const double* y2 = d_.y2.data();
    // Residuals a block at a time (vectorized). MSAC: the block's cost, fit count and SPRT ratio summed at once
    // where neither early exit can fall inside it (the cost only grows, so it stays under best_cost if its end
    // does; the ratio stays under the SPRT threshold if every point could be a miss and a fit at once), else
    // point by point, as for MAGSAC++. The decisions are those of the point-by-point loop (to the sums' rounding).
    const bool msac = scorer_.kind() == ScoreKind::Msac;
    const double inv_thr2 = scorer_.inv_threshold_sq();
    const double up = std::max(lf, 0.0) + std::max(lm, 0.0);  // bound on a point's increase of the ratio
    int* __restrict chk_idx = chk_idx_.data();  // (locals: GCC re-read the vectors' pointers at every store)
    double* __restrict chk_r2 = chk_r2_.data();
    double r2b[kSampsonBlock];
    for (int i0 = 0; i0 < n; i0 += kSampsonBlock) {
      const int b = std::min(kSampsonBlock, n - i0);
      sampson_sq_block(F, x1 + i0, y1 + i0, x2 + i0, y2 + i0, b, r2b);
      if (msac && (!use_sprt || llr + b * up <= la)) {
        double bc;
        int nin;
        msac_block_sums(r2b, b, thr2, inv_thr2, &bc, &nin);
        if (e.cost + bc < best_cost) {
          if constexpr (Problem::kPointCheck) {
            int f = e.fits;  // the inliers' indices and residuals, branch-free
            for (int j = 0; j < b; ++j) {
              chk_idx[f] = i0 + j;
              chk_r2[f] = r2b[j];
              f += r2b[j] < thr2;
            }
          }
          e.fits += nin;
          e.cost += bc;
          llr += nin * lf + (b - nin) * lm;
          continue;
        }
      }
      for (int j = 0; j < b; ++j) {
        const double r2 = r2b[j];
        if (r2 < thr2) {
          if constexpr (Problem::kPointCheck) { chk_idx[e.fits] = i0 + j; chk_r2[e.fits] = r2; }
          ++e.fits; e.cost += scorer_.cost(r2); llr += lf;
        } else { e.cost += 1.0; llr += lm; }
        if (use_sprt && llr > la) { e.tested = i0 + j + 1; e.stopped = true; e.by_sprt = true; return e; }
        if (e.cost >= best_cost) { e.tested = i0 + j + 1; e.stopped = true; return e; }
      }
    }
    e.tested = n;
    if constexpr (Problem::kPointCheck) {
      const bool ok = e.fits > 0 && P_.point_setup(M, chk_idx_.data(), std::min(e.fits, kCheckPoints));
      int fits = 0;
      for (int j = 0; j < e.fits; ++j) {
        if (ok && P_.point_ok(chk_idx_[size_t(j)])) ++fits;
        else e.cost += 1.0 - scorer_.cost(chk_r2_[size_t(j)]);
      }
      e.fits = fits;
    }
    return e;
  }
  // The inlier mask of the conditioned model M (with the point check): the count. Uses idx_buf_ (collect).
  int inlier_mask(const Mat3& M, uint8_t* mask) {
    const int k = collect(M, scorer_.threshold_sq(), false);
    std::fill(mask, mask + d_.n, uint8_t(0));
    for (int j = 0; j < k; ++j) mask[idx_buf_[size_t(j)]] = 1;
    return k;
  }

  // Indices (and IRLS weights) of the points under thr2 for the conditioned model M that pass the point check;
  // returns the count.
  int collect(const Mat3& M, double thr2, bool weights) {
    const Mat3 F = d_.to_pixels(M);
    int k = 0;
    double r2b[kSampsonBlock];
    for (int i0 = 0; i0 < d_.n; i0 += kSampsonBlock) {
      const int b = std::min(kSampsonBlock, d_.n - i0);
      sampson_sq_block(F, d_.x1.data() + i0, d_.y1.data() + i0, d_.x2.data() + i0, d_.y2.data() + i0, b, r2b);
      for (int j = 0; j < b; ++j) {
        const double r2 = r2b[j];
        if (!(r2 < thr2)) continue;
        idx_buf_[k] = i0 + j;
        // MSAC keeps unit weights (the refiner's robust loss does the rest); MAGSAC++ uses its weights.
        w_buf_[k] = weights ? std::max(1e-3, scorer_.weight(r2 * scorer_.threshold_sq() / thr2)) : 1.0;
        ++k;
      }
    }
    if constexpr (Problem::kPointCheck) {  // the points behind a camera apart (see evaluate)
      if (k > 0 && P_.point_setup(M, idx_buf_.data(), std::min(k, kCheckPoints))) {
        int kept = 0;
        for (int j = 0; j < k; ++j)
          if (P_.point_ok(idx_buf_[size_t(j)])) { idx_buf_[size_t(kept)] = idx_buf_[size_t(j)]; w_buf_[size_t(kept)] = w_buf_[size_t(j)]; ++kept; }
        k = kept;
      } else {
        k = 0;
      }
    }
    return k;
  }

  double loss_scale() const { return scorer_.threshold() * d_.cond_per_px; }

  // The threshold of the polish and the final refinement (pixels): with MSAC and refine_noise_sigmas > 0,
  // min(threshold, refine_noise_sigmas x sigma), sigma the noise scale of M's inliers (their median Sampson error
  // / 0.6745, the MAD scale of a zero-mean residual; the truncation at the threshold lowers it noticeably only
  // where 2.5 sigma, the default multiple, exceeds the threshold anyway), at least threshold / 4; else the
  // threshold. Why: the MSAC threshold is the user's bound on an inlier's residual, usually a few times the
  // actual noise. The polish then compares models by inlier counts at the band's edge, and the refinement's
  // window admits the outliers that lie within it. At the noise's own scale both see the inliers' core. F,
  // Strecha: AUC@10 95.0 -> 98.2 (3 seeds), TUM fr2/desk 50.4 -> 53.9; where the noise fills the band (synthetic
  // scenes at 0.7 px against 1 px) it stays at the threshold: the same results. Uses w_buf_ as scratch.
  double end_threshold(const Mat3& M) {
    const double t = opt_.threshold;
    if (!(opt_.refine_noise_sigmas > 0.0) || scorer_.kind() != ScoreKind::Msac) return t;
    const Mat3 F = d_.to_pixels(M);
    const double thr2 = scorer_.threshold_sq();
    double r2b[kSampsonBlock];
    int k = 0;
    for (int i0 = 0; i0 < d_.n; i0 += kSampsonBlock) {
      const int b = std::min(kSampsonBlock, d_.n - i0);
      sampson_sq_block(F, d_.x1.data() + i0, d_.y1.data() + i0, d_.x2.data() + i0, d_.y2.data() + i0, b, r2b);
      for (int j = 0; j < b; ++j)
        if (r2b[j] < thr2) w_buf_[size_t(k++)] = r2b[j];
    }
    if (k < kMinNoisePoints) return t;
    std::nth_element(w_buf_.begin(), w_buf_.begin() + k / 2, w_buf_.begin() + k);
    const double sigma = std::sqrt(w_buf_[size_t(k / 2)]) / 0.6745;
    return std::min(t, std::max(0.25 * t, opt_.refine_noise_sigmas * sigma));
  }
  static constexpr int kMinNoisePoints = 16;  // inliers needed to read the noise scale

  // LO-RANSAC (Chum, Matas, Kittler 2003; LO+ of Lebeda, Matas, Chum 2012): inner RANSAC on non-minimal
  // samples of the inliers, iteratively reweighted least squares with a shrinking threshold, then (mode
  // LoRefine) a nonlinear step. Each candidate is kept only when it lowers the cost.
  // lo_rounds > 1: the whole LO runs again from its own result while that lowers the cost. In forward motion
  // the cost is flat along the translation and one LO run stops short of the optimum (the inner samples of the
  // inliers it was given are too few to reach the rest); each round re-collects the inliers and re-samples.
  void local_optimize(Mat3* best, double* best_cost, int* best_inliers) {
    for (int r = 0; r < opt_.lo_rounds; ++r) {
      const double before = *best_cost;
      local_optimize_once(best, best_cost, best_inliers);
      if (!(*best_cost < before)) break;
    }
  }
  // Inner RANSAC of LO: `iterations` least-squares fits to random lo_sample_size subsets of the inliers of
  // *best, each kept when it lowers the cost.
  void inner_lo(int iterations, Mat3* best, double* best_cost, int* best_inliers) {
    const int k = collect(*best, scorer_.threshold_sq(), true);
    int s = opt_.lo_sample_size > 0 ? opt_.lo_sample_size : 7 * Problem::kMinimal;
    s = std::min(s, std::max(Problem::kNonMinimal, k / 2));
    if (!(k > s && s >= Problem::kNonMinimal)) return;
    for (int it = 0; it < iterations; ++it) {
      // Partial Fisher-Yates on the inlier list.
      for (int j = 0; j < s; ++j) {
        const int r = j + int(rng_.uniform(uint32_t(k - j)));
        std::swap(idx_buf_[j], idx_buf_[r]);
        std::swap(w_buf_[j], w_buf_[r]);
      }
      Mat3 M;
      if (!P_.fit(idx_buf_.data(), w_buf_.data(), s, &M)) continue;
      const Eval ev = evaluate(M, *best_cost, false);
      if (!ev.stopped && ev.cost < *best_cost) { *best = M; *best_cost = ev.cost; *best_inliers = ev.fits; }
    }
  }

  // Final polish (after the loop, before the final refinement): rounds of final_lo_iterations inner-LO fits
  // on the best model's inliers, re-collected each round, while a round lowers the cost (at most
  // final_lo_rounds). In-loop LO runs once per new best and stops at the first local minimum of the truncated
  // cost; where that cost is flat and rough (forward motion, low inlier ratios) the subsets reach lower minima
  // nearby. Only the inner fits: the IRLS and LM steps of LO add time and no accuracy here (measured).
  void polish(Mat3* best, double* best_cost, int* best_inliers) {
    if (opt_.local_optimization == LocalOptKind::None || *best_inliers < Problem::kNonMinimal) return;
    for (int r = 0; r < opt_.final_lo_rounds; ++r) {
      const double before = *best_cost;
      inner_lo(opt_.final_lo_iterations, best, best_cost, best_inliers);
      if (!(*best_cost < before)) break;
    }
  }

  void local_optimize_once(Mat3* best, double* best_cost, int* best_inliers) {
    const double thr2 = scorer_.threshold_sq();
    auto consider = [&](const Mat3& M) {
      const Eval ev = evaluate(M, *best_cost, false);
      if (!ev.stopped && ev.cost < *best_cost) { *best = M; *best_cost = ev.cost; *best_inliers = ev.fits; return true; }
      return false;
    };
    inner_lo(opt_.lo_iterations, best, best_cost, best_inliers);
    // IRLS with a threshold shrinking from multiplier * threshold to the threshold.
    const int irls = opt_.lo_irls_iterations;
    for (int j = 0; j < irls; ++j) {
      const double mult = irls > 1 ? std::pow(opt_.lo_threshold_multiplier, double(irls - 1 - j) / (irls - 1)) : 1.0;
      const int kk = collect(*best, thr2 * mult * mult, true);
      if (kk < Problem::kNonMinimal) break;
      Mat3 M;
      if (P_.fit(idx_buf_.data(), w_buf_.data(), kk, &M)) consider(M);
    }
    if (opt_.local_optimization == LocalOptKind::LoRefine) {
      const int kk = collect(*best, thr2, true);
      Mat3 M = *best;
      if (kk >= Problem::kNonMinimal && P_.refine(idx_buf_.data(), w_buf_.data(), kk, 4, loss_scale(), &M)) consider(M);
    }
  }

  // DEGENSAC's plane-and-parallax: F = [e']_x H with e' from two correspondences off the plane H.
  void plane_and_parallax(const Mat3& H_cond, Mat3* best, double* best_cost, int* best_inliers) {
    const Mat3 Hpix = d_.T2.inverse() * H_cond * d_.T1;
    int k = 0;
    const double thr2 = scorer_.threshold_sq();
    for (int i = 0; i < d_.n; ++i)
      if (homography_transfer_sq(Hpix, d_.x1[i], d_.y1[i], d_.x2[i], d_.y2[i]) > thr2) tmp_idx_[k++] = i;
    if (k < 2) return;
    const int draws = std::min<int64_t>(100, ransac_needed(double(*best_inliers) / d_.n, 2, opt_.confidence));
    for (int it = 0; it < draws; ++it) {
      const int a = tmp_idx_[rng_.uniform(uint32_t(k))];
      int b = tmp_idx_[rng_.uniform(uint32_t(k))];
      if (a == b) continue;
      Mat3 M;
      if (!P_.from_homography(H_cond, a, b, &M)) continue;
      const Eval ev = evaluate(M, *best_cost, false);
      if (!ev.stopped && ev.cost < *best_cost) { *best = M; *best_cost = ev.cost; *best_inliers = ev.fits; }
    }
  }

  // Termination with ranked samples (NeFSAC). The samples actually examined are counted: K_u drawn unfiltered,
  // each all-inlier with probability p_r = eps^m, and K_f from the filter, each all-inlier with probability
  // p_f, estimated on the examined stream itself: the fraction of the examined filtered samples that are
  // all-inlier for the current best model, all of them re-judged at each new best (recount_filtered; the point
  // estimate, as eps is in the RANSAC count; never below p_r). Session 14: judging each against the model best
  // when it was examined counted the samples before the model was found, the one that found it included, as
  // misses; re-judged, 48 synthetic validation pairs per scene at inlier ratio 0.3 (uniform base) took 9-20%
  // fewer models (E) at the same AUC@10, E at 0.1 AUC@10 +1.5 / +1.5 / +2.2, F models -2 to -9%. The run may
  // stop once (1 - p_r)^K_u (1 - p_f)^K_f < 1 - confidence: for small p_f, once the all-inlier samples expected
  // among the unfiltered ones plus those observed among the filtered ones reach -ln(1 - confidence) (6.9 at
  // 0.999), as many as the RANSAC count examines on average. A random filter gives p_f ~ p_r: the RANSAC count.
  // The Wilson 95% lower bound used before asked for about twice as many: measured on 10 synthetic pairs per set at
  // inlier ratio 0.3 (uniform base), 1.5-1.7x the time for E, and F's AUC@10 on generic scenes 94.6 -> 89.1 (the
  // time budget ran out). Its one advantage: a wrong model that holds most of the inliers (near-degenerate
  // scenes) is confirmed by the filter's samples as well, and the point estimate can stop on it after ~8 of them
  // (seen once, on a synthetic photo pair, with a 60-sample warm-up; not with the 20 used).
  static double clamp_p(double p) { return std::min(std::max(p, 1e-12), 1.0 - 1e-12); }
  // The prior of p_f in the steering rule, worth one all-inlier sample: eps_f^m, with eps_f the fraction of the
  // examined filtered samples' points that are inliers to the best model, shrunk towards the prior gain's
  // g0^(1/m) eps_r by two samples' worth of points. All-inlier samples are rare on hard pairs (a few per hundred
  // examined), their points are not: 64 examined samples give 320 points, enough to tell a filter with a 10x
  // gain from none, where their all-inlier count (about one expected) cannot. Steering only: termination counts
  // the all-inlier samples themselves.
  double prior_rate(double pr) const {
    constexpr int m = Problem::kMinimal;
    const double accept = opt_.sprt ? sprt_.acceptance_probability() : 1.0;
    const double eps_g = std::min(1.0, std::pow(prior_gain() * pr / accept, 1.0 / m));
    const double a = 2.0 * m;
    const double eps_f = (double(base_inlier_points_) + a * eps_g) / (double(m) * double(base_with_model_) + a);
    return clamp_p(std::pow(eps_f, double(m)) * accept);
  }
  // The point estimate of p_f (never below p_r).
  double filtered_rate(double pr) const {
    const double ph = filtered_all_inlier_ / std::max(1.0, double(filtered_samples_));
    const double accept = opt_.sprt ? sprt_.acceptance_probability() : 1.0;
    return clamp_p(std::max(pr, ph * accept));
  }
  // Examined samples still needed when each next one is all-inlier with probability p (0: may stop now).
  double remaining(int64_t it, double p) const {
    const double pr = clamp_p(p_random_);
    const double miss = double(it - filtered_examined_) * std::log1p(-pr) +
                        double(filtered_samples_) * std::log1p(-filtered_rate(pr));
    const double target = std::log(1.0 - opt_.confidence);
    return miss <= target ? 0.0 : (target - miss) / std::log1p(-clamp_p(p));
  }
  int64_t filtered_needed(int64_t it) const {
    const double rem = remaining(it, filtered_rate(clamp_p(p_random_)));
    return rem > 9e18 ? opt_.max_iterations : std::min<int64_t>(opt_.max_iterations, it + int64_t(std::ceil(rem)));
  }

  int64_t termination(const Mat3& best) {
    const double accept = opt_.sprt ? sprt_.acceptance_probability() : 1.0;
    const int count = inlier_mask(best, best_mask_.data());
    p_random_ = all_inlier_probability(count, d_.n, Problem::kMinimal) * accept;
    int64_t k = ransac_needed_exact(count, d_.n, Problem::kMinimal, opt_.confidence, accept);
    if (prosac_order_) {
      const auto& ord = *prosac_order_;
      for (size_t i = 0; i < ord.size(); ++i) mask_sorted_[i] = best_mask_[size_t(ord[i])];
      k = std::min(k, prosac_needed(mask_sorted_, Problem::kMinimal, opt_.confidence, sprt_.delta(), accept));
    }
    uncapped_needed_ = k;
    recount_filtered();
    return std::min<int64_t>(k, opt_.max_iterations);
  }
  // The examined filtered samples judged again against a new best model (best_mask_): as eps in the RANSAC
  // count is the inlier fraction of the current best model over all points, p_f is the all-inlier fraction of
  // all examined filtered samples for the current best, not for whichever model was best when each was examined
  // (those examined before the model was found, the one that found it included, counted as misses before).
  void recount_filtered() {
    filtered_all_inlier_ = 0.0;
    base_all_inlier_ = base_inlier_points_ = base_with_model_ = 0;
    for (size_t s = 0; s < exam_guided_.size(); ++s)
      judge_filtered(&exam_pts_[s * Problem::kMinimal], exam_guided_[s] != 0);
  }
  // One examined filtered sample against the best model (best_mask_): all-inlier? (and how many of its points
  // are, for the steering's base half). A guided one counts Problem::kGuidedHitWeight of a hit.
  void judge_filtered(const int* smp, bool guided) {
    constexpr int m = Problem::kMinimal;
    int in = 0;
    for (int j = 0; j < m; ++j) in += best_mask_[smp[j]] != 0;
    filtered_all_inlier_ += (guided ? Problem::kGuidedHitWeight : 1.0) * (in == m);
    if (!guided) {
      base_all_inlier_ += in == m;
      base_inlier_points_ += in;
      ++base_with_model_;
    }
  }

  FilterControl filter_;
  SampleRanker* ranker_ = nullptr;
  int64_t filtered_examined_ = 0;  // examined samples from the ranked batches
  double filtered_samples_ = 0, filtered_all_inlier_ = 0;  // termination: guided ones weighted (kGuidedHitWeight)
  // Steering: the examined base-half samples, those all-inlier to the best model, their inlier points, and
  // those judged against a model (all of them once one is known: recount_filtered re-judges the earlier ones).
  int64_t base_filtered_ = 0, base_all_inlier_ = 0, base_inlier_points_ = 0, base_with_model_ = 0;
  bool steer_pending_ = false;  // a new best model since the rule last ran
  int64_t last_steer_ = 0;      // the iteration at which it last ran
  int64_t uncapped_needed_ = 0;  // the termination count of the best model before the max_iterations cap
  double examined_seconds_ = 0.0;  // time spent on examined samples (LO and the network apart; counted: every one's)
  double verify_seconds_ = 0.0;    // the part of it spent verifying models
  int64_t examined_count_ = 0;
  double unfiltered_verify_seconds_ = 0.0;  // verifying the models of unfiltered samples past half the warm-up
  int64_t unfiltered_verify_count_ = 0;
  double p_random_ = 0.0;
  std::vector<uint8_t> best_mask_;
  std::vector<int> exam_pts_;          // the examined filtered samples' points (m each), in examination order
  std::vector<uint8_t> exam_guided_;   // and whether each came from a guided half
  std::vector<int> chk_idx_;  // evaluate / inlier_mask: the inliers before the point check, and their residuals
  std::vector<double> chk_r2_;
  double setup_seconds_ = 0.0;
  bool marginal_ = false;        // the latest steering found the run marginal (kMarginalRate)
  // The filter was made for a marginal run and has drawn only probes so far: the prior's weights are not computed
  // (nor counted) yet.
  bool probing_ = false;
  Problem& P_;
  const Correspondences& d_;
  const RansacOptions& opt_;
  Sampler& sampler_;
  Rng& rng_;
  Scorer scorer_;
  Sprt sprt_;
  const std::vector<int>* prosac_order_;
  std::vector<Mat3> models_;
  std::vector<int> idx_buf_, tmp_idx_;
  std::vector<double> w_buf_;
  std::vector<uint8_t> mask_sorted_;
};

}  // namespace nefsac
