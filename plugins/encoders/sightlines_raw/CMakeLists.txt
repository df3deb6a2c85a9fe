navlab_add_plugin(sightlines_raw KIND encoder
  SOURCES sightlines_raw.cc
  TEST sightlines_raw_test.cc)
