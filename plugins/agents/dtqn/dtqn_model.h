// The transformer Q-network of Eggen & Struemke (GPT-2 style, decoder only),
// with the switches DTQN (Esslinger et al. 2022) adds:
//
//   x = dropout(embed(obs) + pos)                       obs: [B*L, obs_dim]
//   per block, pre-LN:  x = x + drop(attn(ln1(x)))
//                       x = x + drop(fc2(act(fc1(ln2(x)))))
//              post-LN: x = ln1(x + drop(attn(x)))
//                       x = ln2(x + drop(fc2(act(fc1(x)))))
//   pre-LN only: x = ln_f(x)
//   q = head(x)        linear: Linear(d, A); mlp: Linear(d, d) ReLU Linear(d, A)
//
// Tensor names are those of the PyTorch peer's DTQN module
// (../shared/bench/dtqn_torch.py): embed, pos [1, max_len, d],
// blocks.<i>.{ln1, attn.qkv, attn.proj, ln2, fc1, fc2}, ln_f, head (or
// head.0 and head.2 for the mlp head, as nn.Sequential numbers them).
#ifndef NAVLAB_PLUGINS_AGENTS_DTQN_MODEL_H_
#define NAVLAB_PLUGINS_AGENTS_DTQN_MODEL_H_

#include <memory>
#include <string>
#include <vector>

#include "navlab/nn/activations.h"
#include "navlab/nn/attention.h"
#include "navlab/nn/dropout.h"
#include "navlab/nn/layer_norm.h"
#include "navlab/nn/linear.h"
#include "navlab/nn/positional_embedding.h"
#include "navlab/nn/tensor.h"

namespace navlab::dtqn {

struct ModelConfig {
  int obs_dim = 24;
  int num_actions = 4;
  int max_len = 45;  // longest window (context + burn-in)
  int d_model = 128;
  int heads = 8;
  int layers = 2;
  int ffn = 512;
  double dropout = 0.4;
  bool pre_ln = true;
  bool gelu = true;  // false: ReLU
  bool mlp_head = false;
  bool qkv_bias = false;
  double init_std = 0.02;
};

template <typename T>
class Block {
 public:
  using MatrixRefT = nn::MatrixRef<T>;

  Block(const std::string& name, const ModelConfig& c)
      : pre_ln_(c.pre_ln),
        gelu_(c.gelu),
        ln1_(name + ".ln1", c.d_model),
        attn_(name + ".attn", c.d_model, c.heads, c.qkv_bias, c.dropout),
        ln2_(name + ".ln2", c.d_model),
        fc1_(name + ".fc1", c.d_model, c.ffn),
        fc2_(name + ".fc2", c.ffn, c.d_model),
        drop_attn_(c.dropout),
        drop_ffn_(c.dropout) {}

  void Init(double std, Rng& rng) {
    attn_.Init(std, rng);
    fc1_.Init(std, rng);
    fc2_.Init(std, rng);
  }

  // x: [n, d] in place.
  void Forward(MatrixRefT x, int batch, int length, bool dropout, Rng& rng) {
    const Eigen::Index n = x.rows(), d = x.cols();
    auto h = h_.Get(n, d);
    auto a = a_.Get(n, d);
    auto f = f_.Get(n, fc1_.out());
    auto g = g_.Get(n, fc1_.out());
    if (pre_ln_) {
      ln1_.Forward(x, h);
      attn_.Forward(h, batch, length, dropout, rng, a);
      drop_attn_.ForwardAdd(a, x, x, dropout, rng);
      ln2_.Forward(x, h);
      FeedForward(h, f, g, a);
      drop_ffn_.ForwardAdd(a, x, x, dropout, rng);
    } else {
      attn_.Forward(x, batch, length, dropout, rng, a);
      drop_attn_.ForwardAdd(a, x, a, dropout, rng);
      ln1_.Forward(a, x);
      h = x;  // fc1's input
      FeedForward(h, f, g, a);
      drop_ffn_.ForwardAdd(a, x, a, dropout, rng);
      ln2_.Forward(a, x);
    }
  }

