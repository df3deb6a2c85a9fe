#include "square_mwm.h"

#include <memory>
#include <string>

namespace navlab::square_mwm {

SquareArena::SquareArena(double side, Wall poster_wall, double poster_center,
                         double poster_width, int poster_color, int wall_color)
    : side_(side),
      half_(side / 2),
      poster_wall_(poster_wall),
      poster_lo_((poster_center - poster_width / 2) * side),
      poster_hi_((poster_center + poster_width / 2) * side),
      poster_color_(poster_color),
      wall_color_(wall_color),
      num_colors_(std::max(poster_color, wall_color) + 1) {}

SquareArena SquareArena::FromParams(const ParamSet& params) {
  const std::string& name = params.GetString("poster_wall");
  Wall wall = Wall::kNorth;
  if (name == "west") {
    wall = Wall::kWest;
  } else if (name == "south") {
    wall = Wall::kSouth;
  } else if (name == "east") {
    wall = Wall::kEast;
  } else if (name != "north") {
    throw params.Invalid("poster_wall",
                         "must be \"north\", \"east\", \"south\" or \"west\"");
  }
  const double center = params.GetFloat("poster_center");
  const double width = params.GetFloat("poster_width");
  if (center - width / 2 < 0.0 || center + width / 2 > 1.0) {
    throw params.Invalid("poster_center",
                         "the poster (poster_center +- poster_width / 2) "
                         "runs past the end of its wall",
                         "keep poster_width / 2 <= poster_center <= 1 - "
                         "poster_width / 2");
  }
  return SquareArena(params.GetFloat("side"), wall, center, width,
                     static_cast<int>(params.GetInt("poster_color")),
                     static_cast<int>(params.GetInt("wall_color")));
}

std::vector<ParamSpec> Params() {
  std::vector<ParamSpec> specs = {
      FloatParam("side", 20.0)
          .Unit("pool units")
          .Min(0.1)
          .Doc("Side length of the square arena (20 = the circular pool's "
               "diameter)."),
      StringParam("poster_wall", "north")
          .Choices({"north", "east", "south", "west"})
          .Doc("The wall carrying the poster (north = +y)."),
      FloatParam("poster_center", 0.5)
          .Range(0.0, 1.0)
          .Doc("Centre of the poster as a fraction along its wall, from the "
               "wall's left end as seen from the arena centre."),
      FloatParam("poster_width", 1.0 / 6.0)
          .Range(0.0, 1.0)
          .Doc("Width of the poster as a fraction of the wall."),
      IntParam("poster_color", 1).Range(0, 255).Doc("Colour id of the poster."),
  };
  for (ParamSpec& spec : maze::MazeParams()) specs.push_back(std::move(spec));
  specs.push_back(StringParam("preset", "none")
                      .Choices({"none", "liu-borisyuk"})
                      .Doc("Named set of values applied before the explicit "
                           "ones: liu-borisyuk = random start, stop at the "
                           "wall, standard dynamics, step_size 20/30."));
  return specs;
}

std::vector<Preset> Presets() {
  Preset liu;
  liu.name = "liu-borisyuk";
  liu.doc =
      "The square-maze study (Liu & Borisyuk, arXiv 2306.01066): uniform "
      "random start pose, the agent stops at the wall, observation after "
      "every action, forward step 10 px of a 300 px arena.";
  liu.values = {
      {"start", std::string("random")},
      {"wall_behavior", std::string("stop")},
      {"dynamics", std::string("standard")},
      {"step_size", 20.0 / 30.0},
  };
  return {liu};
}

SquareMwm::SquareMwm(const ParamSet& params, const EnvContext& context)
    : MazeEnv("square_mwm", SquareArena::FromParams(params), params, context) {}

PluginDescriptor Describe() {
  PluginDescriptor d;
  d.name = "square_mwm";
  d.kind = PluginKind::kEnv;
  d.summary =
      "Square water maze with a poster on one wall and sight lines (after "
      "Liu & Borisyuk 2023).";
  d.params = Params();
  d.presets = Presets();
  d.make_env = [](const ParamSet& params, const EnvContext& context) {
    return std::make_unique<SquareMwm>(params, context);
  };
  return d;
}

}  // namespace navlab::square_mwm

NAVLAB_REGISTER_PLUGIN(navlab::square_mwm::Describe)
