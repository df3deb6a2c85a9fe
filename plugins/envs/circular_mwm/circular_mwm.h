// circular_mwm: the circular Morris water maze of Eggen & Strumke (arXiv
// 2410.12820): a pool of radius R with one landmark arc on its wall.
//
// Only the arena lives here; the pose, actions, sight lines, step semantics,
// rewards, platform and start poses are the shared maze logic of
// navlab/maze.h.
#ifndef NAVLAB_PLUGINS_ENVS_CIRCULAR_MWM_CIRCULAR_MWM_H_
#define NAVLAB_PLUGINS_ENVS_CIRCULAR_MWM_CIRCULAR_MWM_H_

#include <algorithm>
#include <cmath>
#include <vector>

#include "navlab/maze.h"
#include "navlab/params.h"
#include "navlab/plugin.h"

namespace navlab::circular_mwm {

// A circular pool centred at the origin. The wall has colour `wall_color`
// except the landmark arc [landmark_start, landmark_start + 2 pi fraction)
// (polar angles, counter-clockwise), which has `landmark_color`.
class CircleArena {
 public:
  CircleArena(double radius, double landmark_start, double landmark_fraction,
              int landmark_color, int wall_color);
  // From the resolved parameters (radius, landmark_*, wall_color).
  static CircleArena FromParams(const ParamSet& params);

  maze::Hit Cast(double px, double py, double dx, double dy) const {
    // |p + t d|^2 = R^2 with |d| = 1: t = -b + sqrt(b^2 - c), the positive
    // root since p is inside (c < 0).
    const double b = px * dx + py * dy;
    const double c = px * px + py * py - r2_;
    const double t = std::sqrt(std::max(b * b - c, 0.0)) - b;
    return {t, ColorAt(px + t * dx, py + t * dy)};
  }

  // The colour of the wall at point (x, y) on it, from cross products with
  // the arc's end directions instead of atan2: the point is past the start
  // when cross(start, p) >= 0 and before the end when cross(p, end) > 0.
  int ColorAt(double x, double y) const {
    const bool after_start = start_x_ * y - start_y_ * x >= 0.0;
    const bool before_end = x * end_y_ - y * end_x_ > 0.0;
    // An arc up to pi long is the intersection of the two half-planes, a
    // longer one their union; bit operations keep the ray loop branch-free.
    const bool in = ((after_start & before_end) |
                     (major_ & (after_start | before_end)) | full_) &
                    !empty_;
    return in ? landmark_color_ : wall_color_;
  }

  bool Inside(double x, double y, double margin) const {
    const double r = radius_ - margin;
    return r > 0.0 && x * x + y * y < r * r;
  }
  double max_sight_distance() const { return 2.0 * radius_; }
  double inscribed_radius() const { return radius_; }
  int num_colors() const { return num_colors_; }
  ArenaGeometry geometry() const { return {ArenaGeometry::Shape::kCircle, 0.0, 0.0, radius_}; }
  maze::Box bounds() const { return {-radius_, radius_, -radius_, radius_}; }

  double radius() const { return radius_; }

 private:
  double radius_, r2_;
  double start_x_, start_y_, end_x_, end_y_;  // unit vectors of the arc ends
  bool empty_, full_, major_;  // the arc's shape, from landmark_fraction
  int landmark_color_, wall_color_, num_colors_;
};

// The plugin's parameters: the arena's, then the shared maze parameters.
std::vector<ParamSpec> Params();

// The circular water maze.
class CircularMwm : public maze::MazeEnv<CircleArena> {
 public:
  CircularMwm(const ParamSet& params, const EnvContext& context);
};

// The plugin descriptor (name "circular_mwm").
PluginDescriptor Describe();

}  // namespace navlab::circular_mwm

#endif  // NAVLAB_PLUGINS_ENVS_CIRCULAR_MWM_CIRCULAR_MWM_H_
