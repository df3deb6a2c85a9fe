#include "cli.h"

#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <fstream>
#include <optional>
#include <sstream>

#include "bench.h"
#include "config.h"
#include "eval.h"
#include "navlab/io.h"
#include "navlab/nn/gemm.h"
#include "navlab/random.h"
#include "registry.h"
#include "runner.h"
#include "track_export.h"
#include "validate.h"

namespace navlab {

namespace fs = std::filesystem;

namespace {

constexpr const char* kMainHelp = R"(navlab: navigation experiments with deep-RL agents

usage: navlab [--plugin-path DIR]... COMMAND [ARGS]

commands:
  plugins [--kind env|encoder|agent] [--verbose]
                     list the plugins found (with --verbose: their files)
  describe NAME      print a plugin's parameters: type, default, unit, range, doc
  validate FILE [--set KEY=VALUE]... [--out DIR]
                     check an experiment file against the plugins; run nothing
  run FILE [--set KEY=VALUE]... [--out DIR] [--jobs N] [--overwrite] [--quiet]
                     run every trial of an experiment file
  eval TRIAL_DIR [--episodes N] [--phase NAME] [--checkpoint DIR] [--output DIR] [--seed S]
       [--set KEY=VALUE]... [--overwrite]
                     run a trained trial's agent greedily; write a per-step trace
  export RUN_DIR --format rtrack|pathfinder [--out DIR] [--overwrite]
         [--trials-per-day N] [--seconds-per-step S]
                     write a run's tracks for Rtrack or Pathfinder
  replay ENV [--set KEY=VALUE]... [--seed N] --actions 3,3,1,... | --actions @FILE
                     step an environment through actions, print a CSV trace
  bench [--only env|train|act] [--filter TEXT] [--lengths 5,45,75] [--json FILE]
                     speed, one core: environment (+ encoder) steps; the
                     learning agents' training and acting steps

options:
  --plugin-path DIR  also load plugins from DIR (before the default folders;
                     NAVLAB_PLUGIN_PATH adds more, colon-separated)
  -h, --help         help for navlab or for a command (navlab run --help)
  --version          print the version

exit codes: 0 success, 1 runtime failure, 2 bad input (usage, file, parameter).
docs: docs/experiments.md (file reference), docs/writing-plugins.md.
)";

constexpr const char* kPluginsHelp = R"(usage: navlab plugins [--kind env|encoder|agent] [--verbose]

Lists the plugins found in the plugin folders: name, kind and summary.
  --kind K     only plugins of kind K
  --verbose    also print each plugin's library file, and files that failed
               to load with the reason
)";

constexpr const char* kDescribeHelp = R"(usage: navlab describe NAME [--markdown]

Prints plugin NAME's summary, its parameters (type, default, unit, allowed
range or values, whether it may change between protocol phases, one-line
doc) and its presets.
  --markdown   only the parameter table, as the plugin READMEs show it
)";

constexpr const char* kValidateHelp = R"(usage: navlab validate FILE [--set KEY=VALUE]... [--out DIR]

Loads experiment FILE (with its `extends` and the --set overrides), checks
every trial's plugins and parameters, builds the objects of each distinct
configuration once (trials that differ only in their seed build alike),
checks that `navlab run` could make the trial folders in the output folder
and prints the trials. Runs nothing and writes nothing. Exit code 2 and a
message naming file, line and key on error.
  --set KEY=VALUE  override a value, as for `navlab run`
  --out DIR        the output folder to check (default: as `navlab run`:
                   [experiment].output, else runs/<name>): the nearest
                   existing folder on its path must be writable, and every
                   trial folder's path must fit the file system's limits
)";

constexpr const char* kRunHelp = R"(usage: navlab run FILE [--set KEY=VALUE]... [--out DIR] [--jobs N] [--threads N] [--overwrite] [--quiet]

Runs every trial (variant x sweep point x seed) of experiment FILE.
  --set KEY=VALUE  override a value, e.g. --set env.platform_radius=1.0 or
                   --set experiment.seeds=[0,1]; VALUE is read as TOML, or as
                   a string when it is not valid TOML
  --out DIR        output folder (default: [experiment].output, else
                   runs/<name>)
  --jobs N         trials run in parallel (default: one per core)
  --threads N      threads of each trial's agent (default: the cores that no
                   trial runs on, shared out: cores / jobs, at least 1); the
                   DQN agents use 2 (the target network's forward pass and
                   the weight gradients on the second); results do not
                   depend on it
  --overwrite      replace an existing, non-empty output folder
  --quiet          no progress line (it is shown only on a terminal anyway)

Writes DIR/experiment.toml, DIR/trials.csv and per trial DIR/<trial>/
{resolved.toml, episodes.csv[, trajectories.csv]}, the agent's saved state
and, with experiment.checkpoint_every = k, checkpoints/episode_<n>/ every k
episodes. See docs/experiments.md.
)";

