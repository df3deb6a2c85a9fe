navlab_add_plugin(dtqn KIND agent
  SOURCES dtqn.cc
  TEST dtqn_test.cc)
