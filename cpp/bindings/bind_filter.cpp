// nefsac._core._NetworkScorer: the native NeFSAC network (backend of nefsac.filter.SampleFilter).
// Arrays are validated here (dtype, shape, C order, CPU) with ValueErrors naming the argument; the Python layer
// converts user input to float32 / int32 C-contiguous arrays before calling.
#include <cstring>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

#include <nanobind/ndarray.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>

#include "bindings.hpp"
#include "nefsac/filter/network.hpp"
#include "nefsac/estimators/network_ranker.hpp"  // parse_input_normalization
#include "nefsac/filter/prior.hpp"
#include "nefsac/parallel.hpp"

namespace {

using AnyArray = nb::ndarray<nb::ro>;
using OutArray = nb::ndarray<nb::numpy, float>;

std::string shape_str(const AnyArray& a) {
  std::string s = "(";
  for (size_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

// Checks dtype (float32 or int32), CPU, C-contiguity and the shape (-1 = any); returns the data pointer.
template <typename T>
const T* checked(const AnyArray& a, const char* name, std::initializer_list<long> shape) {
  if (!a.is_valid()) throw nb::value_error((std::string(name) + ": expected an array").c_str());
  const char* tname = std::is_same_v<T, float> ? "float32" : "int32";
  if (a.dtype() != nb::dtype<T>())
    throw nb::value_error((std::string(name) + ": expected dtype " + tname).c_str());
  if (a.device_type() != nb::device::cpu::value)
    throw nb::value_error((std::string(name) + ": expected a CPU array").c_str());
  bool ok = a.ndim() == shape.size();
  size_t i = 0;
  for (long s : shape) {
    if (!ok) break;
    if (s >= 0 && long(a.shape(i)) != s) ok = false;
    ++i;
  }
  if (!ok) {
    std::string want = "(";
    i = 0;
    for (long s : shape) want += (i++ ? ", " : "") + (s >= 0 ? std::to_string(s) : std::string("*"));
    want += shape.size() == 1 ? ",)" : ")";
    throw nb::value_error((std::string(name) + ": expected shape " + want + ", got " + shape_str(a)).c_str());
  }
  int64_t expect = 1;
  for (size_t d = a.ndim(); a.size() > 0 && d-- > 0;) {
    if (a.shape(d) != 1 && a.stride(d) != expect)
      throw nb::value_error((std::string(name) + ": expected a C-contiguous array").c_str());
    expect *= int64_t(a.shape(d));
  }
  return static_cast<const T*>(a.data());
}

std::vector<float> to_vec(const AnyArray& a, const char* name, std::initializer_list<long> shape) {
  const float* p = checked<float>(a, name, shape);
  return std::vector<float>(p, p + a.size());
}

OutArray make_out(float* data, std::initializer_list<size_t> shape) {
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<float*>(p); });
  return OutArray(data, shape, owner);
}

struct PyNetworkScorer {
  // Checked once here; shared with other bindings (the estimators' ranker factories, per-thread scorers) without
  // a copy per call.
  std::shared_ptr<const nefsac::NetworkWeights> weights;
  std::unique_ptr<nefsac::NetworkScorer> scorer;
  std::mutex mu;  // NetworkScorer owns scratch buffers: serialise concurrent calls from Python threads
  // threads > 1: scorers for the other threads (their own scratch), built on first use; each takes the points of
  // the latest set_points (kept in `points`) when its version is behind points_version.
  nefsac::NetworkPrecision precision = nefsac::NetworkPrecision::Float32;
  std::vector<std::unique_ptr<nefsac::NetworkScorer>> workers;
  std::vector<int64_t> worker_version;
  std::vector<float> points;
  int64_t points_version = 0;
  double cascade = 0.0;  // the model's recommended prior-cascade share (its metadata; 0: none)
  std::string normalization;  // the model's input convention (its metadata; empty: the problem's default)
};

// Samples per thread below which a call does not split (thread start-up ~20-50 us against ~0.2-2 us a sample).
constexpr size_t kMinSamplesPerThread = 256;

// Runs fn(scorer, begin, end) over [0, B) on up to `threads` threads (s.mu held by the caller): T contiguous
// ranges, range 0 with the main scorer and range t with worker scorer t - 1, through nefsac::parallel_for (an
// exception in any range is rethrown after the join; fewer threads when they cannot be started: a thread may
// then run several ranges, each with its own scorer). Every sample is scored alone, so the results do not depend
// on the split.
template <class Fn>
void split_batch(PyNetworkScorer& s, size_t B, int threads, bool cached, Fn fn) {
  const size_t T = std::max<size_t>(1, std::min<size_t>(size_t(std::max(threads, 1)), B / kMinSamplesPerThread));
  if (T <= 1) { fn(*s.scorer, size_t(0), B); return; }
  s.workers.reserve(T - 1);
  s.worker_version.reserve(T - 1);
  while (s.workers.size() < T - 1) {
    s.workers.push_back(std::make_unique<nefsac::NetworkScorer>(*s.weights, s.precision));
    s.worker_version.push_back(-1);
  }
  for (size_t t = 0; t + 1 < T; ++t) {
    if (cached && s.worker_version[t] != s.points_version) {
      s.worker_version[t] = -1;  // stays stale if set_points throws
      s.workers[t]->set_points(s.points.data(), int(s.points.size() / 4));
      s.worker_version[t] = s.points_version;
    }
  }
  nefsac::parallel_for(T, int(T), [&](size_t t) {
    fn(t == 0 ? *s.scorer : *s.workers[t - 1], B * t / T, B * (t + 1) / T);
  });
}

struct PyPriorNetwork {
  std::shared_ptr<const nefsac::PriorNetwork> net;  // shared with the estimators' ranker factories
};

}  // namespace

