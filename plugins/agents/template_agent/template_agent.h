// template_agent: a minimal navlab agent, written to be copied. A biased
// random walk: at each step it moves forward with probability
// `forward_probability` and otherwise picks one of the other actions
// uniformly. It learns nothing, but it shows every part of the interface: the
// episode calls, reading transitions, and per-episode metrics that end up as
// columns of episodes.csv.
//
// The runner calls, for every episode:
//   BeginEpisode(k); a = Act(o0, info0); Observe({o0, a, r1, o1, ...});
//   a = Act(o1, info1); Observe(...); ... EndEpisode(); Metrics(...)
//
// To make your own agent, copy this folder (see README.md), rename
// `template_agent` / `TemplateAgent`, then change the parts marked "EDIT".
#ifndef NAVLAB_PLUGINS_AGENTS_TEMPLATE_AGENT_H_
#define NAVLAB_PLUGINS_AGENTS_TEMPLATE_AGENT_H_

#include <cstdint>
#include <span>  // std::span: a view of a run of values, without copying
#include <string>
#include <vector>

#include "navlab/agent.h"   // Agent, the interface; Transition
#include "navlab/params.h"  // ParamSet: the resolved parameters
#include "navlab/plugin.h"  // PluginDescriptor, AgentContext
#include "navlab/random.h"  // Rng: navlab's seeded random numbers

// EDIT: rename with the folder.
namespace navlab::template_agent {

// `: public Agent` means this class is an Agent: it provides the functions
// that interface declares (marked `override`).
class TemplateAgent : public Agent {
 public:
  // Throws ConfigError (through ParamSet::Invalid) if forward_action is not
  // an action of the environment.
  TemplateAgent(const ParamSet& params, const AgentContext& context);

  // Clears the per-episode counters.
  void BeginEpisode(int episode) override;

  // Chooses an action. The observation is what the encoders produced; `info`
  // is privileged state that a learning agent must not read.
  int Act(std::span<const float> observation, const StepInfo& info) override;

  // Receives the outcome of the last action. A learning agent stores the
  // transition (copying the spans: they are only valid during this call)
  // and updates itself here or in EndEpisode. This one sums the rewards.
  void Observe(const Transition& transition) override;

  // The metrics this agent reports per episode: {"forward_fraction",
  // "mean_reward"}, written by Metrics in the same order.
  std::vector<std::string> MetricNames() const override;
  void Metrics(std::span<double> out) const override;

  // Resuming an interrupted run (navlab/state.h): everything later episodes
  // depend on. Here only the noise stream runs across episodes (the
  // counters restart with each one); a learning agent also saves its
  // weights, optimiser moments, replay and counters.
  void SaveState(StateWriter& out) const override { out.PutRng("rng", rng_); }
  void LoadState(const StateReader& in) override { in.GetRng("rng", rng_); }

  // Not overridden, because a random walk has nothing to switch or keep:
  // SetMode (a learning agent stops exploring and learning in kEval) and
  // Save/Load (a learning agent writes its weights into the folder), and
  // SetRecorder (an agent with attention or a recurrent state reports them
  // for `navlab eval --attention/--hidden`: navlab/internals.h, and
  // declares so in its descriptor's `records`).

 private:
  double forward_probability_;
  int forward_action_;
  int num_actions_;
  Rng rng_;  // acting noise, from the trial's exploration seed

  // Counters of the running episode.
  int64_t steps_ = 0;
  int64_t forward_steps_ = 0;
  double reward_sum_ = 0.0;
};

// The plugin's description: name, kind, parameters and factory. The host
// reads it through the entry point; tests call it directly.
PluginDescriptor Describe();

}  // namespace navlab::template_agent

#endif  // NAVLAB_PLUGINS_AGENTS_TEMPLATE_AGENT_H_
