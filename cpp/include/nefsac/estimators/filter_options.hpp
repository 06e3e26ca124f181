// Options of the NeFSAC sample filter's rankers (NetworkRankerFactory), apart from the robust loop's (RansacOptions
// holds the loop's filter_batch, filter_keep, filter_mode, filter_guided, filter_costs).
#pragma once
#include <string>

#include "nefsac/robust/options.hpp"

namespace nefsac {

// Arithmetic of the network's bulk layer (nefsac::NetworkPrecision): Auto = BFloat16 where the machine runs it.
enum class FilterPrecision { Auto, Float32, BFloat16 };

struct FilterOptions {
  FilterPrecision precision = FilterPrecision::Float32;  // the scorers' arithmetic
  // With a correspondence prior (uniform base, guided batches): the share of each batch half that the network
  // scores, the half's samples first ranked by the product of their points' prior probabilities (the prior
  // cascade; 1: the network scores every sample). 0: the filter model's recommendation, else the problem's
  // default (resolved by NetworkRankerFactory: F 0.1; E 1, off).
  double cascade = 0.0;

  std::string check() const;  // empty when valid, else the name of the first bad option and why
};

// The field table of FilterOptions, as visit_option_fields (robust/options.hpp), under the options' flat names.
template <class V>
void visit_filter_option_fields(V&& v) {
  using O = FilterOptions;
  v("filter_precision", &O::precision, OptionChoices<FilterPrecision, 3>{{"auto", "fp32", "bf16"}});
  v("filter_cascade", &O::cascade, OptionRange{0.0, 1.0});
}

inline std::string FilterOptions::check() const {
  return option_fields_error(*this, [](auto&& v) { visit_filter_option_fields(v); });
}

}  // namespace nefsac
