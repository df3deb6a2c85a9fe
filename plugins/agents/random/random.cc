#include "random.h"

#include <memory>

#include "navlab/error.h"

namespace navlab::random {

namespace {

uint64_t NumActions(const AgentContext& context) {
  if (context.env == nullptr || context.env->num_actions < 1) {
    throw PluginError("random: needs an environment with at least one action");
  }
  return static_cast<uint64_t>(context.env->num_actions);
}

uint64_t EpisodeSeed(uint64_t seed, int episode) {
  return DeriveSeed(seed, "random.episode", static_cast<uint64_t>(episode));
}

}  // namespace

RandomAgent::RandomAgent(const ParamSet& params, const AgentContext& context)
    : seed_(context.exploration_seed),
      num_actions_(NumActions(context)),
      rng_(EpisodeSeed(seed_, 0)) {
  (void)params;
}

void RandomAgent::BeginEpisode(int episode) {
  rng_.Seed(EpisodeSeed(seed_, episode));
}

int RandomAgent::Act(std::span<const float> observation, const StepInfo& info) {
  (void)observation;
  (void)info;
  return static_cast<int>(rng_.UniformInt(num_actions_));
}

void RandomAgent::Observe(const Transition& transition) { (void)transition; }

PluginDescriptor Describe() {
  PluginDescriptor d;
  d.name = "random";
  d.kind = PluginKind::kAgent;
  d.summary = "Uniformly random actions: the upper baseline of escape latency.";
  d.make_agent = [](const ParamSet& params, const AgentContext& context) {
    return std::make_unique<RandomAgent>(params, context);
  };
  return d;
}

}  // namespace navlab::random

NAVLAB_REGISTER_PLUGIN(navlab::random::Describe)
