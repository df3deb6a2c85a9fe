// Causal multi-head self-attention (GPT-2 style), as PyTorch computes it:
//
//   [Q K V] = x Wqkv^T (+ b)                 x: [B*L, d], Wqkv: [3d, d]
//   for each sequence b and head h (dh = d / heads columns each):
//     S = Q_h K_h^T / sqrt(dh), masked to j <= i (causal)
//     P = softmax_rows(S)                     kept: attention_weights()
//     Y_h = dropout(P) V_h
//   y = [Y_1 .. Y_heads] Wproj^T + bproj
//
// Parameter names: "<name>.qkv.weight" [3d, d] (rows: all Q, then K, then
// V; head h owns columns h*dh .. h*dh+dh of each), "<name>.qkv.bias" when
// enabled, "<name>.proj.weight" [d, d], "<name>.proj.bias" [d].
#ifndef NAVLAB_NN_ATTENTION_H_
#define NAVLAB_NN_ATTENTION_H_

#include <cmath>
#include <limits>
#include <string>

#include "navlab/nn/dropout.h"
#include "navlab/nn/linear.h"
#include "navlab/nn/tensor.h"

namespace navlab::nn {

template <typename T>
class CausalSelfAttention {
 public:
  CausalSelfAttention() = default;
  CausalSelfAttention(const std::string& name, int d, int heads, bool qkv_bias,
                      double attention_dropout)
      : d_(d),
        heads_(heads),
        dh_(d / heads),
        qkv_(name + ".qkv", d, 3 * d, qkv_bias),
        proj_(name + ".proj", d, d, true),
        attn_drop_(attention_dropout) {}

  int d() const { return d_; }
  int heads() const { return heads_; }

  void Init(double std, Rng& rng) {
    qkv_.Init(std, rng);
    proj_.Init(std, rng);
  }

  // x, y: [batch*length, d]. `dropout` switches the attention-weight dropout.
  void Forward(const ConstMatrixRef<T>& x, int batch, int length, bool dropout,
               Rng& rng, MatrixRef<T> y) {
    batch_ = batch;
    length_ = length;
    const Eigen::Index n = static_cast<Eigen::Index>(batch) * length;
    const Eigen::Index L = length;
    MatrixMap<T> xs = x_.Get(n, d_);
    xs = x;
    MatrixMap<T> qkv = qkv_out_.Get(n, 3 * d_);
    qkv_.Forward(xs, qkv);

    MatrixMap<T> probs = probs_.Get(n * heads_, L);
    const T scale = T(1) / std::sqrt(static_cast<T>(dh_));
    for (int b = 0; b < batch; ++b) {
      for (int h = 0; h < heads_; ++h) {
        auto q = QkvBlock(qkv, b, 0, h);
        auto k = QkvBlock(qkv, b, 1, h);
        auto p = probs.middleRows((static_cast<Eigen::Index>(b) * heads_ + h) * L, L);
        p.noalias() = scale * (q * k.transpose());
        CausalSoftmax(p);
      }
    }

    // dropout acts on a copy, so the analysis sees the clean weights.
    MatrixMap<T> dropped = dropped_.Get(n * heads_, L);
    dropped = probs;
    attn_drop_.Forward(dropped, dropout, rng);

    MatrixMap<T> ctx = ctx_.Get(n, d_);
    for (int b = 0; b < batch; ++b) {
      for (int h = 0; h < heads_; ++h) {
        auto v = QkvBlock(qkv, b, 2, h);
        auto pd = dropped.middleRows((static_cast<Eigen::Index>(b) * heads_ + h) * L, L);
        StridedMap<T> out(ctx.data() + b * L * d_ + h * dh_, L, dh_,
                          Eigen::OuterStride<>(d_));
        out.noalias() = pd * v;
      }
    }
    proj_.Forward(ctx, y);
  }

