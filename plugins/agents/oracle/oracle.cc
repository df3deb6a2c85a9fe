#include "oracle.h"

#include <cmath>
#include <memory>
#include <string>
#include <variant>

#include "navlab/error.h"

namespace navlab::oracle {

namespace {

constexpr double kPi = 3.141592653589793238462643383279502884;
constexpr double kAuto = -1.0;
constexpr double kFallbackTolerance = 0.1;  // rad, without a turn_angle

// A positive float parameter `name` of the environment, or 0 if it has none.
double EnvFloat(const EnvSpec* env, const char* name) {
  if (env == nullptr || !env->params.Has(name)) return 0.0;
  const double* v = std::get_if<double>(&env->params.Get(name));
  return v != nullptr && *v > 0.0 ? *v : 0.0;
}

}  // namespace

double ResolveHeadingTolerance(const ParamSet& params, const EnvSpec* env) {
  const double value = params.GetFloat("heading_tolerance");
  const double turn = EnvFloat(env, "turn_angle");
  if (value == kAuto) return turn > 0.0 ? 0.5 * turn : kFallbackTolerance;
  if (value <= 0.0) {
    throw params.Invalid("heading_tolerance", "must be > 0, or -1 for auto");
  }
  // Below half a turn there are errors that no number of turns brings within
  // the tolerance: the oracle would turn back and forth in place.
  if (turn > 0.0 && value < 0.5 * turn) {
    throw params.Invalid("heading_tolerance",
                         "is smaller than half the environment's turn_angle (" +
                             std::to_string(turn) +
                             " rad), so the oracle could turn back and "
                             "forth forever",
                         "use -1 (auto) or a value >= turn_angle / 2");
  }
  return value;
}

OracleAgent::OracleAgent(const ParamSet& params, const AgentContext& context)
    : geometry_{ResolveHeadingTolerance(params, context.env),
                EnvFloat(context.env, "step_size"),
                EnvFloat(context.env, "turn_angle")} {
  if (context.env == nullptr || context.env->num_actions < 4) {
    throw PluginError(
        "oracle: needs an environment with the four water-maze actions "
        "(stay, turn right, turn left, forward)");
  }
}

void OracleAgent::BeginEpisode(int episode) {
  (void)episode;
  walking_ = false;
}

int OracleAgent::Act(std::span<const float> observation, const StepInfo& info) {
  (void)observation;
  const int action = Choose(info, geometry_, walking_);
  if (action != kStay) walking_ = action == kForward;
  return action;
}

int OracleAgent::Choose(const StepInfo& info, const Geometry& g, bool walking) {
  if (!info.platform_present || info.on_platform) return kStay;
  const double dx = info.platform_x - info.x;
  const double dy = info.platform_y - info.y;
  // Signed error to the centre's bearing, in [-pi, pi]: positive means the
  // platform is to the left.
  const double error =
      std::remainder(std::atan2(dy, dx) - info.heading, 2.0 * kPi);
  const double abs_error = std::abs(error);
  const int toward = error > 0.0 ? kTurnLeft : kTurnRight;
  const double r = info.platform_radius;
  const double distance = std::hypot(dx, dy);

  // The line ahead leads onto the platform: walk on, however far from the
  // centre it passes. The disc is shrunk so that every chord through it is
  // at least one step long: no step jumps across the platform.
  double half_width = 0.0;
  if (g.step_size > 0.0 && 0.5 * g.step_size < r) {
    const double reachable =
        std::sqrt(r * r - 0.25 * g.step_size * g.step_size);
    half_width = distance > reachable ? std::asin(reachable / distance) : kPi;
  }
  if (abs_error <= half_width) return kForward;

  if (g.turn_angle > 0.0) {
    // Within a step of the platform a line that misses it carries the agent
    // past: line up first, when the turns are fine enough to.
    const bool near = g.step_size > 0.0 && distance - r < g.step_size;
    if (near && half_width >= 0.5 * g.turn_angle) return toward;
    // The platform's bearing usually lies between two reachable headings,
    // and walking along either makes the error grow. Turning as soon as it
    // exceeds the tolerance would zig-zag between the two; instead keep the
    // heading until one turn lines the agent up with the platform.
    if (walking) {
      const bool one_turn_lines_up =
          std::abs(abs_error - g.turn_angle) <= half_width;
      return one_turn_lines_up || abs_error > g.turn_angle ? toward : kForward;
    }
  }
  // Starting out or turning: turn until the error is within the tolerance.
  return abs_error <= g.heading_tolerance ? kForward : toward;
}

PluginDescriptor Describe() {
  PluginDescriptor d;
  d.name = "oracle";
  d.kind = PluginKind::kAgent;
  d.summary =
      "Scripted: walks straight to the platform using privileged state (the "
      "lower bound of escape latency).";
  d.params = {
      FloatParam("heading_tolerance", kAuto)
          .Unit("rad")
          .Range(-1.0, kPi)
          .Doc("Largest error between heading and platform bearing at which "
               "the oracle walks on rather than turning; -1 = auto: half the "
               "environment's turn_angle, else 0.1 rad."),
  };
  d.make_agent = [](const ParamSet& params, const AgentContext& context) {
    return std::make_unique<OracleAgent>(params, context);
  };
  return d;
}

}  // namespace navlab::oracle

NAVLAB_REGISTER_PLUGIN(navlab::oracle::Describe)
