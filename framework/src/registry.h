// The plugin registry: finds, loads and checks plugin libraries, and creates
// plugin objects that keep their library loaded for as long as they live.
#ifndef NAVLAB_SRC_REGISTRY_H_
#define NAVLAB_SRC_REGISTRY_H_

#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "navlab/plugin.h"

namespace navlab {

// A loaded plugin: its descriptor, the file it came from and the library
// handle (type-erased so this header does not need Boost).
struct NAVLAB_API LoadedPlugin {
  const PluginDescriptor* descriptor = nullptr;
  std::filesystem::path file;
  std::shared_ptr<void> library;
};

// Two plugin files declare the same name.
class NAVLAB_API DuplicatePluginError : public PluginError {
 public:
  using PluginError::PluginError;
};

class NAVLAB_API Registry {
 public:
  // The folders searched by default, in order: the plugin folder next to the
  // running executable (../lib/navlab/plugins, the same in the build tree and
  // after `cmake --install`), then every folder of NAVLAB_PLUGIN_PATH
  // (colon-separated).
  static std::vector<std::filesystem::path> DefaultSearchPath();

  // A registry loaded from DefaultSearchPath() plus `extra_dirs` (the host's
  // --plugin-path), which come first.
  static Registry LoadDefault(
      const std::vector<std::filesystem::path>& extra_dirs = {});

  // Loads every `navlab_*.so` in `dir` (not recursive). A file that fails to
  // load is recorded in load_errors() and skipped, so one broken plugin does
  // not hide the others; a missing folder is ignored. Two plugins with one
  // name are an error naming both files (DuplicatePluginError).
  void LoadDirectory(const std::filesystem::path& dir);

  // Loads one plugin library; throws PluginError saying why it is refused
  // (no entry point, API version, descriptor size or alignment, Eigen
  // version or alignment, build flags: each naming both sides), or if a
  // plugin of that name is already loaded from another file.
  const LoadedPlugin& LoadFile(const std::filesystem::path& file);

  // The plugin called `name`, or null.
  const LoadedPlugin* Find(const std::string& name) const;

  // The plugin called `name` of kind `kind`; otherwise a ConfigError located
  // at `where` with "did you mean" and a hint to `navlab plugins`.
  const LoadedPlugin& Get(const std::string& name, PluginKind kind,
                          const SourceLocation& where = {}) const;

  // All plugins, sorted by kind then name; only `kind` if given.
  std::vector<const LoadedPlugin*> List(
      std::optional<PluginKind> kind = std::nullopt) const;

  // Files that were skipped by LoadDirectory, with the reason.
  const std::vector<std::string>& load_errors() const { return load_errors_; }

  // Create plugin objects. Parameters must be resolved already (see
  // ResolveParams). Exceptions from the plugin's factory are rethrown as
  // copies made by the host (a ConfigError from ParamSet::Invalid keeps exit
  // code 2); anything else becomes a PluginError naming the plugin.
  std::shared_ptr<Environment> MakeEnv(const std::string& name,
                                       const ParamSet& params,
                                       const EnvContext& context) const;
  std::shared_ptr<ObservationEncoder> MakeEncoder(
      const std::string& name, const ParamSet& params,
      const EncoderContext& context) const;
  std::shared_ptr<Agent> MakeAgent(const std::string& name,
                                   const ParamSet& params,
                                   const AgentContext& context) const;

 private:
  std::map<std::string, LoadedPlugin> plugins_;
  std::vector<std::string> load_errors_;
};

// Resolves the user values for plugin `name` against its declared parameters.
NAVLAB_API ParamSet ResolvePluginParams(const Registry& registry, const std::string& name,
                             PluginKind kind,
                             const std::map<std::string, UserValue>& user,
                             const SourceLocation& where = {});

}  // namespace navlab

#endif  // NAVLAB_SRC_REGISTRY_H_
