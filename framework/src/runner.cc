#include "runner.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstring>
#include <optional>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <algorithm>
#include <deque>
#include <iostream>
#include <mutex>
#include <thread>

#include "navlab/io.h"
#include "navlab/random.h"
#include "navlab/state.h"
#include "run_folder.h"
#include "validate.h"

namespace navlab {

namespace fs = std::filesystem;

namespace {

// Throws `e`, an error about a phase's component (`section`: "env" or
// "agent") built with the phase's `overrides`. The base configuration is
// valid (it was resolved first), so the overrides made the difference: an
// error that does not point at one of them (a check of several parameters,
// located at the plugin's name or nowhere) is pointed at them.
[[noreturn]] void ThrowInPhase(const ConfigError& e, const PhaseConfig& phase,
                               const std::map<std::string, UserValue>& overrides,
                               const char* section) {
  if (overrides.empty()) throw e;
  std::vector<std::string> keys;
  for (const auto& [key, value] : overrides) {
    if (e.where().Known() && e.where().ToString() == value.where.ToString()) {
      throw e;
    }
    keys.push_back(fmt::format("{}.{}", section, key));
  }
  throw ConfigError(overrides.begin()->second.where, e.key(),
                    fmt::format("{} (in phase \"{}\", which sets {})",
                                e.message(), phase.name, fmt::join(keys, ", ")),
                    e.hint());
}

}  // namespace

ResolvedTrial ResolveTrial(const Registry& registry, const TrialConfig& trial) {
  ResolvedTrial out;
  out.config = trial;
  auto resolve = [&](const ComponentConfig& c, PluginKind kind) {
    return ResolvedComponent{
        c.plugin,
        ResolvePluginParams(registry, c.plugin, kind, c.params, c.plugin_where)};
  };
  out.env = resolve(trial.env, PluginKind::kEnv);
  for (const auto& e : trial.encoders) {
    out.encoders.push_back(resolve(e, PluginKind::kEncoder));
  }
  out.agent = resolve(trial.agent, PluginKind::kAgent);

  if (trial.phases.empty()) {
    ResolvedPhase main;
    main.name = "main";
    main.episodes = trial.experiment.episodes;
    main.trajectory_every = trial.experiment.trajectory_every;
    main.env = out.env.params;
    main.agent = out.agent.params;
    out.phases.push_back(std::move(main));
    return out;
  }
  const std::vector<ParamSpec>& agent_specs =
      registry.Get(trial.agent.plugin, PluginKind::kAgent).descriptor->params;
  int64_t first = 0;
  for (size_t k = 0; k < trial.phases.size(); ++k) {
    const PhaseConfig& p = trial.phases[k];
    ResolvedPhase phase;
    phase.name = p.name;
    phase.episodes = p.episodes;
    phase.first_episode = first;
    phase.learn = p.learn;
    phase.greedy = p.greedy;
    phase.trajectory_every = p.trajectory_every >= 0
                                 ? p.trajectory_every
                                 : trial.experiment.trajectory_every;
    first += p.episodes;
    auto merged = [](const ComponentConfig& c,
                     const std::map<std::string, UserValue>& overrides) {
      std::map<std::string, UserValue> params = c.params;
      for (const auto& [key, value] : overrides) params[key] = value;
      return params;
    };
    // An error that only a phase's overrides cause (a check of several
    // parameters, located at the plugin's name) points at the overrides.
    auto resolve_phase = [&](const ComponentConfig& c, PluginKind kind,
                             const std::map<std::string, UserValue>& overrides,
                             const char* section) {
      try {
        return ResolvePluginParams(registry, c.plugin, kind,
                                   merged(c, overrides), c.plugin_where);
      } catch (const ConfigError& e) {
        ThrowInPhase(e, p, overrides, section);
      }
    };
    phase.env = resolve_phase(trial.env, PluginKind::kEnv, p.env, "env");
    phase.agent =
        resolve_phase(trial.agent, PluginKind::kAgent, p.agent, "agent");
    // Only per-phase agent parameters may change: the others shape what
    // was learned (the network, the replay) and cannot change mid-trial.
    std::vector<std::string> per_phase;
    for (const ParamSpec& spec : agent_specs) {
      if (spec.per_phase) per_phase.push_back(spec.name);
    }
    for (const auto& [key, value] : p.agent) {
      const auto spec = std::find_if(
          agent_specs.begin(), agent_specs.end(),
          [&key](const ParamSpec& s) { return s.name == key; });
      if (spec != agent_specs.end() && !spec->per_phase &&
          phase.agent.Get(key) != out.agent.params.Get(key)) {
        const std::string full = fmt::format("phase.{}.agent.{}", k, key);
        throw ConfigError(
            value.where, full,
            fmt::format("`{}`: agent `{}`'s parameter `{}` cannot change "
                        "between phases",
                        full, trial.agent.plugin, key),
            per_phase.empty()
                ? fmt::format("`{}` has no per-phase parameters; compare "
                              "settings with [[variant]]",
                              trial.agent.plugin)
                : fmt::format("per-phase parameters of `{}`: {}",
                              trial.agent.plugin,
                              fmt::join(per_phase, ", ")));
      }
    }
    out.phases.push_back(std::move(phase));
  }
  return out;
}

// --- TrialObjects -------------------------------------------------------------

TrialObjects::TrialObjects(const Registry& registry, const ResolvedTrial& trial,
                           int agent_threads) {
  const uint64_t seed = trial.config.seed;
  const EnvContext env_context{DeriveSeed(seed, "env")};
  for (size_t k = 0; k < trial.phases.size(); ++k) {
    const ResolvedPhase& phase = trial.phases[k];
    try {
      envs_.push_back(
          registry.MakeEnv(trial.env.plugin, phase.env, env_context));
    } catch (const ConfigError& e) {
      // the overrides made the difference if the first phase, built, has none
      if (k == 0 || k >= trial.config.phases.size() ||
          !trial.config.phases[0].env.empty()) {
        throw;
      }
      ThrowInPhase(e, trial.config.phases[k], trial.config.phases[k].env, "env");
    }
    phase_names_.push_back(phase.name);
    const EnvSpec& first = envs_.front()->spec();
    const EnvSpec& spec = envs_.back()->spec();
    if (spec.num_actions != first.num_actions ||
        spec.observation.size() != first.observation.size()) {
      const SourceLocation where = k < trial.config.phases.size()
                                       ? trial.config.phases[k].where
                                       : SourceLocation{};
      throw ConfigError(
          where, fmt::format("phase.{}.env", k),
          fmt::format("phase \"{}\" gives `{}` {} observation values and {} "
                      "actions, but the first phase {} and {}",
                      phase.name, trial.env.plugin, spec.observation.size(),
                      spec.num_actions, first.observation.size(),
                      first.num_actions),
          "a phase may change the task, not the agent's inputs or actions "
          "(e.g. not num_sight_lines)");
    }
  }
  {
    // The acquisition platform, from a throwaway instance so that the
    // phases' own environments see no extra Reset.
    std::shared_ptr<Environment> probe = registry.MakeEnv(
        trial.env.plugin, trial.phases.front().env, env_context);
    StepResult r;
    probe->Reset(0, r);
    reference_ = {r.info.platform_x, r.info.platform_y,
                  r.info.platform_radius, r.info.platform_present};
  }
  env_ = envs_.front();
  const EnvSpec& env_spec = env_->spec();
  const size_t max_poses =
      static_cast<size_t>(std::max(0, env_spec.max_episode_steps)) + 1;
  scratch_.x.reserve(max_poses);
  scratch_.y.reserve(max_poses);
  scratch_.heading.reserve(max_poses);
  observation_spec_ = &env_spec.observation;
  for (const auto& e : trial.encoders) {
    EncoderContext context{*observation_spec_, &env_spec};
    encoders_.push_back(registry.MakeEncoder(e.plugin, e.params, context));
    observation_spec_ = &encoders_.back()->output_spec();
    buffers_.emplace_back(static_cast<size_t>(observation_spec_->size()));
  }
  AgentContext context;
  context.observation = *observation_spec_;
  context.env = &env_spec;
  context.seed = DeriveSeed(seed, "agent");
  context.exploration_seed = DeriveSeed(seed, "exploration");
  context.num_threads = agent_threads;
  agent_ = registry.MakeAgent(trial.agent.plugin, trial.agent.params, context);
  metric_names_ = agent_->MetricNames();
}

void TrialObjects::SetPhase(size_t index) {
  if (index >= envs_.size()) {
    throw Error(fmt::format("phase {} does not exist ({} phases)", index,
                            envs_.size()));
  }
  phase_ = index;
  env_ = envs_[index];
}

void BeginPhase(TrialObjects& objects, const ResolvedTrial& trial, size_t index,
                const ResolvedPhase* previous) {
  objects.SetPhase(index);
  const ResolvedPhase& phase = trial.phases[index];
  Agent& agent = objects.agent();
  const ParamSet& before = previous ? previous->agent : trial.agent.params;
  if (before.values() != phase.agent.values()) agent.Reconfigure(phase.agent);
  agent.SetMode(phase.greedy  ? Agent::Mode::kEval
                : phase.learn ? Agent::Mode::kTrain
                              : Agent::Mode::kFrozen);
}

void TrialObjects::ResetEncoders() {
  for (auto& e : encoders_) e->Reset();
}

std::span<const float> TrialObjects::Encode(std::span<const float> observation,
                                            int previous_action) {
  std::span<const float> input = observation;
  for (size_t i = 0; i < encoders_.size(); ++i) {
    encoders_[i]->Encode(input, previous_action, buffers_[i]);
    input = buffers_[i];
  }
  return input;
}

// --- the episode loop -------------------------------------------------------------

EpisodeStats RunEpisode(TrialObjects& objects, int episode, uint64_t seed,
                        std::vector<TrajectoryPoint>* trajectory,
                        const StepCallback& on_step) {
  Environment& env = objects.env();
  Agent& agent = objects.agent();
  auto& results = objects.scratch().results;
  auto& encoded = objects.scratch().encoded;
  const size_t obs_size = static_cast<size_t>(objects.observation_spec().size());
  encoded[0].resize(obs_size);
  encoded[1].resize(obs_size);

  auto& xs = objects.scratch().x;
  auto& ys = objects.scratch().y;
  auto& headings = objects.scratch().heading;
  xs.clear();
  ys.clear();
  headings.clear();

  EpisodeStats stats;
  stats.episode = episode;
  stats.phase = objects.phase_name();
  env.Reset(seed, results[0]);
  {
    const StepInfo& i = results[0].info;
    stats.platform = {i.platform_x, i.platform_y, i.platform_radius,
                      i.platform_present};
    xs.push_back(i.x);
    ys.push_back(i.y);
    headings.push_back(i.heading);
  }
  objects.ResetEncoders();
  {
    auto e = objects.Encode(results[0].observation, -1);
    std::copy(e.begin(), e.end(), encoded[0].begin());
  }
  if (trajectory) {
    trajectory->clear();
    const StepInfo& i = results[0].info;
    trajectory->push_back({0, i.x, i.y, i.heading, -1, 0.0});
  }
  agent.BeginEpisode(episode);
  int cur = 0;
  const int limit = env.spec().max_episode_steps;
  while (true) {
    StepResult& now = results[cur];
    StepResult& next = results[1 - cur];
    const int action = agent.Act(encoded[cur], now.info);
    // Asked only for a callback: the values are valid until the next Act.
    const std::span<const float> action_values =
        on_step ? agent.ActionValues() : std::span<const float>();
    env.Step(action, next);
    {
      auto e = objects.Encode(next.observation, action);
      std::copy(e.begin(), e.end(), encoded[1 - cur].begin());
    }
    ++stats.steps;
    stats.episode_return += next.reward;
    stats.collisions += next.info.collided ? 1 : 0;
    stats.path_length += std::hypot(next.info.x - now.info.x,
                                    next.info.y - now.info.y);
    xs.push_back(next.info.x);
    ys.push_back(next.info.y);
    headings.push_back(next.info.heading);
    if (trajectory) {
      trajectory->push_back({stats.steps, next.info.x, next.info.y,
                             next.info.heading, action, next.reward});
    }
    if (on_step) {
      on_step(StepView{stats.steps - 1, &now.info, encoded[cur], action,
                       action_values, &next});
    }
    Transition t;
    t.observation = encoded[cur];
    t.action = action;
    t.reward = next.reward;
    t.next_observation = encoded[1 - cur];
    t.terminated = next.terminated;
    t.truncated = next.truncated;
    t.next_info = &next.info;
    agent.Observe(t);
    cur = 1 - cur;
    if (next.done()) {
      stats.terminated = next.terminated;
      stats.truncated = next.truncated;
      stats.success = next.terminated && next.info.on_platform;
      break;
    }
    if (limit > 0 && stats.steps > 4 * limit) {
      throw PluginError(fmt::format(
          "environment `{}` did not end episode {} after {} steps although "
          "its spec says at most {}",
          env.spec().name, episode, stats.steps, limit));
    }
  }
  agent.EndEpisode();
  // An environment with no platform (radius 0) has nothing to measure.
  stats.has_measures = stats.platform.radius > 0.0;
  if (stats.has_measures) {
    measures::EpisodeContext context;
    context.arena = env.spec().arena;
    context.platform = stats.platform;
    context.reference = objects.reference_platform();
    context.step_length = env.spec().step_length;
    context.success = stats.success;
    stats.measures = measures::Measure({xs, ys, headings}, context);
  }
  stats.agent_metrics.resize(objects.metric_names().size());
  agent.Metrics(stats.agent_metrics);
  return stats;
}

// --- running trials -------------------------------------------------------------

namespace {

std::string TrajectoryRows(int episode, const std::vector<TrajectoryPoint>& t) {
  std::string out;
  for (const auto& p : t) {
    out += fmt::format("{},{},{},{},{},{},{}\n", episode, p.step, p.x, p.y,
                       p.heading, p.action, p.reward);
  }
  return out;
}

// A file written by appending that a resumed trial continues: Sync()
// returns its length after flushing, and a later instance opened with that
// length cuts off whatever was appended after it.
class PartialFile {
 public:
  PartialFile(fs::path path, std::optional<uint64_t> resume_at) : path_(std::move(path)) {
    file_ = std::fopen(path_.c_str(), resume_at ? "r+b" : "w+b");
    if (!file_) Fail("open");
    if (resume_at) {
      std::error_code ec;
      const auto size = fs::file_size(path_, ec);
      if (ec || size < *resume_at) {
        std::fclose(file_);
        file_ = nullptr;
        throw Error(fmt::format(
            "{} is shorter than the saved state says ({} bytes, expected at "
            "least {})\n  hint: the trial folder was changed by hand; run the "
            "experiment again with --overwrite",
            path_.string(), ec ? 0 : size, *resume_at));
      }
      if (ftruncate(fileno(file_), static_cast<off_t>(*resume_at)) != 0) Fail("truncate");
      if (std::fseek(file_, 0, SEEK_END) != 0) Fail("seek in");
      size_ = *resume_at;
    }
  }
  ~PartialFile() {
    if (file_) std::fclose(file_);
  }
  PartialFile(const PartialFile&) = delete;
  PartialFile& operator=(const PartialFile&) = delete;