constexpr const char* kEvalHelp = R"(usage: navlab eval TRIAL_DIR [--episodes N] [--phase NAME] [--checkpoint DIR] [--output DIR] [--seed S] [--set KEY=VALUE]... [--overwrite]

Evaluates the agent of a trial that `navlab run` wrote: rebuilds the trial
from TRIAL_DIR/resolved.toml (with the --set overrides), loads the agent's
state from the checkpoint folder, switches it to greedy evaluation and runs N
episodes. The platform is the trial's (drawn from the trial seed); the start
poses are new: episode k resets with DeriveSeed(S, "eval.episode", k).
  --episodes N      evaluation episodes (default 100)
  --phase NAME      run in the environment of this [[phase]] of the trial
                    (default: the first); a probe on a trained trial:
                    --phase probe, or --set env.platform_present=false
  --checkpoint DIR  the folder the agent loads (default TRIAL_DIR, the final
                    state; e.g. TRIAL_DIR/checkpoints/episode_000500)
  --output DIR      output folder (default TRIAL_DIR/eval); also --out DIR
  --seed S          base of the episode seeds (default: the trial seed)
  --set KEY=VALUE   override a value of resolved.toml, as for `navlab run`,
                    e.g. --set env.max_steps=500
  --overwrite       replace an existing eval folder (one holding eval.toml)

Writes DIR/eval.toml (the configuration used), DIR/episodes.csv (the columns
of training's) and DIR/trace.csv, one row per step:
  episode,step,x,y,heading,action,reward,q_<action>...,obs_<element>...
where x, y, heading are the pose the action was chosen in (before the step),
reward what the step earned, q_* the agent's action values (omitted for
agents without them) and obs_* the encoded observation it saw. Each episode
ends with a row of its final pose (action -1, reward 0, no q or obs values).
Prints a summary line. See docs/experiments.md.
)";

constexpr const char* kExportHelp = R"(usage: navlab export RUN_DIR --format rtrack|pathfinder [--out DIR] [--overwrite] [--trials-per-day N] [--seconds-per-step S]

