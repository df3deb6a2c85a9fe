// Helpers shared by the learning agents' unit tests: a fake environment
// spec, agent construction from a descriptor, a fixed-stream fake world to
// train in, and greedy Q-values on probe observations.
#ifndef NAVLAB_TESTS_TESTING_AGENT_TESTING_H_
#define NAVLAB_TESTS_TESTING_AGENT_TESTING_H_

#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "navlab/agent.h"
#include "navlab/environment.h"
#include "navlab/error.h"
#include "navlab/params.h"
#include "navlab/plugin.h"
#include "navlab/random.h"
#include "navlab/rl/dqn.h"
#include "navlab/state.h"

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

// The Q-values a DQN agent acts on, against a training-style pass of its
// online network. For an agent made for FakeEnvSpec(), plays `steps` steps of a fixed stream of observations in
// episodes of `episode_length` steps (terminated), so the acting window
// crosses episode ends unless the agent clears it. After every Act that
// computed Q-values, and before the Observe that may train, runs
// `Forward` (dropout off) over the window the replay builds that holds this
// step at a position its loss counts, as the agent's rule says it acts:
//   - context cleared at episode starts: the window starting at the
//     episode's first step while that is fewer than window_length() steps
//     back (this step at position t of it), else the window ending here;
//   - context kept: the window ending here (or the trial's first window).
// Later rows are what the replay would hold there (the stream, or zeros
// after the episode's end in episodic replay). The bit-for-bit comparison
// runs over the window's rows up to this step's position (all that position
// of a causal network depends on, in the shape of the acting pass: a
// product's rounding may depend on its row count); the whole window is
// compared within a float tolerance.
struct ActingVsTraining {
  int compared = 0;    // steps whose Q-values were compared
  int differing = 0;   // of them, steps with a difference above `tolerance`
  double worst = 0.0;  // the largest absolute difference
  double worst_whole_window = 0.0;  // the same against the whole window's pass
};

inline ActingVsTraining CompareActingWithTraining(rl::DqnAgent& agent, int steps,
                                                  int episode_length, double tolerance) {
  const rl::DqnConfig& c = agent.config();
  const int W = c.window_length();
  const int obs_dim = 6;
  const int A = agent.online().num_actions();
  Rng world(11);
  nn::Matrix<float> stream(steps + W + 1, obs_dim);
  for (Eigen::Index i = 0; i < stream.rows(); ++i) {
    for (int j = 0; j < obs_dim; ++j) stream(i, j) = world.UniformFloat();
  }
  nn::Matrix<float> window(W, obs_dim), q(W, A);
  Rng unused(0);
  ActingVsTraining out;
  agent.BeginEpisode(0);
  for (int i = 0; i < steps; ++i) {
    const int t = i % episode_length;  // step in the episode
    const int episode_start = i - t;
    std::span<const float> obs(stream.row(i).data(), static_cast<size_t>(obs_dim));
    const int a = agent.Act(obs, StepInfo{});
    const std::span<const float> acted = agent.ActionValues();
    if (!acted.empty()) {
      int first = std::max(0, i - W + 1);
      if (c.clear_context_on_reset) first = std::max(first, episode_start);
      for (int r = 0; r < W; ++r) {
        const int row = first + r;
        const bool padding = c.replay == rl::ReplayMode::kEpisodic &&
                             row >= episode_start + episode_length;
        if (padding) {
          window.row(r).setZero();
        } else {
          window.row(r) = stream.row(row);
        }
      }
      const int p = i - first;
      auto difference = [&](const nn::Matrix<float>& q_pass, int row) {
        double d = 0.0;
        for (int k = 0; k < A; ++k) {
          d = std::max(d, std::abs(static_cast<double>(acted[static_cast<size_t>(k)]) -
                                   static_cast<double>(q_pass(row, k))));
        }
        return d;
      };
      agent.online().Forward(window, 1, W, false, unused, q);
      out.worst_whole_window = std::max(out.worst_whole_window, difference(q, p));
      const nn::Matrix<float> head = window.topRows(p + 1);
      nn::Matrix<float> q_head(p + 1, A);
      agent.online().Forward(head, 1, p + 1, false, unused, q_head);
      const double diff = difference(q_head, p);
      ++out.compared;
      if (diff > tolerance) ++out.differing;
      out.worst = std::max(out.worst, diff);
    }
    Transition tr;
    tr.observation = obs;
    tr.action = a;
    tr.reward = a == 1 ? 1.0 : -0.1;
    tr.next_observation =
        std::span<const float>(stream.row(i + 1).data(), static_cast<size_t>(obs_dim));
    tr.terminated = t == episode_length - 1;
    agent.Observe(tr);
    if (tr.terminated) {
      agent.EndEpisode();
      agent.BeginEpisode(i / episode_length + 1);
    }
  }
  return out;
}

