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

template <class E>
E parse_enum(const nb::dict& d, const char* key, std::initializer_list<std::pair<const char*, E>> values, E def) {
  if (!d.contains(key)) return def;
  std::string v;
  try {
    v = nb::cast<std::string>(d[key]);
  } catch (const nb::cast_error&) {  // not a str: a ValueError naming the option, not a bad_cast
    throw nb::value_error((std::string("options.") + key + ": expected a string").c_str());
  }
  for (auto& kv : values)
    if (v == kv.first) return kv.second;
  throw nb::value_error((std::string("options.") + key + ": unknown value '" + v + "'").c_str());
}

RansacOptions parse_options(const nb::dict& d) {
  RansacOptions o;
  static const char* known[] = {"threshold", "confidence", "min_iterations", "max_iterations", "seed", "sampler",
                                "score", "sprt", "local_optimization", "lo_iterations", "lo_sample_size",
                                "lo_irls_iterations", "lo_rounds", "lo_threshold_multiplier", "final_lo_rounds",
                                "final_lo_iterations", "final_refinement",
                                "refine_iterations", "refine_threshold_multiplier", "refine_noise_sigmas", "degensac", "prosac_growth_max_samples", "sprt_delta",
                                "sprt_epsilon", "sprt_time_model", "filter_batch", "filter_keep", "filter_mode", "filter_guided", "filter_costs", "filter_precision",
                                "filter_cascade"};
  for (auto item : d) {
    const std::string k = nb::cast<std::string>(item.first);
    bool ok = false;
    for (const char* kk : known) ok |= (k == kk);
    if (!ok) throw nb::value_error(("unknown option '" + k + "'").c_str());
  }
  // A value of the wrong type or out of the field's range is a ValueError naming the option (not
  // std::bad_cast, not a silent truncation of e.g. 2**40 into an int field).
  auto bad = [](const char* k, const char* what) {
    return nb::value_error((std::string("options.") + k + ": " + what).c_str());
  };
  auto get_d = [&](const char* k, double& v) {
    if (!d.contains(k)) return;
    try { v = nb::cast<double>(d[k]); } catch (const nb::cast_error&) { throw bad(k, "expected a number"); }
  };
  auto get_i = [&](const char* k, auto& v) {
    if (!d.contains(k)) return;
    using T = std::decay_t<decltype(v)>;
    int64_t x;
    try { x = nb::cast<int64_t>(d[k]); } catch (const nb::cast_error&) { throw bad(k, "expected an integer within int64"); }
    if (x < int64_t(std::numeric_limits<T>::min()) || x > int64_t(std::numeric_limits<T>::max()))
      throw bad(k, "out of range of the native field");
    v = T(x);
  };
  auto get_b = [&](const char* k, bool& v) {
    if (!d.contains(k)) return;
    try { v = nb::cast<bool>(d[k]); } catch (const nb::cast_error&) { throw bad(k, "expected a bool"); }
  };
  get_d("threshold", o.threshold);
  get_d("confidence", o.confidence);
  get_i("min_iterations", o.min_iterations);
  get_i("max_iterations", o.max_iterations);
  if (d.contains("seed")) {
    try { o.seed = nb::cast<uint64_t>(d["seed"]); } catch (const nb::cast_error&) { throw bad("seed", "expected an integer in [0, 2**64)"); }
  }
  o.sampler = parse_enum(d, "sampler", {{"uniform", SamplerKind::Uniform}, {"prosac", SamplerKind::Prosac}}, o.sampler);
  o.score = parse_enum(d, "score", {{"msac", ScoreKind::Msac}, {"magsac++", ScoreKind::MagsacPP}}, o.score);
  get_b("sprt", o.sprt);
  o.local_optimization = parse_enum(d, "local_optimization",
      {{"none", LocalOptKind::None}, {"lo", LocalOptKind::Lo}, {"lo+refine", LocalOptKind::LoRefine}}, o.local_optimization);
  get_i("lo_iterations", o.lo_iterations);
  get_i("lo_sample_size", o.lo_sample_size);
  get_i("lo_irls_iterations", o.lo_irls_iterations);
  get_i("lo_rounds", o.lo_rounds);
  get_i("final_lo_rounds", o.final_lo_rounds);
  get_i("final_lo_iterations", o.final_lo_iterations);
  get_d("lo_threshold_multiplier", o.lo_threshold_multiplier);
  get_b("final_refinement", o.final_refinement);
  get_i("refine_iterations", o.refine_iterations);
  get_d("refine_threshold_multiplier", o.refine_threshold_multiplier);
  get_d("refine_noise_sigmas", o.refine_noise_sigmas);
  get_b("degensac", o.degensac);
  get_i("prosac_growth_max_samples", o.prosac_growth_max_samples);
  get_d("sprt_delta", o.sprt_delta);
  get_d("sprt_epsilon", o.sprt_epsilon);
  get_d("sprt_time_model", o.sprt_time_model);
  get_i("filter_batch", o.filter_batch);
  get_i("filter_keep", o.filter_keep);
  get_b("filter_guided", o.filter_guided);
  o.filter_costs = parse_enum(d, "filter_costs", {{"counted", FilterCosts::Counted}, {"measured", FilterCosts::Measured}}, o.filter_costs);
  o.filter_mode = parse_enum(d, "filter_mode", {{"fixed", FilterMode::Fixed}, {"adaptive", FilterMode::Adaptive}}, o.filter_mode);
  o.filter_precision = parse_enum(d, "filter_precision", {{"auto", FilterPrecision::Auto}, {"fp32", FilterPrecision::Float32},
                                  {"bf16", FilterPrecision::BFloat16}}, o.filter_precision);
  get_d("filter_cascade", o.filter_cascade);
  const std::string err = o.check();
  if (!err.empty()) throw nb::value_error(("options." + err).c_str());
  return o;
}