Writes the tracks of the recorded episodes of a `navlab run` output folder in
the layout that a water-maze analysis tool reads:
  rtrack      experiment.csv (Rtrack's read_experiment), arenas/*.txt,
              tracks/*.tab (format raw.tab)
  pathfinder  index.csv, tracks/arena_<n>/{settings.txt, *.csv} (ezTrack
              layout; one folder per arena and goal)
and missing_tracks.csv, the episodes without a track (not recorded with
experiment.trajectory_every, or an unfinished trial), which are reported.
  --out DIR             output folder (default RUN_DIR/export_<format>)
  --overwrite           replace an existing export folder (one holding
                        navlab_export.toml)
  --trials-per-day N    episodes per day (default 4): episode k of a trial,
                        counted over all its phases, is day k/N+1, trial
                        k%N+1 of that day
  --seconds-per-step S  the time of one step (default 1): a pose's time is
                        step * S seconds
See docs/experiments.md, "Export to Rtrack and Pathfinder".
)";

constexpr const char* kReplayHelp = R"(usage: navlab replay ENV [--set KEY=VALUE]... [--seed N] --actions LIST | --actions @FILE

Resets environment plugin ENV with reset seed N (default 0; the platform is
drawn from the same seed) and applies the actions, printing CSV
  step,action,reward,terminated,truncated,x,y,heading,o0,...,o{n-1}
Row 0 is the reset observation (action -1); then one row per action until the
episode ends. LIST is comma- or whitespace-separated action ids; @FILE reads
them from FILE.
  --set KEY=VALUE  an environment parameter, e.g. --set dynamics=standard
  --seed N         the seed (default 0)
)";

constexpr const char* kBenchHelp = R"(usage: navlab bench [--only PHASES] [--filter TEXT] [--seconds S] [--lengths LIST] [--batch B] [--reps N] [--warmup N] [--precision P] [--threads N] [--json FILE]

Speed benchmarks on one thread (unless --threads), in four phases:
  peak   the core's fp32 FMA throughput (independent chains of SIMD FMAs):
         what the GFLOP/s below are a fraction of
  env    every environment plugin, alone and with every encoder plugin,
         uniformly random actions, default parameters: steps per second
  train  one training step of each learning agent (dtqn, drqn; agents not
         installed are skipped): preset paper-code, batch B, context L,
         train_every 1, so each Observe after a short pre-fill is one online
         forward + backward + Adam step + target forward
  act    one greedy Act (eval mode): dtqn over a full window of L
         observations, drqn one step of its carried state
Agents see a synthetic stream of 24 observation values (12 sight lines) and
4 actions. train and act print the median and minimum time per step and
GFLOP/s, from the FLOP count of the PyTorch peer (../shared/bench), which
scripts/bench_vs_torch.sh compares them with. The table starts with the
machine and the build. Results and the command go into docs/PERFORMANCE.md.
  --only PHASES   comma-separated phases among peak, env, train, act
                  (default: all)
  --filter TEXT   only benchmarks whose name contains TEXT ("dtqn", "L=45",
                  "square_mwm")
  --seconds S     time per env benchmark (default 1)
  --lengths LIST  context lengths L, comma-separated (default 5,45,75)
  --batch B       training batch size (default 64)
  --reps N        timed steps per train benchmark (default 30); act: 10 N
  --warmup N      untimed steps before them (default 5); act: 10 N, after
                  the window has filled
  --precision P   the agents' `precision` parameter: fp32 (default) or
                  bf16 (experimental; navlab/nn/gemm.h)
  --threads N     the agents' threads (AgentContext::num_threads, default
                  1): with 2 the DQN agents run the target network's
                  forward pass and the weight gradients on a second
                  thread, with the same results
  --json FILE     also write the results as JSON (machine, build, and per
                  benchmark: name, phase, model, B, L, median_ms, min_ms,
                  flops, ...)
)";

// Splits off the value of an option given as "--opt VALUE" or "--opt=VALUE".
class ArgReader {
 public:
  explicit ArgReader(std::vector<std::string> args) : args_(std::move(args)) {}

  bool Done() const { return i_ >= args_.size(); }
  const std::string& Peek() const { return args_[i_]; }
  std::string Next() { return args_[i_++]; }

  // If the next argument is `name` (or `name=...`), consumes it and its value.
  std::optional<std::string> Option(const std::string& name) {
    const std::string& a = args_[i_];
    if (a == name) {
      if (i_ + 1 >= args_.size()) {
        throw UsageError(fmt::format("option {} needs a value", name));
      }
      i_ += 2;
      return args_[i_ - 1];
    }
    if (a.rfind(name + "=", 0) == 0) {
      ++i_;
      return a.substr(name.size() + 1);
    }
    return std::nullopt;
  }
  bool Flag(const std::string& name) {
    if (args_[i_] == name) {
      ++i_;
      return true;
    }
    return false;
  }

 private:
  std::vector<std::string> args_;
  size_t i_ = 0;
};

int64_t ParseInt(const std::string& text, const std::string& what) {
  int64_t v = 0;
  const char* end = text.data() + text.size();
  auto [ptr, ec] = std::from_chars(text.data(), end, v);
  if (ec != std::errc() || ptr != end) {
    throw UsageError(fmt::format("{} must be an integer, got \"{}\"", what, text));
  }
  return v;
}

[[noreturn]] void UnknownArgument(const std::string& command,
                                  const std::string& arg) {
  throw UsageError(fmt::format(
      "unknown argument \"{}\" for `navlab {}`\n  hint: navlab {} --help",
      arg, command, command));
}

bool IsHelp(const std::string& a) { return a == "-h" || a == "--help"; }

// --- plugins / describe ---------------------------------------------------------

std::optional<PluginKind> ParseKind(const std::string& text) {
  if (text == "env") return PluginKind::kEnv;
  if (text == "encoder") return PluginKind::kEncoder;
  if (text == "agent") return PluginKind::kAgent;
  throw UsageError(fmt::format(
      "--kind must be env, encoder or agent, got \"{}\"", text));
}

int CmdPlugins(const Registry& registry, ArgReader& args, std::ostream& out) {
  std::optional<PluginKind> kind;
  bool verbose = false;
  while (!args.Done()) {
    if (auto k = args.Option("--kind")) {
      kind = ParseKind(*k);
    } else if (args.Flag("--verbose") || args.Flag("-v")) {
      verbose = true;
    } else {
      UnknownArgument("plugins", args.Peek());
    }
  }
  const auto plugins = registry.List(kind);
  size_t width = 4;
  for (const auto* p : plugins) width = std::max(width, p->descriptor->name.size());
  out << fmt::format("{:<{}}  {:<7}  {}\n", "name", width, "kind", "summary");
  for (const auto* p : plugins) {
    out << fmt::format("{:<{}}  {:<7}  {}\n", p->descriptor->name, width,
                       PluginKindName(p->descriptor->kind),
                       p->descriptor->summary);
    if (verbose) out << fmt::format("{:<{}}  {}\n", "", width + 9, p->file.string());
  }
  if (plugins.empty()) out << "(no plugins found)\n";
  if (verbose || plugins.empty()) {
    for (const auto& e : registry.load_errors()) out << "skipped: " << e << "\n";
  }
  return 0;
}

}  // namespace

std::string DescribePlugin(const PluginDescriptor& d) {
  std::string out = fmt::format("{} ({} plugin)\n  {}\n\nparameters:\n", d.name,
                                PluginKindName(d.kind), d.summary);
  if (d.params.empty()) {
    out += "  (none)\n";
  } else {
    // Column widths from the content, so the table stays aligned.
    size_t wn = 4, wt = 4, wd = 7, wu = 4, wr = 5;
    for (const auto& p : d.params) {
      wn = std::max(wn, p.name.size());
      wt = std::max(wt, std::string(ParamTypeName(p.type)).size());
      wd = std::max(wd, FormatValue(p.default_value).size());
      wu = std::max(wu, p.unit.size());
      wr = std::max(wr, p.RangeString().size());
    }
    // a plugin with per-phase parameters gets a column marking them
    const bool phased = std::any_of(d.params.begin(), d.params.end(),
                                    [](const ParamSpec& p) { return p.per_phase; });
    const std::string phase_head = phased ? "per-phase  " : "";
    out += fmt::format("  {:<{}}  {:<{}}  {:<{}}  {:<{}}  {:<{}}  {}{}\n", "name",
                       wn, "type", wt, "default", wd, "unit", wu, "range", wr,
                       phase_head, "description");
    for (const auto& p : d.params) {
      const std::string phase =
          phased ? fmt::format("{:<{}}", p.per_phase ? "yes" : "-", phase_head.size()) : "";
      out += fmt::format("  {:<{}}  {:<{}}  {:<{}}  {:<{}}  {:<{}}  {}{}\n",
                         p.name, wn, ParamTypeName(p.type), wt,
                         FormatValue(p.default_value), wd,
                         p.unit.empty() ? "-" : p.unit, wu,
                         p.RangeString().empty() ? "-" : p.RangeString(), wr,
                         phase, p.doc);
    }
    if (phased) {
      out += "\n  per-phase: may change between the protocol phases of a trial "
             "([[phase]] agent.NAME = ...)\n";
    }
  }
  if (!d.presets.empty()) {
    out += "\npresets (preset = \"NAME\"; explicit values override them):\n";
    for (const auto& preset : d.presets) {
      out += fmt::format("  {}: {}\n", preset.name, preset.doc);
      for (const auto& [name, value] : preset.values) {
        out += fmt::format("      {} = {}\n", name, FormatValue(value));
      }
    }
  }
  return out;
}

std::vector<std::string> ParamTableMarkdown(const std::vector<ParamSpec>& params) {
  auto cell = [](std::string s) {
    if (s.empty()) return std::string("-");
    for (size_t i = 0; (i = s.find('|', i)) != std::string::npos; i += 2) s.insert(i, "\\");
    return s;
  };
  const bool phased = std::any_of(params.begin(), params.end(),
                                  [](const ParamSpec& p) { return p.per_phase; });
  std::vector<std::string> lines;
  lines.push_back(phased ? "| name | type | default | unit | range | per-phase | description |"
                         : "| name | type | default | unit | range | description |");
  lines.push_back(phased ? "| --- | --- | --- | --- | --- | --- | --- |"
                         : "| --- | --- | --- | --- | --- | --- |");
  for (const ParamSpec& p : params) {
    std::string row = fmt::format("| `{}` | {} | `{}` | {} | {} | ", p.name,
                                  ParamTypeName(p.type), FormatValue(p.default_value),
                                  cell(p.unit), cell(p.RangeString()));
    if (phased) row += p.per_phase ? "yes | " : "- | ";
    lines.push_back(row + p.doc + " |");
  }
  return lines;
}

namespace {

int CmdDescribe(const Registry& registry, ArgReader& args, std::ostream& out) {
  std::string name;
  bool markdown = false;
  while (!args.Done()) {
    if (args.Flag("--markdown")) {
      markdown = true;
    } else if (name.empty() && args.Peek().rfind("-", 0) != 0) {
      name = args.Next();
    } else {
      UnknownArgument("describe", args.Peek());
    }
  }
  if (name.empty()) throw UsageError("describe needs a plugin name\n  hint: navlab plugins");
  const LoadedPlugin* plugin = registry.Find(name);
  if (!plugin) {
    std::vector<std::string> names;
    for (const auto* p : registry.List()) names.push_back(p->descriptor->name);
    const std::string near = NearestName(name, names);
    throw ConfigError({}, name, fmt::format("no plugin named `{}`", name),
                      near.empty() ? "`navlab plugins` lists them"
                                   : fmt::format("did you mean `{}`?", near));
  }
  if (markdown) {
    for (const std::string& line : ParamTableMarkdown(plugin->descriptor->params)) {
      out << line << "\n";
    }
  } else {
    out << DescribePlugin(*plugin->descriptor);
  }
  return 0;
}

// --- validate / run ---------------------------------------------------------------

struct ExperimentArgs {
  std::string file;
  std::vector<std::string> sets;
};

bool ReadSet(ArgReader& args, std::vector<std::string>& sets) {
  if (auto s = args.Option("--set")) {
    sets.push_back(*s);
    return true;
  }
  return false;
}

// The output folder of `run`: --out, else [experiment].output, else
// runs/<name>.
fs::path OutputFolder(const Experiment& experiment,
                      const std::string& out_dir) {
  if (!out_dir.empty()) return out_dir;
  if (!experiment.settings.output.empty()) return experiment.settings.output;
  return fs::path("runs") / experiment.settings.name;
}

int CmdValidate(const Registry& registry, ArgReader& args, std::ostream& out) {
  ExperimentArgs e;
  std::string out_dir;
  while (!args.Done()) {
    if (ReadSet(args, e.sets)) continue;
    if (auto o = args.Option("--out")) {
      out_dir = *o;
      if (out_dir.empty()) throw UsageError("--out needs a folder name");
      continue;
    }
    if (e.file.empty() && args.Peek().rfind("-", 0) != 0) {
      e.file = args.Next();
      continue;
    }
    UnknownArgument("validate", args.Peek());
  }
  if (e.file.empty()) throw UsageError("validate needs an experiment file");
  // The trials are checked group by group (trials that differ only in their
  // seed resolve alike), never copied per seed.
  const Experiment experiment =
      LoadExperiment(e.file, e.sets, /*expand=*/false);
  ValidateTrials(registry, experiment);
  CheckOutputFolder(experiment, OutputFolder(experiment, out_dir),
                    !out_dir.empty());
  out << fmt::format("{}: ok, experiment \"{}\": {} trial(s), {} episodes each\n",
                     e.file, experiment.settings.name, experiment.trial_count,
                     experiment.settings.episodes);
  // written in pieces: a million trials make tens of megabytes of text
  std::string lines;
  for (const TrialGroup& group : experiment.groups) {
    const TrialConfig& t = group.first;
    std::string encoders;
    for (const auto& c : t.encoders) encoders += (encoders.empty() ? "" : "+") + c.plugin;
    const std::string rest = fmt::format(
        "  env={} encoder={} agent={} episodes={}\n", t.env.plugin,
        encoders.empty() ? "-" : encoders, t.agent.plugin, t.experiment.episodes);
    for (size_t k = 0; k < group.size(); ++k) {
      lines += "  " + group.Id(k) + rest;
      if (lines.size() > (1 << 16)) {
        out << lines;
        lines.clear();
      }
    }
  }
  out << lines;
  return 0;
}

