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
option(NEFSAC_NATIVE "Optimise for the building machine (-march=native)" ON)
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
# geometry (+ solvers) <- robust <- estimators ;  filter is independent of the geometry.
function(nefsac_layer name)
  file(GLOB _src CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/src/${name}/*.cpp)
  add_library(nefsac_${name} STATIC ${_src})
  target_link_libraries(nefsac_${name} PUBLIC nefsac_flags ${ARGN})
endfunction()
nefsac_layer(geometry)
nefsac_layer(solvers nefsac_geometry)
nefsac_layer(filter)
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
