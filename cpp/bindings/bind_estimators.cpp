// Bindings of the estimators. Argument checking with clear errors happens in the Python layer
// (python/nefsac/_api.py); this layer re-checks shapes (nanobind) and releases the GIL around native work.
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <cstring>
#include <limits>
#include <type_traits>
#include <stdexcept>
#include <string>

#include "bindings.hpp"
#include "filter_factory.hpp"
#include "options.hpp"
#include "nefsac/estimators/estimators.hpp"

using namespace nefsac;

namespace {
using Points = nb::ndarray<const double, nb::shape<-1, 2>, nb::c_contig, nb::device::cpu>;
using Mat3In = nb::ndarray<const double, nb::shape<3, 3>, nb::c_contig, nb::device::cpu>;
using VecIn = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

template <class T>
nb::object array_out(const T* src, std::initializer_list<size_t> shape) {
  size_t count = 1;
  for (size_t s : shape) count *= s;
  T* data = new T[count];
  std::memcpy(data, src, count * sizeof(T));
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<T*>(p); });
  return nb::cast(nb::ndarray<nb::numpy, T>(data, shape.size(), shape.begin(), owner));
}
nb::object mat_out(const Mat3& M) {
  Eigen::Matrix<double, 3, 3, Eigen::RowMajor> r = M;
  return array_out(r.data(), {3, 3});
}

// The arithmetic the filter's scorers ran in ("none" without a filter).
const char* filter_precision_name(const RankerFactory* ff) {
  const auto* nf = dynamic_cast<const NetworkRankerFactory*>(ff);
  if (!nf) return ff ? "custom" : "none";
  return nf->precision() == NetworkPrecision::BFloat16 ? "bf16" : "fp32";
}

nb::dict result_out(const Result& r, bool essential, const RankerFactory* ff) {
  nb::dict out;
  out["success"] = r.success;
  out["reason"] = reason_name(r.reason);
  out["model"] = mat_out(r.model);
  out["F"] = mat_out(r.F);
  if (essential) {
    out["R"] = mat_out(r.pose.R);
    out["t"] = array_out(r.pose.t.data(), {3});
  }
  bool* mask = new bool[r.inliers.size()];
  for (size_t i = 0; i < r.inliers.size(); ++i) mask[i] = r.inliers[i] != 0;
  nb::capsule owner(mask, [](void* p) noexcept { delete[] static_cast<bool*>(p); });
  size_t shape[1] = {r.inliers.size()};
  out["inliers"] = nb::cast(nb::ndarray<nb::numpy, bool>(mask, 1, shape, owner));
  out["num_inliers"] = r.num_inliers;
  out["cost"] = r.cost;
  nb::dict s;
  const Stats& st = r.stats;
  s["iterations"] = st.iterations;
  s["models_evaluated"] = st.models_evaluated;
  s["samples_rejected"] = st.samples_rejected;
  s["models_rejected"] = st.models_rejected;
  s["sprt_rejections"] = st.sprt_rejections;
  s["lo_runs"] = st.lo_runs;
  s["degenerate_samples"] = st.degenerate_samples;
  s["samples_scored"] = st.samples_scored;
  s["samples_network"] = st.samples_evaluated;
  s["filter_batches"] = st.filter_batches;
  s["filter_guided_batches"] = st.filter_guided_batches;
  s["samples_filtered"] = st.samples_filtered;
  s["filter_hits"] = st.filter_hits;
  s["points_verified"] = st.points_verified;
  s["inlier_ratio"] = st.inlier_ratio;
  s["sampler"] = st.sampler_used ? "prosac" : "uniform";
  s["seconds_total"] = st.seconds_total;
  s["seconds_sampling"] = st.seconds_sampling;
  s["seconds_solver"] = st.seconds_solver;
  s["seconds_scoring"] = st.seconds_scoring;
  s["seconds_lo"] = st.seconds_lo;
  s["seconds_refine"] = st.seconds_refine;
  s["refine_threshold"] = st.refine_threshold;
  s["seconds_filter"] = st.seconds_filter;
  s["filter_precision"] = filter_precision_name(ff);
  out["stats"] = s;
  return out;
}

Mat3 mat_in(const Mat3In& a) {
  Mat3 M;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) M(i, j) = a(i, j);
  return M;
}

PairInput pair_in(const Points& x1, const Points& x2, const nb::object& quality) {
  if (x1.shape(0) != x2.shape(0)) throw nb::value_error("x1 and x2 must have the same number of points");
  PairInput in;
  in.x1 = x1.data();
  in.x2 = x2.data();
  in.n = int(x1.shape(0));
  if (!quality.is_none()) {
    VecIn q = nb::cast<VecIn>(quality);
    if (size_t(q.shape(0)) != size_t(in.n)) throw nb::value_error("quality must have one value per correspondence");
    in.quality = q.data();
  }
  return in;
}

