# Cross toolchain: Linux aarch64 with Debian's GNU cross compiler (g++-aarch64-linux-gnu), sysroot
# /usr/aarch64-linux-gnu. Used by scripts/cross-aarch64; run the results with
#   qemu-aarch64 -L /usr/aarch64-linux-gnu <program>
# (CMAKE_CROSSCOMPILING_EMULATOR below makes ctest do exactly that).
#
# Override the triplet prefix with -DNEFSAC_CROSS_PREFIX=... (e.g. aarch64-linux-gnu-) and the sysroot with
# -DNEFSAC_CROSS_SYSROOT=...; the compilers themselves can still be given with CMAKE_CXX_COMPILER.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)

if(NOT DEFINED NEFSAC_CROSS_PREFIX)
  set(NEFSAC_CROSS_PREFIX aarch64-linux-gnu-)
endif()
if(NOT DEFINED NEFSAC_CROSS_SYSROOT)
  set(NEFSAC_CROSS_SYSROOT /usr/aarch64-linux-gnu)
endif()
# try_compile() projects re-read this file: hand them the two settings.
list(APPEND CMAKE_TRY_COMPILE_PLATFORM_VARIABLES NEFSAC_CROSS_PREFIX NEFSAC_CROSS_SYSROOT)

if(NOT CMAKE_C_COMPILER)
  set(CMAKE_C_COMPILER ${NEFSAC_CROSS_PREFIX}gcc)
endif()
if(NOT CMAKE_CXX_COMPILER)
  set(CMAKE_CXX_COMPILER ${NEFSAC_CROSS_PREFIX}g++)
endif()

# Debian's cross compiler has its target libraries under the sysroot already; no --sysroot needed.
set(CMAKE_FIND_ROOT_PATH ${NEFSAC_CROSS_SYSROOT})
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)   # host tools (python, ninja)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)    # target libraries only
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
# Packages: BOTH, so that the host's header-only Eigen (cmeel-eigen's config under the venv's cmeel.prefix,
# or a system libeigen3-dev) is found; nothing compiled is taken from the host this way.
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE BOTH)

# ctest and add_test() run target binaries through the emulator.
if(NOT DEFINED CMAKE_CROSSCOMPILING_EMULATOR)
  find_program(NEFSAC_QEMU_AARCH64 qemu-aarch64)
  if(NEFSAC_QEMU_AARCH64)
    set(CMAKE_CROSSCOMPILING_EMULATOR ${NEFSAC_QEMU_AARCH64} -L ${NEFSAC_CROSS_SYSROOT})
  endif()
endif()
