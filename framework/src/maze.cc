#include "navlab/maze.h"

#include <fmt/format.h>

#include <string>
#include <vector>

namespace navlab::maze {

std::vector<ParamSpec> MazeParams() {
  const MazeConfig d;  // the defaults live in one place: MazeConfig
  return {
      FloatParam("platform_radius", d.platform_radius)
          .Unit("pool units")
          .Min(0.01)
          .Doc("Radius of the hidden platform."),
      FloatArrayParam("platform_position", {})
          .Unit("pool units")
          .Lengths({0, 2})
          .Doc("Fixed platform centre [x, y]; empty = platform_polar, or "
               "random per trial (angle ~ U(0, 2pi), distance ~ "
               "U(platform_min_distance, platform_max_distance)) from "
               "platform_seed."),
      FloatArrayParam("platform_polar", {})
          .Lengths({0, 2})
          .Doc("Fixed platform centre in polar form [angle (rad, "
               "counter-clockwise from +x), distance from the centre (pool "
               "units)]; exclusive with platform_position. The landmark arc "
               "of circular_mwm starts at angle 0."),
      IntParam("platform_seed", d.platform_seed)
          .Range(-1, 9.0e15)
          .Doc("Random platform: the seed of its draw; -1 = the trial's env "
               "seed (one platform per trial seed, as the paper). A fixed "
               "value lets trials with different seeds share a platform."),
      FloatParam("platform_rotation", d.platform_rotation)
          .Unit("rad")
          .Range(-kTwoPi, kTwoPi)
          .Doc("Rotates the platform (fixed or drawn) about the arena "
               "centre, counter-clockwise: pi moves it to the opposite "
               "quadrant (a reversal phase)."),
      BoolParam("platform_present", d.platform_present)
          .Doc("false removes the platform (a probe trial): nothing ends the "
               "episode but the step limit; its site is still reported."),
      FloatParam("platform_min_distance", d.platform_min_distance)
          .Unit("pool units")
          .Min(0.0)
          .Doc("Random platform: smallest distance of its centre from the "
               "arena centre."),
      FloatParam("platform_max_distance", d.platform_max_distance)
          .Unit("pool units")
          .Min(0.0)
          .Doc("Random platform: largest distance of its centre from the "
               "arena centre."),
      IntParam("num_sight_lines", d.num_sight_lines)
          .Range(1, 1024)
          .Doc("Number of sight lines, spread evenly over the field of view "
               "(both edges included)."),
      FloatParam("field_of_view", d.field_of_view)
          .Unit("rad")
          .Range(0.0, kTwoPi)
          .Doc("Angle between the first and the last sight line, centred on "
               "the heading."),
      FloatParam("step_size", d.step_size)
          .Unit("pool units")
          .Min(0.001)
          .Doc("Distance covered by one forward action."),
      FloatParam("turn_angle", d.turn_angle)
          .Unit("rad")
          .Range(0.0, kPi)
          .Doc("Rotation of one turn action (right = clockwise)."),
      IntParam("max_steps", d.max_steps)
          .Unit("steps")
          .Range(1, 1e9)
          .Doc("Episode limit in Step calls (paper-code: the last call "
               "applies no action and ends the episode as terminal)."),
      FloatParam("reward_platform", d.reward_platform)
          .Doc("Reward of the step that reaches the platform."),
      FloatParam("reward_collision", d.reward_collision)
          .Doc("Reward of a forward step into the wall."),
      FloatParam("reward_step", d.reward_step)
          .Doc("Reward of every other step."),
      StringParam("start", "boundary")
          .Choices({"boundary", "angles", "sequence", "random"})
          .Doc("Start pose: boundary = random angle near the wall; angles = "
               "one of start_angles drawn at random (default N, E, S, W "
               "release points); sequence = start_angles in order, cycling "
               "(a fixed release sequence, restarting with each phase); "
               "random = uniform position and heading."),
      StringParam("start_facing", "centre")
          .Choices({"centre", "wall"})
          .Doc("boundary/angles/sequence start: face the centre or the "
               "wall."),
      FloatParam("start_radius_fraction", d.start_radius_fraction)
          .Range(0.0, 1.0)
          .Doc("boundary/angles start: fraction of the distance from the "
               "centre to the wall, along the start angle (must be < 1)."),
      FloatArrayParam("start_angles", d.start_angles)
          .Unit("rad")
          .Doc("angles/sequence start: the start angles (from the centre); "
               "default N, E, S, W."),
      FloatParam("start_margin", d.start_margin)
          .Unit("pool units")
          .Min(0.0)
          .Doc("random start: smallest distance from the wall and from the "
               "platform's edge."),
      StringParam("dynamics", "paper-code")
          .Choices({"paper-code", "standard"})
          .Doc("Step semantics: paper-code = as the published code (time-out "
               "terminal, observation from before the move on success or "
               "collision); standard = observation after the action, "
               "time-out truncates."),
      StringParam("wall_behavior", "reject")
          .Choices({"reject", "stop"})
          .Doc("Forward into the wall: reject = stay in place; stop = move "
               "up to wall_margin short of the wall."),
      FloatParam("wall_margin", d.wall_margin)
          .Unit("pool units")
          .Min(0.0)
          .Doc("stop behaviour: distance, along the heading, short of the "
               "wall at which the agent stops."),
      IntParam("wall_color", d.wall_color)
          .Range(0, 255)
          .Doc("Colour id of the plain wall."),
  };
}

MazeConfig ReadMazeConfig(const ParamSet& p) {
  MazeConfig c;
  c.platform_radius = p.GetFloat("platform_radius");
  const std::vector<double> position = p.GetFloatArray("platform_position");
  if (position.size() == 2) {
    c.platform_fixed = true;
    c.platform_x = position[0];
    c.platform_y = position[1];
  } else if (!position.empty()) {
    throw p.Invalid("platform_position", "must be [] or [x, y]");
  }
  const std::vector<double> polar = p.GetFloatArray("platform_polar");
  if (polar.size() == 2) {
    if (c.platform_fixed) {
      throw p.Invalid("platform_polar", "is set together with platform_position",
                      "give the fixed platform one way: platform_position = "
                      "[x, y] or platform_polar = [angle, distance]");
    }
    if (polar[1] < 0.0) {
      throw p.Invalid("platform_polar", "has a negative distance",
                      "[angle in rad, distance >= 0 from the centre]");
    }
    c.platform_fixed = true;
    c.platform_x = polar[1] * std::cos(polar[0]);
    c.platform_y = polar[1] * std::sin(polar[0]);
  } else if (!polar.empty()) {
    throw p.Invalid("platform_polar", "must be [] or [angle, distance]");
  }
  c.platform_seed = p.GetInt("platform_seed");
  c.platform_rotation = p.GetFloat("platform_rotation");
  c.platform_present = p.GetBool("platform_present");
  c.platform_min_distance = p.GetFloat("platform_min_distance");
  c.platform_max_distance = p.GetFloat("platform_max_distance");
  if (!c.platform_fixed && c.platform_min_distance > c.platform_max_distance) {
    throw p.Invalid("platform_min_distance",
                    "is larger than platform_max_distance");
  }
  c.num_sight_lines = static_cast<int>(p.GetInt("num_sight_lines"));
  c.field_of_view = p.GetFloat("field_of_view");
  c.step_size = p.GetFloat("step_size");
  c.turn_angle = p.GetFloat("turn_angle");
  c.max_steps = static_cast<int>(p.GetInt("max_steps"));
  c.reward_platform = p.GetFloat("reward_platform");
  c.reward_collision = p.GetFloat("reward_collision");
  c.reward_step = p.GetFloat("reward_step");

  const std::string& start = p.GetString("start");
  if (start == "boundary") {
    c.start = StartMode::kBoundary;
  } else if (start == "angles") {
    c.start = StartMode::kAngles;
  } else if (start == "sequence") {
    c.start = StartMode::kSequence;
  } else if (start == "random") {
    c.start = StartMode::kRandom;
  } else {
    throw p.Invalid("start", "must be \"boundary\", \"angles\", "
                             "\"sequence\" or \"random\"");
  }
  c.start_facing = p.GetString("start_facing") == "wall" ? StartFacing::kWall
                                                          : StartFacing::kCentre;
  c.start_radius_fraction = p.GetFloat("start_radius_fraction");
  if (c.start != StartMode::kRandom && !(c.start_radius_fraction < 1.0)) {
    throw p.Invalid("start_radius_fraction",
                    "must be < 1: the agent would start on the wall");
  }
  c.start_angles = p.GetFloatArray("start_angles");
  if ((c.start == StartMode::kAngles || c.start == StartMode::kSequence) &&
      c.start_angles.empty()) {
    throw p.Invalid("start_angles", fmt::format("is empty but start = \"{}\"", start),
                    "give at least one angle, e.g. [1.5708, 0.0]");
  }
  c.start_margin = p.GetFloat("start_margin");

  const std::string& dynamics = p.GetString("dynamics");
  if (dynamics == "paper-code") {
    c.dynamics = Dynamics::kPaperCode;
  } else if (dynamics == "standard") {
    c.dynamics = Dynamics::kStandard;
  } else {
    throw p.Invalid("dynamics", "must be \"paper-code\" or \"standard\"");
  }
  const std::string& wall = p.GetString("wall_behavior");
  if (wall == "reject") {
    c.wall_behavior = WallBehavior::kReject;
  } else if (wall == "stop") {
    c.wall_behavior = WallBehavior::kStop;
  } else {
    throw p.Invalid("wall_behavior", "must be \"reject\" or \"stop\"");
  }
  c.wall_margin = p.GetFloat("wall_margin");
  c.wall_color = static_cast<int>(p.GetInt("wall_color"));
  return c;
}

void CheckMazeConfig(const MazeConfig& config, const ArenaFacts& facts,
                     const ParamSet& params) {
  const double r = config.platform_radius;
  if (config.platform_fixed && !facts.platform_inside) {
    const auto [x, y] = PlatformCentre(config, 0);
    const char* key = config.platform_rotation != 0.0 ? "platform_rotation"
                      : params.GetFloatArray("platform_polar").empty()
                          ? "platform_position"
                          : "platform_polar";
    throw params.Invalid(
        key,
        fmt::format("puts the platform at [{}, {}] with radius {}, which does "
                    "not lie inside the arena",
                    x, y, r),
        "the whole platform disc must be strictly inside the wall; leave "
        "platform_position = [] for a random platform");
  }
  if (!config.platform_fixed &&
      config.platform_max_distance + r > facts.inscribed_radius) {
    throw params.Invalid(
        "platform_max_distance",
        fmt::format("platform_max_distance + platform_radius = {} exceeds "
                    "the arena's inscribed radius {}",
                    config.platform_max_distance + r, facts.inscribed_radius),
        "a random platform could overlap the wall; lower "
        "platform_max_distance or platform_radius");
  }
  if (config.start == StartMode::kRandom && !facts.room_for_start) {
    throw params.Invalid("start_margin",
                         "leaves no room inside the arena for a random start",
                         "start_margin must be smaller than the distance from "
                         "the centre to the wall");
  }
  if (config.wall_behavior == WallBehavior::kStop &&
      config.wall_margin >= facts.inscribed_radius) {
    throw params.Invalid("wall_margin", "is larger than the arena");
  }
}

std::pair<double, double> PlatformCentre(const MazeConfig& config,
                                         uint64_t trial_env_seed) {
  double x = config.platform_x, y = config.platform_y;
  if (!config.platform_fixed) {
    // Per-trial draw: never the episode's seed.
    Rng rng(config.platform_seed >= 0
                ? DeriveSeed(static_cast<uint64_t>(config.platform_seed),
                             "platform")
                : trial_env_seed);
    const double angle = rng.Uniform(0.0, kTwoPi);
    const double distance = rng.Uniform(config.platform_min_distance,
                                        config.platform_max_distance);
    x = distance * std::cos(angle);
    y = distance * std::sin(angle);
  }
  if (config.platform_rotation != 0.0) {
    const double c = std::cos(config.platform_rotation);
    const double s = std::sin(config.platform_rotation);
    return {c * x - s * y, s * x + c * y};
  }
  return {x, y};
}

void ThrowBadStep(const std::string& env, int action) {
  if (action < 0 || action >= kNumActions) {
    throw Error(fmt::format("{}: action {} is out of range [0, {})", env,
                            action, kNumActions));
  }
  throw Error(fmt::format(
      "{}: Step called after the episode ended (or before the first Reset); "
      "call Reset first",
      env));
}

std::vector<std::string> ActionNames() {
  return {"stay", "right", "left", "forward"};
}

ObservationSpec MakeObservationSpec(int num_sight_lines, double max_distance,
                                    int num_colors) {
  ObservationSpec spec;
  spec.elements.reserve(2 * static_cast<size_t>(num_sight_lines));
  for (int i = 0; i < num_sight_lines; ++i) {
    ObservationElement d;
    d.name = fmt::format("d{}", i);
    d.kind = ObservationElement::Kind::kContinuous;
    d.low = 0.0;
    d.high = max_distance;
    spec.elements.push_back(std::move(d));
    ObservationElement c;
    c.name = fmt::format("c{}", i);
    c.kind = ObservationElement::Kind::kCategorical;
    c.low = 0.0;
    c.high = static_cast<double>(num_colors - 1);
    c.num_categories = num_colors;
    spec.elements.push_back(std::move(c));
  }
  return spec;
}

}  // namespace navlab::maze