  void Write(std::string_view data) {
    if (std::fwrite(data.data(), 1, data.size(), file_) != data.size()) Fail("write");
    size_ += data.size();
  }
  uint64_t Sync() {
    if (std::fflush(file_) != 0 || fsync(fileno(file_)) != 0) Fail("write");
    return size_;
  }
  // Syncs, closes and renames the file to `final_path`.
  void CommitTo(const fs::path& final_path) {
    Sync();
    std::fclose(file_);
    file_ = nullptr;
    std::error_code ec;
    fs::rename(path_, final_path, ec);
    if (ec) {
      throw Error(fmt::format("cannot rename {} to {}: {}", path_.string(),
                              final_path.string(), ec.message()));
    }
  }

 private:
  [[noreturn]] void Fail(const char* what) const {
    throw Error(fmt::format("cannot {} {}: {}", what, path_.string(), std::strerror(errno)));
  }
  fs::path path_;
  std::FILE* file_ = nullptr;
  uint64_t size_ = 0;
};

// Every regular file under `dir`, relative to it, sorted.
std::vector<std::string> FilesUnder(const fs::path& dir) {
  std::vector<std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file()) out.push_back(e.path().lexically_relative(dir).generic_string());
  }
  std::sort(out.begin(), out.end());
  return out;
}

