// Five-point relative pose (Nister 2004): null space of the 5x9 epipolar constraints, the ten cubic
// constraints det(E) = 0 and 2 E E^T E - tr(E E^T) E = 0, Gauss-Jordan elimination of the 10x20 coefficient
// matrix, the 3x3 polynomial matrix B(z) whose determinant is a degree-10 polynomial, real roots by Sturm
// sequences (isolation by bisection, then safeguarded Newton), and back substitution of x, y from B(z).
// Robustness: the elimination is redone in long double when it amplifies errors (ill-conditioned 10x10 block,
// ~10% of random samples), and every root is polished by Gauss-Newton on the ten original cubics; roots that do
// not polish into a solution are dropped (no garbage E). Everything lives on the stack; the only allocation is
// the caller's vector (reserved once).
#include "nefsac/solvers/essential_5pt.hpp"

#include <algorithm>
#include <cmath>

#include "nullspace_detail.hpp"

namespace nefsac {
namespace {

// Cubic monomials in Nister's order:
// x^3 y^3 x^2y xy^2 x^2z x^2 y^2z y^2 xyz xy | xz^2 xz x yz^2 yz y z^3 z^2 z 1
// Linear polynomials: coefficients of (x, y, z, 1). Quadratics: xx xy xz x yy yz y zz z 1.
constexpr int kCubicOf[10][4] = {
    {0, 2, 4, 5},      // xx * (x, y, z, 1)
    {2, 3, 8, 9},      // xy
    {4, 8, 10, 11},    // xz
    {5, 9, 11, 12},    // x
    {3, 1, 6, 7},      // yy
    {8, 6, 13, 14},    // yz
    {9, 7, 14, 15},    // y
    {10, 13, 16, 17},  // zz
    {11, 14, 17, 18},  // z
    {12, 15, 18, 19},  // 1
};

struct Lin { double c[4]; };
struct Quad { double c[10]; };

inline Quad mul(const Lin& a, const Lin& b) {
  Quad q;
  q.c[0] = a.c[0] * b.c[0];
  q.c[1] = a.c[0] * b.c[1] + a.c[1] * b.c[0];
  q.c[2] = a.c[0] * b.c[2] + a.c[2] * b.c[0];
  q.c[3] = a.c[0] * b.c[3] + a.c[3] * b.c[0];
  q.c[4] = a.c[1] * b.c[1];
  q.c[5] = a.c[1] * b.c[2] + a.c[2] * b.c[1];
  q.c[6] = a.c[1] * b.c[3] + a.c[3] * b.c[1];
  q.c[7] = a.c[2] * b.c[2];
  q.c[8] = a.c[2] * b.c[3] + a.c[3] * b.c[2];
  q.c[9] = a.c[3] * b.c[3];
  return q;
}
inline Quad operator+(const Quad& a, const Quad& b) {
  Quad q;
  for (int i = 0; i < 10; ++i) q.c[i] = a.c[i] + b.c[i];
  return q;
}
inline Quad operator-(const Quad& a, const Quad& b) {
  Quad q;
  for (int i = 0; i < 10; ++i) q.c[i] = a.c[i] - b.c[i];
  return q;
}
// out += q * l (cubic, Nister's monomial order)
inline void mul_add(const Quad& q, const Lin& l, double* out) {
  for (int i = 0; i < 10; ++i)
    for (int j = 0; j < 4; ++j) out[kCubicOf[i][j]] += q.c[i] * l.c[j];
}

// p (degree da) * q (degree db) -> r (degree da + db), coefficients by increasing power.
template <typename T>
inline void pmul(const T* p, int da, const T* q, int db, T* r) {
  for (int i = 0; i <= da + db; ++i) r[i] = 0.0;
  for (int i = 0; i <= da; ++i)
    for (int j = 0; j <= db; ++j) r[i + j] += p[i] * q[j];
}


// ---- Real roots of a polynomial (degree <= 10) by Sturm sequences ----------------------------------------
constexpr int kMaxDeg = 10;

struct Sturm {
  double s[kMaxDeg + 1][kMaxDeg + 1];
  int deg[kMaxDeg + 1];
  int m = 0;
  // The chain transposed and zero padded (t[d][k]: coefficient of z^d in s_k) so that all of its polynomials
  // are evaluated together, in SIMD lanes, by one Horner loop.
  alignas(64) double t[kMaxDeg + 1][16];

