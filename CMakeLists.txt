cmake_minimum_required(VERSION 3.18)
project(nefsac LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(NEFSAC_BUILD_PYTHON "Build the nanobind extension nefsac._core" OFF)
option(NEFSAC_BUILD_TESTS "Build the C++ unit tests (ctest)" ON)
# Off by default: a build (and so a wheel) runs on any CPU of its architecture. On, every file is compiled for the
# building machine, which then also runs the builds' scalar paths differently (results not bit-identical to the
# portable build's) and may die with an illegal instruction elsewhere.
option(NEFSAC_NATIVE "Optimise every file for the building machine (-march=native)" OFF)
# A string, not an option(): its value is the -fsanitize= list (empty: off).
set(NEFSAC_SANITIZE "" CACHE STRING "Sanitizers for the C++ tests, e.g. address,undefined or thread (empty: none)")

# Eigen: never downloaded. Either cmeel-eigen (PyPI) or a system Eigen (libeigen3-dev).
if(NOT DEFINED NEFSAC_CMEEL_PREFIX)
  find_package(Python COMPONENTS Interpreter QUIET)
  if(Python_EXECUTABLE)
    execute_process(COMMAND "${Python_EXECUTABLE}" -c "import cmeel,os;print(os.path.join(os.path.dirname(cmeel.__path__[0]),'cmeel.prefix'))"
      OUTPUT_VARIABLE NEFSAC_CMEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  endif()
endif()
if(NEFSAC_CMEEL_PREFIX)
  list(APPEND CMAKE_PREFIX_PATH "${NEFSAC_CMEEL_PREFIX}")
endif()
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Threads REQUIRED)

add_library(nefsac_flags INTERFACE)
target_compile_options(nefsac_flags INTERFACE $<$<CONFIG:Release>:-O3> -Wall -Wextra -Wno-unused-parameter
  $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>)  # GCC 12 false positives inside Eigen with AVX-512
target_compile_definitions(nefsac_flags INTERFACE EIGEN_MPL2_ONLY)
# No contraction of a * b + c into fused multiply-adds behind the code's back: the kernels fuse where they say so,
# the same way on every level, and everything else rounds the same way on every CPU.
target_compile_options(nefsac_flags INTERFACE $<$<CXX_COMPILER_ID:GNU,Clang>:-ffp-contract=off>)

# The baseline every file is compiled for; the kernels of the higher levels are compiled per level (below) and
# picked at run time (cpp/include/nefsac/cpu/cpu.hpp).
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  set(NEFSAC_X86 ON)
  set(_baseline "x86-64-v2")
elseif(CMAKE_SYSTEM_PROCESSOR MATCHES "^(aarch64|arm64|ARM64)$")
  set(NEFSAC_X86 OFF)
  set(_baseline "armv8-a")
else()
  set(NEFSAC_X86 OFF)
  set(_baseline "")
endif()
set(NEFSAC_ARCH_BASELINE "${_baseline}" CACHE STRING "-march= of the baseline build (empty: the compiler's default)")
if(NEFSAC_ARCH_BASELINE AND NOT NEFSAC_NATIVE)
  target_compile_options(nefsac_flags INTERFACE -march=${NEFSAC_ARCH_BASELINE})
endif()
if(NEFSAC_X86)
  target_compile_definitions(nefsac_flags INTERFACE NEFSAC_KERNELS_X86=1)
endif()
# Flags of each kernel level's files (cpp/src/<layer>/kernels/<kernel>_<level>.cpp).
# The generic level's files get the baseline even where NEFSAC_NATIVE compiles the rest for the building machine.
set(NEFSAC_FLAGS_generic "")
if(NEFSAC_ARCH_BASELINE)
  set(NEFSAC_FLAGS_generic -march=${NEFSAC_ARCH_BASELINE})
endif()
set(NEFSAC_FLAGS_avx2 -march=x86-64-v3)
set(NEFSAC_FLAGS_avx512 -march=x86-64-v4)
set(NEFSAC_FLAGS_avx512bf16 -march=x86-64-v4 -mavx512bf16)
set(NEFSAC_FLAGS_amx -march=x86-64-v4 -mavx512bf16 -mamx-tile -mamx-bf16)
if(NEFSAC_NATIVE)
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag(-march=native NEFSAC_HAS_MARCH_NATIVE)
  if(NEFSAC_HAS_MARCH_NATIVE)
    target_compile_options(nefsac_flags INTERFACE -march=native)
  endif()
endif()
if(NEFSAC_SANITIZE)
  # -g1: line tables are all a sanitizer report needs, and full debug info of the big templates doubles the build.
  target_compile_options(nefsac_flags INTERFACE -fsanitize=${NEFSAC_SANITIZE} -fno-omit-frame-pointer -g1)
  target_link_options(nefsac_flags INTERFACE -fsanitize=${NEFSAC_SANITIZE})
endif()
target_include_directories(nefsac_flags INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/cpp/include)
target_link_libraries(nefsac_flags INTERFACE Eigen3::Eigen Threads::Threads)

# One static library per layer of the architecture (cpp/src/<layer>/*.cpp).
# cpu <- geometry (+ solvers) <- robust <- estimators ;  cpu <- filter, independent of the geometry.
# A layer's kernels/ folder: dispatch.cpp (baseline) and one file per kernel and level, <kernel>_<level>.cpp,
# compiled with that level's flags (on other architectures than x86 only the generic level's).
function(nefsac_layer name)
  file(GLOB _src CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/src/${name}/*.cpp)
  file(GLOB _kernels CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/src/${name}/kernels/*.cpp)
  foreach(k ${_kernels})
    get_filename_component(kname ${k} NAME_WE)
    if(kname STREQUAL "dispatch")
      list(APPEND _src ${k})
      continue()
    endif()
    string(REGEX MATCH "[a-z0-9]+$" level ${kname})
    if(level STREQUAL "generic" OR NEFSAC_X86)
      list(APPEND _src ${k})
      if(NEFSAC_FLAGS_${level})
        set_source_files_properties(${k} PROPERTIES COMPILE_OPTIONS "${NEFSAC_FLAGS_${level}}")
      endif()
    endif()
  endforeach()
  add_library(nefsac_${name} STATIC ${_src})
  target_link_libraries(nefsac_${name} PUBLIC nefsac_flags ${ARGN})
endfunction()
nefsac_layer(cpu)
nefsac_layer(geometry nefsac_cpu)
nefsac_layer(solvers nefsac_geometry)
nefsac_layer(filter nefsac_cpu)
nefsac_layer(robust nefsac_solvers nefsac_geometry)
nefsac_layer(estimators nefsac_robust nefsac_solvers nefsac_geometry nefsac_filter)

if(NEFSAC_BUILD_TESTS)
  enable_testing()
  # cpp/tests/<layer>_*.cpp: one executable each, linked against that layer (and those below it).
  file(GLOB _tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/tests/*_test.cpp)
  foreach(t ${_tests})
    get_filename_component(tname ${t} NAME_WE)
    string(REGEX MATCH "^[a-z]+" layer ${tname})
    add_executable(${tname} ${t})
    target_link_libraries(${tname} PRIVATE nefsac_${layer})
    add_test(NAME ${tname} COMMAND ${tname})
  endforeach()
  add_test(NAME kernel_symbols COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cpp/tests/check_kernel_symbols.sh ${CMAKE_NM}
           $<TARGET_FILE:nefsac_filter> $<TARGET_FILE:nefsac_geometry>)
endif()

if(NEFSAC_BUILD_PYTHON)
  find_package(Python 3.9 COMPONENTS Interpreter Development.Module REQUIRED)
  execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
    OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
  find_package(nanobind CONFIG REQUIRED)
  file(GLOB _bind CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/bindings/*.cpp)
  nanobind_add_module(_core STABLE_ABI NB_STATIC ${_bind})
  target_link_libraries(_core PRIVATE nefsac_estimators)
  install(TARGETS _core LIBRARY DESTINATION nefsac)
endif()
