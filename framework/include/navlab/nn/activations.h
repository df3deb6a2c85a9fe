// Element-wise activations. Each keeps its input for Backward.
//
//   GELU (exact, erf form, as PyTorch's default F.gelu):
//     y = x * Phi(x),  dy/dx = Phi(x) + x * phi(x)
//   ReLU: y = max(x, 0)
#ifndef NAVLAB_NN_ACTIVATIONS_H_
#define NAVLAB_NN_ACTIVATIONS_H_

#include <cmath>

#include <unsupported/Eigen/SpecialFunctions>

#include "navlab/nn/tensor.h"

namespace navlab::nn {

template <typename T>
class Gelu {
 public:
  void Forward(const ConstMatrixRef<T>& x, MatrixRef<T> y) {
    MatrixMap<T> xs = x_.Get(x.rows(), x.cols());
    xs = x;
    // Eigen's erf: a vectorised rational approximation for float (a couple
    // of ulp), std::erf for double
    y.array() = T(0.5) * xs.array() * (T(1) + (xs.array() * kInvSqrt2).erf());
  }

  // dx may alias dy.
  void Backward(const ConstMatrixRef<T>& dy, MatrixRef<T> dx) {
    BackwardGiven(x_.View(dy.rows(), dy.cols()), dy, dx);
  }

  // The fused form of a Linear layer's bias and this activation, for a
  // caller that keeps the pre-activation itself: x += bias ([1, cols]),
  // then y = gelu(x), a row at a time. Keeps no copy of x.
  static void ForwardBiased(MatrixRef<T> x, const ConstMatrixRef<T>& bias, MatrixRef<T> y) {
    for (Eigen::Index r = 0; r < x.rows(); ++r) {
      x.row(r) += bias.row(0);
      y.row(r).array() = T(0.5) * x.row(r).array() * (T(1) + (x.row(r).array() * kInvSqrt2).erf());
    }
  }
  // Backward given the input of the Forward: dx = dy * gelu'(x); dx may
  // alias dy.
  static void BackwardGiven(const ConstMatrixRef<T>& xs, const ConstMatrixRef<T>& dy,
                            MatrixRef<T> dx) {
    const auto x = xs.array();
    dx.array() = dy.array() * (T(0.5) * (T(1) + (x * kInvSqrt2).erf()) +
                               x * kInvSqrt2Pi * (T(-0.5) * x * x).exp());
  }

 private:
  static constexpr T kInvSqrt2 = static_cast<T>(0.70710678118654752440);
  static constexpr T kInvSqrt2Pi = static_cast<T>(0.39894228040143267794);
  Workspace<T> x_;
};

template <typename T>
class Relu {
 public:
  void Forward(const ConstMatrixRef<T>& x, MatrixRef<T> y) {
    MatrixMap<T> xs = x_.Get(x.rows(), x.cols());
    xs = x;
    y = xs.cwiseMax(T(0));
  }

  // dx may alias dy.
  void Backward(const ConstMatrixRef<T>& dy, MatrixRef<T> dx) {
    BackwardGiven(x_.View(dy.rows(), dy.cols()), dy, dx);
  }

  // As Gelu's: x += bias, y = relu(x); and the backward given x.
  static void ForwardBiased(MatrixRef<T> x, const ConstMatrixRef<T>& bias, MatrixRef<T> y) {
    for (Eigen::Index r = 0; r < x.rows(); ++r) {
      x.row(r) += bias.row(0);
      y.row(r) = x.row(r).cwiseMax(T(0));
    }
  }
  static void BackwardGiven(const ConstMatrixRef<T>& xs, const ConstMatrixRef<T>& dy,
                            MatrixRef<T> dx) {
    dx.array() = (xs.array() > T(0)).select(dy.array(), T(0));
  }

 private:
  Workspace<T> x_;
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_ACTIVATIONS_H_
