#include "bindings.hpp"

void bind_estimators(nb::module_& m) { (void)m; }