  // Acting: row n-1 of what Forward(x, 1, n, ...) leaves in x, into
  // out: [1, d]; x: [n, d] is not changed. The same draws from `rng` and the
  // same dropout mask values as Forward (see CausalSelfAttention::
  // ForwardLast). Keeps nothing for Backward. `weights`: as in
  // CausalSelfAttention::ForwardLast.
  void ForwardLast(const nn::ConstMatrixRef<T>& x, bool dropout, Rng& rng,
                   MatrixRefT out, T* weights = nullptr) {
    const Eigen::Index n = x.rows(), d = x.cols();
    const Eigen::Index last = (n - 1) * d;  // offset of row n-1 in [n, d]
    auto a = a_.Get(1, d);
    auto f = f_.Get(1, fc1_.out());
    auto g = g_.Get(1, fc1_.out());
    if (pre_ln_) {
      auto h = h_.Get(n, d);
      ln1_.Forward(x, h);
      attn_.ForwardLast(h, dropout, rng, a, weights);
      drop_attn_.ForwardAt(a, last, dropout, rng);
      out = x.bottomRows(1) + a;
      auto h1 = h.topRows(1);
      ln2_.Forward(out, h1);
      FeedForward(h1, f, g, a);
      drop_ffn_.ForwardAt(a, last, dropout, rng);
      out += a;
    } else {
      attn_.ForwardLast(x, dropout, rng, a, weights);
      drop_attn_.ForwardAt(a, last, dropout, rng);
      a += x.bottomRows(1);
      ln1_.Forward(a, out);
      FeedForward(out, f, g, a);
      drop_ffn_.ForwardAt(a, last, dropout, rng);
      a += out;
      ln2_.Forward(a, out);
    }
  }

  // dx: [n, d] in place (gradient wrt the block output in, wrt its input out).
  void Backward(MatrixRefT dx) {
    const Eigen::Index n = dx.rows(), d = dx.cols();
    auto h = h_.View(n, d);
    auto f = f_.View(n, fc1_.out());
    auto g = g_.View(n, fc1_.out());
    auto dh = dh_.Get(n, d);
    auto df = df_.Get(n, fc1_.out());
    auto da = da_.Get(n, d);
    if (pre_ln_) {
      // x2 = x1 + drop(fc2(act(fc1(ln2(x1)))))
      drop_ffn_.Backward(dx, da);
      fc2_.Backward(g, da, df);
      ActivationBackward(f, df);
      // h holds ln2's output, fc1's input
      fc1_.Backward(h, df, dh);
      ln2_.Backward(dh, da);
      dx += da;
      // x1 = x + drop(attn(ln1(x)))
      drop_attn_.Backward(dx, da);
      attn_.Backward(da, dh);
      ln1_.Backward(dh, da);
      dx += da;
    } else {
      // x2 = ln2(x1 + drop(fc2(act(fc1(x1)))))
      ln2_.Backward(dx, da);  // da: grad of the residual sum
      dx = da;                // the skip path into x1
      drop_ffn_.Backward(da);
      fc2_.Backward(g, da, df);
      ActivationBackward(f, df);
      fc1_.Backward(h, df, dh);
      dx += dh;
      // x1 = ln1(x + drop(attn(x)))
      ln1_.Backward(dx, da);
      dx = da;
      drop_attn_.Backward(da);
      attn_.Backward(da, dh);
      dx += dh;
    }
  }

  void CollectParameters(nn::ParameterList<T>& out) {
    ln1_.CollectParameters(out);
    attn_.CollectParameters(out);
    ln2_.CollectParameters(out);
    fc1_.CollectParameters(out);
    fc2_.CollectParameters(out);
  }

  nn::CausalSelfAttention<T>& attention() { return attn_; }