// Runs Agent::Save into a fresh hidden folder `temp` and returns the files it
// wrote, relative to `temp`.
std::vector<std::string> SaveAgentInto(const Agent& agent, const fs::path& temp) {
  std::error_code ec;
  fs::remove_all(temp, ec);
  fs::create_directories(temp, ec);
  if (ec) {
    throw Error(fmt::format("cannot create folder {}: {}", temp.string(), ec.message()));
  }
  agent.Save(temp);
  return FilesUnder(temp);
}

// Saves the agent into <dir>/checkpoints/episode_<n>: into a hidden
// temporary folder renamed when Save returns, so a checkpoint folder is
// always complete. Returns the files, relative to `dir`. A folder of that
// name is a leftover of an interrupted run after its last saved state (a
// resumed trial writes it again): it is replaced.
std::vector<std::string> SaveCheckpoint(const Agent& agent, const fs::path& dir, int64_t n) {
  const std::string name = fmt::format("episode_{:06d}", n);
  const fs::path parent = dir / "checkpoints";
  const fs::path folder = parent / name;
  const fs::path temp = parent / ("." + name + ".tmp");
  std::vector<std::string> files = SaveAgentInto(agent, temp);
  std::error_code ec;
  if (fs::exists(folder, ec)) fs::remove_all(folder, ec);
  fs::rename(temp, folder, ec);
  if (ec) {
    throw Error(fmt::format("cannot rename {} to {}: {}", temp.string(),
                            folder.string(), ec.message()));
  }
  for (auto& f : files) f = "checkpoints/" + name + "/" + f;
  return files;
}

