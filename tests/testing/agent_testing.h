// Helpers shared by the learning agents' unit tests: a fake environment
// spec, agent construction from a descriptor, a fixed-stream fake world to
// train in, and greedy Q-values on probe observations.
#ifndef NAVLAB_TESTS_TESTING_AGENT_TESTING_H_
#define NAVLAB_TESTS_TESTING_AGENT_TESTING_H_

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "navlab/agent.h"
#include "navlab/environment.h"
#include "navlab/params.h"
#include "navlab/plugin.h"
#include "navlab/random.h"

namespace navlab::test_support {

// 6 observation values, 4 actions.
inline EnvSpec FakeEnvSpec() {
  EnvSpec env;
  env.name = "fake";
  env.num_actions = 4;
  env.max_episode_steps = 50;
  for (int i = 0; i < 6; ++i) env.observation.elements.push_back({"o" + std::to_string(i)});
  return env;
}

// The agent `descriptor` makes from `user` values for `env`; exploration
// seed = seed + 100.
inline std::unique_ptr<Agent> MakeAgentFrom(const PluginDescriptor& descriptor,
                                            const EnvSpec& env,
                                            const std::map<std::string, UserValue>& user,
                                            uint64_t seed, int num_threads = 1) {
  const ParamSet params =
      ResolveParams(descriptor.name, descriptor.params, descriptor.presets, user);
  AgentContext context;
  context.env = &env;
  context.observation = env.observation;
  context.seed = seed;
  context.exploration_seed = seed + 100;
  context.num_threads = num_threads;
  return descriptor.make_agent(params, context);
}

// A fake world: observations and rewards from a fixed stream, so two agents
// see the same world. `rewarded_action` earns 1, any other `other_reward`;
// episodes end after `episode_length` steps, terminated or (`truncate`)
// truncated.
struct FakeWorld {
  int rewarded_action = 2;
  double other_reward = -0.1;
  int episode_length = 12;
  bool truncate = false;
  uint64_t seed = 5;
};

inline void PlayFakeWorld(Agent& agent, int steps, const FakeWorld& world_def = {}) {
  Rng world(world_def.seed);
  std::vector<float> obs(6), next(6);
  for (float& x : obs) x = world.UniformFloat();
  int episode = 0, t = 0;
  agent.BeginEpisode(episode);
  for (int i = 0; i < steps; ++i) {
    const int a = agent.Act(obs, StepInfo{});
    for (float& x : next) x = world.UniformFloat();
    Transition tr;
    tr.observation = obs;
    tr.action = a;
    tr.reward = a == world_def.rewarded_action ? 1.0 : world_def.other_reward;
    tr.next_observation = next;
    const bool end = ++t == world_def.episode_length;
    (world_def.truncate ? tr.truncated : tr.terminated) = end;
    agent.Observe(tr);
    obs = next;
    if (end) {
      agent.EndEpisode();
      agent.BeginEpisode(++episode);
      t = 0;
    }
  }
}

// `n` observations of 6 uniform values from Rng(seed).
inline std::vector<std::vector<float>> RandomInputs(int n, uint64_t seed) {
  std::vector<std::vector<float>> inputs;
  Rng rng(seed);
  for (int i = 0; i < n; ++i) {
    inputs.emplace_back(6);
    for (float& x : inputs.back()) x = rng.UniformFloat();
  }
  return inputs;
}

// The agent's Q-values, in evaluation mode, along one episode of `inputs`.
inline std::vector<float> GreedyQ(Agent& agent, const std::vector<std::vector<float>>& inputs) {
  agent.SetMode(Agent::Mode::kEval);
  agent.BeginEpisode(0);
  std::vector<float> out;
  for (const auto& obs : inputs) {
    agent.Act(obs, StepInfo{});
    const auto q = agent.ActionValues();
    out.insert(out.end(), q.begin(), q.end());
  }
  return out;
}

}  // namespace navlab::test_support

#endif  // NAVLAB_TESTS_TESTING_AGENT_TESTING_H_
