#include "validate.h"

#include <fmt/format.h>
#include <unistd.h>

#include <cerrno>
#include <climits>
#include <cstring>
#include <iterator>
#include <string_view>
#include <unordered_set>

namespace navlab {

namespace fs = std::filesystem;

namespace {

// --- errors that name their trial
// ------------------------------------------------------

// The location of the value that the trial's sweep point gives a parameter
// of its component `c`, which sweep keys name by one of `sections` ("env",
// "agent", "encoder" or "encoder.<i>"); unknown if it gives none.
SourceLocation SweptValue(const TrialConfig& trial, const ComponentConfig& c,
                          const std::vector<std::string>& sections) {
  for (const auto& [key, value] : trial.sweep_point) {
    for (const std::string& section : sections) {
      if (key.size() <= section.size() + 1 ||
          key.rfind(section + ".", 0) != 0) {
        continue;
      }
      const std::string param = key.substr(section.size() + 1);
      if (auto it = c.params.find(param); it != c.params.end()) {
        return it->second.where;
      }
    }
  }
  return {};
}

// Where to point an error that has no location: a check of several
// parameters made by a plugin (ParamSet::Invalid, "owner.name: ...") about a
// parameter left at its default. The value that made the difference is then
// most likely the trial's swept value of that plugin; else the plugin's name
// in the file.
SourceLocation Fallback(const ConfigError& e, const TrialConfig& trial,
                        const std::filesystem::path& file) {
  struct Candidate {
    const ComponentConfig* component;
    std::vector<std::string> sections;
  };
  std::vector<Candidate> candidates = {{&trial.env, {"env"}}};
  for (size_t k = 0; k < trial.encoders.size(); ++k) {
    std::vector<std::string> sections = {fmt::format("encoder.{}", k)};
    if (trial.encoders.size() == 1) sections.push_back("encoder");
    candidates.push_back({&trial.encoders[k], sections});
  }
  candidates.push_back({&trial.agent, {"agent"}});
  for (const Candidate& c : candidates) {
    const std::string& plugin = c.component->plugin;
    if (plugin.empty() || e.message().rfind(plugin + ".", 0) != 0) continue;
    SourceLocation where = SweptValue(trial, *c.component, c.sections);
    if (!where.Known()) where = c.component->plugin_where;
    if (!where.Known()) where = c.component->table_where;
    if (where.Known()) return where;
  }
  return SourceLocation{file.string(), 0, 0};
}

// `e`, located (Fallback) and naming the trial when the experiment has more
// than one: "(variant "square", sweep point env.radius=3.0, trial ...)".
ConfigError InTrial(const ConfigError& e, const TrialConfig& trial,
                    const Experiment& experiment) {
  const SourceLocation where =
      e.where().Known() ? e.where() : Fallback(e, trial, experiment.file);
  std::string message = e.message();
  if (experiment.trial_count > 1) {
    std::vector<std::string> parts;
    if (!trial.variant.empty()) {
      parts.push_back(fmt::format("variant \"{}\"", trial.variant));
    }
    if (!trial.sweep_point.empty()) {
      std::string point;
      for (const auto& [key, value] : trial.sweep_point) {
        if (!point.empty()) point += ",";
        point += key + "=" + FormatValue(value);
      }
      if (point.size() > 200) point = point.substr(0, 197) + "...";
      parts.push_back("sweep point " + point);
    }
    parts.push_back("trial " + trial.id);
    message += " (";
    for (size_t k = 0; k < parts.size(); ++k) {
      message += (k ? ", " : "") + parts[k];
    }
    message += ")";
  }
  return ConfigError(where, e.key(), message, e.hint());
}

// --- building objects once per configuration
// ---------------------------------------

// What TrialObjects builds a trial from, but the seed, as text: the plugins
// and every resolved parameter of the env of each phase, the encoders and
// the agent. Each piece is prefixed with its length, so that no two
// configurations give the same text.
std::string ObjectsKey(const ResolvedTrial& trial) {
  std::string key;
  auto add = [&key](std::string_view text) {
    fmt::format_to(std::back_inserter(key), "{}:{}", text.size(), text);
  };
  auto add_params = [&](const ParamSet& params) {
    add(fmt::format("{}", params.values().size()));
    for (const auto& [name, value] : params.values()) {
      add(name);
      add(FormatValue(value));
    }
  };
  add(trial.env.plugin);
  add(fmt::format("{}", trial.phases.size()));
  for (const ResolvedPhase& phase : trial.phases) {
    add(phase.name);
    add_params(phase.env);
  }
  add(fmt::format("{}", trial.encoders.size()));
  for (const ResolvedComponent& e : trial.encoders) {
    add(e.plugin);
    add_params(e.params);
  }
  add(trial.agent.plugin);
  add_params(trial.agent.params);
  return key;
}

// Resolves `config` and, if its configuration is new to `built`, builds its
// objects; errors name the trial.
ResolvedTrial Check(const Registry& registry, const TrialConfig& config,
                    const Experiment& experiment,
                    std::unordered_set<std::string>& built) {
  try {
    ResolvedTrial resolved = ResolveTrial(registry, config);
    if (built.insert(ObjectsKey(resolved)).second) {
      TrialObjects check(registry, resolved);
    }
    return resolved;
  } catch (const ConfigError& e) {
    throw InTrial(e, config, experiment);
  }
}

// --- the output folder
// ------------------------------------------------------------------

// A refusal about the output folder: a UsageError for --out, else located at
// [experiment].output (or the file, for the default runs/<name>).
[[noreturn]] void RefuseOutput(const Experiment& experiment, bool from_option,
                               const std::string& message,
                               const std::string& hint) {
  if (from_option) {
    throw UsageError(fmt::format("--out: {}\n  hint: {}", message, hint));
  }
  const SourceLocation where =
      experiment.output_where.Known()
          ? experiment.output_where
          : SourceLocation{experiment.file.string(), 0, 0};
  throw ConfigError(where, "experiment.output", message, hint);
}

size_t PathConf(const fs::path& dir, int name, size_t fallback) {
  errno = 0;
  const long v = pathconf(dir.c_str(), name);
  return v > 0 ? static_cast<size_t>(v) : fallback;
}

}  // namespace

void ValidateTrials(const Registry& registry, const Experiment& experiment) {
  std::unordered_set<std::string> built;
  for (const TrialGroup& group : experiment.groups) {
    Check(registry, group.first, experiment, built);
  }
}

std::vector<ResolvedTrial> ResolveTrials(const Registry& registry,
                                         const Experiment& experiment) {
  std::unordered_set<std::string> built;
  std::vector<ResolvedTrial> out;
  out.reserve(experiment.trials.size());
  for (const TrialConfig& t : experiment.trials) {
    out.push_back(Check(registry, t, experiment, built));
  }
  return out;
}

fs::path OutputFolder(const Experiment& experiment, const std::string& out_dir) {
  if (!out_dir.empty()) return out_dir;
  if (!experiment.settings.output.empty()) return experiment.settings.output;
  return fs::path("runs") / experiment.settings.name;
}

void CheckOutputFolder(const Experiment& experiment, const fs::path& out,
                       bool from_option) {
  if (out.empty()) {
    RefuseOutput(experiment, from_option, "the output folder name is empty",
                 "name a folder for the results");
  }
  std::error_code ec;
  const fs::path folder = fs::absolute(out, ec).lexically_normal();
  // the nearest folder on the path that exists, and the names below it
  // that the run will create
  fs::path existing = folder;
  std::vector<std::string> to_make;
  while (!fs::exists(existing, ec) && existing.has_relative_path()) {
    if (!existing.filename().empty()) {
      to_make.push_back(existing.filename().string());
    }
    existing = existing.parent_path();
  }
  const std::string shown = out.string();
  if (!fs::is_directory(existing, ec)) {
    RefuseOutput(
        experiment, from_option,
        existing == folder
            ? fmt::format("output path {} exists and is not a folder", shown)
            : fmt::format("cannot make output folder {}: {} is not a folder",
                          shown, existing.string()),
        "the output folder's path must lead through folders");
  }
  if (access(existing.c_str(), W_OK | X_OK) != 0) {
    const std::string why = std::strerror(errno);
    RefuseOutput(
        experiment, from_option,
        existing == folder
            ? fmt::format("output folder {} is not writable: {}", shown, why)
            : fmt::format("cannot make output folder {}: {} is not "
                          "writable: {}",
                          shown, existing.string(), why),
        "choose a folder you can write to");
  }

  const size_t name_max = PathConf(existing, _PC_NAME_MAX, NAME_MAX);
  const size_t path_max = PathConf(existing, _PC_PATH_MAX, PATH_MAX);
  for (const std::string& name : to_make) {
    if (name.size() > name_max) {
      RefuseOutput(
          experiment, from_option,
          fmt::format("the folder name \"{}...\" in {} is {} bytes "
                      "long, over the file system's limit of {}",
                      name.substr(0, 40), shown, name.size(), name_max),
          "shorten the output folder's name");
    }
  }
  const size_t base = folder.string().size() + 1;
  for (const TrialGroup& group : experiment.groups) {
    // the parts of the trial ids: variant, sweep point, seed_<seed>
    const std::string& prefix = group.id_prefix;
    size_t start = 0;
    for (size_t slash; (slash = prefix.find('/', start)) != std::string::npos;
         start = slash + 1) {
      const size_t length = slash - start;
      if (length <= name_max) continue;
      const bool variant = start == 0 && !group.first.variant.empty();
      const std::string message = fmt::format(
          "the {} of trial {} makes a folder name of {} bytes, over the file "
          "system's limit of {} (NAME_MAX of {})",
          variant ? "variant name" : "sweep point", group.Id(0), length,
          name_max, existing.string());
      if (variant) {
        throw ConfigError(group.variant_where, "variant.name", message,
                          "shorten the variant's name");
      }
      throw ConfigError(SourceLocation{experiment.file.string(), 0, 0}, "sweep",
                        message, "sweep fewer keys");
    }
    uint64_t largest = 0;
    for (uint64_t seed : group.seeds) largest = std::max(largest, seed);
    const size_t longest = base + prefix.size() +
                           fmt::format("seed_{}", largest).size() + 1 +
                           kTrialFileReserve;
    if (longest >= path_max) {
      RefuseOutput(
          experiment, from_option,
          fmt::format("the files of trial {} would have paths of up to {} "
                      "bytes below {}, over the file system's limit of {} "
                      "(PATH_MAX)",
                      group.Id(0), longest, folder.string(), path_max),
          group.first.variant.empty()
              ? "choose an output folder with a shorter path"
              : "choose an output folder with a shorter path, or shorter "
                "variant names");
    }
  }
}

}  // namespace navlab
