// The correspondence prior's channel products at level 'generic' (flags: CMakeLists.txt, nefsac_kernel_flags).
#define NEFSAC_KNS generic
#include "prior_kernels.inc"