// Options of a call: a _NativeOptions (parsed once, kept by the Python API's options cache: parsing the 29-key dict
// cost ~24 us a call) or the dict itself.
RansacOptions options_in(const nb::handle& o) {
  if (nb::isinstance<RansacOptions>(o)) return nb::cast<const RansacOptions&>(o);
  return parse_options(nb::cast<nb::dict>(o));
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
  const RansacOptions opt = options_in(options);
  auto ff = filter_factory_from(filter, sample_size, opt.filter_precision, prior, opt.filter_cascade);
  std::vector<Result> rs;
  {
    nb::gil_scoped_release release;
    rs = estimate_batch(ins, opt, threads, ff.get());
  }
  nb::list out;
  for (const auto& r : rs) out.append(result_out(r, sample_size == 5, ff.get()));
  return out;
}
}  // namespace

void bind_estimators(nb::module_& m) {
  nb::class_<RansacOptions>(m, "_NativeOptions", "Parsed, validated options (the Python API's cache holds these).")
      .def("__init__", [](RansacOptions* self, const nb::dict& d) { new (self) RansacOptions(parse_options(d)); },
           nb::arg("options"));
  m.def("estimate_essential",
        [](const Points& x1, const Points& x2, const Mat3In& K1, const Mat3In& K2, nb::object quality,
           const nb::object& options, nb::object filter, nb::object prior) {
          PairInput in = pair_in(x1, x2, quality);
          in.K1 = mat_in(K1);
          in.K2 = mat_in(K2);
          const RansacOptions opt = options_in(options);
          auto ff = filter_factory_from(filter, 5, opt.filter_precision, prior, opt.filter_cascade);
          Result r;
          {
            nb::gil_scoped_release release;
            r = estimate_essential(in, opt, ff.get());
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
          const RansacOptions opt = options_in(options);
          auto ff = filter_factory_from(filter, 7, opt.filter_precision, prior, opt.filter_cascade);
          Result r;
          {
            nb::gil_scoped_release release;
            r = estimate_fundamental(in, opt, ff.get());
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
