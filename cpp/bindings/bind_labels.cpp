// Bindings of the training-label generator (cpp/include/nefsac/training/labels.hpp). Argument checking with
// clear errors happens in python/nefsac/train/labels.py; the GIL is released around the native work.
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include <cstring>
#include <stdexcept>
#include <string>

#include "bindings.hpp"
#include "nefsac/training/labels.hpp"

using namespace nefsac;

namespace {
using Points = nb::ndarray<const double, nb::shape<-1, 2>, nb::c_contig, nb::device::cpu>;
using Mat3In = nb::ndarray<const double, nb::shape<3, 3>, nb::c_contig, nb::device::cpu>;
using Vec3In = nb::ndarray<const double, nb::shape<3>, nb::c_contig, nb::device::cpu>;
using Indices = nb::ndarray<const int32_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

Mat3 mat_in(const Mat3In& a) {
  Mat3 M;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) M(r, c) = a(r, c);
  return M;
}

template <class T>
nb::ndarray<nb::numpy, T> new_array(std::initializer_list<size_t> shape, T** data) {
  size_t count = 1;
  for (size_t s : shape) count *= s;
  T* p = new T[count > 0 ? count : 1];
  *data = p;
  nb::capsule owner(p, [](void* q) noexcept { delete[] static_cast<T*>(q); });
  return nb::ndarray<nb::numpy, T>(p, shape.size(), shape.begin(), owner);
}

LabelProblem parse_problem(const std::string& p) {
  if (p == "E") return LabelProblem::Essential;
  if (p == "F") return LabelProblem::Fundamental;
  throw nb::value_error(("problem must be 'E' or 'F', got '" + p + "'").c_str());
}

nb::dict label_impl(const Points& x1, const Points& x2, const Mat3In& K1, const Mat3In& K2, const Mat3In& R,
                    const Vec3In& t, LabelProblem problem, const int32_t* given, int64_t B, uint64_t seed,
                    int threads) {
  if (x1.shape(0) != x2.shape(0)) throw nb::value_error("x1 and x2 must have the same number of points");
  const int m = label_sample_size(problem);
  LabelPair pair;
  pair.x1 = x1.data();
  pair.x2 = x2.data();
  pair.n = int(x1.shape(0));
  pair.K1 = mat_in(K1);
  pair.K2 = mat_in(K2);
  pair.R = mat_in(R);
  pair.t = Vec3(t(0), t(1), t(2));
  if (pair.n < m) throw nb::value_error("fewer correspondences than the minimal sample size");

  int32_t* idx;
  auto a_idx = new_array<int32_t>({size_t(B), size_t(m)}, &idx);
  double *pe, *re, *te, *se, *de, *ph;
  int32_t* nsol;
  auto a_pe = new_array<double>({size_t(B)}, &pe);
  auto a_re = new_array<double>({size_t(B)}, &re);
  auto a_te = new_array<double>({size_t(B)}, &te);
  auto a_se = new_array<double>({size_t(B)}, &se);
  auto a_de = new_array<double>({size_t(B)}, &de);
  auto a_ph = new_array<double>({size_t(B)}, &ph);
  auto a_ns = new_array<int32_t>({size_t(B)}, &nsol);
  LabelOutput out{pe, re, te, se, de, ph, nsol};
  {
    nb::gil_scoped_release release;
    // std::invalid_argument from the native layer becomes ValueError (nanobind's exception translation).
    if (given) {
      std::memcpy(idx, given, sizeof(int32_t) * size_t(B) * size_t(m));
    } else {
      draw_minimal_samples(pair.n, m, B, seed, idx, threads);
    }
    label_minimal_samples(pair, problem, idx, B, out, threads);
  }
  nb::dict d;
  d["indices"] = a_idx;
  d["pose_error"] = a_pe;
  d["rot_error"] = a_re;
  d["trans_error"] = a_te;
  d["sampson"] = a_se;
  d["driving_error"] = a_de;
  d["photo_error"] = a_ph;
  d["num_solutions"] = a_ns;
  return d;
}
}  // namespace

void bind_labels(nb::module_& m) {
  m.def(
      "_label_random_samples",
      [](const Points& x1, const Points& x2, const Mat3In& K1, const Mat3In& K2, const Mat3In& R, const Vec3In& t,
         const std::string& problem, int64_t num_samples, uint64_t seed, int threads) {
        if (num_samples < 0) throw nb::value_error("num_samples must be >= 0");
        return label_impl(x1, x2, K1, K2, R, t, parse_problem(problem), nullptr, num_samples, seed, threads);
      },
      nb::arg("x1"), nb::arg("x2"), nb::arg("K1"), nb::arg("K2"), nb::arg("R"), nb::arg("t"), nb::arg("problem"),
      nb::arg("num_samples"), nb::arg("seed") = 0, nb::arg("threads") = 0,
      "Draw num_samples minimal samples (seeded; independent of the thread count) and label them. Returns a dict: "
      "indices (B, m) int32, pose_error, rot_error, trans_error, sampson, driving_error, photo_error (B,) float64 "
      "(degrees / pixels), num_solutions (B,) int32.");
  m.def(
      "_label_given_samples",
      [](const Points& x1, const Points& x2, const Mat3In& K1, const Mat3In& K2, const Mat3In& R, const Vec3In& t,
         const std::string& problem, const Indices& samples, int threads) {
        const LabelProblem p = parse_problem(problem);
        if (int(samples.shape(1)) != label_sample_size(p))
          throw nb::value_error("samples: wrong sample size for the problem (5 for E, 7 for F)");
        return label_impl(x1, x2, K1, K2, R, t, p, samples.data(), int64_t(samples.shape(0)), 0, threads);
      },
      nb::arg("x1"), nb::arg("x2"), nb::arg("K1"), nb::arg("K2"), nb::arg("R"), nb::arg("t"), nb::arg("problem"),
      nb::arg("samples"), nb::arg("threads") = 0, "Label the given minimal samples (B, m) int32; same outputs.");
  m.def(
      "_draw_minimal_samples",
      [](int n, int m_, int64_t B, uint64_t seed, int threads) {
        if (B < 0 || m_ < 1 || n < m_) throw nb::value_error("need n >= m >= 1 and B >= 0");
        int32_t* idx;
        auto a = new_array<int32_t>({size_t(B), size_t(m_)}, &idx);
        {
          nb::gil_scoped_release release;
          draw_minimal_samples(n, m_, B, seed, idx, threads);
        }
        return a;
      },
      nb::arg("n"), nb::arg("m"), nb::arg("num_samples"), nb::arg("seed") = 0, nb::arg("threads") = 0,
      "(B, m) int32 minimal samples of distinct indices in [0, n); deterministic in (seed, n, m, B).");
}