int CmdRun(const Registry& registry, ArgReader& args, std::ostream& out) {
  ExperimentArgs e;
  RunOptions options;
  bool quiet = false;
  std::string out_dir;
  while (!args.Done()) {
    if (ReadSet(args, e.sets)) continue;
    if (auto o = args.Option("--out")) {
      out_dir = *o;
    } else if (auto j = args.Option("--jobs")) {
      options.jobs = static_cast<int>(ParseInt(*j, "--jobs"));
      if (options.jobs < 1) throw UsageError("--jobs must be at least 1");
    } else if (auto t = args.Option("--threads")) {
      options.threads = static_cast<int>(ParseInt(*t, "--threads"));
      if (options.threads < 1) throw UsageError("--threads must be at least 1");
    } else if (args.Flag("--overwrite")) {
      options.overwrite = true;
    } else if (args.Flag("--quiet") || args.Flag("-q")) {
      quiet = true;
    } else if (e.file.empty() && args.Peek().rfind("-", 0) != 0) {
      e.file = args.Next();
    } else {
      UnknownArgument("run", args.Peek());
    }
  }
  if (e.file.empty()) throw UsageError("run needs an experiment file\n  hint: navlab run experiments/quickstart.toml");
  const Experiment experiment = LoadExperiment(e.file, e.sets);
  options.output = OutputFolder(experiment, out_dir);
  CheckOutputFolder(experiment, options.output, !out_dir.empty());
  options.progress = !quiet && isatty(STDERR_FILENO);
  const int failed = RunExperiment(registry, experiment, options);
  out << fmt::format("{} of {} trial(s) completed; results in {}\n",
                     experiment.trials.size() - static_cast<size_t>(failed),
                     experiment.trials.size(), options.output.string());
  return failed == 0 ? 0 : 1;
}

