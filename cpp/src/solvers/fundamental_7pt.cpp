// Seven-point fundamental matrix (Hartley & Zisserman 11.1.2): 2-dimensional null space {F1, F2} of the 7x9
// constraint matrix, then the real roots of the cubic det(lambda F1 + mu F2) = 0, solved in closed form.
#include "nefsac/solvers/fundamental_7pt.hpp"

#include <algorithm>
#include <cmath>

#include "nullspace_detail.hpp"

namespace nefsac {
namespace {

inline double cubic_eval(const double* c, double x) { return ((c[3] * x + c[2]) * x + c[1]) * x + c[0]; }

// Real roots of c3 x^3 + c2 x^2 + c1 x + c0 with |c3| the largest end coefficient (c3 != 0).
int solve_cubic(const double* c, double* roots) {
  const double A = c[2] / c[3], B = c[1] / c[3], C = c[0] / c[3];
  // Depressed cubic t^3 + p t + q, x = t - A/3.
  const double A3 = A / 3.0;
  const double p = B - A * A3;
  const double q = 2.0 * A3 * A3 * A3 - A3 * B + C;
  const double disc = 0.25 * q * q + p * p * p / 27.0;
  int n;
  if (disc > 0.0) {
    const double sq = std::sqrt(disc);
    const double u = -std::cbrt(0.5 * q + (q >= 0.0 ? sq : -sq));  // no cancellation
    roots[0] = (u != 0.0 ? u - p / (3.0 * u) : 0.0) - A3;
    n = 1;
  } else {
    const double r = std::sqrt(std::max(0.0, -p / 3.0));
    double arg = r > 0.0 ? -0.5 * q / (r * r * r) : 0.0;
    arg = std::min(1.0, std::max(-1.0, arg));
    const double phi = std::acos(arg) / 3.0;
    const double two_pi_3 = 2.0943951023931954923;
    roots[0] = 2.0 * r * std::cos(phi) - A3;
    roots[1] = 2.0 * r * std::cos(phi - two_pi_3) - A3;
    roots[2] = 2.0 * r * std::cos(phi + two_pi_3) - A3;
    n = 3;
  }
  // Newton polish on the original cubic.
  for (int k = 0; k < n; ++k) {
    double x = roots[k];
    for (int it = 0; it < 3; ++it) {
      const double f = cubic_eval(c, x);
      const double df = (3.0 * c[3] * x + 2.0 * c[2]) * x + c[1];
      if (df == 0.0) break;
      const double xn = x - f / df;
      if (!std::isfinite(xn) || std::abs(cubic_eval(c, xn)) > std::abs(f)) break;
      x = xn;
    }
    roots[k] = x;
  }
  return n;
}

inline Mat3 adjugate(const Mat3& A) {
  Mat3 C;
  C(0, 0) = A(1, 1) * A(2, 2) - A(1, 2) * A(2, 1);
  C(0, 1) = A(0, 2) * A(2, 1) - A(0, 1) * A(2, 2);
  C(0, 2) = A(0, 1) * A(1, 2) - A(0, 2) * A(1, 1);
  C(1, 0) = A(1, 2) * A(2, 0) - A(1, 0) * A(2, 2);
  C(1, 1) = A(0, 0) * A(2, 2) - A(0, 2) * A(2, 0);
  C(1, 2) = A(0, 2) * A(1, 0) - A(0, 0) * A(1, 2);
  C(2, 0) = A(1, 0) * A(2, 1) - A(1, 1) * A(2, 0);
  C(2, 1) = A(0, 1) * A(2, 0) - A(0, 0) * A(2, 1);
  C(2, 2) = A(0, 0) * A(1, 1) - A(0, 1) * A(1, 0);
  return C;
}

}  // namespace

int solve_fundamental_7pt(const Vec3* x1, const Vec3* x2, std::vector<Mat3>* Fs) {
  Fs->clear();
  if (Fs->capacity() < 3) Fs->reserve(3);
  for (int i = 0; i < 7; ++i)
    if (!x1[i].allFinite() || !x2[i].allFinite()) return 0;

  double ns[2][9];
  if (!(detail::epipolar_null_space<7>(x1, x2, ns) > 1e-10)) return 0;  // rank < 7: degenerate sample
  Mat3 F1, F2;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      F1(i, j) = ns[0][3 * i + j];
      F2(i, j) = ns[1][3 * i + j];
    }

  // det(l F1 + m F2) = c0 l^3 + c1 l^2 m + c2 l m^2 + c3 m^3.
  const double c0 = F1.determinant();
  const double c1 = (adjugate(F1) * F2).trace();
  const double c2 = (adjugate(F2) * F1).trace();
  const double c3 = F2.determinant();
  const double cmax = std::max(std::max(std::abs(c0), std::abs(c1)), std::max(std::abs(c2), std::abs(c3)));
  if (!(cmax > 0.0) || !std::isfinite(cmax)) return 0;
  // Solve in the ratio whose leading coefficient is the larger end coefficient (no roots at infinity).
  const bool in_mu = std::abs(c3) >= std::abs(c0);  // F = F1 + a F2 (else F = a F1 + F2)
  double c[4];
  if (in_mu) {
    c[0] = c0; c[1] = c1; c[2] = c2; c[3] = c3;
  } else {
    c[0] = c3; c[1] = c2; c[2] = c1; c[3] = c0;
  }
  if (!(std::abs(c[3]) > 1e-14 * cmax)) return 0;  // det F1 = det F2 = 0: both null vectors singular
  double roots[3];
  const int n = solve_cubic(c, roots);
  for (int k = 0; k < n; ++k) {
    const double a = roots[k];
    if (!std::isfinite(a)) continue;
    Mat3 F = in_mu ? Mat3(F1 + a * F2) : Mat3(a * F1 + F2);
    const double nrm = F.norm();
    if (!(nrm > 0.0) || !std::isfinite(nrm)) continue;
    F /= nrm;
    Fs->push_back(F);
  }
  return int(Fs->size());
}

}  // namespace nefsac
