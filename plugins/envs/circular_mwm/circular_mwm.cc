#include "circular_mwm.h"

#include <memory>

namespace navlab::circular_mwm {

CircleArena::CircleArena(double radius, double landmark_start,
                         double landmark_fraction, int landmark_color,
                         int wall_color)
    : radius_(radius),
      r2_(radius * radius),
      start_x_(std::cos(landmark_start)),
      start_y_(std::sin(landmark_start)),
      end_x_(std::cos(landmark_start + maze::kTwoPi * landmark_fraction)),
      end_y_(std::sin(landmark_start + maze::kTwoPi * landmark_fraction)),
      empty_(landmark_fraction <= 0.0),
      full_(landmark_fraction >= 1.0),
      major_(landmark_fraction > 0.5),
      landmark_color_(landmark_color),
      wall_color_(wall_color),
      num_colors_(std::max(landmark_color, wall_color) + 1) {}

CircleArena CircleArena::FromParams(const ParamSet& params) {
  return CircleArena(params.GetFloat("radius"),
                     params.GetFloat("landmark_start"),
                     params.GetFloat("landmark_fraction"),
                     static_cast<int>(params.GetInt("landmark_color")),
                     static_cast<int>(params.GetInt("wall_color")));
}

std::vector<ParamSpec> Params() {
  std::vector<ParamSpec> specs = {
      FloatParam("radius", 10.0)
          .Unit("pool units")
          .Min(0.1)
          .Doc("Radius of the pool."),
      FloatParam("landmark_start", 0.0)
          .Unit("rad")
          .Range(0.0, maze::kTwoPi)
          .Doc("Polar angle where the landmark arc starts; it extends "
               "counter-clockwise from there."),
      FloatParam("landmark_fraction", 0.125)
          .Range(0.0, 1.0)
          .Doc("Share of the circumference covered by the landmark arc."),
      IntParam("landmark_color", 1)
          .Range(0, 255)
          .Doc("Colour id of the landmark arc."),
  };
  for (ParamSpec& spec : maze::MazeParams()) specs.push_back(std::move(spec));
  return specs;
}

CircularMwm::CircularMwm(const ParamSet& params, const EnvContext& context)
    : MazeEnv("circular_mwm", CircleArena::FromParams(params), params,
              context) {}

PluginDescriptor Describe() {
  PluginDescriptor d;
  d.name = "circular_mwm";
  d.kind = PluginKind::kEnv;
  d.summary =
      "Circular Morris water maze with a landmark arc and sight lines "
      "(Eggen & Strumke 2024).";
  d.params = Params();
  d.make_env = [](const ParamSet& params, const EnvContext& context) {
    return std::make_unique<CircularMwm>(params, context);
  };
  return d;
}

}  // namespace navlab::circular_mwm

NAVLAB_REGISTER_PLUGIN(navlab::circular_mwm::Describe)
