#include "bindings.hpp"

void bind_filter(nb::module_& m) { (void)m; }
