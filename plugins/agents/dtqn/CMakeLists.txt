navlab_add_plugin(dtqn KIND agent NO_SANITIZER_TEST
  SOURCES dtqn.cc
  TEST dtqn_test.cc)
