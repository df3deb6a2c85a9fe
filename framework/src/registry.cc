#include "registry.h"

#include <fmt/format.h>

#include <algorithm>
#include <boost/dll/runtime_symbol_info.hpp>
#include <boost/dll/shared_library.hpp>
#include <cstdlib>

namespace navlab {

namespace fs = std::filesystem;

std::vector<fs::path> Registry::DefaultSearchPath() {
  std::vector<fs::path> dirs;
  std::error_code ec;
  const fs::path exe = boost::dll::program_location(ec);
  if (!ec) {
    // bin/navlab -> lib/navlab/plugins, in the build tree and installed.
    dirs.push_back(exe.parent_path().parent_path() / NAVLAB_PLUGIN_SUBDIR);
  }
  if (const char* env = std::getenv("NAVLAB_PLUGIN_PATH")) {
    std::string paths = env;
    size_t start = 0;
    while (start <= paths.size()) {
      const size_t end = std::min(paths.find(':', start), paths.size());
      if (end > start) dirs.emplace_back(paths.substr(start, end - start));
      start = end + 1;
    }
  }
  return dirs;
}

Registry Registry::LoadDefault(const std::vector<fs::path>& extra_dirs) {
  Registry registry;
  for (const auto& dir : extra_dirs) {
    if (!fs::is_directory(dir)) {
      throw UsageError(fmt::format(
          "plugin folder {} does not exist (given with --plugin-path)",
          dir.string()));
    }
    registry.LoadDirectory(dir);
  }
  for (const auto& dir : DefaultSearchPath()) registry.LoadDirectory(dir);
  return registry;
}

void Registry::LoadDirectory(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return;
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (entry.is_regular_file() && name.rfind("navlab_", 0) == 0 &&
        entry.path().extension() == ".so") {
      files.push_back(entry.path());
    }
  }
  std::sort(files.begin(), files.end());
  for (const auto& file : files) {
    // The same file reached through two search-path entries is loaded once.
    bool seen = false;
    for (const auto& [name, plugin] : plugins_) {
      if (fs::equivalent(plugin.file, file, ec)) seen = true;
    }
    if (seen) continue;
    try {
      LoadFile(file);
    } catch (const DuplicatePluginError&) {
      throw;  // ambiguous names are fatal
    } catch (const PluginError& e) {
      load_errors_.push_back(e.what());  // a broken file is skipped
    }
  }
}

namespace {

std::string EigenVersionString(uint32_t v) {
  return fmt::format("{}.{}.{}", v / 10000, (v / 100) % 100, v % 100);
}

// Checks a plugin's PluginAbi against the host's; throws naming both sides.
void CheckAbi(const fs::path& file, const PluginAbi& abi) {
  const PluginAbi& host = HostAbi();
  auto refuse = [&](const std::string& what, const std::string& plugin_side,
                    const std::string& host_side, const std::string& hint) {
    throw PluginError(fmt::format(
        "plugin {} refused: {} mismatch (plugin: {}, host: {})\n  hint: {}",
        file.string(), what, plugin_side, host_side, hint));
  };
  const std::string rebuild =
      "rebuild the plugin against this navlab with navlab_add_plugin() "
      "(same compiler and flags as the host)";
  if (abi.magic != kPluginMagic) {
    refuse("entry point", fmt::format("magic {:#x}", abi.magic),
           fmt::format("magic {:#x}", kPluginMagic),
           "the library exports `navlab_plugin` but it is not a navlab "
           "plugin entry point");
  }
  if (abi.api_version != host.api_version) {
    refuse("API version", std::to_string(abi.api_version),
           std::to_string(host.api_version), rebuild);
  }
  if (abi.abi_size != host.abi_size) {
    refuse("PluginAbi size", std::to_string(abi.abi_size),
           std::to_string(host.abi_size), rebuild);
  }
  if (abi.descriptor_size != host.descriptor_size ||
      abi.descriptor_align != host.descriptor_align) {
    refuse("PluginDescriptor size/alignment",
           fmt::format("{}/{}", abi.descriptor_size, abi.descriptor_align),
           fmt::format("{}/{}", host.descriptor_size, host.descriptor_align),
           rebuild);
  }
  if (abi.eigen_version != host.eigen_version) {
    refuse("Eigen version", EigenVersionString(abi.eigen_version),
           EigenVersionString(host.eigen_version), rebuild);
  }
  if (abi.eigen_max_align_bytes != host.eigen_max_align_bytes ||
      abi.eigen_max_static_align_bytes != host.eigen_max_static_align_bytes) {
    refuse("Eigen alignment (EIGEN_MAX_ALIGN_BYTES/EIGEN_MAX_STATIC_ALIGN_BYTES)",
           fmt::format("{}/{}", abi.eigen_max_align_bytes,
                       abi.eigen_max_static_align_bytes),
           fmt::format("{}/{}", host.eigen_max_align_bytes,
                       host.eigen_max_static_align_bytes),
           rebuild);
  }
  const std::string plugin_flags = abi.build_flags ? abi.build_flags : "";
  if (plugin_flags != host.build_flags) {
    refuse("build flags", "\"" + plugin_flags + "\"",
           fmt::format("\"{}\"", host.build_flags), rebuild);
  }
}

}  // namespace

