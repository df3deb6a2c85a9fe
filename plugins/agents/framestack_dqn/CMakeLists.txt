navlab_add_plugin(framestack_dqn KIND agent NO_SANITIZER_TEST
  SOURCES framestack_dqn.cc
  TEST framestack_dqn_test.cc)
# the test checks the README's parameter table against the declared parameters
if(TARGET framestack_dqn_test)
  target_compile_definitions(framestack_dqn_test PRIVATE
    FRAMESTACK_DQN_README="${CMAKE_CURRENT_SOURCE_DIR}/README.md")
endif()
