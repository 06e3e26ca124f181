// Bridge from the Python filter (SampleFilter._native, a nefsac._core._NetworkScorer) to the estimator's
// RankerFactory: the weights are shared (not copied) with the factory; every estimate builds its own scorer.
#pragma once
#include <memory>
#include <stdexcept>
#include <string>

#include "bindings.hpp"
#include "nefsac/estimators/network_ranker.hpp"

const std::shared_ptr<const nefsac::NetworkWeights>& nefsac_network_weights(nb::handle obj);  // bind_filter.cpp
std::shared_ptr<const nefsac::PriorNetwork> nefsac_prior_network(nb::handle obj);  // bind_filter.cpp
double nefsac_network_cascade(nb::handle obj);
std::string nefsac_network_normalization(nb::handle obj);  // bind_filter.cpp: the model's input convention ('': default)  // bind_filter.cpp: the model's recommended cascade share (0: none)

// The model's recommended cascade share (its metadata) goes to the factory, which resolves the share (the option,
// else the recommendation, else the problem's default).
inline std::unique_ptr<nefsac::RankerFactory> filter_factory_from(const nb::object& filter, int sample_size,
                                                                  const nefsac::FilterOptions& opt,
                                                                  const nb::object& prior = nb::none()) {
  if (filter.is_none()) return nullptr;
  const std::shared_ptr<const nefsac::NetworkWeights>& w = nefsac_network_weights(filter);
  if (w->sample_size != sample_size)
    throw nb::value_error("filter: the model's sample size does not match the problem (5 for E, 7 for F)");
  try {
    if (opt.precision == nefsac::FilterPrecision::BFloat16 && !nefsac::NetworkScorer::bfloat16_supported())
      throw nb::value_error("options.filter_precision: 'bf16' needs AMX-BF16 or AVX512-BF16, which this build or "
                            "machine lacks; use 'auto' or 'fp32'");
    std::shared_ptr<const nefsac::PriorNetwork> pn = prior.is_none() ? nullptr : nefsac_prior_network(prior);
    auto f = std::make_unique<nefsac::NetworkRankerFactory>(w, sample_size == 5, opt.precision, std::move(pn),
                                                            opt.cascade, nefsac_network_cascade(filter));
    const std::string norm = nefsac_network_normalization(filter);
    nefsac::InputNormalization n;
    if (!norm.empty() && nefsac::parse_input_normalization(norm.c_str(), &n)) f->set_input_normalization(n);
    return f;
  } catch (const std::invalid_argument& e) {
    throw nb::value_error(e.what());
  }
}
