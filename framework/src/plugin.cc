#include "navlab/plugin.h"

namespace navlab {

const char* PluginKindName(PluginKind kind) {
  switch (kind) {
    case PluginKind::kEnv: return "env";
    case PluginKind::kEncoder: return "encoder";
    case PluginKind::kAgent: return "agent";
  }
  return "?";
}

namespace {
const PluginDescriptor& NoDescriptor() {
  static const PluginDescriptor descriptor;
  return descriptor;
}
}  // namespace

const PluginAbi& HostAbi() {
  static const PluginAbi abi = NAVLAB_MAKE_PLUGIN_ABI(&NoDescriptor);
  return abi;
}

}  // namespace navlab