std::string JoinLines(const std::vector<std::string>& lines) {
  std::string out;
  for (const auto& l : lines) out += l + "\n";
  return out;
}

std::vector<std::string> SplitLines(const std::string& text) {
  std::vector<std::string> out;
  size_t start = 0;
  while (start < text.size()) {
    const size_t end = text.find('\n', start);
    out.push_back(text.substr(start, end - start));
    if (end == std::string::npos) break;
    start = end + 1;
  }
  return out;
}

enum class TrialOutcome { kComplete, kStopped };

// Where a trial's run began: the episode it resumed at (0 for a fresh start)
// and the wall time its earlier runs had spent.
struct TrialStart {
  int episode = 0;
  double seconds_before = 0.0;
};

// What starts a message printed while the run goes on: a line break after
// the terminal's progress line, nothing in a log.
const char* LineBreak(const RunOptions& options) {
  return options.progress == ProgressOutput::kTerminal ? "\n" : "";
}

// Runs one trial into `dir` (which exists, is locked by this process and
// holds nothing but what an earlier run of the same trial wrote), from its
// saved state if there is one; `start` says where it began.
TrialOutcome RunTrial(const Registry& registry, const ResolvedTrial& trial,
                      const fs::path& dir, int agent_threads, const RunOptions& options,
                      RunProgress& progress, TrialStart& start) {
  using run_folder::TrialStatus;
  const auto started = std::chrono::steady_clock::now();
  TrialObjects objects(registry, trial, agent_threads);
  const int64_t checkpoint_every = trial.config.experiment.checkpoint_every;
  const int episodes = static_cast<int>(trial.config.experiment.episodes);
  const fs::path state_path = dir / run_folder::kStateFile;

  TrialStatus status;
  status.state = TrialStatus::State::kPartial;
  status.episodes = episodes;
  std::string episodes_csv;
  int first = 0;
  size_t phase = 0;
  double seconds_before = 0.0;
  std::optional<uint64_t> trajectory_bytes;
  std::optional<StateFile> saved;
  std::error_code ec;
  if (fs::exists(state_path, ec)) saved = StateFile::Load(state_path);
  if (saved) {
    const StateReader r = saved->Reader("runner");
    if (r.GetString("trial") != trial.config.id) {
      throw Error(fmt::format("{} is the state of trial {}, not {}", state_path.string(),
                              r.GetString("trial"), trial.config.id));
    }
    first = static_cast<int>(r.Get<int64_t>("next_episode"));
    phase = static_cast<size_t>(r.Get<uint64_t>("phase"));
    if (first < 0 || first > episodes || phase >= trial.phases.size()) {
      throw Error(fmt::format("{} is at episode {} of phase {}, outside this trial "
                              "({} episodes, {} phases)",
                              state_path.string(), first, phase, episodes,
                              trial.phases.size()));
    }
    episodes_csv = r.GetString("episodes_csv");
    if (r.Has("trajectory_bytes")) trajectory_bytes = r.Get<uint64_t>("trajectory_bytes");
    seconds_before = r.Get<double>("seconds");
    status.files = SplitLines(r.GetString("files"));
  } else {
    episodes_csv = EpisodesCsvHeader(objects.metric_names());
    status.files = {"resolved.toml"};
  }
  status.episodes_done = first;
  start = {first, seconds_before};
  WriteFileAtomic(dir / "resolved.toml",
                  ResolvedToml(trial) + ArenaToml(objects.env().spec(),
                                                  objects.reference_platform()));

  std::unique_ptr<PartialFile> trajectories;
  if (std::any_of(trial.phases.begin(), trial.phases.end(),
                  [](const ResolvedPhase& p) { return p.trajectory_every > 0; })) {
    const fs::path partial = dir / run_folder::kPartialTrajectories;
    // An interrupted completion may have renamed it already.
    if (trajectory_bytes && !fs::exists(partial, ec) && fs::exists(dir / "trajectories.csv", ec)) {
      fs::rename(dir / "trajectories.csv", partial);
    }
    trajectories = std::make_unique<PartialFile>(partial, trajectory_bytes);
    if (!trajectory_bytes) trajectories->Write("episode,step,x,y,heading,action,reward\n");
  }

  // The agent is built for the [agent] table: hand it the current phase's
  // values (BeginPhase with no previous phase), then its saved state.
  BeginPhase(objects, trial, phase, nullptr);
  if (saved) {
    objects.agent().LoadState(saved->Reader("agent"));
    for (size_t i = 0; i < objects.num_phase_envs(); ++i) {
      objects.phase_env(i).LoadState(saved->Reader(fmt::format("env.{}", i)));
    }
    for (size_t i = 0; i < objects.num_encoders(); ++i) {
      objects.encoder(i).LoadState(saved->Reader(fmt::format("encoder.{}", i)));
    }
    saved.reset();
  }
  run_folder::WriteTrialStatus(dir, status);
  progress.episodes_done.fetch_add(first, std::memory_order_relaxed);

  bool resumable = true;
  auto last_save = std::chrono::steady_clock::now();
  auto elapsed = [&] {
    return seconds_before +
           std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  };
  // Saves the state after `completed` episodes; false if a plugin cannot.
  auto save_state = [&](int completed) {
    if (!resumable) return false;
    StateFile state;
    StateWriter& r = state.Section("runner");
    r.PutString("trial", trial.config.id);
    r.Put("next_episode", static_cast<int64_t>(completed));
    r.Put("phase", static_cast<uint64_t>(phase));
    r.PutString("episodes_csv", episodes_csv);
    if (trajectories) r.Put("trajectory_bytes", trajectories->Sync());
    r.Put("seconds", elapsed());
    r.PutString("files", JoinLines(status.files));
    try {
      objects.agent().SaveState(state.Section("agent"));
      for (size_t i = 0; i < objects.num_phase_envs(); ++i) {
        objects.phase_env(i).SaveState(state.Section(fmt::format("env.{}", i)));
      }
      for (size_t i = 0; i < objects.num_encoders(); ++i) {
        objects.encoder(i).SaveState(state.Section(fmt::format("encoder.{}", i)));
      }
    } catch (const NotResumableError& e) {
      resumable = false;
      std::cerr << fmt::format(
          "{}trial {}: cannot save its state for --resume ({}); if the run "
          "stops, the trial starts again from its first episode\n",
          LineBreak(options), trial.config.id, e.what());
      return false;
    }
    state.Save(state_path);
    WriteFileAtomic(dir / run_folder::kPartialEpisodes, episodes_csv);
    status.episodes_done = completed;
    status.seconds = elapsed();
    run_folder::WriteTrialStatus(dir, status);
    last_save = std::chrono::steady_clock::now();
    return true;
  };

  std::vector<TrajectoryPoint> trajectory;
  std::deque<bool> recent;
  int recent_successes = 0;
  auto last_flush = std::chrono::steady_clock::now();
  for (int k = first; k < episodes; ++k) {
    while (phase + 1 < trial.phases.size() &&
           k >= trial.phases[phase + 1].first_episode) {
      ++phase;
      BeginPhase(objects, trial, phase, &trial.phases[phase - 1]);
    }
    const ResolvedPhase& current = trial.phases[phase];
    const int64_t every = current.trajectory_every;
    const bool record = every > 0 && (k - current.first_episode) % every == 0;
    const EpisodeStats stats =
        RunEpisode(objects, k, DeriveSeed(trial.config.seed, "env.episode",
                                          static_cast<uint64_t>(k)),
                   record ? &trajectory : nullptr);
    episodes_csv += EpisodesCsvRow(stats);
    if (record) trajectories->Write(TrajectoryRows(k, trajectory));
    // Checkpoints follow the episode count, never the clock, so the same
    // file gives the same checkpoints.
    const int64_t completed = k + 1;
    if (checkpoint_every > 0 && completed % checkpoint_every == 0) {
      // The status lists the files before they appear: a folder never holds
      // a navlab file its status does not name.
      const std::vector<std::string> files =
          SaveCheckpoint(objects.agent(), dir, completed);
      status.files.insert(status.files.end(), files.begin(), files.end());
      run_folder::WriteTrialStatus(dir, status);
    }

    recent.push_back(stats.success);
    recent_successes += stats.success ? 1 : 0;
    if (recent.size() > 100) {
      recent_successes -= recent.front() ? 1 : 0;
      recent.pop_front();
    }
    progress.episodes_done.fetch_add(1, std::memory_order_relaxed);
    progress.recent_success_x1000.store(
        1000 * recent_successes / static_cast<int64_t>(recent.size()),
        std::memory_order_relaxed);
    if (completed == episodes) break;
    const auto now = std::chrono::steady_clock::now();
    const bool stop = StopRequested();
    if (stop ||
        (options.state_every_episodes > 0 && completed % options.state_every_episodes == 0) ||
        std::chrono::duration<double>(now - last_save).count() >= options.state_every_seconds) {
      save_state(static_cast<int>(completed));
      last_flush = now;
      if (stop) return TrialOutcome::kStopped;
    } else if (now - last_flush > std::chrono::seconds(30)) {
      // Long trials: keep the rows so far readable on disk, under a name
      // no reader takes for a finished trial's.
      WriteFileAtomic(dir / run_folder::kPartialEpisodes, episodes_csv);
      last_flush = now;
    }
  }
  // The final files, then the status that says they are whole.
  {
    const fs::path temp = dir / ".model.tmp";
    for (const std::string& f : SaveAgentInto(objects.agent(), temp)) {
      fs::create_directories((dir / f).parent_path());
      fs::rename(temp / f, dir / f);
      status.files.push_back(f);
    }
    fs::remove_all(temp, ec);
  }
  if (trajectories) {
    trajectories->CommitTo(dir / "trajectories.csv");
    status.files.push_back("trajectories.csv");
  }
  WriteFileAtomic(dir / "episodes.csv", episodes_csv);
  status.files.push_back("episodes.csv");
  status.state = TrialStatus::State::kComplete;
  status.episodes_done = episodes;
  run_folder::WriteTrialStatus(dir, status);
  fs::remove(dir / run_folder::kPartialEpisodes, ec);
  fs::remove(state_path, ec);
  return TrialOutcome::kComplete;
}

