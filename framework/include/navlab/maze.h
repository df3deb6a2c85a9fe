// Shared logic of the water-maze environments (circular_mwm, square_mwm).
//
// A maze is an arena (the only part that differs between mazes: inside test,
// ray casting against the wall, wall colour, size) plus everything written
// once here: the agent's pose, the four actions, the sight lines, the two step
// semantics ("paper-code" and "standard"), the rewards, the platform, the
// start-pose options, the wall behaviours and the common parameters.
//
// Conventions: x right, y up, origin at the arena centre; headings in radians
// counter-clockwise from +x, reported in (-pi, pi]. Sight line i of n points
// at heading + (i / (n - 1) - 1/2) * field_of_view (n = 1: straight ahead).
// The observation is interleaved [d0, c0, d1, c1, ...]: the distance to the
// wall along each line and the wall's colour id at the hit point.
//
// Writing a maze:
//
//   struct MyArena {             // satisfies navlab::maze::Arena
//     Hit Cast(double px, double py, double dx, double dy) const;
//     bool Inside(double x, double y, double margin) const;
//     double max_sight_distance() const;
//     double inscribed_radius() const;
//     int num_colors() const;
//     Box bounds() const;
//   };
//   class MyMaze : public navlab::maze::MazeEnv<MyArena> { ... };
//
// MazeEnv is a template on the arena so that the per-ray work is inlined: one
// virtual call per Reset or Step, none per ray. Reset and Step do not allocate
// once the caller's StepResult has its final size.
#ifndef NAVLAB_MAZE_H_
#define NAVLAB_MAZE_H_

#include <cmath>
#include <concepts>
#include <cstdint>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "navlab/environment.h"
#include "navlab/error.h"
#include "navlab/export.h"
#include "navlab/params.h"
#include "navlab/plugin.h"
#include "navlab/random.h"

