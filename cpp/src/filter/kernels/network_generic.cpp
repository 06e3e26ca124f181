// The NeFSAC network's kernels at level 'generic' (flags: CMakeLists.txt, nefsac_kernel_flags).
#define NEFSAC_KNS generic
#include "network_kernels.inc"
