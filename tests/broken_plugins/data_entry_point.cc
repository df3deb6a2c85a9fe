// Exports `navlab_plugin` as a variable (the PluginAbi itself) instead of the
// function NAVLAB_REGISTER_PLUGIN defines: calling it would jump into data.
// The host reads the symbol's type and refuses the file.
#include "minimal_env.h"

namespace {
const navlab::PluginDescriptor& Descriptor() {
  static const navlab::PluginDescriptor d =
      navlab_test::MinimalDescriptor("data_entry");
  return d;
}
}  // namespace

extern "C" {
__attribute__((visibility("default"))) navlab::PluginAbi navlab_plugin =
    NAVLAB_MAKE_PLUGIN_ABI(&Descriptor);
}
