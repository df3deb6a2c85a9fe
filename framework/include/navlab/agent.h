// The agent interface.
//
// The runner calls, for every episode:
//
//   BeginEpisode(k)
//   a = Act(o0, info0)
//   Observe({o0, a, r1, o1, terminated, truncated})
//   a = Act(o1, info1)
//   ...                                   until terminated or truncated
//   EndEpisode()
//
// Learning happens inside the agent (in Observe or EndEpisode, as it
// chooses); the runner knows nothing of replay buffers or optimisers.
// Observations are the encoder chain's output; `info` is privileged state
// that only scripted baselines may read.
#ifndef NAVLAB_AGENT_H_
#define NAVLAB_AGENT_H_

#include <filesystem>
#include <span>
#include <string>
#include <vector>

#include "navlab/environment.h"
#include "navlab/export.h"
#include "navlab/internals.h"
#include "navlab/params.h"
#include "navlab/state.h"

namespace navlab {

// One environment transition as the agent sees it. The spans point into
// runner-owned buffers that are valid only during the Observe call: copy what
// must be kept.
struct NAVLAB_API Transition {
  std::span<const float> observation;       // o_t
  int action = 0;                           // a_t
  double reward = 0.0;                      // r_{t+1}
  std::span<const float> next_observation;  // o_{t+1}
  bool terminated = false;                  // no bootstrap from o_{t+1}
  bool truncated = false;                   // time limit: bootstrap
  const StepInfo* next_info = nullptr;      // privileged, may be null
};

class NAVLAB_API Agent {
 public:
  enum class Mode {
    kTrain,  // explore and learn (the default)
    kEval,   // act greedily, no learning, no exploration
    // Act exactly as in training (exploration at its current rate, dropout
    // as in training) but learn nothing: no replay writes, no updates, no
    // schedule or counter advances. A protocol phase with `learn = false`
    // (a probe trial) runs in this mode.
    kFrozen,
  };

  virtual ~Agent() = default;

  // Called before the first Act of episode `episode` (0-based, counted over
  // the trial).
  virtual void BeginEpisode(int episode) = 0;

  // Chooses the action for `observation`. `info` is privileged.
  virtual int Act(std::span<const float> observation, const StepInfo& info) = 0;

  // Reports the outcome of the last action.
  virtual void Observe(const Transition& transition) = 0;

  // Called after the last Observe of an episode.
  virtual void EndEpisode() {}

  // Switches between training, greedy evaluation and frozen acting.
  virtual void SetMode(Mode mode) { (void)mode; }

  // Takes new values of the parameters the plugin declared `PerPhase()`
  // (navlab/params.h) at the start of a protocol phase: `params` is the whole
  // resolved set, and only per-phase parameters differ from the factory's.
  // The learned state (network, replay, counters) carries on. Called only
  // when a value differs; plugins that declare no per-phase parameter keep
  // this default, which refuses.
  virtual void Reconfigure(const ParamSet& params);

  // The action values (e.g. Q-values) behind the last Act, one per action,
  // or an empty span for agents that have none. Valid until the next Act.
  // `navlab eval` writes them into trace.csv.
  virtual std::span<const float> ActionValues() const { return {}; }

  // Introspection (navlab/internals.h, `navlab eval --attention/--hidden`):
  // from now on every Act that computes action values reports the internals
  // of the kinds the plugin declares (PluginDescriptor::records) to
  // `recorder`, which the agent does not own; null stops it. Recording
  // changes nothing the agent computes. The default records nothing.
  virtual void SetRecorder(InternalsRecorder* recorder) { (void)recorder; }

  // Names of the per-episode metrics this agent reports (e.g. "epsilon",
  // "loss"); they become extra columns of episodes.csv. Constant.
  virtual std::vector<std::string> MetricNames() const { return {}; }

  // Writes the metrics of the episode that just ended, one value per name of
  // MetricNames(), into `out`. Called after EndEpisode.
  virtual void Metrics(std::span<double> out) const { (void)out; }

  // Saves the agent's learned state into folder `dir` (which exists) and
  // loads it back. Stateless agents keep the defaults, which do nothing.
  virtual void Save(const std::filesystem::path& dir) const { (void)dir; }
  virtual void Load(const std::filesystem::path& dir) { (void)dir; }

  // Resuming an interrupted run (navlab/state.h): SaveState writes, at an
  // episode boundary, everything later episodes depend on (learned
  // parameters, optimiser moments, replay, counters, every random stream);
  // LoadState restores it into an instance built afresh with the same
  // parameters and seeds, after which it must behave exactly as the saved
  // one would have, bit for bit. The defaults throw NotResumableError (the
  // runner then reruns the trial from its start on resume); a plugin that
  // keeps nothing between episodes overrides both with empty bodies.
  virtual void SaveState(StateWriter& out) const;
  virtual void LoadState(const StateReader& in);
};

}  // namespace navlab

#endif  // NAVLAB_AGENT_H_
