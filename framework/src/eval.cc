#include "eval.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <iterator>
#include <map>
#include <memory>
#include <set>
#include <thread>

#include "config.h"
#include "navlab/io.h"
#include "navlab/random.h"
#include "run_folder.h"
#include "runner.h"

namespace navlab {

namespace fs = std::filesystem;

std::vector<std::string> UniqueNames(std::vector<std::string> names) {
  std::set<std::string> taken(names.begin(), names.end());
  std::set<std::string> seen;
  std::map<std::string, int> next_suffix;
  for (std::string& name : names) {
    if (seen.insert(name).second) continue;
    int& suffix = next_suffix.try_emplace(name, 2).first->second;
    std::string candidate;
    do {
      candidate = fmt::format("{}_{}", name, suffix++);
    } while (taken.count(candidate) > 0);
    taken.insert(candidate);
    name = std::move(candidate);
  }
  return names;
}

namespace {

constexpr const char* kTrialHint =
    "name a trial folder of a `navlab run` output (one holding "
    "resolved.toml), e.g. runs/quickstart/seed_0";

// Streams trace.csv. The header waits for the first step, which decides
// whether there are q columns.
class TraceCsv {
 public:
  TraceCsv(const fs::path& path, const EnvSpec& env,
           const ObservationSpec& observation, std::string agent)
      : writer_(path), num_actions_(env.num_actions), agent_(std::move(agent)) {
    std::vector<std::string> actions;
    for (int a = 0; a < env.num_actions; ++a) {
      const bool named =
          env.action_names.size() == static_cast<size_t>(env.num_actions) &&
          !env.action_names[static_cast<size_t>(a)].empty();
      actions.push_back("q_" + (named ? env.action_names[static_cast<size_t>(a)]
                                      : std::to_string(a)));
    }
    for (const auto& name : UniqueNames(std::move(actions))) {
      q_header_ += "," + CsvField(name);
    }
    std::vector<std::string> elements;
    for (int i = 0; i < observation.size(); ++i) {
      const std::string& name =
          observation.elements[static_cast<size_t>(i)].name;
      elements.push_back("obs_" + (name.empty() ? std::to_string(i) : name));
    }
    for (const auto& name : UniqueNames(std::move(elements))) {
      obs_header_ += "," + CsvField(name);
    }
  }

  void Step(int episode, const StepView& s) {
    if (!q_count_) {
      q_count_ = s.action_values.size();
      if (*q_count_ != 0 && *q_count_ != static_cast<size_t>(num_actions_)) {
        throw PluginError(fmt::format(
            "agent `{}` returned {} action values at eval episode {} step {}; "
            "trace.csv needs one per action ({}) or none",
            agent_, *q_count_, episode, s.step, num_actions_));
      }
      WriteHeader();
    } else if (s.action_values.size() != *q_count_) {
      throw PluginError(fmt::format(
          "agent `{}` returned {} action values at eval episode {} step {}, "
          "but {} at the first step; trace.csv needs the same number at every "
          "step (one per action: {}, or none)",
          agent_, s.action_values.size(), episode, s.step, *q_count_,
          num_actions_));
    }
    auto out = std::back_inserter(rows_);
    const StepInfo& pose = *s.before;
    fmt::format_to(out, "{},{},{},{},{},{},{}", episode, s.step, pose.x, pose.y,
                   pose.heading, s.action, s.after->reward);
    for (float q : s.action_values) fmt::format_to(out, ",{}", q);
    for (float o : s.observation) fmt::format_to(out, ",{}", o);
    rows_ += '\n';
    if (s.after->done()) {
      // the final pose: nothing was chosen in it
      const StepInfo& end = s.after->info;
      fmt::format_to(out, "{},{},{},{},{},-1,0", episode, s.step + 1, end.x,
                     end.y, end.heading);
      rows_.append(*q_count_ + s.observation.size(), ',');
      rows_ += '\n';
    }
  }

