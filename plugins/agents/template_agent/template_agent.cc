// template_agent: the implementation. Read template_agent.h first.
#include "template_agent.h"

#include <memory>  // std::make_unique

#include "navlab/error.h"  // PluginError

namespace navlab::template_agent {

TemplateAgent::TemplateAgent(const ParamSet& params,
                             const AgentContext& context)
    : forward_probability_(params.GetFloat("forward_probability")),
      // Ints are 64-bit in a ParamSet; the check below keeps it small.
      forward_action_(static_cast<int>(params.GetInt("forward_action"))),
      num_actions_(context.env != nullptr ? context.env->num_actions : 0),
      // Acting noise comes from the "exploration" stream, learning noise
      // (network weights, replay sampling) from context.seed: changing one
      // never shifts the other.
      rng_(context.exploration_seed) {
  if (num_actions_ < 1) {
    throw PluginError("template_agent: needs an environment with actions");
  }
  // A check against the environment cannot be a declared range: report it
  // through params.Invalid, which names the plugin and the parameter.
  if (forward_action_ >= num_actions_) {
    throw params.Invalid("forward_action",
                         "is not an action of this environment, which has " +
                             std::to_string(num_actions_));
  }
}

void TemplateAgent::BeginEpisode(int episode) {
  (void)episode;  // `(void)x` says "unused on purpose"
  steps_ = 0;
  forward_steps_ = 0;
  reward_sum_ = 0.0;
}

int TemplateAgent::Act(std::span<const float> observation,
                       const StepInfo& info) {
  (void)observation;  // a random walk ignores what it sees
  (void)info;
  // EDIT: your policy.
  int action = forward_action_;
  if (num_actions_ > 1 && !rng_.Bernoulli(forward_probability_)) {
    // One of the other num_actions - 1 actions, uniformly: draw an index
    // among them and skip over the forward action.
    action = static_cast<int>(
        rng_.UniformInt(static_cast<uint64_t>(num_actions_ - 1)));
    if (action >= forward_action_) ++action;
  }
  ++steps_;
  if (action == forward_action_) ++forward_steps_;
  return action;
}

void TemplateAgent::Observe(const Transition& transition) {
  // EDIT: learning goes here. transition.terminated and .truncated are
  // separate on purpose: bootstrap from next_observation after a
  // truncation, never after a termination.
  reward_sum_ += transition.reward;
}

std::vector<std::string> TemplateAgent::MetricNames() const {
  return {"forward_fraction", "mean_reward"};
}

void TemplateAgent::Metrics(std::span<double> out) const {
  // One value per name of MetricNames(), in that order. 0 for an episode
  // without steps, rather than a division by zero.
  const double steps = static_cast<double>(steps_);
  out[0] = steps_ > 0 ? static_cast<double>(forward_steps_) / steps : 0.0;
  out[1] = steps_ > 0 ? reward_sum_ / steps : 0.0;
}

PluginDescriptor Describe() {
  PluginDescriptor d;
  d.name = "template_agent";  // EDIT: the name used in experiment files
  d.kind = PluginKind::kAgent;
  d.summary =
      "Template: a biased random walk (forward with a set probability); copy "
      "it to write an agent.";
  // Every parameter: name and default (the type follows from the helper),
  // unit ("" when it has none), allowed range, and one sentence of doc.
  // EDIT: your parameters; keep README.md's table in step.
  d.params = {
      FloatParam("forward_probability", 0.5)
          .Unit("")
          .Range(0.0, 1.0)
          .Doc("Probability of the forward action at each step; the other "
               "actions share the rest equally."),
      IntParam("forward_action", 3)
          .Unit("")
          .Range(0, 1023)  // EDIT: bound every int so it fits its C++ type
          .Doc("Which action is forward (3 in the water mazes); must be an "
               "action of the environment."),
  };
  // The factory: how the host makes the trial's agent.
  d.make_agent = [](const ParamSet& params, const AgentContext& context) {
    return std::make_unique<TemplateAgent>(params, context);
  };
  return d;
}

}  // namespace navlab::template_agent

// The library's one exported entry point. EDIT: the namespace.
NAVLAB_REGISTER_PLUGIN(navlab::template_agent::Describe)
