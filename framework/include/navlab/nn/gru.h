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
// is one [B, H] x [H, 3H] product per step.
#ifndef NAVLAB_NN_GRU_H_
#define NAVLAB_NN_GRU_H_

#include <cmath>
#include <string>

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
    gx.noalias() = xs * w_ih_.value.transpose();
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
      gh.noalias() = hprev * w_hh_.value.transpose();
      gh.rowwise() += b_hh_.value.row(0);
      for (Eigen::Index b = 0; b < B; ++b) {
        const T* gxr = gx.data() + (b * L + t) * 3 * H;
        const T* ghr = gh.data() + b * 3 * H;
        T* g = gates.data() + (t * B + b) * 3 * H;
        T* hn = ghn.data() + (t * B + b) * H;
        const T* hp = hs.data() + (t * B + b) * H;
        T* ho = hs.data() + ((t + 1) * B + b) * H;
        T* yo = y.data() + (b * L + t) * y.outerStride();
        for (Eigen::Index j = 0; j < H; ++j) {
          const T r = Sigmoid(gxr[j] + ghr[j]);
          const T z = Sigmoid(gxr[H + j] + ghr[H + j]);
          const T nn = std::tanh(gxr[2 * H + j] + r * ghr[2 * H + j]);
          g[j] = r;
          g[H + j] = z;
          g[2 * H + j] = nn;
          hn[j] = ghr[2 * H + j];
          ho[j] = (T(1) - z) * nn + z * hp[j];
          yo[j] = ho[j];
        }
      }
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
  void Backward(const ConstMatrixRef<T>& dy, MatrixRef<T> dx) {
    const Eigen::Index B = batch_, L = length_, H = h_;
    const Eigen::Index n = B * L;
    MatrixMap<T> xs = x_.View(n, in_);
    MatrixMap<T> hs = hs_.View((L + 1) * B, H);
    MatrixMap<T> gates = gates_.View(L * B, 3 * H);
    MatrixMap<T> ghn = ghn_.View(L * B, H);
    MatrixMap<T> dgx = dgx_.Get(n, 3 * H);
    MatrixMap<T> dgh = dgh_.Get(B, 3 * H);
    MatrixMap<T> dh = dh_.Get(B, H);
    dh.setZero();
    for (Eigen::Index t = L - 1; t >= 0; --t) {
      for (Eigen::Index b = 0; b < B; ++b) {
        const T* g = gates.data() + (t * B + b) * 3 * H;
        const T* hn = ghn.data() + (t * B + b) * H;
        const T* hp = hs.data() + (t * B + b) * H;
        const T* dyr = dy.data() + (b * L + t) * dy.outerStride();
        T* dhr = dh.data() + b * H;
        T* dgxr = dgx.data() + (b * L + t) * 3 * H;
        T* dghr = dgh.data() + b * 3 * H;
        for (Eigen::Index j = 0; j < H; ++j) {
          const T r = g[j], z = g[H + j], nn = g[2 * H + j];
          const T d = dhr[j] + dyr[j];
          const T dn = d * (T(1) - z) * (T(1) - nn * nn);
          const T dz = d * (hp[j] - nn) * z * (T(1) - z);
          const T dr = dn * hn[j] * r * (T(1) - r);
          dgxr[j] = dr;
          dgxr[H + j] = dz;
          dgxr[2 * H + j] = dn;
          dghr[j] = dr;
          dghr[H + j] = dz;
          dghr[2 * H + j] = dn * r;
          dhr[j] = d * z;  // the direct path; the matrix path is added below
        }
      }
      auto hprev = hs.middleRows(t * B, B);
      w_hh_.grad.noalias() += dgh.transpose() * hprev;
      b_hh_.grad.row(0) += dgh.colwise().sum();
      dh.noalias() += dgh * w_hh_.value;
    }
    w_ih_.grad.noalias() += dgx.transpose() * xs;
    b_ih_.grad.row(0) += dgx.colwise().sum();
    dx.noalias() = dgx * w_ih_.value;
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
  Workspace<T> x_, gx_, hs_, gates_, ghn_, gh_, dgx_, dgh_, dh_;
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_GRU_H_
