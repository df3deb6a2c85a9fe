// The transformer DQN agent (Eggen & Struemke 2024; DTQN, Esslinger et al.
// 2022): the Model of dtqn_model.h trained by navlab's shared DQN loop
// (navlab/rl/dqn.h).
#ifndef NAVLAB_PLUGINS_AGENTS_DTQN_H_
#define NAVLAB_PLUGINS_AGENTS_DTQN_H_

#include <span>
#include <vector>

#include "dtqn_model.h"
#include "navlab/params.h"
#include "navlab/plugin.h"
#include "navlab/rl/dqn.h"

namespace navlab::dtqn {

// The float network behind the agent.
class DtqnNetwork : public rl::QNetwork {
 public:
  explicit DtqnNetwork(const ModelConfig& config) : model_(config) {}

  int num_actions() const override { return model_.config().num_actions; }
  void Forward(const nn::ConstMatrixRef<float>& obs, int batch, int length,
               bool dropout, Rng& rng, nn::MatrixRef<float> q) override {
    model_.Forward(obs, batch, length, dropout, rng, q);
  }
  void Backward(const nn::ConstMatrixRef<float>& dq) override { model_.Backward(dq); }
  // The last position only (Model::ForwardLast), not a Forward over the
  // window. With a recorder (navlab/internals.h), it reports the acting
  // query's attention weights, per layer and head, from that pass.
  void Act(const nn::ConstMatrixRef<float>& window, bool dropout, Rng& rng,
           std::span<float> q) override;
  nn::ParameterList<float> Parameters() override { return model_.Parameters(); }

  Model<float>& model() { return model_; }

 private:
  Model<float> model_;
  nn::Workspace<float> act_q_;
  nn::Workspace<float> attention_;  // [layers * heads, n], when recording
};

// The network part of the resolved parameters, for an environment with
// `obs_dim` observation values and `num_actions` actions.
ModelConfig ModelConfigFromParams(const ParamSet& params, int obs_dim, int num_actions);

std::vector<ParamSpec> Params();
std::vector<Preset> Presets();
PluginDescriptor Describe();

}  // namespace navlab::dtqn

#endif  // NAVLAB_PLUGINS_AGENTS_DTQN_H_
