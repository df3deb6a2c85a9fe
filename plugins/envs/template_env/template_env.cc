// template_env: the implementation. Read template_env.h first.
#include "template_env.h"

#include <cmath>   // std::cos, std::sin, std::hypot, std::remainder
#include <limits>  // std::numeric_limits
#include <memory>  // std::make_unique
#include <string>  // std::string, std::to_string

#include "navlab/error.h"   // PluginError, ConfigError
#include "navlab/random.h"  // Rng: navlab's seeded random numbers

namespace navlab::template_env {

// Names inside an unnamed namespace are private to this file.
namespace {

constexpr double kPi = 3.141592653589793238462643383279502884;
// Start positions keep this far from the walls (pool units).
constexpr double kStartMargin = 0.5;

// Wraps an angle into (-pi, pi], the range StepInfo::heading promises.
double WrapAngle(double angle) {
  double a = std::remainder(angle, 2.0 * kPi);  // now in [-pi, pi]
  if (a <= -kPi) a += 2.0 * kPi;                // -pi becomes +pi
  return a;
}

}  // namespace

TemplateEnv::TemplateEnv(const ParamSet& params, const EnvContext& context)
    // Read every parameter once; the names match the specs in Describe().
    : size_(params.GetFloat("size")),
      step_size_(params.GetFloat("step_size")),
      turn_angle_(params.GetFloat("turn_angle")),
      goal_radius_(params.GetFloat("goal_radius")),
      goal_x_(params.GetFloat("goal_x")),
      goal_y_(params.GetFloat("goal_y")),
      // Ints are 64-bit in a ParamSet; the range in Describe() makes this
      // conversion safe.
      max_steps_(static_cast<int>(params.GetInt("max_steps"))),
      reward_goal_(params.GetFloat("reward_goal")),
      reward_step_(params.GetFloat("reward_step")) {
  // Checks that involve two parameters cannot be declared as ranges: test
  // them here and report through params.Invalid, which names the plugin,
  // the parameter and where the user set it. EDIT: your own checks.
  if (goal_radius_ > size_ / 4) {
    throw params.Invalid("goal_radius", "must be at most size / 4 (" +
                                            std::to_string(size_ / 4) + ")");
  }
  if (params.GetBool("random_goal")) {
    // A draw made once per trial (the same goal in every episode) comes
    // from the trial's "env" seed in EnvContext, never from Reset's seed.
    Rng rng(context.seed);
    goal_x_ = rng.Uniform(goal_radius_, size_ - goal_radius_);
    goal_y_ = rng.Uniform(goal_radius_, size_ - goal_radius_);
  } else {
    for (const char* name : {"goal_x", "goal_y"}) {
      const double v = params.GetFloat(name);
      if (v - goal_radius_ < 0.0 || v + goal_radius_ > size_) {
        throw params.Invalid(name,
                             "puts the goal (radius " +
                                 std::to_string(goal_radius_) +
                                 ") partly outside the field",
                             "use a value in [goal_radius, size - "
                             "goal_radius]");
      }
    }
  }

  // The spec: everything about this environment that never changes.
  spec_.name = "template_env";  // EDIT: must equal the plugin's name
  // The observation is [d0, c0]. Each element says what kind of value it is
  // so that encoders can normalise (continuous, with a range) or one-hot
  // encode (categorical, with a number of categories) without knowing us.
  spec_.observation.elements = {
      {"d0", ObservationElement::Kind::kContinuous, 0.0, size_ * std::sqrt(2.0),
       0},  // the diagonal is the longest view
      {"c0", ObservationElement::Kind::kCategorical, 0.0, 0.0, 4},
  };
  spec_.num_actions = 4;
  spec_.action_names = {"stay", "right", "left", "forward"};
  spec_.max_episode_steps = max_steps_;
  spec_.x_min = 0.0;
  spec_.x_max = size_;
  spec_.y_min = 0.0;
  spec_.y_max = size_;
  spec_.params = params;  // for privileged agents (the oracle reads some)
}

void TemplateEnv::Reset(uint64_t seed, StepResult& out) {
  // Every random draw of the episode comes from this one generator, seeded
  // with `seed`: the same seed always gives the same episode.
  Rng rng(seed);
  // Draw start positions until one is off the goal (goal_radius <= size / 4
  // leaves most of the field free, so this ends quickly).
  do {
    x_ = rng.Uniform(kStartMargin, size_ - kStartMargin);
    y_ = rng.Uniform(kStartMargin, size_ - kStartMargin);
  } while (std::hypot(x_ - goal_x_, y_ - goal_y_) < goal_radius_);
  heading_ = WrapAngle(rng.Uniform(-kPi, kPi));
  steps_ = 0;
  done_ = false;

  Observe(out);
  out.reward = 0.0;  // nothing happened yet
  out.terminated = false;
  out.truncated = false;
  out.info.collided = false;
}

void TemplateEnv::Step(int action, StepResult& out) {
  // The contract: no Step after the end of an episode without a Reset, and
  // only actions in [0, num_actions). Breaking it is a bug in the caller.
  if (done_) {
    throw PluginError("template_env: Step after the episode ended");
  }
  if (action < 0 || action >= spec_.num_actions) {
    throw PluginError("template_env: no action " + std::to_string(action));
  }
  ++steps_;

  // EDIT: your dynamics.
  bool collided = false;
  switch (action) {
    case kTurnRight:
      heading_ = WrapAngle(heading_ - turn_angle_);
      break;
    case kTurnLeft:
      heading_ = WrapAngle(heading_ + turn_angle_);
      break;
    case kForward: {
      const double nx = x_ + step_size_ * std::cos(heading_);
      const double ny = y_ + step_size_ * std::sin(heading_);
      // A move that would leave the field is refused: the agent stays.
      if (nx < 0.0 || nx > size_ || ny < 0.0 || ny > size_) {
        collided = true;
      } else {
        x_ = nx;
        y_ = ny;
      }
      break;
    }
    default:  // kStay
      break;
  }

  // The observation after the action, as Gymnasium does.
  Observe(out);
  out.info.collided = collided;
  // Two different ways for an episode to end; keep them apart:
  //  - terminated: the task is over (the goal is reached). A learning agent
  //    must not bootstrap: nothing comes after this state.
  //  - truncated: only the time limit cut the episode short. The state
  //    still has a future, and a learning agent bootstraps from it.
  out.terminated = out.info.on_platform;
  out.truncated = !out.terminated && steps_ >= max_steps_;
  out.reward = out.terminated ? reward_goal_ : reward_step_;
  done_ = out.terminated || out.truncated;
}

void TemplateEnv::Observe(StepResult& out) const {
  int wall = kEast;
  const double distance = DistanceAhead(&wall);
  // resize allocates only the first time; afterwards the vector keeps its
  // size and Step does not allocate.
  out.observation.resize(2);
  out.observation[0] = static_cast<float>(distance);
  out.observation[1] = static_cast<float>(wall);

  // Privileged information: for analysis, trajectories and scripted agents
  // (never for learning agents).
  out.info.x = x_;
  out.info.y = y_;
  out.info.heading = heading_;
  out.info.platform_present = true;
  out.info.platform_x = goal_x_;
  out.info.platform_y = goal_y_;
  out.info.platform_radius = goal_radius_;
  out.info.on_platform = std::hypot(x_ - goal_x_, y_ - goal_y_) < goal_radius_;
}

double TemplateEnv::DistanceAhead(int* wall) const {
  const double dx = std::cos(heading_);
  const double dy = std::sin(heading_);
  const double inf = std::numeric_limits<double>::infinity();
  // How far along the heading until x reaches a side wall (east or west),
  // and until y reaches the top or bottom wall; the nearer one is hit.
  const double tx = dx > 0.0 ? (size_ - x_) / dx : dx < 0.0 ? -x_ / dx : inf;
  const double ty = dy > 0.0 ? (size_ - y_) / dy : dy < 0.0 ? -y_ / dy : inf;
  if (tx < ty) {
    *wall = dx > 0.0 ? kEast : kWest;
    return tx;
  }
  *wall = dy > 0.0 ? kNorth : kSouth;
  return ty;
}

PluginDescriptor Describe() {
  PluginDescriptor d;
  d.name = "template_env";  // EDIT: the name used in experiment files
  d.kind = PluginKind::kEnv;
  d.summary =
      "Template: a square open field with a circular goal and one sight "
      "line; copy it to write an environment.";
  // Every parameter: name and default (the type follows from the helper),
  // unit ("" when it has none), allowed range, and one sentence of doc.
  // Values outside the range are rejected before the factory runs.
  // EDIT: your parameters; keep README.md's table in step.
  d.params = {
      FloatParam("size", 10.0)
          .Unit("pool units")
          .Range(2.0, 1000.0)
          .Doc("Side of the square field."),
      FloatParam("goal_x", 7.5)
          .Unit("pool units")
          .Min(0.0)
          .Doc("x of the goal centre (ignored when random_goal is true)."),
      FloatParam("goal_y", 7.5)
          .Unit("pool units")
          .Min(0.0)
          .Doc("y of the goal centre (ignored when random_goal is true)."),
      FloatParam("goal_radius", 1.0)
          .Unit("pool units")
          .Min(0.05)
          .Doc("Radius of the goal; at most size / 4."),
      BoolParam("random_goal", false)
          .Unit("")
          .Doc("Draw the goal centre once per trial from the trial's seed."),
      FloatParam("step_size", 1.0)
          .Unit("pool units")
          .Range(0.01, 100.0)
          .Doc("Distance covered by one forward action."),
      FloatParam("turn_angle", 0.2)
          .Unit("rad")
          .Range(0.01, kPi)
          .Doc("Rotation of one turn action."),
      IntParam("max_steps", 200)
          .Unit("steps")
          .Range(1, 1000000)
          .Doc("Time limit: the episode is truncated after this many steps."),
      FloatParam("reward_goal", 1.0)
          .Unit("")
          .Doc("Reward of the step that reaches the goal."),
      FloatParam("reward_step", -0.01)
          .Unit("")
          .Doc("Reward of every other step."),
  };
  // The factory: how the host makes an instance from resolved parameters.
  d.make_env = [](const ParamSet& params, const EnvContext& context) {
    return std::make_unique<TemplateEnv>(params, context);
  };
  return d;
}

}  // namespace navlab::template_env

// The library's one exported entry point. EDIT: the namespace.
NAVLAB_REGISTER_PLUGIN(navlab::template_env::Describe)
