// The recurrent baseline agent: DRQN (GRU, or LSTM by option) trained by
// navlab's shared DQN loop (navlab/rl/dqn.h) with the same replay, schedules
// and options as dtqn, so that a comparison changes the network only.
#ifndef NAVLAB_PLUGINS_AGENTS_DRQN_H_
#define NAVLAB_PLUGINS_AGENTS_DRQN_H_

#include <vector>

#include "drqn_model.h"
#include "navlab/params.h"
#include "navlab/plugin.h"
#include "navlab/rl/dqn.h"

namespace navlab::drqn {

// Training windows start from a zero state. Acting recomputes the state from
// zero over the acting window (`window`, as training computes it: the
// default) or carries it from step to step (`carried`: one cell step per
// action, a state no training window has).
class DrqnNetwork : public rl::QNetwork {
 public:
  DrqnNetwork(const ModelConfig& config, bool carried);

  int num_actions() const override { return model_.config().num_actions; }
  void Forward(const nn::ConstMatrixRef<float>& obs, int batch, int length,
               bool dropout, Rng& rng, nn::MatrixRef<float> q) override;
  void Backward(const nn::ConstMatrixRef<float>& dq) override { model_.Backward(dq); }
  nn::ParameterList<float> Parameters() override { return model_.Parameters(); }
  // With a recorder (navlab/internals.h), reports the cell output h behind
  // the Q-values (LSTM: h, not c): the state after the window's last step
  // ("window") or after this step ("carried").
  void Act(const nn::ConstMatrixRef<float>& window, bool dropout, Rng& rng,
           std::span<float> q) override;
  void ResetActingState() override;
  bool acting_is_stateless() const override { return !carried_; }
  // The carried state (nothing with acting = "window").
  void SaveActingState(StateWriter& out) const override;
  void LoadActingState(const StateReader& in) override;

  Model<float>& model() { return model_; }

 private:
  Model<float> model_;
  bool carried_;
  nn::Matrix<float> state_;  // [1, state_size], the carried state
  nn::Matrix<float> q_step_;
};

ModelConfig ModelConfigFromParams(const ParamSet& params, int obs_dim, int num_actions);
std::vector<ParamSpec> Params();
std::vector<Preset> Presets();
PluginDescriptor Describe();

}  // namespace navlab::drqn

#endif  // NAVLAB_PLUGINS_AGENTS_DRQN_H_
