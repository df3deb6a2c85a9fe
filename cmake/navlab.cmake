# Compiler flags and helpers shared by the framework, the host and every
# plugin. Every target goes through navlab_target_options(): a plugin built
# with other ABI-relevant flags is refused at load (see navlab/plugin.h).

function(navlab_target_options target)
  target_compile_features(${target} PUBLIC cxx_std_20)
  set_target_properties(${target} PROPERTIES
    CXX_VISIBILITY_PRESET hidden
    VISIBILITY_INLINES_HIDDEN ON
    POSITION_INDEPENDENT_CODE ON)
  target_compile_options(${target} PRIVATE
    -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor -Wold-style-cast
    -Wcast-align -Woverloaded-virtual -Wconversion -Wno-sign-conversion
    # GCC 12 reports false -Wrestrict positives inside std::string at -O3
    # (GCC bug 105651), and false -Wmaybe-uninitialized ones inside its own
    # AVX-512 intrinsics headers when Eigen's kernels are inlined.
    -Wno-restrict -Wno-maybe-uninitialized)
  if(NAVLAB_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
  if(NAVLAB_NATIVE)
    target_compile_options(${target} PUBLIC -march=native)
  endif()
  # Reproducible floating point: no fast-math. -fno-math-errno only stops
  # sqrt and friends from setting errno (nothing reads it), which lets the
  # ray-casting loops vectorise; results are unchanged.
  # -ffp-contract=off: no implicit fused multiply-adds, so every build type
  # (Release, the sanitizer build) computes the same numbers. Eigen kernels
  # use FMA explicitly and are unaffected.
  target_compile_options(${target} PUBLIC -fno-fast-math -fno-math-errno
                         -ffp-contract=off)
  if(NAVLAB_SANITIZE)
    target_compile_options(${target} PUBLIC
      -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all
      # Three of UBSan's checks cost a quarter of the Eigen-heavy units'
      # compile time (nn_test.cc: 200 -> 154 s), for which CI time buys more
      # tests. What is lost: null references and member calls on null that
      # touch no memory (ASan still stops at a null dereference), misaligned
      # scalar and unaligned-tolerant vector accesses (an aligned SIMD load
      # still faults), and pointer arithmetic that wraps. The rest of UBSan
      # (integer overflow, shifts, bounds, float casts, vptr, ...) stays on.
      -fno-sanitize=alignment,null,pointer-overflow
      # GCC 12 reports false -Wuninitialized inside its AVX-512 intrinsics
      # (Eigen's ptranspose) in this configuration only.
      -Wno-uninitialized)
    target_link_options(${target} PUBLIC -fsanitize=address,undefined)
  endif()
endfunction()

# The optimisation level of the test sources (tests/*_test.cc,
# plugins/*/*/*_test.cc, tests/testing/): they only drive the code under test,
# which keeps the build type's flags (-O3 in Release: the framework, the host
# and the plugins' objects, which a plugin's test links as they are and ahead
# of its own objects, so that the plugin's copies of shared inline functions
# are the ones linked). With -ffp-contract=off and no fast-math the
# optimisation level does not change a computed bit. Appended after the build
# type's flags, so it wins; not applied to Debug. docs/PERFORMANCE.md ("Build
# and test time") has the measurements.
if(NAVLAB_SANITIZE)
  set(navlab_test_optimize_default "")
else()
  set(navlab_test_optimize_default -O1)
endif()
set(NAVLAB_TEST_OPTIMIZE "${navlab_test_optimize_default}" CACHE STRING
  "Optimisation flag of the test sources (empty: the build type's)")

function(navlab_test_options target)
  if(NAVLAB_TEST_OPTIMIZE)
    target_compile_options(${target} PRIVATE
      $<$<CONFIG:Release,RelWithDebInfo,MinSizeRel>:${NAVLAB_TEST_OPTIMIZE}>
      # At -O1 GCC 12 reports false -Wuninitialized inside its AVX-512
      # intrinsics headers (Eigen's ptranspose: `__m512d __Y = __Y;`), on a
      # machine with AVX-512 (-march=native) only; a Debug build keeps the
      # warning.
      $<$<CONFIG:Release,RelWithDebInfo,MinSizeRel>:-Wno-uninitialized>)
  endif()
  # Eigen, GoogleTest and the standard library are ~170k lines in every test
  # unit: parsed once, into navlab_testing's precompiled header (the
  # top-level CMakeLists.txt), which every test shares.
  if(NAVLAB_TEST_PCH AND NOT target STREQUAL "navlab_testing")
    target_precompile_headers(${target} REUSE_FROM navlab_testing)
  endif()
endfunction()

# navlab_add_plugin(NAME KIND env|encoder|agent SOURCES a.cc ... [TEST t.cc ...])
#
# Builds plugin NAME as the shared library navlab_<kind>_<NAME>.so into the
# plugin folder, installs it, and (when tests are on) builds its unit test
# as <NAME>_test, linked against the plugin's sources.
function(navlab_add_plugin name)
  cmake_parse_arguments(ARG "NO_SANITIZER_TEST" "KIND" "SOURCES;TEST" ${ARGN})
  set(lib navlab_${ARG_KIND}_${name})
  # The sources are compiled once, for the plugin and its unit test (the
  # learning agents' translation units are the slowest of the build).
  add_library(${lib}_objects OBJECT ${ARG_SOURCES})
  navlab_target_options(${lib}_objects)
  target_link_libraries(${lib}_objects PRIVATE navlab::framework)
  add_library(${lib} MODULE $<TARGET_OBJECTS:${lib}_objects>)
  navlab_target_options(${lib})
  target_link_libraries(${lib} PRIVATE navlab::framework)
  set_target_properties(${lib} PROPERTIES
    PREFIX ""
    OUTPUT_NAME ${lib}
    LIBRARY_OUTPUT_DIRECTORY "${NAVLAB_PLUGIN_OUTPUT_DIR}"
    # lib/navlab/plugins/x.so finds lib/libnavlab.so once installed.
    INSTALL_RPATH "$ORIGIN/../..")
  install(TARGETS ${lib} LIBRARY DESTINATION "${NAVLAB_PLUGIN_SUBDIR}")
  set_property(GLOBAL APPEND PROPERTY NAVLAB_PLUGIN_TARGETS ${lib})
  # NO_SANITIZER_TEST: the unit test is too heavy to build twice (the
  # learning agents' Eigen-heavy double-precision gradient checks); under the
  # sanitizers their code still runs through the conformance suite.
  if(NAVLAB_BUILD_TESTS AND ARG_TEST AND NOT (NAVLAB_SANITIZE AND ARG_NO_SANITIZER_TEST))
    # The test links the plugin's objects directly, so it can reach internal
    # classes.
    add_executable(${name}_test ${ARG_TEST} $<TARGET_OBJECTS:${lib}_objects>)
    navlab_target_options(${name}_test)
    navlab_test_options(${name}_test)
    target_include_directories(${name}_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
    # for the tests that check the README against the declared parameters
    # (tests/testing/readme_check.h)
    target_compile_definitions(${name}_test PRIVATE
      NAVLAB_PLUGIN_README="${CMAKE_CURRENT_SOURCE_DIR}/README.md")
    target_link_libraries(${name}_test PRIVATE navlab::framework navlab::internal
                          navlab_testing GTest::gtest GTest::gmock GTest::gtest_main)
    gtest_discover_tests(${name}_test DISCOVERY_TIMEOUT 60)
  endif()
endfunction()
