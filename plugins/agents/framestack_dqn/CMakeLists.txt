navlab_add_plugin(framestack_dqn KIND agent NO_SANITIZER_TEST
  SOURCES framestack_dqn.cc
  TEST framestack_dqn_test.cc)
