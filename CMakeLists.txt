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
# Contraction of a * b + c into fused multiply-adds: off in the base stack and in every kernel file (the kernels
# fuse where they say so, the same way on every level), on (GCC's default) in the rest of the v3 stack.
set(NEFSAC_NO_CONTRACT $<$<CXX_COMPILER_ID:GNU,Clang>:-ffp-contract=off>)

# Two builds of the library ("stacks") on x86-64, one on other architectures:
#   base: every file for the baseline (x86-64-v2 on x86, armv8-a on aarch64), with the generic kernels; it runs on
#         any CPU of the architecture, and is the stack the C++ tests link;
#   v3:   (x86 only) every file for x86-64-v3 (AVX2, FMA, BMI2: Haswell, Zen and later), with the avx2, avx512,
#         avx512bf16 and amx kernels (cpp/src/<layer>/kernels/<kernel>_<level>.cpp, each with its level's flags).
# The Python package holds one extension module per stack (_core_base, _core_v3); nefsac/_core.py loads the v3 one
# where the CPU has AVX2 (or NEFSAC_CPU asks for a level of it), else the base one (cpp/include/nefsac/cpu/cpu.hpp).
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
set(NEFSAC_ARCH_BASELINE "${_baseline}" CACHE STRING "-march= of the base stack (empty: the compiler's default)")
if(NEFSAC_NATIVE)
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag(-march=native NEFSAC_HAS_MARCH_NATIVE)
endif()
if(NEFSAC_SANITIZE)
  # -g1: line tables are all a sanitizer report needs, and full debug info of the big templates doubles the build.
  target_compile_options(nefsac_flags INTERFACE -fsanitize=${NEFSAC_SANITIZE} -fno-omit-frame-pointer -g1)
  target_link_options(nefsac_flags INTERFACE -fsanitize=${NEFSAC_SANITIZE})
endif()
target_include_directories(nefsac_flags INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/cpp/include)
target_link_libraries(nefsac_flags INTERFACE Eigen3::Eigen Threads::Threads)

# Flags of each kernel level's files.
set(NEFSAC_FLAGS_generic "")
if(NEFSAC_ARCH_BASELINE)
  set(NEFSAC_FLAGS_generic -march=${NEFSAC_ARCH_BASELINE})
endif()
set(NEFSAC_FLAGS_avx2 -march=x86-64-v3)
set(NEFSAC_FLAGS_avx512 -march=x86-64-v4)
set(NEFSAC_FLAGS_avx512bf16 -march=x86-64-v4 -mavx512bf16)
set(NEFSAC_FLAGS_amx -march=x86-64-v4 -mavx512bf16 -mamx-tile -mamx-bf16)

