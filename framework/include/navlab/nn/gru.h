// GRU over sequences with backpropagation through time, as PyTorch's nn.GRU
// (one layer, gates in the order r, z, n):
//
//   r = sigmoid(x W_ir^T + b_ir + h W_hr^T + b_hr)
//   z = sigmoid(x W_iz^T + b_iz + h W_hz^T + b_hz)
//   n = tanh(x W_in^T + b_in + r * (h W_hn^T + b_hn))
//   h' = (1 - z) * n + z * h
//
//   x: [B*L, in], y: [B*L, H] (the hidden state after each step),
//   batch-major (Forward) or time-major (ForwardTimeMajor)
//   "<name>.weight_ih_l0" [3H, in], "<name>.weight_hh_l0" [3H, H],
//   "<name>.bias_ih_l0" [3H], "<name>.bias_hh_l0" [3H]
//
// The input projection of all steps is one matrix product; the recurrence
// is one [B, H] x [H, 3H] product per step. The steps are time-major inside
// (each step a contiguous [B, .] block), and the gates are computed a row at
// a time with Eigen's vectorised logistic and tanh.
#ifndef NAVLAB_NN_GRU_H_
#define NAVLAB_NN_GRU_H_

#include <cmath>
#include <string>

#include "navlab/nn/gemm.h"
#include "navlab/nn/helper_thread.h"
#include "navlab/nn/tensor.h"

namespace navlab::nn {

template <typename T>
T Sigmoid(T x) {
  return T(1) / (T(1) + std::exp(-x));
}

template <typename T>
class Gru {
 public:
  Gru() = default;
  Gru(const std::string& name, int in, int hidden)
      : in_(in),
        h_(hidden),
        w_ih_(name + ".weight_ih_l0", 3 * hidden, in, {3 * hidden, in}),
        w_hh_(name + ".weight_hh_l0", 3 * hidden, hidden, {3 * hidden, hidden}),
        b_ih_(name + ".bias_ih_l0", 1, 3 * hidden, {3 * hidden}),
        b_hh_(name + ".bias_hh_l0", 1, 3 * hidden, {3 * hidden}) {}

  int hidden() const { return h_; }
  // The recurrent state is h: [B, H].
  int state_size() const { return h_; }

  // PyTorch's default: every weight and bias ~ U(-1/sqrt(H), 1/sqrt(H)).
  void Init(Rng& rng) {
    const double bound = 1.0 / std::sqrt(static_cast<double>(h_));
    for (Parameter<T>* p : {&w_ih_, &w_hh_, &b_ih_, &b_hh_}) {
      InitUniform(p->value, bound, rng);
    }
  }

  // Batch-major (row b*L + t is step t of sequence b, the layers'
  // convention): x: [B*L, in] -> y: [B*L, H]. state0: [batch, H] row-major,
  // or nullptr for zeros. Reorders into ForwardTimeMajor and back, keeping
  // the time-major copies for Backward.
  void Forward(const ConstMatrixRef<T>& x, int batch, int length, const T* state0,
               MatrixRef<T> y) {
    const Eigen::Index B = batch, L = length, n = B * L;
    MatrixMap<T> xs = x_.Get(n, in_);
    ToTimeMajor(x, B, L, xs);
    MatrixMap<T> ys = y_.Get(n, h_);
    ForwardTimeMajor(xs, batch, length, state0, ys);
    ToBatchMajor(ys, B, L, y);
  }

  // dy: [B*L, H] batch-major, for the last Forward; writes dx: [B*L, in].
  void Backward(const ConstMatrixRef<T>& dy, MatrixRef<T> dx) {
    const Eigen::Index B = batch_, L = length_, n = B * L;
    MatrixMap<T> dys = dy_.Get(n, h_);
    ToTimeMajor(dy, B, L, dys);
    MatrixMap<T> dxs = dx_.Get(n, in_);
    BackwardTimeMajor(x_.View(n, in_), y_.View(n, h_), dys, dxs);
    ToBatchMajor(dxs, B, L, dx);
  }