namespace navlab::maze {

inline constexpr double kPi = 3.141592653589793238462643383279502884;
inline constexpr double kTwoPi = 2.0 * kPi;

// The actions, in the order of EnvSpec::action_names.
enum Action : int {
  kStay = 0,       // do nothing
  kTurnRight = 1,  // heading - turn_angle
  kTurnLeft = 2,   // heading + turn_angle
  kForward = 3,    // move step_size along the heading
};
inline constexpr int kNumActions = 4;

// How Step orders counting, moving and observing (see the README of
// circular_mwm for the exact rules).
enum class Dynamics {
  kPaperCode,  // as the published code: time-out terminal, stale observations
  kStandard,   // Gymnasium-style: observation after the action, truncation
};

// What a forward move into the wall does.
enum class WallBehavior {
  kReject,  // the move is refused: the agent stays where it was
  kStop,    // the agent moves up to wall_margin short of the wall
};

// Where an episode starts.
enum class StartMode {
  kBoundary,  // start_radius_fraction of the way to the wall, random angle
  kAngles,    // the same, at an angle drawn from start_angles
  kRandom,    // uniform position and heading
  kSequence,  // the next of start_angles, in order, cycling (a lab's fixed
              // release sequence); the count restarts with the instance
};

// Which way a boundary start (kBoundary, kAngles, kSequence) faces.
enum class StartFacing { kCentre, kWall };

// The agent's pose: position in world units and heading in (-pi, pi].
struct Pose {
  double x = 0.0;
  double y = 0.0;
  double heading = 0.0;
};

// The result of casting one sight line: distance to the wall along the line
// and the colour id of the wall at the hit point.
struct Hit {
  double distance = 0.0;
  int color = 0;
};

// An axis-aligned box, for EnvSpec's bounds and random start positions.
struct Box {
  double x_min = 0.0, x_max = 0.0, y_min = 0.0, y_max = 0.0;
};

// The arena-specific geometry of a maze. All methods are called in the hot
// loop: keep them small and inline.
template <typename A>
concept Arena = requires(const A& arena, double v) {
  // Casts the ray from (px, py), strictly inside, along the unit vector
  // (dx, dy) against the wall.
  { arena.Cast(v, v, v, v) } -> std::same_as<Hit>;
  // Whether (x, y) is strictly inside the arena shrunk by `margin` >= 0 (the
  // set of points farther than `margin` from the wall).
  { arena.Inside(v, v, v) } -> std::same_as<bool>;
  // The largest possible sight-line distance (the upper bound of d_i).
  { arena.max_sight_distance() } -> std::convertible_to<double>;
  // Radius of the largest circle around the origin inside the arena.
  { arena.inscribed_radius() } -> std::convertible_to<double>;
  // Number of colour ids (the largest id + 1).
  { arena.num_colors() } -> std::convertible_to<int>;
  // The arena's shape, for the measures and the exports.
  { arena.geometry() } -> std::same_as<ArenaGeometry>;
  // The arena's bounding box.
  { arena.bounds() } -> std::same_as<Box>;
};

// Wraps an angle into (-pi, pi].
inline double WrapAngle(double angle) {
  double a = std::remainder(angle, kTwoPi);  // [-pi, pi]
  if (a <= -kPi) a += kTwoPi;
  return a;
}

// The resolved common parameters of a maze. The member defaults are the
// parameter defaults (the paper's values).
struct NAVLAB_API MazeConfig {
  // The platform: random per trial in the band [min, max] around the centre
  // (drawn from platform_seed, or the trial's env seed when it is < 0), or
  // fixed at (platform_x, platform_y); then rotated by platform_rotation
  // about the centre. Absent (a probe trial): no escape, its site remains.
  double platform_radius = 0.75;
  bool platform_fixed = false;
  double platform_x = 0.0;
  double platform_y = 0.0;
  double platform_min_distance = 0.5;
  double platform_max_distance = 5.0;
  int64_t platform_seed = -1;
  double platform_rotation = 0.0;
  bool platform_present = true;
  // Senses and moves.
  int num_sight_lines = 12;
  double field_of_view = 1.0;
  double step_size = 1.0;
  double turn_angle = 0.2;
  int max_steps = 500;
  // Rewards.
  double reward_platform = 1.0;
  double reward_collision = -0.3;
  double reward_step = -0.0003;
  // Start pose.
  StartMode start = StartMode::kBoundary;
  StartFacing start_facing = StartFacing::kCentre;
  double start_radius_fraction = 0.99;
  std::vector<double> start_angles = {kPi / 2, 0.0, -kPi / 2, kPi};
  double start_margin = 0.1;
  // Step semantics and walls.
  Dynamics dynamics = Dynamics::kPaperCode;
  WallBehavior wall_behavior = WallBehavior::kReject;
  double wall_margin = 0.01;
  int wall_color = 0;
};

// The parameters every maze declares, identically: the platform, the sight
// lines, the moves, the rewards, the start pose, the dynamics, the walls and
// `wall_color`. A maze appends its arena's own parameters.
NAVLAB_API std::vector<ParamSpec> MazeParams();

// Reads the common parameters from `params` and checks the rules that involve
// several of them and no arena; throws ConfigError (ParamSet::Invalid).
NAVLAB_API MazeConfig ReadMazeConfig(const ParamSet& params);

// {"stay", "right", "left", "forward"}.
NAVLAB_API std::vector<std::string> ActionNames();

// The observation layout: d0, c0, d1, c1, ... with d_i in [0, max_distance]
// and c_i categorical with `num_colors` ids.
NAVLAB_API ObservationSpec MakeObservationSpec(int num_sight_lines,
                                               double max_distance,
                                               int num_colors);

// The platform's centre under `config`: fixed, or drawn from
// `config.platform_seed` (or `trial_env_seed` when that is < 0), then rotated
// by `config.platform_rotation` about the arena centre.
NAVLAB_API std::pair<double, double> PlatformCentre(const MazeConfig& config,
                                                    uint64_t trial_env_seed);

// What the arena-dependent checks need to know about an arena.
struct ArenaFacts {
  bool platform_inside = true;  // a fixed platform's disc is inside
  bool room_for_start = true;   // the arena shrunk by start_margin is not empty
  double inscribed_radius = 0.0;
};

// Checks the arena-dependent rules: a fixed platform lies inside the arena, a
// random one cannot overlap the wall, the random start has room. Throws
// ConfigError.
NAVLAB_API void CheckMazeConfig(const MazeConfig& config,
                                const ArenaFacts& facts,
                                const ParamSet& params);

template <Arena A>
void CheckMazeConfig(const A& arena, const MazeConfig& config,
                     const ParamSet& params) {
  ArenaFacts facts;
  if (config.platform_fixed) {
    // a fixed platform never depends on the seed
    const auto [x, y] = PlatformCentre(config, 0);
    facts.platform_inside = arena.Inside(x, y, config.platform_radius);
  }
  facts.room_for_start = arena.Inside(0.0, 0.0, config.start_margin);
  facts.inscribed_radius = arena.inscribed_radius();
  CheckMazeConfig(config, facts, params);
}

// Throws the error for a misuse of Step: after the end of an episode (or
// before the first Reset) when `action` is in range, else for the action.
[[noreturn]] NAVLAB_API void ThrowBadStep(const std::string& env, int action);

// An environment made of an arena and the shared maze logic.
template <Arena A>
class MazeEnv : public Environment {
 public:
  // `name` is the plugin name; `params` the resolved parameters (common and
  // arena); `context.seed` drives the random platform position.
  MazeEnv(std::string name, A arena, const ParamSet& params,
          const EnvContext& context)
      : arena_(std::move(arena)), config_(ReadMazeConfig(params)) {
    CheckMazeConfig(arena_, config_, params);
    paper_code_ = config_.dynamics == Dynamics::kPaperCode;

    const Box box = arena_.bounds();
    spec_.name = std::move(name);
    spec_.observation =
        MakeObservationSpec(config_.num_sight_lines,
                            arena_.max_sight_distance(), arena_.num_colors());
    spec_.num_actions = kNumActions;
    spec_.action_names = ActionNames();
    spec_.max_episode_steps = config_.max_steps;
    spec_.x_min = box.x_min;
    spec_.x_max = box.x_max;
    spec_.y_min = box.y_min;
    spec_.y_max = box.y_max;
    spec_.arena = arena_.geometry();
    spec_.step_length = config_.step_size;
    spec_.params = params;

    // Sight-line offsets, once: each ray is then the heading's (cos, sin)
    // rotated by the offset's, with no trig per ray.
    const int n = config_.num_sight_lines;
    ray_cos_.resize(n);
    ray_sin_.resize(n);
    for (int i = 0; i < n; ++i) {
      const double offset =
          n == 1 ? 0.0
                 : (static_cast<double>(i) / static_cast<double>(n - 1) - 0.5) *
                       config_.field_of_view;
      ray_cos_[i] = std::cos(offset);
      ray_sin_[i] = std::sin(offset);
    }

    const auto [px, py] = PlatformCentre(config_, context.seed);
    platform_x_ = px;
    platform_y_ = py;
    platform_present_ = config_.platform_present;
    platform_r2_ = config_.platform_radius * config_.platform_radius;
  }