  // dy: [batch*length, d] -> dx (overwritten); accumulates parameter grads.
  void Backward(const ConstMatrixRef<T>& dy, MatrixRef<T> dx) {
    const Eigen::Index L = length_;
    const Eigen::Index n = static_cast<Eigen::Index>(batch_) * length_;
    MatrixMap<T> xs = x_.View(n, d_);
    MatrixMap<T> qkv = qkv_out_.View(n, 3 * d_);
    MatrixMap<T> probs = probs_.View(n * heads_, L);
    MatrixMap<T> dropped = dropped_.View(n * heads_, L);
    MatrixMap<T> ctx = ctx_.View(n, d_);

    MatrixMap<T> dctx = dctx_.Get(n, d_);
    proj_.Backward(ctx, dy, dctx);

    MatrixMap<T> dqkv = dqkv_.Get(n, 3 * d_);
    MatrixMap<T> dp = dp_.Get(L, L);
    const T scale = T(1) / std::sqrt(static_cast<T>(dh_));
    for (int b = 0; b < batch_; ++b) {
      for (int h = 0; h < heads_; ++h) {
        const Eigen::Index block = (static_cast<Eigen::Index>(b) * heads_ + h) * L;
        auto q = QkvBlock(qkv, b, 0, h);
        auto k = QkvBlock(qkv, b, 1, h);
        auto v = QkvBlock(qkv, b, 2, h);
        auto dq = QkvBlock(dqkv, b, 0, h);
        auto dk = QkvBlock(dqkv, b, 1, h);
        auto dv = QkvBlock(dqkv, b, 2, h);
        auto p = probs.middleRows(block, L);
        auto pd = dropped.middleRows(block, L);
        ConstStridedMap<T> dout(dctx.data() + b * L * d_ + h * dh_, L, dh_,
                                Eigen::OuterStride<>(d_));
        // through Y = Pd V
        dp.noalias() = dout * v.transpose();
        dv.noalias() = pd.transpose() * dout;
        // through dropout, then softmax: dS = P * (dP - rowsum(dP * P))
        if (attn_drop_.active()) {
          dp.array() *= attn_drop_.mask(n * heads_, L).middleRows(block, L).array();
        }
        for (Eigen::Index i = 0; i < L; ++i) {
          const T dot = (dp.row(i).head(i + 1).array() * p.row(i).head(i + 1).array()).sum();
          dp.row(i).head(i + 1).array() =
              p.row(i).head(i + 1).array() * (dp.row(i).head(i + 1).array() - dot) * scale;
          dp.row(i).tail(L - i - 1).setZero();
        }
        // through S = scale Q K^T (scale folded into dS above)
        dq.noalias() = dp * k;
        dk.noalias() = dp.transpose() * q;
      }
    }
    qkv_.Backward(xs, dqkv, dx);
  }

  // The attention weights of the last Forward (before dropout):
  // [batch*heads*length, length]; row (b*heads + h)*length + i holds query
  // position i of sequence b, head h, over key positions 0..length-1.
  MatrixMap<T> attention_weights() {
    return probs_.View(static_cast<Eigen::Index>(batch_) * heads_ * length_, length_);
  }

  void CollectParameters(ParameterList<T>& out) {
    qkv_.CollectParameters(out);
    proj_.CollectParameters(out);
  }

  Linear<T>& qkv() { return qkv_; }
  Linear<T>& proj() { return proj_; }

 private:
  // Sequence b's block of Q (part 0), K (1) or V (2) for head h: [L, dh].
  StridedMap<T> QkvBlock(MatrixMap<T>& m, int b, int part, int h) const {
    return StridedMap<T>(m.data() + static_cast<Eigen::Index>(b) * length_ * 3 * d_ +
                             part * d_ + h * dh_,
                         length_, dh_, Eigen::OuterStride<>(3 * d_));
  }

  // Row-wise softmax over the causal part j <= i; the rest becomes 0.
  template <typename Block>
  static void CausalSoftmax(Block& s) {
    const Eigen::Index L = s.rows();
    for (Eigen::Index i = 0; i < L; ++i) {
      auto row = s.row(i).head(i + 1);
      const T max = row.maxCoeff();
      row.array() = (row.array() - max).exp();
      row /= row.sum();
      s.row(i).tail(L - i - 1).setZero();
    }
  }

  int d_ = 0;
  int heads_ = 1;
  int dh_ = 0;
  int batch_ = 0;
  int length_ = 0;
  Linear<T> qkv_;
  Linear<T> proj_;
  Dropout<T> attn_drop_;
  Workspace<T> x_, qkv_out_, probs_, dropped_, ctx_, dctx_, dqkv_, dp_;
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_ATTENTION_H_
