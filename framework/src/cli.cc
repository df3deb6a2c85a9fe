#include "cli.h"

#include <fmt/format.h>
#include <pthread.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <charconv>
#include <fstream>
#include <optional>
#include <sstream>
#include <thread>

#include "bench.h"
#include "config.h"
#include "eval.h"
#include "navlab/io.h"
#include "navlab/nn/gemm.h"
#include "navlab/random.h"
#include "registry.h"
#include "report.h"
#include "run_folder.h"
#include "run_summary.h"
#include "runner.h"
#include "slurm.h"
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
  describe NAME [--markdown]
                     print a plugin's parameters: type, default, unit, range, doc
  validate FILE [--set KEY=VALUE]... [--out DIR]
                     check an experiment file against the plugins; run nothing
  run FILE [--set KEY=VALUE]... [--out DIR] [--jobs N] [--threads N]
      [--resume | --overwrite] [--state-every T] [--shard K/N] [--no-report] [--quiet]
                     run every trial of an experiment file; print a summary
                     table and make the report
  status RUN_DIR     which trials of a run are complete, partial, not started
  report RUN_DIR [--out DIR] [REPORT OPTIONS]
                     the HTML report of a run (figures, tables, statistics)
  slurm FILE [--out DIR] [--script PATH] [--partition P] [--time T] [--cpus C]
        [--mem M] [--account A] [--shards N] [--array-max M] [--set KEY=VALUE]...
        [--submit]
                     write (and submit) a SLURM job-array script for the trials
  eval TRIAL_DIR [--episodes N] [--phase NAME] [--checkpoint DIR] [--output DIR] [--seed S]
       [--set KEY=VALUE]... [--attention] [--hidden] [--overwrite]
                     run a trained trial's agent greedily; write a per-step trace
  export RUN_DIR --format rtrack|pathfinder [--out DIR] [--overwrite]
         [--trials-per-day N] [--seconds-per-step S]
                     write a run's tracks for Rtrack or Pathfinder
  replay ENV [--set KEY=VALUE]... [--seed N] --actions 3,3,1,... | --actions @FILE
                     step an environment through actions, print a CSV trace
  bench [--only peak|env|train|act] [--filter TEXT] [--seconds S] [--lengths 5,45,75]
        [--batch B] [--reps N] [--warmup N] [--precision P] [--threads N] [--json FILE]
                     speed, one core unless --threads: environment (+ encoder)
                     steps; the learning agents' training and acting steps

options:
  --plugin-path DIR  also load plugins from DIR (before the default folders;
                     NAVLAB_PLUGIN_PATH adds more, colon-separated)
  -h, --help         help for navlab or for a command (navlab run --help,
                     or navlab help run)
  --version          print the version

exit codes: 0 success, 1 runtime failure, 2 bad input (usage, file, parameter),
  3 (status) some trials incomplete, 75 (run) stopped by SIGTERM/SIGINT with
  the trials' state saved: resume with --resume.
docs: docs/experiments.md (file reference), docs/writing-plugins.md.
)";

constexpr const char* kPluginsHelp = R"(usage: navlab plugins [--kind env|encoder|agent] [--verbose]

Lists the plugins found in the plugin folders: name, kind and summary. A
file that fails to load (refused, crashed while loading, a symlink loop, ...)
is skipped with a warning naming it and the reason.
  --kind K     only plugins of kind K
  --verbose    also print each plugin's library file, and the skipped files
               with the reason and a hint
)";

constexpr const char* kDescribeHelp = R"(usage: navlab describe NAME [--markdown]

Prints plugin NAME's summary, its parameters (type, default, unit, allowed
range or values, whether it may change between protocol phases, one-line
doc), its presets and, for an agent, what it records for navlab eval
(--attention, --hidden).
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

