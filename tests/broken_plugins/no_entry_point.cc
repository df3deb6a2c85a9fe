// A shared library named like a plugin but exporting no entry point.
#include "minimal_env.h"

NAVLAB_PLUGIN_EXPORT int navlab_not_the_entry_point() { return 42; }
