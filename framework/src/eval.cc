#include "eval.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <iterator>
#include <map>
#include <memory>
#include <set>
#include <thread>
#include <tuple>

#include "config.h"
#include "navlab/internals.h"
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
    "resolved.toml), e.g. runs/quickstart/dtqn/seed_0";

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

// Collects what the agent reports during one Act (navlab/internals.h) and
// writes it at the step's callback: attention.csv (long: one row per layer,
// head and key) and hidden.csv (wide: one row per step). Only the kinds
// asked for are kept; the buffers grow to the largest step and stay.
class InternalsCsv : public InternalsRecorder {
 public:
  InternalsCsv(const fs::path& out, bool attention, bool hidden,
               std::string agent)
      : agent_(std::move(agent)) {
    if (attention) {
      attention_ = std::make_unique<AtomicFileWriter>(out / "attention.csv");
      attention_->Write("episode,step,layer,head,key_step,lag,weight\n");
    }
    if (hidden)
      hidden_ = std::make_unique<AtomicFileWriter>(out / "hidden.csv");
  }

  void OnAttention(int layer, int head,
                   std::span<const float> weights) override {
    if (!attention_) return;
    heads_.push_back({layer, head, weights_.size(), weights.size()});
    weights_.insert(weights_.end(), weights.begin(), weights.end());
  }

  void OnHidden(std::span<const float> state) override {
    if (!hidden_) return;
    ++hidden_calls_;
    state_.assign(state.begin(), state.end());
  }

  // The rows of step `step` of `episode`, from what its Act reported.
  void Step(int episode, int step) {
    if (attention_) WriteAttention(episode, step);
    if (hidden_) WriteHidden(episode, step);
  }

  // Hands the rows of the episode to the files.
  void Flush() {
    if (attention_) attention_->Write(attention_rows_);
    if (hidden_) hidden_->Write(hidden_rows_);  // after the header
    attention_rows_.clear();
    hidden_rows_.clear();
  }

  void Commit() {
    if (hidden_ && !hidden_width_) hidden_->Write("episode,step\n");
    Flush();
    if (attention_) attention_->Commit();
    if (hidden_) hidden_->Commit();
  }

 private:
  struct Head {
    int layer, head;
    size_t offset, keys;  // into weights_
  };

  void WriteAttention(int episode, int step) {
    const auto where = [&] {
      return fmt::format("agent `{}` at eval episode {} step {}", agent_,
                         episode, step);
    };
    if (heads_.empty()) {
      throw PluginError(fmt::format(
          "{} reported no attention weights, though its descriptor declares "
          "records.attention (navlab/internals.h: every Act reports each "
          "layer and head)",
          where()));
    }
    std::sort(heads_.begin(), heads_.end(), [](const Head& a, const Head& b) {
      return std::tie(a.layer, a.head) < std::tie(b.layer, b.head);
    });
    auto out = std::back_inserter(attention_rows_);
    for (size_t i = 0; i < heads_.size(); ++i) {
      const Head& h = heads_[i];
      if (h.layer < 0 || h.head < 0 || h.keys == 0 ||
          (i > 0 && h.layer == heads_[i - 1].layer &&
           h.head == heads_[i - 1].head)) {
        throw PluginError(fmt::format(
            "{} reported attention for layer {} head {} {}; each layer and "
            "head (from 0) is reported once per step, with a weight per key",
            where(), h.layer, h.head,
            h.keys == 0 ? "with no keys" : "twice or with a negative index"));
      }
      // key j of n (oldest first) holds the observation of step - lag
      for (size_t j = 0; j < h.keys; ++j) {
        const int64_t lag = static_cast<int64_t>(h.keys - 1 - j);
        fmt::format_to(out, "{},{},{},{},{},{},{}\n", episode, step, h.layer,
                       h.head, step - lag, lag, weights_[h.offset + j]);
      }
    }
    heads_.clear();
    weights_.clear();
  }