// --- eval ---------------------------------------------------------------------------

int CmdEval(const Registry& registry, ArgReader& args, std::ostream& out) {
  EvalOptions options;
  while (!args.Done()) {
    if (ReadSet(args, options.sets)) continue;
    if (auto n = args.Option("--episodes")) {
      options.episodes = ParseInt(*n, "--episodes");  // range: RunEval
    } else if (auto c = args.Option("--checkpoint")) {
      options.checkpoint = *c;
    } else if (auto ph = args.Option("--phase")) {
      options.phase = *ph;
    } else if (auto o = args.Option("--output")) {
      options.output = *o;
    } else if (auto o2 = args.Option("--out")) {
      options.output = *o2;
    } else if (auto s = args.Option("--seed")) {
      const int64_t v = ParseInt(*s, "--seed");
      if (v < 0) throw UsageError("--seed must be >= 0");
      options.seed = static_cast<uint64_t>(v);
    } else if (args.Flag("--overwrite")) {
      options.overwrite = true;
    } else if (options.trial_dir.empty() && args.Peek().rfind("-", 0) != 0) {
      options.trial_dir = args.Next();
    } else {
      UnknownArgument("eval", args.Peek());
    }
  }
  if (options.trial_dir.empty()) {
    throw UsageError(
        "eval needs a trial folder\n  hint: navlab eval runs/quickstart/seed_0");
  }
  const EvalSummary s = RunEval(registry, options);
  out << fmt::format(
      "eval: {} episode(s), success rate {:.3f} ({}/{}), mean steps {:.2f}; "
      "results in {}\n",
      s.episodes, static_cast<double>(s.successes) / s.episodes, s.successes,
      s.episodes, s.mean_steps, s.output.string());
  return 0;
}