constexpr const char* kRunHelp = R"(usage: navlab run FILE [--set KEY=VALUE]... [--out DIR] [--jobs N] [--threads N] [--resume | --overwrite] [--shard K/N] [--state-every T] [--no-report] [--quiet]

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
  --resume         continue the run in DIR: keep complete trials, continue
                   partial ones from their saved state (the results are the
                   same bytes as an uninterrupted run's), start the others;
                   refused for a folder of another experiment
  --overwrite      delete what an earlier run wrote into DIR and start again;
                   refused when DIR holds anything navlab did not write
  --shard K/N      run only the K-th of N disjoint parts of the trials (trial
                   i, from 0 in trials.csv order, is in part i % N + 1); the
                   N parts may run at once, into one DIR (docs/cluster.md)
  --state-every T  save each trial's state for --resume every T of wall time
                   (e.g. 600s, 10m, 1h; default 10m) or every T episodes
                   (e.g. 50ep); also on SIGTERM/SIGINT
  --no-report      do not make the report at the end (NAVLAB_NO_REPORT=1
                   does the same; the tests set it)
  --quiet          no progress on stderr

Writes DIR/experiment.toml, DIR/trials.csv and per trial DIR/<trial>/
{resolved.toml, episodes.csv[, trajectories.csv], status.toml}, the agent's
saved model and, with experiment.checkpoint_every = k, checkpoints/episode_<n>/
every k episodes. A trial's status.toml says whether it is complete; an
unfinished one has episodes.partial.csv and state.navlab instead of
episodes.csv. DIR is locked while a run writes into it.

Progress goes to stderr: on a terminal one line redrawn in place; otherwise
(a pipe, a log) plain lines, one per trial that ends and a progress line
with an ETA once a minute. At the end stdout gets a summary table of DIR's
complete trials, one row per variant and sweep point (seeds and sweep keys
naming the platform pooled): the trials, their success and latency over the
last 100 episodes of the last learning phase and the target quadrant share
of the last phase that does not learn (a probe), each the mean +- the
half-width of the 95% Student t interval over the trials. Then, when the
run is not sharded and every trial is complete, `navlab report DIR` makes
DIR/report/index.html; a report that fails prints a warning and the command
to retry, and leaves the exit code alone.

On SIGTERM or SIGINT (what a scheduler sends before it preempts a job) each
running trial saves its state at its next episode boundary and the run exits
with code 75; a second SIGINT stops at once. See docs/experiments.md and
docs/cluster.md.
)";

constexpr const char* kStatusHelp = R"(usage: navlab status RUN_DIR

Lists the trials of the run in RUN_DIR: complete, partial (with the episode
its saved state is at), failed or not started; whether a run is writing into
the folder now; and an estimate of the time left. Exit code 0 when every
trial is complete, 3 otherwise.
)";

constexpr const char* kReportHelp = R"(usage: navlab report RUN_DIR [--out DIR] [REPORT OPTIONS]

Makes the HTML report of the run in RUN_DIR with navlab's Python report
package (learning curves, probe and comparison figures, tables, statistics):
  python3 -m navlab_report RUN_DIR --out DIR --navlab <this navlab> --quiet [REPORT OPTIONS]
with the package's folder (share/navlab/python beside this navlab's bin/)
first on PYTHONPATH. The interpreter is NAVLAB_PYTHON, else /usr/bin/python3;
it needs matplotlib, numpy, scipy and pandas (apt-get install
python3-matplotlib python3-pandas python3-scipy; scripts/dev.sh run installs
them). The report is written into a new folder and renamed over DIR when it
is complete; an older report in DIR is replaced (only the files it lists in
DIR/navlab_report.toml), anything else there is refused.
  --out DIR        the report's folder (default RUN_DIR/report)
  REPORT OPTIONS   any other argument after RUN_DIR goes to the package
Exit code: the package's; 2 when the interpreter or its packages are missing.
`navlab run` makes the report itself at the end of a complete run.
)";

constexpr const char* kSlurmHelp = R"(usage: navlab slurm FILE [--out DIR] [--script PATH] [--partition P] [--time T] [--cpus C] [--mem M] [--account A] [--shards N] [--array-max M] [--set KEY=VALUE]... [--submit]

Checks experiment FILE as `navlab validate` does, then writes a bash script
for sbatch: a job array whose task K of N runs
  navlab [--plugin-path DIR]... run FILE --out DIR --shard K/N --resume
      --jobs J --threads T [--set ...]
