// Termination: the number of samples needed to have drawn an all-inlier sample with a given confidence.
//  - RANSAC: k = log(1 - c) / log(1 - P), P = eps^m, times SPRT's acceptance probability (1 - 1/A) when the
//    verifier may reject a good model (Chum & Matas 2008).
//  - PROSAC (Chum & Matas 2005): the stopping size n* minimizes k_n over the top-n sets whose inlier count
//    passes the non-randomness test (binomial tail with the bad-model support rate beta, psi = 0.05; exact up to 64
//    points, normal approximation above) and the run stops once the samples drawn reach k_{n*} (maximality).
//  - Filtered (ranked samples): see FilteredCounts below.
#pragma once
#include <cmath>
#include <algorithm>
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
    const int64_t k = ransac_needed(double(In) / n, m, confidence, accept);
    if (k < best) best = k;
  }
  return best;
}

// Termination with ranked samples. The samples actually examined are counted: K_u drawn unfiltered, each
// all-inlier with probability p_r = eps^m, and K_f from the ranked batches, each all-inlier with probability p_f,
// estimated on the examined stream itself: the fraction of the examined filtered samples that are all-inlier for
// the current best model, all of them re-judged at each new best (the point estimate, as eps is in the RANSAC
// count; never below p_r). The run may stop once (1 - p_r)^K_u (1 - p_f)^K_f < 1 - confidence. A ranking no
// better than chance gives p_f ~ p_r: the RANSAC count.
struct FilteredCounts {
  int64_t examined = 0;  // K_f: examined samples from the ranked batches
  double weighted = 0;   // the same, each weighted (a guided one by FilterPolicy::guided_hit_weight)
  double hits = 0;       // of those, all-inlier for the current best model (weighted alike)
};

inline double clamp_p(double p) { return std::min(std::max(p, 1e-12), 1.0 - 1e-12); }

// The point estimate of p_f (never below pr). accept: SPRT's acceptance probability (1 without SPRT).
inline double filtered_rate(const FilteredCounts& c, double pr, double accept) {
  const double ph = c.hits / std::max(1.0, double(c.weighted));
  return clamp_p(std::max(pr, ph * accept));
}

// Examined samples still needed at sample `it` when each next one is all-inlier with probability p (0: may stop
// now); p_random: p_r of the current best model.
inline double filtered_remaining(const FilteredCounts& c, int64_t it, double p_random, double p, double accept,
                                 double confidence) {
  const double pr = clamp_p(p_random);
  const double miss = double(it - c.examined) * std::log1p(-pr) +
                      double(c.weighted) * std::log1p(-filtered_rate(c, pr, accept));
  const double target = std::log(1.0 - confidence);
  return miss <= target ? 0.0 : (target - miss) / std::log1p(-clamp_p(p));
}

// The filtered termination count: the sample index at which the run may stop (at most max_iterations).
inline int64_t filtered_needed(const FilteredCounts& c, int64_t it, double p_random, double accept, double confidence,
                               int64_t max_iterations) {
  const double rem = filtered_remaining(c, it, p_random, filtered_rate(c, clamp_p(p_random), accept), accept, confidence);
  return rem > 9e18 ? max_iterations : std::min<int64_t>(max_iterations, it + int64_t(std::ceil(rem)));
}
}  // namespace nefsac