  void WriteHidden(int episode, int step) {
    if (hidden_calls_ != 1) {
      throw PluginError(fmt::format(
          "agent `{}` reported its hidden state {} times at eval episode {} "
          "step {}; an agent declaring records.hidden reports it once per "
          "Act (navlab/internals.h)",
          agent_, hidden_calls_, episode, step));
    }
    hidden_calls_ = 0;
    if (!hidden_width_) {
      if (state_.empty()) {
        throw PluginError(fmt::format(
            "agent `{}` reported an empty hidden state at eval episode {} "
            "step {}",
            agent_, episode, step));
      }
      hidden_width_ = state_.size();
      std::string header = "episode,step";
      for (size_t k = 0; k < state_.size(); ++k) {
        header += fmt::format(",h{}", k);
      }
      hidden_->Write(header + "\n");
    } else if (state_.size() != *hidden_width_) {
      throw PluginError(fmt::format(
          "agent `{}` reported a hidden state of {} values at eval episode {} "
          "step {}, but {} at the first step",
          agent_, state_.size(), episode, step, *hidden_width_));
    }
    auto out = std::back_inserter(hidden_rows_);
    fmt::format_to(out, "{},{}", episode, step);
    for (float v : state_) fmt::format_to(out, ",{}", v);
    hidden_rows_ += '\n';
  }

  std::string agent_;
  std::unique_ptr<AtomicFileWriter> attention_, hidden_;
  std::vector<Head> heads_;
  std::vector<float> weights_;
  std::vector<float> state_;
  int hidden_calls_ = 0;
  std::optional<size_t> hidden_width_;  // set at the first step
  std::string attention_rows_, hidden_rows_;
};

// Unsets the agent's recorder when the eval ends, however it ends.
class RecorderScope {
 public:
  RecorderScope(Agent& agent, InternalsRecorder* recorder) : agent_(agent) {
    agent_.SetRecorder(recorder);
  }
  ~RecorderScope() { agent_.SetRecorder(nullptr); }
  RecorderScope(const RecorderScope&) = delete;
  RecorderScope& operator=(const RecorderScope&) = delete;

 private:
  Agent& agent_;
};

// Refuses --attention or --hidden for an agent whose plugin does not declare
// that kind (PluginDescriptor::records), naming the agents that do.
void CheckRecords(Registry& registry, const std::string& agent,
                  const EvalOptions& options) {
  const InternalsKinds records =
      registry.Get(agent, PluginKind::kAgent).descriptor->records;
  struct Kind {
    bool asked;
    bool InternalsKinds::*field;
    const char* flag;
    const char* what;
  };
  const Kind kinds[] = {
      {options.attention, &InternalsKinds::attention, "--attention",
       "attention weights"},
      {options.hidden, &InternalsKinds::hidden, "--hidden",
       "recurrent hidden state"},
  };
  for (const Kind& k : kinds) {
    if (!k.asked || records.*k.field) continue;
    registry.LoadAll();  // every agent, to name those that record it
    std::vector<std::string> able;
    for (const LoadedPlugin* p : registry.List(PluginKind::kAgent)) {
      if (p->descriptor->records.*k.field) able.push_back(p->descriptor->name);
    }
    std::vector<std::string> own;
    for (const Kind& o : kinds) {
      if (records.*o.field) own.push_back(o.flag);
    }
    throw UsageError(fmt::format(
        "{}: agent `{}` records no {}\n  hint: agents that do: {}{}", k.flag,
        agent, k.what,
        able.empty() ? "none of the plugins found"
                     : fmt::format("{}", fmt::join(able, ", ")),
        own.empty()
            ? fmt::format("; `{}` records nothing for navlab eval", agent)
            : fmt::format("; `{}` supports {}", agent,
                          fmt::join(own, " and "))));
  }
}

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
      "# and trace.csv beside this file are the results (with attention.csv\n"
      "# and hidden.csv when [eval].attention and .hidden are true).\n\n"
      "[eval]\n",
      NAVLAB_VERSION);
  out += fmt::format("trial = {}\n", Quoted(absolute(options.trial_dir)));
  out += fmt::format("checkpoint = {}\n", Quoted(absolute(checkpoint)));
  out += fmt::format("episodes = {}\n", options.episodes);
  out += fmt::format("phase = {}\n", Quoted(phase));
  out += fmt::format("attention = {}\nhidden = {}\n", options.attention,
                     options.hidden);
  out += fmt::format(
      "seed = {}  # episode k resets with DeriveSeed(seed, \"eval.episode\", "
      "k)\n",
      seed);
  out +=
      fmt::format("overrides = {}\n\n", FormatValue(ParamValue(options.sets)));
  return out + ResolvedTomlTables(trial);
}