// Every parameter value of the agent's online network, flattened.
inline std::vector<float> OnlineValues(rl::DqnAgent& agent) {
  std::vector<float> out;
  for (const nn::Parameter<float>* p : agent.online().Parameters()) {
    out.insert(out.end(), p->value.data(), p->value.data() + p->value.size());
  }
  return out;
}

// Frozen mode against training: `frozen` and `twin` are the same agent
// (same parameters and seeds) trained alike for `warmup` steps of the fake
// world; then `frozen` plays `steps` more in Mode::kFrozen and `twin` the
// same steps in training. Frozen steps change no parameter, no replay size,
// no counter, no epsilon; while `twin` has made no update since the split,
// both act alike (the same action and the same Q-values) at every step.
// Returns the number of steps compared that way.
inline int CheckFrozenMode(rl::DqnAgent& frozen, rl::DqnAgent& twin, int warmup, int steps) {
  const FakeWorld world{.rewarded_action = 1, .other_reward = 0.0, .episode_length = 7};
  PlayFakeWorld(frozen, warmup, world);
  PlayFakeWorld(twin, warmup, world);
  const std::vector<float> values = OnlineValues(frozen);
  const int replay = frozen.replay().size();
  const int64_t env_steps = frozen.env_steps(), updates = frozen.updates();
  const double epsilon = frozen.epsilon();
  EXPECT_EQ(values, OnlineValues(twin));
  frozen.SetMode(Agent::Mode::kFrozen);
  Rng stream(21);
  std::vector<float> obs(6);
  int compared = 0;
  frozen.BeginEpisode(0);
  twin.BeginEpisode(0);
  for (int i = 0; i < steps; ++i) {
    for (float& x : obs) x = stream.UniformFloat();
    const int a = frozen.Act(obs, StepInfo{});
    const int b = twin.Act(obs, StepInfo{});
    const auto qa = frozen.ActionValues();
    const auto qb = twin.ActionValues();
    if (twin.updates() == updates) {
      EXPECT_EQ(a, b) << "step " << i;
      EXPECT_EQ(std::vector<float>(qa.begin(), qa.end()), std::vector<float>(qb.begin(), qb.end()))
          << "step " << i;
      ++compared;
    }
    Transition tr;
    tr.observation = obs;
    tr.action = a;
    tr.reward = a == 1 ? 1.0 : 0.0;
    tr.next_observation = obs;
    tr.terminated = i % 7 == 6;
    frozen.Observe(tr);
    tr.action = b;
    twin.Observe(tr);
    if (tr.terminated) {
      frozen.EndEpisode();
      twin.EndEpisode();
      frozen.BeginEpisode(i + 1);
      twin.BeginEpisode(i + 1);
    }
  }
  EXPECT_EQ(OnlineValues(frozen), values);
  EXPECT_EQ(frozen.replay().size(), replay);
  EXPECT_EQ(frozen.env_steps(), env_steps);
  EXPECT_EQ(frozen.updates(), updates);
  EXPECT_EQ(frozen.epsilon(), epsilon);
  // the twin did learn over the same steps, so the checks above can fail
  EXPECT_GT(twin.updates(), updates);
  EXPECT_NE(OnlineValues(twin), values);
  return compared;
}

// Agent::Reconfigure of a DQN agent: `agent` (trained for `warmup` steps)
// takes per-phase values from `next` (the same resolved set but for them):
// nothing learned changes, the new values are in force, and a learning rate
// of 0 reaches Adam (updates then leave the network as it is). `other`
// differs in a parameter that is not per-phase and is refused.
inline void CheckReconfigure(rl::DqnAgent& agent, const ParamSet& zero_lr,
                             const ParamSet& other, int warmup) {
  PlayFakeWorld(agent, warmup);
  const std::vector<float> values = OnlineValues(agent);
  const int replay = agent.replay().size();
  const int64_t env_steps = agent.env_steps(), updates = agent.updates();
  const double epsilon = agent.epsilon();
  agent.Reconfigure(zero_lr);
  EXPECT_EQ(OnlineValues(agent), values);
  EXPECT_EQ(agent.replay().size(), replay);
  EXPECT_EQ(agent.env_steps(), env_steps);
  EXPECT_EQ(agent.updates(), updates);
  EXPECT_EQ(agent.learning_rate(), 0.0);
  EXPECT_EQ(agent.config().epsilon_start, zero_lr.GetFloat("epsilon_start"));
  EXPECT_EQ(agent.config().train_every, zero_lr.GetInt("train_every"));
  EXPECT_NE(agent.epsilon(), epsilon) << "the new epsilon schedule is not in force";
  PlayFakeWorld(agent, warmup);
  EXPECT_GT(agent.updates(), updates);
  EXPECT_EQ(OnlineValues(agent), values) << "lr = 0 did not reach Adam";
  EXPECT_THROW(agent.Reconfigure(other), Error);
}

// --- resuming (Agent::SaveState / LoadState) -----------------------------------

