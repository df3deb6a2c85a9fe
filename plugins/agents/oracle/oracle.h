// The oracle: a scripted agent that reads the privileged StepInfo (its pose
// and the platform's centre) and heads straight for the platform. Its escape
// latency is the lower bound that learning agents are compared against.
//
// It assumes the water-maze actions: 0 stay, 1 turn right (heading - turn),
// 2 turn left (heading + turn), 3 forward.
#ifndef NAVLAB_PLUGINS_AGENTS_ORACLE_H_
#define NAVLAB_PLUGINS_AGENTS_ORACLE_H_

#include <span>

#include "navlab/agent.h"
#include "navlab/params.h"
#include "navlab/plugin.h"

namespace navlab::oracle {

enum Action : int {
  kStay = 0,
  kTurnRight = 1,
  kTurnLeft = 2,
  kForward = 3,
};

// At the start of an episode it turns toward the platform centre, the
// shorter way round, until the heading error (to the centre's bearing) is
// within the tolerance, then walks. Refinements keep it close to the
// shortest path with discrete turns: it walks on whenever the line ahead
// leads onto the platform; once walking it keeps its heading until a single
// turn lines it up with the platform (turning back and forth between the two
// headings either side of the bearing costs a turn every few steps); and
// within one step of the platform it lines up before moving, so that it does
// not step past. Stays when there is no platform (probe trials) or when it
// stands on it.
//
// Reads the environment's parameters `turn_angle` (rad) and `step_size`
// (world units) when they are floats; without them it simply turns while the
// error exceeds the tolerance and walks otherwise.
class OracleAgent : public Agent {
 public:
  // Throws ConfigError (via ParamSet::Invalid) on a bad heading_tolerance and
  // PluginError for an environment with fewer than four actions.
  OracleAgent(const ParamSet& params, const AgentContext& context);

  void BeginEpisode(int episode) override;
  int Act(std::span<const float> observation, const StepInfo& info) override;
  void Observe(const Transition& transition) override { (void)transition; }
  // Scripted: nothing carries over between episodes.
  void SaveState(StateWriter&) const override {}
  void LoadState(const StateReader&) override {}

  // What the choice depends on besides the pose.
  struct Geometry {
    double heading_tolerance = 0.1;  // rad
    double step_size = 0.0;          // world units; 0 if unknown
    double turn_angle = 0.0;         // rad; 0 if unknown
  };

  // The tolerance in use, in rad (after resolving "auto").
  double heading_tolerance() const { return geometry_.heading_tolerance; }

  // The action for the pose and platform in `info`; `walking` says whether
  // the last move was forward (rather than a turn, or none yet).
  static int Choose(const StepInfo& info, const Geometry& geometry,
                    bool walking);

 private:
  Geometry geometry_;
  bool walking_ = false;
};

// The heading tolerance for the parameter value and the environment: the
// value itself, or for -1 ("auto") half the environment's float parameter
// `turn_angle` when it has a positive one, else 0.1 rad. Throws ConfigError
// for values that make the oracle turn back and forth forever.
double ResolveHeadingTolerance(const ParamSet& params, const EnvSpec* env);

// The plugin's descriptor (name "oracle").
PluginDescriptor Describe();

}  // namespace navlab::oracle

#endif  // NAVLAB_PLUGINS_AGENTS_ORACLE_H_
