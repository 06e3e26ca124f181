// The Sampson block at level 'generic' (flags: CMakeLists.txt, nefsac_kernel_flags).
#define NEFSAC_KNS generic
#include "sampson_kernels.inc"
