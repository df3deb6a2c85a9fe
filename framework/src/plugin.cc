#include "navlab/plugin.h"

#include <fmt/format.h>

namespace navlab {

void Agent::Reconfigure(const ParamSet& params) {
  throw PluginError(fmt::format(
      "agent `{}` declares per-phase parameters but does not implement "
      "Agent::Reconfigure",
      params.owner()));
}

const char* ShapeName(ArenaGeometry::Shape shape) {
  switch (shape) {
    case ArenaGeometry::Shape::kCircle: return "circle";
    case ArenaGeometry::Shape::kSquare: return "square";
    case ArenaGeometry::Shape::kUnknown: break;
  }
  return "unknown";
}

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
