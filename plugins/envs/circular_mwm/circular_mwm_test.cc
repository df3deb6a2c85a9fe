#include "circular_mwm.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include "testing/maze_testing.h"
#include "testing/readme_check.h"

namespace navlab::circular_mwm {
namespace {

using maze::kPi;
using maze::kTwoPi;
using maze::Pose;

constexpr double kTol = 1e-9;

ParamSet MakeParams(const std::map<std::string, ParamValue>& values = {}) {
  return test_support::Resolve("circular_mwm", Params(), {}, values);
}

CircularMwm MakeEnv(const std::map<std::string, ParamValue>& values = {},
                    uint64_t seed = 7) {
  return CircularMwm(MakeParams(values), EnvContext{seed});
}

using test_support::Look;
using test_support::ObserveAt;

// The colour by the definition (polar angle in [0, 2pi) within the arc),
// written with atan2, as a reference for the cross-product version.
int ReferenceColor(double x, double y, double start, double fraction) {
  double angle = std::atan2(y, x);
  if (angle < 0) angle += kTwoPi;
  double rel = angle - start;
  if (rel < 0) rel += kTwoPi;
  return rel < kTwoPi * fraction ? 1 : 0;
}

TEST(CircularMwmTest, Spec) {
  const CircularMwm env = MakeEnv();
  const EnvSpec& spec = env.spec();
  EXPECT_EQ(spec.name, "circular_mwm");
  EXPECT_EQ(spec.num_actions, 4);
  EXPECT_EQ(spec.action_names,
            (std::vector<std::string>{"stay", "right", "left", "forward"}));
  EXPECT_EQ(spec.max_episode_steps, 500);
  EXPECT_DOUBLE_EQ(spec.x_min, -10.0);
  EXPECT_DOUBLE_EQ(spec.y_max, 10.0);
  ASSERT_EQ(spec.observation.size(), 24);
  for (int i = 0; i < 12; ++i) {
    const auto& d = spec.observation.elements[2 * i];
    const auto& c = spec.observation.elements[2 * i + 1];
    EXPECT_EQ(d.name, std::string("d").append(std::to_string(i)));
    EXPECT_EQ(d.kind, ObservationElement::Kind::kContinuous);
    EXPECT_DOUBLE_EQ(d.low, 0.0);
    EXPECT_DOUBLE_EQ(d.high, 20.0);
    EXPECT_EQ(c.name, std::string("c").append(std::to_string(i)));
    EXPECT_EQ(c.kind, ObservationElement::Kind::kCategorical);
    EXPECT_EQ(c.num_categories, 2);
  }
  EXPECT_DOUBLE_EQ(spec.params.GetFloat("radius"), 10.0);
  EXPECT_EQ(spec.params.GetString("dynamics"), "paper-code");
}

TEST(CircularMwmTest, EveryParameterIsDocumented) {
  std::set<std::string> names;
  for (const ParamSpec& spec : Params()) {
    EXPECT_FALSE(spec.doc.empty()) << spec.name;
    EXPECT_TRUE(names.insert(spec.name).second) << "duplicate " << spec.name;
  }
  EXPECT_TRUE(names.count("platform_position"));
  EXPECT_TRUE(names.count("landmark_fraction"));
}

TEST(CircularMwmTest, FromTheCentreEveryDistanceIsTheRadius) {
  const CircularMwm env = MakeEnv();
  for (double heading : {0.0, 0.3, -1.7, 3.0}) {
    const std::vector<float> obs = ObserveAt(env, {0, 0, heading});
    for (int i = 0; i < 12; ++i) EXPECT_NEAR(obs[2 * i], 10.0, 1e-5);
  }
}

TEST(CircularMwmTest, OnAxisFacingTheWall) {
  const CircularMwm env = MakeEnv({{"num_sight_lines", int64_t{1}}});
  for (double x : {0.0, 3.0, -7.5, 9.9}) {
    EXPECT_NEAR(Look(env, {x, 0, 0}).first, 10.0 - x, 1e-5) << x;
    EXPECT_NEAR(Look(env, {x, 0, kPi}).first, 10.0 + x, 1e-5) << x;
  }
  // From (0, 5) along +x: sqrt(100 - 25).
  EXPECT_NEAR(Look(env, {0, 5, 0}).first, std::sqrt(75.0), 1e-5);
}

TEST(CircularMwmTest, ObliqueSightLines) {
  // Three lines over a quarter turn: offsets -pi/4, 0, +pi/4.
  const CircularMwm env =
      MakeEnv({{"num_sight_lines", int64_t{3}}, {"field_of_view", kPi / 2}});
  // At (6, 0) facing up: the rays at pi/4 and 3pi/4 have p.u = +-3 sqrt(2),
  // so t = -+3 sqrt(2) + sqrt(18 + 64); straight up t = sqrt(100 - 36) = 8.
  const std::vector<float> obs = ObserveAt(env, {6, 0, kPi / 2});
  EXPECT_NEAR(obs[0], std::sqrt(82.0) - 3 * std::sqrt(2.0), 1e-5);
  EXPECT_NEAR(obs[2], 8.0, 1e-5);
  EXPECT_NEAR(obs[4], std::sqrt(82.0) + 3 * std::sqrt(2.0), 1e-5);
}

TEST(CircularMwmTest, SightLineOffsetsFollowThePaper) {
  // Line i points at heading + (i/11 - 1/2): from the centre, the line that
  // points at angle pi/8 (inside the landmark) is the one with heading
  // pi/8 - (i/11 - 1/2).
  const CircularMwm env = MakeEnv();
  for (int i = 0; i < 12; ++i) {
    const double offset = static_cast<double>(i) / 11.0 - 0.5;
    // Looking from (-5, 0) with line i aimed at +x: that line hits (10, 0).
    const std::vector<float> obs = ObserveAt(env, {-5, 0, -offset});
    EXPECT_NEAR(obs[2 * i], 15.0, 1e-5) << i;
  }
}

TEST(CircularMwmTest, LandmarkColour) {
  const CircularMwm env = MakeEnv({{"num_sight_lines", int64_t{1}}});
  EXPECT_EQ(Look(env, {0, 0, kPi / 8}).second, 1);
  EXPECT_EQ(Look(env, {0, 0, kPi}).second, 0);
  EXPECT_EQ(Look(env, {0, 0, 0.01}).second, 1);
  EXPECT_EQ(Look(env, {0, 0, -0.01}).second, 0);
  EXPECT_EQ(Look(env, {0, 0, kPi / 4 - 0.01}).second, 1);
  EXPECT_EQ(Look(env, {0, 0, kPi / 4 + 0.01}).second, 0);
  // Off centre: from (5, 0) straight up hits (5, sqrt(75)) at 60 degrees.
  EXPECT_EQ(Look(env, {5, 0, kPi / 2}).second, 0);
  EXPECT_EQ(Look(env, {5, 0, 0.3}).second, 1);
}

TEST(CircularMwmTest, LandmarkWrapsAroundZero) {
  // Arc [2pi - 0.2, 2pi - 0.2 + pi/4): from -0.2 to about 0.585 rad.
  const CircularMwm env = MakeEnv(
      {{"num_sight_lines", int64_t{1}}, {"landmark_start", kTwoPi - 0.2}});
  EXPECT_EQ(Look(env, {0, 0, 0.0}).second, 1);
  EXPECT_EQ(Look(env, {0, 0, -0.1}).second, 1);
  EXPECT_EQ(Look(env, {0, 0, 0.5}).second, 1);
  EXPECT_EQ(Look(env, {0, 0, -0.3}).second, 0);
  EXPECT_EQ(Look(env, {0, 0, 0.7}).second, 0);
}

TEST(CircularMwmTest, LargeLandmarkArc) {
  // Three quarters of the wall: [0, 3pi/2).
  const CircularMwm env =
      MakeEnv({{"num_sight_lines", int64_t{1}}, {"landmark_fraction", 0.75}});
  EXPECT_EQ(Look(env, {0, 0, kPi}).second, 1);
  EXPECT_EQ(Look(env, {0, 0, kPi / 2}).second, 1);
  EXPECT_EQ(Look(env, {0, 0, -kPi / 4}).second, 0);
  EXPECT_EQ(Look(env, {0, 0, -kPi / 2 + 0.01}).second, 0);
  EXPECT_EQ(Look(env, {0, 0, -kPi / 2 - 0.01}).second, 1);
}

TEST(CircularMwmTest, ColoursMatchTheAtan2Definition) {
  for (double start : {0.0, 1.0, kTwoPi - 0.2}) {
    for (double fraction : {0.125, 0.5, 0.8}) {
      const CircleArena arena(10.0, start, fraction, 1, 0);
      Rng rng(42);
      for (int k = 0; k < 20000; ++k) {
        const double a = rng.Uniform(0, kTwoPi);
        const double x = 10 * std::cos(a), y = 10 * std::sin(a);
        ASSERT_EQ(arena.ColorAt(x, y), ReferenceColor(x, y, start, fraction))
            << "start " << start << " fraction " << fraction << " at " << a;
      }
    }
  }
}

TEST(CircularMwmTest, ForwardIntoTheWallIsRejected) {
  CircularMwm env = MakeEnv({{"platform_position", std::vector<double>{0, 0}}});
  StepResult out;
  env.Reset(1, out);
  env.SetPose({9.5, 0, 0});
  const std::vector<float> before = ObserveAt(env, env.pose());
  env.Step(maze::kForward, out);
  EXPECT_DOUBLE_EQ(out.reward, -0.3);
  EXPECT_FALSE(out.done());
  EXPECT_TRUE(out.info.collided);
  EXPECT_DOUBLE_EQ(env.pose().x, 9.5);
  EXPECT_DOUBLE_EQ(env.pose().y, 0.0);
  EXPECT_EQ(out.observation, before);
  // Landing exactly on the wall is not strictly inside: rejected too.
  env.SetPose({9, 0, 0});
  env.Step(maze::kForward, out);
  EXPECT_TRUE(out.info.collided);
  EXPECT_DOUBLE_EQ(env.pose().x, 9.0);
  // A normal step clears the flag.
  env.SetPose({0, 0, 0});
  env.Step(maze::kForward, out);
  EXPECT_FALSE(out.info.collided);
  EXPECT_DOUBLE_EQ(out.reward, -0.0003);
}

TEST(CircularMwmTest, StopBehaviourStopsShortOfTheWall) {
  for (const char* dynamics : {"paper-code", "standard"}) {
    CircularMwm env =
        MakeEnv({{"wall_behavior", std::string("stop")},
                 {"dynamics", std::string(dynamics)},
                 {"platform_position", std::vector<double>{-3, 0}}});
    StepResult out;
    env.Reset(1, out);
    env.SetPose({9.5, 0, 0});
    const std::vector<float> before = ObserveAt(env, env.pose());
    env.Step(maze::kForward, out);
    EXPECT_DOUBLE_EQ(out.reward, -0.3) << dynamics;
    EXPECT_TRUE(out.info.collided);
    EXPECT_NEAR(env.pose().x, 9.99, kTol) << dynamics;
    EXPECT_NEAR(out.info.x, 9.99, kTol);
    if (std::string(dynamics) == "paper-code") {
      EXPECT_EQ(out.observation, before);  // as the published code
    } else {
      EXPECT_EQ(out.observation, ObserveAt(env, env.pose()));
    }
    // Pushing again: already within the margin, no further move.
    env.Step(maze::kForward, out);
    EXPECT_TRUE(out.info.collided);
    EXPECT_NEAR(env.pose().x, 9.99, kTol);
  }
}

TEST(CircularMwmTest, PlatformIsStrictlyInside) {
  CircularMwm env = MakeEnv({{"platform_position", std::vector<double>{3, 0}}});
  StepResult out;
  env.Reset(1, out);
  // Ends exactly on the rim (distance 0.75): not on the platform.
  env.SetPose({1.25, 0, 0});
  env.Step(maze::kForward, out);
  EXPECT_DOUBLE_EQ(env.pose().x, 2.25);
  EXPECT_FALSE(out.done());
  EXPECT_FALSE(out.info.on_platform);
  EXPECT_DOUBLE_EQ(out.reward, -0.0003);
  // Just inside.
  env.SetPose({1.26, 0, 0});
  env.Step(maze::kForward, out);
  EXPECT_TRUE(out.terminated);
  EXPECT_FALSE(out.truncated);
  EXPECT_TRUE(out.info.on_platform);
  EXPECT_DOUBLE_EQ(out.reward, 1.0);
  EXPECT_DOUBLE_EQ(out.info.platform_x, 3.0);
  EXPECT_DOUBLE_EQ(out.info.platform_radius, 0.75);
  EXPECT_TRUE(out.info.platform_present);
  EXPECT_THROW(env.Step(maze::kStay, out), Error);  // ended: Reset first
}

TEST(CircularMwmTest, SuccessObservationPaperCodeIsFromBeforeTheMove) {
  const std::map<std::string, ParamValue> fixed = {
      {"platform_position", std::vector<double>{3, 0}}};
  CircularMwm env = MakeEnv(fixed);
  StepResult out;
  env.Reset(1, out);
  env.SetPose({1.5, 0, 0.4});
  const std::vector<float> before = ObserveAt(env, env.pose());
  const std::vector<float> after =
      ObserveAt(env, {1.5 + std::cos(0.4), std::sin(0.4), 0.4});
  ASSERT_NE(before, after);
  env.Step(maze::kForward, out);
  EXPECT_TRUE(out.terminated);
  EXPECT_EQ(out.observation, before);

  auto standard = fixed;
  standard["dynamics"] = std::string("standard");
  CircularMwm env2 = MakeEnv(standard);
  env2.Reset(1, out);
  env2.SetPose({1.5, 0, 0.4});
  env2.Step(maze::kForward, out);
  EXPECT_TRUE(out.terminated);
  EXPECT_DOUBLE_EQ(out.reward, 1.0);
  EXPECT_EQ(out.observation, after);
}

TEST(CircularMwmTest, OrdinaryStepsReturnTheObservationAfterTheAction) {
  for (const char* dynamics : {"paper-code", "standard"}) {
    CircularMwm env = MakeEnv({{"dynamics", std::string(dynamics)}});
    StepResult out;
    env.Reset(3, out);
    for (int action : {2, 2, 3, 1, 3, 0}) {
      env.Step(action, out);
      ASSERT_FALSE(out.done());
      EXPECT_EQ(out.observation, ObserveAt(env, env.pose())) << dynamics;
    }
  }
}

TEST(CircularMwmTest, TimeLimitPaperCode) {
  CircularMwm env = MakeEnv();
  StepResult out;
  env.Reset(5, out);
  const Pose start = env.pose();
  // Turning never reaches the platform: 499 real actions...
  for (int k = 1; k < 500; ++k) {
    env.Step(maze::kTurnLeft, out);
    ASSERT_FALSE(out.done()) << k;
    EXPECT_DOUBLE_EQ(out.reward, -0.0003);
  }
  const Pose last = env.pose();
  EXPECT_NEAR(std::remainder(last.heading - start.heading - 499 * 0.2, kTwoPi),
              0.0, 1e-9);
  const std::vector<float> before = ObserveAt(env, last);
  // ...and the 500th call applies nothing and ends the episode, terminal.
  env.Step(maze::kTurnLeft, out);
  EXPECT_TRUE(out.terminated);
  EXPECT_FALSE(out.truncated);
  EXPECT_DOUBLE_EQ(out.reward, 0.0);
  EXPECT_DOUBLE_EQ(env.pose().heading, last.heading);
  EXPECT_EQ(out.observation, before);
  EXPECT_EQ(env.steps(), 500);
}

TEST(CircularMwmTest, TimeLimitStandard) {
  CircularMwm env = MakeEnv({{"dynamics", std::string("standard")}});
  StepResult out;
  env.Reset(5, out);
  const Pose start = env.pose();
  for (int k = 1; k < 500; ++k) {
    env.Step(maze::kTurnLeft, out);
    ASSERT_FALSE(out.done()) << k;
  }
  env.Step(maze::kTurnLeft, out);
  EXPECT_TRUE(out.truncated);
  EXPECT_FALSE(out.terminated);
  EXPECT_DOUBLE_EQ(out.reward, -0.0003);
  EXPECT_NEAR(
      std::remainder(env.pose().heading - start.heading - 500 * 0.2, kTwoPi),
      0.0, 1e-9);
}

TEST(CircularMwmTest, HeadingStaysWrapped) {
  CircularMwm env = MakeEnv({{"max_steps", int64_t{100000}}});
  StepResult out;
  env.Reset(2, out);
  for (int k = 0; k < 3000; ++k) {
    env.Step(k < 1500 ? maze::kTurnLeft : maze::kTurnRight, out);
    ASSERT_GT(out.info.heading, -kPi);
    ASSERT_LE(out.info.heading, kPi);
  }
}

TEST(CircularMwmTest, BoundaryStartFacesTheCentre) {
  CircularMwm env = MakeEnv();
  StepResult out;
  for (uint64_t seed = 0; seed < 50; ++seed) {
    env.Reset(seed, out);
    const double r = std::hypot(out.info.x, out.info.y);
    EXPECT_NEAR(r, 9.9, 1e-9);
    EXPECT_NEAR(std::cos(out.info.heading), -out.info.x / r, 1e-9);
    EXPECT_NEAR(std::sin(out.info.heading), -out.info.y / r, 1e-9);
    EXPECT_DOUBLE_EQ(out.reward, 0.0);
    EXPECT_FALSE(out.done());
    EXPECT_EQ(out.observation, ObserveAt(env, env.pose()));
  }
}

TEST(CircularMwmTest, ResetIsDeterministic) {
  CircularMwm a = MakeEnv(), b = MakeEnv();
  StepResult ra, rb;
  a.Reset(123, ra);
  b.Reset(123, rb);
  EXPECT_EQ(ra.observation, rb.observation);
  EXPECT_DOUBLE_EQ(ra.info.x, rb.info.x);
  b.Reset(124, rb);
  EXPECT_NE(ra.observation, rb.observation);
  // Same seed again after other episodes: the same start.
  a.Reset(124, ra);
  a.Reset(123, ra);
  b.Reset(123, rb);
  EXPECT_EQ(ra.observation, rb.observation);
}

TEST(CircularMwmTest, AnglesStart) {
  CircularMwm env = MakeEnv({{"start", std::string("angles")}});
  StepResult out;
  std::set<std::pair<long, long>> seen;
  for (uint64_t seed = 0; seed < 100; ++seed) {
    env.Reset(seed, out);
    seen.insert({std::lround(out.info.x), std::lround(out.info.y)});
  }
  const std::set<std::pair<long, long>> nesw = {
      {0, 10}, {10, 0}, {0, -10}, {-10, 0}};
  EXPECT_EQ(seen, nesw);

  CircularMwm west = MakeEnv({{"start", std::string("angles")},
                              {"start_angles", std::vector<double>{kPi}}});
  west.Reset(9, out);
  EXPECT_NEAR(out.info.x, -9.9, 1e-9);
  EXPECT_NEAR(out.info.y, 0.0, 1e-9);
  EXPECT_NEAR(out.info.heading, 0.0, 1e-9);
}

TEST(CircularMwmTest, RandomStart) {
  CircularMwm env = MakeEnv({{"start", std::string("random")}});
  StepResult out;
  double min_heading = 10, max_heading = -10;
  for (uint64_t seed = 0; seed < 500; ++seed) {
    env.Reset(seed, out);
    EXPECT_LT(std::hypot(out.info.x, out.info.y), 9.9);
    EXPECT_GE(std::hypot(out.info.x - env.platform_x(),
                         out.info.y - env.platform_y()),
              0.85);
    min_heading = std::min(min_heading, out.info.heading);
    max_heading = std::max(max_heading, out.info.heading);
  }
  EXPECT_LT(min_heading, -2.5);
  EXPECT_GT(max_heading, 2.5);
}

TEST(CircularMwmTest, RandomPlatformDependsOnTheTrialSeedOnly) {
  CircularMwm a = MakeEnv({}, 11), b = MakeEnv({}, 11), c = MakeEnv({}, 12);
  EXPECT_DOUBLE_EQ(a.platform_x(), b.platform_x());
  EXPECT_DOUBLE_EQ(a.platform_y(), b.platform_y());
  EXPECT_NE(a.platform_x(), c.platform_x());
  StepResult out;
  a.Reset(1, out);
  const double x = out.info.platform_x;
  a.Reset(2, out);
  EXPECT_DOUBLE_EQ(out.info.platform_x, x);
  EXPECT_DOUBLE_EQ(x, a.platform_x());
  double lo = 100, hi = 0;
  for (uint64_t seed = 0; seed < 2000; ++seed) {
    const CircularMwm env = MakeEnv({}, seed);
    const double d = std::hypot(env.platform_x(), env.platform_y());
    ASSERT_GE(d, 0.5);
    ASSERT_LE(d, 5.0);
    lo = std::min(lo, d);
    hi = std::max(hi, d);
  }
  EXPECT_LT(lo, 0.6);
  EXPECT_GT(hi, 4.9);
}

TEST(CircularMwmTest, FixedPlatform) {
  CircularMwm env =
      MakeEnv({{"platform_position", std::vector<double>{-2.5, 4}}}, 99);
  EXPECT_DOUBLE_EQ(env.platform_x(), -2.5);
  EXPECT_DOUBLE_EQ(env.platform_y(), 4.0);
}

TEST(CircularMwmTest, PolarPlatformAndRotation) {
  const CircularMwm polar =
      MakeEnv({{"platform_polar", std::vector<double>{kPi / 2, 3.0}}});
  EXPECT_NEAR(polar.platform_x(), 0.0, kTol);
  EXPECT_NEAR(polar.platform_y(), 3.0, kTol);
  // a reversal: pi about the centre, the opposite quadrant
  const CircularMwm reversed =
      MakeEnv({{"platform_polar", std::vector<double>{kPi / 2, 3.0}},
               {"platform_rotation", kPi}});
  EXPECT_NEAR(reversed.platform_x(), 0.0, kTol);
  EXPECT_NEAR(reversed.platform_y(), -3.0, kTol);
  // a random platform rotates too, and keeps its distance
  const CircularMwm drawn = MakeEnv({}, 5);
  const CircularMwm turned = MakeEnv({{"platform_rotation", kPi / 2}}, 5);
  EXPECT_NEAR(turned.platform_x(), -drawn.platform_y(), kTol);
  EXPECT_NEAR(turned.platform_y(), drawn.platform_x(), kTol);
}

TEST(CircularMwmTest, PlatformSeedSharesAPlatformAcrossTrialSeeds) {
  const CircularMwm a = MakeEnv({{"platform_seed", int64_t{3}}}, 1);
  const CircularMwm b = MakeEnv({{"platform_seed", int64_t{3}}}, 2);
  const CircularMwm c = MakeEnv({{"platform_seed", int64_t{4}}}, 1);
  EXPECT_EQ(a.platform_x(), b.platform_x());
  EXPECT_EQ(a.platform_y(), b.platform_y());
  EXPECT_NE(a.platform_x(), c.platform_x());
  // -1 keeps the paper's draw from the trial's env seed
  EXPECT_EQ(MakeEnv({{"platform_seed", int64_t{-1}}}, 1).platform_x(),
            MakeEnv({}, 1).platform_x());
}

TEST(CircularMwmTest, AbsentPlatformNeverEndsTheEpisode) {
  // Standing on the platform's site: with it present the first step
  // escapes, with it absent the episode runs to the step limit.
  for (const bool present : {true, false}) {
    CircularMwm env =
        MakeEnv({{"platform_position", std::vector<double>{0.0, 0.0}},
                 {"platform_present", present},
                 {"max_steps", int64_t{20}}});
    StepResult out;
    env.Reset(0, out);
    EXPECT_EQ(out.info.platform_present, present);
    env.SetPose({0.0, 0.0, 0.0});
    int steps = 0;
    do {
      env.Step(maze::kStay, out);
      ++steps;
    } while (!out.done());
    EXPECT_EQ(steps, present ? 1 : 20);
    EXPECT_EQ(out.info.on_platform, present);
    EXPECT_EQ(out.info.platform_x, 0.0);  // the site is still reported
  }
}

TEST(CircularMwmTest, SequenceStartCyclesAndCanFaceTheWall) {
  CircularMwm env =
      MakeEnv({{"start", std::string("sequence")},
               {"start_angles", std::vector<double>{0.0, kPi / 2, kPi}},
               {"start_facing", std::string("wall")}});
  StepResult out;
  const double expected[] = {0.0, kPi / 2, kPi, 0.0};
  for (int k = 0; k < 4; ++k) {
    env.Reset(static_cast<uint64_t>(100 + k), out);  // the seed plays no part
    EXPECT_NEAR(out.info.x, 9.9 * std::cos(expected[k]), 1e-9) << k;
    EXPECT_NEAR(out.info.y, 9.9 * std::sin(expected[k]), 1e-9) << k;
    // facing the wall: the heading points away from the centre
    EXPECT_NEAR(std::cos(out.info.heading), std::cos(expected[k]), 1e-9) << k;
    EXPECT_NEAR(std::sin(out.info.heading), std::sin(expected[k]), 1e-9) << k;
  }
}

TEST(CircularMwmTest, ArenaGeometryIsInTheSpec) {
  const CircularMwm env = MakeEnv({{"radius", 7.0}, {"step_size", 0.5},
                                   {"platform_max_distance", 3.0}});
  EXPECT_EQ(env.spec().arena.shape, ArenaGeometry::Shape::kCircle);
  EXPECT_EQ(env.spec().arena.radius, 7.0);
  EXPECT_EQ(env.spec().step_length, 0.5);
}

TEST(CircularMwmTest, BadParametersAreConfigErrors) {
  auto make = [](std::map<std::string, ParamValue> values) {
    return MakeEnv(values);
  };
  EXPECT_THROW(make({{"platform_position", std::vector<double>{20, 0}}}),
               ConfigError);
  // The disc would overlap the wall.
  EXPECT_THROW(make({{"platform_position", std::vector<double>{9.5, 0}}}),
               ConfigError);
  EXPECT_NO_THROW(make({{"platform_position", std::vector<double>{3, 4}}}));
  EXPECT_THROW(make({{"platform_position", std::vector<double>{1}}}),
               ConfigError);
  EXPECT_THROW(make({{"platform_min_distance", 6.0}}), ConfigError);
  EXPECT_THROW(make({{"platform_max_distance", 9.5}}), ConfigError);
  EXPECT_THROW(make({{"start", std::string("angles")},
                     {"start_angles", std::vector<double>{}}}),
               ConfigError);
  EXPECT_THROW(make({{"start_radius_fraction", 1.0}}), ConfigError);
  EXPECT_THROW(make({{"start", std::string("random")}, {"start_margin", 11.0}}),
               ConfigError);
  EXPECT_THROW(make({{"dynamics", std::string("paper")}}), ConfigError);
  EXPECT_THROW(make({{"platform_raduis", 1.0}}), ConfigError);
  EXPECT_THROW(make({{"platform_polar", std::vector<double>{0.0, 9.5}}}),
               ConfigError);
  EXPECT_THROW(make({{"platform_polar", std::vector<double>{0.0, -1.0}}}),
               ConfigError);
  EXPECT_THROW(make({{"platform_polar", std::vector<double>{0.0, 1.0}},
                     {"platform_position", std::vector<double>{1, 0}}}),
               ConfigError);
  EXPECT_THROW(make({{"start", std::string("sequence")},
                     {"start_angles", std::vector<double>{}}}),
               ConfigError);
  EXPECT_THROW(make({{"radius", -1.0}}), ConfigError);
  try {
    make({{"platform_position", std::vector<double>{20, 0}}});
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.key(), "platform_position");
    EXPECT_NE(std::string(e.what()).find("circular_mwm.platform_position"),
              std::string::npos);
  }
}

TEST(CircularMwmTest, InvalidUseThrows) {
  CircularMwm env = MakeEnv();
  StepResult out;
  EXPECT_THROW(env.Step(0, out), Error);  // before the first Reset
  env.Reset(0, out);
  EXPECT_THROW(env.Step(4, out), Error);
  EXPECT_THROW(env.Step(-1, out), Error);
}

// An independent, direct reading of the published code's rules (trig per
// ray, atan2 colours, O_pre computed first), to cross-check the optimised
// implementation over long random action sequences.
class PaperReference {
 public:
  PaperReference(double px, double py) : px_(px), py_(py) {}
  void Reset(Pose pose) {
    x_ = pose.x;
    y_ = pose.y;
    h_ = pose.heading;
    counter_ = 0;
  }
  std::vector<double> Observe() const {
    std::vector<double> o;
    for (int i = 0; i < 12; ++i) {
      const double a = h_ + (i / 11.0 - 0.5);
      const double dx = std::cos(a), dy = std::sin(a);
      const double b = x_ * dx + y_ * dy;
      const double t = -b + std::sqrt(b * b - (x_ * x_ + y_ * y_ - 100.0));
      o.push_back(t);
      o.push_back(ReferenceColor(x_ + t * dx, y_ + t * dy, 0.0, 0.125));
    }
    return o;
  }
  // Returns {observation, reward, done}.
  std::tuple<std::vector<double>, double, bool> Step(int action) {
    const std::vector<double> pre = Observe();
    if (++counter_ >= 500) return {pre, 0.0, true};
    if (action == 1) h_ -= 0.2;
    if (action == 2) h_ += 0.2;
    if (action == 3) {
      const double nx = x_ + std::cos(h_), ny = y_ + std::sin(h_);
      if (!(nx * nx + ny * ny < 100.0)) return {pre, -0.3, false};
      x_ = nx;
      y_ = ny;
    }
    const double dx = x_ - px_, dy = y_ - py_;
    if (dx * dx + dy * dy < 0.75 * 0.75) return {pre, 1.0, true};
    return {Observe(), -0.0003, false};
  }

