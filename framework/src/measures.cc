#include "navlab/measures.h"

#include <fmt/format.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <iterator>
#include <limits>
#include <stdexcept>

#include "navlab/maze.h"

// Every rule and threshold below is stated, with its source, in
// docs/measures.md; keep the two in step.

namespace navlab::measures {
namespace {

using maze::kPi;
using maze::WrapAngle;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kDeg = kPi / 180.0;

// Zones (Rtrack): the wall zone is r >= 0.8 (r = radial distance / R); the
// goal corridor is +-20 degrees about the line from the start to the goal.
constexpr double kWallZone = 0.8;
constexpr double kCorridorHalfAngle = 20.0 * kDeg;
// The initial heading is taken at the first pose this far (in units of R)
// from the start.
constexpr double kHeadingDistance = 0.05;

// Stuck: the last kStuckWindow poses stay within one step length of the last
// one, and the heading is held (range <= kHeldRange) or spun one way
// (total turning >= kSpinMin, net >= kSpinNet of it).
constexpr int kStuckWindow = 50;
constexpr double kStillSlack = 1.0 + 1e-6;
constexpr double kHeldRange = 0.45;
constexpr double kSpinMin = kPi;
constexpr double kSpinNet = 0.8;

// Strategy thresholds (Garthe et al. 2009 as implemented in Rtrack's
// call_mwm_strategy_garthe), converted to units of R (the paper normalises
// distances to goals and centroid by the diameter, 2R).
constexpr double kDirectMeanAlpha = 25.0 * kDeg;
constexpr double kDirectEfficientAlpha = 15.0 * kDeg;
constexpr double kDirectEfficiency = 0.8;
constexpr double kFocalCentroid = 0.5;   // 0.25 diameters
constexpr double kFocalGoal = 0.36;      // 0.18 diameters
constexpr double kPersevOld = 0.5;       // 0.25 diameters
constexpr double kPersevCentroid = 0.4;  // 0.2 diameters
constexpr double kPersevGoal = 0.6;      // 0.3 diameters
constexpr double kDirectedOutside = 0.45;
constexpr double kDirectedGoal = 0.56;  // 0.28 diameters
constexpr double kChainingAnnulus = 0.5;
constexpr double kScanningCoverage = 0.7;
constexpr double kScanningWall = 0.75;
constexpr double kScanningCentre = 0.6;
constexpr double kThigmoWall = 0.65;
constexpr double kThigmoCentre = 0.58;
constexpr double kRandomCoverage = 0.35;
constexpr double kRandomWall = 0.8;

// The signed angle from direction (ux, uy) to direction (vx, vy), in
// [-pi, pi]; neither needs to be a unit vector.
double AngleBetween(double ux, double uy, double vx, double vy) {
  return std::atan2(ux * vy - uy * vx, ux * vx + uy * vy);
}

// sqrt rather than std::hypot: several per pose, and the coordinates are
// far from overflow.
double Norm(double dx, double dy) { return std::sqrt(dx * dx + dy * dy); }

struct Geometry {
  const ArenaGeometry& arena;
  bool has_scale;  // radius > 0
  bool has_wall;   // the shape is known and radius > 0