 private:
  // a = fc2(act(fc1(h))), keeping fc1's output f (with its bias) and the
  // activation g for Backward; the bias and the activation in one pass.
  void FeedForward(const nn::ConstMatrixRef<T>& h, MatrixRefT f, MatrixRefT g, MatrixRefT a) {
    fc1_.ForwardProduct(h, f);
    if (gelu_) {
      nn::Gelu<T>::ForwardBiased(f, fc1_.bias().value, g);
    } else {
      nn::Relu<T>::ForwardBiased(f, fc1_.bias().value, g);
    }
    fc2_.Forward(g, a);
  }
  // df *= act'(f) in place.
  void ActivationBackward(const nn::ConstMatrixRef<T>& f, MatrixRefT df) {
    if (gelu_) {
      nn::Gelu<T>::BackwardGiven(f, df, df);
    } else {
      nn::Relu<T>::BackwardGiven(f, df, df);
    }
  }

  bool pre_ln_;
  bool gelu_;
  nn::LayerNorm<T> ln1_;
  nn::CausalSelfAttention<T> attn_;
  nn::LayerNorm<T> ln2_;
  nn::Linear<T> fc1_;
  nn::Linear<T> fc2_;
  nn::Dropout<T> drop_attn_;
  nn::Dropout<T> drop_ffn_;
  nn::Workspace<T> h_, a_, f_, g_, dh_, df_, da_;
};

template <typename T>
class Model {
 public:
  explicit Model(const ModelConfig& c)
      : config_(c),
        embed_("embed", c.obs_dim, c.d_model),
        pos_("pos", c.max_len, c.d_model),
        drop_(c.dropout),
        ln_f_("ln_f", c.d_model),
        head_(c.mlp_head ? "head.0" : "head", c.d_model,
              c.mlp_head ? c.d_model : c.num_actions),
        head2_("head.2", c.d_model, c.num_actions) {
    for (int i = 0; i < c.layers; ++i) {
      blocks_.push_back(std::make_unique<Block<T>>("blocks." + std::to_string(i), c));
    }
  }

  const ModelConfig& config() const { return config_; }

  void Init(Rng& rng) {
    const double s = config_.init_std;
    embed_.Init(s, rng);
    pos_.Init(s, rng);
    for (auto& b : blocks_) b->Init(s, rng);
    head_.Init(s, rng);
    if (config_.mlp_head) head2_.Init(s, rng);
  }

  // obs: [batch*length, obs_dim] -> q: [batch*length, num_actions].
  void Forward(const nn::ConstMatrixRef<T>& obs, int batch, int length,
               bool dropout, Rng& rng, nn::MatrixRef<T> q) {
    batch_ = batch;
    length_ = length;
    const Eigen::Index n = static_cast<Eigen::Index>(batch) * length;
    obs_ws_.Get(n, config_.obs_dim) = obs;
    auto x = Embed(obs, batch, length, dropout, rng);
    for (auto& b : blocks_) b->Forward(x, batch, length, dropout, rng);
    Head(x, q);
  }

  // Acting: the Q-values of the last position of one sequence, obs:
  // [n, obs_dim] -> q: [1, num_actions]; the same as row n-1 of
  // Forward(obs, 1, n, ...) up to float rounding (checked in dtqn_test),
  // with the same draws from `rng`, at about 58% of its arithmetic (L = 45):
  // the last block computes keys and values for every position but its query,
  // attention, feed-forward and everything after for the last position
  // only. Keeps nothing for Backward.
  //
  // With `attention` (null: not kept) it also writes the attention weights
  // of the last query over the n keys, before attention dropout, for every
  // layer and head: [layers * heads, n] row-major, row l * heads + h for
  // layer l, head h; the same as the last rows of Forward's
  // attention_weights() up to float rounding (dtqn_test), the rest
  // unchanged (no draw, the same arithmetic).
  void ForwardLast(const nn::ConstMatrixRef<T>& obs, bool dropout, Rng& rng,
                   nn::MatrixRef<T> q, T* attention = nullptr) {
    const int length = static_cast<int>(obs.rows());
    const Eigen::Index per_layer =
        static_cast<Eigen::Index>(config_.heads) * length;
    auto x = Embed(obs, 1, length, dropout, rng);
    for (size_t i = 0; i + 1 < blocks_.size(); ++i) {
      blocks_[i]->Forward(x, 1, length, dropout, rng);
      if (attention != nullptr) {
        blocks_[i]->attention().LastQueryWeights(
            attention + static_cast<Eigen::Index>(i) * per_layer);
      }
    }
    auto last = last_.Get(1, config_.d_model);
    T* last_weights =
        attention != nullptr
            ? attention +
                  static_cast<Eigen::Index>(blocks_.size() - 1) * per_layer
            : nullptr;
    blocks_.back()->ForwardLast(x, dropout, rng, last, last_weights);
    Head(last, q);
  }

