// The runner: resolves trials against the plugins, runs them (in parallel
// over trials) and writes their outputs.
//
//   Experiment (config.h) --ResolveTrial--> ResolvedTrial --Instantiate-->
//   TrialObjects --RunTrial--> <out>/<trial id>/{resolved.toml,
//   episodes.csv, trajectories.csv}
//
// The episode loop lives in RunEpisode, the single place that drives
// environment, encoders and agent; other protocol phases are sequences of
// RunEpisode calls with other settings: greedy evaluation (eval.h) is one,
// probe trials and reversal can be others.
#ifndef NAVLAB_SRC_RUNNER_H_
#define NAVLAB_SRC_RUNNER_H_

#include <atomic>
#include <filesystem>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "config.h"
#include "navlab/measures.h"
#include "navlab/plugin.h"
#include "registry.h"

namespace navlab {

// A plugin slot with its parameters resolved against the plugin's specs.
struct ResolvedComponent {
  std::string plugin;
  ParamSet params;
};

// One protocol phase with the env and agent parameters resolved.
struct ResolvedPhase {
  std::string name;  // "main" for the single phase of a file without [[phase]]
  int64_t episodes = 0;
  int64_t first_episode = 0;  // the trial's episode counter at its start
  bool learn = true;
  bool greedy = false;
  int64_t trajectory_every = 0;  // every k-th episode of the phase; 0: none
  ParamSet env;    // [env] with the phase's overrides
  ParamSet agent;  // [agent] with the phase's overrides
};

struct ResolvedTrial {
  TrialConfig config;
  ResolvedComponent env;
  std::vector<ResolvedComponent> encoders;
  ResolvedComponent agent;
  std::vector<ResolvedPhase> phases;  // at least one, in order
};

// Checks every plugin name and parameter of `trial`, phases included (an
// agent parameter a phase changes must be declared PerPhase()); throws
// ConfigError at the offending value's location.
NAVLAB_API ResolvedTrial ResolveTrial(const Registry& registry, const TrialConfig& trial);

// The live objects of one trial. The encoder chain's buffers are owned here
// so that encoding does not allocate.
class NAVLAB_API TrialObjects {
 public:
  // Creates one environment per phase, the encoders and the agent with the
  // trial's seed streams (see navlab/random.h); the first phase is current.
  // Every phase's environment must have the first one's observation layout
  // and actions (ConfigError at the phase otherwise). `agent_threads` is
  // passed to the agent.
  TrialObjects(const Registry& registry, const ResolvedTrial& trial,
               int agent_threads = 1);

  // Makes phase `index`'s environment the current one (the agent is left
  // alone: see BeginPhase).
  void SetPhase(size_t index);
  size_t phase() const { return phase_; }
  const std::string& phase_name() const { return phase_names_[phase_]; }
  // The acquisition platform (the first phase's), the reference of the
  // quadrant and crossing measures.
  const measures::Disc& reference_platform() const { return reference_; }

  Environment& env() { return *env_; }
  Agent& agent() { return *agent_; }
  // Every phase's environment and every encoder, for saving a trial's state.
  size_t num_phase_envs() const { return envs_.size(); }
  Environment& phase_env(size_t index) { return *envs_[index]; }
  size_t num_encoders() const { return encoders_.size(); }
  ObservationEncoder& encoder(size_t index) { return *encoders_[index]; }
  // The agent's MetricNames(), asked once.
  const std::vector<std::string>& metric_names() const { return metric_names_; }
  // The agent's observation layout (the chain's output).
  const ObservationSpec& observation_spec() const { return *observation_spec_; }

  // Resets every encoder (at an episode start).
  void ResetEncoders();
  // Runs the chain on `observation`; the result stays valid until the next
  // call. Without encoders it is `observation` itself.
  std::span<const float> Encode(std::span<const float> observation,
                                int previous_action);

