#include "nefsac/robust/score.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

namespace nefsac {
namespace {
// MAGSAC++ with nu = 4 degrees of freedom (a correspondence: 2 coordinates in each image). Given sigma, the
// residual follows a chi distribution with nu dof scaled by sigma, truncated at k * sigma (k: its 0.99
// quantile); sigma ~ U(0, sigma_max) with k * sigma_max = threshold. Marginalizing over sigma gives the IRLS
// weight in closed form,
//   w(r) ~ Gamma(3/2, r^2 / (2 sigma_max^2)) - Gamma(3/2, k^2 / 2)      (upper incomplete gamma),
// and the loss rho(r) = int_0^r x w(x) dx (IRLS with w minimizes rho), normalized to rho(threshold) = 1.
// Both are tabulated once per scorer, uniform in u = (r / threshold)^2.
constexpr int kTable = 1024;
constexpr double kChiQuantile99Dof4 = 3.6437;  // sqrt of the chi^2_4 0.99 quantile (13.2767)

double upper_gamma_1_5(double x) {  // Gamma(3/2, x) = sqrt(pi)/2 erfc(sqrt x) + sqrt(x) e^-x
  const double sx = std::sqrt(x);
  return 0.5 * std::sqrt(M_PI) * std::erfc(sx) + sx * std::exp(-x);
}
double magsac_weight_u(double u) {  // u = (r / threshold)^2 in [0, 1]
  const double k2 = kChiQuantile99Dof4 * kChiQuantile99Dof4;
  return upper_gamma_1_5(0.5 * k2 * u) - upper_gamma_1_5(0.5 * k2);
}
// The tables (kTable + 2 entries each: the last pair pads the interpolation at u = 1), built on first use.
struct MagsacTables {
  std::vector<double> loss, weight;
  MagsacTables() : loss(kTable + 2, 1.0), weight(kTable + 2, 0.0) {
    const double w0 = magsac_weight_u(0.0);
    // rho on a fine grid in r (units of the threshold), trapezoid rule.
    const int fine = kTable * 8;
    std::vector<double> rho(fine + 1, 0.0);
    double prev = 0.0;  // x * w(x) at the previous node
    for (int i = 1; i <= fine; ++i) {
      const double x = double(i) / fine;
      const double cur = x * magsac_weight_u(x * x);
      rho[i] = rho[i - 1] + 0.5 * (prev + cur) / fine;
      prev = cur;
    }
    const double rho_max = rho[fine];
    for (int j = 0; j <= kTable; ++j) {
      const double u = double(j) / kTable;
      const double pos = std::sqrt(u) * fine;
      const int i = std::min(fine - 1, int(pos));
      const double f = pos - i;
      loss[j] = (rho[i] + f * (rho[i + 1] - rho[i])) / rho_max;
      weight[j] = std::max(0.0, magsac_weight_u(u) / w0);
    }
    loss[kTable + 1] = 1.0;
    weight[kTable + 1] = 0.0;
  }
};
const MagsacTables& magsac_tables() {
  static const MagsacTables t;  // thread-safe initialization (C++11)
  return t;
}
}  // namespace

Scorer::Scorer(ScoreKind kind, double threshold_px)
    : kind_(kind), thr_(threshold_px), thr2_(threshold_px * threshold_px), inv_thr2_(1.0 / (threshold_px * threshold_px)) {
  if (kind_ != ScoreKind::MagsacPP) return;
  const MagsacTables& t = magsac_tables();
  loss_ = t.loss.data();
  weight_ = t.weight.data();
  table_scale_ = kTable * inv_thr2_;
}
}  // namespace nefsac