// For other binding files (declare it there): the weights of a nefsac._core._NetworkScorer instance, e.g.
// SampleFilter._native, to construct nefsac::NetworkScorer objects inside native estimators (one per thread).
// Throws nb::type_error if obj is not a _NetworkScorer. Call with the GIL held.
const std::shared_ptr<const nefsac::NetworkWeights>& nefsac_network_weights(nb::handle obj) {
  if (!nb::isinstance<PyNetworkScorer>(obj))
    throw nb::type_error("expected a nefsac._core._NetworkScorer (SampleFilter._native)");
  return nb::cast<PyNetworkScorer&>(obj).weights;
}
std::string nefsac_network_normalization(nb::handle obj) {
  nefsac_network_weights(obj);  // the type check
  return nb::cast<PyNetworkScorer&>(obj).normalization;
}
double nefsac_network_cascade(nb::handle obj) {
  nefsac_network_weights(obj);  // the type check
  return nb::cast<PyNetworkScorer&>(obj).cascade;
}

// The network of a nefsac._core._PriorNetwork (CorrespondencePrior._native), for the estimators. Throws
// nb::type_error if obj is not one. Call with the GIL held.
std::shared_ptr<const nefsac::PriorNetwork> nefsac_prior_network(nb::handle obj) {
  if (!nb::isinstance<PyPriorNetwork>(obj))
    throw nb::type_error("expected a nefsac._core._PriorNetwork (CorrespondencePrior._native)");
  return nb::cast<PyPriorNetwork&>(obj).net;
}

