// Termination: the number of samples needed to have drawn an all-inlier sample with a given confidence.
//  - RANSAC: k = log(1 - c) / log(1 - P), times SPRT's acceptance probability (1 - 1/A) when the verifier may
//    reject a good model (Chum & Matas 2008). P is the exact probability that m points drawn without replacement
//    from n, I of them inliers, are all inliers: prod_{i<m} (I - i) / (n - i) (Schonberger, Larsson, Pollefeys,
//    "Fixing the RANSAC stopping criterion", arXiv 2503.07829, 2025). The textbook eps^m with eps = I / n
//    overstates it, most where I is small: I = 12 of n = 300 gives 2.7x fewer samples than needed.
//  - PROSAC (Chum & Matas 2005): the stopping size n* minimizes k_n over the top-n sets whose inlier count
//    passes the non-randomness test (binomial tail with the bad-model support rate beta, psi = 0.05; exact up to 64
//    points, normal approximation above) and the run stops once the samples drawn reach k_{n*} (maximality).
#pragma once
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

namespace nefsac {

inline int64_t ransac_needed(double inlier_ratio, int m, double confidence, double accept = 1.0) {
  const double p = std::pow(std::min(1.0, std::max(0.0, inlier_ratio)), m) * accept;
  if (p <= 0.0) return std::numeric_limits<int64_t>::max();
  if (p >= 1.0) return 1;
  const double k = std::log(1.0 - confidence) / std::log1p(-p);
  if (!(k < 9e18)) return std::numeric_limits<int64_t>::max();
  return int64_t(std::ceil(k));
}

// The exact all-inlier probability of an m-sample drawn without replacement: C(I, m) / C(n, m).
inline double all_inlier_probability(int64_t inliers, int64_t n, int m) {
  if (n <= 0 || inliers < m) return 0.0;
  double p = 1.0;
  for (int i = 0; i < m; ++i) p *= double(inliers - i) / double(n - i);
  return p;
}

// Samples needed for an all-inlier one with the given confidence, from the exact probability above.
inline int64_t ransac_needed_exact(int64_t inliers, int64_t n, int m, double confidence, double accept = 1.0) {
  const double p = all_inlier_probability(inliers, n, m) * accept;
  if (p <= 0.0) return std::numeric_limits<int64_t>::max();
  if (p >= 1.0) return 1;
  const double k = std::log(1.0 - confidence) / std::log1p(-p);
  if (!(k < 9e18)) return std::numeric_limits<int64_t>::max();
  return int64_t(std::ceil(k));
}

// Smallest j with P(Binomial(k, beta) >= j) < 0.05: exact for k <= 64, normal approximation above.
inline double binomial_quantile(int k, double beta) {
  if (k <= 64) {
    // P(X >= j) summed from the top with the pmf recurrence p(j-1) = p(j) * j / (k - j + 1) * (1 - b) / b.
    const double b = std::min(std::max(beta, 1e-12), 1.0 - 1e-12);
    double pmf = std::pow(b, k), tail = 0.0;
    for (int j = k; j >= 0; --j) {
      tail += pmf;
      if (tail >= 0.05) return j + 1;
      pmf *= double(j) / double(k - j + 1) * (1.0 - b) / b;
    }
    return 0;
  }
  const double mu = k * beta, sd = std::sqrt(std::max(1e-12, k * beta * (1.0 - beta)));
  return mu + 1.645 * sd;
}

// PROSAC stopping count given the inlier flags of the best model in quality order.
// inlier_sorted[i]: is the i-th best-quality point an inlier. beta: chance a point supports a bad model.
inline int64_t prosac_needed(const std::vector<uint8_t>& inlier_sorted, int m, double confidence, double beta,
                             double accept = 1.0) {
  const int N = int(inlier_sorted.size());
  int64_t best = std::numeric_limits<int64_t>::max();
  int In = 0;
  for (int n = 1; n <= N; ++n) {
    In += inlier_sorted[n - 1];
    if (n < m + 2) continue;
    // Non-randomness: I_n must exceed what a bad model would get (m + binomial(n - m, beta) at psi = 0.05).
    if (In < m + binomial_quantile(n - m, beta)) continue;
    const int64_t k = ransac_needed_exact(In, n, m, confidence, accept);
    if (k < best) best = k;
  }
  return best;
}
}  // namespace nefsac