// --- replay -------------------------------------------------------------------------

std::vector<int> ParseActions(const std::string& spec, int num_actions) {
  std::string text = spec;
  std::string source = "--actions";
  if (!spec.empty() && spec[0] == '@') {
    source = spec.substr(1);
    std::ifstream in(source);
    if (!in || !fs::is_regular_file(source)) {
      throw UsageError(fmt::format("cannot read actions file {}", source));
    }
    std::stringstream buffer;
    buffer << in.rdbuf();
    text = buffer.str();
  }
  std::vector<int> actions;
  std::string token;
  auto flush = [&] {
    if (token.empty()) return;
    const int64_t a = ParseInt(token, fmt::format("action {} in {}",
                                                  actions.size() + 1, source));
    if (a < 0 || a >= num_actions) {
      throw UsageError(fmt::format(
          "action {} in {} is {}, outside [0, {})\n  hint: the environment "
          "has {} actions",
          actions.size() + 1, source, a, num_actions, num_actions));
    }
    actions.push_back(static_cast<int>(a));
    token.clear();
  };
  for (char c : text) {
    if (c == ',' || c == ' ' || c == '\n' || c == '\t' || c == '\r') {
      flush();
    } else {
      token += c;
    }
  }
  flush();
  if (actions.empty()) {
    throw UsageError(fmt::format(
        "{} lists no action\n  hint: give the action ids to step, comma- or "
        "space-separated, in [0, {}): e.g. --actions 3,3,1, or --actions "
        "@FILE",
        source == "--actions" ? "--actions" : "actions file " + source,
        num_actions));
  }
  return actions;
}

int CmdReplay(const Registry& registry, ArgReader& args, std::ostream& out,
              std::ostream& err) {
  std::string env_name, actions_spec;
  std::vector<std::string> sets;
  uint64_t seed = 0;
  bool have_actions = false;
  while (!args.Done()) {
    if (ReadSet(args, sets)) continue;
    if (auto s = args.Option("--seed")) {
      const int64_t v = ParseInt(*s, "--seed");
      if (v < 0) throw UsageError("--seed must be >= 0");
      seed = static_cast<uint64_t>(v);
    } else if (auto a = args.Option("--actions")) {
      actions_spec = *a;
      have_actions = true;
    } else if (env_name.empty() && args.Peek().rfind("-", 0) != 0) {
      env_name = args.Next();
    } else {
      UnknownArgument("replay", args.Peek());
    }
  }
  if (env_name.empty()) throw UsageError("replay needs an environment plugin name");
  if (!have_actions) throw UsageError("replay needs --actions LIST or --actions @FILE");
  const ParamSet params = ResolvePluginParams(
      registry, env_name, PluginKind::kEnv, ParseParamOverrides(sets));
  auto env = registry.MakeEnv(env_name, params, EnvContext{seed});
  const EnvSpec& spec = env->spec();
  const std::vector<int> actions = ParseActions(actions_spec, spec.num_actions);

  std::string header = "step,action,reward,terminated,truncated,x,y,heading";
  for (int i = 0; i < spec.observation.size(); ++i) header += fmt::format(",o{}", i);
  out << header << "\n";
  StepResult r;
  auto row = [&](int step, int action) {
    std::string line = fmt::format("{},{},{},{},{},{},{},{}", step, action,
                                   r.reward, r.terminated ? 1 : 0,
                                   r.truncated ? 1 : 0, r.info.x, r.info.y,
                                   r.info.heading);
    for (float o : r.observation) line += fmt::format(",{}", o);
    out << line << "\n";
  };
  env->Reset(seed, r);
  row(0, -1);
  size_t applied = 0;
  for (int a : actions) {
    if (r.done()) break;
    env->Step(a, r);
    ++applied;
    row(static_cast<int>(applied), a);
  }
  if (applied < actions.size()) {
    err << fmt::format("note: the episode ended after {} action(s); {} more "
                       "ignored\n",
                       applied, actions.size() - applied);
  }
  return 0;
}

