#include "runner.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <unistd.h>

#include <chrono>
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
#include "validate.h"

namespace navlab {

namespace fs = std::filesystem;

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
    phase.env = ResolvePluginParams(registry, trial.env.plugin, PluginKind::kEnv,
                                    merged(trial.env, p.env),
                                    trial.env.plugin_where);
    phase.agent = ResolvePluginParams(registry, trial.agent.plugin,
                                      PluginKind::kAgent,
                                      merged(trial.agent, p.agent),
                                      trial.agent.plugin_where);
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
    envs_.push_back(
        registry.MakeEnv(trial.env.plugin, phase.env, env_context));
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
  if (previous && previous->agent.values() != phase.agent.values()) {
    agent.Reconfigure(phase.agent);
  }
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

// Saves the agent into <dir>/checkpoints/episode_<n>. The agent writes into
// a hidden temporary folder that is renamed when Save returns, so a
// checkpoint folder is always complete.
void SaveCheckpoint(const Agent& agent, const fs::path& dir, int64_t n) {
  const std::string name = fmt::format("episode_{:06d}", n);
  const fs::path parent = dir / "checkpoints";
  const fs::path folder = parent / name;
  const fs::path temp = parent / ("." + name + ".tmp");
  std::error_code ec;
  fs::remove_all(temp, ec);
  fs::create_directories(temp, ec);
  if (ec) {
    throw Error(fmt::format("cannot create checkpoint folder {}: {}",
                            temp.string(), ec.message()));
  }
  agent.Save(temp);
  fs::rename(temp, folder, ec);
  if (ec) {
    throw Error(fmt::format("cannot rename {} to {}: {}", temp.string(),
                            folder.string(), ec.message()));
  }
}

// Runs one trial into `dir` (which exists and is empty).
void RunTrial(const Registry& registry, const ResolvedTrial& trial,
              const fs::path& dir, int agent_threads, RunProgress& progress) {
  TrialObjects objects(registry, trial, agent_threads);
  WriteFileAtomic(dir / "resolved.toml",
                  ResolvedToml(trial) + ArenaToml(objects.env().spec(),
                                                  objects.reference_platform()));
  const int64_t checkpoint_every = trial.config.experiment.checkpoint_every;

  std::string episodes_csv = EpisodesCsvHeader(objects.metric_names());
  std::unique_ptr<AtomicFileWriter> trajectories;
  if (std::any_of(trial.phases.begin(), trial.phases.end(),
                  [](const ResolvedPhase& p) { return p.trajectory_every > 0; })) {
    trajectories = std::make_unique<AtomicFileWriter>(dir / "trajectories.csv");
    trajectories->Write("episode,step,x,y,heading,action,reward\n");
  }
  std::vector<TrajectoryPoint> trajectory;
  std::deque<bool> recent;
  int recent_successes = 0;
  auto last_flush = std::chrono::steady_clock::now();
  const int episodes = static_cast<int>(trial.config.experiment.episodes);
  size_t phase = 0;
  BeginPhase(objects, trial, 0, nullptr);
  for (int k = 0; k < episodes; ++k) {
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
      SaveCheckpoint(objects.agent(), dir, completed);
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
    // Long trials: keep a complete, readable episodes.csv on disk (not
    // after the last episode: see below).
    const auto now = std::chrono::steady_clock::now();
    if (k + 1 < episodes && now - last_flush > std::chrono::seconds(30)) {
      WriteFileAtomic(dir / "episodes.csv", episodes_csv);
      last_flush = now;
    }
  }
  // The final state first: an episodes.csv with every row means the trial
  // completed, model included.
  objects.agent().Save(dir);
  if (trajectories) trajectories->Commit();
  WriteFileAtomic(dir / "episodes.csv", episodes_csv);
}

std::string FormatDuration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  const int64_t s = static_cast<int64_t>(seconds + 0.5);
  if (s >= 3600) return fmt::format("{}h{:02}m", s / 3600, (s / 60) % 60);
  if (s >= 60) return fmt::format("{}m{:02}s", s / 60, s % 60);
  return fmt::format("{}s", s);
}

// Prints a one-line progress report on stderr every half second until
// `stop` is set.
class ProgressLine {
 public:
  explicit ProgressLine(RunProgress& progress) : progress_(progress) {
    thread_ = std::thread([this] { Loop(); });
  }
  ~ProgressLine() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    cv_.notify_all();
    thread_.join();
    Print();
    std::fputc('\n', stderr);
  }

 private:
  void Loop() {
    std::unique_lock<std::mutex> lock(mutex_);
    while (!cv_.wait_for(lock, std::chrono::milliseconds(500),
                         [this] { return stop_; })) {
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
    std::fprintf(stderr,
                 "\r\033[K[%d/%d trials] %lld/%lld episodes  %.1f ep/s  "
                 "success %.0f%% (last 100)  ETA %s",
                 progress_.trials_done.load(), progress_.trials_total,
                 static_cast<long long>(done), static_cast<long long>(total),
                 rate, static_cast<double>(progress_.recent_success_x1000.load()) / 10.0,
                 FormatDuration(eta).c_str());
    std::fflush(stderr);
  }

  RunProgress& progress_;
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

// True if `inner` is `outer` or lies inside it, both resolved. When a path
// cannot be resolved `outer` counts as containing it: refusing is safe.
bool IsWithin(const fs::path& inner, const fs::path& outer) {
  std::error_code ec;
  const fs::path o = fs::weakly_canonical(outer, ec);
  if (ec) return true;
  const fs::path i = fs::weakly_canonical(inner, ec);
  if (ec) return true;
  return std::mismatch(o.begin(), o.end(), i.begin(), i.end()).first == o.end();
}

}  // namespace

