// Exports an entry point that claims API version 999: refused at load.
#include "minimal_env.h"

namespace {
const navlab::PluginDescriptor& Descriptor() {
  static const navlab::PluginDescriptor d =
      navlab_test::MinimalDescriptor("bad_api");
  return d;
}
}  // namespace

NAVLAB_PLUGIN_EXPORT const navlab::PluginAbi* navlab_plugin() {
  static navlab::PluginAbi abi = NAVLAB_MAKE_PLUGIN_ABI(&Descriptor);
  abi.api_version = 999;
  return &abi;
}
