navlab_add_plugin(drqn KIND agent NO_SANITIZER_TEST
  SOURCES drqn.cc
  TEST drqn_test.cc)
