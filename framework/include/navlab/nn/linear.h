// Linear layer: y = x W^T + b, as PyTorch's nn.Linear.
//
//   x: [n, in]   W: [out, in]   b: [out]   y: [n, out]
#ifndef NAVLAB_NN_LINEAR_H_
#define NAVLAB_NN_LINEAR_H_

#include <string>

#include "navlab/nn/gemm.h"
#include "navlab/nn/helper_thread.h"
#include "navlab/nn/tensor.h"

namespace navlab::nn {

template <typename T>
class Linear {
 public:
  Linear() = default;
  // `name` prefixes the parameter names: "<name>.weight", "<name>.bias".
  Linear(const std::string& name, int in, int out, bool bias = true)
      : in_(in),
        out_(out),
        has_bias_(bias),
        weight_(name + ".weight", out, in, {out, in}),
        bias_(name + ".bias", 1, bias ? out : 0, {out}) {}

  int in() const { return in_; }
  int out() const { return out_; }
  bool has_bias() const { return has_bias_; }

  // Weights ~ N(0, std^2), bias 0 (the paper code's initialisation).
  void Init(double std, Rng& rng) {
    InitNormal(weight_.value, std, rng);
    bias_.value.setZero();
  }

  // y = x W^T + b. Stateless: Backward takes x again.
  void Forward(const ConstMatrixRef<T>& x, MatrixRef<T> y) const {
    MatMul(x, false, weight_.value, true, y);
    if (has_bias_) y.rowwise() += bias_.value.row(0);
  }

  // y = x W^T without the bias, for a caller that fuses the bias into what
  // follows (see Gelu::ForwardBiased).
  void ForwardProduct(const ConstMatrixRef<T>& x, MatrixRef<T> y) const {
    MatMul(x, false, weight_.value, true, y);
  }

  // Accumulates dW += dy^T x, db += sum_rows dy.
  void BackwardParams(const ConstMatrixRef<T>& x, const ConstMatrixRef<T>& dy) {
    MatMul(dy, true, x, false, weight_.grad, /*accumulate=*/true);
    if (has_bias_) bias_.grad.row(0) += dy.colwise().sum();
  }

  // dx = dy W (overwrites dx).
  void BackwardInput(const ConstMatrixRef<T>& dy, MatrixRef<T> dx) const {
    MatMul(dy, false, weight_.value, false, dx);
  }

  // Both; with a helper thread (ScopedHelper) and a large enough product,
  // the parameters' gradients on the helper while this thread computes dx.
  void Backward(const ConstMatrixRef<T>& x, const ConstMatrixRef<T>& dy,
                MatrixRef<T> dx) {
    InParallel(WorthAHelper(dy.cols(), x.cols(), dy.rows()),
               [&] { BackwardParams(x, dy); }, [&] { BackwardInput(dy, dx); });
  }

  void CollectParameters(ParameterList<T>& out) {
    out.push_back(&weight_);
    if (has_bias_) out.push_back(&bias_);
  }

  Parameter<T>& weight() { return weight_; }
  Parameter<T>& bias() { return bias_; }
  const Parameter<T>& weight() const { return weight_; }
  const Parameter<T>& bias() const { return bias_; }

 private:
  int in_ = 0;
  int out_ = 0;
  bool has_bias_ = true;
  Parameter<T> weight_;
  Parameter<T> bias_;
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_LINEAR_H_