 private:
  double px_, py_, x_ = 0, y_ = 0, h_ = 0;
  int counter_ = 0;
};

TEST(CircularMwmTest, MatchesAnIndependentReadingOfThePaperCode) {
  const double px = 2.0, py = -1.5;
  CircularMwm env =
      MakeEnv({{"platform_position", std::vector<double>{px, py}}});
  PaperReference ref(px, py);
  Rng policy(2024);
  StepResult out;
  int episodes_won = 0, timeouts = 0, collisions = 0;
  for (uint64_t episode = 0; episode < 200; ++episode) {
    env.Reset(episode, out);
    ref.Reset(env.pose());
    bool done = false;
    while (!done) {
      // Mostly forward, so that walls and the platform are reached.
      const int action =
          policy.Bernoulli(0.6) ? 3 : static_cast<int>(policy.UniformInt(3));
      env.Step(action, out);
      auto [obs, reward, ref_done] = ref.Step(action);
      ASSERT_EQ(out.observation.size(), obs.size());
      for (size_t i = 0; i < obs.size(); i += 2) {
        ASSERT_NEAR(out.observation[i], obs[i], 1e-4);
        ASSERT_EQ(out.observation[i + 1], obs[i + 1]);
      }
      ASSERT_DOUBLE_EQ(out.reward, reward);
      ASSERT_EQ(out.terminated, ref_done);
      ASSERT_FALSE(out.truncated);
      done = out.done();
      if (reward == 1.0) ++episodes_won;
      if (reward == 0.0) ++timeouts;
      if (reward == -0.3) ++collisions;
    }
  }
  // The comparison covered every kind of step.
  EXPECT_GT(episodes_won, 0);
  EXPECT_GT(timeouts, 0);
  EXPECT_GT(collisions, 0);
}

TEST(CircularMwmTest, StepsDoNotReallocate) {
  CircularMwm env = MakeEnv();
  StepResult out;
  env.Reset(0, out);
  const float* data = out.observation.data();
  for (int k = 0; k < 400 && !out.done(); ++k) {
    env.Step(k % 4, out);
    ASSERT_EQ(out.observation.data(), data);
  }
}

TEST(CircularMwmTest, DescriptorMakesTheEnvironment) {
  const PluginDescriptor d = Describe();
  EXPECT_EQ(d.name, "circular_mwm");
  EXPECT_EQ(d.kind, PluginKind::kEnv);
  ASSERT_TRUE(d.make_env);
  const ParamSet params = ResolveParams(d.name, d.params, d.presets, {});
  auto env = d.make_env(params, EnvContext{1});
  StepResult out;
  env->Reset(0, out);
  EXPECT_EQ(out.observation.size(), 24u);
}

}  // namespace
TEST(CircularMwmTest, ReadmeListsEveryParameter) {
  test_support::ExpectReadmeDescribes(NAVLAB_PLUGIN_README, Describe());
}

}  // namespace navlab::circular_mwm