const LoadedPlugin& Registry::LoadFile(const fs::path& file) {
  auto library = std::make_shared<boost::dll::shared_library>();
  try {
    library->load(file, boost::dll::load_mode::rtld_now |
                            boost::dll::load_mode::rtld_local);
  } catch (const std::exception& e) {
    throw PluginError(
        fmt::format("plugin {} could not be loaded: {}", file.string(),
                    e.what()));
  }
  if (!library->has(kPluginEntryPoint)) {
    throw PluginError(fmt::format(
        "plugin {} refused: it has no entry point `{}`\n  hint: end the "
        "plugin's source with NAVLAB_REGISTER_PLUGIN(Describe)",
        file.string(), kPluginEntryPoint));
  }
  const PluginAbi* abi =
      library->get<const PluginAbi*()>(kPluginEntryPoint)();
  if (abi == nullptr) {
    throw PluginError(fmt::format("plugin {} refused: its entry point returned "
                                  "null",
                                  file.string()));
  }
  CheckAbi(file, *abi);
  const PluginDescriptor* descriptor = nullptr;
  try {
    descriptor = &abi->descriptor();
  } catch (const std::exception& e) {
    throw PluginError(fmt::format(
        "plugin {} refused: building its descriptor failed: {}", file.string(),
        e.what()));
  }
  if (descriptor->name.empty()) {
    throw PluginError(
        fmt::format("plugin {} refused: its descriptor has no name",
                    file.string()));
  }
  const bool has_factory =
      (descriptor->kind == PluginKind::kEnv && descriptor->make_env) ||
      (descriptor->kind == PluginKind::kEncoder && descriptor->make_encoder) ||
      (descriptor->kind == PluginKind::kAgent && descriptor->make_agent);
  if (!has_factory) {
    throw PluginError(fmt::format(
        "plugin {} ({}) refused: it declares kind `{}` but sets no make_{} "
        "factory",
        file.string(), descriptor->name, PluginKindName(descriptor->kind),
        PluginKindName(descriptor->kind)));
  }
  if (auto it = plugins_.find(descriptor->name); it != plugins_.end()) {
    throw DuplicatePluginError(fmt::format(
        "two plugins named `{}`: {} and {}\n  hint: remove one of the files "
        "or rename one plugin",
        descriptor->name, it->second.file.string(), file.string()));
  }
  LoadedPlugin plugin;
  plugin.descriptor = descriptor;
  plugin.file = file;
  plugin.library = library;
  return plugins_.emplace(descriptor->name, std::move(plugin)).first->second;
}

const LoadedPlugin* Registry::Find(const std::string& name) const {
  auto it = plugins_.find(name);
  return it == plugins_.end() ? nullptr : &it->second;
}

