# Builds lib/navlab/plugins/navlab_agent_template_agent.so (the plugin the host
# loads) and bin/template_agent_test (its unit test). After copying this
# folder, replace `template_agent` with your plugin's name in all three
# places.
navlab_add_plugin(template_agent KIND agent
  SOURCES template_agent.cc
  TEST template_agent_test.cc)