std::string FormatDuration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  const int64_t s = static_cast<int64_t>(seconds + 0.5);
  if (s >= 3600) return fmt::format("{}h{:02}m", s / 3600, (s / 60) % 60);
  if (s >= 60) return fmt::format("{}m{:02}s", s / 60, s % 60);
  return fmt::format("{}s", s);
}

// Reports the progress on stderr until it is destroyed: on a terminal one
// line redrawn every half second, in a log a line every `log_every` seconds.
class ProgressLine {
 public:
  ProgressLine(RunProgress& progress, ProgressOutput output, double log_every)
      : progress_(progress), output_(output) {
    if (output_ == ProgressOutput::kTerminal) {
      interval_ = std::chrono::milliseconds(500);
    } else {
      interval_ = std::chrono::milliseconds(
          static_cast<int64_t>(std::max(0.001, log_every) * 1000.0));
    }
    thread_ = std::thread([this] { Loop(); });
  }
  ~ProgressLine() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    cv_.notify_all();
    thread_.join();
    if (output_ == ProgressOutput::kTerminal) {
      Print();
      std::fputc('\n', stderr);
    }
  }

 private:
  void Loop() {
    std::unique_lock<std::mutex> lock(mutex_);
    while (!cv_.wait_for(lock, interval_, [this] { return stop_; })) {
      Print();
    }
  }
  void Print() {
    const double elapsed =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_)
            .count();
    const int64_t done = progress_.episodes_done.load();
    const int64_t total = progress_.episodes_total.load();
    const double rate = elapsed > 0 ? static_cast<double>(done) / elapsed : 0.0;
    const double eta =
        rate > 0 ? static_cast<double>(total - done) / rate : NAN;
    const std::string text = fmt::format(
        "[{}/{} trials] {}/{} episodes  {:.1f} ep/s  success {:.0f}% (last "
        "100)  ETA {}",
        progress_.trials_done.load(), progress_.trials_total, done, total, rate,
        static_cast<double>(progress_.recent_success_x1000.load()) / 10.0,
        FormatDuration(eta));
    if (output_ == ProgressOutput::kTerminal) {
      std::fprintf(stderr, "\r\033[K%s", text.c_str());
    } else {
      std::fprintf(stderr, "progress: %s\n", text.c_str());
    }
    std::fflush(stderr);
  }

  RunProgress& progress_;
  const ProgressOutput output_;
  std::chrono::milliseconds interval_{500};
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
  std::mutex mutex_;
  std::condition_variable cv_;
  bool stop_ = false;
  std::thread thread_;
};