const LoadedPlugin& Registry::Get(const std::string& name, PluginKind kind,
                                  const SourceLocation& where) const {
  const LoadedPlugin* plugin = Find(name);
  if (plugin && plugin->descriptor->kind == kind) return *plugin;
  std::vector<std::string> names;
  for (const auto* p : List(kind)) names.push_back(p->descriptor->name);
  const char* kind_name = PluginKindName(kind);
  if (plugin) {
    throw ConfigError(
        where, name,
        fmt::format("plugin `{}` is an {} plugin, not an {} plugin", name,
                    PluginKindName(plugin->descriptor->kind), kind_name),
        fmt::format("`navlab plugins --kind {}` lists the {} plugins",
                    kind_name, kind_name));
  }
  const std::string near = NearestName(name, names);
  std::string hint =
      near.empty() ? fmt::format("`navlab plugins --kind {}` lists them",
                                 kind_name)
                   : fmt::format("did you mean `{}`?", near);
  if (!load_errors_.empty()) {
    hint += fmt::format(" ({} plugin file(s) failed to load; `navlab plugins` "
                        "shows why)",
                        load_errors_.size());
  }
  throw ConfigError(where, name,
                    fmt::format("no {} plugin named `{}`", kind_name, name),
                    hint);
}

std::vector<const LoadedPlugin*> Registry::List(
    std::optional<PluginKind> kind) const {
  std::vector<const LoadedPlugin*> out;
  for (const auto& [name, plugin] : plugins_) {
    if (!kind || plugin.descriptor->kind == *kind) out.push_back(&plugin);
  }
  std::stable_sort(out.begin(), out.end(), [](const auto* a, const auto* b) {
    return static_cast<int>(a->descriptor->kind) <
           static_cast<int>(b->descriptor->kind);
  });
  return out;
}

namespace {

// Calls a plugin factory and wraps the result so that the object keeps its
// library loaded: the deleter holds the library handle and runs the
// plugin's destructor before releasing it.
template <typename T, typename Factory, typename Context>
std::shared_ptr<T> Make(const LoadedPlugin& plugin, const Factory& factory,
                        const ParamSet& params, const Context& context) {
  std::unique_ptr<T> object;
  try {
    object = factory(params, context);
  } catch (const ConfigError& e) {
    throw ConfigError(e);  // a copy made here, owned by libnavlab
  } catch (const Error& e) {
    throw PluginError(e.what());
  } catch (const std::exception& e) {
    throw PluginError(fmt::format("plugin `{}` ({}) failed to create an "
                                  "instance: {}",
                                  plugin.descriptor->name,
                                  plugin.file.string(), e.what()));
  } catch (...) {
    throw PluginError(fmt::format(
        "plugin `{}` ({}) failed to create an instance: unknown exception",
        plugin.descriptor->name, plugin.file.string()));
  }
  if (!object) {
    throw PluginError(fmt::format("plugin `{}` ({}) returned no instance",
                                  plugin.descriptor->name,
                                  plugin.file.string()));
  }
  std::shared_ptr<void> library = plugin.library;
  return std::shared_ptr<T>(object.release(),
                            [library](T* p) { delete p; });
}

}  // namespace

std::shared_ptr<Environment> Registry::MakeEnv(const std::string& name,
                                               const ParamSet& params,
                                               const EnvContext& context) const {
  const LoadedPlugin& p = Get(name, PluginKind::kEnv);
  return Make<Environment>(p, p.descriptor->make_env, params, context);
}

std::shared_ptr<ObservationEncoder> Registry::MakeEncoder(
    const std::string& name, const ParamSet& params,
    const EncoderContext& context) const {
  const LoadedPlugin& p = Get(name, PluginKind::kEncoder);
  return Make<ObservationEncoder>(p, p.descriptor->make_encoder, params,
                                  context);
}

std::shared_ptr<Agent> Registry::MakeAgent(const std::string& name,
                                           const ParamSet& params,
                                           const AgentContext& context) const {
  const LoadedPlugin& p = Get(name, PluginKind::kAgent);
  return Make<Agent>(p, p.descriptor->make_agent, params, context);
}

ParamSet ResolvePluginParams(const Registry& registry, const std::string& name,
                             PluginKind kind,
                             const std::map<std::string, UserValue>& user,
                             const SourceLocation& where) {
  const LoadedPlugin& plugin = registry.Get(name, kind, where);
  return ResolveParams(name, plugin.descriptor->params,
                       plugin.descriptor->presets, user);
}

}  // namespace navlab
