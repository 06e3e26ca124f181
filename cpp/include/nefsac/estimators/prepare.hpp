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
// collinear to within tol_px pixels (the standard deviation across their principal axis).
bool input_degenerate(const Correspondences& data, double tol_px, const uint8_t* mask = nullptr);

// Hartley's isotropic conditioning of one image's points (centroid to 0, mean distance sqrt 2).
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

// Maps a result from storage order back to the caller's order.
void to_caller_order(const Correspondences& data, Result* res);

template <class Fn>
std::vector<Result> run_batch(size_t count, int threads, Fn&& fn);

}  // namespace nefsac

#include <atomic>
#include <thread>

namespace nefsac {
template <class Fn>
std::vector<Result> run_batch(size_t count, int threads, Fn&& fn) {
  std::vector<Result> out(count);
  if (threads <= 0) threads = int(std::max(1u, std::thread::hardware_concurrency()));
  threads = int(std::min<size_t>(size_t(threads), std::max<size_t>(1, count)));
  std::atomic<size_t> next{0};
  auto worker = [&]() {
    for (;;) {
      const size_t i = next.fetch_add(1);
      if (i >= count) break;
      out[i] = fn(i);
    }
  };
  if (threads == 1) { worker(); return out; }
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) pool.emplace_back(worker);
  for (auto& th : pool) th.join();
  return out;
}
}  // namespace nefsac
