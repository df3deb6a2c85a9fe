// LSTM over sequences with backpropagation through time, as PyTorch's
// nn.LSTM (one layer, gates in the order i, f, g, o):
//
//   [i f g o] = x W_ih^T + b_ih + h W_hh^T + b_hh
//   i, f, o = sigmoid(.), g = tanh(.)
//   c' = f * c + i * g,   h' = o * tanh(c')
//
//   x: [B*L, in], y: [B*L, H] (h after each step), batch-major (Forward)
//   or time-major (ForwardTimeMajor)
//   "<name>.weight_ih_l0" [4H, in], "<name>.weight_hh_l0" [4H, H],
//   "<name>.bias_ih_l0" [4H], "<name>.bias_hh_l0" [4H]
// The recurrent state of a sequence is [h, c]: [B, 2H].
#ifndef NAVLAB_NN_LSTM_H_
#define NAVLAB_NN_LSTM_H_

#include <cmath>
#include <string>

#include "navlab/nn/gemm.h"
#include "navlab/nn/gru.h"  // Sigmoid
#include "navlab/nn/tensor.h"

namespace navlab::nn {

template <typename T>
class Lstm {
 public:
  Lstm() = default;
  Lstm(const std::string& name, int in, int hidden)
      : in_(in),
        h_(hidden),
        w_ih_(name + ".weight_ih_l0", 4 * hidden, in, {4 * hidden, in}),
        w_hh_(name + ".weight_hh_l0", 4 * hidden, hidden, {4 * hidden, hidden}),
        b_ih_(name + ".bias_ih_l0", 1, 4 * hidden, {4 * hidden}),
        b_hh_(name + ".bias_hh_l0", 1, 4 * hidden, {4 * hidden}) {}

  int hidden() const { return h_; }
  int state_size() const { return 2 * h_; }

  void Init(Rng& rng) {
    const double bound = 1.0 / std::sqrt(static_cast<double>(h_));
    for (Parameter<T>* p : {&w_ih_, &w_hh_, &b_ih_, &b_hh_}) {
      InitUniform(p->value, bound, rng);
    }
  }

  // Batch-major (row b*L + t is step t of sequence b): x: [B*L, in] -> y:
  // [B*L, H]. state0: [batch, 2H] ([h, c] per row), or nullptr for zeros.
  void Forward(const ConstMatrixRef<T>& x, int batch, int length, const T* state0,
               MatrixRef<T> y) {
    MatrixMap<T> xs = x_.Get(x.rows(), in_);
    xs = x;  // kept for Backward
    Run(xs, batch, length, state0, y, /*time_major=*/false);
  }

  // dy: [B*L, H] batch-major, for the last Forward; writes dx: [B*L, in].
  // The initial state gets no gradient.
  void Backward(const ConstMatrixRef<T>& dy, MatrixRef<T> dx) {
    RunBackward(x_.View(static_cast<Eigen::Index>(batch_) * length_, in_), dy, dx, false);
  }

  // Time-major (row t*B + b), as Gru::ForwardTimeMajor.
  void ForwardTimeMajor(const ConstMatrixRef<T>& x, int batch, int length, const T* state0,
                        MatrixRef<T> y) {
    Run(x, batch, length, state0, y, /*time_major=*/true);
  }

  // As Gru::BackwardTimeMajor: x and y are the last ForwardTimeMajor's input
  // and output (y is not needed: the cell keeps its states).
  void BackwardTimeMajor(const ConstMatrixRef<T>& x, const ConstMatrixRef<T>& y,
                         const ConstMatrixRef<T>& dy, MatrixRef<T> dx) {
    (void)y;
    RunBackward(x, dy, dx, true);
  }

  // Writes the state after the last step, [batch, 2H], into `out`.
  void FinalState(T* out) {
    const Eigen::Index B = batch_, L = length_, H = h_;
    MatrixMap<T> hs = hs_.View((L + 1) * B, H);
    MatrixMap<T> cs = cs_.View((L + 1) * B, H);
    for (Eigen::Index b = 0; b < B; ++b) {
      for (Eigen::Index j = 0; j < H; ++j) {
        out[b * 2 * H + j] = hs(L * B + b, j);
        out[b * 2 * H + H + j] = cs(L * B + b, j);
      }
    }
  }

  void CollectParameters(ParameterList<T>& out) {
    out.push_back(&w_ih_);
    out.push_back(&w_hh_);
    out.push_back(&b_ih_);
    out.push_back(&b_hh_);
  }

 private:
  // The row of step t of sequence b in x, y, dy, dx and the gate
  // pre-activations of the input.
  static Eigen::Index Row(bool time_major, Eigen::Index B, Eigen::Index L, Eigen::Index b,
                          Eigen::Index t) {
    return time_major ? t * B + b : b * L + t;
  }

