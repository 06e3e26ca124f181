// Binding of the robust homography (nefsac::estimate_homography and its batch): the GIL is released while it runs.
// The Python API (nefsac._api.estimate_homography) validates the inputs; the checks here guard the native call.
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <stdexcept>
#include <string>
#include <vector>

#include "bindings.hpp"
#include "options.hpp"
#include "nefsac/estimators/homography.hpp"

using namespace nefsac;

namespace {
using Points = nb::ndarray<const double, nb::shape<-1, 2>, nb::c_contig, nb::device::cpu>;
using VecIn = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

PairInput h_pair_in(const Points& a, const Points& b, const VecIn* q) {
  if (a.shape(0) != b.shape(0)) throw nb::value_error("x1 and x2 must have the same number of points");
  if (a.shape(0) > size_t(2147483647)) throw nb::value_error("x1 has too many points");
  PairInput in;
  in.x1 = a.data();
  in.x2 = b.data();
  in.n = int(a.shape(0));
  if (q) {
    if (size_t(q->shape(0)) != size_t(in.n)) throw nb::value_error("quality must have one value per correspondence");
    in.quality = q->data();
  }
  return in;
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
  const Stats& st = r.stats;
  nb::dict s;
  s["iterations"] = st.iterations;
  s["models_evaluated"] = st.models_evaluated;
  s["samples_rejected"] = st.samples_rejected;
  s["models_rejected"] = st.models_rejected;
  s["sprt_rejections"] = st.sprt_rejections;
  s["lo_runs"] = st.lo_runs;
  s["points_verified"] = st.points_verified;
  s["inlier_ratio"] = st.inlier_ratio;
  s["sampler"] = st.sampler_used ? "prosac" : "uniform";
  s["refine_threshold"] = st.refine_threshold;
  s["seconds_total"] = st.seconds_total;
  s["seconds_sampling"] = st.seconds_sampling;
  s["seconds_solver"] = st.seconds_solver;
  s["seconds_scoring"] = st.seconds_scoring;
  s["seconds_lo"] = st.seconds_lo;
  s["seconds_refine"] = st.seconds_refine;
  d["stats"] = s;
  return d;
}
}  // namespace

void bind_homography(nb::module_& m) {
  m.def(
      "estimate_homography",
      [](const Points& x1, const Points& x2, nb::object quality, const nb::object& options) {
        VecIn q;
        if (!quality.is_none()) q = nb::cast<VecIn>(quality);
        const PairInput in = h_pair_in(x1, x2, quality.is_none() ? nullptr : &q);
        const NativeOptions o = options_in(options);
        HomographyResult r;
        {
          nb::gil_scoped_release release;
          r = estimate_homography(in, o.ransac);
        }
        return result_out(r);
      },
      nb::arg("x1"), nb::arg("x2"), nb::arg("quality").none(), nb::arg("options"),
      "Robust homography x2 ~ H x1 (pixels): the USAC loop on the 4-point solver, the transfer error.");
  m.def(
      "estimate_homography_batch",
      [](const std::vector<nb::tuple>& pairs, const nb::object& options, int threads) {
        const NativeOptions o = options_in(options);
        std::vector<Points> keep;
        std::vector<VecIn> keep_q;
        keep.reserve(2 * pairs.size());
        keep_q.reserve(pairs.size());
        std::vector<PairInput> in;
        in.reserve(pairs.size());
        for (const auto& p : pairs) {
          if (p.size() != 2 && p.size() != 3) throw nb::value_error("each pair must be (x1, x2[, quality])");
          keep.push_back(nb::cast<Points>(p[0]));
          keep.push_back(nb::cast<Points>(p[1]));
          const VecIn* q = nullptr;
          if (p.size() == 3 && !p[2].is_none()) { keep_q.push_back(nb::cast<VecIn>(p[2])); q = &keep_q.back(); }
          in.push_back(h_pair_in(keep[keep.size() - 2], keep.back(), q));
        }
        std::vector<HomographyResult> rs;
        {
          nb::gil_scoped_release release;
          rs = estimate_homography_batch(in, o.ransac, threads);
        }
        nb::list out;
        for (const auto& r : rs) out.append(result_out(r));
        return out;
      },
      nb::arg("pairs"), nb::arg("options"), nb::arg("threads") = 0,
      "estimate_homography over many (x1, x2[, quality]) pairs on several threads (GIL released).");
}
