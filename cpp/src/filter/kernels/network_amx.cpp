// The NeFSAC network's kernels at level 'amx' (flags: CMakeLists.txt, nefsac_kernel_flags).
#define NEFSAC_KNS amx
#include "network_kernels.inc"
