// The tests every DQN agent plugin built on navlab/rl/dqn.h shares: the
// acting rule (the Q-values acted on are those of a training-style pass over
// the window the replay builds), frozen mode, per-phase Reconfigure, the
// README's parameter table. A plugin's test file defines, in its own
// namespace, `EnvSpec Spec()`, `std::map<std::string, UserValue>
// SmallAgent()`, `MakeAgent(env, user)` and `Describe()`, includes this
// header, and expands
//
//   NAVLAB_DQN_AGENT_TESTS(Dtqn, "dtqn", 1e-5)
//
// with the test-name prefix, the plugin name and the tolerance of its
// acting pass against the full pass (float rounding of a shorter product).
#ifndef NAVLAB_TESTS_TESTING_DQN_AGENT_TESTS_H_
#define NAVLAB_TESTS_TESTING_DQN_AGENT_TESTS_H_

#include <gtest/gtest.h>

#include <map>
#include <string>
#include <utility>

#include "navlab/rl/dqn.h"
#include "testing/agent_testing.h"
#include "testing/readme_check.h"

#define NAVLAB_DQN_AGENT_TESTS(Prefix, plugin, tolerance)                     \
  class Prefix##ActingTest                                                    \
      : public ::testing::TestWithParam<std::pair<std::string, bool>> {};     \
                                                                              \
  TEST_P(Prefix##ActingTest, ActsOnTheQValuesOfATrainingWindow) {             \
    const EnvSpec env = Spec();                                               \
    std::map<std::string, UserValue> user = SmallAgent();                     \
    user["replay"] = {GetParam().first, {}};                                  \
    user["clear_context_on_reset"] = {GetParam().second, {}};                 \
    user["dropout_acting"] = {false, {}};                                     \
    user["epsilon_start"] = {0.2, {}};                                        \
    user["epsilon_end"] = {0.2, {}};                                          \
    auto agent = MakeAgent(env, user);                                        \
    auto& dqn = dynamic_cast<rl::DqnAgent&>(*agent);                          \
    const test_support::ActingVsTraining r =                                  \
        test_support::CompareActingWithTraining(dqn, 300, 13, tolerance);     \
    EXPECT_GT(dqn.updates(), 50);                                             \
    EXPECT_GT(r.compared, 150);                                               \
    EXPECT_EQ(r.differing, 0) << "worst " << r.worst;                         \
    EXPECT_LT(r.worst_whole_window, tolerance);                               \
  }                                                                           \
                                                                              \
  INSTANTIATE_TEST_SUITE_P(                                                   \
      Rules, Prefix##ActingTest,                                              \
      ::testing::Values(std::pair<std::string, bool>{"flat", false},          \
                        std::pair<std::string, bool>{"flat", true},           \
                        std::pair<std::string, bool>{"episodic", true}),      \
      [](const auto& test) {                                                  \
        return test.param.first + (test.param.second ? "_cleared" : "_kept"); \
      });                                                                     \
                                                                              \
  TEST(Prefix##ActingRule, EpisodicReplayWithAKeptContextIsRefused) {         \
    std::map<std::string, UserValue> user = SmallAgent();                     \
    user["replay"] = {std::string("episodic"), {"x.toml", 2, 1}};             \
    user["clear_context_on_reset"] = {false, {}};                             \
    try {                                                                     \
      MakeAgent(Spec(), user);                                                \
      FAIL() << "accepted";                                                   \
    } catch (const ConfigError& e) {                                          \
      EXPECT_NE(std::string(e.what()).find(plugin ".replay"),                 \
                std::string::npos)                                            \
          << e.what();                                                        \
      EXPECT_NE(std::string(e.what()).find("x.toml:2:1"), std::string::npos)  \
          << e.what();                                                        \
    }                                                                         \
  }                                                                           \
                                                                              \
  /* frozen mode acts as training does, dropout included, and changes */      \
  /* nothing */                                                               \
  TEST(Prefix##ActingRule, FrozenModeActsAsTrainingAndChangesNothing) {       \
    const EnvSpec env = Spec();                                               \
    std::map<std::string, UserValue> user = SmallAgent();                     \
    user["dropout_acting"] = {true, {}};                                      \
    user["epsilon_start"] = {0.3, {}};                                        \
    user["epsilon_end"] = {0.3, {}};                                          \
    user["train_every"] = {int64_t{25}, {}};                                  \
    auto a = MakeAgent(env, user), b = MakeAgent(env, user);                  \
    EXPECT_GT(test_support::CheckFrozenMode(dynamic_cast<rl::DqnAgent&>(*a),  \
                                            dynamic_cast<rl::DqnAgent&>(*b),  \
                                            100, 60),                         \
              0);                                                             \
  }                                                                           \
                                                                              \
  TEST(Prefix##ActingRule,                                                    \
       ReconfigureTakesPerPhaseValuesAndKeepsWhatWasLearned) {                \
    const EnvSpec env = Spec();                                               \
    auto agent = MakeAgent(env);                                              \
    const PluginDescriptor d = Describe();                                    \
    std::map<std::string, UserValue> zero_lr = SmallAgent(),                  \
                                     other = SmallAgent();                    \
    zero_lr["lr"] = {0.0, {}};                                                \
    zero_lr["train_every"] = {int64_t{3}, {}};                                \
    zero_lr["epsilon_start"] = {0.5, {}};                                     \
    other["batch_size"] = {int64_t{5}, {}};                                   \
    test_support::CheckReconfigure(                                           \
        dynamic_cast<rl::DqnAgent&>(*agent),                                  \
        ResolveParams(d.name, d.params, d.presets, zero_lr),                  \
        ResolveParams(d.name, d.params, d.presets, other), 100);              \
  }                                                                           \
                                                                              \
  /* the README's parameter table and presets are what `navlab describe` */   \
  /* prints, row for row */                                                   \
  TEST(Prefix##ParamsTest, ReadmeListsEveryParameterAndPreset) {              \
    test_support::ExpectReadmeDescribes(NAVLAB_PLUGIN_README, Describe());    \
  }

#endif  // NAVLAB_TESTS_TESTING_DQN_AGENT_TESTS_H_
