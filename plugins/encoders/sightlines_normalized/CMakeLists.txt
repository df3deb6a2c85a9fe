navlab_add_plugin(sightlines_normalized KIND encoder
  SOURCES sightlines_normalized.cc
  TEST sightlines_normalized_test.cc)
