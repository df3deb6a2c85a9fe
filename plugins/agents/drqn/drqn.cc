#include "drqn.h"

#include <map>
#include <memory>
#include <string>

namespace navlab::drqn {

DrqnNetwork::DrqnNetwork(const ModelConfig& config, bool carried)
    : model_(config),
      carried_(carried),
      state_(nn::Matrix<float>::Zero(1, model_.state_size())),
      q_step_(1, config.num_actions) {}

void DrqnNetwork::Forward(const nn::ConstMatrixRef<float>& obs, int batch,
                          int length, bool dropout, Rng& rng,
                          nn::MatrixRef<float> q) {
  (void)dropout;  // the network has no dropout
  (void)rng;
  model_.Forward(obs, batch, length, nullptr, q);
}

void DrqnNetwork::Act(const nn::ConstMatrixRef<float>& window, bool dropout,
                      Rng& rng, std::span<float> q) {
  if (!carried_) {
    QNetwork::Act(window, dropout, rng, q);
  } else {
    model_.Forward(window.bottomRows(1), 1, 1, state_.data(), q_step_);
    model_.FinalState(state_.data());
    for (int a = 0; a < num_actions(); ++a)
      q[static_cast<size_t>(a)] = q_step_(0, a);
  }
  // the cell output the head read the Q-values from
  if (InternalsRecorder* const recorder = this->recorder())
    recorder->OnHidden(model_.LastOutput());
}

void DrqnNetwork::ResetActingState() { state_.setZero(); }

void DrqnNetwork::SaveActingState(StateWriter& out) const {
  if (carried_) {
    out.PutArray("network.state", state_.data(), static_cast<size_t>(state_.size()));
  }
}

void DrqnNetwork::LoadActingState(const StateReader& in) {
  if (carried_) {
    in.GetArray("network.state", state_.data(), static_cast<size_t>(state_.size()));
  }
}

std::vector<ParamSpec> Params() {
  std::vector<ParamSpec> s;
  s.push_back(StringParam("preset", "none")
                  .Choices({"none", "paper-code", "dtqn", "tiny"})
                  .Doc("The training settings of a preset (the same as dtqn's), "
                       "so that a comparison changes only the network; keys "
                       "set explicitly override it."));
  s.push_back(StringParam("cell", "gru").Choices({"gru", "lstm"}).Doc(
      "Recurrent cell (PyTorch's nn.GRU / nn.LSTM equations)."));
  s.push_back(IntParam("hidden", 128).Range(1, 4096).Doc("Recurrent state width H."));
  s.push_back(IntParam("embed", 128).Range(1, 4096).Doc(
      "Width of the ReLU embedding before the cell."));
  s.push_back(StringParam("acting", "window").Choices({"window", "carried"}).Doc(
      "window: the state is recomputed from zero over the acting window (the "
      "last burn_in + context_length observations) at each step, as a "
      "training window computes it; carried: one cell step per action from "
      "the previous step's state (reset only with the context), a state over "
      "whole episodes or the whole trial that no training window has, so "
      "acting does not match training."));
  s.push_back(IntParam("burn_in", 0).Range(0, 4096).Unit("steps").Doc(
      "Steps at the start of each training window that only warm up the "
      "state and are left out of the loss (unless the window starts where "
      "the agent acted from an empty context); training and acting windows "
      "are burn_in + context_length long."));
  s.push_back(FloatParam("init_std", 0.02).Range(0.0, 1.0).Doc(
      "Standard deviation of the normal initialisation of the embedding and "
      "head weights (biases 0); the cell uses U(-1/sqrt(H), 1/sqrt(H))."));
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
      "terminal) with a GRU network acting on windows as it trains.";
  paper.values = rl::PaperCodeTraining();
  Preset dtqn;
  dtqn.name = "dtqn";
  dtqn.doc =
      "dtqn's DTQN-paper training settings (episodic replay, double DQN, "
      "clipping at 1, ...), as DTQN's own DRQN baseline is trained.";
  dtqn.values = rl::DtqnTraining();
  Preset tiny;
  tiny.name = "tiny";
  tiny.doc =
      "A tiny network and short schedules that learn within the first "
      "episodes: for smoke runs and the conformance suite, not for science.";
  tiny.values = rl::TinyTraining();
  for (const auto& [k, v] : std::map<std::string, ParamValue>{
           {"hidden", int64_t{16}},
           {"embed", int64_t{16}}
       }) {
    tiny.values[k] = v;
  }
  return {paper, dtqn, tiny};
}

ModelConfig ModelConfigFromParams(const ParamSet& p, int obs_dim, int num_actions) {
  ModelConfig c;
  c.obs_dim = obs_dim;
  c.num_actions = num_actions;
  c.embed = static_cast<int>(p.GetInt("embed"));
  c.hidden = static_cast<int>(p.GetInt("hidden"));
  c.lstm = p.GetString("cell") == "lstm";
  c.init_std = p.GetFloat("init_std");
  return c;
}

PluginDescriptor Describe() {
  PluginDescriptor d;
  d.name = "drqn";
  d.kind = PluginKind::kAgent;
  d.summary =
      "Recurrent deep Q-network (GRU or LSTM): the baseline the transformer "
      "is compared with, trained by the same loop.";
  d.params = Params();
  d.presets = Presets();
  d.records.hidden = true;  // DrqnNetwork::Act
  d.make_agent = [](const ParamSet& params, const AgentContext& context) {
    const rl::DqnConfig training = rl::DqnConfig::FromParams(params);
    const int num_actions = context.env != nullptr ? context.env->num_actions : 0;
    const ModelConfig model =
        ModelConfigFromParams(params, context.observation.size(), num_actions);
    const bool carried = params.GetString("acting") == "carried";
    return std::make_unique<rl::DqnAgent>(
        "drqn", training, context, [model, carried](Rng& init) {
          auto net = std::make_unique<DrqnNetwork>(model, carried);
          net->model().Init(init);
          return net;
        });
  };
  return d;
}

}  // namespace navlab::drqn

NAVLAB_REGISTER_PLUGIN(navlab::drqn::Describe)