with this navlab binary and its plugin folders (J trials of the shard at
once, T cores each). 120 s before a task's time limit SLURM signals it (USR1,
passed on to navlab as TERM): navlab saves its state and exits 75, and the
task requeues itself and resumes. On scancel, preemption or scontrol
requeue navlab gets TERM and saves too; a requeued task resumes. Run with
bash (or --submit), the script submits the array and a check job that runs
`navlab status DIR` once every task has ended and, when every trial is
complete, `navlab report DIR`; with sbatch, the array only.
  --out DIR        the run folder (default as for `navlab run`): new, empty or
                   a run of this experiment; task logs go to
                   DIR/.navlab/slurm/<array job>_<task>.log
  --script PATH    the script (default: DIR.slurm.sh, beside the run folder);
                   an existing file is replaced only if `navlab slurm` wrote it
  --partition P    sbatch --partition (default: the cluster's)
  --time T         time limit of a task, e.g. 90, 12:00:00, 2-00:00:00
                   (default: the partition's); at least 5 minutes
  --cpus C         cores of a task (default 1; the DQN agents use 2)
  --mem M          memory of a task, e.g. 4000 (MB) or 16G
  --account A      sbatch --account
  --shards N       array tasks (default: one per trial); trial i, in
                   trials.csv order, runs in task i % N + 1
  --array-max M    at most M tasks at once (--array=1-N%M)
  --set KEY=VALUE  an override, as for `navlab run`; every task gets it
  --submit         also submit (bash SCRIPT submit) and print the job ids
See docs/cluster.md.
)";

constexpr const char* kEvalHelp = R"(usage: navlab eval TRIAL_DIR [--episodes N] [--phase NAME] [--checkpoint DIR] [--output DIR] [--seed S] [--set KEY=VALUE]... [--attention] [--hidden] [--overwrite]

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
  --attention       also write DIR/attention.csv: the attention weights of
                    the query that chose each action (a transformer agent,
                    e.g. dtqn; eval names the agents that record them)
  --hidden          also write DIR/hidden.csv: the recurrent state behind
                    each step's action values (a recurrent agent, e.g. drqn)
  --overwrite       replace an existing eval folder (one holding eval.toml)

Writes DIR/eval.toml (the configuration used), DIR/episodes.csv (the columns
of training's) and DIR/trace.csv, one row per step:
  episode,step,x,y,heading,action,reward,q_<action>...,obs_<element>...
where x, y, heading are the pose the action was chosen in (before the step),
reward what the step earned, q_* the agent's action values (omitted for
agents without them) and obs_* the encoded observation it saw. Each episode
ends with a row of its final pose (action -1, reward 0, no q or obs values).
With --attention, attention.csv has one row per step, layer, head and key:
  episode,step,layer,head,key_step,lag,weight
(the acting query's softmax weights over the context, summing to 1 over the
keys; lag 0 is the current observation, key_step = step - lag). That is
layers x heads x keys rows per step, about 30 bytes each: 100 episodes of
100 steps of the paper's network (2 x 8 x 45) write some 200 MB, so try
--episodes 5 first. With --hidden, hidden.csv has one row per step:
  episode,step,h0,...,h<H-1>
(drqn: the GRU's state, or an LSTM's h). Recording changes no result:
episodes.csv and trace.csv are the same with and without these flags.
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
                  flops, ...); an existing FILE is replaced only if
                  navlab bench wrote it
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
        throw UsageError(fmt::format(
            "option {} needs a value\n  hint: {} VALUE or {}=VALUE", name,
            name, name));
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
  // An option naming an output folder: an empty value (an unset shell
  // variable in --out "$DIR") is refused rather than taken for the default.
  std::optional<std::string> FolderOption(const std::string& name) {
    std::optional<std::string> v = Option(name);
    if (v && v->empty()) {
      throw UsageError(fmt::format(
          "{} needs a folder name, got an empty string\n  hint: leave {} out "
          "for the default folder",
          name, name));
    }
    return v;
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

// A count of trials or threads (--jobs, --threads): in [1, 1024].
int CountOption(const std::string& text, const std::string& what,
                const char* unit) {
  const int64_t v = ParseInt(text, what);
  if (v < 1 || v > 1024) {
    throw UsageError(fmt::format(
        "{} ({}) must be between 1 and 1024, got {}\n  hint: this machine "
        "has {} core(s)",
        what, unit, v, std::max(1u, std::thread::hardware_concurrency())));
  }
  return static_cast<int>(v);
}

// Refuses, before minutes of benchmarks, a --json FILE that navlab bench
// would replace without having written it.
void CheckBenchJsonTarget(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return;
  std::string head(64, '\0');
  std::ifstream in(path, std::ios::binary);
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  head.resize(static_cast<size_t>(in.gcount()));
  // how BenchJson begins
  if (!fs::is_regular_file(path, ec) ||
      head.rfind("{\n  \"machine\": {\"cpu\": ", 0) != 0) {
    throw UsageError(fmt::format(
        "--json {} exists and was not written by navlab bench; nothing was "
        "run\n  hint: name a new file, or move that one away",
        path.string()));
  }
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

int CmdPlugins(Registry& registry, ArgReader& args, std::ostream& out) {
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
  registry.LoadAll();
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
    for (const auto& e : registry.load_errors()) {
      out << "skipped: " << e.Message() << "\n";
    }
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
  if (d.records.attention || d.records.hidden) {
    out += "\nrecords (navlab eval):";
    if (d.records.attention) out += " attention (--attention)";
    if (d.records.attention && d.records.hidden) out += ",";
    if (d.records.hidden) out += " hidden state (--hidden)";
    out += "\n";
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

int CmdDescribe(Registry& registry, ArgReader& args, std::ostream& out) {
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
  registry.LoadAll();  // "did you mean" needs every name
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

int CmdValidate(Registry& registry, ArgReader& args, std::ostream& out) {
  ExperimentArgs e;
  std::string out_dir;
  while (!args.Done()) {
    if (ReadSet(args, e.sets)) continue;
    if (auto o = args.FolderOption("--out")) {
      out_dir = *o;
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
  const Experiment experiment = LoadExperiment(e.file, e.sets, /*expand=*/false);
  registry.LoadFor(experiment);
  ValidateTrials(registry, experiment);
  CheckOutputFolder(experiment, OutputFolder(experiment, out_dir),
                    !out_dir.empty());
  // a sweep or variant may set experiment.episodes
  int64_t fewest = experiment.settings.episodes, most = fewest;
  if (!experiment.groups.empty()) {
    fewest = most = experiment.groups.front().first.experiment.episodes;
    for (const TrialGroup& g : experiment.groups) {
      fewest = std::min(fewest, g.first.experiment.episodes);
      most = std::max(most, g.first.experiment.episodes);
    }
  }
  out << fmt::format("{}: ok, experiment \"{}\": {} trial(s), {} episodes {}\n",
                     e.file, experiment.settings.name, experiment.trial_count,
                     fewest == most ? fmt::format("{}", most)
                                    : fmt::format("{} to {}", fewest, most),
                     fewest == most ? "each" : "per trial");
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

// --state-every: "600s", "10m", "1h" or "50ep".
void ParseStateEvery(const std::string& value, RunOptions& options) {
  const auto digits = value.find_first_not_of("0123456789.");
  const std::string number = value.substr(0, digits);
  const std::string unit = digits == std::string::npos ? "" : value.substr(digits);
  const std::string hint =
      "\n  hint: e.g. --state-every 10m (wall time: s, m or h) or --state-every "
      "50ep (episodes)";
  double v = 0.0;
  try {
    size_t used = 0;
    v = std::stod(number, &used);
    if (used != number.size()) throw std::invalid_argument(number);
  } catch (const std::exception&) {
    throw UsageError(fmt::format("--state-every: \"{}\" is not a duration{}", value, hint));
  }
  if (!(v > 0.0)) {
    throw UsageError(fmt::format("--state-every must be positive, got \"{}\"{}", value, hint));
  }
  if (unit == "ep") {
    if (v != std::floor(v)) {
      throw UsageError(fmt::format("--state-every: \"{}\" is not a whole number of episodes{}",
                                   value, hint));
    }
    options.state_every_episodes = static_cast<int64_t>(v);
    options.state_every_seconds = std::numeric_limits<double>::infinity();
  } else if (unit == "s" || unit == "m" || unit == "h") {
    options.state_every_seconds = v * (unit == "s" ? 1.0 : unit == "m" ? 60.0 : 3600.0);
  } else {
    throw UsageError(fmt::format("--state-every: \"{}\" needs a unit{}", value, hint));
  }
}

// "K/N" -> shard_index K-1, shard_count N.
void ParseShard(const std::string& value, RunOptions& options) {
  const auto slash = value.find('/');
  const std::string hint = "\n  hint: e.g. --shard 2/8 runs the second of 8 parts";
  if (slash == std::string::npos) {
    throw UsageError(fmt::format("--shard: \"{}\" is not K/N{}", value, hint));
  }
  const int64_t k = ParseInt(value.substr(0, slash), "--shard K");
  const int64_t n = ParseInt(value.substr(slash + 1), "--shard N");
  if (n < 1 || k < 1 || k > n) {
    throw UsageError(fmt::format("--shard {}: K must be in 1..N and N at least 1{}", value,
                                 hint));
  }
  options.shard_index = static_cast<int>(k - 1);
  options.shard_count = static_cast<int>(n);
}

// SIGTERM and SIGINT while `navlab run` runs: blocked in every thread and
// taken by one thread of their own (sigtimedwait), never by a thread that
// computes. A handler would run on the stack of whichever thread the signal
// interrupts, and oneDNN's JIT kernels run with the stack pointer in memory
// of their own: a SIGTERM that landed in one wrote its signal frame (several
// KB with the AVX-512 state) over the heap, and the state save that followed
// aborted ("corrupted size vs. prev_size"). The first signal asks the trials
// to stop (RequestStop); a second SIGINT ends the process at once, as Ctrl-C
// does. Build one before the threads start (they inherit the mask); the
// destructor restores the mask, so that a signal after the run acts as
// before it.
class StopSignals {
 public:
  StopSignals() {
    sigemptyset(&signals_);
    sigaddset(&signals_, SIGTERM);
    sigaddset(&signals_, SIGINT);
    pthread_sigmask(SIG_BLOCK, &signals_, &old_mask_);
    thread_ = std::thread([this] { Wait(); });
  }
  ~StopSignals() {
    done_.store(true);
    // wakes the thread (the signal is blocked, so it only reaches its wait)
    pthread_kill(thread_.native_handle(), SIGTERM);
    thread_.join();
    pthread_sigmask(SIG_SETMASK, &old_mask_, nullptr);
  }
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;

 private:
  void Wait() {
    bool stopping = false;
    const timespec tick{1, 0};  // in case a wake-up is missed
    while (!done_.load()) {
      const int signal = sigtimedwait(&signals_, nullptr, &tick);
      if (done_.load()) break;  // the destructor's wake-up
      if (signal < 0) continue;  // the tick (EAGAIN) or EINTR
      if (signal == SIGINT && stopping) {
        // A second Ctrl-C stops at once: SIGINT's default action.
        std::signal(SIGINT, SIG_DFL);
        sigset_t only;
        sigemptyset(&only);
        sigaddset(&only, SIGINT);
        pthread_sigmask(SIG_UNBLOCK, &only, nullptr);
        raise(SIGINT);
        _exit(128 + SIGINT);  // if SIGINT was ignored when navlab started
      }
      RequestStop();
      if (!stopping) {
        constexpr char kMessage[] =
            "\nnavlab: stopping: each running trial saves its state at its next "
            "episode boundary (Ctrl-C again to stop at once)\n";
        const ssize_t ignored = write(STDERR_FILENO, kMessage, sizeof kMessage - 1);
        (void)ignored;
      }
      stopping = true;
    }
  }

  sigset_t signals_{};
  sigset_t old_mask_{};
  std::atomic<bool> done_{false};
  std::thread thread_;  // last: it uses the members above
};

// Whether NAVLAB_NO_REPORT asks `navlab run` for no report: set, and not
// empty or "0".
bool NoReportFromEnvironment() {
  const char* v = std::getenv("NAVLAB_NO_REPORT");
  return v && *v && std::string(v) != "0";
}

// The end of `navlab run`: the summary table of the run folder and, for a
// complete unsharded run, the report; the last line says where the report
// is, or how to make it. Never changes the run's exit code.
void FinishRun(const RunOptions& options, const RunReport& report,
               bool make_report, const std::vector<fs::path>& plugin_dirs,
               std::ostream& out, std::ostream& err) {
  const std::string dir = options.output.string();
  try {
    out << FormatRunSummary(SummarizeRun(options.output));
  } catch (const std::exception& e) {
    err << fmt::format("warning: no summary of {}: {}\n", dir, e.what());
  }
  const std::string retry = fmt::format("navlab report {}", dir);
  if (options.shard_count > 1) {
    out << fmt::format(
        "report: not made by a shard; once every shard has ended: {}\n", retry);
    return;
  }
  if (!report.all_complete()) {
    out << fmt::format(
        "report: not made, {} trial(s) not complete; once they are "
        "(or now, of the complete ones): {}\n",
        report.trials - report.completed - report.skipped, retry);
    return;
  }
  if (!make_report) {
    out << fmt::format(
        "report: not made ({}); make it with: {}\n",
        NoReportFromEnvironment() ? "NAVLAB_NO_REPORT is set" : "--no-report",
        retry);
    return;
  }
  ReportOptions r;
  r.run_dir = options.output;
  r.plugin_dirs = plugin_dirs;
  std::string why;
  try {
    const int code = MakeReport(r, out, err);
    if (code == 0) {
      out << fmt::format("report: {}\n",
                         (ReportOutput(r) / "index.html").string());
      return;
    }
    why = fmt::format("the report package ended with exit code {}", code);
  } catch (const std::exception& e) {
    why = e.what();
  }
  err << fmt::format(
      "warning: the report was not made (the run's results are "
      "complete): {}\n  retry: {}\n",
      why, retry);
  out << fmt::format("report: not made (see the warning); retry: {}\n", retry);
}

int CmdRun(Registry& registry, ArgReader& args,
           const std::vector<fs::path>& plugin_dirs, std::ostream& out,
           std::ostream& err) {
  ExperimentArgs e;
  RunOptions options;
  bool quiet = false;
  bool make_report = !NoReportFromEnvironment();
  std::string out_dir;
  while (!args.Done()) {
    if (ReadSet(args, e.sets)) continue;
    if (auto o = args.FolderOption("--out")) {
      out_dir = *o;
    } else if (auto j = args.Option("--jobs")) {
      options.jobs = CountOption(*j, "--jobs", "trials at once");
    } else if (auto t = args.Option("--threads")) {
      options.threads = CountOption(*t, "--threads", "threads per trial");
    } else if (auto sh = args.Option("--shard")) {
      ParseShard(*sh, options);
    } else if (auto se = args.Option("--state-every")) {
      ParseStateEvery(*se, options);
    } else if (args.Flag("--overwrite")) {
      options.overwrite = true;
    } else if (args.Flag("--resume")) {
      options.resume = true;
    } else if (args.Flag("--quiet") || args.Flag("-q")) {
      quiet = true;
    } else if (args.Flag("--no-report")) {
      make_report = false;
    } else if (e.file.empty() && args.Peek().rfind("-", 0) != 0) {
      e.file = args.Next();
    } else {
      UnknownArgument("run", args.Peek());
    }
  }
  if (e.file.empty()) throw UsageError("run needs an experiment file\n  hint: navlab run experiments/quickstart.toml");
  if (options.resume && options.overwrite) {
    throw UsageError("--resume and --overwrite exclude each other\n  hint: --resume "
                     "continues a run, --overwrite deletes it and starts again");
  }
  // before anything that may start a thread
  std::optional<StopSignals> stop_signals(std::in_place);
  const Experiment experiment = LoadExperiment(e.file, e.sets);
  registry.LoadFor(experiment);
  options.output = OutputFolder(experiment, out_dir);
  CheckOutputFolder(experiment, options.output, !out_dir.empty());
  options.keep = {fs::path(e.file)};
  options.progress = quiet                        ? ProgressOutput::kNone
                     : isatty(STDERR_FILENO) != 0 ? ProgressOutput::kTerminal
                                                  : ProgressOutput::kLog;
  const RunReport report = RunExperiment(registry, experiment, options);
  stop_signals.reset();
  const std::string shard =
      options.shard_count > 1
          ? fmt::format(" (shard {}/{})", options.shard_index + 1, options.shard_count)
          : "";
  const std::string kept =
      report.skipped > 0 ? fmt::format(", {} complete before", report.skipped) : "";
  if (report.stopped > 0 || report.not_started > 0) {
    out << fmt::format(
        "stopped{}: {} of {} trial(s) complete{}, {} saved to resume, {} not "
        "started; results in {}\n  resume with: navlab run {} --out {} --resume\n",
        shard, report.completed + report.skipped, report.trials, kept, report.stopped,
        report.not_started, options.output.string(), e.file, options.output.string());
    FinishRun(options, report, make_report, plugin_dirs, out, err);
    return report.failed > 0 ? 1 : 75;
  }
  out << fmt::format("{} of {} trial(s) completed{}{}; results in {}\n",
                     report.completed + report.skipped, report.trials, shard, kept,
                     options.output.string());
  FinishRun(options, report, make_report, plugin_dirs, out, err);
  return report.failed == 0 ? 0 : 1;
}

// --- report ----------------------------------------------------------------

int CmdReport(ArgReader& args, const std::vector<fs::path>& plugin_dirs,
              std::ostream& out, std::ostream& err) {
  ReportOptions options;
  options.plugin_dirs = plugin_dirs;
  while (!args.Done()) {
    if (auto o = args.FolderOption("--out")) {
      options.output = *o;
    } else if (options.run_dir.empty() && args.Peek().rfind("-", 0) != 0) {
      options.run_dir = args.Next();
    } else if (options.run_dir.empty()) {
      throw UsageError(fmt::format(
          "navlab report takes the run folder first, then the report's options "
          "(got \"{}\" first)\n  hint: navlab report runs/quickstart {}",
          args.Peek(), args.Peek()));
    } else {
      options.extra_args.push_back(args.Next());
    }
  }
  if (options.run_dir.empty()) {
    throw UsageError(
        "report needs a run folder\n  hint: navlab report runs/quickstart");
  }
  const int code = MakeReport(options, out, err);
  if (code == 0) {
    out << fmt::format("report: {}\n",
                       (ReportOutput(options) / "index.html").string());
  }
  return code;
}

// --- status ------------------------------------------------------------------------

int CmdStatus(ArgReader& args, std::ostream& out) {
  std::string dir;
  while (!args.Done()) {
    if (dir.empty() && args.Peek().rfind("-", 0) != 0) {
      dir = args.Next();
    } else {
      UnknownArgument("status", args.Peek());
    }
  }
  if (dir.empty()) throw UsageError("status needs a run folder\n  hint: navlab status runs/quickstart");
  namespace rf = run_folder;
  if (std::error_code ec; !fs::is_directory(dir, ec)) {
    throw UsageError(fmt::format(
        "{} {}\n  hint: pass the --out folder of a navlab run, e.g. navlab "
        "status runs/quickstart",
        dir, fs::exists(dir, ec) ? "is not a folder" : "does not exist"));
  }
  const std::optional<rf::Marker> marker = rf::ReadMarker(dir);
  if (!marker) {
    throw UsageError(fmt::format(
        "{} is not a navlab run folder (no {}/{})\n  hint: pass the --out folder "
        "of a navlab run (runs made before navlab 0.1's resumable runs have none)",
        dir, rf::kMetaDir, rf::kMarkerFile));
  }
  int complete = 0, partial = 0, failed = 0, not_started = 0;
  int64_t episodes_left = 0;
  double rate_seconds = 0.0;
  int64_t rate_episodes = 0;
  size_t width = 5;
  for (const auto& id : marker->trials) width = std::max(width, id.size());
  out << fmt::format("{:<{}}  {:<11}  {:>17}\n", "trial", width, "state", "episodes");
  for (const auto& id : marker->trials) {
    const rf::TrialStatus s = rf::ReadTrialStatus(fs::path(dir) / id);
    std::string episodes =
        s.episodes > 0 ? fmt::format("{}/{}", s.episodes_done, s.episodes) : "-";
    switch (s.state) {
      case rf::TrialStatus::State::kComplete: ++complete; break;
      case rf::TrialStatus::State::kPartial: ++partial; break;
      case rf::TrialStatus::State::kFailed: ++failed; break;
      case rf::TrialStatus::State::kNotStarted: ++not_started; break;
    }
    if (s.state == rf::TrialStatus::State::kPartial && s.seconds > 0 && s.episodes_done > 0) {
      rate_seconds += s.seconds;
      rate_episodes += s.episodes_done;
    }
    if (s.state != rf::TrialStatus::State::kComplete) {
      // Not started: assume the episodes of the trials that have a status.
      episodes_left += s.episodes > 0 ? s.episodes - s.episodes_done : -1;
    }
    out << fmt::format("{:<{}}  {:<11}  {:>17}{}\n", id, width, rf::StateName(s.state),
                       episodes, s.error.empty() ? "" : "  " + s.error.substr(0, s.error.find('\n')));
  }
  const bool running = rf::RunFolderInUse(dir);
  out << fmt::format("{} trial(s): {} complete, {} partial, {} failed, {} not started; {}\n",
                     marker->trials.size(), complete, partial, failed, not_started,
                     running ? "a navlab run is writing into the folder now"
                             : "no run is writing into it");
  if (complete < static_cast<int>(marker->trials.size()) && rate_episodes > 0 &&
      episodes_left >= 0) {
    // Per trial: its saved episodes over its saved wall time, for the
    // episodes left, one trial at a time (divide by the jobs you run).
    const double seconds = static_cast<double>(episodes_left) * rate_seconds /
                           static_cast<double>(rate_episodes);
    const int64_t minutes = static_cast<int64_t>(seconds / 60.0 + 0.5);
    out << fmt::format("time left: about {}h{:02}m of trial time at the partial "
                       "trials' pace (divide by the trials that run at once)\n",
                       minutes / 60, minutes % 60);
  }
  if (complete < static_cast<int>(marker->trials.size()) && !running) {
    out << "  hint: navlab run <experiment file> --out " << dir
        << " --resume continues it\n";
  }
  return complete == static_cast<int>(marker->trials.size()) ? 0 : 3;
}

// --- slurm --------------------------------------------------------------------------

int CmdSlurm(Registry& registry, ArgReader& args,
             const std::vector<fs::path>& plugin_dirs, std::ostream& out) {
  SlurmOptions options;
  auto count = [](const std::string& text, const std::string& what) {
    const int64_t v = ParseInt(text, what);
    if (v < 1 || v > 1'000'000) {
      throw UsageError(fmt::format(
          "{} must be in [1, 1000000], got {}\n  hint: navlab slurm --help",
          what, v));
    }
    return static_cast<int>(v);
  };
  while (!args.Done()) {
    if (ReadSet(args, options.sets)) continue;
    if (auto o = args.FolderOption("--out")) {
      options.output = *o;
    } else if (auto s = args.Option("--script")) {
      options.script = *s;
    } else if (auto p = args.Option("--partition")) {
      options.partition = *p;
    } else if (auto t = args.Option("--time")) {
      options.time = *t;
    } else if (auto c = args.Option("--cpus")) {
      options.cpus = count(*c, "--cpus");
    } else if (auto m = args.Option("--mem")) {
      options.mem = *m;
    } else if (auto a = args.Option("--account")) {
      options.account = *a;
    } else if (auto n = args.Option("--shards")) {
      options.shards = count(*n, "--shards");
    } else if (auto m2 = args.Option("--array-max")) {
      options.array_max = count(*m2, "--array-max");
    } else if (args.Flag("--submit")) {
      options.submit = true;
    } else if (options.file.empty() && args.Peek().rfind("-", 0) != 0) {
      options.file = args.Next();
    } else {
      UnknownArgument("slurm", args.Peek());
    }
  }
  if (options.file.empty()) {
    throw UsageError(
        "slurm needs an experiment file\n  hint: navlab slurm "
        "experiments/quickstart.toml --time 4:00:00");
  }
  // the tasks run this very binary, with the same plugin folders
  options.navlab = fs::read_symlink("/proc/self/exe");
  options.plugin_dirs = plugin_dirs;
  return RunSlurmCommand(registry, options, out);
}

// --- eval ---------------------------------------------------------------------------

int CmdEval(Registry& registry, ArgReader& args, std::ostream& out) {
  EvalOptions options;
  while (!args.Done()) {
    if (ReadSet(args, options.sets)) continue;
    if (auto n = args.Option("--episodes")) {
      options.episodes = ParseInt(*n, "--episodes");  // range: RunEval
    } else if (auto c = args.Option("--checkpoint")) {
      options.checkpoint = *c;
    } else if (auto ph = args.Option("--phase")) {
      options.phase = *ph;
    } else if (auto o = args.FolderOption("--output")) {
      options.output = *o;
    } else if (auto o2 = args.FolderOption("--out")) {
      options.output = *o2;
    } else if (auto s = args.Option("--seed")) {
      const int64_t v = ParseInt(*s, "--seed");
      if (v < 0) throw UsageError("--seed must be >= 0");
      options.seed = static_cast<uint64_t>(v);
    } else if (args.Flag("--overwrite")) {
      options.overwrite = true;
    } else if (args.Flag("--attention")) {
      options.attention = true;
    } else if (args.Flag("--hidden")) {
      options.hidden = true;
    } else if (options.trial_dir.empty() && args.Peek().rfind("-", 0) != 0) {
      options.trial_dir = args.Next();
    } else {
      UnknownArgument("eval", args.Peek());
    }
  }
  if (options.trial_dir.empty()) {
    throw UsageError(
        "eval needs a trial folder\n  hint: navlab eval runs/quickstart/dtqn/seed_0");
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
      std::error_code ec;
      throw UsageError(fmt::format(
          "cannot read actions file {}: {}\n  hint: @FILE names a text file "
          "of action indices separated by commas, spaces or new lines",
          source,
          !fs::exists(source, ec)     ? "it does not exist"
          : fs::is_directory(source, ec) ? "it is a folder"
          : !fs::is_regular_file(source, ec)
              ? "it is not a regular file"
              : std::strerror(errno)));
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

int CmdReplay(Registry& registry, ArgReader& args, std::ostream& out,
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
  registry.Load({{PluginKind::kEnv, env_name}});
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
    } else if (auto o = args.FolderOption("--out")) {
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

int CmdBench(Registry& registry, ArgReader& args, std::ostream& out,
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
  if (!json.empty()) CheckBenchJsonTarget(json);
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
  registry.LoadAll();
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
        {"bench", kBenchHelp},       {"export", kExportHelp},
        {"status", kStatusHelp},     {"slurm", kSlurmHelp},
        {"report", kReportHelp}};
    // `navlab help [COMMAND]`: the same as `navlab [COMMAND] --help`.
    bool help_asked = false;
    if (command == "help") {
      if (args.Done()) {
        out << kMainHelp;
        return 0;
      }
      command = args.Next();
      if (!args.Done()) {
        throw UsageError(fmt::format("navlab help takes one command, not \"{}\"\n"
                                     "  hint: navlab help run",
                                     args.Peek()));
      }
      help_asked = true;
    }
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
      if (help_asked || IsHelp(a)) {
        out << help->second;
        if (command == "report") out << ReportPackageHelp();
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
    if (command == "status") return CmdStatus(command_args, out);
    if (command == "report")
      return CmdReport(command_args, plugin_dirs, out, err);
    // The registry (and the plugin libraries) outlive the catch blocks
    // below, which may still refer to an exception a plugin threw. Each
    // command loads the plugins it needs; a file skipped on the way is a
    // warning (the error, if the command needs it, comes from the registry).
    registry = Registry::FindDefault(plugin_dirs);
    const auto warn = [&err](const LoadFailure& f) {
      err << fmt::format("warning: plugin file {} skipped: {}\n",
                         f.file.string(), f.reason);
    };
    for (const LoadFailure& f : registry.load_errors()) warn(f);
    registry.set_on_skip(warn);
    if (command == "plugins") return CmdPlugins(registry, command_args, out);
    if (command == "describe") return CmdDescribe(registry, command_args, out);
    if (command == "validate") return CmdValidate(registry, command_args, out);
    if (command == "run")
      return CmdRun(registry, command_args, plugin_dirs, out, err);
    if (command == "eval") return CmdEval(registry, command_args, out);
    if (command == "bench") return CmdBench(registry, command_args, out, err);
    if (command == "export") return CmdExport(command_args, out);
    if (command == "slurm") {
      return CmdSlurm(registry, command_args, plugin_dirs, out);
    }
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