std::string TrialsCsv(const Experiment& experiment) {
  std::vector<std::string> sweep_keys;
  if (!experiment.trials.empty()) {
    for (const auto& [k, v] : experiment.trials.front().sweep_point) {
      sweep_keys.push_back(k);
    }
  }
  std::string out = "trial,variant";
  for (const auto& k : sweep_keys) out += "," + CsvField(k);
  out += ",seed,env,agent,path\n";
  for (const auto& t : experiment.trials) {
    out += CsvField(t.id) + "," + CsvField(t.variant);
    for (const auto& [k, v] : t.sweep_point) {
      // Strings bare, so that pandas and R read them as plain values.
      const std::string* s = std::get_if<std::string>(&v);
      out += "," + CsvField(s ? *s : FormatValue(v));
    }
    out += fmt::format(",{},{},{},{}\n", t.seed, CsvField(t.env.plugin),
                       CsvField(t.agent.plugin), CsvField(t.id + "/episodes.csv"));
  }
  return out;
}

// Set by RequestStop, possibly from a signal handler.
std::atomic<bool> g_stop{false};
static_assert(std::atomic<bool>::is_always_lock_free);
}  // namespace

void RequestStop() { g_stop.store(true, std::memory_order_relaxed); }
bool StopRequested() { return g_stop.load(std::memory_order_relaxed); }
void ClearStopRequest() { g_stop.store(false, std::memory_order_relaxed); }

