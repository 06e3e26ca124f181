// Bridge from a Python-side filter object to the estimator's RankerFactory. Until the native NeFSAC ranker is
// wired in (issue 6), only None is accepted.
#pragma once
#include "bindings.hpp"
#include "nefsac/estimators/estimators.hpp"

using FilterFactory = nefsac::RankerFactory;
inline FilterFactory* filter_factory_from(const nb::object& filter, int sample_size) {
  (void)sample_size;
  if (filter.is_none()) return nullptr;
  throw nb::value_error("filter: not supported by this build yet");
}
