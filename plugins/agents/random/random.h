// The random baseline: every action uniformly at random. It bounds escape
// latency from above, as the oracle bounds it from below.
#ifndef NAVLAB_PLUGINS_AGENTS_RANDOM_H_
#define NAVLAB_PLUGINS_AGENTS_RANDOM_H_

#include <cstdint>
#include <span>

#include "navlab/agent.h"
#include "navlab/params.h"
#include "navlab/plugin.h"
#include "navlab/random.h"

namespace navlab::random {

// Draws each action uniformly from [0, num_actions). Episode k uses its own
// stream, DeriveSeed(exploration_seed, "random.episode", k), so its actions
// do not depend on how long the earlier episodes were; the same exploration
// seed gives the same actions. Learns nothing and ignores SetMode.
class RandomAgent : public Agent {
 public:
  // Throws PluginError without an environment or with no actions.
  RandomAgent(const ParamSet& params, const AgentContext& context);

  void BeginEpisode(int episode) override;
  int Act(std::span<const float> observation, const StepInfo& info) override;
  void Observe(const Transition& transition) override;
  // Every episode re-seeds the stream: nothing carries over.
  void SaveState(StateWriter&) const override {}
  void LoadState(const StateReader&) override {}

 private:
  uint64_t seed_;
  uint64_t num_actions_;
  Rng rng_;
};

// The plugin's descriptor (name "random", no parameters).
PluginDescriptor Describe();

}  // namespace navlab::random

#endif  // NAVLAB_PLUGINS_AGENTS_RANDOM_H_