namespace {

// Makes `out` ready for this run and locks it: creates it, or checks that an
// existing one may be continued (--resume, a shard) or replaced
// (--overwrite), and writes the marker and the experiment files.
run_folder::FileLock PrepareRunFolder(const Experiment& experiment, const RunOptions& options) {
  namespace rf = run_folder;
  const fs::path& out = options.output;
  const bool sharded = options.shard_count > 1;
  std::error_code ec;
  if (out.empty()) throw UsageError("the output folder name is empty");
  if (fs::exists(out, ec) && !fs::is_directory(out, ec)) {
    throw UsageError(fmt::format(
        "output path {} exists and is not a folder; nothing was run\n"
        "  hint: --out DIR names a folder for the results",
        out.string()));
  }
  rf::Marker marker;
  marker.identity = rf::ExperimentIdentity(experiment.merged_toml);
  marker.navlab_version = NAVLAB_VERSION;
  for (const auto& t : experiment.trials) marker.trials.push_back(t.id);

  // A folder with .navlab/ is navlab's (perhaps being set up by a shard
  // right now): decide under its lock. Any other non-empty folder is the
  // user's.
  const bool ours = fs::is_directory(out / rf::kMetaDir, ec);
  if (!ours && fs::exists(out, ec) && !fs::is_empty(out, ec)) {
    if (options.overwrite && fs::exists(out / "experiment.toml", ec)) {
      // Perhaps a run of a navlab from before the marker (and the lock):
      // removed if it holds nothing but what such a run wrote (refused
      // otherwise, before anything is written into it).
      rf::RemoveRunOutputs(out, options.keep);
      return PrepareRunFolder(experiment, options);
    }
    if (options.overwrite) rf::RemoveRunOutputs(out, options.keep);  // refuses
    throw UsageError(fmt::format(
        "output folder {} exists, is not empty and is not a navlab run folder; "
        "nothing was run\n  hint: choose another folder with --out DIR",
        out.string()));
  }
  fs::create_directories(out, ec);
  if (ec || !fs::is_directory(out)) {
    throw UsageError(fmt::format(
        "cannot create output folder {}: {}; nothing was run\n"
        "  hint: --out DIR names a folder you can write to",
        out.string(), ec ? ec.message() : "not a folder"));
  }
  rf::FileLock lock = rf::LockRunFolder(out, sharded);
  // Under the lock nobody else deletes or starts over: decide on what is
  // there now.
  std::optional<rf::Marker> existing = rf::ReadMarker(out);
  const bool same = existing && existing->identity == marker.identity;
  if (existing && !same && !options.overwrite) {
    throw UsageError(fmt::format(
        "output folder {} holds a run of another experiment (identity {}, "
        "this one {}); nothing was run\n  hint: {}choose another folder with "
        "--out DIR, or pass --overwrite to replace that run",
        out.string(), existing->identity, marker.identity,
        options.resume ? "--resume continues only the experiment that made a "
                         "folder (the same file and --set options); "
                       : ""));
  }
  // Shards join the folder; their own started trials still need --resume.
  if (same && !options.resume && !options.overwrite && !sharded) {
    throw UsageError(fmt::format(
        "output folder {} already holds a run of this experiment; nothing was "
        "run\n  hint: pass --resume to continue it (finished trials are kept), "
        "--overwrite to start it again, or --out DIR for another folder",
        out.string()));
  }
  if (existing && options.overwrite) {
    rf::RemoveRunOutputs(out, options.keep);
    existing.reset();
  }
  if (!existing) rf::WriteMarker(out, marker);
  if (!sharded) rf::RemoveTempFiles(out);
  WriteFileAtomic(out / "experiment.toml", experiment.merged_toml);
  WriteFileAtomic(out / "trials.csv", TrialsCsv(experiment));
  return lock;
}

}  // namespace

