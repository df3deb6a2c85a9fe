// Layer normalisation over the feature axis, as PyTorch's nn.LayerNorm:
//   y = (x - mean) / sqrt(var + eps) * gamma + beta,  var biased.
//
//   x, y: [n, d]   gamma ("weight"), beta ("bias"): [d]
#ifndef NAVLAB_NN_LAYER_NORM_H_
#define NAVLAB_NN_LAYER_NORM_H_

#include <cmath>
#include <string>

#include "navlab/nn/tensor.h"

namespace navlab::nn {

template <typename T>
class LayerNorm {
 public:
  LayerNorm() = default;
  LayerNorm(const std::string& name, int d, double eps = 1e-5)
      : d_(d),
        eps_(static_cast<T>(eps)),
        gamma_(name + ".weight", 1, d, {d}),
        beta_(name + ".bias", 1, d, {d}) {
    gamma_.value.setOnes();
  }

  // Keeps the normalised input and 1/std of each row for Backward.
  void Forward(const ConstMatrixRef<T>& x, MatrixRef<T> y) {
    const Eigen::Index n = x.rows();
    MatrixMap<T> xhat = xhat_.Get(n, d_);
    MatrixMap<T> rstd = rstd_.Get(n, 1);
    const T inv_d = T(1) / static_cast<T>(d_);
    for (Eigen::Index i = 0; i < n; ++i) {
      const T mean = x.row(i).sum() * inv_d;
      xhat.row(i) = x.row(i).array() - mean;
      const T var = xhat.row(i).squaredNorm() * inv_d;
      const T r = T(1) / std::sqrt(var + eps_);
      rstd(i, 0) = r;
      xhat.row(i) *= r;
      y.row(i) = (xhat.row(i).array() * gamma_.value.row(0).array() +
                  beta_.value.row(0).array())
                     .matrix();
    }
  }

  // dx = rstd * (g - mean(g) - xhat * mean(g * xhat)), g = dy * gamma.
  void Backward(const ConstMatrixRef<T>& dy, MatrixRef<T> dx) {
    const Eigen::Index n = dy.rows();
    MatrixMap<T> xhat = xhat_.View(n, d_);
    MatrixMap<T> rstd = rstd_.View(n, 1);
    gamma_.grad.row(0) += (dy.array() * xhat.array()).matrix().colwise().sum();
    beta_.grad.row(0) += dy.colwise().sum();
    const T inv_d = T(1) / static_cast<T>(d_);
    MatrixMap<T> g = g_.Get(1, d_);
    for (Eigen::Index i = 0; i < n; ++i) {
      g.row(0) = (dy.row(i).array() * gamma_.value.row(0).array()).matrix();
      const T mean_g = g.sum() * inv_d;
      const T mean_gx = (g.row(0).array() * xhat.row(i).array()).sum() * inv_d;
      dx.row(i) = (rstd(i, 0) * (g.row(0).array() - mean_g -
                                 xhat.row(i).array() * mean_gx))
                      .matrix();
    }
  }

  void CollectParameters(ParameterList<T>& out) {
    out.push_back(&gamma_);
    out.push_back(&beta_);
  }

  Parameter<T>& weight() { return gamma_; }
  Parameter<T>& bias() { return beta_; }

 private:
  int d_ = 0;
  T eps_ = T(1e-5);
  Parameter<T> gamma_;
  Parameter<T> beta_;
  Workspace<T> xhat_;
  Workspace<T> rstd_;
  Workspace<T> g_;
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_LAYER_NORM_H_
