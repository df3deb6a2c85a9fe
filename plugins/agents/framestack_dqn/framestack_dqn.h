// The frame-stacking DQN agent: the memory-less control of the memory
// benchmarks. The MLP of framestack_dqn_model.h over the last `stack`
// observations, trained by navlab's shared DQN loop (navlab/rl/dqn.h) with
// the same replay, schedules and options as dtqn and drqn, so that a
// comparison changes the network only.
#ifndef NAVLAB_PLUGINS_AGENTS_FRAMESTACK_DQN_H_
#define NAVLAB_PLUGINS_AGENTS_FRAMESTACK_DQN_H_

#include <span>
#include <vector>

#include "framestack_dqn_model.h"
#include "navlab/params.h"
#include "navlab/plugin.h"
#include "navlab/rl/dqn.h"

namespace navlab::framestack_dqn {

// The float network behind the agent.
class FramestackNetwork : public rl::QNetwork {
 public:
  explicit FramestackNetwork(const ModelConfig& config) : model_(config) {}

  int num_actions() const override { return model_.config().num_actions; }
  void Forward(const nn::ConstMatrixRef<float>& obs, int batch, int length,
               bool dropout, Rng& rng, nn::MatrixRef<float> q) override {
    model_.Forward(obs, batch, length, dropout, rng, q);
  }
  void Backward(const nn::ConstMatrixRef<float>& dq) override {
    model_.Backward(dq);
  }
  nn::ParameterList<float> Parameters() override { return model_.Parameters(); }

  // The newest observation's Q-values depend only on the last `stack` rows
  // of the window, so only those are run (the same values as the last row
  // of a Forward over the whole window).
  void Act(const nn::ConstMatrixRef<float>& window, bool dropout, Rng& rng,
           std::span<float> q) override;

  Model<float>& model() { return model_; }

 private:
  Model<float> model_;
  nn::Workspace<float> act_q_;
};

// The network part of the resolved parameters, for an environment with
// `obs_dim` observation values and `num_actions` actions.
ModelConfig ModelConfigFromParams(const ParamSet& params, int obs_dim,
                                  int num_actions);

std::vector<ParamSpec> Params();
std::vector<Preset> Presets();
PluginDescriptor Describe();

}  // namespace navlab::framestack_dqn

#endif  // NAVLAB_PLUGINS_AGENTS_FRAMESTACK_DQN_H_
