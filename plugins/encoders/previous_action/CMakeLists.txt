navlab_add_plugin(previous_action KIND encoder
  SOURCES previous_action.cc
  TEST previous_action_test.cc)

# The chain test loads the built sightlines_normalized plugin through its
# entry point, as the host does.
if(TARGET previous_action_test)
  add_dependencies(previous_action_test navlab_encoder_sightlines_normalized)
  target_compile_definitions(previous_action_test PRIVATE
    NAVLAB_PLUGIN_DIR="${NAVLAB_PLUGIN_OUTPUT_DIR}")
  target_link_libraries(previous_action_test PRIVATE ${CMAKE_DL_LIBS})
endif()
