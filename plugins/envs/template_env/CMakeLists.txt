# Builds lib/navlab/plugins/navlab_env_template_env.so (the plugin the host
# loads) and bin/template_env_test (its unit test). After copying this
# folder, replace `template_env` with your plugin's name in all three places.
navlab_add_plugin(template_env KIND env
  SOURCES template_env.cc
  TEST template_env_test.cc)