  // Distance from the centre: Euclidean, or Chebyshev in a square.
  double Radial(double x, double y) const {
    const double dx = x - arena.centre_x;
    const double dy = y - arena.centre_y;
    if (arena.shape == ArenaGeometry::Shape::kSquare) {
      return std::max(std::abs(dx), std::abs(dy));
    }
    return Norm(dx, dy);
  }
};

double Distance(double x, double y, const Disc& d) {
  return Norm(x - d.x, y - d.y);
}

// Quadrant of a pose: 0 target (|angle to the reference's polar angle| <=
// 45 deg), 1 left, 2 opposite (>= 135 deg), 3 right; -1 at the centre or when
// the reference is at the centre.
int Quadrant(double dx, double dy, double ref_dx, double ref_dy) {
  if ((dx == 0.0 && dy == 0.0) || (ref_dx == 0.0 && ref_dy == 0.0)) return -1;
  const double a = AngleBetween(ref_dx, ref_dy, dx, dy);
  const double abs_a = std::abs(a);
  if (abs_a <= kPi / 4) return 0;
  if (abs_a >= 3 * kPi / 4) return 2;
  return a > 0 ? 1 : 3;
}

// Sum over k = 0..K of |d0 - k L|, K the first k with d0 - k L < r: the
// distances to the goal of a straight swim from distance d0 at L per step,
// up to its first sample inside the disc.
double IdealSum(double d0, double r, double step) {
  if (d0 < r) return d0;
  const double k = std::floor((d0 - r) / step) + 1.0;
  return k * d0 - step * k * (k - 1.0) / 2.0 + std::abs(d0 - k * step);
}

Stuck ClassifyStuck(const Path& path, const EpisodeContext& c,
                    const Geometry& g, double step) {
  const size_t n_poses = path.x.size();
  if (c.success || n_poses < static_cast<size_t>(kStuckWindow)) {
    return Stuck::kNo;
  }
  const size_t first = n_poses - kStuckWindow;
  const size_t last = n_poses - 1;
  const double lx = path.x[last];
  const double ly = path.y[last];
  const double still = step * kStillSlack;
  for (size_t t = first; t < last; ++t) {
    if (Norm(path.x[t] - lx, path.y[t] - ly) > still) return Stuck::kNo;
  }
  // the heading, unwrapped over the window
  double h = 0.0, h_min = 0.0, h_max = 0.0, turned = 0.0;
  for (size_t t = first + 1; t <= last; ++t) {
    const double dh = WrapAngle(path.heading[t] - path.heading[t - 1]);
    h += dh;
    turned += std::abs(dh);
    h_min = std::min(h_min, h);
    h_max = std::max(h_max, h);
  }
  const bool held = h_max - h_min <= kHeldRange;
  const bool spinning = turned >= kSpinMin && std::abs(h) >= kSpinNet * turned;
  if (!held && !spinning) return Stuck::kNo;
  if (held && g.has_wall) {
    const double dx = lx - g.arena.centre_x;
    const double dy = ly - g.arena.centre_y;
    if (g.Radial(lx, ly) / g.arena.radius >= kWallZone) {
      // outward normal of the nearest wall
      double nx = dx, ny = dy;
      if (g.arena.shape == ArenaGeometry::Shape::kSquare) {
        if (std::abs(dx) >= std::abs(dy)) {
          nx = dx > 0 ? 1.0 : -1.0;
          ny = 0.0;
        } else {
          nx = 0.0;
          ny = dy > 0 ? 1.0 : -1.0;
        }
      }
      const double hl = path.heading[last];
      if (std::cos(hl) * nx + std::sin(hl) * ny > 0.0) return Stuck::kWall;
    }
  }
  return Stuck::kTurning;
}

// Path features the strategy cascade reads (docs/measures.md).
struct Features {
  double mean_alpha = kNaN;  // radians
  double efficiency = kNaN;  // share of moving steps with alpha < 15 deg
  double d_centroid = 0.0;   // mean distance to the centroid / R
  double d_goal = 0.0;       // mean distance to the platform / R
  double d_old = kNaN;       // mean distance to the reference / R
  double corridor_outside = kNaN;
  double annulus_share = 0.0;  // around the episode platform
  int annulus_quadrants = 0;   // quadrants the annulus poses fall in
  double coverage = 0.0;       // bounding box area / (2R)^2
  double wall_share = kNaN;
  double mean_radial = 0.0;  // mean r (radial distance / R)
};

Strategy Classify(const Features& f, const Geometry& g, bool reversal) {
  if (!g.has_scale) return Strategy::kUnclassified;
  if (f.mean_alpha < kDirectMeanAlpha && f.efficiency > kDirectEfficiency) {
    return Strategy::kDirect;
  }
  if (f.d_centroid < kFocalCentroid && f.d_goal < kFocalGoal) {
    return Strategy::kFocal;
  }
  if (reversal && f.d_old < kPersevOld && f.d_centroid < kPersevCentroid &&
      f.d_goal > kPersevGoal) {
    return Strategy::kPerseverance;
  }
  if (f.corridor_outside < kDirectedOutside && f.d_goal < kDirectedGoal) {
    return Strategy::kDirected;
  }
  if (f.annulus_share > kChainingAnnulus && f.annulus_quadrants == 4) {
    return Strategy::kChaining;
  }
  if (!g.has_wall) return Strategy::kUnclassified;
  if (f.coverage < kScanningCoverage && f.wall_share < kScanningWall &&
      f.mean_radial < kScanningCentre) {
    return Strategy::kScanning;
  }
  if (f.wall_share > kThigmoWall && f.mean_radial > kThigmoCentre) {
    return Strategy::kThigmotaxis;
  }
  if (f.coverage > kRandomCoverage && f.wall_share < kRandomWall) {
    return Strategy::kRandom;
  }
  return Strategy::kUnclassified;
}

}  // namespace

const char* StrategyName(Strategy strategy) {
  switch (strategy) {
    case Strategy::kDirect:
      return "direct";
    case Strategy::kFocal:
      return "focal";
    case Strategy::kDirected:
      return "directed";
    case Strategy::kChaining:
      return "chaining";
    case Strategy::kScanning:
      return "scanning";
    case Strategy::kThigmotaxis:
      return "thigmotaxis";
    case Strategy::kRandom:
      return "random";
    case Strategy::kPerseverance:
      return "perseverance";
    case Strategy::kUnclassified:
      break;
  }
  return "unclassified";
}

const char* StuckName(Stuck stuck) {
  switch (stuck) {
    case Stuck::kTurning:
      return "turning";
    case Stuck::kWall:
      return "wall";
    case Stuck::kNo:
      break;
  }
  return "no";
}

EpisodeMeasures Measure(const Path& path, const EpisodeContext& c) {
  const size_t n_poses = path.x.size();
  if (n_poses == 0 || path.y.size() != n_poses ||
      path.heading.size() != n_poses) {
    throw std::invalid_argument(fmt::format(
        "measures::Measure: the path's spans must have the same length >= 1 "
        "(x {}, y {}, heading {})",
        path.x.size(), path.y.size(), path.heading.size()));
  }
  const ArenaGeometry& arena = c.arena;
  const Geometry g{
      arena, arena.radius > 0.0,
      arena.radius > 0.0 && arena.shape != ArenaGeometry::Shape::kUnknown};
  const double big_r = arena.radius;
  const int n = static_cast<int>(n_poses) - 1;
  const double n_samples = static_cast<double>(n_poses);
  const Disc& goal = c.platform;
  const Disc& ref = c.reference;

  const double x0 = path.x[0];
  const double y0 = path.y[0];
  // start -> platform, for the corridor, the heading error and alpha
  const double gx = goal.x - x0;
  const double gy = goal.y - y0;
  const double d0 = Norm(gx, gy);
  const double corridor_length = d0 + goal.radius;
  const double tan_corridor = std::tan(kCorridorHalfAngle);
  // the reference's polar position, for quadrants and the annulus
  const double ref_dx = ref.x - arena.centre_x;
  const double ref_dy = ref.y - arena.centre_y;
  const double ref_radial = g.Radial(ref.x, ref.y);
  const double goal_radial = g.Radial(goal.x, goal.y);
  const double goal_dx = goal.x - arena.centre_x;
  const double goal_dy = goal.y - arena.centre_y;
  const double heading_distance = kHeadingDistance * big_r;

  EpisodeMeasures m;
  m.latency = n;
  m.initial_heading_error = kNaN;
  bool entered = false;
  double sum_goal = 0.0, sum_ref = 0.0, sum_radial = 0.0;
  double sum_x = 0.0, sum_y = 0.0;
  double x_min = x0, x_max = x0, y_min = y0, y_max = y0;
  double max_step = 0.0;
  int target = 0, opposite = 0, wall = 0, corridor = 0;
  int goal_annulus = 0;
  unsigned annulus_quadrants = 0;
  double sum_alpha = 0.0;
  int moving_steps = 0, efficient_steps = 0;
  bool was_in_ref = false, was_in_annulus = false;

  for (size_t t = 0; t < n_poses; ++t) {
    const double x = path.x[t];
    const double y = path.y[t];
    const double d_goal = Distance(x, y, goal);
    sum_goal += d_goal;
    if (!entered && goal.present && d_goal < goal.radius) {
      entered = true;
      m.latency = static_cast<int>(t);
    }
    const double d_ref = Distance(x, y, ref);
    sum_ref += d_ref;
    sum_x += x;
    sum_y += y;
    x_min = std::min(x_min, x);
    x_max = std::max(x_max, x);
    y_min = std::min(y_min, y);
    y_max = std::max(y_max, y);

    // reference disc and annulus entries
    const bool in_ref = d_ref < ref.radius;
    if (t > 0 && in_ref && !was_in_ref) ++m.platform_crossings;
    was_in_ref = in_ref;
    const double radial = g.Radial(x, y);
    const bool in_annulus = std::abs(radial - ref_radial) < ref.radius;
    if (t > 0 && in_annulus && !was_in_annulus) ++m.annulus_crossings;
    was_in_annulus = in_annulus;

    const double dx = x - arena.centre_x;
    const double dy = y - arena.centre_y;
    const int quadrant = Quadrant(dx, dy, ref_dx, ref_dy);
    if (quadrant == 0) ++target;
    if (quadrant == 2) ++opposite;
    if (std::abs(radial - goal_radial) < goal.radius) {
      ++goal_annulus;
      const int q = Quadrant(dx, dy, goal_dx, goal_dy);
      if (q >= 0) annulus_quadrants |= 1u << q;
    }
    if (g.has_scale) {
      sum_radial += radial / big_r;
      if (radial / big_r >= kWallZone) ++wall;
    }

    if (t == 0) continue;
    // corridor: Rtrack's triangle, extended to the platform's far edge
    const double vx = x - x0;
    const double vy = y - y0;
    if (d0 > 0.0) {
      const double along = (vx * gx + vy * gy) / d0;
      const double across = std::abs(gx * vy - gy * vx) / d0;
      if (along > 0.0 && along <= corridor_length &&
          across <= along * tan_corridor) {
        ++corridor;
      }
      if (std::isnan(m.initial_heading_error) && g.has_scale &&
          Norm(vx, vy) >= heading_distance) {
        m.initial_heading_error = std::abs(AngleBetween(gx, gy, vx, vy));
      }
    }
    // the step t-1 -> t: its length and alpha (its angle to the goal)
    const double px = path.x[t - 1];
    const double py = path.y[t - 1];
    const double sx = x - px;
    const double sy = y - py;
    const double step = Norm(sx, sy);
    m.path_length += step;
    max_step = std::max(max_step, step);
    const double tx = goal.x - px;
    const double ty = goal.y - py;
    if (step > 0.0 && (tx != 0.0 || ty != 0.0)) {
      const double alpha = std::abs(AngleBetween(tx, ty, sx, sy));
      sum_alpha += alpha;
      ++moving_steps;
      if (alpha < kDirectEfficientAlpha) ++efficient_steps;
    }
  }

  m.mean_distance_to_platform = sum_goal / n_samples;
  const double step = c.step_length > 0.0 ? c.step_length : max_step;
  m.cumulative_search_error =
      step > 0.0 ? sum_goal - IdealSum(d0, goal.radius, step) : kNaN;
  const bool has_angle = ref_dx != 0.0 || ref_dy != 0.0;
  m.target_quadrant_share = has_angle ? target / n_samples : kNaN;
  m.opposite_quadrant_share = has_angle ? opposite / n_samples : kNaN;
  m.wall_zone_share = g.has_wall ? wall / n_samples : kNaN;
  m.corridor_share =
      (n > 0 && d0 > 0.0) ? corridor / static_cast<double>(n) : kNaN;
  m.stuck = ClassifyStuck(path, c, g, step);

  if (g.has_scale && m.path_length > 0.0) {
    Features f;
    if (moving_steps > 0) {
      f.mean_alpha = sum_alpha / moving_steps;
      f.efficiency = efficient_steps / static_cast<double>(moving_steps);
    }
    const double cx = sum_x / n_samples;
    const double cy = sum_y / n_samples;
    double sum_centroid = 0.0;
    for (size_t t = 0; t < n_poses; ++t) {
      sum_centroid += Norm(path.x[t] - cx, path.y[t] - cy);
    }
    f.d_centroid = sum_centroid / n_samples / big_r;
    f.d_goal = m.mean_distance_to_platform / big_r;
    f.d_old = sum_ref / n_samples / big_r;
    f.corridor_outside = 1.0 - m.corridor_share;
    f.annulus_share = goal_annulus / n_samples;
    f.annulus_quadrants = std::popcount(annulus_quadrants);
    f.coverage = (x_max - x_min) * (y_max - y_min) / (4.0 * big_r * big_r);
    f.wall_share = m.wall_zone_share;
    f.mean_radial = sum_radial / n_samples;
    const bool reversal = Distance(goal.x, goal.y, ref) > ref.radius;
    m.strategy = Classify(f, g, reversal);
  }
  return m;
}

const std::vector<std::string>& MeasureColumns() {
  static const std::vector<std::string> columns = {
      "latency",
      "mean_distance_to_platform",
      "cumulative_search_error",
      "target_quadrant_share",
      "opposite_quadrant_share",
      "platform_crossings",
      "annulus_crossings",
      "wall_zone_share",
      "corridor_share",
      "initial_heading_error",
      "stuck",
      "strategy",
  };
  return columns;
}

namespace {
// Shortest round-trip text; NaN as "NaN", which pandas and R both read.
void AppendDouble(double v, std::string& row) {
  if (std::isnan(v)) {
    row += ",NaN";
  } else {
    fmt::format_to(std::back_inserter(row), ",{}", v);
  }
}
}  // namespace

void AppendMeasureCsv(const EpisodeMeasures& m, std::string& row) {
  fmt::format_to(std::back_inserter(row), ",{}", m.latency);
  AppendDouble(m.mean_distance_to_platform, row);
  AppendDouble(m.cumulative_search_error, row);
  AppendDouble(m.target_quadrant_share, row);
  AppendDouble(m.opposite_quadrant_share, row);
  fmt::format_to(std::back_inserter(row), ",{},{}", m.platform_crossings,
                 m.annulus_crossings);
  AppendDouble(m.wall_zone_share, row);
  AppendDouble(m.corridor_share, row);
  AppendDouble(m.initial_heading_error, row);
  row += ',';
  row += StuckName(m.stuck);
  row += ',';
  row += StrategyName(m.strategy);
}

}  // namespace navlab::measures
