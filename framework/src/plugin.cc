#include "navlab/plugin.h"

#include <fmt/format.h>

namespace navlab {

void Agent::Reconfigure(const ParamSet& params) {
  throw PluginError(fmt::format(
      "agent `{}` declares per-phase parameters but does not implement "
      "Agent::Reconfigure",
      params.owner()));
}

namespace {
[[noreturn]] void NotResumable(const char* kind) {
  throw NotResumableError(fmt::format(
      "the {} does not implement SaveState/LoadState (navlab/state.h)", kind));
}
}  // namespace

void Agent::SaveState(StateWriter&) const { NotResumable("agent"); }
void Agent::LoadState(const StateReader&) { NotResumable("agent"); }
void Environment::SaveState(StateWriter&) const { NotResumable("environment"); }
void Environment::LoadState(const StateReader&) { NotResumable("environment"); }
void ObservationEncoder::SaveState(StateWriter&) const { NotResumable("encoder"); }
void ObservationEncoder::LoadState(const StateReader&) { NotResumable("encoder"); }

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