  const EnvSpec& spec() const final { return spec_; }

  // Between episodes only the release sequence's position carries over
  // (Reset re-seeds every draw of an episode).
  void SaveState(StateWriter& out) const final { out.Put("resets", resets_); }
  void LoadState(const StateReader& in) final { in.Get("resets", resets_); }

  void Reset(uint64_t seed, StepResult& out) final {
    Rng rng(seed);
    Pose pose;
    switch (config_.start) {
      case StartMode::kBoundary:
        pose = FacingCentre(rng.Uniform(0.0, kTwoPi));
        break;
      case StartMode::kAngles: {
        const auto k = rng.UniformInt(config_.start_angles.size());
        pose = FacingCentre(config_.start_angles[k]);
        break;
      }
      case StartMode::kSequence:
        pose = FacingCentre(
            config_.start_angles[resets_ % config_.start_angles.size()]);
        break;
      case StartMode::kRandom:
        pose = RandomPose(rng);
        break;
    }
    if (config_.start_facing == StartFacing::kWall &&
        config_.start != StartMode::kRandom) {
      pose.heading = WrapAngle(pose.heading + kPi);
    }
    ++resets_;
    SetPose(pose);
    steps_ = 0;
    done_ = false;
    Observe(x_, y_, cos_, sin_, out);
    out.reward = 0.0;
    out.terminated = false;
    out.truncated = false;
    FillInfo(false, out.info);
  }

