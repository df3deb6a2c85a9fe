# Framework-level tests: every tests/*_test.cc is one gtest executable linked
# against the framework. Per-plugin tests live in the plugin folders.
file(GLOB navlab_tests CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc")
foreach(src ${navlab_tests})
  get_filename_component(name ${src} NAME_WE)
  # The learning test checks learning, not memory safety: it runs in the
  # optimised build only (the sanitizers see the same code through the
  # conformance suite).
  if(NAVLAB_SANITIZE AND name STREQUAL "learning_test")
    continue()
  endif()
  add_executable(${name} ${src})
  navlab_target_options(${name})
  navlab_test_options(${name})
  target_link_libraries(${name} PRIVATE navlab::framework navlab::internal
                        navlab_testing GTest::gtest GTest::gmock GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    NAVLAB_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
    NAVLAB_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    NAVLAB_BINARY_DIR="${PROJECT_BINARY_DIR}"
    NAVLAB_PLUGIN_DIR="${NAVLAB_PLUGIN_OUTPUT_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
                       WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
endforeach()

# Cross-check of navlab/safetensors.h with Python: safetensors_test's
# PythonNumpyReadsWhatNavlabWrites runs scripts/safetensors_torch.py on a file
# it wrote, if this Python can import numpy; otherwise the test is skipped.
set(NAVLAB_PYTHON /usr/bin/python3 CACHE FILEPATH
    "Python with numpy for the safetensors cross-check")
execute_process(COMMAND ${NAVLAB_PYTHON} -c "import numpy"
                RESULT_VARIABLE navlab_numpy_status OUTPUT_QUIET ERROR_QUIET)
if(navlab_numpy_status EQUAL 0 AND TARGET safetensors_test)
  target_compile_definitions(safetensors_test PRIVATE
    NAVLAB_PYTHON="${NAVLAB_PYTHON}")
elseif(NOT navlab_numpy_status EQUAL 0)
  message(STATUS "${NAVLAB_PYTHON} cannot import numpy: the safetensors "
                 "Python cross-check is skipped (apt-get install python3-numpy)")
endif()

# The conformance and CLI tests load the real plugins: build them first.
get_property(plugin_targets GLOBAL PROPERTY NAVLAB_PLUGIN_TARGETS)
foreach(t conformance_test cli_test eval_test paper_trace_test learning_test bench_test export_test
          report_test
          resume_test config_fuzz_test loader_limits_test slurm_test)
  if(TARGET ${t} AND plugin_targets)
    add_dependencies(${t} ${plugin_targets} navlab)
  endif()
endforeach()

# Deliberately broken plugins (gz-plugin's BadPluginAPIVersion style), each
# in its own folder under test_plugins/ so that no default search finds them.
set(broken_dir "${PROJECT_BINARY_DIR}/test_plugins")
function(navlab_broken_plugin name src folder)
  add_library(${name} MODULE broken_plugins/${src})
  navlab_target_options(${name})
  target_link_libraries(${name} PRIVATE navlab::framework)
  set_target_properties(${name} PROPERTIES PREFIX "" OUTPUT_NAME ${name}
    LIBRARY_OUTPUT_DIRECTORY "${broken_dir}/${folder}")
  add_dependencies(plugins_test ${name})
  add_dependencies(cli_test ${name})
  add_dependencies(eval_test ${name})
endfunction()
navlab_broken_plugin(navlab_env_bad_api bad_api_version.cc bad_api)
navlab_broken_plugin(navlab_env_no_entry no_entry_point.cc no_entry)
navlab_broken_plugin(navlab_env_throwing throwing_factory.cc throwing)
navlab_broken_plugin(navlab_env_bad_align bad_eigen_align.cc bad_align)
target_compile_definitions(navlab_env_bad_align PRIVATE
  EIGEN_MAX_ALIGN_BYTES=16 EIGEN_MAX_STATIC_ALIGN_BYTES=16)
navlab_broken_plugin(navlab_env_dup_a duplicate_a.cc duplicate)
navlab_broken_plugin(navlab_env_dup_b duplicate_b.cc duplicate)
# Files that would end the host if it opened them in-process: the loader tries
# each in a child process first (registry.h). The symlink loops of the same
# tests are made at test time.
navlab_broken_plugin(navlab_env_abort_at_load abort_at_load.cc abort_at_load)
navlab_broken_plugin(navlab_env_segfault_at_load segfault_at_load.cc segfault_at_load)
navlab_broken_plugin(navlab_env_data_entry data_entry_point.cc data_entry)
target_compile_definitions(plugins_test PRIVATE NAVLAB_BROKEN_PLUGIN_DIR="${broken_dir}")

# `cmake --install` into a temporary prefix, then run the installed host.
add_test(NAME install_and_run
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install_test.sh
                 ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR})

# An experiment as a SLURM job array on a one-node cluster that the test
# starts on this machine (munged, slurmctld, slurmd; needs root and Debian's
# slurm-wlm and munge, which `scripts/dev.sh test` installs), with a task
# requeued mid-run, compared byte for byte with a local run. Exit code 77
# (skipped, saying why) where SLURM cannot start. Optimised build only: the
# sanitizers see the same code through the unit tests, and the test's trials
# are timed for it.
if(NOT NAVLAB_SANITIZE)
  add_test(NAME slurm_cluster
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/slurm/run_slurm_test.sh
                   $<TARGET_FILE:navlab>)
  set_tests_properties(slurm_cluster PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 240)
endif()

# Test-only plugins that work, for what the shipped ones do not show: an
# agent whose saved state the tests read (checkpoints, eval's Load). Loaded
# with --plugin-path ${PROJECT_BINARY_DIR}/test_plugins/agents.
add_library(navlab_agent_checkpoint_probe MODULE test_plugins/checkpoint_probe.cc)
navlab_target_options(navlab_agent_checkpoint_probe)
target_link_libraries(navlab_agent_checkpoint_probe PRIVATE navlab::framework)
set_target_properties(navlab_agent_checkpoint_probe PROPERTIES PREFIX ""
  OUTPUT_NAME navlab_agent_checkpoint_probe
  LIBRARY_OUTPUT_DIRECTORY "${PROJECT_BINARY_DIR}/test_plugins/agents")
add_dependencies(eval_test navlab_agent_checkpoint_probe)

# The report (framework/python/navlab_report; python3-matplotlib, -pandas,
# -scipy and chromium, which scripts/dev.sh test installs; a missing one
# fails the tests): its unit tests, an end-to-end report of a tiny run by the
# navlab under test, and that report rendered in headless Chromium. The unit
# tests (which run a fake navlab) and the browser test check the Python and
# the page, the same in both builds: they run in the optimised build only;
# the end-to-end test runs the navlab of each build.
add_test(NAME report_e2e
         COMMAND ${NAVLAB_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/report/report_e2e_test.py
                 --navlab $<TARGET_FILE:navlab> --work ${PROJECT_BINARY_DIR}/report_e2e)
set_tests_properties(report_e2e PROPERTIES FIXTURES_SETUP navlab_report_run TIMEOUT 900)
if(NOT NAVLAB_SANITIZE)
  add_test(NAME report_unit
           COMMAND ${NAVLAB_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/report/report_test.py)
  add_test(NAME report_browser
           COMMAND ${NAVLAB_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/report/report_browser_test.py
                   --work ${PROJECT_BINARY_DIR}/report_e2e)
  set_tests_properties(report_browser PROPERTIES FIXTURES_REQUIRED navlab_report_run)
  set_tests_properties(report_unit report_browser PROPERTIES TIMEOUT 900)
endif()
