navlab_add_plugin(drqn KIND agent
  SOURCES drqn.cc
  TEST drqn_test.cc)