  void Step(int action, StepResult& out) final {
    if (done_ || static_cast<unsigned>(action) >= kNumActions) [[unlikely]] {
      ThrowBadStep(spec_.name, done_ ? 0 : action);
    }
    if (paper_code_) {
      StepPaperCode(action, out);
    } else {
      StepStandard(action, out);
    }
  }

  // The current pose.
  Pose pose() const { return {x_, y_, heading_}; }

  // Places the agent (for tests, trace replay and scripted set-ups); the
  // heading is wrapped into (-pi, pi]. Does not touch the step counter.
  void SetPose(const Pose& pose) {
    x_ = pose.x;
    y_ = pose.y;
    heading_ = WrapAngle(pose.heading);
    cos_ = std::cos(heading_);
    sin_ = std::sin(heading_);
  }

  // Writes the observation seen from `pose` into `out` (2 * num_sight_lines
  // values). The position must be strictly inside the arena.
  void ObserveAt(const Pose& pose, std::span<float> out) const {
    CastAll(pose.x, pose.y, std::cos(pose.heading), std::sin(pose.heading),
            out.data());
  }

  // Number of Step calls since the last Reset.
  int steps() const { return steps_; }

  double platform_x() const { return platform_x_; }
  double platform_y() const { return platform_y_; }
  const A& arena() const { return arena_; }
  const MazeConfig& config() const { return config_; }

 private:
  // Paper-code order: count first (a time-out applies no action), then act;
  // on a collision or a success the observation is the one from before.
  void StepPaperCode(int action, StepResult& out) {
    ++steps_;
    if (steps_ >= config_.max_steps) {
      Observe(x_, y_, cos_, sin_, out);
      Finish(0.0, true, false, false, out);
      return;
    }
    const double x0 = x_, y0 = y_, c0 = cos_, s0 = sin_;
    if (Apply(action)) {
      Observe(x0, y0, c0, s0, out);
      Finish(config_.reward_collision, false, false, true, out);
    } else if (OnPlatform()) {
      Observe(x0, y0, c0, s0, out);
      Finish(config_.reward_platform, true, false, false, out);
    } else {
      Observe(x_, y_, cos_, sin_, out);
      Finish(config_.reward_step, false, false, false, out);
    }
  }

  // Standard order: act, observe the result, count; the time limit
  // truncates.
  void StepStandard(int action, StepResult& out) {
    const bool collided = Apply(action);
    ++steps_;
    Observe(x_, y_, cos_, sin_, out);
    if (OnPlatform()) {
      Finish(config_.reward_platform, true, false, collided, out);
    } else {
      Finish(collided ? config_.reward_collision : config_.reward_step, false,
             steps_ >= config_.max_steps, collided, out);
    }
  }

  // Applies `action` to the pose; returns whether it hit the wall.
  bool Apply(int action) {
    switch (action) {
      case kTurnRight:
        Turn(-config_.turn_angle);
        return false;
      case kTurnLeft:
        Turn(config_.turn_angle);
        return false;
      case kForward: {
        const double nx = x_ + config_.step_size * cos_;
        const double ny = y_ + config_.step_size * sin_;
        if (arena_.Inside(nx, ny, 0.0)) [[likely]] {
          x_ = nx;
          y_ = ny;
          return false;
        }
        if (config_.wall_behavior == WallBehavior::kStop) {
          const double t =
              arena_.Cast(x_, y_, cos_, sin_).distance - config_.wall_margin;
          const double sx = x_ + t * cos_, sy = y_ + t * sin_;
          // The margin along the heading keeps the stop point strictly
          // inside a convex arena; the test guards against rounding.
          if (t > 0.0 && arena_.Inside(sx, sy, 0.0)) {
            x_ = sx;
            y_ = sy;
          }
        }
        return true;
      }
      default:
        return false;
    }
  }