// Runs a batch with the GIL released and converts the results (shared by the E and F batch bindings).
template <class Fn>
nb::list run_batch_out(const std::vector<PairInput>& ins, const nb::object& options, int threads, const nb::object& filter,
                       const nb::object& prior, int sample_size, Fn&& estimate_batch) {
  const NativeOptions opt = options_in(options);
  auto ff = filter_factory_from(filter, sample_size, opt.filter, prior);
  std::vector<Result> rs;
  {
    nb::gil_scoped_release release;
    rs = estimate_batch(ins, opt.ransac, threads, ff.get());
  }
  nb::list out;
  for (const auto& r : rs) out.append(result_out(r, sample_size == 5, ff.get()));
  return out;
}
}  // namespace

void bind_estimators(nb::module_& m) {
  bind_options(m);
  m.def("estimate_essential",
        [](const Points& x1, const Points& x2, const Mat3In& K1, const Mat3In& K2, nb::object quality,
           const nb::object& options, nb::object filter, nb::object prior) {
          PairInput in = pair_in(x1, x2, quality);
          in.K1 = mat_in(K1);
          in.K2 = mat_in(K2);
          const NativeOptions opt = options_in(options);
          auto ff = filter_factory_from(filter, 5, opt.filter, prior);
          Result r;
          {
            nb::gil_scoped_release release;
            r = estimate_essential(in, opt.ransac, ff.get());
          }
          return result_out(r, true, ff.get());
        },
        nb::arg("x1"), nb::arg("x2"), nb::arg("K1"), nb::arg("K2"), nb::arg("quality").none(), nb::arg("options"),
        nb::arg("filter").none() = nb::none(), nb::arg("prior").none() = nb::none());
  m.def("estimate_fundamental",
        [](const Points& x1, const Points& x2, nb::object quality, const nb::object& options, int w1, int h1, int w2,
           int h2, nb::object filter, nb::object prior) {
          PairInput in = pair_in(x1, x2, quality);
          in.width1 = w1; in.height1 = h1; in.width2 = w2; in.height2 = h2;
          const NativeOptions opt = options_in(options);
          auto ff = filter_factory_from(filter, 7, opt.filter, prior);
          Result r;
          {
            nb::gil_scoped_release release;
            r = estimate_fundamental(in, opt.ransac, ff.get());
          }
          return result_out(r, false, ff.get());
        },
        nb::arg("x1"), nb::arg("x2"), nb::arg("quality").none(), nb::arg("options"), nb::arg("width1") = 0,
        nb::arg("height1") = 0, nb::arg("width2") = 0, nb::arg("height2") = 0, nb::arg("filter").none() = nb::none(),
        nb::arg("prior").none() = nb::none());
  m.def("estimate_essential_batch",
        [](const std::vector<nb::tuple>& pairs, const nb::object& options, int threads, nb::object filter,
           nb::object prior) {
          std::vector<PairInput> ins;
          ins.reserve(pairs.size());
          for (const auto& p : pairs) {
            if (p.size() != 5) throw nb::value_error("each pair must be (x1, x2, K1, K2, quality)");
            PairInput in = pair_in(nb::cast<Points>(p[0]), nb::cast<Points>(p[1]), p[4]);
            in.K1 = mat_in(nb::cast<Mat3In>(p[2]));
            in.K2 = mat_in(nb::cast<Mat3In>(p[3]));
            ins.push_back(in);
          }
          return run_batch_out(ins, options, threads, filter, prior, 5, estimate_essential_batch);
        },
        nb::arg("pairs"), nb::arg("options"), nb::arg("threads") = 0, nb::arg("filter").none() = nb::none(),
        nb::arg("prior").none() = nb::none());
  m.def("estimate_fundamental_batch",
        [](const std::vector<nb::tuple>& pairs, const nb::object& options, int threads, nb::object filter,
           nb::object prior) {
          std::vector<PairInput> ins;
          ins.reserve(pairs.size());
          for (const auto& p : pairs) {
            if (p.size() != 7) throw nb::value_error("each pair must be (x1, x2, quality, w1, h1, w2, h2)");
            PairInput in = pair_in(nb::cast<Points>(p[0]), nb::cast<Points>(p[1]), p[2]);
            in.width1 = nb::cast<int>(p[3]); in.height1 = nb::cast<int>(p[4]);
            in.width2 = nb::cast<int>(p[5]); in.height2 = nb::cast<int>(p[6]);
            ins.push_back(in);
          }
          return run_batch_out(ins, options, threads, filter, prior, 7, estimate_fundamental_batch);
        },
        nb::arg("pairs"), nb::arg("options"), nb::arg("threads") = 0, nb::arg("filter").none() = nb::none(),
        nb::arg("prior").none() = nb::none());
}
