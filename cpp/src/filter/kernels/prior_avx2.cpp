// The correspondence prior's channel products at level 'avx2' (flags: CMakeLists.txt, nefsac_kernel_flags).
#define NEFSAC_KNS avx2
#include "prior_kernels.inc"