  void Run(const ConstMatrixRef<T>& x, int batch, int length, const T* state0,
           MatrixRef<T> y, bool time_major) {
    batch_ = batch;
    length_ = length;
    const Eigen::Index B = batch, L = length, H = h_;
    const Eigen::Index n = B * L;
    MatrixMap<T> gx = gx_.Get(n, 4 * H);
    MatMul(x, false, w_ih_.value, true, gx);
    gx.rowwise() += b_ih_.value.row(0);

    // time-major: block t of hs/cs is the state before step t; block L the
    // final state.
    MatrixMap<T> hs = hs_.Get((L + 1) * B, H);
    MatrixMap<T> cs = cs_.Get((L + 1) * B, H);
    if (state0 != nullptr) {
      for (Eigen::Index b = 0; b < B; ++b) {
        for (Eigen::Index j = 0; j < H; ++j) {
          hs(b, j) = state0[b * 2 * H + j];
          cs(b, j) = state0[b * 2 * H + H + j];
        }
      }
    } else {
      hs.topRows(B).setZero();
      cs.topRows(B).setZero();
    }
    MatrixMap<T> gates = gates_.Get(L * B, 4 * H);  // i, f, g, o (activated)
    MatrixMap<T> gh = gh_.Get(B, 4 * H);
    const Bf16Operand* w_hh_rounded = RoundedForRows(w_hh_.value, B, w_hh_rounded_);
    for (Eigen::Index t = 0; t < L; ++t) {
      MatMul(hs.middleRows(t * B, B), false, w_hh_.value, true, gh, false, w_hh_rounded);
      gh.rowwise() += b_hh_.value.row(0);
      for (Eigen::Index b = 0; b < B; ++b) {
        const Eigen::Index row = Row(time_major, B, L, b, t);
        const T* gxr = gx.data() + row * 4 * H;
        const T* ghr = gh.data() + b * 4 * H;
        T* g = gates.data() + (t * B + b) * 4 * H;
        const T* cp = cs.data() + (t * B + b) * H;
        T* co = cs.data() + ((t + 1) * B + b) * H;
        T* ho = hs.data() + ((t + 1) * B + b) * H;
        T* yo = y.data() + row * y.outerStride();
        for (Eigen::Index j = 0; j < H; ++j) {
          const T i = Sigmoid(gxr[j] + ghr[j]);
          const T f = Sigmoid(gxr[H + j] + ghr[H + j]);
          const T gg = std::tanh(gxr[2 * H + j] + ghr[2 * H + j]);
          const T o = Sigmoid(gxr[3 * H + j] + ghr[3 * H + j]);
          g[j] = i;
          g[H + j] = f;
          g[2 * H + j] = gg;
          g[3 * H + j] = o;
          co[j] = f * cp[j] + i * gg;
          ho[j] = o * std::tanh(co[j]);
          yo[j] = ho[j];
        }
      }
    }
  }

  void RunBackward(const ConstMatrixRef<T>& xs, const ConstMatrixRef<T>& dy, MatrixRef<T> dx,
                   bool time_major) {
    const Eigen::Index B = batch_, L = length_, H = h_;
    const Eigen::Index n = B * L;
    MatrixMap<T> hs = hs_.View((L + 1) * B, H);
    MatrixMap<T> cs = cs_.View((L + 1) * B, H);
    MatrixMap<T> gates = gates_.View(L * B, 4 * H);
    MatrixMap<T> dgx = dgx_.Get(n, 4 * H);
    MatrixMap<T> dgh = dgh_.Get(B, 4 * H);
    MatrixMap<T> dh = dh_.Get(B, H);
    MatrixMap<T> dc = dc_.Get(B, H);
    dh.setZero();
    dc.setZero();
    const Bf16Operand* w_hh_rounded = RoundedForRows(w_hh_.value, B, w_hh_rounded_);
    for (Eigen::Index t = L - 1; t >= 0; --t) {
      for (Eigen::Index b = 0; b < B; ++b) {
        const T* g = gates.data() + (t * B + b) * 4 * H;
        const T* cp = cs.data() + (t * B + b) * H;
        const T* cn = cs.data() + ((t + 1) * B + b) * H;
        const Eigen::Index row = Row(time_major, B, L, b, t);
        const T* dyr = dy.data() + row * dy.outerStride();
        T* dhr = dh.data() + b * H;
        T* dcr = dc.data() + b * H;
        T* dgxr = dgx.data() + row * 4 * H;
        T* dghr = dgh.data() + b * 4 * H;
        for (Eigen::Index j = 0; j < H; ++j) {
          const T i = g[j], f = g[H + j], gg = g[2 * H + j], o = g[3 * H + j];
          const T tc = std::tanh(cn[j]);
          const T d = dhr[j] + dyr[j];
          const T c = dcr[j] + d * o * (T(1) - tc * tc);
          const T di = c * gg * i * (T(1) - i);
          const T df = c * cp[j] * f * (T(1) - f);
          const T dg = c * i * (T(1) - gg * gg);
          const T dob = d * tc * o * (T(1) - o);
          dgxr[j] = dghr[j] = di;
          dgxr[H + j] = dghr[H + j] = df;
          dgxr[2 * H + j] = dghr[2 * H + j] = dg;
          dgxr[3 * H + j] = dghr[3 * H + j] = dob;
          dcr[j] = c * f;
        }
      }
      auto hprev = hs.middleRows(t * B, B);
      MatMul(dgh, true, hprev, false, w_hh_.grad, /*accumulate=*/true);
      b_hh_.grad.row(0) += dgh.colwise().sum();
      MatMul(dgh, false, w_hh_.value, false, dh, /*accumulate=*/false, w_hh_rounded);
    }
    MatMul(dgx, true, xs, false, w_ih_.grad, /*accumulate=*/true);
    b_ih_.grad.row(0) += dgx.colwise().sum();
    MatMul(dgx, false, w_ih_.value, false, dx);
  }

  int in_ = 0;
  int h_ = 0;
  int batch_ = 0;
  int length_ = 0;
  Parameter<T> w_ih_, w_hh_, b_ih_, b_hh_;
  Workspace<T> x_, gx_, hs_, cs_, gates_, gh_, dgx_, dgh_, dh_, dc_;
  Bf16Operand w_hh_rounded_;  // the recurrent weight in bf16, once per pass
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_LSTM_H_
