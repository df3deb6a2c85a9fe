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
// is one [B, H] x [H, 3H] product per step. The gates are computed on whole
// [B, H] blocks with Eigen's vectorised logistic and tanh.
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
    xs = x;
    MatrixMap<T> gx = gx_.Get(n, 3 * H);
    MatMul(xs, false, w_ih_.value, true, gx);
    gx.rowwise() += b_ih_.value.row(0);

    // hs holds h_0 .. h_L time-major: block t (rows t*B ..) is h_t.
    MatrixMap<T> hs = hs_.Get((L + 1) * B, H);
    if (state0 != nullptr) {
      hs.topRows(B) = Eigen::Map<const Matrix<T>>(state0, B, H);
    } else {
      hs.topRows(B).setZero();
    }
    MatrixMap<T> gates = gates_.Get(L * B, 3 * H);  // r, z, n per step
    MatrixMap<T> ghn = ghn_.Get(L * B, H);          // h W_hn^T + b_hn
    MatrixMap<T> gh = gh_.Get(B, 3 * H);
    for (Eigen::Index t = 0; t < L; ++t) {
      auto hprev = hs.middleRows(t * B, B);
      MatMul(hprev, false, w_hh_.value, true, gh);
      gh.rowwise() += b_hh_.value.row(0);
      // step t of every sequence: rows b*L + t of gx and y
      const ConstStridedMap<T> gxt(gx.data() + t * 3 * H, B, 3 * H,
                                   Eigen::OuterStride<>(L * 3 * H));
      auto g = gates.middleRows(t * B, B);
      auto r = g.leftCols(H).array();
      auto z = g.middleCols(H, H).array();
      auto nn = g.rightCols(H).array();
      r = (gxt.leftCols(H).array() + gh.leftCols(H).array()).logistic();
      z = (gxt.middleCols(H, H).array() + gh.middleCols(H, H).array()).logistic();
      nn = (gxt.rightCols(H).array() + r * gh.rightCols(H).array()).tanh();
      ghn.middleRows(t * B, B) = gh.rightCols(H);
      auto hnext = hs.middleRows((t + 1) * B, B);
      hnext.array() = (T(1) - z) * nn + z * hprev.array();
      StridedMap<T>(y.data() + t * y.outerStride(), B, H,
                    Eigen::OuterStride<>(L * y.outerStride())) = hnext;
    }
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
  // gate gradients of all steps are kept (time-major), so the weight
  // gradients are two deep products after the loop.
  void Backward(const ConstMatrixRef<T>& dy, MatrixRef<T> dx) {
    const Eigen::Index B = batch_, L = length_, H = h_;
    const Eigen::Index n = B * L;
    MatrixMap<T> xs = x_.View(n, in_);
    MatrixMap<T> hs = hs_.View((L + 1) * B, H);
    MatrixMap<T> gates = gates_.View(L * B, 3 * H);
    MatrixMap<T> ghn = ghn_.View(L * B, H);
    MatrixMap<T> dgx = dgx_.Get(n, 3 * H);      // batch-major, as gx
    MatrixMap<T> dgh = dgh_.Get(L * B, 3 * H);  // time-major, as gates
    MatrixMap<T> dh = dh_.Get(B, H);
    MatrixMap<T> d = d_.Get(B, H);
    dh.setZero();
    for (Eigen::Index t = L - 1; t >= 0; --t) {
      const auto g = gates.middleRows(t * B, B);
      const auto r = g.leftCols(H).array();
      const auto z = g.middleCols(H, H).array();
      const auto nn = g.rightCols(H).array();
      const auto hn = ghn.middleRows(t * B, B).array();
      const auto hp = hs.middleRows(t * B, B).array();
      const ConstStridedMap<T> dyt(dy.data() + t * dy.outerStride(), B, H,
                                   Eigen::OuterStride<>(L * dy.outerStride()));
      StridedMap<T> dgxt(dgx.data() + t * 3 * H, B, 3 * H, Eigen::OuterStride<>(L * 3 * H));
      auto dght = dgh.middleRows(t * B, B);
      d.array() = dh.array() + dyt.array();
      auto dn = dgxt.rightCols(H).array();
      auto dz = dgxt.middleCols(H, H).array();
      auto dr = dgxt.leftCols(H).array();
      dn = d.array() * (T(1) - z) * (T(1) - nn * nn);
      dz = d.array() * (hp - nn) * z * (T(1) - z);
      dr = dn * hn * r * (T(1) - r);
      dght.leftCols(2 * H) = dgxt.leftCols(2 * H);
      dght.rightCols(H).array() = dn * r;
      // the direct path, then the matrix path
      dh.array() = d.array() * z;
      MatMul(dght, false, w_hh_.value, false, dh, /*accumulate=*/true);
    }
    MatMul(dgh, true, hs.topRows(L * B), false, w_hh_.grad, /*accumulate=*/true);
    b_hh_.grad.row(0) += dgh.colwise().sum();
    MatMul(dgx, true, xs, false, w_ih_.grad, /*accumulate=*/true);
    b_ih_.grad.row(0) += dgx.colwise().sum();
    MatMul(dgx, false, w_ih_.value, false, dx);
  }

  void CollectParameters(ParameterList<T>& out) {
    out.push_back(&w_ih_);
    out.push_back(&w_hh_);
    out.push_back(&b_ih_);
    out.push_back(&b_hh_);
  }

 private:
  int in_ = 0;
  int h_ = 0;
  int batch_ = 0;
  int length_ = 0;
  Parameter<T> w_ih_, w_hh_, b_ih_, b_hh_;
  Workspace<T> x_, gx_, hs_, gates_, ghn_, gh_, dgx_, dgh_, dh_, d_;
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_GRU_H_
