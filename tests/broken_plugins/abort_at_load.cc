// A plugin whose static constructor calls std::abort() while the library is
// being loaded, before the host can check anything: the host tries every
// file in a child process first, so this one is skipped, not fatal.
#include <cstdlib>

#include "minimal_env.h"

namespace {

struct AbortAtLoad {
  AbortAtLoad() { std::abort(); }
};
const AbortAtLoad abort_at_load;

navlab::PluginDescriptor Describe() {
  return navlab_test::MinimalDescriptor("abort_at_load");
}

}  // namespace

NAVLAB_REGISTER_PLUGIN(Describe)