  void Backward(const nn::ConstMatrixRef<T>& dq) {
    const Eigen::Index n = static_cast<Eigen::Index>(batch_) * length_;
    const int d = config_.d_model;
    auto z = z_.View(n, d);
    auto dz = dz_.Get(n, d);
    if (config_.mlp_head) {
      auto hid_act = hid_act_.View(n, d);
      auto dhid = dhid_.Get(n, d);
      head2_.Backward(hid_act, dq, dhid);
      head_relu_.Backward(dhid, dhid);
      head_.Backward(z, dhid, dz);
    } else {
      head_.Backward(z, dq, dz);
    }
    auto dx = dx_.Get(n, d);
    if (config_.pre_ln) {
      ln_f_.Backward(dz, dx);
    } else {
      dx = dz;
    }
    for (auto it = blocks_.rbegin(); it != blocks_.rend(); ++it) (*it)->Backward(dx);
    drop_.Backward(dx);
    pos_.Backward(dx, batch_, length_);
    embed_.BackwardParams(obs_ws_.View(n, config_.obs_dim), dx);
  }

  nn::ParameterList<T> Parameters() {
    nn::ParameterList<T> out;
    embed_.CollectParameters(out);
    pos_.CollectParameters(out);
    for (auto& b : blocks_) b->CollectParameters(out);
    if (config_.pre_ln) ln_f_.CollectParameters(out);
    head_.CollectParameters(out);
    if (config_.mlp_head) head2_.CollectParameters(out);
    return out;
  }

  Block<T>& block(int i) { return *blocks_[static_cast<size_t>(i)]; }

 private:
  // x = dropout(embed(obs) + pos), in x_.
  nn::MatrixMap<T> Embed(const nn::ConstMatrixRef<T>& obs, int batch, int length, bool dropout,
                         Rng& rng) {
    auto x = x_.Get(obs.rows(), config_.d_model);
    embed_.Forward(obs, x);
    pos_.Forward(x, batch, length);
    drop_.Forward(x, dropout, rng);
    return x;
  }

  // q = head(ln_f(x)) (pre-LN) or head(x), keeping z (the head's input) and
  // the MLP head's hidden layer for Backward.
  void Head(const nn::ConstMatrixRef<T>& x, nn::MatrixRef<T> q) {
    const Eigen::Index n = x.rows();
    auto z = z_.Get(n, config_.d_model);
    if (config_.pre_ln) {
      ln_f_.Forward(x, z);
    } else {
      z = x;
    }
    if (config_.mlp_head) {
      auto hid = hid_.Get(n, config_.d_model);
      auto hid_act = hid_act_.Get(n, config_.d_model);
      head_.Forward(z, hid);
      head_relu_.Forward(hid, hid_act);
      head2_.Forward(hid_act, q);
    } else {
      head_.Forward(z, q);
    }
  }

  ModelConfig config_;
  int batch_ = 0;
  int length_ = 0;
  nn::Linear<T> embed_;
  nn::PositionalEmbedding<T> pos_;
  nn::Dropout<T> drop_;
  std::vector<std::unique_ptr<Block<T>>> blocks_;
  nn::LayerNorm<T> ln_f_;
  nn::Linear<T> head_;
  nn::Relu<T> head_relu_;
  nn::Linear<T> head2_;
  nn::Workspace<T> x_, z_, dz_, dx_, hid_, hid_act_, dhid_, obs_ws_, last_;
};

}  // namespace navlab::dtqn

#endif  // NAVLAB_PLUGINS_AGENTS_DTQN_MODEL_H_
