// The NeFSAC network's kernels at level 'avx512' (flags: CMakeLists.txt, nefsac_kernel_flags).
#define NEFSAC_KNS avx512
#include "network_kernels.inc"