void bind_filter(nb::module_& m) {
  nb::class_<PyPriorNetwork>(m, "_PriorNetwork",
                             "Native correspondence prior (see nefsac/filter/prior.hpp). Not for direct use: "
                             "nefsac.prior.CorrespondencePrior wraps it.")
      .def(
          "__init__",
          [](PyPriorNetwork* self, int width, int blocks, const AnyArray& in_w, const AnyArray& in_b,
             const AnyArray& layer_w, const AnyArray& scale, const AnyArray& shift, const AnyArray& out_w,
             float out_b) {
            if (width < 1 || width > 1024 || blocks < 0 || blocks > 64)
              throw nb::value_error("width must be in [1, 1024] and blocks in [0, 64]");
            const long C = width, L = 2L * blocks;
            nefsac::PriorWeights w;
            w.width = width;
            w.blocks = blocks;
            w.in_w = to_vec(in_w, "in_w", {C, 4});
            w.in_b = to_vec(in_b, "in_b", {C});
            w.layer_w = to_vec(layer_w, "layer_w", {L, C, C});
            w.scale = to_vec(scale, "scale", {L, C});
            w.shift = to_vec(shift, "shift", {L, C});
            w.out_w = to_vec(out_w, "out_w", {C});
            w.out_b = out_b;
            try {
              auto net = std::make_shared<const nefsac::PriorNetwork>(std::move(w));
              new (self) PyPriorNetwork{std::move(net)};
            } catch (const std::invalid_argument& e) {
              throw nb::value_error(e.what());
            }
          },
          nb::arg("width"), nb::arg("blocks"), nb::arg("in_w"), nb::arg("in_b"), nb::arg("layer_w"),
          nb::arg("scale"), nb::arg("shift"), nb::arg("out_w"), nb::arg("out_b"))
      .def(
          "logits",
          [](PyPriorNetwork& s, const AnyArray& points) {
            const float* x = checked<float>(points, "points", {-1, 4});
            const size_t n = points.shape(0);
            if (n > size_t(1) << 28) throw nb::value_error("points: too many points");
            std::unique_ptr<float[]> out(new float[std::max<size_t>(n, 1)]);
            {
              nb::gil_scoped_release release;
              s.net->logits(x, int(n), out.get());
            }
            return make_out(out.release(), {n});
          },
          nb::arg("points"), "points: float32 (n, 4) correspondences in the model's input convention -> (n,) logits.");

  // nefsac.filter.normalize_points' arithmetic: the estimators' (nefsac::normalize_image_points).
  m.def(
      "_normalize_points",
      [](const nb::ndarray<const double, nb::shape<-1, 2>, nb::c_contig, nb::device::cpu>& x, const std::string& norm,
         const nb::ndarray<const double, nb::shape<3, 3>, nb::c_contig, nb::device::cpu>& K, int W, int H) {
        nefsac::InputNormalization nv;
        if (!nefsac::parse_input_normalization(norm.c_str(), &nv))
          throw nb::value_error("input_normalization must be 'camera' or 'image_unit'");
        const int n = int(x.shape(0));
        std::vector<double> xs(static_cast<size_t>(n)), ys(static_cast<size_t>(n));
        for (int i = 0; i < n; ++i) { xs[size_t(i)] = x(i, 0); ys[size_t(i)] = x(i, 1); }
        nefsac::Mat3 Km;
        for (int r = 0; r < 3; ++r)
          for (int c = 0; c < 3; ++c) Km(r, c) = K(r, c);
        double* out = new double[size_t(n) * 2 + 1];
        nb::capsule owner(out, [](void* p) noexcept { delete[] static_cast<double*>(p); });
        nefsac::normalize_image_points(nv, xs.data(), ys.data(), n, Km, W, H, out);
        size_t shape[2] = {size_t(n), 2};
        return nb::ndarray<nb::numpy, double>(out, 2, shape, owner);
      },
      nb::arg("x"), nb::arg("normalization"), nb::arg("K"), nb::arg("width"), nb::arg("height"),
      "Pixel points (n, 2) in a filter input convention ('camera': K; 'image_unit': width, height).");
  m.def("bfloat16_supported", &nefsac::NetworkScorer::bfloat16_supported,
        "True when the native network can run its bf16 (AMX) path on this machine.");
  nb::class_<PyNetworkScorer>(m, "_NetworkScorer",
                              "Native float32 NeFSAC network (see nefsac/filter/network.hpp). Not for direct use: "
                              "nefsac.filter.SampleFilter wraps it.")
      .def(
          "__init__",
          [](PyNetworkScorer* self, const AnyArray& aggr, const AnyArray& mlp1_w0, const AnyArray& mlp1_b0,
             const AnyArray& mlp1_w1, const AnyArray& mlp1_b1, const AnyArray& mlp2_w0, const AnyArray& mlp2_b0,
             const AnyArray& mlp2_w1, const AnyArray& mlp2_b1, const AnyArray& fin_w0, const AnyArray& fin_b0,
             const AnyArray& fin_w1, const AnyArray& fin_b1, int width1, int width2, int width_head,
             int sample_size, const std::string& precision, bool point_symmetric) {
            if (precision != "fp32" && precision != "bf16")
              throw nb::value_error(("precision must be 'fp32' or 'bf16', got '" + precision + "'").c_str());
            nefsac::NetworkWeights w;
            w.sample_size = sample_size;
            w.point_symmetric = point_symmetric;
            w.width1 = width1, w.width2 = width2, w.width_head = width_head;
            if (width1 < 1 || width2 < 1 || width_head < 1)
              throw nb::value_error("widths must be positive");
            const long w1 = width1, w2 = width2, wh = width_head;
            const std::vector<float> ag = to_vec(aggr, "aggr", {3});
            for (int i = 0; i < 3; ++i) w.aggr[i] = ag[i];
            w.mlp1_w0 = to_vec(mlp1_w0, "mlp1_w0", {w1, 4});
            w.mlp1_b0 = to_vec(mlp1_b0, "mlp1_b0", {w1});
            w.mlp1_w1 = to_vec(mlp1_w1, "mlp1_w1", {w1, w1});
            w.mlp1_b1 = to_vec(mlp1_b1, "mlp1_b1", {w1});
            w.mlp2_w0 = to_vec(mlp2_w0, "mlp2_w0", {w2, 2 * w1});
            w.mlp2_b0 = to_vec(mlp2_b0, "mlp2_b0", {w2});
            w.mlp2_w1 = to_vec(mlp2_w1, "mlp2_w1", {w2, w2});
            w.mlp2_b1 = to_vec(mlp2_b1, "mlp2_b1", {w2});
            w.fin_w0 = to_vec(fin_w0, "fin_w0", {wh, w2});
            w.fin_b0 = to_vec(fin_b0, "fin_b0", {wh});
            w.fin_w1 = to_vec(fin_w1, "fin_w1", {3, wh});
            w.fin_b1 = to_vec(fin_b1, "fin_b1", {3});
            new (self) PyNetworkScorer();
            try {
              self->precision =
                  precision == "bf16" ? nefsac::NetworkPrecision::BFloat16 : nefsac::NetworkPrecision::Float32;
              self->scorer = std::make_unique<nefsac::NetworkScorer>(w, self->precision);  // check -> ValueError
              self->weights = std::make_shared<const nefsac::NetworkWeights>(std::move(w));
            } catch (...) {
              self->~PyNetworkScorer();
              throw;
            }
          },
          nb::arg("aggr"), nb::arg("mlp1_w0"), nb::arg("mlp1_b0"), nb::arg("mlp1_w1"), nb::arg("mlp1_b1"),
          nb::arg("mlp2_w0"), nb::arg("mlp2_b0"), nb::arg("mlp2_w1"), nb::arg("mlp2_b1"), nb::arg("fin_w0"),
          nb::arg("fin_b0"), nb::arg("fin_w1"), nb::arg("fin_b1"), nb::arg("width1") = 32, nb::arg("width2") = 64,
          nb::arg("width_head") = 32, nb::arg("sample_size") = 5, nb::arg("precision") = "fp32",
          nb::arg("point_symmetric") = false,
          "Weights in torch layout (W is [out, in]), float32 C-contiguous. point_symmetric: mlp1's features summed "
          "over both image orders per correspondence, one pass (nefsac.filter docstring).")
      .def_prop_ro("sample_size", [](PyNetworkScorer& s) { return s.scorer->sample_size(); })
      .def_prop_ro("precision", [](PyNetworkScorer& s) {
        return s.scorer->precision() == nefsac::NetworkPrecision::BFloat16 ? "bf16" : "fp32";
      })
      .def_prop_ro("num_points", [](PyNetworkScorer& s) { return s.scorer->num_points(); })
      .def_prop_ro("point_symmetric", [](PyNetworkScorer& s) { return s.weights->point_symmetric; })
      .def_prop_rw(
          "cascade", [](PyNetworkScorer& s) { return s.cascade; },
          [](PyNetworkScorer& s, double c) {
            if (!(c >= 0.0 && c <= 1.0)) throw nb::value_error("cascade must be in [0, 1] (0: none recommended)");
            s.cascade = c;
          },
          "The model's recommended share for the estimators' prior cascade (options.filter_cascade=None); 0: none.")
      .def_prop_rw(
          "input_normalization", [](PyNetworkScorer& s) { return s.normalization; },
          [](PyNetworkScorer& s, const std::string& n) {
            nefsac::InputNormalization v;
            if (!nefsac::parse_input_normalization(n.c_str(), &v))
              throw nb::value_error("input_normalization must be 'camera' or 'image_unit'");
            s.normalization = n;
          },
          "The model's input convention for the estimators (its metadata's input_normalization; '': the problem's "
          "default, camera for E and image_unit for F).")
      .def(
          "score_samples",
          [](PyNetworkScorer& s, const AnyArray& samples, int threads) {
            const long mm = s.scorer->sample_size();
            const float* x = checked<float>(samples, "samples", {-1, mm, 4});
            const size_t B = samples.shape(0);
            if (B > size_t(1) << 30) throw nb::value_error("samples: batch too large");
            std::unique_ptr<float[]> ls(new float[std::max<size_t>(B, 1)]), br(new float[std::max<size_t>(B, 1) * 3]);
            {
              nb::gil_scoped_release release;
              std::lock_guard<std::mutex> lock(s.mu);
              split_batch(s, B, threads, false, [&](nefsac::NetworkScorer& sc, size_t b0, size_t b1) {
                sc.score_samples(x + b0 * size_t(mm) * 4, int(b1 - b0), ls.get() + b0, br.get() + 3 * b0);
              });
            }
            return std::make_pair(make_out(ls.release(), {B}), make_out(br.release(), {B, 3}));
          },
          nb::arg("samples"), nb::arg("threads") = 1,
          "samples: float32 (B, m, 4) -> (log_score (B,), branches (B, 3)); threads > 1 splits the batch "
          "(at least 256 samples a thread), with the same results.")
      .def(
          "set_points",
          [](PyNetworkScorer& s, const AnyArray& points) {
            const float* x = checked<float>(points, "points", {-1, 4});
            const size_t n = points.shape(0);
            if (n > size_t(1) << 28) throw nb::value_error("points: too many points");
            nb::gil_scoped_release release;
            std::lock_guard<std::mutex> lock(s.mu);
            s.scorer->set_points(x, int(n));
            s.points.assign(x, x + 4 * n);  // for the other threads' scorers, on their next use
            ++s.points_version;
          },
          nb::arg("points"), "points: float32 (n, 4) correspondences in the model's input convention (cached).")
      .def(
          "score_indices",
          [](PyNetworkScorer& s, const AnyArray& indices, int threads) {
            const long mm = s.scorer->sample_size();
            const int32_t* ix = checked<int32_t>(indices, "indices", {-1, mm});
            const size_t B = indices.shape(0);
            if (B > size_t(1) << 30) throw nb::value_error("indices: batch too large");
            std::unique_ptr<float[]> ls(new float[std::max<size_t>(B, 1)]), br(new float[std::max<size_t>(B, 1) * 3]);
            {
              nb::gil_scoped_release release;
              std::lock_guard<std::mutex> lock(s.mu);
              split_batch(s, B, threads, true, [&](nefsac::NetworkScorer& sc, size_t b0, size_t b1) {
                // std::out_of_range -> IndexError
                sc.score_indices(ix + b0 * size_t(mm), int(b1 - b0), ls.get() + b0, br.get() + 3 * b0);
              });
            }
            return std::make_pair(make_out(ls.release(), {B}), make_out(br.release(), {B, 3}));
          },
          nb::arg("indices"), nb::arg("threads") = 1,
          "indices: int32 (B, m) into the points of set_points -> (log_score (B,), branches (B, 3)); threads as "
          "in score_samples.");
}
