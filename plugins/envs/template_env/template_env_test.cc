// Tests of template_env: what its README promises. Copy and adapt them with
// the plugin: they are how you find out that your environment does what you
// think it does.
#include "template_env.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <string>
#include <vector>

#include "navlab/error.h"
#include "navlab/params.h"

namespace navlab::template_env {
namespace {

constexpr double kPi = 3.141592653589793238462643383279502884;

// The parameters as the host would resolve them: defaults, then `user`.
ParamSet Resolve(const std::map<std::string, UserValue>& user = {}) {
  const PluginDescriptor d = Describe();
  return ResolveParams(d.name, d.params, d.presets, user);
}

UserValue Value(ParamValue v) { return UserValue{std::move(v), {}}; }

TemplateEnv Make(const std::map<std::string, UserValue>& user = {},
                 uint64_t trial_seed = 1) {
  return TemplateEnv(Resolve(user), EnvContext{trial_seed});
}

// Turns toward the goal, then walks: enough to reach it in a test.
int Toward(const StepInfo& i) {
  const double error = std::remainder(
      std::atan2(i.platform_y - i.y, i.platform_x - i.x) - i.heading,
      2.0 * kPi);
  if (std::abs(error) <= 0.1) return kForward;
  return error > 0 ? kTurnLeft : kTurnRight;
}

TEST(TemplateEnvTest, Spec) {
  const TemplateEnv env = Make();
  const EnvSpec& spec = env.spec();
  EXPECT_EQ(spec.name, "template_env");
  EXPECT_EQ(spec.name, Describe().name);
  EXPECT_EQ(spec.num_actions, 4);
  EXPECT_EQ(spec.action_names,
            (std::vector<std::string>{"stay", "right", "left", "forward"}));
  EXPECT_EQ(spec.max_episode_steps, 200);
  EXPECT_EQ(spec.x_max, 10.0);
  ASSERT_EQ(spec.observation.size(), 2);
  const auto& d0 = spec.observation.elements[0];
  const auto& c0 = spec.observation.elements[1];
  EXPECT_EQ(d0.name, "d0");
  EXPECT_EQ(d0.kind, ObservationElement::Kind::kContinuous);
  EXPECT_DOUBLE_EQ(d0.high, 10.0 * std::sqrt(2.0));
  EXPECT_EQ(c0.name, "c0");
  EXPECT_EQ(c0.kind, ObservationElement::Kind::kCategorical);
  EXPECT_EQ(c0.num_categories, 4);
  EXPECT_DOUBLE_EQ(spec.params.GetFloat("turn_angle"), 0.2);
}

TEST(TemplateEnvTest, ResetIsDeterministicPerSeedAndOffTheGoal) {
  TemplateEnv a = Make();
  TemplateEnv b = Make();
  StepResult ra, rb;
  a.Reset(42, ra);
  b.Reset(42, rb);
  EXPECT_EQ(ra.observation, rb.observation);
  EXPECT_EQ(ra.info.x, rb.info.x);
  EXPECT_EQ(ra.info.heading, rb.info.heading);
  // The start does not depend on what happened before.
  a.Step(kForward, ra);
  a.Reset(42, ra);
  EXPECT_EQ(ra.info.x, rb.info.x);
  EXPECT_EQ(ra.info.y, rb.info.y);
  // Other seeds, other starts; never on the goal, inside the margin.
  std::vector<double> xs;
  for (uint64_t seed = 0; seed < 200; ++seed) {
    a.Reset(seed, ra);
    EXPECT_FALSE(ra.info.on_platform);
    EXPECT_GE(ra.info.x, 0.5);
    EXPECT_LE(ra.info.x, 9.5);
    EXPECT_GE(ra.info.y, 0.5);
    EXPECT_LE(ra.info.y, 9.5);
    EXPECT_GT(ra.info.heading, -kPi);
    EXPECT_LE(ra.info.heading, kPi);
    EXPECT_EQ(ra.reward, 0.0);
    EXPECT_FALSE(ra.done());
    xs.push_back(ra.info.x);
  }
  EXPECT_NE(xs[0], xs[1]);
}

TEST(TemplateEnvTest, TurnsAndMoves) {
  TemplateEnv env = Make();
  StepResult r;
  env.Reset(3, r);
  const StepInfo start = r.info;
  env.Step(kTurnLeft, r);
  EXPECT_NEAR(std::remainder(r.info.heading - start.heading, 2 * kPi), 0.2,
              1e-12);
  EXPECT_EQ(r.info.x, start.x);
  env.Step(kTurnRight, r);
  env.Step(kTurnRight, r);
  EXPECT_NEAR(std::remainder(r.info.heading - start.heading, 2 * kPi), -0.2,
              1e-12);
  const StepInfo before = r.info;
  env.Step(kStay, r);
  EXPECT_EQ(r.info.x, before.x);
  EXPECT_EQ(r.info.heading, before.heading);
  EXPECT_DOUBLE_EQ(r.reward, -0.01);
  // Find a heading with room ahead, then step.
  while (r.observation[0] < 1.5) env.Step(kTurnLeft, r);
  const StepInfo p = r.info;
  env.Step(kForward, r);
  EXPECT_NEAR(r.info.x, p.x + std::cos(p.heading), 1e-12);
  EXPECT_NEAR(r.info.y, p.y + std::sin(p.heading), 1e-12);
  EXPECT_FALSE(r.info.collided);
}

TEST(TemplateEnvTest, TheSightLineEndsOnTheWallItNames) {
  // Independent of how DistanceAhead computes it: follow the line for d0
  // and check that the point is on the wall c0 names.
  TemplateEnv env = Make();
  StepResult r;
  int seen[4] = {0, 0, 0, 0};
  for (uint64_t seed = 0; seed < 100; ++seed) {
    env.Reset(seed, r);
    const double d = r.observation[0];
    const int wall = static_cast<int>(r.observation[1]);
    ASSERT_GE(wall, 0);
    ASSERT_LT(wall, 4);
    ++seen[wall];
    const double hx = r.info.x + d * std::cos(r.info.heading);
    const double hy = r.info.y + d * std::sin(r.info.heading);
    const double expected[4][2] = {
        {10.0, hy}, {hx, 10.0}, {0.0, hy}, {hx, 0.0}};
    EXPECT_NEAR(hx, expected[wall][0], 1e-4) << seed;
    EXPECT_NEAR(hy, expected[wall][1], 1e-4) << seed;
    EXPECT_GE(hx, -1e-4);
    EXPECT_LE(hx, 10.0 + 1e-4);
    EXPECT_GE(hy, -1e-4);
    EXPECT_LE(hy, 10.0 + 1e-4);
  }
  for (int n : seen) EXPECT_GT(n, 0);  // every wall is seen from somewhere
}

TEST(TemplateEnvTest, WallsRefuseMoves) {
  TemplateEnv env = Make();
  StepResult r;
  env.Reset(5, r);
  int steps = 0;
  while (!r.info.collided && !r.done()) {
    env.Step(kForward, r);
    ++steps;
  }
  ASSERT_FALSE(r.terminated) << "seed 5 walks onto the goal: pick another";
  ASSERT_TRUE(r.info.collided);
  // The refused move left the agent where it was, short of the wall.
  EXPECT_LT(r.observation[0], 1.0);
  const StepInfo at_wall = r.info;
  env.Step(kForward, r);
  EXPECT_TRUE(r.info.collided);
  EXPECT_EQ(r.info.x, at_wall.x);
  EXPECT_EQ(r.info.y, at_wall.y);
  EXPECT_LT(steps, 20);
}

TEST(TemplateEnvTest, ReachingTheGoalTerminates) {
  TemplateEnv env = Make();
  for (uint64_t seed = 0; seed < 20; ++seed) {
    StepResult r;
    env.Reset(seed, r);
    while (!r.done()) env.Step(Toward(r.info), r);
    EXPECT_TRUE(r.terminated) << seed;
    EXPECT_FALSE(r.truncated) << seed;
    EXPECT_TRUE(r.info.on_platform);
    EXPECT_DOUBLE_EQ(r.reward, 1.0);
    EXPECT_LT(std::hypot(r.info.x - 7.5, r.info.y - 7.5), 1.0);
    // The episode is over: Step without Reset is a caller bug.
    EXPECT_THROW(env.Step(kStay, r), PluginError);
  }
}

TEST(TemplateEnvTest, TheTimeLimitTruncates) {
  TemplateEnv env = Make({{"max_steps", Value(int64_t{5})}});
  StepResult r;
  env.Reset(0, r);
  for (int t = 1; t <= 5; ++t) {
    ASSERT_FALSE(r.done());
    env.Step(kStay, r);
    EXPECT_DOUBLE_EQ(r.reward, -0.01);
  }
  EXPECT_TRUE(r.truncated);
  EXPECT_FALSE(r.terminated);  // a time-out is not the end of the task
  EXPECT_THROW(env.Step(kStay, r), PluginError);
  env.Reset(0, r);  // a Reset starts over
  EXPECT_NO_THROW(env.Step(kStay, r));
}

TEST(TemplateEnvTest, RandomGoalIsPerTrial) {
  const std::map<std::string, UserValue> user = {{"random_goal", Value(true)}};
  TemplateEnv a = Make(user, 1);
  TemplateEnv b = Make(user, 1);
  TemplateEnv c = Make(user, 2);
  StepResult ra, rb, rc;
  a.Reset(0, ra);
  b.Reset(9, rb);
  c.Reset(0, rc);
  // Same trial seed, same goal, whatever the episode; another trial moves it.
  EXPECT_EQ(ra.info.platform_x, rb.info.platform_x);
  EXPECT_NE(ra.info.platform_x, rc.info.platform_x);
  EXPECT_NE(ra.info.platform_x, 7.5);
  for (const StepResult* r : {&ra, &rc}) {
    EXPECT_GE(r->info.platform_x, 1.0);
    EXPECT_LE(r->info.platform_x, 9.0);
    EXPECT_GE(r->info.platform_y, 1.0);
    EXPECT_LE(r->info.platform_y, 9.0);
  }
}

TEST(TemplateEnvTest, RejectsBadParameters) {
  // Out of the declared range, the wrong type, or an unknown name: refused
  // before the factory runs.
  EXPECT_THROW(Resolve({{"size", Value(1.0)}}), ConfigError);
  EXPECT_THROW(Resolve({{"max_steps", Value(int64_t{0})}}), ConfigError);
  EXPECT_THROW(Resolve({{"max_steps", Value(2.5)}}), ConfigError);
  EXPECT_THROW(Resolve({{"turn_angle", Value(std::string("fast"))}}),
               ConfigError);
  EXPECT_THROW(Resolve({{"goal_size", Value(1.0)}}), ConfigError);
  // In range, but wrong together: refused by the constructor.
  const PluginDescriptor d = Describe();
  auto make = [&](const std::map<std::string, UserValue>& user) {
    return d.make_env(Resolve(user), EnvContext{1});
  };
  EXPECT_THROW(make({{"goal_x", Value(9.5)}}), ConfigError);
  EXPECT_THROW(make({{"goal_y", Value(0.5)}}), ConfigError);
  EXPECT_THROW(make({{"goal_radius", Value(3.0)}}), ConfigError);
  EXPECT_NO_THROW(make({{"goal_x", Value(9.0)}}));
  // Out of the field is fine when the goal is drawn anyway.
  EXPECT_NO_THROW(
      make({{"goal_x", Value(20.0)}, {"random_goal", Value(true)}}));
}

}  // namespace
}  // namespace navlab::template_env