// What an agent did, bit for bit: every action, the bits of every action value
// and of every metric after every episode.
struct AgentTrace {
  std::vector<int> actions;
  std::vector<uint32_t> values;
  std::vector<uint64_t> metrics;
  bool operator==(const AgentTrace&) const = default;
};

// Plays episodes [first, last) of the fake world, each starting from a fresh
// observation of `world`'s stream, as the runner drives an agent: Act,
// Observe, EndEpisode after the last step, then Metrics.
inline AgentTrace PlayEpisodes(Agent& agent, int first, int last, Rng& world,
                               const FakeWorld& def = {}) {
  AgentTrace out;
  std::vector<float> obs(6), next(6);
  std::vector<double> metrics(agent.MetricNames().size());
  for (int k = first; k < last; ++k) {
    for (float& x : obs) x = world.UniformFloat();
    agent.BeginEpisode(k);
    for (int t = 0; t < def.episode_length; ++t) {
      const int a = agent.Act(obs, StepInfo{});
      out.actions.push_back(a);
      for (float v : agent.ActionValues()) out.values.push_back(std::bit_cast<uint32_t>(v));
      for (float& x : next) x = world.UniformFloat();
      Transition tr;
      tr.observation = obs;
      tr.action = a;
      tr.reward = a == def.rewarded_action ? 1.0 : def.other_reward;
      tr.next_observation = next;
      const bool end = t + 1 == def.episode_length;
      (def.truncate ? tr.truncated : tr.terminated) = end;
      agent.Observe(tr);
      obs = next;
    }
    agent.EndEpisode();
    agent.Metrics(metrics);
    for (double m : metrics) out.metrics.push_back(std::bit_cast<uint64_t>(m));
  }
  return out;
}

// What agent.Save writes into model.safetensors.
inline std::string SavedModel(const Agent& agent, const std::string& tag) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("navlab_resume_" + tag + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  agent.Save(dir);
  std::ifstream in(dir / "model.safetensors", std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::filesystem::remove_all(dir);
  return bytes;
}

// Resuming: `make()` builds the same agent (parameters and seeds) each time.
// One plays `before` episodes of the fake world and saves its state; a
// fresh one is set to training mode (as the runner's BeginPhase does) and
// loads it; both play `after` more episodes: the same actions, action values
// and metrics, bit for bit, the same model.safetensors and the same state.
// Returns the state's size in bytes.
inline size_t CheckResume(const std::function<std::unique_ptr<Agent>()>& make, int before,
                          int after, const FakeWorld& def = {}) {
  const auto saved = make();
  Rng world(def.seed);
  PlayEpisodes(*saved, 0, before, world, def);
  StateWriter state;
  saved->SaveState(state);
  size_t bytes = 0;
  for (const auto& e : state.entries()) bytes += e.bytes.size();
  const auto resumed = make();
  resumed->SetMode(Agent::Mode::kTrain);
  resumed->LoadState(StateReader("test state", state.entries()));
  Rng world_resumed = world;
  const AgentTrace expected = PlayEpisodes(*saved, before, before + after, world, def);
  EXPECT_TRUE(PlayEpisodes(*resumed, before, before + after, world_resumed, def) == expected);
  EXPECT_TRUE(SavedModel(*resumed, "resumed") == SavedModel(*saved, "saved"));
  StateWriter a, b;
  saved->SaveState(a);
  resumed->SaveState(b);
  EXPECT_EQ(a.entries().size(), b.entries().size());
  for (size_t i = 0; i < std::min(a.entries().size(), b.entries().size()); ++i) {
    EXPECT_TRUE(a.entries()[i].bytes == b.entries()[i].bytes) << a.entries()[i].name;
  }
  return bytes;
}

// LoadState refuses the state of `saved` in `other`, an agent whose network
// has other shapes, with an error naming the state, the first tensor that
// differs (`tensor`, as its line in the message: "name [d0, d1]") and a hint,
// and leaves `other` as it was.
inline void ExpectRefusesTheStateOf(const Agent& saved, Agent& other, const std::string& tensor) {
  StateWriter state, before, after;
  saved.SaveState(state);
  other.SaveState(before);
  try {
    other.LoadState(StateReader("run/state.bin agent", state.entries()));
    ADD_FAILURE() << "accepted the state of another network";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("run/state.bin agent"), std::string::npos) << what;
    EXPECT_NE(what.find(tensor), std::string::npos) << what;
    EXPECT_NE(what.find("hint:"), std::string::npos) << what;
  }
  other.SaveState(after);
  ASSERT_EQ(before.entries().size(), after.entries().size());
  for (size_t i = 0; i < before.entries().size(); ++i) {
    EXPECT_TRUE(before.entries()[i].bytes == after.entries()[i].bytes)
        << before.entries()[i].name << " changed";
  }
}

}  // namespace navlab::test_support

#endif  // NAVLAB_TESTS_TESTING_AGENT_TESTING_H_
