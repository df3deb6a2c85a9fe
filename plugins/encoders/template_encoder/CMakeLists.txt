# Builds lib/navlab/plugins/navlab_encoder_template_encoder.so (the plugin the
# host loads) and bin/template_encoder_test (its unit test). After copying
# this folder, replace `template_encoder` with your plugin's name in all
# three places.
navlab_add_plugin(template_encoder KIND encoder
  SOURCES template_encoder.cc
  TEST template_encoder_test.cc)
