// template_env: a minimal but complete navlab environment, written to be
// copied. A square open field with a circular goal; the agent sees along
// one sight line (how far the wall ahead is, and which wall it is) and uses
// the water-maze actions: stay, turn right, turn left, forward.
//
// To make your own environment, copy this folder (see README.md), rename
// `template_env` / `TemplateEnv`, then change the parts marked "EDIT".
//
// C++ reminders for readers new to it: a `class` bundles data and the
// functions working on it; `: public Environment` means "is an
// Environment" (it promises to provide the functions Environment declares);
// `override` marks such a promised function; a name ending in `_` is a
// member variable (it lives as long as the object).
#ifndef NAVLAB_PLUGINS_ENVS_TEMPLATE_ENV_H_
#define NAVLAB_PLUGINS_ENVS_TEMPLATE_ENV_H_

#include <cstdint>

#include "navlab/environment.h"  // Environment, EnvSpec, StepResult
#include "navlab/params.h"       // ParamSet: the resolved parameters
#include "navlab/plugin.h"       // PluginDescriptor, EnvContext

// Everything of this plugin lives in its own namespace, so names cannot
// clash with other plugins. EDIT: rename with the folder.
namespace navlab::template_env {

// The actions, by number. The runner and the agents only see the numbers;
// the names are for output files (EnvSpec::action_names).
enum Action : int {
  kStay = 0,
  kTurnRight = 1,  // heading - turn_angle (clockwise)
  kTurnLeft = 2,   // heading + turn_angle (counter-clockwise)
  kForward = 3,    // step_size along the heading
};

// The colour ids of the observation's categorical element: which wall the
// sight line hits.
enum Wall : int { kEast = 0, kNorth = 1, kWest = 2, kSouth = 3 };

class TemplateEnv : public Environment {
 public:
  // Called by the plugin's factory (see Describe in template_env.cc) with
  // the user's parameters, already checked against their declared ranges,
  // and the trial's seed for draws made once per trial. Throws ConfigError
  // (through ParamSet::Invalid) for combinations the ranges cannot express.
  TemplateEnv(const ParamSet& params, const EnvContext& context);

  // The fixed facts: observation layout, number of actions, episode limit.
  const EnvSpec& spec() const override { return spec_; }

  // Starts an episode at a start pose drawn from `seed`.
  void Reset(uint64_t seed, StepResult& out) override;

  // Applies one action and reports what happened.
  void Step(int action, StepResult& out) override;

  // Resuming an interrupted run (navlab/state.h): save and restore what
  // carries from one episode to the next. Reset re-seeds every draw of an
  // episode and the goal comes from the factory's seed, so nothing does
  // here; an environment counting episodes (a release sequence) would save
  // the count with out.Put("resets", resets_) and restore it with
  // in.Get("resets", resets_).
  void SaveState(StateWriter&) const override {}
  void LoadState(const StateReader&) override {}

 private:
  // Writes the observation and the privileged info for the current pose.
  void Observe(StepResult& out) const;
  // Distance from (x_, y_) along the heading to the wall, and which wall.
  double DistanceAhead(int* wall) const;

  // Parameters, read once in the constructor (units as in the README).
  double size_;  // side of the square; the field is [0, size] x [0, size]
  double step_size_;
  double turn_angle_;
  double goal_radius_;
  double goal_x_;
  double goal_y_;
  int max_steps_;
  double reward_goal_;
  double reward_step_;

  EnvSpec spec_;

  // The state of the running episode.
  double x_ = 0.0;
  double y_ = 0.0;
  double heading_ = 0.0;  // radians, counter-clockwise from +x, (-pi, pi]
  int steps_ = 0;         // Step calls since Reset
  bool done_ = true;      // no episode running (before the first Reset)
};

// The plugin's description: name, kind, parameters and factory. The host
// reads it through the entry point; tests call it directly.
PluginDescriptor Describe();

}  // namespace navlab::template_env

#endif  // NAVLAB_PLUGINS_ENVS_TEMPLATE_ENV_H_
