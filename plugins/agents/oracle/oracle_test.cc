#include "oracle.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "navlab/environment.h"
#include "navlab/error.h"
#include "navlab/params.h"
#include "navlab/random.h"

namespace navlab::oracle {
namespace {

constexpr double kPi = 3.141592653589793238462643383279502884;

// A point mass in an open square field [-10, 10]^2 with a circular platform,
// using the water-maze actions. Reset(seed) draws a start position and
// heading; reaching the platform terminates, the step limit truncates.
class OpenField : public Environment {
 public:
  OpenField(double turn_angle, double step_size, double platform_x,
            double platform_y, double platform_radius, bool platform_present)
      : turn_(turn_angle),
        step_(step_size),
        px_(platform_x),
        py_(platform_y),
        pr_(platform_radius),
        present_(platform_present) {
    spec_.name = "open_field";
    spec_.observation.elements = {
        {"x", ObservationElement::Kind::kContinuous, -10.0, 10.0, 0},
        {"y", ObservationElement::Kind::kContinuous, -10.0, 10.0, 0}};
    spec_.num_actions = 4;
    spec_.action_names = {"stay", "right", "left", "forward"};
    spec_.max_episode_steps = 300;
    spec_.x_min = spec_.y_min = -10.0;
    spec_.x_max = spec_.y_max = 10.0;
    spec_.params = ParamSet("open_field");
    spec_.params.Set("turn_angle", turn_angle);
    spec_.params.Set("step_size", step_size);
  }

  const EnvSpec& spec() const override { return spec_; }

  void Reset(uint64_t seed, StepResult& out) override {
    Rng rng(seed);
    SetPose(rng.Uniform(-9.0, 9.0), rng.Uniform(-9.0, 9.0),
            rng.Uniform(-kPi, kPi));
    Write(out);
  }

  // Places the agent (for hand-made starts).
  void SetPose(double x, double y, double heading) {
    x_ = x;
    y_ = y;
    heading_ = std::remainder(heading, 2.0 * kPi);
    steps_ = 0;
    done_ = false;
  }
  void Start(double x, double y, double heading, StepResult& out) {
    SetPose(x, y, heading);
    Write(out);
  }

  void Step(int action, StepResult& out) override {
    if (done_) throw PluginError("open_field: Step after the episode ended");
    ++steps_;
    out.info.collided = false;
    if (action == kTurnRight) heading_ -= turn_;
    if (action == kTurnLeft) heading_ += turn_;
    heading_ = std::remainder(heading_, 2.0 * kPi);
    if (action == kForward) {
      const double nx = x_ + step_ * std::cos(heading_);
      const double ny = y_ + step_ * std::sin(heading_);
      if (std::abs(nx) > 10.0 || std::abs(ny) > 10.0) {
        out.info.collided = true;
      } else {
        x_ = nx;
        y_ = ny;
      }
    }
    Write(out);
    out.terminated = out.info.on_platform;
    out.truncated = !out.terminated && steps_ >= spec_.max_episode_steps;
    out.reward = out.terminated ? 1.0 : 0.0;
    done_ = out.done();
  }

 private:
  void Write(StepResult& out) const {
    out.observation = {static_cast<float>(x_), static_cast<float>(y_)};
    out.reward = 0.0;
    out.terminated = out.truncated = false;
    out.info.x = x_;
    out.info.y = y_;
    out.info.heading = heading_;
    out.info.platform_present = present_;
    out.info.platform_x = px_;
    out.info.platform_y = py_;
    out.info.platform_radius = pr_;
    out.info.on_platform = present_ && std::hypot(x_ - px_, y_ - py_) < pr_;
  }

