cmake_minimum_required(VERSION 3.25)
project(navlab VERSION 0.1.0 LANGUAGES CXX)

# Options. Compiler flags for every target are set in one place:
# navlab_target_options() in cmake/navlab.cmake.
option(NAVLAB_WERROR "Treat compiler warnings as errors" OFF)
option(NAVLAB_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(NAVLAB_NATIVE "Optimise for this machine's CPU (-march=native)" ON)
option(NAVLAB_BUILD_TESTS "Build the test suite" ON)
option(NAVLAB_TEST_PCH "Precompile the headers the tests share (Eigen, GoogleTest, std)" ON)
set(NAVLAB_ONEDNN "AUTO" CACHE STRING
  "oneDNN GEMM backend for the neural networks: AUTO (when libdnnl-dev is found), ON, OFF")

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

include(GNUInstallDirs)
# Same layout in the build tree and the install tree, so the host finds its
# plugins relative to its own location in both: bin/navlab and
# lib/navlab/plugins/*.so.
set(NAVLAB_PLUGIN_SUBDIR "${CMAKE_INSTALL_LIBDIR}/navlab/plugins")
# The report's Python package (framework/python/navlab_report), found the
# same way: share/navlab/python/navlab_report.
set(NAVLAB_PYTHON_SUBDIR "${CMAKE_INSTALL_DATADIR}/navlab/python")
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY "${PROJECT_BINARY_DIR}/${CMAKE_INSTALL_BINDIR}")
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY "${PROJECT_BINARY_DIR}/${CMAKE_INSTALL_LIBDIR}")
set(NAVLAB_PLUGIN_OUTPUT_DIR "${PROJECT_BINARY_DIR}/${NAVLAB_PLUGIN_SUBDIR}")

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Boost 1.74 REQUIRED)  # Boost.DLL is header-only
find_package(tomlplusplus 3 REQUIRED)
find_package(fmt 9 REQUIRED)
find_package(Threads REQUIRED)
# oneDNN (Debian: libdnnl-dev) ships no CMake package; find it by hand.
if(NOT NAVLAB_ONEDNN STREQUAL "OFF")
  find_path(NAVLAB_DNNL_INCLUDE_DIR oneapi/dnnl/dnnl.h)
  find_library(NAVLAB_DNNL_LIBRARY dnnl)
  find_library(NAVLAB_GOMP_LIBRARY NAMES gomp libgomp.so.1)
  if(NAVLAB_DNNL_INCLUDE_DIR AND NAVLAB_DNNL_LIBRARY AND NAVLAB_GOMP_LIBRARY)
    set(NAVLAB_HAVE_ONEDNN ON)
  elseif(NAVLAB_ONEDNN STREQUAL "ON")
    message(FATAL_ERROR "NAVLAB_ONEDNN=ON but oneDNN was not found (apt-get install libdnnl-dev)")
  endif()
endif()
if(NAVLAB_HAVE_ONEDNN)
  message(STATUS "navlab GEMM backends: eigen, onednn (default; ${NAVLAB_DNNL_LIBRARY})")
else()
  message(STATUS "navlab GEMM backends: eigen (oneDNN not found)")
endif()

include(cmake/navlab.cmake)

if(NAVLAB_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  # Helpers shared by the tests of the framework and the plugins.
  add_library(navlab_testing OBJECT tests/testing/allocation_counter.cc
              tests/testing/no_report.cc)
  navlab_target_options(navlab_testing)
  navlab_test_options(navlab_testing)
  target_include_directories(navlab_testing PUBLIC ${PROJECT_SOURCE_DIR}/tests)
  # The precompiled header every test reuses (navlab_test_options): it needs
  # the tests' definitions and flags (Eigen's, GoogleTest's), not their code.
  target_link_libraries(navlab_testing PRIVATE navlab::framework GTest::gtest GTest::gmock)
  # Its objects go into executables only: -fPIE as theirs (a header
  # precompiled with -fPIC is refused by an -fPIE unit).
  set_target_properties(navlab_testing PROPERTIES POSITION_INDEPENDENT_CODE OFF)
  target_compile_options(navlab_testing PRIVATE -fPIE)
  if(NAVLAB_TEST_PCH)
    target_precompile_headers(navlab_testing PRIVATE
      <Eigen/Core> <gtest/gtest.h> <gmock/gmock.h>
      <algorithm> <cmath> <cstdint> <filesystem> <fstream> <functional> <map>
      <memory> <set> <sstream> <string> <utility> <vector>)
  endif()
endif()

add_subdirectory(framework)
add_subdirectory(plugins)
# `ninja navlab_runtime`: the host and every plugin, without the tests (what
# `scripts/dev.sh run` builds).
get_property(navlab_plugin_targets GLOBAL PROPERTY NAVLAB_PLUGIN_TARGETS)
add_custom_target(navlab_runtime DEPENDS navlab ${navlab_plugin_targets})
if(NAVLAB_BUILD_TESTS)
  add_subdirectory(tests)
endif()
