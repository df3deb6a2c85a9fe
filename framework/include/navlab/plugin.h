// Plugin descriptors and the registration macro.
//
// A plugin is a shared library that exports exactly one symbol,
// `navlab_plugin`, returning a PluginAbi: a plain struct the host checks
// before it touches anything else (API version, the size and alignment of
// PluginDescriptor, the Eigen version and alignment settings, the compiler and
// ABI-relevant flags). Only when all of them match does the host call
// `descriptor()` to get the PluginDescriptor: name, kind, summary, declared
// parameters, presets and the factory.
//
// Writing a plugin:
//
//   navlab::PluginDescriptor Describe() {
//     navlab::PluginDescriptor d;
//     d.name = "my_env";
//     d.kind = navlab::PluginKind::kEnv;
//     d.summary = "A one-line summary.";
//     d.params = {navlab::FloatParam("radius", 10.0).Unit("pool units")
//                     .Min(0.1).Doc("Radius of the pool.")};
//     d.make_env = [](const navlab::ParamSet& p, const navlab::EnvContext& c) {
//       return std::make_unique<MyEnv>(p, c);
//     };
//     return d;
//   }
//   NAVLAB_REGISTER_PLUGIN(Describe)
//
// See plugins/*/template_* for complete, commented examples.
#ifndef NAVLAB_PLUGIN_H_
#define NAVLAB_PLUGIN_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "navlab/agent.h"
#include "navlab/encoder.h"
#include "navlab/environment.h"
#include "navlab/export.h"
#include "navlab/internals.h"
#include "navlab/params.h"