  int top = 0;  // the degree of s_0

  void transpose() {
    for (int d = 0; d <= kMaxDeg; ++d)
      for (int k = 0; k < 16; ++k) t[d][k] = 0.0;
    for (int k = 0; k < m && k <= kMaxDeg; ++k)
      for (int d = 0; d <= deg[k] && d <= kMaxDeg; ++d) t[d][k] = s[k][d];
    top = std::min(std::max(deg[0], 0), kMaxDeg);
  }

  int changes(double x) const {
    alignas(64) double v[16];
    for (int k = 0; k < 16; ++k) v[k] = t[top][k];
    for (int d = top - 1; d >= 0; --d)
      for (int k = 0; k < 16; ++k) v[k] = v[k] * x + t[d][k];
    int c = 0;
    double prev = 0.0;
    for (int k = 0; k < m; ++k) {
      const double val = v[k];
      if (val != 0.0) {
        if ((prev < 0.0 && val > 0.0) || (prev > 0.0 && val < 0.0)) ++c;
        prev = val;
      }
    }
    return c;
  }
};

inline double horner(const double* p, int n, double x) {
  double v = p[n];
  for (int d = n - 1; d >= 0; --d) v = v * x + p[d];
  return v;
}

// Root of p in (a, b) where p changes sign (fa = p(a)): Newton steps safeguarded by bisection (a step that
// leaves the bracket or does not at least halve the previous step is replaced by a bisection).
double refine_root(const double* p, int n, double a, double b, double fa) {
  double x = 0.5 * (a + b);
  double dx = b - a, dxold = dx;
  for (int it = 0; it < 200; ++it) {
    const double ax = std::abs(x);
    double f = p[n], df = 0.0, bound = std::abs(p[n]);
    for (int d = n - 1; d >= 0; --d) {
      df = df * x + f;
      f = f * x + p[d];
      bound = bound * ax + std::abs(p[d]);
    }
    if (std::abs(f) <= 4e-16 * bound) return x;  // at the rounding level of the evaluation
    if ((f < 0.0) == (fa < 0.0)) {
      a = x;
      fa = f;
    } else {
      b = x;
    }
    const double xn = x - f / df;
    if (!(xn > a && xn < b) || std::abs(2.0 * f) > std::abs(dxold * df)) {
      if (std::abs(xn - x) <= 1e-14 * ax) return x;  // converged; the step only left the bracket by rounding
      dxold = dx;
      dx = 0.5 * (b - a);
      x = a + dx;
    } else {
      dxold = dx;
      dx = xn - x;
      x = xn;
    }
    if (std::abs(dx) <= 1e-15 * std::abs(x) || b - a <= 1e-15 * std::abs(x) || std::abs(dx) < 1e-300) break;
  }
  return x;
}

// Real roots (each once) of sum_i p[i] z^i, degree n <= 10. Returns their number.
int real_roots(const double* p_in, int n, double* roots) {
  double maxc = 0.0;
  for (int i = 0; i <= n; ++i) maxc = std::max(maxc, std::abs(p_in[i]));
  if (!(maxc > 0.0) || !std::isfinite(maxc)) return 0;
  while (n > 0 && std::abs(p_in[n]) <= 1e-14 * maxc) --n;
  if (n <= 0) return 0;
  Sturm st;
  const double inv = 1.0 / maxc;
  for (int i = 0; i <= n; ++i) st.s[0][i] = p_in[i] * inv;
  st.deg[0] = n;
  {
    double dmax = 0.0;
    for (int i = 1; i <= n; ++i) dmax = std::max(dmax, std::abs(i * st.s[0][i]));
    for (int i = 1; i <= n; ++i) st.s[1][i - 1] = i * st.s[0][i] / dmax;
    st.deg[1] = n - 1;
  }
  st.m = 2;
  while (st.deg[st.m - 1] > 0 && st.m <= kMaxDeg) {
    const double* num = st.s[st.m - 2];
    const double* den = st.s[st.m - 1];
    const int dn = st.deg[st.m - 2], dd = st.deg[st.m - 1];
    double r[kMaxDeg + 1];
    double rscale = 0.0;
    for (int i = 0; i <= dn; ++i) {
      r[i] = num[i];
      rscale = std::max(rscale, std::abs(num[i]));
    }
    const double ilead = 1.0 / den[dd];
    for (int k = dn - dd; k >= 0; --k) {
      const double q = r[k + dd] * ilead;
      for (int j = 0; j <= dd; ++j) r[k + j] -= q * den[j];
      rscale = std::max(rscale, std::abs(q));
    }
    int rd = dd - 1;
    double rmax = 0.0;
    for (int i = 0; i <= rd; ++i) rmax = std::max(rmax, std::abs(r[i]));
    if (!(rmax > 1e-14 * rscale)) break;  // (numerically) exact division: the chain ends with a gcd
    while (rd > 0 && std::abs(r[rd]) <= 1e-14 * rmax) --rd;
    double* out = st.s[st.m];
    const double rinv = -1.0 / rmax;
    for (int i = 0; i <= rd; ++i) out[i] = r[i] * rinv;
    st.deg[st.m] = rd;
    ++st.m;
  }

  st.transpose();

  // Cauchy bound on the magnitude of the roots.
  const double* p = st.s[0];
  double bound = 0.0;
  for (int i = 0; i < n; ++i) bound = std::max(bound, std::abs(p[i] / p[n]));
  bound = 1.0 + bound;
  if (!std::isfinite(bound)) return 0;

  struct Iv { double a, b; int ca, cb, depth; };
  Iv stack[128];
  int top = 0;
  stack[top++] = {-bound, bound, st.changes(-bound), st.changes(bound), 0};
  int nr = 0;
  while (top > 0 && nr < n) {
    const Iv iv = stack[--top];
    const int cnt = iv.ca - iv.cb;
    if (cnt <= 0) continue;
    if (cnt == 1) {
      const double fa = horner(p, n, iv.a), fb = horner(p, n, iv.b);
      if ((fa < 0.0 && fb > 0.0) || (fa > 0.0 && fb < 0.0)) {
        roots[nr++] = refine_root(p, n, iv.a, iv.b, fa);
        continue;
      }
      if (fb == 0.0) {
        roots[nr++] = iv.b;
        continue;
      }
    }
    const double mid = 0.5 * (iv.a + iv.b);
    if (iv.depth >= 60 || !(mid > iv.a && mid < iv.b) || top + 2 > 128) {
      roots[nr++] = mid;  // cluster of roots (or numerically ambiguous bracket): one representative
      continue;
    }
    const int cm = st.changes(mid);
    stack[top++] = {mid, iv.b, cm, iv.cb, iv.depth + 1};
    stack[top++] = {iv.a, mid, iv.ca, cm, iv.depth + 1};
  }
  return nr;
}


// Gauss-Newton polish of (x, y, z) on the ten cubic constraints M0 * m(x, y, z) = 0: the univariate
// reduction loses digits when solutions cluster, the original system is better conditioned. Usually a single
// step (the polynomial roots are close already). M0T is M0 transposed, rows padded to 16 lanes with zeros.
// Returns the squared residual at the last evaluated point.
double polish(const double (&M0T)[20][16], double* v) {
  double r2 = 0.0;
  for (int it = 0; it < 6; ++it) {
    const double x = v[0], y = v[1], z = v[2];
    const double xx = x * x, yy = y * y, zz = z * z, xy = x * y, xz = x * z, yz = y * z;
    const double m[20] = {xx * x, yy * y, xx * y, x * yy, xx * z, xx, yy * z, yy, xy * z, xy,
                          x * zz, xz, x, y * zz, yz, y, zz * z, zz, z, 1.0};
    using V16 = Eigen::Matrix<double, 16, 1>;
    const Eigen::Map<const Eigen::Matrix<double, 16, 20>, Eigen::Aligned64> A(&M0T[0][0]);
    V16 f = V16::Zero(), jx = V16::Zero(), jy = V16::Zero(), jz = V16::Zero();
    for (int c = 0; c < 20; ++c) f.noalias() += A.col(c) * m[c];
    // Derivatives of the monomials (only the non-zero ones).
    jx.noalias() += 3 * xx * A.col(0) + 2 * xy * A.col(2) + yy * A.col(3) + 2 * xz * A.col(4) + 2 * x * A.col(5);
    jx.noalias() += yz * A.col(8) + y * A.col(9) + zz * A.col(10) + z * A.col(11) + A.col(12);
    jy.noalias() += 3 * yy * A.col(1) + xx * A.col(2) + 2 * xy * A.col(3) + 2 * yz * A.col(6) + 2 * y * A.col(7);
    jy.noalias() += xz * A.col(8) + x * A.col(9) + zz * A.col(13) + z * A.col(14) + A.col(15);
    jz.noalias() += xx * A.col(4) + yy * A.col(6) + xy * A.col(8) + 2 * xz * A.col(10) + x * A.col(11);
    jz.noalias() += 2 * yz * A.col(13) + y * A.col(14) + 3 * zz * A.col(16) + 2 * z * A.col(17) + A.col(18);
    double a = 0, b = 0, c = 0, d = 0, e = 0, g = 0, g0 = 0, g1 = 0, g2 = 0;
    r2 = 0.0;
    for (int k = 0; k < 10; ++k) {  // lanes 10..15 are zero padding
      r2 += f[k] * f[k];
      a += jx[k] * jx[k]; b += jx[k] * jy[k]; c += jx[k] * jz[k];
      d += jy[k] * jy[k]; e += jy[k] * jz[k]; g += jz[k] * jz[k];
      g0 += jx[k] * f[k]; g1 += jy[k] * f[k]; g2 += jz[k] * f[k];
    }
    if (r2 == 0.0) break;
    // 3x3 normal equations by the adjugate (symmetric).
    const double A0 = d * g - e * e, A1 = c * e - b * g, A2 = b * e - c * d;
    const double det = a * A0 + b * A1 + c * A2;
    if (!(std::abs(det) > 0.0)) break;
    const double B1 = a * g - c * c, B2 = b * c - a * e, C2 = a * d - b * b;
    const double inv = 1.0 / det;
    const double d0 = (A0 * g0 + A1 * g1 + A2 * g2) * inv;
    const double d1 = (A1 * g0 + B1 * g1 + B2 * g2) * inv;
    const double d2 = (A2 * g0 + B2 * g1 + C2 * g2) * inv;
    const double step = std::abs(d0) + std::abs(d1) + std::abs(d2);
    const double size = 1.0 + std::abs(x) + std::abs(y) + std::abs(z);
    if (!(step < 0.05 * size)) break;  // not a local correction (or non-finite): keep the root as it is
    v[0] = x - d0;
    v[1] = y - d1;
    v[2] = z - d2;
    // Quadratic convergence: after a step of 1e-8 the error is far below the rounding level; r2 is then
    // that of the point before the step (an upper bound for the acceptance test of the caller).
    if (step < 1e-8 * size) break;
  }
  return r2;
}

// Gauss-Jordan elimination of the 10x20 matrix on its first 10 columns (partial pivoting; only the rows
// 4..9, e..j in Nister's notation, are fully reduced: they are all B(z) needs), then B(z) and det B(z).
// T = double or long double. growth: the largest entry of the reduced rows (a conditioning indicator).
template <typename T>
bool eliminate(const double (&M0)[10][20], double (&Bout)[3][3][5], double (&poly_out)[11], double* growth) {
  // Gaussian elimination with partial pivoting on the first 10 columns, then back substitution of the
  // rows 4..9 (e..j in Nister's notation), which are all that B(z) needs.
  double scale = 0.0;
  for (auto& row : M0)
    for (double c : row) scale = std::max(scale, std::abs(c));
  if (!(scale > 0.0)) return false;
  const T tiny = T(1e-13 * scale);
  T M[10][20];
  for (int r = 0; r < 10; ++r)
    for (int c = 0; c < 20; ++c) M[r][c] = M0[r][c];
  for (int c = 0; c < 10; ++c) {
    int p = c;
    T best = std::abs(M[c][c]);
    for (int r = c + 1; r < 10; ++r)
      if (std::abs(M[r][c]) > best) {
        best = std::abs(M[r][c]);
        p = r;
      }
    if (!(best > tiny)) return false;
    if (p != c)
      for (int k = c; k < 20; ++k) std::swap(M[p][k], M[c][k]);
    const T inv = T(1) / M[c][c];
    for (int k = c + 1; k < 20; ++k) M[c][k] *= inv;
    M[c][c] = 1.0;
    for (int r = c + 1; r < 10; ++r) {
      const T f = M[r][c];
      if (f == 0.0) continue;
      for (int k = c + 1; k < 20; ++k) M[r][k] -= f * M[c][k];
      M[r][c] = 0.0;
    }
  }
  for (int c = 9; c >= 5; --c)
    for (int r = 4; r < c; ++r) {
      const T f = M[r][c];
      if (f == 0.0) continue;
      for (int k = 10; k < 20; ++k) M[r][k] -= f * M[c][k];
      M[r][c] = 0.0;
    }

  // B(z): rows <k> = <e> - z<f>, <l> = <g> - z<h>, <m> = <i> - z<j>; columns x (cubic), y (cubic), 1 (quartic).
  *growth = 0.0;
  for (int r = 4; r < 10; ++r)
    for (int c = 10; c < 20; ++c) *growth = std::max(*growth, double(std::abs(M[r][c])));
  T B[3][3][5];
  for (int r = 0; r < 3; ++r) {
    const T* a = M[4 + 2 * r];
    const T* b = M[5 + 2 * r];
    // x coefficient: a10 z^2 + a11 z + a12 - z (b10 z^2 + b11 z + b12)
    B[r][0][0] = a[12];
    B[r][0][1] = a[11] - b[12];
    B[r][0][2] = a[10] - b[11];
    B[r][0][3] = -b[10];
    B[r][0][4] = 0.0;
    B[r][1][0] = a[15];
    B[r][1][1] = a[14] - b[15];
    B[r][1][2] = a[13] - b[14];
    B[r][1][3] = -b[13];
    B[r][1][4] = 0.0;
    B[r][2][0] = a[19];
    B[r][2][1] = a[18] - b[19];
    B[r][2][2] = a[17] - b[18];
    B[r][2][3] = a[16] - b[17];
    B[r][2][4] = -b[16];
  }
  // det B = B00 (B11 B22 - B12 B21) - B01 (B10 B22 - B12 B20) + B02 (B10 B21 - B11 B20)
  T poly[11];
  {
    T t1[8], t2[8], m0[8], m1[8], m2[8], r[11];
    pmul(B[1][1], 3, B[2][2], 4, t1);
    pmul(B[1][2], 4, B[2][1], 3, t2);
    for (int i = 0; i < 8; ++i) m0[i] = t1[i] - t2[i];
    pmul(B[1][0], 3, B[2][2], 4, t1);
    pmul(B[1][2], 4, B[2][0], 3, t2);
    for (int i = 0; i < 8; ++i) m1[i] = t1[i] - t2[i];
    pmul(B[1][0], 3, B[2][1], 3, t1);
    pmul(B[1][1], 3, B[2][0], 3, t2);
    for (int i = 0; i < 7; ++i) m2[i] = t1[i] - t2[i];
    pmul(B[0][0], 3, m0, 7, poly);
    pmul(B[0][1], 3, m1, 7, r);
    for (int i = 0; i < 11; ++i) poly[i] -= r[i];
    pmul(B[0][2], 4, m2, 6, r);
    for (int i = 0; i < 11; ++i) poly[i] += r[i];
  }
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c)
      for (int d = 0; d < 5; ++d) Bout[r][c][d] = double(B[r][c][d]);
  for (int i = 0; i < 11; ++i) poly_out[i] = double(poly[i]);
  return true;
}

}  // namespace

