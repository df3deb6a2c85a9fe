#include "square_mwm.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "testing/maze_testing.h"
#include "testing/readme_check.h"

namespace navlab::square_mwm {
namespace {

using maze::kPi;
using maze::kTwoPi;
using maze::Pose;

constexpr double kTol = 1e-9;

ParamSet MakeParams(const std::map<std::string, ParamValue>& values = {}) {
  return test_support::Resolve("square_mwm", Params(), Presets(), values);
}

SquareMwm MakeEnv(const std::map<std::string, ParamValue>& values = {},
                  uint64_t seed = 7) {
  return SquareMwm(MakeParams(values), EnvContext{seed});
}

using test_support::Look;
using test_support::ObserveAt;

// The heading from (x, y) towards (tx, ty).
Pose Towards(double x, double y, double tx, double ty) {
  return {x, y, std::atan2(ty - y, tx - x)};
}

SquareMwm OneLine(std::map<std::string, ParamValue> values = {}) {
  values["num_sight_lines"] = int64_t{1};
  return MakeEnv(values);
}

TEST(SquareMwmTest, Spec) {
  const SquareMwm env = MakeEnv();
  const EnvSpec& spec = env.spec();
  EXPECT_EQ(spec.name, "square_mwm");
  EXPECT_EQ(spec.num_actions, 4);
  EXPECT_EQ(spec.action_names,
            (std::vector<std::string>{"stay", "right", "left", "forward"}));
  EXPECT_EQ(spec.max_episode_steps, 500);
  EXPECT_DOUBLE_EQ(spec.x_min, -10.0);
  EXPECT_DOUBLE_EQ(spec.x_max, 10.0);
  EXPECT_DOUBLE_EQ(spec.y_min, -10.0);
  EXPECT_DOUBLE_EQ(spec.y_max, 10.0);
  ASSERT_EQ(spec.observation.size(), 24);
  EXPECT_NEAR(spec.observation.elements[0].high, 20 * std::sqrt(2.0), kTol);
  EXPECT_EQ(spec.observation.elements[1].num_categories, 2);
  EXPECT_EQ(spec.observation.elements[23].name, "c11");
  EXPECT_EQ(spec.params.GetString("wall_behavior"), "reject");
  EXPECT_EQ(spec.params.GetString("dynamics"), "paper-code");
}

TEST(SquareMwmTest, SharesTheCommonParameters) {
  // Every shared parameter is declared, with the same default, as in every
  // other maze (they come from maze::MazeParams()).
  const std::vector<ParamSpec> specs = Params();
  for (const ParamSpec& common : maze::MazeParams()) {
    bool found = false;
    for (const ParamSpec& s : specs) {
      if (s.name == common.name) {
        found = true;
        EXPECT_EQ(FormatValue(s.default_value),
                  FormatValue(common.default_value));
      }
    }
    EXPECT_TRUE(found) << common.name;
  }
  for (const ParamSpec& s : specs) EXPECT_FALSE(s.doc.empty()) << s.name;
}

TEST(SquareMwmTest, DistancesToEachWall) {
  const SquareMwm env = OneLine();
  for (double heading : {0.0, kPi / 2, kPi, -kPi / 2}) {
    EXPECT_NEAR(Look(env, {0, 0, heading}).first, 10.0, 1e-5) << heading;
  }
  EXPECT_NEAR(Look(env, {2, 3, 0}).first, 8.0, 1e-5);
  EXPECT_NEAR(Look(env, {2, 3, kPi / 2}).first, 7.0, 1e-5);
  EXPECT_NEAR(Look(env, {2, 3, kPi}).first, 12.0, 1e-5);
  EXPECT_NEAR(Look(env, {2, 3, -kPi / 2}).first, 13.0, 1e-5);
}

TEST(SquareMwmTest, ObliqueAndCornerDistances) {
  const SquareMwm env = OneLine();
  EXPECT_NEAR(Look(env, {0, 0, 0.3}).first, 10.0 / std::cos(0.3), 1e-5);
  // From (2, 3) towards the north-west: the north wall at 7 sqrt(2), before
  // the west wall at 12 sqrt(2).
  EXPECT_NEAR(Look(env, {2, 3, 3 * kPi / 4}).first, 7 * std::sqrt(2.0), 1e-5);
  // Corners: the diagonal from the centre, and from (-5, -5) to (10, 10).
  EXPECT_NEAR(Look(env, {0, 0, kPi / 4}).first, 10 * std::sqrt(2.0), 1e-5);
  EXPECT_NEAR(Look(env, {0, 0, -3 * kPi / 4}).first, 10 * std::sqrt(2.0), 1e-5);
  EXPECT_NEAR(Look(env, {-5, -5, kPi / 4}).first, 15 * std::sqrt(2.0), 1e-5);
}

TEST(SquareMwmTest, PosterOnTheNorthWall) {
  const SquareMwm env = OneLine();
  EXPECT_EQ(Look(env, {0, 0, kPi / 2}).second, 1);
  EXPECT_EQ(Look(env, {0, 0, 0}).second, 0);
  EXPECT_EQ(Look(env, {0, 0, kPi}).second, 0);
  EXPECT_EQ(Look(env, {0, 0, -kPi / 2}).second, 0);
  // The poster spans x in [-10/6, 10/6) on the north wall.
  EXPECT_EQ(Look(env, Towards(0, 0, 1.5, 10)).second, 1);
  EXPECT_EQ(Look(env, Towards(0, 0, -1.5, 10)).second, 1);
  EXPECT_EQ(Look(env, Towards(0, 0, 2.0, 10)).second, 0);
  EXPECT_EQ(Look(env, Towards(0, 0, -2.0, 10)).second, 0);
  // Seen from elsewhere in the arena.
  EXPECT_EQ(Look(env, Towards(6, -8, 0.5, 10)).second, 1);
  EXPECT_EQ(Look(env, Towards(6, -8, 3, 10)).second, 0);
}

TEST(SquareMwmTest, PosterCentreIsMeasuredFromTheLeftEnd) {
  // poster_center = 0.25: a quarter along the wall from its left end as seen
  // from the centre.
  struct Case {
    const char* wall;
    double hit_x, hit_y;    // a quarter along: poster
    double miss_x, miss_y;  // three quarters along: plain wall
  };
  const Case cases[] = {
      {"north", -5, 10, 5, 10},
      {"east", 10, 5, 10, -5},
      {"south", 5, -10, -5, -10},
      {"west", -10, -5, -10, 5},
  };
  for (const Case& c : cases) {
    const SquareMwm env = OneLine(
        {{"poster_wall", std::string(c.wall)}, {"poster_center", 0.25}});
    EXPECT_EQ(Look(env, Towards(0, 0, c.hit_x, c.hit_y)).second, 1) << c.wall;
    EXPECT_EQ(Look(env, Towards(0, 0, c.miss_x, c.miss_y)).second, 0) << c.wall;
    // The other walls are plain.
    EXPECT_EQ(Look(env, Towards(0, 0, -c.hit_x, -c.hit_y)).second, 0) << c.wall;
  }
}

// An independent reading of the geometry: the nearest positive crossing of
// the four wall lines, and the poster by its definition on the north wall.
std::pair<double, int> ReferenceLook(double x, double y, double heading) {
  const double dx = std::cos(heading), dy = std::sin(heading);
  double best = std::numeric_limits<double>::infinity();
  double hit_x = 0;
  bool north = false;
  auto consider = [&](double t, bool is_north) {
    if (t > 0 && t < best) {
      best = t;
      hit_x = x + t * dx;
      north = is_north;
    }
  };
  if (dx != 0) {
    consider((10 - x) / dx, false);
    consider((-10 - x) / dx, false);
  }
  if (dy != 0) {
    consider((10 - y) / dy, true);
    consider((-10 - y) / dy, false);
  }
  const double along = (hit_x + 10) / 20;  // from the west corner
  const bool poster =
      north && dy > 0 && along >= 0.5 - 1.0 / 12 && along < 0.5 + 1.0 / 12;
  return {best, poster ? 1 : 0};
}

TEST(SquareMwmTest, MatchesAnIndependentRayCast) {
  const SquareMwm env = OneLine();
  Rng rng(5);
  int posters = 0;
  for (int k = 0; k < 20000; ++k) {
    const Pose pose{rng.Uniform(-9.9, 9.9), rng.Uniform(-9.9, 9.9),
                    rng.Uniform(-kPi, kPi)};
    const auto [d, c] = Look(env, pose);
    const auto [rd, rc] = ReferenceLook(pose.x, pose.y, pose.heading);
    ASSERT_NEAR(d, rd, 1e-4) << pose.x << " " << pose.y << " " << pose.heading;
    ASSERT_EQ(c, rc) << pose.x << " " << pose.y << " " << pose.heading;
    posters += c;
  }
  EXPECT_GT(posters, 100);
}

TEST(SquareMwmTest, CollisionRejectAndStop) {
  SquareMwm reject = MakeEnv();
  StepResult out;
  reject.Reset(1, out);
  reject.SetPose({9.5, 0, 0});
  const std::vector<float> before = ObserveAt(reject, reject.pose());
  reject.Step(maze::kForward, out);
  EXPECT_TRUE(out.info.collided);
  EXPECT_DOUBLE_EQ(out.reward, -0.3);
  EXPECT_FALSE(out.done());
  EXPECT_DOUBLE_EQ(reject.pose().x, 9.5);
  EXPECT_EQ(out.observation, before);

  SquareMwm stop = MakeEnv({{"wall_behavior", std::string("stop")},
                            {"dynamics", std::string("standard")}});
  stop.Reset(1, out);
  stop.SetPose({9.5, 0, 0});
  stop.Step(maze::kForward, out);
  EXPECT_TRUE(out.info.collided);
  EXPECT_DOUBLE_EQ(out.reward, -0.3);
  EXPECT_NEAR(stop.pose().x, 9.99, kTol);
  EXPECT_EQ(out.observation, ObserveAt(stop, stop.pose()));
  // Into the corner: stops 0.01 short along the heading.
  stop.SetPose({9.5, 9.5, kPi / 4});
  stop.Step(maze::kForward, out);
  EXPECT_TRUE(out.info.collided);
  const double t = 0.5 * std::sqrt(2.0) - 0.01;
  EXPECT_NEAR(stop.pose().x, 9.5 + t / std::sqrt(2.0), kTol);
  EXPECT_NEAR(stop.pose().y, 9.5 + t / std::sqrt(2.0), kTol);
}

TEST(SquareMwmTest, SuccessObservationDependsOnTheDynamics) {
  for (const char* dynamics : {"paper-code", "standard"}) {
    SquareMwm env = MakeEnv({{"platform_position", std::vector<double>{0, 4}},
                             {"dynamics", std::string(dynamics)}});
    StepResult out;
    env.Reset(1, out);
    env.SetPose({0, 2.5, kPi / 2});
    const std::vector<float> before = ObserveAt(env, env.pose());
    const std::vector<float> after = ObserveAt(env, {0, 3.5, kPi / 2});
    ASSERT_NE(before, after);
    env.Step(maze::kForward, out);
    EXPECT_TRUE(out.terminated);
    EXPECT_DOUBLE_EQ(out.reward, 1.0);
    EXPECT_TRUE(out.info.on_platform);
    EXPECT_EQ(out.observation,
              std::string(dynamics) == "paper-code" ? before : after);
  }
}

TEST(SquareMwmTest, TimeLimits) {
  SquareMwm paper = MakeEnv();
  SquareMwm standard = MakeEnv({{"dynamics", std::string("standard")}});
  StepResult a, b;
  paper.Reset(4, a);
  standard.Reset(4, b);
  for (int k = 1; k < 500; ++k) {
    paper.Step(maze::kTurnRight, a);
    standard.Step(maze::kTurnRight, b);
    ASSERT_FALSE(a.done() || b.done()) << k;
  }
  const double heading = paper.pose().heading;
  paper.Step(maze::kTurnRight, a);
  standard.Step(maze::kTurnRight, b);
  EXPECT_TRUE(a.terminated);
  EXPECT_FALSE(a.truncated);
  EXPECT_DOUBLE_EQ(a.reward, 0.0);
  EXPECT_DOUBLE_EQ(paper.pose().heading, heading);
  EXPECT_TRUE(b.truncated);
  EXPECT_FALSE(b.terminated);
  EXPECT_DOUBLE_EQ(b.reward, -0.0003);
  EXPECT_NEAR(std::remainder(standard.pose().heading - heading + 0.2, kTwoPi),
              0.0, 1e-9);
}

TEST(SquareMwmTest, BoundaryStartIsNearTheWallFacingTheCentre) {
  SquareMwm env = MakeEnv();
  StepResult out;
  for (uint64_t seed = 0; seed < 100; ++seed) {
    env.Reset(seed, out);
    const double x = out.info.x, y = out.info.y;
    EXPECT_NEAR(std::max(std::abs(x), std::abs(y)), 9.9, 1e-9);
    const double r = std::hypot(x, y);
    EXPECT_NEAR(std::cos(out.info.heading), -x / r, 1e-9);
    EXPECT_NEAR(std::sin(out.info.heading), -y / r, 1e-9);
  }
}

TEST(SquareMwmTest, AnglesStartUsesTheDistanceToTheWall) {
  SquareMwm env = MakeEnv({{"start", std::string("angles")},
                           {"start_angles", std::vector<double>{kPi / 4}}});
  StepResult out;
  env.Reset(3, out);
  EXPECT_NEAR(out.info.x, 9.9, 1e-9);
  EXPECT_NEAR(out.info.y, 9.9, 1e-9);
  EXPECT_NEAR(out.info.heading, -3 * kPi / 4, 1e-9);
}

TEST(SquareMwmTest, RandomStartAndDeterminism) {
  SquareMwm a = MakeEnv({{"start", std::string("random")}});
  SquareMwm b = MakeEnv({{"start", std::string("random")}});
  StepResult ra, rb;
  for (uint64_t seed = 0; seed < 300; ++seed) {
    a.Reset(seed, ra);
    b.Reset(seed, rb);
    ASSERT_EQ(ra.observation, rb.observation);
    EXPECT_LT(std::abs(ra.info.x), 9.9);
    EXPECT_LT(std::abs(ra.info.y), 9.9);
    EXPECT_GE(
        std::hypot(ra.info.x - a.platform_x(), ra.info.y - a.platform_y()),
        0.85);
  }
  a.Reset(1, ra);
  b.Reset(2, rb);
  EXPECT_NE(ra.observation, rb.observation);
}

TEST(SquareMwmTest, RandomPlatformDependsOnTheTrialSeedOnly) {
  const SquareMwm a = MakeEnv({}, 3), b = MakeEnv({}, 3), c = MakeEnv({}, 4);
  EXPECT_DOUBLE_EQ(a.platform_x(), b.platform_x());
  EXPECT_DOUBLE_EQ(a.platform_y(), b.platform_y());
  EXPECT_NE(a.platform_y(), c.platform_y());
  for (uint64_t seed = 0; seed < 500; ++seed) {
    const SquareMwm env = MakeEnv({}, seed);
    const double d = std::hypot(env.platform_x(), env.platform_y());
    ASSERT_GE(d, 0.5);
    ASSERT_LE(d, 5.0);
  }
}

TEST(SquareMwmTest, Preset) {
  const ParamSet p = MakeParams({{"preset", std::string("liu-borisyuk")}});
  EXPECT_EQ(p.GetString("start"), "random");
  EXPECT_EQ(p.GetString("wall_behavior"), "stop");
  EXPECT_EQ(p.GetString("dynamics"), "standard");
  EXPECT_NEAR(p.GetFloat("step_size"), 2.0 / 3.0, 1e-12);
  // Explicit values override the preset.
  const ParamSet q = MakeParams({{"preset", std::string("liu-borisyuk")},
                                 {"wall_behavior", std::string("reject")}});
  EXPECT_EQ(q.GetString("wall_behavior"), "reject");
  EXPECT_THROW(MakeParams({{"preset", std::string("liu")}}), ConfigError);
}

TEST(SquareMwmTest, BadParametersAreConfigErrors) {
  auto make = [](std::map<std::string, ParamValue> values) {
    return MakeEnv(values);
  };
  EXPECT_THROW(make({{"platform_position", std::vector<double>{10.5, 0}}}),
               ConfigError);
  EXPECT_THROW(make({{"platform_position", std::vector<double>{9.5, 9.5}}}),
               ConfigError);
  EXPECT_NO_THROW(make({{"platform_position", std::vector<double>{8, -8}}}));
  EXPECT_THROW(make({{"poster_center", 0.05}}), ConfigError);
  EXPECT_THROW(make({{"poster_wall", std::string("up")}}), ConfigError);
  EXPECT_THROW(make({{"side", 10.0}}), ConfigError);  // band exceeds arena
  EXPECT_NO_THROW(make({{"side", 10.0}, {"platform_max_distance", 3.0}}));
  // a corner platform turned by 45 degrees would leave the square
  EXPECT_NO_THROW(make({{"platform_position", std::vector<double>{8, 8}}}));
  try {
    make({{"platform_position", std::vector<double>{8, 8}},
          {"platform_rotation", 0.7853981633974483}});
    ADD_FAILURE() << "the rotated platform was accepted";
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.key(), "platform_rotation");
  }
}

TEST(SquareMwmTest, ArenaGeometryIsInTheSpec) {
  const SquareMwm env = MakeEnv({{"side", 12.0}, {"platform_max_distance", 3.0}});
  EXPECT_EQ(env.spec().arena.shape, ArenaGeometry::Shape::kSquare);
  EXPECT_EQ(env.spec().arena.radius, 6.0);
}

TEST(SquareMwmTest, DescriptorMakesTheEnvironment) {
  const PluginDescriptor d = Describe();
  EXPECT_EQ(d.name, "square_mwm");
  ASSERT_TRUE(d.make_env);
  const ParamSet params = ResolveParams(d.name, d.params, d.presets, {});
  auto env = d.make_env(params, EnvContext{1});
  StepResult out;
  env->Reset(0, out);
  EXPECT_EQ(out.observation.size(), 24u);
  env->Step(maze::kForward, out);
  EXPECT_EQ(out.observation.size(), 24u);
}

}  // namespace
TEST(SquareMwmTest, ReadmeListsEveryParameter) {
  test_support::ExpectReadmeDescribes(NAVLAB_PLUGIN_README, Describe());
}

}  // namespace navlab::square_mwm