namespace navlab {

// Bumped on every change of an interface in navlab/ that breaks plugins.
inline constexpr uint32_t kApiVersion = 5;
// The symbol every plugin library exports.
inline constexpr const char* kPluginEntryPoint = "navlab_plugin";

enum class PluginKind { kEnv, kEncoder, kAgent };
// "env", "encoder", "agent".
NAVLAB_API const char* PluginKindName(PluginKind kind);

// What an environment factory receives besides its parameters.
struct NAVLAB_API EnvContext {
  // Seed of the trial's "env" stream: per-trial draws (platform position).
  uint64_t seed = 0;
};

// What an encoder factory receives besides its parameters.
struct NAVLAB_API EncoderContext {
  // Layout of the encoder's input: the environment's observation, or the
  // output of the encoder before it in the chain.
  ObservationSpec input;
  // The environment the chain encodes for.
  const EnvSpec* env = nullptr;
};

// What an agent factory receives besides its parameters.
struct NAVLAB_API AgentContext {
  // Layout of the observations the agent gets (the encoder chain's output).
  ObservationSpec observation;
  // The environment (number of actions, episode limit, privileged params).
  const EnvSpec* env = nullptr;
  // Seeds of the trial's "agent" and "exploration" streams.
  uint64_t seed = 0;
  uint64_t exploration_seed = 0;
  // Threads the agent may use for its own computation: the runner gives a
  // trial's agent the cores that no other trial uses (navlab run --jobs).
  // Results must not depend on it (the conformance suite compares 1 and 2).
  int num_threads = 1;
};

using EnvFactory = std::function<std::unique_ptr<Environment>(
    const ParamSet&, const EnvContext&)>;
using EncoderFactory = std::function<std::unique_ptr<ObservationEncoder>(
    const ParamSet&, const EncoderContext&)>;
using AgentFactory =
    std::function<std::unique_ptr<Agent>(const ParamSet&, const AgentContext&)>;

// Everything the host knows about a plugin. Exactly the factory matching
// `kind` is set.
struct NAVLAB_API PluginDescriptor {
  std::string name;     // unique, snake_case: the name used in TOML files
  PluginKind kind = PluginKind::kEnv;
  std::string summary;  // one line, shown by `navlab plugins`
  std::vector<ParamSpec> params;
  std::vector<Preset> presets;  // selected by a string parameter `preset`
  EnvFactory make_env;
  EncoderFactory make_encoder;
  AgentFactory make_agent;
  // Agents: the internals Agent::SetRecorder reports (navlab/internals.h);
  // `navlab eval --attention` / `--hidden` need them. Default: none.
  InternalsKinds records;
};

// Compiler and ABI-relevant settings, identical for the host and every
// plugin built with navlab's CMake function; a plugin built otherwise
// (another compiler, sanitizers, debug containers, other vector extensions)
// is refused at load.
#if defined(__SANITIZE_ADDRESS__)
#define NAVLAB_ABI_ASAN " asan"
#else
#define NAVLAB_ABI_ASAN ""
#endif
#if defined(_GLIBCXX_DEBUG)
#define NAVLAB_ABI_GLIBCXX_DEBUG " glibcxx-debug"
#else
#define NAVLAB_ABI_GLIBCXX_DEBUG ""
#endif
#if defined(__AVX512F__)
#define NAVLAB_ABI_SIMD " avx512f"
#elif defined(__AVX__)
#define NAVLAB_ABI_SIMD " avx"
#else
#define NAVLAB_ABI_SIMD " sse"
#endif
#define NAVLAB_ABI_FLAGS \
  ("gcc " __VERSION__ NAVLAB_ABI_SIMD NAVLAB_ABI_ASAN NAVLAB_ABI_GLIBCXX_DEBUG)

// The first thing the host reads from a plugin. Plain data: its first three
// fields keep their offsets in every API version.
struct PluginAbi {
  uint32_t magic;        // kPluginMagic
  uint32_t api_version;  // kApiVersion
  uint32_t abi_size;     // sizeof(PluginAbi)
  uint32_t descriptor_size;
  uint32_t descriptor_align;
  uint32_t eigen_version;  // world * 10000 + major * 100 + minor
  uint32_t eigen_max_align_bytes;
  uint32_t eigen_max_static_align_bytes;
  const char* build_flags;  // NAVLAB_ABI_FLAGS
  // Builds the descriptor. May throw; the host reports it naming the file.
  const PluginDescriptor& (*descriptor)();
};
inline constexpr uint32_t kPluginMagic = 0x4E41564Cu;  // "NAVL"

// The PluginAbi describing the translation unit that evaluates it.
#define NAVLAB_MAKE_PLUGIN_ABI(descriptor_fn)                  \
  ::navlab::PluginAbi {                                                      \
    ::navlab::kPluginMagic, ::navlab::kApiVersion,                           \
        static_cast<uint32_t>(sizeof(::navlab::PluginAbi)),                  \
        static_cast<uint32_t>(sizeof(::navlab::PluginDescriptor)),           \
        static_cast<uint32_t>(alignof(::navlab::PluginDescriptor)),          \
        static_cast<uint32_t>(EIGEN_WORLD_VERSION * 10000 +                  \
                              EIGEN_MAJOR_VERSION * 100 +                    \
                              EIGEN_MINOR_VERSION),                          \
        static_cast<uint32_t>(EIGEN_MAX_ALIGN_BYTES),                        \
        static_cast<uint32_t>(EIGEN_MAX_STATIC_ALIGN_BYTES), NAVLAB_ABI_FLAGS, \
        descriptor_fn                                          \
  }

// Exports the plugin entry point. `describe` is a function returning a
// PluginDescriptor; it is called once, on first use.
#define NAVLAB_REGISTER_PLUGIN(describe)                                    \
  namespace {                                                               \
  const ::navlab::PluginDescriptor& NavlabPluginDescriptor() {              \
    static const ::navlab::PluginDescriptor descriptor = describe();        \
    return descriptor;                                                      \
  }                                                                         \
  }                                                                         \
  NAVLAB_PLUGIN_EXPORT const ::navlab::PluginAbi* navlab_plugin() {         \
    static const ::navlab::PluginAbi abi =                                  \
        NAVLAB_MAKE_PLUGIN_ABI(&NavlabPluginDescriptor);         \
    return &abi;                                                            \
  }

// The host's own PluginAbi, for comparison at load.
NAVLAB_API const PluginAbi& HostAbi();

}  // namespace navlab

#endif  // NAVLAB_PLUGIN_H_
