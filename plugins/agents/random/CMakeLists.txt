navlab_add_plugin(random KIND agent
  SOURCES random.cc
  TEST random_test.cc)
