#include "framestack_dqn.h"

#include <algorithm>
#include <memory>
#include <string>

namespace navlab::framestack_dqn {

void FramestackNetwork::Act(const nn::ConstMatrixRef<float>& window,
                            bool dropout, Rng& rng, std::span<float> q) {
  const int m =
      std::min(static_cast<int>(window.rows()), model_.config().stack);
  nn::MatrixMap<float> out = act_q_.Get(m, num_actions());
  model_.Forward(window.bottomRows(m), 1, m, dropout, rng, out);
  for (int a = 0; a < num_actions(); ++a)
    q[static_cast<size_t>(a)] = out(m - 1, a);
}

std::vector<ParamSpec> Params() {
  std::vector<ParamSpec> s;
  s.push_back(
      StringParam("preset", "none")
          .Choices({"none", "paper-code", "dtqn", "tiny"})
          .Doc("The training settings of a preset (the same as dtqn's), "
               "so that a comparison changes only the network; keys "
               "set explicitly override it."));
  s.push_back(IntParam("stack", 4)
                  .Range(1, 4096)
                  .Unit("observations")
                  .Doc("Number k of most recent observations concatenated into "
                       "the MLP's input, newest last; at most context_length. "
                       "Positions before the start of a window are zeros."));
  s.push_back(
      IntArrayParam("hidden", {256, 256})
          .Range(1, 65536)
          .Doc("Widths of the hidden layers, input side first; [] makes the "
               "Q-function linear in the stack."));
  s.push_back(
      StringParam("activation", "relu")
          .Choices({"relu", "gelu"})
          .Doc("Activation after each hidden layer (GELU: exact erf form)."));
  s.push_back(
      FloatParam("dropout", 0.0)
          .Range(0.0, 0.95)
          .Doc("Dropout probability after each hidden activation (on in "
               "training batches; when acting and in the target as "
               "dropout_acting and dropout_target say)."));
  s.push_back(
      FloatParam("init_std", 0.02)
          .Range(0.0, 1.0)
          .Doc("Standard deviation of the normal initialisation of the linear "
               "weights (biases start at 0)."));
  for (ParamSpec& p : rl::DqnParams()) s.push_back(std::move(p));
  return s;
}

std::vector<Preset> Presets() {
  Preset paper;
  paper.name = "paper-code";
  paper.doc =
      "dtqn's paper-code training settings exactly (flat replay, a train "
      "step every 21 env steps, target copy every 10,001, exponential "
      "epsilon, summed MSE, context kept across episodes, time-outs "
      "terminal); the network keeps its own settings.";
  paper.values = rl::PaperCodeTraining();
  Preset dtqn;
  dtqn.name = "dtqn";
  dtqn.doc =
      "dtqn's DTQN-paper training settings (context 50, episodic padded "
      "replay, double DQN, clipping at 1, context cleared at reset, ...); "
      "the network keeps its own settings.";
  dtqn.values = rl::DtqnTraining();
  Preset tiny;
  tiny.name = "tiny";
  tiny.doc =
      "dtqn's and drqn's tiny schedules with a [16, 16] MLP: learns within "
      "the first episodes, for smoke runs and the conformance suite, not for "
      "science.";
  tiny.values = rl::TinyTraining();
  tiny.values["hidden"] = std::vector<int64_t>{16, 16};
  return {paper, dtqn, tiny};
}

ModelConfig ModelConfigFromParams(const ParamSet& p, int obs_dim,
                                  int num_actions) {
  ModelConfig c;
  c.obs_dim = obs_dim;
  c.num_actions = num_actions;
  c.stack = static_cast<int>(p.GetInt("stack"));
  c.hidden.clear();
  for (int64_t w : p.GetIntArray("hidden"))
    c.hidden.push_back(static_cast<int>(w));
  c.gelu = p.GetString("activation") == "gelu";
  c.dropout = p.GetFloat("dropout");
  c.init_std = p.GetFloat("init_std");
  const int64_t context = p.GetInt("context_length");
  if (c.stack > context) {
    throw p.Invalid("stack",
                    std::to_string(c.stack) +
                        " exceeds context_length = " + std::to_string(context) +
                        ": the older observations would always be zeros",
                    "make stack at most context_length");
  }
  return c;
}

PluginDescriptor Describe() {
  PluginDescriptor d;
  d.name = "framestack_dqn";
  d.kind = PluginKind::kAgent;
  d.summary =
      "Memory-less control: an MLP deep Q-network over the last `stack` "
      "observations, trained by the same loop as dtqn.";
  d.params = Params();
  d.presets = Presets();
  d.make_agent = [](const ParamSet& params, const AgentContext& context) {
    const rl::DqnConfig training = rl::DqnConfig::FromParams(params);
    const int num_actions =
        context.env != nullptr ? context.env->num_actions : 0;
    const ModelConfig model =
        ModelConfigFromParams(params, context.observation.size(), num_actions);
    return std::make_unique<rl::DqnAgent>(
        "framestack_dqn", training, context, [model](Rng& init) {
          auto net = std::make_unique<FramestackNetwork>(model);
          net->model().Init(init);
          return net;
        });
  };
  return d;
}

}  // namespace navlab::framestack_dqn

NAVLAB_REGISTER_PLUGIN(navlab::framestack_dqn::Describe)
