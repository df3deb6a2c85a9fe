// Every test binary links this file (the navlab_testing object library, so
// the initializer is never dropped): `navlab run`, in-process or spawned by
// a test, makes no HTML report (NAVLAB_NO_REPORT, docs/experiments.md), so
// that the many runs of the tests do not each start Python. A test of the
// report itself unsets it (see ScopedReport in cli_test.cc).
#include <cstdlib>

namespace {

const bool kNoReport = [] {
  setenv("NAVLAB_NO_REPORT", "1", /*overwrite=*/0);
  return true;
}();

}  // namespace