  // Hands the rows of the episode to the file.
  void Flush() {
    writer_.Write(rows_);
    rows_.clear();
  }

  void Commit() {
    if (!q_count_) WriteHeader();  // no step at all: a header alone
    Flush();
    writer_.Commit();
  }

 private:
  void WriteHeader() {
    std::string header = "episode,step,x,y,heading,action,reward";
    if (q_count_.value_or(0) > 0) header += q_header_;
    writer_.Write(header + obs_header_ + "\n");
  }

  AtomicFileWriter writer_;
  int num_actions_;
  std::string agent_;
  std::string q_header_, obs_header_;
  std::optional<size_t> q_count_;  // set at the first step
  std::string rows_;
};

std::string Quoted(const std::string& s) { return FormatValue(ParamValue(s)); }

std::string EvalToml(const ResolvedTrial& trial, const EvalOptions& options,
                     const std::string& phase, const fs::path& checkpoint,
                     uint64_t seed) {
  auto absolute = [](const fs::path& p) {
    std::error_code ec;
    const fs::path a = fs::absolute(p, ec);
    return (ec ? p : a).lexically_normal().string();
  };
  std::string out = fmt::format(
      "# Greedy evaluation written by navlab {}: the trial below (its\n"
      "# resolved.toml with the overrides), the agent loaded from\n"
      "# [eval].checkpoint, run for [eval].episodes episodes; episodes.csv\n"
      "# and trace.csv beside this file are the results.\n\n"
      "[eval]\n",
      NAVLAB_VERSION);
  out += fmt::format("trial = {}\n", Quoted(absolute(options.trial_dir)));
  out += fmt::format("checkpoint = {}\n", Quoted(absolute(checkpoint)));
  out += fmt::format("episodes = {}\n", options.episodes);
  out += fmt::format("phase = {}\n", Quoted(phase));
  out += fmt::format(
      "seed = {}  # episode k resets with DeriveSeed(seed, \"eval.episode\", "
      "k)\n",
      seed);
  out +=
      fmt::format("overrides = {}\n\n", FormatValue(ParamValue(options.sets)));
  return out + ResolvedTomlTables(trial);
}

}  // namespace

EvalSummary RunEval(const Registry& registry, const EvalOptions& options) {
  const fs::path& trial_dir = options.trial_dir;
  std::error_code ec;
  if (trial_dir.empty()) throw UsageError("eval needs a trial folder");
  if (!fs::is_directory(trial_dir, ec)) {
    throw UsageError(fmt::format(
        "trial folder {} {}\n  hint: {}", trial_dir.string(),
        fs::exists(trial_dir, ec) ? "is not a folder" : "does not exist",
        kTrialHint));
  }
  const fs::path resolved = trial_dir / "resolved.toml";
  if (!fs::is_regular_file(resolved, ec)) {
    throw ConfigError(
        SourceLocation{resolved.string(), 0, 0}, "",
        fmt::format("{} holds no resolved.toml, so it is not a trial folder",
                    trial_dir.string()),
        fs::exists(trial_dir / "trials.csv", ec)
            ? "it is an experiment's output folder: name one of its trial "
              "folders (trials.csv lists them)"
            : kTrialHint);
  }
  {
    // A trial that has not finished has no final model (and a checkpoint
    // of it may be overwritten when it resumes).
    const run_folder::TrialStatus status = run_folder::ReadTrialStatus(trial_dir);
    if (status.state != run_folder::TrialStatus::State::kComplete &&
        fs::exists(trial_dir / run_folder::kStatusFile, ec) && options.checkpoint.empty()) {
      throw UsageError(fmt::format(
          "trial {} is not complete ({}, {} of {} episodes saved); it has no "
          "final model to evaluate\n  hint: finish it with navlab run FILE --out "
          "RUN_DIR --resume, or evaluate one of its checkpoints with --checkpoint DIR",
          trial_dir.string(), run_folder::StateName(status.state), status.episodes_done,
          status.episodes));
    }
  }
  if (options.episodes < 1 || options.episodes > 1'000'000'000) {
    throw UsageError(fmt::format(
        "--episodes must be in [1, 1000000000], got {}", options.episodes));
  }

  // Everything that can be refused is checked before a file is written.
  const Experiment experiment = LoadExperiment(resolved, options.sets);
  if (experiment.trials.size() != 1) {
    throw ConfigError(
        SourceLocation{resolved.string(), 0, 0}, "",
        fmt::format("{} describes {} trials; `navlab eval` evaluates one",
                    resolved.string(), experiment.trials.size()),
        "a trial's resolved.toml has one seed and no sweep or variants; "
        "--set experiment.seeds must keep one seed");
  }
  const ResolvedTrial trial = ResolveTrial(registry, experiment.trials[0]);
  const int threads =
      static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  TrialObjects objects(registry, trial, threads);
  size_t phase = 0;
  if (!options.phase.empty()) {
    std::vector<std::string> names;
    for (const ResolvedPhase& p : trial.phases) names.push_back(p.name);
    const auto it = std::find(names.begin(), names.end(), options.phase);
    if (it == names.end()) {
      throw UsageError(fmt::format(
          "--phase {}: the trial has no such phase\n  hint: its phases: {}",
          options.phase, fmt::join(names, ", ")));
    }
    phase = static_cast<size_t>(it - names.begin());
  }
  objects.SetPhase(phase);
  const fs::path checkpoint =
      options.checkpoint.empty() ? trial_dir : options.checkpoint;
  if (!fs::is_directory(checkpoint, ec)) {
    throw UsageError(fmt::format(
        "checkpoint folder {} does not exist\n  hint: the trial folder holds "
        "the agent's final state, <trial>/checkpoints/episode_<n> the states "
        "saved with experiment.checkpoint_every",
        checkpoint.string()));
  }
  Agent& agent = objects.agent();
  agent.Load(checkpoint);
  agent.SetMode(Agent::Mode::kEval);

  const fs::path out =
      options.output.empty() ? trial_dir / "eval" : options.output;
  OutputFolderPolicy policy;
  policy.marker = "eval.toml";
  policy.kind = "navlab eval folder";
  policy.option = "--output DIR";
  policy.keep = {trial_dir, checkpoint};
  PrepareOutputFolder(out, options.overwrite, policy);

  const uint64_t seed = options.seed.value_or(trial.config.seed);
  // First, like the runner's experiment.toml: it marks the folder as an eval
  // folder, which --overwrite may replace even after a failed eval.
  WriteFileAtomic(out / "eval.toml",
                  EvalToml(trial, options, trial.phases[phase].name,
                           checkpoint, seed));

  TraceCsv trace(out / "trace.csv", objects.env().spec(),
                 objects.observation_spec(), trial.agent.plugin);
  int episode = 0;
  const StepCallback on_step = [&](const StepView& s) {
    trace.Step(episode, s);
  };
  std::string episodes_csv = EpisodesCsvHeader(objects.metric_names());
  EvalSummary summary;
  summary.output = out;
  int64_t steps = 0;
  for (; episode < options.episodes; ++episode) {
    const EpisodeStats stats = RunEpisode(
        objects, episode,
        DeriveSeed(seed, "eval.episode", static_cast<uint64_t>(episode)),
        nullptr, on_step);
    trace.Flush();
    episodes_csv += EpisodesCsvRow(stats);
    ++summary.episodes;
    summary.successes += stats.success ? 1 : 0;
    steps += stats.steps;
  }
  trace.Commit();
  WriteFileAtomic(out / "episodes.csv", episodes_csv);
  summary.mean_steps =
      static_cast<double>(steps) / static_cast<double>(summary.episodes);
  return summary;
}

}  // namespace navlab