  // Time-major (row t*B + b is step t of sequence b, PyTorch's default
  // layout): x: [L*B, in] -> y: [L*B, H]. A network that keeps its
  // activations time-major (the DRQN) saves the reordering.
  void ForwardTimeMajor(const ConstMatrixRef<T>& x, int batch, int length, const T* state0,
                        MatrixRef<T> y) {
    batch_ = batch;
    length_ = length;
    has_state0_ = state0 != nullptr;
    const Eigen::Index B = batch, L = length, H = h_;
    const Eigen::Index n = B * L;
    MatrixMap<T> gx = gx_.Get(n, 3 * H);  // x W_ih^T; b_ih is added in the loop
    MatMul(x, false, w_ih_.value, true, gx);
    MatrixMap<T> h0 = h0_.Get(B, H);
    if (has_state0_) {
      h0 = Eigen::Map<const Matrix<T>>(state0, B, H);
    } else {
      h0.setZero();
    }
    MatrixMap<T> gates = gates_.Get(L * B, 3 * H);  // r, z, n per step
    MatrixMap<T> ghn = ghn_.Get(L * B, H);          // h W_hn^T + b_hn
    MatrixMap<T> gh = gh_.Get(B, 3 * H);
    const auto bih = b_ih_.value.row(0).array();
    const auto bhh = b_hh_.value.row(0).array();
    const Bf16Operand* w_hh_rounded = RoundedForRows(w_hh_.value, B, w_hh_rounded_);
    for (Eigen::Index t = 0; t < L; ++t) {
      const ConstStridedMap<T> hp = Previous(h0, y, t);
      if (t == 0 && !has_state0_) {
        gh.setZero();  // h_0 = 0: the product is zero
      } else {
        MatMul(hp, false, w_hh_.value, true, gh, false, w_hh_rounded);
      }
      // The gates one sequence at a time: each row's few arrays stay in L1
      // between the expressions (whole [B, 3H] blocks would not).
      for (Eigen::Index b = 0; b < B; ++b) {
        const Eigen::Index row = t * B + b;
        auto ghb = gh.row(b).array();
        ghb += bhh;
        const auto gxb = gx.row(row).array();
        auto g = gates.row(row).array();
        auto r = g.head(H);
        auto z = g.segment(H, H);
        auto nn = g.tail(H);
        r = ((gxb.head(H) + bih.head(H)) + ghb.head(H)).logistic();
        z = ((gxb.segment(H, H) + bih.segment(H, H)) + ghb.segment(H, H)).logistic();
        nn = ((gxb.tail(H) + bih.tail(H)) + r * ghb.tail(H)).tanh();
        ghn.row(row) = gh.row(b).tail(H);
        y.row(row).array() = (T(1) - z) * nn + z * hp.row(b).array();
      }
    }
    final_.Get(B, H) = y.bottomRows(B);
  }

