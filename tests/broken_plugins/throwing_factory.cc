// A plugin that loads fine but whose factory throws.
#include <stdexcept>

#include "minimal_env.h"

namespace {
navlab::PluginDescriptor Describe() {
  navlab::PluginDescriptor d = navlab_test::MinimalDescriptor("throwing");
  d.make_env = [](const navlab::ParamSet&, const navlab::EnvContext&)
      -> std::unique_ptr<navlab::Environment> {
    throw std::runtime_error("the factory exploded");
  };
  return d;
}
}  // namespace

NAVLAB_REGISTER_PLUGIN(Describe)
