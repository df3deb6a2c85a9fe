// The environment interface.
//
// It follows the Gymnasium / dm_env contract: Reset(seed) starts an episode,
// Step(action) advances it and reports the observation, the reward, and two
// separate end flags: `terminated` (the task ended: the platform was reached;
// no bootstrapping past it) and `truncated` (a time limit cut the episode
// short: the value of the next state still counts). Keep the two apart all the
// way into the replay buffer.
//
// For speed, the caller owns the StepResult and the environment fills it in
// place: after the first call its vectors have their final size and no step
// allocates.
#ifndef NAVLAB_ENVIRONMENT_H_
#define NAVLAB_ENVIRONMENT_H_

#include <cstdint>
#include <string>
#include <vector>

#include "navlab/export.h"
#include "navlab/params.h"
#include "navlab/state.h"

namespace navlab {

// What one observation element means. Encoders use it to normalise and to
// one-hot encode without knowing the environment.
struct NAVLAB_API ObservationElement {
  enum class Kind { kContinuous, kCategorical };
  std::string name;  // "d0", "c0", ...
  Kind kind = Kind::kContinuous;
  // Continuous: the closed range the value lies in. Categorical: the value is
  // an integer id in [0, num_categories).
  double low = 0.0;
  double high = 1.0;
  int num_categories = 0;
};

// The layout of an observation vector (an environment's output, or an
// encoder's output).
struct NAVLAB_API ObservationSpec {
  std::vector<ObservationElement> elements;
  int size() const { return static_cast<int>(elements.size()); }
};

// The arena's geometry, for the water-maze measures (navlab/measures.h) and
// the exports to tracking tools. Quadrants, zones and the wall ring are taken
// around (centre_x, centre_y).
struct NAVLAB_API ArenaGeometry {
  enum class Shape {
    kUnknown,  // no measures that need the wall (wall zone, strategies)
    kCircle,   // a pool of radius `radius`
    kSquare,   // an axis-aligned square of half side `radius`
  };
  Shape shape = Shape::kUnknown;
  double centre_x = 0.0;
  double centre_y = 0.0;
  double radius = 0.0;  // world units
};

// "circle", "square", "unknown".
NAVLAB_API const char* ShapeName(ArenaGeometry::Shape shape);

// A static description of an environment instance.
struct NAVLAB_API EnvSpec {
  std::string name;  // the plugin name
  ObservationSpec observation;
  int num_actions = 0;
  std::vector<std::string> action_names;  // one per action, for outputs
  // Upper bound on the number of Step calls in one episode.
  int max_episode_steps = 0;
  // Discount-free scale facts for analysis and agents that need them: the
  // arena's bounding box in world units.
  double x_min = 0.0, x_max = 0.0, y_min = 0.0, y_max = 0.0;
  // The arena's shape, for analysis (measures, exports).
  ArenaGeometry arena;
  // The farthest one step can move the agent, in world units (the speed of
  // the ideal path of the search-error measure); 0 if unknown.
  double step_length = 0.0;
  // The environment's resolved parameters (for privileged agents and
  // analysis; learning agents should not read them).
  ParamSet params;
};

// Privileged information about the state after a reset or a step. Learning
// agents must not use it; scripted baselines and analysis may.
struct NAVLAB_API StepInfo {
  // Pose: position in world units (x right, y up) and heading in radians,
  // counter-clockwise from +x, in (-pi, pi].
  double x = 0.0;
  double y = 0.0;
  double heading = 0.0;
  // The last action hit a wall (the move was rejected or cut short).
  bool collided = false;
  // The agent stands on the platform (inside its circle).
  bool on_platform = false;
  // The platform: whether there is one this episode (probe trials remove it),
  // its centre and radius.
  bool platform_present = true;
  double platform_x = 0.0;
  double platform_y = 0.0;
  double platform_radius = 0.0;
};

// The outcome of a reset or a step.
struct NAVLAB_API StepResult {
  std::vector<float> observation;  // spec().observation.size() values
  double reward = 0.0;             // 0 after a reset
  bool terminated = false;         // task ended: no bootstrap
  bool truncated = false;          // time limit: bootstrap
  StepInfo info;

  bool done() const { return terminated || truncated; }
};

class NAVLAB_API Environment {
 public:
  virtual ~Environment() = default;

  // The observation layout, the number of actions and the episode limit.
  // Constant for the lifetime of the instance.
  virtual const EnvSpec& spec() const = 0;

  // Starts an episode. `seed` drives every random draw of the episode (the
  // start pose); the same seed gives the same episode. Per-trial draws (the
  // platform position) come from the seed given to the factory instead.
  virtual void Reset(uint64_t seed, StepResult& out) = 0;

  // Applies `action` (in [0, spec().num_actions)) and writes the outcome.
  // Must not be called after an episode ended without a Reset in between.
  virtual void Step(int action, StepResult& out) = 0;

  // Resuming an interrupted run (navlab/state.h): SaveState writes, at an
  // episode boundary, everything later episodes depend on (counters
  // that run across episodes, such as a release sequence's position, and
  // any random stream not re-seeded by Reset);
  // LoadState restores it into an instance built afresh with the same
  // parameters and seeds, after which it must behave exactly as the saved
  // one would have, bit for bit. The defaults throw NotResumableError (the
  // runner then reruns the trial from its start on resume); a plugin that
  // keeps nothing between episodes overrides both with empty bodies.
  virtual void SaveState(StateWriter& out) const;
  virtual void LoadState(const StateReader& in);
};

}  // namespace navlab

#endif  // NAVLAB_ENVIRONMENT_H_