void PrepareOutputFolder(const fs::path& out, bool overwrite,
                         const OutputFolderPolicy& policy) {
  std::error_code ec;
  if (out.empty()) throw UsageError("the output folder name is empty");
  if (fs::exists(out, ec) && !fs::is_directory(out, ec)) {
    throw UsageError(fmt::format(
        "output path {} exists and is not a folder; nothing was run\n"
        "  hint: {} names a folder for the results",
        out.string(), policy.option));
  }
  if (fs::exists(out, ec) && !fs::is_empty(out, ec)) {
    if (!overwrite) {
      throw UsageError(fmt::format(
          "output folder {} exists and is not empty; nothing was run\n"
          "  hint: pass --overwrite to replace it, or {} for another "
          "folder",
          out.string(), policy.option));
    }
    if (IsWithin(fs::current_path(ec), out)) {
      throw UsageError(fmt::format(
          "--overwrite refuses to delete {}: it contains the working folder",
          out.string()));
    }
    for (const fs::path& keep : policy.keep) {
      if (IsWithin(keep, out)) {
        throw UsageError(fmt::format(
            "--overwrite refuses to delete {}: it contains {}", out.string(),
            keep.string()));
      }
    }
    if (!fs::exists(out / policy.marker, ec)) {
      throw UsageError(fmt::format(
          "--overwrite refuses to delete {}: it is not a {} (no {})\n"
          "  hint: choose another folder with {}",
          out.string(), policy.kind, policy.marker, policy.option));
    }
    fs::remove_all(out, ec);
    if (ec) {
      throw Error(fmt::format("cannot remove {}: {}", out.string(), ec.message()));
    }
  }
  fs::create_directories(out, ec);
  if (ec || !fs::is_directory(out)) {
    throw UsageError(fmt::format(
        "cannot create output folder {}: {}; nothing was run\n"
        "  hint: {} names a folder you can write to",
        out.string(), ec ? ec.message() : "not a folder", policy.option));
  }
}

int RunExperiment(const Registry& registry, const Experiment& experiment,
                  const RunOptions& options) {
  // Resolve everything and build each distinct configuration first: any bad
  // value stops the run here, before a file is written.
  std::vector<ResolvedTrial> trials = ResolveTrials(registry, experiment);

  const fs::path& out = options.output;
  PrepareOutputFolder(out, options.overwrite);
  WriteFileAtomic(out / "experiment.toml", experiment.merged_toml);
  WriteFileAtomic(out / "trials.csv", TrialsCsv(experiment));
  for (const auto& t : trials) fs::create_directories(out / t.config.id);

  const int hardware = std::max(1u, std::thread::hardware_concurrency());
  int jobs = options.jobs > 0 ? options.jobs : hardware;
  jobs = std::max(1, std::min<int>(jobs, static_cast<int>(trials.size())));
  // With fewer trials than cores, the spare cores go to the agents.
  const int agent_threads = options.threads > 0 ? options.threads : std::max(1, hardware / jobs);

  RunProgress progress;
  progress.trials_total = static_cast<int>(trials.size());
  for (const auto& t : trials) {
    progress.episodes_total += t.config.experiment.episodes;
  }
  std::unique_ptr<ProgressLine> line;
  if (options.progress) line = std::make_unique<ProgressLine>(progress);

  std::atomic<size_t> next{0};
  std::atomic<int> failed{0};
  std::mutex error_mutex;
  auto worker = [&] {
    for (size_t i = next++; i < trials.size(); i = next++) {
      try {
        RunTrial(registry, trials[i], out / trials[i].config.id, agent_threads,
                 progress);
      } catch (const std::exception& e) {
        ++failed;
        std::lock_guard<std::mutex> lock(error_mutex);
        std::cerr << fmt::format("\ntrial {} failed: {}\n",
                                 trials[i].config.id, e.what());
      }
      ++progress.trials_done;
    }
  };
  std::vector<std::thread> threads;
  for (int j = 1; j < jobs; ++j) threads.emplace_back(worker);
  worker();
  for (auto& t : threads) t.join();
  line.reset();
  return failed.load();
}

}  // namespace navlab