  // Scratch space of the episode loop: two step results and two encoded
  // observations, alternating, so that the agent sees o_t and o_{t+1} side by
  // side without a copy or an allocation per step.
  struct Scratch {
    StepResult results[2];
    std::vector<float> encoded[2];
    std::vector<double> x, y, heading;  // the episode's poses, for measures
  };
  Scratch& scratch() { return scratch_; }

 private:
  Scratch scratch_;
  std::vector<std::shared_ptr<Environment>> envs_;  // one per phase
  std::vector<std::string> phase_names_;
  size_t phase_ = 0;
  measures::Disc reference_;
  std::shared_ptr<Environment> env_;
  std::vector<std::shared_ptr<ObservationEncoder>> encoders_;
  std::vector<std::vector<float>> buffers_;
  std::shared_ptr<Agent> agent_;
  std::vector<std::string> metric_names_;
  const ObservationSpec* observation_spec_ = nullptr;
};

// What one episode produced (a row of episodes.csv).
struct EpisodeStats {
  int episode = 0;
  std::string phase;  // the phase's name
  int steps = 0;  // Step calls
  double episode_return = 0.0;
  bool success = false;  // ended on the platform
  bool terminated = false;
  bool truncated = false;
  int collisions = 0;
  double path_length = 0.0;  // world units travelled
  measures::Disc platform;   // this episode's platform (site when absent)
  bool has_measures = false;  // the environment reports a platform
  measures::EpisodeMeasures measures;
  std::vector<double> agent_metrics;
};

// One step of a trajectory (a row of trajectories.csv). Step 0 is the start
// pose, with action -1 and reward 0.
struct TrajectoryPoint {
  int step = 0;
  double x = 0.0, y = 0.0, heading = 0.0;
  int action = -1;
  double reward = 0.0;
};

// One step as the agent took it, for outputs that need more than the
// trajectory (navlab eval's trace.csv). Everything points into the episode
// loop's buffers and is valid only during the callback.
struct StepView {
  int step = 0;                        // index of the action, from 0
  const StepInfo* before = nullptr;    // the state the action was chosen in
  std::span<const float> observation;  // the encoded observation it saw
  int action = 0;
  std::span<const float> action_values;  // ActionValues() after this Act
  const StepResult* after = nullptr;     // what the step produced
};
using StepCallback = std::function<void(const StepView&)>;

// Runs one episode. `seed` is the environment's reset seed. When
// `trajectory` is non-null it receives every pose. When `on_step` is set it
// is called after every Step, before the agent observes the transition.
NAVLAB_API EpisodeStats RunEpisode(TrialObjects& objects, int episode,
                                   uint64_t seed,
                                   std::vector<TrajectoryPoint>* trajectory,
                                   const StepCallback& on_step = {});

// Starts phase `index` of `trial`: switches the environment, hands the agent
// the phase's per-phase parameters when they differ from `previous`'s (null:
// from the [agent] table the agent was built with; so a resumed trial's
// fresh agent gets the current phase's values in one step) and sets its mode (learn = false: kFrozen; greedy:
// kEval; else kTrain).
NAVLAB_API void BeginPhase(TrialObjects& objects, const ResolvedTrial& trial,
                           size_t index, const ResolvedPhase* previous);

// What a run tells on stderr while it runs.
enum class ProgressOutput {
  kNone,
  // One line, redrawn in place every half second: for a terminal.
  kTerminal,
  // Plain lines, for a log or a pipe (no carriage return, no escape
  // sequence): one per trial that ends (its id, episodes and seconds) and,
  // every RunOptions::log_every_seconds, the progress with an ETA.
  kLog,
};

struct RunOptions {
  std::filesystem::path output;  // the experiment's output folder
  // Delete what an earlier run wrote into `output` (only navlab's files:
  // run_folder.h) and start again.
  bool overwrite = false;
  // Continue an unfinished run in `output`: skip complete trials, continue
  // partial ones from their saved state (bit for bit), start the others.
  bool resume = false;
  // Run only the trials i (in trials.csv order) with i % shard_count ==
  // shard_index; shards of one experiment share its output folder.
  int shard_index = 0;
  int shard_count = 1;
  // A trial saves its state (for --resume) every state_every_seconds of wall
  // time and every state_every_episodes episodes (0: never), at an episode
  // boundary, and on a stop request. The results never depend on when.
  double state_every_seconds = 600.0;
  int64_t state_every_episodes = 0;
  // Paths --overwrite must never delete (the experiment file).
  std::vector<std::filesystem::path> keep;
  int jobs = 0;               // trials in parallel; 0: automatic
  int threads = 0;            // each trial's agent threads; 0: the cores / jobs
  ProgressOutput progress = ProgressOutput::kNone;
  // ProgressOutput::kLog: a progress line at most this often.
  double log_every_seconds = 60.0;
};

// Counters the progress line reads; updated by the trial threads.
struct RunProgress {
  std::atomic<int64_t> episodes_done{0};
  std::atomic<int64_t> episodes_total{0};
  std::atomic<int64_t> recent_success_x1000{0};  // last trial's success rate
  std::atomic<int> trials_done{0};
  int trials_total = 0;
};

// What RunExperiment did with the trials of its shard.
struct RunReport {
  int trials = 0;     // in this shard
  int completed = 0;  // ran to the end now
  int skipped = 0;    // complete before (--resume)
  int failed = 0;
  int stopped = 0;    // saved for --resume after a stop request
  int not_started = 0;  // left alone after a stop request
  bool all_complete() const { return completed + skipped == trials; }
};

// Asks running trials to save their state and stop at their next episode
// boundary, and RunExperiment to start no more trials. Async-signal-safe:
// `navlab run` calls it from its SIGTERM/SIGINT handler.
NAVLAB_API void RequestStop();
NAVLAB_API bool StopRequested();
// For tests: forget an earlier request.
NAVLAB_API void ClearStopRequest();

// Resolves every trial and instantiates each distinct configuration first
// (ResolveTrials, validate.h: a bad value anywhere stops the run before
// anything is written), prepares and locks the output folder
// (run_folder.h), then runs the trials of the shard.
//
// A trial ends with Agent::Save(<trial folder>), before its final
// episodes.csv and trajectories.csv are written. With checkpoint_every = k
// the agent is also saved after episodes k, 2k, ... (counted from 1) into
// <trial folder>/checkpoints/episode_<n, 6 digits>.
NAVLAB_API RunReport RunExperiment(const Registry& registry,
                                   const Experiment& experiment,
                                   const RunOptions& options);

// The resolved configuration of a trial as TOML: an experiment file that
// reruns exactly this trial (`navlab run <trial>/resolved.toml`), every
// parameter written out, defaults included. ResolvedTomlTables is the same
// without the comment header: the [experiment], [env], [[encoder]] and
// [agent] tables.
NAVLAB_API std::string ResolvedToml(const ResolvedTrial& trial);
NAVLAB_API std::string ResolvedTomlTables(const ResolvedTrial& trial);

// The [arena] table of resolved.toml, for analysis and the exports (the
// loader ignores it): shape, centre, radius, step_length and the acquisition
// platform.
NAVLAB_API std::string ArenaToml(const EnvSpec& spec,
                                 const measures::Disc& platform);

// A CSV field, quoted (RFC 4180) when it holds a comma, quote or newline.
NAVLAB_API std::string CsvField(const std::string& s);

// The header of episodes.csv for `agent_metric_names`, and one row.
NAVLAB_API std::string EpisodesCsvHeader(const std::vector<std::string>& agent_metric_names);
NAVLAB_API std::string EpisodesCsvRow(const EpisodeStats& stats);

}  // namespace navlab

#endif  // NAVLAB_SRC_RUNNER_H_
