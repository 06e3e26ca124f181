// SPRT verification of hypotheses: J. Matas, O. Chum, "Randomized RANSAC with sequential probability ratio
// test", ICCV 2005; O. Chum, J. Matas, "Optimal randomized RANSAC", PAMI 2008. The inlier ratio epsilon is
// taken from the best model so far and delta (the chance a point fits a bad model) from rejected models;
// the decision threshold A is redesigned whenever either changes.
#pragma once
#include <cmath>

namespace nefsac {
class Sprt {
 public:
  Sprt(double epsilon, double delta, double time_model, double models_per_sample)
      : eps_(epsilon), delta_(delta), t_m_(time_model), m_s_(models_per_sample), delta_sum_(delta) { design(); }

  // Log-likelihood-ratio increments for a point that fits / does not fit the hypothesis.
  double log_fit() const { return log_fit_; }
  double log_miss() const { return log_miss_; }
  double log_threshold() const { return log_a_; }
  double A() const { return a_; }
  double epsilon() const { return eps_; }
  double delta() const { return delta_; }

  // A new best model with this inlier ratio: redesign the test when epsilon grows.
  void update_epsilon(double eps) {
    eps = std::min(0.999, std::max(eps, 1e-4));
    if (eps > eps_) { eps_ = eps; design(); }
  }
  // A rejected model had `fits` of `tested` points fitting: running mean of delta over the rejected models,
  // with the initial delta counted as one observation.
  void update_delta(int fits, int tested) {
    if (tested <= 0) return;
    delta_sum_ += double(fits) / tested;
    ++delta_count_;
    double d = delta_sum_ / delta_count_;
    d = std::min(std::max(d, 1e-4), 0.99 * eps_);
    if (std::abs(d - delta_) > 0.1 * delta_) { delta_ = d; design(); }
  }
  void set_models_per_sample(double ms) { m_s_ = std::max(1.0, ms); }

  // Probability that a good model survives the test (1 - alpha, alpha <= 1 / A).
  double acceptance_probability() const { return 1.0 - 1.0 / a_; }

 private:
  void design() {
    if (delta_ >= eps_) delta_ = 0.5 * eps_;
    // C = (1 - delta) log((1 - delta)/(1 - eps)) + delta log(delta / eps);  A = t_M C / m_S + 1 + log A.
    const double c = (1.0 - delta_) * std::log((1.0 - delta_) / (1.0 - eps_)) + delta_ * std::log(delta_ / eps_);
    const double a0 = t_m_ * c / m_s_ + 1.0;
    double a = a0;
    for (int i = 0; i < 10; ++i) a = a0 + std::log(a);
    a_ = std::max(a, 1.0 + 1e-6);
    log_a_ = std::log(a_);
    log_fit_ = std::log(delta_ / eps_);
    log_miss_ = std::log((1.0 - delta_) / (1.0 - eps_));
  }
  double eps_, delta_, t_m_, m_s_;
  double a_ = 1.0, log_a_ = 0.0, log_fit_ = 0.0, log_miss_ = 0.0;
  double delta_sum_;
  int delta_count_ = 1;
};
}  // namespace nefsac
