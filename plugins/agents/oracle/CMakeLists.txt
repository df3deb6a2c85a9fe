navlab_add_plugin(oracle KIND agent
  SOURCES oracle.cc
  TEST oracle_test.cc)
