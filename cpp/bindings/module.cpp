#include "bindings.hpp"

#ifndef NEFSAC_MODULE
#define NEFSAC_MODULE _core_base
#endif
// One module per stack of the library (_core_base, _core_v3; CMakeLists.txt): nefsac/_core.py imports one.
NB_MODULE(NEFSAC_MODULE, m) {
  m.doc() = "nefsac native core: robust two-view estimation and the NeFSAC sample filter";
  bind_cpu(m);
  bind_estimators(m);
  bind_filter(m);
  bind_labels(m);
  bind_pose(m);
  bind_homography(m);
}
