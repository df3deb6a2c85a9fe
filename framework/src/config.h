// Experiment files: TOML -> a list of trials.
//
// LoadExperiment reads an experiment file (and the files it `extends`),
// applies `--set` overrides, expands [[variant]] x [sweep] x seeds into
// trials, and checks everything that does not need the plugins (known
// sections and keys of [experiment], value types of [experiment], sweep and
// variant shapes). Plugin parameters are checked later, against each plugin's
// declared specs, by ResolveTrial (runner.h), which uses the SourceLocation
// kept with every value here.
//
// Rules (file reference: docs/experiments.md):
//  * Merging (extends, variants, --set, sweep points) is a deep merge:
//    tables merge key by key, any other value (arrays included) replaces the
//    earlier one. A table whose keys are all indices, merged over an array,
//    merges into the array's elements: `encoder.1.noise = 0.1` (in a
//    variant, a base's child or --set) changes stage 1 of an [[encoder]]
//    chain.
//  * extends: a file name or an array of them, relative to the file naming
//    them; bases are merged in order, then the file itself. Keys keep the
//    order of their first appearance (bases first).
//  * Precedence, lowest first: the file with its bases, the variant, the
//    sweep point, --set. --set is applied to the merged document (so it can
//    also change [sweep] and [[variant]]) and again over each variant. Setting
//    a swept key (or a table holding one) with --set is an error.
//  * A --set value is TOML ("12", "[1, 2]", "true", "\"x\""); text that is
//    not valid TOML is taken as a plain string (env.plugin=square_mwm),
//    except text starting with [ { " or ', which is an error. Values from
//    --set are located at file "--set <argument>", line and column 0, so
//    messages read "--set env.radius=x: error: ...". `extends` cannot be set.
//  * [experiment].name and variant names become folder names:
//    [A-Za-z0-9_.-]+, not "." or "..". A variant may change anything but
//    experiment.name and experiment.output, and cannot hold extends, sweep or
//    variant. With variants, [env]/[agent] and their `plugin` may come from
//    the variants; each variant's document must then have them.
//  * [sweep] keys: experiment.episodes, experiment.trajectory_every,
//    env.<param>, agent.<param>, encoder.<param> (single [encoder]) or
//    encoder.<index>.<param> (chain); <param> may be `plugin` (the other
//    values of the table are kept). Values: a non-empty array without
//    repeats; keys are expanded in file order, the first varying slowest.
//  * Trial ids: "<variant>/<key=value,...>/seed_<seed>" (the parts that
//    exist). Sweep values are written with FormatValue, strings unquoted,
//    arrays as [a,b]; characters outside [A-Za-z0-9_.,=+[]-] become '_', and
//    a label over 200 characters is cut and suffixed with a hash.
//  * [[phase]]: name, episodes (required), learn, greedy, trajectory_every,
//    env.<param>, agent.<param>; names unique and folder-safe. With phases,
//    experiment.episodes is their sum: given by the file itself or --set it
//    must equal it; from a base file it gives way. A variant may
//    replace the phases; --set phase.<i>.<key> changes one.
//  * [arena] (written by navlab into resolved.toml for analysis) is ignored.
//  * Limits, so that no input can exhaust the stack, the memory or the time
//    of the loader (docs/experiments.md, "Limits"): at most 1,000,000
//    trials; tables, arrays and dotted keys nest at most kMaxNestingDepth
//    levels (checked on the text before toml++ parses it, and again on the
//    tree); an `extends` chain is at most kMaxExtendsDepth files deep;
//    experiment and variant names are at most kMaxNameBytes bytes (a folder
//    name). Each file is read and parsed once, however often it is extended;
//    time and memory are linear in the files and in the trial list.
#ifndef NAVLAB_SRC_CONFIG_H_
#define NAVLAB_SRC_CONFIG_H_

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "navlab/error.h"
#include "navlab/params.h"

