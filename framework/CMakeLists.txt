# The framework library: the public API plugins link against
# (include/navlab/) and the private machinery of the host (src/).
add_library(navlab_framework SHARED
  src/error.cc
  src/io.cc
  src/state.cc
  src/safetensors.cc
  src/params.cc
  src/maze.cc
  src/measures.cc
  src/plugin.cc
  src/registry.cc
  src/config.cc
  src/runner.cc
  src/run_folder.cc
  src/validate.cc
  src/output.cc
  src/eval.cc
  src/csv_reader.cc
  src/run_summary.cc
  src/report.cc
  src/track_export.cc
  src/cli.cc
  src/slurm.cc
  src/bench.cc
  src/rl/replay.cc
  src/rl/dqn.cc
  src/nn/gemm.cc
  src/nn/helper_thread.cc
)
add_library(navlab::framework ALIAS navlab_framework)
navlab_target_options(navlab_framework)
target_include_directories(navlab_framework PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(navlab_framework
  PUBLIC Eigen3::Eigen
  PRIVATE Boost::headers tomlplusplus::tomlplusplus fmt::fmt Threads::Threads ${CMAKE_DL_LIBS})
# Boost.DLL on std::filesystem: no Boost.Filesystem library needed.
target_compile_definitions(navlab_framework PRIVATE BOOST_DLL_USE_STD_FS)
if(NAVLAB_HAVE_ONEDNN)
  target_include_directories(navlab_framework PRIVATE ${NAVLAB_DNNL_INCLUDE_DIR})
  target_link_libraries(navlab_framework PRIVATE ${NAVLAB_DNNL_LIBRARY} ${NAVLAB_GOMP_LIBRARY})
  target_compile_definitions(navlab_framework PRIVATE NAVLAB_HAVE_ONEDNN=1)
else()
  target_compile_definitions(navlab_framework PRIVATE NAVLAB_HAVE_ONEDNN=0)
endif()
# Eigen's matrix products take their packing buffers from the heap above this
# many bytes (default 128 KiB); the weight gradients of a training step (B*L
# deep products) need ~1.5 MiB at L = 45. On the stack (threads have 8 MiB),
# a training step makes no allocation at all. Every target that links the
# framework inherits the definition.
target_compile_definitions(navlab_framework PUBLIC EIGEN_STACK_ALLOCATION_LIMIT=4194304)
target_compile_definitions(navlab_framework PRIVATE
  NAVLAB_VERSION="${PROJECT_VERSION}"
  NAVLAB_PLUGIN_SUBDIR="${NAVLAB_PLUGIN_SUBDIR}"
  NAVLAB_PYTHON_SUBDIR="${NAVLAB_PYTHON_SUBDIR}"
  NAVLAB_BIN_SUBDIR="${CMAKE_INSTALL_BINDIR}")
set_target_properties(navlab_framework PROPERTIES OUTPUT_NAME navlab)
install(TARGETS navlab_framework LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/navlab DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})

# Host-side headers (registry, config, runner) for the host and the tests;
# plugins see only include/navlab/.
add_library(navlab_internal INTERFACE)
add_library(navlab::internal ALIAS navlab_internal)
target_include_directories(navlab_internal INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(navlab_internal INTERFACE tomlplusplus::tomlplusplus fmt::fmt)

# The host: thin; parses the command line and hands over to the framework.
add_executable(navlab host/main.cc)
navlab_target_options(navlab)
target_link_libraries(navlab PRIVATE navlab::framework navlab::internal)
set_target_properties(navlab PROPERTIES
  INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
install(TARGETS navlab RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# The report's Python package (`navlab report`): a link to the sources in the
# build tree's share/navlab/python (so an edit needs no build), a copy once
# installed. The host finds it relative to its own location, as the plugins;
# the package finds docs/measures.md in share/navlab/docs beside it.
set(navlab_share_dir "${PROJECT_BINARY_DIR}/${CMAKE_INSTALL_DATADIR}/navlab")
add_custom_target(navlab_report_package
  COMMAND ${CMAKE_COMMAND} -E make_directory "${navlab_share_dir}/python" "${navlab_share_dir}/docs"
  COMMAND ${CMAKE_COMMAND} -E create_symlink
          "${CMAKE_CURRENT_SOURCE_DIR}/python/navlab_report" "${navlab_share_dir}/python/navlab_report"
  COMMAND ${CMAKE_COMMAND} -E create_symlink
          "${PROJECT_SOURCE_DIR}/docs/measures.md" "${navlab_share_dir}/docs/measures.md")
add_dependencies(navlab navlab_report_package)
install(DIRECTORY python/navlab_report DESTINATION "${NAVLAB_PYTHON_SUBDIR}"
        PATTERN __pycache__ EXCLUDE)
install(FILES "${PROJECT_SOURCE_DIR}/docs/measures.md"
        DESTINATION "${CMAKE_INSTALL_DATADIR}/navlab/docs")