int solve_essential_5pt(const Vec3* x1, const Vec3* x2, std::vector<Mat3>* Es) {
  Es->clear();
  if (Es->capacity() < 10) Es->reserve(10);
  for (int i = 0; i < 5; ++i)
    if (!x1[i].allFinite() || !x2[i].allFinite()) return 0;

  // Orthonormal basis of the null space of the 5x9 epipolar constraints: E = x X + y Y + z Z + W.
  double ns[4][9];
  // The QR's basis: the elimination path's (same subspace, another orthonormal basis) made the polynomial system
  // below fail to 1e-8 on 0.25% of noise-free random samples and 5-9% of planar or small-baseline ones (none with
  // the QR's), and it would save ~0.25 of this solver's ~4.5 us.
  if (!(detail::epipolar_null_space_qr<5>(x1, x2, ns) > 1e-10)) return 0;  // rank < 5: degenerate sample
  Lin E[3][3];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int v = 0; v < 4; ++v) E[i][j].c[v] = ns[v][3 * i + j];

  // The ten cubic constraints, 10 x 20 coefficient matrix (row-major).
  double M[10][20];
  for (auto& row : M)
    for (double& c : row) c = 0.0;
  {
    // det(E) = E0 . (E1 x E2)
    const Quad c0 = mul(E[1][1], E[2][2]) - mul(E[1][2], E[2][1]);
    const Quad c1 = mul(E[1][2], E[2][0]) - mul(E[1][0], E[2][2]);
    const Quad c2 = mul(E[1][0], E[2][1]) - mul(E[1][1], E[2][0]);
    mul_add(c0, E[0][0], M[0]);
    mul_add(c1, E[0][1], M[0]);
    mul_add(c2, E[0][2], M[0]);
  }
  {
    Quad P[3][3];  // E E^T
    for (int i = 0; i < 3; ++i)
      for (int j = i; j < 3; ++j) {
        P[i][j] = mul(E[i][0], E[j][0]) + mul(E[i][1], E[j][1]) + mul(E[i][2], E[j][2]);
        if (j != i) P[j][i] = P[i][j];
      }
    const Quad tr = P[0][0] + P[1][1] + P[2][2];
    Quad D[3][3];  // 2 E E^T - tr(E E^T) I
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        for (int c = 0; c < 10; ++c) D[i][j].c[c] = 2.0 * P[i][j].c[c];
        if (i == j) D[i][j] = D[i][j] - tr;
      }
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        double* row = M[1 + 3 * i + j];
        for (int k = 0; k < 3; ++k) mul_add(D[i][k], E[k][j], row);
      }
  }

  alignas(64) double M0T[20][16];
  for (int c = 0; c < 20; ++c) {
    for (int r = 0; r < 10; ++r) M0T[c][r] = M[r][c];
    for (int r = 10; r < 16; ++r) M0T[c][r] = 0.0;
  }

  // Elimination in double; when it amplifies much (large entries in the reduced rows, i.e. an ill-conditioned
  // 10x10 block), again in extended precision: that is where near-double real roots would otherwise be lost.
  double B[3][3][5], poly[11], growth = 0.0;
  if (!eliminate<double>(M, B, poly, &growth)) return 0;
  if (growth > 1e3 && !eliminate<long double>(M, B, poly, &growth)) return 0;

  double roots[10];
  const int nroots = real_roots(poly, 10, roots);

  for (int k = 0; k < nroots; ++k) {
    const double z = roots[k];
    Vec3 rows[3];
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) {
        const int deg = c == 2 ? 4 : 3;
        double v = B[r][c][deg];
        for (int d = deg - 1; d >= 0; --d) v = v * z + B[r][c][d];
        rows[r](c) = v;
      }
    // Null vector (x, y, 1) of B(z): the largest of the three cross products of its rows.
    Vec3 best = rows[0].cross(rows[1]);
    double bn = best.squaredNorm();
    const Vec3 c02 = rows[0].cross(rows[2]);
    const Vec3 c12 = rows[1].cross(rows[2]);
    if (c02.squaredNorm() > bn) { best = c02; bn = c02.squaredNorm(); }
    if (c12.squaredNorm() > bn) { best = c12; bn = c12.squaredNorm(); }
    if (!(std::abs(best(2)) > 1e-14 * std::sqrt(bn))) continue;
    double xyz[3] = {best(0) / best(2), best(1) / best(2), z};
    const double r2 = polish(M0T, xyz);
    const double x = xyz[0], y = xyz[1];
    // Drop roots the polish could not turn into a solution (spurious roots of an inaccurate polynomial):
    // the constraints are cubic, so the residual of the unit-norm E is |r| / |(x, y, z, 1)|^3.
    const double n2 = 1.0 + x * x + y * y + xyz[2] * xyz[2];
    if (!(r2 <= 1e-12 * n2 * n2 * n2)) continue;
    Mat3 Em;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        Em(i, j) = x * E[i][j].c[0] + y * E[i][j].c[1] + xyz[2] * E[i][j].c[2] + E[i][j].c[3];
    const double nrm = Em.norm();
    if (!(nrm > 0.0) || !std::isfinite(nrm)) continue;
    Em /= nrm;
    if (!Em.allFinite()) continue;
    Es->push_back(Em);
  }
  return int(Es->size());
}

}  // namespace nefsac