# One static library per layer of the architecture (cpp/src/<layer>/*.cpp), per stack (suffix "" or "_v3").
# cpu <- geometry (+ solvers) <- robust <- estimators <- training ;  cpu <- filter, independent of the geometry.
# A layer's kernels/ folder: dispatch.cpp (the stack's flags) and one file per kernel and level.
function(nefsac_layer name suffix levels)
  file(GLOB _src CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/src/${name}/*.cpp)
  file(GLOB _kernels CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/src/${name}/kernels/*.cpp)
  set(_klist "")
  foreach(k ${_kernels})
    get_filename_component(kname ${k} NAME_WE)
    if(kname STREQUAL "dispatch")
      list(APPEND _src ${k})
      continue()
    endif()
    string(REGEX MATCH "[a-z0-9]+$" level ${kname})
    if(level IN_LIST levels)
      list(APPEND _klist ${k})
    endif()
  endforeach()
  set(_deps "")
  foreach(d ${ARGN})
    list(APPEND _deps nefsac_${d}${suffix})
  endforeach()
  if(NOT NEFSAC_KERNELS_ONLY)
    add_library(nefsac_${name}${suffix} STATIC ${_src})
    target_link_libraries(nefsac_${name}${suffix} PUBLIC nefsac_stack${suffix} ${_deps})
  endif()
  if(_klist)
    # The kernel files in an object library of their own: a source file's options are global to the build, and the
    # same file is compiled for both stacks.
    add_library(nefsac_${name}_kernels${suffix} OBJECT ${_klist})
    target_link_libraries(nefsac_${name}_kernels${suffix} PRIVATE nefsac_stack${suffix})
    target_compile_options(nefsac_${name}_kernels${suffix} PRIVATE ${NEFSAC_NO_CONTRACT})
    foreach(k ${_klist})
      get_filename_component(kname ${k} NAME_WE)
      string(REGEX MATCH "[a-z0-9]+$" level ${kname})
      if(NEFSAC_FLAGS_${level})
        set_source_files_properties(${k} TARGET_DIRECTORY nefsac_${name}_kernels${suffix}
                                    PROPERTIES COMPILE_OPTIONS "${NEFSAC_FLAGS_${level}}")
      endif()
    endforeach()
    if(NOT NEFSAC_KERNELS_ONLY)
      target_sources(nefsac_${name}${suffix} PRIVATE $<TARGET_OBJECTS:nefsac_${name}_kernels${suffix}>)
    endif()
  endif()
endfunction()

function(nefsac_stack suffix march)  # ARGN: the kernel levels of the stack
  add_library(nefsac_stack${suffix} INTERFACE)
  target_link_libraries(nefsac_stack${suffix} INTERFACE nefsac_flags)
  if(NEFSAC_NATIVE AND NEFSAC_HAS_MARCH_NATIVE)
    target_compile_options(nefsac_stack${suffix} INTERFACE -march=native)
  elseif(march)
    target_compile_options(nefsac_stack${suffix} INTERFACE -march=${march})
  endif()
  if(suffix STREQUAL "")
    target_compile_options(nefsac_stack${suffix} INTERFACE ${NEFSAC_NO_CONTRACT})
  endif()
  set(_levels ${ARGN})
  list(TRANSFORM ARGN PREPEND "NEFSAC_LEVEL_" OUTPUT_VARIABLE _defs)
  target_compile_definitions(nefsac_stack${suffix} INTERFACE ${_defs})
  if(NEFSAC_X86)
    target_compile_definitions(nefsac_stack${suffix} INTERFACE NEFSAC_PACKAGE_X86=1)
  endif()
  nefsac_layer(cpu "${suffix}" "${_levels}")
  nefsac_layer(geometry "${suffix}" "${_levels}" cpu)
  nefsac_layer(solvers "${suffix}" "${_levels}" geometry)
  nefsac_layer(filter "${suffix}" "${_levels}" cpu)
  nefsac_layer(robust "${suffix}" "${_levels}" solvers geometry)
  nefsac_layer(estimators "${suffix}" "${_levels}" robust solvers geometry filter)
  nefsac_layer(training "${suffix}" "${_levels}" estimators)
endfunction()

nefsac_stack("" "${NEFSAC_ARCH_BASELINE}" generic)
if(NEFSAC_X86 AND NEFSAC_BUILD_PYTHON)
  nefsac_stack(_v3 x86-64-v3 avx2 avx512 avx512bf16 amx)
elseif(NEFSAC_X86 AND NEFSAC_BUILD_TESTS)
  set(NEFSAC_KERNELS_ONLY ON)  # the v3 kernels' objects only, for the kernel_symbols test
  nefsac_stack(_v3 x86-64-v3 avx2 avx512 avx512bf16 amx)
  unset(NEFSAC_KERNELS_ONLY)
endif()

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
    if(CMAKE_CROSSCOMPILING)
      set_tests_properties(${tname} PROPERTIES ENVIRONMENT NEFSAC_EMULATED=1)
    endif()
  endforeach()
  set(_kobjs $<TARGET_OBJECTS:nefsac_filter_kernels>)
  if(NEFSAC_X86)
    list(APPEND _kobjs $<TARGET_OBJECTS:nefsac_filter_kernels_v3>)
  endif()
  add_test(NAME kernel_symbols COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cpp/tests/check_kernel_symbols.sh ${CMAKE_NM}
           ${_kobjs})
endif()

if(NEFSAC_BUILD_PYTHON)
  find_package(Python 3.9 COMPONENTS Interpreter Development.Module REQUIRED)
  execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
    OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
  find_package(nanobind CONFIG REQUIRED)
  file(GLOB _bind CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/bindings/*.cpp)
  set(_modules _core_base)
  if(NEFSAC_X86)
    list(APPEND _modules _core_v3)
  endif()
  foreach(mod ${_modules})
    string(REPLACE "_core_base" "" _suffix "${mod}")
    string(REPLACE "_core" "" _suffix "${_suffix}")
    # Each module its own nanobind domain: nefsac/_core.py imports the base one to ask cpuid, then maybe the other.
    nanobind_add_module(${mod} STABLE_ABI NB_STATIC NB_DOMAIN ${mod} ${_bind})
    target_compile_definitions(${mod} PRIVATE NEFSAC_MODULE=${mod})
    target_link_libraries(${mod} PRIVATE nefsac_training${_suffix})
    install(TARGETS ${mod} LIBRARY DESTINATION nefsac)
  endforeach()
endif()
