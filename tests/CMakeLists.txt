# Framework-level tests: every tests/*_test.cc is one gtest executable linked
# against the framework. Per-plugin tests live in the plugin folders.
file(GLOB navlab_tests CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc")
foreach(src ${navlab_tests})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  navlab_target_options(${name})
  target_link_libraries(${name} PRIVATE navlab::framework navlab::internal
                        GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    NAVLAB_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
    NAVLAB_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    NAVLAB_BINARY_DIR="${PROJECT_BINARY_DIR}"
    NAVLAB_PLUGIN_DIR="${NAVLAB_PLUGIN_OUTPUT_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
                       WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
endforeach()
