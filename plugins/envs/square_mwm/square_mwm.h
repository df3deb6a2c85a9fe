// square_mwm: a square water maze with a poster on one wall, after the
// square arena of Liu & Borisyuk (arXiv 2306.01066), on the scale of the
// circular pool (side 20 = the pool's diameter) so the two are comparable.
//
// Only the arena lives here; the pose, actions, sight lines, step semantics,
// rewards, platform and start poses are the shared maze logic of
// navlab/maze.h.
#ifndef NAVLAB_PLUGINS_ENVS_SQUARE_MWM_SQUARE_MWM_H_
#define NAVLAB_PLUGINS_ENVS_SQUARE_MWM_SQUARE_MWM_H_

#include <algorithm>
#include <cmath>
#include <vector>

#include "navlab/maze.h"
#include "navlab/params.h"
#include "navlab/plugin.h"

namespace navlab::square_mwm {

// The four walls, counter-clockwise from north.
enum class Wall { kNorth = 0, kWest = 1, kSouth = 2, kEast = 3 };

// A square arena centred at the origin with walls at x, y = +-side/2. The
// wall has colour `wall_color` except a poster on one wall. The poster's
// position is a fraction along its wall measured from the wall's left end as
// seen from the centre facing that wall (north wall: from the west corner;
// east: from the north corner; south: from the east corner; west: from the
// south corner); it covers [center - width/2, center + width/2).
class SquareArena {
 public:
  SquareArena(double side, Wall poster_wall, double poster_center,
              double poster_width, int poster_color, int wall_color);
  // From the resolved parameters (side, poster_*, wall_color).
  static SquareArena FromParams(const ParamSet& params);

  maze::Hit Cast(double px, double py, double dx, double dy) const {
    // Slab method: the exit distance through each pair of parallel walls is
    // the larger of the two plane distances; the ray leaves through the
    // nearer pair. A zero component gives +-inf, so the other pair wins.
    const double ix = 1.0 / dx, iy = 1.0 / dy;
    const double tx = std::max((half_ - px) * ix, (-half_ - px) * ix);
    const double ty = std::max((half_ - py) * iy, (-half_ - py) * iy);
    if (tx <= ty) {
      // East or west wall; s runs from the wall's left end as seen from the
      // centre.
      const double y = py + tx * dy;
      const bool east = dx > 0.0;
      return {tx, ColorOn(east ? Wall::kEast : Wall::kWest,
                          east ? half_ - y : y + half_)};
    }
    const double x = px + ty * dx;
    const bool north = dy > 0.0;
    return {ty, ColorOn(north ? Wall::kNorth : Wall::kSouth,
                        north ? x + half_ : half_ - x)};
  }

  // The colour at distance `along` from the left end (as seen from the
  // centre) of `wall`.
  int ColorOn(Wall wall, double along) const {
    return wall == poster_wall_ && along >= poster_lo_ && along < poster_hi_
               ? poster_color_
               : wall_color_;
  }

  bool Inside(double x, double y, double margin) const {
    const double h = half_ - margin;
    return std::abs(x) < h && std::abs(y) < h;
  }
  double max_sight_distance() const { return side_ * std::sqrt(2.0); }
  double inscribed_radius() const { return half_; }
  int num_colors() const { return num_colors_; }
  ArenaGeometry geometry() const { return {ArenaGeometry::Shape::kSquare, 0.0, 0.0, half_}; }
  maze::Box bounds() const { return {-half_, half_, -half_, half_}; }

  double side() const { return side_; }

 private:
  double side_, half_;
  Wall poster_wall_;
  double poster_lo_, poster_hi_;  // along the wall, in world units
  int poster_color_, wall_color_, num_colors_;
};

// The plugin's parameters: the arena's, the shared maze parameters, and
// `preset`.
std::vector<ParamSpec> Params();
// "liu-borisyuk": the square-maze study's start, walls and step semantics.
std::vector<Preset> Presets();

// The square water maze.
class SquareMwm : public maze::MazeEnv<SquareArena> {
 public:
  SquareMwm(const ParamSet& params, const EnvContext& context);
};

// The plugin descriptor (name "square_mwm").
PluginDescriptor Describe();

}  // namespace navlab::square_mwm

#endif  // NAVLAB_PLUGINS_ENVS_SQUARE_MWM_SQUARE_MWM_H_
