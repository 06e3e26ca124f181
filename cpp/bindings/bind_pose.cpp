// Binding of the core's pose from an essential matrix (nefsac::pose_from_essential): the four decompositions of E,
// the one with the most points triangulated in front of both cameras kept. The Python API's pose from F
// (FundamentalResult.relative_pose) goes through it. Inputs are checked here, with ValueErrors naming the argument.
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "bindings.hpp"
#include "nefsac/geometry/epipolar.hpp"

using namespace nefsac;

namespace {
using Array = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;

// The argument as a C-contiguous float64 array (numpy's conversion of any real array-like), or a ValueError naming it.
Array as_real_array(const char* name, nb::handle h, const char* what) {
  const std::string expected = std::string(name) + " must be " + what;
  if (h.is_none()) throw nb::value_error((expected + ", got None").c_str());
  nb::object np = nb::module_::import_("numpy");
  nb::object a;
  try {
    a = np.attr("asarray")(h);
  } catch (const nb::python_error&) {
    throw nb::value_error((expected + " (not convertible to an array)").c_str());
  }
  nb::object dtype = a.attr("dtype");
  const std::string kind = nb::str(dtype.attr("kind")).c_str();
  if (kind != "f" && kind != "i" && kind != "u")
    throw nb::value_error((expected + ", got dtype " + nb::str(dtype).c_str()).c_str());
  a = np.attr("ascontiguousarray")(a, nb::arg("dtype") = "float64");
  return nb::cast<Array>(a);
}

std::string shape_str(const Array& a) {
  std::string s = "(";
  for (size_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

bool finite(const double* p, size_t n) {
  for (size_t i = 0; i < n; ++i)
    if (!std::isfinite(p[i])) return false;
  return true;
}

// (n, 2) points, or cv2's (n, 1, 2) layout; returns n.
size_t points_in(const char* name, const Array& a) {
  const bool ok = (a.ndim() == 2 && a.shape(1) == 2) || (a.ndim() == 3 && a.shape(1) == 1 && a.shape(2) == 2);
  if (!ok) throw nb::value_error((std::string(name) + " must have shape (n, 2), got " + shape_str(a)).c_str());
  const size_t n = a.shape(0);
  if (n == 0) throw nb::value_error((std::string(name) + " is empty: at least one correspondence is needed").c_str());
  if (n > size_t(2147483647)) throw nb::value_error((std::string(name) + " has too many points").c_str());
  if (!finite(a.data(), 2 * n)) throw nb::value_error((std::string(name) + " contains NaN or inf").c_str());
  return n;
}

template <class T>
nb::object array_out(const T* src, std::initializer_list<size_t> shape) {
  size_t count = 1;
  for (size_t s : shape) count *= s;
  T* data = new T[count];
  if (count) std::memcpy(data, src, count * sizeof(T));
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<T*>(p); });
  return nb::cast(nb::ndarray<nb::numpy, T>(data, shape.size(), shape.begin(), owner));
}
}  // namespace

void bind_pose(nb::module_& m) {
  m.def(
      "pose_from_essential",
      [](nb::handle E_in, nb::handle x1_in, nb::handle x2_in) {
        const Array E = as_real_array("E", E_in, "a real (3, 3) array");
        if (!(E.ndim() == 2 && E.shape(0) == 3 && E.shape(1) == 3))
          throw nb::value_error(("E must have shape (3, 3), got " + shape_str(E)).c_str());
        if (!finite(E.data(), 9)) throw nb::value_error("E contains NaN or inf");
        const Array x1 = as_real_array("x1", x1_in, "a real (n, 2) array of normalized coordinates");
        const Array x2 = as_real_array("x2", x2_in, "a real (n, 2) array of normalized coordinates");
        const size_t n = points_in("x1", x1);
        const size_t n2 = points_in("x2", x2);
        if (n != n2)
          throw nb::value_error(("x1 and x2 must have the same length, got " + std::to_string(n) + " and " +
                                 std::to_string(n2)).c_str());
        Mat3 Em;
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j) Em(i, j) = E.data()[3 * i + j];
        Pose pose;
        int count = 0;
        std::vector<uint8_t> front(n, 0);
        {
          nb::gil_scoped_release release;
          std::vector<Vec3> h1(n), h2(n);
          const double* p1 = x1.data();
          const double* p2 = x2.data();
          for (size_t i = 0; i < n; ++i) {
            h1[i] = Vec3(p1[2 * i], p1[2 * i + 1], 1.0);
            h2[i] = Vec3(p2[2 * i], p2[2 * i + 1], 1.0);
          }
          count = pose_from_essential(Em, h1.data(), h2.data(), int(n), &pose);
          if (count > 0) {
            for (size_t i = 0; i < n; ++i) {
              double l1, l2;
              front[i] = triangulate_depths(pose.R, pose.t, h1[i], h2[i], &l1, &l2) && l1 > 0.0 && l2 > 0.0;
            }
          } else {
            pose = Pose{};  // no decomposition (E far from rank 2) or no point in front: R = I, t = 0
          }
        }
        Eigen::Matrix<double, 3, 3, Eigen::RowMajor> R = pose.R;
        bool* mask = new bool[n];
        for (size_t i = 0; i < n; ++i) mask[i] = front[i] != 0;
        nb::capsule owner(mask, [](void* p) noexcept { delete[] static_cast<bool*>(p); });
        size_t shape[1] = {n};
        return nb::make_tuple(array_out(R.data(), {3, 3}), array_out(pose.t.data(), {3}), count,
                              nb::cast(nb::ndarray<nb::numpy, bool>(mask, 1, shape, owner)));
      },
      nb::arg("E").none(), nb::arg("x1").none(), nb::arg("x2").none(),
      nb::sig("def pose_from_essential(E: numpy.typing.ArrayLike, x1: numpy.typing.ArrayLike, "
              "x2: numpy.typing.ArrayLike) -> tuple[numpy.ndarray, numpy.ndarray, int, numpy.ndarray]"),
      "Relative pose from an essential matrix by the cheirality test, natively (no OpenCV).\n\n"
      "Decomposes E (x2^T E x1 = 0, E = [t]_x R) into its four (R, t) candidates and keeps the one with the\n"
      "most correspondences triangulated (midpoint method) in front of both cameras.\n\n"
      "Args:\n"
      "    E: (3, 3) essential matrix (any scale; projected onto the essential manifold by its SVD).\n"
      "    x1, x2: (n, 2) normalized camera coordinates (K^-1 applied, not pixels), n >= 1; cv2's (n, 1, 2)\n"
      "        layout is accepted.\n\n"
      "Returns:\n"
      "    (R, t, num_in_front, in_front): R (3, 3) and t (3,) with x2 = R x1 + t and |t| = 1; num_in_front\n"
      "    the number of points in front of both cameras under (R, t); in_front the (n,) bool mask of those\n"
      "    points. When no candidate puts any point in front (or E is degenerate), num_in_front is 0, R the\n"
      "    identity, t zero and the mask all False.\n\n"
      "Raises:\n"
      "    ValueError: a shape, dtype, length or non-finite value, naming the argument.\n\n"
      "Releases the GIL while it computes.");
}