RunReport RunExperiment(const Registry& registry, const Experiment& experiment,
                        const RunOptions& options) {
  namespace rf = run_folder;
  if (options.shard_count < 1 || options.shard_index < 0 ||
      options.shard_index >= options.shard_count) {
    throw UsageError(fmt::format("shard {} of {} does not exist", options.shard_index + 1,
                                 options.shard_count));
  }
  if (options.overwrite && options.shard_count > 1) {
    throw UsageError(
        "--overwrite cannot be combined with --shard: one shard would delete "
        "the others' trials\n  hint: remove the old run with one unsharded "
        "`navlab run --overwrite`, or use a new --out folder");
  }
  // Resolve everything and build each distinct configuration first: any bad
  // value stops the run here, before a file is written.
  std::vector<ResolvedTrial> trials;
  {
    std::vector<ResolvedTrial> all = ResolveTrials(registry, experiment);
    for (size_t i = 0; i < all.size(); ++i) {
      if (static_cast<int>(i % static_cast<size_t>(options.shard_count)) == options.shard_index) {
        trials.push_back(std::move(all[i]));
      }
    }
  }

  const fs::path& out = options.output;
  const rf::FileLock folder_lock = PrepareRunFolder(experiment, options);

  // Which trials to run, and from where.
  RunReport report;
  report.trials = static_cast<int>(trials.size());
  std::vector<size_t> todo;
  std::vector<rf::FileLock> trial_locks;
  for (size_t i = 0; i < trials.size(); ++i) {
    const fs::path dir = out / trials[i].config.id;
    fs::create_directories(dir);
    std::optional<rf::FileLock> lock = rf::FileLock::TryAcquire(dir / ".lock", false);
    if (!lock) {
      throw UsageError(fmt::format(
          "trial {} in {} is being run by another navlab process; nothing was "
          "run\n  hint: two shards of one experiment must have different K in "
          "--shard K/N",
          trials[i].config.id, out.string()));
    }
    rf::RemoveTempFiles(dir);
    const rf::TrialStatus status = rf::ReadTrialStatus(dir);
    if (status.state == rf::TrialStatus::State::kComplete) {
      ++report.skipped;
      std::error_code ec;
      fs::remove(dir / rf::kStateFile, ec);  // a completion cut short
      fs::remove(dir / rf::kPartialEpisodes, ec);
      continue;
    }
    const bool started = status.state != rf::TrialStatus::State::kNotStarted ||
                         fs::exists(dir / rf::kStateFile);
    if (started && !options.resume) {
      throw UsageError(fmt::format(
          "trial {} in {} was started by an earlier run ({}); nothing was run\n"
          "  hint: pass --resume to continue it",
          trials[i].config.id, out.string(), rf::StateName(status.state)));
    }
    if (!fs::exists(dir / rf::kStateFile)) {
      // Nothing to continue from: start again from an empty folder.
      rf::RemoveTrialOutputs(dir);
    }
    todo.push_back(i);
    trial_locks.push_back(std::move(*lock));
  }

  const int hardware = std::max(1u, std::thread::hardware_concurrency());
  int jobs = options.jobs > 0 ? options.jobs : hardware;
  jobs = std::max(1, std::min<int>(jobs, static_cast<int>(std::max<size_t>(todo.size(), 1))));
  // With fewer trials than cores, the spare cores go to the agents.
  const int agent_threads = options.threads > 0 ? options.threads : std::max(1, hardware / jobs);

  RunProgress progress;
  progress.trials_total = static_cast<int>(todo.size());
  for (size_t i : todo) progress.episodes_total += trials[i].config.experiment.episodes;
  std::unique_ptr<ProgressLine> line;
  if (options.progress != ProgressOutput::kNone) {
    line = std::make_unique<ProgressLine>(progress, options.progress,
                                          options.log_every_seconds);
  }

  std::atomic<size_t> next{0};
  std::mutex mutex;  // the report and stderr
  auto worker = [&] {
    for (size_t n = next++; n < todo.size(); n = next++) {
      const ResolvedTrial& trial = trials[todo[n]];
      const fs::path dir = out / trial.config.id;
      if (StopRequested()) {
        std::lock_guard<std::mutex> lock(mutex);
        ++report.not_started;
        continue;
      }
      const auto started = std::chrono::steady_clock::now();
      try {
        TrialStart start;
        const TrialOutcome outcome =
            RunTrial(registry, trial, dir, agent_threads, options, progress, start);
        std::lock_guard<std::mutex> lock(mutex);
        ++(outcome == TrialOutcome::kComplete ? report.completed : report.stopped);
        if (options.progress == ProgressOutput::kLog) {
          const double seconds = std::chrono::duration<double>(
                                     std::chrono::steady_clock::now() - started)
                                     .count();
          // a resumed trial: its whole wall time, and this run's part
          const std::string resumed =
              start.episode > 0
                  ? fmt::format(" (resumed at episode {}; {:.1f} s in this run)",
                                start.episode, seconds)
                  : "";
          std::cerr
              << (outcome == TrialOutcome::kComplete
                      ? fmt::format(
                            "trial {}: complete, {} episodes in {:.1f} s{}\n",
                            trial.config.id, trial.config.experiment.episodes,
                            start.seconds_before + seconds, resumed)
                      : fmt::format(
                            "trial {}: stopped after {:.1f} s{}, its state "
                            "saved for --resume\n",
                            trial.config.id, start.seconds_before + seconds, resumed));
        }
      } catch (const std::exception& e) {
        std::lock_guard<std::mutex> lock(mutex);
        ++report.failed;
        std::cerr << fmt::format("{}trial {} failed: {}\n", LineBreak(options),
                                 trial.config.id, e.what());
        try {
          rf::TrialStatus status = rf::ReadTrialStatus(dir);
          status.state = rf::TrialStatus::State::kFailed;
          status.episodes = trial.config.experiment.episodes;
          status.error = e.what();
          rf::WriteTrialStatus(dir, status);
        } catch (const std::exception&) {
          // the message above is what matters
        }
      }
      ++progress.trials_done;
    }
  };
  std::vector<std::thread> threads;
  for (int j = 1; j < jobs; ++j) threads.emplace_back(worker);
  worker();
  for (auto& t : threads) t.join();
  line.reset();
  return report;
}

}  // namespace navlab
