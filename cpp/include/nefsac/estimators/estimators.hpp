// The public C++ API: robust estimation of E (5-point) and F (7-point) from pixel correspondences.
#pragma once
#include <memory>
#include <vector>

#include "nefsac/robust/options.hpp"
#include "nefsac/robust/result.hpp"
#include "nefsac/robust/sampler.hpp"

namespace nefsac {

// One estimation problem. Points are (n, 2) row-major pixel coordinates; quality (n) is optional (nullptr),
// higher is better (PROSAC draws in decreasing quality).
struct PairInput {
  const double* x1 = nullptr;
  const double* x2 = nullptr;
  int n = 0;
  const double* quality = nullptr;
  Mat3 K1 = Mat3::Identity(), K2 = Mat3::Identity();  // E only
  int width1 = 0, height1 = 0, width2 = 0, height2 = 0;  // F only (0: unknown)
};

// Builds the sample filter's ranker for one call, given the points in the storage order of the estimator (pixels
// and conditioned coordinates are available through Correspondences). May return nullptr (no filtering).
struct Correspondences;
class RankerFactory {
 public:
  virtual ~RankerFactory() = default;
  // Called lazily (when the loop turns the filter on), possibly from several threads at once.
  virtual std::unique_ptr<SampleRanker> make(const Correspondences& data, const PairInput& input) = 0;
  // Takes back a ranker that make() built, once its call is done (the default frees it).
  virtual void release(std::unique_ptr<SampleRanker> ranker) { (void)ranker; }
  // The rankers' predicted costs for n points (the adaptive rule's starting point).
  virtual RankerCosts costs(int n) const { (void)n; return {}; }
};

Result estimate_essential(const PairInput& in, const RansacOptions& opt, RankerFactory* filter = nullptr);
Result estimate_fundamental(const PairInput& in, const RansacOptions& opt, RankerFactory* filter = nullptr);

// Many pairs on `threads` threads (0: all cores). Results do not depend on the thread count.
std::vector<Result> estimate_essential_batch(const std::vector<PairInput>& in, const RansacOptions& opt, int threads,
                                             RankerFactory* filter = nullptr);
std::vector<Result> estimate_fundamental_batch(const std::vector<PairInput>& in, const RansacOptions& opt, int threads,
                                               RankerFactory* filter = nullptr);

}  // namespace nefsac
