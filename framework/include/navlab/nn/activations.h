// Element-wise activations. Each keeps its input for Backward.
//
//   GELU (exact, erf form, as PyTorch's default F.gelu):
//     y = x * Phi(x),  dy/dx = Phi(x) + x * phi(x)
//   ReLU: y = max(x, 0)
#ifndef NAVLAB_NN_ACTIVATIONS_H_
#define NAVLAB_NN_ACTIVATIONS_H_

#include <cmath>

#include "navlab/nn/tensor.h"

namespace navlab::nn {

template <typename T>
class Gelu {
 public:
  void Forward(const ConstMatrixRef<T>& x, MatrixRef<T> y) {
    MatrixMap<T> xs = x_.Get(x.rows(), x.cols());
    xs = x;
    const T inv_sqrt2 = static_cast<T>(M_SQRT1_2);
    for (Eigen::Index i = 0; i < x.rows(); ++i) {
      for (Eigen::Index j = 0; j < x.cols(); ++j) {
        const T v = xs(i, j);
        y(i, j) = T(0.5) * v * (T(1) + std::erf(v * inv_sqrt2));
      }
    }
  }

  // dx may alias dy.
  void Backward(const ConstMatrixRef<T>& dy, MatrixRef<T> dx) {
    MatrixMap<T> xs = x_.View(dy.rows(), dy.cols());
    const T inv_sqrt2 = static_cast<T>(M_SQRT1_2);
    const T inv_sqrt2pi = static_cast<T>(0.5 * M_2_SQRTPI * M_SQRT1_2);
    for (Eigen::Index i = 0; i < dy.rows(); ++i) {
      for (Eigen::Index j = 0; j < dy.cols(); ++j) {
        const T v = xs(i, j);
        const T cdf = T(0.5) * (T(1) + std::erf(v * inv_sqrt2));
        const T pdf = inv_sqrt2pi * std::exp(T(-0.5) * v * v);
        dx(i, j) = dy(i, j) * (cdf + v * pdf);
      }
    }
  }

 private:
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
    MatrixMap<T> xs = x_.View(dy.rows(), dy.cols());
    dx.array() = (xs.array() > T(0)).select(dy.array(), T(0));
  }

 private:
  Workspace<T> x_;
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_ACTIVATIONS_H_