// Refuses a checkpoint folder entry that is no regular file or folder: an
// agent's Load opening a FIFO or a device would block or read forever.
void CheckCheckpointEntries(const fs::path& checkpoint) {
  std::error_code ec;
  for (fs::directory_iterator it(checkpoint, ec), end; !ec && it != end;
       it.increment(ec)) {
    const fs::file_status st = it->status(ec);  // follows symlinks
    if (ec) {
      ec.clear();
      continue;  // a dangling link: Load reports it if it needs the file
    }
    const fs::file_type type = st.type();
    if (type == fs::file_type::regular || type == fs::file_type::directory) {
      continue;
    }
    const char* what = "not a regular file";
    if (type == fs::file_type::fifo) what = "a FIFO (named pipe)";
    if (type == fs::file_type::socket) what = "a socket";
    if (type == fs::file_type::character) what = "a character device";
    if (type == fs::file_type::block) what = "a block device";
    throw UsageError(fmt::format(
        "{}: {}, not a regular file, in the checkpoint folder: refused "
        "before the agent loads it (reading it could block forever)\n  hint: "
        "a checkpoint folder holds the files `navlab run` saved; remove it "
        "or name another folder with --checkpoint",
        it->path().string(), what));
  }
}

}  // namespace

EvalSummary RunEval(Registry& registry, const EvalOptions& options) {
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
  registry.LoadFor(experiment);
  const ResolvedTrial trial = ResolveTrial(registry, experiment.trials[0]);
  CheckRecords(registry, trial.agent.plugin, options);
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
  CheckCheckpointEntries(checkpoint);
  Agent& agent = objects.agent();
  // A bad file (exit code 2) stays one; anything else is the plugin's
  // failure, named. Copies made here: the plugin may have thrown them.
  const auto load_failed = [&](const std::exception& e) {
    return PluginError(
        fmt::format("agent `{}` failed to load its state from "
                    "{}: {}",
                    trial.agent.plugin, checkpoint.string(), e.what()));
  };
  try {
    agent.Load(checkpoint);
  } catch (const Error& e) {
    if (e.ExitCode() == 2) throw UsageError(e.what());
    throw load_failed(e);
  } catch (const std::exception& e) {
    throw load_failed(e);
  }
  agent.SetMode(Agent::Mode::kEval);

  run_folder::StagedFolderPolicy policy;
  policy.marker = run_folder::kEvalMarker;
  policy.overwrite = options.overwrite;
  policy.keep = {trial_dir, checkpoint};
  run_folder::StagedFolder staged(
      options.output.empty() ? trial_dir / "eval" : options.output, policy);
  const fs::path& out = staged.dir();

  const uint64_t seed = options.seed.value_or(trial.config.seed);
  WriteFileAtomic(out / run_folder::kEvalMarker,
                  EvalToml(trial, options, trial.phases[phase].name,
                           checkpoint, seed));

  TraceCsv trace(out / "trace.csv", objects.env().spec(),
                 objects.observation_spec(), trial.agent.plugin);
  const bool record = options.attention || options.hidden;
  InternalsCsv internals(out, options.attention, options.hidden,
                         trial.agent.plugin);
  const RecorderScope recorder(agent, record ? &internals : nullptr);
  int episode = 0;
  const StepCallback on_step = [&](const StepView& s) {
    trace.Step(episode, s);
    if (record) internals.Step(episode, s.step);
  };
  std::string episodes_csv = EpisodesCsvHeader(objects.metric_names());
  EvalSummary summary;
  summary.output = staged.out();
  int64_t steps = 0;
  for (; episode < options.episodes; ++episode) {
    const EpisodeStats stats = RunEpisode(
        objects, episode,
        DeriveSeed(seed, "eval.episode", static_cast<uint64_t>(episode)),
        nullptr, on_step);
    trace.Flush();
    internals.Flush();
    episodes_csv += EpisodesCsvRow(stats);
    ++summary.episodes;
    summary.successes += stats.success ? 1 : 0;
    steps += stats.steps;
  }
  trace.Commit();
  internals.Commit();
  WriteFileAtomic(out / "episodes.csv", episodes_csv);
  staged.Commit();
  summary.mean_steps =
      static_cast<double>(steps) / static_cast<double>(summary.episodes);
  return summary;
}

}  // namespace navlab
