// The Sampson block at level 'avx2' (flags: CMakeLists.txt, nefsac_kernel_flags).
#define NEFSAC_KNS avx2
#include "sampson_kernels.inc"