  // dy: [L*B, H] time-major, for the last ForwardTimeMajor, whose input x
  // and output y the caller passes back (as to Linear::Backward); writes dx:
  // [L*B, in]. The initial state gets no gradient (training windows start
  // from a constant state).
  //
  // Per step only the [B, 3H] x [3H, H] product into dh is sequential; the
  // gate gradients of all steps are kept, so the weight gradients are two
  // deep products after the loop.
  void BackwardTimeMajor(const ConstMatrixRef<T>& x, const ConstMatrixRef<T>& y,
                         const ConstMatrixRef<T>& dy, MatrixRef<T> dx) {
    const Eigen::Index B = batch_, L = length_, H = h_;
    const Eigen::Index n = B * L;
    MatrixMap<T> h0 = h0_.View(B, H);
    MatrixMap<T> gates = gates_.View(L * B, 3 * H);
    MatrixMap<T> ghn = ghn_.View(L * B, H);
    MatrixMap<T> dgx = dgx_.Get(n, 3 * H);
    MatrixMap<T> dgh = dgh_.Get(n, 3 * H);
    MatrixMap<T> dh = dh_.Get(B, H);
    MatrixMap<T> d = d_.Get(B, H);
    dh.setZero();
    // the bias gradients, summed in the loop while the rows are in L1
    auto db_ih = b_ih_.grad.row(0).array();
    auto db_hh = b_hh_.grad.row(0).array();
    const Bf16Operand* w_hh_rounded = RoundedForRows(w_hh_.value, B, w_hh_rounded_);
    for (Eigen::Index t = L - 1; t >= 0; --t) {
      const ConstStridedMap<T> hps = Previous(h0, y, t);
      for (Eigen::Index b = 0; b < B; ++b) {
        const Eigen::Index row = t * B + b;
        const auto g = gates.row(row).array();
        const auto r = g.head(H);
        const auto z = g.segment(H, H);
        const auto nn = g.tail(H);
        const auto hn = ghn.row(row).array();
        const auto hp = hps.row(b).array();
        auto dgxb = dgx.row(row).array();
        auto dghb = dgh.row(row).array();
        auto dhb = dh.row(b).array();
        auto db = d.row(b).array();
        db = dhb + dy.row(row).array();
        auto dr = dgxb.head(H);
        auto dz = dgxb.segment(H, H);
        auto dn = dgxb.tail(H);
        dn = db * (T(1) - z) * (T(1) - nn * nn);
        dz = db * (hp - nn) * z * (T(1) - z);
        dr = dn * hn * r * (T(1) - r);
        dghb.head(2 * H) = dgxb.head(2 * H);
        dghb.tail(H) = dn * r;
        db_ih += dgxb;
        db_hh += dghb;
        // the direct path; the matrix path follows for the whole batch
        dhb = db * z;
      }
      // (after step 0, dh would be the initial state's gradient: unused)
      if (t > 0) {
        MatMul(dgh.middleRows(t * B, B), false, w_hh_.value, false, dh, /*accumulate=*/true,
               w_hh_rounded);
      }
    }
    // W_hh's gradient sums dgh_t^T h_{t-1}: h_0 (skipped when zero), then
    // h_1 .. h_{L-1}, the first L-1 blocks of y
    auto weight_gradients = [&] {
      if (has_state0_) {
        MatMul(dgh.topRows(B), true, h0, false, w_hh_.grad, /*accumulate=*/true);
      }
      if (L > 1) {
        MatMul(dgh.bottomRows(n - B), true, y.topRows(n - B), false, w_hh_.grad,
               /*accumulate=*/true);
      }
      MatMul(dgx, true, x, false, w_ih_.grad, /*accumulate=*/true);
    };
    // with a helper thread (ScopedHelper), the two at the same time
    InParallel(WorthAHelper(n, in_, 3 * H), weight_gradients,
               [&] { MatMul(dgx, false, w_ih_.value, false, dx); });
  }

  // The state after the last step of the last Forward: [batch, H].
  Eigen::Map<Matrix<T>> final_state() {
    return Eigen::Map<Matrix<T>>(final_.View(batch_, h_).data(), batch_, h_);
  }

  void CollectParameters(ParameterList<T>& out) {
    out.push_back(&w_ih_);
    out.push_back(&w_hh_);
    out.push_back(&b_ih_);
    out.push_back(&b_hh_);
  }

 private:
  // h_{t}, the state before step t: h0 for t = 0, else block t-1 of y.
  template <typename H0, typename Y>
  static ConstStridedMap<T> Previous(const H0& h0, const Y& y, Eigen::Index t) {
    const Eigen::Index B = h0.rows();
    if (t == 0) return ConstStridedMap<T>(h0.data(), B, h0.cols(), Eigen::OuterStride<>(h0.cols()));
    return ConstStridedMap<T>(y.data() + (t - 1) * B * y.outerStride(), B, y.cols(),
                              Eigen::OuterStride<>(y.outerStride()));
  }

  int in_ = 0;
  int h_ = 0;
  int batch_ = 0;
  int length_ = 0;
  bool has_state0_ = false;
  Parameter<T> w_ih_, w_hh_, b_ih_, b_hh_;
  // x_, y_, dy_, dx_: the batch-major interface's time-major copies
  Workspace<T> x_, y_, dy_, dx_, gx_, h0_, final_, gates_, ghn_, gh_, dgx_, dgh_, dh_, d_;
  Bf16Operand w_hh_rounded_;  // the recurrent weight in bf16, once per pass
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_GRU_H_
