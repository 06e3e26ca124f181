// Binding of the robust homography (nefsac::estimate_homography and its batch): the GIL is released while it runs.
// The Python API (nefsac._api.estimate_homography) validates the inputs; the checks here guard the native call.
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "bindings.hpp"
#include "nefsac/estimators/homography.hpp"

using namespace nefsac;

namespace {
using Points = nb::ndarray<const double, nb::shape<-1, 2>, nb::c_contig, nb::device::cpu>;

HomographyOptions options_from(double threshold, double confidence, int min_iterations, int max_iterations,
                               uint64_t seed, int lo_refits) {
  if (!(threshold > 0.0) || !(threshold < 1e300)) throw nb::value_error("threshold must be a positive number");
  if (!(confidence > 0.0 && confidence < 1.0)) throw nb::value_error("confidence must be in (0, 1)");
  if (min_iterations < 0 || max_iterations < 1 || min_iterations > max_iterations)
    throw nb::value_error("iterations: need 0 <= min_iterations <= max_iterations, max_iterations >= 1");
  if (lo_refits < 0) throw nb::value_error("lo_refits must be non-negative");
  HomographyOptions o;
  o.threshold = threshold;
  o.confidence = confidence;
  o.min_iterations = min_iterations;
  o.max_iterations = max_iterations;
  o.seed = seed;
  o.lo_refits = lo_refits;
  return o;
}

nb::dict result_out(const HomographyResult& r) {
  nb::dict d;
  double* H = new double[9];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) H[3 * i + j] = r.H(i, j);
  nb::capsule hown(H, [](void* p) noexcept { delete[] static_cast<double*>(p); });
  size_t hs[2] = {3, 3};
  d["model"] = nb::ndarray<nb::numpy, double>(H, 2, hs, hown);
  bool* m = new bool[r.inliers.size() ? r.inliers.size() : 1];
  for (size_t i = 0; i < r.inliers.size(); ++i) m[i] = r.inliers[i] != 0;
  nb::capsule mown(m, [](void* p) noexcept { delete[] static_cast<bool*>(p); });
  size_t ms[1] = {r.inliers.size()};
  d["inliers"] = nb::ndarray<nb::numpy, bool>(m, 1, ms, mown);
  d["num_inliers"] = r.num_inliers;
  d["success"] = r.success;
  d["reason"] = std::string(reason_name(r.reason));
  d["cost"] = r.cost;
  nb::dict s;
  s["iterations"] = r.iterations;
  s["models_evaluated"] = r.models;
  s["lo_runs"] = r.lo_runs;
  s["seconds_total"] = r.seconds;
  d["stats"] = s;
  return d;
}
}  // namespace

void bind_homography(nb::module_& m) {
  m.def(
      "estimate_homography",
      [](const Points& x1, const Points& x2, double threshold, double confidence, int min_iterations,
         int max_iterations, uint64_t seed, int lo_refits) {
        if (x1.shape(0) != x2.shape(0)) throw nb::value_error("x1 and x2 must have the same number of points");
        if (x1.shape(0) > size_t(2147483647)) throw nb::value_error("x1 has too many points");
        const HomographyOptions o = options_from(threshold, confidence, min_iterations, max_iterations, seed, lo_refits);
        HomographyResult r;
        {
          nb::gil_scoped_release release;
          r = estimate_homography(x1.data(), x2.data(), int(x1.shape(0)), o);
        }
        return result_out(r);
      },
      nb::arg("x1"), nb::arg("x2"), nb::arg("threshold"), nb::arg("confidence"), nb::arg("min_iterations"),
      nb::arg("max_iterations"), nb::arg("seed"), nb::arg("lo_refits"),
      "Robust homography x2 ~ H x1 (pixels): LO-RANSAC, 4-point solver, MSAC on the transfer error.");
  m.def(
      "estimate_homography_batch",
      [](const std::vector<nb::tuple>& pairs, double threshold, double confidence, int min_iterations,
         int max_iterations, uint64_t seed, int lo_refits, int threads) {
        const HomographyOptions o = options_from(threshold, confidence, min_iterations, max_iterations, seed, lo_refits);
        std::vector<Points> keep;
        keep.reserve(2 * pairs.size());
        std::vector<HomographyInput> in;
        in.reserve(pairs.size());
        for (const auto& p : pairs) {
          if (p.size() != 2) throw nb::value_error("each pair must be (x1, x2)");
          keep.push_back(nb::cast<Points>(p[0]));
          keep.push_back(nb::cast<Points>(p[1]));
          const Points &a = keep[keep.size() - 2], &b = keep.back();
          if (a.shape(0) != b.shape(0)) throw nb::value_error("x1 and x2 must have the same number of points");
          if (a.shape(0) > size_t(2147483647)) throw nb::value_error("x1 has too many points");
          in.push_back(HomographyInput{a.data(), b.data(), int(a.shape(0))});
        }
        std::vector<HomographyResult> rs;
        {
          nb::gil_scoped_release release;
          rs = estimate_homography_batch(in, o, threads);
        }
        nb::list out;
        for (const auto& r : rs) out.append(result_out(r));
        return out;
      },
      nb::arg("pairs"), nb::arg("threshold"), nb::arg("confidence"), nb::arg("min_iterations"),
      nb::arg("max_iterations"), nb::arg("seed"), nb::arg("lo_refits"), nb::arg("threads") = 0,
      "estimate_homography over many (x1, x2) pairs on several threads (GIL released).");
}
