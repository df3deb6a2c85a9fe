#include "random.h"

#include <gtest/gtest.h>

#include <array>
#include <map>
#include <string>
#include <vector>

#include "navlab/error.h"
#include "navlab/params.h"

namespace navlab::random {
namespace {

EnvSpec MazeSpec(int num_actions = 4) {
  EnvSpec env;
  env.name = "maze";
  env.num_actions = num_actions;
  env.max_episode_steps = 500;
  return env;
}

ParamSet Resolve(const std::map<std::string, UserValue>& user = {}) {
  const PluginDescriptor d = Describe();
  return ResolveParams(d.name, d.params, d.presets, user);
}

AgentContext Context(const EnvSpec& env, uint64_t exploration_seed,
                     uint64_t seed = 1) {
  AgentContext c;
  c.env = &env;
  c.seed = seed;
  c.exploration_seed = exploration_seed;
  return c;
}

// The actions of `steps` calls to Act in each of the episodes `lengths`
// lists (episode k has lengths[k] steps).
std::vector<std::vector<int>> Play(Agent& agent,
                                   const std::vector<int>& lengths) {
  std::vector<std::vector<int>> out;
  const StepInfo info;
  for (size_t k = 0; k < lengths.size(); ++k) {
    agent.BeginEpisode(static_cast<int>(k));
    out.emplace_back();
    for (int t = 0; t < lengths[k]; ++t) {
      out.back().push_back(agent.Act({}, info));
    }
    agent.EndEpisode();
  }
  return out;
}

TEST(RandomAgentTest, Descriptor) {
  const PluginDescriptor d = Describe();
  EXPECT_EQ(d.name, "random");
  EXPECT_EQ(d.kind, PluginKind::kAgent);
  EXPECT_TRUE(d.params.empty());
  EXPECT_TRUE(d.make_agent);
  EXPECT_FALSE(d.summary.empty());
}

TEST(RandomAgentTest, SameExplorationSeedSameActions) {
  const EnvSpec env = MazeSpec();
  const auto a = Describe().make_agent(Resolve(), Context(env, 17));
  // The agent seed is for learning; acting noise comes from exploration.
  const auto b = Describe().make_agent(Resolve(), Context(env, 17, 99));
  const auto c = Describe().make_agent(Resolve(), Context(env, 18));
  const auto actions_a = Play(*a, {200, 200, 200});
  EXPECT_EQ(actions_a, Play(*b, {200, 200, 200}));
  EXPECT_NE(actions_a, Play(*c, {200, 200, 200}));
  // Episodes differ from one another too.
  EXPECT_NE(actions_a[0], actions_a[1]);
}

TEST(RandomAgentTest, AnEpisodeDoesNotDependOnTheEarlierOnes) {
  const EnvSpec env = MazeSpec();
  RandomAgent short_first(Resolve(), Context(env, 5));
  RandomAgent long_first(Resolve(), Context(env, 5));
  const auto a = Play(short_first, {3, 100});
  const auto b = Play(long_first, {250, 100});
  EXPECT_EQ(a[1], b[1]);
}

TEST(RandomAgentTest, ActionsAreRoughlyUniform) {
  // Pearson's chi-square over 40,000 draws, for several action counts and
  // seeds. The bound is the 0.999 quantile for the degrees of freedom; the
  // draws are fixed by the seed, so this never flakes.
  const std::map<int, double> chi2_999 = {{2, 10.83}, {4, 16.27}, {5, 18.47}};
  for (const auto& [num_actions, bound] : chi2_999) {
    for (uint64_t seed : {0u, 1u, 12345u}) {
      const EnvSpec env = MazeSpec(num_actions);
      RandomAgent agent(Resolve(), Context(env, seed));
      std::vector<int> counts(static_cast<size_t>(num_actions), 0);
      const int draws = 40000;
      const std::vector<int> lengths(40, draws / 40);
      for (const auto& episode : Play(agent, lengths)) {
        for (int a : episode) {
          ASSERT_GE(a, 0);
          ASSERT_LT(a, num_actions);
          ++counts[static_cast<size_t>(a)];
        }
      }
      const double expected = static_cast<double>(draws) / num_actions;
      double chi2 = 0.0;
      for (int n : counts) {
        chi2 += (n - expected) * (n - expected) / expected;
      }
      EXPECT_LT(chi2, bound) << num_actions << " actions, seed " << seed;
    }
  }
}

TEST(RandomAgentTest, SingleActionEnvironment) {
  const EnvSpec env = MazeSpec(1);
  RandomAgent agent(Resolve(), Context(env, 3));
  const auto actions = Play(agent, {50});
  EXPECT_EQ(actions[0], std::vector<int>(50, 0));
}

TEST(RandomAgentTest, NeedsAnEnvironmentWithActions) {
  AgentContext no_env;
  EXPECT_THROW(RandomAgent(Resolve(), no_env), PluginError);
  const EnvSpec env = MazeSpec(0);
  EXPECT_THROW(RandomAgent(Resolve(), Context(env, 1)), PluginError);
}

TEST(RandomAgentTest, RejectsUnknownParameter) {
  EXPECT_THROW(Resolve({{"epsilon", {0.1, {}}}}), ConfigError);
}

}  // namespace
}  // namespace navlab::random