  EnvSpec spec_;
  double turn_, step_, px_, py_, pr_;
  bool present_;
  double x_ = 0.0, y_ = 0.0, heading_ = 0.0;
  int steps_ = 0;
  bool done_ = false;
};

ParamSet Resolve(const std::map<std::string, UserValue>& user = {}) {
  const PluginDescriptor d = Describe();
  return ResolveParams(d.name, d.params, d.presets, user);
}

AgentContext Context(const EnvSpec& env) {
  AgentContext c;
  c.observation = env.observation;
  c.env = &env;
  return c;
}

struct Episode {
  int steps = 0;
  int turns = 0;
  int forwards = 0;
  bool terminated = false;
};

// Runs the agent from the pose already in `r` until the episode ends.
Episode RunEpisode(Agent& agent, Environment& env, StepResult& r) {
  Episode e;
  agent.BeginEpisode(0);
  while (!r.done()) {
    const int a = agent.Act(r.observation, r.info);
    e.turns += a == kTurnLeft || a == kTurnRight;
    e.forwards += a == kForward;
    env.Step(a, r);
    ++e.steps;
  }
  agent.EndEpisode();
  e.terminated = r.terminated;
  return e;
}

// The straight-line count of forward steps from the pose in `info` until the
// step that ends inside the platform, and the number of turns that first
// bring the heading within `tolerance` of the bearing.
int StraightLineSteps(const StepInfo& info, double step) {
  const double d =
      std::hypot(info.platform_x - info.x, info.platform_y - info.y);
  return static_cast<int>(std::floor((d - info.platform_radius) / step)) + 1;
}
int InitialTurns(const StepInfo& info, double turn, double tolerance) {
  const double bearing =
      std::atan2(info.platform_y - info.y, info.platform_x - info.x);
  const double error =
      std::abs(std::remainder(bearing - info.heading, 2.0 * kPi));
  return error <= tolerance
             ? 0
             : static_cast<int>(std::ceil((error - tolerance) / turn));
}

StepInfo Pose(double x, double y, double heading, double px, double py) {
  StepInfo i;
  i.x = x;
  i.y = y;
  i.heading = heading;
  i.platform_x = px;
  i.platform_y = py;
  i.platform_radius = 0.5;
  return i;
}

TEST(OracleTest, Descriptor) {
  const PluginDescriptor d = Describe();
  EXPECT_EQ(d.name, "oracle");
  EXPECT_EQ(d.kind, PluginKind::kAgent);
  ASSERT_EQ(d.params.size(), 1u);
  const ParamSpec& p = d.params[0];
  EXPECT_EQ(p.name, "heading_tolerance");
  EXPECT_EQ(p.type, ParamType::kFloat);
  EXPECT_EQ(std::get<double>(p.default_value), -1.0);
  EXPECT_EQ(p.unit, "rad");
  EXPECT_FALSE(p.doc.empty());
}

// Choose with the given tolerance, step size and turn angle (0: unknown).
int Choose(const StepInfo& info, double tolerance, double step = 0.0,
           double turn = 0.0, bool walking = false) {
  return OracleAgent::Choose(info, {tolerance, step, turn}, walking);
}

TEST(OracleTest, ChoosesTheShorterTurnOrForward) {
  // Without step size and turn angle the oracle aims at the platform centre.
  const double tol = 0.1;
  // Platform straight ahead, within tolerance either side.
  EXPECT_EQ(Choose(Pose(0, 0, 0.0, 5, 0), tol), kForward);
  EXPECT_EQ(Choose(Pose(0, 0, 0.09, 5, 0), tol), kForward);
  EXPECT_EQ(Choose(Pose(0, 0, -0.09, 5, 0), tol), kForward);
  // Platform to the left (counter-clockwise): turn left = heading + turn.
  EXPECT_EQ(Choose(Pose(0, 0, 0.0, 5, 1), tol), kTurnLeft);
  EXPECT_EQ(Choose(Pose(0, 0, 0.0, -1, 5), tol), kTurnLeft);
  // To the right.
  EXPECT_EQ(Choose(Pose(0, 0, 0.0, 5, -1), tol), kTurnRight);
  EXPECT_EQ(Choose(Pose(0, 0, kPi / 2, 5, 0), tol), kTurnRight);
  // Across the +-pi seam: heading 3.0, bearing -3.0 is 0.28 rad to the left
  // (a plain difference, -6, would say right).
  EXPECT_EQ(Choose(Pose(0, 0, 3.0, std::cos(-3.0), std::sin(-3.0)), tol),
            kTurnLeft);
  EXPECT_EQ(Choose(Pose(0, 0, -3.0, std::cos(3.0), std::sin(3.0)), tol),
            kTurnRight);
}

TEST(OracleTest, StaysWithoutAPlatformOrOnIt) {
  StepInfo probe = Pose(0, 0, 0.0, 0, 5);
  probe.platform_present = false;
  EXPECT_EQ(Choose(probe, 0.1, 1.0, 0.2), kStay);
  StepInfo on = Pose(0, 0, 0.0, 0, 5);
  on.on_platform = true;
  EXPECT_EQ(Choose(on, 0.1, 1.0, 0.2), kStay);
}

TEST(OracleTest, WalksOnWhenTheLineLeadsOntoThePlatform) {
  // Platform centre 0.1 rad to the left, radius 0.75, and a strict tolerance.
  StepInfo info = Pose(0, 0, 0.0, 5, 0.5);
  info.platform_radius = 0.75;
  EXPECT_EQ(Choose(info, 0.01), kTurnLeft);
  // With unit steps every chord within sqrt(0.75^2 - 0.5^2) = 0.56 of the
  // centre is longer than a step, and the line passes at 0.5: walk on.
  EXPECT_EQ(Choose(info, 0.01, 1.0), kForward);
  // Long steps could jump across the platform there: aim at the centre.
  EXPECT_EQ(Choose(info, 0.01, 1.4), kTurnLeft);
}

TEST(OracleTest, LinesUpBeforeTheLastStep) {
  // 0.8 from the centre of a 0.75 platform, 0.95 rad off its bearing (to
  // the right): the tolerance alone would walk on, and past it.
  const double bearing = 0.5;
  StepInfo info =
      Pose(2.0 - 0.8 * std::cos(bearing), -3.0 - 0.8 * std::sin(bearing),
           bearing + 0.95, 2.0, -3.0);
  info.platform_radius = 0.75;
  EXPECT_EQ(Choose(info, 1.0, 0.0, 0.2), kForward);
  EXPECT_EQ(Choose(info, 1.0, 1.0, 0.2), kTurnRight);
  // Unless the turns are too coarse to line up: then the tolerance decides.
  EXPECT_EQ(Choose(info, 1.0, 1.0, 2.0), kForward);
}

TEST(OracleTest, KeepsItsHeadingUntilOneTurnLinesItUp) {
  // Radius 0.75, unit steps, 0.2 rad turns, tolerance 0.1; about 10 away
  // the line ahead must pass within 0.056 rad of the bearing.
  auto at_bearing = [](double bearing) {
    StepInfo info = Pose(0, 0, 0.0, 10.0, 10.0 * std::tan(bearing));
    info.platform_radius = 0.75;
    return info;
  };
  // 0.12 rad off: a turn would leave 0.08, still off the platform.
  EXPECT_EQ(Choose(at_bearing(0.12), 0.1, 1.0, 0.2, false), kTurnLeft);
  EXPECT_EQ(Choose(at_bearing(0.12), 0.1, 1.0, 0.2, true), kForward);
  // 0.16 rad off: a turn leaves 0.04 and lines it up.
  EXPECT_EQ(Choose(at_bearing(0.16), 0.1, 1.0, 0.2, true), kTurnLeft);
  // Beyond a whole turn off: turn.
  EXPECT_EQ(Choose(at_bearing(-0.3), 0.1, 1.0, 0.2, true), kTurnRight);
}

TEST(OracleTest, AutoToleranceIsHalfTheEnvTurnAngle) {
  OpenField field(0.4, 1.0, 0, 0, 0.5, true);
  OracleAgent with_turn(Resolve(), Context(field.spec()));
  EXPECT_DOUBLE_EQ(with_turn.heading_tolerance(), 0.2);

  EnvSpec bare;
  bare.num_actions = 4;
  OracleAgent without(Resolve(), Context(bare));
  EXPECT_DOUBLE_EQ(without.heading_tolerance(), 0.1);
  // An error of 0.15 rad: forward with the first, a turn with the second.
  StepInfo info = Pose(0, 0, -0.15, 5, 0);
  EXPECT_EQ(with_turn.Act({}, info), kForward);
  EXPECT_EQ(without.Act({}, info), kTurnLeft);

  OracleAgent explicit_value(Resolve({{"heading_tolerance", {0.3, {}}}}),
                             Context(field.spec()));
  EXPECT_DOUBLE_EQ(explicit_value.heading_tolerance(), 0.3);
}

TEST(OracleTest, WalksStraightToThePlatformFromAhead) {
  // 5.5 units ahead, radius 0.75: forward steps end at 1, ..., 5 and the
  // fifth is inside.
  OpenField field(kPi / 8, 1.0, 5.5, 0.0, 0.75, true);
  OracleAgent agent(Resolve(), Context(field.spec()));
  StepResult r;
  field.Start(0.0, 0.0, 0.0, r);
  const Episode e = RunEpisode(agent, field, r);
  EXPECT_TRUE(e.terminated);
  EXPECT_EQ(e.steps, 5);
  EXPECT_EQ(e.turns, 0);
}

TEST(OracleTest, TurnsAroundFromBehind) {
  // Facing away: pi of error at pi/8 per turn and pi/16 tolerance takes 8
  // turns, then the same 5 steps.
  OpenField field(kPi / 8, 1.0, 5.5, 0.0, 0.75, true);
  OracleAgent agent(Resolve(), Context(field.spec()));
  StepResult r;
  field.Start(0.0, 0.0, kPi, r);
  const Episode e = RunEpisode(agent, field, r);
  EXPECT_TRUE(e.terminated);
  EXPECT_EQ(e.turns, 8);
  EXPECT_EQ(e.forwards, 5);
}

TEST(OracleTest, ReachesThePlatformInCloseToStraightLineSteps) {
  // Random starts and headings, for the paper's unit steps and 0.2 rad
  // turns, a coarser angle that does not divide 2 pi, and shorter steps.
  for (const auto& [turn, step] :
       {std::pair{0.2, 1.0}, std::pair{0.45, 1.0}, std::pair{0.2, 0.5}}) {
    OpenField field(turn, step, 2.0, -3.0, 0.75, true);
    OracleAgent agent(Resolve(), Context(field.spec()));
    for (uint64_t seed = 0; seed < 40; ++seed) {
      StepResult r;
      field.Reset(seed, r);
      const StepInfo start = r.info;
      if (start.on_platform) continue;
      const int straight = StraightLineSteps(start, step);
      const int turns = InitialTurns(start, turn, agent.heading_tolerance());
      const Episode e = RunEpisode(agent, field, r);
      ASSERT_TRUE(e.terminated) << "seed " << seed << " turn " << turn;
      // A heading error of up to half a turn lengthens the path a little
      // and may need a correction turn near the end.
      EXPECT_LE(e.forwards, straight + 1) << "seed " << seed;
      EXPECT_LE(e.turns, turns + 2) << "seed " << seed;
      EXPECT_LE(e.steps, straight + turns + 2) << "seed " << seed;
    }
  }
}

TEST(OracleTest, StaysInAProbeTrialUntilTheTimeLimit) {
  OpenField field(0.2, 1.0, 2.0, -3.0, 0.75, false);
  OracleAgent agent(Resolve(), Context(field.spec()));
  StepResult r;
  field.Reset(3, r);
  const Episode e = RunEpisode(agent, field, r);
  EXPECT_FALSE(e.terminated);
  EXPECT_TRUE(r.truncated);
  EXPECT_EQ(e.steps, field.spec().max_episode_steps);
  EXPECT_EQ(e.turns + e.forwards, 0);
}

TEST(OracleTest, RejectsBadParameters) {
  // Outside the declared range, or the wrong type.
  EXPECT_THROW(Resolve({{"heading_tolerance", {4.0, {}}}}), ConfigError);
  EXPECT_THROW(Resolve({{"heading_tolerance", {-2.0, {}}}}), ConfigError);
  EXPECT_THROW(Resolve({{"heading_tolerance", {std::string("auto"), {}}}}),
               ConfigError);
  EXPECT_THROW(Resolve({{"heading_tolrance", {0.1, {}}}}), ConfigError);
  // In range but meaningless: zero, negative other than -1, or too small
  // for the environment's turns.
  OpenField field(0.4, 1.0, 0, 0, 0.5, true);
  const PluginDescriptor d = Describe();
  for (double bad : {0.0, -0.5, 0.1}) {
    const ParamSet p = Resolve({{"heading_tolerance", {bad, {}}}});
    EXPECT_THROW(d.make_agent(p, Context(field.spec())), ConfigError) << bad;
  }
  EXPECT_NO_THROW(d.make_agent(Resolve({{"heading_tolerance", {0.2, {}}}}),
                               Context(field.spec())));
}

TEST(OracleTest, NeedsTheFourMazeActions) {
  EnvSpec three;
  three.num_actions = 3;
  EXPECT_THROW(OracleAgent(Resolve(), Context(three)), PluginError);
  EXPECT_THROW(OracleAgent(Resolve(), AgentContext{}), PluginError);
}

}  // namespace
}  // namespace navlab::oracle
