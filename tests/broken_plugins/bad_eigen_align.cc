// Built with EIGEN_MAX_ALIGN_BYTES=16 (see tests/CMakeLists.txt): its Eigen
// objects would be laid out differently from the host's, so it is refused.
#include "minimal_env.h"

namespace {
navlab::PluginDescriptor Describe() {
  return navlab_test::MinimalDescriptor("bad_align");
}
}  // namespace

NAVLAB_REGISTER_PLUGIN(Describe)
