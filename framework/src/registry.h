// The plugin registry: finds, loads and checks plugin libraries, and creates
// plugin objects that keep their library loaded for as long as they live.
//
// Finding and loading are separate, so that a broken file stops only the
// commands that need it: Find*/AddDirectory list the `navlab_*.so` files
// (and skip, with the reason, entries that cannot be plugin files: symlink
// loops, dangling links, FIFOs, folders); Load opens only the plugins a
// command names, LoadAll every file (`navlab plugins`, `describe`, `bench`).
// The files are first opened in a child process (one fork, the files in the
// order the host loads them), so that a library that crashes or hangs while
// it is loaded (a static constructor calling abort(), a segfault, exit()) is
// skipped with the reason instead of ending the host; after such a file a new
// child goes on with the next one. Where no child can be started (a process
// limit), the host opens the files itself, unprotected, as it always did.
#ifndef NAVLAB_SRC_REGISTRY_H_
#define NAVLAB_SRC_REGISTRY_H_

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "navlab/plugin.h"

namespace navlab {

struct Experiment;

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

// A plugin file that was not loaded, and why.
struct NAVLAB_API LoadFailure {
  std::filesystem::path file;
  std::string reason;  // what is wrong, without the file name
  std::string hint;    // what to do about it; may be empty

  // "plugin FILE refused: REASON" and the hint on a line of its own.
  std::string Message() const;
};

// LoadFile refused a file.
class NAVLAB_API PluginLoadError : public PluginError {
 public:
  explicit PluginLoadError(LoadFailure failure);
  const LoadFailure& failure() const { return failure_; }

 private:
  LoadFailure failure_;
};

// A plugin a command needs: its kind and name.
struct PluginRef {
  PluginKind kind = PluginKind::kEnv;
  std::string name;
};

class NAVLAB_API Registry {
 public:
  // The folders searched by default, in order: the plugin folder next to the
  // running executable (../lib/navlab/plugins, the same in the build tree and
  // after `cmake --install`), then every folder of NAVLAB_PLUGIN_PATH
  // (colon-separated).
  static std::vector<std::filesystem::path> DefaultSearchPath();

  // A registry that knows the plugin files of `extra_dirs` (the host's
  // --plugin-path; a folder that does not exist is a UsageError) and of
  // DefaultSearchPath(), in that order, and has loaded none of them.
  static Registry FindDefault(
      const std::vector<std::filesystem::path>& extra_dirs = {});
  // FindDefault(extra_dirs), then LoadAll().
  static Registry LoadDefault(
      const std::vector<std::filesystem::path>& extra_dirs = {});

  // Adds the `navlab_*.so` entries of `dir` (not recursive) to the files
  // known, in name order, and loads none. An entry that cannot be a plugin
  // file (a symlink loop, a dangling symlink, a folder, a FIFO, one that
  // cannot be read) is skipped: recorded in load_errors() with the reason. A
  // missing folder is ignored. A file reached twice (two folders, links) is
  // known once.
  void AddDirectory(const std::filesystem::path& dir);
  // AddDirectory(dir), then LoadAll().
  void LoadDirectory(const std::filesystem::path& dir);

  // Loads every known file not tried yet, first in a child process:
  // one that fails (refused, crashed, exited or hung while loading) is
  // skipped and recorded in load_errors(), so one broken file does not hide
  // the others. Two plugins with one name are an error naming both files
  // (DuplicatePluginError).
  void LoadAll();
  // Loads the plugins `needed` names: for each, the known files named
  // navlab_<kind>_<name>.so (as navlab_add_plugin names them), tried as in
  // LoadAll. A plugin not found that way (a file named otherwise, a typo:
  // "did you mean" needs every name) makes it LoadAll(). A file that fails is
  // recorded, not reported to on_skip; Get() of its plugin says why.
  void Load(const std::vector<PluginRef>& needed);
  // Load() of every plugin the trials of `experiment` name.
  void LoadFor(const Experiment& experiment);

  // Loads one plugin library in this process; throws PluginLoadError saying
  // why it is refused (it cannot be opened, no entry point or one that is no
  // function, API version, descriptor size or alignment, Eigen version or
  // alignment, build flags: each naming both sides), or DuplicatePluginError
  // if a plugin of that name is already loaded from another file. A library
  // that crashes while it is opened takes the process with it: LoadAll and
  // Load try every file in a child process first.
  const LoadedPlugin& LoadFile(const std::filesystem::path& file);

  // Called with every file skipped from now on, except those Load() needed
  // (their error comes from Get()): the host prints a warning.
  void set_on_skip(std::function<void(const LoadFailure&)> on_skip) {
    on_skip_ = std::move(on_skip);
  }

  // The plugin called `name`, or null.
  const LoadedPlugin* Find(const std::string& name) const;

  // The plugin called `name` of kind `kind`; otherwise a ConfigError located
  // at `where`: why its file could not be loaded, or "did you mean" and a
  // hint to `navlab plugins`.
  const LoadedPlugin& Get(const std::string& name, PluginKind kind,
                          const SourceLocation& where = {}) const;

  // All loaded plugins, sorted by kind then name; only `kind` if given.
  std::vector<const LoadedPlugin*> List(
      std::optional<PluginKind> kind = std::nullopt) const;

  // Files that were skipped, with the reason, in the order found.
  const std::vector<LoadFailure>& load_errors() const { return load_errors_; }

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
  // A `navlab_*.so` file found by AddDirectory.
  struct Candidate {
    std::filesystem::path file;
    uint64_t device = 0, inode = 0;  // identity, for files reached twice
    bool tried = false;              // loaded, or skipped
  };

  // Tries candidates_[i] for each i, in order: in a child first, then here.
  // `report`: failures go to on_skip_ too.
  void LoadCandidates(const std::vector<size_t>& indices, bool report);
  void Skip(LoadFailure failure, bool report);
  // The failure of the file navlab_<kind>_<name>.so, or null.
  const LoadFailure* FailureOf(PluginKind kind, const std::string& name) const;

  std::vector<Candidate> candidates_;
  std::map<std::string, LoadedPlugin> plugins_;
  std::vector<LoadFailure> load_errors_;
  std::function<void(const LoadFailure&)> on_skip_;
};

// Resolves the user values for plugin `name` against its declared parameters.
NAVLAB_API ParamSet ResolvePluginParams(const Registry& registry, const std::string& name,
                             PluginKind kind,
                             const std::map<std::string, UserValue>& user,
                             const SourceLocation& where = {});

}  // namespace navlab

#endif  // NAVLAB_SRC_REGISTRY_H_
