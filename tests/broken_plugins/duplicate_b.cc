// One of two plugins in one folder that both call themselves "duplicate".
#include "minimal_env.h"

namespace {
navlab::PluginDescriptor Describe() {
  return navlab_test::MinimalDescriptor("duplicate");
}
}  // namespace

NAVLAB_REGISTER_PLUGIN(Describe)
