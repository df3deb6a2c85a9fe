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

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>

#include "navlab/nn/causal_kernels.h"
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

    // Score blocks have rows padded to lp (see causal_kernels.h), one
    // (sequence, head) block at a time: scores, softmax and, while the block
    // is in L1, its dropout; then every block's combination with V (two
    // passes measured no slower than one fused pass).
    const Eigen::Index lp = Kernels::Padded(L);
    MatrixMap<T> probs = probs_.Get(n * heads_, lp);
    T* kt = kt_.Get(dh_, lp).data();
    const T scale = T(1) / std::sqrt(static_cast<T>(dh_));
    // Dropout acts on a copy, so the analysis sees the clean weights; its
    // mask is the one a Forward over all [n * heads, lp] weights draws.
    dropout_active_ = dropout && attn_drop_.p() > 0.0;
    uint64_t key = 0;
    T* mask = dropout_active_ ? attn_drop_.PrepareMask(n * heads_, lp, rng, &key).data() : nullptr;
    T* dropped = dropout_active_ ? dropped_.Get(n * heads_, lp).data() : nullptr;
    MatrixMap<T> ctx = ctx_.Get(n, d_);
    const Eigen::Index block_size = L * lp;
    for (int b = 0; b < batch; ++b) {
      for (int h = 0; h < heads_; ++h) {
        const Eigen::Index block = (static_cast<Eigen::Index>(b) * heads_ + h) * block_size;
        T* p = probs.data() + block;
        Kernels::Scores(L, dh_, QkvData(qkv, b, 0, h), 3 * d_, QkvData(qkv, b, 1, h), 3 * d_,
                        scale, kt, p);
        Kernels::Softmax(L, p);
        if (dropout_active_) {
          attn_drop_.FillMask(mask + block, block, block_size, key);
          for (Eigen::Index e = 0; e < block_size; ++e) dropped[block + e] = p[e] * mask[block + e];
        }
      }
    }
    const T* weights = dropout_active_ ? dropped : probs.data();
    for (int b = 0; b < batch; ++b) {
      for (int h = 0; h < heads_; ++h) {
        const Eigen::Index block = (static_cast<Eigen::Index>(b) * heads_ + h) * block_size;
        // Y_i = sum_{j <= i} Pd_ij V_j
        T* out = ctx.data() + b * L * d_ + h * dh_;
        Kernels::Combine(L, dh_, weights + block, QkvData(qkv, b, 2, h), 3 * d_, out, d_,
                         /*transposed=*/false);
      }
    }
    proj_.Forward(ctx, y);
  }

  // Acting: output row n-1 of Forward(x, 1, n, dropout, rng, .) for one
  // sequence x: [n, d], into y: [1, d]. Keys and values of every position,
  // the query of the last one only. Draws from `rng` exactly what Forward
  // draws and applies the same dropout mask values to that row, so it
  // equals Forward's last row up to float rounding. Keeps nothing for
  // Backward or attention_weights(). With `weights` (null: not kept) it also
  // writes the last query's weights, before dropout, [heads, n] row-major:
  // what LastQueryWeights gives after Forward, up to float rounding.
  void ForwardLast(const ConstMatrixRef<T>& x, bool dropout, Rng& rng,
                   MatrixRef<T> y, T* weights = nullptr) {
    const Eigen::Index n = x.rows();
    const Parameter<T>& w = qkv_.weight();
    MatrixMap<T> kv = qkv_out_.Get(n, 2 * d_);
    MatMul(x, false, w.value.middleRows(d_, 2 * d_), true, kv);
    MatrixMap<T> q = ctx_.Get(1, d_);
    MatMul(x.bottomRows(1), false, w.value.topRows(d_), true, q);
    if (qkv_.has_bias()) {
      const auto bias = qkv_.bias().value.row(0);
      kv.rowwise() += bias.segment(d_, 2 * d_);
      q.row(0) += bias.head(d_);
    }
    const bool drop = dropout && attn_drop_.p() > 0.0;
    const uint64_t key = drop ? rng.Next() : 0;
    const Eigen::Index lp = Kernels::Padded(n);
    MatrixMap<T> p = probs_.Get(1, n);
    MatrixMap<T> mask = dropped_.Get(1, n);
    MatrixMap<T> out = dctx_.Get(1, d_);
    const T scale = T(1) / std::sqrt(static_cast<T>(dh_));
    for (int h = 0; h < heads_; ++h) {
      const ConstStridedMap<T> k(kv.data() + h * dh_, n, dh_, Eigen::OuterStride<>(2 * d_));
      const ConstStridedMap<T> v(kv.data() + d_ + h * dh_, n, dh_, Eigen::OuterStride<>(2 * d_));
      p.noalias() = q.middleCols(h * dh_, dh_) * k.transpose();
      p *= scale;
      p.array() = (p.array() - p.maxCoeff()).exp();
      p /= p.sum();
      if (weights != nullptr)
        std::copy(p.data(), p.data() + n, weights + h * n);
      if (drop) {
        // Forward's mask over [heads * n, lp] score rows: row h * n + n - 1
        attn_drop_.FillMask(mask.data(), (h * n + n - 1) * lp, n, key);
        p.array() *= mask.array();
      }
      out.middleCols(h * dh_, dh_).noalias() = p * v;
    }
    proj_.Forward(out, y);
  }

  // dy: [batch*length, d] -> dx (overwritten); accumulates parameter grads.
  void Backward(const ConstMatrixRef<T>& dy, MatrixRef<T> dx) {
    const Eigen::Index L = length_;
    const Eigen::Index n = static_cast<Eigen::Index>(batch_) * length_;
    MatrixMap<T> xs = x_.View(n, d_);
    MatrixMap<T> qkv = qkv_out_.View(n, 3 * d_);
    const Eigen::Index lp = Kernels::Padded(L);
    const T* probs = probs_.View(n * heads_, lp).data();
    const T* weights = dropout_active_ ? dropped_.View(n * heads_, lp).data() : probs;
    MatrixMap<T> ctx = ctx_.View(n, d_);

    MatrixMap<T> dctx = dctx_.Get(n, d_);
    proj_.Backward(ctx, dy, dctx);

    MatrixMap<T> dqkv = dqkv_.Get(n, 3 * d_);
    T* dp = dp_.Get(L, lp).data();
    T* vt = kt_.Get(dh_, lp).data();
    const T* mask = dropout_active_ ? attn_drop_.mask(n * heads_, lp).data() : nullptr;
    const T scale = T(1) / std::sqrt(static_cast<T>(dh_));
    const Eigen::Index rs = 3 * d_;
    for (int b = 0; b < batch_; ++b) {
      for (int h = 0; h < heads_; ++h) {
        const Eigen::Index block = (static_cast<Eigen::Index>(b) * heads_ + h) * L * lp;
        const T* q = QkvData(qkv, b, 0, h);
        const T* k = QkvData(qkv, b, 1, h);
        const T* v = QkvData(qkv, b, 2, h);
        T* dq = QkvData(dqkv, b, 0, h);
        T* dk = QkvData(dqkv, b, 1, h);
        T* dv = QkvData(dqkv, b, 2, h);
        const T* dout = dctx.data() + b * L * d_ + h * dh_;
        // through Y = Pd V: dPd_ij = dY_i . V_j (j <= i), dV_j = sum_i Pd_ij dY_i
        Kernels::Scores(L, dh_, dout, d_, v, rs, T(1), vt, dp);
        Kernels::Combine(L, dh_, weights + block, dout, d_, dv, rs, /*transposed=*/true);
        // through dropout, then softmax: dS = P * (dP - rowsum(dP * P)),
        // with the scale of S folded in
        Kernels::SoftmaxBackward(L, probs + block, mask != nullptr ? mask + block : nullptr,
                                 scale, dp);
        // through S = scale Q K^T:
        // dQ_i = sum_{j <= i} dS_ij K_j, dK_j = sum_{i >= j} dS_ij Q_i
        Kernels::Combine(L, dh_, dp, k, rs, dq, rs, /*transposed=*/false);
        Kernels::Combine(L, dh_, dp, q, rs, dk, rs, /*transposed=*/true);
      }
    }
    qkv_.Backward(xs, dqkv, dx);
  }

  // The attention weights of the last Forward (before dropout):
  // [batch*heads*length, length]; row (b*heads + h)*length + i holds query
  // position i of sequence b, head h, over key positions 0..length-1.
  StridedMap<T> attention_weights() {
    const Eigen::Index lp = Kernels::Padded(length_);
    return StridedMap<T>(probs_.View(static_cast<Eigen::Index>(batch_) * heads_ * length_, lp).data(),
                         static_cast<Eigen::Index>(batch_) * heads_ * length_, length_,
                         Eigen::OuterStride<>(lp));
  }

  // After Forward(x, 1, n, ...) (one sequence): the weights of its last
  // query, position n-1, over the n keys, per head, before dropout, into
  // `out`: [heads, n] row-major (rows of attention_weights()).
  void LastQueryWeights(T* out) {
    const Eigen::Index n = length_;
    const StridedMap<T> p = attention_weights();
    for (int h = 0; h < heads_; ++h) {
      const T* row = p.data() + (h * n + n - 1) * p.outerStride();
      std::copy(row, row + n, out + h * n);
    }
  }

  void CollectParameters(ParameterList<T>& out) {
    qkv_.CollectParameters(out);
    proj_.CollectParameters(out);
  }

  Linear<T>& qkv() { return qkv_; }
  Linear<T>& proj() { return proj_; }

 private:
  // Sequence b's block of Q (part 0), K (1) or V (2) for head h: [L, dh]
  // with row stride 3d.
  T* QkvData(MatrixMap<T>& m, int b, int part, int h) const {
    return m.data() + static_cast<Eigen::Index>(b) * length_ * 3 * d_ + part * d_ + h * dh_;
  }

  // The attention products work on one (sequence, head) block of L x L
  // scores and [L, dh] rows at a time, on the causal part only (j <= i):
  // half the arithmetic of a dense product, and no packing, which dominates
  // GEMM calls this small. Inner loops run over contiguous memory.

  using Kernels = internal::CausalKernels<T>;

  int d_ = 0;
  int heads_ = 1;
  int dh_ = 0;
  int batch_ = 0;
  int length_ = 0;
  bool dropout_active_ = false;
  Linear<T> qkv_;
  Linear<T> proj_;
  Dropout<T> attn_drop_;
  Workspace<T> x_, qkv_out_, probs_, dropped_, ctx_, dctx_, dqkv_, dp_, kt_;
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_ATTENTION_H_