// --- export -----------------------------------------------------------------

int CmdExport(ArgReader& args, std::ostream& out) {
  ExportOptions options;
  std::optional<ExportFormat> format;
  while (!args.Done()) {
    if (auto f = args.Option("--format")) {
      format = ParseExportFormat(*f);
      if (!format) {
        throw UsageError(fmt::format(
            "--format must be rtrack or pathfinder, got \"{}\"", *f));
      }
    } else if (auto o = args.Option("--out")) {
      options.output = *o;
    } else if (auto n = args.Option("--trials-per-day")) {
      const int64_t v = ParseInt(*n, "--trials-per-day");
      if (v < 1 || v > 1'000'000) {
        throw UsageError("--trials-per-day must be in [1, 1000000]");
      }
      options.trials_per_day = static_cast<int>(v);
    } else if (auto s = args.Option("--seconds-per-step")) {
      double v = 0.0;
      const char* end = s->data() + s->size();
      auto [ptr, ec] = std::from_chars(s->data(), end, v);
      if (ec != std::errc() || ptr != end || !(v > 0 && v <= 1e6)) {
        throw UsageError(fmt::format(
            "--seconds-per-step must be a number in (0, 1e6], got \"{}\"", *s));
      }
      options.seconds_per_step = v;
    } else if (args.Flag("--overwrite")) {
      options.overwrite = true;
    } else if (options.run_dir.empty() && args.Peek().rfind("-", 0) != 0) {
      options.run_dir = args.Next();
    } else {
      UnknownArgument("export", args.Peek());
    }
  }
  if (options.run_dir.empty()) {
    throw UsageError(
        "export needs a run folder\n  hint: navlab export runs/quickstart "
        "--format rtrack");
  }
  if (!format) {
    throw UsageError("export needs --format rtrack or --format pathfinder");
  }
  options.format = *format;
  out << ExportReport(RunExport(options));
  return 0;
}

// "a,b,c" -> {"a", "b", "c"}; "" -> {""}.
std::vector<std::string> SplitCommas(const std::string& text) {
  std::vector<std::string> parts;
  size_t start = 0;
  while (start <= text.size()) {
    const size_t end = std::min(text.find(',', start), text.size());
    parts.push_back(text.substr(start, end - start));
    start = end + 1;
  }
  return parts;
}

// A comma-separated list of integers in [lo, hi], for option `what`.
std::vector<int> ParseIntList(const std::string& text, const std::string& what,
                              int lo, int hi) {
  std::vector<int> values;
  for (const std::string& part : SplitCommas(text)) {
    const int64_t v = ParseInt(part, what);
    if (v < lo || v > hi) {
      throw UsageError(
          fmt::format("{} must be in [{}, {}], got {}", what, lo, hi, v));
    }
    values.push_back(static_cast<int>(v));
  }
  return values;
}

int CmdBench(const Registry& registry, ArgReader& args, std::ostream& out,
             std::ostream& err) {
  BenchOptions options;
  std::string json;
  auto one_int = [](const std::string& text, const std::string& what, int lo,
                    int hi) {
    const std::vector<int> v = ParseIntList(text, what, lo, hi);
    if (v.size() != 1) throw UsageError(what + " takes one integer");
    return v.front();
  };
  while (!args.Done()) {
    if (auto s = args.Option("--seconds")) {
      try {
        options.seconds = std::stod(*s);
      } catch (const std::exception&) {
        options.seconds = -1;
      }
      if (!(options.seconds > 0 && options.seconds <= 3600)) {
        throw UsageError(
            fmt::format("--seconds must be in (0, 3600], got \"{}\"", *s));
      }
    } else if (auto o = args.Option("--only")) {
      const auto& phases = BenchPhases();
      options.phases = SplitCommas(*o);
      for (const std::string& p : options.phases) {
        if (std::find(phases.begin(), phases.end(), p) != phases.end()) continue;
        const std::string near = NearestName(p, phases);
        throw UsageError(fmt::format(
            "--only: unknown phase \"{}\" (phases: peak, env, train, act)\n  hint: {}",
            p,
            near.empty() ? "navlab bench --only train,act"
                         : "did you mean `" + near + "`?"));
      }
    } else if (auto f = args.Option("--filter")) {
      options.filter = *f;
    } else if (auto l = args.Option("--lengths")) {
      options.lengths = ParseIntList(*l, "--lengths", 1, 4096);
    } else if (auto b = args.Option("--batch")) {
      options.batch_size = one_int(*b, "--batch", 1, 65536);
    } else if (auto r = args.Option("--reps")) {
      options.reps = one_int(*r, "--reps", 1, 1'000'000);
    } else if (auto w = args.Option("--warmup")) {
      options.warmup = one_int(*w, "--warmup", 0, 1'000'000);
    } else if (auto p = args.Option("--precision")) {
      if (!nn::ParseGemmPrecision(*p)) {
        throw UsageError(fmt::format(
            "--precision: unknown precision \"{}\"\n  hint: fp32 (the default) or bf16", *p));
      }
      options.precision = *p;
    } else if (auto t = args.Option("--threads")) {
      options.threads = one_int(*t, "--threads", 1, 256);
    } else if (auto j = args.Option("--json")) {
      json = *j;
    } else {
      UnknownArgument("bench", args.Peek());
    }
  }
  // a full run takes minutes: say what is done
  options.progress = [&err](const BenchResult& r) {
    err << (r.phase == "env" ? fmt::format("bench: {}: {:.2f} M steps/s\n",
                                           r.name, r.rate / 1e6)
                             : fmt::format("bench: {}: median {:.4f} ms\n",
                                           r.name, r.median_ms));
  };
  BenchMachine machine = DescribeMachine();
  if (options.precision != "fp32") {
    machine.gemm += fmt::format("; agents' products in {}", options.precision);
  }
  if (options.threads > 1) {
    machine.gemm += fmt::format("; agents on {} threads", options.threads);
  }
  const auto results = RunBenchmarks(registry, options);
  if (results.empty()) {
    std::string agents;
    for (const auto& a : BenchAgents()) {
      agents += (agents.empty() ? "" : ", ") + a;
    }
    throw UsageError(fmt::format(
        "no benchmark matches --only and --filter\n  hint: the agents "
        "benchmarked, if installed, are {}; navlab plugins --kind agent lists "
        "those installed",
        agents));
  }
  out << BenchTable(results, machine);
  if (!json.empty()) WriteFileAtomic(json, BenchJson(results, machine));
  return 0;
}

}  // namespace

