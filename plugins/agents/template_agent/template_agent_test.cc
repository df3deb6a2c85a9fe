// Tests of template_agent: what its README promises. Copy and adapt them
// with the plugin.
#include "template_agent.h"

#include <gtest/gtest.h>

#include <map>
#include <string>
#include <vector>

#include "navlab/error.h"
#include "navlab/params.h"

namespace navlab::template_agent {
namespace {

// The parameters as the host would resolve them: defaults, then `user`.
ParamSet Resolve(const std::map<std::string, UserValue>& user = {}) {
  const PluginDescriptor d = Describe();
  return ResolveParams(d.name, d.params, d.presets, user);
}

ParamSet Forward(double p) {
  return Resolve({{"forward_probability", UserValue{p, {}}}});
}

EnvSpec MazeSpec(int num_actions = 4) {
  EnvSpec env;
  env.num_actions = num_actions;
  return env;
}

AgentContext Context(const EnvSpec& env, uint64_t exploration_seed = 7) {
  AgentContext c;
  c.env = &env;
  c.exploration_seed = exploration_seed;
  return c;
}

// One episode of `steps` Act calls, each followed by an Observe with reward
// `reward`; returns how often each action was chosen.
std::vector<int> Episode(Agent& agent, int steps, double reward = 0.0,
                         int num_actions = 4) {
  std::vector<int> counts(static_cast<size_t>(num_actions), 0);
  const StepInfo info;
  agent.BeginEpisode(0);
  for (int t = 0; t < steps; ++t) {
    const int a = agent.Act({}, info);
    EXPECT_GE(a, 0);
    EXPECT_LT(a, num_actions);
    ++counts[static_cast<size_t>(a)];
    Transition transition;
    transition.action = a;
    transition.reward = reward;
    agent.Observe(transition);
  }
  agent.EndEpisode();
  return counts;
}

std::vector<double> Metrics(const Agent& agent) {
  std::vector<double> out(agent.MetricNames().size(), -1.0);
  agent.Metrics(out);
  return out;
}

TEST(TemplateAgentTest, Descriptor) {
  const PluginDescriptor d = Describe();
  EXPECT_EQ(d.name, "template_agent");
  EXPECT_EQ(d.kind, PluginKind::kAgent);
  ASSERT_EQ(d.params.size(), 2u);
  EXPECT_EQ(d.params[0].name, "forward_probability");
  EXPECT_EQ(d.params[1].name, "forward_action");
}

TEST(TemplateAgentTest, ForwardProbabilityOneAlwaysWalks) {
  const EnvSpec env = MazeSpec();
  TemplateAgent agent(Forward(1.0), Context(env));
  EXPECT_EQ(Episode(agent, 100), (std::vector<int>{0, 0, 0, 100}));
  EXPECT_EQ(Metrics(agent)[0], 1.0);
}

TEST(TemplateAgentTest, ForwardProbabilityZeroNeverWalks) {
  const EnvSpec env = MazeSpec();
  TemplateAgent agent(Forward(0.0), Context(env));
  const std::vector<int> counts = Episode(agent, 30000);
  EXPECT_EQ(counts[3], 0);
  // The other three share the steps equally (10,000 each, +-3%).
  for (int a = 0; a < 3; ++a) {
    EXPECT_NEAR(counts[static_cast<size_t>(a)], 10000, 300) << a;
  }
  EXPECT_EQ(Metrics(agent)[0], 0.0);
}

TEST(TemplateAgentTest, ForwardFractionFollowsTheProbability) {
  const EnvSpec env = MazeSpec();
  TemplateAgent agent(Forward(0.7), Context(env));
  const std::vector<int> counts = Episode(agent, 20000);
  EXPECT_NEAR(counts[3] / 20000.0, 0.7, 0.015);
  // The metric is the same fraction.
  EXPECT_DOUBLE_EQ(Metrics(agent)[0], counts[3] / 20000.0);
}

TEST(TemplateAgentTest, ForwardActionIsAParameter) {
  const EnvSpec env = MazeSpec(3);
  TemplateAgent agent(Resolve({{"forward_probability", UserValue{1.0, {}}},
                               {"forward_action", UserValue{int64_t{0}, {}}}}),
                      Context(env));
  EXPECT_EQ(Episode(agent, 50, 0.0, 3), (std::vector<int>{50, 0, 0}));
}

TEST(TemplateAgentTest, MetricsAreNamedAndReset) {
  const EnvSpec env = MazeSpec();
  TemplateAgent agent(Resolve(), Context(env));
  EXPECT_EQ(agent.MetricNames(),
            (std::vector<std::string>{"forward_fraction", "mean_reward"}));
  Episode(agent, 10, -0.5);
  EXPECT_DOUBLE_EQ(Metrics(agent)[1], -0.5);
  // A new episode starts from zero.
  Episode(agent, 4, 2.0);
  EXPECT_DOUBLE_EQ(Metrics(agent)[1], 2.0);
  agent.BeginEpisode(2);
  EXPECT_EQ(Metrics(agent), (std::vector<double>{0.0, 0.0}));
}

TEST(TemplateAgentTest, SameExplorationSeedSameWalk) {
  const EnvSpec env = MazeSpec();
  auto actions = [&](uint64_t seed) {
    TemplateAgent agent(Resolve(), Context(env, seed));
    std::vector<int> out;
    const StepInfo info;
    agent.BeginEpisode(0);
    for (int t = 0; t < 100; ++t) out.push_back(agent.Act({}, info));
    return out;
  };
  EXPECT_EQ(actions(3), actions(3));
  EXPECT_NE(actions(3), actions(4));
}

TEST(TemplateAgentTest, RejectsBadParameters) {
  EXPECT_THROW(Forward(1.5), ConfigError);
  EXPECT_THROW(Forward(-0.1), ConfigError);
  EXPECT_THROW(Resolve({{"forward_action", UserValue{int64_t{-1}, {}}}}),
               ConfigError);
  EXPECT_THROW(Resolve({{"forward_action", UserValue{1.5, {}}}}), ConfigError);
  EXPECT_THROW(Resolve({{"forward_prob", UserValue{0.5, {}}}}), ConfigError);
  // forward_action 3 does not exist with three actions: the factory says so.
  const EnvSpec three = MazeSpec(3);
  EXPECT_THROW(Describe().make_agent(Resolve(), Context(three)), ConfigError);
}

}  // namespace
}  // namespace navlab::template_agent
