// The memory-less control of the memory benchmarks: an MLP over the last k
// observations, concatenated (frame stacking, as in DQN on Atari).
//
//   s_t = [o_{t-k+1}, ..., o_{t-1}, o_t]    [B*L, k*obs_dim], newest last;
//                                           o_j = 0 for j < 0 (before the
//                                           start of the window)
//   h_1 = drop(act(s_t W_0^T + b_0))        [B*L, hidden[0]]
//   h_i = drop(act(h_{i-1} W^T + b))        [B*L, hidden[i-1]]
//   q_t = h_n W^T + b                       [B*L, num_actions]
//
// Position t of a window sees observations t-k+1..t of that window only; no
// state is carried between positions or windows. With no hidden layers the
// Q-function is linear in the stack.
//
// Tensor names are those of PyTorch's nn.Sequential(Linear, act, Linear,
// act, ..., Linear): linear layer i is "mlp.<2i>.weight" [out, in] and
// "mlp.<2i>.bias" [out]. Dropout has no parameters and is applied
// functionally (F.dropout after each activation), so the names do not depend
// on it.
#ifndef NAVLAB_PLUGINS_AGENTS_FRAMESTACK_DQN_MODEL_H_
#define NAVLAB_PLUGINS_AGENTS_FRAMESTACK_DQN_MODEL_H_

#include <string>
#include <vector>

#include "navlab/nn/activations.h"
#include "navlab/nn/dropout.h"
#include "navlab/nn/linear.h"
#include "navlab/nn/tensor.h"

namespace navlab::framestack_dqn {

struct ModelConfig {
  int obs_dim = 24;
  int num_actions = 4;
  int stack = 4;                         // k, observations per input
  std::vector<int> hidden = {256, 256};  // hidden widths, input side first
  bool gelu = false;                     // false: ReLU
  double dropout = 0.0;                  // after each hidden activation
  double init_std = 0.02;
};

template <typename T>
class Model {
 public:
  explicit Model(const ModelConfig& c)
      : config_(c),
        act_(c.hidden.size()),
        drop_(c.hidden.size(), nn::Dropout<T>(c.dropout)),
        h_(c.hidden.size() + 1),
        dh_(c.hidden.size()) {
    // reserved up front: Parameters() hands out pointers into layers_
    layers_.reserve(c.hidden.size() + 1);
    int in = c.stack * c.obs_dim;
    for (size_t i = 0; i <= c.hidden.size(); ++i) {
      const int out = i < c.hidden.size() ? c.hidden[i] : c.num_actions;
      layers_.emplace_back("mlp." + std::to_string(2 * i), in, out);
      in = out;
    }
  }

  const ModelConfig& config() const { return config_; }

  // Weights ~ N(0, init_std^2), biases 0, layer by layer from the input.
  void Init(Rng& rng) {
    for (nn::Linear<T>& l : layers_) l.Init(config_.init_std, rng);
  }

  // obs: [batch*length, obs_dim] -> q: [batch*length, num_actions].
  void Forward(const nn::ConstMatrixRef<T>& obs, int batch, int length,
               bool dropout, Rng& rng, nn::MatrixRef<T> q) {
    batch_ = batch;
    length_ = length;
    const Eigen::Index n = static_cast<Eigen::Index>(batch) * length;
    Stack(obs, batch, length, h_[0].Get(n, layers_[0].in()));
    for (size_t i = 0; i < config_.hidden.size(); ++i) {
      const Eigen::Index w = layers_[i].out();
      nn::MatrixMap<T> z = z_.Get(n, w);
      layers_[i].Forward(h_[i].View(n, layers_[i].in()), z);
      nn::MatrixMap<T> h = h_[i + 1].Get(n, w);
      act_[i].Forward(z, h, config_.gelu);
      drop_[i].Forward(h, dropout, rng);
    }
    layers_.back().Forward(h_.back().View(n, layers_.back().in()), q);
  }

  // dq: [batch*length, num_actions] for the last Forward; accumulates the
  // parameter gradients (the input gets none).
  void Backward(const nn::ConstMatrixRef<T>& dq) {
    const Eigen::Index n = static_cast<Eigen::Index>(batch_) * length_;
    const size_t hidden = config_.hidden.size();
    nn::Linear<T>& last = layers_.back();
    if (hidden == 0) {
      last.BackwardParams(h_[0].View(n, last.in()), dq);
      return;
    }
    last.Backward(h_[hidden].View(n, last.in()), dq,
                  dh_[hidden - 1].Get(n, last.in()));
    for (size_t i = hidden; i-- > 0;) {
      // dh_[i]: the gradient wrt h_{i+1}, the output of hidden layer i
      nn::MatrixMap<T> g = dh_[i].View(n, layers_[i].out());
      drop_[i].Backward(g);
      act_[i].Backward(g, config_.gelu);
      if (i == 0) {
        layers_[0].BackwardParams(h_[0].View(n, layers_[0].in()), g);
      } else {
        layers_[i].Backward(h_[i].View(n, layers_[i].in()), g,
                            dh_[i - 1].Get(n, layers_[i].in()));
      }
    }
  }

  nn::ParameterList<T> Parameters() {
    nn::ParameterList<T> out;
    for (nn::Linear<T>& l : layers_) l.CollectParameters(out);
    return out;
  }

  // The stacked input of the last Forward: [batch*length, stack*obs_dim].
  nn::MatrixMap<T> stacked_input() {
    return h_[0].View(static_cast<Eigen::Index>(batch_) * length_,
                      layers_[0].in());
  }

 private:
  // One hidden layer's activation; `gelu` picks the function.
  struct Activation {
    nn::Relu<T> relu;
    nn::Gelu<T> gelu;
    void Forward(nn::MatrixMap<T>& z, nn::MatrixMap<T>& h, bool use_gelu) {
      if (use_gelu) {
        gelu.Forward(z, h);
      } else {
        relu.Forward(z, h);
      }
    }
    // In place.
    void Backward(nn::MatrixMap<T>& g, bool use_gelu) {
      if (use_gelu) {
        gelu.Backward(g, g);
      } else {
        relu.Backward(g, g);
      }
    }
  };

  // s[b*L + t] = [o_{t-k+1} .. o_t] of sequence b, zeros before its start.
  void Stack(const nn::ConstMatrixRef<T>& obs, int batch, int length,
             nn::MatrixMap<T> s) const {
    const int k = config_.stack;
    const Eigen::Index d = config_.obs_dim;
    for (int b = 0; b < batch; ++b) {
      const Eigen::Index base = static_cast<Eigen::Index>(b) * length;
      for (int t = 0; t < length; ++t) {
        for (int j = 0; j < k; ++j) {
          const int src = t - (k - 1) + j;
          auto block = s.row(base + t).segment(j * d, d);
          if (src >= 0) {
            block = obs.row(base + src);
          } else {
            block.setZero();
          }
        }
      }
    }
  }

  ModelConfig config_;
  int batch_ = 0;
  int length_ = 0;
  std::vector<nn::Linear<T>> layers_;
  std::vector<Activation> act_;
  std::vector<nn::Dropout<T>> drop_;
  // h_[0]: the stacked input; h_[i]: the output of hidden layer i-1 (after
  // dropout), the input of linear layer i. dh_[i]: the gradient wrt h_[i+1].
  std::vector<nn::Workspace<T>> h_;
  std::vector<nn::Workspace<T>> dh_;
  nn::Workspace<T>
      z_;  // pre-activation scratch (each activation keeps its input)
};

}  // namespace navlab::framestack_dqn

#endif  // NAVLAB_PLUGINS_AGENTS_FRAMESTACK_DQN_MODEL_H_