namespace navlab {

// Tables, arrays and dotted keys nest at most this many levels: a top-level
// key is level 1, `variant.0.env.platform_radius` level 4.
inline constexpr int kMaxNestingDepth = 64;
// Files in one `extends` chain, the file named on the command line included.
inline constexpr int kMaxExtendsDepth = 64;
// Experiment and variant names become folder names (NAME_MAX).
inline constexpr size_t kMaxNameBytes = 255;

// One plugin slot ([env], [agent], one [encoder] / [[encoder]] entry): the
// plugin name and the user's values for its parameters (defaults are not
// here; they come from the plugin's specs).
struct ComponentConfig {
  std::string plugin;
  SourceLocation plugin_where;  // location of the `plugin = ...` value
  SourceLocation table_where;   // location of the table itself
  std::map<std::string, UserValue> params;
};

// The [experiment] table.
struct ExperimentSettings {
  std::string name;
  std::string description;
  std::vector<uint64_t> seeds = {0};
  int64_t episodes = 100;
  std::string output;  // "" -> runs/<name>; relative to the working directory
  // Write trajectories.csv for every k-th episode (0: never). Episode 0 is
  // always included when k > 0.
  int64_t trajectory_every = 0;
  // Also save the agent into <trial>/checkpoints/episode_<n> after every
  // k-th episode (n = episodes completed: k, 2k, ...); 0: only at the end,
  // into the trial folder itself.
  int64_t checkpoint_every = 0;
};

// One [[phase]] of a trial's protocol: episodes run in order, each phase with
// its own overrides of env and agent parameters (docs/experiments.md,
// "Protocol phases"). The agent's learned state carries on from phase to
// phase; the environment is rebuilt with the phase's parameters (same trial
// seed, so the same platform draw).
struct PhaseConfig {
  std::string name;      // a folder-safe name, unique in the trial
  SourceLocation where;  // the [[phase]] table
  int64_t episodes = 1;
  bool learn = true;    // false: Agent::Mode::kFrozen (a probe)
  bool greedy = false;  // true: Agent::Mode::kEval (greedy, no learning)
  // Write trajectories.csv for every k-th episode of the phase, counted from
  // its first; -1: experiment.trajectory_every.
  int64_t trajectory_every = -1;
  // Overrides of [env] and [agent] parameters, with their locations.
  std::map<std::string, UserValue> env;
  std::map<std::string, UserValue> agent;
};

// One run: a variant, a sweep point and a seed.
struct TrialConfig {
  std::string variant;  // "" when the file has no [[variant]]
  // The sweep point: dotted key -> value, in the order the keys appear in
  // [sweep]. Empty without a [sweep].
  std::vector<std::pair<std::string, ParamValue>> sweep_point;
  uint64_t seed = 0;
  // Relative folder of the trial inside the output folder, from the parts
  // that exist: "<variant>/<key=value,key=value>/seed_<seed>", e.g.
  // "square/env.platform_radius=0.5/seed_3" or just "seed_3".
  std::string id;

  ExperimentSettings experiment;  // with this variant's overrides applied
  ComponentConfig env;
  std::vector<ComponentConfig> encoders;  // in chain order; may be empty
  ComponentConfig agent;
  // The protocol; empty: one phase named "main" of experiment.episodes.
  // With phases, experiment.episodes is their sum.
  std::vector<PhaseConfig> phases;
};

// The trials of one variant and sweep point: they differ only in their seed
// and id, so a group holds one TrialConfig and the seeds.
struct TrialGroup {
  TrialConfig first;  // the trial of seeds[0]
  std::vector<uint64_t> seeds;
  std::string id_prefix;  // "<variant>/<key=value,...>/" (the parts that exist)
  SourceLocation variant_where;  // the variant's `name`; unknown without one

  size_t size() const { return seeds.size(); }
  // The k-th trial of the group (seed seeds[k]) and its id.
  NAVLAB_API TrialConfig Trial(size_t k) const;
  NAVLAB_API std::string Id(size_t k) const;
};

struct Experiment {
  std::filesystem::path file;         // the file given on the command line
  ExperimentSettings settings;        // [experiment] after extends and --set
  std::vector<std::string> variants;  // names, in file order; empty if none
  std::vector<TrialConfig> trials;    // variant-major, then sweep, then seed
  // The same trials, one group per variant and sweep point, in trial order.
  // Always filled; `trials` is left empty when LoadExperiment is asked not to
  // expand the groups (validation needs one trial per group, not a copy of
  // the configuration per seed).
  std::vector<TrialGroup> groups;
  size_t trial_count = 0;  // the number of trials, expanded or not
  // Where [experiment].output is written (unknown when it is not).
  SourceLocation output_where;
  // The merged document (after extends and --set, before variants and
  // sweeps) written back as TOML, for the output folder. Keys keep their
  // order, so loading it again gives the same trials (with the same ids).
  std::string merged_toml;
};

// Exported (NAVLAB_API) for the tests; the host reaches them through cli.cc.
//
// Parses `overrides` ("dotted.key=value", value parsed as TOML, or taken as a
// string when it is not valid TOML) and loads `file`. Throws ConfigError
// (exit code 2) naming file, line, column and key on any problem: a TOML
// syntax error, an unknown key or section (with "did you mean"), a wrong
// type, a missing [env] or [agent] or plugin name, an `extends` cycle or a
// missing base file, a sweep key that addresses no table, an empty sweep
// list, duplicate variant names, a limit above exceeded. With `expand` false,
// Experiment::trials stays empty (groups and trial_count are filled).
NAVLAB_API Experiment
LoadExperiment(const std::filesystem::path& file,
               const std::vector<std::string>& overrides = {},
               bool expand = true);

// Parses "key=value" overrides for a single component (the `replay`
// command's --set radius=12): value parsed as TOML as above, key a single
// name (no section). Located like LoadExperiment's --set values: file
// "--set radius=12", line and column 0. A repeated key: the last one wins.
NAVLAB_API std::map<std::string, UserValue> ParseParamOverrides(
    const std::vector<std::string>& overrides);

}  // namespace navlab

#endif  // NAVLAB_SRC_CONFIG_H_
