// GRU over sequences with backpropagation through time, as PyTorch's nn.GRU
// (one layer, gates in the order r, z, n):
//
//   r = sigmoid(x W_ir^T + b_ir + h W_hr^T + b_hr)
//   z = sigmoid(x W_iz^T + b_iz + h W_hz^T + b_hz)
//   n = tanh(x W_in^T + b_in + r * (h W_hn^T + b_hn))
//   h' = (1 - z) * n + z * h
//
//   x: [B*L, in] batch-major, y: [B*L, H] (the hidden state after each step)
//   "<name>.weight_ih_l0" [3H, in], "<name>.weight_hh_l0" [3H, H],
//   "<name>.bias_ih_l0" [3H], "<name>.bias_hh_l0" [3H]
//
// The input projection of all steps is one matrix product; the recurrence
// is one [B, H] x [H, 3H] product per step. Inside, steps are time-major
// (each step a contiguous [B, .] block); the gates are computed a row at a
// time with Eigen's vectorised logistic and tanh.
#ifndef NAVLAB_NN_GRU_H_
#define NAVLAB_NN_GRU_H_

#include <cmath>
#include <string>

#include "navlab/nn/gemm.h"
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

  // state0: [batch, H] row-major, or nullptr for zeros.
  void Forward(const ConstMatrixRef<T>& x, int batch, int length,
               const T* state0, MatrixRef<T> y) {
    batch_ = batch;
    length_ = length;
    const Eigen::Index B = batch, L = length, H = h_;
    const Eigen::Index n = B * L;
    MatrixMap<T> xs = x_.Get(n, in_);
    ToTimeMajor(x, B, L, xs);
    MatrixMap<T> gx = gx_.Get(n, 3 * H);
    MatMul(xs, false, w_ih_.value, true, gx);
    gx.rowwise() += b_ih_.value.row(0);

    // hs holds h_0 .. h_L: block t (rows t*B ..) is h_t.
    MatrixMap<T> hs = hs_.Get((L + 1) * B, H);
    if (state0 != nullptr) {
      hs.topRows(B) = Eigen::Map<const Matrix<T>>(state0, B, H);
    } else {
      hs.topRows(B).setZero();
    }
    MatrixMap<T> gates = gates_.Get(L * B, 3 * H);  // r, z, n per step
    MatrixMap<T> ghn = ghn_.Get(L * B, H);          // h W_hn^T + b_hn
    MatrixMap<T> gh = gh_.Get(B, 3 * H);
    const Bf16Operand* w_hh_rounded = RoundedForRows(w_hh_.value, B, w_hh_rounded_);
    for (Eigen::Index t = 0; t < L; ++t) {
      MatMul(hs.middleRows(t * B, B), false, w_hh_.value, true, gh, false, w_hh_rounded);
      // The gates one sequence at a time: each row's few arrays stay in L1
      // between the expressions (whole [B, 3H] blocks would not).
      for (Eigen::Index b = 0; b < B; ++b) {
        const Eigen::Index row = t * B + b;
        auto ghb = gh.row(b).array();
        ghb += b_hh_.value.row(0).array();
        const auto gxb = gx.row(row).array();
        auto g = gates.row(row).array();
        auto r = g.head(H);
        auto z = g.segment(H, H);
        auto nn = g.tail(H);
        r = (gxb.head(H) + ghb.head(H)).logistic();
        z = (gxb.segment(H, H) + ghb.segment(H, H)).logistic();
        nn = (gxb.tail(H) + r * ghb.tail(H)).tanh();
        ghn.row(row) = gh.row(b).tail(H);
        hs.row(row + B).array() = (T(1) - z) * nn + z * hs.row(row).array();
      }
    }
    ToBatchMajor(hs.bottomRows(n), B, L, y);
  }

  // The state after the last step of the last Forward: [batch, H].
  Eigen::Map<Matrix<T>> final_state() {
    return Eigen::Map<Matrix<T>>(hs_.View((length_ + 1) * batch_, h_).data() +
                            static_cast<Eigen::Index>(length_) * batch_ * h_,
                        batch_, h_);
  }

  // dy: [B*L, H]; writes dx: [B*L, in]. The initial state gets no gradient
  // (training windows start from a constant state).
  //
  // Per step only the [B, 3H] x [3H, H] product into dh is sequential; the
  // gate gradients of all steps are kept, so the weight gradients are two
  // deep products after the loop.
  void Backward(const ConstMatrixRef<T>& dy, MatrixRef<T> dx) {
    const Eigen::Index B = batch_, L = length_, H = h_;
    const Eigen::Index n = B * L;
    MatrixMap<T> xs = x_.View(n, in_);
    MatrixMap<T> hs = hs_.View((L + 1) * B, H);
    MatrixMap<T> gates = gates_.View(L * B, 3 * H);
    MatrixMap<T> ghn = ghn_.View(L * B, H);
    MatrixMap<T> dys = dy_.Get(n, H);
    ToTimeMajor(dy, B, L, dys);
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
      for (Eigen::Index b = 0; b < B; ++b) {
        const Eigen::Index row = t * B + b;
        const auto g = gates.row(row).array();
        const auto r = g.head(H);
        const auto z = g.segment(H, H);
        const auto nn = g.tail(H);
        const auto hn = ghn.row(row).array();
        const auto hp = hs.row(row).array();
        auto dgxb = dgx.row(row).array();
        auto dghb = dgh.row(row).array();
        auto dhb = dh.row(b).array();
        auto db = d.row(b).array();
        db = dhb + dys.row(row).array();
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
      MatMul(dgh.middleRows(t * B, B), false, w_hh_.value, false, dh, /*accumulate=*/true,
             w_hh_rounded);
    }
    MatMul(dgh, true, hs.topRows(n), false, w_hh_.grad, /*accumulate=*/true);
    MatMul(dgx, true, xs, false, w_ih_.grad, /*accumulate=*/true);
    MatrixMap<T> dxs = dx_.Get(n, in_);
    MatMul(dgx, false, w_ih_.value, false, dxs);
    ToBatchMajor(dxs, B, L, dx);
  }

  void CollectParameters(ParameterList<T>& out) {
    out.push_back(&w_ih_);
    out.push_back(&w_hh_);
    out.push_back(&b_ih_);
    out.push_back(&b_hh_);
  }

 private:
  // Inside, every [B*L, .] buffer is time-major (row t*B + b is step t of
  // sequence b), so that a step reads and writes contiguous [B, .] blocks;
  // the interface is batch-major (row b*L + t). These convert.
  template <typename In, typename Out>
  static void ToTimeMajor(const In& in, Eigen::Index B, Eigen::Index L, Out&& out) {
    for (Eigen::Index b = 0; b < B; ++b) {
      for (Eigen::Index t = 0; t < L; ++t) out.row(t * B + b) = in.row(b * L + t);
    }
  }
  template <typename In, typename Out>
  static void ToBatchMajor(const In& in, Eigen::Index B, Eigen::Index L, Out&& out) {
    for (Eigen::Index b = 0; b < B; ++b) {
      for (Eigen::Index t = 0; t < L; ++t) out.row(b * L + t) = in.row(t * B + b);
    }
  }

  int in_ = 0;
  int h_ = 0;
  int batch_ = 0;
  int length_ = 0;
  Parameter<T> w_ih_, w_hh_, b_ih_, b_hh_;
  Workspace<T> x_, gx_, hs_, gates_, ghn_, gh_, dy_, dgx_, dgh_, dh_, d_, dx_;
  Bf16Operand w_hh_rounded_;  // the recurrent weight in bf16, once per pass
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_GRU_H_