int RunCli(const std::vector<std::string>& argv, std::ostream& out,
           std::ostream& err) {
  Registry registry;
  try {
    // Global options come before the command.
    std::vector<fs::path> plugin_dirs;
    ArgReader args(argv);
    std::string command;
    while (!args.Done()) {
      if (auto dir = args.Option("--plugin-path")) {
        plugin_dirs.emplace_back(*dir);
      } else if (IsHelp(args.Peek())) {
        out << kMainHelp;
        return 0;
      } else if (args.Flag("--version")) {
        out << "navlab " << NAVLAB_VERSION << "\n";
        return 0;
      } else if (args.Peek().rfind("-", 0) == 0) {
        throw UsageError(fmt::format("unknown option \"{}\"\n  hint: navlab --help",
                                     args.Peek()));
      } else {
        command = args.Next();
        break;
      }
    }
    if (command.empty()) {
      err << kMainHelp;
      return 2;
    }
    const std::map<std::string, const char*> helps = {
        {"plugins", kPluginsHelp},   {"describe", kDescribeHelp},
        {"validate", kValidateHelp}, {"run", kRunHelp},
        {"eval", kEvalHelp},         {"replay", kReplayHelp},
        {"bench", kBenchHelp},       {"export", kExportHelp}};
    auto help = helps.find(command);
    if (help == helps.end()) {
      std::vector<std::string> names;
      for (const auto& [n, h] : helps) names.push_back(n);
      const std::string near = NearestName(command, names);
      throw UsageError(fmt::format("unknown command \"{}\"\n  hint: {}", command,
                                   near.empty() ? "navlab --help"
                                                : "did you mean `" + near + "`?"));
    }
    // Help anywhere after the command.
    for (const auto& a : argv) {
      if (IsHelp(a)) {
        out << help->second;
        return 0;
      }
    }
    // Plugin folders after the command too (navlab run --plugin-path D f.toml).
    std::vector<std::string> rest;
    while (!args.Done()) {
      if (auto dir = args.Option("--plugin-path")) {
        plugin_dirs.emplace_back(*dir);
      } else {
        rest.push_back(args.Next());
      }
    }
    ArgReader command_args(rest);
    // The registry (and the plugin libraries) outlive the catch blocks
    // below, which may still refer to an exception a plugin threw.
    registry = Registry::LoadDefault(plugin_dirs);
    if (command == "plugins") return CmdPlugins(registry, command_args, out);
    if (command == "describe") return CmdDescribe(registry, command_args, out);
    if (command == "validate") return CmdValidate(registry, command_args, out);
    if (command == "run") return CmdRun(registry, command_args, out);
    if (command == "eval") return CmdEval(registry, command_args, out);
    if (command == "bench") return CmdBench(registry, command_args, out, err);
    if (command == "export") return CmdExport(command_args, out);
    return CmdReplay(registry, command_args, out, err);
  } catch (const Error& e) {
    err << e.what() << "\n";
    return e.ExitCode();
  } catch (const std::exception& e) {
    err << "error: " << e.what() << "\n";
    return 1;
  }
}

}  // namespace navlab
