// A plugin whose static constructor writes through a null pointer while the
// library is being loaded (SIGSEGV; under AddressSanitizer its report and
// exit code 1).
#include <cstdint>

#include "minimal_env.h"

namespace {

// volatile: the compiler cannot see the null, so it emits the store
volatile std::uintptr_t no_address = 0;

struct SegfaultAtLoad {
  SegfaultAtLoad() { *reinterpret_cast<volatile int*>(no_address) = 1; }
};
const SegfaultAtLoad segfault_at_load;

navlab::PluginDescriptor Describe() {
  return navlab_test::MinimalDescriptor("segfault_at_load");
}

}  // namespace

NAVLAB_REGISTER_PLUGIN(Describe)
