// Shared set-up of an estimate: storage order, conditioning, input degeneracy, samplers.
#pragma once
#include <memory>
#include <vector>

#include "nefsac/estimators/estimators.hpp"
#include "nefsac/robust/data.hpp"
#include "nefsac/robust/rng.hpp"

namespace nefsac {

// Fills data from the input with conditioning transforms T1, T2 (pixel -> solver coordinates) and a random
// storage order drawn from rng.
void prepare_correspondences(const PairInput& in, const Mat3& T1, const Mat3& T2, Rng& rng, Correspondences* data);

// True when the points (those with mask[i] != 0 when a mask is given) of either image are all coincident or
// collinear to within tol_px pixels (the standard deviation across their principal axis). A verdict of the
// covariance of all points is confirmed on the points near their median (within 10 median distances), so that
// far-away outliers do not make the rest look degenerate.
bool input_degenerate(const Correspondences& data, double tol_px, const uint8_t* mask = nullptr);

// Hartley's isotropic conditioning of one image's points, robust: the coordinate-wise median to 0 and the median
// distance from it to sqrt 2 (medians of at most 4096 evenly strided points).
Mat3 hartley_conditioning(const double* x, int n);

// PROSAC's order: the storage indices (original[i] = the caller's index of storage index i) by decreasing
// quality q (in the caller's order), ties by increasing caller index, a NaN quality last.
void prosac_order_by_quality(const double* q, const std::vector<int>& original, std::vector<int>* order);

// Sampler set-up shared by E and F: PROSAC when a quality is given (and asked for), else uniform; wrapped by
// the ranked sampler of the NeFSAC filter.
struct SamplerSet {
  std::unique_ptr<Sampler> base;
  std::unique_ptr<RankedSampler> ranked;
  std::vector<int> prosac_order;  // empty unless PROSAC
  Sampler* sampler = nullptr;
  bool prosac = false;
};
// With `ranked`, the base sampler is wrapped by a RankedSampler whose ranker the loop sets (FilterControl).
void make_samplers(const PairInput& in, const Correspondences& data, const RansacOptions& opt, int m, bool ranked,
                   SamplerSet* s);

// Maps a result from storage order back to the caller's order. A failed result (success false) leaves with an
// all-zero mask of the caller's n points and num_inliers 0: its model and cost are those of the best model found,
// for diagnosis, but no point is reported as an inlier of a model that was refused.
void to_caller_order(const Correspondences& data, Result* res);

template <class Fn>
std::vector<Result> run_batch(size_t count, int threads, Fn&& fn);

}  // namespace nefsac

#include "nefsac/parallel.hpp"

namespace nefsac {
// Runs fn(i) for each pair on up to `threads` threads (parallel_for: an exception of one pair is rethrown after
// the join; fewer threads when they cannot be started). Each result depends on its pair alone.
template <class Fn>
std::vector<Result> run_batch(size_t count, int threads, Fn&& fn) {
  std::vector<Result> out(count);
  parallel_for(count, threads, [&](size_t i) { out[i] = fn(i); });
  return out;
}
}  // namespace nefsac
