#include "bindings.hpp"

void bind_labels(nb::module_& m) { (void)m; }
