// Symbol visibility. Everything is built with -fvisibility=hidden; the
// framework library exports its public API with NAVLAB_API and each plugin
// exports exactly one entry point with NAVLAB_PLUGIN_EXPORT.
#ifndef NAVLAB_EXPORT_H_
#define NAVLAB_EXPORT_H_

#define NAVLAB_API __attribute__((visibility("default")))
#define NAVLAB_PLUGIN_EXPORT extern "C" __attribute__((visibility("default")))

#endif  // NAVLAB_EXPORT_H_
