// The NeFSAC network's kernels at level 'avx512bf16' (flags: CMakeLists.txt, nefsac_kernel_flags).
#define NEFSAC_KNS avx512bf16
#include "network_kernels.inc"
