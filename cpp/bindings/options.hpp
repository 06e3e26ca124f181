// The options of an estimate as the bindings parse them: the robust loop's (RansacOptions) and the filter's
// rankers' (FilterOptions), from one flat dict whose keys are the field tables' names (visit_option_fields,
// visit_filter_option_fields), the one list the Python dataclass nefsac.RansacOptions is checked against.
#pragma once
#include "bindings.hpp"
#include "nefsac/estimators/filter_options.hpp"
#include "nefsac/robust/options.hpp"

struct NativeOptions {
  nefsac::RansacOptions ransac;
  nefsac::FilterOptions filter;
};

// A _NativeOptions (parsed once, kept by the Python API's options cache) or the options dict itself.
NativeOptions options_in(const nb::handle& o);  // bind_options.cpp
void bind_options(nb::module_& m);              // bind_options.cpp: _NativeOptions, _option_fields()
