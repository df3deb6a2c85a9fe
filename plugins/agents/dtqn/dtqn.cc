#include "dtqn.h"

#include <map>
#include <memory>
#include <string>

namespace navlab::dtqn {

void DtqnNetwork::Act(const nn::ConstMatrixRef<float>& window, bool dropout, Rng& rng,
                      std::span<float> q) {
  nn::MatrixMap<float> out = act_q_.Get(1, num_actions());
  InternalsRecorder* const recorder = this->recorder();
  if (recorder == nullptr) {
    model_.ForwardLast(window, dropout, rng, out);
  } else {
    const ModelConfig& c = model_.config();
    const Eigen::Index n = window.rows();
    nn::MatrixMap<float> weights =
        attention_.Get(static_cast<Eigen::Index>(c.layers) * c.heads, n);
    model_.ForwardLast(window, dropout, rng, out, weights.data());
    for (int l = 0; l < c.layers; ++l) {
      for (int h = 0; h < c.heads; ++h) {
        const float* row =
            weights.row(static_cast<Eigen::Index>(l) * c.heads + h).data();
        recorder->OnAttention(
            l, h, std::span<const float>(row, static_cast<size_t>(n)));
      }
    }
  }
  for (int a = 0; a < num_actions(); ++a) q[static_cast<size_t>(a)] = out(0, a);
}

std::vector<ParamSpec> Params() {
  std::vector<ParamSpec> s;
  s.push_back(StringParam("preset", "none")
                  .Choices({"none", "paper-code", "dtqn", "tiny"})
                  .Doc("A bundle of settings (see the presets below); keys set "
                       "explicitly override it."));
  s.push_back(IntParam("d_model", 128).Range(1, 4096).Doc("Embedding width d."));
  s.push_back(IntParam("heads", 8).Range(1, 256).Doc(
      "Attention heads; must divide d_model."));
  s.push_back(IntParam("layers", 2).Range(1, 64).Doc("Transformer blocks."));
  s.push_back(IntParam("ffn", 512).Range(1, 65536).Doc(
      "Hidden width of each block's feed-forward network."));
  s.push_back(FloatParam("dropout", 0.4).Range(0.0, 0.95).Doc(
      "Dropout probability after the embedding, on the attention weights and "
      "on both residual branches."));
  s.push_back(StringParam("norm", "pre").Choices({"pre", "post"}).Doc(
      "pre: LayerNorm before each sub-layer and a final LayerNorm (GPT-2, the "
      "paper); post: after each residual sum (the original transformer, DTQN's "
      "default)."));
  s.push_back(StringParam("activation", "gelu").Choices({"gelu", "relu"}).Doc(
      "Feed-forward activation (GELU: exact erf form)."));
  s.push_back(StringParam("head", "linear").Choices({"linear", "mlp"}).Doc(
      "Q head: Linear(d, A), or Linear(d, d) ReLU Linear(d, A) as DTQN."));
  s.push_back(BoolParam("qkv_bias", false).Doc(
      "Biases on the query/key/value projections (the paper code has none)."));
  s.push_back(FloatParam("init_std", 0.02).Range(0.0, 1.0).Doc(
      "Standard deviation of the normal initialisation of linear and "
      "positional weights (biases start at 0)."));
  for (ParamSpec& p : rl::DqnParams()) s.push_back(std::move(p));
  return s;
}

std::vector<Preset> Presets() {
  Preset paper;
  paper.name = "paper-code";
  paper.doc =
      "The published code of Eggen & Struemke exactly: d 128, 8 heads, 2 "
      "pre-LN blocks, FFN 512 GELU, dropout 0.4, no QKV bias; flat replay, "
      "one Adam step every 21 env steps, target copy every 10,001, "
      "exponential epsilon (decay 10,000), summed MSE, no clipping, dropout "
      "on while acting and in the target, context kept across episodes, "
      "time-outs terminal.";
  paper.values = rl::PaperCodeTraining();
  for (const auto& [k, v] : std::map<std::string, ParamValue>{
           {"d_model", int64_t{128}},
           {"heads", int64_t{8}},
           {"layers", int64_t{2}},
           {"ffn", int64_t{512}},
           {"dropout", 0.4},
           {"norm", std::string("pre")},
           {"activation", std::string("gelu")},
           {"head", std::string("linear")},
           {"qkv_bias", false},
           {"init_std", 0.02}}) {
    paper.values[k] = v;
  }
  Preset dtqn;
  dtqn.name = "dtqn";
  dtqn.doc =
      "DTQN (Esslinger et al. 2022): post-LN blocks with ReLU, MLP head, no "
      "dropout, context 50, batch 32, lr 3e-4, a train step every env step, "
      "double DQN, gradient clipping at 1, episodic padded replay, context "
      "cleared at reset, time-outs bootstrap.";
  dtqn.values = rl::DtqnTraining();
  for (const auto& [k, v] : std::map<std::string, ParamValue>{
           {"norm", std::string("post")},
           {"activation", std::string("relu")},
           {"head", std::string("mlp")},
           {"dropout", 0.0},
           {"qkv_bias", true}}) {
    dtqn.values[k] = v;
  }
  Preset tiny;
  tiny.name = "tiny";
  tiny.doc =
      "A tiny network and short schedules that learn within the first "
      "episodes: for smoke runs and the conformance suite, not for science.";
  tiny.values = rl::TinyTraining();
  for (const auto& [k, v] : std::map<std::string, ParamValue>{
           {"d_model", int64_t{16}},
           {"heads", int64_t{2}},
           {"layers", int64_t{1}},
           {"ffn", int64_t{32}},
           {"dropout", 0.1}
       }) {
    tiny.values[k] = v;
  }
  return {paper, dtqn, tiny};
}

ModelConfig ModelConfigFromParams(const ParamSet& p, int obs_dim, int num_actions) {
  ModelConfig c;
  c.obs_dim = obs_dim;
  c.num_actions = num_actions;
  c.max_len = static_cast<int>(p.GetInt("context_length"));
  c.d_model = static_cast<int>(p.GetInt("d_model"));
  c.heads = static_cast<int>(p.GetInt("heads"));
  c.layers = static_cast<int>(p.GetInt("layers"));
  c.ffn = static_cast<int>(p.GetInt("ffn"));
  c.dropout = p.GetFloat("dropout");
  c.pre_ln = p.GetString("norm") == "pre";
  c.gelu = p.GetString("activation") == "gelu";
  c.mlp_head = p.GetString("head") == "mlp";
  c.qkv_bias = p.GetBool("qkv_bias");
  c.init_std = p.GetFloat("init_std");
  if (c.d_model % c.heads != 0) {
    throw p.Invalid("heads", std::to_string(c.heads) + " does not divide d_model = " + std::to_string(c.d_model),
                    "choose heads among the divisors of d_model, e.g. 8 for 128");
  }
  return c;
}

PluginDescriptor Describe() {
  PluginDescriptor d;
  d.name = "dtqn";
  d.kind = PluginKind::kAgent;
  d.summary =
      "Transformer deep Q-network (GPT-2 style, decoder only) over the last L "
      "observations, as in Eggen & Struemke 2024.";
  d.params = Params();
  d.presets = Presets();
  d.records.attention = true;  // DtqnNetwork::Act
  d.make_agent = [](const ParamSet& params, const AgentContext& context) {
    const rl::DqnConfig training = rl::DqnConfig::FromParams(params);
    const int num_actions = context.env != nullptr ? context.env->num_actions : 0;
    const ModelConfig model =
        ModelConfigFromParams(params, context.observation.size(), num_actions);
    return std::make_unique<rl::DqnAgent>(
        "dtqn", training, context, [model](Rng& init) {
          auto net = std::make_unique<DtqnNetwork>(model);
          net->model().Init(init);
          return net;
        });
  };
  return d;
}

}  // namespace navlab::dtqn

NAVLAB_REGISTER_PLUGIN(navlab::dtqn::Describe)
