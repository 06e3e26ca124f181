#include "bindings.hpp"

NB_MODULE(_core, m) {
  m.doc() = "nefsac native core: robust two-view estimation and the NeFSAC sample filter";
  bind_cpu(m);
  bind_estimators(m);
  bind_filter(m);
  bind_labels(m);
}