  void Turn(double delta) {
    heading_ += delta;
    // turn_angle <= pi, so one correction wraps into (-pi, pi].
    if (heading_ > kPi) {
      heading_ -= kTwoPi;
    } else if (heading_ <= -kPi) {
      heading_ += kTwoPi;
    }
    cos_ = std::cos(heading_);
    sin_ = std::sin(heading_);
  }

  bool OnPlatform() const {
    if (!platform_present_) return false;
    const double dx = x_ - platform_x_, dy = y_ - platform_y_;
    return dx * dx + dy * dy < platform_r2_;
  }

  // At start_radius_fraction of the way from the centre to the wall along
  // `angle`, facing the centre.
  Pose FacingCentre(double angle) const {
    const double ux = std::cos(angle), uy = std::sin(angle);
    const double r =
        config_.start_radius_fraction * arena_.Cast(0.0, 0.0, ux, uy).distance;
    Pose pose;
    pose.x = r * ux;
    pose.y = r * uy;
    pose.heading = WrapAngle(angle + kPi);
    return pose;
  }

  // Uniform over the arena shrunk by start_margin, off the platform by the
  // same margin; uniform heading.
  Pose RandomPose(Rng& rng) const {
    const Box box = arena_.bounds();
    const double keep_out = config_.platform_radius + config_.start_margin;
    for (int attempt = 0; attempt < 1000000; ++attempt) {
      const double x = rng.Uniform(box.x_min, box.x_max);
      const double y = rng.Uniform(box.y_min, box.y_max);
      const double dx = x - platform_x_, dy = y - platform_y_;
      if (arena_.Inside(x, y, config_.start_margin) &&
          dx * dx + dy * dy >= keep_out * keep_out) {
        return {x, y, WrapAngle(rng.Uniform(-kPi, kPi))};
      }
    }
    // Only reachable when the platform covers nearly all the free space.
    throw Error("no room for a random start off the platform");
  }

  void Observe(double x, double y, double c, double s, StepResult& out) const {
    const size_t size = 2 * ray_cos_.size();
    if (out.observation.size() != size) out.observation.resize(size);
    CastAll(x, y, c, s, out.observation.data());
  }

  void CastAll(double x, double y, double c, double s, float* out) const {
    const size_t n = ray_cos_.size();
    for (size_t i = 0; i < n; ++i) {
      const double dx = c * ray_cos_[i] - s * ray_sin_[i];
      const double dy = s * ray_cos_[i] + c * ray_sin_[i];
      const Hit hit = arena_.Cast(x, y, dx, dy);
      out[2 * i] = static_cast<float>(hit.distance);
      out[2 * i + 1] = static_cast<float>(hit.color);
    }
  }

  void Finish(double reward, bool terminated, bool truncated, bool collided,
              StepResult& out) {
    out.reward = reward;
    out.terminated = terminated;
    out.truncated = truncated;
    done_ = terminated || truncated;
    FillInfo(collided, out.info);
  }

  void FillInfo(bool collided, StepInfo& info) const {
    info.x = x_;
    info.y = y_;
    info.heading = heading_;
    info.collided = collided;
    info.on_platform = OnPlatform();
    info.platform_present = platform_present_;
    info.platform_x = platform_x_;
    info.platform_y = platform_y_;
    info.platform_radius = config_.platform_radius;
  }

  A arena_;
  MazeConfig config_;
  EnvSpec spec_;
  bool paper_code_ = true;
  std::vector<double> ray_cos_, ray_sin_;  // per sight line
  double platform_x_ = 0.0, platform_y_ = 0.0, platform_r2_ = 0.0;
  bool platform_present_ = true;
  uint64_t resets_ = 0;  // Reset calls, for StartMode::kSequence
  // The pose, with the heading's cos and sin cached for the rays.
  double x_ = 0.0, y_ = 0.0, heading_ = 0.0, cos_ = 1.0, sin_ = 0.0;
  int steps_ = 0;
  bool done_ = true;  // no Step before the first Reset
};

}  // namespace navlab::maze

#endif  // NAVLAB_MAZE_H_
