// Water-maze measures of one episode, computed from the pose at every step.
//
// The runner calls Measure for every episode of every trial (for any
// environment whose EnvSpec describes its arena and whose StepInfo reports
// the platform) and writes the result as columns of episodes.csv
// (MeasureColumns / AppendMeasureCsv). Definitions, units and references of
// every measure: docs/measures.md. The zones follow Rtrack and Pathfinder
// (../shared/REFERENCE.md section 5): radial distances are normalised by the
// arena radius R (circle: distance from the centre / R; square: Chebyshev
// distance from the centre / half side).
//
// Two platforms enter: the episode's own (`platform`: where the escape is,
// or its empty site in a probe) and the acquisition platform (`reference`:
// the platform of the trial's first phase). Quadrants, platform crossings
// and the annulus are taken around the reference, so that a probe after a
// reversal shows perseverance at the old site.
#ifndef NAVLAB_MEASURES_H_
#define NAVLAB_MEASURES_H_

#include <span>
#include <string>
#include <vector>

#include "navlab/environment.h"
#include "navlab/export.h"

namespace navlab::measures {

// A platform disc and whether it is there this episode.
struct NAVLAB_API Disc {
  double x = 0.0;
  double y = 0.0;
  double radius = 0.0;
  bool present = true;
};

// What Measure needs besides the path.
struct NAVLAB_API EpisodeContext {
  ArenaGeometry arena;
  Disc platform;   // this episode's platform (its site when absent)
  Disc reference;  // the acquisition platform
  // The farthest one step moves (EnvSpec::step_length); the ideal path of
  // cumulative_search_error swims at this speed. 0: the episode's largest
  // per-step displacement is used.
  double step_length = 0.0;
  // The episode ended on the platform (the runner's `success`).
  bool success = false;
};

// Search strategies (Garthe, Behr & Kempermann 2009, PLoS One 4:e5464), by
// the rule cascade of docs/measures.md.
enum class Strategy {
  kDirect,        // direct path
  kFocal,         // focal search (around the platform)
  kDirected,      // directed search (inside the corridor)
  kChaining,      // circling at the platform's distance from the centre
  kScanning,      // sweeping the centre
  kThigmotaxis,   // along the wall
  kRandom,        // random search (covers the pool)
  kPerseverance,  // focal search at the reference after a reversal
  kUnclassified,  // none of the above, no swim, or no arena scale
};

// "direct", "focal", "directed", "chaining", "scanning", "thigmotaxis",
// "random", "perseverance", "unclassified".
NAVLAB_API const char* StrategyName(Strategy strategy);

// How a failed episode got stuck (the paper's "rotating back and forth"),
// if it did: at its end it stopped moving and holds or spins its heading
// (the rule of docs/measures.md).
enum class Stuck {
  kNo,
  kTurning,  // stuck, but not pressing against the wall
  kWall,     // stuck in the wall zone, heading into the wall
};

// "no", "turning", "wall".
NAVLAB_API const char* StuckName(Stuck stuck);

// The measures of one episode (exact definitions: docs/measures.md). Shares
// are fractions in [0, 1] of the n + 1 poses (start included) unless stated;
// distances are world units; angles radians. NaN marks a measure that is
// undefined for this episode (e.g. the wall zone of an arena of unknown
// shape).
struct NAVLAB_API EpisodeMeasures {
  // Steps until the first pose strictly inside the platform disc (0 if the
  // start is inside); n if the platform is absent or never reached.
  int latency = 0;
  // Sum of the n segment lengths.
  double path_length = 0.0;
  // Gallagher proximity: mean distance of the poses to the platform centre.
  double mean_distance_to_platform = 0.0;
  // Sum of the poses' distances to the platform centre minus the same sum
  // for the ideal straight swim (world units x samples).
  double cumulative_search_error = 0.0;
  // Poses within +-45 deg (polar angle about the arena centre) of the
  // reference, resp. of the opposite direction.
  double target_quadrant_share = 0.0;
  double opposite_quadrant_share = 0.0;
  // Entries into the reference disc, present or not.
  int platform_crossings = 0;
  // Entries into the ring through the reference, as wide as the reference.
  int annulus_crossings = 0;
  // Poses with radial distance >= 0.8 R (thigmotaxis).
  double wall_zone_share = 0.0;
  // Poses after the start inside the +-20 deg corridor from the start to the
  // platform (a share of the n poses after the start).
  double corridor_share = 0.0;
  // Angle in [0, pi] between the first swim direction and the platform.
  double initial_heading_error = 0.0;
  Stuck stuck = Stuck::kNo;
  Strategy strategy = Strategy::kUnclassified;
};

// A path: the pose before the first step and after every step (n + 1 poses
// for an episode of n steps). The three spans have the same length >= 1.
struct NAVLAB_API Path {
  std::span<const double> x;
  std::span<const double> y;
  std::span<const double> heading;
};

// Computes every measure in O(n). Does not allocate. Throws
// std::invalid_argument when the spans differ in length or are empty.
NAVLAB_API EpisodeMeasures Measure(const Path& path,
                                   const EpisodeContext& context);

// The episodes.csv columns, in order: "latency", "mean_distance_to_platform",
// ..., "stuck", "strategy" (path_length is already a runner column and is not
// repeated).
NAVLAB_API const std::vector<std::string>& MeasureColumns();

// Appends ",v1,v2,..." for MeasureColumns() to `row`: floats with the
// shortest text that reads back to the same double, NaN as "NaN" (pandas and
// R read it), enums by name (StuckName, StrategyName).
NAVLAB_API void AppendMeasureCsv(const EpisodeMeasures& m, std::string& row);

}  // namespace navlab::measures

#endif  // NAVLAB_MEASURES_H_
