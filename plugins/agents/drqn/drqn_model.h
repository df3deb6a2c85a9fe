// The recurrent Q-network (DRQN, Hausknecht & Stone 2015, in the form of the
// PyTorch peer's GRU baseline):
//
//   e = relu(embed(obs))          obs: [B*L, obs_dim] -> [B*L, E]
//   h = GRU(e) or LSTM(e)         from the state given (zero for training)
//   q = head(h)                   [B*L, A]
//
// Tensor names follow the peer's DRQN_GRU module: embed.{weight,bias},
// gru.{weight_ih_l0, weight_hh_l0, bias_ih_l0, bias_hh_l0} (lstm.* for the
// LSTM cell), head.{weight,bias}.
#ifndef NAVLAB_PLUGINS_AGENTS_DRQN_MODEL_H_
#define NAVLAB_PLUGINS_AGENTS_DRQN_MODEL_H_

#include <algorithm>
#include <span>

#include "navlab/nn/activations.h"
#include "navlab/nn/gru.h"
#include "navlab/nn/linear.h"
#include "navlab/nn/lstm.h"
#include "navlab/nn/tensor.h"

namespace navlab::drqn {

struct ModelConfig {
  int obs_dim = 24;
  int num_actions = 4;
  int embed = 128;
  int hidden = 128;
  bool lstm = false;
  double init_std = 0.02;
};

template <typename T>
class Model {
 public:
  explicit Model(const ModelConfig& c)
      : config_(c),
        embed_("embed", c.obs_dim, c.embed),
        gru_("gru", c.embed, c.hidden),
        lstm_("lstm", c.embed, c.hidden),
        head_("head", c.hidden, c.num_actions) {}

  const ModelConfig& config() const { return config_; }
  // Floats of recurrent state per sequence: H (GRU) or 2H (LSTM: h, c).
  int state_size() const { return config_.lstm ? lstm_.state_size() : gru_.state_size(); }

  // Linear layers ~ N(0, init_std^2) with zero biases (the paper code's
  // initialisation); the recurrent cell as PyTorch initialises it.
  void Init(Rng& rng) {
    embed_.Init(config_.init_std, rng);
    WithCell([&](auto& cell) { cell.Init(rng); });
    head_.Init(config_.init_std, rng);
  }

  // obs: [batch*length, obs_dim] -> q: [batch*length, A], batch-major.
  // state0: [batch, state_size()] or nullptr for zeros. Inside, activations
  // are time-major (the cells' native layout): only obs and q are reordered,
  // the narrowest tensors.
  void Forward(const nn::ConstMatrixRef<T>& obs, int batch, int length,
               const T* state0, nn::MatrixRef<T> q) {
    const Eigen::Index B = batch, L = length, n = B * L;
    auto o = obs_.Get(n, config_.obs_dim);
    nn::ToTimeMajor(obs, B, L, o);
    auto e = e_.Get(n, config_.embed);
    auto a = a_.Get(n, config_.embed);
    auto h = h_.Get(n, config_.hidden);
    auto qt = q_.Get(n, config_.num_actions);
    embed_.ForwardProduct(o, e);
    nn::Relu<T>::ForwardBiased(e, embed_.bias().value, a);  // e keeps the pre-activation
    WithCell([&](auto& cell) { cell.ForwardTimeMajor(a, batch, length, state0, h); });
    head_.Forward(h, qt);
    nn::ToBatchMajor(qt, B, L, q);
    batch_ = batch;
    length_ = length;
  }

  // Writes the state after the last Forward ([batch, state_size()]).
  void FinalState(T* out) {
    if (config_.lstm) {
      lstm_.FinalState(out);
    } else {
      auto s = gru_.final_state();
      std::copy(s.data(), s.data() + s.size(), out);
    }
  }

  // The cell output h (the head's input) at the last step of sequence 0 of
  // the last Forward: [hidden] values, valid until the next Forward.
  std::span<const T> LastOutput() {
    const Eigen::Index B = batch_, L = length_;
    const T* h = h_.View(B * L, config_.hidden).data();
    return {h + (L - 1) * B * config_.hidden,
            static_cast<size_t>(config_.hidden)};
  }

  // dq: [batch*length, A] batch-major, for the last Forward.
  void Backward(const nn::ConstMatrixRef<T>& dq) {
    const Eigen::Index B = batch_, L = length_, n = B * L;
    auto dqt = dq_.Get(n, config_.num_actions);
    nn::ToTimeMajor(dq, B, L, dqt);
    auto a = a_.View(n, config_.embed);
    auto h = h_.View(n, config_.hidden);
    auto dh = dh_.Get(n, config_.hidden);
    auto da = da_.Get(n, config_.embed);
    head_.Backward(h, dqt, dh);
    WithCell([&](auto& cell) { cell.BackwardTimeMajor(a, h, dh, da); });
    nn::Relu<T>::BackwardGiven(e_.View(n, config_.embed), da, da);
    embed_.BackwardParams(obs_.View(n, config_.obs_dim), da);
  }

  nn::ParameterList<T> Parameters() {
    nn::ParameterList<T> out;
    embed_.CollectParameters(out);
    WithCell([&](auto& cell) { cell.CollectParameters(out); });
    head_.CollectParameters(out);
    return out;
  }

 private:
  // f(the configured cell): the GRU and the LSTM share these calls.
  template <typename F>
  void WithCell(F&& f) {
    if (config_.lstm) {
      f(lstm_);
    } else {
      f(gru_);
    }
  }

  ModelConfig config_;
  nn::Linear<T> embed_;
  nn::Gru<T> gru_;
  nn::Lstm<T> lstm_;
  nn::Linear<T> head_;
  int batch_ = 0;
  int length_ = 0;
  // time-major activations of the last Forward, and their gradients
  nn::Workspace<T> obs_, e_, a_, h_, q_, dq_, dh_, da_;
};

}  // namespace navlab::drqn

#endif  // NAVLAB_PLUGINS_AGENTS_DRQN_MODEL_H_
